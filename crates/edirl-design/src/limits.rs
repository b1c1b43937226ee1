//! The valid ranges of every numeric setting of the loop and the experiments, shared by the config types'
//! `validate()` methods and the command line's flag parsers, so a file and a flag are held to the same limits.
//!
//! Counts that size allocations have caps far above any real use (the paper's largest settings are 100,000 MCMC
//! steps, 750 design samples, 500 test environments) but low enough that a typo like `1e10` is refused with a
//! message instead of aborting on an allocation or running for days.

use crate::edbirl::LoopConfig;
use crate::extended_vi::EviOptions;
use crate::regret::RegretOptions;
use edirl_birl::BirlConfig;

/// Learner-expert rounds.
pub const MAX_ROUNDS: usize = 10_000;
/// Demonstrations per round.
pub const MAX_TRAJECTORIES: usize = 100_000;
/// Steps per demonstration.
pub const MAX_HORIZON: usize = 100_000;
/// MCMC chains.
pub const MAX_CHAINS: usize = 1_024;
/// MCMC steps per chain, burn-in and kept steps each.
pub const MAX_MCMC_STEPS: usize = 1_000_000_000;
/// Posterior samples kept over all chains (`chains x steps / thin`); each holds one value per state.
pub const MAX_KEPT_SAMPLES: usize = 1_000_000;
/// Posterior samples used for environment design.
pub const MAX_DESIGN_SAMPLES: usize = 100_000;
/// Candidate environments scored per design step (each is a whole transition function in memory).
pub const MAX_CANDIDATES: usize = 10_000;
/// Test environments of an evaluation (generated and solved one at a time).
pub const MAX_TEST_ENVS: usize = 100_000;
/// Repeated seeds or random instances of an experiment.
pub const MAX_REPEATS: usize = 1_000_000;
/// Inverse temperatures (expert and likelihood): larger ones overflow `beta * Q` in the Boltzmann policy.
pub const MAX_BETA: f64 = 1e6;
/// Magnitude of a configured reward (goal, lava).
pub const MAX_ABS_REWARD: f64 = 1e6;
/// Smallest value-iteration tolerance: below it a sweep's change is rounding noise and the solve runs to its
/// sweep cap.
pub const MIN_TOL: f64 = 1e-14;
/// Sweeps of extended value iteration.
pub const MAX_EVI_SWEEPS: usize = 1_000_000;

/// Demonstration steps a whole run may record (`rounds x trajectories x horizon`), 16 bytes each.
pub const MAX_DEMO_STEPS: usize = 100_000_000;

/// `rounds x trajectories per round x horizon <= MAX_DEMO_STEPS` (round 1 may have `first` trajectories);
/// `fields` names the fields in the message. Call after checking each count, so that nothing overflows.
pub fn check_demo_steps(
    fields: &str,
    rounds: usize,
    per_round: usize,
    first: usize,
    horizon: usize,
) -> Result<(), String> {
    let trajectories = (rounds as u128 - 1) * per_round as u128 + first as u128;
    let steps = trajectories * horizon as u128;
    if rounds == 0 || steps > MAX_DEMO_STEPS as u128 {
        return Err(format!("{fields}: {steps} demonstration steps in all, more than the limit of {MAX_DEMO_STEPS}"));
    }
    Ok(())
}

/// `v` in `1..=max`, or a message naming `field` and the range.
pub fn check_count(field: &str, v: usize, max: usize) -> Result<(), String> {
    if v == 0 || v > max {
        return Err(format!("{field}: must lie in 1..={max}, got {v}"));
    }
    Ok(())
}

/// `v` in `[MIN_TOL, 1]`.
pub fn check_tol(field: &str, v: f64) -> Result<(), String> {
    if !(MIN_TOL..=1.0).contains(&v) {
        return Err(format!("{field}: must lie in [{MIN_TOL:e}, 1], got {v}"));
    }
    Ok(())
}

/// `v` in `(0, MAX_BETA]`.
pub fn check_beta(field: &str, v: f64) -> Result<(), String> {
    if !(v > 0.0 && v <= MAX_BETA) {
        return Err(format!("{field}: must lie in (0, {MAX_BETA:e}], got {v}"));
    }
    Ok(())
}

