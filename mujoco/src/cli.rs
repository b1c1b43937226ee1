//! The `expert` commands (train a PPO expert on one design, export its demonstrations), as a library so that
//! both the `edirl-mujoco` binary and the main `edirl` binary (`edirl expert ...`) can embed them.
//!
//! Embedding: put [`ExpertCommand`] under a subcommand of your own clap parser and call [`run_expert`] with your
//! global seed:
//!
//! ```no_run
//! #[derive(clap::Parser)]
//! struct Cli {
//!     #[arg(long, global = true, default_value_t = 0)]
//!     seed: u64,
//!     #[command(subcommand)]
//!     cmd: Top,
//! }
//! #[derive(clap::Subcommand)]
//! enum Top {
//!     #[command(subcommand)]
//!     Expert(edirl_mujoco::cli::ExpertCommand),
//! }
//! let cli = <Cli as clap::Parser>::parse();
//! let Top::Expert(cmd) = cli.cmd;
//! if let Err(e) = edirl_mujoco::cli::run_expert(cmd, cli.seed) {
//!     eprintln!("error: {e}");
//!     std::process::exit(2);
//! }
//! ```
//!
//! [`run_expert`] never exits the process and prints nothing to stdout; progress and summaries go to stderr.
//!
//! ```text
//! edirl expert train --task swimmer --design ../../shared/data/reference-env-sets/swimmer/demo.json:3 --out DIR
//! edirl expert rollouts --policy DIR/policy.json --task swimmer --design base -n 10 --out demos.jsonl
//! ```
//!
//! Tasks: the MuJoCo tasks of [`Task`](crate::Task) (1000-step episodes,
//! [`EnvOptions::default`](crate::EnvOptions::default)) and `maze`, the continuous point-mass maze
//! ([`crate::pointmaze`], 250-step episodes; the reference's training time-limit noise of ±10 steps is not applied).
//! Per-task PPO defaults: [`ExpertTask::ppo_defaults`].
//!
//! # Demonstration format (`expert rollouts --out FILE.jsonl`)
//!
//! JSON Lines, one episode per line, exactly `-n` episodes (no filtering by return):
//!
//! ```text
//! {"task": "swimmer", "design": "SET:ID", "obs": [[f32...]...], "acts": [[f32...]...], "rewards": [f64...],
//!  "terminated": bool, "return": f64}
//! ```
//!
//! `obs` has `len(acts) + 1` rows: the reset observation, then the observation after every step (the last one is
//! the final observation, also when the episode was truncated). `acts` are the actions sent to the environment
//! (policy mean by default, a Gaussian sample with `--stochastic`; clipped to the action box). `rewards[t]` follows
//! `acts[t]`; `terminated` is true if the episode ended by termination (not by the time limit); `return` is the sum
//! of `rewards`.
//!
//! `--npz FILE.npz` additionally writes the `imitation` library's `TrajectoryWithRew` layout (as
//! `imitation.data.types.save` / `np.savez`): `obs` `<f4 [sum(len+1), obs_dim]`, `acts` `<f4 [sum(len), act_dim]`,
//! `rews` `<f8 [sum(len)]`, `terminal` `|b1 [n]`, `indices` `<i8 [n-1]` (cumulative sums of the episode lengths
//! `len(acts)` except the last). `infos` is omitted (it would be a pickled object array).
//!
//! The commands live in `src/expert/` (one file per sub-command); this module re-exports them at their
//! documented path `edirl_mujoco::cli`.

pub(crate) use crate::expert::{parse_design_spec, parse_maze_design_spec, set_design_keys};
pub use crate::expert::{run_expert, run_expert_with, ExpertCommand, ExpertTask};
