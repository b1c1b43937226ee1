//! `edirl evaluate` (the paper's protocol for a learned reward or an imitation policy) and `edirl bc train`.
//!
//! `evaluate --reward reward.json`: for every design (the non-disabled designs of each `--set` file, and each
//! `--design SET:ID`), a **fresh** PPO on the learned reward (online-normalised, the authors' use), then its true
//! return: the mean of the last 100 training episodes (the authors' rule) and of `--episodes` mean-action rollouts.
//! `evaluate --policy policy.json` (GAIL, BC): the policy deployed as it is in every design. With `--levels`
//! (per design the random and expert returns, `{"SPEC": {"random": R, "expert": R}}`), each design gets the
//! normalised score `100 (R − R_random) / (R_expert − R_random)`, and each set its mean and 25 / 75 % quantiles.
//! Writes `evaluation.json` and `evaluation.md` to `--out`; designs run in parallel.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use edirl_airl::evaluate::{evaluate_reward, normalised_score, quantile};
use edirl_airl::{behavioural_cloning, BcConfig, ExpertData, LearnedReward, LearnedRewardFn, RewardScale};
use edirl_learn::{trajectory, Env, GaussianPolicy, PpoConfig};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::airl_cli::airl_preset;
use crate::cli::ExpertTask;
use crate::learn::{LearnEnv, MazeLearnEnv};
use crate::EnvOptions;

/// Arguments of `edirl evaluate`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvaluateArgs {
    /// maze | hopper | halfcheetah | swimmer | ant | walker
    #[arg(long)]
    pub task: String,
    /// A learned reward (reward.json of `airl train`): a fresh PPO is trained on it in every design.
    #[arg(long, conflicts_with = "policy")]
    pub reward: Option<PathBuf>,
    /// A policy (GAIL, BC, an expert): deployed as it is in every design.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// A design file (e.g. reference-env-sets/maze/test.json): every non-disabled design in it. Repeatable.
    #[arg(long = "set")]
    pub sets: Vec<PathBuf>,
    /// One design, SET:ID or base. Repeatable.
    #[arg(long = "design")]
    pub designs: Vec<String>,
    /// Random and expert returns per design (JSON object keyed by SET:ID) for normalised scores.
    #[arg(long)]
    pub levels: Option<PathBuf>,
    /// Environment steps of each fresh PPO (default: the authors' evaluation budget, see `evaluation_ppo`).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Mean-action rollouts per design.
    #[arg(long, default_value_t = 10)]
    pub episodes: usize,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `edirl bc train`.
#[derive(Debug, Clone, clap::Args)]
pub struct BcArgs {
    #[arg(long)]
    pub task: String,
    /// Demonstration files (JSON Lines of `expert rollouts`), pooled. Repeatable.
    #[arg(long = "demos", required = true)]
    pub demos: Vec<PathBuf>,
    /// JSON object of BcConfig fields.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The policy file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// The `bc` subcommands.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum BcCommand {
    /// Fits a Gaussian policy to the demonstrations (behavioural cloning).
    Train(BcArgs),
}

/// Random and expert levels of one design.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Level {
    pub random: f64,
    pub expert: f64,
}

/// One design's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DesignResult {
    pub design: String,
    pub set: String,
    /// Mean true return of the last 100 training episodes (None for a deployed policy).
    pub train_return: Option<f64>,
    pub rollout_return: f64,
    pub score: Option<f64>,
}

fn designs_of(task: ExpertTask, a: &EvaluateArgs) -> Result<Vec<(String, String)>, String> {
    let mut out = Vec::new();
    for set in &a.sets {
        let name = set.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let keys = crate::cli::set_design_keys(task, set)?.into_iter().filter(|(_, off)| !off).map(|(k, _)| k);
        out.extend(keys.map(|k| (format!("{}:{k}", set.display()), name.clone())));
    }
    out.extend(a.designs.iter().map(|d| (d.clone(), "designs".to_string())));
    if out.is_empty() {
        return Err("evaluate: name at least one --set or --design".into());
    }
    Ok(out)
}

