//! Robust reward learning on random MDPs (paper appendix "Learning Robust Reward Functions on Randomly
//! Generated MDPs", Figures 4a and 4b).
//!
//! One *instance*: draw a random MDP ([`RandomMdp::generate`]), build its demo set of state-individual
//! transition choices at `rho_demo` ([`RandomMdp::demo_set`]), and run the learner-expert loop
//! ([`edirl_design::run_loop`]) once per method: ED-BIRL (extended value iteration on the structured set),
//! domain randomisation (a uniformly random member) and the fixed base environment. The expert is simulated,
//! Boltzmann-rational with the true reward, starting in state 0, discount 0.9.
//!
//! Evaluation ("utility loss"), for an estimate `r̂` (the posterior mean after a round) and a test transition
//! function `T`: let `pi` be greedy-optimal for `r̂` on `T`; then
//! `loss_T = (1/S) sum_s (V*_{r,T}(s) - V^pi_{r,T}(s))` under the true reward `r`, averaged over **all** states
//! (not the start state) and then over the test set. Both values are exact (LU solves of the policies'
//! Bellman equations; `V*` is checked by policy iteration), so every loss is `>= 0` up to rounding.
//! * Figure 4a: after every round, on one test set at `rho_test` (the base plus `n_test` perturbed functions).
//! * Figure 4b: after the last round, for each `rho` of `rho_sweep`, on a fresh test set at that `rho`.
//!
//! Every test set is drawn from the instance's own seed stream, independently of the method, so all methods are
//! scored on the same environments. The methods also share the loop seed and the expert seed (common random
//! numbers: the same prior draws, expert streams and MCMC streams per round), which makes their differences less
//! noisy. Random streams (tags under `seed::derive(seed, instance)`): 0 the MDP, 1 the demo set, 2 the test set at
//! `rho_test`, 3 the loop, 4 the expert, and `derive(derive(instance_seed, 100), rho.to_bits())` the sweep's test
//! set at `rho`; test environment `j` of a set has its own stream under the set's ([`TestSetSpec`]), so sets are
//! generated in parallel, environment by environment. Results depend only on the config and the seed, never on
//! the thread count: parallel work is collected in order and summed in order.
//!
//! Paper scale (the defaults, [`RandomMdpConfig::default`]); one instance is timed by the ignored test:
//!
//! ```text
//! cargo test -p edirl-experiments --release --test random_mdp -- --ignored --nocapture
//! ```

use edirl_birl::{seed, BirlConfig, BoltzmannExpert, Progress};
use edirl_design::{run_loop, Chooser, EviOptions, InfoOptions, LoopConfig, RoundRecord, SimulatedExpert};
use edirl_envs::random_mdp::{RandomMdp, RhoBand, RowPerturbation};
use edirl_envset::EnvironmentSet;
use edirl_mdp::io::{write_atomic, write_json_atomic, FileError};
use edirl_mdp::{
    greedy_policy, point_mass, policy_evaluation, q_values, value_iteration, EvalMethod, Policy, PolicySolver,
    Stopping, Transitions, ViOptions,
};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// Largest `n_states` of a random MDP.
pub const MAX_STATES: usize = 10_000;
/// Largest `n_actions` and `choices_per_state`.
pub const MAX_ACTIONS: usize = 1_000;
/// Largest demo set, in dense transition probabilities (`n_states^2 x n_actions x choices_per_state`; 8 bytes
/// each, so 400 MB).
pub const MAX_TRANSITION_ENTRIES: usize = 50_000_000;
/// Largest number of random instances.
pub const MAX_INSTANCES: usize = 10_000;

