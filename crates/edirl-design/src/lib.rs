//! Environment design by maximin Bayesian regret (paper Section 4) and the ED-BIRL loop (Algorithm 1).
//!
//! * [`regret`]: `BR_P(T, pi)` and `min_pi BR_P(T, pi)` for an empirical belief.
//! * [`extended_vi`]: extended value iteration over state-individual transition choices (appendix algorithm),
//!   with convergence and cycle detection and exact re-scoring of the environments it visited.
//! * [`polish`]: local search over single-state changes by exact regret, run on extended VI's result.
//! * [`scoring`]: scoring every candidate (or a sampled subset) of an arbitrary set, in parallel.
//! * [`exhaustive`]: brute force over tiny structured sets (a yardstick for extended VI).
//! * [`edbirl`]: the learner-expert loop with pluggable environment choosers and experts.
//! * [`limits`]: the valid range of every numeric setting, and the config types' `validate()`.

pub mod edbirl;
pub mod exhaustive;
pub mod extended_vi;
pub mod information;
pub mod limits;
pub mod polish;
pub mod regret;
pub mod scoring;

pub use edbirl::{
    run_loop, run_loop_with, Choice, Chooser, EnvironmentChooser, Expert, LoopConfig, RoundRecord, SetChooser,
    SimulatedExpert,
};
pub use extended_vi::{extended_value_iteration, EviOptions, EviResult};
pub use information::{expected_information_gain, score_information, InfoCriterion, InfoOptions};
pub use polish::{PolishOptions, PolishResult};
pub use regret::{bayesian_regret, bayesian_regret_of_policy, RegretOptions};
pub use scoring::{score_candidates, Scored};
