//! `edirl maze`: the paper's discrete maze experiment (Figures 1, 2, 6) with figures and repeated seeds.

use crate::progress::Bar;
use crate::{flags, Global};
use anyhow::{anyhow, bail, Result};
use clap::{Args, ValueEnum};
use edirl_birl::trajectory::Trajectory;
use edirl_design::{limits, Chooser, RoundRecord};
use edirl_envs::maze::{load_maze, MazeLayout};
use edirl_experiments::maze::{
    aggregate, parse_maze_id, run_method, test_mazes, Aggregate, DesignMode, MazeConfig, MazeRound, MethodRun,
};
use edirl_mdp::io::{read_json, write_atomic, write_json_atomic};
use edirl_plot::{heatmap_png, maze_png, rounds_figure_png, HeatScale, RoundPanel};
use rayon::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MethodSel {
    Ed,
    Dr,
    Fixed,
    /// Beyond the paper: the most informative candidate (expected information gain about the reward).
    Info,
    /// The paper's three: ed, dr, fixed.
    All,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum DesignSel {
    Evi,
    Candidates,
    Both,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FigureSel {
    /// Figures for the first seed only.
    First,
    All,
    None,
}

#[derive(Args)]
pub struct MazeArgs {
    /// `original`, `lava-bars`, or a maze file (text grid or JSON, see docs/formats.md).
    #[arg(long, default_value = "original")]
    pub layout: String,
    /// Settings file (JSON, the fields of `MazeConfig`); command-line flags override it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = MethodSel::All)]
    pub method: MethodSel,
    /// Learner-expert rounds, 1..=10000.
    #[arg(long, value_parser = flags::count(limits::MAX_ROUNDS))]
    pub rounds: Option<usize>,
    /// Expert trajectories per round, 1..=100000.
    #[arg(long, value_parser = flags::count(limits::MAX_TRAJECTORIES))]
    pub trajectories: Option<usize>,
    /// The simulated expert's inverse temperature, in (0, 1e6].
    #[arg(long, value_parser = flags::beta, allow_negative_numbers = true)]
    pub expert_beta: Option<f64>,
    /// Steps per demonstration, 1..=100000.
    #[arg(long, value_parser = flags::count(limits::MAX_HORIZON))]
    pub horizon: Option<usize>,
    /// Inverse temperature of the BIRL likelihood, in (0, 1e6].
    #[arg(long, value_parser = flags::beta, allow_negative_numbers = true)]
    pub birl_beta: Option<f64>,
    /// Also infer the expert's inverse temperature, uniform prior on LO:HI (0 < LO < HI <= 1e6; the assumed
    /// --birl-beta, default 20, is the chains' start and must lie inside).
    #[arg(long, value_name = "LO:HI", value_parser = flags::beta_range)]
    pub infer_beta: Option<edirl_birl::BetaInference>,
    /// MCMC steps per round over all chains, at least 4 per chain, at most 10^9 (default 300,000; the authors'
    /// code: 100,000).
    #[arg(long, value_parser = flags::count(limits::MAX_MCMC_STEPS))]
    pub mcmc_steps: Option<usize>,
    /// The fraction of each chain's steps spent in burn-in, in [0, 1) (default 0.25; the authors' code: 0.5).
    #[arg(long, value_parser = flags::fraction, allow_negative_numbers = true)]
    pub burn_in_fraction: Option<f64>,
    /// MCMC chains, 1..=1024.
    #[arg(long, value_parser = flags::count(limits::MAX_CHAINS))]
    pub chains: Option<usize>,
    /// Posterior samples for design (paper: 750), 1..=100000.
    #[arg(long, value_parser = flags::count(limits::MAX_DESIGN_SAMPLES))]
    pub design_samples: Option<usize>,
    /// Lava reward: the paper's text says -1, the authors' code uses -10. In [-1e6, 1e6].
    #[arg(long, allow_hyphen_values = true, value_parser = flags::reward)]
    pub lava: Option<f64>,
    /// Probability that a move slips to a random direction, in [0, 1].
    #[arg(long, value_parser = flags::unit, allow_negative_numbers = true)]
    pub slip: Option<f64>,
    #[arg(long, value_enum)]
    pub design: Option<DesignSel>,
    /// Random candidate mazes scored per ED round, 0..=10000.
    #[arg(long, value_parser = flags::count0(limits::MAX_CANDIDATES))]
    pub candidates: Option<usize>,
    /// Held-out random solvable mazes for the loss, 1..=100000.
    #[arg(long, value_parser = flags::count(limits::MAX_TEST_ENVS))]
    pub test_mazes: Option<usize>,
    /// Extended VI's maze choice without the polish step.
    #[arg(long)]
    pub no_polish: bool,
    /// Repeat with seeds SEED, SEED+1, ... and report means and standard errors; 1..=1000000.
    #[arg(long, default_value_t = 1, value_parser = flags::count_u64(limits::MAX_REPEATS as u64))]
    pub seeds: u64,
    #[arg(long, value_enum, default_value_t = FigureSel::First)]
    pub figures: FigureSel,
    /// Output folder.
    #[arg(short, long, default_value = "edirl-maze")]
    pub out: PathBuf,
    /// Continue rounds already recorded in the output folder.
    #[arg(long)]
    pub resume: bool,
}

fn layout(name: &str) -> Result<MazeLayout> {
    Ok(match name {
        "original" => MazeLayout::original(),
        "lava-bars" | "lava_bars" => MazeLayout::lava_bars(),
        path => load_maze(Path::new(path))?,
    })
}

fn settings(a: &MazeArgs) -> Result<MazeConfig> {
    let mut c: MazeConfig = match &a.config {
        Some(p) => read_json(p)?,
        None => MazeConfig::default(),
    };
    macro_rules! set {
        ($($f:ident => $g:ident),*) => { $(if let Some(v) = a.$f { c.$g = v; })* };
    }
    set!(rounds => rounds, trajectories => trajectories_per_round, expert_beta => expert_beta, horizon => horizon,
         birl_beta => birl_beta, mcmc_steps => mcmc_steps, burn_in_fraction => burn_in_fraction, chains => chains,
         design_samples => design_samples, lava => lava_reward, slip => slip, candidates => candidates,
         test_mazes => test_mazes);
    if let Some(b) = a.infer_beta {
        c.infer_beta = Some(b);
    }
    if a.no_polish {
        c.polish = edirl_design::PolishOptions::OFF;
    }
    if let Some(d) = a.design {
        c.design = match d {
            DesignSel::Evi => DesignMode::Evi,
            DesignSel::Candidates => DesignMode::Candidates,
            DesignSel::Both => DesignMode::Both,
        };
    }
    c.methods = match a.method {
        MethodSel::Ed => vec![Chooser::Ed],
        MethodSel::Dr => vec![Chooser::Dr],
        MethodSel::Fixed => vec![Chooser::Fixed],
        MethodSel::Info => vec![Chooser::Info],
        MethodSel::All => {
            if a.config.is_some() {
                c.methods
            } else {
                vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed]
            }
        }
    };
    let origin = a.config.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "maze settings".into());
    c.validate().map_err(|e| anyhow!("{origin}: {e}"))?;
    Ok(c)
}

