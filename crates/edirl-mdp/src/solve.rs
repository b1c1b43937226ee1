//! Dynamic-programming solvers for state-only rewards: `Q(s, a) = r(s) + gamma * sum_s' T(s'|s,a) V(s')`.

use crate::error::MdpError;
use crate::transitions::Transitions;

/// Options of value iteration: tolerance, sweep budget and stopping rule.
///
/// Both stopping rules guarantee the same accuracy: when value iteration reports `converged`, every returned
/// value is within `tol * gamma / (1 - gamma)` of `V*` (sup norm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViOptions {
    /// The tolerance of the stopping rule (see [`Stopping`]).
    pub tol: f64,
    /// Give up after this many sweeps (reported as `converged = false`).
    pub max_sweeps: usize,
    /// Which rule decides convergence, and the kind of sweep that goes with it.
    pub stopping: Stopping,
}

/// The stopping rule of value iteration, and the sweep it goes with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stopping {
    /// Gauss-Seidel sweeps (alternating order, self-loop elimination); stop once a sweep changes no value by more
    /// than `tol` (sup norm). The distance to the fixed point is then at most `tol * gamma / (1 - gamma)`.
    /// The default. Best on deterministic MDPs with absorbing states (mazes), where it is exact in a few sweeps.
    #[default]
    SupNormChange,
    /// Jacobi sweeps `V_{n+1} = T V_n` with the span (MacQueen) bounds of Puterman, *Markov Decision Processes*,
    /// Section 6.6.3: with `d = V_{n+1} - V_n` and `c = gamma / (1 - gamma)`, every state satisfies
    /// `V_{n+1}(s) + c min d <= V*(s) <= V_{n+1}(s) + c max d`. Value iteration returns the midpoint
    /// `V_{n+1} + c (min d + max d) / 2` and stops once `(max d - min d) / 2 < tol`, so the returned values are
    /// then within `c * tol = tol * gamma / (1 - gamma)` of `V*`: the guarantee of [`Stopping::SupNormChange`].
    /// The span of `d` contracts at the rate of `gamma` times the mixing of the transition function, so on
    /// stochastic MDPs (dense random ones) this rule needs far fewer sweeps; on deterministic ones it needs about
    /// as many as plain value iteration, without the Gauss-Seidel speed-ups. The returned values differ from
    /// the last iterate by a constant, so greedy and Boltzmann policies are those of the last iterate. The
    /// midpoint is returned also when `max_sweeps` ends the iteration (then within `c * last_change` of `V*`).
    /// Needs `gamma < 1`.
    SpanBounds,
}

impl Default for ViOptions {
    fn default() -> Self {
        ViOptions { tol: 1e-8, max_sweeps: 100_000, stopping: Stopping::SupNormChange }
    }
}

impl ViOptions {
    /// The default rule ([`Stopping::SupNormChange`]) with tolerance `tol`.
    pub fn with_tol(tol: f64) -> Self {
        ViOptions { tol, ..Default::default() }
    }

    /// The span-bound rule ([`Stopping::SpanBounds`]) with tolerance `tol`.
    pub fn span(tol: f64) -> Self {
        ViOptions { tol, stopping: Stopping::SpanBounds, ..Default::default() }
    }

    /// The same options with the rule that suits `t` ([`Stopping::suited`]).
    pub fn suited_to(self, t: &Transitions) -> Self {
        ViOptions { stopping: Stopping::suited(t), ..self }
    }
}

impl Stopping {
    /// The faster rule for `t` at the same guarantee: [`Stopping::SupNormChange`] (Gauss-Seidel) on sparse
    /// transition functions with a single successor per row (mazes), [`Stopping::SpanBounds`] otherwise.
    /// Costs O(1).
    pub fn suited(t: &Transitions) -> Stopping {
        match t {
            Transitions::Sparse { cols, n_states, n_actions, .. } if cols.len() == n_states * n_actions => {
                Stopping::SupNormChange
            }
            _ => Stopping::SpanBounds,
        }
    }
}

