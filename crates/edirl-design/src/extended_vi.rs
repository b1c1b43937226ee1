//! Extended value iteration for structured environment sets (paper appendix, "Extended Value Iteration for
//! Structured Environments").
//!
//! Keeps one value function per belief sample and one for the belief's mean, all for the environment being
//! built. Each sweep visits every state `s` and installs the choice `T_s ∈ 𝒯_s` that maximises
//! `E_r[max_a T_{s,a}.V_r] - max_b T_{s,b}.V_r̄` (the reward terms cancel), then updates the values at `s`
//! (Gauss-Seidel). The greedy choices need not settle: the authors' version often stops at its sweep cap while
//! still switching. Here the loop stops on convergence (no choice changed and no value moved more than `tol`),
//! on a cycle (a choice vector seen at the end of an earlier sweep comes back after others), or at the cap, and
//! then returns the environment with the highest *exact* Bayesian regret among those it visited at sweep ends,
//! the base environment included. So the result never has lower exact regret than the base.
//!
//! Layout: values are stored state-major with the samples contiguous (`vals[s' * stride + i]`, `n + 1` lanes, the
//! mean last), so a backup `T_{s,a}.V` for all samples at once is a sum of `axpy`s over contiguous lanes, which
//! the compiler vectorises. Cost per sweep: `sum_s |𝒯_s| * A * nnz(row) * (n + 1)` multiply-adds.

use crate::polish::{polish, PolishOptions, PolishResult};
use crate::regret::{bayesian_regret, RegretOptions};
use edirl_birl::Belief;
use edirl_envset::{EnvId, StructuredSet};
use edirl_mdp::{value_iteration, PolicySolver, ViOptions};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of extended value iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EviOptions {
    /// Converged when a sweep changes no choice and no value by more than this.
    pub tol: f64,
    pub max_sweeps: usize,
    /// How many distinct visited environments (the most recent ones) are re-scored exactly, besides the base.
    pub max_evaluated: usize,
    #[serde(default)]
    pub regret: RegretOptions,
    /// The local search run on the result ([`crate::polish`]); [`PolishOptions::OFF`] gives the paper's
    /// algorithm alone.
    #[serde(default)]
    pub polish: PolishOptions,
}

impl Default for EviOptions {
    fn default() -> Self {
        EviOptions {
            tol: 1e-6,
            max_sweeps: 200,
            max_evaluated: 16,
            regret: RegretOptions::default(),
            polish: PolishOptions::default(),
        }
    }
}

/// How extended value iteration ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EviStop {
    Converged,
    Cycled,
    SweepCap,
}

/// The outcome of extended value iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EviResult {
    /// The chosen environment's choice vector and id.
    pub choice: Vec<usize>,
    pub id: EnvId,
    /// Its exact `min_pi BR`.
    pub regret: f64,
    pub sweeps: usize,
    pub stop: EviStop,
    /// Every environment the sweeps visited and that was scored exactly, with its regret (base first).
    pub evaluated: Vec<(EnvId, f64)>,
    /// What the polish step did, if it ran (`choice`, `id` and `regret` above are then its result).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polish: Option<PolishResult>,
}

/// The state of the sweeps: values for all samples and the mean, and the current choice vector.
pub struct EviState<'a> {
    set: &'a StructuredSet,
    /// `rewards[i * S + s]`, the mean last.
    rewards: Vec<f64>,
    /// `vals[s * stride + i]`; lanes `w..stride` are padding (kept at zero) so that rows are whole blocks of
    /// [`LANES`].
    vals: Vec<f64>,
    /// Samples plus the mean.
    w: usize,
    stride: usize,
    gamma: f64,
    pub choice: Vec<usize>,
    acc: Vec<f64>,
    best_q: Vec<f64>,
    cand_q: Vec<f64>,
    /// For dense choice sets: every choice as a row-major `A x S` matrix (`dense[s][k]`), so that a backup for
    /// all samples is one small register-blocked matrix product `(A x S) . (S x w)` ([`dense_backup`]).
    dense: Option<Vec<Vec<Vec<f64>>>>,
}

