//! ED-AIRL (paper Algorithm 2 with the arbitrary-set variant of Appendix B, reference notes §3) on the
//! [`edirl_core::Engine`] that runs ED-BIRL: an AIRL [`Learner`] whose belief is uniform over point estimates
//! (one AIRL per selected design, on that design's demonstrations only) with AIRL-ME on everything as the best
//! guess, and a [`Designer`] that scores candidate designs by an estimate of their maximin regret.
//!
//! Everything expensive is a unit of work ([`crate::units`]): the learner only *names* its AIRL runs (specs are
//! cheap and content-addressed); the designer runs what its choice needs, in parallel, and a policy already
//! trained for the same design, reward, settings and seed is never trained again (across rounds, methods and
//! reruns after `kill -9`).

use crate::airl::AirlConfig;
use crate::reward::LearnedReward;
use crate::units::World;
use edirl_core::engine::Expert as EngineExpert;
use edirl_core::{Design, Designer, Learner};
use edirl_learn::trajectory::{self, Trajectory};
use edirl_learn::PpoConfig;
use edirl_units::{Backend, Event, InputRef, Registry, Store, UnitId, UnitSpec};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::HashMap;
use std::sync::Arc;

/// A 64-bit FNV-1a hash of a string, for seeds that follow a design key (not for security).
pub(crate) fn fnv(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The belief: point estimates per selected design (in the order selected) and the best guess, as units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AirlBelief {
    /// The designs with demonstrations, in the order they were first demonstrated in.
    pub designs: Vec<String>,
    /// `estimates[j]`: AIRL on `designs[j]`'s demonstrations only (empty when the learner does not keep them).
    pub estimates: Vec<UnitId>,
    /// AIRL-ME on every demonstration (AIRL while there is one design); `None` before any demonstration.
    pub best: Option<UnitId>,
    /// The specs behind the ids: the learner only names units; whoever needs one adds it to the store
    /// ([`AirlBelief::add`]), so units nobody needs (the last round's point estimate) are never planned.
    #[serde(skip)]
    pub specs: HashMap<UnitId, UnitSpec>,
}

impl AirlBelief {
    /// Adds the unit `id` of this belief to the store's plan (a no-op if it is there).
    pub fn add(&self, store: &Store, id: &UnitId) -> Result<UnitId, String> {
        let spec = self.specs.get(id).ok_or_else(|| format!("unit {id} is not one of this belief's"))?;
        store.add(spec).map_err(|e| e.to_string())
    }
}

/// Runs units and tells an observer (a progress bar) about them.
pub struct Executor<'a> {
    pub store: &'a Store,
    pub registry: &'a Registry,
    /// Where units run: this machine's threads ([`Backend::Local`]) or an outside launcher such as a Ray
    /// cluster ([`Backend::External`]). The outputs are the same either way (units are deterministic).
    pub backend: Backend<'a>,
    pub observer: &'a (dyn Fn(&Event) + Sync),
}

impl Executor<'_> {
    /// Runs `ids` (and what they depend on) unless done; an error names the first unit that failed.
    pub fn run(&self, ids: Vec<UnitId>) -> Result<(), String> {
        if ids.is_empty() {
            return Ok(());
        }
        let summary = self
            .backend
            .run(self.store, self.registry, Some(ids), &mut |e| (self.observer)(e))
            .map_err(|e| e.to_string())?;
        match edirl_units::first_failure(&summary) {
            Some(line) => Err(line),
            None => Ok(()),
        }
    }
}

/// The demonstrations as a content-addressed file input of the store (`inputs/<sha>.jsonl`).
pub fn demo_input(store: &Store, demos: &[Trajectory]) -> Result<InputRef, String> {
    let text = trajectory::to_jsonl(demos);
    let sha = edirl_units::sha256_bytes(text.as_bytes());
    let rel = format!("inputs/{sha}.jsonl");
    let path = store.dir().join(&rel);
    if !path.exists() {
        edirl_core::files::write_atomic(&path, text.as_bytes()).map_err(|e| e.to_string())?;
    }
    store.file_input(&rel).map_err(|e| e.to_string())
}

