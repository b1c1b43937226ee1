//! The paper's tabular experiments (Section 6.1 and appendix D).
//!
//! * [`maze`]: the discrete lava/goal maze (Figures 1, 2, 6).
//! * [`random_mdp`]: robustness on random MDPs (Figure 4).

pub mod maze;
pub mod random_mdp;
