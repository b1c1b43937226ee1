//! One method's run for one seed on the Algorithm-1 engine, and aggregates over seeds.

use super::*;

/// One round of one method, with the maze and the metrics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MazeRound {
    pub round: usize,
    pub env: EnvId,
    /// The chosen maze as a text grid.
    pub maze: Vec<String>,
    pub regret: f64,
    pub goals_recovered: usize,
    pub lava_identified: usize,
    pub test_loss: f64,
    pub demonstrations: Vec<Trajectory>,
    pub posterior: PosteriorSummary,
    pub design_seconds: f64,
    pub inference_seconds: f64,
}

/// One method's rounds in one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MethodRun {
    pub method: Chooser,
    pub rounds: Vec<MazeRound>,
    pub seconds: f64,
}

/// Run one method for one seed. `on_round` sees each finished round (to write figures and results as they come);
/// `resume` holds rounds already done.
#[allow(clippy::too_many_arguments)]
pub fn run_method(
    base: &MazeLayout,
    cfg: &MazeConfig,
    method: Chooser,
    seed: u64,
    tests: &[MazeLayout],
    resume: &[RoundRecord],
    progress: &dyn Progress,
    on_round: &mut dyn FnMut(&MazeRound) -> Result<(), String>,
) -> Result<MethodRun, String> {
    cfg.validate()?;
    let truth = base.reward(cfg.goal_reward, cfg.lava_reward);
    let ns = base.n_states();
    let start = base.start_state();
    let initial = point_mass(ns, start);
    let mut expert = SimulatedExpert {
        expert: BoltzmannExpert { beta: cfg.expert_beta, horizon: cfg.horizon },
        reward: truth.clone(),
        gamma: cfg.gamma,
        initial: initial.clone(),
        seed: seed::derive(seed, 5),
    };
    let mut chooser = MazeChooser::new(base.clone(), method, cfg.clone());
    let lcfg = cfg.loop_config();
    let started = std::time::Instant::now();
    let mut rounds = Vec::new();
    let mut hook = |rec: &RoundRecord, _b: &Belief| -> Result<(), String> {
        let maze = parse_maze_id(base, &rec.env)?;
        let rec_metrics = recovery(base, &rec.posterior.mean, cfg);
        let r = MazeRound {
            round: rec.round,
            env: rec.env.clone(),
            maze: maze.to_text().lines().map(str::to_string).collect(),
            regret: rec.chosen_regret.unwrap_or(f64::NAN),
            goals_recovered: rec_metrics.goals_recovered,
            lava_identified: rec_metrics.lava_identified,
            test_loss: test_loss(tests, &truth, &rec.posterior.mean, cfg, start),
            demonstrations: rec.demonstrations.clone(),
            posterior: rec.posterior.clone(),
            design_seconds: rec.design_seconds,
            inference_seconds: rec.inference_seconds,
        };
        on_round(&r)?;
        rounds.push(r);
        Ok(())
    };
    // Resumed rounds are re-reported through the hook so that the caller's records are complete.
    for rec in resume {
        hook(rec, &Belief::point(rec.posterior.mean.clone()))?;
    }
    run_loop_with(
        &mut chooser,
        ns,
        N_ACTIONS,
        cfg.gamma,
        &initial,
        &lcfg,
        &mut expert,
        seed::derive(seed, method.stream_tag()),
        resume,
        progress,
        &mut hook,
    )
    .map_err(|e| e.to_string())?;
    Ok(MethodRun { method, rounds, seconds: started.elapsed().as_secs_f64() })
}

pub use edirl_core::stats::mean_se;

/// Per method and round, means and standard errors over seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Aggregate {
    pub method: Chooser,
    pub round: usize,
    pub seeds: usize,
    pub goals_recovered: (f64, f64),
    pub lava_identified: (f64, f64),
    pub test_loss: (f64, f64),
    pub regret: (f64, f64),
    /// Posterior mean of the expert's inverse temperature (mean and SE over seeds), when it is inferred.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta: Option<(f64, f64)>,
}

/// Aggregate runs over seeds (`runs[seed]` lists the methods).
pub fn aggregate(runs: &[Vec<MethodRun>]) -> Vec<Aggregate> {
    let mut out = Vec::new();
    let Some(first) = runs.first() else { return out };
    for (mi, m) in first.iter().enumerate() {
        for (ri, r) in m.rounds.iter().enumerate() {
            let pick = |f: &dyn Fn(&MazeRound) -> f64| -> (f64, f64) {
                let xs: Vec<f64> =
                    runs.iter().filter_map(|s| s.get(mi).and_then(|m| m.rounds.get(ri))).map(f).collect();
                mean_se(&xs)
            };
            out.push(Aggregate {
                method: m.method,
                round: r.round,
                seeds: runs.len(),
                goals_recovered: pick(&|r| r.goals_recovered as f64),
                lava_identified: pick(&|r| r.lava_identified as f64),
                test_loss: pick(&|r| r.test_loss),
                regret: pick(&|r| r.regret),
                beta: r.posterior.beta_mean.map(|_| pick(&|r| r.posterior.beta_mean.unwrap_or(f64::NAN))),
            });
        }
    }
    out
}
