//! `edirl run`: a whole ED-BIRL / domain-randomisation / fixed-environment experiment from one config file,
//! with results written after every round (atomically) and `--resume` to continue an interrupted run.

use crate::commands::Envs;
use crate::progress::Bar;
use crate::{print_json, relative_to, Global};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, ValueEnum};
use edirl_birl::trajectory::{parse_trajectories, to_jsonl};
use edirl_birl::BoltzmannExpert;
use edirl_design::edbirl::LoopError;
use edirl_design::{run_loop, Chooser, LoopConfig, RoundRecord, SimulatedExpert};
use edirl_envs::maze::{to_candidate_set, MazeLayout};
use edirl_envset::{EnvId, EnvironmentSet};
use edirl_mdp::io::{read_json, write_atomic, write_json_atomic};
use edirl_mdp::{point_mass, solve, value_at_init, Mdp, Transitions, ViOptions};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    Ed,
    Dr,
    Fixed,
    /// Beyond the paper: the most informative candidate (expected information gain about the reward).
    Info,
    /// The paper's three: ed, dr, fixed.
    All,
}

#[derive(Args)]
pub struct RunArgs {
    /// Config file (JSON, see docs/formats.md). Without one, the built-in default: the paper's "original"
    /// maze with 52 candidate mazes, three methods.
    pub config: Option<PathBuf>,
    /// Output folder.
    #[arg(short, long, default_value = "edirl-out")]
    pub out: PathBuf,
    /// Override the config's methods.
    #[arg(long, value_enum)]
    pub method: Option<MethodArg>,
    /// Continue the rounds already recorded in the output folder.
    #[arg(long)]
    pub resume: bool,
    /// Print the resolved config and exit.
    #[arg(long)]
    pub print_config: bool,
}

/// Where the problem comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Problem {
    /// An MDP file (with the expert's true reward) and an optional environment set file.
    Files {
        mdp: PathBuf,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        env_set: Option<PathBuf>,
    },
    /// A built-in maze layout (`original`, `lava-bars`, or a maze file) with random obstacle candidates.
    Maze {
        layout: String,
        #[serde(default = "default_candidates")]
        candidates: usize,
        #[serde(default = "default_densities")]
        densities: Vec<f64>,
        #[serde(default)]
        slip: f64,
        #[serde(default = "default_goal")]
        goal: f64,
        #[serde(default = "default_lava")]
        lava: f64,
        #[serde(default = "default_gamma")]
        gamma: f64,
    },
}

fn default_candidates() -> usize {
    52
}
fn default_densities() -> Vec<f64> {
    vec![0.1, 0.2, 0.3]
}
fn default_goal() -> f64 {
    1.0
}
fn default_lava() -> f64 {
    -1.0
}
fn default_gamma() -> f64 {
    0.9
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertConfig {
    pub beta: f64,
    pub horizon: usize,
}

/// The config file of `edirl run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub problem: Problem,
    pub methods: Vec<Chooser>,
    pub expert: ExpertConfig,
    #[serde(rename = "loop")]
    pub loop_: LoopConfig,
}

impl Default for RunConfig {
    fn default() -> Self {
        let mut loop_ = LoopConfig { design_samples: 750, ..Default::default() };
        // 2 chains x 100,000 steps per round (the paper: one chain of 100,000), 2,000 kept samples, and the
        // paper's 750 posterior samples for design.
        loop_.birl.burn_in = 50_000;
        loop_.birl.steps = 50_000;
        loop_.birl.thin = 50;
        RunConfig {
            problem: Problem::Maze {
                layout: "original".into(),
                candidates: default_candidates(),
                densities: default_densities(),
                slip: 0.0,
                goal: 1.0,
                lava: -1.0,
                gamma: 0.9,
            },
            methods: vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed],
            expert: ExpertConfig { beta: 30.0, horizon: 18 },
            loop_,
        }
    }
}

