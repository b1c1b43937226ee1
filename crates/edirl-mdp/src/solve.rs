//! Dynamic-programming solvers for state-only rewards: `Q(s, a) = r(s) + gamma * sum_s' T(s'|s,a) V(s')`.

use crate::error::MdpError;
use crate::transitions::Transitions;

/// Stopping rule for value iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViOptions {
    /// Stop once a full sweep changes no value by more than `tol` (sup norm). The distance to the fixed point is
    /// then at most `tol * gamma / (1 - gamma)`.
    pub tol: f64,
    /// Give up after this many sweeps (reported as `converged = false`).
    pub max_sweeps: usize,
}

impl Default for ViOptions {
    fn default() -> Self {
        ViOptions { tol: 1e-8, max_sweeps: 100_000 }
    }
}

impl ViOptions {
    pub fn with_tol(tol: f64) -> Self {
        ViOptions { tol, ..Default::default() }
    }
}

/// What one run of value iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViStats {
    pub sweeps: usize,
    /// The sup-norm change of the last sweep.
    pub last_change: f64,
    pub converged: bool,
}

/// Value iteration for `V*`, in place and warm-started from the values in `v`.
///
/// Two standard accelerations, neither of which changes the fixed point:
/// * Gauss-Seidel updates, in alternating order (forward, then backward): a new value is used at once by the
///   states after it, so values propagate along paths in both directions within two sweeps.
/// * Self-loop elimination: with `p = T(s|s,a)` and `c_a = sum_{s' != s} T(s'|s,a) V(s')`, the update is
///   `V(s) = max_a (r(s) + gamma c_a) / (1 - gamma p)`, the exact solution in `V(s)` of its own Bellman equation
///   given the other states (at the fixed point, `V*(s) = max_a` of these terms). Absorbing states such as goals
///   are then exact after one visit instead of converging at rate `gamma`.
///
/// Each update is a `gamma`-contraction in the sup norm (its weights on other states sum to
/// `gamma (1 - p) / (1 - gamma p) <= gamma`), so the stopping rule's bound holds. Cost per sweep: O(nnz(T)).
pub fn value_iteration(t: &Transitions, reward: &[f64], gamma: f64, opts: ViOptions, v: &mut [f64]) -> ViStats {
    let ns = t.n_states();
    let na = t.n_actions();
    assert_eq!(reward.len(), ns, "reward length");
    assert_eq!(v.len(), ns, "value length");
    let mut stats = ViStats { sweeps: 0, last_change: f64::INFINITY, converged: false };
    while stats.sweeps < opts.max_sweeps {
        let backward = stats.sweeps % 2 == 1;
        let change = match t {
            Transitions::Dense { probs, by_next, .. } => match na {
                1 => sweep_dense_t::<1>(by_next, ns, reward, gamma, v, backward),
                2 => sweep_dense_t::<2>(by_next, ns, reward, gamma, v, backward),
                3 => sweep_dense_t::<3>(by_next, ns, reward, gamma, v, backward),
                4 => sweep_dense_t::<4>(by_next, ns, reward, gamma, v, backward),
                5 => sweep_dense_t::<5>(by_next, ns, reward, gamma, v, backward),
                6 => sweep_dense_t::<6>(by_next, ns, reward, gamma, v, backward),
                7 => sweep_dense_t::<7>(by_next, ns, reward, gamma, v, backward),
                8 => sweep_dense_t::<8>(by_next, ns, reward, gamma, v, backward),
                _ => sweep_dense(probs, ns, na, reward, gamma, v, backward),
            },
            Transitions::Sparse { row_ptr, cols, probs, .. } => {
                sweep_sparse(row_ptr, cols, probs, ns, na, reward, gamma, v, backward)
            }
        };
        stats.sweeps += 1;
        stats.last_change = change;
        if change.is_nan() {
            break;
        }
        if change < opts.tol {
            stats.converged = true;
            break;
        }
    }
    stats
}

/// Value iteration from `V = 0`; returns the values and the statistics.
pub fn value_iteration_counted(t: &Transitions, reward: &[f64], gamma: f64, opts: ViOptions) -> (Vec<f64>, ViStats) {
    let mut v = vec![0.0; t.n_states()];
    let st = value_iteration(t, reward, gamma, opts, &mut v);
    (v, st)
}

