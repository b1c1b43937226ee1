//! Q-values of a value function and the policies read off them: greedy (ties to the lowest action) and
//! Boltzmann (softmax, in probabilities or log-probabilities).

use crate::transitions::Transitions;

/// `Q(s, a) = r(s) + gamma * T(s, a) . V`, row-major `[s * A + a]`.
pub fn q_values(t: &Transitions, reward: &[f64], gamma: f64, v: &[f64]) -> Vec<f64> {
    let (ns, na) = (t.n_states(), t.n_actions());
    let mut q = vec![0.0; ns * na];
    for s in 0..ns {
        for a in 0..na {
            q[s * na + a] = reward[s] + gamma * t.expect(s, a, v);
        }
    }
    q
}

/// Relative tolerance under which two Q-values count as tied in [`greedy_policy`].
pub const TIE_TOLERANCE: f64 = 1e-9;

/// The greedy policy of `q` (`[s * A + a]`). Ties (within [`TIE_TOLERANCE`], relative) go to the lowest action
/// index, so the result does not depend on rounding noise in the values.
pub fn greedy_policy(q: &[f64], n_actions: usize) -> Vec<usize> {
    q.chunks_exact(n_actions)
        .map(|row| {
            let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let tol = TIE_TOLERANCE * (1.0 + m.abs());
            row.iter().position(|&x| x >= m - tol).unwrap_or(0)
        })
        .collect()
}

/// Log-probabilities of the Boltzmann (softmax) policy `pi(a|s) ∝ exp(beta * Q(s, a))`, computed stably.
pub fn log_boltzmann_policy(q: &[f64], n_actions: usize, beta: f64) -> Vec<f64> {
    let mut out = vec![0.0; q.len()];
    for (row, o) in q.chunks_exact(n_actions).zip(out.chunks_exact_mut(n_actions)) {
        let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let lse = m * beta + row.iter().map(|&x| (beta * (x - m)).exp()).sum::<f64>().ln();
        for (oi, &x) in o.iter_mut().zip(row) {
            *oi = beta * x - lse;
        }
    }
    out
}

/// Probabilities of the Boltzmann policy with inverse temperature `beta`.
pub fn boltzmann_policy(q: &[f64], n_actions: usize, beta: f64) -> Vec<f64> {
    log_boltzmann_policy(q, n_actions, beta).into_iter().map(f64::exp).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_go_to_lowest_action() {
        assert_eq!(greedy_policy(&[1.0, 1.0, 0.0, 2.0, 2.0 + 1e-13, 1.0], 3), vec![0, 0]);
    }

    #[test]
    fn boltzmann_is_normalised_and_stable() {
        let q = [1000.0, 1000.0, 0.0];
        let p = boltzmann_policy(&q, 3, 50.0);
        assert!((p[0] - 0.5).abs() < 1e-12 && (p[1] - 0.5).abs() < 1e-12);
        assert!(p[2] >= 0.0 && p[2] < 1e-300);
        let lp = log_boltzmann_policy(&q, 3, 50.0);
        assert!(lp.iter().all(|x| x.is_finite()));
    }
}
