//! `pedcast report`: the figures of an evaluation, as SVG and PNG: calibration curves
//! per model (as forecast and under online recalibration), ADE and FDE per scene
//! against kf and cv, ADE and NLL against the R level, NLL and ADE against the
//! ensemble size, and the error and region size per horizon step. Every number comes
//! from `pedcast eval`'s rows ([`super::eval::eval_rows`]), means over the scenes.

use super::eval::{eval_rows, eval_rows_side_by_side, CalibrationArg, EvalOptions, EvalRow};
use super::SourceArg;
use crate::data::DataDir;
use crate::error::{Check, Error, ParamError};
use crate::figure::{Figure, Series, Style, COLORS};
use crate::filter::{RLevel, RLevelChoice};
use crate::forecast::ModelKind;
use crate::metrics::calibration_curve;
use crate::request::ForecastRequest;
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The folder the figures are written to (created if missing).
    #[arg(long, default_value = "docs/figures")]
    pub out: PathBuf,
    /// Scenes, as `pedcast eval --scene` takes them (all, or a comma-separated list).
    #[arg(long, default_value = "all")]
    pub scene: String,
    #[arg(long, value_enum, default_value_t = SourceArg::EthUcy)]
    pub source: SourceArg,
    /// The R levels (percent) of the figures against the R level.
    #[arg(long, default_value = "0,2,5,10,20", value_delimiter = ',')]
    pub r_levels: Vec<f64>,
    /// Worker threads (default: every core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Forecasts from another model (as `pedcast eval --forecasts`): its lines beside
    /// pedcast's models in the figures at R = 5 % (calibration, per scene, per horizon
    /// step), every model then on the windows each file has. May be given more than once.
    #[arg(long, value_name = "FILE")]
    pub forecasts: Vec<PathBuf>,
}

/// A model drawn in the figures: one of pedcast's, or a forecasts file's.
#[derive(Clone, Debug)]
struct Drawn {
    name: String,
    color: &'static str,
    /// pedcast's model (`None` for a forecasts file).
    kind: Option<ModelKind>,
}

impl Drawn {
    fn model(m: ModelKind) -> Self {
        Drawn { name: m.to_string(), color: color(m), kind: Some(m) }
    }
}

/// The ensemble sizes of the ensemble-size figure: the first 1, 2, ... members.
const ENSEMBLE_MEMBERS: usize = 3;

/// The contiguous subsets of the ensemble's members, `(size M, first member)`: the
/// first M members (the ensemble-size figure's points) and the others of that size
/// (their spread: three single members, two pairs, one triple).
fn ensemble_subsets() -> Vec<(usize, usize)> {
    (1..=ENSEMBLE_MEMBERS).flat_map(|m| (0..=ENSEMBLE_MEMBERS - m).map(move |first| (m, first))).collect()
}

/// The ideal calibration line: black, dashed (kf is grey).
const IDEAL_COLOR: &str = "#000000";

fn color(m: ModelKind) -> &'static str {
    COLORS[ModelKind::ALL.iter().position(|x| *x == m).unwrap_or(5)]
}

/// The mean over rows of `f`, where every row has it.
fn mean(rows: &[EvalRow], f: impl Fn(&EvalRow) -> Option<f64>) -> Option<f64> {
    let v: Option<Vec<f64>> = rows.iter().map(f).collect();
    v.filter(|v| !v.is_empty()).map(|v| v.iter().sum::<f64>() / v.len() as f64)
}

/// The mean over rows of a per-step or per-level vector.
fn mean_vec(rows: &[EvalRow], f: impl Fn(&EvalRow) -> Option<Vec<f64>>) -> Option<Vec<f64>> {
    let all: Option<Vec<Vec<f64>>> = rows.iter().map(f).collect();
    let all = all.filter(|a| !a.is_empty())?;
    let n = all.iter().map(|v| v.len()).min()?;
    Some((0..n).map(|i| all.iter().map(|v| v[i]).sum::<f64>() / all.len() as f64).collect())
}

