//! The `expert` commands (user documentation, the demonstration format and the embedding example: [`crate::cli`],
//! whose path re-exports them). One file per concern:
//! * here: the clap arguments ([`ExpertCommand`]), the dispatch ([`run_expert`], [`run_expert_with`]) and the
//!   atomic writer the commands share;
//! * `task.rs`: [`ExpertTask`] and its PPO presets, design specs (`base`, `SET:ID`) and `--config` merging;
//! * `train.rs`: `expert train` (resumable PPO training, checkpoints, records);
//! * `rollouts.rs`: `expert rollouts` (demonstrations as JSON Lines / .npz);
//! * `all.rs`: `expert all` (an expert per design and the random/expert levels);
//! * `plot.rs`: the learning-curve figure (`expert plot` and the end of `train`).
// The clap help texts below name placeholders like <task> and <set>, which rustdoc would read as HTML.
#![allow(rustdoc::invalid_html_tags)]

use std::path::{Path, PathBuf};

use clap::Subcommand;

mod all;
mod plot;
mod rollouts;
mod task;
mod train;

pub use task::ExpertTask;
pub(crate) use task::{parse_design_spec, parse_maze_design_spec, set_design_keys};

use all::all_designs;
use plot::replot;
use rollouts::rollouts;
use train::train;

/// The `expert` subcommands. Arguments are the same in `edirl expert` and `edirl-mujoco expert`.
#[derive(Debug, Clone, Subcommand)]
pub enum ExpertCommand {
    /// Trains a PPO expert on one design. Writes DIR/policy.json (GaussianPolicy with its observation normaliser),
    /// DIR/curve.csv and DIR/curve.png (episode return vs env steps), DIR/checkpoint.json (the complete trainer
    /// state: `edirl_learn::Checkpoint`) and DIR/train.json (task, design, config, seed, steps done, complete).
    /// After every PPO update checkpoint.json, policy.json, curve.csv and then train.json are rewritten atomically
    /// (temp file + rename), so an interrupted run loses at most one update.
    Train {
        /// hopper | halfcheetah | swimmer | ant | walker | maze (the continuous point-mass maze)
        #[arg(long)]
        task: String,
        /// SET:ID, where SET is a published design file (reference-env-sets/<task>/{demo,test}.json) and ID a key
        /// in it; or `base` for the unmodified model (for the maze: no walls, the same as maze/demo.json:0).
        #[arg(long)]
        design: String,
        /// The run folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Environment steps (overrides `total_timesteps` of the config).
        #[arg(long)]
        steps: Option<u64>,
        /// JSON object of PpoConfig fields overriding the per-task defaults (`ExpertTask::ppo_defaults`: SB3's for
        /// the MuJoCo tasks, Swimmer gamma 0.9999; the reference's expert settings for the maze).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Continue in DIR: a finished run with the same task, design, config and seed is left alone; an
        /// interrupted one continues from checkpoint.json exactly (bitwise the run that was not interrupted: the
        /// networks, Adam moments, normalisers, random streams and the simulations' states are all restored).
        #[arg(long)]
        resume: bool,
        /// Stop after this many PPO updates in this invocation (the run stays incomplete; `--resume` continues
        /// it). For running a long training in slices.
        #[arg(long)]
        max_updates: Option<usize>,
        /// Hopper, Walker2d, Ant: no early termination when the robot falls (fixed 1000-step episodes), as
        /// `edirl continuous` trains its experts and evaluations and `airl train --fixed-horizon` learns.
        #[arg(long)]
        fixed_horizon: bool,
    },
    /// Redraws DIR/curve.png from DIR/curve.csv (e.g. while a run is still training, or after changing the
    /// figure's style).
    Plot {
        /// A folder written by `train`.
        #[arg(long)]
        run: PathBuf,
    },
    /// Rolls out a saved policy for exactly N episodes and writes them as JSON Lines (format in the docs of
    /// `edirl_mujoco::cli` and in mujoco/README.md), optionally also as an `imitation`-style .npz.
    Rollouts {
        /// A policy.json written by `train`.
        #[arg(long)]
        policy: PathBuf,
        /// As for `train`.
        #[arg(long)]
        task: String,
        /// SET:ID or `base`, as for `train`.
        #[arg(long)]
        design: String,
        /// Number of episodes (exactly this many, none filtered out).
        #[arg(short = 'n', long = "episodes")]
        n: usize,
        /// The JSON Lines file to write.
        #[arg(long)]
        out: PathBuf,
        /// Also write the episodes in the `imitation` library's .npz layout.
        #[arg(long)]
        npz: Option<PathBuf>,
        /// Sample actions from the Gaussian instead of taking its mean.
        #[arg(long)]
        stochastic: bool,
    },
    /// An expert for every design of one or more design files, its demonstrations, and every design's random
    /// and expert levels (the first and the last PPO update's mean training return, the paper's normalisation).
    /// Writes DIR/experts/<set>-<id>/ (as `train`), DIR/demos/<set>-<id>.jsonl and DIR/levels.json
    /// (`{"SET:ID": {"random": R, "expert": R}}`, the format `edirl evaluate --levels` reads). Disabled designs
    /// get no expert (no action has an effect there): their demonstrations are rollouts of the first expert.
    /// Resumable: rerun with the same arguments and finished experts are left alone.
    All {
        /// As for `train`.
        #[arg(long)]
        task: String,
        /// A design file (e.g. reference-env-sets/maze/demo.json). Repeatable.
        #[arg(long = "set", required = true)]
        sets: Vec<PathBuf>,
        /// The output folder.
        #[arg(long)]
        out: PathBuf,
        /// Environment steps per expert (overrides `total_timesteps` of the config).
        #[arg(long)]
        steps: Option<u64>,
        /// As for `train`.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Demonstrations per design.
        #[arg(short = 'n', long = "episodes", default_value_t = 50)]
        n: usize,
    },
}

/// Writes `bytes` to `path` via a temporary file in the same folder and a rename (edirl-mdp's writer).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    edirl_mdp::io::write_atomic(path, bytes).map_err(|e| e.to_string())
}

/// Runs one `expert` subcommand with `seed` (the caller's global `--seed`: for `train` the seed of PPO's
/// networks, resets and action noise; for `rollouts` episode i is reset with seed + i and `--stochastic` samples
/// from a generator seeded with it). Errors are one line naming the flag (and file, field) at fault; the caller
/// prints them (the binaries with exit code 2).
pub fn run_expert(cmd: ExpertCommand, seed: u64) -> Result<(), String> {
    run_expert_with(cmd, seed, false)
}

/// [`run_expert`], with `quiet` hiding the progress bar and the summaries on stderr (errors are still returned).
pub fn run_expert_with(cmd: ExpertCommand, seed: u64, quiet: bool) -> Result<(), String> {
    match cmd {
        ExpertCommand::Train { task, design, out, steps, config, resume, max_updates, fixed_horizon } => {
            let run = train::Run { seed, resume, max_updates, quiet, fixed_horizon };
            train(&task, &design, &out, steps, config.as_deref(), run)
        }
        ExpertCommand::Rollouts { policy, task, design, n, out, npz, stochastic } => {
            rollouts(&policy, &task, &design, n, &out, npz.as_deref(), stochastic, seed)
        }
        ExpertCommand::Plot { run } => replot(&run),
        ExpertCommand::All { task, sets, out, steps, config, n } => {
            all_designs(&task, &sets, &out, steps, config.as_deref(), n, seed, quiet)
        }
    }
}
