//! The `expert` commands (train a PPO expert on one design, export its demonstrations), as a library so that
//! both the `edirl-mujoco` binary and the main `edirl` binary (`edirl expert ...`) can embed them.
//!
//! Embedding: put [`ExpertCommand`] under a subcommand of your own clap parser and call [`run_expert`] with your
//! global seed:
//!
//! ```no_run
//! #[derive(clap::Parser)]
//! struct Cli {
//!     #[arg(long, global = true, default_value_t = 0)]
//!     seed: u64,
//!     #[command(subcommand)]
//!     cmd: Top,
//! }
//! #[derive(clap::Subcommand)]
//! enum Top {
//!     #[command(subcommand)]
//!     Expert(edirl_mujoco::cli::ExpertCommand),
//! }
//! let cli = <Cli as clap::Parser>::parse();
//! let Top::Expert(cmd) = cli.cmd;
//! if let Err(e) = edirl_mujoco::cli::run_expert(cmd, cli.seed) {
//!     eprintln!("error: {e}");
//!     std::process::exit(2);
//! }
//! ```
//!
//! [`run_expert`] never exits the process and prints nothing to stdout; progress and summaries go to stderr.
//!
//! ```text
//! edirl expert train --task swimmer --design ../../shared/data/reference-env-sets/swimmer/demo.json:3 --out DIR
//! edirl expert rollouts --policy DIR/policy.json --task swimmer --design base -n 10 --out demos.jsonl
//! ```
//!
//! Tasks: the MuJoCo tasks of [`Task`] (1000-step episodes, [`EnvOptions::default`]) and `maze`, the continuous
//! point-mass maze ([`crate::pointmaze`], 250-step episodes; the reference's training time-limit noise of ±10 steps
//! is not applied). Per-task PPO defaults: [`ExpertTask::ppo_defaults`].
//!
//! # Demonstration format (`expert rollouts --out FILE.jsonl`)
//!
//! JSON Lines, one episode per line, exactly `-n` episodes (no filtering by return):
//!
//! ```text
//! {"task": "swimmer", "design": "SET:ID", "obs": [[f32...]...], "acts": [[f32...]...], "rewards": [f64...],
//!  "terminated": bool, "return": f64}
//! ```
//!
//! `obs` has `len(acts) + 1` rows: the reset observation, then the observation after every step (the last one is
//! the final observation, also when the episode was truncated). `acts` are the actions sent to the environment
//! (policy mean by default, a Gaussian sample with `--stochastic`; clipped to the action box). `rewards[t]` follows
//! `acts[t]`; `terminated` is true if the episode ended by termination (not by the time limit); `return` is the sum
//! of `rewards`.
//!
//! `--npz FILE.npz` additionally writes the `imitation` library's `TrajectoryWithRew` layout (as
//! `imitation.data.types.save` / `np.savez`): `obs` `<f4 [sum(len+1), obs_dim]`, `acts` `<f4 [sum(len), act_dim]`,
//! `rews` `<f8 [sum(len)]`, `terminal` `|b1 [n]`, `indices` `<i8 [n-1]` (cumulative sums of the episode lengths
//! `len(acts)` except the last). `infos` is omitted (it would be a pickled object array).

use std::path::{Path, PathBuf};

use crate::learn::{LearnEnv, MazeLearnEnv};
use crate::pointmaze::{parse_maze_designs, MazeDesign};
use crate::{Design, EnvOptions, Task};
use clap::Subcommand;
use edirl_learn::{trajectory, ActionSpace, CurvePoint, Env, GaussianPolicy, PpoConfig};
use indicatif::{ProgressBar, ProgressStyle};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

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
    },
    /// Rolls out a saved policy for exactly N episodes and writes them as JSON Lines (format in the docs of
    /// `edirl_mujoco::cli` and in mujoco/README.md), optionally also as an `imitation`-style .npz.
    /// Redraws DIR/curve.png from DIR/curve.csv (e.g. while a run is still training, or after changing the
    /// figure's style).
    Plot {
        /// A folder written by `train`.
        #[arg(long)]
        run: PathBuf,
    },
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

/// What `--task` names: one of the MuJoCo [`Task`]s or the continuous point-mass maze.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExpertTask {
    Mujoco(Task),
    /// [`crate::pointmaze::PointMaze`] through [`MazeLearnEnv`].
    Maze,
}

