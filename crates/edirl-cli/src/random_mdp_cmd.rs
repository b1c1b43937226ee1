//! `edirl random-mdp`: the paper's random-MDP robustness experiment (appendix, Figure 4), with line plots.
//! Each finished instance is saved (atomically) under `instances/`, so `--resume` skips what is done.

use crate::progress::Bar;
use crate::{flags, Global};
use anyhow::{anyhow, Result};
use clap::Args;
use edirl_design::{limits, Chooser};
use edirl_experiments::random_mdp::{
    aggregate, run_instance, write_csv, ExperimentResult, InstanceResult, RandomMdpConfig, MAX_ACTIONS, MAX_INSTANCES,
    MAX_STATES,
};
use edirl_mdp::io::{read_json, write_json_atomic};
use edirl_plot::{line_plot_png, Series};
use rayon::prelude::*;
use std::path::PathBuf;

#[derive(Args)]
pub struct RandomMdpArgs {
    /// Settings file (JSON, the fields of `RandomMdpConfig`); flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Random MDP instances (paper: 5), 1..=10000.
    #[arg(long, value_parser = flags::count(MAX_INSTANCES))]
    pub instances: Option<usize>,
    /// States per MDP, 1..=10000 (and n_states^2 x actions x choices at most 5 x 10^7).
    #[arg(long, value_parser = flags::count(MAX_STATES))]
    pub states: Option<usize>,
    /// Actions per state, 1..=1000.
    #[arg(long, value_parser = flags::count(MAX_ACTIONS))]
    pub actions: Option<usize>,
    /// Learner-expert rounds, 1..=10000.
    #[arg(long, value_parser = flags::count(limits::MAX_ROUNDS))]
    pub rounds: Option<usize>,
    /// Test environments per test set (paper: 500), 0..=99999.
    #[arg(long, value_parser = flags::count0(limits::MAX_TEST_ENVS - 1))]
    pub n_test: Option<usize>,
    /// Perturbation size of the test set, finite and non-negative.
    #[arg(long, value_parser = flags::non_negative, allow_negative_numbers = true)]
    pub rho_test: Option<f64>,
    /// Transition choices per state in the demo set (paper: 15), 1..=1000.
    #[arg(long, value_parser = flags::count(MAX_ACTIONS))]
    pub choices: Option<usize>,
    /// MCMC steps per chain after burn-in, per round, 1..=10^9.
    #[arg(long, value_parser = flags::count(limits::MAX_MCMC_STEPS))]
    pub mcmc_steps: Option<usize>,
    /// MCMC burn-in steps per chain, per round, 0..=10^9.
    #[arg(long, value_parser = flags::count0(limits::MAX_MCMC_STEPS))]
    pub burn_in: Option<usize>,
    /// The simulated expert's inverse temperature (reference code: 30), in (0, 1e6].
    #[arg(long, value_parser = flags::beta, allow_negative_numbers = true)]
    pub expert_beta: Option<f64>,
    /// Inverse temperature of the BIRL likelihood (default 20), in (0, 1e6].
    #[arg(long, value_parser = flags::beta, allow_negative_numbers = true)]
    pub birl_beta: Option<f64>,
    /// Also infer the expert's inverse temperature, uniform prior on LO:HI (0 < LO < HI <= 1e6; the assumed
    /// --birl-beta is the chains' start and must lie inside).
    #[arg(long, value_name = "LO:HI", value_parser = flags::beta_range)]
    pub infer_beta: Option<edirl_birl::BetaInference>,
    /// Posterior samples for design, 1..=100000.
    #[arg(long, value_parser = flags::count(limits::MAX_DESIGN_SAMPLES))]
    pub design_samples: Option<usize>,
    #[arg(long, value_enum, default_value_t = crate::maze_cmd::MethodSel::All)]
    pub method: crate::maze_cmd::MethodSel,
    #[arg(short, long, default_value = "edirl-random-mdp")]
    pub out: PathBuf,
    /// Perturbed rows strictly within rho of the base (the paper's text) instead of the authors' code's band,
    /// which reaches rho + 0.15.
    #[arg(long)]
    pub strict_rho: bool,
    /// ED-BIRL's extended VI without the polish step.
    #[arg(long)]
    pub no_polish: bool,
    /// Reuse the instances already saved in the output folder.
    #[arg(long)]
    pub resume: bool,
}

fn settings(a: &RandomMdpArgs) -> Result<RandomMdpConfig> {
    let mut c: RandomMdpConfig = match &a.config {
        Some(p) => read_json(p)?,
        None => RandomMdpConfig::default(),
    };
    macro_rules! set {
        ($($f:ident => $($g:ident).+),*) => { $(if let Some(v) = a.$f { c.$($g).+ = v; })* };
    }
    set!(instances => instances, states => n_states, actions => n_actions, rounds => rounds, n_test => n_test,
         rho_test => rho_test, choices => choices_per_state, mcmc_steps => birl.steps, burn_in => birl.burn_in,
         design_samples => design_samples, expert_beta => expert_beta, birl_beta => birl.beta);
    if let Some(b) = a.infer_beta {
        c.birl.infer_beta = Some(b);
    }
    if a.strict_rho {
        c.rho_band = edirl_envs::random_mdp::RhoBand::Strict;
    }
    if a.no_polish {
        c.evi.polish = edirl_design::PolishOptions::OFF;
    }
    use crate::maze_cmd::MethodSel;
    match a.method {
        MethodSel::Ed => c.methods = vec![Chooser::Ed],
        MethodSel::Dr => c.methods = vec![Chooser::Dr],
        MethodSel::Fixed => c.methods = vec![Chooser::Fixed],
        MethodSel::Info => c.methods = vec![Chooser::Info],
        MethodSel::All if a.config.is_none() => c.methods = vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed],
        MethodSel::All => {}
    }
    let origin = a.config.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "random-MDP settings".into());
    c.validate().map_err(|e| anyhow!("{origin}: {e}"))?;
    Ok(c)
}