/// Settings of the random-MDP experiment. Every field is optional in a file (missing fields take the paper's
/// settings below); unknown fields are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomMdpConfig {
    /// `|S|`, paper 50.
    pub n_states: usize,
    /// `|A|`, paper 4.
    pub n_actions: usize,
    /// Choices per state in the demo set, the base block included; paper 15.
    pub choices_per_state: usize,
    /// Perturbation size of the demo set; paper 0.5.
    pub rho_demo: f64,
    /// Perturbed test transition functions (the base is added as well, `n_test + 1` in all); paper 500.
    pub n_test: usize,
    /// Perturbation size of the per-round test set (Figure 4a); paper 0.5.
    pub rho_test: f64,
    /// Perturbation sizes of Figure 4b, evaluated after the last round; default 0.0, 0.1, ..., 1.0, used as
    /// they are (the paper's axis runs over [0, 1]; the authors' code sweeps 11 points over [0, 1.5] and labels
    /// the axis divided by 1.5: give `[0.0, 0.15, ..., 1.5]` here for that).
    pub rho_sweep: Vec<f64>,
    /// Which L1 distances from the base a perturbed row (demo and test sets) may have: the authors' code's
    /// band up to `rho + 0.15` (the default, [`RhoBand::Code`]) or strictly within `rho` as the paper's text
    /// says ([`RhoBand::Strict`]).
    pub rho_band: RhoBand,
    /// Learner-expert rounds; paper 10.
    pub rounds: usize,
    /// Expert trajectories per round; paper 1.
    pub trajectories_per_round: usize,
    /// Trajectories in round 1; the reference code uses 2.
    pub first_round_trajectories: usize,
    /// Steps per trajectory, from state 0; the reference code uses 10.
    pub horizon: usize,
    /// The simulated expert's inverse temperature; the reference code uses 30.
    pub expert_beta: f64,
    /// BIRL settings. Default: likelihood inverse temperature 20 (the paper does not state it for this
    /// experiment; its maze uses 20), uniform prior on `[0, 1]`, the default proposal (Gaussian moves reflected
    /// at the box, initial step 0.1), and 2 chains x (1,000 burn-in + 1,500 kept) steps, i.e. the reference's
    /// 5,000 MCMC steps per round in all, run as two chains so that both cores work and split R-hat is
    /// available. Burn-in is short because the first chain is warm-started at the previous posterior mean; the
    /// second starts from a prior draw, so R-hat shows when that is not enough. 3,000 samples are kept.
    pub birl: BirlConfig,
    /// Start each round's chains at the previous round's posterior mean (as the reference code does).
    pub warm_start: bool,
    /// Posterior samples used for environment design; the reference code uses 300.
    pub design_samples: usize,
    /// Extended value iteration (ED-BIRL's designer).
    pub evi: EviOptions,
    /// The information-gain method (`info`; beyond the paper): random members of the demo set scored by expected
    /// information gain; `0` in `trajectories` / `horizon` means this experiment's.
    #[serde(default)]
    pub info: InfoOptions,
    /// Random problem instances; paper 5.
    pub instances: usize,
    /// Methods to compare, each at most once.
    pub methods: Vec<Chooser>,
}

impl Default for RandomMdpConfig {
    fn default() -> Self {
        let birl = BirlConfig { beta: 20.0, burn_in: 1_000, steps: 1_500, chains: 2, thin: 1, ..Default::default() };
        RandomMdpConfig {
            n_states: 50,
            n_actions: 4,
            choices_per_state: 15,
            rho_demo: 0.5,
            n_test: 500,
            rho_test: 0.5,
            rho_sweep: (0..=10).map(|i| i as f64 / 10.0).collect(),
            rho_band: RhoBand::Code,
            rounds: 10,
            trajectories_per_round: 1,
            first_round_trajectories: 2,
            horizon: 10,
            expert_beta: 30.0,
            birl,
            warm_start: true,
            design_samples: 300,
            evi: EviOptions::default(),
            info: InfoOptions::default(),
            instances: 5,
            methods: vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed],
        }
    }
}

impl RandomMdpConfig {
    /// Check every field against [`edirl_design::limits`] and the size caps below; the error names the field
    /// and the valid range.
    pub fn validate(&self) -> Result<(), RandomMdpError> {
        use edirl_design::limits::*;
        let bad = |m: String| Err(RandomMdpError::Config(m));
        let c = |r: Result<(), String>| r.map_err(RandomMdpError::Config);
        let rho_ok = |x: f64| x.is_finite() && x >= 0.0;
        c(check_count("n_states", self.n_states, MAX_STATES))?;
        c(check_count("n_actions", self.n_actions, MAX_ACTIONS))?;
        c(check_count("choices_per_state", self.choices_per_state, MAX_ACTIONS))?;
        // The demo set holds `choices_per_state` dense rows per state and action.
        let entries = (self.n_states * self.n_states).saturating_mul(self.n_actions * self.choices_per_state);
        if entries > MAX_TRANSITION_ENTRIES {
            return bad(format!(
                "n_states, n_actions, choices_per_state: n_states^2 x n_actions x choices_per_state = {entries} \
                 transition probabilities, more than the limit of {MAX_TRANSITION_ENTRIES}"
            ));
        }
        if !rho_ok(self.rho_demo) {
            return bad(format!("rho_demo: must be finite and non-negative, got {}", self.rho_demo));
        }
        if !rho_ok(self.rho_test) {
            return bad(format!("rho_test: must be finite and non-negative, got {}", self.rho_test));
        }
        if self.rho_sweep.len() > MAX_ROUNDS {
            return bad(format!("rho_sweep: at most {MAX_ROUNDS} values, got {}", self.rho_sweep.len()));
        }
        if let Some((i, r)) = self.rho_sweep.iter().enumerate().find(|(_, &r)| !rho_ok(r)) {
            return bad(format!("rho_sweep[{i}]: must be finite and non-negative, got {r}"));
        }
        if self.n_test >= MAX_TEST_ENVS {
            // The base is added to the `n_test` perturbed functions.
            return bad(format!("n_test: must lie in 0..={}, got {}", MAX_TEST_ENVS - 1, self.n_test));
        }
        c(check_count("rounds", self.rounds, MAX_ROUNDS))?;
        c(check_count("trajectories_per_round", self.trajectories_per_round, MAX_TRAJECTORIES))?;
        c(check_count("first_round_trajectories", self.first_round_trajectories, MAX_TRAJECTORIES))?;
        c(check_count("horizon", self.horizon, MAX_HORIZON))?;
        c(check_demo_steps(
            "rounds, trajectories_per_round, first_round_trajectories, horizon",
            self.rounds,
            self.trajectories_per_round,
            self.first_round_trajectories,
            self.horizon,
        ))?;
        c(check_beta("expert_beta", self.expert_beta))?;
        c(validate_birl(&self.birl).map_err(|e| format!("birl.{e}")))?;
        c(check_count("design_samples", self.design_samples, MAX_DESIGN_SAMPLES))?;
        c(self.evi.validate().map_err(|e| format!("evi.{e}")))?;
        c(self.info.validate().map_err(|e| format!("info.{e}")))?;
        c(check_count("instances", self.instances, MAX_INSTANCES))?;
        if self.methods.is_empty() {
            return bad("methods: need at least one method".into());
        }
        for (i, m) in self.methods.iter().enumerate() {
            if self.methods[..i].contains(m) {
                return bad(format!("methods[{i}]: `{}` is listed twice", m.name()));
            }
        }
        Ok(())
    }