impl ExpertTask {
    /// The accepted `--task` values, for messages.
    pub const NAMES: &'static str = "hopper, halfcheetah, swimmer, ant, walker, maze";

    /// Parses a `--task` value: a [`Task::from_name`] name or `maze`.
    pub fn parse(s: &str) -> Result<ExpertTask, String> {
        if s == "maze" {
            return Ok(ExpertTask::Maze);
        }
        Task::from_name(s)
            .map(ExpertTask::Mujoco)
            .ok_or_else(|| format!("--task: unknown task {s:?} (expected {})", Self::NAMES))
    }

    /// The name written to `train.json` and to every demonstration line (`reference-env-sets/<name>/`).
    pub fn name(self) -> &'static str {
        match self {
            ExpertTask::Mujoco(t) => t.name(),
            ExpertTask::Maze => "maze",
        }
    }

    /// Per-task PPO defaults (`--config` overrides fields, `--steps` the budget).
    ///
    /// MuJoCo tasks: SB3's (`PpoConfig::default()`), except Swimmer's gamma 0.9999 with reward normalisation
    /// (the RL Zoo's gamma; normalising the reward lifted 2M steps from 145 to 154 with the mean action)
    /// and Ant's, which follow the reference's Ant expert (γ .9956, λ .8, lr 2.4e-4, batch 8,192 with RLlib's
    /// default minibatch 128 and 30 epochs) plus linear learning-rate annealing: with SB3's defaults Ant peaked
    /// near 1,000 at 1.7M steps and collapsed to ~500 by 3M; with these it reached 2,199 (mean action, 10
    /// episodes) at 3M (docs/benchmarks.md). Hopper anneals the learning rate too (3M steps: 2,382 against 2,241
    /// with a constant rate, which peaks early and then oscillates). Walker2d and HalfCheetah have plain SB3
    /// defaults.
    ///
    /// Maze: the reference's expert settings (reference notes section 4, "expert = ED's inner policy
    /// optimisation", and the expert budget of 3M steps), for the fields `PpoConfig` has: `gamma` 0.995,
    /// `gae_lambda` 1, `learning_rate` 2e-4, `clip_range` 0.1, a batch of 80,000 steps of complete 250-step
    /// episodes (`n_envs` 2 x `n_steps` 40,000), minibatches (`batch_size`) of 16,384, `n_epochs` 20, `vf_coef` 1
    /// (RLlib's default), `ent_coef` 0 (RLlib's default), no observation normalisation (the maze expert has no
    /// `MeanStdFilter`), advantages standardised, `total_timesteps` 3,000,000. Not reproduced: RLlib's adaptive KL
    /// penalty (coefficient .2, target .01; `target_kl` stays off), its value-loss clip at 10 (not SB3's
    /// `clip_range_vf`), and its state-dependent log-std (ours is a free parameter). Gradient-norm clipping stays at
    /// SB3's 0.5 (the notes do not say).
    pub fn ppo_defaults(self) -> PpoConfig {
        match self {
            ExpertTask::Mujoco(Task::Swimmer) => {
                PpoConfig { gamma: 0.9999, normalize_reward: true, ..PpoConfig::default() }
            }
            ExpertTask::Mujoco(Task::Ant) => PpoConfig {
                gamma: 0.9956,
                gae_lambda: 0.8,
                learning_rate: 2.4e-4,
                n_steps: 8192,
                batch_size: 128,
                n_epochs: 30,
                anneal_lr: true,
                ..PpoConfig::default()
            },
            ExpertTask::Mujoco(Task::Hopper) => PpoConfig { anneal_lr: true, ..PpoConfig::default() },
            ExpertTask::Mujoco(Task::HalfCheetah | Task::Walker2d) => PpoConfig::default(),
            ExpertTask::Maze => PpoConfig {
                total_timesteps: 3_000_000,
                n_envs: 2,
                n_steps: 40_000,
                batch_size: 16_384,
                n_epochs: 20,
                gamma: 0.995,
                gae_lambda: 1.0,
                clip_range: 0.1,
                learning_rate: 2e-4,
                vf_coef: 1.0,
                ent_coef: 0.0,
                normalize_obs: false,
                ..PpoConfig::default()
            },
        }
    }
}

