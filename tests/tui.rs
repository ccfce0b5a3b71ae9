//! The terminal app on a TestBackend: snapshots of the main screens and checks of the
//! colours that carry meaning. The data folder is empty, so the ETH/UCY and VRU sources
//! are listed as missing and the built-in scenarios (with the shipped all-scene models)
//! are what is shown, the same on every machine.

use pedcast::data::DataDir;
use pedcast::forecast::Region;
use pedcast::forecast::{Forecast, Forecaster, KalmanBaseline, Observation, StepForecast};
use pedcast::tui::state::{App, Pane};
use pedcast::tui::ui::{draw, layout, region_color, summary_area, CROWD, FORECAST};
use pedcast::uncertainty::Cov2;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use ratatui::layout::Rect;
use ratatui::style::Color;
use ratatui::Terminal;
use std::sync::Arc;
use std::time::Duration;

fn key(app: &mut App, c: KeyCode) {
    app.on_key(KeyEvent::new(c, KeyModifiers::NONE));
    app.wait_jobs(Duration::from_secs(60));
}

fn screen(app: &App, w: u16, h: u16) -> Terminal<TestBackend> {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| draw(f, app)).unwrap();
    t
}

fn new_app() -> (tempfile::TempDir, App) {
    let tmp = tempfile::tempdir().unwrap();
    let app = App::new(DataDir::new(tmp.path().join("data")), &Default::default());
    (tmp, app)
}

/// Foreground colours of the canvas cells that hold a braille dot or a centre mark (`+`,
/// a region narrower than a cell).
fn canvas_colors(t: &Terminal<TestBackend>, app: &App) -> Vec<Color> {
    let buf = t.backend().buffer();
    let a = layout(app, buf.area).canvas;
    let mut out = Vec::new();
    for y in a.y + 1..a.y + a.height - 1 {
        for x in a.x + 1..a.x + a.width - 1 {
            let c = &buf[(x, y)];
            if c.symbol() == "+" || c.symbol().chars().next().is_some_and(|ch| ('\u{2801}'..='\u{28ff}').contains(&ch))
            {
                out.push(c.fg);
            }
        }
    }
    out
}

/// The screen as text for a snapshot, with what a model computes kept out: inside
/// each of `areas` (their borders excepted) every digit becomes `#` and every plotted
/// point (braille, a chart's dot) a blank: where a chart's points fall is the model's
/// numbers too. The snapshot then holds the layout, the titles, the legends and the
/// labels, and retraining or a change of numerics changes none; the numbers are
/// checked by tests of their own.
fn redacted(t: &Terminal<TestBackend>, areas: &[Rect]) -> String {
    let buf = t.backend().buffer();
    let inside =
        |x: u16, y: u16| areas.iter().any(|a| x > a.x && x + 1 < a.x + a.width && y > a.y && y + 1 < a.y + a.height);
    let mut out = String::new();
    for y in 0..buf.area.height {
        out.push('"');
        for x in 0..buf.area.width {
            let sym = buf[(x, y)].symbol();
            if !inside(x, y) {
                out.push_str(sym);
                continue;
            }
            for ch in sym.chars() {
                out.push(match ch {
                    '0'..='9' => '#',
                    '\u{2801}'..='\u{28ff}' | '•' => ' ',
                    c => c,
                });
            }
        }
        out.push_str("\"\n");
    }
    out
}

/// The windows list from its ADE column on (the model's metrics per window), and the
/// info pane: the areas of a forecast screen that hold a model's numbers.
fn model_areas(t: &Terminal<TestBackend>, app: &App) -> Vec<Rect> {
    let a = layout(app, t.backend().buffer().area);
    let buf = t.backend().buffer();
    let header = (a.windows.x..a.windows.x + a.windows.width)
        .find(|&x| buf[(x, a.windows.y + 1)].symbol() == "A" && buf[(x + 1, a.windows.y + 1)].symbol() == "D")
        .expect("the windows list's ADE column");
    // From the row of the column names (kept) down.
    let metrics = Rect {
        x: header - 1,
        y: a.windows.y + 1,
        width: a.windows.x + a.windows.width - header + 1,
        height: a.windows.height - 1,
    };
    vec![metrics, a.info]
}

