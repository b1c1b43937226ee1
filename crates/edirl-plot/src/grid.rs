//! Grid geometry shared by the maze figures: cell sizes, paddings, the placement of a maze grid ([`Grid`]) and
//! the drawing of cells and grid lines.

use crate::colour::{GRID, WALL_HATCH};
use crate::output::{draw_err, Area, Drawn};
use edirl_envs::maze::MazeLayout;
use plotters::prelude::*;

/// Cell size used by the standalone figures: 48 px, smaller for grids with more than 40 cells on a side.
pub(crate) fn cell_px(maze: &MazeLayout) -> u32 {
    let n = maze.width.max(maze.height).max(1) as u32;
    if n <= 40 {
        48
    } else {
        (1920 / n).max(4)
    }
}

pub(crate) const PAD: u32 = 8;
pub(crate) const TITLE_H: u32 = 34;
pub(crate) const TITLE_SIZE: f64 = 20.0;

/// Width of the colour bar strip (bar, ticks and labels) next to a heatmap grid with cells of `cell` px.
pub(crate) fn bar_width(cell: u32) -> u32 {
    (cell as f64 * 1.4).round().max(40.0) as u32
}

/// A maze grid placed in a drawing area: top-left corner, square cell size in pixels and grid size.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Grid {
    pub(crate) x0: i32,
    pub(crate) y0: i32,
    pub(crate) cell: i32,
    pub(crate) w: usize,
    pub(crate) h: usize,
}

impl Grid {
    /// The largest grid (cells at most `max_cell`) fitting into `(aw, ah)` minus `PAD` all round, centred.
    pub(crate) fn fit((aw, ah): (u32, u32), w: usize, h: usize, max_cell: u32) -> Grid {
        let (aw, ah) = (aw.saturating_sub(2 * PAD), ah.saturating_sub(2 * PAD));
        let cell = (aw / w.max(1) as u32).min(ah / h.max(1) as u32).clamp(1, max_cell.max(1)) as i32;
        let x0 = PAD as i32 + (aw as i32 - cell * w as i32).max(0) / 2;
        let y0 = PAD as i32 + (ah as i32 - cell * h as i32).max(0) / 2;
        Grid { x0, y0, cell, w, h }
    }

    pub(crate) fn corner(&self, s: usize) -> (i32, i32) {
        (self.x0 + (s % self.w) as i32 * self.cell, self.y0 + (s / self.w) as i32 * self.cell)
    }

    pub(crate) fn centre(&self, s: usize) -> (i32, i32) {
        let (x, y) = self.corner(s);
        (x + self.cell / 2, y + self.cell / 2)
    }

    pub(crate) fn right(&self) -> i32 {
        self.x0 + self.cell * self.w as i32
    }

    pub(crate) fn bottom(&self) -> i32 {
        self.y0 + self.cell * self.h as i32
    }
}

pub(crate) fn fill_cell(area: &Area, g: &Grid, s: usize, colour: RGBColor) -> Drawn {
    let (x, y) = g.corner(s);
    area.draw(&Rectangle::new([(x, y), (x + g.cell, y + g.cell)], colour.filled())).map_err(draw_err)
}

pub(crate) fn hatch_cell(area: &Area, g: &Grid, s: usize) -> Drawn {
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

pub(crate) fn grid_lines(area: &Area, g: &Grid) -> Drawn {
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
