//! The discriminator of adversarial IRL, its logistic loss and closed-form gradients.
//!
//! **AIRL** (Fu et al. 2018), state-only as environment design needs (paper §5.2, App. B): a reward network
//! `g(s)` shared by every design and one shaping network `h_k(s)` per design k, with
//!
//! ```text
//! f_k(s, s') = g(s) + γ_D m h_k(s') − h_k(s)      m = 0 at terminal transitions (option: always 1)
//! D(s, a, s') = exp f / (exp f + π(a|s)),  so  logit z = f − log π(a|s)
//! ```
//!
//! **GAIL** (Ho & Ermon 2016) on the same code: one unshaped network `d(s, a)` and logit `z = d(s, a)`.
//!
//! Loss: binary cross-entropy on `z` with expert label `y = 1`, `softplus(−z)` for expert rows and `softplus(z)`
//! for generator rows; over several designs (AIRL-ME) the unweighted mean of the per-design mean losses, whatever
//! the number of rows each design contributes. `dL/dz = (σ(z) − y) / (K n_k)`, and then `dz/dg(s) = 1`,
//! `dz/dh_k(s) = −1`, `dz/dh_k(s') = γ_D m`: the networks' backward passes do the rest.

use edirl_learn::nn::Init;
use edirl_learn::{Activation, Mlp, Tape};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Which adversarial method the discriminator implements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// State-only AIRL: `z = g(s) + γ m h_k(s') − h_k(s) − log π(a|s)`.
    Airl,
    /// GAIL: `z = d(s, a)`, no shaping, no policy term.
    Gail,
}

/// A fixed affine transform of observations applied before every network of the discriminator (and of the learned
/// reward, at training, design and evaluation time alike: one transform everywhere, so `s` and `s'` and the
/// inputs at deployment are treated the same).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputNorm {
    pub mean: Vec<f32>,
    pub inv_std: Vec<f32>,
}

impl InputNorm {
    /// No transform.
    pub fn identity(dim: usize) -> Self {
        InputNorm { mean: vec![0.0; dim], inv_std: vec![1.0; dim] }
    }

    /// Standardises with the mean and std of `rows` (`[n, dim]`); features with (near) zero spread are centred
    /// only.
    pub fn fit(rows: &[f32], dim: usize) -> Self {
        let n = (rows.len() / dim.max(1)).max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        let mut var = vec![0.0f64; dim];
        for r in rows.chunks_exact(dim) {
            mean.iter_mut().zip(r).for_each(|(m, &x)| *m += x as f64 / n);
        }
        for r in rows.chunks_exact(dim) {
            var.iter_mut().zip(r).zip(&mean).for_each(|((v, &x), m)| *v += (x as f64 - m).powi(2) / n);
        }
        InputNorm {
            mean: mean.iter().map(|&m| m as f32).collect(),
            inv_std: var.iter().map(|&v| if v > 1e-12 { (1.0 / v.sqrt()) as f32 } else { 1.0 }).collect(),
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// The transformed batch.
    pub fn apply(&self, rows: &[f32]) -> Vec<f32> {
        let d = self.dim();
        rows.iter().enumerate().map(|(k, &x)| (x - self.mean[k % d]) * self.inv_std[k % d]).collect()
    }
}

/// Rows of one design for one discriminator step: `n` transitions with their label (1 expert, 0 generator) and
/// `log π(a|s)` under the current policy of that design.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DiscBatch {
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub terminal: Vec<bool>,
    pub log_pi: Vec<f32>,
    pub expert: Vec<bool>,
}

impl DiscBatch {
    pub fn len(&self) -> usize {
        self.expert.len()
    }
    pub fn is_empty(&self) -> bool {
        self.expert.is_empty()
    }
}

/// Statistics of one discriminator evaluation, over all designs' rows (each design weighted equally).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DiscStats {
    /// The loss (the mean over designs of the mean BCE).
    pub loss: f64,
    /// Share of rows classified right (`z > 0` for expert rows, `z < 0` for generator rows).
    pub accuracy: f64,
    /// Mean `D = σ(z)` on expert rows and on generator rows.
    pub expert_d: f64,
    pub generator_d: f64,
}

