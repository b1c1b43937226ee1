//! Multi-environment Bayesian IRL by Metropolis-Hastings (paper Section 5.1, after Ramachandran & Amir 2007).
//!
//! One step: propose `r'` from a random walk (with its Hastings correction where it is not symmetric), solve
//! every distinct environment's `V*_{r'}`, and accept with probability `min(1, P(D|r') P(r') / (P(D|r) P(r)))`,
//! all in log space. Where every environment has a policy solver (stochastic ones), the step uses delayed
//! acceptance (Christen & Fox 2005): the proposal is first screened with the likelihood under the current optimal
//! policies' values at `r'` (one cached-inverse evaluation per environment, exact while those policies stay
//! optimal), and only a proposal that passes is solved exactly and put to a second, correcting test, so that the
//! chain still targets the exact posterior (checked against exact enumeration and quadrature in
//! `tests/inference.rs`). The default move is Gaussian, reflected at the bounds of a uniform prior (symmetric, and
//! irreducible on the box), so the chain targets the posterior of the continuous prior; the paper's `±step`
//! grid move is kept as an option but is lattice-restricted (see [`crate::prior::MoveKind::Grid`]). With
//! Gaussian moves every step also makes an exact Gibbs move along `(1, ..., 1)` on the states the data can
//! inform ([`Likelihood::relevant_states`]; the likelihood is constant along that line, so this needs no solve),
//! the other states' rewards are fresh prior draws in every kept sample, and burn-in sets one move scale per
//! coordinate (proportional to its spread) besides the common step. From the last quarter of burn-in on, the
//! reward move is by default the *block move* ([`Proposal::block_prob`](crate::Proposal)): coordinates that
//! burn-in found correlated move together at the scale of their conditional law, reflected exactly at the box
//! (a random walk one coordinate at a time crawls along a correlated pair's ridge).
//! With joint inference of the expert's inverse temperature ([`BetaInference`]), some steps move beta alone (a
//! reflected random walk, no solve), and every step also makes a scale move along the likelihood's ridge
//! `(r, beta) -> (m + c (r - m), beta / c)`, which needs no solve either; both move sizes adapt during burn-in.
//! The data identify only `beta` times the reward's scale, so under a bounded prior beta's posterior sits at or
//! above the truth (see the tests in `tests/inference.rs`, which check the joint posterior against quadrature).
//! Stochastic environments are solved exactly by policy iteration warm-started from the current state's policy
//! ([`PolicySolver`]: low-rank updates of a cached inverse, so a step usually costs one `O(S^2)` evaluation and
//! one improvement check); deterministic ones (mazes) by Gauss-Seidel value iteration from a lower bound.
//! The step size adapts only during burn-in, so the kept chain is a valid (time-homogeneous) Metropolis-Hastings
//! chain. Chains start dispersed (independent prior draws; with a warm start only the first chain starts there)
//! and run in parallel with rayon; each chain's random stream depends only on the seed and its index.

use crate::diagnostics::rank_rhat_and_bulk_ess;
use crate::likelihood::Likelihood;
use crate::posterior::{Belief, PosteriorSummary};
use crate::prior::{reflect, MoveKind, Prior, Proposal};
use crate::progress::Progress;
use crate::seed;
use edirl_mdp::{value_iteration, value_iteration_within, PolicySolver, SingleSuccessorStart, ViOptions};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Inference over the expert's inverse temperature: uniform prior on `[lo, hi]`, a reflected random walk on beta
/// (its step adapted during burn-in from `step`) and a scale move along the likelihood's ridge (see the module).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BetaInference {
    pub lo: f64,
    pub hi: f64,
    /// Standard deviation of the random-walk move on beta.
    pub step: f64,
    /// Probability that a step proposes a new beta (with the reward fixed) instead of a new reward.
    #[serde(default = "default_beta_move")]
    pub move_prob: f64,
}

fn default_beta_move() -> f64 {
    0.2
}

/// Settings of one BIRL run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BirlConfig {
    /// Inverse temperature of the Boltzmann likelihood (the starting value when `infer_beta` is set).
    pub beta: f64,
    #[serde(default)]
    pub prior: Prior,
    #[serde(default)]
    pub proposal: Proposal,
    /// Steps per chain during burn-in (discarded; the step size adapts here).
    pub burn_in: usize,
    /// Steps per chain after burn-in.
    pub steps: usize,
    /// Keep every `thin`-th state after burn-in.
    #[serde(default = "one")]
    pub thin: usize,
    #[serde(default = "two")]
    pub chains: usize,
    /// Adapt the step size during burn-in towards `target_accept` (and, for Gaussian moves with at least 400
    /// burn-in steps, one scale per coordinate from its spread over the second and third quarters of burn-in).
    #[serde(default = "yes")]
    pub adapt: bool,
    #[serde(default = "default_target")]
    pub target_accept: f64,
    /// Value-iteration tolerance inside the likelihood.
    #[serde(default = "default_vi_tol")]
    pub vi_tol: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub infer_beta: Option<BetaInference>,
    /// Delayed acceptance (Christen & Fox 2005) where every environment has a policy solver: a proposal is first
    /// screened with the likelihood under the current optimal policies' values (one `O(S^2)` evaluation per
    /// environment, exact while those policies stay optimal) and solved exactly only if it passes; a second
    /// test makes the chain exact. Same posterior, fewer solves (about three in four proposals are rejected).
    #[serde(default = "yes")]
    pub delayed_acceptance: bool,
}

fn one() -> usize {
    1
}
fn two() -> usize {
    2
}
fn yes() -> bool {
    true
}
fn default_target() -> f64 {
    0.25
}
fn default_vi_tol() -> f64 {
    1e-7
}

impl Default for BirlConfig {
    fn default() -> Self {
        BirlConfig {
            beta: 20.0,
            prior: Prior::default(),
            proposal: Proposal::default(),
            burn_in: 2000,
            steps: 3000,
            thin: 1,
            chains: 2,
            adapt: true,
            target_accept: default_target(),
            vi_tol: default_vi_tol(),
            infer_beta: None,
            delayed_acceptance: true,
        }
    }
}

