//! The learner-expert loop of Framework 1 / Algorithm 1 (ED-BIRL), with pluggable environment choosers
//! (maximin regret, domain randomisation, the fixed base environment) and pluggable experts (simulated here;
//! a person through files or a web page elsewhere).
//!
//! Round `k`: choose `T_k` with the belief after rounds `1..k-1` (the prior in round 1), observe the expert in
//! `T_k`, run BIRL on everything observed so far, and record the round. Every random stream is derived from the
//! seed and the round, so a resumed run continues exactly as an uninterrupted one would.

use crate::extended_vi::{extended_value_iteration, EviOptions};
use crate::information::{score_information, InfoCriterion, InfoOptions};
use crate::regret::{bayesian_regret, RegretOptions};
use crate::scoring::score_candidates;
use edirl_birl::likelihood::Likelihood;
use edirl_birl::mcmc::run_birl;
use edirl_birl::{Belief, BirlConfig, BoltzmannExpert, PosteriorSummary, Progress, Trajectory};
use edirl_core::engine::Expert as EngineExpert;
use edirl_core::{Design, Designer, Engine, EngineError, Learner, Round, Schedule, Stream};
use edirl_envset::{EnvId, EnvironmentSet};
use edirl_mdp::Transitions;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;
use std::sync::Arc;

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
    /// Beyond the paper: the candidate with the largest expected information gain about the reward
    /// ([`crate::information`]); on structured sets, the base and [`InfoOptions::candidates`] random members.
    Info,
}

impl Chooser {
    pub fn name(&self) -> &'static str {
        match self {
            Chooser::Ed => "ed",
            Chooser::Dr => "dr",
            Chooser::Fixed => "fixed",
            Chooser::Info => "info",
        }
    }

    /// The tag of this method's loop seed under a run's seed. An explicit table, so that reordering or adding
    /// methods never changes a random stream.
    pub fn stream_tag(&self) -> u64 {
        match self {
            Chooser::Ed => 10,
            Chooser::Dr => 11,
            Chooser::Fixed => 12,
            Chooser::Info => 13,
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
    /// The information-gain chooser ([`Chooser::Info`]); its horizon must be set (the driver fills it in from
    /// the experiment's demonstration horizon).
    #[serde(default)]
    pub info: InfoOptions,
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
            info: InfoOptions::default(),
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
        let mut rng = Stream::Expert(round).rng(self.seed);
        Ok(self.expert.demonstrate(env, t, &self.reward, self.gamma, &self.initial, n, &mut rng))
    }
}

/// What happened in one round (the engine's [`Round`] with the tabular types): the environment, its regret, the
/// demonstrations, the posterior after them and the time spent designing and inferring.
pub type RoundRecord = Round<EnvId, Trajectory, PosteriorSummary>;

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
    /// A stop was requested ([`edirl_core::interrupt`]).
    #[error("interrupted")]
    Interrupted,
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

/// ED / DR / fixed / information gain over an [`EnvironmentSet`].
pub struct SetChooser<'a> {
    pub set: &'a EnvironmentSet,
    pub method: Chooser,
    pub evi: EviOptions,
    pub candidate_subset: Option<usize>,
    /// The information-gain chooser's settings and assumed inverse temperature.
    pub info: InfoCriterion,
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
            (Chooser::Info, _) => {
                if self.info.opts.horizon == 0 || self.info.opts.trajectories == 0 {
                    return Err("info.horizon, info.trajectories: the information criterion needs the \
                                demonstrations' horizon and number (the experiments fill them in)"
                        .into());
                }
                let ids: Vec<EnvId> = match set {
                    EnvironmentSet::Candidates(c) => {
                        let idx = match self.candidate_subset {
                            Some(k) => c.sample_subset(rng, k),
                            None => (0..c.len()).collect(),
                        };
                        idx.iter().map(|&i| c.candidates()[i].id.clone()).collect()
                    }
                    EnvironmentSet::Structured(_) => std::iter::once(set.base_id())
                        .chain((0..self.info.opts.candidates).map(|_| set.random_id(rng)))
                        .collect(),
                };
                if ids.is_empty() {
                    return Err("the candidate set is empty".into());
                }
                let ts: Vec<Arc<Transitions>> = ids.iter().map(|id| self.resolve(id)).collect::<Result<_, _>>()?;
                let cands: Vec<(EnvId, &Transitions)> = ids.iter().cloned().zip(ts.iter().map(|t| &**t)).collect();
                let (_, best) = score_information(&cands, belief, gamma, initial, &self.info, rng.random());
                // The regret of the chosen environment is computed by the designer, as for DR.
                (ids[best].clone(), None)
            }
        };
        let transitions = self.resolve(&env)?;
        Ok(Choice { env, transitions, regret })
    }

    fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>, String> {
        self.set.resolve(id).map_err(|e| e.to_string())
    }
}

