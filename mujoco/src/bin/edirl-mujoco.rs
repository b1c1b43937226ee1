//! `edirl-mujoco`: expert training and demonstration export for the MuJoCo tasks and the point-mass maze.
//!
//! A thin wrapper over [`edirl_mujoco::cli`] (the same commands as `edirl expert ...`); see that module for the
//! arguments and the demonstration format.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use edirl_mujoco::cli::{run_expert, ExpertCommand};

#[derive(Parser)]
#[command(name = "edirl-mujoco", about = "MuJoCo tasks of edirl: expert training and demonstrations")]
struct Cli {
    /// Seed of every random stream (as `edirl --seed`).
    #[arg(long, global = true, default_value_t = 0)]
    seed: u64,
    #[command(subcommand)]
    cmd: Top,
}

#[derive(Subcommand)]
enum Top {
    /// Expert policies: train with PPO, export demonstrations.
    #[command(subcommand)]
    Expert(ExpertCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let Top::Expert(cmd) = cli.cmd;
    match run_expert(cmd, cli.seed) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line, like the main `edirl` binary: bad input exits with 2.
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}
