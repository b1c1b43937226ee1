//! `edirl`: environment design for inverse reinforcement learning, from the command line.
//!
//! Every command takes `--seed` (same seed, same output, whatever the thread count), `--json` for
//! machine-readable output on stdout, and `--quiet` to hide progress bars. Errors print one line naming the
//! file and the field (or the flag and its valid range) and exit with code 2.

mod bench;
mod commands;
mod flags;
mod maze_cmd;
mod progress;
mod random_mdp_cmd;
mod run;
mod session_cmd;

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "edirl", version, about = "Environment design for inverse reinforcement learning (ED-BIRL)")]
struct Cli {
    #[command(flatten)]
    global: Global,
    #[command(subcommand)]
    cmd: Cmd,
}

/// Options every command understands.
#[derive(Args, Clone, Copy)]
pub struct Global {
    /// Seed of every random stream.
    #[arg(long, global = true, default_value_t = 0)]
    pub seed: u64,
    /// Print machine-readable JSON on stdout.
    #[arg(long, global = true)]
    pub json: bool,
    /// No progress bars or chatter.
    #[arg(long, short, global = true)]
    pub quiet: bool,
}

#[derive(Subcommand)]
enum Cmd {
    /// Solve an MDP file: optimal values, Q-values and a greedy policy.
    Solve(commands::SolveArgs),
    /// Simulate a Boltzmann-rational expert and write its trajectories (JSON Lines).
    Demo(commands::DemoArgs),
    /// Multi-environment Bayesian IRL: demonstrations -> posterior summary (and samples).
    Birl(commands::BirlArgs),
    /// Maximin environment design: belief + environment set -> chosen environment and its regret.
    Design(commands::DesignArgs),
    /// The paper's discrete maze experiment: ED-BIRL vs domain randomisation vs the fixed maze, with figures.
    Maze(maze_cmd::MazeArgs),
    /// The paper's random-MDP robustness experiment (Figure 4): loss over rounds and against test variation.
    RandomMdp(random_mdp_cmd::RandomMdpArgs),
    /// Environment design with a person in the loop: session folders on disk.
    Session(session_cmd::SessionArgs),
    /// A local web page where a person demonstrates in the maze the learner proposes.
    Serve(session_cmd::ServeArgs),
    /// A whole ED-BIRL / domain-randomisation / fixed-environment run from a config file (or the built-in
    /// maze default).
    Run(run::RunArgs),
    /// Time the kernels and print a Markdown table (see docs/benchmarks.md).
    Bench(bench::BenchArgs),
    /// Expert policies for the continuous tasks (point-mass maze, Hopper, HalfCheetah, Swimmer, Ant, Walker2d):
    /// train with PPO, export demonstrations. Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Expert(edirl_mujoco::cli::ExpertCommand),
    /// Expert policies for the continuous tasks (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Expert {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// Adversarial IRL (state-only AIRL; AIRL-ME with several designs' demonstrations) on the continuous tasks:
    /// a learned reward from `expert rollouts` demonstrations. Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Airl(edirl_mujoco::airl_cli::AdversarialCommand),
    /// GAIL (the unshaped discriminator) on the continuous tasks, the imitation baseline. Needs `mujoco`.
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Gail(edirl_mujoco::airl_cli::AdversarialCommand),
    /// RIME (Chae et al. 2022), the robust-imitation baseline: one policy imitating several designs' experts with
    /// weight-shared discriminators and a min-over-experts reward. Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Rime(edirl_mujoco::rime_cli::RimeCommand),
    /// Scores a learned reward (a fresh PPO on it in every design, then its true return) or deploys a policy
    /// (GAIL, BC) in every design; normalised scores against per-design levels. Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    Evaluate(edirl_mujoco::eval_cli::EvaluateArgs),
    /// Behavioural cloning on the continuous tasks, the imitation baseline. Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Bc(edirl_mujoco::eval_cli::BcCommand),
    /// The paper's continuous experiment: ED-AIRL vs DR-AIRL vs AIRL (and GAIL, BC, RIME) on the maze or a MuJoCo task,
    /// Table 1 / Table 3 layout, selection and budget figures; resumable units of work. Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    Continuous(edirl_mujoco::continuous::ContinuousArgs),
    /// The units of work of a `continuous` output folder: list them, or run them (all, or one for an outside
    /// scheduler). Needs the `mujoco` feature.
    #[cfg(feature = "mujoco")]
    #[command(subcommand)]
    Units(edirl_mujoco::continuous::UnitsCommand),
    /// The paper's continuous experiment (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Continuous {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// Units of work of a continuous experiment (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Units {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// Scores learned rewards and policies on the continuous tasks (needs MuJoCo: switched off in this build).
    #[cfg(not(feature = "mujoco"))]
    Evaluate {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// Behavioural cloning on the continuous tasks (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Bc {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// Adversarial IRL on the continuous tasks (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Airl {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// GAIL on the continuous tasks (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Gail {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
    /// RIME on the continuous tasks (needs MuJoCo: this build has it switched off).
    #[cfg(not(feature = "mujoco"))]
    Rime {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
        args: Vec<String>,
    },
}

fn main() -> ExitCode {
    // A bug must not dump a backtrace on a user: one line, then exit 101.
    std::panic::set_hook(Box::new(|info| {
        let msg = edirl_core::panic_message(info.payload());
        // `edirl ... | head` closes the pipe early; that is not an error (Rust ignores SIGPIPE, so println!
        // panics instead of the process ending quietly).
        if msg.contains("Broken pipe") {
            std::process::exit(0);
        }
        let at = info.location().map(|l| format!(" at {}:{}", l.file(), l.line())).unwrap_or_default();
        eprintln!("edirl: internal error{at}: {msg} (please report this)");
    }));
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            match e.kind() {
                ErrorKind::DisplayHelp
                | ErrorKind::DisplayVersion
                | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => e.exit(),
                // Bad flags: one line and exit 2, like every other input error.
                _ => {
                    eprintln!("edirl: {}", flags::one_line(&e.to_string()));
                    return ExitCode::from(2);
                }
            }
        }
    };
    let g = cli.global;
    // `serve` blocks in its web server for good; its handlers' parallel work must find the pool's workers free.
    let res =
        if matches!(cli.cmd, Cmd::Serve(_)) { dispatch(cli.cmd, g) } else { on_a_worker(|| dispatch(cli.cmd, g)) };
    match res {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("edirl: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::from(2)
        }
    }
}