impl<'a> EviState<'a> {
    /// Pre-train every value function on the base environment.
    pub fn new(set: &'a StructuredSet, belief: &Belief, gamma: f64, vi_tol: f64) -> Self {
        let ns = set.n_states();
        let n = belief.len();
        let w = n + 1;
        let mean = belief.mean();
        let mut rewards = Vec::with_capacity(w * ns);
        for r in &belief.samples {
            rewards.extend_from_slice(r);
        }
        rewards.extend_from_slice(&mean);
        let base = set.compose(&set.base()).expect("the base choice is valid");
        let vi = ViOptions { tol: vi_tol, max_sweeps: 1_000_000, ..Default::default() };
        let mut v_mean = vec![0.0; ns];
        // As in `bayesian_regret`: policy iteration from the mean's policy on stochastic environments.
        let mut mean_solver = PolicySolver::suits(&base).then(PolicySolver::default);
        match &mut mean_solver {
            Some(ps) => {
                ps.solve(&base, &mean, gamma, &mut v_mean, 100);
            }
            None => {
                value_iteration(&base, &mean, gamma, vi, &mut v_mean);
            }
        }
        let stride = w.div_ceil(LANES) * LANES;
        let mut vals = vec![0.0; ns * stride];
        let mut v = vec![0.0; ns];
        for i in 0..w {
            v.copy_from_slice(&v_mean);
            let r = &rewards[i * ns..(i + 1) * ns];
            match &mean_solver {
                Some(ps) => {
                    ps.clone().solve(&base, r, gamma, &mut v, 100);
                }
                None => {
                    value_iteration(&base, r, gamma, vi, &mut v);
                }
            }
            for s in 0..ns {
                vals[s * stride + i] = v[s];
            }
        }
        let na = set.n_actions();
        let n_choices = set.n_choices();
        let nnz: usize = (0..ns)
            .map(|s| {
                (0..n_choices[s]).map(|k| set.choice(s, k).rows.iter().map(Vec::len).sum::<usize>()).sum::<usize>()
            })
            .sum();
        let total: usize = n_choices.iter().sum::<usize>() * na * ns;
        let dense = (nnz as f64 > 0.25 * total as f64).then(|| {
            (0..ns)
                .map(|s| {
                    (0..n_choices[s])
                        .map(|k| {
                            let mut m = vec![0.0; na * ns];
                            for (a, row) in set.choice(s, k).rows.iter().enumerate() {
                                for &(j, p) in row {
                                    m[a * ns + j] += p;
                                }
                            }
                            m
                        })
                        .collect()
                })
                .collect()
        });
        EviState {
            set,
            rewards,
            vals,
            w,
            gamma,
            choice: set.base(),
            stride,
            acc: vec![0.0; stride],
            best_q: vec![0.0; stride],
            cand_q: vec![0.0; stride],
            dense,
        }
    }

    /// `max_a T^k_{s,a}.V_i` for every `i` into `out`.
    #[inline(always)]
    fn backup(&mut self, s: usize, k: usize, into_best: bool) {
        let w = self.stride;
        let out = if into_best { &mut self.best_q } else { &mut self.cand_q };
        out.iter_mut().for_each(|x| *x = f64::NEG_INFINITY);
        if let Some(dense) = &self.dense {
            let (na, ns) = (self.set.n_actions(), self.set.n_states());
            dense_backup(&dense[s][k], na, ns, &self.vals, w, out);
            return;
        }
        for row in &self.set.choice(s, k).rows {
            self.acc.iter_mut().for_each(|x| *x = 0.0);
            for &(j, p) in row {
                axpy(&mut self.acc, p, &self.vals[j * w..(j + 1) * w]);
            }
            for (o, &a) in out.iter_mut().zip(&self.acc) {
                *o = o.max(a);
            }
        }
    }

    /// The design objective of a backup: `gamma * (mean_i q_i - q_mean)`.
    fn objective(&self, q: &[f64]) -> f64 {
        let n = self.w - 1;
        let mean_samples = q[..n].iter().sum::<f64>() / n as f64;
        self.gamma * (mean_samples - q[n])
    }

