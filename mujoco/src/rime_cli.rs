//! `edirl rime train`: RIME+WSD (Chae et al. 2022), the robust-imitation baseline of the paper's Table 1, on the
//! continuous tasks from `edirl expert rollouts` demonstrations: one file per design (the design is read from the
//! file's lines, as `edirl airl train` reads it), one shared policy imitating every design's expert.
//!
//! Writes to `--out`: `policy.json` (the shared policy: deploy it by its mean action with
//! `edirl evaluate --policy`), `rime.csv` (per iteration: discriminator BCE, gradient penalty, accuracy, mean D
//! on expert and policy rows, true returns overall and per design, the mean min-over-experts reward, per head the
//! share of samples where it gave the minimum, seconds), `checkpoint.json` (the complete state:
//! `edirl_airl::RimeCheckpoint`) and `run.json` (task, designs, demonstration files, config, seed, iterations
//! done, complete). All rewritten atomically after every iteration; `--resume` continues bitwise.

use clap::Subcommand;
use edirl_airl::{rime_csv, ExpertData, Rime, RimeCheckpoint, RimeConfig};
use edirl_learn::{trajectory, Env, Trajectory};
use serde_json::json;

use crate::cli::ExpertTask;
use crate::train_run::{
    bar_message, content_hash, demo_designs, load_demos, open_run, steps_bar, with_overrides, write_atomic,
    DemoDesigns, RunArgs, Start,
};
use crate::Task;

/// The `rime` subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum RimeCommand {
    /// Trains RIME's shared policy on several designs' demonstrations (one --demos file per design).
    Train(RimeArgs),
}

/// Arguments of `rime train`.
#[derive(Debug, Clone, clap::Args)]
pub struct RimeArgs {
    #[command(flatten)]
    pub run: RunArgs,
}

/// Per-task RIME presets: the reference code's settings (`../shared/docs/reference-rime.md` §1: 2048 steps per
/// design and iteration, 4 PPO epochs of 32 minibatches, clipped value loss, lr 3e-4 annealed, a 100-100 tanh
/// discriminator with λ = 10, 5 passes after a 100-pass warm-up of 10 iterations, observation statistics frozen
/// after iteration 10). The ED paper does not state its RIME budget or tuned settings; the iterations here give
/// each design as many environment steps as DR-AIRL's AIRL-ME generator gets in the paper profile
/// (`airl_preset`'s batch x the authors' DR iterations: maze 15, Hopper and Walker 120, HalfCheetah 350,
/// Swimmer 35, Ant 220).
pub fn rime_preset(task: ExpertTask) -> RimeConfig {
    let dr_iterations: u64 = match task {
        ExpertTask::Maze => 15,
        ExpertTask::Mujoco(Task::Hopper | Task::Walker2d) => 120,
        ExpertTask::Mujoco(Task::HalfCheetah) => 350,
        ExpertTask::Mujoco(Task::Swimmer) => 35,
        ExpertTask::Mujoco(Task::Ant) => 220,
    };
    let airl = crate::airl_cli::airl_preset(task).ppo;
    let base = RimeConfig::default();
    let per_design = dr_iterations * (airl.n_envs * airl.n_steps) as u64;
    RimeConfig { iterations: per_design.div_ceil(base.ppo.n_steps as u64) as usize, ..base }
}

fn load_config(task: ExpertTask, a: &RimeArgs) -> Result<RimeConfig, String> {
    let mut cfg = with_overrides(rime_preset(task), a.run.config.as_deref())?;
    if let Some(n) = a.run.iterations {
        cfg.iterations = n;
    }
    cfg.validate().map_err(|e| match &a.run.config {
        Some(p) => format!("--config: {}: {e}", p.display()),
        None => format!("--iterations: {e}"),
    })?;
    Ok(cfg)
}

