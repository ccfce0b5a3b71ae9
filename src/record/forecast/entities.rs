//! What each window logs under its entities: the pedestrian's track, position, mean
//! and regions (and modes), the highlighted window, the horizon playout, the summary.

use super::*;
use crate::data::PRED_LEN;

/// Draw order of each region kind (higher on top): the total, the largest, at the
/// bottom, then aleatoric, epistemic and sensing (usually the smallest) on top, so
/// that every kind shows.
pub(super) const REGION_DRAW_ORDER: [f32; 4] = [11.0, 12.0, 13.0, 10.0];

/// Line widths of each region kind, in UI points (the same on screen at any zoom): the
/// total widest.
pub(super) const REGION_RADII: [f32; 4] = [0.9, 0.9, 0.9, 1.4];

/// Vertices per ellipse.
pub(super) const ELLIPSE_POINTS: usize = 24;

/// Logs the summary (static).
pub fn log_summary(rec: &Recording, p: &Provenance) -> Result<()> {
    log_summary_with(rec, p, "")
}

/// The summary with `extra` markdown after it (the calibration of the windows written,
/// once they are).
pub(super) fn log_summary_with(rec: &Recording, p: &Provenance, extra: &str) -> Result<()> {
    let steps = if p.all_steps { "all 12 steps" } else { "1.2, 2.4, 3.6 and 4.8 s (--all-steps: all 12)" };
    let md = format!(
        "# pedcast forecasts\n\n\
         | | |\n|---|---|\n| model | {} |\n| R level | {} |\n{}| source / scene | {} / {} |\n\
         | windows | {} |\n| pedcast | {} |\n\n\
         Timelines: `time`, the scene as it plays, every pedestrian with its latest forecast; `window`, one \
         forecast per step, highlighted; `horizon`, the first window played out step by step (0 to 4.8 s). \
         Regions (1 sigma) at {steps}; the key is under the scene. The ground plane is drawn y up. \
         A network of several modes also draws its `modes` (blue): at most 8 of its futures, each a path \
         with its weight (the chance of that future; hover the path's end) and its own region, sensing \
         included (`mode total`).\n{extra}",
        p.model,
        p.r_level,
        p.seed.map_or(String::new(), |s| format!("| noise seed | {s} (simulated noise) |\n")),
        p.source,
        p.scene,
        p.windows,
        env!("CARGO_PKG_VERSION")
    );
    rec.log_static("summary", &TextDocument::from_markdown(md))
}

/// The entity of a pedestrian: `scene/pedestrians/{id}` (with its file when a scene
/// has several, `{file}:{id}`).
pub fn pedestrian_path(w: &Window, with_file: bool) -> EntityPath {
    let id = if with_file { format!("{}:{}", w.file, w.ped_id) } else { w.ped_id.clone() };
    EntityPath::new(vec![EntityPathPart::new("scene"), EntityPathPart::new("pedestrians"), EntityPathPart::new(id)])
}

pub(super) fn child(path: &EntityPath, parts: &[&str]) -> EntityPath {
    let mut p = path.clone();
    for part in parts {
        p = p.join(&EntityPath::new(vec![EntityPathPart::new(*part)]));
    }
    p
}

/// The 1-sigma boundaries of `region` at `steps` of `f`.
pub(super) fn rings(f: &Forecast, region: Region, steps: &[usize]) -> Vec<Vec<[f32; 2]>> {
    steps.iter().map(|&k| pts(&f.steps[k].region_boundary(region, ELLIPSE_POINTS))).collect()
}

/// Logs the region rings of `f` at `steps` under `base/{kind}`.
pub(super) fn log_regions(rec: &Recording, base: &EntityPath, f: &Forecast, steps: &[usize]) -> Result<()> {
    if !f.has_uncertainty {
        return Ok(());
    }
    for (i, region) in Region::ALL.into_iter().enumerate() {
        let mut rings = rings(f, region, steps);
        if region == Region::Total {
            // Where the total lies on the aleatoric ring (sensing and epistemic add
            // almost nothing), dashed, so that the two read apart.
            rings = steps
                .iter()
                .zip(rings)
                .flat_map(|(&k, ring)| {
                    if f.steps[k].total_on_aleatoric() {
                        let as_f64: Vec<[f64; 2]> = ring.iter().map(|p| [p[0] as f64, p[1] as f64]).collect();
                        crate::uncertainty::dashes(&as_f64).into_iter().map(|d| pts(&d)).collect()
                    } else {
                        vec![ring]
                    }
                })
                .collect();
        }
        let strips = LineStrips2D::new(rings)
            .with_colors([color(REGION_COLORS[i])])
            .with_radii([rerun::Radius::new_ui_points(REGION_RADII[i])])
            .with_draw_order(REGION_DRAW_ORDER[i]);
        rec.log(child(base, &[region.name()]), &strips)?;
    }
    Ok(())
}

