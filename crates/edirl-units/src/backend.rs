//! Where units run: the local pool of [`run_all`](crate::run_all), or an outside [`Launcher`] (a Ray cluster, a
//! job array) that runs each unit as `edirl units run DIR ID` somewhere the store's folder is reachable.
//!
//! The seam is [`Backend`]: [`Backend::run`] takes the units asked for, computes those needed (the units asked for
//! and what they depend on) that are not done, and either runs them on local threads or hands them, in dependency
//! order and with their dependencies, to the launcher. The launcher runs a unit only once its dependencies have
//! succeeded and reports one [`Launched`] per unit that ran. Rust stays the judge of what is done: a unit counts
//! as done only if the store's `done.json` check passes after the launcher says it succeeded, so a worker that
//! wrote to a folder this machine cannot see shows up as a failed unit, not as a silent success.

use std::collections::HashMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::exec::{select, Event, Outcome, Progress, Registry, RunOptions, Summary, UnitReport};
use crate::spec::UnitId;
use crate::store::{Check, Store};
use crate::Error;

/// One unit handed to a [`Launcher`].
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Job {
    /// The unit.
    pub id: UnitId,
    /// Its kind (for messages; the worker reads the spec from the store's plan).
    pub kind: String,
    /// The units of the same batch it takes inputs from; it may run only once all of them succeeded. Its other
    /// input units are done already.
    pub deps: Vec<UnitId>,
}

/// What a launcher says about one unit it ran.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Launched {
    /// The worker exited successfully (the store decides whether the unit is done).
    Ok,
    /// The worker failed (after the launcher's retries), with its last line of output.
    Failed(String),
}

/// Runs units outside this process: `edirl units run DIR ID` on a cluster's workers, or anything else that makes
/// the unit done in the store.
///
/// `launch` gets a batch of jobs in dependency order (every job's `deps` come before it in the slice). It must
/// run a job only after every one of its `deps` was reported [`Launched::Ok`], must not run a job whose
/// dependency failed, and calls `report` once per job that ran, as they finish (from the calling thread). It may
/// run independent jobs at once. An `Err` means the launcher itself broke (it cannot start, the cluster is
/// unreachable); a unit that fails is a [`Launched::Failed`] report, not an error.
pub trait Launcher: Sync {
    /// Runs a batch of jobs and reports each one that ran.
    fn launch(&self, store: &Store, jobs: &[Job], report: &mut dyn FnMut(&UnitId, Launched)) -> Result<(), String>;
}

/// Where [`Backend::run`] runs units.
#[derive(Clone, Copy)]
pub enum Backend<'a> {
    /// On this machine: [`run_all`](crate::run_all) on `jobs` threads.
    Local {
        /// Units at once (1 to [`MAX_JOBS`](crate::MAX_JOBS)).
        jobs: usize,
    },
    /// On an outside launcher (see [`Launcher`]).
    External(&'a dyn Launcher),
    /// Nowhere: the units asked for (and what they depend on) must be done already, else
    /// [`Error::NotRun`]. For reading off what a run has finished (a report of a run that was killed) without
    /// computing anything.
    ReportOnly,
}

impl fmt::Debug for Backend<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Backend::Local { jobs } => f.debug_struct("Local").field("jobs", jobs).finish(),
            Backend::External(_) => f.write_str("External"),
            Backend::ReportOnly => f.write_str("ReportOnly"),
        }
    }
}

