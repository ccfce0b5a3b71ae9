//! The terminal app's view: sources and windows on the left, the forecast canvas
//! (metres, equal aspect) and the window's metrics on the right, a status line, and
//! the help and summary overlays. Drawing reads the state and changes nothing; where
//! the panes are is [`layout`], which the mouse's hit tests use too.

use super::state::{list_offset, list_rows, App, Input, Pane};
use crate::data::PRED_LEN;
use crate::filter::DT_S;
use crate::forecast::{drawn_steps, Region};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CLine, Points};
use ratatui::widgets::{
    Axis, Block, BorderType, Cell, Chart, Clear, Dataset, Gauge, GraphType, List, ListItem, ListState, Paragraph, Row,
    Scrollbar, ScrollbarOrientation, ScrollbarState, Table, TableState, Wrap,
};
use ratatui::Frame;

// The 16 named colours, so that the hues differ in 16- and 256-colour terminals alike
// (and are the hues of the recordings): six hues for the seven things drawn, the
// mean in white.
pub const OBSERVED: Color = Color::Green;
pub const TRUTH: Color = Color::Red;
pub const FORECAST: Color = Color::White;
/// The other pedestrians, dimmed.
pub const CROWD: Color = Color::DarkGray;
pub const MEASURED: Color = Color::Gray;
/// aleatoric (yellow), epistemic (light blue), sensing (cyan), total (magenta).
/// The colour of each kind of region: aleatoric Yellow, epistemic LightBlue, sensing
/// Cyan, total Magenta.
pub fn region_color(region: Region) -> Color {
    match region {
        Region::Aleatoric => Color::Yellow,
        Region::Epistemic => Color::LightBlue,
        Region::Sensing => Color::Cyan,
        Region::Total => Color::Magenta,
    }
}

/// The colour of a mode's own region (its covariance's Minkowski sum with the sensing
/// ellipse), beside the moments' total in magenta.
pub const MODE_REGION: Color = Color::LightMagenta;

/// The colour of a mode's path by its weight against the heaviest drawn mode's: the
/// heavier, the brighter (so that modes of about equal weight each read as
/// alike, and not all as dim).
pub fn mode_color(weight: f64, heaviest: f64) -> Color {
    let share = weight / heaviest.max(f64::MIN_POSITIVE);
    if share >= 0.75 {
        Color::White
    } else if share >= 0.4 {
        Color::Gray
    } else {
        Color::DarkGray
    }
}

/// The order the regions are drawn in: largest first (total, aleatoric, epistemic,
/// sensing), so that the smaller kinds stay visible on top.
const DRAW_ORDER: [Region; 4] = [Region::Total, Region::Aleatoric, Region::Epistemic, Region::Sensing];

fn pane_block(title: &str, focused: bool) -> Block<'_> {
    let b = Block::bordered().title(title);
    if focused {
        b.border_type(BorderType::Thick).border_style(Style::new().fg(Color::Cyan))
    } else {
        b
    }
}

/// Where the panes are on a screen of `area`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Areas {
    pub sources: Rect,
    pub windows: Rect,
    pub canvas: Rect,
    pub info: Rect,
    pub status: Rect,
}

/// The panes of the app on a screen of `area`.
pub fn layout(app: &App, area: Rect) -> Areas {
    let [main, status] = Layout::vertical([Constraint::Min(10), Constraint::Length(1)]).areas(area);
    let left_w = if main.width < 100 { 32 } else { 34 };
    let [left, right] = Layout::horizontal([Constraint::Length(left_w), Constraint::Min(40)]).areas(main);
    let src_rows = (app.sources.len() as u16 + 2).min(left.height / 2);
    let [sources, windows] = Layout::vertical([Constraint::Length(src_rows), Constraint::Min(4)]).areas(left);
    let [canvas, info] = Layout::vertical([Constraint::Min(8), Constraint::Length(10)]).areas(right);
    Areas { sources, windows, canvas, info, status }
}