impl RunConfig {
    /// Check every field against [`edirl_design::limits`]; messages name the field path (`loop.birl.chains:
    /// ...`, `problem.slip: ...`). Called right after loading, before any work.
    pub fn validate(&self) -> std::result::Result<(), String> {
        use edirl_design::limits::*;
        if let Problem::Maze { candidates, densities, slip, goal, lava, gamma, .. } = &self.problem {
            check_count("problem.candidates", *candidates, MAX_CANDIDATES)?;
            if densities.len() > MAX_CANDIDATES {
                return Err(format!("problem.densities: at most {MAX_CANDIDATES} values, got {}", densities.len()));
            }
            if let Some((i, d)) = densities.iter().enumerate().find(|(_, d)| !(0.0..=1.0).contains(*d)) {
                return Err(format!("problem.densities[{i}]: must lie in [0, 1], got {d}"));
            }
            if !(0.0..=1.0).contains(slip) {
                return Err(format!("problem.slip: must lie in [0, 1], got {slip}"));
            }
            check_reward("problem.goal", *goal)?;
            check_reward("problem.lava", *lava)?;
            if !(0.0..1.0).contains(gamma) {
                return Err(format!("problem.gamma: must lie in [0, 1), got {gamma}"));
            }
        }
        if self.methods.is_empty() {
            return Err("methods: need at least one method".into());
        }
        if let Some(i) = (1..self.methods.len()).find(|&i| self.methods[..i].contains(&self.methods[i])) {
            return Err(format!("methods[{i}]: `{}` is listed twice", self.methods[i].name()));
        }
        check_beta("expert.beta", self.expert.beta)?;
        check_count("expert.horizon", self.expert.horizon, MAX_HORIZON)?;
        self.loop_.validate().map_err(|e| format!("loop.{e}"))?;
        let l = &self.loop_;
        check_demo_steps(
            "loop.rounds, loop.trajectories_per_round, expert.horizon",
            l.rounds,
            l.trajectories_per_round,
            l.first_round_trajectories.unwrap_or(l.trajectories_per_round),
            self.expert.horizon,
        )
    }
}

/// A loaded problem: the base MDP with the true reward, and the environment set.
pub struct Loaded {
    pub mdp: Mdp,
    pub set: EnvironmentSet,
}

pub fn load_problem(problem: &Problem, config_path: Option<&Path>, seed: u64) -> Result<Loaded> {
    match problem {
        Problem::Files { mdp, env_set } => {
            let base = config_path.map(|c| relative_to(c, mdp)).unwrap_or_else(|| mdp.clone());
            let set = env_set.as_ref().map(|s| config_path.map(|c| relative_to(c, s)).unwrap_or_else(|| s.clone()));
            let envs = Envs::load(&base, set.as_deref(), true)?;
            let set = match envs.set {
                Some(s) => s,
                None => EnvironmentSet::Candidates(
                    edirl_envset::CandidateSet::new(
                        vec![edirl_envset::Candidate {
                            id: EnvId("base".into()),
                            transitions: Arc::new(envs.mdp.transitions.clone()),
                        }],
                        0,
                    )
                    .map_err(|e| anyhow!("{e}"))?,
                ),
            };
            Ok(Loaded { mdp: envs.mdp, set })
        }
        Problem::Maze { layout, candidates, densities, slip, goal, lava, gamma } => {
            let maze = match layout.as_str() {
                "original" => MazeLayout::original(),
                "lava-bars" | "lava_bars" => MazeLayout::lava_bars(),
                path => {
                    let p = PathBuf::from(path);
                    let p = config_path.map(|c| relative_to(c, &p)).unwrap_or(p);
                    edirl_envs::maze::load_maze(&p)?
                }
            };
            if !(0.0..=1.0).contains(slip) {
                bail!(
                    "{}: problem.slip: must lie in [0, 1], got {slip}",
                    config_path.map_or("config".into(), |p| p.display().to_string())
                );
            }
            let mut rng = edirl_birl::seed::rng(seed, 77);
            let mazes = maze.candidate_mazes(*candidates, densities, &mut rng);
            if mazes.is_empty() {
                bail!(
                    "{}: problem.candidates: need at least one candidate",
                    config_path.map_or("config".into(), |p| p.display().to_string())
                );
            }
            let set = to_candidate_set(&mazes, *slip).map_err(|e| anyhow!("problem: {e}"))?;
            let t = maze.transitions(*slip);
            let ns = t.n_states();
            let mdp = Mdp::new(t, maze.reward(*goal, *lava), *gamma, point_mass(ns, maze.start_state()))
                .map_err(|e| anyhow!("problem: {e}"))?;
            Ok(Loaded { mdp, set: EnvironmentSet::Candidates(set) })
        }
    }
}

