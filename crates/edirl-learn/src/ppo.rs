//! Proximal Policy Optimisation (Schulman et al. 2017) for continuous actions, in one readable file after
//! CleanRL's `ppo_continuous_action.py` with Stable-Baselines3's defaults.
//!
//! - Policy: diagonal Gaussian, mean from an MLP, state-independent learned log-std. Sampled actions are stored
//!   unclipped; the environment receives them clipped to the action box.
//! - Value: a separate MLP. Both networks and the log-std share one Adam (eps 1e-5) and one global gradient-norm
//!   clip, as in SB3 and CleanRL.
//! - Advantages: GAE(λ), bootstrapping from `V(final_obs)` when an episode is truncated (time limit) and from zero
//!   when it terminates. Standardised per minibatch.
//! - Loss: `-E[min(r A, clip(r, 1±ε) A)] + vf_coef E[(V - R)²] - ent_coef H`, optionally with a clipped value loss
//!   (`E[max((V - R)², (V_old + clip(V - V_old, ±ε_v) - R)²)]`). Gradients with respect to the network outputs are
//!   closed-form ([`policy_loss_grads`], [`value_loss_grads`]) and flow through [`Mlp::backward_into`].
//! - Observation normalisation: running mean / variance (Chan's parallel update), clipped to ±`clip_obs`, updated
//!   on every collected observation and saved with the policy. Optional reward scaling as SB3's `VecNormalize`
//!   (divide by the running std of the discounted return).
//! - Optional linear learning-rate annealing to zero and early stopping on an approximate KL.

use std::path::Path;

use edirl_core::Progress;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::env::{ActionSpace, Env, VecEnv, VecEnvSnapshot};
use crate::nn::{Activation, Adam, Init, Mlp, NnError, Tape};
use crate::rollout::{RewardFn, Rollout};

/// PPO hyperparameters. Defaults follow SB3 (`n_steps` 2048, batch 64, 10 epochs, γ 0.99, λ 0.95, clip 0.2,
/// lr 3e-4, `[64, 64]` tanh, max grad norm 0.5, vf_coef 0.5, no entropy bonus, constant learning rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PpoConfig {
    pub total_timesteps: u64,
    pub n_envs: usize,
    /// Steps collected per environment copy per update (the rollout has `n_envs * n_steps` transitions).
    pub n_steps: usize,
    /// Minibatch size.
    pub batch_size: usize,
    pub n_epochs: usize,
    pub gamma: f64,
    pub gae_lambda: f64,
    pub clip_range: f32,
    /// Clip range of the value-function change (None: unclipped value loss, SB3's default).
    pub clip_range_vf: Option<f32>,
    pub ent_coef: f32,
    pub vf_coef: f32,
    pub max_grad_norm: Option<f32>,
    pub learning_rate: f32,
    /// Anneal the learning rate linearly to zero over training.
    pub anneal_lr: bool,
    pub adam_eps: f32,
    /// Hidden layer sizes of both the policy and the value network.
    pub hidden: Vec<usize>,
    pub activation: Activation,
    pub log_std_init: f32,
    pub normalize_advantage: bool,
    pub normalize_obs: bool,
    pub clip_obs: f32,
    /// Scale rewards by the running std of the discounted return (SB3 `VecNormalize(norm_reward=True)`).
    pub normalize_reward: bool,
    pub clip_reward: f32,
    /// Stop an update's epochs early when the approximate KL exceeds `1.5 * target_kl` (SB3's rule).
    pub target_kl: Option<f32>,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            total_timesteps: 1_000_000,
            n_envs: 1,
            n_steps: 2048,
            batch_size: 64,
            n_epochs: 10,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip_range: 0.2,
            clip_range_vf: None,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: Some(0.5),
            learning_rate: 3e-4,
            anneal_lr: false,
            adam_eps: 1e-5,
            hidden: vec![64, 64],
            activation: Activation::Tanh,
            log_std_init: 0.0,
            normalize_advantage: true,
            normalize_obs: true,
            clip_obs: 10.0,
            normalize_reward: false,
            clip_reward: 10.0,
            target_kl: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PpoError {
    #[error("PPO here supports continuous (Box) action spaces only, got {0:?}")]
    UnsupportedActionSpace(ActionSpace),
    #[error("invalid PPO configuration: {0}")]
    Config(String),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    File(#[from] edirl_core::files::FileError),
}

/// Running mean and (population) variance per feature, merged batch by batch with Chan et al.'s formula.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
    pub count: f64,
}

impl RunningMeanStd {
    pub fn new(dim: usize) -> Self {
        RunningMeanStd { mean: vec![0.0; dim], var: vec![1.0; dim], count: 0.0 }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Merges a batch `[n, dim]`.
    pub fn update(&mut self, batch: &[f32]) {
        let d = self.dim();
        let n = batch.len() / d;
        if n == 0 {
            return;
        }
        let nb = n as f64;
        let mut bmean = vec![0.0f64; d];
        for row in batch.chunks_exact(d) {
            bmean.iter_mut().zip(row).for_each(|(m, &x)| *m += x as f64 / nb);
        }
        let mut bvar = vec![0.0f64; d];
        for row in batch.chunks_exact(d) {
            bvar.iter_mut().zip(row).zip(&bmean).for_each(|((v, &x), m)| *v += (x as f64 - m).powi(2) / nb);
        }
        let tot = self.count + nb;
        for i in 0..d {
            let delta = bmean[i] - self.mean[i];
            let m2 = self.var[i] * self.count + bvar[i] * nb + delta * delta * self.count * nb / tot;
            self.mean[i] += delta * nb / tot;
            self.var[i] = m2 / tot;
        }
        self.count = tot;
    }

    /// `clip((x - mean) / sqrt(var + 1e-8), ±clip)` for a batch `[n, dim]`.
    pub fn normalize(&self, batch: &[f32], clip: f32) -> Vec<f32> {
        let d = self.dim();
        let inv_std: Vec<f64> = self.var.iter().map(|v| 1.0 / (v + 1e-8).sqrt()).collect();
        batch
            .iter()
            .enumerate()
            .map(|(k, &x)| (((x as f64 - self.mean[k % d]) * inv_std[k % d]) as f32).clamp(-clip, clip))
            .collect()
    }
}

/// A trained stochastic policy with its observation normaliser (what is saved and deployed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianPolicy {
    /// Maps normalised observations to action means.
    pub mean: Mlp,
    pub log_std: Vec<f32>,
    pub obs_norm: Option<RunningMeanStd>,
    pub clip_obs: f32,
    pub action_space: ActionSpace,
}

impl GaussianPolicy {
    pub fn obs_dim(&self) -> usize {
        self.mean.input_size()
    }
    pub fn action_dim(&self) -> usize {
        self.log_std.len()
    }

    /// Observations as the networks see them.
    pub fn normalize_obs(&self, obs: &[f32]) -> Vec<f32> {
        match &self.obs_norm {
            Some(rms) => rms.normalize(obs, self.clip_obs),
            None => obs.to_vec(),
        }
    }

    /// Actions for a batch of raw observations `[n, obs_dim]`: the mean if `rng` is None, otherwise a sample.
    /// Unclipped; pass them through [`ActionSpace::clip`] before stepping an environment.
    pub fn act<R: Rng>(&self, obs: &[f32], rng: Option<&mut R>) -> Vec<f32> {
        let n = obs.len() / self.obs_dim();
        let mut a = self.mean.predict(&self.normalize_obs(obs), n);
        if let Some(rng) = rng {
            let a_dim = self.action_dim();
            for (k, v) in a.iter_mut().enumerate() {
                *v += self.log_std[k % a_dim].exp() * rng.sample::<f32, _>(StandardNormal);
            }
        }
        a
    }

    /// `log pi(a | s)` for a batch of raw observations `[n, obs_dim]` and (unclipped or clipped) actions
    /// `[n, action_dim]`, as the discriminator of adversarial IRL needs it for expert and replayed rows.
    pub fn log_prob(&self, obs: &[f32], actions: &[f32]) -> Vec<f32> {
        let (n, a_dim) = (obs.len() / self.obs_dim(), self.action_dim());
        assert_eq!(actions.len(), n * a_dim, "log_prob: actions are not [n, {a_dim}]");
        let mu = self.mean.predict(&self.normalize_obs(obs), n);
        (0..n)
            .map(|i| {
                let row = i * a_dim..(i + 1) * a_dim;
                gaussian_log_prob(&actions[row.clone()], &mu[row], &self.log_std)
            })
            .collect()
    }

    fn validate(&self) -> Result<(), NnError> {
        let a_dim = self.action_space.dim();
        if self.mean.output_size() != a_dim || self.log_std.len() != a_dim {
            return Err(NnError::ParamCount { expected: a_dim, found: self.log_std.len() });
        }
        if let Some(rms) = &self.obs_norm {
            if rms.dim() != self.obs_dim() || rms.var.len() != rms.dim() {
                return Err(NnError::ParamCount { expected: self.obs_dim(), found: rms.dim() });
            }
        }
        Ok(())
    }

