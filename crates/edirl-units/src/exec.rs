//! Runners, the registry of kinds, and the executors: [`run_all`] (local, parallel) and [`run_one`] (one unit,
//! for an outside scheduler); [`list`] and [`list_table`] for the state of a store.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use serde_json::Value;

use crate::spec::{sha256_file, InputRef, UnitId, UnitSpec};
use crate::store::{hash_outputs, host, write_atomic, Check, Plan, Record, Status, Store, DONE, FAILED, SPEC};
use crate::Error;

/// The largest number of jobs [`run_all`] accepts: far above any machine's cores, low enough to catch a typo.
pub const MAX_JOBS: usize = 1024;

/// A unit's inputs, resolved to files on this machine: input name -> path.
#[derive(Clone, Debug, Default)]
pub struct ResolvedInputs {
    paths: BTreeMap<String, PathBuf>,
}

impl ResolvedInputs {
    /// The file of input `name`, if the spec has that input.
    pub fn get(&self, name: &str) -> Option<&Path> {
        self.paths.get(name).map(PathBuf::as_path)
    }

    /// The file of input `name`, or a message naming the missing input (for a runner's `?`).
    pub fn path(&self, name: &str) -> Result<&Path, String> {
        self.get(name).ok_or_else(|| format!("the spec has no input `{name}`"))
    }

    /// All inputs, by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Path)> {
        self.paths.iter().map(|(k, v)| (k.as_str(), v.as_path()))
    }
}

/// The code for one kind of unit.
///
/// `run` must write its outputs under `out` (a fresh, empty folder but for `spec.json`; do not write `done.json` or
/// `failed.json`) and derive everything from `spec` (its seed above all) and the input files, so that the same spec
/// gives the same output bytes on any machine and with any number of jobs. It may return a small JSON value,
/// stored in `done.json` as `result`. An `Err` (or a panic) marks the unit failed with that message.
///
/// Each run of [`run_all`] happens inside a rayon pool of its own (see [`RunOptions::jobs`]), so a runner's own
/// rayon work stays within its unit.
pub trait UnitRunner: Sync {
    /// Runs one unit.
    fn run(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String>;
}

impl<F> UnitRunner for F
where
    F: Fn(&UnitSpec, &ResolvedInputs, &Path) -> Result<Option<Value>, String> + Sync,
{
    fn run(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        self(spec, inputs, out)
    }
}

/// The runners by kind.
#[derive(Default)]
pub struct Registry {
    runners: BTreeMap<String, Box<dyn UnitRunner>>,
}

impl Registry {
    /// An empty registry.
    pub fn new() -> Registry {
        Registry::default()
    }

    /// Registers (or replaces) the runner of `kind`.
    pub fn register(&mut self, kind: impl Into<String>, runner: impl UnitRunner + 'static) -> &mut Registry {
        self.runners.insert(kind.into(), Box::new(runner));
        self
    }

    /// [`register`](Self::register), by value.
    pub fn with(mut self, kind: impl Into<String>, runner: impl UnitRunner + 'static) -> Registry {
        self.register(kind, runner);
        self
    }

    /// The runner of `kind`.
    pub fn get(&self, kind: &str) -> Option<&dyn UnitRunner> {
        self.runners.get(kind).map(|b| b.as_ref())
    }

    /// The registered kinds, sorted.
    pub fn kinds(&self) -> impl Iterator<Item = &str> {
        self.runners.keys().map(String::as_str)
    }

    pub(crate) fn require(&self, unit: &UnitId, kind: &str) -> Result<&dyn UnitRunner, Error> {
        self.get(kind).ok_or_else(|| Error::UnknownKind {
            unit: unit.clone(),
            kind: kind.to_string(),
            known: self.kinds().collect::<Vec<_>>().join(", "),
        })
    }
}

impl fmt::Debug for Registry {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Registry").field("kinds", &self.kinds().collect::<Vec<_>>()).finish()
    }
}

