//! A tiny progress-reporting hook, so library code can drive a progress bar without depending on one.

/// Receives increments of work done. Implementations must be cheap and thread-safe.
pub trait Progress: Sync {
    fn inc(&self, n: u64);
}

/// No progress reporting.
impl Progress for () {
    fn inc(&self, _n: u64) {}
}

impl<F: Fn(u64) + Sync> Progress for F {
    fn inc(&self, n: u64) {
        self(n)
    }
}
