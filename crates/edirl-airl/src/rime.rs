//! RIME (Chae et al., ICML 2022), the robust-imitation baseline of the paper's Table 1, in its weight-shared
//! discriminator variant (RIME+WSD, the one the paper used), for any number N >= 1 of sampled designs.
//!
//! - **One shared Gaussian PPO policy** acts in all N designs (one environment copy per design, `N x n_steps`
//!   steps per iteration). Its update concatenates one minibatch of every design, with advantages standardised
//!   per design ([`edirl_learn::Trainer::optimise_per_env`]).
//! - **Per design i one weight-shared discriminator** ([`WsdDiscriminator`]): a tanh trunk (100-100) and N linear
//!   heads; head j separates the policy's `(s, a)` in design i (label 0) from expert j's (label 1). Each head has
//!   its own Adam over trunk + head j (so the trunk's Adam moments are per head, as the reference code keeps
//!   them); in every discriminator step the heads are updated one after another, each on its expert's batch and
//!   the same batch of design i's rollout.
//! - **Loss**: binary cross-entropy on the logit plus the gradient penalty `λ (‖∇_x D(x̂)‖ − 1)²` at random
//!   interpolations `x̂` of expert and policy rows, with its exact parameter gradient ([`head_loss_grads`]).
//! - **Reward**: per head `r_ij = −log(1 − σ(z_ij) + 1e-8)` ([`head_reward`]), divided by the running std of
//!   head (i, j)'s own discounted return; the policy's reward in design i is the per-sample **minimum over the
//!   experts j** ([`min_over_heads`]).
//! - **Observations**: one running normaliser shared by all designs (the policy's), frozen after
//!   `obs_norm_iterations`; expert states are normalised with the same statistics, actions are not.
//! - A discriminator warm-up: `warmup_passes` passes instead of `passes` in the first `warmup_iterations`.
//!
//! What RIME deploys is the policy's mean action ([`Rime::policy`]); the paper scores it that way.
//!
//! **Degenerate designs.** The minimum over experts makes every head a veto in every design. A design whose
//! expert cannot act (the disabled design, id 19 of the MuJoCo and maze demo sets, whose box is `[0, 0]`) or
//! cannot reach anything (maze design 14 seals the start) has demonstrations that sit still near the start;
//! its head scores any state-action pair that moves away from them as non-expert, so wherever the policy moves,
//! that head tends to give the minimum and the reward pulls the policy towards standing still in **every**
//! design. [`RimeStats::argmin_share`] (the `argmin_j` columns of `rime.csv`) shows how often each head gives the
//! minimum. Such designs are kept (the paper drew from the whole demo set, DR-style); a disabled design's
//! environment shares the policy through [`SharedBox`]. Measured on the maze (`docs/results.md`): any expert
//! unlike the others can be the veto; in the one run that drew the disabled design, another design's head gave
//! most minima, and swapping the disabled design out did not prevent the collapse.
//!
//! Choices where the reference code (`../shared/docs/reference-rime.md`) is not followed or says nothing:
//! discriminator batches are cut from one shuffle of the rollout and of every expert's rows per pass, the number of
//! steps per pass being what the shortest of them allows (the reference zips its loaders, which stops at the
//! shortest too); policy actions reach the discriminator clipped to the action box, as the environment (and the
//! expert's recorded demonstrations) saw them; every row is normalised with the statistics current at the
//! discriminator step; the networks start from an orthogonal initialisation with unit gains (PyTorch's default
//! is Kaiming-uniform); the reference's quirk of storing the first reset observation unnormalised is not copied.

use edirl_learn::nn::Init;
use edirl_learn::{
    ActionSpace, Activation, Adam, Checkpoint, Env, GaussianPolicy, Mlp, PpoConfig, Rollout, RunningMeanStd, Step,
    Trainer,
};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::airl::ExpertData;

/// RIME+WSD settings. Defaults: the reference code's (`../shared/docs/reference-rime.md` §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RimeConfig {
    /// Iterations (one rollout in every design, the discriminator passes, one PPO update each).
    pub iterations: usize,
    /// The shared policy's PPO. `n_steps` is per design; `batch_size` is the rows **per design** in each
    /// minibatch (the reference: 2048 / 32 = 64); `n_envs` and `total_timesteps` are set from the designs and
    /// the iterations; `normalize_reward` must stay off (the discriminator's rewards are scaled per head).
    pub ppo: PpoConfig,
    /// Hidden sizes of the discriminator trunk (tanh).
    pub disc_hidden: Vec<usize>,
    /// Adam learning rate of every head's optimiser.
    pub disc_lr: f32,
    /// Rows of each side (expert j, policy in design i) per discriminator step.
    pub disc_batch: usize,
    /// Discriminator passes per iteration after the warm-up.
    pub passes: usize,
    pub warmup_iterations: usize,
    /// Passes per iteration during the warm-up.
    pub warmup_passes: usize,
    /// λ of the gradient penalty (0: none).
    pub grad_penalty: f32,
    /// Discount of the running return whose std scales each head's reward.
    pub reward_gamma: f64,
    /// The shared observation statistics are updated in the first `obs_norm_iterations` iterations, then frozen
    /// (the reference code: iterations j <= 10, i.e. 11).
    pub obs_norm_iterations: usize,
}

impl Default for RimeConfig {
    fn default() -> Self {
        RimeConfig {
            iterations: 100,
            ppo: PpoConfig {
                n_steps: 2048,
                batch_size: 64,
                n_epochs: 4,
                clip_range: 0.2,
                clip_range_vf: Some(0.2),
                ent_coef: 0.0,
                vf_coef: 0.5,
                max_grad_norm: Some(0.5),
                learning_rate: 3e-4,
                anneal_lr: true,
                adam_eps: 1e-5,
                gamma: 0.99,
                gae_lambda: 0.95,
                hidden: vec![64, 64],
                log_std_init: 0.0,
                normalize_obs: true,
                clip_obs: 10.0,
                normalize_reward: false,
                ..PpoConfig::default()
            },
            disc_hidden: vec![100, 100],
            disc_lr: 1e-3,
            disc_batch: 128,
            passes: 5,
            warmup_iterations: 10,
            warmup_passes: 100,
            grad_penalty: 10.0,
            reward_gamma: 0.99,
            obs_norm_iterations: 11,
        }
    }
}

