//! Units of work: the expensive steps of an experiment (one AIRL run, one candidate design's policy
//! optimisation, one evaluation of a learned reward) as content-addressed units that survive `kill -9`.
//!
//! * A [`UnitSpec`] is a kind, a seed, JSON parameters and named inputs ([`InputRef`]: another unit's output
//!   file, or a file by SHA-256). Its [`UnitId`] is a hash of its canonical JSON, so it is the same on every
//!   machine, and a unit's dependencies are exactly the units its inputs name.
//! * A [`Store`] is a folder: `plan.jsonl` (the units, in the order added) and `units/<id>/` per finished unit,
//!   holding its outputs and, written last and atomically, `done.json` with every output's SHA-256. Runs happen
//!   in a scratch folder renamed into place at the end, so a killed run never looks done; a unit whose outputs
//!   no longer match their hashes is not done either, and runs again.
//! * A [`Registry`] maps kinds to [`UnitRunner`]s. [`run_all`] runs every unit that is not done, `jobs` at
//!   a time, each on its own thread and rayon pool as soon as its inputs are done; [`run_one`] runs one unit for
//!   an outside scheduler; [`list`] and [`list_table`] say where each unit stands.
//!
//! ```
//! use edirl_units::{run_all, Registry, ResolvedInputs, RunOptions, Store, UnitRunner, UnitSpec};
//! use serde_json::{json, Value};
//! use std::path::Path;
//!
//! /// A kind: doubles `params.x` and writes it to `out.json`.
//! struct Double;
//! impl UnitRunner for Double {
//!     fn run(&self, spec: &UnitSpec, _: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
//!         let x = spec.params["x"].as_f64().ok_or("params.x must be a number")?;
//!         std::fs::write(out.join("out.json"), json!({ "y": 2.0 * x }).to_string()).map_err(|e| e.to_string())?;
//!         Ok(Some(json!(2.0 * x)))
//!     }
//! }
//!
//! let dir = tempfile::tempdir().unwrap();
//! let store = Store::open(dir.path()).unwrap();
//! let registry = Registry::new().with("double", Double);
//! let a = store.add(&UnitSpec::new("double", 0, json!({ "x": 1.5 }))).unwrap();
//! let summary = run_all(&store, &registry, &RunOptions::with_jobs(2), &mut |_| {}).unwrap();
//! assert!(summary.all_done());
//! let out = std::fs::read_to_string(store.output(&a, "out.json").unwrap()).unwrap();
//! assert_eq!(out, r#"{"y":3.0}"#);
//! // A second run finds it done and runs nothing.
//! assert_eq!(run_all(&store, &registry, &RunOptions::default(), &mut |_| {}).unwrap().ran(), 0);
//! assert_eq!(store.done_record(&a).unwrap().result, Some(json!(3.0)));
//! ```
//!
//! # Wiring `edirl units list|run DIR` into a binary
//!
//! The crate has no command line of its own; a binary builds a [`Registry`] of its real kinds and calls:
//!
//! ```no_run
//! use edirl_units::{list_table, run_all, run_one, Event, Registry, RunOptions, Store, UnitId};
//!
//! fn units_command(args: &[String], registry: &Registry) -> Result<(), Box<dyn std::error::Error>> {
//!     match args {
//!         [cmd, dir] if cmd == "list" => print!("{}", list_table(&Store::open(dir)?)?),
//!         [cmd, dir, rest @ ..] if cmd == "run" => {
//!             let store = Store::open(dir)?;
//!             if let [id] = rest {
//!                 // One unit, for an outside scheduler (Ray, a job array...).
//!                 let report = run_one(&store, registry, &id.parse::<UnitId>()?)?;
//!                 println!("{}: {}", report.id, report.outcome);
//!             } else {
//!                 let summary = run_all(&store, registry, &RunOptions::default(), &mut |e| {
//!                     // An indicatif bar goes here: set_length(to_run) on Planned, inc(1) on Finished.
//!                     if let Event::Finished { report, progress } = e {
//!                         eprintln!("{}/{} {} {} eta {:?}", progress.finished, progress.to_run, report.id,
//!                             report.outcome, progress.eta_seconds);
//!                     }
//!                 })?;
//!                 println!("{summary}");
//!                 if !summary.all_done() { return Err("some units failed".into()); }
//!             }
//!         }
//!         _ => return Err("usage: edirl units list DIR | edirl units run DIR [ID]".into()),
//!     }
//!     Ok(())
//! }
//! ```
//!
//! # Distributed runs
//!
//! [`Backend`] is the seam: [`Backend::Local`] is [`run_all`]; [`Backend::External`] hands the needed, not-done
//! units in dependency order to a [`Launcher`] (a [`ProcessLauncher`] speaking JSON lines, such as the Ray
//! driver `python/edirl/ray_exec.py`, which runs each unit as `edirl units run DIR ID` on a worker) and
//! checks each reported success against the store ([`run_external`]).
//!
//! Nothing is shared in memory: a unit needs only its spec (from `plan.jsonl`) and its input files, named by
//! unit id or by hash. Another machine with the store's folder (or a copy of the input units' folders) computes
//! the same ids and can [`run_one`]; committing is a rename, so two machines racing on one unit both end with one
//! done folder. Scratch folders carry the host's name and only those of this host are cleaned up.

#![warn(missing_docs)]

mod backend;
mod error;
mod exec;
mod spec;
mod store;

pub use backend::{first_failure, run_external, Backend, Job, Launched, Launcher, ProcessLauncher};
pub use error::Error;
pub use exec::{
    list, list_table, resolve_inputs, run_all, run_one, Event, Outcome, Progress, Registry, ResolvedInputs, RunOptions,
    State, Summary, UnitReport, UnitRunner, UnitStatus, MAX_JOBS,
};
pub use spec::{sha256_bytes, sha256_file, InputRef, UnitId, UnitSpec, ID_HEX_LEN};
pub use store::{Record, Status, Store};
