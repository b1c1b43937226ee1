//! The output of AIRL: a state-only learned reward, the mean of the last snapshots of `g` (paper App. D: "the
//! average of the last 10 rounds"), and its use as the reward of a fresh policy optimisation.

use std::path::Path;

use edirl_learn::{Mlp, RewardFn, Rollout, RunningMeanStd};
use serde::{Deserialize, Serialize};

use crate::airl::AirlConfig;
use crate::discriminator::InputNorm;

/// A learned state-only reward `R(s) = mean_j g_j(T(s))` over snapshots `g_j` and one fixed input transform `T`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedReward {
    /// The task and designs it was learned from, and the method (for the record).
    pub task: String,
    pub designs: Vec<String>,
    pub method: String,
    pub input: InputNorm,
    pub snapshots: Vec<Mlp>,
    /// The settings it was trained with (the discriminator's γ_D, reward mode, iterations, the generators' PPO,
    /// ...), for the record; absent in files written before it was kept, and in rewards made by hand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub config: Option<AirlConfig>,
}

impl LearnedReward {
    pub fn obs_dim(&self) -> usize {
        self.input.dim()
    }

    /// `R(s)` for a batch of raw observations `[n, obs_dim]`.
    pub fn eval(&self, obs: &[f32]) -> Vec<f32> {
        let n = obs.len() / self.obs_dim();
        let x = self.input.apply(obs);
        let mut out = vec![0.0f32; n];
        for g in &self.snapshots {
            out.iter_mut().zip(g.predict(&x, n)).for_each(|(o, v)| *o += v);
        }
        let k = self.snapshots.len().max(1) as f32;
        out.iter_mut().for_each(|o| *o /= k);
        out
    }

    /// Checks the snapshots against the input transform.
    pub fn validate(&self) -> Result<(), String> {
        if self.snapshots.is_empty() {
            return Err("snapshots: empty".into());
        }
        if self.input.mean.len() != self.input.inv_std.len() {
            return Err("input: mean and inv_std differ in length".into());
        }
        for (j, g) in self.snapshots.iter().enumerate() {
            if g.input_size() != self.obs_dim() || g.output_size() != 1 {
                return Err(format!(
                    "snapshots[{j}]: a network {:?} does not map {} observations to one reward",
                    g.sizes(),
                    self.obs_dim()
                ));
            }
        }
        Ok(())
    }

    pub fn save_json(&self, path: &Path) -> Result<(), String> {
        let bytes = serde_json::to_vec(self).map_err(|e| e.to_string())?;
        edirl_core::files::write_atomic(path, &bytes).map_err(|e| e.to_string())
    }

    pub fn load_json(path: &Path) -> Result<Self, String> {
        let r: LearnedReward = edirl_core::files::read_json(path).map_err(|e| e.to_string())?;
        r.validate().map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(r)
    }
}

/// How a learned reward is handed to a policy optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardScale {
    /// `R(s_t)` as it is.
    Raw,
    /// Each snapshot standardised online by running statistics of its own outputs (never reset), then averaged:
    /// the authors' use, which makes the reward's scale (which acts like a learning rate) comparable across
    /// estimates.
    #[default]
    Online,
}

/// A [`LearnedReward`] as a [`RewardFn`]: transition `t` gets `R(s_t)`.
#[derive(Debug, Clone)]
pub struct LearnedRewardFn {
    pub reward: LearnedReward,
    pub scale: RewardScale,
    stats: Vec<RunningMeanStd>,
}

impl LearnedRewardFn {
    pub fn new(reward: LearnedReward, scale: RewardScale) -> Self {
        let stats = vec![RunningMeanStd::new(1); reward.snapshots.len()];
        LearnedRewardFn { reward, scale, stats }
    }
}

impl RewardFn for LearnedRewardFn {
    fn relabel(&mut self, rollout: &Rollout, out: &mut [f32]) {
        match self.scale {
            RewardScale::Raw => out.copy_from_slice(&self.reward.eval(&rollout.obs)),
            RewardScale::Online => {
                let n = rollout.len();
                let x = self.reward.input.apply(&rollout.obs);
                out.iter_mut().for_each(|o| *o = 0.0);
                let k = self.reward.snapshots.len() as f32;
                for (g, st) in self.reward.snapshots.iter().zip(&mut self.stats) {
                    let v = g.predict(&x, n);
                    st.update(&v);
                    let (m, inv) = (st.mean[0] as f32, 1.0 / ((st.var[0] + 1e-4).sqrt() as f32));
                    out.iter_mut().zip(&v).for_each(|(o, &v)| *o += (v - m) * inv / k);
                }
            }
        }
    }
}
