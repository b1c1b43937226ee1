//! The discrete maze experiment (paper Section 6.1, Figures 1, 2 and 6).
//!
//! The environment set is every maze obtained from a base layout by adding, removing or moving grey obstacles on
//! free cells (never on goals, lava or the start). Environment design searches it two ways and always scores the
//! mazes it proposes by their *exact* Bayesian regret:
//!
//! * **Structured (extended value iteration).** An obstacle in one cell changes its neighbours' transitions, so
//!   per-cell choices are not independent. We use the authors' formulation: the choice at a cell is the obstacle
//!   state of the cells next to it (which of its up to four blockable neighbours block its moves), plus, for a
//!   free cell, "this cell is an obstacle" (absorbing). Extended VI picks one choice per cell; the choices are
//!   turned back into consistent mazes three ways (cells that chose to be obstacles; cells any neighbour chose to
//!   treat as blocked; cells most of their neighbours treat as blocked), and each maze is scored exactly.
//!   Extended VI's choice is polished first ([`edirl_design::polish`], on by default; `polish` in the settings).
//! * **Candidates.** Random obstacle mazes at several densities, drawn afresh each round, with the start's four
//!   neighbours kept free ([`MazeLayout::random_start_protected`]).
//!
//! `both` (the default) scores the union. The designer never reads the goal cells or the true reward: it knows
//! the layout's geometry, which cells may hold obstacles (free cells; goal and lava squares "cannot be moved",
//! as the paper puts it, and cannot be covered) and the start, and protects only the start's neighbours. Mazes
//! in which no goal is reachable are not filtered out; the objective avoids useless mazes by itself (a maze that
//! walls the start in has regret near zero). Domain randomisation puts an obstacle on each free cell with
//! probability 0.3 and may wall the start off, as in the paper. The held-out test mazes, the metrics and the
//! simulated expert do use the goals.
//!
//! Maze ids: `base`, or `obstacles=12,13,40` (the full sorted obstacle set when it differs from the base's).

mod chooser;
mod config;
mod metrics;
mod run;
mod structure;

pub use chooser::MazeChooser;
pub use config::{DesignMode, MazeConfig};
pub use metrics::{recovery, test_loss, test_mazes, Recovery};
pub use run::{aggregate, mean_se, run_method, Aggregate, MazeRound, MethodRun};
pub use structure::{maze_id, maze_structure, parse_maze_id, MazeStructure};