/// Joint inference of the expert's inverse temperature: `0 < lo < hi <= MAX_BETA`, a positive finite `step`,
/// `move_prob` in `[0, 1)`, and the starting value `start` inside `[lo, hi]`. Messages name the sub-field
/// (`{field}.lo: ...`).
pub fn check_infer_beta(field: &str, b: &edirl_birl::BetaInference, start: f64) -> Result<(), String> {
    check_beta(&format!("{field}.lo"), b.lo)?;
    check_beta(&format!("{field}.hi"), b.hi)?;
    if b.lo >= b.hi {
        return Err(format!("{field}: need lo < hi, got lo {} and hi {}", b.lo, b.hi));
    }
    if !(b.step.is_finite() && b.step > 0.0) {
        return Err(format!("{field}.step: must be positive, got {}", b.step));
    }
    if !(0.0..1.0).contains(&b.move_prob) {
        return Err(format!("{field}.move_prob: must lie in [0, 1), got {}", b.move_prob));
    }
    if !(b.lo..=b.hi).contains(&start) {
        return Err(format!(
            "{field}: the assumed inverse temperature {start} (the chains' start) lies outside [{}, {}]",
            b.lo, b.hi
        ));
    }
    Ok(())
}

/// `|v| <= MAX_ABS_REWARD`.
pub fn check_reward(field: &str, v: f64) -> Result<(), String> {
    if v.is_nan() || v.abs() > MAX_ABS_REWARD {
        return Err(format!("{field}: must lie in [-{MAX_ABS_REWARD:e}, {MAX_ABS_REWARD:e}], got {v}"));
    }
    Ok(())
}

impl RegretOptions {
    /// Check the tolerance; messages name the field (`vi_tol: ...`).
    pub fn validate(&self) -> Result<(), String> {
        check_tol("vi_tol", self.vi_tol)
    }
}

impl EviOptions {
    /// Check every field; messages name the field (`max_sweeps: ...`, `regret.vi_tol: ...`).
    pub fn validate(&self) -> Result<(), String> {
        check_tol("tol", self.tol)?;
        check_count("max_sweeps", self.max_sweeps, MAX_EVI_SWEEPS)?;
        if self.max_evaluated > MAX_CANDIDATES {
            return Err(format!("max_evaluated: must lie in 0..={MAX_CANDIDATES}, got {}", self.max_evaluated));
        }
        if self.polish.max_passes > 0 && self.polish.max_evals == 0 {
            return Err("polish.max_evals: need at least one when polish.max_passes is positive".into());
        }
        self.regret.validate().map_err(|e| format!("regret.{e}"))
    }
}

/// [`BirlConfig::validate`] plus the size caps above; messages name the field (`chains: ...`).
pub fn validate_birl(b: &BirlConfig) -> Result<(), String> {
    b.validate().map_err(|e| e.to_string())?;
    check_beta("beta", b.beta)?;
    if let Some(ib) = &b.infer_beta {
        check_infer_beta("infer_beta", ib, b.beta)?;
    }
    // Rewards of this size would overflow the values (`r / (1 - gamma)`) and the Boltzmann policy.
    match b.prior {
        edirl_birl::Prior::Uniform { lo, hi } => {
            check_reward("prior.lo", lo)?;
            check_reward("prior.hi", hi)?;
        }
        edirl_birl::Prior::Gaussian { mean, sd } => {
            check_reward("prior.mean", mean)?;
            check_reward("prior.sd", sd)?;
        }
    }
    check_count("chains", b.chains, MAX_CHAINS)?;
    if b.burn_in > MAX_MCMC_STEPS {
        return Err(format!("burn_in: must lie in 0..={MAX_MCMC_STEPS}, got {}", b.burn_in));
    }
    check_count("steps", b.steps, MAX_MCMC_STEPS)?;
    // `b.validate()` has checked 1 <= thin <= steps.
    let kept = b.chains * (b.steps / b.thin);
    if kept > MAX_KEPT_SAMPLES {
        return Err(format!(
            "thin: chains x steps / thin = {kept} kept samples, more than the limit of {MAX_KEPT_SAMPLES}; raise thin"
        ));
    }
    check_tol("vi_tol", b.vi_tol)
}

