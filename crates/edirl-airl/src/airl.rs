//! AIRL-ME (paper §5.2, Algorithm 4): one shared state-only reward `g`, one shaping `h_k` and one PPO generator per
//! design, the unweighted mean of the per-design discriminator losses. AIRL is AIRL-ME with one design; GAIL is the
//! same loop with the unshaped discriminator ([`Kind::Gail`]).
//!
//! One iteration:
//! 1. every generator collects a rollout in its design (in parallel over designs);
//! 2. the rollout joins its design's replay queue (the last `replay_batches` rollouts);
//! 3. `disc_steps` discriminator steps; each takes per design `B/2` rows of the newest rollout, `B/2` rows of the
//!    queue and `B` expert rows (all without replacement), with `log π(a|s)` of every row recomputed under the
//!    current policy, and one Adam step over `g` and all `h_k`;
//! 4. every generator optimises on its rollout relabelled with the generator reward ([`RewardMode`]);
//! 5. `g` is snapshotted; the learned reward is the mean of the last `snapshots` snapshots.
//!
//! Differences from the authors' code (`../shared/docs/reference-airl.md`): the discriminator reuses PPO's rollout
//! (as imitation does) instead of sampling 8,400 extra steps per iteration; replayed rows get a fresh `log π`
//! (imitation's choice) instead of their sampling-time one.

use std::borrow::Cow;
use std::collections::VecDeque;

use edirl_learn::{
    ActionSpace, Activation, Adam, Checkpoint, Env, GaussianPolicy, PpoConfig, Rollout, RunningMeanStd, Trainer,
    Trajectory,
};
use rand::seq::index::sample;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::discriminator::{DiscBatch, DiscShape, DiscStats, Discriminator, InputNorm, Kind};
use crate::reward::LearnedReward;

/// The reward the generators are trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardMode {
    /// The paper's `log D − log(1 − D) = f − log π(a|s)` (Algorithm 4). For GAIL: `−log(1 − D)`.
    #[default]
    Paper,
    /// The shaped `f(s, s')` alone (imitation's AIRL reward); entropy only through PPO's bonus.
    Shaped,
    /// The authors' pipeline behind Table 1: `(g(s) − μ) / sqrt(σ² + 1e-4)`, unshaped, with running statistics
    /// per design that are never reset.
    Authors,
}

/// Which fixed transform the discriminator's networks see.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputMode {
    /// Standardised by the mean and std of all expert observations (fixed before training).
    #[default]
    Demos,
    /// Raw observations.
    Raw,
}

/// AIRL / AIRL-ME / GAIL settings. Defaults: the paper's 32x32 ReLU networks, imitation's Adam lr 1e-3, γ_D 0.99.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AirlConfig {
    pub kind: Kind,
    /// Iterations (one rollout + discriminator steps + one PPO update per design each).
    pub iterations: usize,
    /// The generator's PPO (its `total_timesteps` is set to `iterations * n_envs * n_steps`).
    pub ppo: PpoConfig,
    /// Discount of the shaping term, γ_D.
    pub gamma: f32,
    pub reward_hidden: Vec<usize>,
    pub shaping_hidden: Vec<usize>,
    pub activation: Activation,
    pub learning_rate: f32,
    /// B: generator rows per design and step (half newest rollout, half replay) and as many expert rows.
    pub disc_batch: usize,
    pub disc_steps: usize,
    /// Rollouts kept per design for replay (1: only the newest).
    pub replay_batches: usize,
    /// The learned reward is the mean of the last `snapshots` snapshots of `g`.
    pub snapshots: usize,
    pub reward_mode: RewardMode,
    /// `h(s') = 0` at terminal transitions; false reproduces the authors' unmasked form.
    pub done_mask: bool,
    pub input: InputMode,
}

impl Default for AirlConfig {
    fn default() -> Self {
        AirlConfig {
            kind: Kind::Airl,
            iterations: 100,
            ppo: PpoConfig::default(),
            gamma: 0.99,
            reward_hidden: vec![32, 32],
            shaping_hidden: vec![32, 32],
            activation: Activation::Relu,
            learning_rate: 1e-3,
            disc_batch: 1024,
            disc_steps: 8,
            replay_batches: 5,
            snapshots: 10,
            reward_mode: RewardMode::Paper,
            done_mask: true,
            input: InputMode::Demos,
        }
    }
}