/// A MuJoCo design: `base` or `FILE:ID` (split at the last ':').
pub(crate) fn parse_design_spec(task: Task, spec: &str) -> Result<Design, String> {
    parse_design(task, spec)
}

fn parse_design(task: Task, spec: &str) -> Result<Design, String> {
    if spec == "base" {
        return Ok(Design::base());
    }
    let (file, id) = split_spec(spec)?;
    let designs = task.parse_designs(Path::new(file)).map_err(|e| format!("--design: {e}"))?;
    designs
        .into_iter()
        .find(|d| d.key == id)
        .map(|d| d.design)
        .ok_or_else(|| format!("--design: {file}: no design {id:?}"))
}

/// A maze design: `base` (no walls, enabled, id 0: the same maze as `maze/demo.json:0`) or `FILE:ID`.
pub(crate) fn parse_maze_design_spec(spec: &str) -> Result<MazeDesign, String> {
    parse_maze_design(spec)
}

fn parse_maze_design(spec: &str) -> Result<MazeDesign, String> {
    if spec == "base" {
        return Ok(MazeDesign::base(0));
    }
    let (file, id) = split_spec(spec)?;
    let designs = parse_maze_designs(Path::new(file)).map_err(|e| format!("--design: {e}"))?;
    designs
        .into_iter()
        .find(|(key, _)| key == id)
        .map(|(_, d)| d)
        .ok_or_else(|| format!("--design: {file}: no design {id:?}"))
}

fn split_spec(spec: &str) -> Result<(&str, &str), String> {
    spec.rsplit_once(':').ok_or_else(|| format!("--design: expected SET:ID or base, got {spec:?}"))
}

fn load_config(task: ExpertTask, path: Option<&Path>, steps: Option<u64>) -> Result<PpoConfig, String> {
    let mut cfg = task.ppo_defaults();
    if let Some(path) = path {
        let text = std::fs::read_to_string(path).map_err(|e| format!("--config: {}: {e}", path.display()))?;
        let over: Value = serde_json::from_str(&text).map_err(|e| format!("--config: {}: {e}", path.display()))?;
        let Value::Object(over) = over else {
            return Err(format!("--config: {}: expected a JSON object", path.display()));
        };
        let mut base = serde_json::to_value(&cfg).map_err(|e| e.to_string())?;
        let obj = base.as_object_mut().expect("PpoConfig is an object");
        for (k, v) in over {
            if !obj.contains_key(&k) {
                return Err(format!("--config: {}: unknown PpoConfig field {k:?}", path.display()));
            }
            obj.insert(k, v);
        }
        cfg = serde_json::from_value(base).map_err(|e| format!("--config: {}: {e}", path.display()))?;
    }
    if let Some(s) = steps {
        cfg.total_timesteps = s;
    }
    Ok(cfg)
}

/// Writes `bytes` to `path` via a temporary file in the same folder and a rename (edirl-mdp's writer).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    edirl_mdp::io::write_atomic(path, bytes).map_err(|e| e.to_string())
}

fn train_record(task: ExpertTask, design: &str, cfg: &PpoConfig, seed: u64, steps_done: u64, complete: bool) -> Value {
    json!({"task": task.name(), "design": design, "config": cfg, "seed": seed, "steps_done": steps_done,
           "complete": complete})
}

/// The learning curve binned by environment steps (at most 100 bins of equal width): the mean return of the
/// training episodes that ended in each bin, with a band of ±1 standard deviation across them.
fn plot_curve(path: &Path, title: &str, curve: &[CurvePoint]) -> Result<(), String> {
    let series = edirl_plot::Series { name: "episode return (band: ±1 sd)".into(), ..binned_curve(curve, 100) };
    edirl_plot::line_plot_png(path, title, "environment steps", "episode return", &[series]).map_err(|e| e.to_string())
}

