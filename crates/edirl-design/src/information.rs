//! Expected information gain about the reward: a design criterion beside maximin Bayesian regret.
//!
//! Maximin regret asks where the policy that is best for the belief does worst; information gain asks where the
//! demonstrations would tell the learner most about the reward:
//!
//! `EIG(T) = I(R; D_T) = E_{r ~ P, D ~ p(. | r, T)} [ log p(D | r, T) - log E_{r' ~ P} p(D | r', T) ]`,
//!
//! with `P` the current belief and `p(D | r, T)` the Boltzmann expert model the learner assumes (its inverse
//! temperature, the demonstrations' horizon and number). The transition probabilities in `p(D | r, T)` do not
//! depend on the reward, so only the policy terms `sum_t log pi_r(a_t | s_t)` remain.
//!
//! Estimated by nested Monte Carlo over `N` belief samples, each both the outer draw (simulated demonstrations)
//! and the inner average (Foster et al. 2020's prior contrastive estimate): a lower bound on the EIG that
//! saturates at `ln N`, consistent as `N` grows. One candidate costs `N` solves and `N^2 x steps` look-ups;
//! candidates are scored in parallel (one seed for all: common random numbers, so two candidates are compared on
//! the same simulated expert draws), and the result does not depend on the thread count.

use crate::scoring::Scored;
use edirl_birl::expert::sample_index;
use edirl_birl::Belief;
use edirl_envset::EnvId;
use edirl_mdp::{log_boltzmann_policy, q_values, value_iteration_counted, Transitions, ViOptions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Settings of the information-gain criterion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InfoOptions {
    /// Belief samples `N` (evenly spaced in the design belief): outer and inner draws of the estimate.
    pub samples: usize,
    /// Simulated demonstrations per sample and candidate; `0`: the loop's demonstrations per round.
    pub trajectories: usize,
    /// Steps per simulated demonstration; `0`: the experiment's demonstration horizon.
    pub horizon: usize,
    /// Structured sets: random members scored each round (with the base).
    pub candidates: usize,
}

impl Default for InfoOptions {
    fn default() -> Self {
        InfoOptions { samples: 64, trajectories: 0, horizon: 0, candidates: 32 }
    }
}

impl InfoOptions {
    /// Check every field; messages name it (`samples: ...`).
    pub fn validate(&self) -> Result<(), String> {
        use crate::limits::{check_count, MAX_CANDIDATES, MAX_DESIGN_SAMPLES, MAX_HORIZON, MAX_TRAJECTORIES};
        check_count("samples", self.samples, MAX_DESIGN_SAMPLES)?;
        if self.trajectories > MAX_TRAJECTORIES {
            return Err(format!("trajectories: must lie in 0..={MAX_TRAJECTORIES}, got {}", self.trajectories));
        }
        if self.horizon > MAX_HORIZON {
            return Err(format!("horizon: must lie in 0..={MAX_HORIZON}, got {}", self.horizon));
        }
        check_count("candidates", self.candidates, MAX_CANDIDATES)
    }

    /// These options with the experiment's defaults filled in where a field is `0`.
    pub fn resolved(mut self, trajectories: usize, horizon: usize) -> InfoOptions {
        if self.trajectories == 0 {
            self.trajectories = trajectories;
        }
        if self.horizon == 0 {
            self.horizon = horizon;
        }
        self
    }
}

/// What the information criterion needs besides the belief: the options and the learner's model of the expert.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InfoCriterion {
    pub opts: InfoOptions,
    /// The inverse temperature the learner assumes (its likelihood's).
    pub beta: f64,
}