#[test]
fn start_screen() {
    let (_t, app) = new_app();
    insta::assert_snapshot!("start", screen(&app, 100, 30).backend());
}

/// A fixed forecaster with every kind of uncertainty: the filter's mean and sensing,
/// half its predictive covariance as aleatoric, and an epistemic spread that grows
/// with the horizon. No trained model, so retraining changes no snapshot.
struct Fixed;

impl Forecaster for Fixed {
    fn name(&self) -> &str {
        "ensemble"
    }
    fn forecast(&self, obs: &Observation) -> Forecast {
        let kf = KalmanBaseline.forecast(obs);
        let steps = kf
            .steps
            .iter()
            .enumerate()
            .map(|(k, s)| {
                let aleatoric = s.predictive.scale(0.5);
                let epistemic = Cov2::new(0.004 * (k + 1) as f64, 0.0, 0.001 * (k + 1) as f64);
                StepForecast {
                    mean: s.mean,
                    aleatoric,
                    epistemic,
                    predictive: aleatoric + epistemic,
                    sensing: s.sensing,
                }
            })
            .collect();
        Forecast::new(steps, true)
    }
}

#[test]
fn forecast_with_all_four_ellipse_kinds() {
    let (_t, mut app) = new_app();
    app.set_forecaster("all-ensemble", Arc::new(Fixed), "all-ensemble (fixed test forecaster)");
    // walk_normal is the first source that exists; turn_left is three further down.
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    assert_eq!(app.focus, Pane::Windows);
    for _ in 0..5 {
        key(&mut app, KeyCode::Down);
    }
    let cur = app.current.as_ref().expect("a forecast");
    assert_eq!(cur.index, 5);
    let t = screen(&app, 100, 30);
    insta::assert_snapshot!("forecast", redacted(&t, &model_areas(&t, &app)));
    // The numbers kept out of the snapshot: the window's metrics as the list and the
    // info pane show them are the forecast's against its truth.
    let text = format!("{}", t.backend());
    let m = &cur.metrics;
    assert!(text.contains(&format!("ADE {:.2} FDE {:.2}", m.ade, m.fde)), "{text}");
    let wm = &app.window_metrics[&5];
    assert!(text.contains(&format!("{:.2} {:.2} {:.2}", wm.ade, wm.fde, wm.coverage.unwrap())), "{text}");
    let colors = canvas_colors(&t, &app);
    for (what, c) in [
        ("observed", Color::Green),
        ("truth", Color::Red),
        ("forecast", FORECAST),
        ("crowd", CROWD),
        ("aleatoric", region_color(Region::Aleatoric)),
        ("epistemic", region_color(Region::Epistemic)),
        ("sensing", region_color(Region::Sensing)),
        ("total", region_color(Region::Total)),
    ] {
        assert!(colors.contains(&c), "no {what} ({c:?}) dots on the canvas");
    }
    // Toggling a kind off removes its colour, and so does hiding the crowd.
    key(&mut app, KeyCode::Char('4'));
    key(&mut app, KeyCode::Char('o'));
    let colors = canvas_colors(&screen(&app, 100, 30), &app);
    assert!(!colors.contains(&region_color(Region::Total)));
    assert!(!colors.contains(&CROWD));
    // `a` draws the regions of all 12 steps: more dots of a kind than the four drawn
    // steps' rings.
    let count = |app: &App, c: Color| canvas_colors(&screen(app, 100, 30), app).iter().filter(|x| **x == c).count();
    let four = count(&app, region_color(Region::Aleatoric));
    key(&mut app, KeyCode::Char('a'));
    let twelve = count(&app, region_color(Region::Aleatoric));
    assert!(twelve > four, "all steps {twelve} dots, four steps {four}");
    key(&mut app, KeyCode::Char('a'));
    // The table shows the window's metrics once computed.
    let text = format!("{}", screen(&app, 100, 30).backend());
    assert!(text.contains("ADE") && text.contains("pred") && text.contains("total"), "{text}");
}