impl AirlConfig {
    /// Checks every field (and the generator's PPO); the message names the field and its range.
    pub fn validate(&self) -> Result<(), String> {
        let range = |field: &str, v: usize, lo: usize, hi: usize| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{field} is {v}; it must be in {lo}..={hi}"))
            }
        };
        range("iterations", self.iterations, 1, 1_000_000)?;
        range("disc_batch", self.disc_batch, 2, 1 << 20)?;
        range("disc_steps", self.disc_steps, 1, 10_000)?;
        range("replay_batches", self.replay_batches, 1, 10_000)?;
        range("snapshots", self.snapshots, 1, 10_000)?;
        if !(self.gamma.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return Err(format!("gamma is {}; it must be in [0, 1]", self.gamma));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(format!("learning_rate is {}; it must be finite and > 0", self.learning_rate));
        }
        for (field, h) in [("reward_hidden", &self.reward_hidden), ("shaping_hidden", &self.shaping_hidden)] {
            if h.iter().any(|&s| s == 0 || s > 65_536) || h.len() > 64 {
                return Err(format!("{field} is {h:?}; every layer size must be in 1..=65536"));
            }
        }
        if self.kind == Kind::Gail && self.reward_mode == RewardMode::Authors {
            return Err("reward_mode \"authors\" needs the state-only reward of AIRL, not GAIL".into());
        }
        self.generator_ppo().validate().map_err(|e| format!("ppo.{e}"))
    }

    /// The generator's PPO config with the run's total steps.
    pub fn generator_ppo(&self) -> PpoConfig {
        let per_update = (self.ppo.n_envs.max(1) as u64).saturating_mul(self.ppo.n_steps.max(1) as u64);
        PpoConfig { total_timesteps: per_update.saturating_mul(self.iterations as u64), ..self.ppo.clone() }
    }
}

/// A design's expert transitions, flattened: `(s, a, s', terminal)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExpertData {
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub terminal: Vec<bool>,
    pub obs_dim: usize,
    pub act_dim: usize,
}

impl ExpertData {
    /// All transitions of `trajectories` (the last one of a terminated episode is terminal).
    pub fn from_trajectories(trajectories: &[Trajectory]) -> Result<Self, String> {
        let first = trajectories.first().ok_or("no demonstrations")?;
        let (obs_dim, act_dim) = (first.obs_dim(), first.act_dim());
        let mut d = ExpertData { obs: vec![], next_obs: vec![], actions: vec![], terminal: vec![], obs_dim, act_dim };
        for (k, t) in trajectories.iter().enumerate() {
            t.validate().map_err(|e| format!("demonstration {k}: {e}"))?;
            if (t.obs_dim(), t.act_dim()) != (obs_dim, act_dim) {
                return Err(format!("demonstration {k}: obs/acts sizes differ from the first demonstration's"));
            }
            for s in 0..t.len() {
                d.obs.extend_from_slice(&t.obs[s]);
                d.next_obs.extend_from_slice(&t.obs[s + 1]);
                d.actions.extend_from_slice(&t.acts[s]);
                d.terminal.push(t.terminated && s + 1 == t.len());
            }
        }
        Ok(d)
    }

    pub fn len(&self) -> usize {
        self.terminal.len()
    }
    pub fn is_empty(&self) -> bool {
        self.terminal.is_empty()
    }
}

/// A rollout's transitions as the discriminator replays them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GenBatch {
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    /// Sampled (unclipped) for AIRL, whose logit needs their density; clipped to the action box for GAIL, whose
    /// `d(s, a)` compares them with the expert's executed actions ([`disc_actions`]).
    pub actions: Vec<f32>,
    pub terminal: Vec<bool>,
    /// `log π(a|s)` when sampled. For the newest rollout this stands for the current policy: its networks have not
    /// been updated since, although with `normalize_obs` the observation statistics moved during the rollout
    /// (row `t` saw the statistics of step `t`, the expert rows see those at the rollout's end). Older rollouts'
    /// rows are recomputed.
    pub log_probs: Vec<f32>,
}

