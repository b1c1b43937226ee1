//! What a posterior recovers of the true reward (goals, lava) and its loss on held-out test mazes.

use super::*;

/// What a round's posterior recovers of the true reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recovery {
    /// Goal cells whose scaled posterior mean is at least the goal threshold.
    pub goals_recovered: usize,
    pub goals: usize,
    /// Lava cells whose scaled posterior mean is at most the lava threshold.
    pub lava_identified: usize,
    pub lava: usize,
    /// The scaled posterior mean (as drawn in the heatmaps; NaN on walls).
    pub scaled_mean: Vec<f64>,
}

/// Score a posterior mean against the layout's goals and lava.
pub fn recovery(base: &MazeLayout, mean: &[f64], cfg: &MazeConfig) -> Recovery {
    let mask: Vec<bool> = base.cells.iter().map(|c| *c != Cell::Wall).collect();
    // The same scaling as the heatmaps, so the metric and the figure agree.
    let scaled = edirl_plot::scale_min_max_rounded(mean, &mask);
    let goals = base.cells_of(Cell::Goal);
    let lava = base.cells_of(Cell::Lava);
    Recovery {
        goals_recovered: goals.iter().filter(|&&s| scaled[s] >= cfg.goal_threshold - 1e-9).count(),
        goals: goals.len(),
        lava_identified: lava.iter().filter(|&&s| scaled[s] <= cfg.lava_threshold + 1e-9).count(),
        lava: lava.len(),
        scaled_mean: scaled,
    }
}

/// The held-out test mazes: random non-blocking mazes at the configured densities, from their own seed stream.
pub fn test_mazes(base: &MazeLayout, cfg: &MazeConfig, seed: u64) -> Vec<MazeLayout> {
    let mut rng = seed::rng(seed, 4_242);
    let dens = if cfg.densities.is_empty() { vec![0.2] } else { cfg.densities.clone() };
    (0..cfg.test_mazes).map(|i| base.random_nonblocking(dens[i % dens.len()], &mut rng)).collect()
}

/// Mean over the test mazes of `V*_true(start) - V^{pi_mean}_true(start)`, with `pi_mean` optimal for `mean`.
pub fn test_loss(tests: &[MazeLayout], truth: &[f64], mean: &[f64], cfg: &MazeConfig, start: usize) -> f64 {
    if tests.is_empty() {
        return f64::NAN;
    }
    let vi = ViOptions::with_tol(1e-10);
    let losses: Vec<f64> = tests
        .par_iter()
        .map(|m| {
            let t = m.transitions(cfg.slip);
            let init = point_mass(t.n_states(), start);
            let best = solve(&t, truth, cfg.gamma, vi);
            let pi = solve(&t, mean, cfg.gamma, vi).policy;
            let v = edirl_mdp::policy_evaluation(
                &t,
                truth,
                cfg.gamma,
                &Policy::Deterministic(pi),
                EvalMethod::Iterative(vi),
            )
            .expect("valid policy");
            value_at_init(&best.values, &init) - value_at_init(&v, &init)
        })
        .collect();
    losses.iter().sum::<f64>() / losses.len() as f64
}
