//! Environments for RL and IRL, parametrised by a *design*, and a vectorised wrapper stepping copies in parallel.
//!
//! A design is the set of parameters that picks one member of an environment family (a target position, a mass,
//! a wall layout, ...). Environment design for IRL chooses designs to show the expert in, so designs must be
//! serialisable and cheap to clone.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// The set of valid actions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum ActionSpace {
    /// A box `[low, high]` in R^n; continuous policies sample unbounded actions and the caller clips them.
    Box { low: Vec<f32>, high: Vec<f32> },
    /// `n` discrete actions; an action is passed as a one-element slice holding the index as f32.
    Discrete(usize),
}

impl ActionSpace {
    /// Length of the action slice passed to [`Env::step`].
    pub fn dim(&self) -> usize {
        match self {
            ActionSpace::Box { low, .. } => low.len(),
            ActionSpace::Discrete(_) => 1,
        }
    }

    /// Clips a continuous action into the box, in place (no-op for discrete spaces).
    pub fn clip(&self, action: &mut [f32]) {
        if let ActionSpace::Box { low, high } = self {
            for ((a, &lo), &hi) in action.iter_mut().zip(low).zip(high) {
                *a = a.clamp(lo, hi);
            }
        }
    }
}

/// The outcome of one environment step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f64,
    /// The episode ended in a terminal state (no future reward: do not bootstrap).
    pub terminated: bool,
    /// The episode was cut off, e.g. by a time limit (the state is not terminal: bootstrap from `obs`).
    pub truncated: bool,
}

/// A single environment instance.
pub trait Env: Send {
    /// Parameters defining one member of the environment set.
    type Design: Serialize + DeserializeOwned + Clone + Send + Sync + 'static;

    fn obs_dim(&self) -> usize;
    fn action_space(&self) -> ActionSpace;
    /// Starts an episode; all randomness of the episode derives from `seed`.
    fn reset(&mut self, seed: u64) -> Vec<f32>;
    /// Advances one step. Continuous actions arrive already clipped by the caller if it wants clipping.
    fn step(&mut self, action: &[f32]) -> Step;
    fn design(&self) -> Self::Design;
    /// Changes the design; it is guaranteed to be in effect from the next [`Env::reset`]. A design that cannot be
    /// applied (e.g. one naming a body the model lacks) is an error and leaves the environment as it was.
    fn set_design(&mut self, design: Self::Design) -> Result<(), String>;

    /// The complete simulation state that [`Env::step`] depends on (positions, velocities, step counter, solver
    /// warm starts, episode randomness), for checkpoints that resume *exactly*: after
    /// `other.restore(&env.snapshot().unwrap())` on a copy with the same design, `other.step(a)` returns bitwise
    /// what `env.step(a)` returns. `None` (the default) means unsupported; a resumed run then starts a fresh
    /// episode in this copy.
    fn snapshot(&self) -> Option<serde_json::Value> {
        None
    }

    /// Restores a state taken by [`Env::snapshot`]. Errors name what does not fit (e.g. a wrong length).
    fn restore(&mut self, snapshot: &serde_json::Value) -> Result<(), String> {
        let _ = snapshot;
        Err("this environment does not support snapshots".into())
    }
}

/// Return and length of a finished episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeStats {
    pub ret: f64,
    pub len: usize,
}

/// The outcome of stepping every copy of a [`VecEnv`] once. Copies whose episode ended were reset automatically:
/// `obs` holds the first observation of the new episode and `final_obs` the last one of the old episode.
#[derive(Debug, Clone, PartialEq)]
pub struct VecStep {
    /// `[n_envs, obs_dim]`, after automatic resets.
    pub obs: Vec<f32>,
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// For copies whose episode ended this step: the observation reached (needed to bootstrap at truncation).
    pub final_obs: Vec<Option<Vec<f32>>>,
    /// For copies whose episode ended this step: its undiscounted return and length.
    pub episodes: Vec<Option<EpisodeStats>>,
}

/// The state of a [`VecEnv`] (see [`VecEnv::snapshot`]): per copy its reset-seed stream, the running episode
/// return and length, and the environment's own [`Env::snapshot`] if it has one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VecEnvSnapshot {
    /// Current observations, `[n_envs, obs_dim]`.
    pub obs: Vec<f32>,
    pub slots: Vec<SlotSnapshot>,
}

/// One copy of a [`VecEnvSnapshot`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlotSnapshot {
    pub seeds: ChaCha8Rng,
    pub ret: f64,
    pub len: usize,
    pub env: Option<serde_json::Value>,
}

