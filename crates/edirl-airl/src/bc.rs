//! Behavioural cloning, the imitation baseline of Table 1: the Gaussian policy's mean regressed on the
//! demonstrations' (observation, action) pairs by mean squared error, the log-std set to the log of the residual
//! standard deviation per action dimension, and an observation normaliser fixed from the demonstrations. Defaults
//! after imitation's tuned `bc_seals_*` settings (32x32 network, Adam 7.2e-4, batch 64, 20 epochs).

use edirl_learn::nn::Init;
use edirl_learn::{ActionSpace, Activation, Adam, GaussianPolicy, Mlp, RunningMeanStd, Tape};
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::airl::ExpertData;

/// Behavioural-cloning settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BcConfig {
    pub hidden: Vec<usize>,
    pub activation: Activation,
    pub learning_rate: f32,
    pub batch_size: usize,
    pub epochs: usize,
    /// Standardise observations with the demonstrations' statistics (saved with the policy).
    pub normalize_obs: bool,
}

impl Default for BcConfig {
    fn default() -> Self {
        BcConfig {
            hidden: vec![32, 32],
            activation: Activation::Tanh,
            learning_rate: 7.2e-4,
            batch_size: 64,
            epochs: 20,
            normalize_obs: true,
        }
    }
}

impl BcConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.hidden.iter().any(|&h| h == 0 || h > 65_536) || self.hidden.len() > 64 {
            return Err(format!("hidden is {:?}; every layer size must be in 1..=65536", self.hidden));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(format!("learning_rate is {}; it must be finite and > 0", self.learning_rate));
        }
        if self.batch_size == 0 || self.batch_size > 1 << 20 {
            return Err(format!("batch_size is {}; it must be in 1..=1048576", self.batch_size));
        }
        if self.epochs == 0 || self.epochs > 100_000 {
            return Err(format!("epochs is {}; it must be in 1..=100000", self.epochs));
        }
        Ok(())
    }
}

/// What [`behavioural_cloning`] returns: the policy and the mean squared error after each epoch.
#[derive(Debug, Clone)]
pub struct BcOutput {
    pub policy: GaussianPolicy,
    pub epoch_mse: Vec<f64>,
}