pub fn draw(f: &mut Frame, app: &App) {
    let a = layout(app, f.area());
    draw_sources(f, app, a.sources);
    draw_windows(f, app, a.windows);
    draw_canvas(f, app, a.canvas);
    draw_info(f, app, a.info);
    draw_status(f, app, a.status);
    if app.show_summary {
        draw_summary(f, app, summary_area(f.area()));
    }
    if let Some(p) = &app.progress() {
        let area = centered(f.area(), 50, 3);
        f.render_widget(Clear, area);
        let ratio = if p.total > 0 { p.done as f64 / p.total as f64 } else { 0.0 };
        f.render_widget(
            Gauge::default()
                .block(Block::bordered().title(format!(" {} (c cancels) ", p.what)))
                .gauge_style(Style::new().fg(Color::Cyan))
                .ratio(ratio.clamp(0.0, 1.0))
                .label(format!("{}/{}", p.done, p.total)),
            area,
        );
    }
    if app.help {
        // Sized to its lines: the key column (20) and the longest text, inside a border.
        let width = HELP.iter().map(|(_, v)| 20 + v.chars().count()).max().unwrap_or(40) as u16 + 2;
        draw_help(f, centered(f.area(), width, HELP.len() as u16 + 2));
    }
}

/// Where the summary overlay is drawn on a screen of `area`.
pub fn summary_area(area: Rect) -> Rect {
    centered(area, 76, 26)
}

fn centered(area: Rect, w: u16, h: u16) -> Rect {
    let (w, h) = (w.min(area.width), h.min(area.height));
    Rect { x: area.x + (area.width - w) / 2, y: area.y + (area.height - h) / 2, width: w, height: h }
}

fn draw_sources(f: &mut Frame, app: &App, area: Rect) {
    let items: Vec<ListItem> = app
        .sources
        .iter()
        .map(|s| {
            let open = app.loaded.as_ref().is_some_and(|l| l.entry == *s);
            let mark = if open { "> " } else { "  " };
            ListItem::new(match &s.missing {
                None => Line::from(format!("{mark}{:<13}{}", s.group(), s.name)),
                Some(_) => Line::from(vec![
                    Span::raw(format!("{mark}{:<13}{}", s.group(), s.name)),
                    Span::styled(" missing", Style::new().fg(Color::DarkGray)),
                ]),
            })
        })
        .collect();
    let rows = list_rows(area, 2);
    let offset = list_offset(app.source_sel, rows);
    let n = app.sources.len();
    // When the list is longer than the pane, the title says which rows show and a
    // scroll bar on the border where they are.
    let title = if n > rows {
        format!(" sources {}-{} of {n} ", offset + 1, (offset + rows).min(n))
    } else {
        " sources ".to_string()
    };
    let list = List::new(items)
        .block(pane_block(&title, app.focus == Pane::Sources))
        .highlight_style(Style::new().add_modifier(Modifier::REVERSED));
    // The offset the mouse's hit test assumes, with the cursor on screen.
    let mut state = ListState::default().with_offset(offset).with_selected(Some(app.source_sel));
    f.render_stateful_widget(list, area, &mut state);
    if n > rows {
        let mut bar = ScrollbarState::new(n.saturating_sub(rows)).position(offset).viewport_content_length(rows);
        let track = Rect { y: area.y + 1, height: area.height.saturating_sub(2), ..area };
        f.render_stateful_widget(Scrollbar::new(ScrollbarOrientation::VerticalRight), track, &mut bar);
    }
}

fn draw_windows(f: &mut Frame, app: &App, area: Rect) {
    let title = match (&app.loaded, &app.input) {
        (_, Some(Input::Filter(t))) => format!(" filter: {t}_ ({}) ", super::state::WindowFilter::HINT),
        (Some(l), _) if !app.filter.is_empty() => {
            format!(" {} [{}] {}/{} ", l.entry.name, app.filter, app.visible.len(), l.windows.len())
        }
        (Some(l), _) => format!(" {} windows: {} ", l.entry.name, l.windows.len()),
        (None, _) => " windows ".to_string(),
    };
    let block = pane_block(&title, app.focus == Pane::Windows);
    let Some(l) = &app.loaded else {
        f.render_widget(Paragraph::new("Open a source with Enter.").block(block), area);
        return;
    };
    let rows_avail = list_rows(area, 3);
    let first = list_offset(app.win_sel, rows_avail);
    // The index and id columns as wide as their longest entry (VRU ids are "100_4"),
    // within what the pane leaves after the four number columns.
    let index_w = l.windows.len().saturating_sub(1).to_string().len().max(1) as u16;
    let longest_id = app.visible.iter().map(|&i| l.windows[i].ped_id.chars().count()).max().unwrap_or(3) as u16;
    let room = area.width.saturating_sub(2 + index_w + 4 * 3 + 5 + 5);
    let id_w = longest_id.clamp(3, room.max(3));
    let num = |x: Option<f64>| x.filter(|v| v.is_finite()).map_or("-".to_string(), |v| format!("{v:.2}"));
    let rows: Vec<Row> = app
        .visible
        .iter()
        .enumerate()
        .skip(first)
        .take(rows_avail)
        .map(|(_, &i)| {
            let w = &l.windows[i];
            let speed = w.observed_speed();
            let m = app.window_metrics.get(&i);
            Row::new(vec![
                Cell::from(i.to_string()),
                Cell::from(w.ped_id.clone()),
                Cell::from(format!("{speed:.2}")),
                Cell::from(num(m.map(|m| m.ade))),
                Cell::from(num(m.map(|m| m.fde))),
                Cell::from(num(m.and_then(|m| m.coverage))),
            ])
        })
        .collect();
    let widths = [
        Constraint::Length(index_w),
        Constraint::Length(id_w),
        Constraint::Length(4),
        Constraint::Length(4),
        Constraint::Length(4),
        Constraint::Length(5),
    ];
    let table = Table::new(rows, widths)
        .header(Row::new(["#", "ped", "m/s", "ADE", "FDE", "in 1σ"]).style(Style::new().bold()))
        .block(block)
        .row_highlight_style(Style::new().add_modifier(Modifier::REVERSED));
    // Only the rows on screen are built (univ has 10,000 windows): the cursor's row
    // among them.
    let mut state = TableState::default().with_selected(Some(app.win_sel - first));
    f.render_stateful_widget(table, area, &mut state);
}

