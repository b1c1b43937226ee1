//! `Transitions`, `Mdp`, `Solution`, `Trajectory` and `demonstrate`.

use crate::convert::{
    dense_transitions, deterministic_transitions, index_vector, matrix, mdp_error, sparse_transitions, value_error,
    vector,
};
use edirl_birl::{seed, BoltzmannExpert};
use edirl_envset::EnvId;
use edirl_mdp::{boltzmann_policy, solve, Mdp, MdpError, Transitions, ViOptions};
use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use std::sync::Arc;

/// A transition function ``T[s, a, s']`` over ``n_states`` states and ``n_actions`` actions.
///
/// ``Transitions(probs)`` takes a dense ``[S, A, S]`` array; ``Transitions.from_rows`` takes sparse rows and
/// ``Transitions.deterministic`` a successor table. Every row must be a probability distribution (finite,
/// non-negative, summing to 1 within 1e-6); a bad entry raises ``ValueError`` naming it, e.g.
/// ``transitions[0][1]: probabilities sum to 0.5, not 1 (tolerance 1e-6)``.
#[pyclass(name = "Transitions", module = "edirl._edirl", frozen)]
#[derive(Clone)]
pub struct PyTransitions(pub Arc<Transitions>);

#[pymethods]
impl PyTransitions {
    #[new]
    fn new(py: Python<'_>, probs: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyTransitions(Arc::new(dense_transitions(py, "transitions", probs)?)))
    }

    /// Sparse rows: ``rows[s][a]`` is a list of ``(next_state, probability)`` pairs. Duplicates are summed.
    #[staticmethod]
    fn from_rows(rows: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyTransitions(Arc::new(sparse_transitions("transitions", rows)?)))
    }

    /// A deterministic transition function from the successor table ``next[s, a]`` (integers).
    #[staticmethod]
    fn deterministic(py: Python<'_>, next: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(PyTransitions(Arc::new(deterministic_transitions(py, "next", next)?)))
    }

    #[getter]
    fn n_states(&self) -> usize {
        self.0.n_states()
    }

    #[getter]
    fn n_actions(&self) -> usize {
        self.0.n_actions()
    }

    /// Whether the engine stores this transition function sparsely.
    #[getter]
    fn is_sparse(&self) -> bool {
        self.0.is_sparse()
    }

    /// The dense ``[S, A, S]`` array.
    fn to_dense<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        dense_array(py, &self.0)
    }

    fn __repr__(&self) -> String {
        format!(
            "Transitions(n_states={}, n_actions={}, {})",
            self.0.n_states(),
            self.0.n_actions(),
            if self.0.is_sparse() { "sparse" } else { "dense" }
        )
    }
}

pub fn dense_array<'py>(py: Python<'py>, t: &Transitions) -> PyResult<Bound<'py, PyAny>> {
    let (ns, na) = (t.n_states(), t.n_actions());
    let mut out = vec![0.0; ns * na * ns];
    for s in 0..ns {
        for a in 0..na {
            for (j, p) in t.row(s, a).entries() {
                out[(s * na + a) * ns + j] += p;
            }
        }
    }
    Ok(PyArray1::from_vec(py, out).reshape([ns, na, ns])?.into_any())
}

