//! The expensive steps of the continuous experiments as units of work ([`edirl_units`]): each a JSON spec with
//! a seed, run once, its outputs kept in a content-addressed store, so `kill -9` loses at most the units in
//! flight and a rerun (or another machine) continues where it stopped.
//!
//! | kind | what | inputs | outputs |
//! |---|---|---|---|
//! | `expert` | PPO on the true reward in one design, then demonstrations (mean action) | none | `policy.json`, `demos.jsonl`, `level.json` |
//! | `airl` | AIRL (one design), AIRL-ME (several) or GAIL (`config.kind`) | `demos-K` (JSON Lines) | `reward.json` (not GAIL), `policy-K.json`, `disc.csv` |
//! | `rime` | RIME+WSD: one shared policy imitating every design's expert (`config`: [`RimeConfig`]) | `demos-K` | `policy.json` (deployed by its mean action), `rime.csv` |
//! | `bc` | behavioural cloning on every demonstration | `demos-K` | `policy.json` |
//! | `policy` | PPO on a learned reward in one design (fresh, or from `init`), then stochastic rollouts | `reward`, optional `init` (a policy) | `policy.json`, `trajectories.jsonl` |
//! | `evaluate` | the paper's evaluation: a fresh PPO on a learned reward, its true return | `reward` | `evaluation.json` |
//! | `deploy` | a given policy's mean-action true return in one design | `policy` | `evaluation.json` |
//!
//! Environments come from a [`World`]: the task's designs by key (the maze's or a MuJoCo task's design files;
//! a toy task in tests).

use crate::airl::{AirlConfig, AirlMe, ExpertData};
use crate::bc::{behavioural_cloning, BcConfig};
use crate::discriminator::Kind;
use crate::evaluate::evaluate_reward;
use crate::reward::{LearnedReward, LearnedRewardFn, RewardScale};
use crate::rime::{rime_csv, Rime, RimeConfig};
use edirl_learn::trajectory::{self, Trajectory};
use edirl_learn::{CurvePoint, Env, EnvReward, GaussianPolicy, PpoConfig, Trainer};
use edirl_units::{Registry, ResolvedInputs, UnitRunner, UnitSpec};
use rand::SeedableRng;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::path::Path;
use std::sync::Arc;

/// A task's designs by key, and how to build their environments.
pub trait World: Send + Sync + 'static {
    type E: Env;
    /// The task's name (recorded in trajectories and rewards).
    fn task(&self) -> &str;
    /// Copy `copy` of design `key`'s environment (an unknown key is an error naming it).
    fn make(&self, key: &str, copy: usize) -> Result<Self::E, String>;
    /// Whether design `key` is disabled (no actions: no expert is trained, it is not evaluated).
    fn disabled(&self, key: &str) -> bool;
}

/// A design's random and expert levels: the mean true return of its expert's first and last PPO update (the
/// paper's normalisation, reference notes §5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Level {
    pub random: f64,
    pub expert: f64,
}

/// What `evaluate` and `deploy` units write.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitEvaluation {
    pub design: String,
    /// Mean true return of the last 100 training episodes (`evaluate` only).
    pub train_return: Option<f64>,
    /// Mean true return of mean-action rollouts of the final (or deployed) policy.
    pub rollout_return: f64,
}

impl UnitEvaluation {
    /// The return the paper scores: the training return where there is one (the authors' rule), else the
    /// rollout return.
    pub fn scored_return(&self) -> f64 {
        self.train_return.unwrap_or(self.rollout_return)
    }
}

fn param<T: serde::de::DeserializeOwned>(spec: &UnitSpec, field: &str) -> Result<T, String> {
    let v = spec.params.get(field).ok_or_else(|| format!("params.{field}: missing"))?;
    serde_json::from_value(v.clone()).map_err(|e| format!("params.{field}: {e}"))
}

fn write(out: &Path, name: &str, bytes: &[u8]) -> Result<(), String> {
    edirl_core::files::write_atomic(&out.join(name), bytes).map_err(|e| e.to_string())
}

fn write_json(out: &Path, name: &str, v: &impl Serialize) -> Result<(), String> {
    write(out, name, &serde_json::to_vec(v).map_err(|e| e.to_string())?)
}

/// The demonstrations of inputs `demos-0`, `demos-1`, ... (one per design, in order).
fn demo_inputs(inputs: &ResolvedInputs, designs: usize) -> Result<Vec<Vec<Trajectory>>, String> {
    (0..designs).map(|k| trajectory::read_jsonl(inputs.path(&format!("demos-{k}"))?)).collect()
}

/// The mean true return of the episodes that ended within the first and within the last PPO update.
pub fn first_last_update_returns(curve: &[CurvePoint], per_update: u64, total: u64) -> Option<(f64, f64)> {
    let mean = |it: Vec<f64>| (!it.is_empty()).then(|| it.iter().sum::<f64>() / it.len() as f64);
    let first = mean(curve.iter().filter(|p| p.env_steps <= per_update).map(|p| p.episode_return).collect())?;
    let last_start = total.saturating_sub(per_update);
    let last = mean(curve.iter().filter(|p| p.env_steps > last_start).map(|p| p.episode_return).collect())?;
    Some((first, last))
}