/// The states visited by a trajectory, end included.
fn states(t: &Trajectory) -> Vec<usize> {
    t.steps.iter().map(|s| s.0).chain(t.end).collect()
}

fn method_title(m: Chooser) -> &'static str {
    match m {
        Chooser::Ed => "ED-BIRL",
        Chooser::Dr => "Domain randomisation",
        Chooser::Fixed => "Fixed environment",
        Chooser::Info => "Information gain",
    }
}

/// Per-round figures; returns the paths written.
fn round_figures(dir: &Path, base: &MazeLayout, r: &MazeRound) -> Result<Vec<PathBuf>> {
    let maze = parse_maze_id(base, &r.env).map_err(|e| anyhow!(e))?;
    let trajs: Vec<Vec<usize>> = r.demonstrations.iter().map(states).collect();
    let p_maze = dir.join(format!("round-{}-maze.png", r.round));
    let p_mean = dir.join(format!("round-{}-mean.png", r.round));
    let p_sd = dir.join(format!("round-{}-sd.png", r.round));
    maze_png(&p_maze, &maze, &trajs, Some(&format!("round {}: {}", r.round, r.env)))?;
    heatmap_png(
        &p_mean,
        base,
        &r.posterior.mean,
        Some(&format!("round {}: posterior mean (scaled)", r.round)),
        HeatScale::MinMaxRounded,
    )?;
    let hi = r.posterior.sd.iter().cloned().fold(0.0, f64::max).max(1e-9);
    heatmap_png(
        &p_sd,
        base,
        &r.posterior.sd,
        Some(&format!("round {}: posterior sd", r.round)),
        HeatScale::Raw { lo: 0.0, hi },
    )?;
    Ok(vec![p_maze, p_mean, p_sd])
}

#[derive(Serialize)]
struct Summary<'a> {
    layout: &'a str,
    settings: &'a MazeConfig,
    seeds: Vec<u64>,
    runs: Vec<Vec<MethodRun>>,
    aggregate: Vec<Aggregate>,
}