/// One method's rounds as written to `METHOD/rounds.jsonl`, plus an evaluation against the true reward.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct RoundLine {
    #[serde(flatten)]
    record: RoundRecord,
    /// Loss of the posterior mean's optimal policy under the true reward, in the base environment.
    loss_base: f64,
}

#[derive(Serialize)]
struct MethodSummary {
    method: &'static str,
    rounds: Vec<RoundBrief>,
    seconds: f64,
}

#[derive(Serialize)]
struct RoundBrief {
    round: usize,
    env: EnvId,
    chosen_regret: Option<f64>,
    loss_base: f64,
    acceptance: f64,
    rhat_max: f64,
    ess_min: f64,
}

/// `V*_{r*}(T) - V^{pi_mean}_{r*}(T)` at the initial distribution.
pub fn true_loss(t: &Transitions, truth: &[f64], mean: &[f64], gamma: f64, initial: &[f64]) -> f64 {
    let vi = ViOptions::with_tol(1e-10);
    let best = solve(t, truth, gamma, vi);
    let pi = solve(t, mean, gamma, vi).policy;
    let v = edirl_mdp::policy_evaluation(
        t,
        truth,
        gamma,
        &edirl_mdp::Policy::Deterministic(pi),
        edirl_mdp::EvalMethod::Exact,
    )
    .expect("valid policy");
    value_at_init(&best.values, initial) - value_at_init(&v, initial)
}

