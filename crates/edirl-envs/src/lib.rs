//! The environments of the paper "Environment Design for Inverse Reinforcement Learning" (ICML 2024).
//!
//! * [`maze`]: the discrete maze of Section 6.1: a grid of free, wall, obstacle, goal and lava cells with five
//!   absolute moves, the two layouts used in the paper, a text/JSON grid format, and random obstacle mazes
//!   (domain randomisation and "non-blocking" candidates for environment design).
//! * [`random_mdp`]: the random-MDP experiment of the appendix: a Dirichlet/Beta generator, row perturbations
//!   at a target L1 distance, the structured demo set and the test set.
//!
//! Everything random takes an explicit RNG (the project uses `ChaCha8Rng` seeded explicitly), so results are
//! reproducible from a seed.

#![warn(missing_docs)]

pub mod maze;
pub mod random_mdp;

pub use maze::{
    load_maze, to_candidate_set, Cell, MazeError, MazeFile, MazeLayout, Move, ACTIONS, EAST, NORTH, N_ACTIONS, SOUTH,
    STAY, WEST,
};
pub use random_mdp::{dirichlet, l1_distance, perturb_row, perturb_row_in, RandomMdp, RhoBand, RowPerturbation};