    /// The loop settings this config implies.
    pub fn loop_config(&self) -> LoopConfig {
        LoopConfig {
            rounds: self.rounds,
            trajectories_per_round: self.trajectories_per_round,
            first_round_trajectories: Some(self.first_round_trajectories),
            birl: self.birl.clone(),
            design_samples: self.design_samples,
            candidate_subset: None,
            evi: self.evi,
            warm_start: self.warm_start,
            info: self.info.resolved(self.trajectories_per_round, self.horizon),
        }
    }

    /// The progress units one instance reports: MCMC steps, `methods x rounds x chains x (burn_in + steps)`.
    pub fn progress_per_instance(&self) -> u64 {
        let steps = self.birl.burn_in as u64 + self.birl.steps as u64;
        [self.methods.len(), self.rounds, self.birl.chains].iter().fold(steps, |acc, &n| acc.saturating_mul(n as u64))
    }

    /// The progress units of a whole experiment ([`run_experiment`]).
    pub fn progress_total(&self) -> u64 {
        self.progress_per_instance().saturating_mul(self.instances as u64)
    }
}

/// Errors of the experiment: a bad config, a failed loop, or a file that could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RandomMdpError {
    #[error("{0}")]
    Config(String),
    #[error("instance {instance}, method {method}: {message}")]
    Loop { instance: usize, method: String, message: String },
    #[error(transparent)]
    File(#[from] FileError),
}

/// One method's run on one instance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodRun {
    pub method: Chooser,
    /// Test loss at `rho_test` after round `k` at index `k - 1` (Figure 4a).
    pub loss_by_round: Vec<f64>,
    /// Loss on the base environment alone after round `k` at index `k - 1`.
    pub base_loss_by_round: Vec<f64>,
    /// Test loss after the last round, aligned with the config's `rho_sweep` (Figure 4b).
    pub loss_by_rho: Vec<f64>,
    /// The loop's records: chosen environments, their regret, demonstrations, posterior summaries, timings.
    pub rounds: Vec<RoundRecord>,
    /// Wall time of the loop (design and inference), seconds.
    pub loop_seconds: f64,
}

/// Everything one instance produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstanceResult {
    /// 0-based.
    pub instance: usize,
    /// `seed::derive(seed, instance)`, the root of the instance's random streams.
    pub instance_seed: u64,
    /// The true reward of the generated MDP.
    pub true_reward: Vec<f64>,
    /// One per configured method, in the config's order.
    pub methods: Vec<MethodRun>,
    /// Wall time spent on test-set generation and evaluation, seconds.
    pub eval_seconds: f64,
}

/// Mean and standard error over instances.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    /// Sample standard deviation over instances divided by `sqrt(n)`; 0 when `n = 1`.
    pub se: f64,
    pub n: usize,
}

impl Stat {
    /// The mean and standard error of `xs` (summed in order).
    pub fn of(xs: &[f64]) -> Stat {
        let n = xs.len();
        if n == 0 {
            return Stat { mean: f64::NAN, se: f64::NAN, n };
        }
        let mean = xs.iter().sum::<f64>() / n as f64;
        let se = if n > 1 {
            let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            (var / n as f64).sqrt()
        } else {
            0.0
        };
        Stat { mean, se, n }
    }
}

/// The curves of one method, aggregated over instances.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    pub method: Chooser,
    /// Round `k` at index `k - 1` (Figure 4a).
    pub by_round: Vec<Stat>,
    /// Aligned with `rho` (Figure 4b).
    pub by_rho: Vec<Stat>,
    /// The sweep's `rho` values (a copy of the config's `rho_sweep`).
    pub rho: Vec<f64>,
}

/// A whole experiment: the config, the seed, every instance and the aggregated curves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentResult {
    pub config: RandomMdpConfig,
    pub seed: u64,
    pub instances: Vec<InstanceResult>,
    /// One per method, in the config's order.
    pub summary: Vec<MethodSummary>,
    /// Wall time, seconds.
    pub seconds: f64,
}

/// The MDP of instance `instance` under `seed` (what [`run_instance`] generates).
pub fn instance_mdp(cfg: &RandomMdpConfig, instance: usize, seed: u64) -> RandomMdp {
    let root = seed::derive(seed, instance as u64);
    RandomMdp::generate(cfg.n_states, cfg.n_actions, &mut seed::rng(root, 0))
}