/// Runs `edirl evaluate`.
/// With `json`, prints evaluation.json on stdout too.
pub fn run_evaluate(a: EvaluateArgs, seed: u64, quiet: bool, print_json: bool) -> Result<(), String> {
    let task = ExpertTask::parse(&a.task)?;
    if a.episodes == 0 || a.episodes > 100_000 {
        return Err(format!("--episodes: {}; it must be in 1..=100000", a.episodes));
    }
    if a.steps == Some(0) {
        return Err("--steps: 0; it must be at least 1".into());
    }
    let reward = match &a.reward {
        Some(p) => Some(LearnedReward::load_json(p).map_err(|e| format!("--reward: {e}"))?),
        None => None,
    };
    let policy = match &a.policy {
        Some(p) => Some(GaussianPolicy::load_json(p).map_err(|e| format!("--policy: {}: {e}", p.display()))?),
        None => None,
    };
    if reward.is_none() && policy.is_none() {
        return Err("evaluate: pass --reward (a learned reward) or --policy (a policy to deploy)".into());
    }
    let levels: Option<BTreeMap<String, Level>> = match &a.levels {
        Some(p) => Some(edirl_mdp::io::read_json(p).map_err(|e| format!("--levels: {e}"))?),
        None => None,
    };
    let designs = designs_of(task, &a)?;
    let preset = evaluation_ppo(task);
    let ppo = PpoConfig { total_timesteps: a.steps.unwrap_or(preset.total_timesteps), ..preset };
    let job = Job { reward: reward.as_ref(), policy: policy.as_ref(), ppo: &ppo, episodes: a.episodes, seed };
    let results: Vec<Result<DesignResult, String>> = match task {
        ExpertTask::Mujoco(t) => designs
            .par_iter()
            .map(|(spec, set)| {
                let d = crate::cli::parse_design_spec(t, spec)?;
                LearnEnv::new(t, &d, EnvOptions::default()).map_err(|e| format!("{spec}: {e}"))?;
                job.run(spec, set, |_| LearnEnv::new(t, &d, EnvOptions::default()).expect("checked"))
            })
            .collect(),
        ExpertTask::Maze => designs
            .par_iter()
            .map(|(spec, set)| {
                let d = crate::cli::parse_maze_design_spec(spec)?;
                MazeLearnEnv::new(&d).map_err(|e| format!("{spec}: {e}"))?;
                job.run(spec, set, |_| MazeLearnEnv::new(&d).expect("checked"))
            })
            .collect(),
    };
    let mut rows: Vec<DesignResult> = results.into_iter().collect::<Result<_, _>>()?;
    if let Some(levels) = &levels {
        for r in &mut rows {
            let l = levels.get(&r.design).ok_or_else(|| format!("--levels: no entry for design {:?}", r.design))?;
            let ret = r.train_return.unwrap_or(r.rollout_return);
            r.score = Some(normalised_score(ret, l.random, l.expert));
        }
    }
    std::fs::create_dir_all(&a.out).map_err(|e| format!("--out: {}: {e}", a.out.display()))?;
    let mut md = String::from("| design | train return | rollout return | score |\n|---|---|---|---|\n");
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    for r in &rows {
        md.push_str(&format!("| {} | {} | {:.2} | {} |\n", r.design, f(r.train_return), r.rollout_return, f(r.score)));
    }
    let mut sets = BTreeMap::<String, Vec<f64>>::new();
    for r in &rows {
        if let Some(s) = r.score {
            sets.entry(r.set.clone()).or_default().push(s);
        }
    }
    let mut summary = serde_json::Map::new();
    if !sets.is_empty() {
        md.push_str("\n| set | mean score | 25% | 75% | designs |\n|---|---|---|---|---|\n");
    }
    for (set, s) in &sets {
        let mean = s.iter().sum::<f64>() / s.len() as f64;
        let (q25, q75) = (quantile(s, 0.25), quantile(s, 0.75));
        md.push_str(&format!("| {set} | {mean:.1} | {q25:.1} | {q75:.1} | {} |\n", s.len()));
        summary.insert(set.clone(), json!({"mean": mean, "q25": q25, "q75": q75, "designs": s.len()}));
    }
    let out = json!({"task": task.name(), "reward": a.reward, "policy": a.policy, "ppo": ppo, "seed": seed,
                     "designs": rows, "sets": summary});
    let write =
        |name: &str, bytes: &[u8]| edirl_mdp::io::write_atomic(&a.out.join(name), bytes).map_err(|e| e.to_string());
    write("evaluation.json", &serde_json::to_vec_pretty(&out).expect("serialises"))?;
    write("evaluation.md", md.as_bytes())?;
    if !quiet {
        eprint!("{md}");
    }
    if print_json {
        println!("{out}");
    }
    Ok(())
}

/// The fresh PPO of the evaluation, after the authors' `<Task>__PPO_estimated` settings (reference notes §5): the
/// task's AIRL generator PPO with their budgets (maze 45 x 41,000 steps with entropy 1e-5; Hopper and Walker2d
/// 200 x 8,192; HalfCheetah 320 x 65,536; Swimmer 200 x 10,240; Ant 150 x 32,768).
pub fn evaluation_ppo(task: ExpertTask) -> PpoConfig {
    use crate::Task;
    let g = airl_preset(task).ppo;
    let (iterations, batch, ent) = match task {
        ExpertTask::Maze => (45, 41_000, 1e-5),
        ExpertTask::Mujoco(Task::Hopper | Task::Walker2d) => (200, 8_192, g.ent_coef),
        ExpertTask::Mujoco(Task::HalfCheetah) => (320, 65_536, g.ent_coef),
        ExpertTask::Mujoco(Task::Swimmer) => (200, 10_240, g.ent_coef),
        ExpertTask::Mujoco(Task::Ant) => (150, 32_768, g.ent_coef),
    };
    let n_steps = (batch / g.n_envs).max(1);
    PpoConfig {
        total_timesteps: (iterations * n_steps * g.n_envs) as u64,
        n_steps,
        batch_size: g.batch_size.min(n_steps * g.n_envs),
        ent_coef: ent,
        ..g
    }
}

