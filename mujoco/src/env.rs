//! Environments with gymnasium v5 conventions (Hopper-v5, HalfCheetah-v5, Swimmer-v5, Ant-v5, Walker2d-v5 default
//! kwargs).
//!
//! | task | obs | reward | terminated |
//! |---|---|---|---|
//! | Hopper | `qpos[1..]` (5), clip(qvel, ±10) (6) = 11 | Δx/dt + 1·healthy − 1e-3·Σa² | not healthy: z = `qpos[1]` in (.7, ∞), angle `qpos[2]` in (−.2, .2), all of `(qpos, qvel)[2..]` in (−100, 100) |
//! | HalfCheetah | `qpos[1..]` (8), qvel (9) = 17 | Δx/dt − 0.1·Σa² | never |
//! | Swimmer | `qpos[2..]` (3), qvel (5) = 8 | Δx/dt − 1e-4·Σa² | never |
//! | Ant | `qpos[2..]` (13), qvel (14), clip(`cfrc_ext[1..]`, ±1) (78) = 105 | Δx_torso/dt + 1·healthy − 0.5·Σa² − 5e-4·Σ clip(cfrc_ext)² | not healthy: finite state and z = `qpos[2]` in [.2, 1] |
//! | Walker2d | `qpos[1..]` (8), clip(qvel, ±10) (9) = 17 | Δx/dt + 1·healthy − 1e-3·Σa² | not healthy: z = `qpos[1]` in (.8, 2), angle `qpos[2]` in (−1, 1) |
//!
//! Episodes truncate after [`EnvOptions::max_steps`] (1000) steps. Reset noise (v5): Hopper qpos, qvel ± U(5e-3);
//! HalfCheetah qpos ± U(.1), qvel + .1·N(0,1); Swimmer qpos, qvel ± U(.1); Ant qpos ± U(.1), qvel + .1·N(0,1);
//! Walker2d qpos, qvel ± U(5e-3). Frame skips 4, 5, 4, 5, 4 (dt .008, .05, .04, .05, .008).
//!
//! Conventions where the reference (gym 0.23 `*_v3` + the authors' wrappers) differs:
//! - Swimmer: the reference observes positions too (10 dims) and divides `obs[0]` by 10 and `obs[1]` by 4 in `step`
//!   only (not in `reset`). [`EnvOptions::reference_swimmer_obs`] reproduces this; the default is v5's 8 dims.
//! - Ant: the reference's v3 observation has 111 dims (cfrc_ext including the world body, likely all zero under
//!   mujoco-py 2.x); v5 has 105 and computes cfrc_ext with `mj_rnePostConstraint` after each step, as here.
//! - v3 Hopper pays the healthy reward whenever `terminate_when_unhealthy` (always, with the defaults); v5 pays it only
//!   when healthy. Both coincide on every transition except the terminal one.
//! - Actions are written to `ctrl` unclipped; MuJoCo clamps them to ctrlrange (so a disabled design ignores
//!   them), while the control cost uses the action as given. Clip to [`MujocoEnv::action_bounds`] beforehand to get
//!   RLlib's behaviour (the env receives the clipped action).
//! - The reference's time-limit noise (1000 ± noise) is left to the caller: set `max_steps` per episode.
//! - Walker2d: v5 loads `walker2d_v5.xml`, whose feet both have friction 1.9; the reference's v3 (like v2-v4) used
//!   `walker2d.xml`, whose right foot has friction 0.9. [`EnvOptions::reference_walker_model`] loads the latter.
//!   As in v5 (and unlike v3), the healthy reward is paid only while healthy.

use mujoco_rs::prelude::{MjData, MjModel};

use crate::design::Design;
use crate::rng::Rng;
use crate::snapshot;
use crate::{load_model_from, Task};

