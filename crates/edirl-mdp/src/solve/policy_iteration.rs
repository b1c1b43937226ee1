//! Exact `V*` by policy iteration ([`PolicySolver`]), warm-started from the previous policy, with Woodbury
//! low-rank updates of a cached inverse: the solver for sequences of nearby rewards on stochastic transition
//! functions. Holds its linear algebra (the inverse, the Woodbury correction, small dense solves).

use super::q_policies::{greedy_policy, q_values, TIE_TOLERANCE};
use super::sweeps::all_products;
use super::value_iteration::{value_iteration, ViOptions};
use crate::transitions::Transitions;

/// Exact `V*` by policy iteration, warm-started from the previous policy: the solver for MCMC over rewards on
/// stochastic transition functions.
///
/// Successive rewards in a Markov chain differ little, so the previous optimal policy is usually optimal or
/// nearly so. Each policy evaluation `V = (I - gamma P_pi)^{-1} r` uses a cached inverse `A = M_0^{-1}`,
/// `M_0 = I - gamma P_{pi_0}`, of a *base* policy `pi_0`: when `pi` differs from `pi_0` in the `k` states `C`,
/// `M = M_0 - U D` with `U` the unit columns of `C` and `D` the `k` rows `gamma (P_pi - P_{pi_0})` there, and
/// the Woodbury identity gives
/// `V = A r + A U (I_k - D A U)^{-1} D A r`: one `O(S^2)` product `A r` (shared by all iterations of a solve)
/// plus `O(k^2 S + k^3)`, where refactorising costs `O(S^3)`. This is exact, not an approximation, and well
/// conditioned: `(I_k - D A U)^{-1} = I_k + D M^{-1} U` with `|D| <= 2 gamma` and `|M^{-1}| <= 1 / (1 - gamma)`
/// (infinity norms), so both it and its inverse are bounded by `(1 + gamma) / (1 - gamma)`. The base is
/// re-inverted from scratch (Gauss-Jordan, no pivoting needed: `M^T` is strictly diagonally dominant by
/// columns) when `k` exceeds [`PolicySolver::max_rank`], so rounding errors never accumulate over updates.
/// Each evaluation is followed by an improvement check (`O(S^2 A)`, the cost of one value-iteration sweep).
/// The result is exact up to rounding. Improvement switches an action only when it beats the current one by more
/// than [`TIE_TOLERANCE`] (relative), so the iteration cannot cycle on ties.
///
/// A solver belongs to one transition function and discount (the inverse is rebuilt if the discount changes).
/// Cloning is cheap (the inverse is shared), so a proposal can start from the current state's solver.
#[derive(Debug, Default)]
pub struct PolicySolver {
    policy: Vec<usize>,
    base: Option<std::sync::Arc<PolicyInverse>>,
    /// `P . V` at every state and action for the last returned values (`[s * A + a]`).
    products: Vec<f64>,
    /// The factorised Woodbury system of the last policy evaluated against `base` (see [`WoodburyFactor`]).
    factor: Option<std::sync::Arc<WoodburyFactor>>,
    scratch: Scratch,
}

/// The Woodbury system of one policy `pi` against one base inverse `A`, factorised: the rows
/// `X = gamma (P_pi - P_{pi_0})` of the `k` states `C` where `pi` differs from the base policy, and `P K = L U`
/// (partial pivoting) for `K = I - X A U`. Building it costs `O(k^2 S + k^3)` (the `k^2` dot products of `K`);
/// using it, `O(k S + k^2)`. A chain's proposals are screened with the current state's policies, and a warm-started
/// solve evaluates that same policy first, so one factor serves many evaluations. The arithmetic is that of
/// eliminating `K` and the right-hand side together, so values are bitwise those of building `K` every time.
#[derive(Debug, Default)]
struct WoodburyFactor {
    /// The base inverse it was built against, compared by address, and the policy. Weak, so a factor left behind
    /// by a rebuilt base does not keep that base's `S^2` inverse alive (the allocation it points to stays
    /// reserved while the `Weak` lives, so its address cannot be reused by a new base and match falsely).
    base: std::sync::Weak<PolicyInverse>,
    policy: Vec<usize>,
    changed: Vec<usize>,
    /// `k x S`, row-major.
    x: Vec<f64>,
    /// `L` (unit diagonal, multipliers below) and `U` of `P K`, row-major `k x k`.
    lu: Vec<f64>,
    /// At elimination step `c`, rows `c` and `perm[c]` were swapped.
    perm: Vec<usize>,
}

impl WoodburyFactor {
    fn matches(&self, base: &std::sync::Arc<PolicyInverse>, policy: &[usize]) -> bool {
        std::ptr::eq(self.base.as_ptr(), std::sync::Arc::as_ptr(base)) && self.policy == policy
    }
}

/// The inverse of `I - gamma P_pi` for one policy, column-major (`inv[c * S + j] = A[j][c]`).
#[derive(Debug)]
struct PolicyInverse {
    policy: Vec<usize>,
    gamma: f64,
    inv: Vec<f64>,
}

/// Inverses built by [`PolicySolver::solve_pooled`] for one transition function and discount, kept for later
/// solves of other rewards: a solve whose policy moves more than [`PolicySolver::max_rank`] states away from its
/// base takes the closest pooled inverse within that distance instead of inverting anew. Solving many rewards
/// whose optimal policies cluster (the samples of a posterior) then inverts once per cluster, not once per
/// reward. Values are exact either way; only the cost changes. Holds at most `capacity` inverses (the oldest
/// go first), `S^2` numbers each.
#[derive(Debug)]
pub struct InversePool {
    bases: std::collections::VecDeque<std::sync::Arc<PolicyInverse>>,
    capacity: usize,
}

impl InversePool {
    pub fn new(capacity: usize) -> Self {
        InversePool { bases: std::collections::VecDeque::new(), capacity }
    }

    /// The pooled inverse closest to `policy` (fewest differing states, the oldest on ties), if within `max`.
    fn closest(&self, policy: &[usize], gamma: f64, max: usize) -> Option<std::sync::Arc<PolicyInverse>> {
        let mut best: Option<(usize, &std::sync::Arc<PolicyInverse>)> = None;
        for b in &self.bases {
            if b.gamma != gamma || b.policy.len() != policy.len() {
                continue;
            }
            let d = b.policy.iter().zip(policy).filter(|(x, y)| x != y).count();
            if d <= max && best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, b));
            }
        }
        best.map(|(_, b)| b.clone())
    }

    fn push(&mut self, b: std::sync::Arc<PolicyInverse>) {
        if self.capacity == 0 {
            return;
        }
        if self.bases.len() == self.capacity {
            self.bases.pop_front();
        }
        self.bases.push_back(b);
    }

    /// Inverses held.
    pub fn len(&self) -> usize {
        self.bases.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bases.is_empty()
    }
}