/// A test set given by its generator: the base transition function (index 0) and `n_test` perturbed ones
/// ([`RandomMdp::test_set`]'s distribution: every row perturbed independently at `rho` by
/// [`edirl_envs::perturb_row_in`] in
/// the band `band`).
/// Environment `j >= 1` is drawn from its own stream `seed::rng(stream, j)`, so environments can be generated,
/// evaluated and dropped one at a time, in parallel, with a result that does not depend on the thread count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TestSetSpec {
    pub n_test: usize,
    pub rho: f64,
    pub stream: u64,
    #[serde(default)]
    pub band: RhoBand,
}

impl TestSetSpec {
    /// `n_test + 1`, the base included.
    pub fn len(&self) -> usize {
        self.n_test + 1
    }

    /// Never empty (the base is always a member).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Environment `j` (0 is the base). Panics if `j > n_test`.
    pub fn environment(&self, mdp: &RandomMdp, j: usize) -> Transitions {
        self.environment_with(mdp, j, &mut self.row_perturbations(mdp))
    }

    /// The row perturbations of `mdp` at this set's `rho` and band, state-major (`[s * A + a]`): what
    /// [`Self::environment_with`] draws from. Set up once per set, not once per environment.
    pub fn row_perturbations(&self, mdp: &RandomMdp) -> Vec<RowPerturbation> {
        let (ns, na) = (mdp.n_states(), mdp.n_actions());
        (0..ns * na).map(|i| RowPerturbation::new(&mdp.row(i / na, i % na), self.rho, self.band)).collect()
    }

    /// [`Self::environment`] from prepared [`Self::row_perturbations`] (bitwise the same environment).
    pub fn environment_with(&self, mdp: &RandomMdp, j: usize, rows: &mut [RowPerturbation]) -> Transitions {
        assert!(j <= self.n_test, "test environment {j} of {}", self.len());
        if j == 0 {
            return mdp.transitions.clone();
        }
        let (ns, na) = (mdp.n_states(), mdp.n_actions());
        assert_eq!(rows.len(), ns * na, "one row perturbation per state and action");
        let mut rng = seed::rng(self.stream, j as u64);
        let mut probs = Vec::with_capacity(ns * na * ns);
        for row in rows.iter_mut() {
            probs.extend(row.draw(&mut rng));
        }
        Transitions::dense(ns, na, probs).expect("perturbed rows are distributions")
    }

    /// All environments, in order (generated in parallel).
    pub fn generate(&self, mdp: &RandomMdp) -> Vec<Transitions> {
        let rows = self.row_perturbations(mdp);
        (0..self.len()).into_par_iter().map_with(rows, |rows, j| self.environment_with(mdp, j, rows)).collect()
    }

    /// The test-set loss of each estimate (as [`test_set_losses`]), generating each environment on the fly.
    pub fn losses(&self, mdp: &RandomMdp, estimates: &[&[f64]]) -> Vec<f64> {
        if self.rho == 0.0 {
            // Every member is the base itself (a perturbation of size 0 changes nothing): solve it once. The
            // average still sums `len()` copies in order, so the result is bitwise that of solving each copy.
            let once = env_losses(&mdp.transitions, &mdp.reward, estimates, mdp.gamma);
            return average_rows(&vec![once; self.len()], estimates.len());
        }
        let rows = self.row_perturbations(mdp);
        let per_env: Vec<Vec<f64>> = (0..self.len())
            .into_par_iter()
            .map_with(rows, |rows, j| {
                env_losses(&self.environment_with(mdp, j, rows), &mdp.reward, estimates, mdp.gamma)
            })
            .collect();
        average_rows(&per_env, estimates.len())
    }
}

/// The test set at `rho_test` of instance `instance` (what [`run_instance`] evaluates every round on).
pub fn instance_test_spec(cfg: &RandomMdpConfig, instance: usize, seed: u64) -> TestSetSpec {
    let root = seed::derive(seed, instance as u64);
    TestSetSpec { n_test: cfg.n_test, rho: cfg.rho_test, stream: seed::derive(root, 2), band: cfg.rho_band }
}

/// The sweep's test set at `rho` for instance `instance` (independent of the position of `rho` in the sweep).
pub fn instance_sweep_spec(cfg: &RandomMdpConfig, instance: usize, seed: u64, rho: f64) -> TestSetSpec {
    let root = seed::derive(seed, instance as u64);
    TestSetSpec {
        n_test: cfg.n_test,
        rho,
        stream: seed::derive(seed::derive(root, 100), rho.to_bits()),
        band: cfg.rho_band,
    }
}

/// [`instance_test_spec`], generated.
pub fn instance_test_set(cfg: &RandomMdpConfig, mdp: &RandomMdp, instance: usize, seed: u64) -> Vec<Transitions> {
    instance_test_spec(cfg, instance, seed).generate(mdp)
}

