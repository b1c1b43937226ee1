//! The units crate end to end, on a toy kind: ids, the store's crash safety, the executors.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use edirl_units::{
    list, list_table, run_all, run_one, Error, Event, InputRef, Outcome, Registry, ResolvedInputs, RunOptions, State,
    Store, UnitId, UnitRunner, UnitSpec, MAX_JOBS,
};
use serde_json::{json, Value};

/// Set in the child process of the kill test: the unit with `params.slow` then blocks until killed.
const BLOCK_ENV: &str = "EDIRL_UNITS_TEST_BLOCK_DIR";

/// `y = 2 * params.x + the sum of the inputs' y` (each input is a JSON file `{"y": ...}`), written to `out.json`,
/// plus `sub/log.txt` (a nested output). Counts its calls; fails the unit named `flaky` while `fail` is set.
#[derive(Default)]
struct Toy {
    calls: AtomicUsize,
    fail: AtomicBool,
}

impl UnitRunner for Toy {
    fn run(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        self.calls.fetch_add(1, Ordering::SeqCst);
        if spec.params["name"] == "flaky" && self.fail.load(Ordering::SeqCst) {
            return Err("flaky failed on purpose".into());
        }
        let mut y = 2.0 * spec.params["x"].as_f64().ok_or("params.x must be a number")?;
        for (name, path) in inputs.iter() {
            let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
            let v: Value = serde_json::from_str(&text).map_err(|e| format!("{name}: {e}"))?;
            y += v["y"].as_f64().ok_or(format!("{name}: no y"))?;
        }
        if spec.params["slow"] == true {
            if let Ok(dir) = std::env::var(BLOCK_ENV) {
                // Half an output, then a marker for the parent, then wait for SIGKILL.
                std::fs::write(out.join("out.json"), "{\"y\":").map_err(|e| e.to_string())?;
                std::fs::write(Path::new(&dir).join("started"), out.display().to_string())
                    .map_err(|e| e.to_string())?;
                loop {
                    std::thread::sleep(Duration::from_millis(50));
                }
            }
        }
        std::fs::write(out.join("out.json"), json!({ "y": y }).to_string()).map_err(|e| e.to_string())?;
        std::fs::create_dir_all(out.join("sub")).map_err(|e| e.to_string())?;
        std::fs::write(out.join("sub/log.txt"), format!("seed {}\n", spec.seed)).map_err(|e| e.to_string())?;
        Ok(Some(json!(y)))
    }
}

/// A registry whose "toy" kind shares the counter and the failure switch of `toy`.
fn registry(toy: &'static Toy) -> Registry {
    struct Shared(&'static Toy);
    impl UnitRunner for Shared {
        fn run(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
            self.0.run(spec, inputs, out)
        }
    }
    Registry::new().with("toy", Shared(toy))
}

fn toy() -> &'static Toy {
    Box::leak(Box::default())
}

fn unit(name: &str, x: f64, inputs: &[(&str, &UnitId)]) -> UnitSpec {
    let mut spec = UnitSpec::new("toy", 7, json!({ "name": name, "x": x }));
    for (input, id) in inputs {
        spec = spec.with_input(*input, InputRef::unit(id, "out.json"));
    }
    spec
}

/// a(1) -> 2, b(2) -> 4, c(3; a, b) -> 12, d(0; c) -> 12, e(5) -> 10. The unit `name` gets extra params.
fn dag(store: &Store, extra: &str, params: Value) -> [UnitId; 5] {
    let with = |name: &str, mut spec: UnitSpec| {
        if name == extra {
            for (k, v) in params.as_object().unwrap() {
                spec.params[k] = v.clone();
            }
        }
        store.add(&spec).unwrap()
    };
    let a = with("a", unit("a", 1.0, &[]));
    let b = with("flaky", unit("flaky", 2.0, &[]));
    let c = with("c", unit("c", 3.0, &[("p", &a), ("q", &b)]));
    let d = with("d", unit("d", 0.0, &[("p", &c)]));
    let e = with("e", unit("e", 5.0, &[]));
    [a, b, c, d, e]
}

fn y_of(store: &Store, id: &UnitId) -> f64 {
    let text = std::fs::read_to_string(store.output(id, "out.json").unwrap()).unwrap();
    serde_json::from_str::<Value>(&text).unwrap()["y"].as_f64().unwrap()
}

fn quiet() -> impl FnMut(&Event) {
    |_| {}
}