impl RimeConfig {
    /// Checks every field (and the policy's PPO); the message names the field and its range.
    pub fn validate(&self) -> Result<(), String> {
        let range = |field: &str, v: usize, lo: usize, hi: usize| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(format!("{field} is {v}; it must be in {lo}..={hi}"))
            }
        };
        range("iterations", self.iterations, 1, 1_000_000)?;
        range("disc_batch", self.disc_batch, 1, 1 << 20)?;
        range("passes", self.passes, 1, 10_000)?;
        range("warmup_iterations", self.warmup_iterations, 0, 1_000_000)?;
        range("warmup_passes", self.warmup_passes, 1, 10_000)?;
        range("obs_norm_iterations", self.obs_norm_iterations, 0, 1_000_000)?;
        if self.disc_hidden.is_empty()
            || self.disc_hidden.iter().any(|&s| s == 0 || s > 65_536)
            || self.disc_hidden.len() > 64
        {
            return Err(format!("disc_hidden is {:?}; 1 to 64 layers, each of 1..=65536", self.disc_hidden));
        }
        if !(self.disc_lr.is_finite() && self.disc_lr > 0.0) {
            return Err(format!("disc_lr is {}; it must be finite and > 0", self.disc_lr));
        }
        if !(self.grad_penalty.is_finite() && self.grad_penalty >= 0.0) {
            return Err(format!("grad_penalty is {}; it must be finite and >= 0", self.grad_penalty));
        }
        if !(0.0..=1.0).contains(&self.reward_gamma) {
            return Err(format!("reward_gamma is {}; it must be in [0, 1]", self.reward_gamma));
        }
        if self.ppo.normalize_reward {
            return Err("ppo.normalize_reward is true; RIME scales each head's reward itself, it must be false".into());
        }
        if self.ppo.batch_size > self.ppo.n_steps {
            return Err(format!(
                "ppo.batch_size is {}; it is rows per design, so it must be at most ppo.n_steps ({})",
                self.ppo.batch_size, self.ppo.n_steps
            ));
        }
        self.generator_ppo(1).validate().map_err(|e| format!("ppo.{e}"))
    }

    /// The shared policy's PPO for `designs` designs: one copy per design, the run's total steps.
    pub fn generator_ppo(&self, designs: usize) -> PpoConfig {
        let per_update = (designs.max(1) as u64).saturating_mul(self.ppo.n_steps.max(1) as u64);
        PpoConfig {
            n_envs: designs.max(1),
            total_timesteps: per_update.saturating_mul(self.iterations as u64),
            ..self.ppo.clone()
        }
    }
}

fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// One head's GAIL reward for a logit `z`: `−log(1 − σ(z) + 1e-8)` (at most `−log 1e-8 ≈ 18.4`).
pub fn head_reward(z: f32) -> f64 {
    -((1.0 - sigmoid(z) as f64) + 1e-8).ln()
}

/// The per-sample minimum over heads: `per_head[j][t]` is head j's (scaled) reward of sample t. Returns the
/// minima and which head attained each (the first on ties).
pub fn min_over_heads(per_head: &[Vec<f32>]) -> (Vec<f32>, Vec<usize>) {
    let n = per_head.first().map_or(0, |h| h.len());
    let mut min = vec![f32::INFINITY; n];
    let mut arg = vec![0usize; n];
    for (j, h) in per_head.iter().enumerate() {
        assert_eq!(h.len(), n, "min_over_heads: heads of different lengths");
        for t in 0..n {
            if h[t] < min[t] {
                (min[t], arg[t]) = (h[t], j);
            }
        }
    }
    (min, arg)
}

/// Scales one head's rewards of one design's rollout (time order) by the running std of that head's discounted
/// return, as the reference's `predict_reward` does: `ret = ret γ m + r`, the statistics take `ret`, and the
/// reward becomes `r / sqrt(var + 1e-8)`; `m = 0` after a step that ended its episode (`ended`), and
/// `prev_ended` says whether the previous rollout's last step did.
pub fn scale_by_return_std(
    raw: &[f64],
    ended: &[bool],
    prev_ended: bool,
    gamma: f64,
    ret: &mut f64,
    rms: &mut RunningMeanStd,
) -> Vec<f32> {
    let mut out = Vec::with_capacity(raw.len());
    let mut reset = prev_ended;
    for (&r, &e) in raw.iter().zip(ended) {
        *ret = if reset { 0.0 } else { *ret * gamma } + r;
        rms.update(&[*ret as f32]);
        out.push((r / (rms.var[0] + 1e-8).sqrt()) as f32);
        reset = e;
    }
    out
}

/// `C = A B + beta C` with strides (row, col), via matrixmultiply.
#[allow(clippy::too_many_arguments)]
fn gemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    sa: (usize, usize),
    b: &[f32],
    sb: (usize, usize),
    beta: f32,
    c: &mut [f32],
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(c.len() >= m * n);
    if k == 0 {
        c[..m * n].iter_mut().for_each(|v| *v *= beta);
        return;
    }
    assert!(a.len() > (m - 1) * sa.0 + (k - 1) * sa.1 && b.len() > (k - 1) * sb.0 + (n - 1) * sb.1);
    // SAFETY: the extents of A, B and C are checked above; C is a distinct, contiguous row-major buffer.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            sa.0 as isize,
            sa.1 as isize,
            b.as_ptr(),
            sb.0 as isize,
            sb.1 as isize,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// Offsets of layer l's weight (`[n_in, n_out]` row-major) and bias in [`Mlp`]'s flat layout.
fn offsets(sizes: &[usize], l: usize) -> (usize, usize) {
    let w: usize = sizes.windows(2).take(l).map(|w| w[0] * w[1] + w[1]).sum();
    (w, w + sizes[l] * sizes[l + 1])
}

/// Activations of every layer (`acts[0] = x`; tanh on hidden layers, identity on the last) of the MLP with
/// `sizes` and flat `params` ([`Mlp`]'s layout), batch `n`.
fn forward(params: &[f32], sizes: &[usize], x: &[f32], n: usize) -> Vec<Vec<f32>> {
    let layers = sizes.len() - 1;
    let mut acts = vec![x.to_vec()];
    for l in 0..layers {
        let (ni, no) = (sizes[l], sizes[l + 1]);
        let (w, b) = offsets(sizes, l);
        let mut z: Vec<f32> = (0..n).flat_map(|_| params[b..b + no].iter().copied()).collect();
        gemm(n, ni, no, &acts[l], (ni, 1), &params[w..b], (no, 1), 1.0, &mut z);
        if l + 1 < layers {
            z.iter_mut().for_each(|v| *v = v.tanh());
        }
        acts.push(z);
    }
    acts
}