impl GenBatch {
    /// For GAIL the actions are those the environment executed, clipped to `space` (see [`disc_actions`]).
    fn from_rollout(r: &Rollout, kind: Kind, space: &ActionSpace) -> Self {
        GenBatch {
            obs: r.obs.clone(),
            next_obs: r.next_obs.clone(),
            actions: disc_actions(kind, space, &r.actions).into_owned(),
            terminal: r.terminated.clone(),
            log_probs: r.log_probs.clone(),
        }
    }
    fn len(&self) -> usize {
        self.terminal.len()
    }
}

/// One iteration's record (a row of `disc.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterStats {
    pub iteration: usize,
    /// Environment steps so far, all designs.
    pub env_steps: u64,
    /// Discriminator statistics of the last step, before its update.
    pub disc: DiscStats,
    /// Mean true return of the episodes the generators finished this iteration (all designs; None if none did).
    pub true_return: Option<f64>,
    /// Mean generator reward of this iteration's rollouts.
    pub generator_reward: f64,
    pub rollout_seconds: f64,
    pub disc_seconds: f64,
    pub ppo_seconds: f64,
}

impl IterStats {
    pub const CSV_HEADER: &'static str = "iteration,env_steps,disc_loss,disc_accuracy,expert_d,generator_d,true_return,generator_reward,rollout_seconds,disc_seconds,ppo_seconds";

    pub fn csv_row(&self) -> String {
        let d = &self.disc;
        format!(
            "{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4}",
            self.iteration,
            self.env_steps,
            d.loss,
            d.accuracy,
            d.expert_d,
            d.generator_d,
            self.true_return.map_or(String::new(), |r| r.to_string()),
            self.generator_reward,
            self.rollout_seconds,
            self.disc_seconds,
            self.ppo_seconds
        )
    }
}

/// The statistics as CSV text with a header.
pub fn stats_csv(stats: &[IterStats]) -> String {
    let mut s = format!("{}\n", IterStats::CSV_HEADER);
    for st in stats {
        s.push_str(&st.csv_row());
        s.push('\n');
    }
    s
}

const TAG_DISC: u64 = 0xD15C;
const TAG_SAMPLE: u64 = 0x5A3E;
const TAG_GENERATOR: u64 = 0x6E4E;

/// Version of [`AirlCheckpoint`].
pub const AIRL_CHECKPOINT_VERSION: u32 = 1;

/// GAIL's revision: 2 since its discriminator sees the generator's actions clipped ([`disc_actions`]). GAIL unit
/// specs and checkpoints carry it, so work from before the fix is neither reused nor resumed.
pub const GAIL_REVISION: u32 = 2;

/// Everything an AIRL-ME run needs to continue exactly: every generator's [`Checkpoint`], the discriminator and its
/// optimiser, the replay queues, the reward normalisers, the snapshots, the sampling stream and the statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AirlCheckpoint {
    pub version: u32,
    /// GAIL only: 2 since its discriminator sees clipped actions (absent, 0, in older checkpoints, which a GAIL
    /// run refuses to resume: their replay queues hold unclipped actions).
    #[serde(default)]
    pub gail_revision: u32,
    pub config: AirlConfig,
    pub seed: u64,
    pub iteration: usize,
    pub generators: Vec<Checkpoint>,
    pub disc: Discriminator,
    pub adam: Adam,
    pub queues: Vec<Vec<GenBatch>>,
    pub reward_norms: Vec<RunningMeanStd>,
    pub snapshots: Vec<edirl_learn::Mlp>,
    pub rng: ChaCha8Rng,
    pub stats: Vec<IterStats>,
}

