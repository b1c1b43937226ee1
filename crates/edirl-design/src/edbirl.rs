//! The learner-expert loop of Framework 1 / Algorithm 1 (ED-BIRL), with pluggable environment choosers
//! (maximin regret, domain randomisation, the fixed base environment) and pluggable experts (simulated here;
//! a person through files or a web page elsewhere).
//!
//! Round `k`: choose `T_k` with the belief after rounds `1..k-1` (the prior in round 1), observe the expert in
//! `T_k`, run BIRL on everything observed so far, and record the round. Every random stream is derived from the
//! seed and the round, so a resumed run continues exactly as an uninterrupted one would.

use crate::extended_vi::{extended_value_iteration, EviOptions};
use crate::regret::{bayesian_regret, RegretOptions};
use crate::scoring::score_candidates;
use edirl_birl::likelihood::Likelihood;
use edirl_birl::mcmc::run_birl;
use edirl_birl::{seed, Belief, BirlConfig, BoltzmannExpert, PosteriorSummary, Progress, Trajectory};
use edirl_envset::{EnvId, EnvironmentSet};
use edirl_mdp::Transitions;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

/// How the learner picks the next demonstration environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Chooser {
    /// Maximin Bayesian regret (ED-BIRL): extended value iteration on structured sets, candidate scoring on
    /// arbitrary sets.
    Ed,
    /// Domain randomisation: a uniformly random member of the set.
    Dr,
    /// Always the base environment.
    Fixed,
}

impl Chooser {
    pub fn name(&self) -> &'static str {
        match self {
            Chooser::Ed => "ed",
            Chooser::Dr => "dr",
            Chooser::Fixed => "fixed",
        }
    }
}

/// Settings of the loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopConfig {
    pub rounds: usize,
    pub trajectories_per_round: usize,
    /// Demonstrations in round 1, if different (the random-MDP experiment uses two).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_round_trajectories: Option<usize>,
    pub birl: BirlConfig,
    /// Posterior samples `|P̂|` used for environment design.
    pub design_samples: usize,
    /// For candidate sets: score a uniformly sampled subset of this size each round (all if `None`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub candidate_subset: Option<usize>,
    #[serde(default)]
    pub evi: EviOptions,
    /// Start each round's chains at the previous round's posterior mean.
    #[serde(default)]
    pub warm_start: bool,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            rounds: 3,
            trajectories_per_round: 2,
            first_round_trajectories: None,
            birl: BirlConfig::default(),
            design_samples: 200,
            candidate_subset: None,
            evi: EviOptions::default(),
            warm_start: false,
        }
    }
}

/// Someone who demonstrates: given an environment, returns trajectories recorded in it.
pub trait Expert {
    fn demonstrate(&mut self, round: usize, env: &EnvId, t: &Transitions, n: usize) -> Result<Vec<Trajectory>, String>;
}

/// A simulated Boltzmann-rational expert with a known reward.
#[derive(Debug, Clone)]
pub struct SimulatedExpert {
    pub expert: BoltzmannExpert,
    pub reward: Vec<f64>,
    pub gamma: f64,
    pub initial: Vec<f64>,
    pub seed: u64,
}

impl Expert for SimulatedExpert {
    fn demonstrate(&mut self, round: usize, env: &EnvId, t: &Transitions, n: usize) -> Result<Vec<Trajectory>, String> {
        let mut rng = seed::rng(self.seed, 3_000 + round as u64);
        Ok(self.expert.demonstrate(env, t, &self.reward, self.gamma, &self.initial, n, &mut rng))
    }
}

/// What happened in one round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundRecord {
    /// 1-based.
    pub round: usize,
    pub env: EnvId,
    /// `min_pi BR` of the chosen environment under the belief it was chosen with.
    pub chosen_regret: f64,
    pub demonstrations: Vec<Trajectory>,
    /// The posterior after this round's demonstrations.
    pub posterior: PosteriorSummary,
    pub design_seconds: f64,
    pub inference_seconds: f64,
}

/// Errors of the loop, by what failed, so that callers can blame the right thing (a config field, a recorded
/// round, the designer, the expert, the sampler, or writing results).
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// A field of the [`LoopConfig`]; the message starts with the field path (`birl.chains: ...`).
    #[error("{0}")]
    Config(String),
    /// The recorded rounds passed as `resume` do not fit this run.
    #[error("{0}")]
    Resume(String),
    /// Choosing the environment of a round failed.
    #[error("{0}")]
    Design(String),
    #[error("{0}")]
    Expert(String),
    #[error("{0}")]
    Inference(String),
    /// The per-round callback failed (typically writing results; its message names the file).
    #[error("{0}")]
    Output(String),
}