/// Work space of [`PolicySolver::solve`] (not cloned).
#[derive(Debug, Default)]
struct Scratch {
    v0: Vec<f64>,
    changed: Vec<usize>,
    y: Vec<f64>,
    /// The factor of a variant solve (built against another transition function's inverse: never cached).
    variant_factor: WoodburyFactor,
}

impl Clone for PolicySolver {
    fn clone(&self) -> Self {
        PolicySolver {
            policy: self.policy.clone(),
            base: self.base.clone(),
            products: self.products.clone(),
            factor: self.factor.clone(),
            scratch: Scratch::default(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.policy.clone_from(&source.policy);
        self.base.clone_from(&source.base);
        self.products.clone_from(&source.products);
        self.factor.clone_from(&source.factor);
    }
}

/// Largest state count for which [`PolicySolver::suits`] recommends policy iteration (dense inverse, `O(S^3)`).
pub const POLICY_SOLVER_MAX_STATES: usize = 400;

impl PolicySolver {
    /// Whether policy iteration is the better solver for `t` in a sequence of nearby rewards: stochastic
    /// transitions and at most [`POLICY_SOLVER_MAX_STATES`] states. Deterministic ones (mazes) converge in a
    /// few value-iteration sweeps from a lower bound.
    pub fn suits(t: &Transitions) -> bool {
        t.n_states() <= POLICY_SOLVER_MAX_STATES && !t.is_deterministic()
    }

    /// The largest number of states in which the policy may differ from the base policy of the cached inverse
    /// before the inverse is rebuilt for the current policy: `max(4, S / 4)`. The update costs `O(k^2 S)` per
    /// evaluation, the rebuild `O(S^3)` once.
    pub fn max_rank(n_states: usize) -> usize {
        (n_states / 4).max(4)
    }

    /// Take `other`'s cached inverse if its base policy is closer to this solver's policy than this solver's own
    /// (same transition function and discount assumed), so that work done for a rejected proposal is not lost.
    /// Values stay exact either way; only the cost of later solves changes.
    pub fn adopt_closer_base(&mut self, other: &PolicySolver) {
        let (Some(theirs), ns) = (&other.base, self.policy.len()) else { return };
        if theirs.policy.len() != ns || self.base.as_ref().is_some_and(|b| std::sync::Arc::ptr_eq(b, theirs)) {
            return;
        }
        let dist = |b: &PolicyInverse| (0..ns).filter(|&s| b.policy[s] != self.policy[s]).count();
        let closer = match &self.base {
            Some(ours) if ours.policy.len() == ns && ours.gamma == theirs.gamma => dist(theirs) < dist(ours),
            _ => true,
        };
        if closer {
            self.base = Some(theirs.clone());
        }
    }

    /// The current policy (empty before the first solve).
    pub fn policy(&self) -> &[usize] {
        &self.policy
    }

    /// `sum_s' T(s'|s,a) V(s')` at every state and action (`[s * A + a]`) for the values of the last
    /// [`PolicySolver::solve`] (empty before the first solve or after a fallback on value iteration).
    pub fn products(&self) -> &[f64] {
        &self.products
    }

    /// Exact `V^pi` of the deterministic policy `policy` for `reward` into `v`, from the cached inverse and the
    /// Woodbury update for the states where `policy` differs from its base (rebuilt, for `policy`, past
    /// [`PolicySolver::max_rank`] of them): `O(S^2 + k^2 S)` instead of an `O(S^3)` factorisation. The policy
    /// becomes this solver's current one. Returns `false`, with `v` unspecified, if the system is singular or
    /// the result not finite (the caller then needs another method).
    pub fn evaluate(&mut self, t: &Transitions, reward: &[f64], gamma: f64, policy: &[usize], v: &mut [f64]) -> bool {
        let ns = t.n_states();
        assert_eq!(reward.len(), ns, "reward length");
        assert_eq!(v.len(), ns, "value length");
        assert_eq!(policy.len(), ns, "policy length");
        self.policy.clear();
        self.policy.extend_from_slice(policy);
        let mut sc = std::mem::take(&mut self.scratch);
        sc.v0.resize(ns, 0.0);
        sc.changed.clear();
        let stale = match &self.base {
            Some(b) => b.gamma != gamma || b.policy.len() != ns,
            None => true,
        };
        if !stale {
            let base = self.base.as_ref().expect("base");
            sc.changed.extend((0..ns).filter(|&s| self.policy[s] != base.policy[s]));
        }
        if stale || sc.changed.len() > Self::max_rank(ns) {
            match invert_policy_matrix(t, &self.policy, gamma) {
                Some(inv) => {
                    self.base = Some(std::sync::Arc::new(PolicyInverse { policy: self.policy.clone(), gamma, inv }))
                }
                None => {
                    self.base = None;
                    self.scratch = sc;
                    return false;
                }
            }
            sc.changed.clear();
        }
        let base = self.base.as_ref().expect("base");
        col_major_mat_vec(&base.inv, ns, reward, &mut sc.v0);
        v.copy_from_slice(&sc.v0);
        if !sc.changed.is_empty() {
            let f = cached_factor(&mut self.factor, t, gamma, base, &self.policy, &sc.changed);
            woodbury_correction(f, base, &sc.v0, &mut sc.y, v);
        }
        self.scratch = sc;
        // The products belong to the last `solve`'s values, not to these.
        self.products.clear();
        v.iter().all(|x| x.is_finite())
    }

    /// The discounted state occupancy `d = omega^T (I - gamma P_pi)^{-1}` of the current policy from the
    /// initial distribution `omega`, exactly, from the cached inverse: the transposed Woodbury update
    /// `d = omega^T A + z^T X A` with `K^T z = (omega^T A)_C`, `K = I - X A U` the same `k x k` matrix as in
    /// the evaluation, `C` the `k` states where the policy differs from the base's. `O(S^2 + k^2 S + k^3)`,
    /// where fixed-point iteration to a relative `1e-6` costs `O(S^2 log(1e-6) / log(gamma))` (~130 sweeps at
    /// gamma 0.9). `t` must be the transition function the last [`PolicySolver::solve`] (or `solve_pooled`, or
    /// [`PolicySolver::evaluate`]) used; `None` if there is no inverse for `gamma` (none built yet, or dropped
    /// by a variant solve) or the system is singular.
    pub fn occupancy(&self, t: &Transitions, gamma: f64, initial: &[f64]) -> Option<Vec<f64>> {
        let ns = t.n_states();
        assert_eq!(initial.len(), ns, "initial distribution length");
        let base = self.base.as_ref()?;
        if base.gamma != gamma || base.policy.len() != ns || self.policy.len() != ns {
            return None;
        }
        // a = omega^T A: entry c is omega . (column c of A), contiguous in the column-major inverse.
        let mut d: Vec<f64> =
            base.inv.chunks_exact(ns).map(|col| crate::transitions::dense_dot(initial, col)).collect();
        let changed: Vec<usize> = (0..ns).filter(|&s| self.policy[s] != base.policy[s]).collect();
        let k = changed.len();
        if k > 0 {
            // Rows x_i = gamma (P(.|c_i, pi(c_i)) - P(.|c_i, pi_0(c_i))), dense, as in the evaluation.
            let mut x = vec![0.0; k * ns];
            for (i, &c) in changed.iter().enumerate() {
                update_row(t, t, gamma, c, self.policy[c], base.policy[c], &mut x[i * ns..(i + 1) * ns]);
            }
            // K^T (row-major): K^T[j][i] = K[i][j] = delta_ij - x_i . (column c_j of A).
            let mut kt = vec![0.0; k * k];
            for i in 0..k {
                let xi = &x[i * ns..(i + 1) * ns];
                for (j, &c) in changed.iter().enumerate() {
                    let col = &base.inv[c * ns..(c + 1) * ns];
                    kt[j * k + i] = f64::from(u8::from(i == j)) - crate::transitions::dense_dot(xi, col);
                }
            }
            let mut z: Vec<f64> = changed.iter().map(|&c| d[c]).collect();
            let mut perm = Vec::with_capacity(k);
            if !(lu_factor(&mut kt, &mut perm, k) && lu_solve(&kt, &perm, &mut z, k)) {
                return None;
            }
            // w = X^T z, then d += w^T A.
            let mut w = vec![0.0; ns];
            for (i, &zi) in z.iter().enumerate() {
                for (o, &xv) in w.iter_mut().zip(&x[i * ns..(i + 1) * ns]) {
                    *o += zi * xv;
                }
            }
            for (o, col) in d.iter_mut().zip(base.inv.chunks_exact(ns)) {
                *o += crate::transitions::dense_dot(&w, col);
            }
        }
        d.iter().all(|x| x.is_finite()).then_some(d)
    }

    /// Solve `V*` for `reward` into `v`; returns the number of policy evaluations. `v` on entry is only used to
    /// pick the first policy when there is none yet. Falls back on value iteration (from the last evaluation) if
    /// an evaluation is not finite (a singular system, `gamma >= 1`, non-finite rewards) or after `max_iters`
    /// evaluations.
    pub fn solve(&mut self, t: &Transitions, reward: &[f64], gamma: f64, v: &mut [f64], max_iters: usize) -> usize {
        self.solve_inner(t, reward, gamma, v, max_iters, None, None)
    }

    /// [`PolicySolver::solve`] in `t`, a variant of the transition function `base_t` this solver's inverse was
    /// built for, differing from it only in the rows of the states `dirty` (every action's rows there may
    /// differ; all other rows must be equal). Those states join the low-rank update, so a solve in an
    /// environment one state away from the solver's costs a few `O(S^2)` evaluations instead of a new `O(S^3)`
    /// inverse. Afterwards the solver is for `t`: an inverse still built for `base_t` is dropped.
    #[allow(clippy::too_many_arguments)]
    pub fn solve_variant(
        &mut self,
        base_t: &Transitions,
        t: &Transitions,
        dirty: &[usize],
        reward: &[f64],
        gamma: f64,
        v: &mut [f64],
        max_iters: usize,
    ) -> usize {
        assert_eq!((base_t.n_states(), base_t.n_actions()), (t.n_states(), t.n_actions()), "variant shape");
        self.solve_inner(t, reward, gamma, v, max_iters, None, Some((base_t, dirty)))
    }

    /// [`PolicySolver::solve`], taking inverses from `pool` before building new ones and adding the ones it
    /// builds (`pool` must belong to `t` and `gamma`, as the solver does).
    pub fn solve_pooled(
        &mut self,
        t: &Transitions,
        reward: &[f64],
        gamma: f64,
        v: &mut [f64],
        max_iters: usize,
        pool: &mut InversePool,
    ) -> usize {
        self.solve_inner(t, reward, gamma, v, max_iters, Some(pool), None)
    }

    #[allow(clippy::too_many_arguments)]
    fn solve_inner(
        &mut self,
        t: &Transitions,
        reward: &[f64],
        gamma: f64,
        v: &mut [f64],
        max_iters: usize,
        mut pool: Option<&mut InversePool>,
        mut variant: Option<(&Transitions, &[usize])>,
    ) -> usize {
        let (ns, na) = (t.n_states(), t.n_actions());
        if self.policy.len() != ns || self.base.is_none() {
            // Nothing built for the variant's base: an ordinary solve.
            variant = None;
        }
        assert_eq!(reward.len(), ns, "reward length");
        assert_eq!(v.len(), ns, "value length");
        if self.policy.len() != ns {
            self.policy = greedy_policy(&q_values(t, reward, gamma, v), na);
            self.base = None;
        }
        let fallback = |v: &mut [f64], products: &mut Vec<f64>| {
            value_iteration(t, reward, gamma, ViOptions::with_tol(1e-12), v);
            products.clear();
        };
        let stale = |b: &Option<std::sync::Arc<PolicyInverse>>| match b {
            Some(b) => b.gamma != gamma || b.policy.len() != ns,
            None => true,
        };
        let mut iters = 0;
        let mut have_v0 = false;
        let mut sc = std::mem::take(&mut self.scratch);
        sc.v0.resize(ns, 0.0);
        self.products.resize(ns * na, 0.0);
        let result = loop {
            if iters >= max_iters {
                fallback(v, &mut self.products);
                break iters;
            }
            if !stale(&self.base) {
                let base = self.base.as_ref().expect("base");
                sc.changed.clear();
                match variant {
                    Some((_, dirty)) => {
                        sc.changed.extend((0..ns).filter(|&s| self.policy[s] != base.policy[s] || dirty.contains(&s)))
                    }
                    None => sc.changed.extend((0..ns).filter(|&s| self.policy[s] != base.policy[s])),
                }
            }
            if stale(&self.base) || sc.changed.len() > Self::max_rank(ns) {
                // A new base is built for (or taken from a pool of) `t` itself.
                variant = None;
                let pooled = pool.as_deref().and_then(|p| p.closest(&self.policy, gamma, Self::max_rank(ns)));
                sc.changed.clear();
                if let Some(b) = pooled {
                    sc.changed.extend((0..ns).filter(|&s| self.policy[s] != b.policy[s]));
                    self.base = Some(b);
                } else {
                    match invert_policy_matrix(t, &self.policy, gamma) {
                        Some(inv) => {
                            let b = std::sync::Arc::new(PolicyInverse { policy: self.policy.clone(), gamma, inv });
                            if let Some(p) = pool.as_deref_mut() {
                                p.push(b.clone());
                            }
                            self.base = Some(b);
                        }
                        None => {
                            self.base = None;
                            fallback(v, &mut self.products);
                            break iters;
                        }
                    }
                }
                have_v0 = false;
            }
            let base = self.base.as_ref().expect("base");
            if !have_v0 {
                col_major_mat_vec(&base.inv, ns, reward, &mut sc.v0);
                have_v0 = true;
            }
            v.copy_from_slice(&sc.v0);
            if !sc.changed.is_empty() {
                let f = match variant {
                    Some((base_t, _)) => {
                        let f = &mut sc.variant_factor;
                        f.build(t, base_t, gamma, base, &self.policy, &sc.changed).then_some(&*f)
                    }
                    None => cached_factor(&mut self.factor, t, gamma, base, &self.policy, &sc.changed),
                };
                woodbury_correction(f, base, &sc.v0, &mut sc.y, v);
            }
            if !v.iter().all(|x| x.is_finite()) {
                fallback(v, &mut self.products);
                break iters;
            }
            iters += 1;
            all_products(t, v, &mut self.products);
            let mut changed = false;
            for ((row, &rs), pi) in self.products.chunks_exact(na).zip(reward).zip(self.policy.iter_mut()) {
                let q = |a: usize| rs + gamma * row[a];
                let cur = q(*pi);
                let (mut best_a, mut best) = (*pi, cur);
                for a in 0..na {
                    let x = q(a);
                    if x > best {
                        (best_a, best) = (a, x);
                    }
                }
                if best > cur + TIE_TOLERANCE * (1.0 + cur.abs()) {
                    *pi = best_a;
                    changed = true;
                }
            }
            if !changed {
                break iters;
            }
        };
        self.scratch = sc;
        if variant.is_some() {
            // The inverse belongs to `base_t`, not to `t`.
            self.base = None;
            self.factor = None;
        }
        result
    }
}

/// `out = A x` for a column-major `n x n` matrix `a` (`a[c * n + j] = A[j][c]`).
fn col_major_mat_vec(a: &[f64], n: usize, x: &[f64], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { col_major_mat_vec_avx2(a, n, x, out) };
        }
    }
    col_major_mat_vec_impl(a, n, x, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn col_major_mat_vec_avx2(a: &[f64], n: usize, x: &[f64], out: &mut [f64]) {
    col_major_mat_vec_impl(a, n, x, out)
}

#[inline(always)]
fn col_major_mat_vec_impl(a: &[f64], n: usize, x: &[f64], out: &mut [f64]) {
    let out = &mut out[..n];
    out.iter_mut().for_each(|o| *o = 0.0);
    for (col, &xc) in a.chunks_exact(n).zip(x) {
        for (o, &p) in out.iter_mut().zip(col) {
            *o += p * xc;
        }
    }
}

/// The factor for `policy` against `base` in `t`: `slot`'s if it was built for them, else a new one kept in
/// `slot`. `None` (and `slot` emptied) if `K` is singular. A solver belongs to one transition function, so the
/// base's identity and the policy determine the factor.
fn cached_factor<'a>(
    slot: &'a mut Option<std::sync::Arc<WoodburyFactor>>,
    t: &Transitions,
    gamma: f64,
    base: &std::sync::Arc<PolicyInverse>,
    policy: &[usize],
    changed: &[usize],
) -> Option<&'a WoodburyFactor> {
    if slot.as_ref().is_some_and(|f| f.matches(base, policy)) {
        return slot.as_deref();
    }
    // Rebuild in place unless a clone of this solver still uses the old factor.
    if slot.as_mut().and_then(std::sync::Arc::get_mut).is_none() {
        *slot = Some(std::sync::Arc::new(WoodburyFactor::default()));
    }
    let f = std::sync::Arc::get_mut(slot.as_mut().expect("just set")).expect("unique");
    if f.build(t, t, gamma, base, policy, changed) {
        slot.as_deref()
    } else {
        *slot = None;
        None
    }
}