/// Fits a [`GaussianPolicy`] to `data` (all designs' transitions pooled) for an environment with `action_space`.
pub fn behavioural_cloning(
    data: &[&ExpertData],
    action_space: &ActionSpace,
    cfg: &BcConfig,
    seed: u64,
) -> Result<BcOutput, String> {
    cfg.validate()?;
    let first = data.first().ok_or("behavioural cloning needs demonstrations")?;
    let (od, ad) = (first.obs_dim, first.act_dim);
    if ad != action_space.dim() || data.iter().any(|d| (d.obs_dim, d.act_dim) != (od, ad)) {
        return Err("demonstrations and the action space disagree on sizes".into());
    }
    let obs: Vec<f32> = data.iter().flat_map(|d| d.obs.iter().copied()).collect();
    let acts: Vec<f32> = data.iter().flat_map(|d| d.actions.iter().copied()).collect();
    let n = obs.len() / od;
    let obs_norm = cfg.normalize_obs.then(|| {
        let mut r = RunningMeanStd::new(od);
        r.update(&obs);
        r
    });
    let clip_obs = 10.0;
    let x = match &obs_norm {
        Some(r) => r.normalize(&obs, clip_obs),
        None => obs.clone(),
    };
    let sizes = [&[od][..], &cfg.hidden, &[ad]].concat();
    let init = Init { output_gain: 0.01, ..Init::default() };
    let mut mean = Mlp::with_init(&sizes, cfg.activation, edirl_core::seed::derive(seed, 0xBC), init);
    let mut adam = Adam::new(mean.num_params(), cfg.learning_rate);
    let mut rng = edirl_core::seed::rng(seed, 0xBC5);
    let mut order: Vec<usize> = (0..n).collect();
    let (mut tape, mut grads) = (Tape::default(), vec![0.0f32; mean.num_params()]);
    let mut epoch_mse = Vec::with_capacity(cfg.epochs);
    for _ in 0..cfg.epochs {
        order.shuffle(&mut rng);
        let mut sse = 0.0f64;
        for chunk in order.chunks(cfg.batch_size) {
            let b = chunk.len();
            let mut xb = Vec::with_capacity(b * od);
            let mut yb = Vec::with_capacity(b * ad);
            for &i in chunk {
                xb.extend_from_slice(&x[i * od..(i + 1) * od]);
                yb.extend_from_slice(&acts[i * ad..(i + 1) * ad]);
            }
            let out = mean.forward(&xb, b, &mut tape);
            // L = mean over rows of |mu - a|^2 (summed over action dimensions): dL/dmu = 2 (mu - a) / b.
            let g: Vec<f32> = out.iter().zip(&yb).map(|(m, a)| 2.0 * (m - a) / b as f32).collect();
            sse += out.iter().zip(&yb).map(|(m, a)| ((m - a) as f64).powi(2)).sum::<f64>();
            mean.backward_into(&mut tape, &g, &mut grads, None);
            let mut p = mean.params().to_vec();
            adam.step(&mut p, &mut grads);
            mean.params_mut().copy_from_slice(&p);
        }
        epoch_mse.push(sse / n as f64);
    }
    // log-std from the residuals of the final fit, per action dimension.
    let mu = mean.predict(&x, n);
    let log_std: Vec<f32> = (0..ad)
        .map(|j| {
            let var = (0..n).map(|i| ((mu[i * ad + j] - acts[i * ad + j]) as f64).powi(2)).sum::<f64>() / n as f64;
            (0.5 * var.max(1e-8).ln()) as f32
        })
        .collect();
    let policy = GaussianPolicy { mean, log_std, obs_norm, clip_obs, action_space: action_space.clone() };
    Ok(BcOutput { policy, epoch_mse })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear expert a = clip(W s) is recovered: the mean squared error falls far below the actions' variance
    /// and the fitted policy's actions are close on fresh states.
    #[test]
    fn clones_a_linear_expert() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let expert = |s: &[f32]| vec![0.5 * s[0] - 0.3 * s[1], 0.2 * s[2]];
        let n = 2000;
        let mut d =
            ExpertData { obs: vec![], next_obs: vec![], actions: vec![], terminal: vec![], obs_dim: 3, act_dim: 2 };
        for _ in 0..n {
            let s: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
            d.actions.extend(expert(&s));
            d.obs.extend_from_slice(&s);
            d.next_obs.extend_from_slice(&s);
            d.terminal.push(false);
        }
        let space = ActionSpace::Box { low: vec![-1.0; 2], high: vec![1.0; 2] };
        let out = behavioural_cloning(&[&d], &space, &BcConfig::default(), 1).unwrap();
        let var: f64 = d.actions.iter().map(|&a| (a as f64).powi(2)).sum::<f64>() / n as f64;
        let last = *out.epoch_mse.last().unwrap();
        assert!(last < 0.02 * var, "mse {last} vs action variance {var}");
        assert!(out.epoch_mse[0] > last, "training did not reduce the error");
        let test = [0.3f32, -0.6, 0.9];
        let a = out.policy.act::<rand_chacha::ChaCha8Rng>(&test, None);
        let want = expert(&test);
        assert!((a[0] - want[0]).abs() < 0.05 && (a[1] - want[1]).abs() < 0.05, "{a:?} vs {want:?}");
        assert!(out.policy.log_std.iter().all(|&l| l < -2.0), "residual std should be small: {:?}", out.policy.log_std);
    }

    #[test]
    fn refuses_bad_settings() {
        let c = BcConfig::default;
        assert!(BcConfig { hidden: vec![0], ..c() }.validate().unwrap_err().starts_with("hidden"));
        assert!(BcConfig { epochs: 0, ..c() }.validate().unwrap_err().starts_with("epochs"));
        assert!(BcConfig { batch_size: 0, ..c() }.validate().unwrap_err().starts_with("batch_size"));
        assert!(BcConfig { learning_rate: f32::NAN, ..c() }.validate().unwrap_err().starts_with("learning_rate"));
    }
}