/// Statistics of one head's step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HeadStats {
    /// Binary cross-entropy (expert mean + policy mean, as the reference sums them).
    pub bce: f64,
    /// `λ mean (‖∇_x D(x̂)‖ − 1)²`.
    pub grad_penalty: f64,
    /// Share of rows classified right.
    pub accuracy: f64,
    pub expert_d: f64,
    pub policy_d: f64,
}

/// `∇_x D(x)` of the scalar-output tanh MLP (`sizes` ending in 1) for every row of `x` (`[n, sizes[0]]`).
pub fn input_grad(params: &[f32], sizes: &[usize], x: &[f32], n: usize) -> Vec<f32> {
    let acts = forward(params, sizes, x, n);
    input_grad_chain(params, sizes, &acts, n).0.swap_remove(0)
}

/// The backward pass of `D` to its input, keeping every intermediate: `u[l] = ∂D/∂h_l` (`l = 0..L-1`, so
/// `u[0] = ∇_x D`) and `g[l] = ∂D/∂z_l` (`l = 1..L`, `g[L] = 1`; index 0 unused).
fn input_grad_chain(params: &[f32], sizes: &[usize], acts: &[Vec<f32>], n: usize) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
    let layers = sizes.len() - 1;
    let mut u = vec![Vec::new(); layers];
    let mut g = vec![Vec::new(); layers + 1];
    g[layers] = vec![1.0; n * sizes[layers]];
    for l in (1..=layers).rev() {
        let (ni, no) = (sizes[l - 1], sizes[l]);
        let (w, b) = offsets(sizes, l - 1);
        let mut ul = vec![0.0f32; n * ni];
        // u_{l-1} = g_l W_l^T: [n, no] x [no, ni].
        gemm(n, no, ni, &g[l], (no, 1), &params[w..b], (1, no), 0.0, &mut ul);
        if l > 1 {
            g[l - 1] = ul.iter().zip(&acts[l - 1]).map(|(u, h)| u * (1.0 - h * h)).collect();
        }
        u[l - 1] = ul;
    }
    (u, g)
}

/// One head's loss and its gradient with respect to `params` (the flat layout of the MLP `sizes`, ending in 1:
/// trunk then head), written into `grads` (overwritten):
///
/// `L = mean_e softplus(−D(x_e)) + mean_p softplus(D(x_p)) + λ mean_m (‖∇_x D(x̂_m)‖ − 1)²`.
///
/// The penalty's gradient is the reverse pass through the input-gradient computation (a double backward, derived
/// by hand): with `v = ∇_x D = u_0`, `ū_0 = 2λ/n (‖v‖ − 1) v/‖v‖`; for `l = 1..L`, `W̄_l += ū_{l−1}ᵀ g_l`, and
/// below the top `ḡ_l = ū_{l−1} W_l`, `ū_l = ḡ_l ⊙ (1 − h_l²)`, `h̄_l = −2 h_l ⊙ ḡ_l ⊙ u_l` (through
/// `tanh' = 1 − h²`); the `h̄_l` then flow back through the forward pass (`z̄_l = h̄_l ⊙ (1 − h_l²)`,
/// `W̄_l += h_{l−1}ᵀ z̄_l`, `b̄_l += Σ z̄_l`, `h̄_{l−1} += z̄_l W_lᵀ`). Inputs are constants (no gradient
/// to the interpolation).
pub fn head_loss_grads(
    params: &[f32],
    sizes: &[usize],
    expert: &[f32],
    policy: &[f32],
    mix: &[f32],
    lambda: f32,
    grads: &mut [f32],
) -> HeadStats {
    let d = sizes[0];
    let layers = sizes.len() - 1;
    assert_eq!(sizes[layers], 1, "head_loss_grads: a scalar output");
    assert_eq!(grads.len(), params.len());
    let (ne, np) = (expert.len() / d, policy.len() / d);
    grads.iter_mut().for_each(|g| *g = 0.0);
    let mut st = HeadStats::default();

    // BCE: one forward over the stacked rows, standard backprop.
    let n = ne + np;
    let mut x = expert.to_vec();
    x.extend_from_slice(policy);
    let acts = forward(params, sizes, &x, n);
    let z = &acts[layers];
    let mut delta = vec![0.0f32; n];
    let mut correct = 0usize;
    for r in 0..n {
        let (is_e, cnt) = if r < ne { (true, ne) } else { (false, np) };
        let s = sigmoid(z[r]);
        let sp = |v: f32| v.max(0.0) + (-v.abs()).exp().ln_1p();
        if is_e {
            st.bce += sp(-z[r]) as f64 / cnt as f64;
            delta[r] = (s - 1.0) / cnt as f32;
            st.expert_d += s as f64 / cnt as f64;
            correct += (z[r] > 0.0) as usize;
        } else {
            st.bce += sp(z[r]) as f64 / cnt as f64;
            delta[r] = s / cnt as f32;
            st.policy_d += s as f64 / cnt as f64;
            correct += (z[r] < 0.0) as usize;
        }
    }
    st.accuracy = correct as f64 / n.max(1) as f64;
    backprop(params, sizes, &acts, n, delta, vec![None; layers], grads);

    // Gradient penalty.
    let nm = mix.len() / d;
    if lambda > 0.0 && nm > 0 {
        let acts = forward(params, sizes, mix, nm);
        let (u, g) = input_grad_chain(params, sizes, &acts, nm);
        let mut ubar = vec![0.0f32; nm * d];
        for r in 0..nm {
            let row = &u[0][r * d..(r + 1) * d];
            let norm = row.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>().sqrt();
            st.grad_penalty += lambda as f64 * (norm - 1.0).powi(2) / nm as f64;
            if norm > 0.0 {
                let c = (2.0 * lambda as f64 / nm as f64 * (norm - 1.0) / norm) as f32;
                ubar[r * d..(r + 1) * d].iter_mut().zip(row).for_each(|(b, &v)| *b = c * v);
            }
        }
        let mut pen = vec![0.0f32; grads.len()];
        let mut injected: Vec<Option<Vec<f32>>> = vec![None; layers];
        for l in 1..=layers {
            let (ni, no) = (sizes[l - 1], sizes[l]);
            let (w, b) = offsets(sizes, l - 1);
            // W̄_l += ū_{l-1}^T g_l: [ni, n] x [n, no].
            gemm(ni, nm, no, &ubar, (1, ni), &g[l], (no, 1), 1.0, &mut pen[w..b]);
            if l < layers {
                let mut gbar = vec![0.0f32; nm * no];
                // ḡ_l = ū_{l-1} W_l: [n, ni] x [ni, no].
                gemm(nm, ni, no, &ubar, (ni, 1), &params[w..b], (no, 1), 0.0, &mut gbar);
                let h = &acts[l];
                injected[l] = Some(gbar.iter().zip(&u[l]).zip(h).map(|((gb, uu), hh)| -2.0 * hh * gb * uu).collect());
                ubar = gbar.iter().zip(h).map(|(gb, hh)| gb * (1.0 - hh * hh)).collect();
            }
        }
        let mut fwd = vec![0.0f32; grads.len()];
        backprop(params, sizes, &acts, nm, vec![0.0; nm], injected, &mut fwd);
        grads.iter_mut().zip(pen.iter().zip(&fwd)).for_each(|(g, (p, f))| *g += p + f);
    }
    st
}