/// An AIRL-ME (or AIRL, or GAIL) run, one iteration at a time.
pub struct AirlMe<E: Env> {
    cfg: AirlConfig,
    seed: u64,
    generators: Vec<Trainer<E>>,
    experts: Vec<ExpertData>,
    disc: Discriminator,
    adam: Adam,
    queues: Vec<VecDeque<GenBatch>>,
    reward_norms: Vec<RunningMeanStd>,
    snapshots: VecDeque<edirl_learn::Mlp>,
    rng: ChaCha8Rng,
    iteration: usize,
    stats: Vec<IterStats>,
}

impl<E: Env> AirlMe<E> {
    /// A fresh run over `experts.len()` designs; `make(k, i)` builds copy `i` of design `k`'s environment.
    pub fn new(
        cfg: &AirlConfig,
        experts: Vec<ExpertData>,
        make: impl Fn(usize, usize) -> E,
        seed: u64,
    ) -> Result<Self, String> {
        cfg.validate()?;
        if experts.is_empty() {
            return Err("AIRL needs demonstrations from at least one design".into());
        }
        let ppo = cfg.generator_ppo();
        let mut generators = Vec::with_capacity(experts.len());
        for (k, ex) in experts.iter().enumerate() {
            let t = Trainer::new(|i| make(k, i), &ppo, edirl_core::seed::derive(seed, TAG_GENERATOR + k as u64), None)
                .map_err(|e| format!("design {k}: {e}"))?;
            let (od, ad) = (t.policy().obs_dim(), t.policy().action_dim());
            if ex.is_empty() || (ex.obs_dim, ex.act_dim) != (od, ad) {
                return Err(format!(
                    "design {k}: demonstrations have {}/{} observation/action values, the environment {od}/{ad}",
                    ex.obs_dim, ex.act_dim
                ));
            }
            generators.push(t);
        }
        let (obs_dim, act_dim) = (experts[0].obs_dim, experts[0].act_dim);
        let input = match cfg.input {
            InputMode::Raw => InputNorm::identity(obs_dim),
            InputMode::Demos => {
                let all: Vec<f32> = experts.iter().flat_map(|e| e.obs.iter().copied()).collect();
                InputNorm::fit(&all, obs_dim)
            }
        };
        let shape = DiscShape {
            kind: cfg.kind,
            obs_dim,
            act_dim,
            designs: experts.len(),
            reward_hidden: cfg.reward_hidden.clone(),
            shaping_hidden: cfg.shaping_hidden.clone(),
            activation: cfg.activation,
            gamma: cfg.gamma,
            done_mask: cfg.done_mask,
        };
        let disc = Discriminator::new(&shape, input, edirl_core::seed::derive(seed, TAG_DISC));
        let adam = Adam::new(disc.num_params(), cfg.learning_rate);
        let n = experts.len();
        Ok(AirlMe {
            cfg: cfg.clone(),
            seed,
            generators,
            experts,
            disc,
            adam,
            queues: vec![VecDeque::new(); n],
            reward_norms: vec![RunningMeanStd::new(1); n],
            snapshots: VecDeque::new(),
            rng: edirl_core::seed::rng(seed, TAG_SAMPLE),
            iteration: 0,
            stats: Vec::new(),
        })
    }