pub fn maze(a: MazeArgs, g: Global) -> Result<()> {
    let cfg = settings(&a)?;
    let base = layout(&a.layout)?;
    if !base.reachable_goal() {
        bail!("{}: no goal is reachable from the start", a.layout);
    }
    // The seeds SEED..=SEED+SEEDS-1 must not wrap around.
    if g.seed.checked_add(a.seeds - 1).is_none() {
        bail!("--seed, --seeds: the last seed, SEED + SEEDS - 1, must not exceed {} (2^64 - 1)", u64::MAX);
    }
    std::fs::create_dir_all(&a.out).map_err(|e| anyhow!("{}: cannot create folder: {e}", a.out.display()))?;
    // Temporary files a killed run left behind (seed-N/METHOD/ is the deepest level written).
    edirl_mdp::io::remove_stale_temps(&a.out, 2);
    let stamp = serde_json::json!({"layout": base.to_text(), "settings": cfg, "seed": g.seed});
    let stamp_path = a.out.join("settings.json");
    if a.resume && stamp_path.exists() {
        let mut old: serde_json::Value = read_json(&stamp_path)?;
        // Folders from before `burn_in_fraction` existed burned in half of each chain (`per_chain / 2`, which
        // `floor(0.5 * per_chain)` equals), so they resume with `--burn-in-fraction 0.5`.
        if let Some(s) = old.get_mut("settings").and_then(|s| s.as_object_mut()) {
            s.entry("burn_in_fraction").or_insert(serde_json::json!(0.5));
        }
        // Everything that affects a method's rounds must match; the methods themselves need not (each has its
        // own folder and random streams, so one may be resumed or added alone).
        let without_methods = |v: &serde_json::Value| {
            let mut v = v.clone();
            if let Some(s) = v.get_mut("settings").and_then(|s| s.as_object_mut()) {
                s.remove("methods");
            }
            v
        };
        flags::check_resume_stamp(&stamp_path, &without_methods(&old), &without_methods(&stamp))?;
    }
    write_json_atomic(&stamp_path, &stamp)?;

    let lcfg = cfg.loop_config();
    let per_round = (lcfg.birl.chains as u64).saturating_mul(lcfg.birl.burn_in as u64 + lcfg.birl.steps as u64);
    let total =
        [cfg.rounds as u64, cfg.methods.len() as u64, a.seeds].iter().fold(per_round, |t, &n| t.saturating_mul(n));
    let bar = Bar::new(total, "MCMC steps", g.quiet || g.json);
    let started = std::time::Instant::now();
    let seeds: Vec<u64> = (0..a.seeds).map(|k| g.seed + k).collect();
    let tests: Vec<Vec<MazeLayout>> = seeds.iter().map(|&seed| test_mazes(&base, &cfg, seed)).collect();
    // Every (seed, method) pair is an independent run with its own folder and random streams (derived from the
    // seed and the method only), so they run side by side: the results are the same as one after the other, and
    // the cores stay busy when one run's inner parallelism (two MCMC chains, the design's candidates) does not
    // fill them. The per-round lines may interleave; each names its seed and method.
    let jobs: Vec<(usize, Chooser)> = (0..seeds.len()).flat_map(|k| cfg.methods.iter().map(move |&m| (k, m))).collect();
    let one = |&(k, method): &(usize, Chooser)| -> Result<(MethodRun, Vec<PathBuf>)> {
        let seed = seeds[k];
        let seed_dir = if a.seeds == 1 { a.out.clone() } else { a.out.join(format!("seed-{seed}")) };
        let draw = match a.figures {
            FigureSel::All => true,
            FigureSel::First => k == 0,
            FigureSel::None => false,
        };
        let mut figures = Vec::new();
        let dir = seed_dir.join(method.name());
        let rounds_path = dir.join("rounds.jsonl");
        let mut resume: Vec<RoundRecord> = Vec::new();
        if a.resume && rounds_path.exists() {
            for r in edirl_mdp::io::read_json_lines::<MazeRound>(&rounds_path)? {
                resume.push(RoundRecord {
                    round: r.round,
                    env: r.env,
                    chosen_regret: Some(r.regret),
                    demonstrations: r.demonstrations,
                    posterior: r.posterior,
                    design_seconds: r.design_seconds,
                    inference_seconds: r.inference_seconds,
                });
            }
            bar.0.inc(per_round.saturating_mul(resume.len() as u64));
        }
        let mut lines: Vec<String> = Vec::new();
        let mut on_round = |r: &MazeRound| -> std::result::Result<(), String> {
            lines.push(serde_json::to_string(r).map_err(|e| e.to_string())?);
            write_atomic(&rounds_path, (lines.join("\n") + "\n").as_bytes()).map_err(|e| e.to_string())?;
            if draw {
                let f = round_figures(&dir, &base, r).map_err(|e| format!("{e:#}"))?;
                figures.extend(f);
            }
            if !g.quiet && !g.json {
                bar.0.suspend(|| {
                    let beta = r.posterior.beta_mean.map_or(String::new(), |b| format!(" beta {b:.1}"));
                    eprintln!(
                        "seed {seed} {:>5} round {}: goals {}/{} lava {}/{} loss {:.4} regret {:.4} R-hat {:.2} ESS {:.0} acc {:.2}{beta}",
                        method.name(),
                        r.round,
                        r.goals_recovered,
                        base.cells_of(edirl_envs::maze::Cell::Goal).len(),
                        r.lava_identified,
                        base.cells_of(edirl_envs::maze::Cell::Lava).len(),
                        r.test_loss,
                        r.regret,
                        r.posterior.rhat_max,
                        r.posterior.ess_min,
                        r.posterior.acceptance
                    )
                });
            }
            Ok(())
        };
        let run = run_method(&base, &cfg, method, seed, &tests[k], &resume, &bar, &mut on_round)
            .map_err(|e| anyhow!("seed {seed}, method {}: {e}", method.name()))?;
        if draw {
            let panels: Vec<RoundPanel> = run
                .rounds
                .iter()
                .map(|r| RoundPanel {
                    label: format!("round {}", r.round),
                    maze: parse_maze_id(&base, &r.env).expect("recorded ids parse"),
                    trajectories: r.demonstrations.iter().map(states).collect(),
                    mean: r.posterior.mean.clone(),
                    sd: Some(r.posterior.sd.clone()),
                })
                .collect();
            let p = seed_dir.join(format!("{}.png", method.name()));
            rounds_figure_png(
                &p,
                &format!("{} on the {} maze (seed {seed})", method_title(method), a.layout),
                &panels,
            )?;
            figures.push(p);
        }
        Ok((run, figures))
    };
    let done: Vec<Result<(MethodRun, Vec<PathBuf>)>> = jobs.par_iter().map(one).collect();
    let mut runs: Vec<Vec<MethodRun>> = seeds.iter().map(|_| Vec::new()).collect();
    let mut figures = Vec::new();
    // In job order, so the first error reported is the first (seed, method) that failed.
    for (&(k, _), res) in jobs.iter().zip(done) {
        let (run, f) = res?;
        runs[k].push(run);
        figures.extend(f);
    }
    bar.finish();
    let agg = aggregate(&runs);
    let summary = Summary { layout: &a.layout, settings: &cfg, seeds, runs, aggregate: agg };
    let summary_path = a.out.join("summary.json");
    write_json_atomic(&summary_path, &summary)?;
    if g.json {
        return crate::print_json(&summary.aggregate);
    }
    if !g.quiet {
        let inferred = cfg.infer_beta.is_some();
        let beta_head = if inferred { format!(" {:>14}", "beta") } else { String::new() };
        println!(
            "{:>6} {:>5} {:>14} {:>14} {:>16} {:>14}{beta_head}",
            "method", "round", "goals", "lava", "test loss", "regret"
        );
        for r in &summary.aggregate {
            let beta = r.beta.map_or(String::new(), |(m, se)| format!(" {m:>7.1} ± {se:<4.1}"));
            println!(
                "{:>6} {:>5} {:>7.2} ± {:<4.2} {:>7.2} ± {:<4.2} {:>8.4} ± {:<6.4} {:>7.3} ± {:<4.3}{beta}",
                r.method.name(),
                r.round,
                r.goals_recovered.0,
                r.goals_recovered.1,
                r.lava_identified.0,
                r.lava_identified.1,
                r.test_loss.0,
                r.test_loss.1,
                r.regret.0,
                r.regret.1
            );
        }
        println!(
            "({} seed(s); mean ± standard error; {:.1} s)",
            summary.aggregate.first().map_or(0, |r| r.seeds),
            started.elapsed().as_secs_f64()
        );
        if !figures.is_empty() {
            println!("figures:");
            for f in figures
                .iter()
                .filter(|p| p.extension().is_some_and(|e| e == "png") && !p.to_string_lossy().contains("round-"))
            {
                println!("  {}", f.display());
            }
            println!("  (and per-round mazes and heatmaps in {}/<method>/)", a.out.display());
        }
        println!("results: {}", summary_path.display());
    }
    Ok(())
}