/// Every file of every unit folder but done.json (which has seconds and pids), by path, plus done.json's hashes.
fn snapshot(store: &Store, ids: &[UnitId]) -> BTreeMap<String, Vec<u8>> {
    fn walk(dir: &Path, prefix: &str, out: &mut BTreeMap<String, Vec<u8>>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let entry = entry.unwrap();
            let name = format!("{prefix}{}", entry.file_name().to_str().unwrap());
            if entry.path().is_dir() {
                walk(&entry.path(), &format!("{name}/"), out);
            } else if !name.ends_with("/done.json") {
                out.insert(name, std::fs::read(entry.path()).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    for id in ids {
        walk(&store.unit_dir(id), &format!("{id}/"), &mut out);
        let record = store.done_record(id).expect("unit done");
        out.insert(format!("{id}/done.json outputs"), serde_json::to_vec(&record.outputs).unwrap());
    }
    out
}

fn state_of(store: &Store, id: &UnitId) -> State {
    list(store).unwrap().into_iter().find(|u| &u.id == id).unwrap().state
}

fn scratch_folders(store: &Store) -> Vec<String> {
    std::fs::read_dir(store.dir().join("units"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.starts_with('.'))
        .collect()
}

#[test]
fn id_is_independent_of_key_order() {
    let a: UnitSpec =
        serde_json::from_str(r#"{"kind":"k","seed":1,"params":{"a":1,"b":{"c":[1,{"y":2,"x":3}],"d":"s"}}}"#).unwrap();
    let b: UnitSpec =
        serde_json::from_str(r#"{"params":{"b":{"d":"s","c":[1,{"x":3,"y":2}]},"a":1},"seed":1,"kind":"k"}"#).unwrap();
    assert_eq!(a.id(), b.id());
    assert_eq!(
        a.canonical_json(),
        r#"{"inputs":{},"kind":"k","params":{"a":1,"b":{"c":[1,{"x":3,"y":2}],"d":"s"}},"seed":1}"#
    );
    // Absent params and inputs are null and empty.
    let bare: UnitSpec = serde_json::from_str(r#"{"kind":"k","seed":1}"#).unwrap();
    assert_eq!(bare.id(), UnitSpec::new("k", 1, Value::Null).id());
}

#[test]
fn id_is_pinned_so_other_machines_and_versions_agree() {
    // If this changes, every stored unit would silently be recomputed (or worse, mismatched): change it on purpose.
    let spec = UnitSpec::new("airl", 42, json!({ "iters": 200, "lr": 0.001 }))
        .with_input("reward", InputRef::File { path: "r.json".into(), sha256: "0".repeat(64) });
    assert_eq!(spec.id().as_str(), PINNED_ID);
}

// The same as Python's sha256(b"edirl-units/1\n" + json.dumps(spec, sort_keys=True, separators=(",", ":"))
// .encode()).hexdigest()[:32], checked by hand.
const PINNED_ID: &str = "cbebe31bf7f3c6748e75dcb3564fe632";

#[test]
fn any_change_of_kind_seed_params_or_inputs_changes_the_id() {
    let dep = UnitSpec::new("k", 0, Value::Null).id();
    let base = UnitSpec::new("k", 1, json!({ "x": 1, "y": [1, 2] })).with_input("r", InputRef::unit(&dep, "out.json"));
    let mut variants = vec![base.clone()];
    let mut v = base.clone();
    v.kind = "k2".into();
    variants.push(v);
    let mut v = base.clone();
    v.seed = 2;
    variants.push(v);
    let mut v = base.clone();
    v.params["x"] = json!(1.0); // 1 and 1.0 are different JSON
    variants.push(v);
    let mut v = base.clone();
    v.params["y"] = json!([2, 1]);
    variants.push(v);
    variants.push(base.clone().with_input("r", InputRef::unit(&dep, "other.json")));
    variants.push(base.clone().with_input("r2", InputRef::unit(&dep, "out.json")));
    variants.push(base.clone().with_input("r", InputRef::File { path: "f".into(), sha256: "a".repeat(64) }));
    variants.push(base.clone().with_input("r", InputRef::File { path: "f".into(), sha256: "b".repeat(64) }));
    let ids: BTreeSet<UnitId> = variants.iter().map(UnitSpec::id).collect();
    assert_eq!(ids.len(), variants.len());
}

#[test]
fn a_dag_runs_to_the_right_values_with_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, e] = dag(&store, "", json!({}));
    let toy = toy();
    let unix = || std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
    let before = unix();
    let summary = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    let after = unix();
    assert!(summary.all_done(), "{summary}");
    // Every record places its unit on the timeline, and a unit starts only after its inputs finished.
    let span = |id: &UnitId| {
        let r = store.done_record(id).unwrap();
        let end = r.finished_at.expect("finished_at is recorded");
        assert!((before..=after).contains(&end), "{before} <= {end} <= {after}");
        (end - r.seconds, end)
    };
    let (a_end, b_end, (c_start, c_end), d_start) = (span(&a).1, span(&b).1, span(&c), span(&d).0);
    // 1 ms of slack: the runner's seconds are timed inside the span that finished_at closes.
    assert!(
        c_start + 1e-3 >= a_end.max(b_end) && d_start + 1e-3 >= c_end,
        "{a_end} {b_end} {c_start} {c_end} {d_start}"
    );
    assert_eq!((summary.ran(), summary.already_done()), (5, 0));
    let ys: Vec<f64> = [&a, &b, &c, &d, &e].iter().map(|id| y_of(&store, id)).collect();
    assert_eq!(ys, [2.0, 4.0, 12.0, 12.0, 10.0]);
    let record = store.done_record(&c).unwrap();
    assert_eq!(record.result, Some(json!(12.0)));
    assert_eq!(record.outputs.keys().collect::<Vec<_>>(), ["out.json", "sub/log.txt"]);
    assert_eq!(record.pid, std::process::id());
    assert!(store.unit_dir(&c).join("spec.json").exists());
    assert_eq!(summary.units.iter().map(|u| &u.id).collect::<Vec<_>>(), [&a, &b, &c, &d, &e]);
    assert!(scratch_folders(&store).is_empty());
}

#[test]
fn done_units_are_not_rerun() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let ids = dag(&store, "", json!({}));
    let toy = toy();
    run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!(toy.calls.load(Ordering::SeqCst), 5);
    let again = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!((again.ran(), again.already_done()), (0, 5));
    assert_eq!(toy.calls.load(Ordering::SeqCst), 5);
    // A new unit on top runs alone.
    let f = store.add(&unit("f", 1.0, &[("p", &ids[3])])).unwrap();
    let third = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!((third.ran(), toy.calls.load(Ordering::SeqCst)), (1, 6));
    assert_eq!(y_of(&store, &f), 14.0);
}

#[test]
fn a_failed_unit_is_recorded_blocks_its_dependents_and_is_retried() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, d, e] = dag(&store, "", json!({}));
    let toy = toy();
    toy.fail.store(true, Ordering::SeqCst);
    let first = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!((first.ran(), first.failed(), first.blocked()), (2, 1, 2), "{first}");
    assert!(!first.all_done());
    assert_eq!(first.units[1].outcome, Outcome::Failed { message: "flaky failed on purpose".into() });
    assert_eq!(first.units[3].outcome, Outcome::Blocked { by: b.clone() });
    assert_eq!(first.units[3].outcome.to_string(), format!("blocked by failed unit {b}"));
    assert!(store.unit_dir(&b).join("failed.json").exists() && !store.unit_dir(&b).join("done.json").exists());
    let states: Vec<State> = list(&store).unwrap().iter().map(|u| u.state).collect();
    assert_eq!(states, [State::Done, State::Failed, State::Pending, State::Pending, State::Done]);
    assert_eq!(list(&store).unwrap()[1].note.as_deref(), Some("flaky failed on purpose"));

    toy.fail.store(false, Ordering::SeqCst);
    let second = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert!(second.all_done(), "{second}");
    assert_eq!((second.ran(), second.already_done()), (3, 2));
    assert!(!store.unit_dir(&b).join("failed.json").exists());
    assert_eq!([y_of(&store, &c), y_of(&store, &d)], [12.0, 12.0]);
    let _ = (a, e);
}

#[test]
fn a_panicking_runner_fails_its_unit_not_the_process() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let id = store.add(&UnitSpec::new("boom", 0, Value::Null)).unwrap();
    let registry = Registry::new().with("boom", Boom);
    let summary = run_all(&store, &registry, &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    match &summary.units[0].outcome {
        Outcome::Failed { message } => assert!(message.contains("panicked") && message.contains("boom!"), "{message}"),
        other => panic!("expected a failure, got {other:?}"),
    }
    assert_eq!(state_of(&store, &id), State::Failed);
}

struct Boom;
impl UnitRunner for Boom {
    fn run(&self, _: &UnitSpec, _: &ResolvedInputs, _: &Path) -> Result<Option<Value>, String> {
        panic!("boom!")
    }
}

#[test]
fn a_corrupt_output_or_done_json_means_not_done_and_the_unit_reruns() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, _, c, d, _] = dag(&store, "", json!({}));
    let toy = toy();
    run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    let good = std::fs::read(store.unit_dir(&c).join("out.json")).unwrap();
    std::fs::write(store.unit_dir(&c).join("out.json"), b"{\"y\":13.0}").unwrap();
    std::fs::write(store.unit_dir(&a).join("done.json"), b"{\"id\": \"trunc").unwrap();
    let listed = list(&store).unwrap();
    // c is not done (corrupt output), and pending since a is not done either (unparsable done.json).
    assert_eq!(listed[2].state, State::Pending);
    assert!(listed[2].note.as_deref().unwrap().contains("out.json"), "{:?}", listed[2].note);
    assert_eq!(listed[0].state, State::Ready);
    assert!(listed[0].note.as_deref().unwrap().contains("done.json"), "{:?}", listed[0].note);
    assert!(store.done_record(&c).is_none());
    assert_eq!(state_of(&store, &d), State::Done);

    let before = toy.calls.load(Ordering::SeqCst);
    let summary = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!((summary.ran(), toy.calls.load(Ordering::SeqCst) - before), (2, 2));
    assert!(summary.all_done());
    assert_eq!(std::fs::read(store.unit_dir(&c).join("out.json")).unwrap(), good);
}

