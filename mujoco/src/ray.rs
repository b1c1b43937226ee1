//! `--executor local|ray` of `edirl continuous` and `edirl units run`: where the units of work run.
//!
//! `ray` runs each unit as one Ray task of one CPU that executes `edirl units run OUT ID` on a worker. The Ray
//! driver is `python/edirl/ray_exec.py`, compiled into this binary and started as `PYTHON -c <driver>`, so the
//! binary and a Python with `ray` are all the machine that starts the run needs; the workers need `ray`, this
//! binary at the same path (`--ray-binary`, default: the running binary) and the output folder at the same path
//! (a shared filesystem, or object storage mounted there). Outcomes come back as JSON lines
//! ([`edirl_units::ProcessLauncher`]), and a unit counts as done only once its `done.json` is in the folder.

use std::path::{Path, PathBuf};
use std::process::Command;

use edirl_units::{Backend, ProcessLauncher};

/// The Ray driver (the same file the Python package ships as `edirl.ray_exec`).
pub const RAY_DRIVER: &str = include_str!("../../python/edirl/ray_exec.py");

/// The executor flags.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ExecutorArgs {
    /// Where units run: local (this machine, --jobs at once) | ray (one Ray task of one CPU per unit).
    #[arg(long, default_value = "local")]
    pub executor: String,
    /// With --executor ray: the cluster (ray://HEAD:10001, HEAD:6379 or auto), or local for a local instance on
    /// loopback with --jobs CPUs. Default: $RAY_ADDRESS, else local.
    #[arg(long)]
    pub address: Option<String>,
    /// With --executor ray: the Python with ray installed that drives the run (default: python3).
    #[arg(long)]
    pub ray_python: Option<PathBuf>,
    /// With --executor ray: the edirl binary the workers run, installed at this path on every worker (default:
    /// this binary).
    #[arg(long)]
    pub ray_binary: Option<PathBuf>,
}

/// A resolved executor: owns the Ray driver's process while the run lasts.
pub enum Executor {
    /// This machine's threads.
    Local {
        /// Units at once.
        jobs: usize,
    },
    /// A Ray driver process.
    Ray(Box<ProcessLauncher>),
}

impl Executor {
    /// The backend to hand to the units' executor.
    pub fn backend(&self) -> Backend<'_> {
        match self {
            Executor::Local { jobs } => Backend::Local { jobs: *jobs },
            Executor::Ray(l) => Backend::External(l.as_ref()),
        }
    }
}

fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

impl ExecutorArgs {
    /// Checks the flags (each error is one line naming the flag) and builds the executor for the output folder
    /// `out`. Nothing starts yet: the Ray driver starts with the first units to run.
    pub fn resolve(&self, jobs: Option<usize>, out: &Path) -> Result<Executor, String> {
        if let Some(j) = jobs {
            if j == 0 || j > edirl_units::MAX_JOBS {
                return Err(format!("--jobs: {j}; it must be in 1..={}", edirl_units::MAX_JOBS));
            }
        }
        match self.executor.as_str() {
            "local" => {
                for (flag, given) in [
                    ("--address", self.address.is_some()),
                    ("--ray-python", self.ray_python.is_some()),
                    ("--ray-binary", self.ray_binary.is_some()),
                ] {
                    if given {
                        return Err(format!("{flag}: only with --executor ray (the executor is local)"));
                    }
                }
                Ok(Executor::Local { jobs: jobs.unwrap_or_else(default_jobs) })
            }
            "ray" => {
                let address = match &self.address {
                    Some(a) if a.trim().is_empty() => return Err("--address: empty".into()),
                    Some(a) => a.clone(),
                    None => std::env::var("RAY_ADDRESS").ok().filter(|a| !a.is_empty()).unwrap_or("local".into()),
                };
                if address != "local" && jobs.is_some() {
                    return Err(format!(
                        "--jobs: with --executor ray and the cluster {address}, the cluster's CPUs decide how many \
                         units run at once; drop --jobs"
                    ));
                }
                let binary = match &self.ray_binary {
                    Some(b) => {
                        if !b.is_file() {
                            return Err(format!("--ray-binary: {}: not a file", b.display()));
                        }
                        std::path::absolute(b).map_err(|e| format!("--ray-binary: {}: {e}", b.display()))?
                    }
                    None => {
                        std::env::current_exe().map_err(|e| format!("--ray-binary: cannot find this binary: {e}"))?
                    }
                };
                let python = self.ray_python.clone().unwrap_or_else(|| PathBuf::from("python3"));
                let dir = std::path::absolute(out).map_err(|e| format!("{}: {e}", out.display()))?;
                let mut cmd = Command::new(&python);
                cmd.arg("-c")
                    .arg(RAY_DRIVER)
                    .arg("--address")
                    .arg(&address)
                    .arg("--binary")
                    .arg(&binary)
                    .arg("--dir")
                    .arg(&dir);
                if address == "local" {
                    cmd.arg("--num-cpus").arg(jobs.unwrap_or_else(default_jobs).to_string());
                }
                let name = format!("--ray-python {}", python.display());
                Ok(Executor::Ray(Box::new(ProcessLauncher::new(name, cmd))))
            }
            other => Err(format!("--executor: {other:?} (expected local or ray)")),
        }
    }
}
