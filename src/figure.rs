//! Figures of an evaluation as SVG (written here: axes, ticks, lines, grouped bars, a
//! legend) and PNG (the SVG rendered by `resvg`, with the system's fonts).

use crate::error::{Error, Result};
use std::fmt::Write as _;
use std::path::Path;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Style {
    Line,
    Dashed,
    /// One bar per category (the x values are category indices).
    Bars,
}

/// One named series of points.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    /// An SVG colour (`#rrggbb`).
    pub color: &'static str,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    /// Whiskers `(x, low, high)`: the spread of a point (over members, seeds), drawn
    /// as a vertical line with caps at the point's x (a bar's centre).
    pub spread: Vec<(f64, f64, f64)>,
}

/// A single-panel figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Axis ranges; `None` fits the data (y from 0 when the data are positive).
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// Category names on the x axis (for bars), in place of numeric ticks.
    pub categories: Vec<String>,
    pub series: Vec<Series>,
}

/// The whiskers' colour.
const SPREAD_COLOR: &str = "#222222";

/// Model colours used across figures.
pub const COLORS: [&str; 6] = ["#2857d6", "#e07820", "#7a7a7a", "#2ca02c", "#9467bd", "#d62728"];

const W: f64 = 640.0;
const H: f64 = 400.0;
const LEFT: f64 = 64.0;
const RIGHT: f64 = 16.0;
const TOP: f64 = 36.0;
const BOTTOM: f64 = 52.0;

/// The PNG's pixels per SVG unit: 1280 x 800 pixels, large enough to read on a screen.
pub const PNG_SCALE: f32 = 2.0;

/// About five round tick values covering `[lo, hi]`.
pub fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    ticks_with(lo, hi, false)
}

/// [`ticks`], whole numbers only when `integer` (an axis of counts).
pub fn ticks_with(lo: f64, hi: f64, integer: bool) -> Vec<f64> {
    let span = (hi - lo).abs().max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 2.5, 5.0, 10.0].iter().map(|m| m * mag).find(|s| span / s <= 6.0).unwrap_or(10.0 * mag);
    let step = if integer { step.max(1.0).round() } else { step };
    let first = (lo / step).ceil() * step;
    (0..=20).map(|i| first + i as f64 * step).take_while(|v| *v <= hi + step * 1e-9).collect()
}