/// How one unit fared in a run.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// It ran and is now done.
    Done,
    /// It was done before the run and was not run again.
    AlreadyDone,
    /// It ran and failed (recorded in `failed.json`; a rerun retries it).
    Failed {
        /// The runner's message.
        message: String,
    },
    /// It was not done and not asked for ([`RunOptions::only`]): left for a later run.
    NotRequested,
    /// It did not run because a unit it depends on (directly or not) failed in this run.
    Blocked {
        /// The failed unit.
        by: UnitId,
    },
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Outcome::Done => f.write_str("done"),
            Outcome::AlreadyDone => f.write_str("already done"),
            Outcome::NotRequested => f.write_str("not requested"),
            Outcome::Failed { message } => write!(f, "failed: {message}"),
            Outcome::Blocked { by } => write!(f, "blocked by failed unit {by}"),
        }
    }
}

/// One unit's line in a [`Summary`].
#[derive(Clone, Debug, PartialEq)]
pub struct UnitReport {
    /// The unit.
    pub id: UnitId,
    /// Its kind.
    pub kind: String,
    /// How it fared.
    pub outcome: Outcome,
    /// The runner's seconds (for [`Outcome::AlreadyDone`]: those recorded when it ran).
    pub seconds: Option<f64>,
}

/// What [`run_all`] did, one report per unit of the plan, in plan order.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// The reports, in plan order.
    pub units: Vec<UnitReport>,
}

impl Summary {
    fn count(&self, f: impl Fn(&Outcome) -> bool) -> usize {
        self.units.iter().filter(|u| f(&u.outcome)).count()
    }

    /// Units that ran and are done.
    pub fn ran(&self) -> usize {
        self.count(|o| matches!(o, Outcome::Done))
    }

    /// Units skipped because they were done already.
    pub fn already_done(&self) -> usize {
        self.count(|o| matches!(o, Outcome::AlreadyDone))
    }

    /// Units that failed.
    pub fn failed(&self) -> usize {
        self.count(|o| matches!(o, Outcome::Failed { .. }))
    }

    /// Units not run because an input unit failed.
    pub fn blocked(&self) -> usize {
        self.count(|o| matches!(o, Outcome::Blocked { .. }))
    }

    /// Whether every unit of the plan is done.
    pub fn all_done(&self) -> bool {
        self.units.iter().all(|u| matches!(u.outcome, Outcome::Done | Outcome::AlreadyDone | Outcome::NotRequested))
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} units: {} ran, {} already done, {} failed, {} blocked",
            self.units.len(),
            self.ran(),
            self.already_done(),
            self.failed(),
            self.blocked()
        )
    }
}

/// Where a run stands, for a progress bar.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Units that ran in this run (done or failed).
    pub finished: usize,
    /// Units that will not run because an input unit failed.
    pub blocked: usize,
    /// Units that were not done when the run started.
    pub to_run: usize,
    /// Estimated seconds left: mean seconds of the units finished so far times the units left, over the jobs.
    pub eta_seconds: Option<f64>,
}

/// What [`run_all`] tells its observer. Events come from the calling thread, in order.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Before any unit runs.
    Planned {
        /// Units in the plan.
        units: usize,
        /// Of which done already.
        already_done: usize,
        /// Of which to run.
        to_run: usize,
    },
    /// A unit is handed to a worker.
    Started {
        /// The unit.
        id: UnitId,
        /// Its kind.
        kind: String,
    },
    /// A unit ran (done or failed).
    Finished {
        /// Its report.
        report: UnitReport,
        /// Where the run stands.
        progress: Progress,
    },
}