#[test]
fn a_half_written_unit_folder_is_not_done() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, ..] = dag(&store, "", json!({}));
    // A folder with the output but no done.json (as if copied half-way from another machine).
    std::fs::create_dir_all(store.unit_dir(&a)).unwrap();
    std::fs::write(store.unit_dir(&a).join("out.json"), b"{\"y\":99}").unwrap();
    assert_eq!(state_of(&store, &a), State::Ready);
    let toy = toy();
    run_all(&store, &registry(toy), &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    assert_eq!(y_of(&store, &a), 2.0);
}

#[test]
fn outputs_do_not_depend_on_the_number_of_jobs() {
    let (d1, d4) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (s1, s4) = (Store::open(d1.path()).unwrap(), Store::open(d4.path()).unwrap());
    let ids = dag(&s1, "", json!({}));
    assert_eq!(dag(&s4, "", json!({})), ids);
    run_all(&s1, &registry(toy()), &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    run_all(&s4, &registry(toy()), &RunOptions::with_jobs(4), &mut quiet()).unwrap();
    let snap = snapshot(&s1, &ids);
    assert_eq!(snap.len(), 5 * 4); // spec.json, out.json, sub/log.txt and the hashes, per unit
    assert_eq!(snap, snapshot(&s4, &ids));
}

#[test]
fn the_observer_sees_every_unit_with_progress_and_an_eta() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let ids = dag(&store, "", json!({}));
    let mut events = Vec::new();
    run_all(&store, &registry(toy()), &RunOptions::with_jobs(2), &mut |e| events.push(e.clone())).unwrap();
    assert_eq!(events[0], Event::Planned { units: 5, already_done: 0, to_run: 5 });
    let started: BTreeSet<UnitId> =
        events.iter().filter_map(|e| if let Event::Started { id, .. } = e { Some(id.clone()) } else { None }).collect();
    assert_eq!(started, ids.iter().cloned().collect());
    let finished: Vec<_> = events
        .iter()
        .filter_map(|e| if let Event::Finished { progress, .. } = e { Some(*progress) } else { None })
        .collect();
    assert_eq!(finished.iter().map(|p| p.finished).collect::<Vec<_>>(), [1, 2, 3, 4, 5]);
    assert!(finished.iter().all(|p| p.to_run == 5 && p.eta_seconds.is_some()));
    assert_eq!(finished[4].eta_seconds, Some(0.0));
    // c starts only after a and b finished.
    let pos = |pred: &dyn Fn(&Event) -> bool| events.iter().position(pred).unwrap();
    let c_start = pos(&|e| matches!(e, Event::Started { id, .. } if id == &ids[2]));
    for dep in &ids[..2] {
        assert!(pos(&|e| matches!(e, Event::Finished { report, .. } if &report.id == dep)) < c_start);
    }
}