/// Options of an environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvOptions {
    /// Truncation length (gymnasium's TimeLimit: 1000).
    pub max_steps: usize,
    /// Swimmer only: the reference's 10-d observation with positions, scaled in `step` (see the module docs).
    pub reference_swimmer_obs: bool,
    /// Walker2d only: the reference's (gym v3, and gymnasium v2-v4) model `assets/walker2d.xml`, right foot
    /// friction 0.9, instead of v5's `walker2d_v5.xml` (both feet 1.9). Same bodies, geoms and designs.
    pub reference_walker_model: bool,
    /// Hopper, Walker2d, Ant: end the episode when the robot is no longer healthy (gymnasium's default). False
    /// gives fixed-horizon episodes (the healthy reward is still paid only while healthy), since variable
    /// horizons bias adversarial IRL (Kostrikov et al. 2019; imitation refuses them).
    pub terminate_when_unhealthy: bool,
}

impl Default for EnvOptions {
    fn default() -> Self {
        EnvOptions {
            max_steps: 1000,
            reference_swimmer_obs: false,
            reference_walker_model: false,
            terminate_when_unhealthy: true,
        }
    }
}

impl EnvOptions {
    /// The model file these options select for `task`.
    pub fn model_path(&self, task: Task) -> std::path::PathBuf {
        if task == Task::Walker2d && self.reference_walker_model {
            crate::assets_dir().join("walker2d.xml")
        } else {
            task.xml_path()
        }
    }
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Vec<f64>,
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
    /// Forward velocity Δx/dt (reward component; useful for tests and logging).
    pub x_velocity: f64,
}

/// One MuJoCo environment: a task, a design, and its simulation state. `Send`, so one per worker thread.
pub struct MujocoEnv {
    task: Task,
    design: Design,
    opts: EnvOptions,
    data: MjData<Box<MjModel>>,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    frame_skip: usize,
    dt: f64,
    rng: Rng,
    steps: usize,
}

impl std::fmt::Debug for MujocoEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MujocoEnv").field("task", &self.task).field("design", &self.design).finish()
    }
}

impl MujocoEnv {
    /// Builds the task's model with `design` applied and resets it with seed 0.
    pub fn new(task: Task, design: &Design, opts: EnvOptions) -> Result<Self, String> {
        let model = load_model_from(task, &opts.model_path(task), design)?;
        Ok(Self::from_model(task, design, opts, model))
    }

    /// Wraps a model of `task` that already has `design` applied (e.g. from [`crate::load_builtin_model`]) and
    /// resets it with seed 0. The model must be the one `opts` selects; nothing here checks it.
    pub fn from_model(task: Task, design: &Design, opts: EnvOptions, model: MjModel) -> Self {
        let frame_skip = task.frame_skip();
        let dt = model.opt().timestep * frame_skip as f64;
        let data = MjData::new(Box::new(model));
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        let mut env = MujocoEnv {
            task,
            design: design.clone(),
            opts,
            data,
            init_qpos,
            init_qvel,
            frame_skip,
            dt,
            rng: Rng::new(0),
            steps: 0,
        };
        env.reset(0);
        env
    }