struct Slot<E> {
    env: E,
    /// Stream of reset seeds for this copy: results do not depend on how copies are spread over threads.
    seeds: ChaCha8Rng,
    ret: f64,
    len: usize,
}

/// Several copies of an environment stepped in parallel with rayon, with automatic resets.
pub struct VecEnv<E: Env> {
    slots: Vec<Slot<E>>,
    obs: Vec<f32>,
    obs_dim: usize,
    action_space: ActionSpace,
}

impl<E: Env> VecEnv<E> {
    /// Wraps `envs` (all with the same spaces); copy `i` draws its reset seeds from `seed::rng(seed, i)`.
    pub fn new(envs: Vec<E>, seed: u64) -> Self {
        assert!(!envs.is_empty(), "VecEnv needs at least one environment");
        let obs_dim = envs[0].obs_dim();
        let action_space = envs[0].action_space();
        assert!(envs.iter().all(|e| e.obs_dim() == obs_dim && e.action_space() == action_space), "mixed spaces");
        let slots = envs
            .into_iter()
            .enumerate()
            .map(|(i, env)| Slot { env, seeds: edirl_core::seed::rng(seed, i as u64), ret: 0.0, len: 0 })
            .collect();
        let mut v = VecEnv { slots, obs: Vec::new(), obs_dim, action_space };
        v.reset();
        v
    }

    /// `n` copies from `factory(i)`.
    pub fn from_factory(n: usize, factory: impl Fn(usize) -> E, seed: u64) -> Self {
        Self::new((0..n).map(factory).collect(), seed)
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    pub fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }
    /// Current observations, `[n_envs, obs_dim]`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    pub fn env(&self, i: usize) -> &E {
        &self.slots[i].env
    }
    /// Mutable access, e.g. to change a copy's design (call [`VecEnv::reset`] afterwards to apply it at once).
    pub fn env_mut(&mut self, i: usize) -> &mut E {
        &mut self.slots[i].env
    }

    /// The state of every copy, for checkpoints.
    pub fn snapshot(&self) -> VecEnvSnapshot {
        VecEnvSnapshot {
            obs: self.obs.clone(),
            slots: self
                .slots
                .iter()
                .map(|s| SlotSnapshot { seeds: s.seeds.clone(), ret: s.ret, len: s.len, env: s.env.snapshot() })
                .collect(),
        }
    }

    /// Restores a [`VecEnv::snapshot`] taken of copies with the same designs. Copies without an environment
    /// snapshot (the environment does not support [`Env::snapshot`]) start a new episode with the next seed of
    /// their stream. Returns true if every copy was restored exactly.
    pub fn restore(&mut self, snap: &VecEnvSnapshot) -> Result<bool, String> {
        if snap.slots.len() != self.slots.len() || snap.obs.len() != self.slots.len() * self.obs_dim {
            return Err(format!(
                "snapshot of {} copies with {} observation values; this VecEnv has {} copies of dimension {}",
                snap.slots.len(),
                snap.obs.len(),
                self.slots.len(),
                self.obs_dim
            ));
        }
        let mut exact = true;
        for (i, (slot, s)) in self.slots.iter_mut().zip(&snap.slots).enumerate() {
            slot.seeds = s.seeds.clone();
            let row = i * self.obs_dim..(i + 1) * self.obs_dim;
            match &s.env {
                Some(state) => {
                    slot.env.restore(state).map_err(|e| format!("copy {i}: {e}"))?;
                    (slot.ret, slot.len) = (s.ret, s.len);
                    self.obs[row.clone()].copy_from_slice(&snap.obs[row]);
                }
                None => {
                    exact = false;
                    (slot.ret, slot.len) = (0.0, 0);
                    let seed = slot.seeds.random::<u64>();
                    let obs = slot.env.reset(seed);
                    self.obs[row].copy_from_slice(&obs);
                }
            }
        }
        Ok(exact)
    }

    /// Resets every copy (with the next seed of its stream) and returns the observations.
    pub fn reset(&mut self) -> &[f32] {
        let obs: Vec<Vec<f32>> = self
            .slots
            .par_iter_mut()
            .map(|s| {
                s.ret = 0.0;
                s.len = 0;
                let seed = s.seeds.random::<u64>();
                s.env.reset(seed)
            })
            .collect();
        self.obs = obs.concat();
        &self.obs
    }

    /// Steps every copy with its slice of `actions` (`[n_envs, action_dim]`), resetting finished episodes.
    pub fn step(&mut self, actions: &[f32]) -> VecStep {
        let adim = self.action_space.dim();
        assert_eq!(actions.len(), adim * self.slots.len(), "VecEnv::step: actions are not [n_envs, {adim}]");
        let results: Vec<(Step, Option<Vec<f32>>, Option<EpisodeStats>)> = self
            .slots
            .par_iter_mut()
            .zip(actions.par_chunks(adim))
            .map(|(s, a)| {
                let mut step = s.env.step(a);
                s.ret += step.reward;
                s.len += 1;
                if step.terminated || step.truncated {
                    let stats = EpisodeStats { ret: s.ret, len: s.len };
                    s.ret = 0.0;
                    s.len = 0;
                    let seed = s.seeds.random::<u64>();
                    let first = s.env.reset(seed);
                    let last = std::mem::replace(&mut step.obs, first);
                    (step, Some(last), Some(stats))
                } else {
                    (step, None, None)
                }
            })
            .collect();
        let n = results.len();
        let mut out = VecStep {
            obs: Vec::with_capacity(n * self.obs_dim),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            final_obs: Vec::with_capacity(n),
            episodes: Vec::with_capacity(n),
        };
        for (step, last, stats) in results {
            debug_assert_eq!(step.obs.len(), self.obs_dim);
            out.obs.extend_from_slice(&step.obs);
            out.rewards.push(step.reward);
            out.terminated.push(step.terminated);
            out.truncated.push(step.truncated && !step.terminated);
            out.final_obs.push(last);
            out.episodes.push(stats);
        }
        self.obs.clone_from(&out.obs);
        out
    }
}