#[test]
fn help_screen() {
    let (_t, mut app) = new_app();
    key(&mut app, KeyCode::Char('?'));
    insta::assert_snapshot!("help", screen(&app, 100, 30).backend());
    key(&mut app, KeyCode::Char('x'));
    assert!(!app.help);
}

#[test]
fn summary_table() {
    let (_t, mut app) = new_app();
    key(&mut app, KeyCode::Enter);
    key(&mut app, KeyCode::Char('m'));
    key(&mut app, KeyCode::Char('m'));
    assert_eq!(app.model.to_string(), "kf");
    key(&mut app, KeyCode::Char('s'));
    let rows = app.summary.as_ref().expect("summary computed");
    assert_eq!(rows.iter().map(|r| r.0.as_str()).collect::<Vec<_>>(), ["kf", "cv"]);
    assert!(rows.iter().all(|r| r.1.windows == 66));
    assert!(rows.iter().all(|r| r.1.step_error.len() == 12), "an error per horizon step");
    let t = screen(&app, 100, 30);
    let text = format!("{}", t.backend());
    assert!(text.contains("error per horizon step") && text.contains("coverage against nominal"), "{text}");
    insta::assert_snapshot!("summary", redacted(&t, &[summary_area(t.backend().buffer().area)]));
    // The numbers kept out of the snapshot: each row is the pipeline's metrics of its
    // forecaster on the source's windows, as printed.
    let l = app.loaded.as_ref().unwrap();
    let sensing = app.sensing().unwrap();
    for (name, f) in [("kf", &KalmanBaseline as &dyn Forecaster), ("cv", &pedcast::forecast::ConstantVelocity)] {
        let want = pedcast::forecast::Pipeline::new(f, &sensing).evaluate(&l.windows).finish();
        let got = &rows.iter().find(|r| r.0 == name).unwrap().1;
        assert!((got.ade - want.ade).abs() < 1e-12 && (got.fde - want.fde).abs() < 1e-12, "{name}");
        let row = format!("{name:<9} {:<7} {:<6.3} {:<6.3}", want.windows, want.ade, want.fde);
        assert!(text.contains(&row), "{name}: '{row}' in {text}");
    }
    // Every series shows, in its legend's colour: the current model's dots over the
    // lines, cv's line; the legend names each once.
    let buf = t.backend().buffer();
    let count = |c: Color| buf.content().iter().filter(|cell| cell.fg == c && cell.symbol() != " ").count();
    use pedcast::tui::ui::SUMMARY_COLORS;
    assert!(count(SUMMARY_COLORS[0]) >= 12 + 4, "kf's dots in both charts and its legend entries");
    assert!(count(SUMMARY_COLORS[1]) > 12, "cv's line");
    assert_eq!(text.matches("kf (dots)").count(), 2, "{text}");
    assert!(text.matches("│cv").count() + text.matches(" cv ").count() >= 1, "{text}");
}

/// Every view keeps to the 16 named colours (no 24-bit or 256-colour index), as the
/// README promises: the start screen, a forecast, the help, the summary.
#[test]
fn every_view_uses_the_named_colours_only() {
    let (_t, mut app) = new_app();
    app.set_forecaster("all-ensemble", Arc::new(Fixed), "all-ensemble (fixed test forecaster)");
    let mut views = vec![("start", screen(&app, 100, 30))];
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    views.push(("forecast", screen(&app, 100, 30)));
    key(&mut app, KeyCode::Tab);
    views.push(("canvas focus", screen(&app, 100, 30)));
    key(&mut app, KeyCode::Char('s'));
    views.push(("summary", screen(&app, 100, 30)));
    key(&mut app, KeyCode::Esc);
    key(&mut app, KeyCode::Char('?'));
    views.push(("help", screen(&app, 100, 30)));
    for (name, t) in &views {
        for cell in t.backend().buffer().content() {
            for c in [cell.fg, cell.bg] {
                assert!(!matches!(c, Color::Rgb(..) | Color::Indexed(_)), "{name}: {c:?} at '{}'", cell.symbol());
            }
        }
    }
}