/// Runs `rime train`. With `json`, prints the run record and the last iteration's statistics on stdout.
pub fn run_rime(cmd: RimeCommand, seed: u64, quiet: bool, json: bool) -> Result<(), String> {
    let RimeCommand::Train(a) = cmd;
    let task = ExpertTask::parse(&a.run.task)?;
    let cfg = load_config(task, &a)?;
    let demos = load_demos(task, &a.run.demos, a.run.max_demos)?;
    match demo_designs(task, &demos, a.run.fixed_horizon)? {
        DemoDesigns::Mujoco(t, designs, opts) => {
            let make = move |k: usize| DemoDesigns::mujoco(t, &designs, &opts, k);
            train_on(task, &a, cfg, &demos, make, seed, quiet, json)
        }
        DemoDesigns::Maze(designs) => {
            let make = move |k: usize| DemoDesigns::maze(&designs, k);
            train_on(task, &a, cfg, &demos, make, seed, quiet, json)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn train_on<E: Env>(
    task: ExpertTask,
    a: &RimeArgs,
    cfg: RimeConfig,
    demos: &[(String, Vec<Trajectory>)],
    make: impl Fn(usize) -> E,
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
    let demo_hashes: Vec<String> = demos.iter().map(|(_, t)| content_hash(&trajectory::to_jsonl(t))).collect();
    let record = |done: usize, complete: bool| {
        json!({"task": task.name(), "method": "rime", "designs": designs, "demonstrations": n_demos,
               "demonstrations_sha": demo_hashes, "config": cfg, "seed": seed, "fixed_horizon": a.run.fixed_horizon,
               "iterations_done": done, "complete": complete})
    };
    let (record_path, ckpt_path) = (out.join("run.json"), out.join("checkpoint.json"));
    let resumed = match open_run::<RimeCheckpoint>(out, a.run.resume, &record(cfg.iterations, true))? {
        Start::Complete => {
            say(format!("{}: run already complete; nothing to do", out.display()));
            return Ok(());
        }
        Start::Resume(c) => Some(c),
        Start::Fresh => None,
    };
    let mut run = match resumed {
        Some(c) => {
            let r = Rime::resume(c, experts, make).map_err(|e| format!("--resume: {e}"))?;
            say(format!("{}: resuming exactly after iteration {}", out.display(), r.iteration()));
            r
        }
        None => Rime::new(&cfg, experts, make, seed)?,
    };
    let steps_per_iter = (cfg.ppo.n_steps * demos.len()) as u64;
    let pb = steps_bar(quiet, steps_per_iter * cfg.iterations as u64, run.env_steps())?;
    let inc = |n: u64| pb.inc(n);
    let mut here = 0;
    while !run.is_done() && a.run.max_iterations.is_none_or(|m| here < m) {
        let st = run.iterate(&inc);
        here += 1;
        pb.set_message(bar_message(st.iteration, cfg.iterations, st.disc.accuracy, st.true_return));
        write_atomic(&ckpt_path, &serde_json::to_vec(&run.checkpoint()).map_err(|e| e.to_string())?)?;
        write_atomic(&out.join("rime.csv"), rime_csv(run.stats(), designs.len()).as_bytes())?;
        write_atomic(&out.join("policy.json"), &serde_json::to_vec(run.policy()).map_err(|e| e.to_string())?)?;
        let rec = record(run.iteration(), run.is_done());
        write_atomic(&record_path, &serde_json::to_vec_pretty(&rec).expect("records serialise"))?;
    }
    pb.finish_and_clear();
    let last = run.stats().last().cloned();
    if let Some(st) = &last {
        say(format!(
            "{}: rime iteration {}/{} on {} designs: discriminator BCE {:.3}, penalty {:.3}, accuracy {:.2}, true \
             return {}, min-over-experts reward {:.3} ({} env steps; rollouts {:.1} s, discriminators {:.1} s, PPO {:.1} s \
             this iteration)",
            out.display(),
            st.iteration,
            cfg.iterations,
            designs.len(),
            st.disc.bce,
            st.disc.grad_penalty,
            st.disc.accuracy,
            st.true_return.map_or("-".into(), |r| format!("{r:.2}")),
            st.min_reward,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_match_the_reference_code() {
        for t in ["maze", "hopper", "halfcheetah", "swimmer", "ant", "walker"] {
            let c = rime_preset(ExpertTask::parse(t).unwrap());
            c.validate().unwrap();
            assert_eq!((c.ppo.n_steps, c.ppo.batch_size, c.ppo.n_epochs), (2048, 64, 4), "{t}");
            assert_eq!((c.grad_penalty, c.passes, c.warmup_passes), (10.0, 5, 100), "{t}");
        }
        // The maze: 15 DR iterations x 2 x 20,500 steps = 615,000 steps per design, 301 iterations of 2048.
        assert_eq!(rime_preset(ExpertTask::Maze).iterations, 301);
    }
}
