//! The experiment's settings: how design searches the maze set and everything else, with the paper's defaults.

use super::*;

/// How environment design searches the maze set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignMode {
    /// Extended value iteration over per-cell neighbour-obstacle choices.
    Evi,
    /// Random non-blocking candidate mazes.
    Candidates,
    /// Both, scored together.
    Both,
}

/// Settings of the maze experiment; the defaults follow the paper's text, except the MCMC budget (`mcmc_steps`,
/// `burn_in_fraction`: the authors' code runs 100,000 steps, half burn-in).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MazeConfig {
    pub methods: Vec<Chooser>,
    pub rounds: usize,
    pub trajectories_per_round: usize,
    pub expert_beta: f64,
    pub horizon: usize,
    /// Inverse temperature of the BIRL likelihood (the starting value when `infer_beta` is set).
    pub birl_beta: f64,
    /// Also infer the expert's inverse temperature (uniform prior on `[lo, hi]`), as for a person whose
    /// rationality is unknown; `None` (the paper) assumes `birl_beta`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub infer_beta: Option<BetaInference>,
    /// MCMC steps per round over all chains. The authors' code runs 100,000, half of them burn-in; edirl's
    /// default is 300,000 with a quarter burn-in ([`MazeConfig::burn_in_fraction`]), which costs less CPU than
    /// the 100,000 steps of the sampler that the tabular issue measured and mixes where that budget does not
    /// (docs/benchmarks.md, "Sampler mixing on maze posteriors").
    pub mcmc_steps: usize,
    /// The fraction of each chain's steps spent in burn-in (adaptation; not kept), in `[0, 1)`. The authors'
    /// code: 1/2; edirl's default 1/4 (the adaptation has settled by then, and the kept steps are what the
    /// posterior's effective sample size grows with).
    pub burn_in_fraction: f64,
    pub chains: usize,
    /// Posterior samples used for design (the paper: 750).
    pub design_samples: usize,
    pub goal_reward: f64,
    /// The paper's text says -1; the authors' code uses -10.
    pub lava_reward: f64,
    pub slip: f64,
    pub gamma: f64,
    pub design: DesignMode,
    /// Random candidate mazes scored per round (with `candidates` or `both`).
    pub candidates: usize,
    /// The polish step after extended VI (`evi` or `both`); [`PolishOptions::OFF`] turns it off.
    pub polish: PolishOptions,
    pub densities: Vec<f64>,
    /// Domain randomisation's obstacle probability per free cell.
    pub dr_density: f64,
    /// The information-gain method's settings (`info`; beyond the paper): random candidate mazes as for ED's
    /// `candidates` (at the `densities`), `0` in `trajectories` / `horizon` meaning this experiment's.
    pub info: InfoOptions,
    /// Held-out random solvable mazes for the loss.
    pub test_mazes: usize,
    /// A scaled posterior mean at or above this marks a goal as recovered.
    pub goal_threshold: f64,
    /// A scaled posterior mean at or below this marks lava as identified.
    pub lava_threshold: f64,
}

impl Default for MazeConfig {
    fn default() -> Self {
        MazeConfig {
            methods: vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed],
            rounds: 3,
            trajectories_per_round: 2,
            expert_beta: 30.0,
            horizon: 18,
            birl_beta: 20.0,
            infer_beta: None,
            mcmc_steps: 300_000,
            burn_in_fraction: 0.25,
            chains: 2,
            design_samples: 750,
            goal_reward: 1.0,
            lava_reward: -1.0,
            slip: 0.0,
            gamma: 0.9,
            design: DesignMode::Both,
            candidates: 200,
            polish: PolishOptions::default(),
            densities: vec![0.1, 0.2, 0.3],
            dr_density: 0.3,
            info: InfoOptions::default(),
            test_mazes: 50,
            goal_threshold: 0.8,
            lava_threshold: 0.3,
        }
    }
}