fn replot(run: &Path) -> Result<(), String> {
    let (rec_path, csv_path) = (run.join("train.json"), run.join("curve.csv"));
    let rec: Value = std::fs::read(&rec_path)
        .map_err(|e| format!("--run: {}: {e}", rec_path.display()))
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("--run: {}: {e}", rec_path.display())))?;
    let text = std::fs::read_to_string(&csv_path).map_err(|e| format!("--run: {}: {e}", csv_path.display()))?;
    let mut curve = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let bad = || {
            format!("--run: {}: line {}: expected env_steps,episode_return,episode_length", csv_path.display(), i + 1)
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 3 {
            return Err(bad());
        }
        curve.push(CurvePoint {
            env_steps: f[0].parse().map_err(|_| bad())?,
            episode_return: f[1].parse().map_err(|_| bad())?,
            episode_length: f[2].parse().map_err(|_| bad())?,
        });
    }
    let (task, design) = (rec["task"].as_str().unwrap_or("?"), rec["design"].as_str().unwrap_or("?"));
    plot_curve(&run.join("curve.png"), &format!("{task} PPO, {design}"), &curve)
}

/// `(bin centre, mean, sd)` of the episode returns per bin of env steps; empty bins are left out.
fn binned_curve(curve: &[CurvePoint], max_bins: usize) -> edirl_plot::Series {
    let end = curve.iter().map(|p| p.env_steps).max().unwrap_or(0).max(1);
    let bins = max_bins.clamp(1, curve.len().max(1)) as u64;
    let width = end.div_ceil(bins).max(1);
    let mut acc = vec![(0usize, 0.0f64, 0.0f64); bins as usize];
    for p in curve {
        let b = ((p.env_steps.saturating_sub(1)) / width).min(bins - 1) as usize;
        let (n, sum, sq) = &mut acc[b];
        (*n, *sum, *sq) = (*n + 1, *sum + p.episode_return, *sq + p.episode_return * p.episode_return);
    }
    let mut out = edirl_plot::Series { name: String::new(), x: vec![], mean: vec![], se: Some(vec![]) };
    for (b, &(n, sum, sq)) in acc.iter().enumerate().filter(|(_, a)| a.0 > 0) {
        let mean = sum / n as f64;
        out.x.push((b as f64 + 0.5) * width as f64);
        out.mean.push(mean);
        out.se.as_mut().expect("set above").push((sq / n as f64 - mean * mean).max(0.0).sqrt());
    }
    out
}

/// The arguments of `expert train` once parsed.
struct TrainJob<'a> {
    task: ExpertTask,
    design_spec: &'a str,
    out: &'a Path,
    cfg: PpoConfig,
    seed: u64,
    resume: bool,
    max_updates: Option<usize>,
    quiet: bool,
}

#[allow(clippy::too_many_arguments)]
fn train(
    task: &str,
    design_spec: &str,
    out: &Path,
    steps: Option<u64>,
    config: Option<&Path>,
    seed: u64,
    resume: bool,
    max_updates: Option<usize>,
    quiet: bool,
) -> Result<(), String> {
    let task = ExpertTask::parse(task)?;
    // Parse the design and build one environment first, so bad input fails here and not in a factory panic.
    match task {
        ExpertTask::Mujoco(t) => {
            let design = parse_design(t, design_spec)?;
            LearnEnv::new(t, &design, EnvOptions::default()).map_err(|e| format!("--design: {e}"))?;
            let cfg = load_config(task, config, steps)?;
            let job = TrainJob { task, design_spec, out, cfg, seed, resume, max_updates, quiet };
            train_on(&job, LearnEnv::factory(t, design, EnvOptions::default()))
        }
        ExpertTask::Maze => {
            let design = parse_maze_design(design_spec)?;
            MazeLearnEnv::new(&design).map_err(|e| format!("--design: {e}"))?;
            let cfg = load_config(task, config, steps)?;
            let job = TrainJob { task, design_spec, out, cfg, seed, resume, max_updates, quiet };
            train_on(&job, MazeLearnEnv::factory(design))
        }
    }
}