/// The lowest and the highest of `values` (`None` for none).
fn low_high(values: &[f64]) -> Option<(f64, f64)> {
    let lo = values.iter().cloned().reduce(f64::min)?;
    Some((lo, values.iter().cloned().fold(lo, f64::max)))
}

/// A figure of ratios to kf keeps cv off its axis (cv's errors are two to four times
/// the filter's: on one axis they would flatten the differences that matter): the
/// series without cv, an axis around the others, and a note of cv's range for the
/// title.
fn without_cv(series: Vec<Series>) -> (Vec<Series>, Option<(f64, f64)>, String) {
    let (cv, rest): (Vec<Series>, Vec<Series>) = series.into_iter().partition(|s| s.name == "cv");
    let values = |ss: &[Series]| -> Vec<f64> {
        ss.iter().flat_map(|s| s.points.iter().map(|p| p.1)).filter(|v| v.is_finite()).collect()
    };
    // Room above for the legend (top left, a row per series).
    let range = low_high(&values(&rest)).map(|(lo, hi)| {
        let span = (hi - lo).max(0.02);
        ((lo - 0.15 * span).max(0.0), hi + span * (0.15 + 0.12 * rest.len() as f64))
    });
    let note = match low_high(&values(&cv)) {
        Some((a, b)) => format!(" (cv, {a:.2} to {b:.2} x kf, is off the axis)"),
        None => String::new(),
    };
    (rest, range, note)
}