    /// Continues a run from `ckpt` (with the same demonstrations and environments as the original run).
    pub fn resume(
        ckpt: AirlCheckpoint,
        experts: Vec<ExpertData>,
        make: impl Fn(usize, usize) -> E,
    ) -> Result<Self, String> {
        if ckpt.version != AIRL_CHECKPOINT_VERSION {
            return Err(format!("checkpoint version {} (this build reads {AIRL_CHECKPOINT_VERSION})", ckpt.version));
        }
        ckpt.config.validate()?;
        if ckpt.config.kind == Kind::Gail && ckpt.gail_revision != GAIL_REVISION {
            return Err(format!(
                "a GAIL checkpoint of revision {} (this build: {GAIL_REVISION}, whose discriminator sees clipped \
                 actions); start the run afresh",
                ckpt.gail_revision
            ));
        }
        let n = experts.len();
        if ckpt.generators.len() != n || ckpt.queues.len() != n || ckpt.reward_norms.len() != n {
            return Err(format!("the checkpoint has {} designs, the run {n}", ckpt.generators.len()));
        }
        if ckpt.disc.kind == Kind::Airl && ckpt.disc.h.len() != n {
            return Err("the checkpoint's discriminator does not fit the designs".into());
        }
        if ckpt.adam.len() != ckpt.disc.num_params() {
            return Err("the checkpoint's optimiser does not fit its discriminator".into());
        }
        let mut generators = Vec::with_capacity(n);
        for (k, c) in ckpt.generators.into_iter().enumerate() {
            let (t, exact) = Trainer::resume(|i| make(k, i), c).map_err(|e| format!("design {k}: {e}"))?;
            if !exact {
                return Err(format!("design {k}: the environment could not restore its state exactly"));
            }
            generators.push(t);
        }
        Ok(AirlMe {
            cfg: ckpt.config,
            seed: ckpt.seed,
            generators,
            experts,
            disc: ckpt.disc,
            adam: ckpt.adam,
            queues: ckpt.queues.into_iter().map(VecDeque::from).collect(),
            reward_norms: ckpt.reward_norms,
            snapshots: ckpt.snapshots.into(),
            rng: ckpt.rng,
            iteration: ckpt.iteration,
            stats: ckpt.stats,
        })
    }

    pub fn checkpoint(&self) -> AirlCheckpoint {
        AirlCheckpoint {
            version: AIRL_CHECKPOINT_VERSION,
            gail_revision: GAIL_REVISION,
            config: self.cfg.clone(),
            seed: self.seed,
            iteration: self.iteration,
            generators: self.generators.iter().map(|t| t.checkpoint()).collect(),
            disc: self.disc.clone(),
            adam: self.adam.clone(),
            queues: self.queues.iter().map(|q| q.iter().cloned().collect()).collect(),
            reward_norms: self.reward_norms.clone(),
            snapshots: self.snapshots.iter().cloned().collect(),
            rng: self.rng.clone(),
            stats: self.stats.clone(),
        }
    }

    pub fn config(&self) -> &AirlConfig {
        &self.cfg
    }
    pub fn iteration(&self) -> usize {
        self.iteration
    }
    pub fn is_done(&self) -> bool {
        self.iteration >= self.cfg.iterations
    }
    pub fn stats(&self) -> &[IterStats] {
        &self.stats
    }
    pub fn discriminator(&self) -> &Discriminator {
        &self.disc
    }
    /// The generator policies, one per design.
    pub fn policies(&self) -> Vec<&GaussianPolicy> {
        self.generators.iter().map(|t| t.policy()).collect()
    }
    /// Every generator's learning curve (true returns).
    pub fn curves(&self) -> Vec<&[edirl_learn::CurvePoint]> {
        self.generators.iter().map(|t| t.curve()).collect()
    }
    pub fn env_steps(&self) -> u64 {
        self.generators.iter().map(|t| t.env_steps()).sum()
    }

    /// The learned reward: the mean of the last snapshots of `g` (AIRL only).
    pub fn learned_reward(&self, task: &str, designs: &[String]) -> Option<LearnedReward> {
        (self.disc.kind == Kind::Airl && !self.snapshots.is_empty()).then(|| LearnedReward {
            task: task.to_string(),
            designs: designs.to_vec(),
            method: if self.generators.len() == 1 { "airl".into() } else { "airl-me".into() },
            input: self.disc.input.clone(),
            snapshots: self.snapshots.iter().cloned().collect(),
            config: Some(self.cfg.clone()),
        })
    }