/// `log(1 + e^x)` without overflow.
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

/// The discriminator: `g` (AIRL: the reward `g(s)`; GAIL: `d(s, a)`), and for AIRL one shaping `h_k` per design.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Discriminator {
    pub kind: Kind,
    pub g: Mlp,
    pub h: Vec<Mlp>,
    pub gamma: f32,
    /// `h(s') = 0` at terminal transitions (false: the authors' unmasked form).
    pub done_mask: bool,
    pub input: InputNorm,
    pub obs_dim: usize,
    pub act_dim: usize,
}

/// What the network sizes and the initialisation are made of.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscShape {
    pub kind: Kind,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub designs: usize,
    pub reward_hidden: Vec<usize>,
    pub shaping_hidden: Vec<usize>,
    pub activation: Activation,
    pub gamma: f32,
    pub done_mask: bool,
}

impl Discriminator {
    /// Fresh networks (orthogonal initialisation with unit gains, zero biases), seeded.
    pub fn new(shape: &DiscShape, input: InputNorm, seed: u64) -> Self {
        let g_in = match shape.kind {
            Kind::Airl => shape.obs_dim,
            Kind::Gail => shape.obs_dim + shape.act_dim,
        };
        let init = Init { hidden_gain: 2f32.sqrt(), output_gain: 1.0 };
        let sizes = |hidden: &[usize]| [&[g_in][..], hidden, &[1]].concat();
        let g = Mlp::with_init(&sizes(&shape.reward_hidden), shape.activation, edirl_core::seed::derive(seed, 1), init);
        let h = match shape.kind {
            Kind::Airl => (0..shape.designs)
                .map(|k| {
                    let sizes = [&[shape.obs_dim][..], &shape.shaping_hidden, &[1]].concat();
                    Mlp::with_init(&sizes, shape.activation, edirl_core::seed::derive(seed, 100 + k as u64), init)
                })
                .collect(),
            Kind::Gail => Vec::new(),
        };
        Discriminator {
            kind: shape.kind,
            g,
            h,
            gamma: shape.gamma,
            done_mask: shape.done_mask,
            input,
            obs_dim: shape.obs_dim,
            act_dim: shape.act_dim,
        }
    }

    /// Parameters in the optimiser's layout: `g`, then `h_0, h_1, ...`.
    pub fn num_params(&self) -> usize {
        self.g.num_params() + self.h.iter().map(|h| h.num_params()).sum::<usize>()
    }

    /// Offsets of `h_k` in the flat layout.
    fn h_offset(&self, k: usize) -> usize {
        self.g.num_params() + self.h[..k].iter().map(|h| h.num_params()).sum::<usize>()
    }

    pub fn params_flat(&self) -> Vec<f32> {
        let mut p = self.g.params().to_vec();
        self.h.iter().for_each(|h| p.extend_from_slice(h.params()));
        p
    }

    pub fn set_params_flat(&mut self, p: &[f32]) {
        let ng = self.g.num_params();
        self.g.params_mut().copy_from_slice(&p[..ng]);
        let mut off = ng;
        for h in &mut self.h {
            let n = h.num_params();
            h.params_mut().copy_from_slice(&p[off..off + n]);
            off += n;
        }
    }

    /// Input rows of `g` for raw `obs` (and, for GAIL, `actions`).
    fn g_input(&self, obs: &[f32], actions: &[f32], n: usize) -> Vec<f32> {
        let x = self.input.apply(obs);
        match self.kind {
            Kind::Airl => x,
            Kind::Gail => {
                let (d, a) = (self.obs_dim, self.act_dim);
                let mut out = Vec::with_capacity(n * (d + a));
                for i in 0..n {
                    out.extend_from_slice(&x[i * d..(i + 1) * d]);
                    out.extend_from_slice(&actions[i * a..(i + 1) * a]);
                }
                out
            }
        }
    }

