//! `expert train`: PPO on one design, resumable, with the checkpoint, policy, curve and `train.json` rewritten
//! atomically after every update.

use std::path::Path;

use super::plot::plot_curve;
use super::task::{load_config, parse_design, parse_maze_design, ExpertTask};
use super::write_atomic;
use crate::learn::{LearnEnv, MazeLearnEnv};
use crate::EnvOptions;
use edirl_learn::{CurvePoint, Env, PpoConfig};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};

fn train_record(job: &TrainJob, steps_done: u64, complete: bool) -> Value {
    let mut r = json!({"task": job.task.name(), "design": job.design_spec, "config": job.cfg, "seed": job.seed,
                       "steps_done": steps_done, "complete": complete});
    // Only when set, so the train.json of runs from before the flag still resumes.
    if job.fixed_horizon {
        r["fixed_horizon"] = json!(true);
    }
    r
}

/// How `expert train` runs, besides what it trains.
pub(super) struct Run {
    pub seed: u64,
    pub resume: bool,
    pub max_updates: Option<usize>,
    pub quiet: bool,
    /// No early termination (MuJoCo tasks only).
    pub fixed_horizon: bool,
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
    fixed_horizon: bool,
}

pub(super) fn train(
    task: &str,
    design_spec: &str,
    out: &Path,
    steps: Option<u64>,
    config: Option<&Path>,
    run: Run,
) -> Result<(), String> {
    let Run { seed, resume, max_updates, quiet, fixed_horizon } = run;
    let task = ExpertTask::parse(task)?;
    // Parse the design and build one environment first, so bad input fails here and not in a factory panic.
    match task {
        ExpertTask::Mujoco(t) => {
            let design = parse_design(t, design_spec)?;
            let opts = EnvOptions { terminate_when_unhealthy: !fixed_horizon, ..EnvOptions::default() };
            LearnEnv::new(t, &design, opts.clone()).map_err(|e| format!("--design: {e}"))?;
            let cfg = load_config(task, config, steps)?;
            let job = TrainJob { task, design_spec, out, cfg, seed, resume, max_updates, quiet, fixed_horizon };
            train_on(&job, LearnEnv::factory(t, design, opts))
        }
        ExpertTask::Maze => {
            if fixed_horizon {
                return Err("--fixed-horizon: the maze's episodes have a fixed horizon already".into());
            }
            let design = parse_maze_design(design_spec)?;
            MazeLearnEnv::new(&design).map_err(|e| format!("--design: {e}"))?;
            let cfg = load_config(task, config, steps)?;
            let job = TrainJob { task, design_spec, out, cfg, seed, resume, max_updates, quiet, fixed_horizon };
            train_on(&job, MazeLearnEnv::factory(design))
        }
    }
}

fn train_on<E: Env>(job: &TrainJob, make: impl Fn(usize) -> E) -> Result<(), String> {
    let TrainJob { task, design_spec, out, ref cfg, seed, resume, max_updates, quiet, .. } = *job;
    // Progress and summaries on stderr, unless quiet.
    let say = |msg: String| {
        if !quiet {
            eprintln!("{msg}");
        }
    };
    std::fs::create_dir_all(out).map_err(|e| format!("--out: {}: {e}", out.display()))?;
    let (policy_path, record_path) = (out.join("policy.json"), out.join("train.json"));
    let (ckpt_path, csv_path) = (out.join("checkpoint.json"), out.join("curve.csv"));
    let finished = train_record(job, cfg.total_timesteps, true);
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
                "--resume: {}: holds a run with another task, design, config or seed ({}); use another --out",
                out.display(),
                crate::train_run::what_differs(&same, &finished)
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
        let rec = train_record(job, trainer.env_steps(), trainer.is_done());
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