pub fn run(dir: &DataDir, args: &ReportArgs) -> Result<(), Error> {
    if args.r_levels.is_empty() {
        return Err(ParamError::Invalid("--r-levels needs at least one level".into()).into());
    }
    let levels: Vec<RLevel> = args.r_levels.iter().map(|p| RLevel::from_percent(*p)).collect::<Result<_, _>>()?;
    // Where the figures go is checked before the evaluations run.
    crate::atomic::check_folder(&args.out)?;
    let five = RLevel::from_percent(5.0)?;
    // The evaluations to run: every model at 5 % with and without recalibration, at
    // each other level, and the ensemble's first 1, 2, 3 members.
    let others = levels.iter().filter(|r| r.percent() != 5.0).count();
    let subsets = ensemble_subsets();
    let steps = 2 * ModelKind::ALL.len() + others * ModelKind::ALL.len() + subsets.len();
    let bar = crate::job::progress_bar(steps as u64, "report {bar:30} {pos}/{len} evaluations: {msg} [{eta} left]");
    // Each evaluation as it starts: on the bar, or a line of its own where stderr is
    // not a terminal (a log, CI), so that a run of minutes is never silent.
    let on_terminal = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let step = |msg: String| {
        bar.inc(1);
        if !on_terminal {
            eprintln!("report: evaluation {} of {steps}: {msg}", bar.position());
        }
        bar.set_message(msg);
    };
    let request_of = |model: ModelKind, r: RLevel, members: Option<(usize, usize)>| ForecastRequest {
        source: args.source.into(),
        scene: args.scene.clone(),
        members: members.map(|m| m.0),
        first_member: members.map(|m| m.1).filter(|&first| first > 0),
        r_level: RLevelChoice::Fixed(r),
        ..ForecastRequest::new(model)
    };
    // The forecasts files, read once; checked before anything is evaluated.
    let files: Vec<ForecastRequest> = args
        .forecasts
        .iter()
        .map(|p| request_of(ModelKind::Kf, five, None).of_forecasts(p))
        .collect::<Result<_, Error>>()?;
    let eval = |model: ModelKind, r: RLevel, calibration: CalibrationArg, members: Option<(usize, usize)>| {
        let which = match members {
            Some((m, 0)) => format!(", M = {m}"),
            Some((m, first)) => format!(", M = {m} from member {first}"),
            None => String::new(),
        };
        step(format!("{model} at R = {} %{which}", r.percent()));
        let calibration = if model == ModelKind::Cv { CalibrationArg::None } else { calibration };
        let options = EvalOptions { threads: args.threads, ..EvalOptions::new(calibration) };
        eval_rows(dir, &request_of(model, r, members).check()?, &options)
    };
    // At 5 % with the forecasts files: each model beside the files, on their windows
    // (the files' rows once, beside kf).
    let at5_with_files = |calibration: CalibrationArg| -> Result<Vec<ModelRows>, Error> {
        let mut out = Vec::new();
        for &m in ModelKind::ALL.iter() {
            step(format!("{m} at R = 5 %, beside the forecasts files"));
            // Every file beside every model, so that all are on the windows each file
            // has; the files' rows are kept once.
            let mut requests = vec![request_of(m, five, None).check()?];
            requests.extend(files.iter().map(|f| f.clone().check()).collect::<Result<Vec<_>, _>>()?);
            let with_files = m == ModelKind::Kf;
            let calibration = if m == ModelKind::Cv { CalibrationArg::None } else { calibration };
            let options = EvalOptions { threads: args.threads, ..EvalOptions::new(calibration) };
            let mut rows = eval_rows_side_by_side(dir, &requests, &options)?.into_iter();
            out.push((Drawn::model(m), rows.next().unwrap_or_default()));
            if with_files {
                for (k, rows) in rows.enumerate() {
                    let name = files[k].model_name();
                    let color = COLORS[(ModelKind::ALL.len() + k) % COLORS.len()];
                    out.push((Drawn { name, color, kind: None }, rows));
                }
            }
        }
        Ok(out)
    };
    // At 5 %: with both recalibrations for the calibration figure (ADE and FDE do
    // not depend on them), and as forecast for the figures of NLL and region size,
    // which the offline recalibration would change.
    let (at5, raw5): (Vec<ModelRows>, Vec<ModelRows>) = if files.is_empty() {
        let at = |c| -> Result<Vec<ModelRows>, Error> {
            ModelKind::ALL.iter().map(|&m| Ok((Drawn::model(m), eval(m, five, c, None)?))).collect()
        };
        (at(CalibrationArg::Both)?, at(CalibrationArg::None)?)
    } else {
        (at5_with_files(CalibrationArg::Both)?, at5_with_files(CalibrationArg::None)?)
    };
    let scenes: Vec<String> = at5[0].1.iter().map(|r| r.scene.clone()).collect();
    let where_ =
        format!("{} {}", args.source, if args.scene == "all" { "(every scene)".into() } else { args.scene.clone() });
    let mut written = Vec::new();

    // The ensemble's members in contiguous subsets of each size (the first M of them
    // are the ensemble-size figure's points; the others give the spread over members).
    let by_subset: Vec<((usize, usize), Vec<EvalRow>)> = subsets
        .iter()
        .map(|&(m, first)| Ok(((m, first), eval(ModelKind::Ensemble, five, CalibrationArg::None, Some((m, first)))?)))
        .collect::<Result<_, Error>>()?;
    // Each member alone, per scene (on every window: not beside forecasts files, whose
    // rows are on the files' windows only).
    let singles: Vec<&[EvalRow]> =
        by_subset.iter().filter(|((m, _), _)| *m == 1).map(|(_, rows)| rows.as_slice()).collect();
    let singles = files.is_empty().then_some(singles.as_slice());
    written.extend(calibration_figures(&args.out, &at5, &where_)?);
    written.extend(scene_figures(&args.out, &at5, singles, &scenes, args.source)?);
    // Against the R level.
    let mut by_level: Vec<(ModelKind, ByLevel)> = Vec::new();
    for m in ModelKind::ALL {
        let mut rows = Vec::new();
        for r in &levels {
            let rs = if r.percent() == 5.0 && files.is_empty() {
                raw5.iter().find(|(k, _)| k.kind == Some(m)).map(|(_, rs)| rs.clone()).unwrap_or_default()
            } else {
                eval(m, *r, CalibrationArg::None, None)?
            };
            rows.push((r.percent(), rs));
        }
        by_level.push((m, rows));
    }
    written.extend(r_level_figures(&args.out, &by_level, &where_)?);
    // Ensemble size: the first M members of the shipped ensemble; NLL and ADE each on
    // its own axis, and the paper's Fig. 4 (coverage and widths against M).
    written.extend(ensemble_size_figures(&args.out, &by_subset, &where_)?);
    written.extend(horizon_figures(&args.out, &raw5, &where_)?);
    bar.finish_and_clear();
    for stem in written {
        println!("wrote {}", args.out.join(format!("{stem}.svg")).display());
        println!("wrote {}", args.out.join(format!("{stem}.png")).display());
    }
    Ok(())
}

