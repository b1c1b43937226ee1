//! Multi-environment Bayesian IRL (`birl`) and its result.

use crate::convert::{matrix, value_error, vector};
use crate::mdp::{transitions_of, PyTrajectory};
use edirl_birl::diagnostics::rank_rhat_and_bulk_ess;
use edirl_birl::{run_birl, Belief, BirlConfig, Likelihood, Prior, Proposal, Trajectory};
use edirl_envset::EnvId;
use edirl_mdp::Transitions;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::collections::BTreeMap;
use std::sync::Arc;

/// Environments by id: a mapping `{id: transitions}`, or one transition function (id `base`).
pub fn environments(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<Vec<(EnvId, Arc<Transitions>)>> {
    let mut out = Vec::new();
    if let Ok(d) = obj.downcast::<PyDict>() {
        for (k, v) in d.iter() {
            let id: String = k.extract().map_err(|_| value_error("environments: keys must be strings (env ids)"))?;
            let field = format!("environments[{id:?}]");
            out.push((EnvId(id), transitions_of(py, &field, &v)?));
        }
        if out.is_empty() {
            return Err(value_error("environments: need at least one environment"));
        }
    } else {
        out.push((EnvId("base".into()), transitions_of(py, "environments", obj)?));
    }
    let (ns, na) = (out[0].1.n_states(), out[0].1.n_actions());
    for (id, t) in &out[1..] {
        if t.n_states() != ns || t.n_actions() != na {
            return Err(value_error(format!(
                "environments[{:?}]: has {}x{} states x actions, expected {ns}x{na} (as the first environment)",
                id.0,
                t.n_states(),
                t.n_actions()
            )));
        }
    }
    Ok(out)
}

/// The prior from `(kind, a, b)`: `("uniform", lo, hi)` or `("gaussian", mean, sd)`.
fn prior_of(kind: &str, a: f64, b: f64) -> PyResult<Prior> {
    let p = match kind {
        "uniform" => Prior::Uniform { lo: a, hi: b },
        "gaussian" => Prior::Gaussian { mean: a, sd: b },
        other => return Err(value_error(format!("prior: unknown kind `{other}` (expected `uniform` or `gaussian`)"))),
    };
    p.validate().map_err(value_error)?;
    Ok(p)
}

fn count(field: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| value_error(format!("{field}: must be non-negative, got {v}")))
}

/// Reward samples ``[n, S]`` from a numpy array, a list of rows or a ``BirlResult``.
pub fn belief_of(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Belief> {
    if let Ok(r) = obj.downcast::<BirlResult>() {
        return Ok(r.get().belief.clone());
    }
    let (shape, data) = crate::convert::f64_array(py, field, obj)?;
    if shape.len() != 2 || shape[0] == 0 || shape[1] == 0 {
        return Err(value_error(format!(
            "{field}: expected a non-empty array of shape [n_samples, S], found shape {shape:?}"
        )));
    }
    let samples = data.chunks_exact(shape[1]).map(|c| c.to_vec()).collect();
    Belief::new(samples).map_err(|e| value_error(format!("{field}: {e}")))
}

/// The posterior of a BIRL run: ``samples`` ``[n, S]`` (all chains' kept draws, chain after chain), their
/// ``mean`` and ``sd``, the highest-posterior reward visited (``map``), per-state rank-normalised split R-hat
/// (``rhat``) and bulk effective sample size (``ess``) with their worst values, and the acceptance rate.
#[pyclass(module = "edirl._edirl", frozen)]
pub struct BirlResult {
    #[pyo3(get)]
    samples: Py<PyAny>,
    #[pyo3(get)]
    mean: Py<PyArray1<f64>>,
    #[pyo3(get)]
    sd: Py<PyArray1<f64>>,
    #[pyo3(get)]
    map: Py<PyArray1<f64>>,
    #[pyo3(get)]
    rhat: Py<PyArray1<f64>>,
    #[pyo3(get)]
    ess: Py<PyArray1<f64>>,
    #[pyo3(get)]
    rhat_max: f64,
    #[pyo3(get)]
    ess_min: f64,
    #[pyo3(get)]
    ess_mean: f64,
    #[pyo3(get)]
    acceptance: f64,
    #[pyo3(get)]
    n_chains: usize,
    #[pyo3(get)]
    n_samples: usize,
    #[pyo3(get)]
    final_step: Vec<f64>,
    belief: Belief,
}

#[pymethods]
impl BirlResult {
    fn __repr__(&self) -> String {
        format!(
            "BirlResult(n_samples={}, n_chains={}, rhat_max={:.3}, ess_min={:.1}, acceptance={:.3})",
            self.n_samples, self.n_chains, self.rhat_max, self.ess_min, self.acceptance
        )
    }
}

/// Bayesian IRL by Metropolis-Hastings over demonstrations from several environments (the paper's equation (3)).
///
/// ``trajectories`` are ``Trajectory`` objects whose ``env`` names a key of ``environments`` (a mapping from env
/// id to transitions, or a single transition function, id ``"base"``). All environments share ``gamma``, the
/// state and the action sets. ``beta`` is the likelihood's inverse temperature; the prior is
/// ``("uniform", lo, hi)`` or ``("gaussian", mean, sd)``, independent per state; ``step`` is the Gaussian
/// random-walk step (adapted during burn-in). Chains run in parallel; the result depends only on ``seed``.
#[pyfunction]
#[pyo3(signature = (trajectories, environments, gamma, *, beta = 20.0, prior = ("uniform".to_string(), 0.0, 1.0),
    burn_in = 1000, steps = 2000, thin = 1, chains = 2, step = 0.1, seed = 0, init = None, vi_tol = 1e-7))]