/// Options of [`run_all`].
#[derive(Clone, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct RunOptions {
    /// Units run at once (1 to [`MAX_JOBS`]). Default: the number of cores. Each unit runs on a thread of its own
    /// inside a rayon pool of its own with `max(1, cores / jobs)` threads for its inner parallel work (one slot of
    /// `jobs`: the pools are made once and reused), so the units in flight never use more threads than cores. A
    /// unit that starts alone (nothing else in flight or ready, so nothing else can start before it ends: an
    /// ED-AIRL round's best guess, a run's last AIRL-ME) gets a pool of all the cores instead.
    pub jobs: usize,
    /// Run only these units and the units they depend on (`None`: every unit of the plan). A driver that adds
    /// units as it goes (an ED-AIRL round needs some, not all) asks for exactly what it needs now.
    pub only: Option<Vec<UnitId>>,
}

impl RunOptions {
    /// Options with `jobs` jobs.
    pub fn with_jobs(jobs: usize) -> RunOptions {
        RunOptions { jobs, only: None }
    }

    /// These options, restricted to `ids` and what they depend on.
    pub fn only(mut self, ids: Vec<UnitId>) -> RunOptions {
        self.only = Some(ids);
        self
    }
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions { jobs: cores().min(MAX_JOBS), only: None }
    }
}

