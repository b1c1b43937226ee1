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

/// The message of a caught panic (`std::panic::catch_unwind`, a joined thread): its `&str` or `String` payload,
/// or "(no message)".
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}