fn label(m: Chooser) -> &'static str {
    match m {
        Chooser::Ed => "ED-BIRL",
        Chooser::Dr => "Domain randomisation",
        Chooser::Fixed => "Fixed environment",
        Chooser::Info => "Information gain",
    }
}

pub fn random_mdp(a: RandomMdpArgs, g: Global) -> Result<()> {
    let cfg = settings(&a)?;
    let inst_dir = a.out.join("instances");
    std::fs::create_dir_all(&inst_dir).map_err(|e| anyhow!("{}: cannot create folder: {e}", inst_dir.display()))?;
    edirl_mdp::io::remove_stale_temps(&a.out, 1);
    let stamp = serde_json::json!({"settings": cfg, "seed": g.seed});
    let stamp_path = a.out.join("settings.json");
    if a.resume && stamp_path.exists() {
        let old: serde_json::Value = read_json(&stamp_path)?;
        flags::check_resume_stamp(&stamp_path, &old, &stamp)?;
    }
    write_json_atomic(&stamp_path, &stamp)?;
    let bar = Bar::new(cfg.progress_total(), "MCMC steps", g.quiet || g.json);
    let t0 = std::time::Instant::now();
    // Instances run side by side (see `run_experiment_with`); each is saved as soon as it finishes, so an
    // interrupted run loses only the instances in flight.
    let instances: Vec<InstanceResult> = (0..cfg.instances)
        .into_par_iter()
        .map(|i| -> Result<InstanceResult> {
            let path = inst_dir.join(format!("instance-{i}.json"));
            if a.resume && path.exists() {
                let res = read_json(&path)?;
                bar.0.inc(cfg.progress_per_instance());
                return Ok(res);
            }
            let res = run_instance(&cfg, i, g.seed, &bar).map_err(|e| anyhow!("{e}"))?;
            write_json_atomic(&path, &res)?;
            if !g.quiet && !g.json {
                let line: Vec<String> = res
                    .methods
                    .iter()
                    .map(|m| format!("{} {:.4}", m.method.name(), m.loss_by_round.last().copied().unwrap_or(f64::NAN)))
                    .collect();
                bar.0.suspend(|| eprintln!("instance {i}: final loss {}", line.join(", ")));
            }
            Ok(res)
        })
        .collect::<Result<_>>()?;
    bar.finish();
    let summary = aggregate(&cfg, &instances);
    let result =
        ExperimentResult { config: cfg.clone(), seed: g.seed, instances, summary, seconds: t0.elapsed().as_secs_f64() };
    write_csv(&result, &a.out).map_err(|e| anyhow!("{e}"))?;

    let by_round: Vec<Series> = result
        .summary
        .iter()
        .map(|m| Series {
            name: label(m.method).into(),
            x: (1..=m.by_round.len()).map(|r| r as f64).collect(),
            mean: m.by_round.iter().map(|s| s.mean).collect(),
            se: Some(m.by_round.iter().map(|s| s.se).collect()),
        })
        .collect();
    let p_round = a.out.join("loss_by_round.png");
    line_plot_png(
        &p_round,
        &format!("Loss over rounds (rho_test = {}, {} instances)", cfg.rho_test, cfg.instances),
        "round",
        "utility loss on the test set",
        &by_round,
    )?;
    let by_rho: Vec<Series> = result
        .summary
        .iter()
        .map(|m| Series {
            name: label(m.method).into(),
            x: m.rho.clone(),
            mean: m.by_rho.iter().map(|s| s.mean).collect(),
            se: Some(m.by_rho.iter().map(|s| s.se).collect()),
        })
        .collect();
    let p_rho = a.out.join("loss_by_rho.png");
    line_plot_png(
        &p_rho,
        &format!("Loss after {} rounds vs test-set variation ({} instances)", cfg.rounds, cfg.instances),
        "rho_test",
        "utility loss on the test set",
        &by_rho,
    )?;
    if g.json {
        return crate::print_json(&result.summary);
    }
    if !g.quiet {
        println!("{:>6} {:>26} {:>26}", "method", "loss after round 1", "loss after last round");
        for m in &result.summary {
            let (f, l) = (m.by_round.first().expect("rounds"), m.by_round.last().expect("rounds"));
            println!("{:>6} {:>17.4} ± {:<6.4} {:>17.4} ± {:<6.4}", m.method.name(), f.mean, f.se, l.mean, l.se);
        }
        println!("({} instances; mean ± standard error; {:.1} s)", cfg.instances, result.seconds);
        println!("figures:\n  {}\n  {}", p_round.display(), p_rho.display());
        println!("results: {}", a.out.join("results.json").display());
    }
    Ok(())
}
