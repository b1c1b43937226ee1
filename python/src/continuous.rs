//! The continuous tasks (MuJoCo Hopper, HalfCheetah, Swimmer, Ant, Walker2d and the point-mass maze) with their
//! designs: `TaskEnv` (one copy) and `VecTaskEnv` (N copies stepped in Rust). `edirl/envs.py` wraps them as
//! gymnasium environments. The physics, observations and rewards are `edirl_mujoco`'s (`MujocoEnv`, `PointMaze`);
//! this module only resolves designs, checks arrays and adds the reward components to `info`.

use std::collections::BTreeMap;

use edirl_mujoco::design::DesignError;
use edirl_mujoco::pointmaze::{self, MazeDesign, PointMaze};
use edirl_mujoco::{Design, EnvOptions, MujocoEnv, Step, Task};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};
use rayon::prelude::*;
use serde_json::Value;

use crate::convert::{f64_array, matrix, strict_json, value_error};

/// A task: one of the five MuJoCo tasks or the maze.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Mujoco(Task),
    Maze,
}

impl Kind {
    fn parse(name: &str) -> PyResult<Kind> {
        let lower = name.to_ascii_lowercase();
        if matches!(lower.as_str(), "maze" | "pointmaze" | "point_maze") {
            return Ok(Kind::Maze);
        }
        Task::from_name(&lower).map(Kind::Mujoco).ok_or_else(|| {
            value_error(format!(
                "task: unknown task {name:?} (expected hopper, halfcheetah, swimmer, ant, walker2d or maze)"
            ))
        })
    }

    /// The folder name of the design sets (`hopper`, ..., `walker`, `maze`).
    fn name(self) -> &'static str {
        match self {
            Kind::Mujoco(t) => t.name(),
            Kind::Maze => "maze",
        }
    }

    /// The published design set `set` (`demo` or `test`), compiled in (the same files as
    /// `mujoco/assets/env-sets/<task>/`), so an installed package needs no data files.
    fn design_set(self, set: &str) -> Option<&'static str> {
        macro_rules! sets {
            ($dir:literal) => {
                match set {
                    "demo" => Some(include_str!(concat!("../../mujoco/assets/env-sets/", $dir, "/demo.json"))),
                    "test" => Some(include_str!(concat!("../../mujoco/assets/env-sets/", $dir, "/test.json"))),
                    _ => None,
                }
            };
        }
        match self {
            Kind::Mujoco(Task::Hopper) => sets!("hopper"),
            Kind::Mujoco(Task::HalfCheetah) => sets!("halfcheetah"),
            Kind::Mujoco(Task::Swimmer) => sets!("swimmer"),
            Kind::Mujoco(Task::Ant) => sets!("ant"),
            Kind::Mujoco(Task::Walker2d) => sets!("walker"),
            Kind::Maze => sets!("maze"),
        }
    }

    /// The gymnasium TimeLimit of the task (1000 steps; the maze 250, the reference's `--timelimit`).
    fn default_max_steps(self) -> usize {
        match self {
            Kind::Mujoco(_) => 1000,
            Kind::Maze => pointmaze::MAX_STEPS,
        }
    }
}

/// A design of either kind.
#[derive(Debug, Clone)]
enum AnyDesign {
    Mujoco(Design),
    Maze(MazeDesign),
}

fn design_error(e: DesignError) -> PyErr {
    match e.field {
        Some(f) => value_error(format!("design.{f}: {}", e.message)),
        None => value_error(format!("design: {}", e.message)),
    }
}

/// Every (key, design) of a design file's text.
fn parse_set(kind: Kind, text: &str, file: &str) -> Result<Vec<(String, AnyDesign)>, DesignError> {
    Ok(match kind {
        Kind::Mujoco(t) => edirl_mujoco::parse_design_str(t, text, file)?
            .into_iter()
            .map(|d| (d.key, AnyDesign::Mujoco(d.design)))
            .collect(),
        Kind::Maze => {
            pointmaze::parse_maze_designs_str(text, file)?.into_iter().map(|(k, d)| (k, AnyDesign::Maze(d))).collect()
        }
    })
}