    /// One sweep over the states. Returns (largest value change, whether any choice changed).
    ///
    /// Dispatched at run time to an AVX2 build of the same code where the CPU has it (identical results: no
    /// fused multiply-adds are formed, only wider vectors).
    pub fn sweep(&mut self) -> (f64, bool) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                return unsafe { self.sweep_avx2() };
            }
        }
        self.sweep_impl()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn sweep_avx2(&mut self) -> (f64, bool) {
        self.sweep_impl()
    }

    #[inline(always)]
    fn sweep_impl(&mut self) -> (f64, bool) {
        let ns = self.set.n_states();
        let n_choices = self.set.n_choices();
        let w = self.w;
        let mut max_change = 0.0f64;
        let mut changed = false;
        #[allow(clippy::needless_range_loop)]
        for s in 0..ns {
            // The current choice first: another must beat it strictly to be installed (damps flip-flopping on
            // ties).
            let cur = self.choice[s];
            self.backup(s, cur, true);
            let mut best = self.objective(&self.best_q);
            let mut best_k = cur;
            let tie = 1e-12 * (1.0 + best.abs());
            for k in 0..n_choices[s] {
                if k == cur {
                    continue;
                }
                self.backup(s, k, false);
                let score = self.objective(&self.cand_q);
                if score > best + tie {
                    best = score;
                    best_k = k;
                    std::mem::swap(&mut self.best_q, &mut self.cand_q);
                }
            }
            if best_k != cur {
                self.choice[s] = best_k;
                changed = true;
            }
            let stride = self.stride;
            for i in 0..w {
                let nv = self.rewards[i * ns + s] + self.gamma * self.best_q[i];
                let old = &mut self.vals[s * stride + i];
                max_change = max_change.max((nv - *old).abs());
                *old = nv;
            }
        }
        (max_change, changed)
    }
}

/// Lanes per register block of [`dense_backup`].
const LANES: usize = 8;

/// `out[i] = max_a sum_j m[a][j] vals[j][i]` for a row-major `A x S` matrix `m` and `S x w` values.
///
/// Register-blocked: for each block of [`LANES`] samples, the `A x LANES` accumulators stay in registers while
/// the successors stream past, and each (action, successor) pair costs one broadcast multiply-add per block.
/// This was measured faster than matrixmultiply's dgemm here, whose packing dominates at `A = 4`. Multiply-adds
/// are fused (`mul_add`): with FMA hardware (checked at run time) that is one instruction, elsewhere a slower
/// but identical software fma, so results do not depend on the CPU.
fn dense_backup(m: &[f64], na: usize, ns: usize, vals: &[f64], w: usize, out: &mut [f64]) {
    macro_rules! dispatch {
        ($($a:literal)*) => {
            match na {
                $($a => {
                    #[cfg(target_arch = "x86_64")]
                    {
                        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                            unsafe { dense_backup_fma::<$a>(m, ns, vals, w, out) };
                            return;
                        }
                    }
                    dense_backup_impl::<$a>(m, ns, vals, w, out)
                })*
                _ => dense_backup_any(m, na, ns, vals, w, out),
            }
        };
    }
    dispatch!(1 2 3 4 5 6 7 8)
}

/// AVX2/FMA kernel: blocks of 8 samples in two 256-bit registers per action. Each lane computes exactly the
/// same sequence of fused multiply-adds as [`dense_backup_impl`], so both give identical results.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dense_backup_fma<const A: usize>(m: &[f64], ns: usize, vals: &[f64], w: usize, out: &mut [f64]) {
    use std::arch::x86_64::*;
    assert!(m.len() >= A * ns && vals.len() >= ns * w && out.len() >= w);
    let mut c = 0;
    while c + LANES <= w {
        let mut acc0 = [_mm256_setzero_pd(); A];
        let mut acc1 = [_mm256_setzero_pd(); A];
        for j in 0..ns {
            // SAFETY: j * w + c + 8 <= ns * w (c + 8 <= w), and a * ns + j < A * ns, checked by the assert.
            let p = vals.as_ptr().add(j * w + c);
            let v0 = _mm256_loadu_pd(p);
            let v1 = _mm256_loadu_pd(p.add(4));
            for a in 0..A {
                let b = _mm256_set1_pd(*m.get_unchecked(a * ns + j));
                acc0[a] = _mm256_fmadd_pd(b, v0, acc0[a]);
                acc1[a] = _mm256_fmadd_pd(b, v1, acc1[a]);
            }
        }
        let (mut mx0, mut mx1) = (acc0[0], acc1[0]);
        for a in 1..A {
            mx0 = _mm256_max_pd(mx0, acc0[a]);
            mx1 = _mm256_max_pd(mx1, acc1[a]);
        }
        _mm256_storeu_pd(out.as_mut_ptr().add(c), mx0);
        _mm256_storeu_pd(out.as_mut_ptr().add(c + 4), mx1);
        c += LANES;
    }
    dense_backup_lanes(m, A, ns, vals, w, c, out);
}

