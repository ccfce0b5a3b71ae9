//! The panels over all the logged windows: the calibration curve before and after
//! online recalibration, the error per horizon step, the shares of the total variance.

use super::*;

/// What a recording's windows add up to, for its calibration panel.
pub(super) struct Totals {
    pub(super) metrics: MetricsAccumulator,
    pub(super) radii2: Vec<Option<Vec<f64>>>,
}

/// Logs the calibration panel and the error per horizon step (static): coverage of the
/// logged windows against nominal level as forecast and under online recalibration.
pub(super) fn log_calibration(rec: &Recording, provenance: &Provenance, windows: &[Window], t: &Totals) -> Result<()> {
    let m = t.metrics.finish();
    let seconds: Vec<f64> = (1..=m.step_error.len()).map(|k| k as f64 * DT_S).collect();
    rec.log_static("horizon/error", &BarChart::new(m.step_error.clone()).with_abscissa(seconds))?;
    let Some(before) = m.calibration else { return Ok(()) };
    let after = online_window_coverage(windows, &t.radii2, crate::metrics::DEFAULT_ACI_GAMMA);
    let mut extra = format!(
        "\n**Calibration of the {} windows** (the calibration panel): MACE {:.3} as forecast (orange)",
        windows.len(),
        mace(&before)
    );
    if let Some(a) = &after {
        extra.push_str(&format!(", {:.3} under online recalibration (blue)", mace(a)));
    }
    extra.push_str(".\n");
    if let Some(line) = log_shares(rec, &m)? {
        extra.push_str(&line);
    }
    log_summary_with(rec, provenance, &extra)?;
    // y upward, by the transform at `calibration`.
    rec.log_static("calibration", &y_up())?;
    let curve = |cov: &[f64; 9]| -> Vec<[f32; 2]> {
        calibration_curve(cov).into_iter().map(|(l, c)| [l as f32, c as f32]).collect()
    };
    rec.log_static(
        "calibration/ideal",
        &LineStrips2D::new([
            vec![[0.0, 0.0], [1.0, 1.0]],
            vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]],
        ])
        .with_colors([color(IDEAL)]),
    )?;
    rec.log_static(
        "calibration/ideal/ticks",
        &Points2D::new([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
            .with_colors([color(IDEAL)])
            .with_radii([0.01])
            .with_labels(["0", "1 (nominal)", "1 (coverage)"]),
    )?;
    for (name, cov, c) in [("before", Some(before), BEFORE), ("after", after, AFTER)] {
        let Some(cov) = cov else { continue };
        let label = match name {
            "before" => format!("as forecast: MACE {:.3}", mace(&cov)),
            _ => format!("online recalibration: MACE {:.3}", mace(&cov)),
        };
        let points = curve(&cov);
        rec.log_static(format!("calibration/{name}"), &LineStrips2D::new([points.clone()]).with_colors([color(c)]))?;
        // Labels apart: the raw curve's at level 0.2, the recalibrated one's at 0.8.
        let mid = if name == "before" { points[2] } else { points[8] };
        rec.log_static(
            format!("calibration/{name}/label"),
            &Points2D::new([mid])
                .with_colors([color(c)])
                .with_radii([0.015])
                .with_labels([label])
                .with_show_labels(false),
        )?;
    }
    Ok(())
}

/// Logs the shares of the total variance per drawn step as a stacked bar chart
/// (static, `shares`, y up): per step a bar of height 1 made of the aleatoric (bottom),
/// epistemic and sensing shares in their colours, with the horizon's ticks; returns
/// the summary's line of the same numbers (a share too thin to see still reads there).
pub(super) fn log_shares(rec: &Recording, m: &Metrics) -> Result<Option<String>> {
    let (Some(a), Some(e), Some(s)) = (m.share_aleatoric, m.share_epistemic, m.share_sensing) else {
        return Ok(None);
    };
    rec.log_static("shares", &y_up())?;
    // Bars 0.15 wide on a unit square, filled with horizontal lines SHARE_FILL apart
    // (a share under that shows no line: it reads in the summary instead).
    let x = |i: usize| 0.15 + 0.25 * i as f32;
    let seconds = |i: usize| (crate::forecast::DRAWN_STEPS[i] + 1) as f64 * DT_S;
    const SHARE_FILL: f32 = 0.004;
    let mut bottom = [0.0f32; 4];
    for (name, share, c) in [("aleatoric", a, ALEATORIC), ("epistemic", e, EPISTEMIC), ("sensing", s, SENSING)] {
        let mut lines: Vec<Vec<[f32; 2]>> = Vec::new();
        for i in 0..4 {
            let (lo, hi) = (bottom[i], bottom[i] + share[i] as f32);
            bottom[i] = hi;
            let mut y = (lo / SHARE_FILL).ceil() * SHARE_FILL;
            while y <= hi {
                lines.push(vec![[x(i) - 0.075, y], [x(i) + 0.075, y]]);
                y += SHARE_FILL;
            }
        }
        rec.log_static(
            format!("shares/{name}"),
            &LineStrips2D::new(lines).with_colors([color(c)]).with_radii([rerun::Radius::new_ui_points(1.0)]),
        )?;
    }
    let mut ticks: Vec<[f32; 2]> = (0..4).map(|i| [x(i), -0.05]).collect();
    let mut labels: Vec<String> = (0..4).map(|i| format!("{:.1} s", seconds(i))).collect();
    ticks.extend([[0.0, 0.0], [0.0, 1.0]]);
    labels.extend(["0".to_string(), "1".to_string()]);
    rec.log_static(
        "shares/ticks",
        &Points2D::new(ticks).with_colors([color(IDEAL)]).with_radii([0.01]).with_labels(labels),
    )?;
    let pct = |v: &[f64; 4]| v.iter().map(|x| format!("{:.2}", 100.0 * x)).collect::<Vec<_>>().join(" / ");
    Ok(Some(format!(
        "\n**Shares of the total variance** at 1.2 / 2.4 / 3.6 / 4.8 s (%): aleatoric {}, epistemic {}, sensing {}.\n",
        pct(&a),
        pct(&e),
        pct(&s)
    )))
}
