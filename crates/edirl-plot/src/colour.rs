//! Scales and colours: the paper's min-max rounding ([`scale_min_max_rounded`], [`HeatScale`]), the heatmap
//! colour scale ([`heat_colour`]), the maze cell colours and the trajectory and series palettes.

use edirl_envs::maze::Cell;
use plotters::prelude::*;

/// How [`heatmap_png`](crate::heatmap_png) maps values to the colour scale `[0, 1]` of [`heat_colour`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeatScale {
    /// The paper's convention: min-max scale the values of the non-wall cells to `[0, 1]` and round to one
    /// decimal ([`scale_min_max_rounded`]); the cells show the scaled values.
    MinMaxRounded,
    /// A fixed range: `lo` maps to 0 and `hi` to 1 (values outside are clamped; `hi <= lo` maps everything to
    /// 0); the cells show the raw values with two decimals.
    Raw {
        /// The value drawn black.
        lo: f64,
        /// The value drawn white.
        hi: f64,
    },
}

/// The paper's scaling: min-max scale the finite `values[i]` with `mask[i]` true to `[0, 1]` and round to one
/// decimal. Entries that are masked out (or beyond `mask`'s length) or not finite come back as NaN; if all
/// considered values are equal they all become 0.0.
///
/// ```
/// let s = edirl_plot::scale_min_max_rounded(&[1.0, 2.0, 3.0, 9.0], &[true, true, true, false]);
/// assert_eq!(&s[..3], &[0.0, 0.5, 1.0]);
/// assert!(s[3].is_nan());
/// ```
pub fn scale_min_max_rounded(values: &[f64], mask: &[bool]) -> Vec<f64> {
    let used = |i: usize, v: f64| mask.get(i).copied().unwrap_or(false) && v.is_finite();
    let (lo, hi) = values
        .iter()
        .enumerate()
        .filter(|&(i, &v)| used(i, v))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (_, &v)| (lo.min(v), hi.max(v)));
    values
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            if !used(i, v) {
                f64::NAN
            } else if hi > lo {
                // Halving keeps hi - lo finite for extreme ranges; the clamp guards against rounding.
                (((v / 2.0 - lo / 2.0) / (hi / 2.0 - lo / 2.0)).clamp(0.0, 1.0) * 10.0).round() / 10.0
            } else {
                0.0
            }
        })
        .collect()
}

/// The heatmap colour of `x` in `[0, 1]` (clamped): piecewise linear black (0.0) -> red (0.5) -> white (1.0),
/// as in the paper's figures. NaN gives mid grey `(128, 128, 128)`.
///
/// ```
/// assert_eq!(edirl_plot::heat_colour(0.0), (0, 0, 0));
/// assert_eq!(edirl_plot::heat_colour(0.5), (255, 0, 0));
/// assert_eq!(edirl_plot::heat_colour(1.0), (255, 255, 255));
/// ```
pub fn heat_colour(x: f64) -> (u8, u8, u8) {
    if x.is_nan() {
        return (128, 128, 128);
    }
    let x = x.clamp(0.0, 1.0);
    if x <= 0.5 {
        ((510.0 * x).round() as u8, 0, 0)
    } else {
        let gb = (510.0 * (x - 0.5)).round() as u8;
        (255, gb, gb)
    }
}

/// Map `values` to `[0, 1]` (NaN for walls and non-finite values) under `scale`, over the non-wall cells.
pub(crate) fn scaled(values: &[f64], mask: &[bool], scale: HeatScale) -> Vec<f64> {
    match scale {
        HeatScale::MinMaxRounded => scale_min_max_rounded(values, mask),
        HeatScale::Raw { lo, hi } => values
            .iter()
            .zip(mask)
            .map(|(&v, &m)| {
                if !m || !v.is_finite() {
                    f64::NAN
                } else if hi > lo && hi.is_finite() && lo.is_finite() {
                    ((v / 2.0 - lo / 2.0) / (hi / 2.0 - lo / 2.0)).clamp(0.0, 1.0)
                } else {
                    0.0
                }
            })
            .collect(),
    }
}

pub(crate) const WALL: RGBColor = RGBColor(64, 64, 64);
pub(crate) const WALL_HATCH: RGBColor = RGBColor(110, 110, 110);
pub(crate) const OBSTACLE: RGBColor = RGBColor(150, 150, 150);
pub(crate) const GOAL: RGBColor = RGBColor(46, 160, 67);
pub(crate) const LAVA: RGBColor = RGBColor(232, 72, 28);
pub(crate) const FREE: RGBColor = RGBColor(255, 255, 255);
pub(crate) const GRID: RGBColor = RGBColor(190, 190, 190);
pub(crate) const START: RGBColor = RGBColor(20, 50, 160);
pub(crate) const NAN_GREY: RGBColor = RGBColor(128, 128, 128);
/// Trajectory and series colours (tab10-like, without green and red, which the maze uses).
pub(crate) const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(227, 119, 194),
    RGBColor(140, 86, 75),
    RGBColor(188, 189, 34),
    RGBColor(40, 40, 40),
];
/// Line-plot colours (tab10).
pub(crate) const SERIES_PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

pub(crate) fn cell_colour(c: Cell) -> RGBColor {
    match c {
        Cell::Free => FREE,
        Cell::Wall => WALL,
        Cell::Obstacle => OBSTACLE,
        Cell::Goal => GOAL,
        Cell::Lava => LAVA,
    }
}

/// Black or white, whichever reads better on `bg`.
pub(crate) fn contrast_text(bg: RGBColor) -> RGBColor {
    let lum = 0.299 * bg.0 as f64 + 0.587 * bg.1 as f64 + 0.114 * bg.2 as f64;
    if lum > 140.0 {
        BLACK
    } else {
        WHITE
    }
}