    /// Saves as JSON (the [`Mlp`] format inside, plus log-std, normaliser and action space).
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<(), NnError> {
        std::fs::write(path, serde_json::to_vec(self)?)?;
        Ok(())
    }

    pub fn load_json(path: impl AsRef<Path>) -> Result<Self, NnError> {
        let p: GaussianPolicy = serde_json::from_slice(&std::fs::read(path)?)?;
        p.validate()?;
        Ok(p)
    }
}

const LOG_SQRT_2PI: f32 = 0.918_938_5;

/// `log N(a; mu, diag(exp(log_std))²)` for one action.
pub fn gaussian_log_prob(a: &[f32], mu: &[f32], log_std: &[f32]) -> f32 {
    a.iter()
        .zip(mu)
        .zip(log_std)
        .map(|((&a, &m), &ls)| {
            let z = (a - m) * (-ls).exp();
            -0.5 * z * z - ls - LOG_SQRT_2PI
        })
        .sum()
}

/// Entropy of a diagonal Gaussian: `sum(log_std) + dim (0.5 + log sqrt(2 pi))`.
pub fn gaussian_entropy(log_std: &[f32]) -> f32 {
    log_std.iter().map(|&ls| ls + 0.5 + LOG_SQRT_2PI).sum()
}

/// Minibatch statistics of the policy loss.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PolicyLoss {
    /// `pg_loss - ent_coef * entropy`.
    pub loss: f32,
    pub pg_loss: f32,
    pub entropy: f32,
    /// CleanRL's `mean((r - 1) - log r)`.
    pub approx_kl: f32,
    pub clip_frac: f32,
}

/// Clipped-surrogate loss with entropy bonus for a minibatch of `B` samples (`mu`, `actions`: `[B, A]`), and its
/// closed-form gradients: `grad_mu` (`[B, A]`, overwritten) and `grad_log_std` (`[A]`, overwritten).
///
/// With `r = exp(log p - log p_old)`: `d(-min(r A, clip(r) A))/d log p = -r A` unless the clipped branch is active
/// (`A > 0, r > 1 + ε` or `A < 0, r < 1 - ε`), where it is 0. Then `d log p/d mu = (a - mu)/σ²` and
/// `d log p/d log σ = (a - mu)²/σ² - 1`; `dH/d log σ = 1`.
#[allow(clippy::too_many_arguments)]
pub fn policy_loss_grads(
    mu: &[f32],
    log_std: &[f32],
    actions: &[f32],
    old_log_prob: &[f32],
    advantages: &[f32],
    clip: f32,
    ent_coef: f32,
    grad_mu: &mut [f32],
    grad_log_std: &mut [f32],
) -> PolicyLoss {
    let a_dim = log_std.len();
    let b = advantages.len();
    let inv_var: Vec<f32> = log_std.iter().map(|&ls| (-2.0 * ls).exp()).collect();
    grad_log_std.iter_mut().for_each(|g| *g = 0.0);
    let (mut pg, mut kl, mut clipped) = (0.0f64, 0.0f64, 0usize);
    for i in 0..b {
        let row = i * a_dim..(i + 1) * a_dim;
        let (a, m) = (&actions[row.clone()], &mu[row.clone()]);
        let log_ratio = gaussian_log_prob(a, m, log_std) - old_log_prob[i];
        let ratio = log_ratio.exp();
        let adv = advantages[i];
        let clipped_ratio = ratio.clamp(1.0 - clip, 1.0 + clip);
        pg -= (ratio * adv).min(clipped_ratio * adv) as f64;
        kl += ((ratio - 1.0) - log_ratio) as f64;
        if (ratio - 1.0).abs() > clip {
            clipped += 1;
        }
        let active = !((adv > 0.0 && ratio > 1.0 + clip) || (adv < 0.0 && ratio < 1.0 - clip));
        let dl_dlogp = if active { -ratio * adv / b as f32 } else { 0.0 };
        for j in 0..a_dim {
            let diff = a[j] - m[j];
            grad_mu[i * a_dim + j] = dl_dlogp * diff * inv_var[j];
            grad_log_std[j] += dl_dlogp * (diff * diff * inv_var[j] - 1.0);
        }
    }
    grad_log_std.iter_mut().for_each(|g| *g -= ent_coef);
    let entropy = gaussian_entropy(log_std);
    let pg_loss = (pg / b as f64) as f32;
    PolicyLoss {
        loss: pg_loss - ent_coef * entropy,
        pg_loss,
        entropy,
        approx_kl: (kl / b as f64) as f32,
        clip_frac: clipped as f32 / b as f32,
    }
}

/// Value loss `vf_coef * mean((v - R)²)`, or with `clip_vf`, `vf_coef * mean(max((v - R)², (v_c - R)²))` where
/// `v_c = v_old + clip(v - v_old, ±clip_vf)`. Writes `dL/dv` into `grad_v`; returns the loss without `vf_coef`.
pub fn value_loss_grads(
    v: &[f32],
    old_v: &[f32],
    returns: &[f32],
    clip_vf: Option<f32>,
    vf_coef: f32,
    grad_v: &mut [f32],
) -> f32 {
    let b = v.len() as f32;
    let mut loss = 0.0f64;
    for i in 0..v.len() {
        let err = v[i] - returns[i];
        let (l, g) = match clip_vf {
            None => (err * err, 2.0 * err),
            Some(c) => {
                let dv = v[i] - old_v[i];
                let err_c = old_v[i] + dv.clamp(-c, c) - returns[i];
                if err * err >= err_c * err_c {
                    (err * err, 2.0 * err)
                } else {
                    // The clipped branch depends on v only inside the clip interval.
                    (err_c * err_c, if dv.abs() < c { 2.0 * err_c } else { 0.0 })
                }
            }
        };
        loss += l as f64;
        grad_v[i] = vf_coef * g / b;
    }
    (loss / b as f64) as f32
}

/// Generalised advantage estimation over one environment's consecutive transitions.
///
/// `next_values[t]` is `V(s_{t+1})` for the state actually reached (for a truncated step, the final observation
/// of the episode, not the reset one). `terminated[t]`: no bootstrap. `ended[t]`: the episode ended (terminated or
/// truncated), so the advantage recursion stops there. Returns `(advantages, returns = advantages + values)`.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    next_values: &[f32],
    terminated: &[bool],
    ended: &[bool],
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let n = rewards.len();
    let mut adv = vec![0.0f32; n];
    let mut next_adv = 0.0f32;
    for t in (0..n).rev() {
        let bootstrap = if terminated[t] { 0.0 } else { gamma * next_values[t] };
        let delta = rewards[t] + bootstrap - values[t];
        let carry = if ended[t] { 0.0 } else { gamma * lambda * next_adv };
        adv[t] = delta + carry;
        next_adv = adv[t];
    }
    let ret = adv.iter().zip(values).map(|(a, v)| a + v).collect();
    (adv, ret)
}

/// One finished training episode: undiscounted raw return after `env_steps` total environment steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub env_steps: u64,
    pub episode_return: f64,
    pub episode_length: usize,
}

/// The learning curve as CSV text: `env_steps,episode_return,episode_length` rows with a header.
pub fn curve_csv(curve: &[CurvePoint]) -> String {
    let mut s = String::from("env_steps,episode_return,episode_length\n");
    for p in curve {
        s.push_str(&format!("{},{},{}\n", p.env_steps, p.episode_return, p.episode_length));
    }
    s
}

/// Writes [`curve_csv`] to `path`.
pub fn write_curve_csv(path: impl AsRef<Path>, curve: &[CurvePoint]) -> std::io::Result<()> {
    std::fs::write(path, curve_csv(curve))
}

/// Diagnostics of one PPO update, passed to the `on_update` callback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpdateInfo {
    /// 1-based update index.
    pub update: usize,
    pub n_updates: usize,
    pub env_steps: u64,
    pub learning_rate: f32,
    pub pg_loss: f32,
    pub value_loss: f32,
    pub entropy: f32,
    pub approx_kl: f32,
    pub clip_frac: f32,
    pub explained_variance: f32,
    pub std_mean: f32,
    pub epochs_done: usize,
    /// Wall time of the rollout (environment steps and action sampling) and of the optimisation epochs.
    pub rollout_seconds: f64,
    pub optimise_seconds: f64,
    /// Mean return of the episodes finished during this update's rollout, if any.
    pub mean_episode_return: Option<f64>,
}

/// What [`train`] returns.
#[derive(Debug, Clone)]
pub struct TrainOutput {
    pub policy: GaussianPolicy,
    pub value: Mlp,
    pub curve: Vec<CurvePoint>,
}

// Seed-derivation tags.
const TAG_POLICY: u64 = 1;
const TAG_VALUE: u64 = 2;
const TAG_ENVS: u64 = 3;
const TAG_ACTIONS: u64 = 4;
const TAG_SHUFFLE: u64 = 5;