impl MazeConfig {
    /// Check every field against [`edirl_design::limits`]; messages name the field and the valid range.
    pub fn validate(&self) -> Result<(), String> {
        use edirl_design::limits::*;
        let unit = |v: f64, f: &str| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("{f}: must lie in [0, 1], got {v}"))
            }
        };
        if self.methods.is_empty() {
            return Err("methods: need at least one method".into());
        }
        if let Some(i) = (1..self.methods.len()).find(|&i| self.methods[..i].contains(&self.methods[i])) {
            return Err(format!("methods[{i}]: `{}` is listed twice", self.methods[i].name()));
        }
        check_count("rounds", self.rounds, MAX_ROUNDS)?;
        check_count("trajectories_per_round", self.trajectories_per_round, MAX_TRAJECTORIES)?;
        check_beta("expert_beta", self.expert_beta)?;
        check_count("horizon", self.horizon, MAX_HORIZON)?;
        check_demo_steps(
            "rounds, trajectories_per_round, horizon",
            self.rounds,
            self.trajectories_per_round,
            self.trajectories_per_round,
            self.horizon,
        )?;
        check_beta("birl_beta", self.birl_beta)?;
        if let Some(b) = &self.infer_beta {
            check_infer_beta("infer_beta", b, self.birl_beta)?;
        }
        // Chains first: `4 * chains` below must not overflow.
        check_count("chains", self.chains, MAX_CHAINS)?;
        if self.mcmc_steps < 4 * self.chains || self.mcmc_steps > MAX_MCMC_STEPS {
            return Err(format!(
                "mcmc_steps: must lie in {}..={MAX_MCMC_STEPS} (4 per chain at least), got {}",
                4 * self.chains,
                self.mcmc_steps
            ));
        }
        if !(0.0..1.0).contains(&self.burn_in_fraction) {
            return Err(format!("burn_in_fraction: must lie in [0, 1), got {}", self.burn_in_fraction));
        }
        check_count("design_samples", self.design_samples, MAX_DESIGN_SAMPLES)?;
        check_reward("goal_reward", self.goal_reward)?;
        check_reward("lava_reward", self.lava_reward)?;
        unit(self.slip, "slip")?;
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(format!("gamma: must lie in [0, 1), got {}", self.gamma));
        }
        if self.candidates > MAX_CANDIDATES {
            return Err(format!("candidates: must lie in 0..={MAX_CANDIDATES}, got {}", self.candidates));
        }
        if self.design == DesignMode::Candidates && (self.candidates == 0 || self.densities.is_empty()) {
            // Otherwise ED would only ever see the base maze.
            return Err("candidates: design `candidates` needs at least one candidate and one density".into());
        }
        if self.densities.len() > MAX_CANDIDATES {
            return Err(format!("densities: at most {MAX_CANDIDATES} values, got {}", self.densities.len()));
        }
        if let Some((i, d)) = self.densities.iter().enumerate().find(|(_, d)| !(0.0..=1.0).contains(*d)) {
            return Err(format!("densities[{i}]: must lie in [0, 1], got {d}"));
        }
        unit(self.dr_density, "dr_density")?;
        self.info.validate().map_err(|e| format!("info.{e}"))?;
        if self.methods.contains(&Chooser::Info) && (self.candidates == 0 || self.densities.is_empty()) {
            return Err("candidates: method `info` needs at least one candidate and one density".into());
        }
        check_count("test_mazes", self.test_mazes, MAX_TEST_ENVS)?;
        unit(self.goal_threshold, "goal_threshold")?;
        unit(self.lava_threshold, "lava_threshold")?;
        if self.polish.max_passes > 0 && self.polish.max_evals == 0 {
            return Err("polish.max_evals: need at least one when polish.max_passes is positive".into());
        }
        // What the fields imply (thinning, kept samples) must pass the loop's own check too.
        self.loop_config().validate().map_err(|e| format!("mcmc_steps, chains: the implied loop settings: {e}"))
    }

    /// The loop settings these experiment settings imply.
    pub fn loop_config(&self) -> LoopConfig {
        let per_chain = self.mcmc_steps / self.chains;
        // At least one kept step per chain (`mcmc_steps` >= 4 per chain, `burn_in_fraction` < 1).
        let burn_in = ((per_chain as f64 * self.burn_in_fraction).floor() as usize).min(per_chain.saturating_sub(1));
        let kept = per_chain - burn_in;
        // Keep at most 2,500 states per chain: enough for the mean and the 750 design samples.
        let thin = kept.div_ceil(2_500).max(1);
        LoopConfig {
            rounds: self.rounds,
            trajectories_per_round: self.trajectories_per_round,
            first_round_trajectories: None,
            birl: BirlConfig {
                beta: self.birl_beta,
                burn_in,
                steps: kept,
                thin,
                chains: self.chains,
                infer_beta: self.infer_beta,
                ..Default::default()
            },
            design_samples: self.design_samples,
            candidate_subset: None,
            evi: self.evi_options(),
            warm_start: false,
            info: self.info.resolved(self.trajectories_per_round, self.horizon),
        }
    }

    /// Extended VI's settings: the defaults with this configuration's polish step.
    pub fn evi_options(&self) -> EviOptions {
        EviOptions { polish: self.polish, ..Default::default() }
    }
}
