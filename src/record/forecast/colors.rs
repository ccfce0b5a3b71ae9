//! The recordings' colours (RGB), one per thing drawn; the key and the terminal app's
//! named colours follow the same meanings.

use super::*;

/// Colours that read on the viewer's light and dark themes alike: observed green,
/// truth red, mean blue (the paper's); the four kinds orange, violet, teal and magenta.
pub const OBSERVED: [u8; 3] = [40, 170, 60];
pub const TRUTH: [u8; 3] = [220, 40, 40];
pub const FORECAST: [u8; 3] = [30, 100, 235];
pub const MEASURED: [u8; 3] = [130, 130, 130];
pub const ALEATORIC: [u8; 3] = [235, 140, 0];
pub const EPISTEMIC: [u8; 3] = [140, 60, 230];
pub const SENSING: [u8; 3] = [0, 180, 195];
pub const TOTAL: [u8; 3] = [225, 0, 170];
/// A mode's path (blue as the mean, its opacity its weight) and its own region.
pub const MODE: [u8; 3] = [60, 150, 255];
pub const MODE_REGION: [u8; 3] = [245, 120, 215];
/// The other pedestrians: faint grey.
pub const CROWD: [u8; 4] = [160, 160, 160, 110];
/// The scene's frame and its ticks.
pub const FRAME: [u8; 4] = [120, 120, 120, 160];
/// The calibration curve before and after recalibration, and the ideal diagonal.
pub const BEFORE: [u8; 3] = [240, 130, 30];
pub const AFTER: [u8; 3] = [80, 150, 255];
pub const IDEAL: [u8; 3] = [150, 150, 150];

/// The colour of each region kind, in the order of [`Region::ALL`].
pub const REGION_COLORS: [[u8; 3]; 4] = [ALEATORIC, EPISTEMIC, SENSING, TOTAL];

pub(super) fn color(c: [u8; 3]) -> Color {
    Color::from_rgb(c[0], c[1], c[2])
}

pub(super) fn rgba(c: [u8; 4]) -> Color {
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}