impl WoodburyFactor {
    /// Build the factor for `policy`, differing from `base`'s policy in the states `changed`, in `t` (`t_base`:
    /// the transition function `base` was built for). `false` if `K` is singular (a zero or NaN pivot).
    fn build(
        &mut self,
        t: &Transitions,
        t_base: &Transitions,
        gamma: f64,
        base: &std::sync::Arc<PolicyInverse>,
        policy: &[usize],
        changed: &[usize],
    ) -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { self.build_avx2(t, t_base, gamma, base, policy, changed) };
            }
        }
        self.build_impl(t, t_base, gamma, base, policy, changed)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn build_avx2(
        &mut self,
        t: &Transitions,
        t_base: &Transitions,
        gamma: f64,
        base: &std::sync::Arc<PolicyInverse>,
        policy: &[usize],
        changed: &[usize],
    ) -> bool {
        self.build_impl(t, t_base, gamma, base, policy, changed)
    }

    #[inline(always)]
    fn build_impl(
        &mut self,
        t: &Transitions,
        t_base: &Transitions,
        gamma: f64,
        base: &std::sync::Arc<PolicyInverse>,
        policy: &[usize],
        changed: &[usize],
    ) -> bool {
        let ns = t.n_states();
        let k = changed.len();
        self.base = std::sync::Weak::new();
        self.policy.clear();
        self.policy.extend_from_slice(policy);
        self.changed.clear();
        self.changed.extend_from_slice(changed);
        // Rows x_i = gamma (P(.|c_i, pi(c_i)) - P_0(.|c_i, pi_0(c_i))), dense, where P_0 is the transition
        // function the base inverse was built for (`t` itself except in a variant solve).
        self.x.resize(k * ns, 0.0);
        for (i, &c) in changed.iter().enumerate() {
            update_row(t, t_base, gamma, c, policy[c], base.policy[c], &mut self.x[i * ns..(i + 1) * ns]);
        }
        // K = I - X A U (k x k, row-major).
        self.lu.clear();
        self.lu.resize(k * k, 0.0);
        for i in 0..k {
            let xi = &self.x[i * ns..(i + 1) * ns];
            for (j, &c) in changed.iter().enumerate() {
                let col = &base.inv[c * ns..(c + 1) * ns];
                self.lu[i * k + j] = f64::from(u8::from(i == j)) - crate::transitions::dense_dot(xi, col);
            }
        }
        self.perm.clear();
        if !lu_factor(&mut self.lu, &mut self.perm, k) {
            return false;
        }
        self.base = std::sync::Arc::downgrade(base);
        true
    }
}

