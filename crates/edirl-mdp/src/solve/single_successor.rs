//! Exact policy values on transition functions whose rows each have a single successor (mazes without slip), in
//! O(S), and the warm start for value iteration they give.
//!
//! Under a deterministic policy every state has one successor, so the states form a functional graph: each path
//! ends in a cycle (an absorbing goal is a cycle of length one). `V(s) = r(s) + gamma p_s V(next(s))` is solved
//! exactly by walking a path until it meets a solved state or closes a cycle, solving the cycle in closed form and
//! unwinding the path. No iteration, no tolerance.
//!
//! Why: the values of *any* policy are a lower bound of `V*` and a sub-solution (`V^pi = T^pi V^pi <= T V^pi`), so
//! Gauss-Seidel value iteration started there only raises values, and while the policy stays optimal the first
//! sweep changes nothing and value iteration stops. Between two MCMC proposals the optimal policy of a maze
//! rarely changes, so BIRL's inner solve drops from the ~10+ sweeps of a cold start to about one.

use crate::transitions::Transitions;

/// Scratch space and the last greedy policy of [`SingleSuccessorStart`]; reusable across calls and rewards.
#[derive(Debug, Clone, Default)]
pub struct SingleSuccessorStart {
    /// The greedy action per state of the last values given to [`Self::remember_greedy`]; empty before.
    policy: Vec<usize>,
    mark: Vec<u8>,
    path: Vec<usize>,
}

impl SingleSuccessorStart {
    /// Whether `t` has exactly one successor per row (then [`Self::start`] applies). O(1).
    pub fn suits(t: &Transitions) -> bool {
        matches!(t, Transitions::Sparse { cols, n_states, n_actions, .. } if cols.len() == n_states * n_actions)
    }

    /// Whether a policy has been remembered.
    pub fn has_policy(&self) -> bool {
        !self.policy.is_empty()
    }

    /// The remembered policy (an action per state; empty before [`Self::remember_greedy`]; at states outside
    /// the sets given there, 0 or an older greedy action).
    pub fn policy(&self) -> &[usize] {
        &self.policy
    }

    /// Remember the greedy policy of `v` on `t` at the states of `states` (the action with the largest
    /// `T(s, a) . V`, ties to the lowest); other states keep the action remembered before (0 at first). Does
    /// nothing unless `t` [suits](Self::suits). Cost O(|states| A).
    pub fn remember_greedy(&mut self, t: &Transitions, v: &[f64], states: &[usize]) {
        let Transitions::Sparse { cols, probs, n_states, n_actions, .. } = t else { return };
        if !Self::suits(t) {
            return;
        }
        let na = *n_actions;
        self.policy.resize(*n_states, 0);
        for &s in states {
            // One entry per row, so row `s * A + a` is entry `s * A + a`.
            let row = s * na..(s + 1) * na;
            let (mut best, mut arg) = (f64::NEG_INFINITY, 0);
            for (a, (&j, &p)) in cols[row.clone()].iter().zip(&probs[row]).enumerate() {
                let x = p * v[j as usize];
                if x > best {
                    (best, arg) = (x, a);
                }
            }
            self.policy[s] = arg;
        }
    }

    /// Take `other`'s remembered policy (reusing this one's memory).
    pub fn copy_policy_from(&mut self, other: &SingleSuccessorStart) {
        self.policy.clone_from(&other.policy);
    }

    /// Forget the remembered policy (the next [`Self::start`] declines).
    pub fn clear(&mut self) {
        self.policy.clear();
    }