pub use edirl_birl::BetaInference;
use edirl_birl::{seed, Belief, BirlConfig, BoltzmannExpert, PosteriorSummary, Progress, Trajectory};
use edirl_design::{
    extended_value_iteration, run_loop_with, score_candidates, score_information, Choice, Chooser, EnvironmentChooser,
    EviOptions, InfoCriterion, InfoOptions, LoopConfig, PolishOptions, RoundRecord, SimulatedExpert,
};
use edirl_envs::maze::{Cell, MazeLayout, EAST, NORTH, N_ACTIONS, SOUTH, WEST};
use edirl_envset::{EnvId, StateChoice, StructuredSet};
use edirl_mdp::{point_mass, solve, value_at_init, EvalMethod, Policy, Transitions, ViOptions};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::sync::Arc;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_reject_bad_cells() {
        let base = MazeLayout::original();
        let free = base.free_cells();
        let m = base.with_obstacles(&[free[3], free[10]]);
        let id = maze_id(&base, &m);
        assert_eq!(parse_maze_id(&base, &id).unwrap(), m);
        assert_eq!(maze_id(&base, &base).0, "base");
        assert!(parse_maze_id(&base, &EnvId("obstacles=0".into())).is_err(), "a wall cell");
        assert!(parse_maze_id(&base, &EnvId(format!("obstacles={}", base.start_state()))).is_err());
        assert!(parse_maze_id(&base, &EnvId("obstacles=x".into())).is_err());
        assert!(parse_maze_id(&base, &EnvId("mystery".into())).is_err());
    }

    #[test]
    fn structure_base_choice_is_the_base_maze() {
        let base = MazeLayout::original();
        let st = maze_structure(&base, 0.0);
        let t = st.set.compose(&st.set.base()).unwrap();
        assert_eq!(t, base.transitions(0.0));
        // Every choice vector maps back to mazes that keep start, goals and lava.
        let mut rng = seed::rng(1, 0);
        for _ in 0..20 {
            let c = st.set.random(&mut rng);
            for m in st.to_mazes(&base, &c) {
                assert_eq!(m.start, base.start);
                assert_eq!(m.cells_of(Cell::Goal), base.cells_of(Cell::Goal));
                assert_eq!(m.cells_of(Cell::Lava), base.cells_of(Cell::Lava));
            }
        }
    }

    /// A proposal: the maze, its regret and the scored pool.
    type Proposal = (EnvId, Option<f64>, Vec<(EnvId, f64)>);

    /// The designer's proposals over three rounds for `base`.
    fn ed_proposals(base: &MazeLayout, cfg: &MazeConfig, b: &Belief) -> Vec<Proposal> {
        let mut ch = MazeChooser::new(base.clone(), Chooser::Ed, cfg.clone());
        let init = point_mass(81, base.start_state());
        let mut rng = seed::rng(3, 1);
        (0..3)
            .map(|round| {
                let c = ch.choose(round + 1, b, 0.9, &init, &mut rng).unwrap();
                (c.env, c.regret, ch.last_scores.clone())
            })
            .collect()
    }

    #[test]
    fn ed_does_not_read_the_goals() {
        // The same layout with its goals relabelled as lava has the same transitions and the same cells open to
        // obstacles, so a designer that never reads the goals proposes exactly the same mazes. (The former
        // filter on goal reachability failed this: with no goal left it had no maze to propose.)
        let base = MazeLayout::original();
        let no_goals = MazeLayout::parse(&base.to_text().replace('G', "L")).unwrap();
        assert!(!no_goals.reachable_goal());
        let cfg =
            MazeConfig { candidates: 30, polish: PolishOptions { max_passes: 2, max_evals: 8 }, ..Default::default() };
        let mut rng = seed::rng(3, 0);
        let samples = (0..20).map(|_| (0..81).map(|_| rand::Rng::random::<f64>(&mut rng)).collect()).collect();
        let b = Belief::new(samples).unwrap();
        let with = ed_proposals(&base, &cfg, &b);
        assert_eq!(with, ed_proposals(&no_goals, &cfg, &b));
        // The objective alone keeps the designer away from useless mazes: a maze that walls the start in has no
        // regret, the chosen ones have the highest in their pools.
        let walled_in = base.with_obstacles(&[11, 19]).transitions(0.0);
        let init = point_mass(81, base.start_state());
        let r0 =
            edirl_design::bayesian_regret(&walled_in, &b, 0.9, &init, edirl_design::RegretOptions::default()).regret;
        assert!(r0.abs() < 1e-5, "{r0}");
        for (env, regret, pool) in &with {
            assert!(regret.unwrap() > 0.1, "{env}: {regret:?}");
            assert!(pool.len() > 10);
            assert!(pool.iter().all(|(_, r)| *r <= regret.unwrap()));
        }
    }

    #[test]
    fn dr_may_block_but_keeps_protected_cells() {
        let base = MazeLayout::original();
        let cfg = MazeConfig::default();
        let mut ch = MazeChooser::new(base.clone(), Chooser::Dr, cfg);
        let mut rng = seed::rng(4, 0);
        let b = Belief::point(vec![0.5; 81]);
        let init = point_mass(81, base.start_state());
        for _ in 0..10 {
            let c = ch.choose(1, &b, 0.9, &init, &mut rng).unwrap();
            let m = parse_maze_id(&base, &c.env).unwrap();
            assert_eq!(m.cells_of(Cell::Goal), base.cells_of(Cell::Goal));
            assert_eq!(m.start, base.start);
        }
    }
}
