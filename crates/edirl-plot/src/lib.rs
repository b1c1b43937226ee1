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

mod colour;
mod error;
mod grid;
mod heatmap;
mod lines;
mod maze;
mod output;
mod rounds;
mod text;

pub use colour::{heat_colour, scale_min_max_rounded, HeatScale};
pub use error::PlotError;
pub use heatmap::heatmap_png;
pub use lines::{axis_tick_label, line_plot_png, Series};
pub use maze::maze_png;
pub use rounds::{rounds_figure_png, RoundPanel};

// What `tests.rs` (`use super::*`) reaches besides the public API.
#[cfg(test)]
use {
    colour::PALETTE,
    edirl_envs::maze::Cell,
    grid::{bar_width, Grid, PAD, TITLE_H},
    heatmap::heatmap_grid,
    lines::axis_range,
    std::path::Path,
};

#[cfg(test)]
mod tests;
