//! The external backend with fake launchers (no Ray): which units it hands over, in which order and with which
//! dependencies; how it turns the launcher's reports into outcomes (checked against the store); and the JSON-lines
//! [`ProcessLauncher`] against a child process that speaks the protocol (this test binary, re-run as a helper).

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::Path;
use std::process::Command;
use std::sync::Mutex;

use edirl_units::{
    first_failure, run_all, run_external, run_one, Backend, Error, Event, InputRef, Job, Launched, Launcher, Outcome,
    ProcessLauncher, Registry, ResolvedInputs, RunOptions, Store, UnitId, UnitSpec,
};
use serde_json::{json, Value};

/// `y = 2 x + the inputs' y`, to `out.json`.
fn toy(spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
    let mut y = 2.0 * spec.params["x"].as_f64().ok_or("params.x must be a number")?;
    for (_, path) in inputs.iter() {
        let v: Value = serde_json::from_str(&std::fs::read_to_string(path).map_err(|e| e.to_string())?)
            .map_err(|e| e.to_string())?;
        y += v["y"].as_f64().ok_or("no y")?;
    }
    std::fs::write(out.join("out.json"), json!({ "y": y }).to_string()).map_err(|e| e.to_string())?;
    Ok(Some(json!(y)))
}

fn registry() -> Registry {
    Registry::new().with("toy", toy)
}

fn unit(name: &str, x: f64, inputs: &[&UnitId]) -> UnitSpec {
    let mut spec = UnitSpec::new("toy", 3, json!({ "name": name, "x": x }));
    for (k, id) in inputs.iter().enumerate() {
        spec = spec.with_input(format!("in-{k}"), InputRef::unit(id, "out.json"));
    }
    spec
}

/// a, b, c(a, b), d(c), e: added in that order.
fn dag(store: &Store) -> [UnitId; 5] {
    let a = store.add(&unit("a", 1.0, &[])).unwrap();
    let b = store.add(&unit("b", 2.0, &[])).unwrap();
    let c = store.add(&unit("c", 3.0, &[&a, &b])).unwrap();
    let d = store.add(&unit("d", 0.0, &[&c])).unwrap();
    let e = store.add(&unit("e", 5.0, &[])).unwrap();
    [a, b, c, d, e]
}

/// What the fake launcher does with a unit.
#[derive(Clone, Copy, PartialEq)]
enum Fake {
    /// Run it in-process (`run_one`) and report the truth.
    Run,
    /// Report a failure without running it.
    Fail,
    /// Report success without running it (a worker that wrote somewhere else).
    Lie,
    /// Say nothing about it.
    Silent,
}

/// A launcher that runs jobs in batch order, checking the contract on the way: a job's deps were reported ok
/// before it runs, and a job with a failed dependency is never run.
struct FakeLauncher {
    registry: Registry,
    special: BTreeMap<UnitId, Fake>,
    batches: Mutex<Vec<Vec<Job>>>,
}

impl FakeLauncher {
    fn new(special: &[(&UnitId, Fake)]) -> FakeLauncher {
        FakeLauncher {
            registry: registry(),
            special: special.iter().map(|(id, f)| ((*id).clone(), *f)).collect(),
            batches: Mutex::new(Vec::new()),
        }
    }

    fn batches(&self) -> Vec<Vec<Job>> {
        self.batches.lock().unwrap().clone()
    }
}

impl Launcher for FakeLauncher {
    fn launch(&self, store: &Store, jobs: &[Job], report: &mut dyn FnMut(&UnitId, Launched)) -> Result<(), String> {
        self.batches.lock().unwrap().push(jobs.to_vec());
        let mut ok: Vec<UnitId> = Vec::new();
        for (k, job) in jobs.iter().enumerate() {
            for d in &job.deps {
                let at = jobs.iter().position(|j| &j.id == d).expect("deps are in the batch");
                assert!(at < k, "dependency order: {d} comes after {}", job.id);
            }
            if !job.deps.iter().all(|d| ok.contains(d)) {
                continue; // blocked
            }
            let fake = self.special.get(&job.id).copied().unwrap_or(Fake::Run);
            match fake {
                Fake::Run => match run_one(store, &self.registry, &job.id) {
                    Ok(r) if r.outcome == Outcome::Done => {
                        ok.push(job.id.clone());
                        report(&job.id, Launched::Ok);
                    }
                    Ok(r) => report(&job.id, Launched::Failed(r.outcome.to_string())),
                    Err(e) => report(&job.id, Launched::Failed(e.to_string())),
                },
                Fake::Fail => report(&job.id, Launched::Failed("worker said no".into())),
                Fake::Lie => {
                    ok.push(job.id.clone());
                    report(&job.id, Launched::Ok);
                }
                Fake::Silent => {}
            }
        }
        Ok(())
    }
}