/// Logs the drawn modes of a forecast of several modes under `path` (one strip each, up
/// to step `upto`, more opaque for a heavier mode, its weight on a point at its end
/// under `path/ends`, drawn beside it where `show_labels`, else on hover) and
/// their regions at `steps` under `regions`; nothing for one mode.
pub(super) fn log_modes(
    rec: &Recording,
    (path, regions): (EntityPath, EntityPath),
    w: &Window,
    f: &Forecast,
    (steps, upto): (&[usize], usize),
    show_labels: bool,
) -> Result<()> {
    if !f.is_multimodal() {
        return Ok(());
    }
    let shown = f.shown_components();
    let modes = crate::modes::drawn_modes(&shown);
    let last = w.observed()[OBS_LEN - 1];
    let strips: Vec<Vec<[f32; 2]>> = modes
        .iter()
        .map(|c| pts(&std::iter::once(last).chain(c.steps[..upto].iter().map(|s| s.0)).collect::<Vec<_>>()))
        .collect();
    // More opaque for a heavier mode, against the heaviest drawn one (modes of about
    // equal, small weights would all be faint by their weights alone).
    let heaviest = modes.iter().fold(f64::MIN_POSITIVE, |m, c| m.max(c.weight));
    let alpha = |weight: f64| (90.0 + 165.0 * (weight / heaviest).clamp(0.0, 1.0).sqrt()) as u8;
    let colors: Vec<_> = modes.iter().map(|c| rgba([MODE[0], MODE[1], MODE[2], alpha(c.weight)])).collect();
    // Each weight beside its path's end (a strip's own label sits at its middle, where
    // the paths of a fan overlap).
    let ends: Vec<[f32; 2]> = strips.iter().filter_map(|s| s.last().copied()).collect();
    rec.log(path.clone(), &LineStrips2D::new(strips).with_colors(colors.clone()).with_draw_order(19.0))?;
    rec.log(
        child(&path, &["ends"]),
        &Points2D::new(ends)
            .with_colors(colors)
            .with_radii([rerun::Radius::new_ui_points(2.5)])
            .with_labels(modes.iter().map(|c| format!("{:.2}", c.weight)))
            .with_show_labels(show_labels)
            .with_draw_order(19.5),
    )?;
    let rings: Vec<Vec<[f32; 2]>> = modes
        .iter()
        .flat_map(|c| {
            steps.iter().map(move |&k| {
                let (mean, cov) = c.steps[k];
                pts(&crate::uncertainty::minkowski_boundary(f.steps[k].sensing, cov, mean, ELLIPSE_POINTS))
            })
        })
        .collect();
    rec.log(
        regions,
        &LineStrips2D::new(rings)
            .with_colors([color(MODE_REGION)])
            .with_radii([rerun::Radius::new_ui_points(0.8)])
            .with_draw_order(9.0),
    )?;
    Ok(())
}

/// The mean forecast as a line from the last observed position.
pub(super) fn mean_line(w: &Window, f: &Forecast, upto: usize) -> Vec<[f32; 2]> {
    let last = w.observed()[OBS_LEN - 1];
    pts(&std::iter::once(last).chain(f.steps[..upto].iter().map(|st| st.mean)).collect::<Vec<_>>())
}

/// The truth as a line from the last observed position.
pub(super) fn truth_line(w: &Window, upto: usize) -> Vec<[f32; 2]> {
    let last = w.observed()[OBS_LEN - 1];
    let upto = upto.min(w.future().len());
    pts(&std::iter::once(last).chain(w.future()[..upto].iter().copied()).collect::<Vec<_>>())
}