    /// One iteration (see the module docs); `progress` receives environment steps.
    pub fn iterate<P: edirl_core::Progress + ?Sized>(&mut self, progress: &P) -> IterStats {
        let t0 = std::time::Instant::now();
        // 1. Rollouts, in parallel over designs.
        let rollouts: Vec<Rollout> = self.generators.par_iter_mut().map(|g| g.collect(progress)).collect();
        let rollout_seconds = t0.elapsed().as_secs_f64();

        // 2. Replay queues.
        for ((q, r), g) in self.queues.iter_mut().zip(&rollouts).zip(&self.generators) {
            q.push_back(GenBatch::from_rollout(r, self.disc.kind, g.action_space()));
            while q.len() > self.cfg.replay_batches {
                q.pop_front();
            }
        }

        // 3. Discriminator steps.
        let t1 = std::time::Instant::now();
        let mut grads = vec![0.0f32; self.disc.num_params()];
        let mut params = self.disc.params_flat();
        let mut last = DiscStats::default();
        // Expert log π once per iteration where that is cheaper than per step (the policy is fixed meanwhile).
        let per_step_rows = self.cfg.disc_steps.saturating_mul(self.cfg.disc_batch);
        let expert_log_pi: Vec<Option<Vec<f32>>> = self
            .generators
            .iter()
            .zip(&self.experts)
            .map(|(g, ex)| (ex.len() <= per_step_rows).then(|| g.policy().log_prob(&ex.obs, &ex.actions)))
            .collect();
        for _ in 0..self.cfg.disc_steps {
            let batches: Vec<DiscBatch> =
                (0..self.generators.len()).map(|k| self.disc_batch(k, expert_log_pi[k].as_deref())).collect();
            last = self.disc.loss_grads(&batches, &mut grads);
            self.adam.step(&mut params, &mut grads);
            self.disc.set_params_flat(&params);
        }
        let disc_seconds = t1.elapsed().as_secs_f64();

        // 4. Generator rewards and PPO updates, in parallel over designs.
        let t2 = std::time::Instant::now();
        let (disc, mode, queues) = (&self.disc, self.cfg.reward_mode, &self.queues);
        let results: Vec<(f64, Vec<f64>)> = self
            .generators
            .par_iter_mut()
            .zip(&rollouts)
            .zip(self.reward_norms.par_iter_mut())
            .enumerate()
            .map(|(k, ((g, r), norm))| {
                // The newest queue entry is this rollout with the actions the discriminator saw (`disc_actions`).
                let newest = queues[k].back().expect("the rollout was just queued");
                let rewards = generator_reward(disc, mode, k, r, &newest.actions, norm);
                let mean = rewards.iter().map(|&x| x as f64).sum::<f64>() / rewards.len().max(1) as f64;
                g.optimise(r, Some(&rewards));
                (mean, r.finished_returns().to_vec())
            })
            .collect();
        let ppo_seconds = t2.elapsed().as_secs_f64();

        // 5. Snapshot of g.
        self.snapshots.push_back(self.disc.g.clone());
        while self.snapshots.len() > self.cfg.snapshots {
            self.snapshots.pop_front();
        }
        self.iteration += 1;
        let finished: Vec<f64> = results.iter().flat_map(|(_, f)| f.iter().copied()).collect();
        let st = IterStats {
            iteration: self.iteration,
            env_steps: self.env_steps(),
            disc: last,
            true_return: (!finished.is_empty()).then(|| finished.iter().sum::<f64>() / finished.len() as f64),
            generator_reward: results.iter().map(|(m, _)| m).sum::<f64>() / results.len() as f64,
            rollout_seconds,
            disc_seconds,
            ppo_seconds,
        };
        self.stats.push(st);
        st
    }