/// This machine's cores (1 if unknown): the default of [`RunOptions::jobs`] and what the slots share.
fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs every unit of the plan that is not done, `options.jobs` at a time, each as soon as its input units are
/// done, taking ready units in plan order. Done units are skipped; a failed unit is recorded in `failed.json` and
/// the run goes on with the units that do not depend on it. Scratch folders of killed runs are removed first.
///
/// Errors (nothing has run then): the plan does not load, `jobs` is out of range, or a unit to run has a kind
/// with no runner. [`Error::Interrupted`] after an interrupt request ([`edirl_core::interrupt`]): no unit starts
/// after it, the units in flight finish or stop, and those cut short leave no record (they run again next time).
/// The observer sees [`Event`]s; pass `&mut |_| {}` for none.
pub fn run_all(
    store: &Store,
    registry: &Registry,
    options: &RunOptions,
    observer: &mut dyn FnMut(&Event),
) -> Result<Summary, Error> {
    let jobs = options.jobs;
    if jobs == 0 || jobs > MAX_JOBS {
        return Err(Error::Jobs { jobs, max: MAX_JOBS });
    }
    let plan = store.load_plan()?;
    store.clean_stale()?;
    let n = plan.units.len();
    let Selection { mut reports, done } = select(store, &plan, options.only.as_deref())?;
    let to_run: Vec<usize> = (0..n).filter(|&i| !done[i]).collect();
    // Every kind before any work: an unknown kind should not surface after hours of other units.
    let runners: Vec<Option<&dyn UnitRunner>> = plan
        .units
        .iter()
        .zip(&done)
        .map(|((id, spec), &d)| if d { Ok(None) } else { registry.require(id, &spec.kind).map(Some) })
        .collect::<Result<_, _>>()?;

    let deps: Vec<Vec<usize>> = (0..n).map(|i| plan.deps(i)).collect();
    let mut dependents = vec![Vec::new(); n];
    for (i, ds) in deps.iter().enumerate() {
        for &d in ds {
            dependents[d].push(i);
        }
    }
    let mut waiting: Vec<usize> = deps.iter().map(|ds| ds.iter().filter(|&&d| !done[d]).count()).collect();
    let mut ready: BTreeSet<usize> = to_run.iter().copied().filter(|&i| waiting[i] == 0).collect();
    observer(&Event::Planned { units: n, already_done: n - to_run.len(), to_run: to_run.len() });

    // One rayon pool per slot, and every unit on a plain thread of its own that `install`s into its slot's pool.
    // Not one shared pool with the units spawned on it: a pool thread that waits inside a unit's own `join` (its
    // environments stepped in parallel) steals whatever job is queued, a whole newly started unit included, and
    // cannot resume its own unit before the stolen one ends. That made a 105 s expert take 525 s, with the other
    // core idle meanwhile (the slot count forbade starting a third unit): seen in a gdb backtrace, 2026-12-25.
    let unit_threads = (cores() / jobs).max(1);
    let pools = (0..jobs)
        .map(|s| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(unit_threads)
                .thread_name(move |i| format!("edirl-unit-{s}.{i}"))
                .build()
                .map_err(|e| Error::Pool(e.to_string()))
        })
        .collect::<Result<Vec<_>, _>>()?;
    // A unit alone would leave `cores - unit_threads` cores idle for its whole run: it gets this pool instead.
    // Nothing can start beside it (units become ready only when one finishes), so the cores are never
    // oversubscribed, and a unit's results do not depend on its thread count.
    let alone_pool = (unit_threads < cores())
        .then(|| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(cores())
                .thread_name(|i| format!("edirl-unit-alone.{i}"))
                .build()
                .map_err(|e| Error::Pool(e.to_string()))
        })
        .transpose()?;
    let mut free_slots: Vec<usize> = (0..jobs).rev().collect();
    let (tx, rx) = mpsc::channel::<(usize, usize, Outcome, Option<f64>)>();
    let (mut in_flight, mut finished, mut blocked, mut seconds_sum) = (0usize, 0usize, 0usize, 0.0f64);
    let spawned = std::thread::scope(|scope| -> Result<(), Error> {
        loop {
            // After an interrupt request ([`edirl_core::interrupt`]) nothing new starts; the units in flight stop
            // at their next poll.
            while in_flight < jobs && !edirl_core::interrupt::requested() {
                let Some(i) = ready.pop_first() else { break };
                let (id, spec) = &plan.units[i];
                let Some(runner) = runners[i] else { continue };
                let slot = free_slots.pop().expect("a slot is free while fewer than `jobs` units are in flight");
                observer(&Event::Started { id: id.clone(), kind: spec.kind.clone() });
                let alone = in_flight == 0 && ready.is_empty();
                let pool = match &alone_pool {
                    Some(wide) if alone => wide,
                    _ => &pools[slot],
                };
                let tx = tx.clone();
                std::thread::Builder::new()
                    .name(format!("edirl-unit-{slot}"))
                    .spawn_scoped(scope, move || {
                        let (outcome, secs) =
                            catch_unwind(AssertUnwindSafe(|| pool.install(|| execute(store, id, spec, runner))))
                                .unwrap_or_else(|_| {
                                    (Outcome::Failed { message: "the executor panicked".into() }, None)
                                });
                        // The receiver lives until every unit in flight has reported.
                        let _ = tx.send((i, slot, outcome, secs));
                    })
                    .map_err(|e| Error::Pool(e.to_string()))?;
                in_flight += 1;
            }
            if in_flight == 0 {
                break;
            }
            let Ok((i, slot, outcome, secs)) = rx.recv() else { break };
            free_slots.push(slot);
            in_flight -= 1;
            finished += 1;
            seconds_sum += secs.unwrap_or(0.0);
            let (id, spec) = &plan.units[i];
            if outcome == Outcome::Done {
                for &j in &dependents[i] {
                    waiting[j] -= 1;
                    if waiting[j] == 0 && reports[j].is_none() {
                        ready.insert(j);
                    }
                }
            } else {
                // Everything downstream of a failure is blocked (it can never become ready in this run).
                let mut stack = dependents[i].clone();
                while let Some(j) = stack.pop() {
                    if reports[j].is_none() {
                        reports[j] =
                            Some(report(&plan.units[j].0, &plan.units[j].1, Outcome::Blocked { by: id.clone() }, None));
                        blocked += 1;
                        stack.extend(&dependents[j]);
                    }
                }
            }
            let r = report(id, spec, outcome, secs);
            reports[i] = Some(r.clone());
            let left = to_run.len() - finished - blocked;
            let eta_seconds =
                (finished > 0).then(|| seconds_sum / finished as f64 * left as f64 / left.clamp(1, jobs) as f64);
            observer(&Event::Finished {
                report: r,
                progress: Progress { finished, blocked, to_run: to_run.len(), eta_seconds },
            });
        }
        Ok(())
    });
    // A thread that could not start leaves the units already in flight to finish (the scope joins them) and
    // then fails the run: nothing is recorded for the unit that never started.
    spawned?;

    if edirl_core::interrupt::requested() {
        return Err(Error::Interrupted);
    }
    let units = reports
        .into_iter()
        .zip(&plan.units)
        .map(|(r, (id, spec))| {
            // Unreachable for a checked (acyclic) plan; kept so a bug shows as a failure, not a panic.
            r.unwrap_or_else(|| report(id, spec, Outcome::Failed { message: "never scheduled".into() }, None))
        })
        .collect();
    Ok(Summary { units })
}