/// Backprop through the forward pass: `delta_out = ∂L/∂z_L` and extra adjoints `injected[l] = ∂L/∂h_l` of hidden
/// layers; adds the parameter gradient into `grads`.
fn backprop(
    params: &[f32],
    sizes: &[usize],
    acts: &[Vec<f32>],
    n: usize,
    delta_out: Vec<f32>,
    injected: Vec<Option<Vec<f32>>>,
    grads: &mut [f32],
) {
    let layers = sizes.len() - 1;
    let mut delta = delta_out; // ∂L/∂z_l, starting at the top
    for l in (1..=layers).rev() {
        let (ni, no) = (sizes[l - 1], sizes[l]);
        let (w, b) = offsets(sizes, l - 1);
        gemm(ni, n, no, &acts[l - 1], (1, ni), &delta, (no, 1), 1.0, &mut grads[w..b]);
        for row in delta.chunks_exact(no) {
            grads[b..b + no].iter_mut().zip(row).for_each(|(g, &v)| *g += v);
        }
        if l > 1 {
            let mut hbar = vec![0.0f32; n * ni];
            gemm(n, no, ni, &delta, (no, 1), &params[w..b], (1, no), 0.0, &mut hbar);
            if let Some(inj) = &injected[l - 1] {
                hbar.iter_mut().zip(inj).for_each(|(h, i)| *h += i);
            }
            delta = hbar.iter().zip(&acts[l - 1]).map(|(g, h)| g * (1.0 - h * h)).collect();
        }
    }
}

/// Design i's weight-shared discriminator: a tanh trunk and one linear head per expert, each head with its own
/// Adam over trunk + head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WsdDiscriminator {
    /// `[input, hidden...]`: the trunk's layer sizes (every head adds a layer of size 1).
    pub trunk_sizes: Vec<usize>,
    /// The trunk's parameters in [`Mlp`]'s flat layout.
    pub trunk: Vec<f32>,
    /// Head j's weight (`hidden_last` values) then bias.
    pub heads: Vec<Vec<f32>>,
    /// Head j's optimiser over `trunk ++ heads[j]`.
    pub adams: Vec<Adam>,
}

impl WsdDiscriminator {
    /// Fresh networks for `heads` experts (orthogonal, unit gains, zero biases), seeded.
    pub fn new(input: usize, hidden: &[usize], heads: usize, lr: f32, seed: u64) -> Self {
        let trunk_sizes = [&[input][..], hidden].concat();
        let full = [&trunk_sizes[..], &[1]].concat();
        let init = Init { hidden_gain: 1.0, output_gain: 1.0 };
        let base = Mlp::with_init(&full, Activation::Tanh, edirl_core::seed::derive(seed, 0), init);
        let nt = offsets(&full, full.len() - 2).0;
        let trunk = base.params()[..nt].to_vec();
        let heads: Vec<Vec<f32>> = (0..heads)
            .map(|j| {
                Mlp::with_init(&full, Activation::Tanh, edirl_core::seed::derive(seed, 1 + j as u64), init).params()
                    [nt..]
                    .to_vec()
            })
            .collect();
        let adams = heads.iter().map(|h| Adam::new(nt + h.len(), lr)).collect();
        WsdDiscriminator { trunk_sizes, trunk, heads, adams }
    }

    /// Layer sizes of trunk + one head.
    pub fn sizes(&self) -> Vec<usize> {
        [&self.trunk_sizes[..], &[1]].concat()
    }

    /// Trunk + head j as one flat parameter vector.
    pub fn head_params(&self, j: usize) -> Vec<f32> {
        [&self.trunk[..], &self.heads[j]].concat()
    }

    /// Head j's logits for input rows `x` (`[n, input]`, already normalised).
    pub fn logits(&self, j: usize, x: &[f32]) -> Vec<f32> {
        let n = x.len() / self.trunk_sizes[0];
        let sizes = self.sizes();
        forward(&self.head_params(j), &sizes, x, n).pop().expect("at least one layer")
    }

    /// One Adam step of head j (and the trunk) on its loss.
    fn step_head(&mut self, j: usize, expert: &[f32], policy: &[f32], mix: &[f32], lambda: f32) -> HeadStats {
        let sizes = self.sizes();
        let mut p = self.head_params(j);
        let mut g = vec![0.0f32; p.len()];
        let st = head_loss_grads(&p, &sizes, expert, policy, mix, lambda, &mut g);
        self.adams[j].step(&mut p, &mut g);
        let nt = self.trunk.len();
        self.trunk.copy_from_slice(&p[..nt]);
        self.heads[j].copy_from_slice(&p[nt..]);
        st
    }

    fn valid(&self, input: usize, heads: usize) -> bool {
        let full = self.sizes();
        let nt = offsets(&full, full.len() - 2).0;
        self.trunk_sizes.first() == Some(&input)
            && self.trunk.len() == nt
            && self.heads.len() == heads
            && self.adams.len() == heads
            && self
                .heads
                .iter()
                .zip(&self.adams)
                .all(|(h, a)| h.len() == full[full.len() - 2] + 1 && a.len() == nt + h.len())
    }
}

/// One iteration's record (a row of `rime.csv`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RimeStats {
    pub iteration: usize,
    /// Environment steps so far, all designs.
    pub env_steps: u64,
    /// Means over designs and heads of the last pass's steps.
    pub disc: HeadStats,
    /// Mean true return of the episodes finished this iteration, all designs (None if none did).
    pub true_return: Option<f64>,
    /// Per design, the same.
    pub design_returns: Vec<Option<f64>>,
    /// Mean policy reward (the minimum over heads) of this iteration's rollouts.
    pub min_reward: f64,
    /// Per head j, the share of all samples (every design) where head j gave the minimum.
    pub argmin_share: Vec<f64>,
    pub rollout_seconds: f64,
    pub disc_seconds: f64,
    pub ppo_seconds: f64,
}