/// Version of the [`Checkpoint`] layout (bumped when fields change meaning).
pub const CHECKPOINT_VERSION: u32 = 1;

/// Everything a PPO run needs to continue *exactly* where it stopped: the networks, the optimiser moments, the
/// normalisers, the random streams, the counters, the learning curve so far, and the environment copies'
/// states ([`VecEnvSnapshot`]). A run resumed from the checkpoint after update `k` produces bitwise the same
/// policy and curve as the uninterrupted run, provided the environments implement [`Env::snapshot`] (otherwise
/// the copies start fresh episodes and the continuation is statistically, not bitwise, the same) and the
/// configuration is unchanged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Checkpoint {
    pub version: u32,
    pub config: PpoConfig,
    pub seed: u64,
    /// Updates completed.
    pub updates_done: usize,
    pub env_steps: u64,
    pub policy: GaussianPolicy,
    pub value: Mlp,
    pub adam: Adam,
    pub act_rng: ChaCha8Rng,
    pub shuffle_rng: ChaCha8Rng,
    pub ret_rms: RunningMeanStd,
    pub running_ret: Vec<f64>,
    /// The minibatch order, shuffled in place every epoch (a permutation of the rollout indices).
    pub indices: Vec<usize>,
    pub envs: VecEnvSnapshot,
    pub curve: Vec<CurvePoint>,
}

impl Checkpoint {
    /// Writes the checkpoint as JSON through a temporary file and a rename, so a crash never leaves half a file.
    pub fn save_json(&self, path: impl AsRef<Path>) -> Result<(), PpoError> {
        edirl_core::files::write_atomic(path.as_ref(), &serde_json::to_vec(self).map_err(NnError::from)?)?;
        Ok(())
    }

    pub fn load_json(path: impl AsRef<Path>) -> Result<Self, PpoError> {
        let c: Checkpoint = serde_json::from_slice(&std::fs::read(path)?).map_err(NnError::from)?;
        if c.version != CHECKPOINT_VERSION {
            return Err(PpoError::Config(format!(
                "checkpoint version {} (this build reads version {CHECKPOINT_VERSION})",
                c.version
            )));
        }
        c.policy.validate()?;
        Ok(c)
    }
}

/// A PPO run, one update at a time: [`Trainer::update`] collects `n_envs * n_steps` transitions and optimises;
/// [`Trainer::checkpoint`] captures the complete state and [`Trainer::resume`] continues from it.
/// [`train`] and [`train_from`] are loops over this.
pub struct Trainer<E: Env> {
    cfg: PpoConfig,
    seed: u64,
    venv: VecEnv<E>,
    action_space: ActionSpace,
    policy: GaussianPolicy,
    value: Mlp,
    adam: Adam,
    act_rng: ChaCha8Rng,
    shuffle_rng: ChaCha8Rng,
    ret_rms: RunningMeanStd,
    running_ret: Vec<f64>,
    indices: Vec<usize>,
    updates_done: usize,
    n_updates: usize,
    env_steps: u64,
    curve: Vec<CurvePoint>,
    /// The observation statistics are no longer updated (RIME freezes them early); not part of the checkpoint:
    /// the caller sets it again on resume.
    obs_norm_frozen: bool,
}

/// How [`Trainer`]'s optimisation forms minibatches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Batching {
    /// Minibatches of `batch_size` rows drawn from the whole rollout, advantages standardised per minibatch.
    Pooled,
    /// Every environment copy is its own design: advantages standardised per copy over its whole rollout, and
    /// each minibatch concatenates `batch_size` rows of every copy (RIME's shared policy).
    PerEnv,
}

/// Standardises each copy's advantages (`adv` env-major, `n_envs` segments of `n_steps`) to mean 0 and
/// (unbiased) std 1 over that copy's segment: `(a - mean) / (std + 1e-5)`, as RIME's PPO does per environment.
pub fn standardise_per_env(adv: &mut [f32], n_envs: usize, n_steps: usize) {
    assert_eq!(adv.len(), n_envs * n_steps, "standardise_per_env: advantages are not [n_envs * n_steps]");
    for seg in adv.chunks_exact_mut(n_steps) {
        let n = seg.len() as f64;
        let mean = seg.iter().map(|&a| a as f64).sum::<f64>() / n;
        let var =
            if seg.len() > 1 { seg.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        let inv = 1.0 / (var.sqrt() + 1e-5);
        seg.iter_mut().for_each(|a| *a = ((*a as f64 - mean) * inv) as f32);
    }
}

/// RIME's minibatches for one epoch: each copy's segment of `indices` (env-major, copy `e`'s rows in
/// `e * n_steps..(e + 1) * n_steps`, already shuffled) cut into chunks of `rows`; minibatch `k` is chunk `k` of
/// copy 0, then of copy 1, and so on.
pub fn per_env_minibatches(indices: &[usize], n_envs: usize, n_steps: usize, rows: usize) -> Vec<Vec<usize>> {
    let rows = rows.max(1);
    let n_mb = n_steps.div_ceil(rows);
    (0..n_mb)
        .map(|k| {
            (0..n_envs)
                .flat_map(|e| {
                    let seg = &indices[e * n_steps..(e + 1) * n_steps];
                    seg[(k * rows).min(n_steps)..((k + 1) * rows).min(n_steps)].iter().copied()
                })
                .collect()
        })
        .collect()
}

fn check_config(cfg: &PpoConfig) -> Result<(), PpoError> {
    cfg.validate().map_err(PpoError::Config)
}

impl PpoConfig {
    /// Checks every field; the message names the first bad field and its valid range.
    pub fn validate(&self) -> Result<(), String> {
        // Upper bounds keep allocations sane (a rollout holds n_envs * n_steps transitions).
        const MAX_BUFFER: usize = 1 << 26;
        let c = self;
        let bad =
            |field: &str, v: &dyn std::fmt::Display, range: &str| Err(format!("{field} is {v}; it must be {range}"));
        if c.total_timesteps == 0 {
            return bad("total_timesteps", &0, "at least 1");
        }
        if c.n_envs == 0 || c.n_envs > 4096 {
            return bad("n_envs", &c.n_envs, "in 1..=4096");
        }
        if c.n_steps == 0 || c.n_steps > MAX_BUFFER {
            return bad("n_steps", &c.n_steps, &format!("in 1..={MAX_BUFFER}"));
        }
        let buffer = c.n_envs.checked_mul(c.n_steps).filter(|&b| b <= MAX_BUFFER);
        let Some(buffer) = buffer else {
            return Err(format!("n_envs * n_steps is over {MAX_BUFFER} transitions per update"));
        };
        if c.batch_size == 0 || c.batch_size > buffer {
            return bad("batch_size", &c.batch_size, &format!("in 1..=n_envs * n_steps ({buffer})"));
        }
        if c.n_epochs == 0 || c.n_epochs > 10_000 {
            return bad("n_epochs", &c.n_epochs, "in 1..=10000");
        }
        let unit = |field: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                bad(field, &v, "in [0, 1]")
            }
        };
        unit("gamma", c.gamma)?;
        unit("gae_lambda", c.gae_lambda)?;
        let positive = |field: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                bad(field, &v, "finite and > 0")
            }
        };
        let non_negative = |field: &str, v: f32| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                bad(field, &v, "finite and >= 0")
            }
        };
        positive("clip_range", c.clip_range)?;
        if let Some(v) = c.clip_range_vf {
            positive("clip_range_vf", v)?;
        }
        non_negative("ent_coef", c.ent_coef)?;
        non_negative("vf_coef", c.vf_coef)?;
        if let Some(v) = c.max_grad_norm {
            positive("max_grad_norm", v)?;
        }
        positive("learning_rate", c.learning_rate)?;
        positive("adam_eps", c.adam_eps)?;
        if c.hidden.iter().any(|&h| h == 0 || h > 65_536) || c.hidden.len() > 64 {
            return Err(format!("hidden is {:?}; every layer size must be in 1..=65536 (at most 64 layers)", c.hidden));
        }
        if !(c.log_std_init.is_finite() && c.log_std_init.abs() <= 20.0) {
            return bad("log_std_init", &c.log_std_init, "finite, in [-20, 20]");
        }
        positive("clip_obs", c.clip_obs)?;
        positive("clip_reward", c.clip_reward)?;
        if let Some(v) = c.target_kl {
            positive("target_kl", v)?;
        }
        Ok(())
    }
}

fn is_permutation(v: &[usize], n: usize) -> bool {
    let mut seen = vec![false; n];
    v.len() == n && v.iter().all(|&i| i < n && !std::mem::replace(&mut seen[i], true))
}

fn n_updates(cfg: &PpoConfig) -> usize {
    (cfg.total_timesteps as usize).div_ceil(cfg.n_envs * cfg.n_steps).max(1)
}

