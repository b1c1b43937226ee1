//! Environment design with arbitrary environments (paper appendix, Algorithm "Environment Design with
//! Arbitrary Environments"): score each candidate by its exact `min_pi BR` and take the best. Candidates are
//! scored in parallel with rayon; the result (and the tie-break: the earliest candidate) does not depend on
//! the thread count.

use crate::regret::{bayesian_regret, RegretOptions};
use edirl_birl::{Belief, Progress};
use edirl_envset::EnvId;
use edirl_mdp::Transitions;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A candidate and its Bayesian regret.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scored {
    pub id: EnvId,
    pub regret: f64,
}

/// Score `candidates` and return them in input order with the index of the best.
pub fn score_candidates(
    candidates: &[(EnvId, &Transitions)],
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    opts: RegretOptions,
    progress: &dyn Progress,
) -> (Vec<Scored>, usize) {
    let scored: Vec<Scored> = candidates
        .par_iter()
        .map(|(id, t)| {
            let r = bayesian_regret(t, belief, gamma, initial, opts).regret;
            progress.inc(1);
            Scored { id: id.clone(), regret: r }
        })
        .collect();
    let mut best = 0;
    for (i, s) in scored.iter().enumerate() {
        if s.regret > scored[best].regret {
            best = i;
        }
    }
    (scored, best)
}
