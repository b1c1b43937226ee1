//! PNG figures for the maze experiments and for learning curves, drawn with `plotters` (bitmap backend, no system
//! fonts: text uses an embedded DejaVu Sans registered with `plotters`' `ab_glyph` font table).
//!
//! - [`maze_png`]: a maze with expert trajectories (paper Figure 1, left of each pair).
//! - [`heatmap_png`]: one value per state on the maze grid, e.g. a reward estimate (Figure 1, right of each pair),
//!   with the paper's convention [`HeatScale::MinMaxRounded`] and colour scale [`heat_colour`].
//! - [`rounds_figure_png`]: one row per round — chosen maze, posterior mean, optional posterior sd (Figure 2).
//! - [`line_plot_png`]: lines with markers and a mean ± se band, e.g. loss over rounds (Figure 4).
//!
//! Every function renders in memory and writes atomically (`edirl_mdp::io::write_atomic`), creates missing
//! parent folders, and returns a [`PlotError`] naming the path. Non-finite values are drawn grey (heatmaps) or
//! left out (line plots); they never cause a panic. Inconsistent inputs (a maze whose cell count is not
//! `width * height`, a value vector of the wrong length, a trajectory state outside the maze) are errors.

#![warn(missing_docs)]

use edirl_envs::maze::{Cell, MazeLayout};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Why a figure could not be written. Every variant carries the output path.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Creating the folder, writing the temporary file or renaming it failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The figure's path.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The inputs are inconsistent (wrong lengths, states outside the maze, an empty grid).
    #[error("{}: {message}", path.display())]
    Input {
        /// The figure's path.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// `plotters` reported an error while drawing or encoding.
    #[error("{}: drawing failed: {message}", path.display())]
    Draw {
        /// The figure's path.
        path: PathBuf,
        /// `plotters`' message.
        message: String,
    },
    /// The embedded font could not be registered with `plotters`.
    #[error("{}: the embedded font could not be registered", path.display())]
    Font {
        /// The figure's path.
        path: PathBuf,
    },
}

/// How [`heatmap_png`] maps values to the colour scale `[0, 1]` of [`heat_colour`].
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

/// One row of [`rounds_figure_png`]: the maze chosen in a round with the trajectories observed in it, and the
/// reward posterior after the round.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundPanel {
    /// Row label, e.g. `"round 1"`.
    pub label: String,
    /// The maze the expert demonstrated in.
    pub maze: MazeLayout,
    /// The expert's trajectories in that maze (state indices).
    pub trajectories: Vec<Vec<usize>>,
    /// Posterior mean reward per state of `maze` (drawn with [`HeatScale::MinMaxRounded`]).
    pub mean: Vec<f64>,
    /// Optional posterior standard deviation per state (drawn with [`HeatScale::Raw`] from 0 to the largest sd
    /// over all panels).
    pub sd: Option<Vec<f64>>,
}

/// One line of [`line_plot_png`]: points `(x[i], mean[i])` in the given order, with an optional band
/// `mean[i] ± se[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// x coordinates.
    pub x: Vec<f64>,
    /// y coordinates (same length as `x`).
    pub mean: Vec<f64>,
    /// Optional half-widths of the band (same length as `x`; the absolute value is used).
    pub se: Option<Vec<f64>>,
}

