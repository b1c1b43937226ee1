use thiserror::Error;

/// Why an MDP, a transition function or a reward was rejected. Every variant names the offending field
/// in a path-like form (`transitions[3][1]`) so that file loaders can prefix the file name.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MdpError {
    #[error("{field}: expected {expected}, found {found}")]
    Dimension { field: String, expected: String, found: String },
    #[error("{field}: {value} is not a finite number")]
    NotFinite { field: String, value: f64 },
    #[error("{field}: probability {value} is negative")]
    Negative { field: String, value: f64 },
    #[error("{field}: probabilities sum to {sum}, not 1 (tolerance {tol:e})")]
    RowSum { field: String, sum: f64, tol: f64 },
    #[error("{field}: state {state} is out of range (the MDP has {n_states} states)")]
    StateOutOfRange { field: String, state: usize, n_states: usize },
    #[error("{field}: action {action} is out of range (the MDP has {n_actions} actions)")]
    ActionOutOfRange { field: String, action: usize, n_actions: usize },
    #[error("{field}: discount {value} must lie in [0, 1)")]
    Discount { field: String, value: f64 },
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
}

impl MdpError {
    /// Prefix the field path, e.g. with the name of an enclosing object.
    pub fn within(self, prefix: &str) -> Self {
        self.map_field(|f| if f.is_empty() { prefix.to_string() } else { format!("{prefix}.{f}") })
    }

    /// Rewrite the field path.
    pub fn map_field(self, p: impl Fn(String) -> String) -> Self {
        match self {
            MdpError::Dimension { field, expected, found } => MdpError::Dimension { field: p(field), expected, found },
            MdpError::NotFinite { field, value } => MdpError::NotFinite { field: p(field), value },
            MdpError::Negative { field, value } => MdpError::Negative { field: p(field), value },
            MdpError::RowSum { field, sum, tol } => MdpError::RowSum { field: p(field), sum, tol },
            MdpError::StateOutOfRange { field, state, n_states } => {
                MdpError::StateOutOfRange { field: p(field), state, n_states }
            }
            MdpError::ActionOutOfRange { field, action, n_actions } => {
                MdpError::ActionOutOfRange { field: p(field), action, n_actions }
            }
            MdpError::Discount { field, value } => MdpError::Discount { field: p(field), value },
            MdpError::Invalid { field, message } => MdpError::Invalid { field: p(field), message },
        }
    }
}

/// Check that every value is finite.
pub fn check_finite(field: &str, values: &[f64]) -> Result<(), MdpError> {
    for (i, &v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(MdpError::NotFinite { field: format!("{field}[{i}]"), value: v });
        }
    }
    Ok(())
}

/// Check a probability vector: finite, non-negative, summing to one within `tol`.
pub fn check_distribution(field: &str, p: &[f64], tol: f64) -> Result<(), MdpError> {
    check_finite(field, p)?;
    for (i, &v) in p.iter().enumerate() {
        if v < 0.0 {
            return Err(MdpError::Negative { field: format!("{field}[{i}]"), value: v });
        }
    }
    let sum: f64 = p.iter().sum();
    if (sum - 1.0).abs() > tol {
        return Err(MdpError::RowSum { field: field.to_string(), sum, tol });
    }
    Ok(())
}