/// What one run of value iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViStats {
    pub sweeps: usize,
    /// What the stopping rule compared with the tolerance after the last sweep: the sup-norm change
    /// ([`Stopping::SupNormChange`]) or half the span of the change ([`Stopping::SpanBounds`]). `NaN` if a value
    /// became `NaN` (then `converged` is false).
    pub last_change: f64,
    pub converged: bool,
}

/// Value iteration for `V*`, in place and warm-started from the values in `v`, with the sweep and stopping rule
/// of `opts.stopping`.
///
/// [`Stopping::SupNormChange`] (the default) sweeps Gauss-Seidel with two standard accelerations, neither of
/// which changes the fixed point:
/// * Gauss-Seidel updates, in alternating order (forward, then backward): a new value is used at once by the
///   states after it, so values propagate along paths in both directions within two sweeps.
/// * Self-loop elimination: with `p = T(s|s,a)` and `c_a = sum_{s' != s} T(s'|s,a) V(s')`, the update is
///   `V(s) = max_a (r(s) + gamma c_a) / (1 - gamma p)`, the exact solution in `V(s)` of its own Bellman equation
///   given the other states (at the fixed point, `V*(s) = max_a` of these terms). Absorbing states such as goals
///   are then exact after one visit instead of converging at rate `gamma`.
///
/// Each update is a `gamma`-contraction in the sup norm (its weights on other states sum to
/// `gamma (1 - p) / (1 - gamma p) <= gamma`), so the stopping rule's bound holds.
///
/// [`Stopping::SpanBounds`] sweeps Jacobi (`V_{n+1} = T V_n`, all states from the previous values) and stops by
/// the span bounds; see there for the guarantee. Cost per sweep, either way: O(nnz(T)).
///
/// A value that becomes `NaN` (a `NaN` reward, say) stops the iteration with `last_change = NaN` and
/// `converged = false`.
pub fn value_iteration(t: &Transitions, reward: &[f64], gamma: f64, opts: ViOptions, v: &mut [f64]) -> ViStats {
    let ns = t.n_states();
    assert_eq!(reward.len(), ns, "reward length");
    assert_eq!(v.len(), ns, "value length");
    match opts.stopping {
        Stopping::SupNormChange => value_iteration_gauss_seidel(t, reward, gamma, opts, v),
        Stopping::SpanBounds => value_iteration_span(t, reward, gamma, opts, v),
    }
}