// ---------------------------------------------------------------------------------------------------------------
// Scaling and colours.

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
fn scaled(values: &[f64], mask: &[bool], scale: HeatScale) -> Vec<f64> {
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

const WALL: RGBColor = RGBColor(64, 64, 64);
const WALL_HATCH: RGBColor = RGBColor(110, 110, 110);
const OBSTACLE: RGBColor = RGBColor(150, 150, 150);
const GOAL: RGBColor = RGBColor(46, 160, 67);
const LAVA: RGBColor = RGBColor(232, 72, 28);
const FREE: RGBColor = RGBColor(255, 255, 255);
const GRID: RGBColor = RGBColor(190, 190, 190);
const START: RGBColor = RGBColor(20, 50, 160);
const NAN_GREY: RGBColor = RGBColor(128, 128, 128);
/// Trajectory and series colours (tab10-like, without green and red, which the maze uses).
const PALETTE: [RGBColor; 8] = [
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
const SERIES_PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

fn cell_colour(c: Cell) -> RGBColor {
    match c {
        Cell::Free => FREE,
        Cell::Wall => WALL,
        Cell::Obstacle => OBSTACLE,
        Cell::Goal => GOAL,
        Cell::Lava => LAVA,
    }
}

/// Black or white, whichever reads better on `bg`.
fn contrast_text(bg: RGBColor) -> RGBColor {
    let lum = 0.299 * bg.0 as f64 + 0.587 * bg.1 as f64 + 0.114 * bg.2 as f64;
    if lum > 140.0 {
        BLACK
    } else {
        WHITE
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Output plumbing.

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// Drawing code reports `plotters` errors as text; the public functions attach the path.
type Drawn = Result<(), String>;

const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static FONT_OK: OnceLock<bool> = OnceLock::new();

fn ensure_font() -> bool {
    *FONT_OK.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok())
}

fn draw_err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Encode an RGB buffer as PNG with the best compression. plotters' own encoder uses fast, light compression;
/// flat-colour figures are several times smaller this way (measured ~800 KB -> ~150 KB for a round figure).
fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, image::ImageError> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Best, FilterType::Adaptive).write_image(
        rgb,
        w,
        h,
        image::ColorType::Rgb8,
    )?;
    Ok(out)
}

/// Render `(w, h)` pixels with `draw` into memory, encode them as PNG and write the file with the project's
/// atomic writer (whose temporary files are named so that a later run removes any a killed process left).
fn write_png(path: &Path, (w, h): (u32, u32), draw: impl FnOnce(&Area) -> Drawn) -> Result<(), PlotError> {
    if !ensure_font() {
        return Err(PlotError::Font { path: path.to_path_buf() });
    }
    let size = (w.max(1), h.max(1));
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    let drawn = {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err).and_then(|_| draw(&root)).and_then(|_| root.present().map_err(draw_err))
    };
    let png = drawn
        .and_then(|_| encode_png(&rgb, size).map_err(|e| format!("encoding the PNG: {e}")))
        .map_err(|message| PlotError::Draw { path: path.to_path_buf(), message })?;
    edirl_mdp::io::write_atomic(path, &png)
        .map_err(|e| PlotError::Io { path: path.to_path_buf(), source: std::io::Error::other(e.message) })
}

fn input_err(path: &Path, message: String) -> PlotError {
    PlotError::Input { path: path.to_path_buf(), message }
}

fn check_maze(maze: &MazeLayout) -> Result<(), String> {
    if maze.width == 0 || maze.height == 0 {
        return Err(format!("the maze is empty ({}x{})", maze.width, maze.height));
    }
    if maze.cells.len() != maze.width * maze.height {
        return Err(format!("{} cells for a {}x{} maze", maze.cells.len(), maze.width, maze.height));
    }
    Ok(())
}

fn check_trajectories(maze: &MazeLayout, trajectories: &[Vec<usize>]) -> Result<(), String> {
    let n = maze.cells.len();
    for (k, t) in trajectories.iter().enumerate() {
        if let Some((i, s)) = t.iter().enumerate().find(|&(_, &s)| s >= n) {
            return Err(format!("trajectory {k}, step {i}: state {s} outside the {n}-state maze"));
        }
    }
    Ok(())
}

