//! `edirl session ...` and `edirl serve`: environment design with a person in the loop.

use crate::progress::Bar;
use crate::{print_json, Global};
use anyhow::{anyhow, bail, Result};
use clap::{Args, Subcommand};
use edirl_birl::trajectory::parse_trajectories;
use edirl_envs::maze::{load_maze, MazeLayout};
use edirl_envset::{load_env_set, EnvId};
use edirl_mdp::io::load_mdp;
use edirl_session::{read_capped, read_settings, Session, SessionError, Source};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum SessionCmd {
    /// Create a session folder: a maze (preset or file) or an MDP with an environment set, settings, a seed.
    New(NewArgs),
    /// Infer the reward from every demonstration so far and propose the next environment.
    Propose(DirArg),
    /// Record demonstrations (JSON Lines trajectory file, one or more lines): all of them, or none if any
    /// line is invalid.
    Observe(ObserveArgs),
    /// Rounds so far, the current proposal and posterior summary (writes the heatmap for mazes).
    Status(DirArg),
}

#[derive(Args)]
pub struct SessionArgs {
    #[command(subcommand)]
    pub cmd: SessionCmd,
}

#[derive(Args)]
pub struct DirArg {
    pub dir: PathBuf,
}

#[derive(Args)]
pub struct NewArgs {
    pub dir: PathBuf,
    /// A maze: `original`, `lava-bars` or a maze file.
    #[arg(long, conflicts_with_all = ["mdp", "env_set"])]
    pub maze: Option<String>,
    /// An MDP file (with --env-set).
    #[arg(long, requires = "env_set")]
    pub mdp: Option<PathBuf>,
    #[arg(long)]
    pub env_set: Option<PathBuf>,
    /// Settings (JSON; the fields of `SessionSettings`: birl, design_samples, design, candidates, evi, method,
    /// info, expert).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How the next environment is chosen (overrides the settings file's `method`): ed (maximin regret, the
    /// default), info (expected information gain about the reward), dr (random), fixed (always the base).
    #[arg(long, value_enum)]
    pub method: Option<SessionMethod>,
    /// Maze lava reward (the paper: -1; the authors' code: -10).
    #[arg(long, allow_hyphen_values = true, default_value_t = -1.0)]
    pub lava: f64,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SessionMethod {
    Ed,
    Info,
    Dr,
    Fixed,
}

#[derive(Args)]
pub struct ObserveArgs {
    pub dir: PathBuf,
    /// Trajectory file (JSON Lines).
    #[arg(long, required_unless_present = "simulate")]
    pub trajectory: Option<PathBuf>,
    /// Record it as recorded in this environment (default: the id in the file).
    #[arg(long)]
    pub env: Option<String>,
    /// Ask the simulated expert instead of reading a file.
    #[arg(long, conflicts_with = "trajectory")]
    pub simulate: bool,
}

#[derive(Args)]
pub struct ServeArgs {
    pub dir: PathBuf,
    /// Address to listen on (loopback by default; any other address is reachable from other machines, and the
    /// server has no authentication: a warning is printed).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: String,
}

pub fn session(a: SessionArgs, g: Global) -> Result<()> {
    match a.cmd {
        SessionCmd::New(n) => {
            let mut settings = read_settings(n.config.as_deref())?;
            if let Some(m) = n.method {
                settings.method = match m {
                    SessionMethod::Ed => edirl_design::Chooser::Ed,
                    SessionMethod::Info => edirl_design::Chooser::Info,
                    SessionMethod::Dr => edirl_design::Chooser::Dr,
                    SessionMethod::Fixed => edirl_design::Chooser::Fixed,
                };
            }
            let s = match (&n.maze, &n.mdp, &n.env_set) {
                (Some(m), None, None) => {
                    let maze = match m.as_str() {
                        "original" => MazeLayout::original(),
                        "lava-bars" | "lava_bars" => MazeLayout::lava_bars(),
                        path => load_maze(std::path::Path::new(path))?,
                    };
                    Session::create_maze(&n.dir, &maze, 1.0, n.lava, 0.0, settings, g.seed)?
                }
                (None, Some(mdp), Some(set)) => {
                    Session::create_files(&n.dir, &load_mdp(mdp, false)?, &load_env_set(set)?, settings, g.seed)?
                }
                _ => bail!("give --maze NAME, or --mdp FILE with --env-set FILE"),
            };
            if g.json {
                return print_json(
                    &serde_json::json!({"dir": s.dir, "n_states": s.n_states(), "n_actions": s.n_actions()}),
                );
            }
            if !g.quiet {
                println!(
                    "created session {} ({} states, {} actions); next: edirl session propose {}",
                    s.dir.display(),
                    s.n_states(),
                    s.n_actions(),
                    s.dir.display()
                );
            }
        }
        SessionCmd::Propose(d) => {
            let s = Session::open(&d.dir)?;
            let b = &s.config.birl;
            // Demonstrations recorded meanwhile (e.g. by `edirl serve` on the same folder) supersede a run:
            // start again with them, a few times at most.
            let mut attempt = 0;
            let p = loop {
                let bar = Bar::new((b.chains * (b.burn_in + b.steps)) as u64, "MCMC", g.quiet || g.json);
                let res = s.propose(&bar);
                bar.finish();
                match res {
                    Err(SessionError::Superseded) if attempt < 3 => {
                        attempt += 1;
                        if !g.quiet {
                            eprintln!("new demonstrations arrived during inference; starting again with them");
                        }
                    }
                    other => break other?,
                }
            };
            if g.json {
                return print_json(&p);
            }
            println!(
                "round {}: demonstrate in environment `{}` (Bayesian regret {:.4}; {} demonstrations so far)",
                p.round, p.env, p.regret, p.n_demos
            );
            if let Some(m) = &p.maze {
                println!("{}", m.join("\n"));
                println!("picture: {}", s.dir.join("proposal.png").display());
            }
        }
        SessionCmd::Observe(o) => {
            let s = Session::open(&o.dir)?;
            let path = o.trajectory.clone().unwrap_or_else(|| PathBuf::from("(simulated)"));
            // The file is read and parsed once; the session validates every line before recording any.
            let (trajs, lines) = if o.simulate {
                (vec![s.simulate()?], vec![1])
            } else {
                let text = read_capped(&path)?;
                let lines: Vec<usize> =
                    text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()).map(|(i, _)| i + 1).collect();
                (parse_trajectories(&path, &text)?, lines)
            };
            if trajs.is_empty() {
                bail!("{}: no trajectory in the file", path.display());
            }
            let items = trajs
                .into_iter()
                .map(|mut t| {
                    if let Some(e) = &o.env {
                        t.env = EnvId(e.clone());
                    }
                    (t, None)
                })
                .collect();
            let source = if o.simulate { Source::Simulated } else { Source::File };
            let out = s.observe_all(items, source).map_err(|e| match e {
                SessionError::Demo { index, message } => {
                    let line = lines.get(index).copied().unwrap_or(index + 1);
                    anyhow!("{}: line {line}: {message} (nothing was recorded)", path.display())
                }
                e => e.into(),
            })?;
            if g.json {
                return print_json(&out);
            }
            for r in &out {
                println!(
                    "{} demonstration {} in `{}` (round {})",
                    if r.duplicate { "already had" } else { "recorded" },
                    r.record.id,
                    r.record.trajectory.env,
                    r.record.round
                );
            }
        }
        SessionCmd::Status(d) => {
            let s = Session::open(&d.dir)?;
            let st = s.status()?;
            if let (Some(base), Some(p)) = (s.maze(), &st.posterior) {
                edirl_session::write_posterior_figures(&s.dir, base, p)?;
            }
            if g.json {
                return print_json(&st);
            }
            println!(
                "{} rounds, {} demonstrations{}",
                st.rounds,
                st.n_demos,
                if st.stale { " (new demonstrations: run `propose` to update)" } else { "" }
            );
            if let Some(p) = &st.proposal {
                println!("current proposal: round {}, environment `{}`, regret {:.4}", p.round, p.env, p.regret);
            }
            match &st.posterior {
                Some(p) => {
                    println!(
                        "posterior: {} samples, acceptance {:.2}, max R-hat {:.3}, min ESS {:.0}",
                        p.n_samples, p.acceptance, p.rhat_max, p.ess_min
                    );
                    if s.maze().is_some() {
                        println!("heatmap: {}", s.dir.join("posterior-mean.png").display());
                    } else {
                        println!("{:>6} {:>8} {:>8}", "state", "mean", "sd");
                        for (i, (m, sd)) in p.mean.iter().zip(&p.sd).enumerate() {
                            println!("{i:>6} {m:>8.3} {sd:>8.3}");
                        }
                    }
                }
                None => println!("posterior: none yet (the prior)"),
            }
        }
    }
    Ok(())
}

pub fn serve(a: ServeArgs, g: Global) -> Result<()> {
    let s = Session::open(&a.dir)?;
    if s.maze().is_none() {
        bail!(
            "{}: the web page needs a maze session (use the `edirl session` commands for other problems)",
            a.dir.display()
        );
    }
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().worker_threads(2).build()?;
    let quiet = g.quiet;
    rt.block_on(edirl_server::serve(s, &a.bind, |addr| {
        // Shown even with --quiet: it is about who can reach the server.
        if let Some(w) = edirl_server::bind_warning(addr) {
            eprintln!("edirl: {w}");
        }
        if !quiet {
            println!("serving {} on http://{addr}/ (Ctrl-C to stop)", a.dir.display());
        }
    }))
    .map_err(|e| anyhow!("--bind {}: {e}", a.bind))
}