/// The statistics as CSV text with a header (`return_i` per design and `argmin_j` per head, N columns each).
pub fn rime_csv(stats: &[RimeStats], designs: usize) -> String {
    let mut s = String::from(
        "iteration,env_steps,disc_bce,grad_penalty,disc_accuracy,expert_d,policy_d,true_return,min_reward",
    );
    (0..designs).for_each(|i| s.push_str(&format!(",return_{i}")));
    (0..designs).for_each(|j| s.push_str(&format!(",argmin_{j}")));
    s.push_str(",rollout_seconds,disc_seconds,ppo_seconds\n");
    let opt = |v: Option<f64>| v.map_or(String::new(), |r| r.to_string());
    for st in stats {
        let d = &st.disc;
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}",
            st.iteration,
            st.env_steps,
            d.bce,
            d.grad_penalty,
            d.accuracy,
            d.expert_d,
            d.policy_d,
            opt(st.true_return),
            st.min_reward
        ));
        st.design_returns.iter().for_each(|r| s.push_str(&format!(",{}", opt(*r))));
        st.argmin_share.iter().for_each(|a| s.push_str(&format!(",{a}")));
        s.push_str(&format!(",{:.4},{:.4},{:.4}\n", st.rollout_seconds, st.disc_seconds, st.ppo_seconds));
    }
    s
}

const TAG_POLICY: u64 = 0x9011;
const TAG_DISC: u64 = 0xD150;
const TAG_SAMPLE: u64 = 0x5A30;

/// Version of [`RimeCheckpoint`].
pub const RIME_CHECKPOINT_VERSION: u32 = 1;

/// Everything a RIME run needs to continue exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RimeCheckpoint {
    pub version: u32,
    pub config: RimeConfig,
    pub seed: u64,
    pub iteration: usize,
    pub policy: Checkpoint,
    pub discs: Vec<WsdDiscriminator>,
    /// `reward_rms[i][j]`, `running_ret[i][j]`: head (i, j)'s return statistics.
    pub reward_rms: Vec<Vec<RunningMeanStd>>,
    pub running_ret: Vec<Vec<f64>>,
    /// Whether design i's last rollout step ended its episode.
    pub prev_ended: Vec<bool>,
    pub rngs: Vec<ChaCha8Rng>,
    pub stats: Vec<RimeStats>,
}

/// One design's environment inside RIME's shared rollout: it reports the first design's action box, so designs
/// whose boxes differ (a disabled design's is `[0, 0]`) can share one policy; the environment itself still
/// applies its own box (the maze clips to it, MuJoCo clamps to the design's `ctrlrange`).
pub struct SharedBox<E: Env> {
    pub inner: E,
    space: ActionSpace,
}

impl<E: Env> Env for SharedBox<E> {
    type Design = E::Design;
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn action_space(&self) -> ActionSpace {
        self.space.clone()
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> Step {
        self.inner.step(action)
    }
    fn design(&self) -> E::Design {
        self.inner.design()
    }
    fn set_design(&mut self, design: E::Design) -> Result<(), String> {
        self.inner.set_design(design)
    }
    fn snapshot(&self) -> Option<serde_json::Value> {
        self.inner.snapshot()
    }
    fn restore(&mut self, snapshot: &serde_json::Value) -> Result<(), String> {
        self.inner.restore(snapshot)
    }
}

/// Wraps `make(i)` for `n` designs after checking they share observation and action sizes.
fn shared_box<E: Env>(make: impl Fn(usize) -> E, n: usize) -> Result<impl Fn(usize) -> SharedBox<E>, String> {
    let first = make(0);
    let (od, space) = (first.obs_dim(), first.action_space());
    for i in 1..n {
        let e = make(i);
        if e.obs_dim() != od || e.action_space().dim() != space.dim() {
            return Err(format!(
                "design {i}: {} observation / {} action values, design 0 has {od} / {}",
                e.obs_dim(),
                e.action_space().dim(),
                space.dim()
            ));
        }
    }
    Ok(move |i| SharedBox { inner: make(i), space: space.clone() })
}

/// A RIME+WSD run over `N = experts.len()` designs, one iteration at a time.
pub struct Rime<E: Env> {
    cfg: RimeConfig,
    seed: u64,
    trainer: Trainer<SharedBox<E>>,
    experts: Vec<ExpertData>,
    discs: Vec<WsdDiscriminator>,
    reward_rms: Vec<Vec<RunningMeanStd>>,
    running_ret: Vec<Vec<f64>>,
    prev_ended: Vec<bool>,
    rngs: Vec<ChaCha8Rng>,
    iteration: usize,
    stats: Vec<RimeStats>,
}

impl<E: Env> Rime<E> {
    /// A fresh run: design i's environment is `make(i)`, its expert's transitions `experts[i]`.
    pub fn new(
        cfg: &RimeConfig,
        experts: Vec<ExpertData>,
        make: impl Fn(usize) -> E,
        seed: u64,
    ) -> Result<Self, String> {
        cfg.validate()?;
        let n = experts.len();
        if n == 0 {
            return Err("RIME needs demonstrations from at least one design".into());
        }
        let make = shared_box(make, n)?;
        let trainer = Trainer::new(&make, &cfg.generator_ppo(n), edirl_core::seed::derive(seed, TAG_POLICY), None)
            .map_err(|e| e.to_string())?;
        let (od, ad) = (trainer.policy().obs_dim(), trainer.policy().action_dim());
        for (k, ex) in experts.iter().enumerate() {
            if ex.is_empty() || (ex.obs_dim, ex.act_dim) != (od, ad) {
                return Err(format!(
                    "design {k}: demonstrations have {}/{} observation/action values, the environment {od}/{ad}",
                    ex.obs_dim, ex.act_dim
                ));
            }
        }
        let discs = (0..n)
            .map(|i| {
                WsdDiscriminator::new(
                    od + ad,
                    &cfg.disc_hidden,
                    n,
                    cfg.disc_lr,
                    edirl_core::seed::derive(seed, TAG_DISC + i as u64),
                )
            })
            .collect();
        Ok(Rime {
            cfg: cfg.clone(),
            seed,
            trainer,
            experts,
            discs,
            // A prior pseudo-count as the reference's RunningMeanStd has (count 1e-4, var 1), so the first reward
            // is not divided by a zero std.
            reward_rms: vec![vec![RunningMeanStd { mean: vec![0.0], var: vec![1.0], count: 1e-4 }; n]; n],
            running_ret: vec![vec![0.0; n]; n],
            prev_ended: vec![true; n],
            rngs: (0..n).map(|i| edirl_core::seed::rng(seed, TAG_SAMPLE + i as u64)).collect(),
            iteration: 0,
            stats: Vec::new(),
        })
    }