impl BirlConfig {
    pub fn validate(&self) -> Result<(), BirlError> {
        let bad = |m: String| Err(BirlError::Config(m));
        self.prior.validate().map_err(BirlError::Config)?;
        self.proposal.validate().map_err(BirlError::Config)?;
        if !(self.beta.is_finite() && self.beta > 0.0) {
            return bad(format!("beta: must be positive, got {}", self.beta));
        }
        if self.chains == 0 {
            return bad("chains: need at least one chain".into());
        }
        if self.thin == 0 {
            return bad("thin: must be at least 1".into());
        }
        if self.steps < self.thin {
            return bad(format!("steps: need at least thin = {} steps after burn-in", self.thin));
        }
        if !(self.vi_tol.is_finite() && self.vi_tol > 0.0) {
            return bad(format!("vi_tol: must be positive, got {}", self.vi_tol));
        }
        if !(0.0 < self.target_accept && self.target_accept < 1.0) {
            return bad(format!("target_accept: must lie in (0, 1), got {}", self.target_accept));
        }
        if let Some(b) = &self.infer_beta {
            if !(b.lo > 0.0 && b.lo < b.hi && b.hi.is_finite() && b.step > 0.0 && (0.0..1.0).contains(&b.move_prob)) {
                return bad("infer_beta: need 0 < lo < hi, step > 0, move_prob in [0, 1)".into());
            }
            if !(b.lo..=b.hi).contains(&self.beta) {
                return bad(format!(
                    "beta: starting value {} lies outside infer_beta's [{}, {}]",
                    self.beta, b.lo, b.hi
                ));
            }
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum BirlError {
    #[error("{0}")]
    Config(String),
    #[error("{0}")]
    Data(String),
    /// A stop was requested ([`edirl_core::interrupt`]) while the chains ran.
    #[error("interrupted")]
    Interrupted,
}

/// What one chain produced.
#[derive(Debug, Clone)]
pub struct ChainResult {
    pub samples: Vec<Vec<f64>>,
    pub betas: Vec<f64>,
    pub log_posterior: Vec<f64>,
    pub accepted: usize,
    pub proposed: usize,
    pub final_step: f64,
    pub best: (f64, Vec<f64>),
    /// Value-iteration sweeps spent, for profiling.
    pub sweeps: u64,
}

/// The result of a BIRL run: the empirical belief (all chains' kept samples, chain by chain) and its summary.
#[derive(Debug, Clone)]
pub struct BirlResult {
    pub belief: Belief,
    pub summary: PosteriorSummary,
    pub chains: Vec<ChainResult>,
}

/// The state of one chain.
struct State {
    r: Vec<f64>,
    beta: f64,
    /// `V*_r` per environment (the warm start for the next proposal).
    v: Vec<Vec<f64>>,
    /// Continuation values at visited states per environment (for cheap beta moves).
    qv: Vec<Vec<f64>>,
    /// Per single-successor environment (mazes), the greedy policy of `v`: the next proposal's solve starts
    /// from that policy's exact values, a lower bound of its `V*` (see `SingleSuccessorStart`).
    starts: Vec<SingleSuccessorStart>,
    ll: f64,
    lp: f64,
}

/// The log-likelihood of `r`, solving each environment with its policy solver if it has one (one evaluation
/// counted as one sweep) and otherwise by value iteration over `closed[e]`, the states its demonstrations reach.
#[allow(clippy::too_many_arguments)]
fn evaluate_with(
    lik: &Likelihood,
    vi: ViOptions,
    r: &[f64],
    beta: f64,
    st: &mut State,
    solvers: &mut [Option<PolicySolver>],
    closed: &[Vec<usize>],
    sweeps: &mut u64,
) -> f64 {
    let mut ll = 0.0;
    for (e, solver) in solvers.iter_mut().enumerate().take(lik.envs.len()) {
        let t = &lik.envs[e].transitions;
        match solver {
            Some(ps) => {
                *sweeps += ps.solve(t, r, lik.gamma, &mut st.v[e], 100) as u64;
                // The solver's last improvement check formed `T(s,a).V` at every state already.
                if ps.products().len() == lik.n_states * lik.n_actions {
                    lik.continuation_values_from_products(e, ps.products(), &mut st.qv[e]);
                    ll += lik.env_log_likelihood(e, &st.qv[e], beta);
                    continue;
                }
            }
            None => {
                // Deterministic (or large) environments, from a lower bound of V*_r, so that values only rise: a
                // warm start from the previous values must first walk stale high values down at rate gamma
                // (measured ~2x more sweeps than a cold start). On mazes the bound is the exact value of the
                // current state's greedy policy at r: while that policy stays optimal, one sweep confirms it.
                // Elsewhere (and for the first solve) min(r) / (1 - gamma).
                if !st.starts[e].start(t, r, lik.gamma, &mut st.v[e], &closed[e]) {
                    let lo = r.iter().cloned().fold(f64::INFINITY, f64::min) / (1.0 - lik.gamma);
                    st.v[e].iter_mut().for_each(|x| *x = lo);
                }
                // Only the states the demonstrations can reach matter (walls and cut-off cells do not).
                *sweeps += value_iteration_within(t, r, lik.gamma, vi, &mut st.v[e], &closed[e]).sweeps as u64;
                st.starts[e].remember_greedy(t, &st.v[e], &closed[e]);
            }
        }
        lik.continuation_values(e, &st.v[e], &mut st.qv[e]);
        ll += lik.env_log_likelihood(e, &st.qv[e], beta);
    }
    ll
}

/// The delayed-acceptance screen: the log-likelihood of `r` with each environment's values `V^pi_r` of the
/// policy `policies[e]` (the optimal policy of the state the move starts from), by `solvers[e]`'s cached inverse.
/// Equal to the exact log-likelihood when those policies are optimal for `r`. `None` if an evaluation fails
/// (not finite), in which case the step is decided without the screen.
#[allow(clippy::too_many_arguments)]
fn screen_log_likelihood(
    lik: &Likelihood,
    r: &[f64],
    beta: f64,
    policies: &[Vec<usize>],
    solvers: &mut [Option<PolicySolver>],
    v: &mut [Vec<f64>],
    qv: &mut [Vec<f64>],
    sweeps: &mut u64,
) -> Option<f64> {
    let mut ll = 0.0;
    for (e, solver) in solvers.iter_mut().enumerate() {
        let ps = solver.as_mut()?;
        let t = &lik.envs[e].transitions;
        if !ps.evaluate(t, r, lik.gamma, &policies[e], &mut v[e]) {
            return None;
        }
        *sweeps += 1;
        lik.continuation_values(e, &v[e], &mut qv[e]);
        ll += lik.env_log_likelihood(e, &qv[e], beta);
    }
    Some(ll)
}

fn run_chain(
    lik: &Likelihood,
    cfg: &BirlConfig,
    init: Option<&[f64]>,
    seed: u64,
    chain: usize,
    progress: &dyn Progress,
) -> ChainResult {
    let mut rng = seed::rng(seed, chain as u64);
    let ns = lik.n_states;
    let bounds = cfg.prior.bounds();
    let vi = ViOptions { tol: cfg.vi_tol, max_sweeps: 100_000, ..Default::default() };
    let ne = lik.envs.len();
    let closed: Vec<Vec<usize>> = (0..ne).map(|e| lik.closed_states(e)).collect();
    let mut r0: Vec<f64> = match init {
        // Only the first chain starts at the warm start; the others start from independent prior draws, so
        // that split R-hat compares dispersed starts and can flag a warm start the chains have not forgotten.
        Some(r) if chain == 0 => r.iter().map(|&x| bounds.map_or(x, |(lo, hi)| x.clamp(lo, hi))).collect(),
        _ => match cfg.proposal.kind {
            MoveKind::Grid => cfg.prior.initial(ns, &mut rng),
            MoveKind::Gaussian => cfg.prior.sample(ns, &mut rng),
        },
    };
    // The Gaussian kernel works on the coordinates the likelihood depends on; the others are independent of
    // the data, so each kept state gets fresh prior draws for them (exact Gibbs from their conditional, the
    // prior) and the chain holds them at the prior's centre, where they cost the solvers nothing.
    let gaussian = cfg.proposal.kind == MoveKind::Gaussian;
    let relevant: Vec<bool> = if gaussian { lik.relevant_states() } else { vec![true; ns] };
    let n_relevant = relevant.iter().filter(|&&x| x).count();
    for (x, _) in r0.iter_mut().zip(&relevant).filter(|(_, &rel)| !rel) {
        *x = cfg.prior.centre();
    }
    // Per-coordinate scales of the Gaussian moves (relative to `step`), set from the burn-in draws.
    let mut scales: Vec<f64> = relevant.iter().map(|&rel| if rel { 1.0 } else { 0.0 }).collect();
    let mut moments = Moments::new(ns);
    // Block moves (`Proposal::block_prob`): the covariance of the relevant coordinates over the second and third
    // quarters of burn-in, then the blocks' scale adapted over the last quarter.
    let blocks_on = block_move_applies(cfg, n_relevant);
    let rel_idx: Vec<usize> = (0..ns).filter(|&i| relevant[i]).collect();
    let mut block_cov = blocks_on.then(|| Covariance::new(n_relevant));
    let mut blocks: Option<BlockMove> = None;
    let mut block_window = Window::default();
    let mut sweeps = 0u64;
    let mut cur = State {
        r: r0,
        beta: cfg.beta,
        v: vec![vec![0.0; ns]; ne],
        qv: vec![Vec::new(); ne],
        starts: vec![SingleSuccessorStart::default(); ne],
        ll: 0.0,
        lp: 0.0,
    };
    // Stochastic environments are solved exactly by policy iteration warm-started from the current state's
    // policy (`PolicySolver`); deterministic ones (mazes) by value iteration from a lower bound.
    let mut solvers: Vec<Option<PolicySolver>> =
        lik.envs.iter().map(|e| PolicySolver::suits(&e.transitions).then(PolicySolver::default)).collect();
    let r0 = cur.r.clone();
    for (e, solver) in solvers.iter().enumerate() {
        if solver.is_some() {
            // The first policy of a policy solver is greedy for these values (policy iteration then makes them
            // exact); span bounds reach the tolerance in fewer sweeps on stochastic transitions.
            let t = &lik.envs[e].transitions;
            sweeps += value_iteration(t, &r0, lik.gamma, ViOptions::span(cfg.vi_tol), &mut cur.v[e]).sweeps as u64;
        }
    }
    cur.ll = evaluate_with(lik, vi, &r0, cur.beta, &mut cur, &mut solvers, &closed, &mut sweeps);
    cur.lp = cfg.prior.log_density(&cur.r);
    let mut prop = State {
        r: cur.r.clone(),
        beta: cur.beta,
        v: cur.v.clone(),
        qv: cur.qv.clone(),
        starts: cur.starts.clone(),
        ll: 0.0,
        lp: 0.0,
    };
    let mut prop_solvers = solvers.clone();
    // Delayed acceptance needs every environment's optimal policy (the policy solvers'); scratch for its screens.
    let use_da = cfg.delayed_acceptance && solvers.iter().all(Option::is_some);
    let mut policies: Vec<Vec<usize>> = vec![Vec::new(); ne];
    let (mut back_v, mut back_qv) = (vec![vec![0.0; ns]; ne], vec![Vec::new(); ne]);

    let mut step = cfg.proposal.step;
    // Grid moves: cap the step at a quarter of the prior scale, as a move of the whole box width only mirrors a
    // coordinate (x -> 1 - x under reflection). Gaussian moves may grow to the box width, where a reflected
    // move is close to an independent uniform draw (broad posteriors want that).
    let cap = match cfg.proposal.kind {
        MoveKind::Grid => 0.25,
        MoveKind::Gaussian => 1.0,
    };
    let (step_min, step_max) = (1e-4 * cfg.prior.scale(), cap * cfg.prior.scale());
    let total = cfg.burn_in + cfg.steps;
    // Reserve at most 2^20 kept draws up front: a huge `steps` that an interrupt cuts short (or a mistaken
    // setting) must not claim the memory of draws that may never come; beyond that the buffers grow as usual.
    let reserve = (cfg.steps / cfg.thin).min(1 << 20);
    let mut out = ChainResult {
        samples: Vec::with_capacity(reserve),
        betas: Vec::with_capacity(reserve),
        log_posterior: Vec::with_capacity(reserve),
        accepted: 0,
        proposed: 0,
        final_step: step,
        best: (cur.ll + cur.lp, cur.r.clone()),
        sweeps: 0,
    };
    let (mut window_acc, mut window_n) = (0usize, 0usize);
    // Joint beta inference: the random-walk step on beta and the scale move's log-scale sd, both adapted during
    // burn-in like `step` (towards 0.3 acceptance), then frozen.
    let mut beta_step = cfg.infer_beta.map_or(0.0, |b| b.step);
    let mut scale_sd = 1.0 / (n_relevant.max(1) as f64).sqrt();
    let (mut beta_window, mut scale_window) = (Window::default(), Window::default());
    // Scales are re-estimated at half and three quarters of burn-in, from the draws of the quarter before.
    let rescale_at = [cfg.burn_in / 2, 3 * cfg.burn_in / 4];
    let adapt_scales = gaussian && cfg.adapt && cfg.burn_in >= 400;
    const WINDOW: usize = 50;
    const PROGRESS_EVERY: usize = 256;
    for t in 0..total {
        if t % PROGRESS_EVERY == 0 && edirl_core::interrupt::requested() {
            // run_birl discards a chain cut short.
            break;
        }
        let burning = t < cfg.burn_in;
        // The block move's Hastings correction, when this step made it.
        let mut block_log_q: Option<f64> = None;
        let beta_move = cfg.infer_beta.is_some_and(|b| rng.random::<f64>() < b.move_prob);
        let accepted = if beta_move {
            let b = cfg.infer_beta.expect("beta inference");
            let nb = reflect(
                cur.beta
                    + beta_step * {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        z
                    },
                b.lo,
                b.hi,
            );
            let ll: f64 = (0..ne).map(|e| lik.env_log_likelihood(e, &cur.qv[e], nb)).sum();
            let log_alpha = ll - cur.ll;
            let ok = log_alpha >= 0.0 || rng.random::<f64>().ln() < log_alpha;
            if ok {
                cur.beta = nb;
                cur.ll = ll;
            }
            if burning && cfg.adapt {
                beta_window.adapt(ok, &mut beta_step, 1e-4 * (b.hi - b.lo), b.hi - b.lo);
            }
            ok
        } else {
            let moved = match blocks.as_mut() {
                Some(b) if cfg.proposal.block_prob >= 1.0 || rng.random::<f64>() < cfg.proposal.block_prob => {
                    let (moved, q) = b.propose(&cur.r, 2.0 * cfg.proposal.move_prob, bounds, &mut rng, &mut prop.r);
                    block_log_q = Some(q);
                    moved
                }
                _ => cfg.proposal.propose_scaled(&cur.r, step, Some(&scales), bounds, &mut rng, &mut prop.r),
            };
            // Always consume the acceptance uniform so streams stay aligned whether or not anything moved.
            let u: f64 = rng.random();
            if !moved {
                true
            } else {
                prop.lp = cfg.prior.log_density(&prop.r);
                let log_q = block_log_q.unwrap_or_else(|| cfg.proposal.log_hastings(&cur.r, &prop.r, step, bounds));
                if prop.lp == f64::NEG_INFINITY || log_q == f64::NEG_INFINITY {
                    false
                } else {
                    for e in 0..ne {
                        prop.v[e].copy_from_slice(&cur.v[e]);
                        prop.starts[e].copy_policy_from(&cur.starts[e]);
                    }
                    prop_solvers.clone_from(&solvers);
                    let r = std::mem::take(&mut prop.r);
                    // Delayed acceptance: stage 1 tests the proposal y = r' from x = cur.r with the screen
                    // L~_x(y) (x's optimal policies' values at y): g(x, y) = min(1, e^{L~_x(y) + lp(y) - L(x) -
                    // lp(x) + log_q}). Only a passing proposal is solved exactly; stage 2 accepts it with
                    // min(1, e^{L(y) + lp(y) - L(x) - lp(x) + log_q} g(y, x) / g(x, y)), g(y, x) from y's optimal
                    // policies' values at x. The product of the two stages is symmetric in x and y (detailed
                    // balance), so the chain keeps the exact posterior; where the policies stay optimal the
                    // screen is exact and stage 2 always accepts.
                    let screen = if use_da {
                        for (p, s) in policies.iter_mut().zip(&solvers) {
                            p.clear();
                            p.extend_from_slice(s.as_ref().expect("every environment has a solver").policy());
                        }
                        screen_log_likelihood(
                            lik,
                            &r,
                            cur.beta,
                            &policies,
                            &mut prop_solvers,
                            &mut prop.v,
                            &mut prop.qv,
                            &mut sweeps,
                        )
                    } else {
                        None
                    };
                    let here = cur.ll + cur.lp;
                    let stage1 = screen.map(|l| (l + prop.lp) - here + log_q);
                    let screened_out = stage1.is_some_and(|a| a.is_nan() || (a < 0.0 && u.ln() >= a));
                    if screened_out {
                        prop.r = r;
                        false
                    } else {
                        prop.ll =
                            evaluate_with(lik, vi, &r, cur.beta, &mut prop, &mut prop_solvers, &closed, &mut sweeps);
                        let mut log_alpha = (prop.ll + prop.lp) - here + log_q;
                        if let Some(a1) = stage1 {
                            // g(y, x): the screen of x from y's optimal policies, by y's solvers' inverses (the
                            // values go to scratch; prop.v keeps y's V* for the next step's warm start).
                            for (p, s) in policies.iter_mut().zip(&prop_solvers) {
                                p.clear();
                                p.extend_from_slice(s.as_ref().expect("every environment has a solver").policy());
                            }
                            let back = screen_log_likelihood(
                                lik,
                                &cur.r,
                                cur.beta,
                                &policies,
                                &mut prop_solvers,
                                &mut back_v,
                                &mut back_qv,
                                &mut sweeps,
                            );
                            log_alpha = match back {
                                Some(lb) => {
                                    let a_back = (lb + cur.lp) - (prop.ll + prop.lp) - log_q;
                                    log_alpha + a_back.min(0.0) - a1.min(0.0)
                                }
                                None => f64::NAN,
                            };
                        }
                        prop.r = r;
                        // A second uniform for stage 2 (drawn only when stage 1 passes).
                        let u2: f64 = if stage1.is_some() { rng.random() } else { u };
                        let ok = !log_alpha.is_nan() && (log_alpha >= 0.0 || u2.ln() < log_alpha);
                        if ok {
                            prop.beta = cur.beta;
                            std::mem::swap(&mut cur, &mut prop);
                            std::mem::swap(&mut solvers, &mut prop_solvers);
                        } else {
                            // Keep an inverse the proposal had to rebuild if it suits the current policy better.
                            for (s, p) in solvers.iter_mut().zip(&prop_solvers) {
                                if let (Some(s), Some(p)) = (s, p) {
                                    s.adopt_closer_base(p);
                                }
                            }
                        }
                        ok
                    }
                }
            }
        };
        if gaussian && n_relevant > 0 {
            shift_relevant(lik, &cfg.prior, &relevant, n_relevant, &mut cur, &mut rng);
        }
        if let (Some(b), true) = (&cfg.infer_beta, gaussian && n_relevant >= 2) {
            let ok = scale_move(lik, &cfg.prior, b, scale_sd, &relevant, n_relevant, &mut cur, &mut rng);
            if burning && cfg.adapt {
                scale_window.adapt(ok, &mut scale_sd, 1e-4, 1.0);
            }
        }
        if cur.ll + cur.lp > out.best.0 {
            out.best = (cur.ll + cur.lp, cur.r.clone());
        }
        if adapt_scales && t < cfg.burn_in {
            if t >= cfg.burn_in / 4 {
                moments.push(&cur.r);
                if let Some(c) = block_cov.as_mut() {
                    c.push(rel_idx.iter().map(|&i| cur.r[i]));
                }
            }
            if rescale_at.contains(&(t + 1)) {
                moments.set_scales(&relevant, &mut scales, &mut step, cfg.prior.scale());
                moments = Moments::new(ns);
            }
            if t + 1 == rescale_at[1] {
                blocks = block_cov.take().and_then(|c| BlockMove::from_covariance(&c, &rel_idx));
            }
        }
        if burning && block_log_q.is_some() {
            // Blocks exist only with adaptation on (`block_move_applies`).
            let b = blocks.as_mut().expect("a block move ran");
            block_window.adapt(accepted, &mut b.step, 1e-3, 10.0);
        } else if burning {
            if !beta_move {
                window_n += 1;
                window_acc += accepted as usize;
            }
            if cfg.adapt && window_n == WINDOW {
                let rate = window_acc as f64 / WINDOW as f64;
                step = (step * (rate - cfg.target_accept).exp()).clamp(step_min, step_max);
                window_acc = 0;
                window_n = 0;
            }
        } else {
            out.proposed += 1;
            out.accepted += accepted as usize;
            if (t - cfg.burn_in + 1).is_multiple_of(cfg.thin) {
                if n_relevant < ns {
                    let mut r = cur.r.clone();
                    let fresh = cfg.prior.sample(ns - n_relevant, &mut rng);
                    for (x, f) in r.iter_mut().zip(&relevant).filter(|(_, &rel)| !rel).map(|(x, _)| x).zip(fresh) {
                        *x = f;
                    }
                    out.log_posterior.push(cur.ll + cfg.prior.log_density(&r));
                    out.samples.push(r);
                } else {
                    out.samples.push(cur.r.clone());
                    out.log_posterior.push(cur.ll + cur.lp);
                }
                out.betas.push(cur.beta);
            }
        }
        if (t + 1).is_multiple_of(PROGRESS_EVERY) {
            progress.inc(PROGRESS_EVERY as u64);
        }
    }
    progress.inc((total % PROGRESS_EVERY) as u64);
    out.final_step = step;
    out.sweeps = sweeps;
    out
}

/// Running means and variances of the chain's coordinates (Welford), for the per-coordinate scales.
struct Moments {
    n: f64,
    mean: Vec<f64>,
    m2: Vec<f64>,
}

impl Moments {
    fn new(ns: usize) -> Self {
        Moments { n: 0.0, mean: vec![0.0; ns], m2: vec![0.0; ns] }
    }

    fn push(&mut self, r: &[f64]) {
        self.n += 1.0;
        for ((m, m2), &x) in self.mean.iter_mut().zip(&mut self.m2).zip(r) {
            let d = x - *m;
            *m += d / self.n;
            *m2 += d * (x - *m);
        }
    }

    /// Scales proportional to each relevant coordinate's standard deviation (mean 1 over them), floored at
    /// 1/20 of the mean so that a coordinate that has not moved yet can still move; `step` is rescaled so that
    /// the average move stays the same.
    fn set_scales(&self, relevant: &[bool], scales: &mut [f64], step: &mut f64, prior_scale: f64) {
        if self.n < 2.0 {
            return;
        }
        let sd: Vec<f64> = self.m2.iter().map(|&m2| (m2 / (self.n - 1.0)).sqrt()).collect();
        let rel = || sd.iter().zip(relevant).filter(|(_, &r)| r).map(|(&x, _)| x);
        let k = rel().count() as f64;
        let mean_sd = rel().sum::<f64>() / k;
        if !(mean_sd.is_finite() && mean_sd > 1e-6 * prior_scale) {
            return;
        }
        let old_mean = scales.iter().zip(relevant).filter(|(_, &r)| r).map(|(&x, _)| x).sum::<f64>() / k;
        for ((c, &x), &r) in scales.iter_mut().zip(&sd).zip(relevant) {
            if r {
                *c = (x / mean_sd).max(0.05);
            }
        }
        let new_mean = scales.iter().zip(relevant).filter(|(_, &r)| r).map(|(&x, _)| x).sum::<f64>() / k;
        *step *= old_mean / new_mean;
    }
}

/// The most relevant coordinates for which the block move is fitted: its covariance costs `k^2` per burn-in step
/// and memory, which beside a solve is small up to a few hundred states (mazes: 49) but not for 10^4.
pub const MAX_BLOCK_STATES: usize = 256;

/// Burn-in draws per relevant coordinate that the block move's covariance window (half of burn-in) must hold.
/// The maze's burn-in of 37,500 steps per chain gives 382 per coordinate (25,000 and 255 at the authors' budget),
/// and the block move mixes better there; the random
/// MDPs' 1,000 give 10, from chains whose ESS is 3-6, and blocks fitted to that made the chains stick (R-hat
/// 1.83-1.89 against 1.24-1.75, acceptance 0.4-0.5, higher losses: docs/benchmarks.md).
pub const BLOCK_DRAWS_PER_STATE: usize = 100;

/// Whether the chain switches to the block move in the last quarter of burn-in: Gaussian moves with adaptation,
/// `block_prob > 0`, 2 to [`MAX_BLOCK_STATES`] relevant coordinates, a burn-in of at least
/// `2 BLOCK_DRAWS_PER_STATE` steps per relevant coordinate (and 400), and no joint beta inference (there the
/// rewards' covariance is dominated by the (r, beta) ridge that the scale move follows, and blocks fitted to it
/// mixed far worse: R-hat 1.65 in `inferred_beta_recovers_the_effective_inverse_temperature`).
fn block_move_applies(cfg: &BirlConfig, n_relevant: usize) -> bool {
    cfg.proposal.kind == MoveKind::Gaussian
        && cfg.adapt
        && cfg.burn_in >= 400
        && cfg.burn_in / 2 >= BLOCK_DRAWS_PER_STATE * n_relevant
        && cfg.proposal.block_prob > 0.0
        && (2..=MAX_BLOCK_STATES).contains(&n_relevant)
        && cfg.infer_beta.is_none()
}

/// Running mean and covariance (Welford) of the relevant coordinates, for the correlated moves.
struct Covariance {
    n: f64,
    mean: Vec<f64>,
    /// Row-major `k x k` sums of centred products.
    m2: Vec<f64>,
    d: Vec<f64>,
}

impl Covariance {
    fn new(k: usize) -> Self {
        Covariance { n: 0.0, mean: vec![0.0; k], m2: vec![0.0; k * k], d: vec![0.0; k] }
    }

    fn push(&mut self, x: impl Iterator<Item = f64>) {
        self.n += 1.0;
        let k = self.mean.len();
        for ((d, m), x) in self.d.iter_mut().zip(self.mean.iter_mut()).zip(x) {
            *d = x - *m;
            *m += *d / self.n;
        }
        // C += d_old d_new^T, with d_new = d_old (n - 1) / n: the usual Welford update of the co-moments.
        let f = (self.n - 1.0) / self.n;
        for i in 0..k {
            let di = self.d[i];
            let row = &mut self.m2[i * k..(i + 1) * k];
            for (c, &dj) in row.iter_mut().zip(&self.d) {
                *c += di * dj * f;
            }
        }
    }
}

/// Cholesky factor (row-major lower triangle) of a symmetric `n x n` matrix, or `None` if it is not positive
/// definite.
fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for j in 0..n {
        let d = a[j * n + j] - (0..j).map(|p| l[j * n + p] * l[j * n + p]).sum::<f64>();
        if !(d.is_finite() && d > 0.0) {
            return None;
        }
        let d = d.sqrt();
        l[j * n + j] = d;
        for i in j + 1..n {
            let x = a[i * n + j] - (0..j).map(|p| l[i * n + p] * l[j * n + p]).sum::<f64>();
            l[i * n + j] = x / d;
        }
    }
    Some(l)
}

/// One block of the correlated move: states that move together, with the precision of their conditional law.
struct Block {
    /// State indices.
    states: Vec<usize>,
    /// `P_BB`, the block of the precision matrix (row-major).
    precision: Vec<f64>,
    /// Lower Cholesky factor `M` of `P_BB`: `M^-T z` has the conditional covariance `P_BB^-1`.
    chol: Vec<f64>,
}

/// The correlated move: a random scan over blocks of correlated coordinates. Burn-in's draws give the covariance
/// `Sigma` of the relevant coordinates (shrunk a tenth of the way towards its diagonal: a well-conditioned
/// estimate from autocorrelated draws); coordinates whose correlation exceeds 1/2 in size are joined into one
/// block. Each block moves with probability `2 move_prob`, by `s M^-T z`, the scale of its conditional law given
/// the other coordinates (for a lone coordinate `1 / sqrt(P_ii)`), `s` adapted in the last quarter of burn-in.
/// Moving a whole correlated group along its ridge is what a coordinate-wise walk cannot do in one step; moving
/// every coordinate at once would be slower in ~50 dimensions than a random scan.
struct BlockMove {
    blocks: Vec<Block>,
    step: f64,
    z: Vec<f64>,
    d: Vec<f64>,
    back: Vec<f64>,
}

impl BlockMove {
    fn from_covariance(c: &Covariance, states: &[usize]) -> Option<BlockMove> {
        let k = c.mean.len();
        if c.n < 2.0 * k as f64 {
            return None;
        }
        let mut a: Vec<f64> = c.m2.iter().map(|x| x / (c.n - 1.0)).collect();
        for i in 0..k {
            for j in 0..k {
                if i != j {
                    a[i * k + j] *= 0.9;
                }
            }
            a[i * k + i] += 1e-10;
        }
        Self::from_sigma(&a, states)
    }

    /// Blocks and conditional scales from a covariance `a` (row-major, over `states`).
    fn from_sigma(a: &[f64], states: &[usize]) -> Option<BlockMove> {
        let k = states.len();
        // P = Sigma^-1 = L^-T L^-1.
        let l = cholesky(a, k)?;
        let mut linv = vec![0.0; k * k];
        for col in 0..k {
            for i in col..k {
                let rhs = if i == col { 1.0 } else { 0.0 };
                let x = rhs - (col..i).map(|p| l[i * k + p] * linv[p * k + col]).sum::<f64>();
                linv[i * k + col] = x / l[i * k + i];
            }
        }
        let mut prec = vec![0.0; k * k];
        for i in 0..k {
            for j in 0..=i {
                let x: f64 = (i..k).map(|p| linv[p * k + i] * linv[p * k + j]).sum();
                prec[i * k + j] = x;
                prec[j * k + i] = x;
            }
        }
        // Blocks: connected components of |corr| > 1/2 (union-find).
        let mut parent: Vec<usize> = (0..k).collect();
        fn root(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for i in 0..k {
            for j in 0..i {
                let corr = a[i * k + j] / (a[i * k + i] * a[j * k + j]).sqrt();
                if corr.abs() > 0.5 {
                    let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                    parent[ri] = rj;
                }
            }
        }
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
        for i in 0..k {
            let r = root(&mut parent, i);
            members[r].push(i);
        }
        let mut blocks = Vec::new();
        let mut largest = 0;
        for m in members.into_iter().filter(|m| !m.is_empty()) {
            let b = m.len();
            largest = largest.max(b);
            let precision: Vec<f64> =
                m.iter().flat_map(|&i| m.iter().map(move |&j| (i, j))).map(|(i, j)| prec[i * k + j]).collect();
            let chol = cholesky(&precision, b)?;
            blocks.push(Block { states: m.iter().map(|&i| states[i]).collect(), precision, chol });
        }
        // Start from a random-walk scale for the ~0.3 k coordinates that move at once.
        Some(BlockMove {
            blocks,
            step: 2.38 / (0.3 * k as f64).sqrt().max(1.0),
            z: vec![0.0; largest],
            d: vec![0.0; largest],
            back: vec![0.0; largest],
        })
    }

    /// Write a move of `r` into `out`: each block with probability `p`. Returns whether anything moved and the
    /// move's Hastings correction `log q(r | r') - log q(r' | r)` (`-inf`: refused).
    ///
    /// In a box `[lo, hi]` a block reflects at the bounds, exactly: each of its coordinates is lifted to the circle
    /// `u in [lo, lo + 2w)` (`w = hi - lo`) that folds onto `[lo, hi]` (`fold(u) = u` on the first half, `2 hi - u`
    /// on the mirrored second), at one of its two lifts drawn at random (a Gibbs move of the lift, whose law given
    /// `r` is uniform). There the increment is `D(u) d`, `D(u)` the signs of `u`'s halves (a mirrored copy of the
    /// posterior sees a mirrored covariance), and the reverse move from `u'` needs the increment `D(u') (u - u')`,
    /// which differs from `-d` in the coordinates that crossed a bound; the ratio of the two Gaussian densities is
    /// the correction. Increments of `w / 2` or more are refused (in both directions alike), so that the
    /// displacement on the circle is unique. A lone coordinate reflects as the plain move does (symmetric).
    fn propose<R: Rng + ?Sized>(
        &mut self,
        r: &[f64],
        p: f64,
        bounds: Option<(f64, f64)>,
        rng: &mut R,
        out: &mut [f64],
    ) -> (bool, f64) {
        out.copy_from_slice(r);
        let (mut moved, mut log_q) = (false, 0.0);
        for blk in &self.blocks {
            if rng.random::<f64>() >= p {
                continue;
            }
            moved = true;
            let b = blk.states.len();
            let (z, d, back) = (&mut self.z[..b], &mut self.d[..b], &mut self.back[..b]);
            for z in z.iter_mut() {
                *z = StandardNormal.sample(&mut *rng);
            }
            // d = s M^-T z (back substitution with the upper triangle M^T).
            for i in (0..b).rev() {
                let x = z[i] - (i + 1..b).map(|q| blk.chol[q * b + i] * d[q]).sum::<f64>();
                d[i] = x / blk.chol[i * b + i];
            }
            d.iter_mut().for_each(|x| *x *= self.step);
            let Some((lo, hi)) = bounds else {
                for (&s, x) in blk.states.iter().zip(d.iter()) {
                    out[s] += x;
                }
                continue;
            };
            if b == 1 {
                out[blk.states[0]] = reflect(r[blk.states[0]] + d[0], lo, hi);
                continue;
            }
            let w = hi - lo;
            // (NaN increments are refused too.)
            if !d.iter().all(|x| x.abs() < 0.5 * w) {
                return (true, f64::NEG_INFINITY);
            }
            let mut crossed = false;
            for (i, &s) in blk.states.iter().enumerate() {
                let mirrored = rng.random::<bool>();
                let (u, sign) = if mirrored { (2.0 * hi - r[s], -1.0) } else { (r[s], 1.0) };
                let u2 = lo + (u + sign * d[i] - lo).rem_euclid(2.0 * w);
                let (y, sign2) = if u2 < hi { (u2, 1.0) } else { (2.0 * hi - u2, -1.0) };
                out[s] = y.clamp(lo, hi);
                back[i] = -sign2 * sign * d[i];
                crossed |= sign2 != sign;
            }
            if crossed {
                // log N(back; s^2 P^-1) - log N(d; s^2 P^-1) = (d' P d - back' P back) / (2 s^2).
                let quad = |x: &[f64]| -> f64 {
                    (0..b).map(|i| x[i] * (0..b).map(|j| blk.precision[i * b + j] * x[j]).sum::<f64>()).sum()
                };
                log_q += 0.5 * (quad(d) - quad(back)) / (self.step * self.step);
            }
        }
        (moved, log_q)
    }
}

/// An exact Gibbs move along `1_R`, the direction that adds one constant to every relevant coordinate: the
/// likelihood is constant along it ([`Likelihood::relevant_states`]), so the conditional is the prior's
/// restricted to the line (uniform over the offsets that stay in the box, or Gaussian), drawn exactly. Costs no
/// solve: the stored values and continuation values shift by `t / (1 - gamma)` and `gamma t / (1 - gamma)`.
fn shift_relevant<R: Rng + ?Sized>(
    lik: &Likelihood,
    prior: &Prior,
    relevant: &[bool],
    n_relevant: usize,
    cur: &mut State,
    rng: &mut R,
) {
    let on = || cur.r.iter().zip(relevant).filter(|(_, &r)| r).map(|(&x, _)| x);
    let t = match *prior {
        Prior::Uniform { lo, hi } => {
            let a = lo - on().fold(f64::INFINITY, f64::min);
            let b = hi - on().fold(f64::NEG_INFINITY, f64::max);
            let u: f64 = rng.random();
            if b > a {
                a + (b - a) * u
            } else {
                0.0
            }
        }
        Prior::Gaussian { mean, sd } => {
            let m = on().sum::<f64>() / n_relevant as f64;
            let z: f64 = StandardNormal.sample(rng);
            (mean - m) + sd / (n_relevant as f64).sqrt() * z
        }
    };
    for (x, _) in cur.r.iter_mut().zip(relevant).filter(|(_, &r)| r) {
        *x += t;
    }
    if let Some((lo, hi)) = prior.bounds() {
        // Rounding must not leave the box.
        cur.r.iter_mut().for_each(|x| *x = x.clamp(lo, hi));
    }
    let dv = t / (1.0 - lik.gamma);
    for v in &mut cur.v {
        for (x, _) in v.iter_mut().zip(relevant).filter(|(_, &r)| r) {
            *x += dv;
        }
    }
    for q in &mut cur.qv {
        q.iter_mut().for_each(|x| *x += lik.gamma * dv);
    }
    cur.lp = prior.log_density(&cur.r);
}

/// A Metropolis-Hastings move along the ridge of joint beta inference: the likelihood depends on the reward only
/// through `beta * Q`, and on the relevant states `Q` is affine in `r` (`r -> m + c (r - m)` gives
/// `Q -> c Q + const`, `m` their mean), so `(r, beta) -> (m + c (r - m), beta / c)` leaves it unchanged. Random-walk
/// moves on `beta` with `r` fixed (and on `r` with `beta` fixed) cross that ridge only in tiny steps; this move
/// slides along it, with no solve: values and continuation values are mapped exactly.
///
/// `log c ~ N(0, s^2)` is symmetric and the map for `1 / c` inverts the one for `c`, so the acceptance ratio is the
/// target ratio times the map's Jacobian, `c^(n - 1)` on the `n` relevant coordinates (the mean is fixed) times
/// `1 / c` for beta (Green 1995). The log-likelihood is recomputed from the mapped continuation values, so the
/// ratio is exact even where rounding moves it.
/// `sd` is the standard deviation of `log c` (adapted during burn-in). Returns whether the move was accepted.
#[allow(clippy::too_many_arguments)]
fn scale_move<R: Rng + ?Sized>(
    lik: &Likelihood,
    prior: &Prior,
    b: &BetaInference,
    sd: f64,
    relevant: &[bool],
    n_relevant: usize,
    cur: &mut State,
    rng: &mut R,
) -> bool {
    let z: f64 = StandardNormal.sample(rng);
    let u: f64 = rng.random();
    let log_c = sd * z;
    let c = log_c.exp();
    let beta = cur.beta / c;
    if !(b.lo..=b.hi).contains(&beta) {
        return false;
    }
    let m = cur.r.iter().zip(relevant).filter(|(_, &r)| r).map(|(&x, _)| x).sum::<f64>() / n_relevant as f64;
    let mut r = cur.r.clone();
    for (x, _) in r.iter_mut().zip(relevant).filter(|(_, &rel)| rel) {
        *x = m + c * (*x - m);
    }
    let lp = prior.log_density(&r);
    if lp == f64::NEG_INFINITY {
        return false;
    }
    let k = (1.0 - c) * m / (1.0 - lik.gamma);
    let qv: Vec<Vec<f64>> = cur.qv.iter().map(|q| q.iter().map(|&x| c * x + lik.gamma * k).collect()).collect();
    let ll: f64 = (0..lik.envs.len()).map(|e| lik.env_log_likelihood(e, &qv[e], beta)).sum();
    let log_alpha = (ll + lp) - (cur.ll + cur.lp) + (n_relevant as f64 - 2.0) * log_c;
    if log_alpha.is_nan() || !(log_alpha >= 0.0 || u.ln() < log_alpha) {
        return false;
    }
    for v in &mut cur.v {
        for (x, _) in v.iter_mut().zip(relevant).filter(|(_, &rel)| rel) {
            *x = c * *x + k;
        }
    }
    cur.r = r;
    cur.qv = qv;
    cur.beta = beta;
    cur.ll = ll;
    cur.lp = lp;
    true
}

/// Acceptance over a window of 50 moves during burn-in; at the window's end the move's size is multiplied by
/// `exp(rate - 0.3)` and kept in `[lo, hi]` (the same rule as the reward step's, towards 0.3).
#[derive(Default)]
struct Window {
    accepted: usize,
    n: usize,
}

impl Window {
    fn adapt(&mut self, accepted: bool, size: &mut f64, lo: f64, hi: f64) {
        self.n += 1;
        self.accepted += accepted as usize;
        if self.n == 50 {
            let rate = self.accepted as f64 / 50.0;
            *size = (*size * (rate - 0.3).exp()).clamp(lo, hi);
            *self = Window::default();
        }
    }
}

/// Run BIRL: `cfg.chains` chains in parallel, then pool their kept samples into a [`Belief`] and summarise.
///
/// `init` warm-starts the first chain at a given reward (e.g. the previous round's posterior mean); every other
/// chain (and the first one without `init`) starts from an independent prior draw (grid-move chains: a draw
/// from the paper's grid, [`Prior::initial`]), so the starts are dispersed and split R-hat can see chains that
/// have not forgotten where they began. Progress is reported in MCMC steps (`chains * (burn_in + steps)` in total).
pub fn run_birl(
    lik: &Likelihood,
    cfg: &BirlConfig,
    init: Option<&[f64]>,
    seed: u64,
    progress: &dyn Progress,
) -> Result<BirlResult, BirlError> {
    cfg.validate()?;
    if let Some(r) = init {
        if r.len() != lik.n_states || r.iter().any(|x| !x.is_finite()) {
            return Err(BirlError::Data(format!("init: expected {} finite values", lik.n_states)));
        }
    }
    let chains: Vec<ChainResult> =
        (0..cfg.chains).into_par_iter().map(|c| run_chain(lik, cfg, init, seed, c, progress)).collect();
    if edirl_core::interrupt::requested() {
        return Err(BirlError::Interrupted);
    }
    let samples: Vec<Vec<f64>> = chains.iter().flat_map(|c| c.samples.iter().cloned()).collect();
    let belief = Belief::new(samples).map_err(BirlError::Data)?;

    let ns = lik.n_states;
    let mut rhat_max: f64 = 1.0;
    let mut ess_min = f64::INFINITY;
    let mut ess_sum = 0.0;
    let mut coord = vec![Vec::new(); chains.len()];
    let scalar = |series: &[Vec<f64>]| {
        let refs: Vec<&[f64]> = series.iter().map(|c| c.as_slice()).collect();
        rank_rhat_and_bulk_ess(&refs)
    };
    for s in 0..ns {
        for (c, ch) in chains.iter().enumerate() {
            coord[c].clear();
            coord[c].extend(ch.samples.iter().map(|x| x[s]));
        }
        let (r, e) = scalar(&coord);
        if r.is_finite() || r == f64::INFINITY {
            rhat_max = rhat_max.max(r);
        }
        if e.is_finite() {
            ess_min = ess_min.min(e);
            ess_sum += e;
        }
    }
    let (mut beta_mean, mut beta_sd) = (None, None);
    if cfg.infer_beta.is_some() {
        let series: Vec<Vec<f64>> = chains.iter().map(|c| c.betas.clone()).collect();
        let (r, e) = scalar(&series);
        if r.is_finite() {
            rhat_max = rhat_max.max(r);
        }
        if e.is_finite() {
            ess_min = ess_min.min(e);
        }
        let all: Vec<f64> = series.concat();
        let m = all.iter().sum::<f64>() / all.len() as f64;
        let v = all.iter().map(|b| (b - m).powi(2)).sum::<f64>() / (all.len() as f64 - 1.0).max(1.0);
        beta_mean = Some(m);
        beta_sd = Some(v.sqrt());
    }
    let best = chains
        .iter()
        .map(|c| &c.best)
        .fold(None::<&(f64, Vec<f64>)>, |acc, b| match acc {
            Some(a) if a.0 >= b.0 => Some(a),
            _ => Some(b),
        })
        .expect("at least one chain");
    let proposed: usize = chains.iter().map(|c| c.proposed).sum();
    let accepted: usize = chains.iter().map(|c| c.accepted).sum();
    let summary = PosteriorSummary {
        mean: belief.mean(),
        sd: belief.sd(),
        map: best.1.clone(),
        map_log_posterior: best.0,
        rhat_max,
        ess_min: if ess_min.is_finite() { ess_min } else { f64::NAN },
        ess_mean: ess_sum / ns as f64,
        acceptance: accepted as f64 / proposed.max(1) as f64,
        n_samples: belief.len(),
        n_chains: chains.len(),
        beta_mean,
        beta_sd,
        final_step: chains.iter().map(|c| c.final_step).collect(),
    };
    Ok(BirlResult { belief, summary, chains })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diagnostics::ess;

    /// A correlated Gaussian truncated to the unit square, centred near a corner so that block moves cross the
    /// bounds often: `(mean, covariance)`.
    fn corner_target() -> ([f64; 2], [f64; 4]) {
        let (sd, rho) = (0.2, 0.9);
        ([0.8, 0.75], [sd * sd, rho * sd * sd, rho * sd * sd, sd * sd])
    }

    fn log_target(x: &[f64]) -> f64 {
        let (m, c) = corner_target();
        if x.iter().any(|v| !(0.0..=1.0).contains(v)) {
            return f64::NEG_INFINITY;
        }
        let det = c[0] * c[3] - c[1] * c[2];
        let (a, b) = (x[0] - m[0], x[1] - m[1]);
        -0.5 * (c[3] * a * a - 2.0 * c[1] * a * b + c[0] * b * b) / det
    }

    /// Means and standard deviations of the truncated target by the midpoint rule on a 1000 x 1000 grid.
    fn exact_moments() -> [(f64, f64); 2] {
        let n = 1000;
        let h = 1.0 / n as f64;
        let (mut z, mut m1, mut m2) = (0.0, [0.0; 2], [0.0; 2]);
        for i in 0..n {
            for j in 0..n {
                let x = [(i as f64 + 0.5) * h, (j as f64 + 0.5) * h];
                let w = log_target(&x).exp();
                z += w;
                for k in 0..2 {
                    m1[k] += w * x[k];
                    m2[k] += w * x[k] * x[k];
                }
            }
        }
        [0, 1].map(|k| {
            let m = m1[k] / z;
            (m, (m2[k] / z - m * m).sqrt())
        })
    }

    /// Runs the block move alone as a Metropolis-Hastings kernel on the corner target, with or without its
    /// Hastings correction; returns each coordinate's (mean, sd, ESS) over 4 chains.
    fn run_block_chains(use_correction: bool) -> [(f64, f64, f64); 2] {
        let (_, c) = corner_target();
        let chains: Vec<Vec<[f64; 2]>> = (0..4u64)
            .map(|chain| {
                let mut mv = BlockMove::from_sigma(&c, &[0, 1]).expect("positive definite");
                assert_eq!(mv.blocks.len(), 1, "correlation 0.9 must form one block");
                mv.step = 1.0;
                let mut rng = seed::rng(11, chain);
                let (mut x, mut y) = (vec![0.5, 0.5], vec![0.0; 2]);
                let mut lp = log_target(&x);
                let mut out = Vec::with_capacity(200_000);
                for _ in 0..200_000 {
                    let (_, q) = mv.propose(&x, 1.0, Some((0.0, 1.0)), &mut rng, &mut y);
                    let q = if use_correction || q == f64::NEG_INFINITY { q } else { 0.0 };
                    let ly = log_target(&y);
                    let a = ly - lp + q;
                    if a >= 0.0 || rng.random::<f64>().ln() < a {
                        x.copy_from_slice(&y);
                        lp = ly;
                    }
                    out.push([x[0], x[1]]);
                }
                out
            })
            .collect();
        [0, 1].map(|k| {
            let series: Vec<Vec<f64>> = chains.iter().map(|c| c.iter().map(|x| x[k]).collect()).collect();
            let refs: Vec<&[f64]> = series.iter().map(|s| s.as_slice()).collect();
            let all: Vec<f64> = series.concat();
            let m = all.iter().sum::<f64>() / all.len() as f64;
            let sd = (all.iter().map(|x| (x - m).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
            (m, sd, ess(&refs))
        })
    }

    /// The block move's exact reflection: on a correlated Gaussian truncated to the square, near a corner, the
    /// chain's means and sds match quadrature within 4.5 Monte Carlo standard errors; the same chain without the
    /// Hastings correction for bound crossings misses them by far more (so the test can fail).
    #[test]
    fn block_move_reflects_exactly_at_the_box() {
        let exact = exact_moments();
        let ours = run_block_chains(true);
        for k in 0..2 {
            let (m, sd, n) = ours[k];
            let se = exact[k].1 / n.sqrt();
            eprintln!("coordinate {k}: mean {m} vs {} (se {se}), sd {sd} vs {}, ess {n:.0}", exact[k].0, exact[k].1);
            assert!(4.5 * se < 0.01, "too few effective samples ({n:.0}) for a test that can fail");
            assert!((m - exact[k].0).abs() < 4.5 * se, "coordinate {k}: mean {m} vs exact {}", exact[k].0);
            assert!((sd - exact[k].1).abs() < 6.0 * se, "coordinate {k}: sd {sd} vs exact {}", exact[k].1);
        }
        let wrong = run_block_chains(false);
        let worst =
            (0..2).map(|k| (wrong[k].0 - exact[k].0).abs() / (exact[k].1 / wrong[k].2.sqrt())).fold(0.0, f64::max);
        eprintln!("without the correction: worst mean error {worst:.1} standard errors");
        assert!(worst > 10.0, "the correction must matter on this target ({worst:.1} se)");
    }

    #[test]
    fn block_move_applies_only_where_it_was_measured() {
        // The maze's burn-in at the authors' budget (25,000 per chain, 49 informed cells; edirl's default 37,500)
        // and the random MDPs' (1,000, 50 states).
        let c = BirlConfig { burn_in: 25_000, ..Default::default() };
        assert!(block_move_applies(&c, 49));
        assert!(!block_move_applies(&BirlConfig { burn_in: 1_000, ..c.clone() }, 50), "too few draws per state");
        assert!(block_move_applies(&BirlConfig { burn_in: 400, ..c.clone() }, 2));
        assert!(!block_move_applies(&BirlConfig { burn_in: 399, ..c.clone() }, 1));
        assert!(!block_move_applies(&c, 1));
        let huge = BirlConfig { burn_in: 10_000_000, ..c.clone() };
        assert!(
            !block_move_applies(&huge, MAX_BLOCK_STATES + 1),
            "a k^2 covariance must not be fitted for 10^4 states"
        );
        assert!(!block_move_applies(&BirlConfig { burn_in: 399, ..c.clone() }, 2));
        assert!(!block_move_applies(&BirlConfig { adapt: false, ..c.clone() }, 49));
        let grid = BirlConfig { proposal: Proposal { kind: MoveKind::Grid, ..c.proposal }, ..c.clone() };
        assert!(!block_move_applies(&grid, 49));
        let off = BirlConfig { proposal: Proposal { block_prob: 0.0, ..c.proposal }, ..c.clone() };
        assert!(!block_move_applies(&off, 49));
        let beta = BetaInference { lo: 1.0, hi: 50.0, step: 1.0, move_prob: 0.2 };
        assert!(!block_move_applies(&BirlConfig { infer_beta: Some(beta), ..c }, 49));
    }

    /// Blocks join correlated coordinates only, and a lone coordinate moves at its conditional scale.
    #[test]
    fn blocks_join_correlated_coordinates() {
        // Coordinates 0 and 2 correlated by 0.8; 1 independent with variance 0.04.
        let c = [0.01, 0.0, 0.008, 0.0, 0.04, 0.0, 0.008, 0.0, 0.01];
        let mv = BlockMove::from_sigma(&c, &[3, 5, 7]).expect("positive definite");
        let mut sizes: Vec<Vec<usize>> = mv.blocks.iter().map(|b| b.states.clone()).collect();
        sizes.sort();
        assert_eq!(sizes, vec![vec![3, 7], vec![5]]);
        let lone = mv.blocks.iter().find(|b| b.states == [5]).expect("lone block");
        // 1 / sqrt(P_ii) = 0.2 for an independent coordinate: its Cholesky factor is 1 / 0.2.
        assert!((lone.chol[0] - 5.0).abs() < 1e-9, "{}", lone.chol[0]);
        assert!(BlockMove::from_sigma(&[1.0, 2.0, 2.0, 1.0], &[0, 1]).is_none(), "not positive definite");
    }
}
