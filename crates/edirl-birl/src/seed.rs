//! Seed derivation, re-exported from `edirl-core` (one table of streams for every crate).
pub use edirl_core::seed::*;
