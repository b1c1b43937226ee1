//! Bayesian regret of a policy and its minimum over policies (paper Section 4.1).
//!
//! `BR_P(T, pi) = E_{r ~ P}[V*_{r,T} - V^pi_{r,T}]` under the initial distribution. For a fixed policy the value
//! is linear in the reward, so `E_r[V^pi_{r,T}] = V^pi_{r̄,T}` with `r̄` the belief's mean, and the minimising
//! policy is the one optimal for `r̄` (proof of Lemma 1): `min_pi BR_P(T, pi) = E_r[V*_{r,T}] - V*_{r̄,T}`.
//! This needs one value-iteration solve per sample plus one for the mean; each sample is warm-started from the
//! mean's values, which lie close to every sample's.

use edirl_birl::Belief;
use edirl_mdp::{
    policy_evaluation, value_at_init, value_iteration, value_iteration_within, EvalMethod, InversePool, Policy,
    PolicySolver, Transitions, ViOptions,
};

/// Inverses kept while solving a belief's samples in one environment (`S^2` numbers each: 0.6 MB at 50 states).
const BELIEF_POOL: usize = 32;
use serde::{Deserialize, Serialize};

/// Accuracy of the solves inside regret computations.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RegretOptions {
    /// Value-iteration tolerance; each value is then within `tol * gamma / (1 - gamma)` of exact, and so is the
    /// regret (twice that at most).
    pub vi_tol: f64,
}

impl Default for RegretOptions {
    fn default() -> Self {
        RegretOptions { vi_tol: 1e-7 }
    }
}

/// The parts of `min_pi BR_P(T, pi)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Regret {
    /// `E_r[V*_{r,T}]` at the initial distribution.
    pub mean_optimal_value: f64,
    /// `V*_{r̄,T}`: the value of the policy optimal for the posterior mean, under the mean (and so in
    /// expectation under the belief).
    pub mean_reward_value: f64,
    /// Their difference, `min_pi BR_P(T, pi)`.
    pub regret: f64,
}

/// `min_pi BR_P(T, pi)` for the empirical belief `belief` (see the module docs).
///
/// On deterministic transitions (value iteration) only the states reachable from the initial distribution are
/// solved: the regret reads values only there, and in a maze the walls and cut-off cells are a third or more of
/// the states.
pub fn bayesian_regret(t: &Transitions, belief: &Belief, gamma: f64, initial: &[f64], opts: RegretOptions) -> Regret {
    assert_eq!(initial.len(), t.n_states(), "initial distribution length");
    if PolicySolver::suits(t) {
        return belief_values(t, belief, gamma, opts).regret(initial);
    }
    let closed = t.reachable_from(initial.iter().enumerate().filter(|(_, &p)| p > 0.0).map(|(s, _)| s));
    solve_belief(t, belief, gamma, opts, &closed).regret(initial)
}

/// The optimal values in one environment of every belief sample and of the belief's mean: what
/// [`bayesian_regret`] computes before reducing to the initial distribution (the polish step also needs the
/// values themselves).
#[derive(Debug, Clone, PartialEq)]
pub struct BeliefValues {
    /// `V*_{r̄,T}` at every state.
    pub mean: Vec<f64>,
    /// `V*_{r_i,T}` at every state, one per sample.
    pub samples: Vec<Vec<f64>>,
}

impl BeliefValues {
    /// `min_pi BR_P(T, pi)` from these values.
    pub fn regret(&self, initial: &[f64]) -> Regret {
        let mean_reward_value = value_at_init(&self.mean, initial);
        let total: f64 = self.samples.iter().map(|v| value_at_init(v, initial)).sum();
        let mean_optimal_value = total / self.samples.len() as f64;
        Regret { mean_optimal_value, mean_reward_value, regret: mean_optimal_value - mean_reward_value }
    }
}

/// Solve `V*` in `t` for the belief's mean and for every sample (each warm-started from the mean's values).
pub fn belief_values(t: &Transitions, belief: &Belief, gamma: f64, opts: RegretOptions) -> BeliefValues {
    let all: Vec<usize> = (0..t.n_states()).collect();
    solve_belief(t, belief, gamma, opts, &all)
}