fn train_on<E: Env>(job: &TrainJob, make: impl Fn(usize) -> E) -> Result<(), String> {
    let TrainJob { task, design_spec, out, ref cfg, seed, resume, max_updates, quiet } = *job;
    // Progress and summaries on stderr, unless quiet.
    let say = |msg: String| {
        if !quiet {
            eprintln!("{msg}");
        }
    };
    std::fs::create_dir_all(out).map_err(|e| format!("--out: {}: {e}", out.display()))?;
    let (policy_path, record_path) = (out.join("policy.json"), out.join("train.json"));
    let (ckpt_path, csv_path) = (out.join("checkpoint.json"), out.join("curve.csv"));
    let finished = train_record(task, design_spec, cfg, seed, cfg.total_timesteps, true);
    // `--resume`: a finished identical run is left alone; an interrupted one continues from its checkpoint.
    let mut resumed = None;
    if resume && record_path.exists() {
        let prev: Value = std::fs::read(&record_path)
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
            .ok_or_else(|| format!("--resume: {}: unreadable", record_path.display()))?;
        let mut same = prev.clone();
        same["steps_done"] = json!(cfg.total_timesteps);
        same["complete"] = json!(true);
        if same != finished {
            return Err(format!(
                "--resume: {}: holds a run with another task, design, config or seed; use another --out",
                out.display()
            ));
        }
        if prev["complete"] == json!(true) {
            say(format!("{}: run already complete; nothing to do", out.display()));
            return Ok(());
        }
        let ckpt = edirl_learn::Checkpoint::load_json(&ckpt_path)
            .map_err(|e| format!("--resume: {}: {e}", ckpt_path.display()))?;
        if ckpt.config != *cfg || ckpt.seed != seed {
            return Err(format!("--resume: {}: config or seed differ from train.json", ckpt_path.display()));
        }
        resumed = Some(ckpt);
    }
    let (mut trainer, exact) = match resumed {
        Some(ckpt) => {
            let (t, exact) = edirl_learn::Trainer::resume(make, ckpt).map_err(|e| format!("--resume: {e}"))?;
            (t, Some(exact))
        }
        None => (edirl_learn::Trainer::new(make, cfg, seed, None).map_err(|e| format!("PPO: {e}"))?, None),
    };
    match exact {
        Some(true) => say(format!("{}: resuming exactly after {} steps", out.display(), trainer.env_steps())),
        Some(false) => say(format!(
            "{}: resuming after {} steps (this environment has no snapshots: episodes in progress restart)",
            out.display(),
            trainer.env_steps()
        )),
        None => {}
    }
    let total = (trainer.n_updates() * cfg.n_envs * cfg.n_steps) as u64;
    let pb = if quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
    pb.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps {per_sec} eta {eta} {msg}")
            .map_err(|e| e.to_string())?,
    );
    pb.set_position(trainer.env_steps());
    let inc = |n: u64| pb.inc(n);
    let mut updates_here = 0;
    while !trainer.is_done() && max_updates.is_none_or(|m| updates_here < m) {
        let u = trainer.update(&inc);
        updates_here += 1;
        if let Some(r) = u.mean_episode_return {
            pb.set_message(format!("mean return {r:.1}"));
        }
        // Checkpoint first; train.json, which says how far the run got, last.
        trainer.checkpoint().save_json(&ckpt_path).map_err(|e| format!("{}: {e}", ckpt_path.display()))?;
        write_atomic(&policy_path, &serde_json::to_vec(trainer.policy()).map_err(|e| e.to_string())?)?;
        write_curve(&csv_path, trainer.curve())?;
        let rec = train_record(task, design_spec, cfg, seed, trainer.env_steps(), trainer.is_done());
        write_atomic(&record_path, &serde_json::to_vec_pretty(&rec).expect("records serialise"))?;
    }
    pb.finish();
    if !trainer.is_done() {
        say(format!(
            "{}: stopped after {} of {} updates ({} steps); continue with --resume",
            out.display(),
            trainer.updates_done(),
            trainer.n_updates(),
            trainer.env_steps()
        ));
        return Ok(());
    }
    let curve = trainer.curve();
    plot_curve(&out.join("curve.png"), &format!("{} PPO, {design_spec}", task.name()), curve)?;
    let tail = &curve[curve.len().saturating_sub(10)..];
    let mean = tail.iter().map(|p| p.episode_return).sum::<f64>() / tail.len().max(1) as f64;
    say(format!("{}: mean return of the last {} episodes {mean:.1}", out.display(), tail.len()));
    Ok(())
}

/// The learning curve as CSV, atomically.
fn write_curve(path: &Path, curve: &[CurvePoint]) -> Result<(), String> {
    write_atomic(path, edirl_learn::curve_csv(curve).as_bytes())
}