    /// Continues a run from `ckpt` (with the same demonstrations and environments as the original run).
    pub fn resume(ckpt: RimeCheckpoint, experts: Vec<ExpertData>, make: impl Fn(usize) -> E) -> Result<Self, String> {
        if ckpt.version != RIME_CHECKPOINT_VERSION {
            return Err(format!("checkpoint version {} (this build reads {RIME_CHECKPOINT_VERSION})", ckpt.version));
        }
        ckpt.config.validate()?;
        let n = experts.len();
        let square = |v: usize, rows: &[usize]| v == n && rows.iter().all(|&r| r == n);
        let fits = square(ckpt.discs.len(), &[])
            && square(ckpt.reward_rms.len(), &ckpt.reward_rms.iter().map(|r| r.len()).collect::<Vec<_>>())
            && square(ckpt.running_ret.len(), &ckpt.running_ret.iter().map(|r| r.len()).collect::<Vec<_>>())
            && ckpt.prev_ended.len() == n
            && ckpt.rngs.len() == n
            && ckpt.policy.config.n_envs == n;
        if !fits {
            return Err(format!("the checkpoint does not have {n} designs"));
        }
        let make = shared_box(make, n)?;
        let (trainer, exact) = Trainer::resume(&make, ckpt.policy).map_err(|e| e.to_string())?;
        if !exact {
            return Err("an environment could not restore its state exactly".into());
        }
        let input = trainer.policy().obs_dim() + trainer.policy().action_dim();
        if !ckpt.discs.iter().all(|d| d.valid(input, n)) {
            return Err("the checkpoint's discriminators do not fit the designs".into());
        }
        Ok(Rime {
            cfg: ckpt.config,
            seed: ckpt.seed,
            trainer,
            experts,
            discs: ckpt.discs,
            reward_rms: ckpt.reward_rms,
            running_ret: ckpt.running_ret,
            prev_ended: ckpt.prev_ended,
            rngs: ckpt.rngs,
            iteration: ckpt.iteration,
            stats: ckpt.stats,
        })
    }

    pub fn checkpoint(&self) -> RimeCheckpoint {
        RimeCheckpoint {
            version: RIME_CHECKPOINT_VERSION,
            config: self.cfg.clone(),
            seed: self.seed,
            iteration: self.iteration,
            policy: self.trainer.checkpoint(),
            discs: self.discs.clone(),
            reward_rms: self.reward_rms.clone(),
            running_ret: self.running_ret.clone(),
            prev_ended: self.prev_ended.clone(),
            rngs: self.rngs.clone(),
            stats: self.stats.clone(),
        }
    }

    pub fn config(&self) -> &RimeConfig {
        &self.cfg
    }
    pub fn designs(&self) -> usize {
        self.experts.len()
    }
    pub fn iteration(&self) -> usize {
        self.iteration
    }
    pub fn is_done(&self) -> bool {
        self.iteration >= self.cfg.iterations
    }
    pub fn stats(&self) -> &[RimeStats] {
        &self.stats
    }
    pub fn discriminators(&self) -> &[WsdDiscriminator] {
        &self.discs
    }
    /// The shared policy (deployed by its mean action).
    pub fn policy(&self) -> &GaussianPolicy {
        self.trainer.policy()
    }
    /// The policy's learning curve (true returns, all designs interleaved).
    pub fn curve(&self) -> &[edirl_learn::CurvePoint] {
        self.trainer.curve()
    }
    pub fn env_steps(&self) -> u64 {
        self.trainer.env_steps()
    }

    /// Discriminator inputs `concat(norm(s), a)` for raw observations and actions.
    fn disc_input(&self, obs: &[f32], actions: &[f32]) -> Vec<f32> {
        let p = self.trainer.policy();
        let (od, ad) = (p.obs_dim(), p.action_dim());
        let x = p.normalize_obs(obs);
        let n = x.len() / od;
        let mut out = Vec::with_capacity(n * (od + ad));
        for r in 0..n {
            out.extend_from_slice(&x[r * od..(r + 1) * od]);
            out.extend_from_slice(&actions[r * ad..(r + 1) * ad]);
        }
        out
    }