    /// Write into `v`, at the states of `states` (a set closed under `t`: every successor of one of them is one
    /// of them; all states are), the exact values of the remembered policy for `reward` on `t`: a lower bound of
    /// `V*` from which value iteration only rises. Other states are left alone. Returns false when it does not
    /// apply: no policy remembered, `t` without single successors or of another size, or `gamma >= 1` (then `v`
    /// is left alone), or a cycle with `gamma p = 1` (then `v` may be partly written: start it otherwise).
    pub fn start(&mut self, t: &Transitions, reward: &[f64], gamma: f64, v: &mut [f64], states: &[usize]) -> bool {
        let ns = t.n_states();
        if !(Self::suits(t) && self.policy.len() == ns && reward.len() == ns && v.len() == ns && gamma < 1.0) {
            return false;
        }
        let Transitions::Sparse { cols, probs, n_actions, .. } = t else { return false };
        let na = *n_actions;
        // One entry per row, so row `s * A + a` is entry `s * A + a`.
        let step = |s: usize, policy: &[usize]| {
            let k = s * na + policy[s];
            (cols[k] as usize, gamma * probs[k])
        };
        const NEW: u8 = 0;
        const ON_PATH: u8 = 1;
        const DONE: u8 = 2;
        self.mark.clear();
        self.mark.resize(ns, NEW);
        for &s0 in states {
            if self.mark[s0] == DONE {
                continue;
            }
            self.path.clear();
            let mut s = s0;
            while self.mark[s] == NEW {
                self.mark[s] = ON_PATH;
                self.path.push(s);
                s = step(s, &self.policy).0;
            }
            if self.mark[s] == ON_PATH {
                // The path closed a cycle at `s`: with w_i = gamma p along it,
                // V(c_0) = sum_i (w_0 ... w_{i-1}) r(c_i) / (1 - w_0 ... w_{L-1}).
                let k = self.path.iter().rposition(|&x| x == s).expect("s is on the path");
                let (mut num, mut prod) = (0.0, 1.0);
                for &c in &self.path[k..] {
                    num += prod * reward[c];
                    prod *= step(c, &self.policy).1;
                }
                // gamma p may reach 1 within the row-sum tolerance at gamma ~ 1: no finite policy value then.
                if prod.is_nan() || prod >= 1.0 {
                    return false;
                }
                v[s] = num / (1.0 - prod);
                self.mark[s] = DONE;
                // The rest of the cycle, backwards from its last state (whose successor is `s`).
                for i in (k + 1..self.path.len()).rev() {
                    let c = self.path[i];
                    let (n, w) = step(c, &self.policy);
                    v[c] = reward[c] + w * v[n];
                    self.mark[c] = DONE;
                }
                self.path.truncate(k);
            }
            // Unwind the path into the solved state it reached.
            while let Some(c) = self.path.pop() {
                let (n, w) = step(c, &self.policy);
                v[c] = reward[c] + w * v[n];
                self.mark[c] = DONE;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{policy_evaluation, value_iteration, EvalMethod, Policy, ViOptions};
    use rand::{Rng, SeedableRng};

    fn random_single_successor(rng: &mut rand_chacha::ChaCha8Rng, ns: usize, na: usize) -> Transitions {
        let next: Vec<usize> = (0..ns * na).map(|_| rng.random_range(0..ns)).collect();
        Transitions::deterministic(ns, na, &next).unwrap()
    }

    #[test]
    fn cycle_and_path_by_hand() {
        // Action 0: 0 -> 1 -> 2 -> 1 (a 2-cycle), 3 -> 3 (absorbing). gamma = 0.5, r = (1, 2, 4, 3).
        // Cycle: V1 = (2 + 0.5 * 4) / (1 - 0.25) = 16/3, V2 = 4 + 0.5 V1 = 20/3; V0 = 1 + 0.5 V1 = 11/3;
        // V3 = 3 / (1 - 0.5) = 6.
        let t = Transitions::deterministic(4, 2, &[1, 0, 2, 0, 1, 0, 3, 0]).unwrap();
        let mut w = SingleSuccessorStart::default();
        let r = [1.0, 2.0, 4.0, 3.0];
        let mut v = vec![f64::NAN; 4];
        let all = [0, 1, 2, 3];
        assert!(!w.start(&t, &r, 0.5, &mut v, &all), "no policy remembered yet");
        w.policy = vec![0; 4];
        assert!(w.start(&t, &r, 0.5, &mut v, &all));
        let want = [11.0 / 3.0, 16.0 / 3.0, 20.0 / 3.0, 6.0];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-12, "{v:?}");
        }
    }

    #[test]
    fn matches_iterative_policy_evaluation_and_is_a_lower_bound() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..50 {
            let (ns, na) = (rng.random_range(1..30), rng.random_range(1..5));
            let t = random_single_successor(&mut rng, ns, na);
            let r: Vec<f64> = (0..ns).map(|_| rng.random_range(-1.0..1.0)).collect();
            let gamma = 0.9;
            let pol: Vec<usize> = (0..ns).map(|_| rng.random_range(0..na)).collect();
            let mut w = SingleSuccessorStart { policy: pol.clone(), ..Default::default() };
            let mut v = vec![0.0; ns];
            let all: Vec<usize> = (0..ns).collect();
            assert!(w.start(&t, &r, gamma, &mut v, &all));
            let exact = policy_evaluation(&t, &r, gamma, &Policy::Deterministic(pol), EvalMethod::Exact).unwrap();
            for (a, b) in v.iter().zip(&exact) {
                assert!((a - b).abs() < 1e-10, "{a} vs {b}");
            }
            let mut star = vec![0.0; ns];
            value_iteration(&t, &r, gamma, ViOptions::with_tol(1e-13), &mut star);
            assert!(v.iter().zip(&star).all(|(a, b)| *a <= b + 1e-9), "a policy's values bound V* from below");
            // Value iteration from there reaches the same fixed point; from the greedy policy of V* in one sweep.
            let mut from = v.clone();
            value_iteration(&t, &r, gamma, ViOptions::with_tol(1e-12), &mut from);
            assert!(from.iter().zip(&star).all(|(a, b)| (a - b).abs() < 1e-9));
            w.remember_greedy(&t, &star, &all);
            assert!(w.start(&t, &r, gamma, &mut v, &all));
            let st = value_iteration(&t, &r, gamma, ViOptions::with_tol(1e-9), &mut v);
            assert_eq!(st.sweeps, 1, "the optimal policy's values are V*");
        }
    }

    #[test]
    fn on_a_closed_set_only() {
        // 0 -> 1 -> 1 (absorbing); 2 -> 0 lies outside the closed set {0, 1} and is left alone.
        let t = Transitions::deterministic(3, 1, &[1, 1, 0]).unwrap();
        let mut w = SingleSuccessorStart::default();
        w.remember_greedy(&t, &[0.0, 0.0, 0.0], &[0, 1]);
        let mut v = vec![-9.0; 3];
        assert!(w.start(&t, &[1.0, 2.0, 5.0], 0.5, &mut v, &[0, 1]));
        assert_eq!(v, [3.0, 4.0, -9.0]);
    }

    #[test]
    fn declines_where_it_does_not_apply() {
        let t = Transitions::deterministic(2, 1, &[1, 0]).unwrap();
        let mut w = SingleSuccessorStart { policy: vec![0, 0], ..Default::default() };
        let mut v = vec![7.0; 2];
        let all = [0, 1];
        assert!(!w.start(&t, &[0.0, 1.0], 1.0, &mut v, &all), "gamma = 1");
        let stochastic = Transitions::from_rows(2, 1, vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 1.0)]]).unwrap();
        assert!(!w.start(&stochastic, &[0.0, 1.0], 0.9, &mut v, &all), "two successors in a row");
        w.policy = vec![0];
        assert!(!w.start(&t, &[0.0, 1.0], 0.9, &mut v, &all), "a policy of another size");
        assert_eq!(v, [7.0, 7.0]);
    }
}