fn value_iteration_gauss_seidel(
    t: &Transitions,
    reward: &[f64],
    gamma: f64,
    opts: ViOptions,
    v: &mut [f64],
) -> ViStats {
    let ns = t.n_states();
    let na = t.n_actions();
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

fn value_iteration_span(t: &Transitions, reward: &[f64], gamma: f64, opts: ViOptions, v: &mut [f64]) -> ViStats {
    let ns = t.n_states();
    let mut stats = ViStats { sweeps: 0, last_change: f64::INFINITY, converged: false };
    let mut w = vec![0.0; ns];
    let (mut lo, mut hi) = (0.0, 0.0);
    while stats.sweeps < opts.max_sweeps {
        (lo, hi) = jacobi_sweep(t, reward, gamma, v, &mut w);
        v.copy_from_slice(&w);
        stats.sweeps += 1;
        // `lo` and `hi` are NaN exactly when some difference is (see `jacobi_sweep`).
        let half = 0.5 * (hi - lo);
        stats.last_change = half;
        if half.is_nan() {
            return stats;
        }
        if half < opts.tol {
            stats.converged = true;
            break;
        }
    }
    if stats.sweeps > 0 && gamma < 1.0 {
        // The midpoint of the bounds `V_{n+1} + c [min d, max d]`.
        let shift = gamma / (1.0 - gamma) * 0.5 * (lo + hi);
        v.iter_mut().for_each(|x| *x += shift);
    }
    stats
}

/// One Jacobi sweep `w = T v` (Bellman backup `max_a r(s) + gamma T(s,a).v` from the old values only); returns
/// `(min, max)` of `w - v`, both `NaN` if any difference is `NaN`.
fn jacobi_sweep(t: &Transitions, reward: &[f64], gamma: f64, v: &[f64], w: &mut [f64]) -> (f64, f64) {
    let ns = t.n_states();
    let na = t.n_actions();
    match t {
        Transitions::Dense { probs, by_next, .. } => match na {
            1 => jacobi_dense_t::<1>(by_next, ns, reward, gamma, v, w),
            2 => jacobi_dense_t::<2>(by_next, ns, reward, gamma, v, w),
            3 => jacobi_dense_t::<3>(by_next, ns, reward, gamma, v, w),
            4 => jacobi_dense_t::<4>(by_next, ns, reward, gamma, v, w),
            5 => jacobi_dense_t::<5>(by_next, ns, reward, gamma, v, w),
            6 => jacobi_dense_t::<6>(by_next, ns, reward, gamma, v, w),
            7 => jacobi_dense_t::<7>(by_next, ns, reward, gamma, v, w),
            8 => jacobi_dense_t::<8>(by_next, ns, reward, gamma, v, w),
            _ => {
                for s in 0..ns {
                    let base = s * na * ns;
                    let mut best = f64::NEG_INFINITY;
                    for a in 0..na {
                        let row = &probs[base + a * ns..base + (a + 1) * ns];
                        best = best.max(reward[s] + gamma * crate::transitions::dense_dot(row, v));
                    }
                    w[s] = best;
                }
                diff_range(v, w)
            }
        },
        Transitions::Sparse { row_ptr, cols, probs, .. } => {
            for s in 0..ns {
                let mut best = f64::NEG_INFINITY;
                for r in s * na..(s + 1) * na {
                    let (lo, hi) = (row_ptr[r] as usize, row_ptr[r + 1] as usize);
                    let mut c = 0.0;
                    for k in lo..hi {
                        c += probs[k] * v[cols[k] as usize];
                    }
                    best = best.max(reward[s] + gamma * c);
                }
                w[s] = best;
            }
            diff_range(v, w)
        }
    }
}

/// `(min, max)` of `w - v`, both `NaN` if any difference is `NaN`.
#[inline]
fn diff_range(v: &[f64], w: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut nan = false;
    for (a, b) in v.iter().zip(w) {
        let d = b - a;
        nan |= d.is_nan();
        lo = lo.min(d);
        hi = hi.max(d);
    }
    if nan {
        (f64::NAN, f64::NAN)
    } else {
        (lo, hi)
    }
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

/// `sum_j T(j|s,a) v[j]` for all `A` actions of one state, from its successor-major block (`block[j * A + a]`).
/// Four interleaved accumulator sets: a Gauss-Seidel sweep is bound by the latency of the dependent additions
/// (measured ~15% faster than two).
#[inline(always)]
fn state_products<const A: usize>(block: &[f64], v: &[f64]) -> [f64; A] {
    let mut q0 = [0.0f64; A];
    let mut q1 = [0.0f64; A];
    let mut q2 = [0.0f64; A];
    let mut q3 = [0.0f64; A];
    let mut quads = block.chunks_exact(4 * A);
    let mut vq = v[..block.len() / A].chunks_exact(4);
    for (pj, vj) in quads.by_ref().zip(vq.by_ref()) {
        let (v0, v1, v2, v3) = (vj[0], vj[1], vj[2], vj[3]);
        for a in 0..A {
            q0[a] += pj[a] * v0;
            q1[a] += pj[A + a] * v1;
            q2[a] += pj[2 * A + a] * v2;
            q3[a] += pj[3 * A + a] * v3;
        }
    }
    for (pj, &vj) in quads.remainder().chunks_exact(A).zip(vq.remainder()) {
        for a in 0..A {
            q0[a] += pj[a] * vj;
        }
    }
    let mut out = [0.0f64; A];
    for a in 0..A {
        out[a] = (q0[a] + q1[a]) + (q2[a] + q3[a]);
    }
    out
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
    let mut nan = false;
    for s in order(ns, backward) {
        let block = &by_next[s * ns * A..(s + 1) * ns * A];
        let q = state_products::<A>(block, v);
        let self_p = &block[s * A..(s + 1) * A];
        let mut best = f64::NEG_INFINITY;
        for a in 0..A {
            let c = q[a] - self_p[a] * v[s];
            best = best.max((reward[s] + gamma * c) / (1.0 - gamma * self_p[a]));
        }
        let d = (best - v[s]).abs();
        nan |= d.is_nan();
        change = change.max(d);
        v[s] = best;
    }
    if nan {
        f64::NAN
    } else {
        change
    }
}

/// Jacobi sweep for a compile-time number of actions over the successor-major copy; returns `(min, max)` of
/// `w - v` (both `NaN` if any difference is). Same AVX2 dispatch as [`sweep_dense`].
fn jacobi_dense_t<const A: usize>(
    by_next: &[f64],
    ns: usize,
    reward: &[f64],
    gamma: f64,
    v: &[f64],
    w: &mut [f64],
) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { jacobi_dense_t_avx2::<A>(by_next, ns, reward, gamma, v, w) };
        }
    }
    jacobi_dense_t_impl::<A>(by_next, ns, reward, gamma, v, w)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn jacobi_dense_t_avx2<const A: usize>(
    by_next: &[f64],
    ns: usize,
    reward: &[f64],
    gamma: f64,
    v: &[f64],
    w: &mut [f64],
) -> (f64, f64) {
    jacobi_dense_t_impl::<A>(by_next, ns, reward, gamma, v, w)
}