impl Backend<'_> {
    /// Runs the units `only` names (and what they depend on; `None`: the whole plan) that are not done, and
    /// reports on every unit of the plan as [`run_all`](crate::run_all) does. The local backend *is*
    /// [`run_all`](crate::run_all); the external one is [`run_external`].
    pub fn run(
        &self,
        store: &Store,
        registry: &Registry,
        only: Option<Vec<UnitId>>,
        observer: &mut dyn FnMut(&Event),
    ) -> Result<Summary, Error> {
        match self {
            Backend::Local { jobs } => {
                let opts = RunOptions { jobs: *jobs, only };
                crate::run_all(store, registry, &opts, observer)
            }
            Backend::External(l) => run_external(store, registry, *l, only.as_deref(), observer),
            Backend::ReportOnly => {
                let plan = store.load_plan()?;
                let sel = select(store, &plan, only.as_deref())?;
                let missing: Vec<usize> = (0..plan.units.len()).filter(|&i| sel.reports[i].is_none()).collect();
                match missing.first() {
                    Some(&i) => Err(Error::NotRun {
                        missing: missing.len(),
                        first: plan.units[i].0.clone(),
                        kind: plan.units[i].1.kind.clone(),
                    }),
                    None => Ok(Summary { units: sel.reports.into_iter().flatten().collect() }),
                }
            }
        }
    }
}