/// A design spec (`base`, `demo:K`, `test:K`, or a JSON object of design parameters) and its label.
fn resolve_design(kind: Kind, spec: &str) -> PyResult<(AnyDesign, String)> {
    if spec == "base" {
        let d = match kind {
            Kind::Mujoco(_) => AnyDesign::Mujoco(Design::base()),
            Kind::Maze => AnyDesign::Maze(MazeDesign::base(0)),
        };
        return Ok((d, "base".into()));
    }
    if spec.trim_start().starts_with('{') {
        let v: Value = serde_json::from_str(spec).map_err(|e| value_error(format!("design: malformed JSON: {e}")))?;
        let text = serde_json::json!({ "custom": v }).to_string();
        let mut designs = parse_set(kind, &text, "design").map_err(design_error)?;
        return Ok((designs.remove(0).1, "custom".into()));
    }
    let bad = || {
        value_error(format!(
            "design: expected \"base\", \"demo:K\", \"test:K\" or a dict of design parameters, got {spec:?}"
        ))
    };
    let (set, key) = spec.split_once(':').ok_or_else(bad)?;
    let text = kind.design_set(set).ok_or_else(bad)?;
    let file = format!("{}/{set}.json", kind.name());
    let designs = parse_set(kind, text, &file).map_err(design_error)?;
    let keys: Vec<&str> = designs.iter().map(|(k, _)| k.as_str()).collect();
    let msg = format!("design: {spec:?}: no design {key:?} in {file} (keys: {})", keys.join(", "));
    let (_, d) = designs.into_iter().find(|(k, _)| k == key).ok_or_else(|| value_error(msg))?;
    Ok((d, spec.to_string()))
}

/// A design argument from Python: a spec string or a dict (read as JSON).
fn design_spec(obj: &Bound<'_, PyAny>) -> PyResult<String> {
    if let Ok(s) = obj.downcast::<PyString>() {
        return s.extract();
    }
    if let Ok(dict) = obj.downcast::<PyDict>() {
        // Each field is written as JSON on its own, so an error names the field; the object is then put together
        // in Rust, in the dict's order.
        let mut fields = serde_json::Map::new();
        for (k, v) in dict.iter() {
            let key: String =
                k.str()?.extract().map_err(|_| value_error("design: a field name cannot be read as a str"))?;
            let value = strict_json(&v, &format!("design.{key}"), "must be a finite number or a JSON value")?;
            fields.insert(key, value);
        }
        return Ok(Value::Object(fields).to_string());
    }
    Err(value_error("design: expected a str (\"base\", \"demo:K\", \"test:K\") or a dict of design parameters"))
}

/// The reward's components of one step (gymnasium v5's `info` keys), computed from the same quantities as the
/// reward so that they add up to it.
#[derive(Debug, Clone, Copy, Default)]
struct Parts {
    x_position: f64,
    x_velocity: f64,
    forward: f64,
    ctrl: f64,
    survive: Option<f64>,
    contact: Option<f64>,
    target: Option<f64>,
}

/// One simulation.
enum Sim {
    Mujoco(MujocoEnv),
    Maze(PointMaze),
}

impl Sim {
    /// `max_steps`: the simulation's own truncation (`usize::MAX`: never, gymnasium's TimeLimit does it).
    fn new(kind: Kind, design: &AnyDesign, max_steps: usize, terminate_when_unhealthy: bool) -> PyResult<Sim> {
        match (kind, design) {
            (Kind::Mujoco(task), AnyDesign::Mujoco(d)) => {
                let opts = EnvOptions { max_steps, terminate_when_unhealthy, ..EnvOptions::default() };
                let model =
                    edirl_mujoco::load_builtin_model(task, d).map_err(|e| value_error(format!("design: {e}")))?;
                Ok(Sim::Mujoco(MujocoEnv::from_model(task, d, opts, model)))
            }
            (Kind::Maze, AnyDesign::Maze(d)) => {
                let mut m = PointMaze::new(d).map_err(|e| value_error(format!("design: {e}")))?;
                m.max_steps = max_steps;
                Ok(Sim::Maze(m))
            }
            _ => unreachable!("designs are resolved for their own kind"),
        }
    }