/// Logs a pedestrian's own entity `ped` with one window's forecast: its observed track,
/// its position (labelled by id), the mean forecast and the regions at `steps`.
pub fn log_pedestrian(rec: &Recording, ped: &EntityPath, w: &Window, f: &Forecast, steps: &[usize]) -> Result<()> {
    let observed = pts(w.observed());
    let last = observed[OBS_LEN - 1];
    rec.log(child(ped, &["track"]), &LineStrips2D::new([observed.clone()]).with_colors([color(OBSERVED)]))?;
    rec.log(
        child(ped, &["track", "points"]),
        &Points2D::new(observed).with_colors([color(OBSERVED)]).with_radii([0.035]),
    )?;
    rec.log(
        child(ped, &["position"]),
        &Points2D::new([last])
            .with_colors([color(OBSERVED)])
            .with_radii([0.07])
            .with_labels([w.ped_id.clone()])
            .with_show_labels(false),
    )?;
    rec.log(
        child(ped, &["forecast"]),
        &LineStrips2D::new([mean_line(w, f, f.steps.len())]).with_colors([color(FORECAST)]).with_draw_order(20.0),
    )?;
    // The weights on hover only: on `time` every pedestrian present shows its modes, and
    // a label at each of their ends would bury the scene (the playout shows them).
    let modes = (child(ped, &["forecast", "modes"]), child(ped, &["regions", "modes"]));
    log_modes(rec, modes, w, f, (steps, f.steps.len()), false)?;
    log_regions(rec, &child(ped, &["regions"]), f, steps)
}

/// How one window is drawn.
pub struct WindowDraw<'a> {
    /// Its pedestrian's entity, `scene/pedestrians/{id}`.
    pub pedestrian: EntityPath,
    /// The steps whose regions are drawn.
    pub steps: &'a [usize],
}

/// Logs one window's forecast at step `index` of the `window` timeline and at its last
/// observed second on `time`: under its pedestrian's entity, as the highlighted
/// window, with its metrics `m` and the pedestrians around it.
#[allow(clippy::too_many_arguments)]
pub fn log_window(
    rec: &Recording,
    index: i64,
    w: &Window,
    obs: &Observation,
    f: &Forecast,
    m: &Metrics,
    crowd: &[Neighbour],
    draw: &WindowDraw,
) -> Result<()> {
    let t = w.last_observed_seconds();
    rec.set_time_sequence("window", index);
    rec.set_scene_time(t);
    let log = |path: &str, a: &dyn rerun::AsComponents| rec.log(path, a);
    let last = pts(&w.observed()[OBS_LEN - 1..])[0];
    // The pedestrian's own entity: what the crowd shows as the scene plays.
    log_pedestrian(rec, &draw.pedestrian, w, f, draw.steps)?;
    // The highlighted window: its truth, its measurements and a ring around it.
    log("scene/window/truth", &Points2D::new(pts(w.future())).with_colors([color(TRUTH)]).with_radii([0.04]))?;
    log("scene/window/truth/line", &LineStrips2D::new([truth_line(w, w.future().len())]).with_colors([color(TRUTH)]))?;
    log("scene/window/measured", &Points2D::new(pts(&obs.measured)).with_colors([color(MEASURED)]).with_radii([0.03]))?;
    let ring: Vec<[f32; 2]> = (0..=32)
        .map(|i| {
            let a = i as f32 / 32.0 * std::f32::consts::TAU;
            [last[0] + 0.3 * a.cos(), last[1] + 0.3 * a.sin()]
        })
        .collect();
    log(
        "scene/window/marker",
        &LineStrips2D::new([ring])
            .with_colors([color(FORECAST)])
            .with_radii([rerun::Radius::new_ui_points(1.5)])
            .with_labels([w.ped_id.clone()]),
    )?;
    let crowd_color = rgba(CROWD);
    let strips: Vec<Vec<[f32; 2]>> = crowd.iter().map(|n| pts(&n.track)).collect();
    log("scene/crowd/tracks", &LineStrips2D::new(strips).with_colors([crowd_color]).with_draw_order(1.0))?;
    let (at, ids): (Vec<[f32; 2]>, Vec<String>) =
        crowd.iter().filter_map(|n| Some((pts(&[*n.track.last()?])[0], n.ped_id.clone()))).unzip();
    log(
        "scene/crowd/positions",
        &Points2D::new(at)
            .with_colors([crowd_color])
            .with_radii([0.05])
            .with_labels(ids)
            .with_show_labels(false)
            .with_draw_order(1.0),
    )?;
    log("identity/scene", &TextDocument::new(w.scene.clone()))?;
    log("identity/pedestrian", &TextDocument::new(w.ped_id.clone()))?;
    log("identity/start_frame", &Scalars::single(w.start_frame as f64))?;
    log("identity/observed_speed", &Scalars::single(w.observed_speed()))?;
    let errors = match w.known {
        0 => "- no truth recorded after this window (a track's latest): the forecast alone".to_string(),
        PRED_LEN => format!("- ADE {:.3} m, FDE {:.3} m", m.ade, m.fde),
        k => {
            // The truth stops before 4.8 s: the error over the steps it has.
            let means: Vec<[f64; 2]> = f.steps.iter().map(|s| s.mean).collect();
            let (mean_error, last) = crate::modes::displacement(&means, w.future());
            format!(
                "- the truth's {k} recorded steps (of {PRED_LEN}): mean error {mean_error:.3} m, {last:.3} m at {:.1} s",
                k as f64 * crate::filter::DT_S
            )
        }
    };
    let mut lines = vec![format!("**window {index}**: `{}`\n", w.id()), errors];
    for (path, name, v) in [
        ("metrics/error/ade", "ade", Some(m.ade)),
        ("metrics/error/fde", "fde", Some(m.fde)),
        ("metrics/nll", "nll", m.nll),
        ("metrics/coverage/picp_pred", "picp_pred", m.picp_pred),
        ("metrics/coverage/picp_total", "picp_total", m.picp_total),
    ] {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            log(path, &Scalars::single(v))?;
            if name != "ade" && name != "fde" {
                lines.push(format!("- {name} {v:.3}"));
            }
        }
    }
    log("window_info", &TextDocument::from_markdown(lines.join("\n")))?;
    Ok(())
}

