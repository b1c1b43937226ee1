//! Structured environment sets (state-individual choices, the paper's `𝒯 = {{T_s}_s : T_s ∈ 𝒯_s}`) and maximin
//! design over them: extended value iteration with the polish step, or exhaustive search on tiny sets.

use crate::birl::belief_of;
use crate::convert::{f64_array, index_vector, mdp_error, value_error};
use crate::design::common;
use crate::mdp::{transitions_of, PyTransitions};
use edirl_design::exhaustive::exhaustive_search;
use edirl_design::{extended_value_iteration, EviOptions, PolishOptions, RegretOptions};
use edirl_envset::{EnvId, StateChoice, StructuredSet};
use edirl_mdp::error::check_distribution;
use edirl_mdp::PROB_TOLERANCE;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::Arc;

/// The largest set `method="exhaustive"` enumerates by default.
const EXHAUSTIVE_LIMIT: usize = 100_000;

/// A structured environment set: every state ``s`` offers its base rows ``base[s]`` (choice 0) plus
/// alternative blocks ``T(. | s, .)`` (choices 1, 2, ...), and an environment is one choice per state.
///
/// ``StructuredSet(base, alternatives)``: ``base`` is a ``Transitions`` or a dense ``[S, A, S]`` array;
/// ``alternatives`` is a list of ``S`` lists, or a dict ``{state: list}`` (states left out offer only the base),
/// each list holding ``[A, S]`` arrays (one probability row per action). Rows are validated like transitions;
/// a bad one raises ``ValueError`` naming it, e.g. ``alternatives[2][0][1]: probabilities sum to 0.5, not 1``.
#[pyclass(name = "StructuredSet", module = "edirl._edirl", frozen)]
pub struct PyStructuredSet(pub Arc<StructuredSet>);

/// One alternative block `[A, S]` of state `s`, validated, as sparse rows.
fn block(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>, na: usize, ns: usize) -> PyResult<StateChoice> {
    let (shape, data) = f64_array(py, field, obj)?;
    if shape != [na, ns] {
        return Err(value_error(format!(
            "{field}: expected an array of shape [{na}, {ns}] (one row T(. | s, a) per action), found shape {shape:?}"
        )));
    }
    let mut rows = Vec::with_capacity(na);
    for a in 0..na {
        let row = &data[a * ns..(a + 1) * ns];
        check_distribution(&format!("{field}[{a}]"), row, PROB_TOLERANCE).map_err(mdp_error)?;
        rows.push(row.iter().enumerate().filter(|(_, &p)| p > 0.0).map(|(j, &p)| (j, p)).collect());
    }
    Ok(StateChoice { label: None, rows })
}

fn alternatives_of(py: Python<'_>, obj: &Bound<'_, PyAny>, na: usize, ns: usize) -> PyResult<Vec<Vec<StateChoice>>> {
    let mut out: Vec<Vec<StateChoice>> = (0..ns).map(|_| Vec::new()).collect();
    let read_list = |s: usize, list: &Bound<'_, PyAny>| -> PyResult<Vec<StateChoice>> {
        let list = list
            .downcast::<PyList>()
            .map_err(|_| value_error(format!("alternatives[{s}]: expected a list of [A, S] arrays (may be empty)")))?;
        list.iter().enumerate().map(|(k, b)| block(py, &format!("alternatives[{s}][{k}]"), &b, na, ns)).collect()
    };
    if let Ok(d) = obj.downcast::<PyDict>() {
        for (k, v) in d.iter() {
            let s: i64 = k.extract().map_err(|_| value_error("alternatives: dict keys must be state indices"))?;
            if s < 0 || s as u64 >= ns as u64 {
                return Err(value_error(format!("alternatives: state {s} is out of range (the base has {ns} states)")));
            }
            out[s as usize] = read_list(s as usize, &v)?;
        }
    } else {
        let list = obj.downcast::<PyList>().map_err(|_| {
            value_error("alternatives: expected a list of S lists of [A, S] arrays, or a dict {state: list}")
        })?;
        if list.len() != ns {
            return Err(value_error(format!(
                "alternatives: expected {ns} lists (one per state; empty for none), found {}",
                list.len()
            )));
        }
        for (s, v) in list.iter().enumerate() {
            out[s] = read_list(s, &v)?;
        }
    }
    Ok(out)
}