/// The design of a [`PointReach`] task.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointReachDesign {
    pub target: [f32; 2],
    pub mass: f32,
    /// Linear velocity damping per unit time.
    pub damping: f32,
}

impl Default for PointReachDesign {
    fn default() -> Self {
        PointReachDesign { target: [0.5, 0.5], mass: 1.0, damping: 0.5 }
    }
}

/// A 2-D point mass with velocity inside the square `[-2, 2]^2` (inelastic walls). Action: a force in `[-1, 1]^2`
/// (clipped). Reward: `-|target - pos| - 0.01 |a|^2` per step. Start: uniform in `[-1, 1]^2` at rest. Episodes
/// last `horizon` steps (50 by default) and end by truncation, never termination. Observation (6):
/// position, velocity, target − position. Semi-implicit Euler with `dt = 0.1`.
#[derive(Debug, Clone)]
pub struct PointReach {
    pub design: PointReachDesign,
    pub horizon: usize,
    pos: [f32; 2],
    vel: [f32; 2],
    t: usize,
}

impl PointReach {
    pub const DT: f32 = 0.1;
    pub const ACTION_COST: f32 = 0.01;
    pub const BOUND: f32 = 2.0;

    pub fn new(design: PointReachDesign) -> Self {
        PointReach { design, horizon: 50, pos: [0.0; 2], vel: [0.0; 2], t: 0 }
    }

    fn observe(&self) -> Vec<f32> {
        let [tx, ty] = self.design.target;
        vec![self.pos[0], self.pos[1], self.vel[0], self.vel[1], tx - self.pos[0], ty - self.pos[1]]
    }

    fn distance(&self) -> f32 {
        let dx = self.design.target[0] - self.pos[0];
        let dy = self.design.target[1] - self.pos[1];
        (dx * dx + dy * dy).sqrt()
    }
}

impl Default for PointReach {
    fn default() -> Self {
        Self::new(PointReachDesign::default())
    }
}

impl Env for PointReach {
    type Design = PointReachDesign;

