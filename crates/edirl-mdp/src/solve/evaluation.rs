//! Policy evaluation: a [`Policy`] (deterministic or stochastic), how to evaluate it ([`EvalMethod`]: exact LU
//! or iterative), [`policy_evaluation`] for `V^pi`, and [`value_at_init`].

use super::value_iteration::ViOptions;
use crate::error::MdpError;
use crate::transitions::Transitions;

/// A policy: deterministic (one action per state) or stochastic (`[s * A + a]` probabilities).
#[derive(Debug, Clone, PartialEq)]
pub enum Policy {
    Deterministic(Vec<usize>),
    Stochastic { n_actions: usize, probs: Vec<f64> },
}

impl Policy {
    fn weights(&self, s: usize) -> Vec<(usize, f64)> {
        match self {
            Policy::Deterministic(a) => vec![(a[s], 1.0)],
            Policy::Stochastic { n_actions, probs } => {
                (0..*n_actions).map(|a| (a, probs[s * n_actions + a])).filter(|e| e.1 != 0.0).collect()
            }
        }
    }
}

/// How [`policy_evaluation`] computes `V^pi`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EvalMethod {
    /// Solve `(I - gamma P_pi) V = r` by LU with partial pivoting (O(S^3); exact up to rounding).
    Exact,
    /// Iterate `V <- r + gamma P_pi V` (Gauss-Seidel) until the sup-norm change is below the tolerance.
    Iterative(ViOptions),
}

/// `V^pi` for a state-only reward.
pub fn policy_evaluation(
    t: &Transitions,
    reward: &[f64],
    gamma: f64,
    policy: &Policy,
    method: EvalMethod,
) -> Result<Vec<f64>, MdpError> {
    let (ns, na) = (t.n_states(), t.n_actions());
    match policy {
        Policy::Deterministic(a) => {
            if a.len() != ns {
                return Err(MdpError::Dimension {
                    field: "policy".into(),
                    expected: format!("{ns} actions"),
                    found: a.len().to_string(),
                });
            }
            if let Some((s, &bad)) = a.iter().enumerate().find(|(_, &x)| x >= na) {
                return Err(MdpError::ActionOutOfRange { field: format!("policy[{s}]"), action: bad, n_actions: na });
            }
        }
        Policy::Stochastic { n_actions, probs } => {
            if *n_actions != na || probs.len() != ns * na {
                return Err(MdpError::Dimension {
                    field: "policy".into(),
                    expected: format!("{} probabilities", ns * na),
                    found: probs.len().to_string(),
                });
            }
            for s in 0..ns {
                crate::error::check_distribution(&format!("policy[{s}]"), &probs[s * na..(s + 1) * na], 1e-6)?;
            }
        }
    }
    match method {
        EvalMethod::Exact => {
            let mut m = nalgebra::DMatrix::<f64>::identity(ns, ns);
            for s in 0..ns {
                for (a, w) in policy.weights(s) {
                    for (j, p) in t.row(s, a).iter() {
                        m[(s, j)] -= gamma * w * p;
                    }
                }
            }
            let b = nalgebra::DVector::from_column_slice(reward);
            let x = m.lu().solve(&b).ok_or_else(|| MdpError::Invalid {
                field: "policy".into(),
                message: "I - gamma P_pi is singular".into(),
            })?;
            Ok(x.iter().cloned().collect())
        }
        EvalMethod::Iterative(opts) => {
            let mut v = vec![0.0; ns];
            let weights: Vec<Vec<(usize, f64)>> = (0..ns).map(|s| policy.weights(s)).collect();
            for _ in 0..opts.max_sweeps {
                let mut change = 0.0f64;
                for s in 0..ns {
                    let e: f64 = weights[s].iter().map(|&(a, w)| w * t.expect(s, a, &v)).sum();
                    let nv = reward[s] + gamma * e;
                    change = change.max((nv - v[s]).abs());
                    v[s] = nv;
                }
                if change < opts.tol {
                    break;
                }
            }
            Ok(v)
        }
    }
}

/// `E_{s ~ omega}[V(s)]`.
pub fn value_at_init(v: &[f64], initial: &[f64]) -> f64 {
    v.iter().zip(initial).map(|(a, b)| a * b).sum()
}