impl<E: Env> Trainer<E> {
    /// A fresh run on `cfg.n_envs` copies from `env_factory(i)`, optionally starting from a saved policy (its mean
    /// network, log-std and observation statistics; the value network and optimiser start afresh: a warm start).
    pub fn new(
        env_factory: impl Fn(usize) -> E,
        cfg: &PpoConfig,
        seed: u64,
        init: Option<&GaussianPolicy>,
    ) -> Result<Self, PpoError> {
        check_config(cfg)?;
        let n_envs = cfg.n_envs;
        let venv = VecEnv::from_factory(n_envs, env_factory, edirl_core::seed::derive(seed, TAG_ENVS));
        let action_space = venv.action_space().clone();
        if !matches!(action_space, ActionSpace::Box { .. }) {
            return Err(PpoError::UnsupportedActionSpace(action_space));
        }
        let (obs_dim, a_dim) = (venv.obs_dim(), action_space.dim());

        // Networks: SB3's orthogonal gains (sqrt 2 hidden, 0.01 policy head, 1 value head).
        let sizes = |out: usize| [&[obs_dim][..], &cfg.hidden, &[out]].concat();
        let mean_init = Init { output_gain: 0.01, ..Init::default() };
        let mut policy = GaussianPolicy {
            mean: Mlp::with_init(&sizes(a_dim), cfg.activation, edirl_core::seed::derive(seed, TAG_POLICY), mean_init),
            log_std: vec![cfg.log_std_init; a_dim],
            obs_norm: cfg.normalize_obs.then(|| RunningMeanStd::new(obs_dim)),
            clip_obs: cfg.clip_obs,
            action_space: action_space.clone(),
        };
        if let Some(p) = init {
            if p.obs_dim() != obs_dim || p.action_dim() != a_dim || p.mean.sizes() != policy.mean.sizes() {
                return Err(PpoError::Config(format!(
                    "the starting policy has {} observations, {} actions and layers {:?}; the task and config need {obs_dim}, {a_dim} and {:?}",
                    p.obs_dim(),
                    p.action_dim(),
                    p.mean.sizes(),
                    policy.mean.sizes()
                )));
            }
            policy = p.clone();
            policy.action_space = action_space.clone();
        }
        let value =
            Mlp::with_init(&sizes(1), cfg.activation, edirl_core::seed::derive(seed, TAG_VALUE), Init::default());
        let n_params = policy.mean.num_params() + a_dim + value.num_params();
        let adam = Adam::new(n_params, cfg.learning_rate).with_eps(cfg.adam_eps).with_max_grad_norm(cfg.max_grad_norm);
        Ok(Trainer {
            cfg: cfg.clone(),
            seed,
            venv,
            action_space,
            policy,
            value,
            adam,
            act_rng: edirl_core::seed::rng(seed, TAG_ACTIONS),
            shuffle_rng: edirl_core::seed::rng(seed, TAG_SHUFFLE),
            ret_rms: RunningMeanStd::new(1),
            running_ret: vec![0.0; n_envs],
            indices: (0..n_envs * cfg.n_steps).collect(),
            updates_done: 0,
            n_updates: n_updates(cfg),
            env_steps: 0,
            curve: Vec::new(),
            obs_norm_frozen: false,
        })
    }

    /// Continues a run from `ckpt` on copies from `env_factory(i)` (which must build the same environments as
    /// the original run). Returns whether the continuation is exact: false if some copy could not restore its
    /// simulation state (it then starts a fresh episode; see [`VecEnv::restore`]).
    pub fn resume(env_factory: impl Fn(usize) -> E, ckpt: Checkpoint) -> Result<(Self, bool), PpoError> {
        let cfg = ckpt.config;
        check_config(&cfg)?;
        let mut venv = VecEnv::from_factory(cfg.n_envs, env_factory, edirl_core::seed::derive(ckpt.seed, TAG_ENVS));
        let action_space = venv.action_space().clone();
        let (obs_dim, a_dim) = (venv.obs_dim(), action_space.dim());
        let p = &ckpt.policy;
        let n_params = p.mean.num_params() + a_dim + ckpt.value.num_params();
        let fits = p.obs_dim() == obs_dim
            && p.action_dim() == a_dim
            && p.action_space == action_space
            && ckpt.value.input_size() == obs_dim
            && ckpt.value.output_size() == 1
            && ckpt.adam.len() == n_params
            && ckpt.running_ret.len() == cfg.n_envs
            && is_permutation(&ckpt.indices, cfg.n_envs * cfg.n_steps)
            && ckpt.updates_done <= n_updates(&cfg);
        if !fits {
            return Err(PpoError::Config(format!(
                "the checkpoint does not fit these environments ({obs_dim} observations, {a_dim} actions, {} copies)",
                cfg.n_envs
            )));
        }
        let exact = venv.restore(&ckpt.envs).map_err(PpoError::Config)?;
        let trainer = Trainer {
            n_updates: n_updates(&cfg),
            cfg,
            seed: ckpt.seed,
            venv,
            action_space,
            policy: ckpt.policy,
            value: ckpt.value,
            adam: ckpt.adam,
            act_rng: ckpt.act_rng,
            shuffle_rng: ckpt.shuffle_rng,
            ret_rms: ckpt.ret_rms,
            running_ret: ckpt.running_ret,
            indices: ckpt.indices,
            updates_done: ckpt.updates_done,
            env_steps: ckpt.env_steps,
            curve: ckpt.curve,
            obs_norm_frozen: false,
        };
        Ok((trainer, exact))
    }

    /// The complete state after the updates done so far.
    pub fn checkpoint(&self) -> Checkpoint {
        Checkpoint {
            version: CHECKPOINT_VERSION,
            config: self.cfg.clone(),
            seed: self.seed,
            updates_done: self.updates_done,
            env_steps: self.env_steps,
            policy: self.policy.clone(),
            value: self.value.clone(),
            adam: self.adam.clone(),
            act_rng: self.act_rng.clone(),
            shuffle_rng: self.shuffle_rng.clone(),
            ret_rms: self.ret_rms.clone(),
            running_ret: self.running_ret.clone(),
            indices: self.indices.clone(),
            envs: self.venv.snapshot(),
            curve: self.curve.clone(),
        }
    }

