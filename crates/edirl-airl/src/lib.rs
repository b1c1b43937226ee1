//! Adversarial inverse reinforcement learning for continuous control, the reward learner of ED-AIRL (paper §5.2,
//! Algorithm 4, Appendix D):
//!
//! - [`discriminator`]: state-only AIRL's `f = g(s) + γ h(s') − h(s)` and GAIL's `d(s, a)`, the logistic loss
//!   and its closed-form gradients;
//! - [`airl`]: AIRL-ME, one shared `g`, one shaping `h_k` and one PPO generator per design (AIRL = one design;
//!   GAIL = the unshaped discriminator), with replay, snapshots and exact checkpoints;
//! - [`reward`]: the learned reward (the mean of the last snapshots of `g`) and its use as a policy's reward;
//! - [`units`]: the expensive steps (experts, AIRL runs, policy optimisations, evaluations) as units of work;
//! - [`rime`]: RIME+WSD (Chae et al. 2022), the robust-imitation baseline: one shared policy imitating the
//!   experts of several designs with weight-shared discriminators and a min-over-experts reward;
//! - [`ed`]: ED-AIRL's learner and designer on the Algorithm-1 engine that ED-BIRL uses.

pub mod airl;
pub mod bc;
pub mod discriminator;
pub mod ed;
pub mod evaluate;
pub mod experiment;
pub mod reward;
pub mod rime;
pub mod units;

pub use airl::{stats_csv, AirlCheckpoint, AirlConfig, AirlMe, ExpertData, InputMode, IterStats, RewardMode};
pub use bc::{behavioural_cloning, BcConfig, BcOutput};
pub use discriminator::{DiscBatch, DiscStats, Discriminator, InputNorm, Kind};
pub use ed::{PolicyMin, VStar, WarmStart};
pub use reward::{LearnedReward, LearnedRewardFn, RewardScale};
pub use rime::{rime_csv, Rime, RimeCheckpoint, RimeConfig, RimeStats, SharedBox, WsdDiscriminator};