/// Runs the needed, not-done units of the plan (those `only` names and what they depend on; `None`: all) on
/// `launcher`, as one batch in plan order (which is dependency order). Scratch folders of killed local runs are
/// removed first; every kind must have a runner in `registry` (checked before anything is launched, as
/// [`run_all`](crate::run_all) does, although the runners run elsewhere).
///
/// Outcomes: a unit the launcher reports [`Launched::Ok`] is [`Outcome::Done`] if the store now holds it done
/// (else failed, with a message that asks whether the folder is shared with the workers); a [`Launched::Failed`]
/// is [`Outcome::Failed`]; the units downstream of a failure are [`Outcome::Blocked`]; a unit the launcher never
/// reported is failed ("the launcher did not report it"). Reports for units not in the batch are ignored.
/// [`Error::Interrupted`] after an interrupt request ([`edirl_core::interrupt`]): nothing is launched after it,
/// and a [`ProcessLauncher`] asks its process to cancel the batch's unfinished units.
pub fn run_external(
    store: &Store,
    registry: &Registry,
    launcher: &dyn Launcher,
    only: Option<&[UnitId]>,
    observer: &mut dyn FnMut(&Event),
) -> Result<Summary, Error> {
    let plan = store.load_plan()?;
    store.clean_stale()?;
    let sel = select(store, &plan, only)?;
    let n = plan.units.len();
    let to_run: Vec<usize> = (0..n).filter(|&i| sel.reports[i].is_none()).collect();
    for &i in &to_run {
        let (id, spec) = &plan.units[i];
        registry.require(id, &spec.kind)?;
    }
    let mut reports = sel.reports;
    // A job's deps: its input units that are in this batch (the others are done).
    let jobs: Vec<Job> = to_run
        .iter()
        .map(|&i| Job {
            id: plan.units[i].0.clone(),
            kind: plan.units[i].1.kind.clone(),
            deps: plan.deps(i).into_iter().filter(|&d| reports[d].is_none()).map(|d| plan.units[d].0.clone()).collect(),
        })
        .collect();
    observer(&Event::Planned { units: n, already_done: n - to_run.len(), to_run: to_run.len() });
    if jobs.is_empty() {
        return Ok(finish(&plan.units, reports));
    }
    if edirl_core::interrupt::requested() {
        return Err(Error::Interrupted);
    }

    let pos: HashMap<&UnitId, usize> = to_run.iter().enumerate().map(|(k, &i)| (&plan.units[i].0, k)).collect();
    let mut dependents: Vec<Vec<usize>> = vec![Vec::new(); jobs.len()];
    let mut waiting: Vec<usize> = vec![0; jobs.len()];
    for (k, job) in jobs.iter().enumerate() {
        for d in &job.deps {
            dependents[pos[d]].push(k);
            waiting[k] += 1;
        }
    }
    for (k, job) in jobs.iter().enumerate() {
        if waiting[k] == 0 {
            observer(&Event::Started { id: job.id.clone(), kind: job.kind.clone() });
        }
    }
    let (mut finished, mut blocked, mut seconds_sum) = (0usize, 0usize, 0.0f64);
    let mut reported = vec![false; jobs.len()];
    let mut on_report = |id: &UnitId, launched: Launched| {
        let Some(&k) = pos.get(id) else { return };
        // Twice, or for a unit already blocked by a failure seen here: the first word stands.
        if reported[k] || reports[to_run[k]].is_some() {
            return;
        }
        reported[k] = true;
        let i = to_run[k];
        let (uid, spec) = &plan.units[i];
        let (outcome, seconds) = match launched {
            Launched::Ok => match store.check(uid) {
                Check::Done(r) => (Outcome::Done, Some(r.seconds)),
                _ => (
                    Outcome::Failed {
                        message: format!(
                            "the launcher reported success, but {} holds no done unit (is the folder shared with \
                             the workers?)",
                            store.unit_dir(uid).display()
                        ),
                    },
                    None,
                ),
            },
            Launched::Failed(message) => (Outcome::Failed { message }, None),
        };
        finished += 1;
        seconds_sum += seconds.unwrap_or(0.0);
        let mut now_ready = Vec::new();
        if outcome == Outcome::Done {
            for &j in &dependents[k] {
                waiting[j] -= 1;
                if waiting[j] == 0 && reports[to_run[j]].is_none() {
                    now_ready.push(j);
                }
            }
        } else {
            let mut stack = dependents[k].clone();
            while let Some(j) = stack.pop() {
                let ij = to_run[j];
                if reports[ij].is_none() {
                    let (jid, jspec) = &plan.units[ij];
                    reports[ij] = Some(UnitReport {
                        id: jid.clone(),
                        kind: jspec.kind.clone(),
                        outcome: Outcome::Blocked { by: uid.clone() },
                        seconds: None,
                    });
                    blocked += 1;
                    stack.extend(&dependents[j]);
                }
            }
        }
        let r = UnitReport { id: uid.clone(), kind: spec.kind.clone(), outcome, seconds };
        reports[i] = Some(r.clone());
        let left = to_run.len().saturating_sub(finished + blocked);
        // The launcher's parallelism is unknown here: the estimate is the sequential one.
        let eta_seconds = (finished > 0).then(|| seconds_sum / finished as f64 * left as f64);
        observer(&Event::Finished {
            report: r,
            progress: Progress { finished, blocked, to_run: to_run.len(), eta_seconds },
        });
        for j in now_ready {
            observer(&Event::Started { id: jobs[j].id.clone(), kind: jobs[j].kind.clone() });
        }
    };
    let launched = launcher.launch(store, &jobs, &mut on_report);
    if edirl_core::interrupt::requested() {
        // The launcher cancelled what had not finished: those units left no record. The interrupt wins over the
        // launcher's own error: a launcher may die while it cancels (a Ray driver was seen to exit with status 1 in
        // the middle of its shutdown), and what the user asked for is what happened. A worker that still finishes
        // a unit after that writes it atomically and by content, so a rerun finds it done or runs it again.
        return Err(Error::Interrupted);
    }
    launched.map_err(Error::Launcher)?;
    for &i in &to_run {
        if reports[i].is_none() {
            let (id, spec) = &plan.units[i];
            reports[i] = Some(UnitReport {
                id: id.clone(),
                kind: spec.kind.clone(),
                outcome: Outcome::Failed { message: "the launcher did not report it".into() },
                seconds: None,
            });
        }
    }
    Ok(finish(&plan.units, reports))
}

fn finish(units: &[(UnitId, crate::UnitSpec)], reports: Vec<Option<UnitReport>>) -> Summary {
    let units = reports
        .into_iter()
        .zip(units)
        .map(|(r, (id, spec))| {
            r.unwrap_or_else(|| UnitReport {
                id: id.clone(),
                kind: spec.kind.clone(),
                outcome: Outcome::Failed { message: "never scheduled".into() },
                seconds: None,
            })
        })
        .collect();
    Summary { units }
}