/// The nested Monte Carlo estimate of `EIG(T)` in nats (see the module), from `seed`.
pub fn expected_information_gain(
    t: &Transitions,
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    c: &InfoCriterion,
    seed: u64,
) -> f64 {
    let samples = belief.subsample(c.opts.samples).samples;
    let n = samples.len();
    let na = t.n_actions();
    let vi = ViOptions::with_tol(1e-8);
    let log_pi: Vec<Vec<f64>> = samples
        .iter()
        .map(|r| {
            let (v, _) = value_iteration_counted(t, r, gamma, vi);
            log_boltzmann_policy(&q_values(t, r, gamma, &v), na, c.beta)
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ll = vec![0.0; n];
    let mut total = 0.0;
    let mut count = 0usize;
    let mut steps: Vec<(usize, usize)> = Vec::with_capacity(c.opts.horizon);
    for (i, lp) in log_pi.iter().enumerate() {
        for _ in 0..c.opts.trajectories {
            steps.clear();
            let mut s = sample_index(initial, rng.random::<f64>());
            for _ in 0..c.opts.horizon {
                let row = &lp[s * na..(s + 1) * na];
                let u: f64 = rng.random();
                // Inverse CDF on exp(log pi), without allocating the row.
                let mut acc = 0.0;
                let mut a = na - 1;
                for (k, &x) in row.iter().enumerate() {
                    acc += x.exp();
                    if u < acc {
                        a = k;
                        break;
                    }
                }
                steps.push((s, a));
                s = t.sample_next(s, a, rng.random::<f64>());
            }
            for (j, lq) in log_pi.iter().enumerate() {
                ll[j] = steps.iter().map(|&(s, a)| lq[s * na + a]).sum();
            }
            let m = ll.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lme = m + (ll.iter().map(|x| (x - m).exp()).sum::<f64>() / n as f64).ln();
            total += ll[i] - lme;
            count += 1;
        }
    }
    if count == 0 {
        0.0
    } else {
        total / count as f64
    }
}

/// Score `candidates` by [`expected_information_gain`] (in the `regret` field of [`Scored`], so reports can share
/// one type) and return them in input order with the index of the best (the earliest on ties).
pub fn score_information(
    candidates: &[(EnvId, &Transitions)],
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    c: &InfoCriterion,
    seed: u64,
) -> (Vec<Scored>, usize) {
    let scored: Vec<Scored> = candidates
        .par_iter()
        .map(|(id, t)| Scored { id: id.clone(), regret: expected_information_gain(t, belief, gamma, initial, c, seed) })
        .collect();
    let mut best = 0;
    for (i, s) in scored.iter().enumerate() {
        if s.regret > scored[best].regret {
            best = i;
        }
    }
    (scored, best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use edirl_mdp::point_mass;

    /// A hub (0) whose action `k` leads to absorbing state `1 + k`; in the "blind" variant every action leads
    /// to state 1, so the expert's choice says nothing about the reward.
    fn hub(blind: bool) -> Transitions {
        let mut next: Vec<usize> = if blind { vec![1, 1, 1] } else { vec![1, 2, 3] };
        for s in 1..4 {
            next.extend([s; 3]);
        }
        Transitions::deterministic(4, 3, &next).unwrap()
    }

    fn crit(samples: usize) -> InfoCriterion {
        InfoCriterion { opts: InfoOptions { samples, trajectories: 4, horizon: 2, candidates: 1 }, beta: 20.0 }
    }

    #[test]
    fn a_point_belief_and_a_blind_environment_carry_no_information() {
        let init = point_mass(4, 0);
        let point = Belief::point(vec![0.0, 1.0, 0.0, 0.5]);
        let c = crit(8);
        assert_eq!(expected_information_gain(&hub(false), &point, 0.9, &init, &c, 1), 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let spread = Belief::new((0..64).map(|_| (0..4).map(|_| rng.random::<f64>()).collect()).collect()).unwrap();
        let blind = expected_information_gain(&hub(true), &spread, 0.9, &init, &c, 1);
        assert!(blind.abs() < 1e-12, "every sample predicts the same actions: {blind}");
        let open = expected_information_gain(&hub(false), &spread, 0.9, &init, &crit(64), 1);
        // Bounded by ln N; a sharp expert's choice among three goals carries about ln 3 nats per demonstration
        // about which goal is best, and four demonstrations at most that much in all (the best goal is one fact).
        assert!(open > 0.5 && open <= (64f64).ln() + 1e-12, "{open}");
        assert!(open < 3f64.ln() + 0.3, "{open}");
        let (scored, best) = score_information(
            &[("blind".into(), &hub(true)), ("open".into(), &hub(false))],
            &spread,
            0.9,
            &init,
            &c,
            1,
        );
        assert_eq!(best, 1, "{scored:?}");
    }

    /// Two belief samples that differ only in which of two goals is better: an expert with `beta` large shows
    /// which one with certainty, so the estimate is exactly `ln 2` (each sample's demonstrations are impossible
    /// under the other).
    #[test]
    fn two_samples_told_apart_with_certainty_give_ln_2() {
        let init = point_mass(4, 0);
        let b = Belief::new(vec![vec![0.0, 1.0, 0.0, 0.0], vec![0.0, 0.0, 1.0, 0.0]]).unwrap();
        let c =
            InfoCriterion { opts: InfoOptions { samples: 2, trajectories: 3, horizon: 1, candidates: 1 }, beta: 1e4 };
        let eig = expected_information_gain(&hub(false), &b, 0.9, &init, &c, 5);
        assert!((eig - 2f64.ln()).abs() < 1e-9, "{eig}");
    }

    #[test]
    fn same_seed_same_scores_whatever_the_thread_count() {
        let init = point_mass(4, 0);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let b = Belief::new((0..32).map(|_| (0..4).map(|_| rng.random::<f64>()).collect()).collect()).unwrap();
        let (t1, t2) = (hub(false), hub(true));
        let cands = [("a".into(), &t1), ("b".into(), &t2)];
        let run = |k: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(k).build().unwrap();
            pool.install(|| score_information(&cands, &b, 0.9, &init, &crit(32), 4))
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn bad_options_name_the_field() {
        let bad = |f: fn(&mut InfoOptions)| {
            let mut o = InfoOptions::default();
            f(&mut o);
            o.validate().unwrap_err()
        };
        assert!(bad(|o| o.samples = 0).starts_with("samples:"));
        assert!(bad(|o| o.candidates = 0).starts_with("candidates:"));
        assert!(bad(|o| o.horizon = usize::MAX).starts_with("horizon:"));
    }
}
