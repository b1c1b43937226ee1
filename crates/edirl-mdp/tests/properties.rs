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

/// A dense random MDP: `ns` states, `na` actions (up to 10, past the kernels' compile-time action counts), rows
/// of random concentration (weights `u^k`, k up to 8, so some rows put nearly all mass on a few successors).
fn dense_mdp() -> impl Strategy<Value = (Transitions, Vec<f64>, f64)> {
    (2usize..30, 1usize..11, 0.3f64..0.97).prop_flat_map(|(ns, na, gamma)| {
        let rows = proptest::collection::vec((proptest::collection::vec(0.0f64..1.0, ns), 1i32..9), ns * na);
        let reward = proptest::collection::vec(-1.0f64..1.0, ns);
        (rows, reward).prop_map(move |(rows, reward)| {
            let mut probs = Vec::with_capacity(ns * na * ns);
            for (w, k) in rows {
                let w: Vec<f64> = w.iter().map(|u| u.powi(k) + 1e-3).collect();
                let z: f64 = w.iter().sum();
                probs.extend(w.iter().map(|x| x / z));
            }
            (Transitions::dense(ns, na, probs).unwrap(), reward, gamma)
        })
    })
}

/// Exact `V*`: value iteration to 1e-13, its greedy policy improved by exact policy iteration.
fn exact_optimal(t: &Transitions, r: &[f64], gamma: f64) -> Vec<f64> {
    let mut pi = solve(t, r, gamma, ViOptions::with_tol(1e-13)).policy;
    loop {
        let v = policy_evaluation(t, r, gamma, &Policy::Deterministic(pi.clone()), EvalMethod::Exact).unwrap();
        let q = q_values(t, r, gamma, &v);
        let next = edirl_mdp::greedy_policy(&q, t.n_actions());
        let na = t.n_actions();
        // Switch only on a strict improvement beyond rounding (as policy iteration does).
        let improved: Vec<usize> = (0..t.n_states())
            .map(|s| if q[s * na + next[s]] > q[s * na + pi[s]] + 1e-12 { next[s] } else { pi[s] })
            .collect();
        if improved == pi {
            return v;
        }
        pi = improved;
    }
}

fn sup_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

/// The span rule's guarantee: the returned values are within `gamma / (1 - gamma) * tol` of `V*`, and a greedy
/// action for them is optimal up to `2 gamma` times that (so greedy policies differ from exact ones only where
/// two actions are that close: near-ties).
fn check_span_rule(t: &Transitions, r: &[f64], gamma: f64, tol: f64) -> Result<(), TestCaseError> {
    let exact = exact_optimal(t, r, gamma);
    let sol = solve(t, r, gamma, ViOptions::span(tol));
    prop_assert!(sol.stats.converged, "{:?}", sol.stats);
    prop_assert!(sol.stats.last_change < tol);
    let bound = gamma / (1.0 - gamma) * tol;
    let err = sup_dist(&sol.values, &exact);
    prop_assert!(err <= bound * (1.0 + 1e-9) + 1e-12, "error {err} above the bound {bound}");
    let na = t.n_actions();
    let q_exact = q_values(t, r, gamma, &exact);
    let want = edirl_mdp::greedy_policy(&q_exact, na);
    for s in 0..t.n_states() {
        let row = &q_exact[s * na..(s + 1) * na];
        let best = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let gap = best - row[sol.policy[s]];
        prop_assert!(
            gap <= 2.0 * gamma * bound + 1e-12,
            "state {s}: action {} loses {gap} (bound {bound})",
            sol.policy[s]
        );
        if sol.policy[s] != want[s] {
            // A disagreement is a near-tie: the exact Q-values of the two actions are within 2 gamma bound.
            prop_assert!((row[want[s]] - row[sol.policy[s]]).abs() <= 2.0 * gamma * bound + 1e-12);
        }
    }
    Ok(())
}