/// A `Transitions` object or a dense array-like.
pub fn transitions_of(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Arc<Transitions>> {
    if let Ok(t) = obj.downcast::<PyTransitions>() {
        return Ok(t.get().0.clone());
    }
    Ok(Arc::new(dense_transitions(py, field, obj)?))
}

/// A finite MDP with a state-only reward: ``Mdp(transitions, reward, gamma, initial)``.
///
/// ``transitions`` is a ``Transitions`` or a dense ``[S, A, S]`` array, ``reward`` has one value per state,
/// ``gamma`` lies in ``[0, 1)`` and ``initial`` is a distribution over states. Invalid input raises
/// ``ValueError`` with the engine's message, which names the field (``reward``, ``gamma``, ``initial[2]``, ...).
#[pyclass(name = "Mdp", module = "edirl._edirl", frozen)]
pub struct PyMdp {
    pub mdp: Mdp,
    pub transitions: Arc<Transitions>,
}

#[pymethods]
impl PyMdp {
    #[new]
    fn new(
        py: Python<'_>,
        transitions: &Bound<'_, PyAny>,
        reward: &Bound<'_, PyAny>,
        gamma: f64,
        initial: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let t = transitions_of(py, "transitions", transitions)?;
        let reward = vector(py, "reward", reward)?;
        let initial = vector(py, "initial", initial)?;
        let mdp = Mdp::new((*t).clone(), reward, gamma, initial).map_err(mdp_error)?;
        Ok(PyMdp { mdp, transitions: t })
    }

    #[getter]
    fn n_states(&self) -> usize {
        self.mdp.n_states()
    }

    #[getter]
    fn n_actions(&self) -> usize {
        self.mdp.n_actions()
    }

    #[getter]
    fn gamma(&self) -> f64 {
        self.mdp.gamma
    }

    #[getter]
    fn transitions(&self) -> PyTransitions {
        PyTransitions(self.transitions.clone())
    }

    #[getter]
    fn reward<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.mdp.reward.clone().into_pyarray(py)
    }

    #[getter]
    fn initial<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.mdp.initial.clone().into_pyarray(py)
    }

    /// Value iteration from ``V = 0``: optimal values, Q-values and a greedy policy (ties to the lowest action).
    /// Converged values are within ``tol * gamma / (1 - gamma)`` of ``V*``.
    #[pyo3(signature = (tol = 1e-10, max_sweeps = 100_000))]
    fn solve(&self, py: Python<'_>, tol: f64, max_sweeps: usize) -> PyResult<Solution> {
        if !(tol.is_finite() && tol > 0.0) {
            return Err(value_error(format!("tol: must be positive, got {tol}")));
        }
        let opts = ViOptions { tol, max_sweeps, ..Default::default() };
        let m = &self.mdp;
        let sol = py.allow_threads(|| solve(&m.transitions, &m.reward, m.gamma, opts));
        let (ns, na) = (m.n_states(), m.n_actions());
        Ok(Solution {
            values: sol.values.into_pyarray(py).unbind(),
            q: matrix(py, ns, na, sol.q)?.unbind(),
            policy: sol.policy.iter().map(|&a| a as i64).collect::<Vec<_>>().into_pyarray(py).unbind(),
            sweeps: sol.stats.sweeps,
            converged: sol.stats.converged,
        })
    }

    /// The Boltzmann policy ``pi(a|s) ∝ exp(beta Q*(s, a))`` as an ``[S, A]`` array (rows sum to 1).
    #[pyo3(signature = (beta, tol = 1e-10))]
    fn boltzmann_policy<'py>(&self, py: Python<'py>, beta: f64, tol: f64) -> PyResult<Bound<'py, PyAny>> {
        if !beta.is_finite() || beta < 0.0 {
            return Err(value_error(format!("beta: must be finite and non-negative, got {beta}")));
        }
        if !(tol.is_finite() && tol > 0.0) {
            return Err(value_error(format!("tol: must be positive, got {tol}")));
        }
        let m = &self.mdp;
        let pi = py.allow_threads(|| {
            let sol = solve(&m.transitions, &m.reward, m.gamma, ViOptions::with_tol(tol));
            boltzmann_policy(&sol.q, m.n_actions(), beta)
        });
        matrix(py, m.n_states(), m.n_actions(), pi)
    }

    fn __repr__(&self) -> String {
        format!("Mdp(n_states={}, n_actions={}, gamma={})", self.mdp.n_states(), self.mdp.n_actions(), self.mdp.gamma)
    }
}

/// The result of ``Mdp.solve``: ``values`` ``[S]``, ``q`` ``[S, A]``, ``policy`` ``[S]`` (int64), and the sweeps
/// value iteration took.
#[pyclass(module = "edirl._edirl", frozen, get_all)]
pub struct Solution {
    values: Py<PyArray1<f64>>,
    q: Py<PyAny>,
    policy: Py<PyArray1<i64>>,
    sweeps: usize,
    converged: bool,
}