/// The view in metres: bounds that contain the window (and the shown ellipses),
/// zoomed and panned, with one metre as long across as up (a braille dot is
/// half a cell wide and a quarter of a cell, about half a cell width, high).
pub fn view_bounds(app: &App, area: Rect) -> Option<([f64; 2], [f64; 2])> {
    let cur = app.current.as_ref()?;
    let l = app.loaded.as_ref()?;
    let w = &l.windows[cur.index];
    let mut pts: Vec<[f64; 2]> = w.xy.to_vec();
    pts.extend(cur.forecast.steps.iter().map(|s| s.mean));
    if app.paths.modes() {
        for c in &cur.modes {
            pts.extend(c.steps.iter().map(|s| s.0));
        }
    }
    if cur.forecast.has_uncertainty {
        for region in Region::ALL.iter().filter(|r| app.show.contains(**r)) {
            for k in drawn_steps(app.all_steps) {
                pts.extend(cur.forecast.steps[k].region_boundary(*region, 16));
            }
        }
    }
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in &pts {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let (cols, rows) = (area.width.saturating_sub(2).max(1) as f64, area.height.saturating_sub(2).max(1) as f64);
    let (dots_x, dots_y) = (2.0 * cols, 4.0 * rows);
    let m_per_dot = ((x1 - x0 + 1.0) / dots_x).max((y1 - y0 + 1.0) / dots_y) / app.zoom;
    let (sx, sy) = (m_per_dot * dots_x, m_per_dot * dots_y);
    let (cx, cy) = (0.5 * (x0 + x1) + app.pan.0 * sx, 0.5 * (y0 + y1) - app.pan.1 * sy);
    Some(([cx - sx / 2.0, cx + sx / 2.0], [cy - sy / 2.0, cy + sy / 2.0]))
}

/// Whether a region spans less than a cell of `cell_m` metres across (its 1-sigma
/// diameter): drawn as its centre mark.
pub fn below_resolution(step: &crate::forecast::StepForecast, region: Region, cell_m: f64) -> bool {
    let sigma = step.region_sigma(region);
    sigma > 0.0 && 2.0 * sigma < cell_m
}

/// Every other segment of a closed polyline.
fn dashed(ctx: &mut ratatui::widgets::canvas::Context, pts: &[[f64; 2]], color: Color) {
    for d in crate::uncertainty::dashes(pts) {
        ctx.draw(&CLine::new(d[0][0], d[0][1], d[1][0], d[1][1], color));
    }
}

/// The scale bar for a view `span_m` metres across in `cols` cells: `├──┤ 2 m`, a
/// round length (1, 2 or 5 times a power of ten) drawn in as many whole cells as it
/// spans (to within half a cell), at most a quarter of the width; `None` where no such
/// length fits.
pub fn scale_bar(span_m: f64, cols: u16) -> Option<String> {
    let cell = span_m / cols.max(1) as f64;
    let most = (cols / 4).max(3) as f64;
    let mut best = None;
    for e in -2..=4 {
        for m in [1.0, 2.0, 5.0] {
            let len = m * 10f64.powi(e);
            let cells = (len / cell).round();
            if (3.0..=most).contains(&cells) {
                best = Some((len, cells as usize));
            }
        }
    }
    let (len, cells) = best?;
    let label = if len >= 1.0 { format!("{len:.0} m") } else { format!("{:.0} cm", len * 100.0) };
    Some(format!("├{}┤ {label} ", "─".repeat(cells - 2)))
}

fn polyline(ctx: &mut ratatui::widgets::canvas::Context, pts: &[[f64; 2]], color: Color) {
    for p in pts.windows(2) {
        ctx.draw(&CLine::new(p[0][0], p[0][1], p[1][0], p[1][1], color));
    }
}

fn draw_canvas(f: &mut Frame, app: &App, area: Rect) {
    let mut legend = vec![
        Span::raw(" "),
        Span::styled("obs", Style::new().fg(OBSERVED)),
        Span::raw(" "),
        Span::styled("truth", Style::new().fg(TRUTH)),
        Span::raw(" "),
        Span::styled("mean", Style::new().fg(FORECAST)),
    ];
    for (i, region) in Region::ALL.iter().enumerate() {
        let style = if app.show.contains(*region) {
            Style::new().fg(region_color(*region))
        } else {
            Style::new().fg(Color::DarkGray).crossed_out()
        };
        legend.push(Span::raw(format!(" {}", i + 1)));
        legend.push(Span::styled(&region.name()[..3], style));
    }
    let crowd_style = if app.show_crowd { Style::new().fg(Color::Gray) } else { Style::new().fg(CROWD).crossed_out() };
    legend.push(Span::raw(" o "));
    legend.push(Span::styled("crowd", crowd_style));
    legend.push(Span::raw(if app.all_steps { " a 12 steps" } else { " a 1.2-4.8 s" }));
    if app.current.as_ref().is_some_and(|c| c.forecast.is_multimodal()) {
        legend.push(Span::raw(" p "));
        legend.push(Span::styled(app.paths.name(), Style::new().fg(MODE_REGION)));
    }
    legend.push(Span::raw(" "));
    // Too wide for the border (80 columns): the key-only parts go first, then the
    // toggles' key numbers, so that every colour's name stays whole.
    let width = |l: &[Span]| l.iter().map(|s| s.content.chars().count()).sum::<usize>();
    let room = area.width.saturating_sub(2) as usize;
    if width(&legend) > room {
        legend.retain(|s| !s.content.starts_with(" a ") && !s.content.starts_with(" p "));
        legend.push(Span::raw(" "));
    }
    if width(&legend) > room {
        for s in legend.iter_mut() {
            if s.content.trim().chars().all(|c| c.is_ascii_digit()) && !s.content.trim().is_empty() {
                s.content = " ".into();
            }
        }
    }
    // In the canvas the keys pan and zoom it: say so, and how to get back (shorter
    // where the title would reach the scale bar at the right).
    let bar = view_bounds(app, area).and_then(|(xb, _)| scale_bar(xb[1] - xb[0], area.width.saturating_sub(2)));
    let room = (area.width as usize).saturating_sub(4 + bar.as_ref().map_or(0, |b| b.chars().count()));
    let title = if app.focus == Pane::Canvas {
        [
            format!(" forecast (m) zoom {:.2}x: arrows/hjkl pan, +/- zoom, 0 recentres, Tab leaves ", app.zoom),
            format!(" zoom {:.2}x: hjkl pan, +/- zoom, 0 recentres, Tab leaves ", app.zoom),
            " hjkl pan, +/- zoom, 0 resets, Tab ".to_string(),
        ]
        .into_iter()
        .find(|t| t.chars().count() <= room)
        .unwrap_or_else(|| " hjkl +/- 0 Tab ".into())
    } else {
        format!(" forecast (m) zoom {:.2}x ", app.zoom)
    };
    let block = pane_block(&title, app.focus == Pane::Canvas).title_bottom(Line::from(legend));
    let (Some(cur), Some(l), Some((xb, yb))) = (&app.current, &app.loaded, view_bounds(app, area)) else {
        let msg = if app.loaded.is_some() { "forecasting..." } else { "Open a source, then pick a window." };
        f.render_widget(Paragraph::new(msg).block(block), area);
        return;
    };
    // The scale bar in the top border, at the right, where nothing else is drawn: a
    // round length in whole cells.
    let block = match bar {
        Some(bar) => block.title_top(Line::styled(bar, Style::new().fg(Color::Gray)).right_aligned()),
        None => block,
    };
    let w = &l.windows[cur.index];
    let crowd = if app.show_crowd { l.crowd.around(w) } else { Vec::new() };
    let canvas = Canvas::default().block(block).marker(Marker::Braille).x_bounds(xb).y_bounds(yb).paint(|ctx| {
        for n in &crowd {
            polyline(ctx, &n.track, CROWD);
            if let Some(p) = n.track.last() {
                ctx.draw(&Points { coords: &[(p[0], p[1])], color: Color::Gray });
            }
        }
        ctx.layer();
        let modes: &[crate::modes::Component] = if app.paths.modes() { &cur.modes } else { &[] };
        if app.show.contains(Region::Total) {
            // Each mode's own region: its covariance's Minkowski sum with the sensing ellipse.
            for c in modes {
                for k in drawn_steps(app.all_steps) {
                    let (mean, cov) = c.steps[k];
                    let ring = crate::uncertainty::minkowski_boundary(cur.forecast.steps[k].sensing, cov, mean, 32);
                    polyline(ctx, &ring, MODE_REGION);
                }
            }
            ctx.layer();
        }
        if cur.forecast.has_uncertainty && app.paths.moments() {
            // The drawn steps only (1.2, 2.4, 3.6, 4.8 s; `a` toggles all 12), so that
            // they read as rings growing with the horizon.
            let steps = drawn_steps(app.all_steps);
            let cell_m = (xb[1] - xb[0]) / area.width.saturating_sub(2).max(1) as f64;
            // Regions narrower than a cell: (sigma, centre, colour), drawn after the rings.
            let mut marks: Vec<(f64, [f64; 2], Color)> = Vec::new();
            for region in DRAW_ORDER.into_iter().filter(|r| app.show.contains(*r)) {
                for &k in &steps {
                    let step = &cur.forecast.steps[k];
                    let color = region_color(region);
                    if step.region_cov(region) == crate::uncertainty::Cov2::ZERO {
                        // The model has none of this kind (the filter's epistemic part).
                        continue;
                    } else if below_resolution(step, region, cell_m) {
                        marks.push((step.region_sigma(region), step.mean, color));
                    } else if region == Region::Total && step.total_on_aleatoric() {
                        // Where sensing and epistemic add almost nothing, the total lies
                        // on the aleatoric ring: dashed, so that both read.
                        dashed(ctx, &step.region_boundary(region, 64), color);
                    } else {
                        polyline(ctx, &step.region_boundary(region, 32), color);
                    }
                }
                ctx.layer();
            }
            // Each as a `+` at its centre, so that it does not vanish (the info pane
            // prints its size); where two share a cell, the smaller shows.
            marks.sort_by(|a, b| b.0.total_cmp(&a.0));
            for (_, at, color) in marks {
                ctx.print(at[0], at[1], Line::styled("+", Style::new().fg(color)));
            }
        }
        // A scale bar in the bottom-left corner: a round number of metres.

        let last = w.xy[7];
        let truth: Vec<[f64; 2]> = std::iter::once(last).chain(w.future().iter().copied()).collect();
        let fc: Vec<[f64; 2]> = std::iter::once(last).chain(cur.forecast.steps.iter().map(|s| s.mean)).collect();
        // Each mode's path, brighter for a heavier mode, its weight beside its end where
        // no heavier mode's label is already (within 5 cells across, 1 down).
        let cell = ((xb[1] - xb[0]) / area.width.max(1) as f64, (yb[1] - yb[0]) / area.height.max(1) as f64);
        let mut labelled: Vec<[f64; 2]> = Vec::new();
        let heaviest = modes.iter().fold(0.0f64, |m, c| m.max(c.weight));
        for c in modes {
            let path: Vec<[f64; 2]> = std::iter::once(last).chain(c.steps.iter().map(|s| s.0)).collect();
            let color = mode_color(c.weight, heaviest);
            polyline(ctx, &path, color);
            let end = path[path.len() - 1];
            let free = labelled.iter().all(|p| (p[0] - end[0]).abs() > 5.0 * cell.0 || (p[1] - end[1]).abs() > cell.1);
            if free {
                labelled.push(end);
                let label = Line::styled(format!("{:.2}", c.weight), Style::new().fg(color));
                ctx.print(end[0], end[1], label);
            }
        }
        polyline(ctx, &truth, TRUTH);
        if app.paths.moments() || modes.is_empty() {
            polyline(ctx, &fc, FORECAST);
        }
        polyline(ctx, w.observed(), OBSERVED);
        let coords = |v: &[[f64; 2]]| v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>();
        ctx.draw(&Points { coords: &coords(&cur.obs.measured), color: MEASURED });
    });
    f.render_widget(canvas, area);
}

fn draw_info(f: &mut Frame, app: &App, area: Rect) {
    let block = Block::bordered().title(format!(" {} ", app.model_label()));
    let Some(cur) = &app.current else {
        f.render_widget(Paragraph::new("no forecast yet").block(block), area);
        return;
    };
    let l = app.loaded.as_ref().expect("a forecast implies an open source");
    let w = &l.windows[cur.index];
    let m = &cur.metrics;
    let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2}"));
    let mut lines = if w.has_full_truth() {
        vec![
            Line::from(format!(
                "#{} ped {} frame {}  ADE {:.2} FDE {:.2}",
                cur.index, w.ped_id, w.start_frame, m.ade, m.fde
            )),
            Line::from(format!("NLL {}  PICP pred {} total {}", opt(m.nll), opt(m.picp_pred), opt(m.picp_total))),
        ]
    } else {
        // A track's last windows: forecast, not scored.
        vec![
            Line::from(format!("#{} ped {} frame {}", cur.index, w.ped_id, w.start_frame)),
            Line::from(format!("the track ends: {} of 12 future samples recorded, not scored", w.known)),
        ]
    };
    if cur.forecast.is_multimodal() && w.has_full_truth() {
        // The drawn modes: weight and FDE (m).
        let mut row = "modes w/FDE".to_string();
        for c in &cur.modes {
            let (end, truth) = (c.steps[PRED_LEN - 1].0, w.future()[PRED_LEN - 1]);
            row.push_str(&format!(" {:.2}/{:.1}", c.weight, (end[0] - truth[0]).hypot(end[1] - truth[1])));
        }
        lines.push(Line::from(row));
    }
    if cur.forecast.has_uncertainty {
        // The drawn steps (all 12 with `a`), as the rings: each kind's 1-sigma major
        // semi-axis in cm (the total's outer ellipse), so that a centimetre reads.
        let steps = drawn_steps(app.all_steps);
        let mut head = "t (s)    ".to_string();
        for &k in &steps {
            head.push_str(&format!("{:>6.1}", (k + 1) as f64 * DT_S));
        }
        lines.push(Line::from(head).bold());
        let canvas = layout(app, app.screen).canvas;
        let cell_m =
            view_bounds(app, canvas).map(|(xb, _)| (xb[1] - xb[0]) / canvas.width.saturating_sub(2).max(1) as f64);
        for region in Region::ALL {
            let mut row = format!("{:<9}", format!("{} cm", &region.name()[..3]));
            for &k in &steps {
                // A kind the model has none of: `-`, not a size.
                let step = &cur.forecast.steps[k];
                let none = step.region_cov(region) == crate::uncertainty::Cov2::ZERO;
                row.push_str(&format!("{:>6}", if none { "-".to_string() } else { cm(step.region_sigma(region)) }));
            }
            let last = &cur.forecast.steps[steps[steps.len() - 1]];
            let mut line = vec![Span::styled(row, Style::new().fg(region_color(region)))];
            if let Some(c) = cell_m.filter(|&c| app.show.contains(region) && below_resolution(last, region, c)) {
                let room = area.width.saturating_sub(2) as usize;
                let note = format!("  below a cell ({} cm): drawn +", cm(c));
                let used = 9 + 6 * steps.len();
                line.push(Span::raw(if used + note.len() <= room { note } else { "  < a cell: +".into() }));
            }
            lines.push(Line::from(line));
        }
    }
    f.render_widget(Paragraph::new(lines).block(block), area);
}