#[test]
fn small_terminals_and_resizes_draw() {
    let (_t, mut app) = new_app();
    key(&mut app, KeyCode::Enter);
    for (w, h) in [(80, 24), (120, 40), (60, 15), (80, 24)] {
        let text = format!("{}", screen(&app, w, h).backend());
        assert!(text.contains("sources"), "{w}x{h}\n{text}");
    }
    let text = format!("{}", screen(&app, 80, 24).backend());
    assert!(text.contains("walk_normal") && text.contains("R 5 %"), "{text}");
}

/// The things drawn on the canvas have six hues and white, among the 16 named colours
/// (so a 16-colour terminal shows them as a 256-colour one does): no two alike.
#[test]
fn the_kinds_have_hues_of_their_own() {
    use pedcast::tui::ui::{OBSERVED, TRUTH};
    let drawn = [
        OBSERVED,
        TRUTH,
        FORECAST,
        region_color(Region::Aleatoric),
        region_color(Region::Epistemic),
        region_color(Region::Sensing),
        region_color(Region::Total),
    ];
    for (i, a) in drawn.iter().enumerate() {
        assert!(!matches!(a, Color::Rgb(..) | Color::Indexed(_)), "{a:?} is not one of the 16 named colours");
        for b in &drawn[i + 1..] {
            assert_ne!(a, b);
        }
    }
}

/// A fixed forecaster of two modes (weights 0.7 and 0.3): one along the filter's mean,
/// one 2 m to its left at 4.8 s.
struct TwoModes;

impl Forecaster for TwoModes {
    fn name(&self) -> &str {
        "ensemble"
    }
    fn forecast(&self, obs: &Observation) -> Forecast {
        let kf = KalmanBaseline.forecast(obs);
        let cov = Cov2::isotropic(0.05);
        let straight: Vec<([f64; 2], Cov2)> = kf.steps.iter().map(|s| (s.mean, cov)).collect();
        let left: Vec<([f64; 2], Cov2)> = kf
            .steps
            .iter()
            .enumerate()
            .map(|(k, s)| ([s.mean[0], s.mean[1] + 2.0 * (k + 1) as f64 / 12.0], cov))
            .collect();
        let components = vec![
            pedcast::modes::Component { weight: 0.7, steps: straight },
            pedcast::modes::Component { weight: 0.3, steps: left },
        ];
        let steps = (0..12)
            .map(|k| {
                let means: Vec<[f64; 2]> = components.iter().map(|c| c.steps[k].0).collect();
                let m = [0.7 * means[0][0] + 0.3 * means[1][0], 0.7 * means[0][1] + 0.3 * means[1][1]];
                StepForecast::gaussian(m, Cov2::isotropic(0.3), kf.steps[k].sensing)
            })
            .collect();
        Forecast { components, modes: 2, ..Forecast::new(steps, true) }
    }
}

/// A forecast of several modes draws each mode's path (the heavier brighter) with its
/// weight beside its end and each mode's region; `p` steps through modes and moments,
/// modes alone, and moments alone; the info pane lists the weights.
#[test]
fn several_modes_are_drawn_with_their_weights() {
    let (_t, mut app) = new_app();
    app.set_forecaster("all-ensemble", Arc::new(TwoModes), "all-ensemble (two fixed modes)");
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    key(&mut app, KeyCode::Down);
    assert!(app.current.as_ref().expect("a forecast").forecast.is_multimodal());
    let text = |t: &Terminal<TestBackend>| {
        let b = t.backend().buffer();
        (0..b.area.height)
            .map(|y| (0..b.area.width).map(|x| b[(x, y)].symbol()).collect::<String>())
            .collect::<Vec<_>>()
            .join("\n")
    };
    let t = screen(&app, 100, 30);
    let (shown, colors) = (text(&t), canvas_colors(&t, &app));
    assert!(shown.contains("0.70") && shown.contains("0.30"), "the weights beside the paths' ends:\n{shown}");
    assert!(shown.contains("modes w/FDE 0.70/"), "the info pane's modes:\n{shown}");
    use pedcast::tui::ui::{mode_color, MODE_REGION};
    // The heavier mode white, the other (0.43 of its weight) grey.
    assert_ne!(mode_color(0.7, 0.7), mode_color(0.3, 0.7));
    for c in [mode_color(0.7, 0.7), mode_color(0.3, 0.7), MODE_REGION, region_color(Region::Total)] {
        assert!(colors.contains(&c), "{c:?} on the canvas");
    }
    key(&mut app, KeyCode::Char('p'));
    let colors = canvas_colors(&screen(&app, 100, 30), &app);
    assert!(colors.contains(&MODE_REGION) && !colors.contains(&region_color(Region::Aleatoric)), "modes alone");
    key(&mut app, KeyCode::Char('p'));
    let t = screen(&app, 100, 30);
    let colors = canvas_colors(&t, &app);
    assert!(!colors.contains(&MODE_REGION) && colors.contains(&region_color(Region::Aleatoric)), "moments alone");
    assert!(!text(&t).contains("0.70 "), "no weights drawn with the moments alone");
}