#[inline(always)]
fn jacobi_dense_t_impl<const A: usize>(
    by_next: &[f64],
    ns: usize,
    reward: &[f64],
    gamma: f64,
    v: &[f64],
    w: &mut [f64],
) -> (f64, f64) {
    // States are independent here (unlike Gauss-Seidel), so the core overlaps their accumulation chains.
    for s in 0..ns {
        let q = state_products::<A>(&by_next[s * ns * A..(s + 1) * ns * A], v);
        let mut best = f64::NEG_INFINITY;
        for &qa in &q {
            best = best.max(reward[s] + gamma * qa);
        }
        w[s] = best;
    }
    diff_range(v, w)
}

/// `out[s * A + a] = sum_j T(j|s,a) v[j]` for every state and action (dense transitions, `A <= 8`, over the
/// successor-major copy; otherwise row by row). The summation order is that of the dense sweeps.
pub(crate) fn all_products(t: &Transitions, v: &[f64], out: &mut [f64]) {
    let (ns, na) = (t.n_states(), t.n_actions());
    debug_assert_eq!(out.len(), ns * na);
    if let Transitions::Dense { by_next, .. } = t {
        match na {
            1 => return products_dense_t::<1>(by_next, ns, v, out),
            2 => return products_dense_t::<2>(by_next, ns, v, out),
            3 => return products_dense_t::<3>(by_next, ns, v, out),
            4 => return products_dense_t::<4>(by_next, ns, v, out),
            5 => return products_dense_t::<5>(by_next, ns, v, out),
            6 => return products_dense_t::<6>(by_next, ns, v, out),
            7 => return products_dense_t::<7>(by_next, ns, v, out),
            8 => return products_dense_t::<8>(by_next, ns, v, out),
            _ => {}
        }
    }
    for s in 0..ns {
        for a in 0..na {
            out[s * na + a] = t.expect(s, a, v);
        }
    }
}

fn products_dense_t<const A: usize>(by_next: &[f64], ns: usize, v: &[f64], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { products_dense_t_avx2::<A>(by_next, ns, v, out) };
        }
    }
    products_dense_t_impl::<A>(by_next, ns, v, out)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn products_dense_t_avx2<const A: usize>(by_next: &[f64], ns: usize, v: &[f64], out: &mut [f64]) {
    products_dense_t_impl::<A>(by_next, ns, v, out)
}