struct Job<'a> {
    reward: Option<&'a LearnedReward>,
    policy: Option<&'a GaussianPolicy>,
    ppo: &'a PpoConfig,
    episodes: usize,
    seed: u64,
}

impl Job<'_> {
    fn run<E: Env>(&self, spec: &str, set: &str, make: impl Fn(usize) -> E) -> Result<DesignResult, String> {
        let (train_return, rollout_return) = match (self.reward, self.policy) {
            (Some(r), _) => {
                let mut f = LearnedRewardFn::new(r.clone(), RewardScale::Online);
                let (ev, _) = evaluate_reward(&make, self.ppo, &mut f, self.seed, self.episodes)
                    .map_err(|e| format!("{spec}: {e}"))?;
                (Some(ev.train_return), ev.rollout_return)
            }
            (None, Some(p)) => {
                let mut env = make(0);
                if p.obs_dim() != env.obs_dim() || p.action_dim() != env.action_space().dim() {
                    return Err(format!("--policy: its observation/action sizes do not fit design {spec}"));
                }
                let eps = trajectory::rollouts(&mut env, p, self.episodes, self.seed, "", spec, None);
                (None, eps.iter().map(|t| t.ret).sum::<f64>() / eps.len() as f64)
            }
            (None, None) => unreachable!("checked by the caller"),
        };
        Ok(DesignResult { design: spec.to_string(), set: set.to_string(), train_return, rollout_return, score: None })
    }
}

/// Runs `edirl bc train`.
/// With `json`, prints a summary (transitions, first and last epoch's error) on stdout.
pub fn run_bc(cmd: BcCommand, seed: u64, quiet: bool, print_json: bool) -> Result<(), String> {
    let BcCommand::Train(a) = cmd;
    let task = ExpertTask::parse(&a.task)?;
    let cfg: BcConfig = match &a.config {
        Some(p) => edirl_mdp::io::read_json(p).map_err(|e| format!("--config: {e}"))?,
        None => BcConfig::default(),
    };
    cfg.validate().map_err(|e| format!("--config: {e}"))?;
    let mut data = Vec::new();
    let mut first_design = None;
    for p in &a.demos {
        let t = trajectory::read_jsonl(p).map_err(|e| format!("--demos: {e}"))?;
        if let Some(k) = t.iter().position(|x| x.task != task.name()) {
            return Err(format!(
                "--demos: {}: line {}: task {:?}, --task is {}",
                p.display(),
                k + 1,
                t[k].task,
                task.name()
            ));
        }
        first_design.get_or_insert_with(|| t[0].design.clone());
        data.push(ExpertData::from_trajectories(&t).map_err(|e| format!("--demos: {}: {e}", p.display()))?);
    }
    let spec = first_design.expect("at least one file");
    let space = match task {
        ExpertTask::Mujoco(t) => {
            let d = crate::cli::parse_design_spec(t, "base")?;
            LearnEnv::new(t, &d, EnvOptions::default()).map_err(|e| e.to_string())?.action_space()
        }
        ExpertTask::Maze => MazeLearnEnv::new(&crate::pointmaze::MazeDesign::base(0))?.action_space(),
    };
    let refs: Vec<&ExpertData> = data.iter().collect();
    let out = behavioural_cloning(&refs, &space, &cfg, seed)?;
    write_policy(&a.out, &out.policy)?;
    let transitions: usize = data.iter().map(|d| d.len()).sum();
    if print_json {
        println!("{}", json!({"out": a.out, "transitions": transitions, "epoch_mse": out.epoch_mse}));
    }
    if !quiet {
        eprintln!(
            "{}: behavioural cloning on {} transitions (first file's design {spec}); mean squared error {:.4} -> {:.4}",
            a.out.display(),
            transitions,
            out.epoch_mse.first().copied().unwrap_or(f64::NAN),
            out.epoch_mse.last().copied().unwrap_or(f64::NAN)
        );
    }
    Ok(())
}

fn write_policy(path: &Path, p: &GaussianPolicy) -> Result<(), String> {
    edirl_mdp::io::write_atomic(path, &serde_json::to_vec(p).map_err(|e| e.to_string())?).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evaluation_budgets_follow_the_authors() {
        let m = evaluation_ppo(ExpertTask::Maze);
        assert_eq!((m.total_timesteps, m.n_envs * m.n_steps, m.ent_coef), (1_845_000, 41_000, 1e-5));
        let h = evaluation_ppo(ExpertTask::Mujoco(crate::Task::Hopper));
        assert_eq!((h.total_timesteps, h.n_envs * h.n_steps), (200 * 8_192, 8_192));
        for t in ["hopper", "halfcheetah", "swimmer", "ant", "walker", "maze"] {
            let p = evaluation_ppo(ExpertTask::parse(t).unwrap());
            p.validate().unwrap_or_else(|e| panic!("{t}: {e}"));
        }
    }
}