/// Which units of a plan a run leaves alone: `reports[i]` is set (already done, or not requested) for those,
/// and `done[i]` says whether unit `i` needs no run (done, or not requested).
pub(crate) struct Selection {
    pub(crate) reports: Vec<Option<UnitReport>>,
    pub(crate) done: Vec<bool>,
}

/// The units a run skips: those done (checked against their hashes) and, with `only`, those neither requested
/// nor needed by a requested unit. Errors: a requested id not in the plan.
pub(crate) fn select(store: &Store, plan: &Plan, only: Option<&[UnitId]>) -> Result<Selection, Error> {
    let n = plan.units.len();
    let mut reports: Vec<Option<UnitReport>> = vec![None; n];
    let mut done = vec![false; n];
    for (i, (id, spec)) in plan.units.iter().enumerate() {
        if let Check::Done(r) = store.check(id) {
            done[i] = true;
            reports[i] = Some(report(id, spec, Outcome::AlreadyDone, Some(r.seconds)));
        }
    }
    if let Some(only) = only {
        // The requested units and everything they depend on; the rest waits for a later run.
        let mut needed = vec![false; n];
        let mut stack = Vec::new();
        for id in only {
            let i = plan.index.get(id).copied().ok_or_else(|| Error::UnknownUnit(id.clone()))?;
            stack.push(i);
        }
        while let Some(i) = stack.pop() {
            if !needed[i] {
                needed[i] = true;
                stack.extend(plan.deps(i));
            }
        }
        for i in 0..n {
            if !needed[i] && !done[i] {
                done[i] = true;
                reports[i] = Some(report(&plan.units[i].0, &plan.units[i].1, Outcome::NotRequested, None));
            }
        }
    }
    Ok(Selection { reports, done })
}

/// Runs exactly the unit `id` (for an outside scheduler that runs units one at a time, in dependency order).
/// A done unit is not run again ([`Outcome::AlreadyDone`]); a failing runner gives [`Outcome::Failed`].
///
/// Errors: the plan does not load, `id` is not in it, its kind has no runner, or an input unit is not done.
pub fn run_one(store: &Store, registry: &Registry, id: &UnitId) -> Result<UnitReport, Error> {
    let plan = store.load_plan()?;
    let i = *plan.index.get(id).ok_or_else(|| Error::UnknownUnit(id.clone()))?;
    let spec = &plan.units[i].1;
    if let Check::Done(r) = store.check(id) {
        return Ok(report(id, spec, Outcome::AlreadyDone, Some(r.seconds)));
    }
    let runner = registry.require(id, &spec.kind)?;
    for (name, input) in &spec.inputs {
        if let Some(dep) = input.unit_id() {
            if !matches!(store.check(dep), Check::Done(_)) {
                return Err(Error::InputNotDone { unit: id.clone(), input: name.clone(), needs: dep.clone() });
            }
        }
    }
    store.clean_stale()?;
    let (outcome, seconds) = execute(store, id, spec, runner);
    Ok(report(id, spec, outcome, seconds))
}