impl PyStructuredSet {
    fn choice_of(&self, py: Python<'_>, choice: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
        let c = index_vector(py, "choice", choice)?;
        // `compose` checks the length and each entry's range and names them.
        self.0.compose(&c).map_err(|e| value_error(e.to_string()))?;
        Ok(c)
    }
}

#[pymethods]
impl PyStructuredSet {
    #[new]
    fn new(py: Python<'_>, base: &Bound<'_, PyAny>, alternatives: &Bound<'_, PyAny>) -> PyResult<Self> {
        let base = transitions_of(py, "base", base)?;
        let alts = alternatives_of(py, alternatives, base.n_actions(), base.n_states())?;
        let set = StructuredSet::from_base(&base, alts).map_err(|e| value_error(e.to_string()))?;
        Ok(PyStructuredSet(Arc::new(set)))
    }

    #[getter]
    fn n_states(&self) -> usize {
        self.0.n_states()
    }

    #[getter]
    fn n_actions(&self) -> usize {
        self.0.n_actions()
    }

    /// ``|𝒯_s|`` for every state (the base counts), as an integer array.
    #[getter]
    fn n_choices<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.0.n_choices().into_iter().map(|c| c as i64).collect::<Vec<_>>().into_pyarray(py).into_any()
    }

    /// ``log10 |𝒯|``: the set's size, which is usually far too large to enumerate.
    #[getter]
    fn log10_size(&self) -> f64 {
        self.0.log10_size()
    }

    /// The base environment's choice vector (all zeros).
    fn base_choice<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        vec![0i64; self.0.n_states()].into_pyarray(py).into_any()
    }

    /// The transition function of a choice vector (one choice index per state).
    fn compose(&self, py: Python<'_>, choice: &Bound<'_, PyAny>) -> PyResult<PyTransitions> {
        let c = self.choice_of(py, choice)?;
        Ok(PyTransitions(Arc::new(self.0.compose(&c).map_err(|e| value_error(e.to_string()))?)))
    }

    /// The stable id of a choice vector: ``"base"``, or the non-base choices as ``s{state}={choice}``.
    fn id_of(&self, py: Python<'_>, choice: &Bound<'_, PyAny>) -> PyResult<String> {
        Ok(self.0.id_of(&self.choice_of(py, choice)?).0)
    }

    /// The choice vector of an id made by :meth:`id_of`.
    fn parse_id<'py>(&self, py: Python<'py>, id: &str) -> PyResult<Bound<'py, PyAny>> {
        let c = self.0.parse_id(&EnvId(id.into())).map_err(|e| value_error(e.to_string()))?;
        Ok(c.into_iter().map(|x| x as i64).collect::<Vec<_>>().into_pyarray(py).into_any())
    }

    fn __repr__(&self) -> String {
        format!(
            "StructuredSet(n_states={}, n_actions={}, log10_size={:.2})",
            self.0.n_states(),
            self.0.n_actions(),
            self.0.log10_size()
        )
    }
}