/// [`belief_values`], exact at the states of `closed` (a set closed under `t`); by value iteration, the other
/// states' values are not computed.
fn solve_belief(t: &Transitions, belief: &Belief, gamma: f64, opts: RegretOptions, closed: &[usize]) -> BeliefValues {
    let vi = ViOptions { tol: opts.vi_tol, max_sweeps: 1_000_000, ..Default::default() };
    let mean = belief.mean();
    let mut v_mean = vec![0.0; t.n_states()];
    // Stochastic environments: exact policy iteration, each sample starting from the mean's optimal policy
    // (usually optimal or nearly so for the sample too). Deterministic ones: value iteration.
    let mut mean_solver = PolicySolver::suits(t).then(PolicySolver::default);
    match &mut mean_solver {
        Some(ps) => {
            ps.solve(t, &mean, gamma, &mut v_mean, 100);
        }
        None => {
            value_iteration_within(t, &mean, gamma, vi, &mut v_mean, closed);
        }
    }
    // Inverses built for one sample serve the later samples whose optimal policies lie near it.
    let mut pool = InversePool::new(BELIEF_POOL);
    let samples = belief
        .samples
        .iter()
        .map(|r| {
            let mut v = v_mean.clone();
            match &mean_solver {
                Some(ps) => {
                    ps.clone().solve_pooled(t, r, gamma, &mut v, 100, &mut pool);
                }
                None => {
                    value_iteration_within(t, r, gamma, vi, &mut v, closed);
                }
            }
            v
        })
        .collect();
    BeliefValues { mean: v_mean, samples }
}

/// A belief's samples and mean solved in one stochastic environment, with their policy-iteration solvers kept,
/// so that the regret of an environment differing from it in a few states ([`BeliefSolvers::regret_of_variant`])
/// costs low-rank updates of the kept inverses instead of new ones (the polish step scores such neighbours).
pub struct BeliefSolvers {
    t: Transitions,
    mean_reward: Vec<f64>,
    mean: (PolicySolver, Vec<f64>),
    samples: Vec<(PolicySolver, Vec<f64>)>,
}

impl BeliefSolvers {
    /// Solve every sample and the mean in `t` (as [`belief_values`] does); `None` where policy iteration does not
    /// suit `t` (deterministic transitions).
    pub fn new(t: Transitions, belief: &Belief, gamma: f64) -> Option<BeliefSolvers> {
        if !PolicySolver::suits(&t) {
            return None;
        }
        let mean_reward = belief.mean();
        let mut ps = PolicySolver::default();
        let mut v_mean = vec![0.0; t.n_states()];
        ps.solve(&t, &mean_reward, gamma, &mut v_mean, 100);
        let mut pool = InversePool::new(BELIEF_POOL);
        let samples = belief
            .samples
            .iter()
            .map(|r| {
                let (mut s, mut v) = (ps.clone(), v_mean.clone());
                s.solve_pooled(&t, r, gamma, &mut v, 100, &mut pool);
                (s, v)
            })
            .collect();
        Some(BeliefSolvers { t, mean_reward, mean: (ps, v_mean), samples })
    }

    /// The values in the environment they were solved in.
    pub fn values(&self) -> BeliefValues {
        BeliefValues { mean: self.mean.1.clone(), samples: self.samples.iter().map(|(_, v)| v.clone()).collect() }
    }

    /// The discounted state occupancy from `initial` of every sample's optimal policy, then of the mean's (the
    /// polish step's screen), exact from the kept inverses ([`PolicySolver::occupancy`]), in parallel; `None`
    /// if some solver has no inverse (a solve fell back on value iteration).
    pub fn occupancies(&self, gamma: f64, initial: &[f64]) -> Option<Vec<Vec<f64>>> {
        use rayon::prelude::*;
        self.samples
            .par_iter()
            .chain(rayon::iter::once(&self.mean))
            .map(|(ps, _)| ps.occupancy(&self.t, gamma, initial))
            .collect()
    }

    /// `min_pi BR_P(t, pi)` for `t`, which differs from this environment only in the rows of the states `dirty`
    /// (exact policy iteration from each solver's policy; the same value as [`bayesian_regret`] up to rounding).
    pub fn regret_of_variant(
        &self,
        t: &Transitions,
        dirty: &[usize],
        belief: &Belief,
        gamma: f64,
        initial: &[f64],
    ) -> Regret {
        let solve = |(ps, v0): &(PolicySolver, Vec<f64>), r: &[f64]| {
            let (mut ps, mut v) = (ps.clone(), v0.clone());
            ps.solve_variant(&self.t, t, dirty, r, gamma, &mut v, 100);
            value_at_init(&v, initial)
        };
        let mean_reward_value = solve(&self.mean, &self.mean_reward);
        let total: f64 = self.samples.iter().zip(&belief.samples).map(|(s, r)| solve(s, r)).sum();
        let mean_optimal_value = total / self.samples.len() as f64;
        Regret { mean_optimal_value, mean_reward_value, regret: mean_optimal_value - mean_reward_value }
    }
}