/// The environment a chooser picked, with its `min_pi BR` under the design belief when the chooser computed it.
#[derive(Debug, Clone)]
pub struct Choice {
    pub env: EnvId,
    pub transitions: Arc<Transitions>,
    pub regret: Option<f64>,
}

/// Picks the next demonstration environment (Algorithm 1, line 5). Implementations: [`SetChooser`] for
/// [`EnvironmentSet`]s; the maze experiment has its own (obstacle mazes built on demand).
pub trait EnvironmentChooser {
    /// Choose given the design belief `P̂`; `rng` is this round's stream.
    fn choose(
        &mut self,
        round: usize,
        belief: &Belief,
        gamma: f64,
        initial: &[f64],
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<Choice, String>;

    /// The transition function of an id this chooser proposed (used for inference and when resuming).
    fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>, String>;
}

/// ED / DR / fixed over an [`EnvironmentSet`].
pub struct SetChooser<'a> {
    pub set: &'a EnvironmentSet,
    pub method: Chooser,
    pub evi: EviOptions,
    pub candidate_subset: Option<usize>,
}

impl EnvironmentChooser for SetChooser<'_> {
    fn choose(
        &mut self,
        _round: usize,
        belief: &Belief,
        gamma: f64,
        initial: &[f64],
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<Choice, String> {
        let set = self.set;
        let (env, regret) = match (self.method, set) {
            (Chooser::Fixed, _) => (set.base_id(), None),
            (Chooser::Dr, _) => (set.random_id(rng), None),
            (Chooser::Ed, EnvironmentSet::Structured(s)) => {
                let res = extended_value_iteration(s, belief, gamma, initial, self.evi);
                (res.id, Some(res.regret))
            }
            (Chooser::Ed, EnvironmentSet::Candidates(c)) => {
                let idx = match self.candidate_subset {
                    Some(0) => return Err("candidate_subset: must be at least 1".into()),
                    Some(k) => c.sample_subset(rng, k),
                    None => (0..c.len()).collect(),
                };
                if idx.is_empty() {
                    return Err("the candidate set is empty".into());
                }
                let cands: Vec<(EnvId, &Transitions)> =
                    idx.iter().map(|&i| (c.candidates()[i].id.clone(), &*c.candidates()[i].transitions)).collect();
                let (scored, best) = score_candidates(&cands, belief, gamma, initial, self.evi.regret, &());
                (scored[best].id.clone(), Some(scored[best].regret))
            }
        };
        let transitions = self.resolve(&env)?;
        Ok(Choice { env, transitions, regret })
    }

    fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>, String> {
        self.set.resolve(id).map_err(|e| e.to_string())
    }
}

/// The output of a loop: the records and the final belief.
pub struct LoopResult {
    pub rounds: Vec<RoundRecord>,
    pub belief: Belief,
}

/// Run the loop over an [`EnvironmentSet`] with one of the built-in choosers; see [`run_loop_with`].
#[allow(clippy::too_many_arguments)]
pub fn run_loop(
    set: &EnvironmentSet,
    gamma: f64,
    initial: &[f64],
    chooser: Chooser,
    cfg: &LoopConfig,
    expert: &mut dyn Expert,
    seed: u64,
    resume: &[RoundRecord],
    progress: &dyn Progress,
    on_round: &mut dyn FnMut(&RoundRecord, &Belief) -> Result<(), String>,
) -> Result<LoopResult, LoopError> {
    let mut ch = SetChooser { set, method: chooser, evi: cfg.evi, candidate_subset: cfg.candidate_subset };
    run_loop_with(
        &mut ch,
        set.n_states(),
        set.n_actions(),
        gamma,
        initial,
        cfg,
        expert,
        seed,
        resume,
        progress,
        on_round,
    )
}