    pub fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }
    /// The environments' action space (actions are clipped to it before they reach an environment).
    pub fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }
    pub fn value(&self) -> &Mlp {
        &self.value
    }
    pub fn config(&self) -> &PpoConfig {
        &self.cfg
    }
    /// Finished training episodes so far.
    pub fn curve(&self) -> &[CurvePoint] {
        &self.curve
    }
    pub fn env_steps(&self) -> u64 {
        self.env_steps
    }
    pub fn updates_done(&self) -> usize {
        self.updates_done
    }
    /// Updates of the whole run (`total_timesteps / (n_envs * n_steps)`, rounded up).
    pub fn n_updates(&self) -> usize {
        self.n_updates
    }
    pub fn is_done(&self) -> bool {
        self.updates_done >= self.n_updates
    }

    /// Stops (or resumes) updating the observation statistics in [`Trainer::collect`]. Not saved in the
    /// checkpoint: a caller that freezes must freeze again after [`Trainer::resume`].
    pub fn set_obs_norm_frozen(&mut self, frozen: bool) {
        self.obs_norm_frozen = frozen;
    }

    /// The networks and the learning curve.
    pub fn into_output(self) -> TrainOutput {
        TrainOutput { policy: self.policy, value: self.value, curve: self.curve }
    }

    /// One PPO update on the environment's rewards: [`Trainer::collect`] then [`Trainer::optimise`].
    pub fn update<P: Progress + ?Sized>(&mut self, progress: &P) -> UpdateInfo {
        let rollout = self.collect(progress);
        self.optimise(&rollout, None)
    }

    /// One PPO update on a learned reward: [`Trainer::collect`], `reward` relabels the rollout, then
    /// [`Trainer::optimise`] on the relabelled rewards. The learning curve keeps the environment's true returns.
    pub fn update_with<P: Progress + ?Sized>(&mut self, progress: &P, reward: &mut dyn RewardFn) -> UpdateInfo {
        let rollout = self.collect(progress);
        let mut rewards = vec![0.0f32; rollout.len()];
        reward.relabel(&rollout, &mut rewards);
        self.optimise(&rollout, Some(&rewards))
    }

    /// The rollout half of an update: `n_steps` steps of every copy with actions sampled from the current policy.
    /// Updates the observation normaliser and appends finished episodes (true returns) to the learning curve.
    #[allow(clippy::needless_range_loop)] // e indexes several parallel per-copy arrays
    pub fn collect<P: Progress + ?Sized>(&mut self, progress: &P) -> Rollout {
        let cfg = &self.cfg;
        let (n_envs, n_steps) = (cfg.n_envs, cfg.n_steps);
        let buffer = n_envs * n_steps;
        let (obs_dim, a_dim) = (self.venv.obs_dim(), self.action_space.dim());
        let (policy, value) = (&mut self.policy, &self.value);
        let mut r = Rollout {
            n_envs,
            n_steps,
            obs_dim,
            act_dim: a_dim,
            obs: vec![0.0; buffer * obs_dim],
            next_obs: vec![0.0; buffer * obs_dim],
            actions: vec![0.0; buffer * a_dim],
            log_probs: vec![0.0; buffer],
            rewards: vec![0.0; buffer],
            terminated: vec![false; buffer],
            truncated: vec![false; buffer],
            norm_obs: vec![0.0; buffer * obs_dim],
            values: vec![0.0; buffer],
            next_values: vec![0.0; buffer],
            finished: Vec::new(),
            rollout_seconds: 0.0,
        };
        let rollout_start = std::time::Instant::now();
        for t in 0..n_steps {
            if let Some(rms) = policy.obs_norm.as_mut().filter(|_| !self.obs_norm_frozen) {
                rms.update(self.venv.obs());
            }
            for e in 0..n_envs {
                let i = e * n_steps + t;
                r.obs[i * obs_dim..(i + 1) * obs_dim].copy_from_slice(&self.venv.obs()[e * obs_dim..(e + 1) * obs_dim]);
            }
            let obs = policy.normalize_obs(self.venv.obs());
            let mu = policy.mean.predict(&obs, n_envs);
            let v = value.predict(&obs, n_envs);
            let mut actions = mu.clone();
            for (k, a) in actions.iter_mut().enumerate() {
                *a += policy.log_std[k % a_dim].exp() * self.act_rng.sample::<f32, _>(StandardNormal);
            }
            let mut clipped = actions.clone();
            for row in clipped.chunks_exact_mut(a_dim) {
                self.action_space.clip(row);
            }
            let step = self.venv.step(&clipped);
            self.env_steps += n_envs as u64;
            progress.inc(n_envs as u64);

            for e in 0..n_envs {
                let i = e * n_steps + t;
                let (orow, arow) = (e * obs_dim..(e + 1) * obs_dim, e * a_dim..(e + 1) * a_dim);
                r.norm_obs[i * obs_dim..(i + 1) * obs_dim].copy_from_slice(&obs[orow.clone()]);
                r.actions[i * a_dim..(i + 1) * a_dim].copy_from_slice(&actions[arow.clone()]);
                r.log_probs[i] = gaussian_log_prob(&actions[arow.clone()], &mu[arow], &policy.log_std);
                r.values[i] = v[e];
                r.rewards[i] = step.rewards[e];
                r.terminated[i] = step.terminated[e];
                r.truncated[i] = step.truncated[e];
                let reached = match &step.final_obs[e] {
                    Some(last) => last.as_slice(),
                    None => &step.obs[orow],
                };
                r.next_obs[i * obs_dim..(i + 1) * obs_dim].copy_from_slice(reached);
                if step.truncated[e] {
                    let last = step.final_obs[e].as_ref().expect("truncated step without final obs");
                    r.next_values[i] = value.predict(&policy.normalize_obs(last), 1)[0];
                }
                if let Some(ep) = step.episodes[e] {
                    self.curve.push(CurvePoint {
                        env_steps: self.env_steps,
                        episode_return: ep.ret,
                        episode_length: ep.len,
                    });
                    r.finished.push(ep.ret);
                }
            }
        }
        // Values of the states reached by non-final steps: the next stored value, or V(current obs) at the end.
        let last_v = value.predict(&policy.normalize_obs(self.venv.obs()), n_envs);
        for (e, &last) in last_v.iter().enumerate() {
            for t in 0..n_steps {
                let i = e * n_steps + t;
                if !r.ended(i) {
                    r.next_values[i] = if t + 1 < n_steps { r.values[i + 1] } else { last };
                }
            }
        }
        r.rollout_seconds = rollout_start.elapsed().as_secs_f64();
        r
    }

    /// The optimisation half of an update: GAE on `rewards` (one per transition of `rollout`, env-major; `None`:
    /// the environment's), then `n_epochs` of minibatch PPO. `rollout` must come from this trainer's last
    /// [`Trainer::collect`] (its log-probabilities and values belong to the current networks).
    pub fn optimise(&mut self, rollout: &Rollout, rewards: Option<&[f32]>) -> UpdateInfo {
        self.optimise_with(rollout, rewards, Batching::Pooled)
    }

    /// [`Trainer::optimise`] for a shared policy whose environment copies are different designs (RIME): the
    /// advantages are standardised per copy ([`standardise_per_env`]) and every minibatch concatenates
    /// `batch_size` rows of each copy ([`per_env_minibatches`]), so each design weighs the same in every step.
    /// Needs `batch_size <= n_steps`.
    pub fn optimise_per_env(&mut self, rollout: &Rollout, rewards: Option<&[f32]>) -> UpdateInfo {
        assert!(self.cfg.batch_size <= self.cfg.n_steps, "optimise_per_env: batch_size is rows per copy");
        self.optimise_with(rollout, rewards, Batching::PerEnv)
    }

    fn optimise_with(&mut self, rollout: &Rollout, rewards: Option<&[f32]>, batching: Batching) -> UpdateInfo {
        let cfg = &self.cfg;
        let (n_envs, n_steps) = (cfg.n_envs, cfg.n_steps);
        let buffer = n_envs * n_steps;
        let (obs_dim, a_dim) = (self.venv.obs_dim(), self.action_space.dim());
        assert_eq!(rollout.len(), buffer, "optimise: the rollout is not this trainer's");
        if let Some(rw) = rewards {
            assert_eq!(rw.len(), buffer, "optimise: one reward per transition");
        }
        let (policy, value, adam) = (&mut self.policy, &mut self.value, &mut self.adam);
        let (n_pi, n_v) = (policy.mean.num_params(), value.num_params());
        let n_params = n_pi + a_dim + n_v;
        let update = self.updates_done + 1;
        if cfg.anneal_lr {
            adam.lr = cfg.learning_rate * (1.0 - (update - 1) as f32 / self.n_updates as f32);
        }
        let (b_obs, b_act, b_logp, b_val) = (&rollout.norm_obs, &rollout.actions, &rollout.log_probs, &rollout.values);

        // Rewards as PPO sees them: optionally scaled by the running std of the discounted return (in time order,
        // as SB3's VecNormalize does while stepping).
        let mut b_rew = vec![0.0f32; buffer];
        for t in 0..n_steps {
            let raw = |e: usize| match rewards {
                Some(rw) => rw[e * n_steps + t] as f64,
                None => rollout.rewards[e * n_steps + t],
            };
            if cfg.normalize_reward {
                for (e, r) in self.running_ret.iter_mut().enumerate() {
                    *r = *r * cfg.gamma + raw(e);
                }
                self.ret_rms.update(&self.running_ret.iter().map(|&r| r as f32).collect::<Vec<_>>());
            }
            let reward_scale = if cfg.normalize_reward { 1.0 / (self.ret_rms.var[0] + 1e-8).sqrt() } else { 1.0 };
            for e in 0..n_envs {
                let i = e * n_steps + t;
                let r = raw(e) * reward_scale;
                b_rew[i] =
                    if cfg.normalize_reward { (r as f32).clamp(-cfg.clip_reward, cfg.clip_reward) } else { r as f32 };
                if rollout.ended(i) {
                    self.running_ret[e] = 0.0;
                }
            }
        }
        let (mut b_adv, mut b_ret) = (vec![0.0f32; buffer], vec![0.0f32; buffer]);
        let b_end: Vec<bool> = (0..buffer).map(|i| rollout.ended(i)).collect();
        for e in 0..n_envs {
            let seg = e * n_steps..(e + 1) * n_steps;
            let (adv, ret) = gae(
                &b_rew[seg.clone()],
                &b_val[seg.clone()],
                &rollout.next_values[seg.clone()],
                &rollout.terminated[seg.clone()],
                &b_end[seg.clone()],
                cfg.gamma as f32,
                cfg.gae_lambda as f32,
            );
            b_adv[seg.clone()].copy_from_slice(&adv);
            b_ret[seg].copy_from_slice(&ret);
        }
        if batching == Batching::PerEnv && cfg.normalize_advantage {
            standardise_per_env(&mut b_adv, n_envs, n_steps);
        }
        if batching == Batching::PerEnv {
            // Each copy's segment must hold its own rows (a pooled update shuffles across segments).
            let own =
                (0..n_envs).all(|e| self.indices[e * n_steps..(e + 1) * n_steps].iter().all(|&i| i / n_steps == e));
            if !own {
                self.indices.sort_unstable();
            }
        }

        // ---- Optimisation ----
        let optimise_start = std::time::Instant::now();
        let mb = match batching {
            Batching::Pooled => cfg.batch_size,
            Batching::PerEnv => cfg.batch_size * n_envs,
        };
        let (mut tape_pi, mut tape_v) = (Tape::default(), Tape::default());
        let mut m_obs = vec![0.0f32; mb * obs_dim];
        let mut m_act = vec![0.0f32; mb * a_dim];
        let (mut m_logp, mut m_adv, mut m_ret, mut m_val) =
            (vec![0.0; mb], vec![0.0; mb], vec![0.0; mb], vec![0.0; mb]);
        let mut grad_mu = vec![0.0f32; mb * a_dim];
        let mut grad_v = vec![0.0f32; mb];
        let mut grads = vec![0.0f32; n_params];
        let mut flat = vec![0.0f32; n_params];
        let (mut sum_pg, mut sum_vl, mut sum_kl, mut sum_cf, mut n_mb) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0usize);
        let mut entropy = 0.0;
        let mut epochs_done = 0;
        'epochs: for _epoch in 0..cfg.n_epochs {
            let batches: Vec<Vec<usize>> = match batching {
                Batching::Pooled => {
                    self.indices.shuffle(&mut self.shuffle_rng);
                    self.indices.chunks(mb).map(|c| c.to_vec()).collect()
                }
                Batching::PerEnv => {
                    for seg in self.indices.chunks_exact_mut(n_steps) {
                        seg.shuffle(&mut self.shuffle_rng);
                    }
                    per_env_minibatches(&self.indices, n_envs, n_steps, cfg.batch_size)
                }
            };
            for chunk in &batches {
                let b = chunk.len();
                for (k, &i) in chunk.iter().enumerate() {
                    m_obs[k * obs_dim..(k + 1) * obs_dim].copy_from_slice(&b_obs[i * obs_dim..(i + 1) * obs_dim]);
                    m_act[k * a_dim..(k + 1) * a_dim].copy_from_slice(&b_act[i * a_dim..(i + 1) * a_dim]);
                    (m_logp[k], m_adv[k], m_ret[k], m_val[k]) = (b_logp[i], b_adv[i], b_ret[i], b_val[i]);
                }
                let adv = &mut m_adv[..b];
                if batching == Batching::Pooled && cfg.normalize_advantage && b > 1 {
                    let mean = adv.iter().sum::<f32>() / b as f32;
                    let std = (adv.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / (b - 1) as f32).sqrt();
                    adv.iter_mut().for_each(|a| *a = (*a - mean) / (std + 1e-8));
                }

                let mu = policy.mean.forward(&m_obs[..b * obs_dim], b, &mut tape_pi);
                let (grad_pi, rest) = grads.split_at_mut(n_pi);
                let (grad_log_std, grad_val) = rest.split_at_mut(a_dim);
                let pl = policy_loss_grads(
                    mu,
                    &policy.log_std,
                    &m_act[..b * a_dim],
                    &m_logp[..b],
                    &m_adv[..b],
                    cfg.clip_range,
                    cfg.ent_coef,
                    &mut grad_mu[..b * a_dim],
                    grad_log_std,
                );
                if let Some(target) = cfg.target_kl {
                    if pl.approx_kl > 1.5 * target {
                        break 'epochs;
                    }
                }
                policy.mean.backward_into(&mut tape_pi, &grad_mu[..b * a_dim], grad_pi, None);

                let v = value.forward(&m_obs[..b * obs_dim], b, &mut tape_v);
                let vl =
                    value_loss_grads(v, &m_val[..b], &m_ret[..b], cfg.clip_range_vf, cfg.vf_coef, &mut grad_v[..b]);
                value.backward_into(&mut tape_v, &grad_v[..b], grad_val, None);

                // One Adam step over [policy mean params, log_std, value params].
                flat[..n_pi].copy_from_slice(policy.mean.params());
                flat[n_pi..n_pi + a_dim].copy_from_slice(&policy.log_std);
                flat[n_pi + a_dim..].copy_from_slice(value.params());
                adam.step(&mut flat, &mut grads);
                policy.mean.params_mut().copy_from_slice(&flat[..n_pi]);
                policy.log_std.copy_from_slice(&flat[n_pi..n_pi + a_dim]);
                value.params_mut().copy_from_slice(&flat[n_pi + a_dim..]);

                sum_pg += pl.pg_loss as f64;
                sum_vl += vl as f64;
                sum_kl += pl.approx_kl as f64;
                sum_cf += pl.clip_frac as f64;
                entropy = pl.entropy;
                n_mb += 1;
            }
            epochs_done += 1;
        }
        self.updates_done = update;

        let nm = n_mb.max(1) as f64;
        UpdateInfo {
            update,
            n_updates: self.n_updates,
            env_steps: self.env_steps,
            learning_rate: adam.lr,
            pg_loss: (sum_pg / nm) as f32,
            value_loss: (sum_vl / nm) as f32,
            entropy,
            approx_kl: (sum_kl / nm) as f32,
            clip_frac: (sum_cf / nm) as f32,
            explained_variance: explained_variance(b_val, &b_ret),
            std_mean: policy.log_std.iter().map(|l| l.exp()).sum::<f32>() / a_dim as f32,
            epochs_done,
            rollout_seconds: rollout.rollout_seconds,
            optimise_seconds: optimise_start.elapsed().as_secs_f64(),
            mean_episode_return: (!rollout.finished.is_empty())
                .then(|| rollout.finished.iter().sum::<f64>() / rollout.finished.len() as f64),
        }
    }
}

