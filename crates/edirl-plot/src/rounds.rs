//! The rounds figure ([`rounds_figure_png`], paper Figure 2): one row per round, chosen maze, posterior mean and
//! optional posterior sd.

use crate::colour::HeatScale;
use crate::error::PlotError;
use crate::grid::{bar_width, cell_px, PAD, TITLE_SIZE};
use crate::heatmap::draw_heatmap;
use crate::maze::draw_maze;
use crate::output::{check_len, check_maze, check_trajectories, input_err, write_png};
use crate::text::{text, text_width, title_fit, titled};
use edirl_envs::maze::{Cell, MazeLayout};
use plotters::prelude::*;
use plotters::style::text_anchor::HPos;
use std::path::Path;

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

/// Write a figure with one row per round to `path` (PNG), like the paper's Figure 2: the chosen maze with the
/// round's trajectories | the posterior-mean heatmap ([`HeatScale::MinMaxRounded`]) | the posterior-sd heatmap
/// ([`HeatScale::Raw`] from 0 to the largest finite sd of all panels; the column appears if any panel has an
/// sd, and is left blank in rows without one). Row labels come from [`RoundPanel::label`]; the columns are
/// headed "Chosen maze", "Estimated rewards" and "Posterior sd". No panels gives a figure with the title only.
/// Errors: as for [`maze_png`](crate::maze_png) and [`heatmap_png`](crate::heatmap_png), per panel.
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