/// The spec of an AIRL (one design) or AIRL-ME (several) run on these designs' demonstrations.
pub fn airl_spec(
    store: &Store,
    task: &str,
    groups: &[(String, Vec<Trajectory>)],
    cfg: &AirlConfig,
    seed: u64,
) -> Result<UnitSpec, String> {
    let designs: Vec<&String> = groups.iter().map(|(d, _)| d).collect();
    let mut params = json!({"task": task, "designs": designs, "config": cfg});
    if cfg.kind == crate::Kind::Gail {
        // GAIL's discriminator sees the generator's actions clipped since revision 2 (2026-12-21): the field gives
        // GAIL runs new unit ids, so a folder from before reruns them instead of reusing their outputs.
        params["revision"] = json!(crate::airl::GAIL_REVISION);
    }
    let mut spec = UnitSpec::new("airl", seed, params);
    for (k, (_, demos)) in groups.iter().enumerate() {
        spec = spec.with_input(format!("demos-{k}"), demo_input(store, demos)?);
    }
    Ok(spec)
}

/// ED-AIRL's reward learner (and DR-AIRL's and AIRL's, which keep no point estimates).
pub struct AirlLearner<'a, W: World> {
    pub world: &'a W,
    pub store: &'a Store,
    /// The run's seed: point estimates and best guesses are seeded from it and the designs they cover, so the
    /// same estimate in another round (or another method with the same seed) is the same unit.
    pub seed: u64,
    /// The point estimates' (and a one-design best guess's) AIRL settings.
    pub airl: AirlConfig,
    /// The best guess's AIRL-ME settings (two or more designs).
    pub airl_me: AirlConfig,
    /// The best guess's settings while there is one design: the paper's AIRL-ME with one design (ED), or the
    /// AIRL baseline's AIRL. Its own run, seeded apart from the point estimate, so ED's first regret estimate
    /// compares two independent fits (as the authors' second AIRL run does).
    pub best_single: AirlConfig,
    /// Keep a point estimate per design (ED needs them; DR and AIRL do not).
    pub estimates: bool,
}

impl<W: World> Learner for AirlLearner<'_, W> {
    type Env = String;
    type Demo = Trajectory;
    type Belief = AirlBelief;
    type Summary = AirlBelief;

    fn prior(&mut self, _rng: &mut ChaCha8Rng) -> Result<AirlBelief, String> {
        Ok(AirlBelief { designs: Vec::new(), estimates: Vec::new(), best: None, specs: HashMap::new() })
    }

    fn env_of<'d>(&self, demo: &'d Trajectory) -> &'d String {
        &demo.design
    }

    fn check(&self, demo: &Trajectory) -> Result<(), String> {
        demo.validate()?;
        if demo.task != self.world.task() {
            return Err(format!("task: {:?}, but this run is for {:?}", demo.task, self.world.task()));
        }
        self.world.make(&demo.design, 0).map(|_| ()).map_err(|e| format!("design: {:?}: {e}", demo.design))
    }

    fn update(
        &mut self,
        data: &[Trajectory],
        _previous: Option<&AirlBelief>,
        _seed: u64,
    ) -> Result<(AirlBelief, AirlBelief), String> {
        let mut groups: Vec<(String, Vec<Trajectory>)> = Vec::new();
        for t in data {
            match groups.iter_mut().find(|(d, _)| *d == t.design) {
                Some((_, g)) => g.push(t.clone()),
                None => groups.push((t.design.clone(), vec![t.clone()])),
            }
        }
        let task = self.world.task().to_string();
        let estimate = |j: usize| -> Result<UnitSpec, String> {
            airl_spec(
                self.store,
                &task,
                &groups[j..=j],
                &self.airl,
                edirl_core::seed::derive(self.seed, fnv(&groups[j].0)),
            )
        };
        let mut specs = HashMap::new();
        let mut name = |spec: UnitSpec| {
            let id = spec.id();
            specs.insert(id.clone(), spec);
            id
        };
        let estimates = if self.estimates {
            (0..groups.len()).map(|j| estimate(j).map(&mut name)).collect::<Result<Vec<_>, _>>()?
        } else {
            Vec::new()
        };
        let key = groups.iter().map(|(d, _)| d.as_str()).collect::<Vec<_>>().join("|");
        let best_seed = edirl_core::seed::derive(self.seed, fnv(&key) ^ 0x6265_7374);
        let cfg = if groups.len() == 1 { &self.best_single } else { &self.airl_me };
        let best = Some(name(airl_spec(self.store, &task, &groups, cfg, best_seed)?));
        let b = AirlBelief { designs: groups.into_iter().map(|(d, _)| d).collect(), estimates, best, specs };
        Ok((b.clone(), b))
    }
}

/// How a designer picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// Maximin regret over a random subset of the remaining designs (ED-AIRL).
    Ed,
    /// Uniformly among the remaining designs (DR-AIRL).
    Dr,
    /// The base design every round (AIRL).
    Fixed,
}