/// `BR_P(T, pi)` for a given policy (exact policy evaluation for each sample).
pub fn bayesian_regret_of_policy(
    t: &Transitions,
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    policy: &Policy,
    opts: RegretOptions,
) -> Result<f64, edirl_mdp::MdpError> {
    let vi = ViOptions { tol: opts.vi_tol, max_sweeps: 1_000_000, ..Default::default() };
    let mut total = 0.0;
    let mut v = vec![0.0; t.n_states()];
    for r in &belief.samples {
        v.iter_mut().for_each(|x| *x = 0.0);
        value_iteration(t, r, gamma, vi, &mut v);
        let vp = policy_evaluation(t, r, gamma, policy, EvalMethod::Exact)?;
        total += value_at_init(&v, initial) - value_at_init(&vp, initial);
    }
    Ok(total / belief.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use edirl_mdp::{point_mass, solve};

    /// Hub with two absorbing goals: action 0 -> state 1, action 1 -> state 2.
    fn hub() -> Transitions {
        Transitions::deterministic(3, 2, &[1, 2, 1, 1, 2, 2]).unwrap()
    }

    #[test]
    fn hand_computed_two_sample_regret() {
        // Samples r1 = (0, 1, 0), r2 = (0, 0, 1); mean (0, .5, .5). gamma = 0.5.
        // V*_{r1}(0) = 0.5 * 1 / (1 - 0.5) = 1, same for r2; V*_{mean}(0) = 0.5 * 0.5 / 0.5 = 0.5. BR = 0.5.
        let b = Belief::new(vec![vec![0.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]]).unwrap();
        let r = bayesian_regret(&hub(), &b, 0.5, &point_mass(3, 0), RegretOptions { vi_tol: 1e-12 });
        assert!((r.mean_optimal_value - 1.0).abs() < 1e-9);
        assert!((r.mean_reward_value - 0.5).abs() < 1e-9);
        assert!((r.regret - 0.5).abs() < 1e-9);
        // The minimising policy is optimal for the mean; any optimal-for-mean policy gives the same BR.
        let pi = solve(&hub(), &b.mean(), 0.5, ViOptions::default()).policy;
        let br = bayesian_regret_of_policy(
            &hub(),
            &b,
            0.5,
            &point_mass(3, 0),
            &Policy::Deterministic(pi),
            RegretOptions { vi_tol: 1e-12 },
        )
        .unwrap();
        assert!((br - 0.5).abs() < 1e-9);
    }

    #[test]
    fn point_mass_belief_has_zero_regret() {
        let b = Belief::point(vec![0.3, 0.9, 0.1]);
        let r = bayesian_regret(&hub(), &b, 0.9, &point_mass(3, 0), RegretOptions { vi_tol: 1e-12 });
        assert!(r.regret.abs() < 1e-9);
        // With the default tolerance the error stays within the stated bound 2 * tol * gamma / (1 - gamma).
        let r = bayesian_regret(&hub(), &b, 0.9, &point_mass(3, 0), RegretOptions::default());
        assert!(r.regret.abs() <= 2.0 * 1e-7 * 9.0);
    }

    #[test]
    fn regret_of_a_variant_equals_the_regret_from_scratch() {
        // A 30-state, 3-action dense random MDP, 40 reward samples, and variants that replace every action's
        // row at one, two or five states: the low-rank path must give bayesian_regret's value.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (ns, na, gamma) = (30, 3, 0.9);
        let row = |rng: &mut rand_chacha::ChaCha8Rng| -> Vec<(usize, f64)> {
            let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>().powi(5)).collect();
            let z: f64 = w.iter().sum();
            w.iter().enumerate().map(|(j, x)| (j, x / z)).collect()
        };
        let rows: Vec<Vec<(usize, f64)>> = (0..ns * na).map(|_| row(&mut rng)).collect();
        let t = Transitions::from_rows(ns, na, rows.clone()).unwrap();
        let samples: Vec<Vec<f64>> = (0..40).map(|_| (0..ns).map(|_| rng.random::<f64>()).collect()).collect();
        let belief = Belief::new(samples).unwrap();
        let init = point_mass(ns, 0);
        let solvers = BeliefSolvers::new(t.clone(), &belief, gamma).expect("stochastic");
        let opts = RegretOptions { vi_tol: 1e-12 };
        let here = bayesian_regret(&t, &belief, gamma, &init, opts).regret;
        assert!((solvers.regret_of_variant(&t, &[], &belief, gamma, &init).regret - here).abs() < 1e-9);
        for dirty in [vec![0], vec![7, 19], vec![1, 4, 9, 16, 25]] {
            let mut new_rows = rows.clone();
            for &s in &dirty {
                for a in 0..na {
                    new_rows[s * na + a] = row(&mut rng);
                }
            }
            let tv = Transitions::from_rows(ns, na, new_rows).unwrap();
            let want = bayesian_regret(&tv, &belief, gamma, &init, opts).regret;
            let got = solvers.regret_of_variant(&tv, &dirty, &belief, gamma, &init).regret;
            assert!((got - want).abs() < 1e-9, "{dirty:?}: {got} vs {want}");
        }
    }
}