/// Add the Woodbury correction of `factor` (`None`: `K` singular) to `v = A r` (`v0 = A r`, see
/// [`PolicySolver`]): `y = K^{-1} X A r`, then `v += A U y`. `v` becomes NaN if `K` is singular or `y` not
/// finite, so the caller falls back. Same AVX2 dispatch as [`sweep_dense`](super::sweeps::sweep_dense).
fn woodbury_correction(
    factor: Option<&WoodburyFactor>,
    base: &PolicyInverse,
    v0: &[f64],
    y: &mut Vec<f64>,
    v: &mut [f64],
) {
    let Some(f) = factor else {
        v.iter_mut().for_each(|x| *x = f64::NAN);
        return;
    };
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { woodbury_correction_avx2(f, base, v0, y, v) };
        }
    }
    woodbury_correction_impl(f, base, v0, y, v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn woodbury_correction_avx2(
    f: &WoodburyFactor,
    base: &PolicyInverse,
    v0: &[f64],
    y: &mut Vec<f64>,
    v: &mut [f64],
) {
    woodbury_correction_impl(f, base, v0, y, v)
}

#[inline(always)]
fn woodbury_correction_impl(f: &WoodburyFactor, base: &PolicyInverse, v0: &[f64], y: &mut Vec<f64>, v: &mut [f64]) {
    let ns = v.len();
    let k = f.changed.len();
    y.clear();
    y.extend(f.x.chunks_exact(ns).take(k).map(|xi| crate::transitions::dense_dot(xi, v0)));
    if !lu_solve(&f.lu, &f.perm, y, k) {
        v.iter_mut().for_each(|x| *x = f64::NAN);
        return;
    }
    for (&c, &yc) in f.changed.iter().zip(y.iter()) {
        let col = &base.inv[c * ns..(c + 1) * ns];
        for (o, &p) in v.iter_mut().zip(col) {
            *o += p * yc;
        }
    }
}

/// `xi = gamma (T(.|c, a) - T_base(.|c, a0))`, dense: one row of the Woodbury update's `X` (every entry of `xi`
/// is written).
fn update_row(t: &Transitions, t_base: &Transitions, gamma: f64, c: usize, a: usize, a0: usize, xi: &mut [f64]) {
    match (t.row(c, a), t_base.row(c, a0)) {
        (crate::transitions::Row::Dense(pn), crate::transitions::Row::Dense(po)) => {
            for ((x, &p), &q) in xi.iter_mut().zip(pn).zip(po) {
                *x = gamma * (p - q);
            }
        }
        _ => {
            xi.iter_mut().for_each(|x| *x = 0.0);
            for (j, p) in row_entries(t, c, a) {
                xi[j] += gamma * p;
            }
            for (j, p) in row_entries(t_base, c, a0) {
                xi[j] -= gamma * p;
            }
        }
    }
}

/// The non-zero entries of the row `T(.|s, a)` without allocating.
fn row_entries(t: &Transitions, s: usize, a: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
    let (dense, sparse) = match t.row(s, a) {
        crate::transitions::Row::Dense(p) => (Some(p.iter().enumerate().map(|(j, &x)| (j, x))), None),
        crate::transitions::Row::Sparse(c, p) => (None, Some(c.iter().zip(p).map(|(&j, &x)| (j as usize, x)))),
    };
    dense.into_iter().flatten().chain(sparse.into_iter().flatten())
}

/// Factorise the `k x k` matrix `m` in place as `P m = L U` (Gaussian elimination with partial pivoting):
/// `U` on and above the diagonal, `L`'s multipliers below it, and at step `c` rows `c` and `perm[c]` swapped.
/// `false` if a pivot is zero or NaN.
fn lu_factor(m: &mut [f64], perm: &mut Vec<usize>, k: usize) -> bool {
    perm.clear();
    for c in 0..k {
        let piv = (c..k).max_by(|&i, &j| m[i * k + c].abs().total_cmp(&m[j * k + c].abs())).expect("rows");
        let pv = m[piv * k + c];
        if pv == 0.0 || pv.is_nan() {
            return false;
        }
        perm.push(piv);
        if piv != c {
            for j in 0..k {
                m.swap(c * k + j, piv * k + j);
            }
        }
        let d = m[c * k + c];
        for i in c + 1..k {
            let f = m[i * k + c] / d;
            m[i * k + c] = f;
            if f != 0.0 {
                for j in c + 1..k {
                    m[i * k + j] -= f * m[c * k + j];
                }
            }
        }
    }
    true
}

/// Solve `m y = b` in place from [`lu_factor`]'s `lu` and `perm`: the same operations on `b`, in the same order,
/// as eliminating `m` and `b` together would perform (each row's updates travel with it through the swaps), so
/// the result is bitwise that of one elimination. `false` if the solution is not finite.
fn lu_solve(lu: &[f64], perm: &[usize], b: &mut [f64], k: usize) -> bool {
    for (c, &p) in perm.iter().enumerate() {
        b.swap(c, p);
    }
    for c in 0..k {
        for i in c + 1..k {
            let f = lu[i * k + c];
            if f != 0.0 {
                b[i] -= f * b[c];
            }
        }
    }
    for c in (0..k).rev() {
        let mut x = b[c];
        for j in c + 1..k {
            x -= lu[c * k + j] * b[j];
        }
        b[c] = x / lu[c * k + c];
    }
    b.iter().all(|x| x.is_finite())
}

/// `(I - gamma P_policy)^{-1}`, column-major; `None` if a pivot vanishes or the result is not finite.
///
/// Gauss-Jordan inversion of `B = (I - gamma P)^T` in place, without pivoting: for `gamma < 1` and stochastic
/// rows, `I - gamma P` is strictly diagonally dominant by rows (`1 - gamma p_ss > gamma (1 - p_ss)`), so `B` is
/// by columns, and elimination without pivoting is stable for it (the pivots stay dominant). `B^{-1}` row-major
/// is `(I - gamma P)^{-1}` column-major.
fn invert_policy_matrix(t: &Transitions, policy: &[usize], gamma: f64) -> Option<Vec<f64>> {
    let n = t.n_states();
    let mut b = vec![0.0; n * n];
    for s in 0..n {
        b[s * n + s] = 1.0;
    }
    for (s, &a) in policy.iter().enumerate() {
        // Row s of I - gamma P is column s of B.
        for (j, p) in row_entries(t, s, a) {
            b[j * n + s] -= gamma * p;
        }
    }
    let ok = gauss_jordan(&mut b, n);
    (ok && b.iter().all(|x| x.is_finite())).then_some(b)
}

fn gauss_jordan(b: &mut [f64], n: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { gauss_jordan_avx2(b, n) };
        }
    }
    gauss_jordan_impl(b, n)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gauss_jordan_avx2(b: &mut [f64], n: usize) -> bool {
    gauss_jordan_impl(b, n)
}