#[pyo3(text_signature = "(trajectories, environments, gamma, *, beta=20.0, prior=('uniform', 0.0, 1.0), \
    burn_in=1000, steps=2000, thin=1, chains=2, step=0.1, seed=0, init=None, vi_tol=1e-07)")]
#[allow(clippy::too_many_arguments)]
pub fn birl(
    py: Python<'_>,
    trajectories: Vec<PyTrajectory>,
    environments: &Bound<'_, PyAny>,
    gamma: f64,
    beta: f64,
    prior: (String, f64, f64),
    burn_in: i64,
    steps: i64,
    thin: i64,
    chains: i64,
    step: f64,
    seed: u64,
    init: Option<&Bound<'_, PyAny>>,
    vi_tol: f64,
) -> PyResult<BirlResult> {
    edirl_mdp::mdp::check_discount(gamma).map_err(crate::convert::mdp_error)?;
    let envs = self::environments(py, environments)?;
    let (ns, na) = (envs[0].1.n_states(), envs[0].1.n_actions());
    let cfg = BirlConfig {
        beta,
        prior: prior_of(&prior.0, prior.1, prior.2)?,
        proposal: Proposal { step, ..Default::default() },
        burn_in: count("burn_in", burn_in)?,
        steps: count("steps", steps)?,
        thin: count("thin", thin)?,
        chains: count("chains", chains)?,
        vi_tol,
        ..Default::default()
    };
    cfg.validate().map_err(|e| value_error(e.to_string()))?;
    let init = match init {
        Some(o) => {
            let v = vector(py, "init", o)?;
            edirl_mdp::mdp::check_reward("init", &v, ns).map_err(crate::convert::mdp_error)?;
            Some(v)
        }
        None => None,
    };
    let trajs: Vec<Trajectory> = trajectories.into_iter().map(|t| t.0).collect();
    let by_id: BTreeMap<EnvId, Arc<Transitions>> = envs.into_iter().collect();
    let lik = Likelihood::new(gamma, ns, na, &trajs, |id| {
        by_id
            .get(id)
            .cloned()
            .ok_or_else(|| format!("no such environment (known: {:?})", by_id.keys().map(|k| &k.0).collect::<Vec<_>>()))
    })
    .map_err(|e| value_error(format!("trajectories: {e}")))?;
    let res = crate::interrupt::interruptible(py, || run_birl(&lik, &cfg, init.as_deref(), seed, &()))?
        .map_err(|e| value_error(e.to_string()))?;
    // Per-state diagnostics (the summary keeps only the worst).
    let mut rhat = vec![0.0; ns];
    let mut ess = vec![0.0; ns];
    for s in 0..ns {
        let series: Vec<Vec<f64>> = res.chains.iter().map(|c| c.samples.iter().map(|x| x[s]).collect()).collect();
        let refs: Vec<&[f64]> = series.iter().map(|c| c.as_slice()).collect();
        (rhat[s], ess[s]) = rank_rhat_and_bulk_ess(&refs);
    }
    let sm = &res.summary;
    let n = res.belief.len();
    let flat: Vec<f64> = res.belief.samples.iter().flatten().copied().collect();
    Ok(BirlResult {
        samples: matrix(py, n, ns, flat)?.unbind(),
        mean: sm.mean.clone().into_pyarray(py).unbind(),
        sd: sm.sd.clone().into_pyarray(py).unbind(),
        map: sm.map.clone().into_pyarray(py).unbind(),
        rhat: rhat.into_pyarray(py).unbind(),
        ess: ess.into_pyarray(py).unbind(),
        rhat_max: sm.rhat_max,
        ess_min: sm.ess_min,
        ess_mean: sm.ess_mean,
        acceptance: sm.acceptance,
        n_chains: sm.n_chains,
        n_samples: n,
        final_step: sm.final_step.clone(),
        belief: res.belief,
    })
}
