//! Figures (being written).
pub use plotters;