/// A length in metres as centimetres: two decimals under 1 cm, one under 10, whole above.
fn cm(m: f64) -> String {
    let c = 100.0 * m;
    if c < 1.0 {
        format!("{c:.2}")
    } else if c < 10.0 {
        format!("{c:.1}")
    } else {
        format!("{c:.0}")
    }
}

fn draw_status(f: &mut Frame, app: &App, area: Rect) {
    let input = match &app.input {
        Some(Input::RLevel(t)) => format!(" R level (0-20 % or auto): {t}_ "),
        _ => String::new(),
    };
    let line = Line::from(vec![
        Span::styled(format!(" {} ", app.choice_name()), Style::new().fg(Color::Black).bg(Color::Cyan)),
        Span::styled(format!(" R {} ", app.r_level_label()), Style::new().fg(Color::Black).bg(Color::White)),
        Span::raw(input),
        // The library names settings in backticks; the app has no flags, so plain names.
        Span::raw(format!(" {} ", crate::error::as_keys(&app.status))),
        Span::styled(" ? help  q quit", Style::new().fg(Color::DarkGray)),
    ]);
    f.render_widget(Paragraph::new(line), area);
}

fn draw_summary(f: &mut Frame, app: &App, area: Rect) {
    f.render_widget(Clear, area);
    let name = app.loaded.as_ref().map_or(String::new(), |l| format!("{} {}", l.entry.group(), l.entry.name));
    let block = Block::bordered().title(format!(" summary: {name}, R {} (Esc closes) ", app.r_level_label()));
    let Some(rows) = &app.summary else {
        f.render_widget(Paragraph::new("press s to compute").block(block), area);
        return;
    };
    let opt = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
    let body: Vec<Row> = rows
        .iter()
        .map(|(name, m)| {
            Row::new(vec![
                name.clone(),
                m.windows.to_string(),
                format!("{:.3}", m.ade),
                format!("{:.3}", m.fde),
                opt(m.picp_pred),
                opt(m.picp_total),
                opt(m.mpiw),
                opt(m.nll),
                opt(m.mace),
            ])
        })
        .collect();
    let widths = [Constraint::Length(9), Constraint::Length(7), Constraint::Length(6), Constraint::Length(6)]
        .into_iter()
        .chain([Constraint::Length(9), Constraint::Length(10)])
        .chain([Constraint::Length(6); 3]);
    let table = Table::new(body, widths)
        .header(Row::new(["model", "windows", "ADE", "FDE", "PICP pred", "PICP total", "MPIW", "NLL", "MACE"]).bold());
    let inner = block.inner(area);
    f.render_widget(block, area);
    let [top, note, charts] =
        Layout::vertical([Constraint::Length(rows.len() as u16 + 1), Constraint::Length(2), Constraint::Min(0)])
            .areas(inner);
    f.render_widget(table, top);
    f.render_widget(
        Paragraph::new(
            "PICP: share of true positions inside the 1-sigma region, predictive (pred) or with sensing (total); \
             MPIW: its mean width (m); ADE, FDE in m.",
        )
        .wrap(Wrap { trim: true })
        .style(Style::new().fg(Color::Gray)),
        note,
    );
    if charts.height >= 6 {
        let [left, right] = Layout::horizontal([Constraint::Ratio(1, 2), Constraint::Ratio(1, 2)]).areas(charts);
        draw_summary_charts(f, rows, left, right);
    }
}