/// Portable kernel with the same arithmetic as [`dense_backup_fma`].
#[inline(always)]
fn dense_backup_impl<const A: usize>(m: &[f64], ns: usize, vals: &[f64], w: usize, out: &mut [f64]) {
    dense_backup_lanes(m, A, ns, vals, w, 0, out);
}

/// Lanes `from..w`, one at a time.
#[inline(always)]
fn dense_backup_lanes(m: &[f64], na: usize, ns: usize, vals: &[f64], w: usize, from: usize, out: &mut [f64]) {
    for i in from..w {
        let mut best = f64::NEG_INFINITY;
        for a in 0..na {
            let mut q = 0.0f64;
            for j in 0..ns {
                q = m[a * ns + j].mul_add(vals[j * w + i], q);
            }
            best = best.max(q);
        }
        out[i] = best;
    }
}

/// The same product for any number of actions (no register blocking).
fn dense_backup_any(m: &[f64], na: usize, ns: usize, vals: &[f64], w: usize, out: &mut [f64]) {
    dense_backup_lanes(m, na, ns, vals, w, 0, out);
}

/// `y += a * x`, written so that it vectorises.
#[inline(always)]
fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Run extended value iteration, take the best environment it visited by exact Bayesian regret, and polish it
/// (unless `opts.polish` is off).
pub fn extended_value_iteration(
    set: &StructuredSet,
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    opts: EviOptions,
) -> EviResult {
    let mut st = EviState::new(set, belief, gamma, opts.regret.vi_tol);
    // Choice vectors at the end of sweeps where some choice changed.
    let mut history: Vec<Vec<usize>> = Vec::new();
    let mut stop = EviStop::SweepCap;
    let mut sweeps = 0;
    while sweeps < opts.max_sweeps {
        let (change, changed) = st.sweep();
        sweeps += 1;
        if changed {
            if history.iter().any(|h| h == &st.choice) {
                history.push(st.choice.clone());
                stop = EviStop::Cycled;
                break;
            }
            history.push(st.choice.clone());
        } else if change < opts.tol {
            stop = EviStop::Converged;
            break;
        }
    }
    // Exact re-scoring: the base, then the most recent distinct visited environments.
    let mut cands: Vec<Vec<usize>> = vec![set.base()];
    for h in history.iter().rev() {
        if cands.len() > opts.max_evaluated {
            break;
        }
        if !cands.contains(h) {
            cands.push(h.clone());
        }
    }
    if !cands.contains(&st.choice) {
        cands.push(st.choice.clone());
    }
    let scores: Vec<f64> = cands
        .par_iter()
        .map(|c| {
            let t = set.compose(c).expect("visited choices are valid");
            bayesian_regret(&t, belief, gamma, initial, opts.regret).regret
        })
        .collect();
    let mut best = 0;
    for (i, &sc) in scores.iter().enumerate() {
        if sc > scores[best] {
            best = i;
        }
    }
    let evaluated = cands.iter().zip(&scores).map(|(c, &s)| (set.id_of(c), s)).collect();
    let (choice, regret, polished) = if opts.polish.enabled() {
        let p = polish(set, belief, gamma, initial, &cands[best], scores[best], opts.polish, opts.regret);
        (p.choice.clone(), p.regret, Some(p))
    } else {
        (cands[best].clone(), scores[best], None)
    };
    EviResult { id: set.id_of(&choice), choice, regret, sweeps, stop, evaluated, polish: polished }
}