fn report(id: &UnitId, spec: &UnitSpec, outcome: Outcome, seconds: Option<f64>) -> UnitReport {
    UnitReport { id: id.clone(), kind: spec.kind.clone(), outcome, seconds }
}

/// Resolves a spec's inputs to files, checking that input units are done and input files have their hashes.
pub fn resolve_inputs(store: &Store, spec: &UnitSpec) -> Result<ResolvedInputs, Error> {
    let mut paths = BTreeMap::new();
    for (name, input) in &spec.inputs {
        let path = match input {
            InputRef::Unit { unit, file } => {
                let Check::Done(record) = store.check(unit) else {
                    return Err(Error::NotDone(unit.clone()));
                };
                if !record.outputs.contains_key(file) {
                    return Err(Error::MissingOutput {
                        unit: unit.clone(),
                        file: file.clone(),
                        input: Some(name.clone()),
                    });
                }
                store.unit_dir(unit).join(file)
            }
            InputRef::File { path, sha256 } => {
                let resolved = store.dir().join(path);
                let actual = sha256_file(&resolved)?;
                if &actual != sha256 {
                    return Err(Error::InputHash { path: resolved, expected: sha256.clone(), actual });
                }
                resolved
            }
        };
        paths.insert(name.clone(), path);
    }
    Ok(ResolvedInputs { paths })
}

/// Runs one unit in a fresh scratch folder and commits it. Never panics; any error is the unit's failure.
fn execute(store: &Store, id: &UnitId, spec: &UnitSpec, runner: &dyn UnitRunner) -> (Outcome, Option<f64>) {
    let scratch = store.scratch_dir(id, "partial");
    match execute_in(store, id, spec, runner, &scratch) {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&scratch);
            (Outcome::Failed { message: e.to_string() }, None)
        }
    }
}

fn execute_in(
    store: &Store,
    id: &UnitId,
    spec: &UnitSpec,
    runner: &dyn UnitRunner,
    scratch: &Path,
) -> Result<(Outcome, Option<f64>), Error> {
    std::fs::create_dir_all(scratch).map_err(|e| Error::io(scratch, e))?;
    let spec_json = serde_json::to_vec_pretty(spec).map_err(|e| Error::BadSpec(e.to_string()))?;
    std::fs::write(scratch.join(SPEC), spec_json).map_err(|e| Error::io(scratch.join(SPEC), e))?;
    let start = Instant::now();
    let ran = resolve_inputs(store, spec).map_err(|e| e.to_string()).and_then(|inputs| {
        catch_unwind(AssertUnwindSafe(|| runner.run(spec, &inputs, scratch)))
            .unwrap_or_else(|p| Err(format!("the runner panicked: {}", edirl_core::panic_message(&*p))))
    });
    let seconds = start.elapsed().as_secs_f64();
    let finished_at = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).ok().map(|d| d.as_secs_f64());
    let ran = ran.and_then(|result| match [DONE, FAILED].into_iter().find(|f| scratch.join(f).exists()) {
        Some(f) => Err(format!("the runner wrote {f}, which the store reserves")),
        None => Ok(result),
    });
    let base = Record {
        id: id.clone(),
        kind: spec.kind.clone(),
        status: Status::Ok,
        seconds,
        finished_at,
        outputs: BTreeMap::new(),
        result: None,
        error: None,
        host: host().to_string(),
        pid: std::process::id(),
    };
    let (record, file, outcome) = match ran {
        Ok(result) => {
            let outputs = hash_outputs(scratch)?;
            (Record { outputs, result, ..base }, DONE, Outcome::Done)
        }
        Err(_) if edirl_core::interrupt::requested() => {
            // Cut short by an interrupt request: nothing is recorded, so the next run starts it afresh.
            let _ = std::fs::remove_dir_all(scratch);
            return Ok((Outcome::Failed { message: edirl_core::interrupt::MESSAGE.into() }, None));
        }
        Err(message) => (
            Record { status: Status::Failed, error: Some(message.clone()), ..base },
            FAILED,
            Outcome::Failed { message },
        ),
    };
    let bytes = serde_json::to_vec_pretty(&record).map_err(|e| Error::BadSpec(e.to_string()))?;
    // done.json last, atomically: until the folder is renamed into place, nothing here counts as done.
    write_atomic(scratch, file, &bytes)?;
    store.commit(id, scratch)?;
    Ok((outcome, Some(seconds)))
}