/// [`instance_sweep_spec`], generated.
pub fn instance_sweep_set(
    cfg: &RandomMdpConfig,
    mdp: &RandomMdp,
    instance: usize,
    seed: u64,
    rho: f64,
) -> Vec<Transitions> {
    instance_sweep_spec(cfg, instance, seed, rho).generate(mdp)
}

/// Value-iteration settings of the evaluation: tight, so that greedy policies are exact up to near-ties.
const EVAL_VI: ViOptions = ViOptions { tol: 1e-11, max_sweeps: 1_000_000, stopping: Stopping::SupNormChange };
/// Policy-iteration steps that confirm (or improve on) the greedy policy of value iteration for `V*`.
const MAX_POLICY_ITERATIONS: usize = 20;

/// The greedy policy of `reward` on `t` (value iteration to 1e-11, ties to the lowest action).
fn greedy_for(t: &Transitions, reward: &[f64], gamma: f64) -> (Vec<usize>, Vec<f64>) {
    let mut v = vec![0.0; t.n_states()];
    value_iteration(t, reward, gamma, EVAL_VI, &mut v);
    let q = q_values(t, reward, gamma, &v);
    (greedy_policy(&q, t.n_actions()), v)
}

/// `V^pi` by an exact linear solve.
fn exact_values(t: &Transitions, reward: &[f64], gamma: f64, policy: &[usize]) -> Vec<f64> {
    policy_evaluation(t, reward, gamma, &Policy::Deterministic(policy.to_vec()), EvalMethod::Exact)
        .expect("I - gamma P_pi is invertible for gamma < 1")
}

/// Exact `V*` of `reward` on `t`: the greedy policy of value iteration, evaluated exactly and improved by policy
/// iteration until no action is better by more than rounding.
pub fn optimal_values(t: &Transitions, reward: &[f64], gamma: f64) -> Vec<f64> {
    let (mut policy, _) = greedy_for(t, reward, gamma);
    let mut v = exact_values(t, reward, gamma, &policy);
    let na = t.n_actions();
    for _ in 0..MAX_POLICY_ITERATIONS {
        let q = q_values(t, reward, gamma, &v);
        let mut changed = false;
        for (s, row) in q.chunks_exact(na).enumerate() {
            let cur = row[policy[s]];
            let mut best = policy[s];
            for (a, &x) in row.iter().enumerate() {
                if x > row[best] {
                    best = a;
                }
            }
            if row[best] > cur + 1e-12 * (1.0 + cur.abs()) {
                policy[s] = best;
                changed = true;
            }
        }
        if !changed {
            break;
        }
        v = exact_values(t, reward, gamma, &policy);
    }
    v
}