fn outcomes(s: &edirl_units::Summary) -> Vec<Outcome> {
    s.units.iter().map(|u| u.outcome.clone()).collect()
}

/// done.json's output hashes of every unit: what must not depend on where units ran.
fn hashes(store: &Store, ids: &[UnitId]) -> Vec<BTreeMap<String, String>> {
    ids.iter().map(|id| store.done_record(id).expect("done").outputs).collect()
}

#[test]
fn it_hands_over_the_needed_not_done_units_in_dependency_order_and_matches_the_local_run() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, _e] = dag(&store);
    // a is done already: it is not handed over and is no dependency of c within the batch.
    run_one(&store, &registry(), &a).unwrap();
    let fake = FakeLauncher::new(&[]);
    let s = run_external(&store, &registry(), &fake, Some(std::slice::from_ref(&d)), &mut |_| {}).unwrap();
    let batches = fake.batches();
    assert_eq!(batches.len(), 1);
    let got: Vec<(UnitId, Vec<UnitId>)> = batches[0].iter().map(|j| (j.id.clone(), j.deps.clone())).collect();
    assert_eq!(got, vec![(b.clone(), vec![]), (c.clone(), vec![b.clone()]), (d.clone(), vec![c.clone()])]);
    assert!(batches[0].iter().all(|j| j.kind == "toy"));
    assert_eq!(outcomes(&s)[..4], [Outcome::AlreadyDone, Outcome::Done, Outcome::Done, Outcome::Done]);
    assert_eq!(outcomes(&s)[4], Outcome::NotRequested);
    assert!(s.all_done() && first_failure(&s).is_none());
    assert!(s.units[1].seconds.is_some(), "seconds come from done.json");

    // Now everything, through Backend: only e is left; then nothing, and the launcher is not even called.
    let s = Backend::External(&fake).run(&store, &registry(), None, &mut |_| {}).unwrap();
    assert_eq!((s.ran(), s.already_done()), (1, 4));
    let s = Backend::External(&fake).run(&store, &registry(), None, &mut |_| {}).unwrap();
    assert_eq!((s.ran(), s.already_done()), (0, 5));
    assert_eq!(fake.batches().len(), 2, "a run with nothing to do launches nothing");

    // The same outputs as the local executor's.
    let local_dir = tempfile::tempdir().unwrap();
    let local = Store::open(local_dir.path()).unwrap();
    let ids = dag(&local);
    run_all(&local, &registry(), &RunOptions::with_jobs(2), &mut |_| {}).unwrap();
    assert_eq!(hashes(&store, &ids), hashes(&local, &ids));
    let s = Backend::Local { jobs: 1 }.run(&local, &registry(), Some(vec![d]), &mut |_| {}).unwrap();
    assert_eq!(s.ran(), 0);
}

#[test]
fn a_failure_blocks_its_dependents_and_is_the_first_failure_named() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, e] = dag(&store);
    let fake = FakeLauncher::new(&[(&c, Fake::Fail)]);
    let s = run_external(&store, &registry(), &fake, None, &mut |_| {}).unwrap();
    assert_eq!(
        outcomes(&s),
        [
            Outcome::Done,
            Outcome::Done,
            Outcome::Failed { message: "worker said no".into() },
            Outcome::Blocked { by: c.clone() },
            Outcome::Done
        ]
    );
    assert!(!s.all_done());
    assert_eq!(first_failure(&s).unwrap(), format!("unit {c} (toy): failed: worker said no"));
    // A rerun hands over only what is left: c and d.
    let fake = FakeLauncher::new(&[]);
    let s = run_external(&store, &registry(), &fake, None, &mut |_| {}).unwrap();
    assert!(s.all_done());
    let ids: Vec<UnitId> = fake.batches()[0].iter().map(|j| j.id.clone()).collect();
    assert_eq!(ids, vec![c, d]);
    let _ = (a, b, e);
}