/// Run the loop with any [`EnvironmentChooser`]. `resume` holds rounds already completed (e.g. read back from
/// disk): their environments and demonstrations are reused and the run continues with the next round.
/// `on_round` is called after every round with the record and the new belief (to write results as they come).
#[allow(clippy::too_many_arguments)]
pub fn run_loop_with(
    chooser: &mut dyn EnvironmentChooser,
    ns: usize,
    na: usize,
    gamma: f64,
    initial: &[f64],
    cfg: &LoopConfig,
    expert: &mut dyn Expert,
    seed: u64,
    resume: &[RoundRecord],
    progress: &dyn Progress,
    on_round: &mut dyn FnMut(&RoundRecord, &Belief) -> Result<(), String>,
) -> Result<LoopResult, LoopError> {
    cfg.validate().map_err(LoopError::Config)?;
    if resume.len() > cfg.rounds {
        return Err(LoopError::Resume(format!(
            "resume: {} rounds recorded but only {} configured",
            resume.len(),
            cfg.rounds
        )));
    }
    let mut cache: HashMap<EnvId, Arc<Transitions>> = HashMap::new();
    fn resolve_cached(
        cache: &mut HashMap<EnvId, Arc<Transitions>>,
        id: &EnvId,
        chooser: &dyn EnvironmentChooser,
    ) -> Result<Arc<Transitions>, String> {
        if let Some(t) = cache.get(id) {
            return Ok(t.clone());
        }
        let t = chooser.resolve(id)?;
        cache.insert(id.clone(), t.clone());
        Ok(t)
    }

    // Round 0's belief: draws from the prior.
    let mut prior_rng = seed::rng(seed, 999);
    let prior_samples = (0..cfg.design_samples).map(|_| cfg.birl.prior.sample(ns, &mut prior_rng)).collect();
    let mut belief = Belief::new(prior_samples).map_err(LoopError::Config)?;
    let mut data: Vec<Trajectory> = Vec::new();
    let mut records: Vec<RoundRecord> = Vec::new();
    let mut last_mean: Option<Vec<f64>> = None;

    let infer = |data: &[Trajectory],
                 resolve: &mut dyn FnMut(&EnvId) -> Result<Arc<Transitions>, String>,
                 round: usize,
                 init: Option<&[f64]>|
     -> Result<edirl_birl::mcmc::BirlResult, LoopError> {
        let lik = Likelihood::new(gamma, ns, na, data, resolve).map_err(LoopError::Inference)?;
        run_birl(&lik, &cfg.birl, init, seed::derive(seed, 2_000 + round as u64), progress)
            .map_err(|e| LoopError::Inference(e.to_string()))
    };

    for round in 1..=cfg.rounds {
        if let Some(rec) = resume.get(round - 1) {
            if rec.round != round {
                return Err(LoopError::Resume(format!("record {} is for round {}", round - 1, rec.round)));
            }
            resolve_cached(&mut cache, &rec.env, &*chooser)
                .map_err(|e| LoopError::Resume(format!("round {round}: {e}")))?;
            data.extend(rec.demonstrations.iter().cloned());
            records.push(rec.clone());
            last_mean = Some(rec.posterior.mean.clone());
            if round == resume.len() {
                // Rebuild the belief the next round designs with (same seed, same samples).
                let init =
                    if cfg.warm_start && round > 1 { Some(resume[round - 2].posterior.mean.clone()) } else { None };
                let res =
                    infer(&data, &mut |id: &EnvId| resolve_cached(&mut cache, id, &*chooser), round, init.as_deref())?;
                belief = res.belief;
            }
            continue;
        }
        let t0 = Instant::now();
        let design_belief = belief.subsample(cfg.design_samples);
        let mut rng = seed::rng(seed, 1_000 + round as u64);
        let choice = chooser
            .choose(round, &design_belief, gamma, initial, &mut rng)
            .map_err(|e| LoopError::Design(format!("round {round}: design: {e}")))?;
        let env = choice.env.clone();
        cache.insert(env.clone(), choice.transitions.clone());
        let t = choice.transitions;
        let chosen_regret = match choice.regret {
            Some(r) => r,
            None => bayesian_regret(&t, &design_belief, gamma, initial, RegretOptions::default()).regret,
        };
        let design_seconds = t0.elapsed().as_secs_f64();

        let n = if round == 1 {
            cfg.first_round_trajectories.unwrap_or(cfg.trajectories_per_round)
        } else {
            cfg.trajectories_per_round
        };
        let demos = expert.demonstrate(round, &env, &t, n).map_err(LoopError::Expert)?;
        for (i, d) in demos.iter().enumerate() {
            if d.env != env {
                return Err(LoopError::Expert(format!(
                    "round {round}: demonstration {i} is tagged `{}` but was requested in `{env}`",
                    d.env
                )));
            }
            d.validate(ns, na).map_err(|e| LoopError::Expert(format!("round {round}: demonstration {i}: {e}")))?;
        }
        data.extend(demos.iter().cloned());

        let t1 = Instant::now();
        let init = if cfg.warm_start { last_mean.clone() } else { None };
        let res = infer(&data, &mut |id: &EnvId| resolve_cached(&mut cache, id, &*chooser), round, init.as_deref())?;
        let inference_seconds = t1.elapsed().as_secs_f64();
        last_mean = Some(res.summary.mean.clone());
        let rec = RoundRecord {
            round,
            env,
            chosen_regret,
            demonstrations: demos,
            posterior: res.summary,
            design_seconds,
            inference_seconds,
        };
        belief = res.belief;
        on_round(&rec, &belief).map_err(LoopError::Output)?;
        records.push(rec);
    }
    Ok(LoopResult { rounds: records, belief })
}
