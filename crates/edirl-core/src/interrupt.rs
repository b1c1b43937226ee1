//! Cooperative interruption of long runs: a process-wide flag that long loops poll between steps (MCMC steps,
//! PPO and AIRL iterations, units of work, rounds), so that a request to stop takes effect within one step and
//! nothing is left half-written.
//!
//! The Python bindings raise it when the interpreter receives Ctrl-C (`KeyboardInterrupt`) during a long call,
//! wait for the call to return, clear it and raise `KeyboardInterrupt`. The command line does not use it: there
//! SIGINT ends the process, which the crash-safe unit store and the atomic writes already tolerate. One flag for
//! the whole process on purpose: Ctrl-C is process-wide, and a flag needs no plumbing through every signature.
//! Code that polls returns [`Interrupted`] (or an error carrying [`MESSAGE`]) and must not record the cut-short
//! work as a result.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// The message of an interrupted run's error.
pub const MESSAGE: &str = "interrupted";

/// Ask every polling loop of the process to stop.
pub fn request() {
    REQUESTED.store(true, Ordering::SeqCst);
}

/// Forget an earlier request (before a new run starts).
pub fn clear() {
    REQUESTED.store(false, Ordering::SeqCst);
}

/// Whether a stop has been requested (a relaxed load: cheap enough to poll every step).
pub fn requested() -> bool {
    REQUESTED.load(Ordering::Relaxed)
}

/// A stop was requested.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

/// `Err(Interrupted)` once a stop has been requested.
pub fn check() -> Result<(), Interrupted> {
    if requested() {
        Err(Interrupted)
    } else {
        Ok(())
    }
}

/// [`check`] with the error as a `String` ([`MESSAGE`]), for code whose errors are strings.
pub fn check_str() -> Result<(), String> {
    check().map_err(|_| MESSAGE.to_string())
}