    /// `g(s)` for a batch of raw observations (AIRL's state-only reward; GAIL has none).
    pub fn reward_g(&self, obs: &[f32]) -> Vec<f32> {
        assert_eq!(self.kind, Kind::Airl, "GAIL has no state-only reward");
        let n = obs.len() / self.obs_dim;
        self.g.predict(&self.input.apply(obs), n)
    }

    /// AIRL's `f_k(s, s')` or GAIL's `d(s, a)`: the part of the logit the networks compute.
    pub fn f(&self, design: usize, obs: &[f32], next_obs: &[f32], actions: &[f32], terminal: &[bool]) -> Vec<f32> {
        let n = terminal.len();
        let g = self.g.predict(&self.g_input(obs, actions, n), n);
        match self.kind {
            Kind::Gail => g,
            Kind::Airl => {
                let h = &self.h[design];
                let hs = h.predict(&self.input.apply(obs), n);
                let hn = h.predict(&self.input.apply(next_obs), n);
                (0..n).map(|i| g[i] + self.gamma * self.mask(terminal[i]) * hn[i] - hs[i]).collect()
            }
        }
    }

    fn mask(&self, terminal: bool) -> f32 {
        if terminal && self.done_mask {
            0.0
        } else {
            1.0
        }
    }

    /// The logit `z` of every row of a batch.
    pub fn logits(&self, design: usize, b: &DiscBatch) -> Vec<f32> {
        let f = self.f(design, &b.obs, &b.next_obs, &b.actions, &b.terminal);
        match self.kind {
            Kind::Airl => f.iter().zip(&b.log_pi).map(|(f, lp)| f - lp).collect(),
            Kind::Gail => f,
        }
    }

    /// Loss, statistics and gradients (`grads`: the flat layout of [`Discriminator::params_flat`], overwritten)
    /// over one batch per design (`batches[k]` for design `k`; an empty batch contributes nothing and does not
    /// count in the mean). Designs are evaluated in parallel and summed in a fixed order (thread-count
    /// independent).
    pub fn loss_grads(&self, batches: &[DiscBatch], grads: &mut [f32]) -> DiscStats {
        assert_eq!(grads.len(), self.num_params());
        assert!(self.kind == Kind::Gail || batches.len() == self.h.len(), "one batch per design");
        let active = batches.iter().filter(|b| !b.is_empty()).count().max(1) as f32;
        let parts: Vec<Option<DesignPart>> = batches
            .par_iter()
            .enumerate()
            .map(|(k, b)| (!b.is_empty()).then(|| self.design_part(k, b, 1.0 / active)))
            .collect();
        grads.iter_mut().for_each(|g| *g = 0.0);
        let ng = self.g.num_params();
        let mut st = DiscStats::default();
        let (mut n_exp, mut n_gen) = (0.0f64, 0.0f64);
        let mut acc = 0.0f64;
        for (k, part) in parts.into_iter().enumerate() {
            let Some(p) = part else { continue };
            grads[..ng].iter_mut().zip(&p.g_grad).for_each(|(g, d)| *g += d);
            if let Some(hg) = &p.h_grad {
                let off = self.h_offset(k);
                grads[off..off + hg.len()].copy_from_slice(hg);
            }
            st.loss += p.loss / active as f64;
            acc += p.accuracy / active as f64;
            st.expert_d += p.expert_d_sum;
            st.generator_d += p.generator_d_sum;
            n_exp += p.n_expert as f64;
            n_gen += p.n_generator as f64;
        }
        st.accuracy = acc;
        st.expert_d /= n_exp.max(1.0);
        st.generator_d /= n_gen.max(1.0);
        st
    }

