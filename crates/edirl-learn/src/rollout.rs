//! What a policy-gradient learner collects in one update, and the hook through which a learned reward replaces the
//! environment's (the seam adversarial IRL plugs into, after imitation's `AdversarialTrainer`).

/// The transitions of one rollout of `n_envs` copies for `n_steps` steps each, env-major: transition
/// `i = e * n_steps + t` is copy `e`'s step `t`. Observations are **raw** (as the environment returned them, not
/// normalised), so a learned reward sees the same inputs during training, design and evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    pub n_envs: usize,
    pub n_steps: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// `s_t`, `[len, obs_dim]`.
    pub obs: Vec<f32>,
    /// The state reached, `s_{t+1}`, `[len, obs_dim]`: at an episode's end the final observation of that episode,
    /// not the first of the next one.
    pub next_obs: Vec<f32>,
    /// The sampled actions, unclipped (the environment received them clipped to the action box), `[len, act_dim]`.
    pub actions: Vec<f32>,
    /// `log pi(a_t | s_t)` under the policy that sampled them.
    pub log_probs: Vec<f32>,
    /// The environment's rewards.
    pub rewards: Vec<f64>,
    /// The episode ended in a terminal state (no bootstrap; a shaping potential of the next state is 0 there).
    pub terminated: Vec<bool>,
    /// The episode was cut by a time limit (not terminal).
    pub truncated: Vec<bool>,
    // PPO's own view: normalised observations, values and bootstrap values at sampling time.
    pub(crate) norm_obs: Vec<f32>,
    pub(crate) values: Vec<f32>,
    pub(crate) next_values: Vec<f32>,
    /// True returns of the episodes that finished during the rollout.
    pub(crate) finished: Vec<f64>,
    pub(crate) rollout_seconds: f64,
}

impl Rollout {
    /// Number of transitions (`n_envs * n_steps`).
    pub fn len(&self) -> usize {
        self.n_envs * self.n_steps
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Transition `i` ended its episode (terminated or truncated).
    pub fn ended(&self, i: usize) -> bool {
        self.terminated[i] || self.truncated[i]
    }
    /// Observation row `i`.
    pub fn obs_row(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }
    /// Next-observation row `i`.
    pub fn next_obs_row(&self, i: usize) -> &[f32] {
        &self.next_obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }
    /// Action row `i`.
    pub fn action_row(&self, i: usize) -> &[f32] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }
    /// Returns of the episodes that finished during this rollout (true, environment returns).
    pub fn finished_returns(&self) -> &[f64] {
        &self.finished
    }
}

/// A reward that replaces the environment's in the advantages of a policy update (a learned reward, for IRL and
/// for scoring a learned reward by training a fresh policy on it).
pub trait RewardFn {
    /// Writes one reward per transition of `rollout` into `out` (env-major, like the rollout). `&mut self`
    /// because some rewards keep running statistics (online normalisation).
    fn relabel(&mut self, rollout: &Rollout, out: &mut [f32]);
}

/// The environment's own rewards (the identity relabelling), for symmetry in generic code.
#[derive(Debug, Clone, Copy, Default)]
pub struct EnvReward;

impl RewardFn for EnvReward {
    fn relabel(&mut self, rollout: &Rollout, out: &mut [f32]) {
        out.iter_mut().zip(&rollout.rewards).for_each(|(o, &r)| *o = r as f32);
    }
}