/// The first unit of a summary that is neither done nor left for later, as one line naming it: `unit ID (KIND):
/// failed: MESSAGE` (or `blocked by failed unit ...`). `None` if every unit is done or not requested.
pub fn first_failure(summary: &Summary) -> Option<String> {
    // A failure is more telling than the units it blocked, so failures come first.
    let failed = summary.units.iter().find(|u| matches!(u.outcome, Outcome::Failed { .. }));
    let other = || summary.units.iter().find(|u| matches!(u.outcome, Outcome::Blocked { .. }));
    failed.or_else(other).map(|u| format!("unit {} ({}): {}", u.id, u.kind, u.outcome.to_string().replace('\n', " ")))
}

/// A line of the launcher protocol from the launcher (see [`ProcessLauncher`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
enum Message {
    /// The launcher is up (a cluster reached).
    Ready {
        #[serde(default)]
        cpus: Option<f64>,
    },
    /// A unit ran.
    Finished {
        id: UnitId,
        ok: bool,
        #[serde(default)]
        error: Option<String>,
    },
    /// Every unit of the batch ran or was blocked.
    BatchDone,
    /// The launcher cannot go on.
    Error { message: String },
}

/// Parses one line of the launcher's stdout; `None` for anything that is not a protocol message (a library
/// printing to stdout must not break the run).
fn parse_message(line: &str) -> Option<Message> {
    let line = line.trim();
    if !line.starts_with('{') {
        return None;
    }
    serde_json::from_str(line).ok()
}

/// The request of one batch, as the line written to the launcher's stdin.
fn batch_line(jobs: &[Job]) -> String {
    #[derive(Serialize)]
    struct Batch<'a> {
        jobs: &'a [Job],
    }
    let mut s = serde_json::to_string(&Batch { jobs }).expect("jobs serialise");
    s.push('\n');
    s
}

pub use process::ProcessLauncher;

mod process {
    use super::{batch_line, parse_message, Job, Launched, Launcher, Message};
    use crate::spec::UnitId;
    use crate::store::Store;
    use std::collections::VecDeque;
    use std::io::{BufRead, BufReader, Write};
    use std::process::{Child, ChildStdin, Command, Stdio};
    use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
    use std::sync::{Arc, Mutex};
    use std::time::Duration;

    /// How often a launcher waiting for its process's next line checks for an interrupt request.
    const POLL: Duration = Duration::from_millis(100);

    /// A [`Launcher`] that is a long-lived child process speaking JSON lines (the Ray driver is one):
    ///
    /// * the process writes `{"event": "ready", "cpus": N}` when it is up, or `{"event": "error", "message":
    ///   "..."}` and exits;
    /// * per batch, this side writes one line `{"jobs": [{"id", "kind", "deps"}, ...]}` to its stdin; the process
    ///   answers `{"event": "finished", "id": ID, "ok": true|false, "error": "..."}` per unit that ran, then
    ///   `{"event": "batch_done"}`;
    /// * after an interrupt request ([`edirl_core::interrupt`]) during a batch, this side writes `{"cancel":
    ///   true}`: the process cancels the units not finished (they leave no record), reports those that finished
    ///   meanwhile and ends the batch with `batch_done`;
    /// * closing its stdin asks it to exit.
    ///
    /// Other stdout lines are ignored; stderr is kept (its last lines name the cause when the process dies). The
    /// process starts on the first batch and serves every later batch (one cluster connection per run).
    pub struct ProcessLauncher {
        program: String,
        command: Mutex<Option<Command>>,
        session: Mutex<Option<Session>>,
    }

    struct Session {
        child: Child,
        stdin: Option<ChildStdin>,
        /// The process's stdout lines, read on their own thread so the wait can check for interrupts.
        lines: Receiver<std::io::Result<String>>,
        stderr: Arc<Mutex<VecDeque<String>>>,
        cpus: Option<f64>,
        /// Whether this batch's cancel request has been written.
        cancelled: bool,
    }