    /// One design's share of the loss, scaled by `weight` (1 / number of designs).
    fn design_part(&self, k: usize, b: &DiscBatch, weight: f32) -> DesignPart {
        let n = b.len();
        let (mut tape_g, mut tape_h) = (Tape::default(), Tape::default());
        let gx = self.g_input(&b.obs, &b.actions, n);
        let gout = self.g.forward(&gx, n, &mut tape_g).to_vec();
        let (hs, hn) = match self.kind {
            Kind::Airl => {
                let mut stacked = self.input.apply(&b.obs);
                stacked.extend(self.input.apply(&b.next_obs));
                let out = self.h[k].forward(&stacked, 2 * n, &mut tape_h);
                (out[..n].to_vec(), out[n..].to_vec())
            }
            Kind::Gail => (vec![0.0; n], vec![0.0; n]),
        };
        let mut dz = vec![0.0f32; n];
        let (mut loss, mut correct) = (0.0f64, 0usize);
        let (mut ed, mut gd, mut ne) = (0.0f64, 0.0f64, 0usize);
        for i in 0..n {
            let z = match self.kind {
                Kind::Airl => gout[i] + self.gamma * self.mask(b.terminal[i]) * hn[i] - hs[i] - b.log_pi[i],
                Kind::Gail => gout[i],
            };
            let (y, l) = if b.expert[i] { (1.0, softplus(-z)) } else { (0.0, softplus(z)) };
            loss += l as f64;
            let d = sigmoid(z);
            if b.expert[i] {
                ed += d as f64;
                ne += 1;
                correct += (z > 0.0) as usize;
            } else {
                gd += d as f64;
                correct += (z < 0.0) as usize;
            }
            dz[i] = (d - y) * weight / n as f32;
        }
        let mut g_grad = vec![0.0f32; self.g.num_params()];
        self.g.backward_into(&mut tape_g, &dz, &mut g_grad, None);
        let h_grad = match self.kind {
            Kind::Airl => {
                let mut dh = vec![0.0f32; 2 * n];
                for i in 0..n {
                    dh[i] = -dz[i];
                    dh[n + i] = self.gamma * self.mask(b.terminal[i]) * dz[i];
                }
                let mut hg = vec![0.0f32; self.h[k].num_params()];
                self.h[k].backward_into(&mut tape_h, &dh, &mut hg, None);
                Some(hg)
            }
            Kind::Gail => None,
        };
        DesignPart {
            loss: loss / n as f64,
            accuracy: correct as f64 / n as f64,
            expert_d_sum: ed,
            generator_d_sum: gd,
            n_expert: ne,
            n_generator: n - ne,
            g_grad,
            h_grad,
        }
    }
}

struct DesignPart {
    loss: f64,
    accuracy: f64,
    expert_d_sum: f64,
    generator_d_sum: f64,
    n_expert: usize,
    n_generator: usize,
    g_grad: Vec<f32>,
    h_grad: Option<Vec<f32>>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn shape(kind: Kind, designs: usize) -> DiscShape {
        DiscShape {
            kind,
            obs_dim: 3,
            act_dim: 2,
            designs,
            reward_hidden: vec![5],
            shaping_hidden: vec![4],
            activation: Activation::Tanh,
            gamma: 0.9,
            done_mask: true,
        }
    }

    fn batch(n: usize, seed: u64) -> DiscBatch {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut v = |k: usize| (0..k).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<_>>();
        DiscBatch {
            obs: v(n * 3),
            next_obs: v(n * 3),
            actions: v(n * 2),
            log_pi: v(n),
            terminal: (0..n).map(|i| i % 3 == 0).collect(),
            expert: (0..n).map(|i| i % 2 == 0).collect(),
        }
    }

