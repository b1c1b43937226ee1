//! Polish after extended value iteration: local search over single-state changes, scored by exact Bayesian
//! regret.
//!
//! Extended VI's greedy per-state objective `E_r[max_a T_{s,a}.V_r] - max_b T_{s,b}.V_r̄` weighs every sample's
//! backup at `s` equally, while a change at `s` moves sample `i`'s value at the start in proportion to how often
//! its optimal policy visits `s`. So its fixed points (or cycles) need not be the maximin. The polish step starts
//! from extended VI's environment and repeatedly moves to the best environment that differs from the current one
//! in a single state's choice, by *exact* `min_pi BR`, until no single change improves it (a local maximum of
//! the exact objective, never below where it started).
//!
//! A pass scores every single-state change exactly when there are at most [`PolishOptions::max_evals`] of them
//! (tiny sets). On larger sets it first ranks them by a first-order estimate of the regret change,
//! `sum_i w_i d_i(s) gamma (max_a T'_{s,a}.V_i - max_a T_{s,a}.V_i)` (weights `1/n` for the samples and `-1` for
//! the mean, `d_i` the discounted occupancy of sample `i`'s optimal policy from the initial distribution), and
//! scores the best `max_evals` exactly. Cost per pass: one exact regret for the current environment (values and
//! occupancies for the screen) plus `max_evals` exact regrets, scored in parallel. On stochastic sets the pass
//! keeps the current environment's policy-iteration solvers ([`BeliefSolvers`]) and scores each neighbour, which
//! differs in one or two states, by low-rank updates of their inverses (`PolicySolver::solve_variant`): exact,
//! at a fraction of a from-scratch regret's cost.

use crate::regret::{bayesian_regret, belief_values, BeliefSolvers, RegretOptions};
use edirl_birl::Belief;
use edirl_envset::StructuredSet;
use edirl_mdp::transitions::dense_dot;
use edirl_mdp::{greedy_policy, q_values, Transitions};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the polish step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolishOptions {
    /// Improvement passes at most; 0 turns polishing off.
    pub max_passes: usize,
    /// Single-state changes scored exactly per pass: all of them when there are at most this many, else the
    /// most promising by the first-order screen (see the module docs). At least 1 when polishing.
    pub max_evals: usize,
}

impl Default for PolishOptions {
    fn default() -> Self {
        PolishOptions { max_passes: 4, max_evals: 12 }
    }
}

impl PolishOptions {
    /// No polishing: extended VI's result as it is.
    pub const OFF: PolishOptions = PolishOptions { max_passes: 0, max_evals: 0 };

    /// Whether any pass runs.
    pub fn enabled(&self) -> bool {
        self.max_passes > 0 && self.max_evals > 0
    }
}

/// The outcome of polishing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolishResult {
    /// Where the search started (extended VI's best) and that environment's exact regret.
    pub start: Vec<usize>,
    pub start_regret: f64,
    pub choice: Vec<usize>,
    /// Its exact `min_pi BR`.
    pub regret: f64,
    /// Passes run (the last one found no improvement unless the cap was hit).
    pub passes: usize,
    /// Improving moves made.
    pub moves: usize,
    /// Environments scored exactly (the current one of each pass included).
    pub evaluated: usize,
}

