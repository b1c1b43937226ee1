//! The MDP tuple `(S, A, T, r, gamma, omega)` of the paper's Section 3.

use crate::error::{check_distribution, check_finite, MdpError};
use crate::transitions::{Transitions, PROB_TOLERANCE};

/// A finite MDP with a state-only reward.
#[derive(Debug, Clone, PartialEq)]
pub struct Mdp {
    pub transitions: Transitions,
    /// `r(s)`, one entry per state.
    pub reward: Vec<f64>,
    /// Discount `gamma` in `[0, 1)`.
    pub gamma: f64,
    /// Initial state distribution `omega`.
    pub initial: Vec<f64>,
}

impl Mdp {
    /// Assemble and validate an MDP.
    pub fn new(transitions: Transitions, reward: Vec<f64>, gamma: f64, initial: Vec<f64>) -> Result<Self, MdpError> {
        let m = Mdp { transitions, reward, gamma, initial };
        m.validate()?;
        Ok(m)
    }

    pub fn n_states(&self) -> usize {
        self.transitions.n_states()
    }

    pub fn n_actions(&self) -> usize {
        self.transitions.n_actions()
    }

    /// Check dimensions, finiteness, the discount and the initial distribution (transitions are validated
    /// on construction).
    pub fn validate(&self) -> Result<(), MdpError> {
        let ns = self.n_states();
        check_discount(self.gamma)?;
        check_reward("reward", &self.reward, ns)?;
        if self.initial.len() != ns {
            return Err(MdpError::Dimension {
                field: "initial".into(),
                expected: format!("{ns} probabilities"),
                found: self.initial.len().to_string(),
            });
        }
        check_distribution("initial", &self.initial, PROB_TOLERANCE)?;
        Ok(())
    }
}

/// A discount must lie in `[0, 1)`.
pub fn check_discount(gamma: f64) -> Result<(), MdpError> {
    if !(0.0..1.0).contains(&gamma) {
        return Err(MdpError::Discount { field: "gamma".into(), value: gamma });
    }
    Ok(())
}

/// A reward must have one finite entry per state.
pub fn check_reward(field: &str, reward: &[f64], n_states: usize) -> Result<(), MdpError> {
    if reward.len() != n_states {
        return Err(MdpError::Dimension {
            field: field.into(),
            expected: format!("{n_states} values (one per state)"),
            found: reward.len().to_string(),
        });
    }
    check_finite(field, reward)
}

/// The initial distribution that starts in `s` with probability one.
pub fn point_mass(n_states: usize, s: usize) -> Vec<f64> {
    let mut p = vec![0.0; n_states];
    p[s] = 1.0;
    p
}