#[test]
fn a_success_the_store_does_not_show_and_a_silent_unit_are_failures() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, e] = dag(&store);
    let fake = FakeLauncher::new(&[(&a, Fake::Lie), (&e, Fake::Silent)]);
    let s = run_external(&store, &registry(), &fake, None, &mut |_| {}).unwrap();
    let msg = |o: &Outcome| match o {
        Outcome::Failed { message } => message.clone(),
        other => panic!("expected a failure, got {other}"),
    };
    assert!(msg(&s.units[0].outcome).contains("shared with the workers"), "{}", msg(&s.units[0].outcome));
    assert_eq!(s.units[1].outcome, Outcome::Done);
    // The fake launcher went on with c (it took a for done); its report is ignored: c is blocked by a here.
    assert_eq!(s.units[2].outcome, Outcome::Blocked { by: a.clone() });
    assert_eq!(s.units[3].outcome, Outcome::Blocked { by: a.clone() });
    assert_eq!(msg(&s.units[4].outcome), "the launcher did not report it");
    let _ = (b, c, d);
}

#[test]
fn the_observer_sees_planned_started_when_ready_and_finished() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, e] = dag(&store);
    let fake = FakeLauncher::new(&[]);
    let mut events = Vec::new();
    run_external(&store, &registry(), &fake, None, &mut |ev| events.push(ev.clone())).unwrap();
    assert_eq!(events[0], Event::Planned { units: 5, already_done: 0, to_run: 5 });
    let pos = |want: &dyn Fn(&Event) -> bool| events.iter().position(want).unwrap();
    let started = |id: &UnitId| pos(&|ev| matches!(ev, Event::Started { id: i, .. } if i == id));
    let finished = |id: &UnitId| pos(&|ev| matches!(ev, Event::Finished { report, .. } if &report.id == id));
    // The units without dependencies start at once; c only after a and b finished, d after c.
    for id in [&a, &b, &e] {
        assert!(started(id) < finished(&a), "{id}");
    }
    assert!(started(&c) > finished(&a) && started(&c) > finished(&b));
    assert!(started(&d) > finished(&c));
    let Event::Finished { progress, .. } = events.last().unwrap() else { panic!("last event") };
    assert_eq!((progress.finished, progress.to_run), (5, 5));
}

#[test]
fn launcher_errors_and_unknown_kinds_are_errors_and_nothing_is_launched_for_a_bad_kind() {
    struct Broken;
    impl Launcher for Broken {
        fn launch(&self, _: &Store, _: &[Job], _: &mut dyn FnMut(&UnitId, Launched)) -> Result<(), String> {
            Err("ray is not installed in /usr/bin/python3: pip install ray".into())
        }
    }
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    dag(&store);
    let err = run_external(&store, &registry(), &Broken, None, &mut |_| {}).unwrap_err();
    assert!(matches!(err, Error::Launcher(_)));
    assert_eq!(err.to_string(), "ray is not installed in /usr/bin/python3: pip install ray");

    let odd = store.add(&UnitSpec::new("odd", 0, json!({}))).unwrap();
    let fake = FakeLauncher::new(&[]);
    let err = run_external(&store, &registry(), &fake, None, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains(odd.as_str()) && err.contains("`odd`"), "{err}");
    assert!(fake.batches().is_empty());
}

/// Set in the child process: the store the helper launcher runs units of.
const HELPER_ENV: &str = "EDIRL_UNITS_TEST_LAUNCHER_STORE";