#[inline(always)]
fn products_dense_t_impl<const A: usize>(by_next: &[f64], ns: usize, v: &[f64], out: &mut [f64]) {
    for (s, o) in out.chunks_exact_mut(A).enumerate().take(ns) {
        o.copy_from_slice(&state_products::<A>(&by_next[s * ns * A..(s + 1) * ns * A], v));
    }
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
    let mut nan = false;
    for s in order(ns, backward) {
        let base = s * na * ns;
        let mut best = f64::NEG_INFINITY;
        for a in 0..na {
            let row = &probs[base + a * ns..base + (a + 1) * ns];
            let p_self = row[s];
            let c = crate::transitions::dense_dot(row, v) - p_self * v[s];
            best = best.max((reward[s] + gamma * c) / (1.0 - gamma * p_self));
        }
        let d = (best - v[s]).abs();
        nan |= d.is_nan();
        change = change.max(d);
        v[s] = best;
    }
    if nan {
        f64::NAN
    } else {
        change
    }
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
    let mut nan = false;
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
        let d = (best - v[s]).abs();
        nan |= d.is_nan();
        change = change.max(d);
        v[s] = best;
    }
    if nan {
        f64::NAN
    } else {
        change
    }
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
    scratch: Scratch,
}

/// The inverse of `I - gamma P_pi` for one policy, column-major (`inv[c * S + j] = A[j][c]`).
#[derive(Debug)]
struct PolicyInverse {
    policy: Vec<usize>,
    gamma: f64,
    inv: Vec<f64>,
}

/// Work space of [`PolicySolver::solve`] (not cloned).
#[derive(Debug, Default)]
struct Scratch {
    v0: Vec<f64>,
    changed: Vec<usize>,
    x: Vec<f64>,
    k: Vec<f64>,
    y: Vec<f64>,
}