struct Runner<W: World> {
    world: Arc<W>,
    kind: &'static str,
}

impl<W: World> Runner<W> {
    fn factory(&self, design: &str) -> Result<impl Fn(usize) -> W::E + '_, String> {
        self.world.make(design, 0).map_err(|e| format!("design {design:?}: {e}"))?;
        let d = design.to_string();
        Ok(move |i: usize| self.world.make(&d, i).expect("checked above"))
    }

    fn expert(&self, spec: &UnitSpec, out: &Path) -> Result<Option<Value>, String> {
        let design: String = param(spec, "design")?;
        let ppo: PpoConfig = param(spec, "ppo")?;
        let n: usize = param(spec, "demos")?;
        let make = self.factory(&design)?;
        let mut t = Trainer::new(&make, &ppo, spec.seed, None).map_err(|e| e.to_string())?;
        let disabled = self.world.disabled(&design);
        if !disabled {
            while !t.is_done() {
                edirl_core::interrupt::check_str()?;
                t.update_with(&(), &mut EnvReward);
            }
        }
        let policy = t.policy().clone();
        let mut env = make(0);
        let demos = trajectory::rollouts(&mut env, &policy, n, spec.seed, self.world.task(), &design, None);
        trajectory::write_jsonl(&out.join("demos.jsonl"), &demos)?;
        write_json(out, "policy.json", &policy)?;
        let per_update = (ppo.n_envs * ppo.n_steps) as u64;
        let level = if disabled {
            None
        } else {
            let (random, expert) = first_last_update_returns(t.curve(), per_update, t.env_steps())
                .ok_or("the expert's training saw no finished episode in its first or last update")?;
            Some(Level { random, expert })
        };
        write_json(out, "level.json", &level)?;
        let demo_return = trajectory::mean_return(&demos);
        Ok(Some(json!({"level": level, "demo_return": demo_return, "env_steps": t.env_steps()})))
    }

    fn airl(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let designs: Vec<String> = param(spec, "designs")?;
        let cfg: AirlConfig = param(spec, "config")?;
        let demos = demo_inputs(inputs, designs.len())?;
        let experts: Vec<ExpertData> =
            demos.iter().map(|d| ExpertData::from_trajectories(d)).collect::<Result<_, _>>()?;
        for d in &designs {
            self.world.make(d, 0).map_err(|e| format!("design {d:?}: {e}"))?;
        }
        let world = &self.world;
        let make = |k: usize, i: usize| world.make(&designs[k], i).expect("checked above");
        let mut run = AirlMe::new(&cfg, experts, make, spec.seed)?;
        while !run.is_done() {
            edirl_core::interrupt::check_str()?;
            run.iterate(&());
        }
        write(out, "disc.csv", crate::stats_csv(run.stats()).as_bytes())?;
        for (k, p) in run.policies().iter().enumerate() {
            write_json(out, &format!("policy-{k}.json"), p)?;
        }
        let method = match (cfg.kind, designs.len()) {
            (Kind::Gail, _) => "gail",
            (Kind::Airl, 1) => "airl",
            (Kind::Airl, _) => "airl-me",
        };
        if cfg.kind == Kind::Airl {
            let r = run.learned_reward(self.world.task(), &designs).ok_or("AIRL finished without a snapshot of g")?;
            let mut r = r;
            r.method = method.into();
            r.save_json(&out.join("reward.json"))?;
        }
        let last = run.stats().last().copied();
        Ok(Some(json!({"method": method, "env_steps": run.env_steps(), "last": last})))
    }

    fn rime(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let designs: Vec<String> = param(spec, "designs")?;
        let cfg: RimeConfig = param(spec, "config")?;
        let demos = demo_inputs(inputs, designs.len())?;
        let experts: Vec<ExpertData> =
            demos.iter().map(|d| ExpertData::from_trajectories(d)).collect::<Result<_, _>>()?;
        for d in &designs {
            self.world.make(d, 0).map_err(|e| format!("design {d:?}: {e}"))?;
        }
        let world = &self.world;
        let make = |k: usize| world.make(&designs[k], 0).expect("checked above");
        let mut run = Rime::new(&cfg, experts, make, spec.seed)?;
        while !run.is_done() {
            edirl_core::interrupt::check_str()?;
            run.iterate(&());
        }
        write(out, "rime.csv", rime_csv(run.stats(), designs.len()).as_bytes())?;
        write_json(out, "policy.json", run.policy())?;
        let last = run.stats().last().cloned();
        Ok(Some(json!({"method": "rime", "env_steps": run.env_steps(), "last": last})))
    }

    fn bc(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let designs: Vec<String> = param(spec, "designs")?;
        let cfg: BcConfig = param(spec, "config")?;
        let demos = demo_inputs(inputs, designs.len())?;
        let data: Vec<ExpertData> = demos.iter().map(|d| ExpertData::from_trajectories(d)).collect::<Result<_, _>>()?;
        let first = designs.first().ok_or("params.designs: empty")?;
        let space = self.world.make(first, 0)?.action_space();
        let refs: Vec<&ExpertData> = data.iter().collect();
        let fit = behavioural_cloning(&refs, &space, &cfg, spec.seed)?;
        write_json(out, "policy.json", &fit.policy)?;
        Ok(Some(json!({"final_mse": fit.epoch_mse.last()})))
    }

    fn policy(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let design: String = param(spec, "design")?;
        let ppo: PpoConfig = param(spec, "ppo")?;
        let n: usize = param(spec, "rollouts")?;
        let reward = LearnedReward::load_json(inputs.path("reward")?)?;
        let make = self.factory(&design)?;
        // A warm start (`init`, ED's `WarmStart`): the reward's own AIRL generator.
        let init = match inputs.get("init") {
            Some(p) => Some(GaussianPolicy::load_json(p).map_err(|e| format!("input init ({}): {e}", p.display()))?),
            None => None,
        };
        let mut f = LearnedRewardFn::new(reward, RewardScale::Online);
        let mut t = Trainer::new(&make, &ppo, spec.seed, init.as_ref()).map_err(|e| e.to_string())?;
        while !t.is_done() {
            edirl_core::interrupt::check_str()?;
            t.update_with(&(), &mut f);
        }
        let policy = t.policy().clone();
        let mut env = make(0);
        // Stochastic rollouts (the authors' regret estimate samples the policy), from the start states and
        // noise of `rollout_seed`, shared by every policy valued in this design.
        let rollout_seed: u64 = param(spec, "rollout_seed")?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(rollout_seed);
        let trajs =
            trajectory::rollouts(&mut env, &policy, n, rollout_seed, self.world.task(), &design, Some(&mut rng));
        trajectory::write_jsonl(&out.join("trajectories.jsonl"), &trajs)?;
        write_json(out, "policy.json", &policy)?;
        let true_return = trajs.iter().map(|t| t.ret).sum::<f64>() / trajs.len().max(1) as f64;
        Ok(Some(json!({"true_return": true_return, "env_steps": t.env_steps()})))
    }

    fn evaluate(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let design: String = param(spec, "design")?;
        let ppo: PpoConfig = param(spec, "ppo")?;
        let episodes: usize = param(spec, "episodes")?;
        let reward = LearnedReward::load_json(inputs.path("reward")?)?;
        let make = self.factory(&design)?;
        let mut f = LearnedRewardFn::new(reward, RewardScale::Online);
        let (ev, _) = evaluate_reward(&make, &ppo, &mut f, spec.seed, episodes)?;
        // The score is the training return (the authors' rule); without one (no episode finished) the unit fails
        // rather than be scored by the rollout return unannounced.
        if !ev.train_return.is_finite() {
            return Err(format!(
                "design {design}: no training episode finished within the evaluation's {} environment steps; \
                 raise eval_ppo.total_timesteps",
                ev.env_steps
            ));
        }
        let e = UnitEvaluation { design, train_return: Some(ev.train_return), rollout_return: ev.rollout_return };
        write_json(out, "evaluation.json", &e)?;
        Ok(Some(serde_json::to_value(&e).map_err(|e| e.to_string())?))
    }

    fn deploy(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let design: String = param(spec, "design")?;
        let episodes: usize = param(spec, "episodes")?;
        let path = inputs.path("policy")?;
        let policy = GaussianPolicy::load_json(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut env = self.world.make(&design, 0).map_err(|e| format!("design {design:?}: {e}"))?;
        if policy.obs_dim() != env.obs_dim() || policy.action_dim() != env.action_space().dim() {
            return Err(format!("the policy's observation/action sizes do not fit design {design:?}"));
        }
        let eps = trajectory::rollouts(&mut env, &policy, episodes, spec.seed, self.world.task(), &design, None);
        let ret = eps.iter().map(|t| t.ret).sum::<f64>() / eps.len().max(1) as f64;
        let e = UnitEvaluation { design, train_return: None, rollout_return: ret };
        write_json(out, "evaluation.json", &e)?;
        Ok(Some(serde_json::to_value(&e).map_err(|e| e.to_string())?))
    }
}

impl<W: World> UnitRunner for Runner<W> {
    fn run(&self, spec: &UnitSpec, inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
        let task: String = param(spec, "task")?;
        if task != self.world.task() {
            return Err(format!("params.task: {task:?}, but this runner is for {:?}", self.world.task()));
        }
        match self.kind {
            "expert" => self.expert(spec, out),
            "airl" => self.airl(spec, inputs, out),
            "bc" => self.bc(spec, inputs, out),
            "rime" => self.rime(spec, inputs, out),
            "policy" => self.policy(spec, inputs, out),
            "evaluate" => self.evaluate(spec, inputs, out),
            "deploy" => self.deploy(spec, inputs, out),
            k => Err(format!("unknown unit kind {k:?}")),
        }
    }
}

/// Every kind of this module for `world`'s task.
pub fn registry<W: World>(world: Arc<W>) -> Registry {
    let mut r = Registry::new();
    for kind in ["expert", "airl", "bc", "rime", "policy", "evaluate", "deploy"] {
        r.register(kind, Runner { world: world.clone(), kind });
    }
    r
}
