//! Learning foundations for the continuous-control side of edirl: small CPU MLPs with explicit backward passes
//! ([`nn`]), an environment trait whose members are parametrised by a serialisable *design* ([`env`](mod@env)),
//! and PPO for continuous actions ([`ppo`]).
//!
//! Problem and solver are separate: an environment ([`env::Env`]) knows nothing about learning, and
//! [`ppo::train`] only needs a factory producing environments plus a [`ppo::PpoConfig`].

pub mod env;
pub mod nn;
pub mod ppo;
pub mod rollout;
pub mod trajectory;

pub use env::{ActionSpace, Env, PointReach, PointReachDesign, SlotSnapshot, Step, VecEnv, VecEnvSnapshot};
pub use nn::{Activation, Adam, Mlp, NnError, Tape};
pub use ppo::{
    curve_csv, per_env_minibatches, standardise_per_env, train, train_from, write_curve_csv, Checkpoint, CurvePoint,
    GaussianPolicy, PpoConfig, PpoError, RunningMeanStd, TrainOutput, Trainer, UpdateInfo, CHECKPOINT_VERSION,
};
pub use rollout::{EnvReward, RewardFn, Rollout};
pub use trajectory::Trajectory;
