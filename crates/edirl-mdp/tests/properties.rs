//! Property tests of the solvers on random MDPs, sparse and dense.

use edirl_mdp::{policy_evaluation, q_values, solve, EvalMethod, Policy, Transitions, ViOptions};
use proptest::prelude::*;

/// A random MDP: `ns` states, `na` actions, rows with `k` successors (weights from the strategy).
fn mdp() -> impl Strategy<Value = (Transitions, Vec<f64>, f64)> {
    (1usize..8, 1usize..4, 1usize..4, 0.0f64..0.99).prop_flat_map(|(ns, na, k, gamma)| {
        let rows = proptest::collection::vec(proptest::collection::vec((0..ns, 0.01f64..1.0), k), ns * na);
        let reward = proptest::collection::vec(-1.0f64..1.0, ns);
        (rows, reward).prop_map(move |(rows, reward)| {
            let rows: Vec<Vec<(usize, f64)>> = rows
                .into_iter()
                .map(|r| {
                    let z: f64 = r.iter().map(|e| e.1).sum();
                    r.into_iter().map(|(j, w)| (j, w / z)).collect()
                })
                .collect();
            (Transitions::from_rows(ns, na, rows).unwrap(), reward, gamma)
        })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// After value iteration stops with tolerance `tol`, the Bellman residual `|max_a Q(s,a) - V(s)|` is at most
    /// `tol / (1 - gamma)` (distance to the fixed point `tol * gamma / (1 - gamma)` plus one backup).
    #[test]
    fn bellman_residual_below_tolerance((t, r, gamma) in mdp(), tol_exp in 3i32..11) {
        let tol = 10f64.powi(-tol_exp);
        let sol = solve(&t, &r, gamma, ViOptions::with_tol(tol));
        prop_assert!(sol.stats.converged);
        let na = t.n_actions();
        let q = q_values(&t, &r, gamma, &sol.values);
        for s in 0..t.n_states() {
            let m = q[s * na..(s + 1) * na].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            prop_assert!((m - sol.values[s]).abs() <= tol / (1.0 - gamma) + 1e-12, "residual {}", (m - sol.values[s]).abs());
        }
    }

    /// The greedy policy's exact value equals V* (within the stated bound), and exact and iterative policy
    /// evaluation agree.
    #[test]
    fn greedy_policy_attains_optimal_value((t, r, gamma) in mdp()) {
        let sol = solve(&t, &r, gamma, ViOptions::with_tol(1e-12));
        let pi = Policy::Deterministic(sol.policy.clone());
        let exact = policy_evaluation(&t, &r, gamma, &pi, EvalMethod::Exact).unwrap();
        let iter = policy_evaluation(&t, &r, gamma, &pi, EvalMethod::Iterative(ViOptions::with_tol(1e-12))).unwrap();
        let bound = 1e-12 / (1.0 - gamma) * 10.0 + 1e-9;
        for s in 0..t.n_states() {
            prop_assert!((exact[s] - sol.values[s]).abs() <= bound, "{} vs {}", exact[s], sol.values[s]);
            prop_assert!((exact[s] - iter[s]).abs() <= bound);
        }
    }

    /// Warm starts reach the same fixed point as a cold start.
    #[test]
    fn warm_start_is_harmless((t, r, gamma) in mdp(), start in proptest::collection::vec(-5.0f64..5.0, 8)) {
        let cold = solve(&t, &r, gamma, ViOptions::with_tol(1e-11)).values;
        let mut v: Vec<f64> = start.iter().cycle().take(t.n_states()).cloned().collect();
        edirl_mdp::value_iteration(&t, &r, gamma, ViOptions::with_tol(1e-11), &mut v);
        for (a, b) in v.iter().zip(&cold) {
            prop_assert!((a - b).abs() <= 2e-11 / (1.0 - gamma) * 10.0);
        }
    }
}