/// The arguments of `expert rollouts` once parsed (all but the environment).
struct RolloutJob<'a> {
    task: ExpertTask,
    design_spec: &'a str,
    policy_path: &'a Path,
    policy: GaussianPolicy,
    n: usize,
    out: &'a Path,
    npz: Option<&'a Path>,
    stochastic: bool,
    seed: u64,
}

#[allow(clippy::too_many_arguments)]
fn rollouts(
    policy_path: &Path,
    task: &str,
    design_spec: &str,
    n: usize,
    out: &Path,
    npz: Option<&Path>,
    stochastic: bool,
    seed: u64,
) -> Result<(), String> {
    let task = ExpertTask::parse(task)?;
    enum AnyEnv {
        Mujoco(LearnEnv),
        Maze(MazeLearnEnv),
    }
    let env = match task {
        ExpertTask::Mujoco(t) => {
            let design = parse_design(t, design_spec)?;
            AnyEnv::Mujoco(LearnEnv::new(t, &design, EnvOptions::default()).map_err(|e| format!("--design: {e}"))?)
        }
        ExpertTask::Maze => {
            let design = parse_maze_design(design_spec)?;
            AnyEnv::Maze(MazeLearnEnv::new(&design).map_err(|e| format!("--design: {e}"))?)
        }
    };
    if !policy_path.is_file() {
        return Err(format!("--policy: {}: no such file", policy_path.display()));
    }
    let policy =
        GaussianPolicy::load_json(policy_path).map_err(|e| format!("--policy: {}: {e}", policy_path.display()))?;
    let job = RolloutJob { task, design_spec, policy_path, policy, n, out, npz, stochastic, seed };
    match env {
        AnyEnv::Mujoco(mut env) => rollouts_on(&job, &mut env),
        AnyEnv::Maze(mut env) => rollouts_on(&job, &mut env),
    }
}

fn rollouts_on<E: Env>(job: &RolloutJob, env: &mut E) -> Result<(), String> {
    let RolloutJob { task, design_spec, policy_path, ref policy, n, out, npz, stochastic, seed } = *job;
    let space: ActionSpace = env.action_space();
    if policy.obs_dim() != env.obs_dim() || policy.action_dim() != space.dim() {
        return Err(format!(
            "--policy: {}: obs/action dims {}/{} do not match {} ({}/{})",
            policy_path.display(),
            policy.obs_dim(),
            policy.action_dim(),
            task.name(),
            env.obs_dim(),
            space.dim()
        ));
    }
    let mut rng = seeded_rng(seed);
    let episodes = trajectory::rollouts(env, policy, n, seed, task.name(), design_spec, stochastic.then_some(&mut rng));
    trajectory::write_jsonl(out, &episodes).map_err(|e| format!("--out: {e}"))?;
    if let Some(npz) = npz {
        trajectory::write_npz(npz, &episodes).map_err(|e| format!("--npz: {}: {e}", npz.display()))?;
    }
    Ok(())
}