/// The charts' legends show whatever their size (ratatui hides a legend wider or
/// taller than a quarter of the chart by default).
const ALWAYS_LEGEND: (Constraint, Constraint) = (Constraint::Percentage(100), Constraint::Percentage(100));

/// Colours of the summary's models, in their order (current model, kf, cv): named
/// colours, far apart in hue.
pub const SUMMARY_COLORS: [Color; 3] = [Color::LightGreen, Color::Yellow, Color::LightRed];

/// A named braille line of a chart.
fn line(name: String, color: Color, data: &[(f64, f64)]) -> Dataset<'_> {
    Dataset::default()
        .name(name)
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::new().fg(color))
        .data(data)
}

/// The current model's series: a dot at each point, drawn over the lines, so that it
/// shows where it lies on kf's (its legend entry says so).
fn dots(name: String, color: Color, data: &[(f64, f64)]) -> Dataset<'_> {
    Dataset::default()
        .name(format!("{name} (dots)"))
        .marker(Marker::Dot)
        .graph_type(GraphType::Scatter)
        .style(Style::new().fg(color).bold())
        .data(data)
}

/// The series of the summary's models: the baselines as lines, then the current model
/// (the first row) as dots on top.
fn summary_series<'a>(named: &'a [(String, Vec<(f64, f64)>)]) -> Vec<Dataset<'a>> {
    let mut out: Vec<Dataset> = named
        .iter()
        .zip(SUMMARY_COLORS)
        .skip(1)
        .filter(|((_, data), _)| !data.is_empty())
        .map(|((name, data), c)| line(name.clone(), c, data))
        .collect();
    if let Some((name, data)) = named.first().filter(|(_, d)| !d.is_empty()) {
        out.push(dots(name.clone(), SUMMARY_COLORS[0], data));
    }
    out
}