    /// One iteration (see the module docs); `progress` receives environment steps.
    pub fn iterate<P: edirl_core::Progress + ?Sized>(&mut self, progress: &P) -> RimeStats {
        let n = self.designs();
        let t0 = std::time::Instant::now();
        self.trainer.set_obs_norm_frozen(self.iteration >= self.cfg.obs_norm_iterations);
        let rollout: Rollout = self.trainer.collect(progress);
        let rollout_seconds = t0.elapsed().as_secs_f64();
        let steps = rollout.n_steps;
        let (od, ad) = (rollout.obs_dim, rollout.act_dim);

        // Inputs: design i's rollout rows (actions clipped as the environment received them) and every expert's.
        let t1 = std::time::Instant::now();
        let space = self.trainer.policy().action_space.clone();
        let mut clipped = rollout.actions.clone();
        clipped.chunks_exact_mut(ad).for_each(|a| space.clip(a));
        let policy_x: Vec<Vec<f32>> = (0..n)
            .map(|i| {
                let rows = i * steps..(i + 1) * steps;
                self.disc_input(&rollout.obs[rows.start * od..rows.end * od], &clipped[rows.start * ad..rows.end * ad])
            })
            .collect();
        let expert_x: Vec<Vec<f32>> = self.experts.iter().map(|e| self.disc_input(&e.obs, &e.actions)).collect();

        // Discriminator passes, designs in parallel (each has its own networks and stream).
        let passes = if self.iteration < self.cfg.warmup_iterations { self.cfg.warmup_passes } else { self.cfg.passes };
        let (cfg, width) = (&self.cfg, od + ad);
        let disc_stats: Vec<HeadStats> = self
            .discs
            .par_iter_mut()
            .zip(self.rngs.par_iter_mut())
            .zip(policy_x.par_iter())
            .map(|((disc, rng), px)| disc_passes(disc, rng, px, &expert_x, width, passes, cfg))
            .collect();
        let disc_seconds = t1.elapsed().as_secs_f64();

        // Rewards: per design, every head's scaled reward, then the minimum over heads.
        let t2 = std::time::Instant::now();
        let ended: Vec<bool> = (0..n * steps).map(|k| rollout.ended(k)).collect();
        let gamma = self.cfg.reward_gamma;
        let per_design: Vec<(Vec<f32>, Vec<usize>)> = self
            .discs
            .par_iter()
            .zip(self.reward_rms.par_iter_mut())
            .zip(self.running_ret.par_iter_mut())
            .enumerate()
            .map(|(i, ((disc, rms), ret))| {
                let end = &ended[i * steps..(i + 1) * steps];
                let heads: Vec<Vec<f32>> = (0..n)
                    .map(|j| {
                        let raw: Vec<f64> = disc.logits(j, &policy_x[i]).into_iter().map(head_reward).collect();
                        scale_by_return_std(&raw, end, self.prev_ended[i], gamma, &mut ret[j], &mut rms[j])
                    })
                    .collect();
                min_over_heads(&heads)
            })
            .collect();
        for i in 0..n {
            self.prev_ended[i] = ended[(i + 1) * steps - 1];
        }
        let rewards: Vec<f32> = per_design.iter().flat_map(|(m, _)| m.iter().copied()).collect();
        let mut argmin = vec![0.0f64; n];
        for (_, a) in &per_design {
            a.iter().for_each(|&j| argmin[j] += 1.0 / rewards.len() as f64);
        }
        self.trainer.optimise_per_env(&rollout, Some(&rewards));
        let ppo_seconds = t2.elapsed().as_secs_f64();

        // Episodes finished this iteration, per design (copy i is design i).
        // The rollout lists finished episodes in time order, copies in order within a step.
        let mut per: Vec<Vec<f64>> = vec![Vec::new(); n];
        let finished = rollout.finished_returns();
        let mut next = finished.iter();
        for t in 0..steps {
            for (i, p) in per.iter_mut().enumerate() {
                if rollout.ended(i * steps + t) {
                    p.extend(next.next().copied());
                }
            }
        }
        let design_returns: Vec<Option<f64>> =
            per.iter().map(|v| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)).collect();
        self.iteration += 1;
        let mean = |f: &dyn Fn(&HeadStats) -> f64| disc_stats.iter().map(f).sum::<f64>() / n as f64;
        let st = RimeStats {
            iteration: self.iteration,
            env_steps: self.env_steps(),
            disc: HeadStats {
                bce: mean(&|s| s.bce),
                grad_penalty: mean(&|s| s.grad_penalty),
                accuracy: mean(&|s| s.accuracy),
                expert_d: mean(&|s| s.expert_d),
                policy_d: mean(&|s| s.policy_d),
            },
            true_return: (!finished.is_empty()).then(|| finished.iter().sum::<f64>() / finished.len() as f64),
            design_returns,
            min_reward: rewards.iter().map(|&r| r as f64).sum::<f64>() / rewards.len().max(1) as f64,
            argmin_share: argmin,
            rollout_seconds,
            disc_seconds,
            ppo_seconds,
        };
        self.stats.push(st.clone());
        st
    }
}