    /// Design `k`'s rows for one discriminator step: `B/2` of the newest rollout, `B/2` of the whole queue, `B`
    /// expert rows, each without replacement, `log π` under the current policy: the newest rollout's own (the
    /// policy's networks have not changed since it was sampled; see [`GenBatch::log_probs`]), `expert_log_pi`
    /// where it was computed once for the iteration, recomputed for the rest (replayed rows of older rollouts,
    /// expert rows of large demonstration sets).
    fn disc_batch(&mut self, k: usize, expert_log_pi: Option<&[f32]>) -> DiscBatch {
        let half = self.cfg.disc_batch / 2;
        let q = &self.queues[k];
        let newest_idx = q.len() - 1;
        let newest = &q[newest_idx];
        let mut b = DiscBatch::default();
        let mut stale = Vec::new(); // rows of `b` whose log π must be recomputed
        let (od, ad) = (self.disc.obs_dim, self.disc.act_dim);
        let gen_row = |b: &mut DiscBatch, stale: &mut Vec<usize>, g: &GenBatch, i: usize, fresh: bool| {
            let (o, a) = (i * od..(i + 1) * od, i * ad..(i + 1) * ad);
            if !fresh {
                stale.push(b.len());
            }
            push_row(b, &g.obs[o.clone()], &g.next_obs[o], &g.actions[a], g.terminal[i], false);
            b.log_pi.push(g.log_probs[i]);
        };
        for i in sample(&mut self.rng, newest.len(), half.min(newest.len())) {
            gen_row(&mut b, &mut stale, newest, i, true);
        }
        let total: usize = q.iter().map(|g| g.len()).sum();
        for j in sample(&mut self.rng, total, half.min(total)) {
            let (mut j, mut idx) = (j, 0);
            while j >= q[idx].len() {
                j -= q[idx].len();
                idx += 1;
            }
            gen_row(&mut b, &mut stale, &q[idx], j, idx == newest_idx);
        }
        let ex = &self.experts[k];
        for i in sample(&mut self.rng, ex.len(), self.cfg.disc_batch.min(ex.len())) {
            let (o, a) = (i * od..(i + 1) * od, i * ad..(i + 1) * ad);
            match expert_log_pi {
                Some(lp) => b.log_pi.push(lp[i]),
                None => {
                    stale.push(b.len());
                    b.log_pi.push(0.0);
                }
            }
            push_row(&mut b, &ex.obs[o.clone()], &ex.next_obs[o], &ex.actions[a], ex.terminal[i], true);
        }
        if !stale.is_empty() {
            let (mut obs, mut acts) = (Vec::with_capacity(stale.len() * od), Vec::with_capacity(stale.len() * ad));
            for &r in &stale {
                obs.extend_from_slice(&b.obs[r * od..(r + 1) * od]);
                acts.extend_from_slice(&b.actions[r * ad..(r + 1) * ad]);
            }
            let lp = self.generators[k].policy().log_prob(&obs, &acts);
            for (&r, v) in stale.iter().zip(lp) {
                b.log_pi[r] = v;
            }
        }
        b
    }
}

fn push_row(b: &mut DiscBatch, obs: &[f32], next: &[f32], acts: &[f32], terminal: bool, expert: bool) {
    b.obs.extend_from_slice(obs);
    b.next_obs.extend_from_slice(next);
    b.actions.extend_from_slice(acts);
    b.terminal.push(terminal);
    b.expert.push(expert);
}

/// The actions the discriminator sees for a generator's `actions` (sampled, unclipped). GAIL's `d(s, a)` gets them
/// clipped to the action box, as the environment executed them and as the demonstrations record the expert's:
/// unclipped, a Gaussian policy's actions leave the box often (with unit standard deviation, at least one of
/// Hopper's three coordinates in 68% of the rows), and `d` could tell the generator from the expert by `|a| > 1`
/// alone. AIRL's logit sees actions only through `log π(a|s)`, the density of the sampled (unclipped) action.
pub fn disc_actions<'a>(kind: Kind, space: &ActionSpace, actions: &'a [f32]) -> Cow<'a, [f32]> {
    match (kind, space) {
        (Kind::Gail, ActionSpace::Box { low, .. }) if !low.is_empty() => {
            let mut a = actions.to_vec();
            a.chunks_exact_mut(low.len()).for_each(|row| space.clip(row));
            Cow::Owned(a)
        }
        _ => Cow::Borrowed(actions),
    }
}

