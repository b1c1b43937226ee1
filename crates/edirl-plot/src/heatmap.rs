//! The heatmap of one value per state on the maze grid, with its colour bar ([`heatmap_png`], paper Figure 1,
//! right of each pair).

use crate::colour::{contrast_text, heat_colour, scaled, HeatScale, NAN_GREY, WALL};
use crate::error::PlotError;
use crate::grid::{bar_width, cell_px, fill_cell, grid_lines, hatch_cell, Grid, PAD, TITLE_H, TITLE_SIZE};
use crate::output::{check_len, check_maze, draw_err, input_err, write_png, Area, Drawn};
use crate::text::{text, title_fit, titled};
use edirl_envs::maze::{Cell, MazeLayout};
use plotters::prelude::*;
use plotters::style::text_anchor::HPos;
use std::path::Path;

/// The grid of a heatmap in an area of `(aw, ah)` pixels, leaving room for the colour bar.
pub(crate) fn heatmap_grid((aw, ah): (u32, u32), maze: &MazeLayout, max_cell: u32) -> Grid {
    // Fit the grid next to a colour bar sized for the cell size we would get without it.
    let probe = Grid::fit((aw, ah), maze.width, maze.height, max_cell);
    Grid::fit((aw.saturating_sub(bar_width(probe.cell as u32)), ah), maze.width, maze.height, max_cell)
}

/// Draw the heatmap of `values` (checked) on `maze` with a colour bar to the right of the grid.
pub(crate) fn draw_heatmap(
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
pub(crate) fn tick_label(v: f64) -> String {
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
pub(crate) fn colour_bar(area: &Area, g: &Grid, lo: f64, hi: f64, font: f64) -> Drawn {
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