/// Transition functions by environment id, shared by the learner (inference) and the designer (which adds the
/// environments it picks), so each is built once per run.
pub type TransitionCache = Rc<RefCell<HashMap<EnvId, Arc<Transitions>>>>;

/// Multi-environment Bayesian IRL as the engine's [`Learner`]: the belief is the posterior sample.
pub struct BirlLearner<'a> {
    pub n_states: usize,
    pub n_actions: usize,
    pub gamma: f64,
    pub birl: &'a BirlConfig,
    /// Prior draws in the belief of round 1's design.
    pub prior_samples: usize,
    /// Start the chains at the previous round's posterior mean.
    pub warm_start: bool,
    /// Every environment a demonstration may come from must be in here.
    pub cache: TransitionCache,
    pub progress: &'a dyn Progress,
}

impl Learner for BirlLearner<'_> {
    type Env = EnvId;
    type Demo = Trajectory;
    type Belief = Belief;
    type Summary = PosteriorSummary;

    fn prior(&mut self, rng: &mut ChaCha8Rng) -> Result<Belief, String> {
        let samples = (0..self.prior_samples).map(|_| self.birl.prior.sample(self.n_states, rng)).collect();
        Belief::new(samples)
    }

    fn env_of<'d>(&self, demo: &'d Trajectory) -> &'d EnvId {
        &demo.env
    }

    fn check(&self, demo: &Trajectory) -> Result<(), String> {
        if !self.cache.borrow().contains_key(&demo.env) {
            return Err(format!("unknown environment `{}`", demo.env));
        }
        demo.validate(self.n_states, self.n_actions)
    }

    fn update(
        &mut self,
        data: &[Trajectory],
        previous: Option<&PosteriorSummary>,
        seed: u64,
    ) -> Result<(Belief, PosteriorSummary), String> {
        let cache = self.cache.borrow();
        let lik = Likelihood::new(self.gamma, self.n_states, self.n_actions, data, |id: &EnvId| {
            cache.get(id).cloned().ok_or_else(|| format!("unknown environment `{id}`"))
        })?;
        let init = if self.warm_start { previous.map(|p| p.mean.as_slice()) } else { None };
        let res = run_birl(&lik, self.birl, init, seed, self.progress).map_err(|e| e.to_string())?;
        Ok((res.belief, res.summary))
    }
}

/// An [`EnvironmentChooser`] as the engine's [`Designer`]: designs with a subsample of `design_samples` of the
/// belief, scores choosers that do not (DR, fixed) by the regret of what they picked, and caches the picked
/// environment's transitions for inference.
pub struct ChooserDesigner<'a> {
    pub chooser: &'a mut dyn EnvironmentChooser,
    pub design_samples: usize,
    pub gamma: f64,
    pub initial: &'a [f64],
    pub regret: RegretOptions,
    pub cache: TransitionCache,
}