    /// The logit of a one-layer-free (linear) network by hand: g(s) = w·s + b etc.
    #[test]
    fn airl_logit_and_loss_by_hand() {
        let sh = DiscShape { reward_hidden: vec![], shaping_hidden: vec![], ..shape(Kind::Airl, 1) };
        let mut d = Discriminator::new(&sh, InputNorm::identity(3), 0);
        d.g.set_params(&[1.0, 0.0, 0.0, 0.5]).unwrap(); // g(s) = s0 + 0.5
        d.h[0].set_params(&[0.0, 2.0, 0.0, 0.0]).unwrap(); // h(s) = 2 s1
        let b = DiscBatch {
            obs: vec![1.0, 1.0, 0.0, 0.0, 0.5, 0.0],
            next_obs: vec![0.0, 2.0, 0.0, 0.0, 1.0, 0.0],
            actions: vec![0.0; 4],
            terminal: vec![false, true],
            log_pi: vec![-1.0, 0.5],
            expert: vec![true, false],
        };
        // Row 0: f = 1.5 + 0.9 * 4 - 2 = 3.1, z = 4.1. Row 1 (terminal, masked): f = 0.5 - 1 = -0.5, z = -1.
        let z = d.logits(0, &b);
        assert!((z[0] - 4.1).abs() < 1e-6 && (z[1] + 1.0).abs() < 1e-6, "{z:?}");
        let mut grads = vec![0.0; d.num_params()];
        let st = d.loss_grads(std::slice::from_ref(&b), &mut grads);
        let want = 0.5 * (softplus(-4.1) + softplus(-1.0)) as f64;
        assert!((st.loss - want).abs() < 1e-6, "{} vs {want}", st.loss);
        assert_eq!(st.accuracy, 1.0);
        assert!((st.expert_d - sigmoid(4.1) as f64).abs() < 1e-6);
        assert!((st.generator_d - sigmoid(-1.0) as f64).abs() < 1e-6);
        // dL/db_g = mean(σ(z) - y) = ((σ(4.1) - 1) + σ(-1)) / 2.
        let want_db = ((sigmoid(4.1) - 1.0) + sigmoid(-1.0)) / 2.0;
        assert!((grads[3] - want_db).abs() < 1e-6);
        // Unmasked: row 1 becomes f = 0.5 + 0.9 * 2 - 1 = 1.3.
        d.done_mask = false;
        assert!((d.logits(0, &b)[1] - 0.8).abs() < 1e-6);
    }

    fn check_gradients(kind: Kind, designs: usize) {
        let d = Discriminator::new(&shape(kind, designs), InputNorm::fit(&batch(20, 9).obs, 3), 4);
        let batches: Vec<DiscBatch> = (0..designs.max(1)).map(|k| batch(6 + 2 * k, k as u64)).collect();
        let mut grads = vec![0.0; d.num_params()];
        d.loss_grads(&batches, &mut grads);
        let p0 = d.params_flat();
        let eps = 1e-3f32;
        let mut worst = 0.0f32;
        for j in 0..p0.len() {
            let mut dd = d.clone();
            let mut p = p0.clone();
            p[j] += eps;
            dd.set_params_flat(&p);
            let mut scratch = vec![0.0; d.num_params()];
            let lp = dd.loss_grads(&batches, &mut scratch).loss;
            p[j] -= 2.0 * eps;
            dd.set_params_flat(&p);
            let lm = dd.loss_grads(&batches, &mut scratch).loss;
            let fd = ((lp - lm) / (2.0 * eps as f64)) as f32;
            worst = worst.max((fd - grads[j]).abs() / (1e-3 + fd.abs().max(grads[j].abs())));
        }
        assert!(worst < 2e-2, "{kind:?} x {designs}: worst relative gradient error {worst}");
    }

    #[test]
    fn airl_gradients_match_finite_differences() {
        check_gradients(Kind::Airl, 1);
        check_gradients(Kind::Airl, 3);
    }

    #[test]
    fn gail_gradients_match_finite_differences() {
        check_gradients(Kind::Gail, 1);
    }

    /// Each design weighs the same in AIRL-ME's loss, whatever its number of rows.
    #[test]
    fn designs_weigh_equally() {
        let d = Discriminator::new(&shape(Kind::Airl, 2), InputNorm::identity(3), 1);
        let (a, b) = (batch(4, 1), batch(40, 2));
        let mut g = vec![0.0; d.num_params()];
        let la = d.loss_grads(&[a.clone(), DiscBatch::default()], &mut g).loss;
        let lb = d.loss_grads(&[DiscBatch::default(), b.clone()], &mut g).loss;
        let both = d.loss_grads(&[a, b], &mut g).loss;
        assert!((both - 0.5 * (la + lb)).abs() < 1e-9, "{both} vs {la} {lb}");
    }

    #[test]
    fn softplus_is_stable() {
        assert_eq!(softplus(1000.0), 1000.0);
        assert!(softplus(-1000.0) >= 0.0 && softplus(-1000.0) < 1e-30);
        assert!((softplus(0.0) - 2f32.ln()).abs() < 1e-7);
    }
}