    fn obs_dim(&self) -> usize {
        match self {
            Sim::Mujoco(e) => e.obs_dim(),
            Sim::Maze(_) => PointMaze::OBS_DIM,
        }
    }

    fn action_dim(&self) -> usize {
        match self {
            Sim::Mujoco(e) => e.action_dim(),
            Sim::Maze(_) => PointMaze::ACTION_DIM,
        }
    }

    fn action_bounds(&self) -> Vec<(f64, f64)> {
        match self {
            Sim::Mujoco(e) => e.action_bounds(),
            Sim::Maze(m) => m.action_bounds(),
        }
    }

    fn dt(&self) -> f64 {
        match self {
            Sim::Mujoco(e) => e.dt(),
            Sim::Maze(m) => m.dt(),
        }
    }

    fn reset(&mut self, seed: u64) -> Vec<f64> {
        match self {
            Sim::Mujoco(e) => e.reset(seed),
            Sim::Maze(m) => m.reset(seed),
        }
    }

    fn obs(&self) -> Vec<f64> {
        match self {
            Sim::Mujoco(e) => e.obs(),
            Sim::Maze(m) => m.obs(),
        }
    }

    fn qpos(&self) -> Vec<f64> {
        match self {
            Sim::Mujoco(e) => e.qpos().to_vec(),
            Sim::Maze(m) => m.data().qpos().to_vec(),
        }
    }

    fn qvel(&self) -> Vec<f64> {
        match self {
            Sim::Mujoco(e) => e.qvel().to_vec(),
            Sim::Maze(m) => m.data().qvel().to_vec(),
        }
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> PyResult<()> {
        let (nq, nv) = (self.qpos().len(), self.qvel().len());
        for (field, v, n) in [("qpos", qpos, nq), ("qvel", qvel, nv)] {
            if v.len() != n {
                return Err(value_error(format!("{field}: expected {n} values, got {}", v.len())));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(value_error(format!("{field}[{i}]: {} is not finite", v[i])));
            }
        }
        match self {
            Sim::Mujoco(e) => e.set_state(qpos, qvel),
            Sim::Maze(m) => m.set_state(qpos, qvel),
        }
        Ok(())
    }

    /// One step (the action is checked by the caller).
    fn step(&mut self, action: &[f64]) -> (Step, Parts) {
        let sq: f64 = action.iter().map(|a| a * a).sum();
        match self {
            Sim::Mujoco(e) => {
                let step = e.step(action);
                let task = e.task();
                // The weights of edirl_mujoco::env's rewards (gymnasium v5's defaults).
                let ctrl_weight = match task {
                    Task::Hopper | Task::Walker2d => 1e-3,
                    Task::HalfCheetah => 0.1,
                    Task::Swimmer => 1e-4,
                    Task::Ant => 0.5,
                };
                let survive = matches!(task, Task::Hopper | Task::Walker2d | Task::Ant).then(|| {
                    if e.is_healthy() {
                        1.0
                    } else {
                        0.0
                    }
                });
                let contact = (task == Task::Ant).then(|| {
                    let c: f64 = e.data().cfrc_ext()[1..]
                        .iter()
                        .flat_map(|f| f.iter().map(|x| x.clamp(-1.0, 1.0).powi(2)))
                        .sum();
                    -5e-4 * c
                });
                // gymnasium's info reports qpos[0] for every task (Ant's reward uses the torso's xpos instead).
                let parts = Parts {
                    x_position: e.qpos()[0],
                    x_velocity: step.x_velocity,
                    forward: step.x_velocity,
                    ctrl: -ctrl_weight * sq,
                    survive,
                    contact,
                    target: None,
                };
                (step, parts)
            }
            Sim::Maze(m) => {
                let found_before = m.flags().iter().filter(|&&f| f).count();
                let step = m.step(action);
                let found = m.flags().iter().filter(|&&f| f).count() - found_before;
                let parts = Parts {
                    x_position: m.ball_xpos()[0],
                    x_velocity: step.x_velocity,
                    forward: 0.0,
                    ctrl: -pointmaze::ACTION_COST * sq,
                    survive: None,
                    contact: None,
                    target: Some(found as f64),
                };
                (step, parts)
            }
        }
    }
}

/// The `info` keys of a task, in order.
fn info_keys(kind: Kind) -> &'static [&'static str] {
    match kind {
        Kind::Mujoco(Task::Hopper | Task::Walker2d) => {
            &["x_position", "x_velocity", "reward_forward", "reward_ctrl", "reward_survive"]
        }
        Kind::Mujoco(Task::HalfCheetah | Task::Swimmer) => {
            &["x_position", "x_velocity", "reward_forward", "reward_ctrl"]
        }
        Kind::Mujoco(Task::Ant) => {
            &["x_position", "x_velocity", "reward_forward", "reward_ctrl", "reward_survive", "reward_contact"]
        }
        Kind::Maze => &["x_position", "x_velocity", "reward_target", "reward_ctrl"],
    }
}

