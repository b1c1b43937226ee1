//! Reading numpy arrays (or anything `numpy.asarray` accepts) into the engine's types, and writing results back.
//! Every error is a `ValueError` whose message starts with the offending field, in the engine's own wording
//! (`edirl_mdp::MdpError`'s Display) where the engine has a message for it.

use edirl_mdp::{MdpError, Transitions};
use numpy::{PyArray1, PyArrayDyn, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A `ValueError` with this message.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// A Python value (one field of a settings or design dict) as JSON, written by Python's `json.dumps` without NaN or
/// infinity (JSON has neither), so that an error names the field: `{field}: {rule} (Python's reason)`.
pub fn strict_json(value: &Bound<'_, PyAny>, field: &str, rule: &str) -> PyResult<serde_json::Value> {
    let py = value.py();
    let strict = pyo3::types::PyDict::new(py);
    strict.set_item("allow_nan", false)?;
    let text: String = py
        .import("json")?
        .call_method("dumps", (value,), Some(&strict))
        .map_err(|e| value_error(format!("{field}: {rule} ({})", e.value(py))))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| value_error(format!("{field}: {e}")))
}

/// An engine error as a `ValueError`.
pub fn mdp_error(e: MdpError) -> PyErr {
    value_error(e.to_string())
}

/// The shape and the values (row-major) of an array-like read as float64.
pub fn f64_array(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "float64"))
        .map_err(|e| value_error(format!("{field}: cannot be read as an array of numbers ({})", e.value(py))))?;
    let arr = arr
        .downcast_into::<PyArrayDyn<f64>>()
        .map_err(|_| value_error(format!("{field}: cannot be read as an array of float64")))?;
    let ro = arr.readonly();
    let view = ro.as_array();
    Ok((view.shape().to_vec(), view.iter().copied().collect()))
}

fn shape_text(shape: &[usize]) -> String {
    format!("shape {shape:?}")
}

/// A one-dimensional float64 array (its length is checked by the engine, which names the expected length).
pub fn vector(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let (shape, data) = f64_array(py, field, obj)?;
    if shape.len() != 1 {
        return Err(mdp_error(MdpError::Dimension {
            field: field.into(),
            expected: "a one-dimensional array".into(),
            found: shape_text(&shape),
        }));
    }
    Ok(data)
}

/// A one-dimensional array of non-negative integers (states or actions). Values are checked to be whole
/// numbers, not truncated.
pub fn index_vector(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    let data = vector(py, field, obj)?;
    data.iter()
        .enumerate()
        .map(|(i, &x)| {
            if x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x < 4.0e9 {
                Ok(x as usize)
            } else {
                Err(value_error(format!("{field}[{i}]: {x} is not a non-negative integer index")))
            }
        })
        .collect()
}

/// A dense `[S, A, S]` transition array, validated by the engine.
pub fn dense_transitions(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Transitions> {
    let (shape, data) = f64_array(py, field, obj)?;
    if shape.len() != 3 || shape[2] != shape[0] {
        return Err(mdp_error(MdpError::Dimension {
            field: field.into(),
            expected: "an array of shape [S, A, S] (T[s, a, s'])".into(),
            found: shape_text(&shape),
        }));
    }
    let (ns, na) = (shape[0], shape[1]);
    // Name non-finite entries by their three indices (the engine would give the flat index).
    if let Some(k) = data.iter().position(|x| !x.is_finite()) {
        let (s, a, j) = (k / (na * ns), (k / ns) % na, k % ns);
        return Err(mdp_error(MdpError::NotFinite { field: format!("{field}[{s}][{a}][{j}]"), value: data[k] }));
    }
    Transitions::dense(ns, na, data).map_err(|e| mdp_error(rename(e, field)))
}

/// Rename the engine's `transitions` field (e.g. to `candidates[2]`).
pub fn rename(e: MdpError, field: &str) -> MdpError {
    if field == "transitions" {
        return e;
    }
    e.map_field(|f| match f.strip_prefix("transitions") {
        Some(rest) => format!("{field}{rest}"),
        None => f,
    })
}

/// Sparse rows `rows[s][a] = [(next_state, probability), ...]`, validated by the engine.
pub fn sparse_transitions(field: &str, rows: &Bound<'_, PyAny>) -> PyResult<Transitions> {
    let nested: Vec<Vec<Vec<(i64, f64)>>> = rows.extract().map_err(|e| {
        value_error(format!("{field}: expected rows[s][a] = [(next_state, probability), ...] ({})", e.value(rows.py())))
    })?;
    let ns = nested.len();
    let na = nested.first().map(|r| r.len()).unwrap_or(0);
    let mut flat = Vec::with_capacity(ns * na);
    for (s, per_state) in nested.into_iter().enumerate() {
        if per_state.len() != na {
            return Err(mdp_error(MdpError::Dimension {
                field: format!("{field}[{s}]"),
                expected: format!("{na} actions (as in {field}[0])"),
                found: per_state.len().to_string(),
            }));
        }
        for (a, row) in per_state.into_iter().enumerate() {
            let mut out = Vec::with_capacity(row.len());
            for (j, p) in row {
                if j < 0 || j as u64 >= ns as u64 {
                    return Err(value_error(format!(
                        "{field}[{s}][{a}]: state {j} is out of range (the MDP has {ns} states)"
                    )));
                }
                out.push((j as usize, p));
            }
            flat.push(out);
        }
    }
    Transitions::sparse(ns, na, flat).map_err(|e| mdp_error(rename(e, field)))
}

/// The successor table `next[s, a]` of a deterministic MDP.
pub fn deterministic_transitions(py: Python<'_>, field: &str, obj: &Bound<'_, PyAny>) -> PyResult<Transitions> {
    let (shape, data) = f64_array(py, field, obj)?;
    if shape.len() != 2 {
        return Err(mdp_error(MdpError::Dimension {
            field: field.into(),
            expected: "an array of shape [S, A] (next[s, a])".into(),
            found: shape_text(&shape),
        }));
    }
    let (ns, na) = (shape[0], shape[1]);
    let mut next = Vec::with_capacity(data.len());
    for (k, &x) in data.iter().enumerate() {
        if !(x.is_finite() && x >= 0.0 && x.fract() == 0.0 && x < ns as f64) {
            return Err(value_error(format!(
                "{field}[{}][{}]: {x} is not a state (the MDP has {ns} states)",
                k / na.max(1),
                k % na.max(1)
            )));
        }
        next.push(x as usize);
    }
    if ns == 0 || na == 0 {
        return Err(value_error(format!("{field}: an MDP needs at least one state and one action")));
    }
    Transitions::deterministic(ns, na, &next).map_err(|e| mdp_error(rename(e, field)))
}

/// A `[rows, cols]` float64 numpy array from row-major values.
pub fn matrix<'py>(py: Python<'py>, rows: usize, cols: usize, data: Vec<f64>) -> PyResult<Bound<'py, PyAny>> {
    Ok(PyArray1::from_vec(py, data).reshape([rows, cols])?.into_any())
}
