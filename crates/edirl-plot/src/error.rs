//! [`PlotError`], the error of every figure function; each variant carries the output path.

use std::path::PathBuf;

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
