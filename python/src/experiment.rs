//! The paper's continuous experiment (ED-AIRL, DR-AIRL, AIRL, GAIL, BC, RIME; Table 1) from Python: the same
//! code as `edirl continuous`, in-process, with the CLI's argument checks, returning `report.json`.

use clap::Parser;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use std::path::PathBuf;

/// `edirl continuous`'s arguments, parsed by clap from the keyword arguments so that a bad value gets the same
/// one-line message as on the command line.
#[derive(Parser)]
#[command(name = "continuous_experiment", no_binary_name = true, disable_help_flag = true)]
struct Cmd {
    #[command(flatten)]
    args: edirl_mujoco::continuous::ContinuousArgs,
}

/// Run (or continue) the continuous experiment into `out` and return its report (`report.json` as Python
/// objects: the Table-1 rows, every run with its selections, the unit costs).
///
/// Every expensive step is a content-addressed unit of work in `out`: interrupt the process at any moment and
/// call again with the same arguments to continue; finished units are never rerun. `executor="ray"` runs the
/// units on a Ray cluster (`address`, default `$RAY_ADDRESS` or a local instance) and needs `ray_binary`, the
/// `edirl` CLI binary every worker runs (the Python package does not ship one). The GIL is released while it
/// runs. `report_only=True` runs nothing and returns the report of what `out` holds (`edirl continuous
/// --report-only`: after a killed run, a partial report whose `stopped` and `incomplete` say what is missing;
/// with it, a partial report is returned, not raised). Errors: `ValueError` for bad arguments (naming the flag),
/// `RuntimeError` for a failed run (naming the unit or file), or a partial one without `report_only`.
#[pyfunction]
#[pyo3(signature = (
    out, *, task="maze", methods="ed,dr,airl", seeds=3, profile="small", seed=0, config=None, budget=false,
    jobs=None, executor="local", address=None, ray_binary=None, ray_python=None, quiet=false, report_only=false
))]
#[allow(clippy::too_many_arguments)]
pub fn continuous_experiment(
    py: Python<'_>,
    out: PathBuf,
    task: &str,
    methods: &str,
    seeds: u64,
    profile: &str,
    seed: u64,
    config: Option<PathBuf>,
    budget: bool,
    jobs: Option<usize>,
    executor: &str,
    address: Option<String>,
    ray_binary: Option<PathBuf>,
    ray_python: Option<PathBuf>,
    quiet: bool,
    report_only: bool,
) -> PyResult<PyObject> {
    if executor == "ray" && ray_binary.is_none() {
        return Err(PyValueError::new_err(
            "ray_binary: with executor=\"ray\", the path of the edirl CLI binary that every worker runs (the Python \
             package does not ship one)",
        ));
    }
    let mut argv: Vec<String> = vec![
        "--out".into(),
        out.display().to_string(),
        "--task".into(),
        task.into(),
        "--methods".into(),
        methods.into(),
        "--seeds".into(),
        seeds.to_string(),
        "--profile".into(),
        profile.into(),
        "--executor".into(),
        executor.into(),
    ];
    let mut opt = |flag: &str, v: Option<String>| {
        if let Some(v) = v {
            argv.push(flag.into());
            argv.push(v);
        }
    };
    opt("--config", config.map(|p| p.display().to_string()));
    opt("--jobs", jobs.map(|j| j.to_string()));
    opt("--address", address);
    opt("--ray-binary", ray_binary.map(|p| p.display().to_string()));
    opt("--ray-python", ray_python.map(|p| p.display().to_string()));
    if budget {
        argv.push("--budget".into());
    }
    if report_only {
        argv.push("--report-only".into());
    }
    let cmd = Cmd::try_parse_from(&argv).map_err(|e| {
        let text = e.to_string();
        PyValueError::new_err(text.lines().next().unwrap_or("bad arguments").trim_start_matches("error: ").to_string())
    })?;
    let partial = crate::interrupt::interruptible(py, || {
        edirl_mujoco::continuous::run_continuous_outcome(cmd.args, seed, quiet, false)
    })?
    .map_err(PyRuntimeError::new_err)?;
    if let (Some(why), false) = (partial, report_only) {
        return Err(PyRuntimeError::new_err(why));
    }
    let path = out.join("report.json");
    let text =
        std::fs::read_to_string(&path).map_err(|e| PyRuntimeError::new_err(format!("{}: {e}", path.display())))?;
    py.import("json")?.call_method1("loads", (text,)).map(|o| o.unbind())
}