/// The state order of a sweep.
#[inline]
fn order(ns: usize, backward: bool) -> impl Iterator<Item = usize> {
    (0..ns).map(move |i| if backward { ns - 1 - i } else { i })
}

/// Dense sweep, dispatched at run time to an AVX2 build of the same code where the CPU has it. Rust never
/// contracts `a * b + c` into a fused multiply-add on its own, so both builds compute identical results; the
/// wider vectors only speed up the row dot products (measured ~2x on the 40-state benchmark).
fn sweep_dense(probs: &[f64], ns: usize, na: usize, reward: &[f64], gamma: f64, v: &mut [f64], backward: bool) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { sweep_dense_avx2(probs, ns, na, reward, gamma, v, backward) };
        }
    }
    sweep_dense_impl(probs, ns, na, reward, gamma, v, backward)
}

/// Dense sweep for a compile-time number of actions `A`, over the successor-major copy: for each state, one
/// pass over its successors accumulates all `A` backups at once (`A` lanes, no horizontal sums). Same
/// AVX2 dispatch as [`sweep_dense`].
fn sweep_dense_t<const A: usize>(
    by_next: &[f64],
    ns: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { sweep_dense_t_avx2::<A>(by_next, ns, reward, gamma, v, backward) };
        }
    }
    sweep_dense_t_impl::<A>(by_next, ns, reward, gamma, v, backward)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sweep_dense_t_avx2<const A: usize>(
    by_next: &[f64],
    ns: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
    sweep_dense_t_impl::<A>(by_next, ns, reward, gamma, v, backward)
}