/// Which policies stand for the inner `min_π` of a candidate's maximin regret (paper Eq. 5): the regret of a
/// design is that of the *best* policy for the belief there, and the estimate knows only the policies it trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyMin {
    /// The best guess's policy alone (the authors' code, reference notes §3).
    #[default]
    BestGuess,
    /// The least regret among every policy trained in the candidate: the best guess's and each point estimate's
    /// (each scored against all estimates). A closer stand-in for `min_π`, and one that a failed PPO run of the
    /// best guess cannot inflate. With a single estimate its own policy has regret 0 everywhere, so that round
    /// falls back to the best guess.
    AllPolicies,
}

/// What stands for `V*_j`, the value under estimate `R_j` of a policy optimal for it, in a candidate's value gaps
/// `Δ_j = V*_j − V̄_j` (with two or more estimates; with one the gap is absolute, paper App. B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VStar {
    /// The policy trained for `R_j` (paper Alg. 3, the authors' code). PPO noise can leave it below the best
    /// guess's policy under `R_j`, and then `Δ_j < 0`: a candidate can score below a disabled design, whose gaps
    /// are exactly 0 (common random numbers), and the maximin picks the design where nothing can be learned.
    #[default]
    Own,
    /// The best mean value under `R_j` among every policy trained at the candidate (the best guess's and each
    /// estimate's): a stand-in for `max_π V_j` at least as close as [`VStar::Own`]'s, so that every gap is at
    /// least 0, as a regret is by definition. It uses only policies the estimate trains anyway (their rollouts
    /// scored under every estimate).
    BestKnown,
}

/// Warm starts for the regret estimate's policies (beyond the paper and the authors' code, whose inner policies
/// start afresh): a policy for a reward starts from that reward's own AIRL generator (`policy-0.json` of the AIRL
/// or AIRL-ME unit that learned it: the policy trained against the discriminator whose `g` the reward is, in the
/// run's first design) and trains `total_timesteps` instead of `inner_ppo`'s. The generator already acts well
/// for its reward in its own design; PPO adapts it to the candidate. Only the learner's own outputs are used.
///
/// A reward whose generator ran in a disabled design (actions change nothing there, so it learned nothing about
/// acting) starts its policies afresh with `inner_ppo`'s budget.
///
/// Common random numbers hold as before for the environment and action noise (one training and one rollout seed
/// per design), but not for the starting network: the best guess's and each estimate's policies start from
/// their own generators. A design where actions change nothing still has a value gap of exactly zero.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmStart {
    /// PPO steps of each warm-started policy.
    pub total_timesteps: u64,
}

/// One candidate's regret estimate in a round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub design: String,
    /// `Δ_j`: the value gap under estimate `j` (absolute while there is one estimate).
    pub gaps: Vec<f64>,
    /// `Σ_j Δ_j` over the round's value range.
    pub regret: f64,
    /// The policy whose regret `regret` is: 0 for the best guess's, `1 + j` for estimate `j`'s
    /// ([`PolicyMin::AllPolicies`]; absent in older records: the best guess).
    #[serde(default)]
    pub policy: usize,
}

/// Picks the next design: the base first, then by [`Rule`] among the designs not yet chosen (disabled ones
/// stay in the pool, as in the paper).
pub struct AirlDesigner<'a, W: World> {
    pub rule: Rule,
    pub world: &'a W,
    pub exec: Executor<'a>,
    pub base: String,
    /// The demo set's designs (the base may be among them; it is never chosen twice).
    pub pool: Vec<String>,
    /// Candidates scored per ED round.
    pub subset: usize,
    /// The policy optimisation of the regret estimate (the expert's PPO settings with a smaller budget).
    pub inner_ppo: PpoConfig,
    /// Stochastic rollouts per policy for the values.
    pub rollouts: usize,
    /// The policies of the inner minimum.
    pub policy_min: PolicyMin,
    /// What stands for `V*_j` in the value gaps.
    pub v_star: VStar,
    /// Start each policy from its reward's AIRL generator (`None`: afresh, the paper's way).
    pub warm_start: Option<WarmStart>,
    pub seed: u64,
    /// Per round (1-based index into this), the candidates scored (ED only).
    pub scored: HashMap<usize, Vec<Candidate>>,
}