    impl ProcessLauncher {
        /// A launcher that runs `command` (started on the first batch). `program` names it in errors.
        pub fn new(program: impl Into<String>, command: Command) -> ProcessLauncher {
            ProcessLauncher { program: program.into(), command: Mutex::new(Some(command)), session: Mutex::new(None) }
        }

        /// Starts the process now (instead of on the first batch) and waits for it to be ready; returns the CPUs it
        /// reported, if any.
        pub fn start(&self) -> Result<Option<f64>, String> {
            let mut guard = self.session.lock().map_err(|_| "the launcher's lock is poisoned".to_string())?;
            if guard.is_none() {
                *guard = Some(self.spawn()?);
            }
            Ok(guard.as_ref().and_then(|s| s.cpus))
        }

        fn spawn(&self) -> Result<Session, String> {
            let mut cmd = self
                .command
                .lock()
                .map_err(|_| "the launcher's lock is poisoned".to_string())?
                .take()
                .ok_or_else(|| format!("{}: the launcher exited and cannot be restarted", self.program))?;
            let mut child = cmd
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .map_err(|e| format!("{}: cannot start it: {e}", self.program))?;
            let stderr = Arc::new(Mutex::new(VecDeque::new()));
            if let Some(err) = child.stderr.take() {
                let tail = stderr.clone();
                // Detached: daemons the launcher starts may hold its stderr open after it exits.
                std::thread::spawn(move || {
                    for line in BufReader::new(err).lines().map_while(Result::ok) {
                        if let Ok(mut t) = tail.lock() {
                            if t.len() == 20 {
                                t.pop_front();
                            }
                            t.push_back(line);
                        }
                    }
                });
            }
            let stdin = child.stdin.take();
            let stdout = child.stdout.take().ok_or("no stdout")?;
            let (tx, lines) = mpsc::channel();
            std::thread::spawn(move || {
                for line in BufReader::new(stdout).lines() {
                    let end = line.is_err();
                    if tx.send(line).is_err() || end {
                        break;
                    }
                }
            });
            let mut s = Session { child, stdin, lines, stderr, cpus: None, cancelled: false };
            match self.next(&mut s)? {
                Message::Ready { cpus } => {
                    s.cpus = cpus;
                    Ok(s)
                }
                other => Err(format!("{}: expected a ready message first, got {other:?}", self.program)),
            }
        }

        /// The next protocol message; the process's end (or an error message) is an error.
        fn next(&self, s: &mut Session) -> Result<Message, String> {
            loop {
                match s.lines.recv_timeout(POLL) {
                    Ok(Ok(line)) => match parse_message(&line) {
                        Some(Message::Error { message }) => return Err(message),
                        Some(m) => return Ok(m),
                        None => continue,
                    },
                    Ok(Err(e)) => return Err(format!("{}: reading its output: {e}", self.program)),
                    Err(RecvTimeoutError::Timeout) => {
                        if edirl_core::interrupt::requested() && !s.cancelled {
                            s.cancelled = true;
                            // A process that died meanwhile shows up as the end of its output.
                            if let Some(stdin) = s.stdin.as_mut() {
                                let _ = stdin.write_all(b"{\"cancel\": true}\n").and_then(|_| stdin.flush());
                            }
                        }
                    }
                    Err(RecvTimeoutError::Disconnected) => {
                        let status = s.child.wait().map(|st| st.to_string()).unwrap_or_else(|e| e.to_string());
                        // Give the stderr thread a moment to drain what the process printed last.
                        std::thread::sleep(std::time::Duration::from_millis(100));
                        let tail = s.stderr.lock().map(|t| t.iter().rev().find(|l| !l.trim().is_empty()).cloned());
                        let last = tail.ok().flatten().map_or(String::new(), |l| format!(": {}", l.trim()));
                        return Err(format!("{} exited ({status}){last}", self.program));
                    }
                }
            }
        }
    }

