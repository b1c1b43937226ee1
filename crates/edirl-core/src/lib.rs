//! What every edirl crate shares and no domain owns: the Algorithm-1 [`engine`] (rounds, random streams,
//! resume, observers over a reward learner and a designer), seed derivation, progress hooks, file helpers with
//! one-line errors and atomic writes, summary statistics, and cooperative [`interrupt`]ion of long runs. It
//! depends on no tabular or continuous code, so both sides (ED-BIRL in `edirl-design`, ED-AIRL in `edirl-airl`)
//! build on it.

pub mod engine;
pub mod files;
pub mod interrupt;
pub mod progress;
pub mod seed;
pub mod stats;

pub use engine::{Design, Designer, Engine, EngineError, Expert, Learner, Proposal, Round, Schedule, Stream};
pub use progress::Progress;