/// One model's rows.
type ModelRows = (Drawn, Vec<EvalRow>);

/// The rows of each model.
type ByModel = [ModelRows];

/// The calibration figures: as forecast, and under online recalibration as the gap to
/// the ideal.
fn calibration_figures(out: &Path, at5: &ByModel, where_: &str) -> Result<Vec<&'static str>, Error> {
    let mut written = Vec::new();
    // Calibration curves: as forecast (coverage against nominal level, the ideal
    // diagonal dashed black), and under online recalibration as the gap to the ideal
    // (coverage minus nominal level), on an axis of its own so that the curves near
    // zero come apart.
    let mut series = vec![Series {
        name: "ideal".into(),
        color: IDEAL_COLOR,
        points: vec![(0.0, 0.0), (1.0, 1.0)],
        style: Style::Dashed,
        spread: Vec::new(),
    }];
    let mut gaps = vec![Series {
        name: "ideal".into(),
        color: IDEAL_COLOR,
        points: vec![(0.0, 0.0), (1.0, 0.0)],
        style: Style::Dashed,
        spread: Vec::new(),
    }];
    for (m, rows) in at5 {
        if let Some(c) = mean_vec(rows, |r| r.metrics.calibration.map(|c| c.to_vec())) {
            series.push(Series {
                name: m.name.clone(),
                color: m.color,
                points: calibration_curve(&c),
                style: Style::Line,
                spread: Vec::new(),
            });
        }
        if let Some(c) = mean_vec(rows, |r| r.calibration_online.map(|c| c.to_vec())) {
            let points = calibration_curve(&c).into_iter().map(|(l, v)| (l, v - l)).collect();
            gaps.push(Series { name: m.name.clone(), color: m.color, points, style: Style::Line, spread: Vec::new() });
        }
    }
    Figure {
        title: format!("Calibration as forecast at R = 5 %, {where_}"),
        x_label: "nominal level".into(),
        y_label: "coverage".into(),
        x_range: Some((0.0, 1.0)),
        y_range: Some((0.0, 1.0)),
        categories: Vec::new(),
        series,
    }
    .write(out, "calibration")?;
    written.push("calibration");
    Figure {
        title: format!("Under online recalibration (ACI) at R = 5 %, {where_}"),
        x_label: "nominal level".into(),
        y_label: "coverage minus nominal level".into(),
        x_range: Some((0.0, 1.0)),
        y_range: None,
        categories: Vec::new(),
        series: gaps,
    }
    .write(out, "calibration_online")?;
    written.push("calibration_online");
    Ok(written)
}