fn info_values(kind: Kind, p: &Parts) -> Vec<f64> {
    let mut v = vec![p.x_position, p.x_velocity];
    if kind != Kind::Maze {
        v.push(p.forward);
    } else {
        v.push(p.target.unwrap_or(0.0));
    }
    v.push(p.ctrl);
    v.extend(p.survive);
    v.extend(p.contact);
    v
}

/// The action of one copy, from any array-like of `n` numbers (float64 and float32 arrays without a copy through
/// numpy); non-finite entries are refused (MuJoCo would reset the simulation with a warning).
fn action_of(py: Python<'_>, obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<f64>> {
    let fast = if let Ok(arr) = obj.downcast::<PyArray1<f64>>() {
        arr.to_vec().ok()
    } else if let Ok(arr) = obj.downcast::<PyArray1<f32>>() {
        arr.to_vec().ok().map(|v| v.into_iter().map(f64::from).collect())
    } else {
        None
    };
    let a = match fast {
        Some(a) => a,
        None => {
            let (shape, data) = f64_array(py, "action", obj)?;
            if shape.len() > 1 {
                return Err(value_error(format!("action: expected shape ({n},), got {shape:?}")));
            }
            data
        }
    };
    if a.len() != n {
        return Err(value_error(format!("action: expected {n} values, got {}", a.len())));
    }
    if let Some(i) = a.iter().position(|x| !x.is_finite()) {
        return Err(value_error(format!("action[{i}]: {} is not finite", a[i])));
    }
    Ok(a)
}

/// `(obs, reward, terminated, truncated, info)` of one step.
type StepResult<'py> = (Bound<'py, PyAny>, f64, bool, bool, Bound<'py, PyDict>);

fn array<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, v).into_any()
}

/// One copy of a continuous task with a design (the Rust side of ``edirl.envs.EdirlEnv``).
///
/// ``TaskEnv(task, design="base", max_episode_steps=None, terminate_when_unhealthy=True)``. ``task``: ``hopper``,
/// ``halfcheetah``, ``swimmer``, ``ant``, ``walker2d`` or ``maze``. ``design``: ``"base"``, ``"demo:K"`` or
/// ``"test:K"`` (key K of the published design set), or a dict of design parameters (the fields of the design
/// files). ``max_episode_steps=None`` never truncates (gymnasium's TimeLimit does).
#[pyclass(module = "edirl._edirl")]
pub struct TaskEnv {
    sim: Sim,
    kind: Kind,
    design: String,
}

#[pymethods]
impl TaskEnv {
    #[new]
    #[pyo3(signature = (task, design=None, max_episode_steps=None, terminate_when_unhealthy=true))]
    fn new(
        task: &str,
        design: Option<&Bound<'_, PyAny>>,
        max_episode_steps: Option<usize>,
        terminate_when_unhealthy: bool,
    ) -> PyResult<Self> {
        let kind = Kind::parse(task)?;
        let spec = design.map(design_spec).transpose()?.unwrap_or_else(|| "base".into());
        let (d, label) = resolve_design(kind, &spec)?;
        if max_episode_steps == Some(0) {
            return Err(value_error("max_episode_steps: must be positive"));
        }
        let sim = Sim::new(kind, &d, max_episode_steps.unwrap_or(usize::MAX), terminate_when_unhealthy)?;
        Ok(TaskEnv { sim, kind, design: label })
    }

