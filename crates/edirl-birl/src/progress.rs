//! Progress reporting, re-exported from `edirl-core`.
pub use edirl_core::progress::*;