pub fn run(a: RunArgs, g: Global) -> Result<()> {
    let mut cfg: RunConfig = match &a.config {
        Some(p) => read_json(p)?,
        None => RunConfig::default(),
    };
    if let Some(m) = a.method {
        cfg.methods = match m {
            MethodArg::Ed => vec![Chooser::Ed],
            MethodArg::Dr => vec![Chooser::Dr],
            MethodArg::Fixed => vec![Chooser::Fixed],
            MethodArg::Info => vec![Chooser::Info],
            MethodArg::All => vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed],
        };
    }
    let cfg_name = a.config.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "built-in config".into());
    cfg.validate().map_err(|e| anyhow!("{cfg_name}: {e}"))?;
    if a.print_config {
        return print_json(&cfg);
    }
    let loaded = load_problem(&cfg.problem, a.config.as_deref(), g.seed)?;
    let m = &loaded.mdp;

    // The output folder remembers its config and seed; --resume refuses to mix runs.
    std::fs::create_dir_all(&a.out).with_context(|| format!("{}: cannot create folder", a.out.display()))?;
    edirl_mdp::io::remove_stale_temps(&a.out, 1);
    // Methods are left out: each writes its own sub-folder, so one may be resumed or added alone.
    let stamp = serde_json::json!({ "problem": cfg.problem, "expert": cfg.expert, "loop": cfg.loop_, "seed": g.seed });
    let stamp_path = a.out.join("config.json");
    if a.resume && stamp_path.exists() {
        let old: serde_json::Value = read_json(&stamp_path)?;
        crate::flags::check_resume_stamp(&stamp_path, &old, &stamp)?;
    }
    write_json_atomic(&stamp_path, &stamp)?;

    let mut summaries = Vec::new();
    for &method in &cfg.methods {
        let dir = a.out.join(method.name());
        let rounds_path = dir.join("rounds.jsonl");
        let mut lines: Vec<RoundLine> = Vec::new();
        if a.resume && rounds_path.exists() {
            lines = edirl_mdp::io::read_json_lines(&rounds_path)?;
            // Demonstrations must still be valid for this problem.
            let demos: Vec<_> = lines.iter().flat_map(|l| l.record.demonstrations.iter().cloned()).collect();
            parse_trajectories(&rounds_path, &to_jsonl(&demos))?;
        }
        let resume: Vec<RoundRecord> = lines.iter().map(|l| l.record.clone()).collect();
        if !g.quiet && !resume.is_empty() {
            eprintln!("{}: resuming after round {}", method.name(), resume.len());
        }
        let b = &cfg.loop_.birl;
        let per_round = (b.chains as u64).saturating_mul(b.burn_in as u64 + b.steps as u64);
        let todo = cfg.loop_.rounds.saturating_sub(resume.len()) as u64;
        let bar = Bar::new(per_round.saturating_mul(todo), method.name(), g.quiet || g.json);
        let mut expert = SimulatedExpert {
            expert: BoltzmannExpert { beta: cfg.expert.beta, horizon: cfg.expert.horizon },
            reward: m.reward.clone(),
            gamma: m.gamma,
            initial: m.initial.clone(),
            seed: edirl_birl::seed::derive(g.seed, 5),
        };
        let started = Instant::now();
        let base_t = loaded.set.resolve(&loaded.set.base_id()).map_err(|e| anyhow!("{e}"))?;
        let mut on_round = |rec: &RoundRecord, _b: &edirl_birl::Belief| -> std::result::Result<(), String> {
            let loss_base = true_loss(&base_t, &m.reward, &rec.posterior.mean, m.gamma, &m.initial);
            lines.push(RoundLine { record: rec.clone(), loss_base });
            let mut text = String::new();
            for l in &lines {
                text.push_str(&serde_json::to_string(l).map_err(|e| e.to_string())?);
                text.push('\n');
            }
            write_atomic(&rounds_path, text.as_bytes()).map_err(|e| e.to_string())?;
            if !g.quiet && !g.json {
                bar.0.suspend(|| {
                    eprintln!(
                        "{:>5} round {}: env {:<16} regret {:.4}  loss {:.4}  acc {:.2}  R-hat {:.3}  ESS {:.0}  ({:.1}s + {:.1}s)",
                        method.name(),
                        rec.round,
                        rec.env.0,
                        rec.chosen_regret.unwrap_or(f64::NAN),
                        loss_base,
                        rec.posterior.acceptance,
                        rec.posterior.rhat_max,
                        rec.posterior.ess_min,
                        rec.design_seconds,
                        rec.inference_seconds
                    )
                });
            }
            Ok(())
        };
        // The information criterion simulates demonstrations as long as the ones the learner asks for.
        let mut loop_cfg = cfg.loop_.clone();
        loop_cfg.info = loop_cfg.info.resolved(loop_cfg.trajectories_per_round, cfg.expert.horizon);
        let res = run_loop(
            &loaded.set,
            m.gamma,
            &m.initial,
            method,
            &loop_cfg,
            &mut expert,
            edirl_birl::seed::derive(g.seed, method.stream_tag()),
            &resume,
            &bar,
            &mut on_round,
        )
        .map_err(|e| match e {
            LoopError::Config(s) => anyhow!("{cfg_name}: loop.{s}"),
            LoopError::Resume(s) => anyhow!("{}: --resume: {s}", rounds_path.display()),
            // Its message names the file that could not be written.
            LoopError::Output(s) => anyhow!("{s}"),
            other => anyhow!("method {}: {other}", method.name()),
        })?;
        bar.finish();
        write_json_atomic(&dir.join("belief.json"), &res.belief)?;
        // Reread to include resumed rounds with their losses.
        let all = edirl_mdp::io::read_text(&rounds_path)?;
        let lines: Vec<RoundLine> = all
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| edirl_mdp::io::parse_json(&rounds_path, l))
            .collect::<Result<_, _>>()?;
        summaries.push(MethodSummary {
            method: method.name(),
            seconds: started.elapsed().as_secs_f64(),
            rounds: lines
                .iter()
                .map(|l| RoundBrief {
                    round: l.record.round,
                    env: l.record.env.clone(),
                    chosen_regret: l.record.chosen_regret,
                    loss_base: l.loss_base,
                    acceptance: l.record.posterior.acceptance,
                    rhat_max: l.record.posterior.rhat_max,
                    ess_min: l.record.posterior.ess_min,
                })
                .collect(),
        });
    }
    let summary_path = a.out.join("summary.json");
    write_json_atomic(&summary_path, &summaries)?;
    if g.json {
        return print_json(&summaries);
    }
    if !g.quiet {
        for s in &summaries {
            let last = s.rounds.last().expect("at least one round");
            println!(
                "{:>5}: {} rounds in {:.1}s, final loss in the base environment {:.4}",
                s.method,
                s.rounds.len(),
                s.seconds,
                last.loss_base
            );
        }
        println!("results: {}", summary_path.display());
    }
    Ok(())
}