/// `passes` passes of design i's discriminator: each shuffles the rollout rows and every expert's rows and takes
/// consecutive batches of `disc_batch` rows (fewer if a side has fewer), as many steps as the shortest side
/// allows; in each step the heads are updated in order. Returns the mean head statistics of the last pass.
fn disc_passes(
    disc: &mut WsdDiscriminator,
    rng: &mut ChaCha8Rng,
    policy_x: &[f32],
    expert_x: &[Vec<f32>],
    width: usize,
    passes: usize,
    cfg: &RimeConfig,
) -> HeadStats {
    let np = policy_x.len() / width;
    let lens: Vec<usize> = expert_x.iter().map(|e| e.len() / width).collect();
    let b = cfg.disc_batch.min(np).min(lens.iter().copied().min().unwrap_or(0)).max(1);
    let steps = lens.iter().fold(np / b, |m, &l| m.min(l / b)).max(1);
    let rows = |x: &[f32], idx: &[usize]| -> Vec<f32> {
        idx.iter().flat_map(|&r| x[r * width..(r + 1) * width].iter().copied()).collect()
    };
    let mut last = HeadStats::default();
    for _ in 0..passes {
        let mut p_order: Vec<usize> = (0..np).collect();
        p_order.shuffle(rng);
        let e_orders: Vec<Vec<usize>> = lens
            .iter()
            .map(|&l| {
                let mut o: Vec<usize> = (0..l).collect();
                o.shuffle(rng);
                o
            })
            .collect();
        let mut acc = HeadStats::default();
        let count = (steps * expert_x.len()) as f64;
        for s in 0..steps {
            let pb = rows(policy_x, &p_order[s * b..(s + 1) * b]);
            for (j, ex) in expert_x.iter().enumerate() {
                let eb = rows(ex, &e_orders[j][s * b..(s + 1) * b]);
                let mut mix = vec![0.0f32; b * width];
                for r in 0..b {
                    let a: f32 = rng.random();
                    for c in r * width..(r + 1) * width {
                        mix[c] = a * eb[c] + (1.0 - a) * pb[c];
                    }
                }
                let h = disc.step_head(j, &eb, &pb, &mix, cfg.grad_penalty);
                acc.bce += h.bce / count;
                acc.grad_penalty += h.grad_penalty / count;
                acc.accuracy += h.accuracy / count;
                acc.expert_d += h.expert_d / count;
                acc.policy_d += h.policy_d / count;
            }
        }
        last = acc;
    }
    last
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// `r = −log(1 − σ(z) + 1e-8)` and the minimum over heads, by hand: σ(0) = 1/2 gives log 2; σ(ln 3) = 3/4
    /// gives log 4; σ(−ln 3) = 1/4 gives log(4/3).
    #[test]
    fn min_over_heads_reward_by_hand() {
        let l3 = 3f32.ln();
        assert!((head_reward(0.0) - 2f64.ln()).abs() < 1e-6);
        assert!((head_reward(l3) - 4f64.ln()).abs() < 1e-6);
        assert!((head_reward(-l3) - (4.0f64 / 3.0).ln()).abs() < 1e-6);
        // Saturation at −log(1e-8) instead of infinity.
        assert!((head_reward(100.0) - 1e8f64.ln()).abs() < 1e-3);
        // Three heads, three samples: per sample the smallest reward and its head.
        let heads: Vec<Vec<f32>> = [[0.0, l3, -l3], [l3, l3, 0.0], [-l3, 2.0 * l3, l3]]
            .iter()
            .map(|h| h.iter().map(|&z| head_reward(z) as f32).collect())
            .collect();
        let (min, arg) = min_over_heads(&heads);
        let want = [(4.0f32 / 3.0).ln(), 4f32.ln(), (4.0f32 / 3.0).ln()];
        assert_eq!(arg, vec![2, 0, 0]);
        for (m, w) in min.iter().zip(want) {
            assert!((m - w).abs() < 1e-6, "{min:?}");
        }
    }

    /// The running-return scale by hand: rewards 1, 2 (episode ends), 3 with γ = 0.5. Returns 1, 2.5, then 3
    /// (reset); the statistics' variance after each: 0, 0.5625, 0.6667 (population variance of the prefix).
    #[test]
    fn reward_scaling_by_hand() {
        let mut rms = RunningMeanStd::new(1);
        let mut ret = 0.0;
        let out = scale_by_return_std(&[1.0, 2.0, 3.0], &[false, true, false], true, 0.5, &mut ret, &mut rms);
        let var = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64
        };
        // RunningMeanStd starts at var 1 with count 0, so the first merge replaces it.
        let want = [
            1.0 / (var(&[1.0]) + 1e-8).sqrt(),
            2.0 / (var(&[1.0, 2.5]) + 1e-8).sqrt(),
            3.0 / (var(&[1.0, 2.5, 3.0]) + 1e-8).sqrt(),
        ];
        assert_eq!(ret, 3.0);
        for (o, w) in out.iter().zip(want) {
            assert!(((*o as f64) - w).abs() <= 1e-3 * w.abs(), "{out:?} vs {want:?}");
        }
    }

    fn random(n: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// `∇_x D` against central differences of `D`, and the penalty's parameter gradient (the loss with λ minus
    /// the loss without) against central differences of the penalty. f64 differences of f32 sums, h = 1e-2
    /// (the penalty is smooth), tolerance 2e-3 absolute + 2e-2 relative.
    #[test]
    fn gradient_penalty_matches_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let sizes = [3usize, 5, 4, 1];
        let np: usize = sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
        let params: Vec<f32> = random(np, &mut rng).iter().map(|v| v * 1.5).collect();
        let (ne, d) = (4, 3);
        let (ex, po, mix) = (random(ne * d, &mut rng), random(ne * d, &mut rng), random(ne * d, &mut rng));
        let lambda = 10.0;
        // Input gradient.
        let g = input_grad(&params, &sizes, &mix, ne);
        let h = 1e-2f32;
        for k in 0..mix.len() {
            let (mut p, mut m) = (mix.clone(), mix.clone());
            p[k] += h;
            m[k] -= h;
            let r = k / d;
            let fp = forward(&params, &sizes, &p, ne)[3][r];
            let fm = forward(&params, &sizes, &m, ne)[3][r];
            let fd = (fp - fm) / (2.0 * h);
            assert!((fd - g[k]).abs() <= 2e-3 + 2e-2 * g[k].abs(), "input {k}: {fd} vs {}", g[k]);
        }
        // Penalty gradient.
        let pen = |p: &[f32]| {
            let mut scratch = vec![0.0; np];
            head_loss_grads(p, &sizes, &ex, &po, &mix, lambda, &mut scratch).grad_penalty
        };
        let (mut g1, mut g0) = (vec![0.0; np], vec![0.0; np]);
        let st = head_loss_grads(&params, &sizes, &ex, &po, &mix, lambda, &mut g1);
        head_loss_grads(&params, &sizes, &ex, &po, &mix, 0.0, &mut g0);
        assert!(st.grad_penalty > 0.1, "a penalty to differentiate: {st:?}");
        let mut checked_w3 = false;
        for k in 0..np {
            let (mut p, mut m) = (params.clone(), params.clone());
            p[k] += h;
            m[k] -= h;
            let fd = ((pen(&p) - pen(&m)) / (2.0 * h as f64)) as f32;
            let an = g1[k] - g0[k];
            assert!((fd - an).abs() <= 2e-3 + 2e-2 * an.abs(), "param {k}: {fd} vs {an}");
            checked_w3 |= k >= np - 5 && an.abs() > 1e-3;
        }
        assert!(checked_w3, "the head's weights get a penalty gradient");
        // The BCE part against central differences too (λ = 0).
        let bce = |p: &[f32]| {
            let mut scratch = vec![0.0; np];
            head_loss_grads(p, &sizes, &ex, &po, &mix, 0.0, &mut scratch).bce
        };
        for k in 0..np {
            let (mut p, mut m) = (params.clone(), params.clone());
            p[k] += h;
            m[k] -= h;
            let fd = ((bce(&p) - bce(&m)) / (2.0 * h as f64)) as f32;
            assert!((fd - g0[k]).abs() <= 2e-3 + 2e-2 * g0[k].abs(), "bce param {k}: {fd} vs {}", g0[k]);
        }
    }

    #[test]
    fn config_validation_names_the_field() {
        let d = RimeConfig::default;
        assert!(d().validate().is_ok());
        let cases: Vec<(RimeConfig, &str)> = vec![
            (RimeConfig { iterations: 0, ..d() }, "iterations"),
            (RimeConfig { disc_batch: 0, ..d() }, "disc_batch"),
            (RimeConfig { passes: 0, ..d() }, "passes"),
            (RimeConfig { warmup_passes: 0, ..d() }, "warmup_passes"),
            (RimeConfig { disc_hidden: vec![], ..d() }, "disc_hidden"),
            (RimeConfig { disc_hidden: vec![0], ..d() }, "disc_hidden"),
            (RimeConfig { disc_lr: f32::NAN, ..d() }, "disc_lr"),
            (RimeConfig { grad_penalty: -1.0, ..d() }, "grad_penalty"),
            (RimeConfig { reward_gamma: 1.5, ..d() }, "reward_gamma"),
            (RimeConfig { ppo: PpoConfig { normalize_reward: true, ..d().ppo }, ..d() }, "ppo.normalize_reward"),
            (RimeConfig { ppo: PpoConfig { batch_size: 4096, ..d().ppo }, ..d() }, "ppo.batch_size"),
            (RimeConfig { ppo: PpoConfig { gamma: 2.0, ..d().ppo }, ..d() }, "ppo.gamma"),
        ];
        for (c, field) in cases {
            let e = c.validate().expect_err(field);
            assert!(e.starts_with(field), "{field}: {e}");
        }
    }
}