/// Trains a PPO agent on `cfg.n_envs` copies from `env_factory(i)`. Deterministic given `seed` (independent of
/// the rayon thread count). `progress` receives environment steps; `on_update` is called after every update.
pub fn train<E, F, P>(
    env_factory: F,
    cfg: &PpoConfig,
    seed: u64,
    progress: &P,
    mut on_update: impl FnMut(&UpdateInfo),
) -> Result<TrainOutput, PpoError>
where
    E: Env,
    F: Fn(usize) -> E,
    P: Progress + ?Sized,
{
    train_from(env_factory, cfg, seed, progress, None, |u, _| on_update(u))
}

/// [`train`], optionally starting from a saved policy (a warm start: see [`Trainer::new`]; for an exact
/// continuation use [`Trainer`] directly), with the current policy passed to `on_update` after every update.
pub fn train_from<E, F, P>(
    env_factory: F,
    cfg: &PpoConfig,
    seed: u64,
    progress: &P,
    init: Option<&GaussianPolicy>,
    mut on_update: impl FnMut(&UpdateInfo, &GaussianPolicy),
) -> Result<TrainOutput, PpoError>
where
    E: Env,
    F: Fn(usize) -> E,
    P: Progress + ?Sized,
{
    let mut trainer = Trainer::new(env_factory, cfg, seed, init)?;
    while !trainer.is_done() {
        let info = trainer.update(progress);
        on_update(&info, trainer.policy());
    }
    Ok(trainer.into_output())
}