/// Run `f` on a worker of a rayon pool (`RAYON_NUM_THREADS` threads, or one per core), not on the main thread.
///
/// Why: a parallel iterator called from outside a pool hands its whole job to a worker and puts the caller to
/// sleep until it is done, at every call; called from a worker it runs its first part in place and hands off
/// only what idle workers steal. Training calls them many times a second (PPO steps its environments in
/// parallel), and on this project's virtual machines each hand-off to a sleeping core costs a wake-up: an expert
/// unit alone with `RAYON_NUM_THREADS=1` (as a Ray task runs it) took 23-28 s from the main thread against 10 s
/// inside the local executor's pool (docs/benchmarks.md, "Units on Ray").
fn on_a_worker<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    // The main thread's stack size, so that nothing that ran there before runs short now.
    match rayon::ThreadPoolBuilder::new().stack_size(8 << 20).build() {
        Ok(pool) => pool.install(f),
        Err(_) => f(),
    }
}

fn dispatch(cmd: Cmd, g: Global) -> anyhow::Result<()> {
    match cmd {
        Cmd::Solve(a) => commands::solve(a, g),
        Cmd::Demo(a) => commands::demo(a, g),
        Cmd::Birl(a) => commands::birl(a, g),
        Cmd::Design(a) => commands::design(a, g),
        Cmd::Maze(a) => maze_cmd::maze(a, g),
        Cmd::RandomMdp(a) => random_mdp_cmd::random_mdp(a, g),
        Cmd::Session(a) => session_cmd::session(a, g),
        Cmd::Serve(a) => session_cmd::serve(a, g),
        Cmd::Run(a) => run::run(a, g),
        Cmd::Bench(a) => bench::bench(a, g),
        #[cfg(feature = "mujoco")]
        Cmd::Expert(c) => edirl_mujoco::cli::run_expert_with(c, g.seed, g.quiet).map_err(anyhow::Error::msg),
        #[cfg(feature = "mujoco")]
        Cmd::Airl(c) => {
            edirl_mujoco::airl_cli::run_adversarial(c, edirl_mujoco::airl_cli::Kind::Airl, g.seed, g.quiet, g.json)
                .map_err(anyhow::Error::msg)
        }
        #[cfg(feature = "mujoco")]
        Cmd::Gail(c) => {
            edirl_mujoco::airl_cli::run_adversarial(c, edirl_mujoco::airl_cli::Kind::Gail, g.seed, g.quiet, g.json)
                .map_err(anyhow::Error::msg)
        }
        #[cfg(feature = "mujoco")]
        Cmd::Rime(c) => edirl_mujoco::rime_cli::run_rime(c, g.seed, g.quiet, g.json).map_err(anyhow::Error::msg),
        #[cfg(feature = "mujoco")]
        Cmd::Evaluate(a) => {
            edirl_mujoco::eval_cli::run_evaluate(a, g.seed, g.quiet, g.json).map_err(anyhow::Error::msg)
        }
        #[cfg(feature = "mujoco")]
        Cmd::Bc(c) => edirl_mujoco::eval_cli::run_bc(c, g.seed, g.quiet, g.json).map_err(anyhow::Error::msg),
        #[cfg(feature = "mujoco")]
        Cmd::Continuous(a) => {
            edirl_mujoco::continuous::stop_gracefully_on_ctrl_c();
            edirl_mujoco::continuous::run_continuous(a, g.seed, g.quiet, g.json).map_err(anyhow::Error::msg)
        }
        #[cfg(feature = "mujoco")]
        Cmd::Units(c) => {
            edirl_mujoco::continuous::stop_gracefully_on_ctrl_c();
            edirl_mujoco::continuous::run_units(c, g.quiet).map_err(anyhow::Error::msg)
        }
        #[cfg(not(feature = "mujoco"))]
        Cmd::Continuous { .. } => Err(no_mujoco("continuous")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Units { .. } => Err(no_mujoco("units")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Evaluate { .. } => Err(no_mujoco("evaluate")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Bc { .. } => Err(no_mujoco("bc")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Expert { .. } => Err(no_mujoco("expert")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Airl { .. } => Err(no_mujoco("airl")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Gail { .. } => Err(no_mujoco("gail")),
        #[cfg(not(feature = "mujoco"))]
        Cmd::Rime { .. } => Err(no_mujoco("rime")),
    }
}

#[cfg(not(feature = "mujoco"))]
fn no_mujoco(cmd: &str) -> anyhow::Error {
    anyhow::anyhow!(
        "{cmd}: this edirl was built without MuJoCo; run `bash scripts/setup-mujoco.sh`, then \
         `cargo run --release -p edirl-cli --features mujoco -- {cmd} ...`"
    )
}

/// Print a value as pretty JSON on stdout.
pub fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

/// Resolve `p` relative to `base`'s folder unless it is absolute.
pub fn relative_to(base: &std::path::Path, p: &std::path::Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.parent().map(|d| d.join(p)).unwrap_or_else(|| p.to_path_buf())
    }
}