/// `mean_s V^pi_{true,T}(s)` for the policy greedy-optimal for `estimate` on `t`.
fn estimate_utility(t: &Transitions, true_reward: &[f64], estimate: &[f64], gamma: f64) -> f64 {
    let (policy, _) = greedy_for(t, estimate, gamma);
    mean(&exact_values(t, true_reward, gamma, &policy))
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// The loss of `estimate` on one transition function:
/// `(1/S) sum_s (V*_{true,T}(s) - V^pi_{true,T}(s))` with `pi` greedy-optimal for `estimate` on `T`.
pub fn environment_loss(t: &Transitions, true_reward: &[f64], estimate: &[f64], gamma: f64) -> f64 {
    mean(&optimal_values(t, true_reward, gamma)) - estimate_utility(t, true_reward, estimate, gamma)
}

/// The test-set loss of each estimate: [`environment_loss`] averaged over `test`, in parallel over the
/// environments. `V*_{true,T}` is computed once per environment for all estimates. Sums run in environment
/// order, so the result does not depend on the thread count.
pub fn test_set_losses(test: &[Transitions], true_reward: &[f64], estimates: &[&[f64]], gamma: f64) -> Vec<f64> {
    let per_env: Vec<Vec<f64>> = test.par_iter().map(|t| env_losses(t, true_reward, estimates, gamma)).collect();
    average_rows(&per_env, estimates.len())
}

/// [`environment_loss`] of every estimate on `t`, with `V*_{true,T}` computed once. The true reward and the estimates (posterior
/// means of successive rounds, or of several methods) are close to each other, so on stochastic transition
/// functions their optimal policies come from one [`PolicySolver`], warm-started from the previous estimate's
/// policy (exact, a few `O(S^2)` evaluations each, where value iteration to 1e-11 takes hundreds of sweeps);
/// the greedy policy is then read off the exact values as [`greedy_for`] reads it off value iteration's.
fn env_losses(t: &Transitions, true_reward: &[f64], estimates: &[&[f64]], gamma: f64) -> Vec<f64> {
    if !PolicySolver::suits(t) {
        let opt = mean(&optimal_values(t, true_reward, gamma));
        return estimates.iter().map(|r| opt - estimate_utility(t, true_reward, r, gamma)).collect();
    }
    // The true reward first (its exact V*), then the estimates from its policy.
    let mut solver = PolicySolver::default();
    let mut v = vec![0.0; t.n_states()];
    solver.solve(t, true_reward, gamma, &mut v, 100);
    let opt = mean(&v);
    // `V^pi_true` of each estimate's policy by the Woodbury update from the true reward's optimal policy (whose
    // inverse the solve above cached): the policies differ from it in a few states.
    let mut evaluator = solver.clone();
    let mut vt = vec![0.0; t.n_states()];
    estimates
        .iter()
        .map(|r| {
            solver.solve(t, r, gamma, &mut v, 100);
            let policy = greedy_policy(&q_values(t, r, gamma, &v), t.n_actions());
            let utility = if evaluator.evaluate(t, true_reward, gamma, &policy, &mut vt) {
                mean(&vt)
            } else {
                mean(&exact_values(t, true_reward, gamma, &policy))
            };
            opt - utility
        })
        .collect()
}

/// Column means of `rows` (each of length `width`), summed in row order.
fn average_rows(rows: &[Vec<f64>], width: usize) -> Vec<f64> {
    let mut sums = vec![0.0; width];
    for row in rows {
        for (s, x) in sums.iter_mut().zip(row) {
            *s += x;
        }
    }
    sums.into_iter().map(|s| s / rows.len() as f64).collect()
}

/// Run every configured method on instance `instance` and evaluate it (see the module docs).
/// Progress is reported in MCMC steps ([`RandomMdpConfig::progress_per_instance`] in all).
pub fn run_instance(
    cfg: &RandomMdpConfig,
    instance: usize,
    seed: u64,
    progress: &dyn Progress,
) -> Result<InstanceResult, RandomMdpError> {
    cfg.validate()?;
    let root = seed::derive(seed, instance as u64);
    let mdp = instance_mdp(cfg, instance, seed);
    let gamma = mdp.gamma;
    let initial = point_mass(mdp.n_states(), mdp.start);
    let demo = mdp.demo_set_in(cfg.choices_per_state, cfg.rho_demo, cfg.rho_band, &mut seed::rng(root, 1));
    let set = EnvironmentSet::Structured(demo);
    let loop_cfg = cfg.loop_config();
    let (loop_seed, expert_seed) = (seed::derive(root, 3), seed::derive(root, 4));

    // The methods run in parallel; each loop is a pure function of its inputs.
    let runs: Vec<Result<(Vec<RoundRecord>, f64), RandomMdpError>> = cfg
        .methods
        .par_iter()
        .map(|&method| {
            let t0 = Instant::now();
            let mut expert = SimulatedExpert {
                expert: BoltzmannExpert { beta: cfg.expert_beta, horizon: cfg.horizon },
                reward: mdp.reward.clone(),
                gamma,
                initial: initial.clone(),
                seed: expert_seed,
            };
            let res = run_loop(
                &set,
                gamma,
                &initial,
                method,
                &loop_cfg,
                &mut expert,
                loop_seed,
                &[],
                progress,
                &mut |_, _| Ok(()),
            )
            .map_err(|e| RandomMdpError::Loop {
                instance,
                method: method.name().into(),
                message: e.to_string(),
            })?;
            Ok((res.rounds, t0.elapsed().as_secs_f64()))
        })
        .collect();
    let runs: Vec<(Vec<RoundRecord>, f64)> = runs.into_iter().collect::<Result<_, _>>()?;

    let t0 = Instant::now();
    let truth = &mdp.reward;
    // Figure 4a: every method's posterior mean after every round, on the test set at rho_test.
    let estimates: Vec<&[f64]> =
        runs.iter().flat_map(|(recs, _)| recs.iter().map(|r| r.posterior.mean.as_slice())).collect();
    let by_round = instance_test_spec(cfg, instance, seed).losses(&mdp, &estimates);
    let base_by_round = test_set_losses(std::slice::from_ref(&mdp.transitions), truth, &estimates, gamma);
    // Figure 4b: the final posterior means, one fresh test set per rho. Test environments are generated where
    // they are evaluated and dropped at once, so memory stays small even for 11 x 501 environments.
    let finals: Vec<&[f64]> =
        runs.iter().map(|(recs, _)| recs.last().expect("at least one round").posterior.mean.as_slice()).collect();
    let by_rho: Vec<Vec<f64>> =
        cfg.rho_sweep.iter().map(|&rho| instance_sweep_spec(cfg, instance, seed, rho).losses(&mdp, &finals)).collect();
    let eval_seconds = t0.elapsed().as_secs_f64();

    let r = cfg.rounds;
    let methods = runs
        .into_iter()
        .enumerate()
        .map(|(m, (rounds, loop_seconds))| MethodRun {
            method: cfg.methods[m],
            loss_by_round: by_round[m * r..(m + 1) * r].to_vec(),
            base_loss_by_round: base_by_round[m * r..(m + 1) * r].to_vec(),
            loss_by_rho: by_rho.iter().map(|row| row[m]).collect(),
            rounds,
            loop_seconds,
        })
        .collect();
    Ok(InstanceResult { instance, instance_seed: root, true_reward: mdp.reward.clone(), methods, eval_seconds })
}

/// Aggregate instances into per-method curves (mean and standard error over instances).
pub fn aggregate(cfg: &RandomMdpConfig, instances: &[InstanceResult]) -> Vec<MethodSummary> {
    cfg.methods
        .iter()
        .enumerate()
        .map(|(m, &method)| {
            let runs: Vec<&MethodRun> = instances.iter().map(|i| &i.methods[m]).collect();
            let by_round = (0..cfg.rounds)
                .map(|k| Stat::of(&runs.iter().map(|r| r.loss_by_round[k]).collect::<Vec<_>>()))
                .collect();
            let by_rho = (0..cfg.rho_sweep.len())
                .map(|j| Stat::of(&runs.iter().map(|r| r.loss_by_rho[j]).collect::<Vec<_>>()))
                .collect();
            MethodSummary { method, by_round, by_rho, rho: cfg.rho_sweep.clone() }
        })
        .collect()
}

/// Run instances `0..cfg.instances` and aggregate them. Instances run side by side (each is a pure function of
/// its index and the seed), so the result does not depend on the thread count.
pub fn run_experiment(
    cfg: &RandomMdpConfig,
    seed: u64,
    progress: &dyn Progress,
) -> Result<ExperimentResult, RandomMdpError> {
    run_experiment_with(cfg, seed, progress, &|_| Ok(()))
}

/// [`run_experiment`], calling `on_instance` as each instance finishes (e.g. to save it; instances finish in
/// any order).
///
/// Why side by side: within an instance the methods' loops run in parallel, but ED's is the longest by far, so
/// one core would idle until it ends and the evaluation starts; a second instance fills that core.
pub fn run_experiment_with(
    cfg: &RandomMdpConfig,
    seed: u64,
    progress: &dyn Progress,
    on_instance: &(dyn Fn(&InstanceResult) -> Result<(), RandomMdpError> + Sync),
) -> Result<ExperimentResult, RandomMdpError> {
    cfg.validate()?;
    let t0 = Instant::now();
    let instances: Vec<InstanceResult> = (0..cfg.instances)
        .into_par_iter()
        .map(|i| {
            let res = run_instance(cfg, i, seed, progress)?;
            on_instance(&res)?;
            Ok(res)
        })
        .collect::<Result<_, RandomMdpError>>()?;
    let summary = aggregate(cfg, &instances);
    Ok(ExperimentResult { config: cfg.clone(), seed, instances, summary, seconds: t0.elapsed().as_secs_f64() })
}

/// `loss_by_round.csv` (`method,round,mean,se,n`, rounds 1-based).
pub fn loss_by_round_csv(result: &ExperimentResult) -> String {
    let mut s = String::from("method,round,mean,se,n\n");
    for m in &result.summary {
        for (k, st) in m.by_round.iter().enumerate() {
            let _ = writeln!(s, "{},{},{},{},{}", m.method.name(), k + 1, st.mean, st.se, st.n);
        }
    }
    s
}

/// `loss_by_rho.csv` (`method,rho,mean,se,n`).
pub fn loss_by_rho_csv(result: &ExperimentResult) -> String {
    let mut s = String::from("method,rho,mean,se,n\n");
    for m in &result.summary {
        for (rho, st) in m.rho.iter().zip(&m.by_rho) {
            let _ = writeln!(s, "{},{},{},{},{}", m.method.name(), rho, st.mean, st.se, st.n);
        }
    }
    s
}

/// Write `loss_by_round.csv`, `loss_by_rho.csv` and `results.json` (the whole [`ExperimentResult`]) into `dir`
/// (created if needed), each atomically.
pub fn write_csv(result: &ExperimentResult, dir: &Path) -> Result<(), RandomMdpError> {
    write_atomic(&dir.join("loss_by_round.csv"), loss_by_round_csv(result).as_bytes())?;
    write_atomic(&dir.join("loss_by_rho.csv"), loss_by_rho_csv(result).as_bytes())?;
    write_json_atomic(&dir.join("results.json"), result)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn defaults_are_the_papers_and_valid() {
        let c = RandomMdpConfig::default();
        c.validate().unwrap();
        assert_eq!(
            (c.n_states, c.n_actions, c.choices_per_state, c.n_test, c.rounds, c.instances),
            (50, 4, 15, 500, 10, 5)
        );
        assert_eq!(c.rho_sweep.len(), 11);
        assert_eq!((c.rho_sweep[0], c.rho_sweep[3], c.rho_sweep[10]), (0.0, 0.3, 1.0));
        assert_eq!(c.birl.chains * (c.birl.burn_in + c.birl.steps), 5_000);
        assert_eq!(c.progress_total(), 5 * 3 * 10 * 5_000);
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<RandomMdpConfig>(&json).unwrap(), c);
        let partial: RandomMdpConfig = serde_json::from_str(r#"{"instances": 2}"#).unwrap();
        assert_eq!(partial.instances, 2);
        assert_eq!(partial.n_states, 50);
        assert!(serde_json::from_str::<RandomMdpConfig>(r#"{"instance": 2}"#).is_err());
        // Nested settings are partial too: missing fields of `evi` and its `polish` take their defaults.
        let evi: RandomMdpConfig =
            serde_json::from_str(r#"{"evi": {"max_evaluated": 0, "polish": {"max_passes": 1}}}"#).unwrap();
        assert_eq!((evi.evi.max_evaluated, evi.evi.tol, evi.evi.max_sweeps), (0, c.evi.tol, c.evi.max_sweeps));
        assert_eq!((evi.evi.polish.max_passes, evi.evi.polish.max_evals), (1, c.evi.polish.max_evals));
        assert!(serde_json::from_str::<RandomMdpConfig>(r#"{"evi": {"max_evaluate": 0}}"#).is_err());
    }

    #[test]
    fn validation_names_the_field() {
        let err = |f: fn(&mut RandomMdpConfig)| {
            let mut c = RandomMdpConfig::default();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert_eq!(err(|c| c.rounds = 0), "rounds: must lie in 1..=10000, got 0");
        // Sizes that used to overflow or abort on allocation are refused with the limit.
        assert!(err(|c| c.n_states = usize::MAX).starts_with("n_states: must lie in 1..=10000"));
        assert!(err(|c| c.n_states = 5_000).starts_with("n_states, n_actions, choices_per_state:"));
        assert!(err(|c| c.n_test = usize::MAX).starts_with("n_test: must lie in 0..=99999"));
        assert!(err(|c| c.instances = 1 << 40).starts_with("instances:"));
        assert!(err(|c| c.horizon = 0).starts_with("horizon:"));
        assert!(err(|c| c.birl.steps = usize::MAX).starts_with("birl.steps:"));
        assert!(err(|c| c.evi.regret.vi_tol = 0.0).starts_with("evi.regret.vi_tol:"));
        assert!(err(|c| c.evi.max_sweeps = 0).starts_with("evi.max_sweeps:"));
        assert!(err(|c| c.n_states = 0).starts_with("n_states:"));
        assert!(err(|c| c.rho_demo = -0.1).starts_with("rho_demo:"));
        assert!(err(|c| c.rho_sweep[4] = f64::NAN).starts_with("rho_sweep[4]:"));
        assert!(err(|c| c.birl.chains = 0).starts_with("birl.chains:"));
        assert!(err(|c| c.methods = vec![]).starts_with("methods:"));
        assert_eq!(err(|c| c.methods = vec![Chooser::Ed, Chooser::Ed]), "methods[1]: `ed` is listed twice");
        assert!(err(|c| c.design_samples = 0).starts_with("design_samples:"));
        assert!(err(|c| c.expert_beta = 0.0).starts_with("expert_beta:"));
    }

    /// The policy-iteration path of the test-set losses gives the value-iteration path's losses.
    #[test]
    fn test_set_losses_match_value_iteration() {
        let cfg = RandomMdpConfig { n_states: 12, n_test: 6, ..Default::default() };
        let mdp = instance_mdp(&cfg, 0, 3);
        let test = instance_test_set(&cfg, &mdp, 0, 3);
        let mut rng = seed::rng(5, 0);
        let estimates: Vec<Vec<f64>> = (0..6).map(|_| (0..12).map(|_| rng.random::<f64>()).collect()).collect();
        let refs: Vec<&[f64]> = estimates.iter().map(|e| e.as_slice()).collect();
        assert!(test.iter().all(PolicySolver::suits), "the policy-iteration path is the one under test");
        let fast = test_set_losses(&test, &mdp.reward, &refs, mdp.gamma);
        for (k, e) in refs.iter().enumerate() {
            let slow: f64 =
                test.iter().map(|t| environment_loss(t, &mdp.reward, e, mdp.gamma)).sum::<f64>() / test.len() as f64;
            assert!((fast[k] - slow).abs() < 1e-9, "estimate {k}: {} vs {slow}", fast[k]);
        }
    }

    #[test]
    fn hand_computed_loss() {
        // Hub: action 0 -> state 1, action 1 -> state 2; states 1 and 2 absorbing. True reward (0, 1, 0),
        // gamma 0.5: V*(0) = 0.5 * 2 = 1, V*(1) = 2, V*(2) = 0. The estimate (0, 0, 1) sends state 0 to 2:
        // V^pi(0) = 0, so the loss is (1 - 0) / 3 averaged over states.
        let t = Transitions::deterministic(3, 2, &[1, 2, 1, 1, 2, 2]).unwrap();
        let loss = environment_loss(&t, &[0.0, 1.0, 0.0], &[0.0, 0.0, 1.0], 0.5);
        assert!((loss - 1.0 / 3.0).abs() < 1e-12, "{loss}");
        assert!(environment_loss(&t, &[0.0, 1.0, 0.0], &[0.0, 1.0, 0.0], 0.5).abs() < 1e-12);
        let v = optimal_values(&t, &[0.0, 1.0, 0.0], 0.5);
        assert!((v[0] - 1.0).abs() < 1e-12 && (v[1] - 2.0).abs() < 1e-12 && v[2].abs() < 1e-12);
    }

    #[test]
    fn stat_by_hand() {
        let s = Stat::of(&[1.0, 2.0, 3.0]);
        assert_eq!((s.mean, s.n), (2.0, 3));
        assert!((s.se - (1.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(Stat::of(&[4.0]), Stat { mean: 4.0, se: 0.0, n: 1 });
    }
}
