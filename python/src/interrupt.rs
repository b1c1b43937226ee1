//! Long calls that Ctrl-C stops. The work runs on a scoped thread while the calling thread waits with the GIL
//! released and checks Python's signals every [`POLL`]; on `KeyboardInterrupt` it raises
//! [`edirl_core::interrupt`]'s flag, which the long loops poll (MCMC steps, PPO and AIRL iterations, units of
//! work, rounds), waits for the work to stop, and raises the `KeyboardInterrupt`. A continuous experiment
//! interrupted so keeps every unit that finished; the units cut short leave no record and run again next time.

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

/// How often the waiting thread checks for Ctrl-C.
const POLL: Duration = Duration::from_millis(50);

/// Runs `f` as `py.allow_threads` would, but stoppable by Ctrl-C (see the module docs).
pub fn interruptible<T: Send, F: FnOnce() -> T + Send>(py: Python<'_>, f: F) -> PyResult<T> {
    edirl_core::interrupt::clear();
    let (tx, mut rx) = mpsc::channel::<()>();
    let (out, interrupted) = std::thread::scope(|s| {
        let worker = s.spawn(move || {
            // On a worker of a rayon pool, so that the work's parallel iterators start in place instead of
            // handing their whole job to a pool thread and sleeping at every call (the CLI's `on_a_worker` has
            // the measurements: a training unit ran 2.6x faster so).
            let out = match rayon::ThreadPoolBuilder::new().stack_size(8 << 20).build() {
                Ok(pool) => pool.install(f),
                Err(_) => f(),
            };
            let _ = tx.send(());
            out
        });
        let mut interrupted: Option<PyErr> = None;
        loop {
            // A panicking worker drops `tx`: that ends the wait too. (`&mut`: a Receiver is Send, not Sync.)
            let rx = &mut rx;
            let finished = py.allow_threads(move || !matches!(rx.recv_timeout(POLL), Err(RecvTimeoutError::Timeout)));
            if finished {
                break;
            }
            if interrupted.is_none() {
                if let Err(e) = py.check_signals() {
                    edirl_core::interrupt::request();
                    interrupted = Some(e);
                }
            }
        }
        (worker.join(), interrupted)
    });
    edirl_core::interrupt::clear();
    if let Some(e) = interrupted {
        return Err(e);
    }
    out.map_err(|p| PyRuntimeError::new_err(format!("edirl panicked: {}", edirl_core::panic_message(&*p))))
}