/// Random nearby rewards (a random walk), as inside a Markov chain.
fn reward_walk() -> impl Strategy<Value = (Vec<Vec<f64>>, u64)> {
    (proptest::collection::vec(proptest::collection::vec(-0.3f64..0.3, 30), 1..25), 0u64..1000)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn span_rule_meets_its_bound_sparse((t, r, gamma) in mdp(), tol_exp in 2i32..10) {
        check_span_rule(&t, &r, gamma, 10f64.powi(-tol_exp))?;
    }

    #[test]
    fn span_rule_meets_its_bound_dense((t, r, gamma) in dense_mdp(), tol_exp in 2i32..10) {
        check_span_rule(&t, &r, gamma, 10f64.powi(-tol_exp))?;
    }

    /// Warm-started from any values, the span rule reaches the same guarantee.
    #[test]
    fn span_rule_warm_start((t, r, gamma) in dense_mdp(), start in proptest::collection::vec(-5.0f64..5.0, 8)) {
        let exact = exact_optimal(&t, &r, gamma);
        let mut v: Vec<f64> = start.iter().cycle().take(t.n_states()).cloned().collect();
        let st = edirl_mdp::value_iteration(&t, &r, gamma, ViOptions::span(1e-9), &mut v);
        prop_assert!(st.converged);
        prop_assert!(sup_dist(&v, &exact) <= gamma / (1.0 - gamma) * 1e-9 + 1e-12);
    }

    /// The policy solver (Woodbury updates of a cached inverse, re-inverted past `max_rank` changed states) is
    /// exact along a sequence of nearby rewards, and a solver cloned mid-sequence agrees with the original.
    #[test]
    fn policy_solver_is_exact_along_a_reward_walk((t, r0, gamma) in dense_mdp(), (steps, seed) in reward_walk()) {
        let ns = t.n_states();
        let mut r = r0.clone();
        let mut ps = edirl_mdp::PolicySolver::default();
        let mut v = vec![0.0; ns];
        for (i, d) in steps.iter().enumerate() {
            for (s, x) in r.iter_mut().enumerate() {
                *x += d[(s + seed as usize) % d.len()] * if (s + i) % 3 == 0 { 1.0 } else { 0.0 };
            }
            let mut fork = ps.clone();
            ps.solve(&t, &r, gamma, &mut v, 100);
            let exact = exact_optimal(&t, &r, gamma);
            let scale = 1.0 + exact.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            prop_assert!(sup_dist(&v, &exact) <= 1e-10 * scale, "step {i}: error {}", sup_dist(&v, &exact));
            // The policy is optimal: exact evaluation of it gives the same values.
            let pe = policy_evaluation(&t, &r, gamma, &Policy::Deterministic(ps.policy().to_vec()), EvalMethod::Exact)
                .unwrap();
            prop_assert!(sup_dist(&v, &pe) <= 1e-10 * scale);
            // Products are T(s,a).V for the returned values.
            let na = t.n_actions();
            for s in 0..ns {
                for a in 0..na {
                    prop_assert!((ps.products()[s * na + a] - t.expect(s, a, &v)).abs() <= 1e-12 * scale);
                }
            }
            let mut w = vec![0.0; ns];
            fork.solve(&t, &r, gamma, &mut w, 100);
            prop_assert!(sup_dist(&v, &w) <= 1e-10 * scale);
            fork.adopt_closer_base(&ps);
            fork.solve(&t, &r, gamma, &mut w, 100);
            prop_assert!(sup_dist(&v, &w) <= 1e-10 * scale);
        }
    }
}

#[test]
fn nan_rewards_are_reported_by_both_rules() {
    let t = Transitions::dense(2, 2, vec![0.5, 0.5, 1.0, 0.0, 0.0, 1.0, 0.3, 0.7]).unwrap();
    for opts in [ViOptions::with_tol(1e-9), ViOptions::span(1e-9)] {
        let mut v = vec![0.0; 2];
        let st = edirl_mdp::value_iteration(&t, &[f64::NAN, 1.0], 0.9, opts, &mut v);
        assert!(!st.converged && st.last_change.is_nan(), "{opts:?}: {st:?}");
    }
    let t = Transitions::sparse(2, 1, vec![vec![(1, 1.0)], vec![(0, 0.5), (1, 0.5)]]).unwrap();
    for opts in [ViOptions::with_tol(1e-9), ViOptions::span(1e-9)] {
        let mut v = vec![0.0; 2];
        let st = edirl_mdp::value_iteration(&t, &[f64::NAN, 1.0], 0.9, opts, &mut v);
        assert!(!st.converged, "{opts:?}: {st:?}");
    }
}

#[test]
fn suited_rule_keeps_gauss_seidel_on_deterministic_mazes() {
    let det = Transitions::deterministic(3, 2, &[1, 2, 2, 0, 2, 2]).unwrap();
    assert_eq!(edirl_mdp::Stopping::suited(&det), edirl_mdp::Stopping::SupNormChange);
    let sto = Transitions::sparse(2, 1, vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 1.0)]]).unwrap();
    assert_eq!(edirl_mdp::Stopping::suited(&sto), edirl_mdp::Stopping::SpanBounds);
    assert_eq!(ViOptions::with_tol(1e-3).suited_to(&sto), ViOptions::span(1e-3));
}