/// The spec of a policy optimised on a reward unit's `reward.json` in `design` (cached across rounds: the spec,
/// and so its id, depends only on the design, the reward, the settings and the seed). Every policy of a
/// candidate shares one training seed and one rollout seed, both derived from the design alone (common random
/// numbers): the best guess's policy and each estimate's start from the same network and see the same
/// environment noise, so their value gap reflects the rewards more than the luck of two PPO runs, and a design
/// where actions change nothing (a disabled one) has a value gap of exactly zero. With `warm`, the policy starts
/// from the reward unit's generator (input `init`) and trains `warm.total_timesteps` ([`WarmStart`]); without,
/// the spec (and its id) is what it always was.
pub fn policy_spec(
    task: &str,
    design: &str,
    reward: &UnitId,
    ppo: &PpoConfig,
    rollouts: usize,
    seed: u64,
    warm: Option<&WarmStart>,
) -> UnitSpec {
    let rollout_seed = edirl_core::seed::derive(seed, fnv(design));
    let seed = edirl_core::seed::derive(seed, fnv(design) ^ 0x7070_6f6c);
    let ppo = match warm {
        Some(w) => PpoConfig { total_timesteps: w.total_timesteps, ..ppo.clone() },
        None => ppo.clone(),
    };
    let params =
        json!({"task": task, "design": design, "ppo": ppo, "rollouts": rollouts, "rollout_seed": rollout_seed});
    let spec = UnitSpec::new("policy", seed, params).with_input("reward", InputRef::unit(reward, "reward.json"));
    match warm {
        Some(_) => spec.with_input("init", InputRef::unit(reward, "policy-0.json")),
        None => spec,
    }
}

/// Per trajectory, `Σ_t R(s_t)` over the states actions were taken in (raw `g`, undiscounted, as the authors).
pub fn values(reward: &LearnedReward, trajs: &[Trajectory]) -> Vec<f64> {
    trajs
        .iter()
        .map(|t| {
            let flat: Vec<f32> = t.obs[..t.len()].iter().flatten().copied().collect();
            reward.eval(&flat).iter().map(|&v| v as f64).sum()
        })
        .collect()
}

/// The regret estimate of reference notes §3, steps 4-5, with the paper's normalisation (App. B: "point estimates
/// learned by AIRL must all be normalised with their minimum and maximum"): per candidate and estimate `j`,
/// `Δ_j = mean V*_j − mean V̄_j` (`V*_j`: values under `R_j` of the policy optimal for `R_j`; `V̄_j`: of the
/// policy for the best guess), absolute while there is one estimate; the regret is `Σ_j Δ_j / range_j`, where
/// `range_j` is the range (max − min) of every value under `R_j` in the round. Each estimate's `g` has a scale of
/// its own (AIRL fixes it only up to the discriminator's fit), so dividing the sum by one range for the round (the
/// authors' code: the same argmax as no normalisation at all) lets the estimate with the largest scale decide;
/// per estimate, each counts alike. `star[c][j]` and `bar[c][j]` hold per-trajectory values.
pub fn regret_estimates(star: &[Vec<Vec<f64>>], bar: &[Vec<Vec<f64>>]) -> Vec<(Vec<f64>, f64)> {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let n_est = star.first().map_or(0, Vec::len);
    let ranges = value_ranges(n_est, |j| star.iter().chain(bar).map(|c| c[j].as_slice()).collect());
    star.iter()
        .zip(bar)
        .map(|(s, b)| {
            let one = s.len() == 1;
            let gaps: Vec<f64> = s
                .iter()
                .zip(b)
                .map(|(vs, vb)| {
                    let d = mean(vs) - mean(vb);
                    if one {
                        d.abs()
                    } else {
                        d
                    }
                })
                .collect();
            let regret = gaps.iter().zip(&ranges).map(|(g, r)| g / r).sum::<f64>();
            (gaps, regret)
        })
        .collect()
}

/// The range (max − min, or 1 if flat) of the values of `cells` under each estimate `j`.
fn value_ranges<'a>(n_est: usize, cells: impl Fn(usize) -> Vec<&'a [f64]>) -> Vec<f64> {
    (0..n_est)
        .map(|j| {
            let (lo, hi) = cells(j)
                .into_iter()
                .flatten()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            if hi > lo {
                hi - lo
            } else {
                1.0
            }
        })
        .collect()
}

