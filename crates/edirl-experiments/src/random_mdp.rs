//! The random-MDP experiment (being written).