/// The error per horizon step of every model, and the calibration curve (coverage
/// against nominal level, beside the ideal diagonal) of those with regions.
fn draw_summary_charts(f: &mut Frame, rows: &[(String, crate::metrics::Metrics)], left: Rect, right: Rect) {
    let steps: Vec<(String, Vec<(f64, f64)>)> = rows
        .iter()
        .map(|(name, m)| {
            (name.clone(), m.step_error.iter().enumerate().map(|(k, e)| (0.4 * (k + 1) as f64, *e)).collect())
        })
        .collect();
    let top = steps.iter().flat_map(|s| &s.1).map(|p| p.1).fold(0.0f64, f64::max).max(0.1);
    let error = Chart::new(summary_series(&steps))
        .block(Block::new().title(" error per horizon step (m) "))
        .x_axis(Axis::default().bounds([0.4, 4.8]).labels(["0.4 s", "4.8 s"]))
        .y_axis(Axis::default().bounds([0.0, top]).labels(["0".to_string(), format!("{top:.1}")]))
        .legend_position(Some(ratatui::widgets::LegendPosition::TopLeft))
        .hidden_legend_constraints(ALWAYS_LEGEND);
    f.render_widget(error, left);
    // Models without regions (cv) have no curve: left out of the chart and its legend,
    // the others keeping their colours.
    let curves: Vec<(String, Vec<(f64, f64)>)> = rows
        .iter()
        .map(|(name, m)| {
            (name.clone(), m.calibration.map(|c| crate::metrics::calibration_curve(&c)).unwrap_or_default())
        })
        .collect();
    let ideal = [(0.0, 0.0), (1.0, 1.0)];
    let mut datasets = vec![line("ideal".into(), Color::DarkGray, &ideal)];
    datasets.extend(summary_series(&curves));
    let calibration = Chart::new(datasets)
        .block(Block::new().title(" coverage against nominal level "))
        .x_axis(Axis::default().bounds([0.0, 1.0]).labels(["0", "1"]))
        .y_axis(Axis::default().bounds([0.0, 1.0]).labels(["0", "1"]))
        .legend_position(Some(ratatui::widgets::LegendPosition::BottomRight))
        .hidden_legend_constraints(ALWAYS_LEGEND);
    f.render_widget(calibration, right);
}