/// [`PolicyMin::AllPolicies`]: per candidate, the least normalised regret `Σ_j (mean V*_j − mean V^p_j) /
/// range_j` over its policies `p` (0: the best guess's, `1 + i`: estimate `i`'s), with `vals[c][p][j]` the
/// per-trajectory values under `R_j` of policy `p`'s rollouts in candidate `c` (so `V*_j = vals[c][1 + j][j]`)
/// and `range_j` the range of every value under `R_j` in the round. Returns, per candidate, the best guess's
/// gaps (as [`regret_estimates`]), the least regret and the policy attaining it (the first of ties). With one
/// estimate this is [`regret_estimates`] (see [`PolicyMin::AllPolicies`]).
pub fn min_policy_regrets(vals: &[Vec<Vec<Vec<f64>>>]) -> Vec<(Vec<f64>, f64, usize)> {
    policy_regrets(vals, PolicyMin::AllPolicies, VStar::Own)
}

/// The regret estimate from every policy's values, `vals[c][p][j]` as in [`min_policy_regrets`]: with `v_star`
/// standing for `V*_j` ([`VStar`]) and `policy_min` choosing the policy whose regret counts (the best guess's, or
/// the least over all). `(PolicyMin::BestGuess, VStar::Own)` is [`regret_estimates`] (the paper's rule: its ranges
/// span the best guess's and each estimate's own policy's values), `(PolicyMin::AllPolicies, VStar::Own)` is
/// [`min_policy_regrets`]; otherwise the ranges, as the maxima, run over every policy's values. With one estimate
/// every combination is [`regret_estimates`] (the absolute gap of the best guess's policy).
pub fn policy_regrets(
    vals: &[Vec<Vec<Vec<f64>>>],
    policy_min: PolicyMin,
    v_star: VStar,
) -> Vec<(Vec<f64>, f64, usize)> {
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let n_est = vals.first().map_or(0, |c| c.len().saturating_sub(1));
    if n_est <= 1 || (policy_min, v_star) == (PolicyMin::BestGuess, VStar::Own) {
        let star: Vec<Vec<Vec<f64>>> = vals.iter().map(|c| (0..n_est).map(|j| c[1 + j][j].clone()).collect()).collect();
        let bar: Vec<Vec<Vec<f64>>> = vals.iter().map(|c| c[0].clone()).collect();
        return regret_estimates(&star, &bar).into_iter().map(|(g, r)| (g, r, 0)).collect();
    }
    let ranges = value_ranges(n_est, |j| vals.iter().flat_map(|c| c.iter().map(move |p| p[j].as_slice())).collect());
    vals.iter()
        .map(|c| {
            let star: Vec<f64> = (0..n_est)
                .map(|j| match v_star {
                    VStar::Own => mean(&c[1 + j][j]),
                    VStar::BestKnown => c.iter().map(|p| mean(&p[j])).fold(f64::NEG_INFINITY, f64::max),
                })
                .collect();
            let gaps = |p: usize| -> Vec<f64> { (0..n_est).map(|j| star[j] - mean(&c[p][j])).collect() };
            let regret = |p: usize| gaps(p).iter().zip(&ranges).map(|(g, r)| g / r).sum::<f64>();
            let others = if policy_min == PolicyMin::AllPolicies { c.len() } else { 1 };
            let (best_p, best_r) =
                (1..others).fold((0, regret(0)), |(bp, br), p| if regret(p) < br { (p, regret(p)) } else { (bp, br) });
            (gaps(0), best_r, best_p)
        })
        .collect()
}

