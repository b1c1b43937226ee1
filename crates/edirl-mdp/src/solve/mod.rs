//! Dynamic-programming solvers for state-only rewards: `Q(s, a) = r(s) + gamma * sum_s' T(s'|s,a) V(s')`.
//!
//! One file per concept, every item re-exported here at its path `edirl_mdp::solve::*`:
//! * `value_iteration.rs`: value iteration ([`value_iteration`], [`ViOptions`], [`Stopping`], [`ViStats`]);
//!   its sweeps (Gauss-Seidel and Jacobi kernels, AVX2 builds) are in `sweeps.rs`.
//! * `q_policies.rs`: [`q_values`], greedy and Boltzmann policies.
//! * `evaluation.rs`: [`policy_evaluation`] of a [`Policy`].
//! * `policy_iteration.rs`: exact `V*` by policy iteration with low-rank updates ([`PolicySolver`]).
//! * `single_successor.rs`: exact policy values in O(S) on single-successor (maze) transitions, the warm start
//!   of value iteration there ([`SingleSuccessorStart`]).
//! * Here: [`solve`](fn@solve), the one-call solver from `V = 0`, and its [`Solution`].

mod evaluation;
mod policy_iteration;
mod q_policies;
mod single_successor;
mod sweeps;
mod value_iteration;

pub use evaluation::{policy_evaluation, value_at_init, EvalMethod, Policy};
pub use policy_iteration::{InversePool, PolicySolver, POLICY_SOLVER_MAX_STATES};
pub use q_policies::{boltzmann_policy, greedy_policy, log_boltzmann_policy, q_values, TIE_TOLERANCE};
pub use single_successor::SingleSuccessorStart;
pub use value_iteration::{
    value_iteration, value_iteration_counted, value_iteration_within, Stopping, ViOptions, ViStats,
};

use crate::transitions::Transitions;

/// Values, Q-values and the greedy policy of one reward on one transition function.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub values: Vec<f64>,
    pub q: Vec<f64>,
    pub policy: Vec<usize>,
    pub stats: ViStats,
}

/// Solve for `V*`, `Q*` and a greedy optimal policy from `V = 0`.
pub fn solve(t: &Transitions, reward: &[f64], gamma: f64, opts: ViOptions) -> Solution {
    let (values, stats) = value_iteration_counted(t, reward, gamma, opts);
    let q = q_values(t, reward, gamma, &values);
    let policy = greedy_policy(&q, t.n_actions());
    Solution { values, q, policy, stats }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two states, two actions: action 0 stays, action 1 switches. r = (0, 1), gamma = 0.5.
    /// V*(1) = 1 / (1 - 0.5) = 2 (stay), V*(0) = 0 + 0.5 * 2 = 1 (switch).
    pub(super) fn two_state() -> Transitions {
        Transitions::deterministic(2, 2, &[0, 1, 1, 0]).unwrap()
    }

    /// `ns * na` random rows `(s', p)` over all `ns` successors, weights `u^power` for uniform `u` (a larger
    /// power concentrates each row on fewer successors), normalised.
    pub(super) fn random_rows(
        rng: &mut rand_chacha::ChaCha8Rng,
        ns: usize,
        na: usize,
        power: i32,
    ) -> Vec<Vec<(usize, f64)>> {
        use rand::Rng;
        (0..ns * na)
            .map(|_| {
                let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>().powi(power)).collect();
                let z: f64 = w.iter().sum();
                w.iter().enumerate().map(|(j, x)| (j, x / z)).collect()
            })
            .collect()
    }

    #[test]
    fn hand_computed_two_state() {
        let t = two_state();
        let sol = solve(&t, &[0.0, 1.0], 0.5, ViOptions::with_tol(1e-12));
        assert!(sol.stats.converged);
        assert!((sol.values[0] - 1.0).abs() < 1e-10);
        assert!((sol.values[1] - 2.0).abs() < 1e-10);
        assert_eq!(sol.policy, vec![1, 0]);
        // Q(0, stay) = 0 + 0.5 * 1 = 0.5, Q(0, switch) = 1, Q(1, stay) = 2, Q(1, switch) = 1 + 0.5 = 1.5.
        let want = [0.5, 1.0, 2.0, 1.5];
        for (a, b) in sol.q.iter().zip(want) {
            assert!((a - b).abs() < 1e-9);
        }
    }

    #[test]
    fn hand_computed_stochastic_chain() {
        // One action: from 0 go to 1 w.p. 0.5 else stay; 1 is absorbing. r = (1, 0), gamma = 0.9.
        // V(1) = 0, V(0) = 1 + 0.9 * 0.5 * V(0) => V(0) = 1 / 0.55.
        let t = Transitions::sparse(2, 1, vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 1.0)]]).unwrap();
        let sol = solve(&t, &[1.0, 0.0], 0.9, ViOptions::with_tol(1e-13));
        assert!((sol.values[0] - 1.0 / 0.55).abs() < 1e-10);
        let exact =
            policy_evaluation(&t, &[1.0, 0.0], 0.9, &Policy::Deterministic(vec![0, 0]), EvalMethod::Exact).unwrap();
        assert!((exact[0] - 1.0 / 0.55).abs() < 1e-12);
    }
}