#[test]
fn run_one_runs_exactly_one_unit_once_its_inputs_are_done() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let [a, b, c, ..] = dag(&store, "", json!({}));
    let toy = toy();
    let reg = registry(toy);
    let err = run_one(&store, &reg, &c).unwrap_err();
    assert!(matches!(err, Error::InputNotDone { .. }), "{err}");
    assert!(err.to_string().contains(c.as_str()) && err.to_string().contains(a.as_str()), "{err}");
    assert_eq!(toy.calls.load(Ordering::SeqCst), 0);
    assert_eq!(run_one(&store, &reg, &a).unwrap().outcome, Outcome::Done);
    assert_eq!(run_one(&store, &reg, &b).unwrap().outcome, Outcome::Done);
    assert_eq!(run_one(&store, &reg, &c).unwrap().outcome, Outcome::Done);
    assert_eq!(run_one(&store, &reg, &c).unwrap().outcome, Outcome::AlreadyDone);
    assert_eq!(toy.calls.load(Ordering::SeqCst), 3);
    assert_eq!(y_of(&store, &c), 12.0);
    let states: Vec<State> = list(&store).unwrap().iter().map(|u| u.state).collect();
    assert_eq!(states, [State::Done, State::Done, State::Done, State::Ready, State::Ready]);
    let stranger = UnitSpec::new("toy", 99, Value::Null).id();
    assert!(matches!(run_one(&store, &reg, &stranger), Err(Error::UnknownUnit(id)) if id == stranger));
}