/// Local search from `start` (whose exact regret is `start_regret`) over single-state changes; see the module
/// docs. Deterministic: candidates are ranked and tie-broken by (state, choice) order, and the parallel scoring
/// collects results in that order, so the result does not depend on the thread count.
#[allow(clippy::too_many_arguments)]
pub fn polish(
    set: &StructuredSet,
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    start: &[usize],
    start_regret: f64,
    opts: PolishOptions,
    regret: RegretOptions,
) -> PolishResult {
    let n_choices = set.n_choices();
    let mut cur = start.to_vec();
    let mut cur_regret = start_regret;
    let mut out = PolishResult {
        start: start.to_vec(),
        start_regret,
        choice: cur.clone(),
        regret: cur_regret,
        passes: 0,
        moves: 0,
        evaluated: 0,
    };
    if !opts.enabled() {
        return out;
    }
    // Exact regret of each candidate (a list of (state, choice) changes from `cur`), in parallel, in order. On
    // stochastic sets, from the solvers of the current environment (`solvers`, one per pass): a candidate
    // differs from it in one or two states, so each sample's solve is a low-rank update of its kept inverse.
    let score = |cur: &[usize], solvers: Option<&BeliefSolvers>, cands: &[Vec<(usize, usize)>]| -> Vec<f64> {
        cands
            .par_iter()
            .map(|m| {
                let mut c = cur.to_vec();
                for &(s, k) in m {
                    c[s] = k;
                }
                let t = set.compose(&c).expect("polish choices are valid");
                match solvers {
                    Some(b) => {
                        let dirty: Vec<usize> = m.iter().map(|&(s, _)| s).collect();
                        b.regret_of_variant(&t, &dirty, belief, gamma, initial).regret
                    }
                    None => bayesian_regret(&t, belief, gamma, initial, regret).regret,
                }
            })
            .collect()
    };
    // The first strictly better candidate among the best (ties keep the earlier one).
    let best_of = |scored: &[f64], cur_regret: f64| -> Option<usize> {
        let mut best: Option<usize> = None;
        for (i, &r) in scored.iter().enumerate() {
            if r > best.map_or(cur_regret, |b| scored[b]) {
                best = Some(i);
            }
        }
        best
    };
    while out.passes < opts.max_passes {
        out.passes += 1;
        let mut moves: Vec<(usize, usize)> = Vec::new();
        for (s, &c) in cur.iter().enumerate() {
            moves.extend((0..n_choices[s]).filter(|&k| k != c).map(|k| (s, k)));
        }
        if moves.is_empty() {
            break;
        }
        let t_cur = set.compose(&cur).expect("polish choices are valid");
        let solvers = BeliefSolvers::new(t_cur.clone(), belief, gamma);
        if moves.len() > opts.max_evals {
            let t = t_cur;
            let vals = match &solvers {
                Some(b) => b.values(),
                None => belief_values(&t, belief, gamma, regret),
            };
            out.evaluated += 1;
            let occupancy = solvers.as_ref().and_then(|b| b.occupancies(gamma, initial));
            let scores = screen(set, &t, belief, &vals, occupancy, gamma, initial, &moves);
            let mut order: Vec<usize> = (0..moves.len()).collect();
            // Highest estimate first; the sort is stable, so ties keep (state, choice) order.
            order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
            order.truncate(opts.max_evals);
            order.sort_unstable();
            moves = order.into_iter().map(|i| moves[i]).collect();
        }
        let singles: Vec<Vec<(usize, usize)>> = moves.iter().map(|&m| vec![m]).collect();
        let scored = score(&cur, solvers.as_ref(), &singles);
        out.evaluated += singles.len();
        // Strict improvement of a deterministic score: the walk cannot revisit an environment.
        if let Some(b) = best_of(&scored, cur_regret) {
            let (s, k) = moves[b];
            cur[s] = k;
            cur_regret = scored[b];
            out.moves += 1;
            continue;
        }
        // A local maximum over the single changes scored: try pairs of them in different states, the pairs
        // whose two exact gains add up to the most first (two changes that each lose a little can win together).
        if out.passes >= opts.max_passes {
            break;
        }
        out.passes += 1;
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for i in 0..moves.len() {
            for j in i + 1..moves.len() {
                if moves[i].0 != moves[j].0 {
                    pairs.push((scored[i] + scored[j], i, j));
                }
            }
        }
        pairs.sort_by(|a, b| b.0.total_cmp(&a.0));
        pairs.truncate(opts.max_evals);
        let cands: Vec<Vec<(usize, usize)>> = pairs.iter().map(|&(_, i, j)| vec![moves[i], moves[j]]).collect();
        let scored = score(&cur, solvers.as_ref(), &cands);
        out.evaluated += cands.len();
        let Some(b) = best_of(&scored, cur_regret) else { break };
        for &(s, k) in &cands[b] {
            cur[s] = k;
        }
        cur_regret = scored[b];
        out.moves += 1;
    }
    out.choice = cur;
    out.regret = cur_regret;
    out
}