/// In-place Gauss-Jordan inversion of a row-major `n x n` matrix without pivoting.
///
/// Elimination steps go in pairs: each row takes its updates from pivots `k` and `k + 1` in one pass, `x = (x -
/// f1 p1) - f2 p2`, which halves the loads and stores of the row updates (the matrix sits in L1; these, not the
/// arithmetic, bound the loop). Every entry sees the same operations in the same order as in single steps
/// ([`gauss_jordan_step`], test `paired_gauss_jordan_is_bitwise_single_steps`), so the inverse is bitwise the same.
#[inline(always)]
fn gauss_jordan_impl(b: &mut [f64], n: usize) -> bool {
    let mut p1 = vec![0.0; n];
    let mut p2 = vec![0.0; n];
    let mut k = 0;
    while k + 1 < n {
        // Step k on its pivot row and on row k + 1, then step k + 1 on its pivot row and on row k.
        if !scale_pivot_row(b, n, k, &mut p1) {
            return false;
        }
        eliminate(&mut b[(k + 1) * n..(k + 2) * n], k, &p1);
        if !scale_pivot_row(b, n, k + 1, &mut p2) {
            return false;
        }
        eliminate(&mut b[k * n..(k + 1) * n], k + 1, &p2);
        // Both steps on every other row in one pass.
        for (i, row) in b.chunks_exact_mut(n).enumerate() {
            if i == k || i == k + 1 {
                continue;
            }
            let f1 = row[k];
            // Entry k + 1 after step k: what step k + 1 multiplies its pivot row by.
            let f2 = if f1 != 0.0 { row[k + 1] - f1 * p1[k + 1] } else { row[k + 1] };
            match (f1 != 0.0, f2 != 0.0) {
                (true, true) => {
                    row[k] = 0.0;
                    for ((x, &a), &c) in row.iter_mut().zip(&p1).zip(&p2) {
                        *x = (*x - f1 * a) - f2 * c;
                    }
                    // Step k + 1 zeroes entry k + 1 before subtracting.
                    row[k + 1] = 0.0 - f2 * p2[k + 1];
                }
                (true, false) => {
                    row[k] = 0.0;
                    for (x, &a) in row.iter_mut().zip(&p1) {
                        *x -= f1 * a;
                    }
                }
                (false, true) => {
                    row[k + 1] = 0.0;
                    for (x, &c) in row.iter_mut().zip(&p2) {
                        *x -= f2 * c;
                    }
                }
                (false, false) => {}
            }
        }
        k += 2;
    }
    if k < n && !gauss_jordan_step(b, n, k, &mut p1) {
        return false;
    }
    true
}