    fn obs_dim(&self) -> usize {
        6
    }
    fn action_space(&self) -> ActionSpace {
        ActionSpace::Box { low: vec![-1.0; 2], high: vec![1.0; 2] }
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.pos = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        self.vel = [0.0; 2];
        self.t = 0;
        self.observe()
    }
    fn step(&mut self, action: &[f32]) -> Step {
        assert_eq!(action.len(), 2, "PointReach takes a 2-D force");
        let d = self.design;
        let mut cost = 0.0;
        for (i, &a) in action.iter().enumerate() {
            let f = a.clamp(-1.0, 1.0);
            cost += f * f;
            self.vel[i] += Self::DT * (f / d.mass - d.damping * self.vel[i]);
            self.pos[i] += Self::DT * self.vel[i];
            if self.pos[i].abs() > Self::BOUND {
                self.pos[i] = self.pos[i].clamp(-Self::BOUND, Self::BOUND);
                self.vel[i] = 0.0;
            }
        }
        self.t += 1;
        let reward = -(self.distance() as f64) - (Self::ACTION_COST * cost) as f64;
        Step { obs: self.observe(), reward, terminated: false, truncated: self.t >= self.horizon }
    }
    fn design(&self) -> PointReachDesign {
        self.design
    }
    fn set_design(&mut self, design: PointReachDesign) -> Result<(), String> {
        if !(design.mass.is_finite() && design.mass > 0.0) {
            return Err(format!("PointReach design: mass is {}; it must be finite and > 0", design.mass));
        }
        if !(design.damping.is_finite() && design.target.iter().all(|t| t.is_finite())) {
            return Err("PointReach design: damping and target must be finite".into());
        }
        self.design = design;
        Ok(())
    }
    fn snapshot(&self) -> Option<serde_json::Value> {
        Some(serde_json::json!({"pos": self.pos, "vel": self.vel, "t": self.t}))
    }
    fn restore(&mut self, snapshot: &serde_json::Value) -> Result<(), String> {
        #[derive(Deserialize)]
        struct State {
            pos: [f32; 2],
            vel: [f32; 2],
            t: usize,
        }
        let s: State = serde_json::from_value(snapshot.clone()).map_err(|e| format!("PointReach snapshot: {e}"))?;
        (self.pos, self.vel, self.t) = (s.pos, s.vel, s.t);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(threads: usize) -> (Vec<f32>, Vec<f64>, Vec<EpisodeStats>) {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut venv = VecEnv::from_factory(
                5,
                |i| PointReach::new(PointReachDesign { target: [0.1 * i as f32, -0.2], ..Default::default() }),
                42,
            );
            let mut rng = edirl_core::seed::rng(1, 2);
            let (mut obs, mut rewards, mut eps) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..120 {
                let a: Vec<f32> = (0..10).map(|_| rng.random_range(-1.5..1.5)).collect();
                let s = venv.step(&a);
                obs.extend(s.obs);
                rewards.extend(s.rewards);
                eps.extend(s.episodes.into_iter().flatten());
            }
            (obs, rewards, eps)
        })
    }

    #[test]
    fn vec_env_is_deterministic_across_thread_counts() {
        let one = run(1);
        let two = run(2);
        assert_eq!(one, two);
        assert_eq!(one.2.len(), 10, "5 copies x 2 finished 50-step episodes");
        assert!(one.2.iter().all(|e| e.len == 50));
    }

    #[test]
    fn vec_env_auto_resets_with_final_obs() {
        let mut venv = VecEnv::from_factory(2, |_| PointReach::default(), 3);
        for t in 1..=50 {
            let s = venv.step(&[0.0; 4]);
            assert_eq!(s.truncated, vec![t == 50; 2]);
            assert_eq!(s.terminated, vec![false; 2]);
            if t == 50 {
                let last = s.final_obs[0].as_ref().unwrap();
                assert_eq!(&last[2..4], &[0.0, 0.0]);
                assert_ne!(&s.obs[..6], last.as_slice(), "new episode starts elsewhere");
                let r = s.episodes[0].unwrap().ret;
                assert!(r < 0.0);
            }
        }
    }

    #[test]
    fn point_reach_physics_and_design() {
        let mut env = PointReach::default();
        env.reset(0);
        env.pos = [0.0, 0.0];
        let s = env.step(&[5.0, -1.0]);
        // Clipped force 1, mass 1: v = 0.1, x = 0.01.
        assert!((s.obs[0] - 0.01).abs() < 1e-6 && (s.obs[1] + 0.01).abs() < 1e-6);
        assert!((s.obs[2] - 0.1).abs() < 1e-6);
        let want = -(((0.5f64 - 0.01).powi(2) + (0.5f64 + 0.01).powi(2)).sqrt()) - 0.02;
        assert!((s.reward - want).abs() < 1e-5, "{} vs {want}", s.reward);
        let d = PointReachDesign { target: [-1.0, 1.0], mass: 2.0, damping: 0.0 };
        let json = serde_json::to_string(&d).unwrap();
        env.set_design(serde_json::from_str(&json).unwrap()).unwrap();
        assert!(env.set_design(PointReachDesign { mass: 0.0, ..d }).is_err());
        assert_eq!(env.design(), d, "a refused design leaves the environment as it was");
        assert_eq!(env.design(), d);
        let o = env.reset(1);
        assert!((o[4] - (-1.0 - o[0])).abs() < 1e-6);
    }
}
