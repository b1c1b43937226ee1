//! A simulated Boltzmann-rational expert: `pi(a|s) ∝ exp(c Q*(s, a))` (paper Section 5.1).

use crate::trajectory::Trajectory;
use edirl_envset::EnvId;
use edirl_mdp::{log_boltzmann_policy, q_values, value_iteration_counted, Transitions, ViOptions};
use rand::Rng;

/// The expert's model: inverse temperature `beta` (the paper's `c`) and the number of steps per demonstration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoltzmannExpert {
    pub beta: f64,
    pub horizon: usize,
}

impl BoltzmannExpert {
    /// The expert's action probabilities `[s * A + a]` in one environment.
    pub fn policy(&self, t: &Transitions, reward: &[f64], gamma: f64) -> Vec<f64> {
        let (v, _) = value_iteration_counted(t, reward, gamma, ViOptions::with_tol(1e-10));
        let q = q_values(t, reward, gamma, &v);
        log_boltzmann_policy(&q, t.n_actions(), self.beta).into_iter().map(f64::exp).collect()
    }

    /// `n` demonstrations of `horizon` steps from the initial distribution, in environment `env`.
    #[allow(clippy::too_many_arguments)]
    pub fn demonstrate<R: Rng + ?Sized>(
        &self,
        env: &EnvId,
        t: &Transitions,
        reward: &[f64],
        gamma: f64,
        initial: &[f64],
        n: usize,
        rng: &mut R,
    ) -> Vec<Trajectory> {
        let pi = self.policy(t, reward, gamma);
        let na = t.n_actions();
        (0..n)
            .map(|_| {
                let mut s = sample_index(initial, rng.random::<f64>());
                let mut steps = Vec::with_capacity(self.horizon);
                for _ in 0..self.horizon {
                    let a = sample_index(&pi[s * na..(s + 1) * na], rng.random::<f64>());
                    steps.push((s, a));
                    s = t.sample_next(s, a, rng.random::<f64>());
                }
                Trajectory { env: env.clone(), steps, end: Some(s) }
            })
            .collect()
    }
}

/// Inverse-CDF sampling from a probability vector, given `u` in `[0, 1)`.
pub fn sample_index(p: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, &x) in p.iter().enumerate() {
        acc += x;
        if u < acc {
            return i;
        }
    }
    // Rounding: fall back on the last index with positive mass.
    p.iter().rposition(|&x| x > 0.0).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn near_greedy_expert_follows_optimal_policy() {
        // Chain 0 -> 1 -> 2 (goal, absorbing); action 0 moves right, action 1 stays.
        let t = Transitions::deterministic(3, 2, &[1, 0, 2, 1, 2, 2]).unwrap();
        let e = BoltzmannExpert { beta: 1000.0, horizon: 3 };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let d = e.demonstrate(&EnvId("base".into()), &t, &[0.0, 0.0, 1.0], 0.9, &[1.0, 0.0, 0.0], 2, &mut rng);
        assert_eq!(d.len(), 2);
        assert_eq!(d[0].steps[..2], [(0, 0), (1, 0)]);
        assert_eq!(d[0].end, Some(2));
    }

    #[test]
    fn sample_index_edges() {
        assert_eq!(sample_index(&[0.5, 0.5], 0.0), 0);
        assert_eq!(sample_index(&[0.5, 0.5], 0.75), 1);
        assert_eq!(sample_index(&[0.3, 0.7, 0.0], 0.999_999_999_999), 1);
    }
}