/// Scale row `k` by its pivot (the pivot entry becoming `1 / p`) and copy it into `pivot_row`; `false` if the
/// pivot is zero, subnormal or NaN.
#[inline(always)]
fn scale_pivot_row(b: &mut [f64], n: usize, k: usize, pivot_row: &mut [f64]) -> bool {
    let p = b[k * n + k];
    // Also catches a NaN pivot.
    if p.abs().partial_cmp(&f64::MIN_POSITIVE) != Some(std::cmp::Ordering::Greater) {
        return false;
    }
    let inv = 1.0 / p;
    b[k * n + k] = 1.0;
    for (o, x) in pivot_row.iter_mut().zip(&mut b[k * n..(k + 1) * n]) {
        *x *= inv;
        *o = *x;
    }
    true
}

/// One elimination step on a non-pivot `row`: subtract `row[k]` times the scaled pivot row.
#[inline(always)]
fn eliminate(row: &mut [f64], k: usize, pivot_row: &[f64]) {
    let f = row[k];
    if f == 0.0 {
        return;
    }
    row[k] = 0.0;
    for (x, &pk) in row.iter_mut().zip(pivot_row) {
        *x -= f * pk;
    }
}

/// Gauss-Jordan step `k` alone: the pivot row scaled, every other row eliminated.
#[inline(always)]
fn gauss_jordan_step(b: &mut [f64], n: usize, k: usize, pivot_row: &mut [f64]) -> bool {
    if !scale_pivot_row(b, n, k, pivot_row) {
        return false;
    }
    for (i, row) in b.chunks_exact_mut(n).enumerate() {
        if i != k {
            eliminate(row, k, pivot_row);
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::tests::random_rows;
    use crate::solve::{policy_evaluation, solve, EvalMethod, Policy};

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
    fn policy_solver_woodbury_updates_and_rebuilds_stay_exact() {
        // A 30-state, 3-action random MDP (dense and sparse storage) and a random walk of rewards: the solves
        // must use both the low-rank update (0 < k <= max_rank) and re-inversion, and stay exact.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (ns, na, gamma) = (30, 3, 0.9);
        let rows = random_rows(&mut rng, ns, na, 6);
        for t in [Transitions::from_rows(ns, na, rows.clone()).unwrap(), Transitions::sparse(ns, na, rows).unwrap()] {
            let mut r: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
            let mut ps = PolicySolver::default();
            let mut v = vec![0.0; ns];
            let (mut updated, mut rebuilt) = (0, 0);
            let mut last_base: Option<std::sync::Arc<PolicyInverse>> = None;
            for _ in 0..300 {
                for x in r.iter_mut() {
                    if rng.random::<f64>() < 0.3 {
                        *x = (*x + if rng.random::<bool>() { 0.1 } else { -0.1 }).clamp(0.0, 1.0);
                    }
                }
                ps.solve(&t, &r, gamma, &mut v, 100);
                let base = ps.base.clone().expect("an inverse");
                let k = (0..ns).filter(|&s| base.policy[s] != ps.policy[s]).count();
                assert!(k <= PolicySolver::max_rank(ns));
                updated += usize::from(k > 0);
                rebuilt += usize::from(last_base.as_ref().is_some_and(|b| !std::sync::Arc::ptr_eq(b, &base)));
                last_base = Some(base);
                let pe = policy_evaluation(&t, &r, gamma, &Policy::Deterministic(ps.policy.clone()), EvalMethod::Exact)
                    .unwrap();
                let err = v.iter().zip(&pe).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(err < 1e-11, "error {err}");
                let q = q_values(&t, &r, gamma, &v);
                for s in 0..ns {
                    let m = q[s * na..(s + 1) * na].iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    assert!(m <= v[s] + 1e-9 * (1.0 + v[s].abs()), "policy not optimal at {s}");
                }
            }
            assert!(updated > 50 && rebuilt > 5, "updated {updated}, rebuilt {rebuilt}");
        }
    }

    #[test]
    fn pooled_solves_are_exact_and_reuse_inverses() {
        // Rewards from two clusters far apart (their optimal policies differ in many states), solved in
        // alternation, each from a clone of one solver, as `belief_values` solves a posterior's samples: the pool
        // must hand each cluster its own inverse back instead of inverting per reward, and every value must equal
        // the unpooled solve's.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (ns, na, gamma) = (40, 4, 0.9);
        let rows = random_rows(&mut rng, ns, na, 8);
        let t = Transitions::from_rows(ns, na, rows).unwrap();
        let centres: Vec<Vec<f64>> = (0..2).map(|_| (0..ns).map(|_| rng.random::<f64>()).collect()).collect();
        let mut start = PolicySolver::default();
        start.solve(&t, &vec![0.5; ns], gamma, &mut vec![0.0; ns], 100);
        let mut pool = InversePool::new(8);
        for i in 0..60 {
            let r: Vec<f64> = centres[i % 2].iter().map(|c| c + 0.002 * rng.random::<f64>()).collect();
            let (mut a, mut b) = (vec![0.0; ns], vec![0.0; ns]);
            start.clone().solve_pooled(&t, &r, gamma, &mut a, 100, &mut pool);
            start.clone().solve(&t, &r, gamma, &mut b, 100);
            let err = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
            assert!(err < 1e-11, "reward {i}: error {err}");
        }
        assert!(!pool.is_empty() && pool.len() <= 4, "{} inverses built for 60 rewards in 2 clusters", pool.len());
    }

    #[test]
    fn paired_gauss_jordan_is_bitwise_single_steps() {
        // Policy matrices of random MDPs (dense, and sparse with zero entries that skip updates), odd and even
        // sizes, against single Gauss-Jordan steps; and the inverse is one.
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(19);
        for (ns, support) in [(1, 1), (2, 2), (7, 3), (12, 12), (31, 4), (50, 12)] {
            // Each row keeps its `support` largest entries, renormalised: exact zeros in the matrix.
            let rows: Vec<Vec<(usize, f64)>> = random_rows(&mut rng, ns, 2, 2)
                .into_iter()
                .map(|mut row| {
                    row.sort_by(|a, b| b.1.total_cmp(&a.1));
                    row.truncate(support);
                    let z: f64 = row.iter().map(|e| e.1).sum();
                    row.into_iter().map(|(j, x)| (j, x / z)).collect()
                })
                .collect();
            let t = Transitions::from_rows(ns, 2, rows).unwrap();
            let policy: Vec<usize> = (0..ns).map(|s| s % 2).collect();
            let paired = invert_policy_matrix(&t, &policy, 0.9).expect("invertible");
            let mut single = vec![0.0; ns * ns];
            for s in 0..ns {
                single[s * ns + s] = 1.0;
            }
            for (s, &a) in policy.iter().enumerate() {
                for (j, p) in row_entries(&t, s, a) {
                    single[j * ns + s] -= 0.9 * p;
                }
            }
            let mut pivot = vec![0.0; ns];
            for k in 0..ns {
                assert!(gauss_jordan_step(&mut single, ns, k, &mut pivot));
            }
            let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&paired), bits(&single), "{ns} states");
            // (I - gamma P) A = I, A column-major.
            for i in 0..ns {
                for c in 0..ns {
                    let mut x = paired[c * ns + i];
                    for (j, p) in row_entries(&t, i, policy[i]) {
                        x -= 0.9 * p * paired[c * ns + j];
                    }
                    assert!((x - f64::from(u8::from(i == c))).abs() < 1e-12, "entry ({i}, {c}): {x}");
                }
            }
        }
        // A zero pivot is refused at an even and at an odd step.
        for z in [0, 1] {
            let mut m = vec![1.0, 0.0, 0.0, 1.0];
            m[z * 2 + z] = 0.0;
            assert!(!gauss_jordan(&mut m, 2));
        }
    }

    /// The reference: `m y = b` solved in place by eliminating `m` and `b` together (Gaussian elimination with
    /// partial pivoting, the code the Woodbury update used before its factor was cached); `false` if singular.
    fn solve_small(m: &mut [f64], b: &mut [f64], k: usize) -> bool {
        for c in 0..k {
            let piv = (c..k).max_by(|&i, &j| m[i * k + c].abs().total_cmp(&m[j * k + c].abs())).expect("rows");
            let pv = m[piv * k + c];
            if pv == 0.0 || pv.is_nan() {
                return false;
            }
            if piv != c {
                for j in 0..k {
                    m.swap(c * k + j, piv * k + j);
                }
                b.swap(c, piv);
            }
            let d = m[c * k + c];
            for i in c + 1..k {
                let f = m[i * k + c] / d;
                if f != 0.0 {
                    for j in c..k {
                        m[i * k + j] -= f * m[c * k + j];
                    }
                    b[i] -= f * b[c];
                }
            }
        }
        for c in (0..k).rev() {
            let mut x = b[c];
            for j in c + 1..k {
                x -= m[c * k + j] * b[j];
            }
            b[c] = x / m[c * k + c];
        }
        b.iter().all(|x| x.is_finite())
    }

    #[test]
    fn lu_factor_and_solve_are_bitwise_solve_small() {
        // The cached Woodbury factor must give bitwise the values of eliminating K and the right-hand side
        // together: random systems (pivoting needed: small diagonals), zero entries (skipped multipliers), and a
        // singular one.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
        for k in 1..=12 {
            for _ in 0..20 {
                let m: Vec<f64> = (0..k * k)
                    .map(|i| {
                        if rng.random::<f64>() < 0.2 {
                            0.0
                        } else {
                            rng.random::<f64>() - 0.5 + if i % (k + 1) == 0 { 0.01 } else { 0.0 }
                        }
                    })
                    .collect();
                let b: Vec<f64> = (0..k).map(|_| rng.random::<f64>() - 0.5).collect();
                let (mut m1, mut b1) = (m.clone(), b.clone());
                let ok1 = solve_small(&mut m1, &mut b1, k);
                let (mut lu, mut perm, mut b2) = (m.clone(), Vec::new(), b.clone());
                let ok2 = lu_factor(&mut lu, &mut perm, k) && lu_solve(&lu, &perm, &mut b2, k);
                assert_eq!(ok1, ok2, "k = {k}");
                if ok1 {
                    let bits = |x: &[f64]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&b1), bits(&b2), "k = {k}");
                }
            }
        }
        let mut lu = vec![1.0, 2.0, 2.0, 4.0];
        assert!(!lu_factor(&mut lu, &mut Vec::new(), 2));
    }

    #[test]
    fn cached_factors_serve_repeated_evaluations_and_survive_clones() {
        // Repeated evaluations of one policy reuse the factor (bitwise the same values); a clone shares it, and
        // the clone moving to another policy must not change what the original computes.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(23);
        let (ns, na, gamma) = (20, 3, 0.9);
        let t = Transitions::from_rows(ns, na, random_rows(&mut rng, ns, na, 5)).unwrap();
        let r: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
        let mut ps = PolicySolver::default();
        let mut v = vec![0.0; ns];
        ps.solve(&t, &r, gamma, &mut v, 100);
        // Changes counted from the base inverse's policy (the solve's last policy may already differ from it).
        let mut pi = ps.base.as_ref().expect("an inverse").policy.clone();
        for a in pi.iter_mut().take(3) {
            *a = (*a + 1) % na;
        }
        let r2: Vec<f64> = r.iter().map(|x| x * 0.5 + 0.1).collect();
        let (mut v1, mut v2, mut v3) = (vec![0.0; ns], vec![0.0; ns], vec![0.0; ns]);
        assert!(ps.evaluate(&t, &r2, gamma, &pi, &mut v1));
        let f = ps.factor.clone().expect("a factor for three changed states");
        assert!(ps.evaluate(&t, &r2, gamma, &pi, &mut v2));
        assert!(std::sync::Arc::ptr_eq(&f, ps.factor.as_ref().unwrap()), "the factor is reused");
        assert_eq!(v1, v2);
        let mut other = ps.clone();
        let mut pi2 = pi.clone();
        pi2[5] = (pi2[5] + 1) % na;
        assert!(other.evaluate(&t, &r2, gamma, &pi2, &mut v3));
        assert!(!std::sync::Arc::ptr_eq(&f, other.factor.as_ref().unwrap()), "the clone builds its own");
        assert!(ps.evaluate(&t, &r2, gamma, &pi, &mut v2));
        assert_eq!(v1, v2);
        let want = policy_evaluation(&t, &r2, gamma, &Policy::Deterministic(pi2), EvalMethod::Exact).unwrap();
        let err = v3.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(err < 1e-11, "error {err}");
        // A fresh solver (no factor) computes bitwise what the cached one does.
        let mut fresh = PolicySolver { base: ps.base.clone(), ..Default::default() };
        assert!(fresh.evaluate(&t, &r2, gamma, &pi, &mut v3));
        assert_eq!(v1, v3);
        // A factor left behind by a rebuilt base does not keep that base's inverse alive.
        let old_base = ps.base.clone().expect("an inverse");
        drop((other, fresh));
        let far: Vec<usize> = old_base.policy.iter().map(|a| (a + 1) % na).collect();
        assert!(ps.evaluate(&t, &r2, gamma, &far, &mut v3));
        assert!(!std::sync::Arc::ptr_eq(&old_base, ps.base.as_ref().unwrap()), "rebuilt past max_rank");
        assert_eq!(std::sync::Arc::strong_count(&old_base), 1);
    }

    #[test]
    fn evaluate_matches_exact_policy_evaluation() {
        // Random policies at 0..=S changes from the cached base: the Woodbury path (k <= max_rank), the rebuild
        // past it, and the empty solver (no base yet) must all give the exact V^pi.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (ns, na, gamma) = (24, 3, 0.95);
        let rows = random_rows(&mut rng, ns, na, 4);
        let t = Transitions::from_rows(ns, na, rows).unwrap();
        let r: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
        let mut fresh = PolicySolver::default();
        let mut ps = PolicySolver::default();
        let mut v = vec![0.0; ns];
        ps.solve(&t, &r, gamma, &mut v, 100);
        let base = ps.policy.clone();
        for k in 0..=ns {
            let mut pi = base.clone();
            for a in pi.iter_mut().take(k) {
                *a = (*a + 1 + rng.random_range(0..na - 1)) % na;
            }
            let want = policy_evaluation(&t, &r, gamma, &Policy::Deterministic(pi.clone()), EvalMethod::Exact).unwrap();
            for solver in [&mut ps, &mut fresh] {
                assert!(solver.evaluate(&t, &r, gamma, &pi, &mut v));
                let err = v.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(err < 1e-11, "k = {k}: error {err}");
                assert_eq!(solver.policy(), &pi[..]);
            }
        }
        // Singular (gamma 1 on a cycle): refused, not a wrong answer.
        let cyc = Transitions::deterministic(2, 1, &[1, 0]).unwrap();
        assert!(!PolicySolver::default().evaluate(&cyc, &[0.0, 1.0], 1.0, &[0, 0], &mut [0.0; 2]));
    }

    #[test]
    fn occupancy_matches_a_direct_solve() {
        // The solved policy (which may already differ from the base policy of its inverse), and policies with a
        // few and with max_rank more changes (all on the Woodbury path): d must solve (I - gamma P_pi)^T d =
        // omega, checked by its residual and by the identity d . r = omega . V^pi for a random reward; and the
        // base policy itself (k = 0, no update).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let (ns, na, gamma) = (24, 3, 0.9);
        let rows = random_rows(&mut rng, ns, na, 4);
        let t = Transitions::from_rows(ns, na, rows).unwrap();
        let omega: Vec<f64> = {
            let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
            let z: f64 = w.iter().sum();
            w.iter().map(|x| x / z).collect()
        };
        let r: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
        let mut ps = PolicySolver::default();
        let mut v = vec![0.0; ns];
        assert!(ps.occupancy(&t, gamma, &omega).is_none(), "no inverse yet");
        ps.solve(&t, &r, gamma, &mut v, 100);
        let base = ps.policy.clone();
        for k in [0, 1, 3, PolicySolver::max_rank(ns)] {
            let mut pi = base.clone();
            for a in pi.iter_mut().take(k) {
                *a = (*a + 1 + rng.random_range(0..na - 1)) % na;
            }
            // Keep the base inverse: set the policy by hand (evaluate would rebuild past max_rank).
            ps.policy = pi.clone();
            let d = ps.occupancy(&t, gamma, &omega).expect("an inverse");
            // Residual of d - gamma P_pi^T d = omega.
            let mut res = omega.clone();
            for (j, rj) in res.iter_mut().enumerate() {
                *rj -= d[j];
            }
            for s in 0..ns {
                for (j, p) in row_entries(&t, s, pi[s]) {
                    res[j] += gamma * p * d[s];
                }
            }
            let err = res.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            assert!(err < 1e-12, "k = {k}: residual {err}");
            let vpi = policy_evaluation(&t, &r, gamma, &Policy::Deterministic(pi.clone()), EvalMethod::Exact).unwrap();
            let lhs: f64 = d.iter().zip(&r).map(|(a, b)| a * b).sum();
            let rhs: f64 = omega.iter().zip(&vpi).map(|(a, b)| a * b).sum();
            assert!((lhs - rhs).abs() < 1e-11, "k = {k}: {lhs} vs {rhs}");
            assert!((d.iter().sum::<f64>() - 1.0 / (1.0 - gamma)).abs() < 1e-11);
        }
        ps.policy = ps.base.as_ref().unwrap().policy.clone();
        let d = ps.occupancy(&t, gamma, &omega).unwrap();
        let a: Vec<f64> = ps
            .base
            .as_ref()
            .unwrap()
            .inv
            .chunks_exact(ns)
            .map(|c| c.iter().zip(&omega).map(|(x, y)| x * y).sum())
            .collect();
        let err = d.iter().zip(&a).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
        assert!(err < 1e-12, "k = 0 is omega^T A itself: error {err}");
        assert!(ps.occupancy(&t, 0.5, &omega).is_none(), "an inverse for another discount");
    }

    #[test]
    fn policy_solver_falls_back_on_value_iteration_when_singular() {
        // gamma = 1 on a two-state cycle makes I - P singular (a vanishing pivot): value iteration takes over.
        let t = Transitions::deterministic(2, 1, &[1, 0]).unwrap();
        let mut ps = PolicySolver::default();
        let mut v = vec![0.0; 2];
        ps.solve(&t, &[0.0, 0.0], 1.0, &mut v, 10);
        assert_eq!(v, vec![0.0, 0.0]);
        assert!(ps.products().is_empty());
        assert!(ps.base.is_none());
    }
}