/// First-order estimates of the regret change of each single-state change `(s, k)` from `t` (see the module
/// docs). `known`: the lanes' occupancies (samples, then the mean) if already known exactly (stochastic
/// sets, from the kept solvers' inverses); otherwise each lane's greedy policy is read off its values and its
/// occupancy found by fixed-point iteration.
#[allow(clippy::too_many_arguments)]
fn screen(
    set: &StructuredSet,
    t: &Transitions,
    belief: &Belief,
    vals: &crate::regret::BeliefValues,
    known: Option<Vec<Vec<f64>>>,
    gamma: f64,
    initial: &[f64],
    moves: &[(usize, usize)],
) -> Vec<f64> {
    let n = belief.len();
    let mean = belief.mean();
    // Lane i < n: sample i; lane n: the mean. Each lane: (values, reward, weight).
    let lanes: Vec<(&[f64], &[f64], f64)> = vals
        .samples
        .iter()
        .zip(&belief.samples)
        .map(|(v, r)| (v.as_slice(), r.as_slice(), 1.0 / n as f64))
        .chain(std::iter::once((vals.mean.as_slice(), mean.as_slice(), -1.0)))
        .collect();
    let occupancy: Vec<Vec<f64>> = known.unwrap_or_else(|| {
        lanes
            .par_iter()
            .map(|(v, r, _)| {
                let pi = greedy_policy(&q_values(t, r, gamma, v), t.n_actions());
                occupancy(t, &pi, gamma, initial)
            })
            .collect()
    });
    // `max_a T_{s,a}.V` of every lane at every state a move touches: it does not depend on the choice moved to.
    let ns = t.n_states();
    let mut touched = vec![false; ns];
    moves.iter().for_each(|&(s, _)| touched[s] = true);
    let old: Vec<Option<Vec<f64>>> = (0..ns)
        .into_par_iter()
        .map(|s| {
            touched[s].then(|| {
                lanes
                    .iter()
                    .zip(&occupancy)
                    .map(|((v, _, _), d)| {
                        // Lanes that never visit `s` contribute nothing (mazes: most of them).
                        if d[s] == 0.0 {
                            return 0.0;
                        }
                        (0..t.n_actions()).map(|a| t.expect(s, a, v)).fold(f64::NEG_INFINITY, f64::max)
                    })
                    .collect()
            })
        })
        .collect();
    moves
        .par_iter()
        .map(|&(s, k)| {
            let rows = &set.choice(s, k).rows;
            // Rows denser than a quarter of the states are expanded once, so each lane's backups are contiguous
            // dot products (vectorised) instead of gathers; sparse ones (mazes) stay as they are.
            let dense: Option<Vec<Vec<f64>>> = rows.iter().any(|r| r.len() * 4 > ns).then(|| {
                rows.iter()
                    .map(|r| {
                        let mut d = vec![0.0; ns];
                        r.iter().for_each(|&(j, p)| d[j] += p);
                        d
                    })
                    .collect()
            });
            let old = old[s].as_ref().expect("every moved state is touched");
            lanes
                .iter()
                .zip(&occupancy)
                .zip(old)
                .map(|(((v, _, w), d), &old)| {
                    if d[s] == 0.0 {
                        return 0.0;
                    }
                    let new = match &dense {
                        Some(dr) => dr.iter().map(|row| dense_dot(row, v)).fold(f64::NEG_INFINITY, f64::max),
                        None => rows
                            .iter()
                            .map(|row| row.iter().map(|&(j, p)| p * v[j]).sum::<f64>())
                            .fold(f64::NEG_INFINITY, f64::max),
                    };
                    w * d[s] * gamma * (new - old)
                })
                .sum()
        })
        .collect()
}