pub const HELP: &[(&str, &str)] = &[
    ("Tab / Shift-Tab", "next / previous pane"),
    ("Up Down / j k", "move in a list; pan in the canvas"),
    ("PgUp PgDn Home End", "page, first, last"),
    ("Enter", "open a source / go to the canvas"),
    ("Esc", "close, clear the filter, go back"),
    ("/", "filter windows: #N window N, pID pedestrian ID, text ids with it"),
    ("m", "next model: ensemble, dropout, kf, cv, --forecasts files"),
    ("r / R", "next / type an R level (0-20 %, auto)"),
    ("1 2 3 4", "toggle: aleatoric epistemic sensing total"),
    ("a", "regions at all 12 steps / at 1.2 2.4 3.6 4.8 s"),
    ("o", "toggle the other pedestrians (the crowd)"),
    ("p", "several modes: modes+moments / modes / moments"),
    ("+ - 0, wheel", "zoom in, out, reset; the wheel zooms"),
    ("Left Right", "pan in the canvas"),
    ("s / S", "summary of the whole source / show it"),
    ("w / W", "record the window / the source to .rrd"),
    ("c", "cancel the running job"),
    ("mouse", "click a source or window; scroll"),
    ("window panel", "each kind's 1-sigma (cm) at the drawn steps; + under a cell"),
    ("in 1σ column", "share of the 12 truths in the 1-sigma total; 0.39 is calibrated"),
    ("? / q / Ctrl-C", "this help / quit"),
];

fn draw_help(f: &mut Frame, area: Rect) {
    f.render_widget(Clear, area);
    let lines: Vec<Line> = HELP
        .iter()
        .map(|(k, v)| Line::from(vec![Span::styled(format!("{k:<20}"), Style::new().bold()), Span::raw(*v)]))
        .collect();
    f.render_widget(
        Paragraph::new(lines).wrap(Wrap { trim: false }).block(Block::bordered().title(" keys (any key closes) ")),
        area,
    );
}
