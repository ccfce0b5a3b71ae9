//! The scene view's bounds, its frame with metre ticks, and the colour key.

use super::*;

/// A bounding box of the ground plane (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

impl Bounds {
    pub const EMPTY: Bounds = Bounds { min: [f64::INFINITY; 2], max: [f64::NEG_INFINITY; 2] };

    pub fn add(&mut self, p: [f64; 2]) {
        if p[0].is_finite() && p[1].is_finite() {
            for ((lo, hi), v) in self.min.iter_mut().zip(self.max.iter_mut()).zip(p) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
    }

    pub fn is_empty(&self) -> bool {
        !(self.min[0] <= self.max[0] && self.min[1] <= self.max[1])
    }

    /// Whether `o` lies inside (an empty box lies inside every box).
    pub fn contains(&self, o: &Bounds) -> bool {
        o.is_empty() || (0..2).all(|i| self.min[i] <= o.min[i] && o.max[i] <= self.max[i])
    }

    /// The box with `margin` (m) added on every side.
    pub fn grown(&self, margin: f64) -> Bounds {
        Bounds { min: self.min.map(|v| v - margin), max: self.max.map(|v| v + margin) }
    }
}

/// A round tick step (1, 2 or 5 times a power of ten) giving about five ticks over `span`.
pub fn tick_step(span: f64) -> f64 {
    let raw = (span / 5.0).max(1e-3);
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * p).find(|s| *s >= raw).unwrap_or(10.0 * p)
}

/// Logs the static frame of the scene view: `b` with a margin, ticks every round number
/// of metres along the bottom and left edges, labelled. Being static, it is in view on
/// every timeline, so the view's bounds stay fixed while the data inside it changes.
pub(in crate::record) fn log_frame(rec: &Recording, b: &Bounds) -> Result<()> {
    if b.is_empty() {
        return Ok(());
    }
    let margin = 0.5;
    let (x0, y0, x1, y1) = (b.min[0] - margin, b.min[1] - margin, b.max[0] + margin, b.max[1] + margin);
    // Ticks along each edge at a round step of its own span (hotel is 4 m wide, 14 m tall).
    let (sx, sy) = (tick_step(x1 - x0), tick_step(y1 - y0));
    let len = 0.15 * sx.min(sy);
    let mut strips: Vec<Vec<[f32; 2]>> = vec![pts(&[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])];
    let (mut at, mut labels) = (Vec::new(), Vec::new());
    let fmt = |v: f64, step: f64| if step >= 1.0 { format!("{v:.0} m") } else { format!("{v:.1} m") };
    // Whole multiples of the step (so that 0 is 0, not -0.000...1).
    for i in (x0 / sx).ceil() as i64..=(x1 / sx).floor() as i64 {
        let x = i as f64 * sx;
        strips.push(pts(&[[x, y0], [x, y0 + len]]));
        at.push([x as f32, y0 as f32]);
        labels.push(fmt(x, sx));
    }
    for i in (y0 / sy).ceil() as i64..=(y1 / sy).floor() as i64 {
        let y = i as f64 * sy;
        strips.push(pts(&[[x0, y], [x0 + len, y]]));
        at.push([x0 as f32, y as f32]);
        labels.push(fmt(y, sy));
    }
    rec.log_static("scene/frame", &LineStrips2D::new(strips).with_colors([rgba(FRAME)]).with_draw_order(0.0))?;
    rec.log_static(
        "scene/frame/ticks",
        &Points2D::new(at).with_colors([rgba(FRAME)]).with_radii([0.01]).with_labels(labels).with_show_labels(true),
    )
}

/// The colour key (static), drawn in its own small view beside the scene.
pub(in crate::record) fn log_key(rec: &Recording) -> Result<()> {
    let entries: [(&str, &str, [u8; 3]); 11] = [
        ("observed", "observed", OBSERVED),
        ("truth", "truth", TRUTH),
        ("measured", "measured", MEASURED),
        ("mean", "mean", FORECAST),
        ("crowd", "others", [CROWD[0], CROWD[1], CROWD[2]]),
        ("aleatoric", "aleatoric", ALEATORIC),
        ("epistemic", "epistemic", EPISTEMIC),
        ("sensing", "sensing", SENSING),
        ("total", "total", TOTAL),
        ("modes", "modes", MODE),
        ("mode_regions", "mode total", MODE_REGION),
    ];
    // A margin of zero width (invisible), so that the view, fitted to its content, has
    // room for the last label.
    rec.log_static(
        "key/margin",
        &LineStrips2D::new([[[-0.3, -0.6], [1.3, 10.9]]])
            .with_colors([color(MEASURED)])
            .with_radii([rerun::Radius::new_ui_points(0.0)]),
    )?;
    // One entry per row, top to bottom (the key's view has no y-up transform), the
    // label under its line.
    for (i, (name, label, c)) in entries.iter().enumerate() {
        let y = i as f32;
        rec.log_static(
            format!("key/{name}"),
            &LineStrips2D::new([[[0.0, y], [1.0, y]]])
                .with_colors([color(*c)])
                .with_radii([0.08])
                .with_labels([*label])
                .with_show_labels(true),
        )?;
    }
    Ok(())
}