/// `1 - Var(returns - values) / Var(returns)` (NaN if the returns are constant).
fn explained_variance(values: &[f32], returns: &[f32]) -> f32 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len() as f64
    };
    let var_ret = var(&mut returns.iter().map(|&r| r as f64));
    let var_res = var(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    (1.0 - var_res / var_ret) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{PointReach, PointReachDesign};
    use rand::SeedableRng;

    #[test]
    fn normaliser_matches_batch_statistics() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let data: Vec<f32> =
            (0..3 * 1000).map(|k| rng.random_range(-1.0..1.0) * (k % 3 + 1) as f32 + k as f32 % 3.0).collect();
        let mut rms = RunningMeanStd::new(3);
        for chunk in data.chunks(3 * 37) {
            rms.update(chunk);
        }
        for j in 0..3 {
            let col: Vec<f64> = data.iter().skip(j).step_by(3).map(|&x| x as f64).collect();
            let m = col.iter().sum::<f64>() / col.len() as f64;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((rms.mean[j] - m).abs() < 1e-9 && (rms.var[j] - v).abs() < 1e-9, "{j}: {m} {v} vs {rms:?}");
        }
        assert_eq!(rms.count, 1000.0);
        let z = rms.normalize(&data, 10.0);
        let zm: f64 = z.iter().step_by(3).map(|&x| x as f64).sum::<f64>() / 1000.0;
        assert!(zm.abs() < 1e-5);
        assert!(rms.normalize(&[1e6, 0.0, 0.0], 5.0)[0] == 5.0);
    }

    #[test]
    fn gae_by_hand_with_truncation_and_termination() {
        // t0: ordinary step; t1: truncated (bootstrap from V(final obs) = 10, but the recursion stops);
        // t2: terminated (no bootstrap).
        let (g, l) = (0.9f32, 0.5f32);
        let rewards = [1.0, 2.0, 3.0];
        let values = [0.5, 1.0, 1.5];
        let next_values = [1.0, 10.0, 99.0];
        let terminated = [false, false, true];
        let ended = [false, true, true];
        let (adv, ret) = gae(&rewards, &values, &next_values, &terminated, &ended, g, l);
        let d2 = 3.0 - 1.5; // 1.5
        let d1 = 2.0 + 0.9 * 10.0 - 1.0; // 10.0
        let d0 = 1.0 + 0.9 * 1.0 - 0.5; // 1.4
        let want = [d0 + g * l * d1, d1, d2];
        for k in 0..3 {
            assert!((adv[k] - want[k]).abs() < 1e-6, "{adv:?} vs {want:?}");
            assert!((ret[k] - (want[k] + values[k])).abs() < 1e-6);
        }
    }

    /// Central differences of the full minibatch loss (policy + value parts) against the closed forms, for
    /// unclipped and clipped samples. Tolerance 2e-3 absolute + 1e-2 relative (f32, h = 1e-3).
    #[test]
    fn loss_gradients_match_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let (b, a_dim) = (6, 2);
        let mu: Vec<f32> = (0..b * a_dim).map(|_| rng.random_range(-1.0..1.0)).collect();
        let log_std = vec![-0.3f32, 0.2];
        let actions: Vec<f32> = (0..b * a_dim).map(|_| rng.random_range(-1.5..1.5)).collect();
        // Old log-probs near the current ones (ratios in about [0.6, 1.5]) so both clip branches occur.
        let old: Vec<f32> = (0..b)
            .map(|i| {
                gaussian_log_prob(&actions[i * 2..i * 2 + 2], &mu[i * 2..i * 2 + 2], &log_std)
                    + rng.random_range(-0.4..0.5)
            })
            .collect();
        let adv: Vec<f32> = (0..b).map(|i| if i % 2 == 0 { 1.0 + i as f32 } else { -1.0 - i as f32 }).collect();
        let loss = |mu: &[f32], ls: &[f32]| {
            let (mut gm, mut gl) = (vec![0.0; b * a_dim], vec![0.0; a_dim]);
            policy_loss_grads(mu, ls, &actions, &old, &adv, 0.2, 0.01, &mut gm, &mut gl)
        };
        let (mut gm, mut gl) = (vec![0.0; b * a_dim], vec![0.0; a_dim]);
        let out = policy_loss_grads(&mu, &log_std, &actions, &old, &adv, 0.2, 0.01, &mut gm, &mut gl);
        assert!(out.clip_frac > 0.0 && out.clip_frac < 1.0, "both branches exercised: {out:?}");
        let h = 1e-3f32;
        let close = |fd: f32, an: f32| (fd - an).abs() <= 2e-3 + 1e-2 * an.abs();
        for k in 0..mu.len() {
            let (mut p, mut m) = (mu.clone(), mu.clone());
            p[k] += h;
            m[k] -= h;
            let fd = (loss(&p, &log_std).loss - loss(&m, &log_std).loss) / (2.0 * h);
            assert!(close(fd, gm[k]), "mu {k}: {fd} vs {}", gm[k]);
        }
        for k in 0..a_dim {
            let (mut p, mut m) = (log_std.clone(), log_std.clone());
            p[k] += h;
            m[k] -= h;
            let fd = (loss(&mu, &p).loss - loss(&mu, &m).loss) / (2.0 * h);
            assert!(close(fd, gl[k]), "log_std {k}: {fd} vs {}", gl[k]);
        }
        // Value loss, clipped and unclipped.
        let v = [0.5f32, -1.0, 2.0, 0.0];
        let old_v = [0.0f32, -0.2, 2.1, 1.0];
        let ret = [1.0f32, -2.0, 1.0, -0.5];
        for clip in [None, Some(0.3)] {
            let mut g = [0.0f32; 4];
            value_loss_grads(&v, &old_v, &ret, clip, 0.5, &mut g);
            for k in 0..4 {
                let (mut p, mut m) = (v, v);
                p[k] += h;
                m[k] -= h;
                let mut scratch = [0.0; 4];
                let fd = 0.5
                    * (value_loss_grads(&p, &old_v, &ret, clip, 0.5, &mut scratch)
                        - value_loss_grads(&m, &old_v, &ret, clip, 0.5, &mut scratch))
                    / (2.0 * h);
                assert!(close(fd, g[k]), "value {clip:?} {k}: {fd} vs {}", g[k]);
            }
        }
    }

    /// Per-design advantage standardisation and per-design minibatches by hand: two copies of 4 steps,
    /// advantages (1, 2, 3, 4) and (10, 10, 10, 30): copy 0 has mean 2.5 and unbiased std sqrt(5/3), copy 1 mean
    /// 15 and std 10, each standardised on its own; minibatches of 2 rows per copy hold 2 + 2 rows.
    #[test]
    fn per_env_standardisation_and_minibatches_by_hand() {
        let mut adv = vec![1.0f32, 2.0, 3.0, 4.0, 10.0, 10.0, 10.0, 30.0];
        standardise_per_env(&mut adv, 2, 4);
        let s0 = (5.0f64 / 3.0).sqrt();
        let want = [-1.5 / s0, -0.5 / s0, 0.5 / s0, 1.5 / s0, -0.5, -0.5, -0.5, 1.5];
        for (a, w) in adv.iter().zip(want) {
            assert!((*a as f64 - w).abs() < 1e-4, "{adv:?}");
        }
        let idx = [2usize, 0, 3, 1, 7, 4, 6, 5];
        assert_eq!(per_env_minibatches(&idx, 2, 4, 2), vec![vec![2, 0, 7, 4], vec![3, 1, 6, 5]]);
        // An uneven last chunk.
        assert_eq!(per_env_minibatches(&idx, 2, 4, 3), vec![vec![2, 0, 3, 7, 4, 6], vec![1, 5]]);
    }

    /// The per-design update trains: two PointReach copies with different targets, one shared policy.
    #[test]
    fn per_env_update_improves_a_shared_policy() {
        let cfg =
            PpoConfig { n_envs: 2, n_steps: 512, batch_size: 64, total_timesteps: 40 * 1024, ..PpoConfig::default() };
        let make = |i: usize| {
            let target = if i == 0 { [0.5, 0.5] } else { [-0.5, 0.5] };
            PointReach::new(PointReachDesign { target, ..PointReachDesign::default() })
        };
        let mut t = Trainer::new(make, &cfg, 4, None).unwrap();
        let mut first = None;
        let mut last = 0.0;
        while !t.is_done() {
            let r = t.collect(&());
            let info = t.optimise_per_env(&r, None);
            let m = info.mean_episode_return.unwrap_or(f64::NAN);
            first.get_or_insert(m);
            last = m;
        }
        let first = first.unwrap();
        assert!(last > first + 10.0, "first {first:.2}, last {last:.2}");
    }

    fn quick_config() -> PpoConfig {
        PpoConfig { total_timesteps: 60_000, n_envs: 4, n_steps: 256, anneal_lr: true, ..PpoConfig::default() }
    }

    /// PPO must improve PointReach quickly. Random-policy returns are about -50; the check compares the mean of
    /// the first 40 and the last 40 training episodes.
    #[test]
    fn ppo_improves_point_reach() {
        let start = std::time::Instant::now();
        let cfg = quick_config();
        let (mut updates, mut rollout_s, mut optimise_s) = (0, 0.0, 0.0);
        let out = train(
            |_| PointReach::new(PointReachDesign::default()),
            &cfg,
            7,
            &(),
            |u| {
                updates += 1;
                rollout_s += u.rollout_seconds;
                optimise_s += u.optimise_seconds;
            },
        )
        .unwrap();
        let secs = start.elapsed().as_secs_f64();
        let n = 40;
        let first = out.curve[..n].iter().map(|p| p.episode_return).sum::<f64>() / n as f64;
        let last = out.curve[out.curve.len() - n..].iter().map(|p| p.episode_return).sum::<f64>() / n as f64;
        eprintln!(
            "PPO PointReach: {} steps in {secs:.2} s ({:.0} steps/s), {updates} updates (rollout {rollout_s:.2} s, \
             optimisation {optimise_s:.2} s), first {n} mean {first:.2}, last {n} mean {last:.2}",
            out.curve.last().unwrap().env_steps,
            out.curve.last().unwrap().env_steps as f64 / secs,
        );
        assert!(last > first + 10.0, "no improvement: first {first:.2}, last {last:.2}");
        assert!(last > 0.6 * first, "last {last:.2} not better than 60% of first {first:.2}");
    }

    /// A warm start from a trained policy starts where it left off; the callback sees the policy every update.
    #[test]
    fn train_from_a_saved_policy_starts_better() {
        let cfg = PpoConfig { n_envs: 2, n_steps: 256, total_timesteps: 20_000, ..PpoConfig::default() };
        let first_return = |curve: &[CurvePoint]| curve[..10].iter().map(|p| p.episode_return).sum::<f64>() / 10.0;
        let mut seen = 0;
        let trained = train_from(
            |_| PointReach::default(),
            &cfg,
            3,
            &(),
            None,
            |_, p| {
                assert_eq!(p.obs_dim(), 6);
                seen += 1;
            },
        )
        .unwrap();
        assert!(seen > 0);
        let fresh =
            train(|_| PointReach::default(), &PpoConfig { total_timesteps: 2_048, ..cfg.clone() }, 4, &(), |_| {})
                .unwrap();
        let warm = train_from(
            |_| PointReach::default(),
            &PpoConfig { total_timesteps: 2_048, ..cfg.clone() },
            4,
            &(),
            Some(&trained.policy),
            |_, _| {},
        )
        .unwrap();
        assert!(
            first_return(&warm.curve) > first_return(&fresh.curve) + 5.0,
            "warm {} vs fresh {}",
            first_return(&warm.curve),
            first_return(&fresh.curve)
        );
        // A policy of the wrong shape is refused.
        let other = PpoConfig { hidden: vec![8], ..cfg.clone() };
        assert!(train_from(|_| PointReach::default(), &other, 4, &(), Some(&trained.policy), |_, _| {}).is_err());
    }

    /// PPO throughput on PointReach in release: `cargo test --release -p edirl-learn -- --ignored --nocapture`.
    #[test]
    #[ignore]
    fn bench_ppo_point_reach() {
        let cfg = PpoConfig { total_timesteps: 100_000, ..quick_config() };
        let (mut rollout_s, mut optimise_s) = (0.0, 0.0);
        let start = std::time::Instant::now();
        let out = train(
            |_| PointReach::default(),
            &cfg,
            7,
            &(),
            |u| {
                rollout_s += u.rollout_seconds;
                optimise_s += u.optimise_seconds;
            },
        )
        .unwrap();
        let secs = start.elapsed().as_secs_f64();
        let steps = out.curve.last().unwrap().env_steps;
        eprintln!(
            "PPO PointReach (4 envs x 256 steps, 10 epochs, batch 64): {steps} steps in {secs:.2} s = {:.0} env \
             steps/s (rollout {rollout_s:.2} s, optimisation {optimise_s:.2} s)",
            steps as f64 / secs
        );
    }

    #[test]
    fn policy_save_load_round_trip() {
        let cfg = PpoConfig { total_timesteps: 512, n_envs: 2, n_steps: 128, ..PpoConfig::default() };
        let out = train(|_| PointReach::default(), &cfg, 1, &(), |_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("edirl-learn-ppo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("policy.json");
        out.policy.save_json(&path).unwrap();
        let back = GaussianPolicy::load_json(&path).unwrap();
        assert_eq!(back, out.policy);
        let obs = [0.1f32, 0.2, 0.0, 0.0, 0.4, 0.3];
        assert_eq!(
            back.act::<rand_chacha::ChaCha8Rng>(&obs, None),
            out.policy.act::<rand_chacha::ChaCha8Rng>(&obs, None)
        );
        write_curve_csv(dir.join("curve.csv"), &out.curve).unwrap();
        let csv = std::fs::read_to_string(dir.join("curve.csv")).unwrap();
        assert!(csv.starts_with("env_steps,episode_return,episode_length\n"));
        assert_eq!(csv.lines().count(), out.curve.len() + 1);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn training_is_deterministic_across_thread_counts() {
        let cfg = PpoConfig { total_timesteps: 1024, n_envs: 3, n_steps: 128, ..PpoConfig::default() };
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| train(|_| PointReach::default(), &cfg, 5, &(), |_| {}).unwrap())
        };
        let (a, b) = (run(1), run(2));
        assert_eq!(a.policy, b.policy);
        assert_eq!(a.curve, b.curve);
    }

    /// Stop after two updates, round-trip the checkpoint through JSON, resume: bitwise the uninterrupted run.
    #[test]
    fn resume_from_a_checkpoint_is_exact() {
        let cfg = PpoConfig {
            total_timesteps: 4 * 3 * 64,
            n_envs: 3,
            n_steps: 64,
            batch_size: 48,
            n_epochs: 3,
            anneal_lr: true,
            normalize_reward: true,
            ..PpoConfig::default()
        };
        // Horizon 50 < 64, so episodes end inside updates and some are mid-way at the checkpoint.
        let make = |_| PointReach::default();
        let whole = train(make, &cfg, 9, &(), |_| {}).unwrap();

        let mut first = Trainer::new(make, &cfg, 9, None).unwrap();
        first.update(&());
        first.update(&());
        let json = serde_json::to_string(&first.checkpoint()).unwrap();
        drop(first);
        let ckpt: Checkpoint = serde_json::from_str(&json).unwrap();
        assert_eq!(ckpt.updates_done, 2);
        assert!(ckpt.envs.slots.iter().any(|s| s.len > 0), "no episode in progress at the checkpoint");
        let (mut second, exact) = Trainer::resume(make, ckpt).unwrap();
        assert!(exact);
        while !second.is_done() {
            second.update(&());
        }
        assert_eq!(second.updates_done(), 4);
        let resumed = second.into_output();
        assert_eq!(resumed.policy, whole.policy);
        assert_eq!(resumed.value, whole.value);
        assert_eq!(resumed.curve, whole.curve);
    }

    /// Environments without snapshots resume with fresh episodes (not exact, but it runs and says so).
    #[test]
    fn resume_without_env_snapshots_restarts_episodes() {
        struct NoSnap(PointReach);
        impl Env for NoSnap {
            type Design = PointReachDesign;
            fn obs_dim(&self) -> usize {
                self.0.obs_dim()
            }
            fn action_space(&self) -> ActionSpace {
                self.0.action_space()
            }
            fn reset(&mut self, seed: u64) -> Vec<f32> {
                self.0.reset(seed)
            }
            fn step(&mut self, a: &[f32]) -> crate::env::Step {
                self.0.step(a)
            }
            fn design(&self) -> PointReachDesign {
                self.0.design()
            }
            fn set_design(&mut self, d: PointReachDesign) -> Result<(), String> {
                self.0.set_design(d)
            }
        }
        let cfg = PpoConfig { total_timesteps: 3 * 128, n_envs: 2, n_steps: 64, ..PpoConfig::default() };
        let make = |_| NoSnap(PointReach::default());
        let mut t = Trainer::new(make, &cfg, 2, None).unwrap();
        t.update(&());
        let ckpt = t.checkpoint();
        assert!(ckpt.envs.slots.iter().all(|s| s.env.is_none()));
        let (mut r, exact) = Trainer::resume(make, ckpt.clone()).unwrap();
        assert!(!exact);
        while !r.is_done() {
            r.update(&());
        }
        assert_eq!(r.env_steps(), 3 * 128);
        // A checkpoint for other environments is refused with an error, not a panic.
        let mut wrong = ckpt;
        wrong.running_ret.push(0.0);
        assert!(matches!(Trainer::resume(make, wrong), Err(PpoError::Config(_))));
    }

    #[test]
    fn checkpoint_file_round_trip_and_version_check() {
        let cfg = PpoConfig { total_timesteps: 128, n_envs: 2, n_steps: 64, ..PpoConfig::default() };
        let mut t = Trainer::new(|_| PointReach::default(), &cfg, 1, None).unwrap();
        t.update(&());
        let dir = std::env::temp_dir().join(format!("edirl-learn-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("checkpoint.json");
        let c = t.checkpoint();
        c.save_json(&path).unwrap();
        assert_eq!(Checkpoint::load_json(&path).unwrap(), c);
        let mut old = c;
        old.version = 0;
        old.save_json(&path).unwrap();
        let err = Checkpoint::load_json(&path).unwrap_err().to_string();
        assert!(err.contains("version 0"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn rejects_bad_configs() {
        let cfg = PpoConfig { n_steps: 16, batch_size: 64, ..PpoConfig::default() };
        assert!(matches!(train(|_| PointReach::default(), &cfg, 0, &(), |_| {}), Err(PpoError::Config(_))));
        let d = PpoConfig::default;
        let cases: Vec<(PpoConfig, &str)> = vec![
            (PpoConfig { hidden: vec![0], ..d() }, "hidden"),
            (PpoConfig { hidden: vec![64, 0], ..d() }, "hidden"),
            (PpoConfig { total_timesteps: 0, ..d() }, "total_timesteps"),
            (PpoConfig { n_envs: 0, ..d() }, "n_envs"),
            (PpoConfig { n_envs: usize::MAX, ..d() }, "n_envs"),
            (PpoConfig { n_envs: 4096, n_steps: 1 << 25, ..d() }, "n_envs * n_steps"),
            (PpoConfig { batch_size: 0, ..d() }, "batch_size"),
            (PpoConfig { n_epochs: 0, ..d() }, "n_epochs"),
            (PpoConfig { gamma: 1.5, ..d() }, "gamma"),
            (PpoConfig { gae_lambda: f64::NAN, ..d() }, "gae_lambda"),
            (PpoConfig { learning_rate: 0.0, ..d() }, "learning_rate"),
            (PpoConfig { learning_rate: f32::INFINITY, ..d() }, "learning_rate"),
            (PpoConfig { clip_range: -0.1, ..d() }, "clip_range"),
            (PpoConfig { ent_coef: f32::NAN, ..d() }, "ent_coef"),
            (PpoConfig { max_grad_norm: Some(0.0), ..d() }, "max_grad_norm"),
            (PpoConfig { target_kl: Some(-1.0), ..d() }, "target_kl"),
        ];
        for (cfg, field) in cases {
            let err = cfg.validate().expect_err(field);
            assert!(err.starts_with(field), "{field}: {err}");
        }
        assert!(PpoConfig::default().validate().is_ok());
    }
}