#[inline(always)]
fn sweep_dense_t_impl<const A: usize>(
    by_next: &[f64],
    ns: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
    let mut change = 0.0f64;
    for s in order(ns, backward) {
        let block = &by_next[s * ns * A..(s + 1) * ns * A];
        // Four interleaved accumulator sets: the sweep is bound by the latency of the dependent additions
        // (measured ~15% faster than two).
        let mut q0 = [0.0f64; A];
        let mut q1 = [0.0f64; A];
        let mut q2 = [0.0f64; A];
        let mut q3 = [0.0f64; A];
        let mut quads = block.chunks_exact(4 * A);
        let mut j = 0;
        for pj in quads.by_ref() {
            let (v0, v1, v2, v3) = (v[j], v[j + 1], v[j + 2], v[j + 3]);
            for a in 0..A {
                q0[a] += pj[a] * v0;
                q1[a] += pj[A + a] * v1;
                q2[a] += pj[2 * A + a] * v2;
                q3[a] += pj[3 * A + a] * v3;
            }
            j += 4;
        }
        for (i, pj) in quads.remainder().chunks_exact(A).enumerate() {
            let vj = v[j + i];
            for a in 0..A {
                q0[a] += pj[a] * vj;
            }
        }
        let self_p = &block[s * A..(s + 1) * A];
        let mut best = f64::NEG_INFINITY;
        for a in 0..A {
            let c = ((q0[a] + q1[a]) + (q2[a] + q3[a])) - self_p[a] * v[s];
            best = best.max((reward[s] + gamma * c) / (1.0 - gamma * self_p[a]));
        }
        change = change.max((best - v[s]).abs());
        v[s] = best;
    }
    change
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sweep_dense_avx2(
    probs: &[f64],
    ns: usize,
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
    sweep_dense_impl(probs, ns, na, reward, gamma, v, backward)
}

#[inline(always)]
fn sweep_dense_impl(
    probs: &[f64],
    ns: usize,
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
    let mut change = 0.0f64;
    for s in order(ns, backward) {
        let base = s * na * ns;
        let mut best = f64::NEG_INFINITY;
        for a in 0..na {
            let row = &probs[base + a * ns..base + (a + 1) * ns];
            let p_self = row[s];
            let c = crate::transitions::dense_dot(row, v) - p_self * v[s];
            best = best.max((reward[s] + gamma * c) / (1.0 - gamma * p_self));
        }
        change = change.max((best - v[s]).abs());
        v[s] = best;
    }
    change
}

#[allow(clippy::too_many_arguments)]
#[inline]
fn sweep_sparse(
    row_ptr: &[u32],
    cols: &[u32],
    probs: &[f64],
    ns: usize,
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
    let mut change = 0.0f64;
    for s in order(ns, backward) {
        let mut best = f64::NEG_INFINITY;
        let rs = reward[s];
        for r in s * na..(s + 1) * na {
            let (lo, hi) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
            let mut c = 0.0;
            let mut p_self = 0.0;
            for k in lo..hi {
                let j = cols[k] as usize;
                if j == s {
                    p_self += probs[k];
                } else {
                    c += probs[k] * v[j];
                }
            }
            // Most rows have no self-loop: skip the division there.
            let q = rs + gamma * c;
            best = best.max(if p_self == 0.0 { q } else { q / (1.0 - gamma * p_self) });
        }
        change = change.max((best - v[s]).abs());
        v[s] = best;
    }
    change
}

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
                    for (j, p) in t.row(s, a).entries() {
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

/// Exact `V*` by policy iteration, warm-started from the previous policy: the solver for MCMC over rewards on
/// dense transition functions.
///
/// Successive rewards in a Markov chain differ little, so the previous optimal policy is usually still optimal:
/// then one exact evaluation `V = (I - gamma P_pi)^{-1} r` (a solve with the cached LU factors, `O(S^2)`) and one
/// improvement check (`O(S^2 A)`, the cost of one value-iteration sweep) finish the job, where value iteration
/// needs tens of sweeps to reach a tight tolerance. When the policy changes, the factors are recomputed
/// (`O(S^3)`). The result is exact up to rounding. Improvement switches an action only when it beats the
/// current one by more than [`TIE_TOLERANCE`] (relative), so the iteration cannot cycle on ties.
/// Cloning is cheap (the factors are shared), so a proposal can start from the current state's solver.
#[derive(Debug, Clone, Default)]
pub struct PolicySolver {
    policy: Vec<usize>,
    lu: Option<std::sync::Arc<nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>>>,
}

/// Largest state count for which [`PolicySolver::suits`] recommends policy iteration (dense LU, `O(S^3)`).
pub const POLICY_SOLVER_MAX_STATES: usize = 400;

impl PolicySolver {
    /// Whether policy iteration is the better solver for `t` in a sequence of nearby rewards: stochastic
    /// transitions and at most [`POLICY_SOLVER_MAX_STATES`] states. Deterministic ones (mazes) converge in a
    /// few value-iteration sweeps from a lower bound.
    pub fn suits(t: &Transitions) -> bool {
        t.n_states() <= POLICY_SOLVER_MAX_STATES && !t.is_deterministic()
    }

    /// The current policy (empty before the first solve).
    pub fn policy(&self) -> &[usize] {
        &self.policy
    }

    /// Solve `V*` for `reward` into `v`; returns the number of policy evaluations. `v` on entry is only used to
    /// pick the first policy when there is none yet. Falls back on value iteration (from the last evaluation) if
    /// a system is singular or after `max_iters` evaluations.
    pub fn solve(&mut self, t: &Transitions, reward: &[f64], gamma: f64, v: &mut [f64], max_iters: usize) -> usize {
        let (ns, na) = (t.n_states(), t.n_actions());
        if self.policy.len() != ns {
            self.policy = greedy_policy(&q_values(t, reward, gamma, v), na);
            self.lu = None;
        }
        let mut iters = 0;
        let mut q = vec![0.0; ns * na];
        loop {
            if iters >= max_iters {
                value_iteration(t, reward, gamma, ViOptions::with_tol(1e-12), v);
                return iters;
            }
            if self.lu.is_none() {
                let mut m = nalgebra::DMatrix::<f64>::identity(ns, ns);
                for s in 0..ns {
                    for (j, p) in t.row(s, self.policy[s]).entries() {
                        m[(s, j)] -= gamma * p;
                    }
                }
                self.lu = Some(std::sync::Arc::new(m.lu()));
            }
            let b = nalgebra::DVector::from_column_slice(reward);
            match self.lu.as_ref().expect("factorised").solve(&b) {
                Some(x) => v.copy_from_slice(x.as_slice()),
                None => {
                    value_iteration(t, reward, gamma, ViOptions::with_tol(1e-12), v);
                    return iters;
                }
            }
            iters += 1;
            for s in 0..ns {
                for a in 0..na {
                    q[s * na + a] = reward[s] + gamma * t.expect(s, a, v);
                }
            }
            let mut changed = false;
            for s in 0..ns {
                let row = &q[s * na..(s + 1) * na];
                let cur = row[self.policy[s]];
                let (best_a, best) =
                    row.iter()
                        .enumerate()
                        .fold((self.policy[s], cur), |acc, (a, &x)| if x > acc.1 { (a, x) } else { acc });
                if best > cur + TIE_TOLERANCE * (1.0 + cur.abs()) {
                    self.policy[s] = best_a;
                    changed = true;
                }
            }
            if !changed {
                return iters;
            }
            self.lu = None;
        }
    }
}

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
    fn two_state() -> Transitions {
        Transitions::deterministic(2, 2, &[0, 1, 1, 0]).unwrap()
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

    #[test]
    fn self_loops_and_alternating_order_keep_the_fixed_point() {
        // Random dense and sparse MDPs: the result satisfies the Bellman equation (plain Jacobi backup).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for trial in 0..20 {
            let (ns, na) = (2 + trial % 7, 1 + trial % 3);
            let rows: Vec<Vec<(usize, f64)>> = (0..ns * na)
                .map(|_| {
                    let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>().powi(4)).collect();
                    let z: f64 = w.iter().sum();
                    w.iter().enumerate().map(|(j, x)| (j, x / z)).collect()
                })
                .collect();
            let r: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
            for t in [
                Transitions::sparse(ns, na, rows.clone()).unwrap(),
                Transitions::from_rows(ns, na, rows.clone()).unwrap(),
            ] {
                let sol = solve(&t, &r, 0.95, ViOptions::with_tol(1e-12));
                let q = q_values(&t, &r, 0.95, &sol.values);
                for s in 0..ns {
                    let m = q[s * na..(s + 1) * na].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    assert!((m - sol.values[s]).abs() < 1e-9, "Bellman residual {}", (m - sol.values[s]).abs());
                }
            }
        }
    }

    #[test]
    fn policy_solver_matches_value_iteration_and_reuses_its_policy() {
        let t =
            Transitions::sparse(2, 2, vec![vec![(0, 0.5), (1, 0.5)], vec![(1, 1.0)], vec![(0, 1.0)], vec![(1, 1.0)]])
                .unwrap();
        let mut ps = PolicySolver::default();
        let mut v = vec![0.0; 2];
        ps.solve(&t, &[0.0, 1.0], 0.9, &mut v, 100);
        let want = solve(&t, &[0.0, 1.0], 0.9, ViOptions::with_tol(1e-13)).values;
        for (a, b) in v.iter().zip(&want) {
            assert!((a - b).abs() < 1e-10, "{a} vs {b}");
        }
        // A small change of reward keeps the policy: one evaluation.
        assert_eq!(ps.solve(&t, &[0.05, 1.1], 0.9, &mut v, 100), 1);
        // A large one changes it (stay in 0 once it pays): still exact.
        ps.solve(&t, &[5.0, 0.0], 0.9, &mut v, 100);
        let want = solve(&t, &[5.0, 0.0], 0.9, ViOptions::with_tol(1e-13)).values;
        assert!((v[0] - want[0]).abs() < 1e-9 && (v[1] - want[1]).abs() < 1e-9);
    }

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

    #[test]
    fn warm_start_reaches_same_fixed_point() {
        let t = two_state();
        let mut v = vec![10.0, -3.0];
        let st = value_iteration(&t, &[0.0, 1.0], 0.5, ViOptions::with_tol(1e-12), &mut v);
        assert!(st.converged);
        assert!((v[0] - 1.0).abs() < 1e-10 && (v[1] - 2.0).abs() < 1e-10);
        // Starting at the fixed point takes one sweep.
        let st = value_iteration(&t, &[0.0, 1.0], 0.5, ViOptions::with_tol(1e-9), &mut v);
        assert_eq!(st.sweeps, 1);
    }

    #[test]
    fn max_sweeps_reports_non_convergence() {
        // A 2-cycle without self-loops converges at rate gamma^2 per sweep.
        let t = Transitions::deterministic(2, 1, &[1, 0]).unwrap();
        let mut v = vec![0.0; 2];
        let st = value_iteration(&t, &[0.0, 1.0], 0.99, ViOptions { tol: 1e-12, max_sweeps: 3 }, &mut v);
        assert!(!st.converged);
        assert_eq!(st.sweeps, 3);
    }
}
