//! Bridge to `edirl-learn`: [`LearnEnv`] implements [`edirl_learn::Env`] for a [`MujocoEnv`], so
//! [`edirl_learn::train`] (PPO) and [`edirl_learn::VecEnv`] run on Hopper, HalfCheetah, Swimmer and Ant.
//!
//! - Design: the crate's [`Design`] (serialisable through the serde impls below, which mirror its fields).
//! - Observations: the [`MujocoEnv`] observation as `f32`.
//! - Actions: a Box from the compiled model's actuator `ctrlrange` (see [`ActionBounds`]); [`LearnEnv::step`]
//!   passes the action on as given (PPO clips it to the box first, so the control cost sees the clipped action).
//! - Episodes: `terminated` when Hopper or Ant become unhealthy, `truncated` after [`EnvOptions::max_steps`].
//!
//! ```no_run
//! use edirl_mujoco::{learn::LearnEnv, Design, EnvOptions, Task};
//! let cfg = edirl_learn::PpoConfig { total_timesteps: 100_000, ..Default::default() };
//! let make = LearnEnv::factory(Task::Hopper, Design::base(), EnvOptions::default());
//! let out = edirl_learn::train(make, &cfg, 0, &(), |_| {}).unwrap();
//! println!("{} episodes", out.curve.len());
//! ```

use std::collections::BTreeMap;

use edirl_learn::env::{ActionSpace, Env, Step};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::design::Design;
use crate::env::{EnvOptions, MujocoEnv};
use crate::Task;

/// Where the action box comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActionBounds {
    /// The `ctrlrange` of the model with the current design applied: disabled actuators get `[0, 0]`, so a
    /// disabled design also has no control cost. Copies in one [`edirl_learn::VecEnv`] must then share the set of
    /// disabled actuators, and a [`Env::set_design`] that disables actuators changes the action space.
    #[default]
    Design,
    /// The `ctrlrange` of the task's base model (`[-1, 1]` for every actuator of the four tasks), whatever the
    /// design: the space never changes, and MuJoCo clamps controls of disabled actuators to zero (they still cost).
    Base,
}

/// A [`MujocoEnv`] seen as an [`edirl_learn::Env`]. `Send` (one per rayon worker).
#[derive(Debug)]
pub struct LearnEnv {
    env: MujocoEnv,
    bounds: ActionBounds,
    action_space: ActionSpace,
}

fn box_of(env: &MujocoEnv) -> ActionSpace {
    let (low, high) = env.action_bounds().into_iter().map(|(l, h)| (l as f32, h as f32)).unzip();
    ActionSpace::Box { low, high }
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

impl LearnEnv {
    /// Builds the task with `design` applied (action box from the design's model).
    pub fn new(task: Task, design: &Design, opts: EnvOptions) -> Result<Self, String> {
        Self::with_bounds(task, design, opts, ActionBounds::Design)
    }

    pub fn with_bounds(task: Task, design: &Design, opts: EnvOptions, bounds: ActionBounds) -> Result<Self, String> {
        let env = MujocoEnv::new(task, design, opts)?;
        let action_space = match bounds {
            ActionBounds::Design => box_of(&env),
            ActionBounds::Base => box_of(&MujocoEnv::new(task, &Design::base(), EnvOptions::default())?),
        };
        Ok(LearnEnv { env, bounds, action_space })
    }

    /// A factory for [`edirl_learn::train`] / [`edirl_learn::VecEnv::from_factory`]: every copy gets `design`.
    ///
    /// # Panics
    /// When called, if the model cannot be built (bad design or missing assets).
    pub fn factory(task: Task, design: Design, opts: EnvOptions) -> impl Fn(usize) -> LearnEnv + Clone {
        move |_| LearnEnv::new(task, &design, opts.clone()).unwrap_or_else(|e| panic!("{task:?}: {e}"))
    }

    pub fn task(&self) -> Task {
        self.env.task()
    }
    pub fn bounds(&self) -> ActionBounds {
        self.bounds
    }
    pub fn inner(&self) -> &MujocoEnv {
        &self.env
    }
    pub fn inner_mut(&mut self) -> &mut MujocoEnv {
        &mut self.env
    }
    pub fn into_inner(self) -> MujocoEnv {
        self.env
    }
}

impl Env for LearnEnv {
    type Design = Design;

    fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }
    fn action_space(&self) -> ActionSpace {
        self.action_space.clone()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        to_f32(&self.env.reset(seed))
    }
    fn step(&mut self, action: &[f32]) -> Step {
        let a: Vec<f64> = action.iter().map(|&x| x as f64).collect();
        let s = self.env.step(&a);
        Step { obs: to_f32(&s.obs), reward: s.reward, terminated: s.terminated, truncated: s.truncated }
    }
    fn design(&self) -> Design {
        self.env.design().clone()
    }
    /// Rebuilds the model at once (the state is reset with seed 0; call [`Env::reset`] to start an episode). A
    /// design that cannot be applied to the task's model is an error and leaves the environment unchanged.
    fn set_design(&mut self, design: Design) -> Result<(), String> {
        let task = self.env.task();
        let opts = self.env.options().clone();
        *self = LearnEnv::with_bounds(task, &design, opts, self.bounds).map_err(|e| format!("{task:?}: {e}"))?;
        Ok(())
    }
    /// [`MujocoEnv::snapshot`]: exact (the action box is fixed by the design).
    fn snapshot(&self) -> Option<serde_json::Value> {
        Some(self.env.snapshot())
    }
    /// [`MujocoEnv::restore`].
    fn restore(&mut self, snapshot: &serde_json::Value) -> Result<(), String> {
        self.env.restore(snapshot)
    }
}

