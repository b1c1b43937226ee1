//! Value iteration for `V*`: its options ([`ViOptions`], [`Stopping`]), its statistics ([`ViStats`]) and the two
//! drivers (Gauss-Seidel with the sup-norm rule, Jacobi with the span bounds). The sweeps themselves, and their
//! AVX2 builds, are in [`sweeps`](super::sweeps).

use super::sweeps::{jacobi_sweep, sweep_dense, sweep_dense_t, sweep_sparse, sweep_sparse_over};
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

/// Value iteration on the states of `closed` only, a set closed under `t` (every successor of a state in it is in
/// it, as the states reachable from some start are): their values then do not depend on the other states, and
/// this computes them as [`value_iteration`] would, at the cost of sweeping only them. The other states' values
/// are left as they are. Sparse transitions with [`Stopping::SupNormChange`] only; otherwise (dense storage, span
/// bounds) it sweeps every state, as [`value_iteration`] does, which is also correct.
///
/// Why: in a maze the walls and the cells a demonstration cannot reach are a third or more of the states, and
/// BIRL's likelihood needs values only where demonstrations can go (`Likelihood::closed_states` in edirl-birl).
pub fn value_iteration_within(
    t: &Transitions,
    reward: &[f64],
    gamma: f64,
    opts: ViOptions,
    v: &mut [f64],
    closed: &[usize],
) -> ViStats {
    let ns = t.n_states();
    assert_eq!(reward.len(), ns, "reward length");
    assert_eq!(v.len(), ns, "value length");
    let Transitions::Sparse { row_ptr, cols, probs, n_actions, .. } = t else {
        return value_iteration(t, reward, gamma, opts, v);
    };
    if opts.stopping != Stopping::SupNormChange {
        return value_iteration(t, reward, gamma, opts, v);
    }
    debug_assert!(closed.iter().all(|&s| s < ns), "a state out of range");
    let na = *n_actions;
    gauss_seidel_until_settled(opts, |backward| {
        if backward {
            sweep_sparse_over(row_ptr, cols, probs, na, reward, gamma, v, closed.iter().rev().copied())
        } else {
            sweep_sparse_over(row_ptr, cols, probs, na, reward, gamma, v, closed.iter().copied())
        }
    })
}

/// The sup-norm rule's loop: `sweep(backward)` (forward and backward in turn) returns a sweep's largest change;
/// stop once it is below `opts.tol`, on `NaN`, or after `opts.max_sweeps`.
fn gauss_seidel_until_settled(opts: ViOptions, mut sweep: impl FnMut(bool) -> f64) -> ViStats {
    let mut stats = ViStats { sweeps: 0, last_change: f64::INFINITY, converged: false };
    while stats.sweeps < opts.max_sweeps {
        let change = sweep(stats.sweeps % 2 == 1);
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

fn value_iteration_gauss_seidel(
    t: &Transitions,
    reward: &[f64],
    gamma: f64,
    opts: ViOptions,
    v: &mut [f64],
) -> ViStats {
    let ns = t.n_states();
    let na = t.n_actions();
    gauss_seidel_until_settled(opts, |backward| match t {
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
    })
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

/// Value iteration from `V = 0`; returns the values and the statistics.
pub fn value_iteration_counted(t: &Transitions, reward: &[f64], gamma: f64, opts: ViOptions) -> (Vec<f64>, ViStats) {
    let mut v = vec![0.0; t.n_states()];
    let st = value_iteration(t, reward, gamma, opts, &mut v);
    (v, st)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::tests::random_rows;
    use crate::solve::tests::two_state;
    use crate::solve::{q_values, solve};

    #[test]
    fn self_loops_and_alternating_order_keep_the_fixed_point() {
        // Random dense and sparse MDPs: the result satisfies the Bellman equation (plain Jacobi backup).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for trial in 0..20 {
            let (ns, na) = (2 + trial % 7, 1 + trial % 3);
            let rows = random_rows(&mut rng, ns, na, 4);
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
    fn within_a_closed_set_matches_the_whole_mdp_there_and_leaves_the_rest() {
        // Random sparse MDPs on 12 states whose first 7 only lead among themselves (a closed set) and whose
        // other 5 lead anywhere.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..20 {
            let (ns, na, inner) = (12, 3, 7);
            let rows: Vec<Vec<(usize, f64)>> = (0..ns * na)
                .map(|r| {
                    let top = if r / na < inner { inner } else { ns };
                    let (a, b) = (rng.random_range(0..top), rng.random_range(0..top));
                    let p: f64 = rng.random_range(0.1..0.9);
                    if a == b {
                        vec![(a, 1.0)]
                    } else {
                        vec![(a, p), (b, 1.0 - p)]
                    }
                })
                .collect();
            let t = Transitions::sparse(ns, na, rows).unwrap();
            let r: Vec<f64> = (0..ns).map(|_| rng.random::<f64>()).collect();
            let opts = ViOptions::with_tol(1e-12);
            let (whole, _) = value_iteration_counted(&t, &r, 0.9, opts);
            let mut v = vec![-5.0; ns];
            let closed: Vec<usize> = (0..inner).collect();
            let st = value_iteration_within(&t, &r, 0.9, opts, &mut v, &closed);
            assert!(st.converged);
            for s in 0..inner {
                assert!((v[s] - whole[s]).abs() < 1e-9, "state {s}: {} vs {}", v[s], whole[s]);
            }
            assert!(v[inner..].iter().all(|&x| x == -5.0), "states outside the set are left alone");
        }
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
