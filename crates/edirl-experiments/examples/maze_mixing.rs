//! Mixing of the BIRL sampler on maze posteriors at `edirl maze`'s budget per round (2 chains, kept states thinned
//! to 2,500 per chain; by default the authors' 100,000 steps with half burn-in, `steps=` and `burn=` for others,
//! e.g. `steps=300000 burn=0.25`, `edirl maze`'s default), against a run ten times
//! longer. Prints per scenario: the largest rank-normalised split R-hat and the smallest bulk ESS over all
//! coordinates and over the coordinates the data can inform, the largest distance of the posterior mean from the
//! reference run's, and the wall time.
//!
//!     cargo run --release -p edirl-experiments --example maze_mixing -- [gaussian|grid] [seeds] [reference] [steps=N] [burn=F] [scenario=K]
//!
//! `reference` also runs the ten-times-longer reference (with the Gaussian kernel) and reports mean errors.

use edirl_birl::diagnostics::{bulk_ess, rank_rhat};
use edirl_birl::prior::MoveKind;
use edirl_birl::{run_birl, seed, BirlConfig, BoltzmannExpert, Likelihood, Proposal, Trajectory};
use edirl_envs::maze::{MazeLayout, N_ACTIONS};
use edirl_experiments::maze::{maze_id, MazeConfig};
use edirl_mdp::{point_mass, Transitions};
use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let kind = match args.first().map(String::as_str) {
        Some("grid") => MoveKind::Grid,
        _ => MoveKind::Gaussian,
    };
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(3);
    let reference = args.iter().any(|a| a == "reference");
    // `blocks=P`: the block move's probability (`Proposal::block_prob`; 0 is the per-coordinate move alone).
    let block_prob: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("blocks="))
        .map_or(Proposal::default().block_prob, |p| p.parse().expect("blocks=P"));
    let base = MazeLayout::original();
    let (ns, gamma) = (base.n_states(), 0.9);
    let truth = base.reward(1.0, -1.0);
    let expert = BoltzmannExpert { beta: 30.0, horizon: 18 };
    let init = point_mass(ns, base.start_state());
    // `steps=N`: MCMC steps per round over both chains (default 100,000, the authors'); `burn=F`: the share of
    // each chain spent in burn-in (default 1/2, the authors'). `edirl maze` defaults to `steps=300000 burn=0.25`.
    // The split is `edirl maze`'s own (`MazeConfig::loop_config`), and bad values get its messages. The reference
    // keeps ten times as many steps.
    let mcmc_steps: usize =
        args.iter().find_map(|a| a.strip_prefix("steps=")).map_or(100_000, |n| n.parse().expect("steps=N"));
    let burn_in_fraction: f64 =
        args.iter().find_map(|a| a.strip_prefix("burn=")).map_or(0.5, |f| f.parse().expect("burn=F"));
    let budget = MazeConfig { mcmc_steps, burn_in_fraction, chains: 2, ..Default::default() };
    if let Err(e) = budget.validate() {
        eprintln!("maze_mixing: {e}");
        std::process::exit(2);
    }
    let birl = budget.loop_config().birl;
    let (burn_in, kept) = (birl.burn_in, birl.steps);
    // `edirl maze`'s settings (likelihood inverse temperature 20, 2 chains, the burn-in above) with the kernel and
    // kept steps of this run, thinned to 2,500 states per chain.
    let cfg = |steps_per_chain: usize, kind: MoveKind| BirlConfig {
        steps: steps_per_chain,
        thin: steps_per_chain.div_ceil(2_500),
        proposal: Proposal { kind, block_prob, ..Default::default() },
        ..birl.clone()
    };
    println!("kernel {kind:?}, block_prob {block_prob}, {burn_in} burn-in + {kept} kept steps per chain");
    println!("scenario seed | all coords: max R-hat, min ESS | informed coords (n): max R-hat, min ESS | max |mean - ref| | seconds");
    // `scenario=K`: run only scenario K (0 or 1).
    let only: Option<usize> =
        args.iter().find_map(|a| a.strip_prefix("scenario=")).map(|k| k.parse().expect("scenario=K"));
    for scenario in (0..2).filter(|&k| only.is_none_or(|o| o == k)) {
        for s in 0..seeds {
            let mut rng = seed::rng(s, 77);
            // Scenario 0: the base maze, 2 trajectories (round 1 of `fixed`). Scenario 1: the base maze and two
            // random obstacle mazes, 2 trajectories each (a round-3 posterior of `ed` or `dr`).
            let mut mazes = vec![base.clone()];
            if scenario == 1 {
                while mazes.len() < 3 {
                    let m = base.random_nonblocking(0.2, &mut rng);
                    if m.reachable_goal() {
                        mazes.push(m);
                    }
                }
            }
            let mut ts: HashMap<String, Arc<Transitions>> = HashMap::new();
            let mut demos: Vec<Trajectory> = Vec::new();
            for m in &mazes {
                let id = maze_id(&base, m);
                let t = Arc::new(m.transitions(0.0));
                demos.extend(expert.demonstrate(&id, &t, &truth, gamma, &init, 2, &mut rng));
                ts.insert(id.0.clone(), t);
            }
            let lik = Likelihood::new(gamma, ns, N_ACTIONS, &demos, |id| Ok(ts[&id.0].clone())).unwrap();
            let informed = lik.relevant_states();
            let t0 = Instant::now();
            let res = run_birl(&lik, &cfg(kept, kind), None, seed::derive(s, 1), &()).unwrap();
            let secs = t0.elapsed().as_secs_f64();
            if let Ok(dir) = std::env::var("MIXING_DUMP") {
                // One CSV per chain: a kept state per line (for offline analysis).
                for (c, ch) in res.chains.iter().enumerate() {
                    let text: String = ch
                        .samples
                        .iter()
                        .map(|x| x.iter().map(|v| format!("{v:.5}")).collect::<Vec<_>>().join(",") + "\n")
                        .collect();
                    std::fs::write(format!("{dir}/s{scenario}_seed{s}_chain{c}.csv"), text).expect("dump");
                }
                let inf: String = informed.iter().map(|&b| if b { "1" } else { "0" }).collect::<Vec<_>>().join(",");
                std::fs::write(format!("{dir}/informed.csv"), inf).expect("dump");
            }
            let (mut worst_all, mut worst_inf) = ((1.0f64, f64::INFINITY), (1.0f64, f64::INFINITY));
            for k in 0..ns {
                let series: Vec<Vec<f64>> =
                    res.chains.iter().map(|c| c.samples.iter().map(|x| x[k]).collect()).collect();
                let refs: Vec<&[f64]> = series.iter().map(|x| x.as_slice()).collect();
                let (r, e) = (rank_rhat(&refs), bulk_ess(&refs));
                worst_all = (worst_all.0.max(r), worst_all.1.min(e));
                if informed[k] {
                    worst_inf = (worst_inf.0.max(r), worst_inf.1.min(e));
                }
            }
            let err = if reference {
                let long = run_birl(&lik, &cfg(10 * kept, MoveKind::Gaussian), None, seed::derive(s, 2), &()).unwrap();
                let e = res.summary.mean.iter().zip(&long.summary.mean).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                // The largest error in Monte Carlo standard errors (each coordinate's sd / sqrt(bulk ESS)): about
                // 2.5-3 over 49 coordinates if the errors are noise, more if the chain is biased.
                let z = (0..ns)
                    .filter(|&k| informed[k])
                    .map(|k| {
                        let series: Vec<Vec<f64>> =
                            res.chains.iter().map(|c| c.samples.iter().map(|x| x[k]).collect()).collect();
                        let refs: Vec<&[f64]> = series.iter().map(|x| x.as_slice()).collect();
                        let se = res.summary.sd[k] / bulk_ess(&refs).sqrt();
                        (res.summary.mean[k] - long.summary.mean[k]).abs() / se
                    })
                    .fold(0.0, f64::max);
                if let Ok(dir) = std::env::var("MIXING_DUMP") {
                    // The reference's mean and Monte Carlo standard error per coordinate.
                    let text: String = (0..ns)
                        .map(|k| {
                            let series: Vec<Vec<f64>> =
                                long.chains.iter().map(|c| c.samples.iter().map(|x| x[k]).collect()).collect();
                            let refs: Vec<&[f64]> = series.iter().map(|x| x.as_slice()).collect();
                            let se = long.summary.sd[k] / bulk_ess(&refs).sqrt();
                            format!("{},{}\n", long.summary.mean[k], se)
                        })
                        .collect();
                    std::fs::write(format!("{dir}/ref_s{scenario}_seed{s}_blocks{block_prob}.csv"), text)
                        .expect("dump");
                }
                format!("{e:.4}, {z:.1} se (ref R-hat {:.3}, ESS {:.0})", long.summary.rhat_max, long.summary.ess_min)
            } else {
                "-".into()
            };
            println!(
                "{scenario} {s} | {:.3} {:.0} | ({}) {:.3} {:.0} | {err} | {secs:.2}",
                worst_all.0,
                worst_all.1,
                informed.iter().filter(|&&x| x).count(),
                worst_inf.0,
                worst_inf.1
            );
        }
    }
}