impl<W: World> AirlDesigner<'_, W> {
    fn load_reward(&self, id: &UnitId) -> Result<LearnedReward, String> {
        let p = self.exec.store.output(id, "reward.json").map_err(|e| e.to_string())?;
        LearnedReward::load_json(&p)
    }

    fn trajectories(&self, id: &UnitId) -> Result<Vec<Trajectory>, String> {
        let p = self.exec.store.output(id, "trajectories.jsonl").map_err(|e| e.to_string())?;
        trajectory::read_jsonl(&p)
    }

    fn ed(
        &mut self,
        round: usize,
        belief: &AirlBelief,
        remaining: &[String],
        rng: &mut ChaCha8Rng,
    ) -> Result<Design<String>, String> {
        let k = self.subset.min(remaining.len());
        let mut picked = rand::seq::index::sample(rng, remaining.len(), k).into_vec();
        picked.sort_unstable();
        let cands: Vec<&String> = picked.iter().map(|&i| &remaining[i]).collect();
        let best = belief.best.clone().ok_or("ED needs a best guess after round 1")?;
        if belief.estimates.is_empty() {
            return Err("ED needs point estimates (the learner keeps none)".into());
        }
        let task = self.world.task().to_string();
        // A generator of a disabled design is no start (see `WarmStart`); the best guess's first design is the base.
        let warm = |generator_design: &str| self.warm_start.as_ref().filter(|_| !self.world.disabled(generator_design));
        let best_warm = warm(belief.designs.first().ok_or("ED needs a design with demonstrations")?);
        let mut units = Vec::new();
        let mut bar_ids = Vec::new();
        let mut star_ids = Vec::new();
        for c in &cands {
            let b = self
                .exec
                .store
                .add(&policy_spec(&task, c, &best, &self.inner_ppo, self.rollouts, self.seed, best_warm))
                .map_err(|e| e.to_string())?;
            units.push(b.clone());
            bar_ids.push(b);
            let mut row = Vec::new();
            for (est, design) in belief.estimates.iter().zip(&belief.designs) {
                let s = self
                    .exec
                    .store
                    .add(&policy_spec(&task, c, est, &self.inner_ppo, self.rollouts, self.seed, warm(design)))
                    .map_err(|e| e.to_string())?;
                units.push(s.clone());
                row.push(s);
            }
            star_ids.push(row);
        }
        self.exec.run(units)?;
        let rewards: Vec<LearnedReward> =
            belief.estimates.iter().map(|e| self.load_reward(e)).collect::<Result<_, _>>()?;
        let est = match (self.policy_min, self.v_star) {
            // The paper's rule needs each estimate's values on two policies only, not on all of them as
            // `policy_regrets` takes them (the same result, at a fraction of the reward evaluations).
            (PolicyMin::BestGuess, VStar::Own) => {
                let mut star = Vec::new();
                let mut bar = Vec::new();
                for (c, b) in bar_ids.iter().enumerate() {
                    let tb = self.trajectories(b)?;
                    bar.push(rewards.iter().map(|r| values(r, &tb)).collect::<Vec<_>>());
                    let mut row = Vec::new();
                    for (j, r) in rewards.iter().enumerate() {
                        row.push(values(r, &self.trajectories(&star_ids[c][j])?));
                    }
                    star.push(row);
                }
                regret_estimates(&star, &bar).into_iter().map(|(g, r)| (g, r, 0)).collect::<Vec<_>>()
            }
            (policy_min, v_star) => {
                // vals[c][p][j]: policy p's rollouts (0: the best guess's, 1 + i: estimate i's) under R_j.
                let mut vals = Vec::new();
                for (c, b) in bar_ids.iter().enumerate() {
                    let mut per_policy = Vec::new();
                    for id in std::iter::once(b).chain(&star_ids[c]) {
                        let t = self.trajectories(id)?;
                        per_policy.push(rewards.iter().map(|r| values(r, &t)).collect::<Vec<_>>());
                    }
                    vals.push(per_policy);
                }
                policy_regrets(&vals, policy_min, v_star)
            }
        };
        let scored: Vec<Candidate> = cands
            .iter()
            .zip(est)
            .map(|(d, (gaps, regret, policy))| Candidate { design: (*d).clone(), gaps, regret, policy })
            .collect();
        // The first of the largest (ties broken by pool order).
        let best_c = scored.iter().enumerate().fold(0, |bi, (i, c)| if c.regret > scored[bi].regret { i } else { bi });
        let choice = Design { env: scored[best_c].design.clone(), regret: Some(scored[best_c].regret) };
        self.scored.insert(round, scored);
        Ok(choice)
    }
}

impl<'b, W: World> Designer<AirlLearner<'b, W>> for AirlDesigner<'_, W> {
    fn choose(&mut self, round: usize, belief: &AirlBelief, rng: &mut ChaCha8Rng) -> Result<Design<String>, String> {
        if round == 1 || self.rule == Rule::Fixed {
            return Ok(Design { env: self.base.clone(), regret: None });
        }
        let remaining: Vec<String> =
            self.pool.iter().filter(|d| **d != self.base && !belief.designs.contains(d)).cloned().collect();
        if remaining.is_empty() {
            return Err("every design of the pool has been chosen; use fewer rounds".into());
        }
        match self.rule {
            Rule::Dr => Ok(Design { env: remaining[rng.random_range(0..remaining.len())].clone(), regret: None }),
            Rule::Ed => {
                if let Some(b) = &belief.best {
                    let mut need = vec![belief.add(self.exec.store, b)?];
                    for e in &belief.estimates {
                        need.push(belief.add(self.exec.store, e)?);
                    }
                    self.exec.run(need)?;
                }
                self.ed(round, belief, &remaining, rng)
            }
            Rule::Fixed => unreachable!("handled above"),
        }
    }
}

