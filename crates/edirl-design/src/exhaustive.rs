//! Brute force over every member of a tiny structured set: the exact maximin environment, used to measure how
//! close extended value iteration gets.

use crate::regret::RegretOptions;
use crate::scoring::{score_candidates, Scored};
use edirl_birl::Belief;
use edirl_envset::{EnvId, StructuredSet};
use edirl_mdp::Transitions;

/// The best member by exact `min_pi BR`, or `None` if the set has more than `limit` members.
pub fn exhaustive_search(
    set: &StructuredSet,
    belief: &Belief,
    gamma: f64,
    initial: &[f64],
    opts: RegretOptions,
    limit: usize,
) -> Option<Scored> {
    let all = set.enumerate(limit)?;
    let envs: Vec<(EnvId, Transitions)> =
        all.iter().map(|c| (set.id_of(c), set.compose(c).expect("enumerated choices are valid"))).collect();
    let refs: Vec<(EnvId, &Transitions)> = envs.iter().map(|(i, t)| (i.clone(), t)).collect();
    let (scored, best) = score_candidates(&refs, belief, gamma, initial, opts, &());
    Some(scored[best].clone())
}
