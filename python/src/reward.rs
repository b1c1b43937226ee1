//! The continuous IRL side: a learned reward (`edirl airl train`'s `reward.json`) as a callable on observation
//! arrays, and trajectories (`edirl expert rollouts`' JSON Lines) as numpy arrays.

use std::path::PathBuf;

use edirl_airl::LearnedReward as Reward;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{f64_array, value_error};

/// A learned state-only reward ``R(s) = mean_j g_j(T(s))`` (the mean of AIRL's last snapshots of ``g`` over one
/// fixed input standardisation ``T``), as saved by ``edirl airl train`` (``reward.json``).
///
/// ``LearnedReward.load(path)``; ``reward(obs)`` maps observations ``[n, obs_dim]`` to rewards ``[n]``: the same
/// numbers as the Rust side's ``LearnedReward::eval`` (which computes in float32: observations are rounded to
/// float32, the rewards are float32 values returned as float64).
#[pyclass(name = "LearnedReward", module = "edirl._edirl", frozen)]
pub struct PyLearnedReward(Reward);

#[pymethods]
impl PyLearnedReward {
    /// Reads and validates a ``reward.json``; a bad file raises ``ValueError`` naming it and the field.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Reward::load_json(&path).map(PyLearnedReward).map_err(value_error)
    }

    /// Rewards ``[n]`` of observations ``[n, obs_dim]`` (finite numbers).
    fn __call__<'py>(&self, py: Python<'py>, obs: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
        let d = self.0.obs_dim();
        let (shape, data) = f64_array(py, "obs", obs)?;
        if shape.len() != 2 || shape[1] != d {
            return Err(value_error(format!("obs: expected shape (n, {d}), got {shape:?}")));
        }
        if let Some(k) = data.iter().position(|x| !x.is_finite()) {
            return Err(value_error(format!("obs[{}][{}]: {} is not finite", k / d, k % d, data[k])));
        }
        let x: Vec<f32> = data.iter().map(|&v| v as f32).collect();
        let r = py.allow_threads(|| self.0.eval(&x));
        Ok(PyArray1::from_vec(py, r.into_iter().map(f64::from).collect::<Vec<f64>>()).into_any())
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.0.obs_dim()
    }
    /// The task it was learned on (``hopper``, ``maze``, ...).
    #[getter]
    fn task(&self) -> &str {
        &self.0.task
    }
    /// The designs it was learned from.
    #[getter]
    fn designs(&self) -> Vec<String> {
        self.0.designs.clone()
    }
    /// ``airl``, ``airl-me``, ``ed-airl``, ... (for the record).
    #[getter]
    fn method(&self) -> &str {
        &self.0.method
    }
    /// The settings it was trained with (``edirl airl train``'s config: ``iterations``, ``gamma`` (γ_D),
    /// ``reward_mode``, the generators' ``ppo``, ...) as a dict, or ``None`` for files written before it was kept.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let Some(c) = &self.0.config else { return Ok(None) };
        let text = serde_json::to_string(c).map_err(|e| value_error(e.to_string()))?;
        Ok(Some(py.import("json")?.call_method1("loads", (text,))?))
    }
    /// How many snapshots of ``g`` are averaged.
    #[getter]
    fn n_snapshots(&self) -> usize {
        self.0.snapshots.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "LearnedReward(task={:?}, method={:?}, obs_dim={}, snapshots={})",
            self.0.task,
            self.0.method,
            self.0.obs_dim(),
            self.0.snapshots.len()
        )
    }
}

/// Reads trajectories from JSON Lines (``edirl expert rollouts``): a list of dicts with ``obs`` ``[T+1, obs_dim]``
/// and ``acts`` ``[T, act_dim]`` (float32, as stored), ``rewards`` ``[T]`` (float64), ``terminated``, ``task``,
/// ``design`` and ``return``. Errors name the file, the line and the field.
#[pyfunction]
pub fn read_trajectories<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let trajs = edirl_learn::trajectory::read_jsonl(&path).map_err(value_error)?;
    let mut out = Vec::with_capacity(trajs.len());
    for t in trajs {
        let d = PyDict::new(py);
        let (od, ad) = (t.obs_dim(), t.act_dim());
        let obs: Vec<f32> = t.obs.iter().flatten().copied().collect();
        let acts: Vec<f32> = t.acts.iter().flatten().copied().collect();
        d.set_item("obs", PyArray1::from_vec(py, obs).reshape([t.obs.len(), od])?)?;
        d.set_item("acts", PyArray1::from_vec(py, acts).reshape([t.acts.len(), ad])?)?;
        d.set_item("rewards", PyArray1::from_vec(py, t.rewards.clone()))?;
        d.set_item("terminated", t.terminated)?;
        d.set_item("task", &t.task)?;
        d.set_item("design", &t.design)?;
        d.set_item("return", t.ret)?;
        out.push(d);
    }
    Ok(out)
}
