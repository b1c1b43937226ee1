//! Bayesian regret and maximin design over a candidate set.

use crate::birl::belief_of;
use crate::convert::{mdp_error, value_error, vector};
use crate::mdp::transitions_of;
use edirl_birl::Belief;
use edirl_design::{bayesian_regret as regret_of, score_candidates, RegretOptions};
use edirl_envset::EnvId;
use edirl_mdp::error::check_distribution;
use edirl_mdp::mdp::check_discount;
use edirl_mdp::{Transitions, PROB_TOLERANCE};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Arc;

/// Check gamma, the initial distribution and the tolerance against `n_states`.
pub(crate) fn common(
    py: Python<'_>,
    gamma: f64,
    initial: &Bound<'_, PyAny>,
    ns: usize,
    vi_tol: f64,
) -> PyResult<Vec<f64>> {
    check_discount(gamma).map_err(mdp_error)?;
    if !(vi_tol.is_finite() && vi_tol > 0.0) {
        return Err(value_error(format!("vi_tol: must be positive, got {vi_tol}")));
    }
    let init = vector(py, "initial", initial)?;
    if init.len() != ns {
        return Err(value_error(format!("initial: expected {ns} probabilities, found {}", init.len())));
    }
    check_distribution("initial", &init, PROB_TOLERANCE).map_err(mdp_error)?;
    Ok(init)
}

fn check_belief(b: &Belief, ns: usize) -> PyResult<()> {
    if b.n_states() != ns {
        return Err(value_error(format!("samples: rewards have {} states, the environment has {ns}", b.n_states())));
    }
    Ok(())
}

/// ``min_pi BR_P(T, pi)``: the Bayesian regret of environment ``transitions`` under the belief given by reward
/// ``samples`` (``[n, S]`` or a ``BirlResult``), at the ``initial`` distribution. Returns a dict with
/// ``regret``, ``mean_optimal_value`` (``E_r[V*_r]``) and ``mean_reward_value`` (``V*`` of the mean reward).
#[pyfunction]
#[pyo3(signature = (transitions, samples, gamma, initial, *, vi_tol = 1e-7))]
pub fn bayesian_regret<'py>(
    py: Python<'py>,
    transitions: &Bound<'py, PyAny>,
    samples: &Bound<'py, PyAny>,
    gamma: f64,
    initial: &Bound<'py, PyAny>,
    vi_tol: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let t = transitions_of(py, "transitions", transitions)?;
    let belief = belief_of(py, "samples", samples)?;
    check_belief(&belief, t.n_states())?;
    let init = common(py, gamma, initial, t.n_states(), vi_tol)?;
    let r = py.allow_threads(|| regret_of(&t, &belief, gamma, &init, RegretOptions { vi_tol }));
    let d = PyDict::new(py);
    d.set_item("regret", r.regret)?;
    d.set_item("mean_optimal_value", r.mean_optimal_value)?;
    d.set_item("mean_reward_value", r.mean_reward_value)?;
    Ok(d)
}

/// Maximin environment design over an arbitrary candidate set: score every candidate by its exact Bayesian
/// regret under the belief and pick the largest (the earliest on ties). ``candidates`` is a list of transition
/// functions (ids ``"0"``, ``"1"``, ...) or a mapping ``{id: transitions}``. Returns a dict with ``best`` (the
/// index), ``id``, ``regret`` (the best's) and ``regrets`` (an array in candidate order).
#[pyfunction]
#[pyo3(signature = (candidates, samples, gamma, initial, *, vi_tol = 1e-7))]
pub fn maximin_design<'py>(
    py: Python<'py>,
    candidates: &Bound<'py, PyAny>,
    samples: &Bound<'py, PyAny>,
    gamma: f64,
    initial: &Bound<'py, PyAny>,
    vi_tol: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let mut cands: Vec<(EnvId, Arc<Transitions>)> = Vec::new();
    if let Ok(d) = candidates.downcast::<PyDict>() {
        for (k, v) in d.iter() {
            let id: String = k.extract().map_err(|_| value_error("candidates: keys must be strings (env ids)"))?;
            let t = transitions_of(py, &format!("candidates[{id:?}]"), &v)?;
            cands.push((EnvId(id), t));
        }
    } else {
        let list = candidates
            .downcast::<PyList>()
            .map_err(|_| value_error("candidates: expected a list of transitions or a dict {id: transitions}"))?;
        for (i, v) in list.iter().enumerate() {
            cands.push((EnvId(i.to_string()), transitions_of(py, &format!("candidates[{i}]"), &v)?));
        }
    }
    if cands.is_empty() {
        return Err(value_error("candidates: need at least one candidate"));
    }
    let (ns, na) = (cands[0].1.n_states(), cands[0].1.n_actions());
    for (i, (_, t)) in cands.iter().enumerate() {
        if t.n_states() != ns || t.n_actions() != na {
            return Err(value_error(format!(
                "candidates[{i}]: has {}x{} states x actions, expected {ns}x{na} (as candidates[0])",
                t.n_states(),
                t.n_actions()
            )));
        }
    }
    let belief = belief_of(py, "samples", samples)?;
    check_belief(&belief, ns)?;
    let init = common(py, gamma, initial, ns, vi_tol)?;
    let (scored, best) = crate::interrupt::interruptible(py, || {
        let refs: Vec<(EnvId, &Transitions)> = cands.iter().map(|(id, t)| (id.clone(), t.as_ref())).collect();
        score_candidates(&refs, &belief, gamma, &init, RegretOptions { vi_tol }, &())
    })?;
    let d = PyDict::new(py);
    d.set_item("best", best)?;
    d.set_item("id", scored[best].id.0.clone())?;
    d.set_item("regret", scored[best].regret)?;
    d.set_item("regrets", scored.iter().map(|s| s.regret).collect::<Vec<_>>().into_pyarray(py))?;
    Ok(d)
}