    /// The task's name (``hopper``, ``halfcheetah``, ``swimmer``, ``ant``, ``walker``, ``maze``).
    #[getter]
    fn task(&self) -> &'static str {
        self.kind.name()
    }
    /// The design as given (``base``, ``demo:K``, ``test:K``, or ``custom`` for a dict).
    #[getter]
    fn design(&self) -> &str {
        &self.design
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.sim.obs_dim()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.sim.action_dim()
    }
    /// Per-actuator lower control bounds of this design's model (0 for disabled actuators).
    #[getter]
    fn action_low<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        array(py, self.sim.action_bounds().iter().map(|b| b.0).collect())
    }
    #[getter]
    fn action_high<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        array(py, self.sim.action_bounds().iter().map(|b| b.1).collect())
    }
    /// Simulated seconds per step.
    #[getter]
    fn dt(&self) -> f64 {
        self.sim.dt()
    }
    /// The ``info`` keys that :meth:`step` fills.
    #[getter]
    fn info_keys(&self) -> Vec<&'static str> {
        info_keys(self.kind).to_vec()
    }

    /// Resets with the task's reset noise drawn from ``seed``; returns the observation.
    fn reset<'py>(&mut self, py: Python<'py>, seed: u64) -> Bound<'py, PyAny> {
        array(py, self.sim.reset(seed))
    }

    /// Applies ``action``; returns ``(obs, reward, terminated, truncated, info)``.
    fn step<'py>(&mut self, py: Python<'py>, action: &Bound<'py, PyAny>) -> PyResult<StepResult<'py>> {
        let a = action_of(py, action, self.sim.action_dim())?;
        let (step, parts) = self.sim.step(&a);
        let info = PyDict::new(py);
        for (k, v) in info_keys(self.kind).iter().zip(info_values(self.kind, &parts)) {
            info.set_item(*k, v)?;
        }
        Ok((array(py, step.obs), step.reward, step.terminated, step.truncated, info))
    }

    /// The current observation.
    fn obs<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        array(py, self.sim.obs())
    }
    #[getter]
    fn qpos<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        array(py, self.sim.qpos())
    }
    #[getter]
    fn qvel<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        array(py, self.sim.qvel())
    }

    /// Sets the joint positions and velocities and runs ``mj_forward`` (gymnasium's ``set_state``; the maze's
    /// qpos is relative to its start).
    fn set_state(&mut self, py: Python<'_>, qpos: &Bound<'_, PyAny>, qvel: &Bound<'_, PyAny>) -> PyResult<()> {
        let q = crate::convert::vector(py, "qpos", qpos)?;
        let v = crate::convert::vector(py, "qvel", qvel)?;
        self.sim.set_state(&q, &v)
    }

    fn __repr__(&self) -> String {
        format!("TaskEnv(task={:?}, design={:?})", self.kind.name(), self.design)
    }
}