    pub fn task(&self) -> Task {
        self.task
    }
    pub fn design(&self) -> &Design {
        &self.design
    }
    pub fn options(&self) -> &EnvOptions {
        &self.opts
    }
    /// Seconds of simulated time per step.
    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }
    /// Raw access for tests and tools (e.g. setting a state); call `forward` after edits.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }
    pub fn action_dim(&self) -> usize {
        self.model().ffi().nu as usize
    }
    /// Per-actuator (low, high) control range; (0, 0) for disabled actuators.
    pub fn action_bounds(&self) -> Vec<(f64, f64)> {
        self.model().actuator_ctrlrange().iter().map(|r| (r[0], r[1])).collect()
    }
    pub fn obs_dim(&self) -> usize {
        match (self.task, self.opts.reference_swimmer_obs) {
            (Task::Hopper, _) => 11,
            (Task::HalfCheetah, _) => 17,
            (Task::Swimmer, false) => 8,
            (Task::Swimmer, true) => 10,
            (Task::Ant, _) => 105,
            (Task::Walker2d, _) => 17,
        }
    }
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }
    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.steps
    }

    /// Resets to the initial pose plus v5 reset noise drawn from `seed`; returns the observation.
    pub fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.rng = Rng::new(seed);
        self.steps = 0;
        self.data.reset();
        let (qpos_noise, qvel_normal, qvel_noise) = match self.task {
            Task::Hopper | Task::Walker2d => (5e-3, false, 5e-3),
            Task::HalfCheetah | Task::Ant => (0.1, true, 0.1),
            Task::Swimmer => (0.1, false, 0.1),
        };
        let qpos: Vec<f64> = self.init_qpos.iter().map(|&q| q + self.rng.uniform(-qpos_noise, qpos_noise)).collect();
        let qvel: Vec<f64> = self
            .init_qvel
            .iter()
            .map(|&v| {
                v + if qvel_normal { qvel_noise * self.rng.normal() } else { self.rng.uniform(-qvel_noise, qvel_noise) }
            })
            .collect();
        self.set_state(&qpos, &qvel);
        self.obs()
    }

    /// Sets qpos and qvel and runs `mj_forward` (gymnasium's `set_state`).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        if self.task == Task::Ant {
            self.data.rne_post_constraint();
        }
    }

    fn x_position(&self) -> f64 {
        match self.task {
            // Ant-v5 tracks the main body's xpos; the others qpos[0] (rootx / slider).
            Task::Ant => self.data.xpos()[1][0],
            _ => self.data.qpos()[0],
        }
    }

    /// Hopper, Ant and Walker2d health (always true for the others).
    pub fn is_healthy(&self) -> bool {
        let q = self.data.qpos();
        let v = self.data.qvel();
        match self.task {
            Task::Hopper => {
                let (z, angle) = (q[1], q[2]);
                let state_ok = q[2..].iter().chain(v.iter()).all(|&s| -100.0 < s && s < 100.0);
                state_ok && 0.7 < z && -0.2 < angle && angle < 0.2
            }
            Task::Ant => {
                let finite = q.iter().chain(v.iter()).all(|s| s.is_finite());
                finite && (0.2..=1.0).contains(&q[2])
            }
            Task::Walker2d => {
                // v5 checks only height and angle (no finiteness test, unlike its docs say).
                let (z, angle) = (q[1], q[2]);
                0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
            }
            _ => true,
        }
    }

    fn contact_forces(&self) -> impl Iterator<Item = f64> + '_ {
        self.data.cfrc_ext()[1..].iter().flat_map(|f| f.iter().map(|x| x.clamp(-1.0, 1.0)))
    }

    /// The current observation (unscaled; see the module docs for Swimmer's reference scaling in `step`).
    pub fn obs(&self) -> Vec<f64> {
        let q = self.data.qpos();
        let v = self.data.qvel();
        let mut o = Vec::with_capacity(self.obs_dim());
        match self.task {
            Task::Hopper | Task::Walker2d => {
                o.extend_from_slice(&q[1..]);
                o.extend(v.iter().map(|x| x.clamp(-10.0, 10.0)));
            }
            Task::HalfCheetah => {
                o.extend_from_slice(&q[1..]);
                o.extend_from_slice(v);
            }
            Task::Swimmer => {
                o.extend_from_slice(if self.opts.reference_swimmer_obs { q } else { &q[2..] });
                o.extend_from_slice(v);
            }
            Task::Ant => {
                o.extend_from_slice(&q[2..]);
                o.extend_from_slice(v);
                o.extend(self.contact_forces());
            }
        }
        o
    }

    /// Applies `action` (length [`Self::action_dim`]) for `frame_skip` physics steps.
    ///
    /// # Panics
    /// If `action` has the wrong length.
    pub fn step(&mut self, action: &[f64]) -> Step {
        assert_eq!(action.len(), self.action_dim(), "{:?}: action has the wrong length", self.task);
        let x_before = self.x_position();
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        if self.task == Task::Ant {
            self.data.rne_post_constraint();
        }
        self.steps += 1;
        let x_velocity = (self.x_position() - x_before) / self.dt;
        let sq: f64 = action.iter().map(|a| a * a).sum();
        let healthy = self.is_healthy();
        let (reward, terminated) = match self.task {
            Task::Hopper | Task::Walker2d => (x_velocity + if healthy { 1.0 } else { 0.0 } - 1e-3 * sq, !healthy),
            Task::HalfCheetah => (x_velocity - 0.1 * sq, false),
            Task::Swimmer => (x_velocity - 1e-4 * sq, false),
            Task::Ant => {
                let contact: f64 = self.contact_forces().map(|f| f * f).sum();
                (x_velocity + if healthy { 1.0 } else { 0.0 } - 0.5 * sq - 5e-4 * contact, !healthy)
            }
        };
        let mut obs = self.obs();
        if self.task == Task::Swimmer && self.opts.reference_swimmer_obs {
            obs[0] /= 10.0;
            obs[1] /= 4.0;
        }
        let terminated = terminated && self.opts.terminate_when_unhealthy;
        let truncated = self.steps >= self.opts.max_steps;
        Step { obs, reward, terminated, truncated, x_velocity }
    }

    /// The complete state that [`Self::step`] depends on, for exact checkpoints: MuJoCo's full integration state
    /// (`mjSTATE_INTEGRATION`: time, qpos, qvel, ctrl, the constraint solver's warm start, ...), the body positions
    /// `xpos` (the pre-step x position of Ant is `xpos`, which lags qpos by a substep) and `cfrc_ext` (Ant's
    /// observation), and the step counter. The reset-noise generator is not included: `step` never draws from it,
    /// and `reset(seed)` reseeds it. After [`Self::restore`] on an environment of the same task and design,
    /// `step(a)` returns bitwise what this one's would.
    ///
    /// ```text
    /// {"env": "mujoco", "task": "hopper", "steps": 30, "state": [f64...], "xpos": [f64...], "cfrc_ext": [f64...]}
    /// ```
    pub fn snapshot(&self) -> serde_json::Value {
        serde_json::json!({
            "env": "mujoco",
            "task": self.task.name(),
            "steps": self.steps,
            "state": snapshot::numbers(snapshot::read_state(&self.data)),
            "xpos": snapshot::numbers(self.data.xpos().iter().flatten().copied()),
            "cfrc_ext": snapshot::numbers(self.data.cfrc_ext().iter().flatten().copied()),
        })
    }

    /// Restores a [`Self::snapshot`] taken of an environment of the same task and design. Everything is checked
    /// before anything is changed; errors name the field (a wrong task, a wrong length).
    pub fn restore(&mut self, snap: &serde_json::Value) -> Result<(), String> {
        let what = "MuJoCo";
        let obj = snapshot::object(snap, what)?;
        let env = snapshot::str_of(obj, what, "env")?;
        if env != "mujoco" {
            return Err(format!("{what} snapshot: env: {env:?}, expected \"mujoco\""));
        }
        let task = snapshot::str_of(obj, what, "task")?;
        if task != self.task.name() {
            return Err(format!("{what} snapshot: task: {task:?}, but this environment is {:?}", self.task.name()));
        }
        let nbody = self.model().ffi().nbody as usize;
        let steps = snapshot::count_of(obj, what, "steps")?;
        let state = snapshot::numbers_of(obj, what, "state", snapshot::state_len(&self.data))?;
        let xpos = snapshot::numbers_of(obj, what, "xpos", 3 * nbody)?;
        let cfrc_ext = snapshot::numbers_of(obj, what, "cfrc_ext", 6 * nbody)?;
        snapshot::write_state(&mut self.data, &state, &xpos, &cfrc_ext)?;
        self.steps = steps;
        Ok(())
    }

    /// Raw physics steps with the current ctrl (for benchmarks).
    pub fn raw_steps(&mut self, ctrl: &[f64], n: usize) {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        for _ in 0..n {
            self.data.step();
        }
    }
}