/// ADE and FDE per scene over kf's.
fn scene_figures(
    out: &Path,
    at5: &ByModel,
    singles: Option<&[&[EvalRow]]>,
    scenes: &[String],
    source: SourceArg,
) -> Result<Vec<&'static str>, Error> {
    let mut written = Vec::new();
    // ADE and FDE per scene, over kf's (cv's errors are several times the others': on
    // one axis in metres they would flatten the differences that matter).
    let kf5 = &at5.iter().find(|(m, _)| m.kind == Some(ModelKind::Kf)).expect("kf is evaluated").1;
    for (stem, what, get) in [("scenes_ade", "ADE", 0usize), ("scenes_fde", "FDE", 1)] {
        let value = |r: &EvalRow| if get == 0 { r.metrics.ade } else { r.metrics.fde };
        // The ensemble's whiskers: its members alone, lowest to highest, per scene.
        let member_spread = |i: usize| -> Option<(f64, f64, f64)> {
            let ratios: Vec<f64> =
                singles?.iter().map(|rows| Some(value(rows.get(i)?) / value(&kf5[i]))).collect::<Option<_>>()?;
            let (lo, hi) = low_high(&ratios)?;
            Some((i as f64, lo, hi))
        };
        let series: Vec<Series> = at5
            .iter()
            .map(|(m, rows)| Series {
                name: m.name.clone(),
                color: m.color,
                points: rows.iter().zip(kf5).enumerate().map(|(i, (r, k))| (i as f64, value(r) / value(k))).collect(),
                style: Style::Bars,
                spread: if m.kind == Some(ModelKind::Ensemble) {
                    (0..rows.len()).filter_map(member_spread).collect()
                } else {
                    Vec::new()
                },
            })
            .collect();
        let whiskers = series.iter().any(|s| !s.spread.is_empty());
        let (series, y_range, cv) = without_cv(series);
        // Bars start at 0: an axis from 0.8 would make a 5 % difference look like 25 %.
        // From 0, and high enough for the whiskers too.
        let top = series.iter().flat_map(|s| s.spread.iter().map(|w| w.2)).fold(0.0, f64::max);
        let y_range = y_range.map(|(_, hi)| (0.0, hi.max(top * 1.05)));
        let note = if whiskers { "; whiskers: the ensemble's members alone" } else { "" };
        Figure {
            title: format!("{what} per scene over kf's at R = 5 %, {} (below 1 beats the filter)", source),
            x_label: format!("scene{cv}{note}"),
            y_label: format!("{what} / kf's {what}"),
            x_range: None,
            y_range,
            categories: scenes.to_vec(),
            series,
        }
        .write(out, stem)?;
        written.push(stem);
    }
    Ok(written)
}

/// Per model, the rows at each R level (percent).
type ByLevel = Vec<(f64, Vec<EvalRow>)>;

/// ADE over kf's and NLL against the R level.
fn r_level_figures(out: &Path, by_level: &[(ModelKind, ByLevel)], where_: &str) -> Result<Vec<&'static str>, Error> {
    let mut written = Vec::new();
    let kf_by_level = by_level.iter().find(|(m, _)| *m == ModelKind::Kf).expect("kf is evaluated").1.clone();
    for (stem, what, unit) in [("r_level_ade", "ADE", ""), ("r_level_nll", "NLL", " (nats per point)")] {
        let series = by_level
            .iter()
            .filter_map(|(m, rows)| {
                let points: Option<Vec<(f64, f64)>> = rows
                    .iter()
                    .zip(&kf_by_level)
                    .map(|((p, rs), (_, kf))| {
                        if what == "ADE" {
                            Some((*p, mean(rs, |r| Some(r.metrics.ade))? / mean(kf, |r| Some(r.metrics.ade))?))
                        } else {
                            mean(rs, |r| r.metrics.nll).map(|v| (*p, v))
                        }
                    })
                    .collect();
                Some(Series {
                    name: m.to_string(),
                    color: color(*m),
                    points: points?,
                    style: Style::Line,
                    spread: Vec::new(),
                })
            })
            .collect();
        let (series, y_range, title, y_label, cv) = if what == "ADE" {
            let (series, range, cv) = without_cv(series);
            (series, range, format!("ADE over kf's against the R level, {where_}"), "ADE / kf's ADE".to_string(), cv)
        } else {
            (series, None, format!("NLL against the R level, {where_}"), format!("{what}{unit}"), String::new())
        };
        Figure {
            title,
            x_label: format!("R level (%){cv}"),
            y_label,
            x_range: None,
            y_range,
            categories: Vec::new(),
            series,
        }
        .write(out, stem)?;
        written.push(stem);
    }
    Ok(written)
}