fn fmt_tick(v: f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.into()
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// Where a figure's data fall on the canvas: the data ranges and the plot area.
#[derive(Clone, Copy)]
struct Plot {
    x: (f64, f64),
    y: (f64, f64),
    pw: f64,
    ph: f64,
}

impl Plot {
    fn of(f: &Figure) -> Self {
        let (x, y) = f.ranges();
        Plot { x, y, pw: W - LEFT - RIGHT, ph: H - TOP - BOTTOM }
    }

    fn sx(&self, x: f64) -> f64 {
        LEFT + (x - self.x.0) / (self.x.1 - self.x.0).max(1e-12) * self.pw
    }

    fn sy(&self, y: f64) -> f64 {
        TOP + self.ph - (y - self.y.0) / (self.y.1 - self.y.0).max(1e-12) * self.ph
    }
}

impl Figure {
    fn ranges(&self) -> ((f64, f64), (f64, f64)) {
        // The whiskers' ends count as points: the axis holds them too.
        let pts = || {
            self.series
                .iter()
                .flat_map(|s| {
                    s.points.iter().copied().chain(s.spread.iter().flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)]))
                })
                .filter(|p| p.0.is_finite() && p.1.is_finite())
        };
        let bars = self.series.iter().any(|s| s.style == Style::Bars);
        let x = self.x_range.unwrap_or_else(|| {
            if bars {
                (-0.5, self.categories.len().max(1) as f64 - 0.5)
            } else {
                let (lo, hi) = pts().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.0), b.max(p.0)));
                if lo <= hi {
                    (lo, hi)
                } else {
                    (0.0, 1.0)
                }
            }
        });
        let y = self.y_range.unwrap_or_else(|| {
            let (lo, hi) = pts().fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
            if lo > hi {
                (0.0, 1.0)
            } else {
                let lo = if lo >= 0.0 { 0.0 } else { lo - 0.05 * (hi - lo) };
                // Room above the data for the legend (top left, a row per series), so
                // that it never sits on a line.
                let legend = ((14.0 + 16.0 * self.series.len() as f64) / (H - TOP - BOTTOM)).min(0.6);
                let span = (hi - lo).max(1e-9);
                (lo, hi + span * (0.04 + legend / (1.0 - legend)))
            }
        });
        (x, y)
    }

    /// The figure as an SVG document.
    pub fn svg(&self) -> String {
        let plot = Plot::of(self);
        let mut o = String::new();
        let _ = writeln!(
            o,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="DejaVu Sans, Arial, sans-serif" font-size="12">"#
        );
        let _ = writeln!(o, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
        let _ = writeln!(
            o,
            r#"<text x="{}" y="22" font-size="14" text-anchor="middle">{}</text>"#,
            W / 2.0,
            escape(&self.title)
        );
        self.svg_axes(&mut o, &plot);
        self.svg_series(&mut o, &plot);
        self.svg_legend(&mut o);
        o.push_str("</svg>\n");
        o
    }

    /// The grid, the ticks, the frame and the axis labels.
    fn svg_axes(&self, o: &mut String, plot: &Plot) {
        let Plot { x: (x0, x1), y: (y0, y1), pw, ph } = *plot;
        let (sx, sy) = (|x| plot.sx(x), |y| plot.sy(y));
        for t in ticks(y0, y1) {
            let y = sy(t);
            let _ =
                writeln!(o, r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#e4e4e4"/>"##, LEFT + pw);
            let _ = writeln!(
                o,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
                LEFT - 6.0,
                y + 4.0,
                fmt_tick(t)
            );
        }
        if self.categories.is_empty() {
            // Whole-number ticks when every x is a whole number (a count, like M).
            let integer = self.series.iter().flat_map(|s| &s.points).all(|p| p.0.fract() == 0.0);
            for t in ticks_with(x0, x1, integer) {
                let x = sx(t);
                let _ = writeln!(
                    o,
                    r##"<line x1="{x:.1}" y1="{TOP}" x2="{x:.1}" y2="{:.1}" stroke="#f0f0f0"/>"##,
                    TOP + ph
                );
                let _ = writeln!(
                    o,
                    r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                    TOP + ph + 16.0,
                    fmt_tick(t)
                );
            }
        } else {
            for (i, c) in self.categories.iter().enumerate() {
                let _ = writeln!(
                    o,
                    r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                    sx(i as f64),
                    TOP + ph + 16.0,
                    escape(c)
                );
            }
        }
        let _ =
            writeln!(o, r##"<rect x="{LEFT}" y="{TOP}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="#444"/>"##);
        let _ = writeln!(
            o,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            LEFT + pw / 2.0,
            H - 12.0,
            escape(&self.x_label)
        );
        let _ = writeln!(
            o,
            r#"<text transform="translate(16 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"#,
            TOP + ph / 2.0,
            escape(&self.y_label)
        );
    }

    /// The series: bars side by side per category, lines with their points.
    fn svg_series(&self, o: &mut String, plot: &Plot) {
        let y0 = plot.y.0;
        let (sx, sy) = (|x| plot.sx(x), |y| plot.sy(y));
        let bar_series: Vec<&Series> = self.series.iter().filter(|s| s.style == Style::Bars).collect();
        let group = 0.8 / bar_series.len().max(1) as f64;
        for s in &self.series {
            match s.style {
                Style::Bars => {
                    let j = bar_series.iter().position(|b| std::ptr::eq(*b, s)).unwrap_or(0) as f64;
                    let centre = |x: f64| sx(x - 0.4 + (j + 0.5) * group);
                    Self::svg_whiskers(o, &s.spread, centre, sy);
                    for &(x, y) in s.points.iter().filter(|p| p.1.is_finite()) {
                        let left = sx(x - 0.4 + j * group);
                        let right = sx(x - 0.4 + (j + 1.0) * group);
                        let (top, base) = (sy(y.max(y0)), sy(y0.max(0.0)));
                        let _ = writeln!(
                            o,
                            r#"<rect x="{left:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="{}"/>"#,
                            top.min(base),
                            (right - left - 1.0).max(0.5),
                            (base - top).abs(),
                            s.color
                        );
                    }
                }
                Style::Line | Style::Dashed => {
                    Self::svg_whiskers(o, &s.spread, sx, sy);
                    let path: Vec<String> = s
                        .points
                        .iter()
                        .filter(|p| p.0.is_finite() && p.1.is_finite())
                        .map(|&(x, y)| format!("{:.1},{:.1}", sx(x), sy(y)))
                        .collect();
                    let dash = if s.style == Style::Dashed { r#" stroke-dasharray="6 4""# } else { "" };
                    let _ = writeln!(
                        o,
                        r#"<polyline points="{}" fill="none" stroke="{}" stroke-width="2"{dash}/>"#,
                        path.join(" "),
                        s.color
                    );
                    for p in &path {
                        let (x, y) = p.split_once(',').unwrap_or(("0", "0"));
                        let _ = writeln!(o, r#"<circle cx="{x}" cy="{y}" r="2.5" fill="{}"/>"#, s.color);
                    }
                }
            }
        }
    }

    /// Whiskers from `low` to `high` at each `x` (placed by `at`), with caps, in dark
    /// grey over the bars and lines they belong to.
    fn svg_whiskers(o: &mut String, spread: &[(f64, f64, f64)], at: impl Fn(f64) -> f64, sy: impl Fn(f64) -> f64) {
        for &(x, lo, hi) in spread.iter().filter(|w| w.0.is_finite() && w.1.is_finite() && w.2.is_finite()) {
            let (cx, y0, y1) = (at(x), sy(lo), sy(hi));
            let _ = writeln!(
                o,
                r#"<path class="spread" d="M{cx:.1},{y0:.1}V{y1:.1}M{:.1},{y0:.1}h8M{:.1},{y1:.1}h8" stroke="{SPREAD_COLOR}" stroke-width="1.5" fill="none"/>"#,
                cx - 4.0,
                cx - 4.0
            );
        }
    }

    /// The legend, top left inside the plot.
    fn svg_legend(&self, o: &mut String) {
        for (i, s) in self.series.iter().enumerate() {
            let y = TOP + 14.0 + 16.0 * i as f64;
            let dash = if s.style == Style::Dashed { r#" stroke-dasharray="6 4""# } else { "" };
            let _ = writeln!(
                o,
                r#"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{}" stroke-width="{}"{dash}/>"#,
                LEFT + 10.0,
                y - 4.0,
                LEFT + 30.0,
                y - 4.0,
                s.color,
                if s.style == Style::Bars { 8 } else { 2 }
            );
            let _ = writeln!(o, r#"<text x="{:.1}" y="{y:.1}">{}</text>"#, LEFT + 36.0, escape(&s.name));
        }
    }

    /// Writes `STEM.svg` and `STEM.png` into `dir` (each atomically: a temporary name,
    /// then renamed).
    pub fn write(&self, dir: &Path, stem: &str) -> Result<()> {
        let svg = self.svg();
        write_file(&dir.join(format!("{stem}.svg")), svg.as_bytes())?;
        let png = render_png(&svg).map_err(|e| Error::data(dir.join(format!("{stem}.png")), e))?;
        write_file(&dir.join(format!("{stem}.png")), &png)
    }
}

/// An SVG document rendered to PNG at its own size.
pub fn render_png(svg: &str) -> std::result::Result<Vec<u8>, String> {
    let mut opt = resvg::usvg::Options::default();
    opt.fontdb_mut().load_system_fonts();
    let tree = resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| format!("cannot read the figure's SVG ({e})"))?;
    let size = tree.size().to_int_size();
    let (w, h) = ((size.width() as f32 * PNG_SCALE) as u32, (size.height() as f32 * PNG_SCALE) as u32);
    let mut pixmap = resvg::tiny_skia::Pixmap::new(w, h).ok_or("empty figure")?;
    resvg::render(&tree, resvg::tiny_skia::Transform::from_scale(PNG_SCALE, PNG_SCALE), &mut pixmap.as_mut());
    pixmap.encode_png().map_err(|e| format!("cannot encode the PNG ({e})"))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    crate::atomic::write_atomic(path, |tmp| std::fs::write(tmp, bytes).map_err(|e| Error::io(tmp, e)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        assert_eq!(ticks(0.0, 1.0), vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]);
        let t = ticks(0.4, 4.8);
        assert!(t.first().unwrap() >= &0.4 && t.last().unwrap() <= &4.8 && t.len() >= 4, "{t:?}");
        assert_eq!(fmt_tick(0.30000000000000004), "0.3");
        // A count axis from 1 to 3 gets whole numbers, not 1.5 and 2.5.
        assert_eq!(ticks_with(1.0, 3.0, true), vec![1.0, 2.0, 3.0]);
        assert!(ticks(1.0, 3.0).contains(&1.5));
    }

    /// Whiskers are drawn where a series has a spread, and the fitted axis holds them.
    #[test]
    fn a_spread_draws_whiskers_inside_the_axis() {
        let f = Figure {
            title: "t".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x_range: None,
            y_range: None,
            categories: Vec::new(),
            series: vec![Series {
                name: "a".into(),
                color: COLORS[0],
                points: vec![(1.0, 1.0), (2.0, 2.0)],
                style: Style::Line,
                spread: vec![(1.0, 0.5, 9.0)],
            }],
        };
        let svg = f.svg();
        assert_eq!(svg.matches(r#"class="spread""#).count(), 1);
        let (_, y) = f.ranges();
        assert!(y.1 >= 9.0, "{y:?}");
        let plain = Figure { series: vec![Series { spread: Vec::new(), ..f.series[0].clone() }], ..f.clone() };
        assert!(!plain.svg().contains("spread") && plain.ranges().1 .1 < 9.0);
    }

    #[test]
    fn a_figure_renders_to_svg_and_png() {
        let f = Figure {
            title: "t & <u>".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            x_range: None,
            y_range: None,
            categories: vec!["a".into(), "b".into()],
            series: vec![
                Series {
                    name: "one".into(),
                    color: COLORS[0],
                    points: vec![(0.0, 1.0), (1.0, 2.0)],
                    style: Style::Bars,
                    spread: Vec::new(),
                },
                Series {
                    name: "two".into(),
                    color: COLORS[1],
                    points: vec![(0.0, 0.5), (1.0, 1.5)],
                    style: Style::Line,
                    spread: Vec::new(),
                },
            ],
        };
        let svg = f.svg();
        assert!(svg.contains("t &amp; &lt;u&gt;") && svg.contains("<polyline") && svg.matches("<rect").count() >= 4);
        let png = render_png(&svg).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