/// The filter's forecast with an epistemic part of 1 mm: far narrower than a cell.
struct TinyEpistemic;

impl Forecaster for TinyEpistemic {
    fn name(&self) -> &str {
        "ensemble"
    }
    fn forecast(&self, obs: &Observation) -> Forecast {
        let mut f = KalmanBaseline.forecast(obs);
        for s in &mut f.steps {
            s.epistemic = Cov2::isotropic(0.001);
            s.predictive = s.aleatoric + s.epistemic;
        }
        f
    }
}

/// A region narrower than a cell is drawn as its centre mark (a `+` in its colour), and
/// the info pane prints each kind's sigma in cm at the drawn steps and says so.
#[test]
fn a_region_below_the_resolution_is_marked_and_sized() {
    let (_t, mut app) = new_app();
    app.set_forecaster("all-ensemble", Arc::new(TinyEpistemic), "all-ensemble (tiny epistemic)");
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    let t = screen(&app, 120, 36);
    let buf = t.backend().buffer();
    let canvas = layout(&app, buf.area).canvas;
    let marks = (canvas.y..canvas.y + canvas.height)
        .flat_map(|y| (canvas.x..canvas.x + canvas.width).map(move |x| (x, y)))
        .filter(|&(x, y)| buf[(x, y)].symbol() == "+" && buf[(x, y)].fg == region_color(Region::Epistemic))
        .count();
    assert_eq!(marks, 4, "one centre mark per drawn step");
    let text = format!("{}", t.backend());
    assert!(text.contains("epi cm") && text.contains("0.10") && text.contains("below a cell"), "{text}");
    // The rows are at the drawn steps, as the rings are: 1.2 to 4.8 s, or all 12 with `a`.
    assert!(text.contains("1.2   2.4   3.6   4.8") && !text.contains("0.4   1.2"), "{text}");
    key(&mut app, KeyCode::Char('a'));
    let text = format!("{}", screen(&app, 120, 36).backend());
    assert!(text.contains("0.4   0.8   1.2"), "{text}");
}