/// Against the ensemble size: coverage and widths (the paper's Fig. 4), NLL and ADE.
fn ensemble_size_figures(
    out: &Path,
    by_subset: &[((usize, usize), Vec<EvalRow>)],
    where_: &str,
) -> Result<Vec<&'static str>, Error> {
    let mut written = Vec::new();
    type Get = fn(&EvalRow) -> Option<f64>;
    let fig4 = " (the paper's Fig. 4)";
    /// A figure: its stem, a note for its title, its y label and its lines.
    type SizeFigure<'a> = (&'a str, &'a str, &'a str, Vec<(&'a str, Get)>);
    let figures: [SizeFigure; 4] = [
        (
            "ensemble_size_picp",
            fig4,
            "1-sigma coverage (PICP)",
            vec![("PICP predictive", |r| r.metrics.picp_pred), ("PICP total", |r| r.metrics.picp_total)],
        ),
        (
            "ensemble_size_mpiw",
            fig4,
            "1-sigma width of the predictive ellipse (m)",
            vec![("MPIW_x (major axis)", |r| r.metrics.mpiw_x), ("MPIW_y (minor axis)", |r| r.metrics.mpiw_y)],
        ),
        ("ensemble_size", "", "NLL (nats per point)", vec![("NLL (nats per point)", |r| r.metrics.nll)]),
        ("ensemble_size_ade", "", "ADE (m)", vec![("ADE (m)", |r| Some(r.metrics.ade))]),
    ];
    for (stem, note, y_label, lines) in figures {
        let series = lines
            .into_iter()
            .zip(COLORS)
            .map(|((name, get), color)| Series {
                name: name.into(),
                color,
                // The first M members; the whiskers over every contiguous M of them.
                points: by_subset
                    .iter()
                    .filter(|((_, first), _)| *first == 0)
                    .filter_map(|((m, _), rows)| mean(rows, get).map(|v| (*m as f64, v)))
                    .collect(),
                style: Style::Line,
                spread: (1..=ENSEMBLE_MEMBERS)
                    .filter_map(|size| {
                        let v: Vec<f64> = by_subset
                            .iter()
                            .filter(|((m, _), _)| *m == size)
                            .filter_map(|(_, rows)| mean(rows, get))
                            .collect();
                        let (lo, hi) = low_high(&v).filter(|_| v.len() > 1)?;
                        Some((size as f64, lo, hi))
                    })
                    .collect(),
            })
            .collect();
        Figure {
            title: format!("Ensemble size at R = 5 %{note}, {where_}"),
            x_label: "members M (the first M of the ensemble; whiskers: any M contiguous members)".into(),
            y_label: y_label.into(),
            x_range: Some((1.0, ENSEMBLE_MEMBERS as f64)),
            y_range: None,
            categories: Vec::new(),
            series,
        }
        .write(out, stem)?;
        written.push(stem);
    }
    Ok(written)
}

/// Per horizon step: the error over kf's, and the size of the total region.
fn horizon_figures(out: &Path, raw5: &ByModel, where_: &str) -> Result<Vec<&'static str>, Error> {
    let mut written = Vec::new();
    // Per horizon step: the error over kf's, and the size of the total region.
    let step = |v: Vec<f64>| -> Vec<(f64, f64)> {
        v.into_iter().enumerate().map(|(k, e)| (0.4 * (k + 1) as f64, e)).collect()
    };
    let kf_raw = &raw5.iter().find(|(m, _)| m.kind == Some(ModelKind::Kf)).expect("kf is evaluated").1;
    let kf_error = mean_vec(kf_raw, |r| Some(r.metrics.step_error.clone()));
    for (stem, what, sigma) in [
        ("horizon_error", "mean displacement error / kf's", false),
        ("horizon_sigma", "1-sigma size of the total region (m)", true),
    ] {
        let series = raw5
            .iter()
            .filter_map(|(m, rows)| {
                let v = if sigma {
                    mean_vec(rows, |r| r.metrics.step_sigma.clone())?
                } else {
                    let kf = kf_error.as_ref()?;
                    mean_vec(rows, |r| Some(r.metrics.step_error.clone()))?.iter().zip(kf).map(|(e, k)| e / k).collect()
                };
                Some(Series {
                    name: m.name.clone(),
                    color: m.color,
                    points: step(v),
                    style: Style::Line,
                    spread: Vec::new(),
                })
            })
            .collect();
        let (series, y_range, cv) = if sigma { (series, None, String::new()) } else { without_cv(series) };
        Figure {
            title: format!("Per horizon step at R = 5 %, {where_}"),
            x_label: format!("horizon (s){cv}"),
            y_label: what.into(),
            x_range: Some((0.4, 4.8)),
            y_range,
            categories: Vec::new(),
            series,
        }
        .write(out, stem)?;
        written.push(stem);
    }
    Ok(written)
}