/// The generator reward of every transition of design `k`'s rollout, whose actions as the discriminator sees them
/// ([`disc_actions`]) are `actions`.
fn generator_reward(
    disc: &Discriminator,
    mode: RewardMode,
    k: usize,
    r: &Rollout,
    actions: &[f32],
    norm: &mut RunningMeanStd,
) -> Vec<f32> {
    match (disc.kind, mode) {
        (Kind::Airl, RewardMode::Authors) => {
            let g = disc.reward_g(&r.obs);
            norm.update(&g);
            let (m, inv) = (norm.mean[0] as f32, 1.0 / ((norm.var[0] + 1e-4).sqrt() as f32));
            g.iter().map(|&v| (v - m) * inv).collect()
        }
        (Kind::Airl, RewardMode::Shaped) => disc.f(k, &r.obs, &r.next_obs, actions, &r.terminated),
        (Kind::Airl, RewardMode::Paper) => {
            let f = disc.f(k, &r.obs, &r.next_obs, actions, &r.terminated);
            f.iter().zip(&r.log_probs).map(|(f, lp)| f - lp).collect()
        }
        // GAIL: -log(1 - D) = softplus(z); "shaped" is the logit itself.
        (Kind::Gail, RewardMode::Shaped) => disc.f(k, &r.obs, &r.next_obs, actions, &r.terminated),
        (Kind::Gail, _) => disc
            .f(k, &r.obs, &r.next_obs, actions, &r.terminated)
            .iter()
            .map(|&z| crate::discriminator::softplus(z))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use edirl_learn::{PointReach, PointReachDesign};

    #[test]
    fn gail_sees_clipped_actions_and_airl_the_sampled_ones() {
        let space = ActionSpace::Box { low: vec![-1.0, -2.0], high: vec![1.0, 2.0] };
        let a = [3.0, -3.0, 0.5, 1.5, -0.2, 9.0];
        assert_eq!(&disc_actions(Kind::Gail, &space, &a)[..], &[1.0, -2.0, 0.5, 1.5, -0.2, 2.0]);
        assert_eq!(&disc_actions(Kind::Airl, &space, &a)[..], &a);
        assert_eq!(&disc_actions(Kind::Gail, &ActionSpace::Discrete(3), &[2.0])[..], &[2.0]);
    }

    /// A policy with a wide initial Gaussian samples many actions outside the box; GAIL's replay queue (what its
    /// discriminator trains on) must hold them as executed, AIRL's as sampled.
    #[test]
    fn gail_replays_the_executed_actions() {
        let make = |_: usize, _: usize| PointReach::new(PointReachDesign::default());
        let ppo = PpoConfig { n_envs: 2, n_steps: 64, log_std_init: 1.0, ..PpoConfig::default() };
        let expert = ExpertData::from_trajectories(&edirl_learn::trajectory::rollouts(
            &mut make(0, 0),
            &GaussianPolicy {
                mean: edirl_learn::Mlp::new(&[6, 8, 2], Activation::Tanh, 3),
                log_std: vec![-1.0; 2],
                obs_norm: None,
                clip_obs: 10.0,
                action_space: make(0, 0).action_space(),
            },
            4,
            5,
            "point_reach",
            "base",
            None,
        ))
        .unwrap();
        let outside = |kind: Kind| {
            let cfg = AirlConfig {
                kind,
                iterations: 1,
                ppo: ppo.clone(),
                disc_batch: 32,
                disc_steps: 1,
                ..AirlConfig::default()
            };
            let mut run = AirlMe::new(&cfg, vec![expert.clone()], make, 7).unwrap();
            run.iterate(&());
            run.queues[0][0].actions.iter().filter(|a| a.abs() > 1.0).count()
        };
        assert_eq!(outside(Kind::Gail), 0);
        assert!(outside(Kind::Airl) > 20, "the wide policy should sample outside the box");
        // A GAIL checkpoint from before the fix is not resumed; one of this build is.
        let cfg =
            AirlConfig { kind: Kind::Gail, iterations: 2, ppo, disc_batch: 32, disc_steps: 1, ..AirlConfig::default() };
        let mut run = AirlMe::new(&cfg, vec![expert.clone()], make, 7).unwrap();
        run.iterate(&());
        let ckpt = run.checkpoint();
        assert!(AirlMe::resume(ckpt.clone(), vec![expert.clone()], make).is_ok());
        let old = AirlCheckpoint { gail_revision: 0, ..ckpt };
        let err = AirlMe::resume(old, vec![expert], make).err().unwrap();
        assert!(err.contains("GAIL checkpoint of revision 0"), "{err}");
    }
}