impl LoopConfig {
    /// Check every field against the limits of this module; messages name the field path (`birl.chains: ...`,
    /// `evi.regret.vi_tol: ...`). [`crate::run_loop_with`] calls it first; loaders call it right after reading a
    /// config so a bad value is reported before any work.
    pub fn validate(&self) -> Result<(), String> {
        check_count("rounds", self.rounds, MAX_ROUNDS)?;
        check_count("trajectories_per_round", self.trajectories_per_round, MAX_TRAJECTORIES)?;
        if let Some(n) = self.first_round_trajectories {
            check_count("first_round_trajectories", n, MAX_TRAJECTORIES)?;
        }
        validate_birl(&self.birl).map_err(|e| format!("birl.{e}"))?;
        check_count("design_samples", self.design_samples, MAX_DESIGN_SAMPLES)?;
        if let Some(k) = self.candidate_subset {
            check_count("candidate_subset", k, MAX_CANDIDATES)?;
        }
        self.info.validate().map_err(|e| format!("info.{e}"))?;
        self.evi.validate().map_err(|e| format!("evi.{e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edbirl::{run_loop, Chooser, LoopError, SimulatedExpert};
    use edirl_birl::BoltzmannExpert;
    use edirl_envset::{Candidate, CandidateSet, EnvId, EnvironmentSet};
    use edirl_mdp::Transitions;
    use std::sync::Arc;

    fn run(cfg: &LoopConfig, on_round: &mut dyn FnMut() -> Result<(), String>) -> Result<(), LoopError> {
        let t = Transitions::deterministic(2, 2, &[0, 1, 1, 1]).unwrap();
        let c = Candidate { id: EnvId("a".into()), transitions: Arc::new(t) };
        let set = EnvironmentSet::Candidates(CandidateSet::new(vec![c], 0).unwrap());
        let mut expert = SimulatedExpert {
            expert: BoltzmannExpert { beta: 5.0, horizon: 3 },
            reward: vec![0.0, 1.0],
            gamma: 0.9,
            initial: vec![1.0, 0.0],
            seed: 0,
        };
        run_loop(&set, 0.9, &[1.0, 0.0], Chooser::Ed, cfg, &mut expert, 0, &[], &(), &mut |_, _| on_round()).map(|_| ())
    }

    #[test]
    fn the_loop_refuses_bad_configs_and_blames_the_callback_for_its_errors() {
        let mut cfg = LoopConfig { rounds: 1, design_samples: 5, candidate_subset: Some(0), ..Default::default() };
        cfg.birl.burn_in = 20;
        cfg.birl.steps = 20;
        // `candidate_subset: 0` used to index an empty score list.
        let e = run(&cfg, &mut || Ok(())).unwrap_err();
        assert!(matches!(&e, LoopError::Config(m) if m.starts_with("candidate_subset:")), "{e:?}");
        cfg.candidate_subset = None;
        cfg.evi.regret.vi_tol = 0.0;
        let e = run(&cfg, &mut || Ok(())).unwrap_err();
        assert!(matches!(&e, LoopError::Config(m) if m.starts_with("evi.regret.vi_tol:")), "{e:?}");
        cfg.evi.regret.vi_tol = 1e-7;
        run(&cfg, &mut || Ok(())).unwrap();
        let e = run(&cfg, &mut || Err("out/rounds.jsonl: cannot write".into())).unwrap_err();
        assert!(matches!(&e, LoopError::Output(m) if m.contains("rounds.jsonl")), "{e:?}");
    }

    #[test]
    fn every_bad_loop_field_is_named() {
        let ok = LoopConfig::default();
        assert_eq!(ok.validate(), Ok(()));
        type Edit = fn(&mut LoopConfig);
        let cases: Vec<(Edit, &str)> = vec![
            (|c| c.rounds = 0, "rounds: must lie in 1..=10000"),
            (|c| c.rounds = MAX_ROUNDS + 1, "rounds:"),
            (|c| c.trajectories_per_round = 0, "trajectories_per_round:"),
            (|c| c.first_round_trajectories = Some(0), "first_round_trajectories:"),
            (|c| c.design_samples = 0, "design_samples:"),
            (|c| c.design_samples = usize::MAX, "design_samples:"),
            (|c| c.candidate_subset = Some(0), "candidate_subset: must lie in 1..="),
            (|c| c.evi.regret.vi_tol = 0.0, "evi.regret.vi_tol:"),
            (|c| c.evi.regret.vi_tol = -1.0, "evi.regret.vi_tol:"),
            (|c| c.evi.regret.vi_tol = f64::NAN, "evi.regret.vi_tol:"),
            (|c| c.evi.tol = 0.0, "evi.tol:"),
            (|c| c.evi.max_sweeps = 0, "evi.max_sweeps:"),
            (|c| c.evi.max_evaluated = usize::MAX, "evi.max_evaluated:"),
            (|c| c.birl.chains = 0, "birl.chains:"),
            (|c| c.birl.chains = usize::MAX, "birl.chains:"),
            (|c| c.birl.steps = usize::MAX, "birl.steps:"),
            (|c| c.birl.burn_in = usize::MAX, "birl.burn_in:"),
            (|c| c.birl.steps = 10_000_000, "birl.thin:"),
            (|c| c.birl.vi_tol = 1e-300, "birl.vi_tol:"),
            (|c| c.birl.beta = 1e300, "birl.beta:"),
            (|c| c.birl.prior = edirl_birl::Prior::Uniform { lo: 0.0, hi: 1e300 }, "birl.prior.hi:"),
        ];
        for (edit, needle) in cases {
            let mut c = ok.clone();
            edit(&mut c);
            let e = c.validate().expect_err(needle);
            assert!(e.starts_with(needle), "{e} (expected {needle})");
        }
    }
}