impl<'a, 'b> Designer<BirlLearner<'b>> for ChooserDesigner<'a> {
    fn choose(&mut self, round: usize, belief: &Belief, rng: &mut ChaCha8Rng) -> Result<Design<EnvId>, String> {
        let design_belief = belief.subsample(self.design_samples);
        let choice = self.chooser.choose(round, &design_belief, self.gamma, self.initial, rng)?;
        let regret = match choice.regret {
            Some(r) => r,
            None => bayesian_regret(&choice.transitions, &design_belief, self.gamma, self.initial, self.regret).regret,
        };
        self.cache.borrow_mut().insert(choice.env.clone(), choice.transitions);
        Ok(Design { env: choice.env, regret: Some(regret) })
    }
}

/// A tabular [`Expert`] as the engine's expert (it is handed the environment's transitions).
struct ExpertAdapter<'a> {
    expert: &'a mut dyn Expert,
    cache: TransitionCache,
}

impl EngineExpert<EnvId, Trajectory> for ExpertAdapter<'_> {
    fn demonstrate(&mut self, round: usize, env: &EnvId, n: usize) -> Result<Vec<Trajectory>, String> {
        let t = self.cache.borrow().get(env).cloned().ok_or_else(|| format!("unknown environment `{env}`"))?;
        self.expert.demonstrate(round, env, &t, n)
    }
}

/// The engine's schedule of a [`LoopConfig`].
pub fn schedule(cfg: &LoopConfig) -> Schedule {
    Schedule { rounds: cfg.rounds, per_round: cfg.trajectories_per_round, first_round: cfg.first_round_trajectories }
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
    // Unset numbers of simulated demonstrations default to the loop's per round; the horizon has no default here.
    let opts = cfg.info.resolved(cfg.trajectories_per_round, 0);
    let info = InfoCriterion { opts, beta: cfg.birl.beta };
    let mut ch = SetChooser { set, method: chooser, evi: cfg.evi, candidate_subset: cfg.candidate_subset, info };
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

/// Run the loop with any [`EnvironmentChooser`] on the [`Engine`]. `resume` holds rounds already completed (e.g.
/// read back from disk): their environments and demonstrations are reused and the run continues with the next
/// round. `on_round` is called after every new round with the record and the new belief (to write results as
/// they come).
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
    let cache: TransitionCache = Rc::default();
    for rec in resume {
        let t = chooser.resolve(&rec.env).map_err(|e| LoopError::Resume(format!("round {}: {e}", rec.round)))?;
        cache.borrow_mut().insert(rec.env.clone(), t);
    }
    let learner = BirlLearner {
        n_states: ns,
        n_actions: na,
        gamma,
        birl: &cfg.birl,
        prior_samples: cfg.design_samples,
        warm_start: cfg.warm_start,
        cache: cache.clone(),
        progress,
    };
    let designer = ChooserDesigner {
        chooser,
        design_samples: cfg.design_samples,
        gamma,
        initial,
        regret: cfg.evi.regret,
        cache: cache.clone(),
    };
    let mut engine = Engine::new(learner, designer, schedule(cfg), seed);
    engine.resume(resume.to_vec()).map_err(LoopError::from)?;
    let mut exp = ExpertAdapter { expert, cache };
    engine.run(&mut exp, on_round).map_err(LoopError::from)?;
    let belief = engine.belief().map_err(LoopError::from)?.clone();
    Ok(LoopResult { rounds: engine.rounds().to_vec(), belief })
}

impl From<EngineError> for LoopError {
    fn from(e: EngineError) -> Self {
        match e {
            EngineError::Resume(m) => LoopError::Resume(m),
            EngineError::Design(m) => LoopError::Design(m),
            EngineError::Expert(m) => LoopError::Expert(m),
            EngineError::Inference(m) => LoopError::Inference(m),
            EngineError::Output(m) => LoopError::Output(m),
            // run_loop_with drives the engine in order; a state error here is a bug, reported as the design's.
            EngineError::State(m) => LoopError::Design(m),
            EngineError::Interrupted => LoopError::Interrupted,
        }
    }
}
