//! `edirl airl train` / `edirl gail train`: adversarial IRL on the continuous tasks from `edirl expert rollouts`
//! demonstrations. One demonstration file per design (the design is read from the file's lines); one file is AIRL,
//! several are AIRL-ME (one shared reward g, one shaping h and one PPO generator per design).
//!
//! Writes to `--out`: `reward.json` (the learned reward: the mean of the last snapshots of g, with its input
//! transform; AIRL only), `disc.csv` (per iteration: discriminator loss, accuracy, mean D on expert and generator
//! rows, the generators' true return, the mean generator reward, and the seconds spent in rollouts, the
//! discriminator and PPO), `policy-K.json` (design K's generator), `checkpoint.json` (the complete state:
//! `edirl_airl::AirlCheckpoint`) and `run.json` (task, designs, demonstration files, config, seed, iterations
//! done, complete). All rewritten atomically after every iteration; `--resume` continues bitwise.

use clap::Subcommand;
pub use edirl_airl::Kind;
use edirl_airl::{AirlCheckpoint, AirlConfig, AirlMe, ExpertData, RewardMode};
use edirl_learn::{trajectory, Env, PpoConfig, Trajectory};
use serde_json::json;

use crate::cli::ExpertTask;
use crate::train_run::{
    bar_message, content_hash, demo_designs, load_demos, open_run, steps_bar, with_overrides, write_atomic,
    DemoDesigns, RunArgs, Start,
};
use crate::Task;

/// The `airl` and `gail` subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum AdversarialCommand {
    /// Trains AIRL (one --demos file) or AIRL-ME (several, one per design) and writes the learned reward.
    Train(TrainArgs),
}

/// Arguments of `airl train` / `gail train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// The generators' reward: paper (f - log pi, the default), shaped (f), authors (running-normalised g).
    #[arg(long)]
    pub reward_mode: Option<String>,
}

/// Per-task AIRL presets after the authors' code (`../shared/docs/reference-airl.md` §1): γ_D, the discriminator
/// batch B, discriminator steps, replay, snapshots, iterations and the generator PPO, as far as `PpoConfig` has
/// them. Deviations: replay is capped at 20 rollouts (the authors keep up to 300 batches of 8,400 steps; here the
/// replay lives in the checkpoint), and batches are `n_envs x n_steps` with partial episodes bootstrapped.
pub fn airl_preset(task: ExpertTask) -> AirlConfig {
    let base = AirlConfig::default();
    let ppo = PpoConfig::default();
    match task {
        ExpertTask::Maze => AirlConfig {
            gamma: 0.995,
            disc_batch: 128,
            disc_steps: 8,
            replay_batches: 5,
            snapshots: 3,
            iterations: 35,
            ppo: PpoConfig {
                n_envs: 2,
                n_steps: 20_500,
                batch_size: 4_100,
                n_epochs: 20,
                gamma: 0.995,
                gae_lambda: 0.99,
                learning_rate: 2e-4,
                clip_range: 0.1,
                vf_coef: 0.05,
                max_grad_norm: Some(0.8),
                ent_coef: 0.005,
                normalize_obs: false,
                ..ppo
            },
            ..base
        },
        ExpertTask::Mujoco(Task::Hopper | Task::Walker2d) => AirlConfig {
            gamma: 0.995,
            disc_batch: 2048,
            disc_steps: 16,
            replay_batches: 20,
            snapshots: 10,
            iterations: 120,
            ppo: PpoConfig {
                n_envs: 2,
                n_steps: 4096,
                batch_size: 512,
                n_epochs: 20,
                gamma: 0.99,
                gae_lambda: 0.99,
                learning_rate: 5.8e-4,
                clip_range: 0.1,
                vf_coef: 0.203,
                max_grad_norm: Some(0.9),
                ent_coef: 0.006,
                ..ppo
            },
            ..base
        },
        ExpertTask::Mujoco(Task::HalfCheetah) => AirlConfig {
            gamma: 0.99,
            disc_batch: 2048,
            disc_steps: 16,
            replay_batches: 5,
            snapshots: 10,
            iterations: 220,
            ppo: PpoConfig {
                n_envs: 2,
                n_steps: 21_504,
                batch_size: 4096,
                n_epochs: 20,
                gamma: 0.99,
                gae_lambda: 0.96,
                learning_rate: 5e-4,
                clip_range: 0.1,
                vf_coef: 0.1,
                ent_coef: 0.007,
                ..ppo
            },
            ..base
        },
        ExpertTask::Mujoco(Task::Swimmer) => AirlConfig {
            gamma: 0.999,
            disc_batch: 2048,
            disc_steps: 16,
            replay_batches: 2,
            snapshots: 3,
            iterations: 55,
            ppo: PpoConfig {
                n_envs: 2,
                n_steps: 5120,
                batch_size: 4096,
                n_epochs: 5,
                gamma: 0.999,
                gae_lambda: 0.95,
                learning_rate: 1.34e-3,
                clip_range: 0.1,
                vf_coef: 0.62,
                max_grad_norm: Some(2.0),
                ent_coef: 0.006,
                ..ppo
            },
            ..base
        },
        ExpertTask::Mujoco(Task::Ant) => AirlConfig {
            gamma: 0.9956,
            disc_batch: 2048,
            disc_steps: 16,
            replay_batches: 5,
            snapshots: 10,
            iterations: 220,
            ppo: PpoConfig {
                n_envs: 2,
                n_steps: 8192,
                batch_size: 512,
                n_epochs: 32,
                gamma: 0.996,
                gae_lambda: 0.90,
                learning_rate: 1.8e-4,
                clip_range: 0.154,
                vf_coef: 0.091,
                ent_coef: 0.001,
                ..ppo
            },
            ..base
        },
    }
}