#[test]
fn an_unknown_kind_is_one_line_naming_the_unit_and_the_kind_and_nothing_runs() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    dag(&store, "", json!({}));
    let odd = store.add(&UnitSpec::new("nope", 0, Value::Null)).unwrap();
    let toy = toy();
    let err = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap_err().to_string();
    assert!(
        err.contains(odd.as_str()) && err.contains("`nope`") && err.contains("toy") && !err.contains('\n'),
        "{err}"
    );
    assert_eq!(toy.calls.load(Ordering::SeqCst), 0);
    let err = run_one(&store, &registry(toy), &odd).unwrap_err().to_string();
    assert!(err.contains(odd.as_str()) && err.contains("`nope`"), "{err}");
}

#[test]
fn file_inputs_are_checked_against_their_hash() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    std::fs::write(dir.path().join("data.json"), b"{\"y\":7}").unwrap();
    let input = store.file_input("data.json").unwrap();
    assert_eq!(input, InputRef::File { path: "data.json".into(), sha256: edirl_units::sha256_bytes(b"{\"y\":7}") });
    let good = store.add(&UnitSpec::new("toy", 0, json!({ "name": "g", "x": 1 })).with_input("d", input)).unwrap();
    let wrong = "f".repeat(64);
    let bad = store
        .add(
            &UnitSpec::new("toy", 0, json!({ "name": "b", "x": 1 }))
                .with_input("d", InputRef::File { path: "data.json".into(), sha256: wrong.clone() }),
        )
        .unwrap();
    let summary = run_all(&store, &registry(toy()), &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    assert_eq!(y_of(&store, &good), 9.0);
    let Outcome::Failed { message } = &summary.units[1].outcome else { panic!("{:?}", summary.units[1]) };
    let actual = edirl_units::sha256_bytes(b"{\"y\":7}");
    assert!(message.contains("data.json") && message.contains(&wrong) && message.contains(&actual), "{message}");
    assert_eq!(state_of(&store, &bad), State::Failed);
    // A malformed hash is refused when the unit is added.
    let err = store
        .add(
            &UnitSpec::new("toy", 0, Value::Null)
                .with_input("d", InputRef::File { path: "x".into(), sha256: "12".into() }),
        )
        .unwrap_err();
    assert!(err.to_string().contains("`d`") && err.to_string().contains("64"), "{err}");
}

#[test]
fn an_input_naming_a_missing_output_file_fails_that_unit() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let a = store.add(&unit("a", 1.0, &[])).unwrap();
    let spec = UnitSpec::new("toy", 0, json!({ "name": "n", "x": 0 })).with_input("p", InputRef::unit(&a, "nope.json"));
    let n = store.add(&spec).unwrap();
    let summary = run_all(&store, &registry(toy()), &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    let Outcome::Failed { message } = &summary.units[1].outcome else { panic!("{:?}", summary.units[1]) };
    assert!(message.contains("nope.json") && message.contains("`p`") && message.contains(a.as_str()), "{message}");
    assert_eq!(state_of(&store, &n), State::Failed);
    let err = store.output(&a, "nope.json").unwrap_err().to_string();
    assert!(err.contains("nope.json") && err.contains(a.as_str()), "{err}");
    assert!(matches!(store.output(&n, "out.json"), Err(Error::NotDone(id)) if id == n));
}