/// Serde form of [`Design`]: its fields one to one (0-based ids; map keys become strings in JSON). This is NOT
/// the `reference-env-sets` format (use [`crate::parse_design_str`] for that), which needs the task to parse.
#[derive(Serialize, Deserialize)]
#[serde(rename = "Design", deny_unknown_fields)]
struct DesignRepr {
    #[serde(default)]
    params_id: Option<i64>,
    #[serde(default)]
    gravity: Option<f64>,
    #[serde(default)]
    masses: BTreeMap<usize, f64>,
    #[serde(default)]
    half_lengths: BTreeMap<usize, f64>,
    #[serde(default)]
    radii: BTreeMap<usize, f64>,
    #[serde(default)]
    disabled_legs: Vec<usize>,
    #[serde(default)]
    disabled: bool,
    #[serde(default)]
    unapplied: BTreeMap<String, f64>,
}

impl Serialize for Design {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let d = self.clone();
        DesignRepr {
            params_id: d.params_id,
            gravity: d.gravity,
            masses: d.masses,
            half_lengths: d.half_lengths,
            radii: d.radii,
            disabled_legs: d.disabled_legs,
            disabled: d.disabled,
            unapplied: d.unapplied,
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for Design {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let r = DesignRepr::deserialize(d)?;
        Ok(Design {
            params_id: r.params_id,
            gravity: r.gravity,
            masses: r.masses,
            half_lengths: r.half_lengths,
            radii: r.radii,
            disabled_legs: r.disabled_legs,
            disabled: r.disabled,
            unapplied: r.unapplied,
        })
    }
}

/// The continuous point-mass maze as an [`edirl_learn::Env`] (observation `(x, y, d0, d1, d2)`, actions in the
/// design's box: `[-1, 1]^2`, or `[0, 0]^2` for a disabled design), so PPO can train maze experts.
pub struct MazeLearnEnv {
    env: crate::pointmaze::PointMaze,
    action_space: ActionSpace,
}

impl std::fmt::Debug for MazeLearnEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MazeLearnEnv").field("design", self.env.design()).finish()
    }
}

impl MazeLearnEnv {
    pub fn new(design: &crate::pointmaze::MazeDesign) -> Result<Self, String> {
        let env = crate::pointmaze::PointMaze::new(design)?;
        let b = env.action_bounds();
        let action_space = ActionSpace::Box {
            low: b.iter().map(|x| x.0 as f32).collect(),
            high: b.iter().map(|x| x.1 as f32).collect(),
        };
        Ok(MazeLearnEnv { env, action_space })
    }

    /// A factory for [`edirl_learn::train`] and [`edirl_learn::VecEnv::from_factory`].
    ///
    /// # Panics
    /// If the design cannot be compiled (validate it first with [`crate::pointmaze::parse_maze_designs`]).
    pub fn factory(design: crate::pointmaze::MazeDesign) -> impl Fn(usize) -> MazeLearnEnv + Clone {
        move |_| MazeLearnEnv::new(&design).unwrap_or_else(|e| panic!("point-mass maze: {e}"))
    }

    pub fn inner(&self) -> &crate::pointmaze::PointMaze {
        &self.env
    }
}

impl Env for MazeLearnEnv {
    type Design = crate::pointmaze::MazeDesign;

    fn obs_dim(&self) -> usize {
        5
    }
    fn action_space(&self) -> ActionSpace {
        self.action_space.clone()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        to_f32(&self.env.reset(seed))
    }
    fn step(&mut self, action: &[f32]) -> Step {
        // Clip to the design's box first (a disabled design then pays no action cost, as under RLlib).
        let mut clipped = action.to_vec();
        self.action_space.clip(&mut clipped);
        let a: Vec<f64> = clipped.iter().map(|&x| x as f64).collect();
        let s = self.env.step(&a);
        Step { obs: to_f32(&s.obs), reward: s.reward, terminated: s.terminated, truncated: s.truncated }
    }
    fn design(&self) -> crate::pointmaze::MazeDesign {
        self.env.design().clone()
    }
    /// Rebuilds the model at once; a design that cannot be compiled is an error and leaves the maze unchanged.
    fn set_design(&mut self, design: crate::pointmaze::MazeDesign) -> Result<(), String> {
        *self = MazeLearnEnv::new(&design).map_err(|e| format!("point-mass maze: {e}"))?;
        Ok(())
    }
    /// [`crate::pointmaze::PointMaze::snapshot`]: exact.
    fn snapshot(&self) -> Option<serde_json::Value> {
        Some(self.env.snapshot())
    }
    /// [`crate::pointmaze::PointMaze::restore`].
    fn restore(&mut self, snapshot: &serde_json::Value) -> Result<(), String> {
        self.env.restore(snapshot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send<T: Send>() {}

    #[test]
    fn learn_env_is_send() {
        assert_send::<LearnEnv>();
    }
}