/// Discounted state occupancy `d = omega^T (I - gamma P_pi)^{-1}` of a deterministic policy, by fixed-point
/// iteration (accurate to about 1e-6 of its total mass `1 / (1 - gamma)`: enough for a ranking).
fn occupancy(t: &Transitions, pi: &[usize], gamma: f64, initial: &[f64]) -> Vec<f64> {
    let ns = t.n_states();
    let mut d = initial.to_vec();
    let mut next = vec![0.0; ns];
    let tol = 1e-6 / (1.0 - gamma);
    for _ in 0..10_000 {
        next.copy_from_slice(initial);
        for (s, &a) in pi.iter().enumerate() {
            let m = gamma * d[s];
            if m == 0.0 {
                continue;
            }
            match t.row(s, a) {
                // Dense rows as one vectorised axpy (adding `m * 0.0` leaves every entry as it is).
                edirl_mdp::Row::Dense(p) => next.iter_mut().zip(p).for_each(|(n, &x)| *n += m * x),
                row => row.iter().for_each(|(j, p)| next[j] += m * p),
            }
        }
        let change = d.iter().zip(&next).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        std::mem::swap(&mut d, &mut next);
        if change < tol {
            break;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use edirl_envset::StateChoice;
    use edirl_mdp::point_mass;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn row(rng: &mut ChaCha8Rng, ns: usize) -> Vec<f64> {
        let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>().powi(2)).collect();
        let z: f64 = w.iter().sum();
        w.iter().map(|x| x / z).collect()
    }

    /// A dense set whose alternative at every state is its base rows moved by `eps` towards random rows.
    fn near_base_set(seed: u64, ns: usize, na: usize, eps: f64) -> StructuredSet {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let choices = (0..ns)
            .map(|_| {
                let base: Vec<Vec<f64>> = (0..na).map(|_| row(&mut rng, ns)).collect();
                let alt: Vec<Vec<f64>> = base
                    .iter()
                    .map(|b| {
                        let o = row(&mut rng, ns);
                        b.iter().zip(&o).map(|(x, y)| (1.0 - eps) * x + eps * y).collect()
                    })
                    .collect();
                let block = |rows: &[Vec<f64>]| StateChoice {
                    label: None,
                    rows: rows.iter().map(|r| r.iter().cloned().enumerate().collect()).collect(),
                };
                vec![block(&base), block(&alt)]
            })
            .collect();
        StructuredSet::new(ns, na, choices).unwrap()
    }

    fn belief(seed: u64, ns: usize, n: usize) -> Belief {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 77);
        Belief::new((0..n).map(|_| (0..ns).map(|_| rng.random::<f64>()).collect()).collect()).unwrap()
    }

    const EXACT: RegretOptions = RegretOptions { vi_tol: 1e-12 };

    #[test]
    fn screen_is_the_first_order_regret_change() {
        // For small changes the estimate must match the exact change to first order: a wrong occupancy, weight
        // or sign would be off by far more than the 5% allowed here.
        let (ns, na, gamma) = (6, 3, 0.9);
        let init = point_mass(ns, 0);
        let mut checked = 0;
        for seed in 0..5 {
            let set = near_base_set(seed, ns, na, 1e-3);
            let b = belief(seed, ns, 10);
            let base = set.base();
            let t = set.compose(&base).unwrap();
            let vals = belief_values(&t, &b, gamma, EXACT);
            let r0 = vals.regret(&init).regret;
            let moves: Vec<(usize, usize)> = (0..ns).map(|s| (s, 1)).collect();
            // Occupancies by fixed-point iteration, and exact ones from the kept solvers' inverses.
            let known = BeliefSolvers::new(t.clone(), &b, gamma).and_then(|x| x.occupancies(gamma, &init));
            assert!(known.is_some(), "stochastic sets keep their inverses");
            let iterated = screen(&set, &t, &b, &vals, None, gamma, &init, &moves);
            let from_inverses = screen(&set, &t, &b, &vals, known, gamma, &init, &moves);
            for (i, &(s, k)) in moves.iter().enumerate() {
                let mut c = base.clone();
                c[s] = k;
                let exact = bayesian_regret(&set.compose(&c).unwrap(), &b, gamma, &init, EXACT).regret - r0;
                if exact.abs() > 1e-7 {
                    for e in [iterated[i], from_inverses[i]] {
                        assert!((e - exact).abs() <= 0.05 * exact.abs(), "seed {seed}, state {s}: {e} vs {exact}");
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked >= 20, "{checked}");
    }

    #[test]
    fn off_returns_the_start_and_polish_never_lowers_the_regret() {
        let (ns, na, gamma) = (5, 2, 0.9);
        let init = point_mass(ns, 0);
        let set = near_base_set(3, ns, na, 0.8);
        let b = belief(3, ns, 12);
        let start = set.base();
        let r0 = bayesian_regret(&set.compose(&start).unwrap(), &b, gamma, &init, EXACT).regret;
        let off = polish(&set, &b, gamma, &init, &start, r0, PolishOptions::OFF, EXACT);
        assert_eq!((off.choice.clone(), off.regret, off.evaluated), (start.clone(), r0, 0));
        // The screened path (fewer exact scores per pass than there are single changes) and the full one.
        for max_evals in [2, 24] {
            let p = polish(&set, &b, gamma, &init, &start, r0, PolishOptions { max_passes: 20, max_evals }, EXACT);
            assert!(p.regret >= r0);
            let again = bayesian_regret(&set.compose(&p.choice).unwrap(), &b, gamma, &init, EXACT).regret;
            assert_eq!(again, p.regret, "the reported regret is the chosen environment's");
            assert!(p.moves <= p.passes && p.passes <= 20);
            if max_evals == 2 {
                assert!(p.evaluated <= p.passes * 3, "{p:?}");
            }
        }
    }
}
