//! `MazeConfig::validate`: every field has a stated range; values that used to hang, overflow or abort on an
//! allocation are refused with a message naming the field and the limit.

use edirl_design::Chooser;
use edirl_experiments::maze::{DesignMode, MazeConfig};

#[test]
fn every_bad_field_is_named_with_its_range() {
    MazeConfig::default().validate().unwrap();
    type Edit = fn(&mut MazeConfig);
    let cases: Vec<(Edit, &str)> = vec![
        (|c| c.methods = vec![], "methods:"),
        (|c| c.methods = vec![Chooser::Dr, Chooser::Dr], "methods[1]: `dr` is listed twice"),
        (|c| c.rounds = 0, "rounds: must lie in 1..=10000, got 0"),
        (|c| c.rounds = usize::MAX, "rounds: must lie in 1..=10000"),
        (|c| c.trajectories_per_round = 10_000_000_000, "trajectories_per_round: must lie in 1..=100000"),
        (|c| c.horizon = 0, "horizon:"),
        (|c| c.horizon = usize::MAX, "horizon: must lie in 1..=100000"),
        (
            |c| {
                c.rounds = 10_000;
                c.horizon = 100_000
            },
            "rounds, trajectories_per_round, horizon: 2000000000 demonstration steps",
        ),
        (|c| c.expert_beta = -1.0, "expert_beta:"),
        (|c| c.birl_beta = f64::INFINITY, "birl_beta:"),
        // `4 * chains` used to overflow into a wrong message.
        (|c| c.chains = usize::MAX, "chains: must lie in 1..=1024"),
        (|c| c.mcmc_steps = 7, "mcmc_steps: must lie in 8..="),
        (|c| c.mcmc_steps = usize::MAX, "mcmc_steps:"),
        (|c| c.burn_in_fraction = 1.0, "burn_in_fraction: must lie in [0, 1)"),
        (|c| c.burn_in_fraction = -0.1, "burn_in_fraction:"),
        (|c| c.burn_in_fraction = f64::NAN, "burn_in_fraction:"),
        (|c| c.design_samples = 10_000_000_000, "design_samples: must lie in 1..=100000"),
        (|c| c.lava_reward = f64::NAN, "lava_reward:"),
        (|c| c.goal_reward = 1e300, "goal_reward:"),
        (|c| c.slip = 1.5, "slip:"),
        (|c| c.gamma = 1.0, "gamma:"),
        (|c| c.candidates = usize::MAX, "candidates: must lie in 0..=10000"),
        (
            |c| {
                c.design = DesignMode::Candidates;
                c.candidates = 0
            },
            "candidates:",
        ),
        (|c| c.densities = vec![0.1, 2.0], "densities[1]:"),
        (|c| c.dr_density = -0.1, "dr_density:"),
        // Zero test mazes made every loss null.
        (|c| c.test_mazes = 0, "test_mazes: must lie in 1..=100000, got 0"),
        (|c| c.goal_threshold = f64::NAN, "goal_threshold:"),
    ];
    for (edit, needle) in cases {
        let mut c = MazeConfig::default();
        edit(&mut c);
        let e = c.validate().expect_err(needle);
        assert!(e.starts_with(needle), "got `{e}`, expected `{needle}...`");
    }
}

#[test]
fn the_mcmc_budget_splits_into_burn_in_and_kept_steps_per_chain() {
    let split = |steps: usize, chains: usize, frac: f64| {
        let c = MazeConfig { mcmc_steps: steps, chains, burn_in_fraction: frac, ..Default::default() };
        c.validate().unwrap();
        let b = c.loop_config().birl;
        (b.burn_in, b.steps, b.thin)
    };
    // The default: 300,000 steps over 2 chains, a quarter burn-in, kept states thinned to at most 2,500.
    assert_eq!(split(300_000, 2, 0.25), (37_500, 112_500, 45));
    // The authors' budget: 100,000 steps, half burn-in.
    assert_eq!(split(100_000, 2, 0.5), (25_000, 25_000, 10));
    assert_eq!(split(8, 2, 0.0), (0, 4, 1));
    // A fraction just below 1 still keeps a step per chain.
    assert_eq!(split(8, 2, 0.999), (3, 1, 1));
    let d = MazeConfig::default();
    assert_eq!((d.mcmc_steps, d.burn_in_fraction), (300_000, 0.25));
}