/// Logs `w`'s forecast played out on the `horizon` timeline alone: at 0 s its observed
/// track, then at each step the truth and the mean up to it and the regions of the
/// drawn steps up to it (and of the step itself).
pub fn log_playout(rec: &Recording, w: &Window, f: &Forecast, steps: &[usize]) -> Result<()> {
    rec.disable_timeline("window");
    rec.disable_timeline("time");
    rec.set_duration_secs("horizon", 0.0);
    rec.log("window_info/playout", &TextDocument::from_markdown(format!("**played out on `horizon`**: `{}`", w.id())))?;
    let observed = pts(w.observed());
    rec.log("scene/playout/observed", &LineStrips2D::new([observed.clone()]).with_colors([color(OBSERVED)]))?;
    rec.log(
        "scene/playout/observed/points",
        &Points2D::new(observed).with_colors([color(OBSERVED)]).with_radii([0.035]),
    )?;
    for k in 0..f.steps.len() {
        rec.set_duration_secs("horizon", (k + 1) as f64 * DT_S);
        // The playout's own series: the error at the step (where the truth is
        // recorded) and the size of the total region.
        if let Some(t) = w.future().get(k) {
            let m = f.steps[k].mean;
            rec.log("horizon_metrics/error", &Scalars::single((t[0] - m[0]).hypot(t[1] - m[1])))?;
        }
        if f.has_uncertainty {
            rec.log("horizon_metrics/sigma", &Scalars::single(f.steps[k].region_sigma(Region::Total)))?;
        }
        rec.log("scene/playout/truth", &LineStrips2D::new([truth_line(w, k + 1)]).with_colors([color(TRUTH)]))?;
        rec.log(
            "scene/playout/truth/points",
            &Points2D::new(pts(&w.future()[..(k + 1).min(w.future().len())]))
                .with_colors([color(TRUTH)])
                .with_radii([0.04]),
        )?;
        rec.log(
            "scene/playout/mean",
            &LineStrips2D::new([mean_line(w, f, k + 1)]).with_colors([color(FORECAST)]).with_draw_order(20.0),
        )?;
        let upto: Vec<usize> = steps.iter().copied().filter(|&s| s < k).chain([k]).collect();
        log_regions(rec, &"scene/playout/regions".into(), f, &upto)?;
        let playout = ("scene/playout/modes".into(), "scene/playout/regions/modes".into());
        log_modes(rec, playout, w, f, (&upto, k + 1), true)?;
    }
    rec.disable_timeline("horizon");
    Ok(())
}