/// Where a unit stands in a store.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum State {
    /// Some input unit is not done.
    Pending,
    /// Not done, and every input unit is done: it can run now.
    Ready,
    /// Done: `done.json` parses and every output has its recorded hash.
    Done,
    /// Its last run failed (`failed.json`); it runs again on the next run.
    Failed,
}

impl State {
    /// `pending`, `ready`, `done` or `failed`.
    pub fn as_str(self) -> &'static str {
        match self {
            State::Pending => "pending",
            State::Ready => "ready",
            State::Done => "done",
            State::Failed => "failed",
        }
    }
}

impl fmt::Display for State {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One unit's line in [`list`].
#[derive(Clone, Debug, PartialEq)]
pub struct UnitStatus {
    /// The unit.
    pub id: UnitId,
    /// Its kind.
    pub kind: String,
    /// Where it stands.
    pub state: State,
    /// The runner's seconds, for done and failed units.
    pub seconds: Option<f64>,
    /// Why a unit with a folder is not done (a corrupt output, ...), or a failed unit's message.
    pub note: Option<String>,
}

/// The state of every unit of the plan, in plan order.
pub fn list(store: &Store) -> Result<Vec<UnitStatus>, Error> {
    let plan = store.load_plan()?;
    let checks: Vec<Check> = plan.units.iter().map(|(id, _)| store.check(id)).collect();
    let done: Vec<bool> = checks.iter().map(|c| matches!(c, Check::Done(_))).collect();
    Ok(plan
        .units
        .iter()
        .zip(checks)
        .enumerate()
        .map(|(i, ((id, spec), check))| {
            let (state, seconds, note) = match check {
                Check::Done(r) => (State::Done, Some(r.seconds), None),
                Check::Failed(r) => (State::Failed, Some(r.seconds), r.error),
                Check::NotDone(note) => {
                    let ready = plan.deps(i).iter().all(|&d| done[d]);
                    (if ready { State::Ready } else { State::Pending }, None, note)
                }
            };
            UnitStatus { id: id.clone(), kind: spec.kind.clone(), state, seconds, note }
        })
        .collect())
}

/// [`list`] as a Markdown table, with a closing line of counts, for `edirl units list DIR`.
pub fn list_table(store: &Store) -> Result<String, Error> {
    use std::fmt::Write as _;
    let units = list(store)?;
    let mut s = String::from("| # | id | kind | state | seconds | note |\n|---|---|---|---|---|---|\n");
    for (i, u) in units.iter().enumerate() {
        let seconds = u.seconds.map_or(String::new(), |x| format!("{x:.2}"));
        let mut note: String = u.note.as_deref().unwrap_or("").lines().next().unwrap_or("").replace('|', "\\|");
        if note.chars().count() > 100 {
            note = note.chars().take(99).collect::<String>() + "…";
        }
        let _ = writeln!(s, "| {} | {} | {} | {} | {} | {} |", i + 1, u.id, u.kind, u.state.as_str(), seconds, note);
    }
    let count = |st| units.iter().filter(|u| u.state == st).count();
    let _ = writeln!(
        s,
        "\n{} units: {} done, {} ready, {} pending, {} failed",
        units.len(),
        count(State::Done),
        count(State::Ready),
        count(State::Pending),
        count(State::Failed)
    );
    Ok(s)
}
