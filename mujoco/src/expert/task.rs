//! `--task` and `--design`: [`ExpertTask`] with its per-task PPO presets ([`ExpertTask::ppo_defaults`]), the design
//! specs (`base` or `SET:ID`) of the MuJoCo tasks and the maze, the keys of a design file, and `--config` merging.

use std::path::Path;

use crate::pointmaze::{parse_maze_designs, MazeDesign};
use crate::{Design, Task};
use edirl_learn::PpoConfig;
use serde_json::Value;

/// What `--task` names: one of the MuJoCo [`Task`]s or the continuous point-mass maze.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExpertTask {
    Mujoco(Task),
    /// [`crate::pointmaze::PointMaze`] through [`MazeLearnEnv`](crate::learn::MazeLearnEnv).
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

pub(super) fn parse_design(task: Task, spec: &str) -> Result<Design, String> {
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

pub(super) fn parse_maze_design(spec: &str) -> Result<MazeDesign, String> {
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

pub(super) fn load_config(task: ExpertTask, path: Option<&Path>, steps: Option<u64>) -> Result<PpoConfig, String> {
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