#[test]
fn adding_is_idempotent_and_input_units_must_be_in_the_plan() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let spec = unit("a", 1.0, &[]);
    let id = store.add(&spec).unwrap();
    assert_eq!(store.add(&spec.clone()).unwrap(), id);
    let plan_text = std::fs::read_to_string(dir.path().join("plan.jsonl")).unwrap();
    assert_eq!(plan_text.lines().count(), 1);
    assert_eq!(store.plan().unwrap(), vec![(id.clone(), spec)]);
    let ghost = UnitSpec::new("toy", 123, Value::Null).id();
    let err = store.add(&unit("b", 1.0, &[("p", &ghost)])).unwrap_err();
    assert!(matches!(&err, Error::UnknownInputUnit { missing, .. } if missing == &ghost), "{err}");
    assert!(err.to_string().contains(ghost.as_str()));
    // A spec from a file.
    let file = dir.path().join("spec.json");
    std::fs::write(&file, format!(r#"{{"kind":"toy","seed":1,"inputs":{{"p":{{"unit":"{id}","file":"out.json"}}}}}}"#))
        .unwrap();
    let from_file = store.add_file(&file).unwrap();
    assert_eq!(store.plan().unwrap()[1].0, from_file);
}

#[test]
fn bad_ids_and_malformed_files_are_errors_that_name_them() {
    assert!(UnitId::parse("xyz").is_err());
    assert!(UnitId::parse(&"g".repeat(32)).is_err());
    assert!(UnitId::parse(&"a".repeat(33)).is_err());
    assert!(UnitId::parse("é".repeat(16).as_str()).is_err());
    assert_eq!(UnitId::parse(&"AB".repeat(16)).unwrap().as_str(), "ab".repeat(16));
    let err = serde_json::from_str::<UnitSpec>(r#"{"kind":"k","seed":1,"inputs":{"p":{"unit":"nothex","file":"f"}}}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("nothex") && err.contains("not a unit id"), "{err}");
    let err = serde_json::from_str::<UnitSpec>(r#"{"kind":"k","seed":1,"inputs":{"p":{"unit":"ab","path":"f"}}}"#)
        .unwrap_err()
        .to_string();
    assert!(err.contains("an input is"), "{err}");
    assert!(serde_json::from_str::<UnitSpec>(r#"{"kind":"k","seed":-1}"#).is_err());
    assert!(serde_json::from_str::<UnitSpec>(r#"{"kind":"k","seed":1,"extra":0}"#).is_err());

    let dir = tempfile::tempdir().unwrap();
    let bad_spec = dir.path().join("bad-spec.json");
    std::fs::write(&bad_spec, b"{\"kind\": ").unwrap();
    let err = UnitSpec::from_file(&bad_spec).unwrap_err().to_string();
    assert!(err.contains("bad-spec.json"), "{err}");
    assert!(UnitSpec::from_file(&dir.path().join("missing.json")).unwrap_err().to_string().contains("missing.json"));

    let store = Store::open(dir.path().join("s")).unwrap();
    let id = store.add(&unit("a", 1.0, &[])).unwrap();
    let plan = dir.path().join("s/plan.jsonl");
    let good_line = std::fs::read_to_string(&plan).unwrap();
    std::fs::write(&plan, format!("{good_line}{{\"id\": oops}}\n")).unwrap();
    let err = list(&store).unwrap_err().to_string();
    assert!(err.contains("plan.jsonl:2"), "{err}");
    // A line whose id is not its spec's.
    let other = UnitSpec::new("toy", 5, Value::Null).id();
    std::fs::write(&plan, good_line.replace(id.as_str(), other.as_str())).unwrap();
    let err = run_all(&store, &Registry::new(), &RunOptions::with_jobs(1), &mut quiet()).unwrap_err();
    assert!(matches!(err, Error::IdMismatch { .. }) && err.to_string().contains("plan.jsonl:1"), "{err}");
}

#[test]
fn jobs_out_of_range_is_an_error_with_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    for jobs in [0, MAX_JOBS + 1, usize::MAX] {
        let err = run_all(&store, &Registry::new(), &RunOptions::with_jobs(jobs), &mut quiet()).unwrap_err();
        assert!(matches!(err, Error::Jobs { .. }) && err.to_string().contains(&MAX_JOBS.to_string()), "{err}");
    }
    assert!(RunOptions::default().jobs >= 1);
}

#[test]
fn list_table_shows_every_unit_and_the_counts() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let ids = dag(&store, "", json!({}));
    run_one(&store, &registry(toy()), &ids[0]).unwrap();
    let table = list_table(&store).unwrap();
    assert!(table.starts_with("| # | id | kind | state | seconds | note |"), "{table}");
    for id in &ids {
        assert!(table.contains(id.as_str()), "{table}");
    }
    assert!(table.contains(&format!("| 1 | {} | toy | done |", ids[0])), "{table}");
    assert!(table.contains(&format!("| 3 | {} | toy | pending |", ids[2])), "{table}");
    assert!(table.contains("5 units: 1 done, 2 ready, 2 pending, 0 failed"), "{table}");
}

/// Not a test on its own: the child process of `kill_9_during_a_unit_loses_only_that_unit`. It runs the plan of
/// the store in `$EDIRL_UNITS_TEST_BLOCK_DIR/store` with one job; the slow unit blocks until the parent kills it.
#[test]
#[ignore = "child process of kill_9_during_a_unit_loses_only_that_unit"]
fn kill_child_helper() {
    let dir = PathBuf::from(std::env::var(BLOCK_ENV).expect("run by the kill test"));
    let store = Store::open(dir.join("store")).unwrap();
    run_all(&store, &registry(toy()), &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    panic!("the slow unit should have blocked");
}

#[test]
fn kill_9_during_a_unit_loses_only_that_unit() {
    let root = tempfile::tempdir().unwrap();
    let store = Store::open(root.path().join("store")).unwrap();
    let [a, b, c, d, e] = dag(&store, "c", json!({ "slow": true }));

    let mut child = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "kill_child_helper", "--ignored", "--nocapture", "--test-threads=1"])
        .env(BLOCK_ENV, root.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let marker = root.path().join("started");
    // Wait (bounded) until the child is inside the slow unit; this only waits, it times nothing.
    let deadline = Instant::now() + Duration::from_secs(120);
    while !marker.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the child exited before the slow unit started: {status}");
        }
        assert!(Instant::now() < deadline, "the child never reached the slow unit");
        std::thread::sleep(Duration::from_millis(20));
    }
    let partial = PathBuf::from(std::fs::read_to_string(&marker).unwrap());
    assert!(partial.exists());
    // The child is alive: its scratch folder is not stale.
    assert_eq!(store.clean_stale().unwrap(), Vec::<PathBuf>::new());
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    // With one job in plan order, a and b were done before c started; c's half folder is not taken as done.
    assert!(partial.exists() && partial.join("out.json").exists());
    assert!(!store.unit_dir(&c).exists());
    let states: Vec<State> = list(&store).unwrap().iter().map(|u| u.state).collect();
    assert_eq!(states, [State::Done, State::Done, State::Ready, State::Pending, State::Ready]);

    let toy = toy();
    let summary = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert!(summary.all_done(), "{summary}");
    assert_eq!((summary.already_done(), summary.ran(), toy.calls.load(Ordering::SeqCst)), (2, 3, 3));
    assert!(!partial.exists());
    assert!(scratch_folders(&store).is_empty(), "{:?}", scratch_folders(&store));

    // The same outputs as a run that was never interrupted.
    let clean_dir = tempfile::tempdir().unwrap();
    let clean = Store::open(clean_dir.path()).unwrap();
    let ids = dag(&clean, "c", json!({ "slow": true }));
    assert_eq!(ids, [a.clone(), b.clone(), c.clone(), d.clone(), e.clone()]);
    run_all(&clean, &registry(self::toy()), &RunOptions::with_jobs(1), &mut quiet()).unwrap();
    assert_eq!(snapshot(&store, &ids), snapshot(&clean, &ids));
}

#[test]
fn only_runs_the_requested_units_and_what_they_depend_on() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let ids = dag(&store, "", json!({}));
    let toy = toy();
    // c (ids[2]) depends on a and flaky (see `dag`); d and e must not run.
    let s =
        run_all(&store, &registry(toy), &RunOptions::with_jobs(2).only(vec![ids[2].clone()]), &mut quiet()).unwrap();
    assert!(s.all_done(), "{s}");
    let ran: Vec<&UnitId> = s.units.iter().filter(|u| u.outcome == Outcome::Done).map(|u| &u.id).collect();
    assert_eq!(ran, [&ids[0], &ids[1], &ids[2]]);
    assert_eq!(s.units.iter().filter(|u| u.outcome == Outcome::NotRequested).count(), 2);
    assert_eq!(toy.calls.load(Ordering::SeqCst), 3);
    let rest = run_all(&store, &registry(toy), &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!((rest.ran(), rest.already_done()), (2, 3));
    let unknown: UnitId = "00000000000000000000000000000000".parse().unwrap();
    assert!(run_all(&store, &registry(toy), &RunOptions::with_jobs(1).only(vec![unknown]), &mut quiet()).is_err());
}

/// Records whether a unit started on a thread that was already inside another unit, and the rayon pool size each
/// unit saw. Each unit waits in rayon joins whose second halves are slow, the moment a thread of a shared pool
/// would steal queued work.
struct Nesting {
    nested: AtomicUsize,
    pool_sizes: std::sync::Mutex<BTreeSet<usize>>,
}

thread_local! {
    static IN_UNIT: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
}

struct NestRunner(&'static Nesting);

impl UnitRunner for NestRunner {
    fn run(&self, spec: &UnitSpec, _: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let this = self.0;
        if IN_UNIT.get() > 0 {
            this.nested.fetch_add(1, Ordering::SeqCst);
        }
        IN_UNIT.set(IN_UNIT.get() + 1);
        this.pool_sizes.lock().unwrap().insert(rayon::current_num_threads());
        let ms = 1 + spec.params["x"].as_u64().unwrap_or(0) % 4;
        for _ in 0..4 {
            rayon::join(
                || std::thread::sleep(Duration::from_millis(ms)),
                || std::thread::sleep(Duration::from_millis(3 * ms)),
            );
        }
        IN_UNIT.set(IN_UNIT.get() - 1);
        std::fs::write(out.join("out.json"), "{}").map_err(|e| e.to_string())?;
        Ok(None)
    }
}

#[test]
fn a_unit_never_runs_inside_another_and_the_units_in_flight_share_the_cores() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for jobs in [1, 2, 3] {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(dir.path()).unwrap();
        for x in 0..24 {
            store.add(&UnitSpec::new("nest", 1, json!({ "x": x }))).unwrap();
        }
        let nesting: &'static Nesting =
            Box::leak(Box::new(Nesting { nested: AtomicUsize::new(0), pool_sizes: Default::default() }));
        let registry = Registry::new().with("nest", NestRunner(nesting));
        let summary = run_all(&store, &registry, &RunOptions::with_jobs(jobs), &mut quiet()).unwrap();
        assert_eq!(summary.ran(), 24);
        // In one shared pool a thread waiting in its unit's join took up the next unit and finished it before
        // resuming its own (a 105 s expert took 525 s that way).
        assert_eq!(nesting.nested.load(Ordering::SeqCst), 0, "jobs {jobs}: a unit ran inside another");
        let sizes: Vec<usize> = nesting.pool_sizes.lock().unwrap().iter().copied().collect();
        assert_eq!(sizes, vec![(cores / jobs).max(1)], "jobs {jobs} on {cores} cores");
    }
}

#[test]
fn a_unit_that_runs_alone_gets_every_core() {
    // A chain: every unit waits for the one before, so each runs alone and may use all the cores; beside it, a
    // fan of independent units keeps to `cores / jobs` each (the test above).
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let mut prev: Option<UnitId> = None;
    for x in 0..4 {
        let mut spec = UnitSpec::new("nest", 1, json!({ "x": x }));
        if let Some(p) = &prev {
            spec = spec.with_input("prev", InputRef::unit(p, "out.json"));
        }
        prev = Some(store.add(&spec).unwrap());
    }
    let nesting: &'static Nesting =
        Box::leak(Box::new(Nesting { nested: AtomicUsize::new(0), pool_sizes: Default::default() }));
    let registry = Registry::new().with("nest", NestRunner(nesting));
    let summary = run_all(&store, &registry, &RunOptions::with_jobs(2), &mut quiet()).unwrap();
    assert_eq!(summary.ran(), 4);
    let sizes: Vec<usize> = nesting.pool_sizes.lock().unwrap().iter().copied().collect();
    assert_eq!(sizes, vec![cores], "a chain of units with 2 jobs on {cores} cores");
    assert_eq!(nesting.nested.load(Ordering::SeqCst), 0);
}