/// `tui --forecasts FILE`: the file is one more entry of the `m` cycle; a window it has
/// no line for says so instead of drawing.
#[test]
fn a_forecasts_file_is_one_more_model() {
    let (tmp, mut app) = new_app();
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    // Lines for windows 0 and 2 of turn_left: the filter's mean and covariance.
    let l = app.loaded.as_ref().unwrap();
    let sensing = pedcast::forecast::Sensing::new(l.group.q, pedcast::filter::RLevel::DEFAULT, 42).unwrap();
    let lines: Vec<String> = [0, 2]
        .iter()
        .map(|&i| {
            let w = &l.windows[i];
            let f = KalmanBaseline.forecast(&sensing.observe(w));
            serde_json::json!({
                "scene": w.scene, "pedestrian": w.ped_id, "start_frame": w.start_frame, "model": "outside",
                "mean": f.steps.iter().map(|s| s.mean).collect::<Vec<_>>(),
                "predictive": f.steps.iter().map(|s| [s.predictive.xx, s.predictive.xy, s.predictive.yy]).collect::<Vec<_>>(),
            })
            .to_string()
        })
        .collect();
    let path = tmp.path().join("outside.jsonl");
    std::fs::write(&path, lines.join("\n")).unwrap();
    app.forecasts = vec![Arc::new(pedcast::imported::ForecastsFile::read(&path).unwrap())];
    // ensemble, dropout, kf, cv, then the file.
    for _ in 0..4 {
        key(&mut app, KeyCode::Char('m'));
    }
    let text = format!("{}", screen(&app, 120, 36).backend());
    assert!(text.contains(" outside ") && text.contains("forecasts from"), "{text}");
    assert!(app.current.as_ref().is_some_and(|c| c.index == 0 && c.forecast.has_uncertainty));
    key(&mut app, KeyCode::Down);
    assert!(app.current.is_none());
    assert!(app.status.contains("outside has no forecast of this window"), "{}", app.status);
    key(&mut app, KeyCode::Down);
    assert_eq!(app.current.as_ref().map(|c| c.index), Some(2));
    // And round again to the ensemble.
    key(&mut app, KeyCode::Char('m'));
    assert!(format!("{}", screen(&app, 120, 36).backend()).contains(" ensemble "));
}

/// The scale bar sits in the canvas's top border (where nothing else is drawn), as
/// many whole cells long as its round length spans.
#[test]
fn the_scale_bar_is_a_round_length_in_whole_cells() {
    use pedcast::tui::ui::scale_bar;
    // 20 m over 80 cells: 0.25 m a cell, at most 20 cells: 5 m in 20.
    let bar = scale_bar(20.0, 80).unwrap();
    assert_eq!(bar, format!("├{}┤ 5 m ", "─".repeat(18)));
    // 3 m over 100 cells: 3 cm a cell, at most 25: 50 cm in 17 (16.7).
    let bar = scale_bar(3.0, 100).unwrap();
    assert!(bar.ends_with(" 50 cm ") && bar.chars().take_while(|c| *c != ' ').count() == 17, "{bar}");
    let (_t, mut app) = new_app();
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    let t = screen(&app, 100, 30);
    let buf = t.backend().buffer();
    let canvas = layout(&app, buf.area).canvas;
    let top: String = (canvas.x..canvas.x + canvas.width).map(|x| buf[(x, canvas.y)].symbol().to_string()).collect();
    assert!(top.contains("├") && top.contains("┤") && top.contains(" m "), "{top}");
}

/// A mixture's coverage in the window list is the one eval reports: its highest-density
/// levels are drawn with seeds from the window's identity (as eval's), not from a fixed
/// seed. On turn_left with the shipped six-mode ensemble, the identity's draws and
/// seed 0's disagree on some window, so that the check can tell them apart.
#[test]
fn a_mixture_s_window_coverage_is_seeded_by_the_window_as_in_eval() {
    let (_t, mut app) = new_app();
    for _ in 0..3 {
        key(&mut app, KeyCode::Down);
    }
    key(&mut app, KeyCode::Enter);
    let n = app.loaded.as_ref().unwrap().windows.len().min(40);
    let mut differ = 0;
    for i in 0..n {
        if i > 0 {
            key(&mut app, KeyCode::Down);
        }
        let cur = app.current.as_ref().expect("a forecast");
        assert_eq!(cur.index, i);
        assert!(cur.forecast.is_multimodal(), "the shipped ensemble has several modes");
        let w = &app.loaded.as_ref().unwrap().windows[i];
        let by_id = pedcast::metrics::window_metrics(&cur.forecast, w.future(), cur.obs.id).picp_total;
        assert_eq!(app.window_metrics[&i].coverage, by_id, "window {i}");
        differ += (pedcast::metrics::window_metrics(&cur.forecast, w.future(), 0).picp_total != by_id) as usize;
    }
    assert!(differ > 0, "no window whose coverage depends on the draws' seed: the check tells nothing");
}