impl Clone for PolicySolver {
    fn clone(&self) -> Self {
        PolicySolver {
            policy: self.policy.clone(),
            base: self.base.clone(),
            products: self.products.clone(),
            scratch: Scratch::default(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.policy.clone_from(&source.policy);
        self.base.clone_from(&source.base);
        self.products.clone_from(&source.products);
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

    /// Solve `V*` for `reward` into `v`; returns the number of policy evaluations. `v` on entry is only used to
    /// pick the first policy when there is none yet. Falls back on value iteration (from the last evaluation) if
    /// an evaluation is not finite (a singular system, `gamma >= 1`, non-finite rewards) or after `max_iters`
    /// evaluations.
    pub fn solve(&mut self, t: &Transitions, reward: &[f64], gamma: f64, v: &mut [f64], max_iters: usize) -> usize {
        let (ns, na) = (t.n_states(), t.n_actions());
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
                sc.changed.extend((0..ns).filter(|&s| self.policy[s] != base.policy[s]));
            }
            if stale(&self.base) || sc.changed.len() > Self::max_rank(ns) {
                match invert_policy_matrix(t, &self.policy, gamma) {
                    Some(inv) => {
                        self.base = Some(std::sync::Arc::new(PolicyInverse { policy: self.policy.clone(), gamma, inv }))
                    }
                    None => {
                        self.base = None;
                        fallback(v, &mut self.products);
                        break iters;
                    }
                }
                sc.changed.clear();
                have_v0 = false;
            }
            let base = self.base.as_ref().expect("base");
            if !have_v0 {
                col_major_mat_vec(&base.inv, ns, reward, &mut sc.v0);
                have_v0 = true;
            }
            v.copy_from_slice(&sc.v0);
            if !sc.changed.is_empty() {
                woodbury_correction(t, gamma, base, &self.policy, &mut sc, v);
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

/// Add the Woodbury correction for the states `sc.changed`, where `policy` differs from the base policy, to
/// `v = A r` (see [`PolicySolver`]). Same AVX2 dispatch as [`sweep_dense`].
fn woodbury_correction(
    t: &Transitions,
    gamma: f64,
    base: &PolicyInverse,
    policy: &[usize],
    sc: &mut Scratch,
    v: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { woodbury_correction_avx2(t, gamma, base, policy, sc, v) };
        }
    }
    woodbury_correction_impl(t, gamma, base, policy, sc, v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn woodbury_correction_avx2(
    t: &Transitions,
    gamma: f64,
    base: &PolicyInverse,
    policy: &[usize],
    sc: &mut Scratch,
    v: &mut [f64],
) {
    woodbury_correction_impl(t, gamma, base, policy, sc, v)
}

#[inline(always)]
fn woodbury_correction_impl(
    t: &Transitions,
    gamma: f64,
    base: &PolicyInverse,
    policy: &[usize],
    sc: &mut Scratch,
    v: &mut [f64],
) {
    let ns = t.n_states();
    let k = sc.changed.len();
    // Rows x_i = gamma (P(.|c_i, pi(c_i)) - P(.|c_i, pi_0(c_i))), dense.
    if sc.x.len() < k * ns {
        sc.x.resize(k * ns, 0.0);
    }
    for (i, &c) in sc.changed.iter().enumerate() {
        let xi = &mut sc.x[i * ns..(i + 1) * ns];
        match (t.row(c, policy[c]), t.row(c, base.policy[c])) {
            (crate::transitions::Row::Dense(pn), crate::transitions::Row::Dense(po)) => {
                for ((x, &a), &b) in xi.iter_mut().zip(pn).zip(po) {
                    *x = gamma * (a - b);
                }
            }
            _ => {
                xi.iter_mut().for_each(|x| *x = 0.0);
                for (j, p) in row_entries(t, c, policy[c]) {
                    xi[j] += gamma * p;
                }
                for (j, p) in row_entries(t, c, base.policy[c]) {
                    xi[j] -= gamma * p;
                }
            }
        }
    }
    // K = I - X A U (k x k, row-major) and the right-hand side X A r, then K y = X A r.
    sc.k.clear();
    sc.k.resize(k * k, 0.0);
    sc.y.clear();
    for i in 0..k {
        let xi = &sc.x[i * ns..(i + 1) * ns];
        sc.y.push(crate::transitions::dense_dot(xi, &sc.v0));
        for (j, &c) in sc.changed.iter().enumerate() {
            let col = &base.inv[c * ns..(c + 1) * ns];
            sc.k[i * k + j] = f64::from(u8::from(i == j)) - crate::transitions::dense_dot(xi, col);
        }
    }
    if !solve_small(&mut sc.k, &mut sc.y, k) {
        v.iter_mut().for_each(|x| *x = f64::NAN);
        return;
    }
    for (&c, &yc) in sc.changed.iter().zip(&sc.y) {
        let col = &base.inv[c * ns..(c + 1) * ns];
        for (o, &p) in v.iter_mut().zip(col) {
            *o += p * yc;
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

/// Solve the `k x k` system `m y = b` in place (Gaussian elimination with partial pivoting); `false` if singular.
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
#[inline(always)]
fn gauss_jordan_impl(b: &mut [f64], n: usize) -> bool {
    let mut pivot_row = vec![0.0; n];
    for k in 0..n {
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
        for (i, row) in b.chunks_exact_mut(n).enumerate() {
            if i == k {
                continue;
            }
            let f = row[k];
            if f == 0.0 {
                continue;
            }
            row[k] = 0.0;
            for (x, &pk) in row.iter_mut().zip(&pivot_row) {
                *x -= f * pk;
            }
        }
    }
    true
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
    fn policy_solver_woodbury_updates_and_rebuilds_stay_exact() {
        // A 30-state, 3-action random MDP (dense and sparse storage) and a random walk of rewards: the solves
        // must use both the low-rank update (0 < k <= max_rank) and re-inversion, and stay exact.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (ns, na, gamma) = (30, 3, 0.9);
        let rows: Vec<Vec<(usize, f64)>> = (0..ns * na)
            .map(|_| {
                let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>().powi(6)).collect();
                let z: f64 = w.iter().sum();
                w.iter().enumerate().map(|(j, x)| (j, x / z)).collect()
            })
            .collect();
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
        let st = value_iteration(
            &t,
            &[0.0, 1.0],
            0.99,
            ViOptions { tol: 1e-12, max_sweeps: 3, ..Default::default() },
            &mut v,
        );
        assert!(!st.converged);
        assert_eq!(st.sweeps, 3);
    }
}