fn check_len(what: &str, got: usize, maze: &MazeLayout) -> Result<(), String> {
    if got != maze.cells.len() {
        return Err(format!("{got} {what} for a maze with {} states", maze.cells.len()));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------------------------
// Text.

/// Draw `s` with its horizontal anchor `h` at `x` and the middle of a digit/capital line at `y`.
///
/// `plotters`' `ab_glyph` path puts the baseline half a font size below the layout box's top, so `VPos::Center`
/// sits too high; anchor at the top and shift by the measured offset instead.
fn text(area: &Area, s: &str, (x, y): (i32, i32), size: f64, colour: RGBColor, h: HPos) -> Drawn {
    let style = TextStyle::from((FONT, size).into_font()).color(&colour).pos(Pos::new(h, VPos::Top));
    area.draw_text(s, &style, (x, y - (0.19 * size).round() as i32)).map_err(draw_err)
}

fn text_width(s: &str, size: f64) -> u32 {
    if !ensure_font() {
        return (s.chars().count() as f64 * size * 0.6) as u32;
    }
    (FONT, size).into_font().box_size(s).map(|(w, _)| w).unwrap_or((s.chars().count() as f64 * size * 0.6) as u32)
}

/// `width`, widened if needed so that `title` fits.
fn title_fit(width: u32, title: Option<&str>) -> u32 {
    title.map_or(width, |t| width.max(text_width(t, TITLE_SIZE) + 2 * PAD))
}

/// Split off a title strip of `height` pixels at the top and draw `title` centred in it.
fn titled<'a>(area: &Area<'a>, title: Option<&str>, height: u32, size: f64) -> Result<Area<'a>, String> {
    match title {
        Some(t) if !t.is_empty() => {
            let (top, rest) = area.split_vertically(height);
            let (w, h) = top.dim_in_pixel();
            text(&top, t, (w as i32 / 2, h as i32 / 2), size, BLACK, HPos::Center)?;
            Ok(rest)
        }
        _ => Ok(area.clone()),
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Grid geometry.

/// Cell size used by the standalone figures: 48 px, smaller for grids with more than 40 cells on a side.
fn cell_px(maze: &MazeLayout) -> u32 {
    let n = maze.width.max(maze.height).max(1) as u32;
    if n <= 40 {
        48
    } else {
        (1920 / n).max(4)
    }
}

const PAD: u32 = 8;
const TITLE_H: u32 = 34;
const TITLE_SIZE: f64 = 20.0;

/// Width of the colour bar strip (bar, ticks and labels) next to a heatmap grid with cells of `cell` px.
fn bar_width(cell: u32) -> u32 {
    (cell as f64 * 1.4).round().max(40.0) as u32
}

/// A maze grid placed in a drawing area: top-left corner, square cell size in pixels and grid size.
#[derive(Debug, Clone, Copy)]
struct Grid {
    x0: i32,
    y0: i32,
    cell: i32,
    w: usize,
    h: usize,
}

impl Grid {
    /// The largest grid (cells at most `max_cell`) fitting into `(aw, ah)` minus `PAD` all round, centred.
    fn fit((aw, ah): (u32, u32), w: usize, h: usize, max_cell: u32) -> Grid {
        let (aw, ah) = (aw.saturating_sub(2 * PAD), ah.saturating_sub(2 * PAD));
        let cell = (aw / w.max(1) as u32).min(ah / h.max(1) as u32).clamp(1, max_cell.max(1)) as i32;
        let x0 = PAD as i32 + (aw as i32 - cell * w as i32).max(0) / 2;
        let y0 = PAD as i32 + (ah as i32 - cell * h as i32).max(0) / 2;
        Grid { x0, y0, cell, w, h }
    }

    fn corner(&self, s: usize) -> (i32, i32) {
        (self.x0 + (s % self.w) as i32 * self.cell, self.y0 + (s / self.w) as i32 * self.cell)
    }

    fn centre(&self, s: usize) -> (i32, i32) {
        let (x, y) = self.corner(s);
        (x + self.cell / 2, y + self.cell / 2)
    }

    fn right(&self) -> i32 {
        self.x0 + self.cell * self.w as i32
    }

    fn bottom(&self) -> i32 {
        self.y0 + self.cell * self.h as i32
    }
}

fn fill_cell(area: &Area, g: &Grid, s: usize, colour: RGBColor) -> Drawn {
    let (x, y) = g.corner(s);
    area.draw(&Rectangle::new([(x, y), (x + g.cell, y + g.cell)], colour.filled())).map_err(draw_err)
}

fn hatch_cell(area: &Area, g: &Grid, s: usize) -> Drawn {
    let (x, y) = g.corner(s);
    let c = g.cell;
    let step = (c / 5).max(3);
    let style = WALL_HATCH.stroke_width(1);
    let mut t = step;
    while t < 2 * c {
        // The diagonal x' + y' = t inside the cell.
        let (a, b) = if t <= c { ((x + t, y), (x, y + t)) } else { ((x + c, y + t - c), (x + t - c, y + c)) };
        area.draw(&PathElement::new(vec![a, b], style)).map_err(draw_err)?;
        t += step;
    }
    Ok(())
}

fn grid_lines(area: &Area, g: &Grid) -> Drawn {
    let style = GRID.stroke_width(1);
    for i in 0..=g.w as i32 {
        let x = g.x0 + i * g.cell;
        area.draw(&PathElement::new(vec![(x, g.y0), (x, g.bottom())], style)).map_err(draw_err)?;
    }
    for j in 0..=g.h as i32 {
        let y = g.y0 + j * g.cell;
        area.draw(&PathElement::new(vec![(g.x0, y), (g.right(), y)], style)).map_err(draw_err)?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------------------------
// Maze with trajectories.

/// Draw `maze` with `trajectories` into `area` (inputs already checked); returns the grid used.
fn draw_maze(area: &Area, maze: &MazeLayout, trajectories: &[Vec<usize>], max_cell: u32) -> Result<Grid, String> {
    let g = Grid::fit(area.dim_in_pixel(), maze.width, maze.height, max_cell);
    for (s, &c) in maze.cells.iter().enumerate() {
        fill_cell(area, &g, s, cell_colour(c))?;
    }
    grid_lines(area, &g)?;
    let (sx, sy) = maze.start;
    if sx < maze.width && sy < maze.height {
        let (cx, cy) = g.centre(sy * maze.width + sx);
        let r = (g.cell as f64 * 0.3) as i32;
        area.draw(&Circle::new((cx, cy), r, START.stroke_width((g.cell / 20).max(1) as u32))).map_err(draw_err)?;
    }
    draw_trajectories(area, &g, trajectories)?;
    // The "S" goes in the start cell's top-left corner, after the trajectories so that they do not hide it.
    if sx < maze.width && sy < maze.height && g.cell >= 14 {
        let (x, y) = g.corner(sy * maze.width + sx);
        let size = g.cell as f64 * 0.3;
        text(area, "S", (x + 3, y + 3 + (size * 0.32).round() as i32), size, START, HPos::Left)?;
    }
    Ok(g)
}

fn draw_trajectories(area: &Area, g: &Grid, trajectories: &[Vec<usize>]) -> Drawn {
    let n = trajectories.len();
    let cell = g.cell as f64;
    // Offsets along the diagonal keep parallel horizontal and vertical runs apart; at most a third of a cell.
    let step = if n > 1 { (cell * 0.12).min(cell * 0.6 / (n - 1) as f64) } else { 0.0 };
    let width = (cell / 16.0).round().max(1.0) as u32;
    for (k, t) in trajectories.iter().enumerate() {
        let colour = PALETTE[k % PALETTE.len()];
        let off = ((k as f64 - (n as f64 - 1.0) / 2.0) * step).round() as i32;
        let mut pts: Vec<(i32, i32)> = Vec::with_capacity(t.len());
        for &s in t {
            let (x, y) = g.centre(s);
            let p = (x + off, y + off);
            if pts.last() != Some(&p) {
                pts.push(p);
            }
        }
        let Some(&first) = pts.first() else { continue };
        let dot = (cell * 0.09).round().max(2.0) as i32;
        area.draw(&Circle::new(first, dot, colour.filled())).map_err(draw_err)?;
        if pts.len() == 1 {
            area.draw(&Circle::new(first, dot * 2, colour.stroke_width(width))).map_err(draw_err)?;
            continue;
        }
        area.draw(&PathElement::new(pts.clone(), colour.stroke_width(width))).map_err(draw_err)?;
        // Arrow head at the end, along the last segment.
        let (b, a) = (pts[pts.len() - 1], pts[pts.len() - 2]);
        let (dx, dy) = ((b.0 - a.0) as f64, (b.1 - a.1) as f64);
        let len = (dx * dx + dy * dy).sqrt().max(1e-9);
        let (ux, uy) = (dx / len, dy / len);
        let head = cell * 0.28;
        let tip = (b.0 as f64 + ux * head * 0.4, b.1 as f64 + uy * head * 0.4);
        let base = (tip.0 - ux * head, tip.1 - uy * head);
        let side = (-uy * head * 0.5, ux * head * 0.5);
        let tri = vec![
            (tip.0.round() as i32, tip.1.round() as i32),
            ((base.0 + side.0).round() as i32, (base.1 + side.1).round() as i32),
            ((base.0 - side.0).round() as i32, (base.1 - side.1).round() as i32),
        ];
        area.draw(&Polygon::new(tri, colour.filled())).map_err(draw_err)?;
    }
    Ok(())
}

/// Write a picture of `maze` with `trajectories` to `path` (PNG).
///
/// Cells are ~48 px squares (smaller for grids beyond 40 cells): walls dark grey, obstacles mid grey, goals
/// green, lava orange-red, free cells white, thin grid lines; the start has a blue ring with an "S". Each
/// trajectory (state indices; consecutive repeats are merged) is a coloured polyline through the cell centres,
/// shifted diagonally by a small per-trajectory offset so overlapping paths stay visible, with a dot at its
/// start and an arrow head at its end (a ring for a trajectory that never moves). Empty trajectories are skipped.
/// Errors: an inconsistent maze or a state index outside the maze.
pub fn maze_png(
    path: &Path,
    maze: &MazeLayout,
    trajectories: &[Vec<usize>],
    title: Option<&str>,
) -> Result<(), PlotError> {
    check_maze(maze).and_then(|_| check_trajectories(maze, trajectories)).map_err(|m| input_err(path, m))?;
    let cell = cell_px(maze);
    let th = if title.is_some_and(|t| !t.is_empty()) { TITLE_H } else { 0 };
    let size = (title_fit(maze.width as u32 * cell + 2 * PAD, title), maze.height as u32 * cell + 2 * PAD + th);
    write_png(path, size, |root| {
        let area = titled(root, title, th, TITLE_SIZE)?;
        draw_maze(&area, maze, trajectories, cell).map(|_| ())
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Heatmap.

/// The grid of a heatmap in an area of `(aw, ah)` pixels, leaving room for the colour bar.
fn heatmap_grid((aw, ah): (u32, u32), maze: &MazeLayout, max_cell: u32) -> Grid {
    // Fit the grid next to a colour bar sized for the cell size we would get without it.
    let probe = Grid::fit((aw, ah), maze.width, maze.height, max_cell);
    Grid::fit((aw.saturating_sub(bar_width(probe.cell as u32)), ah), maze.width, maze.height, max_cell)
}

/// Draw the heatmap of `values` (checked) on `maze` with a colour bar to the right of the grid.
fn draw_heatmap(
    area: &Area,
    maze: &MazeLayout,
    values: &[f64],
    scale: HeatScale,
    max_cell: u32,
) -> Result<Grid, String> {
    let g = heatmap_grid(area.dim_in_pixel(), maze, max_cell);
    let mask: Vec<bool> = maze.cells.iter().map(|&c| c != Cell::Wall).collect();
    let x = scaled(values, &mask, scale);
    let font = (g.cell as f64 * 0.34).max(6.0);
    for (s, &c) in maze.cells.iter().enumerate() {
        if c == Cell::Wall {
            fill_cell(area, &g, s, WALL)?;
            hatch_cell(area, &g, s)?;
            continue;
        }
        let v = x[s];
        let bg = if v.is_nan() {
            NAN_GREY
        } else {
            let (r, gg, b) = heat_colour(v);
            RGBColor(r, gg, b)
        };
        fill_cell(area, &g, s, bg)?;
        let label = match scale {
            _ if v.is_nan() => "nan".to_string(),
            HeatScale::MinMaxRounded => format!("{v:.1}"),
            HeatScale::Raw { .. } => format!("{:.2}", values[s]),
        };
        if g.cell >= 14 {
            // Drawn twice, one pixel apart: a faux bold that keeps the decimal point legible.
            let (cx, cy) = g.centre(s);
            for dx in [0, 1] {
                text(area, &label, (cx + dx, cy), font, contrast_text(bg), HPos::Center)?;
            }
        }
    }
    grid_lines(area, &g)?;
    let (lo, hi) = match scale {
        HeatScale::MinMaxRounded => (0.0, 1.0),
        HeatScale::Raw { lo, hi } => (lo, hi),
    };
    colour_bar(area, &g, lo, hi, font)?;
    Ok(g)
}

/// A colour-bar tick label: two decimals with one trailing zero dropped (`0.0`, `0.5`, `0.29`), no decimals
/// from 100 on.
fn tick_label(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    if v.abs() >= 100.0 {
        return format!("{v:.0}");
    }
    let mut s = format!("{v:.2}");
    if s.ends_with('0') {
        s.pop();
    }
    s
}

/// A vertical colour bar (1.0 at the top) right of the grid, with three tick labels.
fn colour_bar(area: &Area, g: &Grid, lo: f64, hi: f64, font: f64) -> Drawn {
    let bw = (g.cell / 3).max(6);
    let x0 = g.right() + (g.cell / 4).max(4);
    let (y0, y1) = (g.y0, g.bottom());
    let n = (y1 - y0).max(1);
    for i in 0..n {
        let t = 1.0 - (i as f64 + 0.5) / n as f64;
        let (r, gg, b) = heat_colour(t);
        let y = y0 + i;
        area.draw(&Rectangle::new([(x0, y), (x0 + bw, y + 1)], RGBColor(r, gg, b).filled())).map_err(draw_err)?;
    }
    area.draw(&Rectangle::new([(x0, y0), (x0 + bw, y1)], BLACK.stroke_width(1))).map_err(draw_err)?;
    let ticks = [(y0, hi), ((y0 + y1) / 2, 0.5 * (lo + hi)), (y1, lo)];
    for (y, v) in ticks {
        area.draw(&PathElement::new(vec![(x0 + bw, y), (x0 + bw + 4, y)], BLACK.stroke_width(1))).map_err(draw_err)?;
        text(area, &tick_label(v), (x0 + bw + 6, y), font * 0.9, BLACK, HPos::Left)?;
    }
    Ok(())
}

/// Write a heatmap of one value per state of `maze` to `path` (PNG).
///
/// `values[s]` belongs to state `s` (row-major, `y * width + x`). Non-wall cells are coloured with
/// [`heat_colour`] of the value under `scale` and show a number (one decimal for [`HeatScale::MinMaxRounded`],
/// the raw value with two decimals for [`HeatScale::Raw`]) in black or white for contrast; walls are dark grey
/// and hatched, without numbers; non-finite values are mid grey and read "nan". A colour bar sits to the right.
/// Errors: an inconsistent maze, or `values.len()` differing from the number of states.
pub fn heatmap_png(
    path: &Path,
    maze: &MazeLayout,
    values: &[f64],
    title: Option<&str>,
    scale: HeatScale,
) -> Result<(), PlotError> {
    check_maze(maze).and_then(|_| check_len("values", values.len(), maze)).map_err(|m| input_err(path, m))?;
    let cell = cell_px(maze);
    let th = if title.is_some_and(|t| !t.is_empty()) { TITLE_H } else { 0 };
    let size = (
        title_fit(maze.width as u32 * cell + 2 * PAD + bar_width(cell), title),
        maze.height as u32 * cell + 2 * PAD + th,
    );
    write_png(path, size, |root| {
        let area = titled(root, title, th, TITLE_SIZE)?;
        draw_heatmap(&area, maze, values, scale, cell).map(|_| ())
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Rounds figure.

/// Write a figure with one row per round to `path` (PNG), like the paper's Figure 2: the chosen maze with the
/// round's trajectories | the posterior-mean heatmap ([`HeatScale::MinMaxRounded`]) | the posterior-sd heatmap
/// ([`HeatScale::Raw`] from 0 to the largest finite sd of all panels; the column appears if any panel has an
/// sd, and is left blank in rows without one). Row labels come from [`RoundPanel::label`]; the columns are
/// headed "Chosen maze", "Estimated rewards" and "Posterior sd". No panels gives a figure with the title only.
/// Errors: as for [`maze_png`] and [`heatmap_png`], per panel.
pub fn rounds_figure_png(path: &Path, title: &str, panels: &[RoundPanel]) -> Result<(), PlotError> {
    for (i, p) in panels.iter().enumerate() {
        check_maze(&p.maze)
            .and_then(|_| check_trajectories(&p.maze, &p.trajectories))
            .and_then(|_| check_len("mean values", p.mean.len(), &p.maze))
            .and_then(|_| p.sd.as_ref().map_or(Ok(()), |sd| check_len("sd values", sd.len(), &p.maze)))
            .map_err(|m| input_err(path, format!("panel {} ({}): {m}", i + 1, p.label)))?;
    }
    let with_sd = panels.iter().any(|p| p.sd.is_some());
    let max_sd = panels
        .iter()
        .filter_map(|p| p.sd.as_ref().map(|sd| (p, sd)))
        .flat_map(|(p, sd)| sd.iter().zip(&p.maze.cells).filter(|(_, &c)| c != Cell::Wall).map(|(&v, _)| v))
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let sd_scale = HeatScale::Raw { lo: 0.0, hi: if max_sd > 0.0 { max_sd } else { 1.0 } };

    let cell = panels.iter().map(|p| cell_px(&p.maze)).min().unwrap_or(48);
    let gw = panels.iter().map(|p| p.maze.width).max().unwrap_or(0) as u32;
    let gh = panels.iter().map(|p| p.maze.height).max().unwrap_or(0) as u32;
    let col_w = gw * cell + 2 * PAD + bar_width(cell);
    let row_h = gh * cell + 2 * PAD;
    let cols: u32 = if with_sd { 3 } else { 2 };
    let label_size = 16.0;
    let label_w = panels.iter().map(|p| text_width(&p.label, label_size)).max().unwrap_or(0).clamp(20, 300) + 16;
    let header_h = if panels.is_empty() { 0 } else { 28 };
    let title_h = 40;
    let width = title_fit(label_w + cols * col_w, Some(title));
    let height = title_h + header_h + panels.len() as u32 * row_h;

    write_png(path, (width, height), |root| {
        let body = titled(root, Some(title), title_h, TITLE_SIZE)?;
        if panels.is_empty() {
            return Ok(());
        }
        let (labels, grid) = body.split_horizontally(label_w);
        let grid = grid.shrink((0, 0), (cols * col_w, header_h + panels.len() as u32 * row_h));
        let (header, cells) = grid.split_vertically(header_h);
        let headers = ["Chosen maze", "Estimated rewards", "Posterior sd"];
        for (h, name) in header.split_evenly((1, cols as usize)).iter().zip(headers) {
            let (w, hh) = h.dim_in_pixel();
            text(h, name, (w as i32 / 2, hh as i32 / 2), label_size, BLACK, HPos::Center)?;
        }
        let labels = labels.split_vertically(header_h).1;
        for (l, p) in labels.split_evenly((panels.len(), 1)).iter().zip(panels) {
            let (w, h) = l.dim_in_pixel();
            text(l, &p.label, (w as i32 - 8, h as i32 / 2), label_size, BLACK, HPos::Right)?;
        }
        let areas = cells.split_evenly((panels.len(), cols as usize));
        for (row, p) in areas.chunks(cols as usize).zip(panels) {
            draw_maze(&row[0], &p.maze, &p.trajectories, cell)?;
            draw_heatmap(&row[1], &p.maze, &p.mean, HeatScale::MinMaxRounded, cell)?;
            if let (Some(sd), Some(a)) = (&p.sd, row.get(2)) {
                draw_heatmap(a, &p.maze, sd, sd_scale, cell)?;
            }
        }
        Ok(())
    })
}

// ---------------------------------------------------------------------------------------------------------------
// Line plot.

/// A padded axis range over the finite values of `it`; `(0, 1)` when there are none.
fn axis_range(it: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        it.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 && span.is_finite() { span * 0.06 } else { (lo.abs() * 0.1).max(0.5) };
    let (a, b) = (lo - pad, hi + pad);
    if a.is_finite() && b.is_finite() && b > a {
        (a, b)
    } else {
        (lo.max(-f64::MAX / 4.0) - 1.0, hi.min(f64::MAX / 4.0) + 1.0)
    }
}

/// Runs of consecutive indices where `ok(i)` holds.
fn runs(n: usize, ok: impl Fn(usize) -> bool) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = None;
    for i in 0..=n {
        match (i < n && ok(i), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push(s..i);
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// Series longer than this are drawn without point markers.
const MAX_MARKED_POINTS: usize = 60;

/// Axis tick text: integers without a trailing `.0`, large values as `250k` / `1.5M`, others with up to 3
/// significant decimals.
pub fn axis_tick_label(v: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let a = v.abs();
    if a >= 1e6 {
        format!("{}M", trim(format!("{:.2}", v / 1e6)))
    } else if a >= 1e4 {
        format!("{}k", trim(format!("{:.1}", v / 1e3)))
    } else if v == v.round() {
        format!("{v:.0}")
    } else if a >= 1.0 {
        trim(format!("{v:.2}"))
    } else {
        trim(format!("{v:.3}"))
    }
}

/// Write a line plot of `series` to `path` (PNG, 800x500 px).
///
/// Each series is a line (with circle markers if it has at most 60 points) through its points in the given order, a translucent band
/// `mean ± |se|` when `se` is given, and a legend entry. Points with a non-finite x or mean break the line (and
/// the band, as do non-finite se). Axis ranges cover all finite points and band edges with a small margin; a
/// single point or a constant series gets a range around its value; no finite data gives `[0, 1]`.
/// Errors: `mean` or `se` lengths differing from `x`'s.
pub fn line_plot_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    for s in series {
        if s.mean.len() != s.x.len() || s.se.as_ref().is_some_and(|se| se.len() != s.x.len()) {
            return Err(input_err(
                path,
                format!(
                    "series {:?}: {} x values, {} means, {} se values",
                    s.name,
                    s.x.len(),
                    s.mean.len(),
                    s.se.as_ref().map_or("no".to_string(), |se| se.len().to_string())
                ),
            ));
        }
    }
    let xr = axis_range(series.iter().flat_map(|s| s.x.iter().copied()));
    let yr = axis_range(series.iter().flat_map(|s| {
        (0..s.x.len()).filter(|&i| s.x[i].is_finite()).flat_map(move |i| {
            let m = s.mean[i];
            let e = s.se.as_ref().map_or(0.0, |se| if se[i].is_finite() { se[i].abs() } else { 0.0 });
            [m - e, m + e]
        })
    }));
    write_png(path, (800, 500), |root| {
        let area = root.margin(6, 6, 6, 14);
        let mut chart = ChartBuilder::on(&area)
            .caption(title, (FONT, TITLE_SIZE))
            .margin(10)
            .x_label_area_size(48)
            .y_label_area_size(68)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .x_label_formatter(&|v| axis_tick_label(*v))
            .y_label_formatter(&|v| axis_tick_label(*v))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()
            .map_err(draw_err)?;
        for (k, s) in series.iter().enumerate() {
            let colour = SERIES_PALETTE[k % SERIES_PALETTE.len()];
            let ok = |i: usize| s.x[i].is_finite() && s.mean[i].is_finite();
            if let Some(se) = &s.se {
                for r in runs(s.x.len(), |i| ok(i) && se[i].is_finite()) {
                    if r.len() == 1 {
                        // A band needs two points; show a lone point's se as an error bar.
                        let (x, m, e) = (s.x[r.start], s.mean[r.start], se[r.start].abs());
                        let bar = PathElement::new(vec![(x, m - e), (x, m + e)], colour.mix(0.5).stroke_width(3));
                        chart.draw_series(std::iter::once(bar)).map_err(draw_err)?;
                        continue;
                    }
                    let upper = r.clone().map(|i| (s.x[i], s.mean[i] + se[i].abs()));
                    let lower = r.clone().rev().map(|i| (s.x[i], s.mean[i] - se[i].abs()));
                    let poly: Vec<(f64, f64)> = upper.chain(lower).collect();
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, colour.mix(0.2).filled())))
                        .map_err(draw_err)?;
                }
            }
            for r in runs(s.x.len(), ok) {
                let pts: Vec<(f64, f64)> = r.map(|i| (s.x[i], s.mean[i])).collect();
                chart.draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2))).map_err(draw_err)?;
                // Markers help on a few points and only clutter a dense curve.
                if s.x.len() <= MAX_MARKED_POINTS {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, colour.filled()))).map_err(draw_err)?;
                }
            }
            // A legend entry even for a series without finite points.
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(draw_err)?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (20, 0)], colour.stroke_width(2))
                        + Circle::new((10, 0), 4, colour.filled())
                });
        }
        if !series.is_empty() {
            // Keep the legend off the curves' ends: bottom right when they end in the upper half (learning curves).
            let last = series.iter().filter_map(|s| s.mean.iter().rev().find(|m| m.is_finite()).copied());
            let (n, sum) = last.fold((0, 0.0), |(n, t), m| (n + 1, t + m));
            let high = n > 0 && sum / n as f64 > 0.5 * (yr.0 + yr.1);
            chart
                .configure_series_labels()
                .position(if high { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight })
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()
                .map_err(draw_err)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests;
