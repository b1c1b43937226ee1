//! The sweeps of value iteration over the two storages of [`Transitions`]: Gauss-Seidel (with self-loop
//! elimination) and Jacobi, dense and sparse, with compile-time action counts and AVX2 builds of the same code,
//! and the `T V` products shared with policy iteration. Kept apart from the drivers in
//! [`value_iteration`](super::value_iteration) because they are the hot loops.

use crate::transitions::Transitions;

/// One Jacobi sweep `w = T v` (Bellman backup `max_a r(s) + gamma T(s,a).v` from the old values only); returns
/// `(min, max)` of `w - v`, both `NaN` if any difference is `NaN`.
pub(super) fn jacobi_sweep(t: &Transitions, reward: &[f64], gamma: f64, v: &[f64], w: &mut [f64]) -> (f64, f64) {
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

/// The state order of a sweep.
#[inline]
fn order(ns: usize, backward: bool) -> impl Iterator<Item = usize> {
    (0..ns).map(move |i| if backward { ns - 1 - i } else { i })
}

/// Dense sweep, dispatched at run time to an AVX2 build of the same code where the CPU has it. Rust never
/// contracts `a * b + c` into a fused multiply-add on its own, so both builds compute identical results; the
/// wider vectors only speed up the row dot products (measured ~2x on the 40-state benchmark).
pub(super) fn sweep_dense(
    probs: &[f64],
    ns: usize,
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    backward: bool,
) -> f64 {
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
pub(super) fn sweep_dense_t<const A: usize>(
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
pub(super) fn sweep_sparse(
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
    sweep_sparse_over(row_ptr, cols, probs, na, reward, gamma, v, order(ns, backward))
}

/// The sparse Gauss-Seidel sweep over the states of `states`, in that order (see [`sweep_sparse`]).
#[allow(clippy::too_many_arguments)]
pub(super) fn sweep_sparse_over(
    row_ptr: &[u32],
    cols: &[u32],
    probs: &[f64],
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    states: impl Iterator<Item = usize>,
) -> f64 {
    if cols.len() == row_ptr.len() - 1 {
        sweep_single_over(cols, probs, na, reward, gamma, v, states)
    } else {
        sweep_sparse_general(row_ptr, cols, probs, na, reward, gamma, v, states)
    }
}

/// [`sweep_sparse_over`] where every row has one successor (mazes without slip): row `s * A + a` is entry
/// `s * A + a`, so there are no row pointers to follow and no inner loop (measured ~1.5x faster on the 9x9
/// maze). The arithmetic is that of the general sweep, so the results are the same.
fn sweep_single_over(
    cols: &[u32],
    probs: &[f64],
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    states: impl Iterator<Item = usize>,
) -> f64 {
    let mut change = 0.0f64;
    let mut nan = false;
    for s in states {
        let rs = reward[s];
        let mut best = f64::NEG_INFINITY;
        for (&j, &p) in cols[s * na..(s + 1) * na].iter().zip(&probs[s * na..(s + 1) * na]) {
            let j = j as usize;
            let q = if j == s { rs / (1.0 - gamma * p) } else { rs + gamma * (p * v[j]) };
            best = best.max(q);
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
fn sweep_sparse_general(
    row_ptr: &[u32],
    cols: &[u32],
    probs: &[f64],
    na: usize,
    reward: &[f64],
    gamma: f64,
    v: &mut [f64],
    states: impl Iterator<Item = usize>,
) -> f64 {
    let mut change = 0.0f64;
    let mut nan = false;
    for s in states {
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