    impl Launcher for ProcessLauncher {
        fn launch(
            &self,
            _store: &Store,
            jobs: &[Job],
            report: &mut dyn FnMut(&UnitId, Launched),
        ) -> Result<(), String> {
            let mut guard = self.session.lock().map_err(|_| "the launcher's lock is poisoned".to_string())?;
            if guard.is_none() {
                *guard = Some(self.spawn()?);
            }
            let s = guard.as_mut().expect("just set");
            s.cancelled = false;
            let line = batch_line(jobs);
            let stdin = s.stdin.as_mut().ok_or("the launcher's stdin is closed")?;
            if let Err(e) = stdin.write_all(line.as_bytes()).and_then(|_| stdin.flush()) {
                // It died: its own last words say more than the broken pipe.
                return Err(self.next(s).err().unwrap_or_else(|| format!("{}: {e}", self.program)));
            }
            loop {
                match self.next(s) {
                    Ok(Message::Finished { id, ok, error }) => {
                        let l = if ok {
                            Launched::Ok
                        } else {
                            Launched::Failed(error.unwrap_or_else(|| "the worker failed".into()))
                        };
                        report(&id, l);
                    }
                    Ok(Message::BatchDone) => return Ok(()),
                    Ok(Message::Ready { .. }) => continue,
                    Ok(Message::Error { message }) | Err(message) => {
                        // Not restartable: a half-served batch would be ambiguous.
                        *guard = None;
                        return Err(message);
                    }
                }
            }
        }
    }

    impl Drop for ProcessLauncher {
        fn drop(&mut self) {
            if let Ok(mut g) = self.session.lock() {
                if let Some(mut s) = g.take() {
                    // EOF on stdin asks it to shut down (and a local cluster with it).
                    drop(s.stdin.take());
                    let _ = s.child.wait();
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    #[test]
    fn protocol_lines_parse_and_noise_is_ignored() {
        let id = "0123456789abcdef0123456789abcdef";
        assert_eq!(parse_message(r#"{"event":"ready","cpus":2}"#), Some(Message::Ready { cpus: Some(2.0) }));
        assert_eq!(
            parse_message(&format!(r#"{{"event":"finished","id":"{id}","ok":false,"error":"boom"}}"#)),
            Some(Message::Finished { id: id.parse().unwrap(), ok: false, error: Some("boom".into()) })
        );
        assert_eq!(parse_message(r#" {"event":"batch_done"} "#), Some(Message::BatchDone));
        assert_eq!(
            parse_message(r#"{"event":"error","message":"ray is not installed"}"#),
            Some(Message::Error { message: "ray is not installed".into() })
        );
        assert_eq!(parse_message("2026-12-15 INFO worker.py -- Started a local Ray instance."), None);
        assert_eq!(parse_message(r#"{"event":"finished","id":"not-an-id","ok":true}"#), None);
        assert_eq!(parse_message(r#"{"something":"else"}"#), None);
    }

    #[test]
    fn the_batch_line_carries_ids_kinds_and_deps() {
        let a: UnitId = "a".repeat(32).parse().unwrap();
        let b: UnitId = "b".repeat(32).parse().unwrap();
        let jobs = vec![
            Job { id: a.clone(), kind: "expert".into(), deps: vec![] },
            Job { id: b.clone(), kind: "airl".into(), deps: vec![a.clone()] },
        ];
        let line = batch_line(&jobs);
        assert!(line.ends_with('\n') && !line.trim_end().contains('\n'));
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        assert_eq!(v["jobs"][1]["deps"][0], a.as_str());
        assert_eq!(v["jobs"][1]["kind"], "airl");
        let _: BTreeMap<String, serde_json::Value> = serde_json::from_str(&line).unwrap();
    }
}