/// SplitMix64: the seeds of a copy's later episodes, from the seed of its first.
fn next_seed(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

struct Copy {
    sim: Sim,
    /// Done at the previous step: this step resets it (gymnasium's NEXT_STEP autoreset).
    done: bool,
    seeds: u64,
}

/// What one copy returns from a vectorised step.
struct Out {
    obs: Vec<f64>,
    reward: f64,
    terminated: bool,
    truncated: bool,
    /// None: the copy was reset in this step.
    parts: Option<Parts>,
}

impl Copy {
    fn step(&mut self, action: &[f64]) -> Out {
        if self.done {
            self.done = false;
            let seed = next_seed(&mut self.seeds);
            let obs = self.sim.reset(seed);
            return Out { obs, reward: 0.0, terminated: false, truncated: false, parts: None };
        }
        let (s, parts) = self.sim.step(action);
        self.done = s.terminated || s.truncated;
        Out { obs: s.obs, reward: s.reward, terminated: s.terminated, truncated: s.truncated, parts: Some(parts) }
    }
}

/// N copies of a continuous task stepped in Rust (the Rust side of ``edirl.envs.EdirlVectorEnv``), optionally in
/// parallel over copies (rayon; results do not depend on the thread count: every copy has its own state and
/// seeds).
///
/// ``VecTaskEnv(task, designs="base", num_envs=None, max_episode_steps=None, terminate_when_unhealthy=True,
/// parallel=True)``: ``designs`` is one design for every copy or a list with one per copy (then ``num_envs`` is
/// its length). Copies truncate after ``max_episode_steps`` (default: the task's TimeLimit, 1000 or 250 for the
/// maze) and reset on the step after they end (gymnasium's NEXT_STEP autoreset: that step returns the reset
/// observation, reward 0, not terminated, not truncated). After ``reset(seeds)``, copy i starts from
/// ``seeds[i]``; its later episodes use seeds drawn from it (SplitMix64).
#[pyclass(module = "edirl._edirl")]
pub struct VecTaskEnv {
    copies: Vec<Copy>,
    kind: Kind,
    designs: Vec<String>,
    obs_dim: usize,
    action_dim: usize,
    parallel: bool,
}

#[pymethods]
impl VecTaskEnv {
    #[new]
    #[pyo3(signature = (task, designs=None, num_envs=None, max_episode_steps=None, terminate_when_unhealthy=true, parallel=true))]
    fn new(
        py: Python<'_>,
        task: &str,
        designs: Option<&Bound<'_, PyAny>>,
        num_envs: Option<usize>,
        max_episode_steps: Option<usize>,
        terminate_when_unhealthy: bool,
        parallel: bool,
    ) -> PyResult<Self> {
        let kind = Kind::parse(task)?;
        let specs: Vec<String> = match designs {
            None => vec!["base".into(); num_envs.unwrap_or(1)],
            Some(d) if d.downcast::<PyString>().is_ok() || d.downcast::<PyDict>().is_ok() => {
                vec![design_spec(d)?; num_envs.unwrap_or(1)]
            }
            Some(list) => {
                let items: Vec<Bound<'_, PyAny>> = list
                    .try_iter()
                    .map_err(|_| value_error("designs: expected a design or a list of designs"))?
                    .collect::<PyResult<_>>()?;
                if let Some(n) = num_envs {
                    if n != items.len() {
                        return Err(value_error(format!(
                            "num_envs: {n}, but designs lists {} designs (one per copy)",
                            items.len()
                        )));
                    }
                }
                items
                    .iter()
                    .enumerate()
                    .map(|(i, d)| design_spec(d).map_err(|e| value_error(format!("designs[{i}]: {}", e.value(d.py())))))
                    .collect::<PyResult<_>>()?
            }
        };
        if specs.is_empty() {
            return Err(value_error("num_envs: must be positive"));
        }
        let max_steps = max_episode_steps.unwrap_or(kind.default_max_steps());
        if max_steps == 0 {
            return Err(value_error("max_episode_steps: must be positive"));
        }
        // Resolve each distinct spec once (designs are parsed from the compiled-in sets).
        let mut resolved: BTreeMap<String, (AnyDesign, String)> = BTreeMap::new();
        let mut copies = Vec::with_capacity(specs.len());
        let mut labels = Vec::with_capacity(specs.len());
        for (i, spec) in specs.iter().enumerate() {
            if !resolved.contains_key(spec) {
                let r =
                    resolve_design(kind, spec).map_err(|e| value_error(format!("designs[{i}]: {}", e.value(py))))?;
                resolved.insert(spec.clone(), r);
            }
            let (d, label) = &resolved[spec];
            copies.push(Copy { sim: Sim::new(kind, d, max_steps, terminate_when_unhealthy)?, done: false, seeds: 0 });
            labels.push(label.clone());
        }
        let (obs_dim, action_dim) = (copies[0].sim.obs_dim(), copies[0].sim.action_dim());
        Ok(VecTaskEnv { copies, kind, designs: labels, obs_dim, action_dim, parallel })
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.copies.len()
    }
    #[getter]
    fn task(&self) -> &'static str {
        self.kind.name()
    }
    /// The design of each copy, as given.
    #[getter]
    fn designs(&self) -> Vec<String> {
        self.designs.clone()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.action_dim
    }
    /// The union of the copies' control ranges per actuator (a disabled design's ``[0, 0]`` inside another's
    /// ``[-1, 1]``), as ``(low, high)``.
    #[getter]
    fn action_bounds<'py>(&self, py: Python<'py>) -> (Bound<'py, PyAny>, Bound<'py, PyAny>) {
        let mut low = vec![f64::INFINITY; self.action_dim];
        let mut high = vec![f64::NEG_INFINITY; self.action_dim];
        for c in &self.copies {
            for (j, (l, h)) in c.sim.action_bounds().into_iter().enumerate() {
                low[j] = low[j].min(l);
                high[j] = high[j].max(h);
            }
        }
        (array(py, low), array(py, high))
    }
    #[getter]
    fn info_keys(&self) -> Vec<&'static str> {
        info_keys(self.kind).to_vec()
    }

    /// Resets every copy, copy i with ``seeds[i]``; returns the observations ``[num_envs, obs_dim]``.
    fn reset<'py>(&mut self, py: Python<'py>, seeds: Vec<u64>) -> PyResult<Bound<'py, PyAny>> {
        if seeds.len() != self.copies.len() {
            return Err(value_error(format!("seed: expected {} seeds, got {}", self.copies.len(), seeds.len())));
        }
        let mut obs = Vec::with_capacity(self.copies.len() * self.obs_dim);
        for (c, &s) in self.copies.iter_mut().zip(&seeds) {
            obs.extend(c.sim.reset(s));
            c.done = false;
            c.seeds = s;
        }
        matrix(py, self.copies.len(), self.obs_dim, obs)
    }

    /// Steps every copy with its row of ``actions`` ``[num_envs, action_dim]`` (copies that ended at the previous
    /// step reset instead); returns ``(obs, rewards, terminated, truncated, info)``, where ``info`` maps each of
    /// :attr:`info_keys` to an array and ``"_" + key`` to the mask of the copies that stepped.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyDict>)>
    {
        let (n, ad) = (self.copies.len(), self.action_dim);
        let (shape, data) = f64_array(py, "actions", actions)?;
        if shape != [n, ad] {
            return Err(value_error(format!("actions: expected shape ({n}, {ad}), got {shape:?}")));
        }
        if let Some(k) = data.iter().position(|x| !x.is_finite()) {
            return Err(value_error(format!("actions[{}][{}]: {} is not finite", k / ad, k % ad, data[k])));
        }
        let parallel = self.parallel && n > 1;
        let copies = &mut self.copies;
        let outs: Vec<Out> = py.allow_threads(|| {
            if parallel {
                copies.par_iter_mut().zip(data.par_chunks_exact(ad)).map(|(c, a)| c.step(a)).collect()
            } else {
                copies.iter_mut().zip(data.chunks_exact(ad)).map(|(c, a)| c.step(a)).collect()
            }
        });
        let mut obs = Vec::with_capacity(n * self.obs_dim);
        let keys = info_keys(self.kind);
        let mut cols = vec![vec![0.0; n]; keys.len()];
        let mut stepped = vec![false; n];
        for (i, o) in outs.iter().enumerate() {
            obs.extend_from_slice(&o.obs);
            if let Some(p) = &o.parts {
                stepped[i] = true;
                for (col, v) in cols.iter_mut().zip(info_values(self.kind, p)) {
                    col[i] = v;
                }
            }
        }
        let info = PyDict::new(py);
        for (k, col) in keys.iter().zip(cols) {
            info.set_item(*k, PyArray1::from_vec(py, col))?;
            info.set_item(format!("_{k}"), PyArray1::from_vec(py, stepped.clone()))?;
        }
        let rewards = PyArray1::from_vec(py, outs.iter().map(|o| o.reward).collect()).into_any();
        let term = PyArray1::from_vec(py, outs.iter().map(|o| o.terminated).collect()).into_any();
        let trunc = PyArray1::from_vec(py, outs.iter().map(|o| o.truncated).collect()).into_any();
        Ok((matrix(py, n, self.obs_dim, obs)?, rewards, term, trunc, info))
    }

    fn __repr__(&self) -> String {
        format!("VecTaskEnv(task={:?}, num_envs={})", self.kind.name(), self.copies.len())
    }
}