/// An expert that hands out recorded demonstrations: per design, the next `n` not handed out yet.
pub struct RecordedExpert {
    pub demos: HashMap<String, Arc<Vec<Trajectory>>>,
    pub used: HashMap<String, usize>,
}

impl RecordedExpert {
    /// Counts `given` (e.g. a resumed run's demonstrations) as handed out already.
    pub fn mark_used(&mut self, given: &[Trajectory]) {
        for t in given {
            *self.used.entry(t.design.clone()).or_default() += 1;
        }
    }
}

impl EngineExpert<String, Trajectory> for RecordedExpert {
    fn demonstrate(&mut self, _round: usize, env: &String, n: usize) -> Result<Vec<Trajectory>, String> {
        let all = self.demos.get(env).ok_or_else(|| format!("no demonstrations recorded for design {env:?}"))?;
        let used = self.used.entry(env.clone()).or_default();
        if *used + n > all.len() {
            return Err(format!("design {env:?}: {n} more demonstrations asked for, {} left", all.len() - *used));
        }
        let out = all[*used..*used + n].to_vec();
        *used += n;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regret_estimate_by_hand() {
        // Two candidates, one estimate: |Δ| over the range of all values (0..=10).
        let star = vec![vec![vec![10.0, 8.0]], vec![vec![5.0, 5.0]]];
        let bar = vec![vec![vec![0.0, 2.0]], vec![vec![6.0, 4.0]]];
        let r = regret_estimates(&star, &bar);
        assert_eq!(r[0].0, vec![8.0]);
        assert!((r[0].1 - 0.8).abs() < 1e-12);
        assert_eq!(r[1].0, vec![0.0]);
        // Two estimates: signed gaps, each over its own range, summed.
        let star = vec![vec![vec![4.0], vec![1.0]]];
        let bar = vec![vec![vec![2.0], vec![3.0]]];
        let r = regret_estimates(&star, &bar);
        assert_eq!(r[0].0, vec![2.0, -2.0]);
        assert_eq!(r[0].1, 0.0);
        // Per-estimate ranges by hand: candidate 0's gaps (4, -100) on ranges (4, 400) give 1 - 0.25 = 0.75,
        // candidate 1's (1, 300) give 0.25 + 0.75 = 1.
        let star = vec![vec![vec![4.0], vec![0.0]], vec![vec![2.0], vec![400.0]]];
        let bar = vec![vec![vec![0.0], vec![100.0]], vec![vec![1.0], vec![100.0]]];
        let r = regret_estimates(&star, &bar);
        assert_eq!(r[0].0, vec![4.0, -100.0]);
        assert!((r[0].1 - 0.75).abs() < 1e-12, "{r:?}");
        assert!((r[1].1 - 1.0).abs() < 1e-12, "{r:?}");
        // Where the scales decide: estimate 0 says candidate 0 (gap 4 against 0, its whole range), estimate 1,
        // whose g is ~100x larger, says candidate 1 (gap 10 against 0 on a range of 410). Raw sums (4 against 10,
        // the argmax of one range for the round) pick candidate 1; per estimate (1 against 0.024), candidate 0.
        let star = vec![vec![vec![4.0], vec![0.0]], vec![vec![0.0], vec![410.0]]];
        let bar = vec![vec![vec![0.0], vec![0.0]], vec![vec![0.0], vec![400.0]]];
        let r = regret_estimates(&star, &bar);
        assert!(r[0].1 > r[1].1, "{r:?}");
        // A flat round has range 1, not a division by zero.
        let r = regret_estimates(&[vec![vec![1.0]]], &[vec![vec![1.0]]]);
        assert_eq!(r[0].1, 0.0);
    }

    #[test]
    fn min_over_policies_by_hand() {
        // vals[c][p][j]: p = 0 the best guess's policy, p = 1 + i estimate i's; two estimates.
        // Candidate 0: the best guess's policy is poor under both (gaps 4, 4) but estimate 1's policy does well
        // under R_0 too (gap 1, and 0 under its own R_1): the least regret is estimate 1's.
        // Candidate 1: every other policy is poor; the best guess's is the least (gaps 2, 2).
        let c0 = vec![vec![vec![0.0], vec![0.0]], vec![vec![4.0], vec![0.0]], vec![vec![3.0], vec![4.0]]];
        let c1 = vec![vec![vec![2.0], vec![2.0]], vec![vec![4.0], vec![-4.0]], vec![vec![-4.0], vec![4.0]]];
        // Ranges: under R_0 the values span -4..4 (8), under R_1 -4..4 (8).
        let r = min_policy_regrets(&[c0.clone(), c1.clone()]);
        assert_eq!(r[0].0, vec![4.0, 4.0], "the best guess's gaps");
        assert_eq!(r[0].2, 2);
        assert!((r[0].1 - 1.0 / 8.0).abs() < 1e-12, "{r:?}");
        assert_eq!(r[1].2, 0);
        assert!((r[1].1 - (2.0 / 8.0 + 2.0 / 8.0)).abs() < 1e-12, "{r:?}");
        // The best-guess rule (its ranges span only the best guess's and V* values: 4 and 4) picks candidate 0
        // (2 against 1); the minimum picks candidate 1.
        assert!(r[1].1 > r[0].1);
        let star: Vec<Vec<Vec<f64>>> = [&c0, &c1].iter().map(|c| vec![c[1][0].clone(), c[2][1].clone()]).collect();
        let bar: Vec<Vec<Vec<f64>>> = [&c0, &c1].iter().map(|c| c[0].clone()).collect();
        let b = regret_estimates(&star, &bar);
        assert!(b[0].1 > b[1].1, "{b:?}");
        // One estimate: the best guess's |gap|, as regret_estimates (its own policy would score 0 everywhere).
        let one = vec![vec![vec![vec![1.0]], vec![vec![5.0]]], vec![vec![vec![3.0]], vec![vec![2.0]]]];
        let r = min_policy_regrets(&one);
        let e = regret_estimates(&[vec![vec![5.0]], vec![vec![2.0]]], &[vec![vec![1.0]], vec![vec![3.0]]]);
        assert_eq!(r.iter().map(|x| (x.0.clone(), x.1)).collect::<Vec<_>>(), e);
        assert!(r.iter().all(|x| x.2 == 0));
    }

    /// `VStar::BestKnown` by hand: `V*_j` is the best policy's mean under `R_j`, so no gap is negative, and a
    /// candidate whose estimate policies did worse than the best guess's no longer scores below a disabled one.
    #[test]
    fn best_known_v_star_gaps_are_never_negative() {
        // vals[c][p][j]: p = 0 the best guess's policy, 1 + j estimate j's. Candidate 0: both estimate policies
        // worse than the best guess's under their own rewards (PPO noise), estimate 1's policy the best under
        // R_0. Candidate 1: a disabled design, every policy alike.
        let c0 = vec![vec![vec![2.0], vec![3.0]], vec![vec![1.0], vec![0.0]], vec![vec![6.0], vec![2.0]]];
        let c1 = vec![vec![vec![1.0], vec![1.0]]; 3];
        let vals = [c0, c1];
        // The paper's rule: ranges over the best guess's and the own policies' values, R_0 1..2, R_1 1..3.
        let own = policy_regrets(&vals, PolicyMin::BestGuess, VStar::Own);
        assert_eq!(own[0].0, vec![1.0 - 2.0, 2.0 - 3.0]);
        assert!((own[0].1 - (-1.0 / 1.0 - 1.0 / 2.0)).abs() < 1e-12, "{own:?}");
        assert_eq!(own[1].1, 0.0);
        assert!(own[1].1 > own[0].1, "the signed gaps prefer the disabled design");
        let best = policy_regrets(&vals, PolicyMin::BestGuess, VStar::BestKnown);
        // Ranges over every value: R_0 spans 1..6 (5), R_1 0..3 (3). V*_0 = max(2, 1, 6) = 6, V*_1 = max(3, 0,
        // 2) = 3: gaps 4 and 0.
        assert_eq!(best[0].0, vec![4.0, 0.0]);
        assert!((best[0].1 - 4.0 / 5.0).abs() < 1e-12, "{best:?}");
        assert_eq!((best[0].2, best[1].1), (0, 0.0));
        assert!(best.iter().all(|c| c.0.iter().all(|&g| g >= 0.0)));
        // With the inner minimum over policies: estimate 1's policy has gaps 0 and 1 (regret 1/3) < 4/5.
        let min = policy_regrets(&vals, PolicyMin::AllPolicies, VStar::BestKnown);
        assert_eq!(min[0].2, 2);
        assert!((min[0].1 - 1.0 / 3.0).abs() < 1e-12, "{min:?}");
        // With one estimate every rule is regret_estimates.
        let one = vec![vec![vec![vec![1.0]], vec![vec![5.0]]], vec![vec![vec![3.0]], vec![vec![2.0]]]];
        assert_eq!(policy_regrets(&one, PolicyMin::BestGuess, VStar::BestKnown), min_policy_regrets(&one));
    }
}