fn seeded_rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed)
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
        ExpertCommand::Train { task, design, out, steps, config, resume, max_updates } => {
            train(&task, &design, &out, steps, config.as_deref(), seed, resume, max_updates, quiet)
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

/// Every design key of a design file with whether the design is disabled, in the file's order.
pub(crate) fn set_design_keys(task: ExpertTask, set: &Path) -> Result<Vec<(String, bool)>, String> {
    Ok(match task {
        ExpertTask::Mujoco(t) => t
            .parse_designs(set)
            .map_err(|e| format!("--set: {e}"))?
            .into_iter()
            .map(|d| (d.key, d.design.disabled))
            .collect(),
        ExpertTask::Maze => parse_maze_designs(set)
            .map_err(|e| format!("--set: {e}"))?
            .into_iter()
            .map(|(k, d)| (k, d.disabled))
            .collect(),
    })
}

/// `expert all`: see [`ExpertCommand::All`].
#[allow(clippy::too_many_arguments)]
fn all_designs(
    task_name: &str,
    sets: &[PathBuf],
    out: &Path,
    steps: Option<u64>,
    config: Option<&Path>,
    n: usize,
    seed: u64,
    quiet: bool,
) -> Result<(), String> {
    let task = ExpertTask::parse(task_name)?;
    if n == 0 {
        return Err("--episodes: 0; it must be at least 1".into());
    }
    // (spec, folder name, disabled) for every design of every set.
    let mut designs = Vec::new();
    for set in sets {
        let stem = set.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let keyed = set_design_keys(task, set)?;
        for (key, disabled) in keyed {
            designs.push((format!("{}:{key}", set.display()), format!("{stem}-{key}"), disabled));
        }
    }
    let (experts, demos) = (out.join("experts"), out.join("demos"));
    std::fs::create_dir_all(&demos).map_err(|e| format!("--out: {}: {e}", demos.display()))?;
    let mut levels = serde_json::Map::new();
    let mut first_policy: Option<PathBuf> = None;
    let total = designs.iter().filter(|d| !d.2).count();
    for (done, (spec, name, _)) in designs.iter().filter(|d| !d.2).enumerate() {
        if !quiet {
            eprintln!("expert {}/{total}: {spec}", done + 1);
        }
        let dir = experts.join(name);
        train(task_name, spec, &dir, steps, config, seed, true, None, true)?;
        let policy = dir.join("policy.json");
        rollouts(&policy, task_name, spec, n, &demos.join(format!("{name}.jsonl")), None, false, seed)?;
        let curve = edirl_mdp::io::read_text(&dir.join("curve.csv")).map_err(|e| e.to_string())?;
        let rec: Value = edirl_mdp::io::read_json(&dir.join("train.json")).map_err(|e| e.to_string())?;
        let batch = rec["config"]["n_envs"].as_u64().unwrap_or(1) * rec["config"]["n_steps"].as_u64().unwrap_or(1);
        let (random, expert) = first_last_update_returns(&curve, batch)
            .ok_or_else(|| format!("{}: no finished episode in the first or last update", dir.display()))?;
        levels.insert(spec.clone(), json!({"random": random, "expert": expert}));
        first_policy.get_or_insert(policy);
    }
    let policy = first_policy.ok_or("--set: every design is disabled: no expert to train")?;
    for (spec, name, _) in designs.iter().filter(|d| d.2) {
        rollouts(&policy, task_name, spec, n, &demos.join(format!("{name}.jsonl")), None, false, seed)?;
    }
    write_atomic(&out.join("levels.json"), &serde_json::to_vec_pretty(&Value::Object(levels)).expect("serialises"))?;
    if !quiet {
        eprintln!("{}: {total} experts, demonstrations for {} designs, levels.json", out.display(), designs.len());
    }
    Ok(())
}

/// Mean return of the episodes that ended during the first and during the last update (`batch` steps each) of a
/// `curve.csv`.
fn first_last_update_returns(csv: &str, batch: u64) -> Option<(f64, f64)> {
    let rows: Vec<(u64, f64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect();
    let last_step = rows.last()?.0;
    let end = last_step.div_ceil(batch) * batch;
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let first = mean(rows.iter().filter(|r| r.0 <= batch).map(|r| r.1).collect())?;
    let last = mean(rows.iter().filter(|r| r.0 > end.saturating_sub(batch)).map(|r| r.1).collect())?;
    Some((first, last))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_and_last_update_returns_by_hand() {
        let csv = "env_steps,episode_return,episode_length\n50,1,50\n100,3,50\n150,10,50\n250,20,50\n300,30,50\n";
        // Batches of 100 steps: update 1 ends episodes at 50 and 100, update 3 (201..=300) at 250 and 300.
        assert_eq!(first_last_update_returns(csv, 100), Some((2.0, 25.0)));
        assert_eq!(first_last_update_returns("env_steps,episode_return,episode_length\n", 100), None);
    }

    #[test]
    fn binned_curve_by_hand() {
        let p = |env_steps, r| CurvePoint { env_steps, episode_return: r, episode_length: 1 };
        // Width 50: bin 0 gets steps 1..=50, bin 1 51..=100.
        let s = binned_curve(&[p(10, 1.0), p(50, 3.0), p(100, 5.0)], 2);
        assert_eq!(s.x, vec![25.0, 75.0]);
        assert_eq!(s.mean, vec![2.0, 5.0]);
        assert_eq!(s.se, Some(vec![1.0, 0.0]));
        assert!(binned_curve(&[], 100).x.is_empty());
    }
}
