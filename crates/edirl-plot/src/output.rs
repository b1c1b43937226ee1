//! Output plumbing shared by every figure: the drawing-area and result types, the embedded font, PNG encoding,
//! the atomic write ([`write_png`]) and the checks of inputs common to the maze figures.

use crate::error::PlotError;
use edirl_envs::maze::MazeLayout;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// Drawing code reports `plotters` errors as text; the public functions attach the path.
pub(crate) type Drawn = Result<(), String>;

pub(crate) const FONT: &str = "sans-serif";
pub(crate) static FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
pub(crate) static FONT_OK: OnceLock<bool> = OnceLock::new();

pub(crate) fn ensure_font() -> bool {
    *FONT_OK.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok())
}

pub(crate) fn draw_err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// Encode an RGB buffer as PNG with the best compression. plotters' own encoder uses fast, light compression;
/// flat-colour figures are several times smaller this way (measured ~800 KB -> ~150 KB for a round figure).
pub(crate) fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, image::ImageError> {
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
pub(crate) fn write_png(path: &Path, (w, h): (u32, u32), draw: impl FnOnce(&Area) -> Drawn) -> Result<(), PlotError> {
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

pub(crate) fn input_err(path: &Path, message: String) -> PlotError {
    PlotError::Input { path: path.to_path_buf(), message }
}

pub(crate) fn check_maze(maze: &MazeLayout) -> Result<(), String> {
    if maze.width == 0 || maze.height == 0 {
        return Err(format!("the maze is empty ({}x{})", maze.width, maze.height));
    }
    if maze.cells.len() != maze.width * maze.height {
        return Err(format!("{} cells for a {}x{} maze", maze.cells.len(), maze.width, maze.height));
    }
    Ok(())
}

pub(crate) fn check_trajectories(maze: &MazeLayout, trajectories: &[Vec<usize>]) -> Result<(), String> {
    let n = maze.cells.len();
    for (k, t) in trajectories.iter().enumerate() {
        if let Some((i, s)) = t.iter().enumerate().find(|&(_, &s)| s >= n) {
            return Err(format!("trajectory {k}, step {i}: state {s} outside the {n}-state maze"));
        }
    }
    Ok(())
}

pub(crate) fn check_len(what: &str, got: usize, maze: &MazeLayout) -> Result<(), String> {
    if got != maze.cells.len() {
        return Err(format!("{got} {what} for a maze with {} states", maze.cells.len()));
    }
    Ok(())
}