/// Not a test on its own: a launcher process for `the_process_launcher_speaks_json_lines`. It prints noise and
/// `ready`, then per batch line runs the jobs in order with `run_one` and reports each; it fails the unit whose
/// spec is named "e" once.
#[test]
#[ignore = "child process of the_process_launcher_speaks_json_lines"]
fn launcher_helper() {
    let store = Store::open(std::env::var(HELPER_ENV).expect("run by the launcher test")).unwrap();
    let reg = registry();
    let mut out = std::io::stdout().lock();
    writeln!(out, "some library chatter on stdout").unwrap();
    writeln!(out, r#"{{"event":"ready","cpus":2}}"#).unwrap();
    out.flush().unwrap();
    let plan = store.plan().unwrap();
    for line in std::io::stdin().lock().lines() {
        let v: Value = serde_json::from_str(&line.unwrap()).unwrap();
        for job in v["jobs"].as_array().unwrap() {
            let id: UnitId = job["id"].as_str().unwrap().parse().unwrap();
            let spec = &plan.iter().find(|(i, _)| i == &id).unwrap().1;
            let msg = if spec.params["name"] == "e" {
                json!({"event": "finished", "id": id, "ok": false, "error": "e fails here"})
            } else {
                let r = run_one(&store, &reg, &id).unwrap();
                json!({"event": "finished", "id": id, "ok": r.outcome == Outcome::Done})
            };
            writeln!(out, "{msg}").unwrap();
        }
        writeln!(out, r#"{{"event":"batch_done"}}"#).unwrap();
        out.flush().unwrap();
    }
}

fn helper(store: &Store) -> Command {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", "launcher_helper", "--ignored", "--nocapture", "--test-threads=1", "-q"])
        .env(HELPER_ENV, store.dir());
    cmd
}

#[test]
fn the_process_launcher_speaks_json_lines_over_several_batches() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, e] = dag(&store);
    let launcher = ProcessLauncher::new("the helper", helper(&store));
    assert_eq!(launcher.start().unwrap(), Some(2.0));
    let backend = Backend::External(&launcher);
    // Two batches through one process: d (with a, b, c), then the rest.
    let s = backend.run(&store, &registry(), Some(vec![d.clone()]), &mut |_| {}).unwrap();
    assert_eq!((s.ran(), first_failure(&s)), (4, None));
    let s = backend.run(&store, &registry(), None, &mut |_| {}).unwrap();
    assert_eq!(first_failure(&s).unwrap(), format!("unit {e} (toy): failed: e fails here"));
    assert_eq!(s.already_done(), 4);
    let _ = (a, b, c);
}

#[test]
fn a_launcher_that_dies_or_cannot_start_is_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    dag(&store);
    let mut cmd = Command::new("sh");
    cmd.args(["-c", r#"echo '{"event":"error","message":"ray is not installed in X: pip install ray"}'; exit 3"#]);
    let err = run_external(&store, &registry(), &ProcessLauncher::new("sh", cmd), None, &mut |_| {}).unwrap_err();
    assert_eq!(err.to_string(), "ray is not installed in X: pip install ray");

    let mut cmd = Command::new("sh");
    cmd.args(["-c", "echo 'Traceback: it broke' >&2; exit 4"]);
    let err = run_external(&store, &registry(), &ProcessLauncher::new("the driver", cmd), None, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("the driver exited") && err.contains("it broke") && !err.contains('\n'), "{err}");

    let cmd = Command::new("/nonexistent/python3");
    let err = run_external(&store, &registry(), &ProcessLauncher::new("/nonexistent/python3", cmd), None, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.starts_with("/nonexistent/python3: cannot start it"), "{err}");
}

#[test]
fn report_only_runs_nothing_and_names_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, _, d, _] = dag(&store);
    run_one(&store, &registry(), &a).unwrap();
    // d needs c, which needs a (done) and b: three needed units (b, c, d) are missing, the first in plan order b.
    match Backend::ReportOnly.run(&store, &registry(), Some(vec![d.clone()]), &mut |_| {}) {
        Err(Error::NotRun { missing, first, kind }) => {
            assert_eq!((missing, first, kind.as_str()), (3, b.clone(), "toy"))
        }
        other => panic!("{other:?}"),
    }
    assert!(store.done_record(&b).is_none() && store.done_record(&d).is_none(), "nothing ran");
    // What is done can be reported on; the units not asked for do not matter.
    let s = Backend::ReportOnly.run(&store, &registry(), Some(vec![a.clone()]), &mut |_| {}).unwrap();
    assert_eq!((s.ran(), s.already_done()), (0, 1));
    run_all(&store, &registry(), &RunOptions::with_jobs(1), &mut |_| {}).unwrap();
    let s = Backend::ReportOnly.run(&store, &registry(), None, &mut |_| {}).unwrap();
    assert_eq!((s.ran(), s.already_done()), (0, 5));
}
