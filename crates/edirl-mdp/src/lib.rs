//! Finite Markov decision processes with state-only rewards, as used throughout the paper
//! "Environment Design for Inverse Reinforcement Learning" (Kleine Buening, Villin, Dimitrakakis, 2024).
//!
//! * [`Transitions`]: the transition function `T(s' | s, a)`, stored sparse (CSR rows) when most entries are
//!   zero (mazes: one successor per state-action) and dense otherwise, behind one interface.
//! * [`Mdp`]: transitions, a state-only reward, a discount and an initial state distribution.
//! * [`solve`](mod@solve): value iteration (Gauss-Seidel, or Jacobi with span-bound stopping; warm-startable), policy
//!   iteration with low-rank updates for sequences of nearby rewards, Q-values, greedy and Boltzmann policies,
//!   exact policy evaluation.
//! * [`io`]: the JSON file format (see `docs/formats.md`).
//!
//! Rewards are kept apart from the dynamics in the solvers because inverse RL evaluates many rewards on the
//! same transition function.

pub mod error;
pub mod io;
pub mod mdp;
pub mod solve;
pub mod transitions;

pub use error::MdpError;
pub use mdp::{point_mass, Mdp};
pub use solve::{
    boltzmann_policy, greedy_policy, log_boltzmann_policy, policy_evaluation, q_values, solve, value_at_init,
    value_iteration, value_iteration_counted, value_iteration_within, EvalMethod, InversePool, Policy, PolicySolver,
    SingleSuccessorStart, Solution, Stopping, ViOptions, ViStats,
};
pub use transitions::{Row, Transitions, PROB_TOLERANCE};
