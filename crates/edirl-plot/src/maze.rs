//! The maze picture with expert trajectories ([`maze_png`], paper Figure 1, left of each pair).

use crate::colour::{cell_colour, PALETTE, START};
use crate::error::PlotError;
use crate::grid::{cell_px, fill_cell, grid_lines, Grid, PAD, TITLE_H, TITLE_SIZE};
use crate::output::{check_maze, check_trajectories, draw_err, input_err, write_png, Area, Drawn};
use crate::text::{text, title_fit, titled};
use edirl_envs::maze::MazeLayout;
use plotters::prelude::*;
use plotters::style::text_anchor::HPos;
use std::path::Path;

/// Draw `maze` with `trajectories` into `area` (inputs already checked); returns the grid used.
pub(crate) fn draw_maze(
    area: &Area,
    maze: &MazeLayout,
    trajectories: &[Vec<usize>],
    max_cell: u32,
) -> Result<Grid, String> {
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

pub(crate) fn draw_trajectories(area: &Area, g: &Grid, trajectories: &[Vec<usize>]) -> Drawn {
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
