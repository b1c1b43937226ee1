//! Interrupting a run ([`edirl_core::interrupt`]): no unit starts after the request, a unit cut short leaves no
//! record, finished units stay done, and the next run completes the rest. Its own test binary with one test,
//! because the flag is process-wide.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use edirl_units::{list, run_all, Error, Registry, ResolvedInputs, RunOptions, State, Store, UnitRunner, UnitSpec};
use serde_json::{json, Value};

/// `trigger` units request an interrupt (after `params.wait_ms`) and finish; `slow` units poll the flag for
/// up to 0.5 s (in 5 ms steps) and stop when it is raised, as the real runners do between iterations.
#[derive(Default)]
struct Runner {
    started: AtomicUsize,
}

impl UnitRunner for Runner {
    fn run(&self, spec: &UnitSpec, _inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        self.started.fetch_add(1, Ordering::SeqCst);
        match spec.params["role"].as_str() {
            Some("trigger") => {
                std::thread::sleep(Duration::from_millis(spec.params["wait_ms"].as_u64().unwrap_or(0)));
                edirl_core::interrupt::request();
            }
            _ => {
                std::fs::write(out.join("partial.txt"), "half").map_err(|e| e.to_string())?;
                for _ in 0..100 {
                    edirl_core::interrupt::check_str()?;
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        }
        std::fs::write(out.join("out.json"), "{}").map_err(|e| e.to_string())?;
        Ok(None)
    }
}

fn registry(r: &'static Runner) -> Registry {
    struct Shared(&'static Runner);
    impl UnitRunner for Shared {
        fn run(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
            self.0.run(spec, inputs, out)
        }
    }
    Registry::new().with("toy", Shared(r))
}

#[test]
fn an_interrupted_run_stops_starting_units_records_nothing_cut_short_and_resumes() {
    let runner: &'static Runner = Box::leak(Box::default());
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    // Two jobs: the trigger (after 100 ms) and the first slow unit run together; three more slow units wait.
    let trigger = store.add(&UnitSpec::new("toy", 1, json!({"role": "trigger", "wait_ms": 100}))).unwrap();
    let slow: Vec<_> =
        (0..4).map(|i| store.add(&UnitSpec::new("toy", 2 + i, json!({"role": "slow"}))).unwrap()).collect();
    let err = run_all(&store, &registry(runner), &RunOptions::with_jobs(2), &mut |_| {}).unwrap_err();
    assert!(matches!(err, Error::Interrupted), "{err:?}");
    assert_eq!(err.to_string(), "interrupted");
    assert_eq!(runner.started.load(Ordering::SeqCst), 2, "no unit may start after the request");
    let states: Vec<State> = list(&store).unwrap().iter().map(|u| u.state).collect();
    // The trigger finished (done); the slow unit it cut short left neither done.json nor failed.json.
    assert_eq!(states, [State::Done, State::Ready, State::Ready, State::Ready, State::Ready], "{states:?}");
    for id in &slow {
        assert!(!store.unit_dir(id).exists() || !store.unit_dir(id).join("failed.json").exists());
    }
    let _ = trigger;

    // A new run (flag cleared, as the Python wrapper does) does the rest, not the trigger again.
    edirl_core::interrupt::clear();
    runner.started.store(0, Ordering::SeqCst);
    let again = run_all(&store, &registry(runner), &RunOptions::with_jobs(2), &mut |_| {}).unwrap();
    assert!(again.all_done(), "{again}");
    assert_eq!((again.ran(), again.already_done()), (4, 1));
    assert_eq!(runner.started.load(Ordering::SeqCst), 4);
}