/// Maximin environment design over a :class:`StructuredSet`: the environment maximising ``min_pi BR`` under the
/// belief of reward ``samples`` (``[n, S]`` or a ``BirlResult``) at the ``initial`` distribution.
///
/// ``method="extended_vi"`` (the default) runs extended value iteration (the paper's Algorithm 3), re-scores the
/// environments it visited by exact regret, then polishes the best by local search over single-state changes
/// (``polish=False`` gives the paper's algorithm alone). ``method="exhaustive"`` scores every member exactly
/// (at most ``limit`` of them). Returns a dict with ``choice`` (an integer array), ``id``, ``regret`` (exact),
/// ``transitions``, and for extended VI ``sweeps``, ``stop``, ``evaluated`` (``[(id, regret)]``) and ``polish``
/// (a dict, or ``None``); for exhaustive search ``members``.
#[pyfunction]
#[pyo3(signature = (
    set, samples, gamma, initial, *, method = "extended_vi", tol = 1e-6, max_sweeps = 200, max_evaluated = 16,
    polish = true, polish_passes = 4, polish_evals = 12, vi_tol = 1e-7, limit = EXHAUSTIVE_LIMIT
))]
#[allow(clippy::too_many_arguments)]
pub fn structured_design<'py>(
    py: Python<'py>,
    set: &Bound<'py, PyStructuredSet>,
    samples: &Bound<'py, PyAny>,
    gamma: f64,
    initial: &Bound<'py, PyAny>,
    method: &str,
    tol: f64,
    max_sweeps: usize,
    max_evaluated: usize,
    polish: bool,
    polish_passes: usize,
    polish_evals: usize,
    vi_tol: f64,
    limit: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let set = set.get().0.clone();
    let ns = set.n_states();
    let init = common(py, gamma, initial, ns, vi_tol)?;
    let belief = belief_of(py, "samples", samples)?;
    if belief.n_states() != ns {
        return Err(value_error(format!("samples: rewards have {} states, the set has {ns}", belief.n_states())));
    }
    let regret = RegretOptions { vi_tol };
    let d = PyDict::new(py);
    let (choice, regret_value) = match method {
        "extended_vi" => {
            let opts = EviOptions {
                tol,
                max_sweeps,
                max_evaluated,
                regret,
                polish: if polish {
                    PolishOptions { max_passes: polish_passes, max_evals: polish_evals }
                } else {
                    PolishOptions::OFF
                },
            };
            // Same limits and field names as a run config's `evi` (`polish.max_evals` is `polish_evals` here).
            opts.validate().map_err(|e| {
                value_error(
                    e.replace("polish.max_passes", "polish_passes")
                        .replace("polish.max_evals", "polish_evals")
                        .replace("regret.vi_tol", "vi_tol"),
                )
            })?;
            let r =
                crate::interrupt::interruptible(py, || extended_value_iteration(&set, &belief, gamma, &init, opts))?;
            d.set_item("sweeps", r.sweeps)?;
            d.set_item("stop", serde_json::to_value(r.stop).ok().and_then(|v| v.as_str().map(String::from)))?;
            let ev: Vec<(String, f64)> = r.evaluated.iter().map(|(id, g)| (id.0.clone(), *g)).collect();
            d.set_item("evaluated", ev)?;
            match &r.polish {
                Some(p) => {
                    let pd = PyDict::new(py);
                    pd.set_item("start_id", set.id_of(&p.start).0)?;
                    pd.set_item("start_regret", p.start_regret)?;
                    pd.set_item("passes", p.passes)?;
                    pd.set_item("moves", p.moves)?;
                    pd.set_item("evaluated", p.evaluated)?;
                    d.set_item("polish", pd)?;
                }
                None => d.set_item("polish", py.None())?,
            }
            (r.choice, r.regret)
        }
        "exhaustive" => {
            regret.validate().map_err(value_error)?;
            if limit == 0 {
                return Err(value_error("limit: must be at least 1"));
            }
            let log10 = set.log10_size();
            let size = 10f64.powf(log10).round();
            let size_text = if log10 < 15.0 { format!("{size}") } else { format!("about 10^{log10:.1}") };
            let best =
                crate::interrupt::interruptible(py, || exhaustive_search(&set, &belief, gamma, &init, regret, limit))?
                    .ok_or_else(|| {
                        value_error(format!(
                    "limit: the set has {size_text} members, more than limit={limit}; use method=\"extended_vi\""
                ))
                    })?;
            d.set_item("members", size as u64)?;
            let c = set.parse_id(&best.id).map_err(|e| value_error(e.to_string()))?;
            (c, best.regret)
        }
        other => {
            return Err(value_error(format!(
                "method: unknown method {other:?}; expected \"extended_vi\" or \"exhaustive\""
            )))
        }
    };
    let t = set.compose(&choice).map_err(|e| value_error(e.to_string()))?;
    d.set_item("id", set.id_of(&choice).0)?;
    d.set_item("regret", regret_value)?;
    d.set_item("choice", choice.into_iter().map(|x| x as i64).collect::<Vec<_>>().into_pyarray(py))?;
    d.set_item("transitions", PyTransitions(Arc::new(t)))?;
    Ok(d)
}
