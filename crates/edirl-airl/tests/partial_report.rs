//! A continuous experiment stopped during its evaluations still reports the runs whose every evaluation is
//! done, and says which are missing; the rerun finishes the others. Its own test binary: the interrupt flag
//! ([`edirl_core::interrupt`]) is process-wide.

mod common;

use common::{plan, Reach};
use edirl_airl::experiment::{run_experiment, Method, Report};
use edirl_units::{Backend, Event};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Runs on one job (units strictly in plan order); with `stop_after = Some(k)`, asks for an interrupt when the
/// k-th evaluation unit has finished.
fn run(out: &Path, stop_after: Option<usize>) -> Report {
    let p = plan(vec![Method::Airl, Method::Gail], &["base", "d1", "off"]);
    let evals = AtomicUsize::new(0);
    let obs = |e: &Event| {
        if let Event::Finished { report, .. } = e {
            if report.kind == "evaluate" || report.kind == "deploy" {
                let n = evals.fetch_add(1, Ordering::Relaxed) + 1;
                if Some(n) == stop_after {
                    edirl_core::interrupt::request();
                }
            }
        }
    };
    let r = run_experiment(Arc::new(Reach::new()), &p, out, Backend::Local { jobs: 1 }, &obs, &|_| {}).unwrap();
    edirl_core::interrupt::clear();
    r
}

#[test]
fn an_interrupt_during_the_evaluations_leaves_a_partial_report_that_a_rerun_completes() {
    let whole_dir = tempfile::tempdir().unwrap();
    let whole = run(whole_dir.path(), None);
    assert_eq!(whole.stopped, None);
    assert!(whole.incomplete.is_empty());
    assert_eq!(whole.runs.len(), 2);

    // Each run is scored on the enabled demo designs (base, d1) and the two test designs: 4 evaluations. One job
    // runs them in plan order (AIRL's, then GAIL's), so stopping after the 4th leaves AIRL scored, GAIL not.
    let dir = tempfile::tempdir().unwrap();
    let cut = run(dir.path(), Some(4));
    assert!(cut.stopped.as_deref().is_some_and(|s| s.contains("interrupted")), "{:?}", cut.stopped);
    assert_eq!(cut.incomplete, ["gail/seed-0, 6 demonstrations: 0 of 4 evaluations"]);
    assert_eq!(cut.runs.len(), 1);
    assert_eq!(cut.runs[0], whole.runs[0], "the scored run is the uninterrupted one's");
    assert!(cut.rows.iter().all(|r| r.method == Method::Airl));
    let airl_rows: Vec<_> = whole.rows.iter().filter(|r| r.method == Method::Airl).cloned().collect();
    assert_eq!(cut.rows, airl_rows);

    let again = run(dir.path(), None);
    assert_eq!(again.stopped, None);
    assert!(again.incomplete.is_empty());
    assert_eq!(again.rows, whole.rows);
    assert_eq!(again.runs, whole.runs);
}