#[pymethods]
impl Solution {
    fn __repr__(&self) -> String {
        format!("Solution(sweeps={}, converged={})", self.sweeps, if self.converged { "True" } else { "False" })
    }
}

/// One demonstration: the states visited and the actions taken there, in the environment ``env``.
/// ``end`` is the state reached after the last action, if known (not used by inference).
#[pyclass(name = "Trajectory", module = "edirl._edirl", frozen)]
#[derive(Clone)]
pub struct PyTrajectory(pub edirl_birl::Trajectory);

#[pymethods]
impl PyTrajectory {
    #[new]
    #[pyo3(signature = (states, actions, env = "base", end = None))]
    fn new(
        py: Python<'_>,
        states: &Bound<'_, PyAny>,
        actions: &Bound<'_, PyAny>,
        env: &str,
        end: Option<i64>,
    ) -> PyResult<Self> {
        let s = index_vector(py, "states", states)?;
        let a = index_vector(py, "actions", actions)?;
        if s.len() != a.len() {
            return Err(mdp_error(MdpError::Dimension {
                field: "actions".into(),
                expected: format!("{} values (one per state)", s.len()),
                found: a.len().to_string(),
            }));
        }
        let end = match end {
            Some(e) if e < 0 => return Err(value_error(format!("end: {e} is not a state"))),
            Some(e) => Some(e as usize),
            None => None,
        };
        let steps = s.into_iter().zip(a).collect();
        Ok(PyTrajectory(edirl_birl::Trajectory { env: EnvId(env.to_string()), steps, end }))
    }

    #[getter]
    fn env(&self) -> String {
        self.0.env.0.clone()
    }

    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.0.steps.iter().map(|s| s.0 as i64).collect::<Vec<_>>().into_pyarray(py)
    }

    #[getter]
    fn actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        self.0.steps.iter().map(|s| s.1 as i64).collect::<Vec<_>>().into_pyarray(py)
    }

    #[getter]
    fn end(&self) -> Option<usize> {
        self.0.end
    }

    fn __len__(&self) -> usize {
        self.0.steps.len()
    }

    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.downcast::<PyTrajectory>().map(|o| o.get().0 == self.0).unwrap_or(false)
    }

    fn __repr__(&self) -> String {
        let end = self.0.end.map(|e| e.to_string()).unwrap_or_else(|| "None".into());
        format!("Trajectory(env={:?}, steps={}, end={end})", self.0.env.0, self.0.steps.len())
    }
}

/// ``n`` demonstrations of ``horizon`` steps by a Boltzmann-rational expert (``pi(a|s) ∝ exp(beta Q*(s, a))``
/// for the MDP's reward), each starting from a draw of ``initial``, tagged with ``env_id``. The same seed gives
/// the same trajectories.
#[pyfunction]
#[pyo3(signature = (mdp, beta, horizon, n, seed = 0, env_id = "base"))]
pub fn demonstrate(
    py: Python<'_>,
    mdp: &Bound<'_, PyMdp>,
    beta: f64,
    horizon: i64,
    n: i64,
    seed: u64,
    env_id: &str,
) -> PyResult<Vec<PyTrajectory>> {
    if !(beta.is_finite() && beta > 0.0) {
        return Err(value_error(format!("beta: must be positive, got {beta}")));
    }
    if horizon < 1 {
        return Err(value_error(format!("horizon: need at least one step, got {horizon}")));
    }
    if n < 0 {
        return Err(value_error(format!("n: must be non-negative, got {n}")));
    }
    let m = &mdp.get().mdp;
    let expert = BoltzmannExpert { beta, horizon: horizon as usize };
    let env = EnvId(env_id.to_string());
    let trajs = py.allow_threads(|| {
        let mut rng = seed::rng(seed, 0);
        expert.demonstrate(&env, &m.transitions, &m.reward, m.gamma, &m.initial, n as usize, &mut rng)
    });
    Ok(trajs.into_iter().map(PyTrajectory).collect())
}