fn load_config(task: ExpertTask, kind: Kind, a: &TrainArgs) -> Result<AirlConfig, String> {
    // AIRL-ME (several designs) runs AIRL's preset too: the authors' AIRL-ME discriminator (on the maze B 512, 64
    // steps, 12 kept) gave DR-AIRL far worse rewards here (docs/results.md, 2026-12-25).
    let mut cfg = with_overrides(AirlConfig { kind, ..airl_preset(task) }, a.run.config.as_deref())?;
    if let Some(n) = a.run.iterations {
        cfg.iterations = n;
    }
    if let Some(m) = &a.reward_mode {
        cfg.reward_mode = match m.as_str() {
            "paper" => RewardMode::Paper,
            "shaped" => RewardMode::Shaped,
            "authors" => RewardMode::Authors,
            _ => return Err(format!("--reward-mode: {m:?} (expected paper, shaped or authors)")),
        };
    }
    cfg.validate().map_err(|e| match &a.run.config {
        Some(p) => format!("--config: {}: {e}", p.display()),
        None => e,
    })?;
    Ok(cfg)
}

/// Runs `airl train` (`kind` Airl) or `gail train` (`kind` Gail).
/// With `json`, prints the run record and the last iteration's statistics as JSON on stdout.
pub fn run_adversarial(cmd: AdversarialCommand, kind: Kind, seed: u64, quiet: bool, json: bool) -> Result<(), String> {
    let AdversarialCommand::Train(a) = cmd;
    let task = ExpertTask::parse(&a.run.task)?;
    let cfg = load_config(task, kind, &a)?;
    let demos = load_demos(task, &a.run.demos, a.run.max_demos)?;
    // --fixed-horizon: the generator's episodes run to the time limit (recorded in run.json as well).
    match demo_designs(task, &demos, a.run.fixed_horizon)? {
        DemoDesigns::Mujoco(t, designs, opts) => {
            let make = move |k: usize, _i: usize| DemoDesigns::mujoco(t, &designs, &opts, k);
            train_on(task, &a, cfg, &demos, make, seed, quiet, json)
        }
        DemoDesigns::Maze(designs) => {
            let make = move |k: usize, _i: usize| DemoDesigns::maze(&designs, k);
            train_on(task, &a, cfg, &demos, make, seed, quiet, json)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn train_on<E: Env>(
    task: ExpertTask,
    a: &TrainArgs,
    cfg: AirlConfig,
    demos: &[(String, Vec<Trajectory>)],
    make: impl Fn(usize, usize) -> E + Clone,
    seed: u64,
    quiet: bool,
    print_json: bool,
) -> Result<(), String> {
    let out = &a.run.out;
    let say = |msg: String| {
        if !quiet {
            eprintln!("{msg}");
        }
    };
    let designs: Vec<String> = demos.iter().map(|(d, _)| d.clone()).collect();
    let experts: Vec<ExpertData> = demos
        .iter()
        .map(|(d, t)| ExpertData::from_trajectories(t).map_err(|e| format!("--demos: design {d:?}: {e}")))
        .collect::<Result<_, _>>()?;
    let n_demos: Vec<usize> = demos.iter().map(|(_, t)| t.len()).collect();
    let method = match (cfg.kind, demos.len()) {
        (Kind::Gail, _) => "gail",
        (Kind::Airl, 1) => "airl",
        (Kind::Airl, _) => "airl-me",
    };
    // What identifies the run (the demonstrations by content, so a changed file is noticed on --resume).
    let demo_hashes: Vec<String> = demos.iter().map(|(_, t)| content_hash(&trajectory::to_jsonl(t))).collect();
    let record = |done: usize, complete: bool| {
        json!({"task": task.name(), "method": method, "designs": designs, "demonstrations": n_demos,
               "demonstrations_sha": demo_hashes, "reward_mode": cfg.reward_mode, "config": cfg, "seed": seed,
               "fixed_horizon": a.run.fixed_horizon,
               "iterations_done": done, "complete": complete})
    };
    let (record_path, ckpt_path) = (out.join("run.json"), out.join("checkpoint.json"));
    let resumed = match open_run::<AirlCheckpoint>(out, a.run.resume, &record(cfg.iterations, true))? {
        Start::Complete => {
            say(format!("{}: run already complete; nothing to do", out.display()));
            return Ok(());
        }
        Start::Resume(c) => Some(c),
        Start::Fresh => None,
    };
    let mut run = match resumed {
        Some(c) => {
            let r = AirlMe::resume(c, experts, make).map_err(|e| format!("--resume: {e}"))?;
            say(format!("{}: resuming exactly after iteration {}", out.display(), r.iteration()));
            r
        }
        None => AirlMe::new(&cfg, experts, make, seed)?,
    };
    let steps_per_iter = (cfg.ppo.n_envs * cfg.ppo.n_steps * demos.len()) as u64;
    let pb = steps_bar(quiet, steps_per_iter * cfg.iterations as u64, run.env_steps())?;
    let inc = |n: u64| pb.inc(n);
    let mut here = 0;
    while !run.is_done() && a.run.max_iterations.is_none_or(|m| here < m) {
        let st = run.iterate(&inc);
        here += 1;
        pb.set_message(bar_message(st.iteration, cfg.iterations, st.disc.accuracy, st.true_return));
        write_atomic(&ckpt_path, &serde_json::to_vec(&run.checkpoint()).map_err(|e| e.to_string())?)?;
        write_atomic(&out.join("disc.csv"), edirl_airl::stats_csv(run.stats()).as_bytes())?;
        for (k, p) in run.policies().iter().enumerate() {
            write_atomic(&out.join(format!("policy-{k}.json")), &serde_json::to_vec(p).map_err(|e| e.to_string())?)?;
        }
        if let Some(r) = run.learned_reward(task.name(), &designs) {
            r.save_json(&out.join("reward.json"))?;
        }
        let rec = record(run.iteration(), run.is_done());
        write_atomic(&record_path, &serde_json::to_vec_pretty(&rec).expect("records serialise"))?;
    }
    pb.finish_and_clear();
    let last = run.stats().last().copied();
    if let Some(st) = last {
        say(format!(
            "{}: {method} iteration {}/{}: discriminator loss {:.3}, accuracy {:.2}, D expert {:.2} / generator {:.2}, \
             true return {} ({} env steps; rollouts {:.1} s, discriminator {:.1} s, PPO {:.1} s this iteration)",
            out.display(),
            st.iteration,
            cfg.iterations,
            st.disc.loss,
            st.disc.accuracy,
            st.disc.expert_d,
            st.disc.generator_d,
            st.true_return.map_or("-".into(), |r| format!("{r:.2}")),
            st.env_steps,
            st.rollout_seconds,
            st.disc_seconds,
            st.ppo_seconds
        ));
    }
    if !run.is_done() {
        say(format!("{}: stopped; continue with --resume", out.display()));
    }
    if print_json {
        println!("{}", json!({"run": record(run.iteration(), run.is_done()), "last": last}));
    }
    Ok(())
}
