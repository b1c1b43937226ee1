//! `edirl bench`: times the kernels named in the tabular issue and prints a Markdown table with the reference
//! code's numbers beside ours (from `reference-tabular.md`, measured once on a loaded machine of this kind, not
//! beside this run: the ratio is not a side-by-side speed-up). Kernels run on one
//! thread unless the row says otherwise; each figure is the median over repeated batches.

use crate::Global;
use anyhow::Result;
use clap::Args;
use edirl_birl::likelihood::Likelihood;
use edirl_birl::mcmc::run_birl;
use edirl_birl::{seed, Belief, BirlConfig, BoltzmannExpert};
use edirl_design::extended_vi::EviState;
use edirl_design::{extended_value_iteration, score_candidates, EviOptions, PolishOptions, RegretOptions};
use edirl_envs::maze::{to_candidate_set, MazeLayout};
use edirl_envs::random_mdp::RandomMdp;
use edirl_envset::EnvId;
use edirl_mdp::{point_mass, policy_evaluation, q_values, value_iteration, EvalMethod, Policy, Transitions, ViOptions};
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Args)]
pub struct BenchArgs {
    /// Fewer repetitions (for a smoke test).
    #[arg(long)]
    pub quick: bool,
}

/// Median seconds per call of `f`, over `batches` batches sized to last about `target` each.
fn time<F: FnMut()>(mut f: F, target: Duration, batches: usize) -> f64 {
    // Calibrate.
    let mut n = 1usize;
    loop {
        let t = Instant::now();
        for _ in 0..n {
            f();
        }
        if t.elapsed() >= target / 4 || n >= 1 << 24 {
            break;
        }
        n *= 2;
    }
    let mut v: Vec<f64> = (0..batches)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..n {
                f();
            }
            t.elapsed().as_secs_f64() / n as f64
        })
        .collect();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

/// Exact `V*`: the greedy policy of value iteration to 1e-13, evaluated by an exact linear solve (and checked to
/// be optimal: no action improves on it beyond rounding).
fn exact_values(t: &Transitions, r: &[f64], gamma: f64) -> Vec<f64> {
    let policy = edirl_mdp::solve(t, r, gamma, ViOptions::with_tol(1e-13)).policy;
    let v = policy_evaluation(t, r, gamma, &Policy::Deterministic(policy), EvalMethod::Exact)
        .expect("I - gamma P is invertible for gamma < 1");
    let q = q_values(t, r, gamma, &v);
    let na = t.n_actions();
    for (s, row) in q.chunks_exact(na).enumerate() {
        let m = row.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        assert!(m - v[s] < 1e-10, "the reference values are not optimal at state {s}");
    }
    v
}

fn sup_error(v: &[f64], exact: &[f64]) -> f64 {
    v.iter().zip(exact).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
}

fn fmt(secs: f64) -> String {
    if secs < 1e-3 {
        format!("{:.2} µs", secs * 1e6)
    } else if secs < 1.0 {
        format!("{:.2} ms", secs * 1e3)
    } else {
        format!("{:.2} s", secs)
    }
}

struct Row {
    kernel: String,
    ours: f64,
    reference: Option<f64>,
    note: String,
}

pub fn bench(a: BenchArgs, g: Global) -> Result<()> {
    let (target, batches) = if a.quick { (Duration::from_millis(20), 3) } else { (Duration::from_millis(300), 7) };
    let single = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    let mut rows = Vec::new();
    let gamma = 0.9;

    // 1. Value iteration on a 40-state, 4-action dense random MDP: the default rule (Gauss-Seidel, sup-norm change)
    // and the span-bound rule (Jacobi), each with its measured error against the exact V*.
    let rm = RandomMdp::from_seed(40, 4, 1);
    let t40 = rm.transitions.clone();
    let r40 = rm.reward.clone();
    let exact40 = exact_values(&t40, &r40, gamma);
    // The span-bound tolerance whose guarantee gamma / (1 - gamma) * tol equals `tol`.
    let guaranteed = |tol: f64| tol * (1.0 - gamma) / gamma;
    let vi_rows = [
        (ViOptions::with_tol(1e-3), "tol 1e-3 (the reference's setting)", true),
        (ViOptions::span(1e-3), "span bounds, tol 1e-3 (the same guarantee)", true),
        (ViOptions::span(guaranteed(1e-3)), "span bounds, tol 1.1e-4 (guaranteed error <= 1e-3)", true),
        (ViOptions::with_tol(1e-8), "tol 1e-8", false),
        (ViOptions::span(guaranteed(1e-8)), "span bounds, tol 1.1e-9 (guaranteed error <= 1e-8)", false),
    ];
    for (opts, label, reference) in vi_rows {
        let mut v = vec![0.0; 40];
        let sweeps = value_iteration(&t40, &r40, gamma, opts, &mut v).sweeps;
        let err = sup_error(&v, &exact40);
        let secs = time(
            || {
                let mut v = vec![0.0; 40];
                black_box(value_iteration(&t40, &r40, gamma, opts, &mut v));
            },
            target,
            batches,
        );
        rows.push(Row {
            kernel: format!("value iteration, 40-state 4-action dense random MDP, from V = 0, {label}"),
            ours: secs,
            reference: reference.then_some(20.8e-3),
            note: format!("{sweeps} sweeps; error {err:.1e} (bound {:.1e})", opts.tol * gamma / (1.0 - gamma)),
        });
    }

    // 2. Value iteration on the 9x9 maze.
    let maze = MazeLayout::original();
    let tm = maze.transitions(0.0);
    let rmz = maze.reward(1.0, -1.0);
    for (tol, label) in [(1e-3, "tol 1e-3"), (1e-8, "tol 1e-8")] {
        let mut v = vec![0.0; 81];
        let sweeps = value_iteration(&tm, &rmz, gamma, ViOptions::with_tol(tol), &mut v).sweeps;
        let secs = time(
            || {
                let mut v = vec![0.0; 81];
                black_box(value_iteration(&tm, &rmz, gamma, ViOptions::with_tol(tol), &mut v));
            },
            target,
            batches,
        );
        rows.push(Row {
            kernel: format!("value iteration, 9x9 maze, 5 actions (sparse), from V = 0, {label}"),
            ours: secs,
            reference: (tol == 1e-3).then_some(54e-3),
            note: format!("{sweeps} sweeps"),
        });
    }

    // 3. Likelihood of 3 trajectories x 10 steps in one environment (one solve from scratch + 30 terms).
    let t40a = Arc::new(t40.clone());
    let expert = BoltzmannExpert { beta: 30.0, horizon: 10 };
    let mut rng = seed::rng(2, 0);
    let demos = expert.demonstrate(&EnvId("base".into()), &t40, &r40, gamma, &point_mass(40, 0), 3, &mut rng);
    let lik = Likelihood::new(gamma, 40, 4, &demos, |_| Ok(t40a.clone())).map_err(anyhow::Error::msg)?;
    let ll_exact = lik.log_likelihood(&r40, 20.0, ViOptions::with_tol(1e-13));
    let lik_rows = [
        (ViOptions::with_tol(1e-3), "tol 1e-3, as the reference", true),
        (ViOptions::span(guaranteed(1e-3)), "span bounds, tol 1.1e-4", true),
        (ViOptions::with_tol(1e-7), "tol 1e-7", false),
    ];
    for (opts, label, reference) in lik_rows {
        let err = (lik.log_likelihood(&r40, 20.0, opts) - ll_exact).abs();
        let secs = time(
            || {
                black_box(lik.log_likelihood(&r40, 20.0, opts));
            },
            target,
            batches,
        );
        rows.push(Row {
            kernel: format!("likelihood, 3 trajectories x 10 steps, 40-state random MDP (VI from scratch, {label})"),
            ours: secs,
            reference: reference.then_some(21.1e-3),
            note: format!("log-likelihood error {err:.1e} (exact {ll_exact:.4})"),
        });
    }

    // 4. 1,000 BIRL steps, one environment, 3 trajectories (warm-started VI inside).
    // Grid moves, as in the rows recorded in docs/benchmarks.md (the default kernel became Gaussian later).
    let cfg = BirlConfig {
        beta: 20.0,
        burn_in: 0,
        steps: 1000,
        chains: 1,
        adapt: false,
        proposal: edirl_birl::Proposal { kind: edirl_birl::prior::MoveKind::Grid, ..Default::default() },
        ..Default::default()
    };
    let reps = if a.quick { 1 } else { 5 };
    let secs = single.install(|| {
        time(
            || {
                black_box(run_birl(&lik, &cfg, None, 3, &()).expect("valid config"));
            },
            target,
            reps,
        )
    });
    // Accuracy inside the chain: the log-likelihood of every 50th kept state against an exact one (the prior's
    // log-density is 0 inside the box).
    let res = run_birl(&lik, &cfg, None, 3, &()).expect("valid config");
    let chain = &res.chains[0];
    let worst = chain
        .samples
        .iter()
        .zip(&chain.log_posterior)
        .step_by(50)
        .map(|(r, lp)| {
            let exact = lik.log_likelihood(r, cfg.beta, ViOptions::with_tol(1e-13));
            ((lp - exact) / exact).abs()
        })
        .fold(0.0, f64::max);
    rows.push(Row {
        kernel: "BIRL, 1,000 MCMC steps, 40-state random MDP, one environment, 3 trajectories".into(),
        ours: secs,
        reference: Some(20.9),
        note: format!(
            "one chain; {} policy evaluations and VI sweeps, {} accepted; log-likelihood relative error <= {worst:.0e}",
            chain.sweeps, chain.accepted
        ),
    });
    let tma = Arc::new(tm.clone());
    let mdemos = BoltzmannExpert { beta: 30.0, horizon: 18 }.demonstrate(
        &EnvId("base".into()),
        &tm,
        &rmz,
        gamma,
        &point_mass(81, maze.start_state()),
        3,
        &mut rng,
    );
    let mlik = Likelihood::new(gamma, 81, 5, &mdemos, |_| Ok(tma.clone())).map_err(anyhow::Error::msg)?;
    let secs = single.install(|| {
        time(
            || {
                black_box(run_birl(&mlik, &cfg, None, 3, &()).expect("valid config"));
            },
            target,
            reps,
        )
    });
    rows.push(Row {
        kernel: "BIRL, 1,000 MCMC steps, 9x9 maze, one environment, 3 trajectories x 18 steps".into(),
        ours: secs,
        reference: None,
        note: "one chain".into(),
    });

    // 5. One extended-VI sweep: 100 samples, 40 states x 21 choices.
    let mut rng = seed::rng(4, 0);
    let set = rm.demo_set(21, 0.5, &mut rng);
    let belief = Belief::new((0..100).map(|_| (0..40).map(|_| rand::Rng::random::<f64>(&mut rng)).collect()).collect())
        .map_err(anyhow::Error::msg)?;
    let mut st = EviState::new(&set, &belief, gamma, 1e-7);
    let secs = time(
        || {
            black_box(st.sweep());
        },
        target,
        batches,
    );
    rows.push(Row {
        kernel: "extended value iteration, one sweep, 40 states x 21 choices x 4 actions (dense), 100 samples".into(),
        ours: secs,
        reference: Some(1.11),
        note: String::new(),
    });

    // 5b. A whole extended-VI design (sweeps to their stop, exact re-scoring) without and with the polish step,
    // on the random-MDP experiment's demo set and on the maze's structured relaxation.
    let mut rng = seed::rng(6, 0);
    let rm50 = RandomMdp::from_seed(50, 4, 6);
    let set50 = rm50.demo_set(15, 0.5, &mut rng);
    let belief50 = Belief::new(
        (0..300)
            .map(|_| (0..50).map(|_| (rand::Rng::random::<f64>(&mut rng) * 10.0).round() / 10.0).collect())
            .collect(),
    )
    .map_err(anyhow::Error::msg)?;
    let mst = edirl_experiments::maze::maze_structure(&maze, 0.0);
    let belief81 = Belief::new(
        (0..750)
            .map(|_| (0..81).map(|_| (rand::Rng::random::<f64>(&mut rng) * 10.0).round() / 10.0).collect())
            .collect(),
    )
    .map_err(anyhow::Error::msg)?;
    let cases = [
        (
            "random-MDP demo set, 50 states x 15 choices x 4 actions (dense), 300 samples",
            &set50,
            &belief50,
            point_mass(50, 0),
        ),
        (
            "maze relaxation, 81 states x up to 17 choices x 5 actions (sparse), 750 samples",
            &mst.set,
            &belief81,
            point_mass(81, maze.start_state()),
        ),
    ];
    let design_reps = if a.quick { 1 } else { 3 };
    for (label, set, belief, init) in cases {
        for polish in [PolishOptions::OFF, PolishOptions::default()] {
            let opts = EviOptions { polish, ..Default::default() };
            let res = extended_value_iteration(set, belief, gamma, &init, opts);
            let secs = time(
                || {
                    black_box(extended_value_iteration(set, belief, gamma, &init, opts));
                },
                target,
                design_reps,
            );
            let note = match &res.polish {
                None => format!("{} sweeps ({:?}); regret {:.4}", res.sweeps, res.stop, res.regret),
                Some(p) => format!(
                    "{} sweeps; polish: {} passes, {} moves, {} exact regrets; regret {:.4} (extended VI alone {:.4})",
                    res.sweeps,
                    p.passes,
                    p.moves,
                    p.evaluated,
                    res.regret,
                    res.evaluated.iter().map(|e| e.1).fold(f64::NEG_INFINITY, f64::max)
                ),
            };
            rows.push(Row {
                kernel: format!(
                    "extended VI design {}, {label}, 2 threads",
                    if polish.enabled() { "with polish (default)" } else { "without polish" }
                ),
                ours: secs,
                reference: None,
                note,
            });
        }
    }

    // 6. Scoring 52 candidate mazes x 50 samples.
    let mut rng = seed::rng(5, 0);
    let mazes = maze.candidate_mazes(52, &[0.1, 0.2, 0.3], &mut rng);
    let cset = to_candidate_set(&mazes, 0.0).map_err(|e| anyhow::anyhow!("{e}"))?;
    let mbelief = Belief::new(
        (0..50)
            .map(|_| (0..81).map(|_| (rand::Rng::random::<f64>(&mut rng) * 10.0).round() / 10.0).collect())
            .collect(),
    )
    .map_err(anyhow::Error::msg)?;
    let cands: Vec<(EnvId, &Transitions)> = cset.candidates().iter().map(|c| (c.id.clone(), &*c.transitions)).collect();
    let init = point_mass(81, maze.start_state());
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
        let secs = pool.install(|| {
            time(
                || {
                    black_box(score_candidates(&cands, &mbelief, gamma, &init, RegretOptions::default(), &()));
                },
                target,
                batches,
            )
        });
        rows.push(Row {
            kernel: format!(
                "scoring {} candidate mazes x 50 samples (exact regret, tol 1e-7), {threads} thread(s)",
                cands.len()
            ),
            ours: secs,
            reference: Some(151.0),
            note: String::new(),
        });
    }

    if g.json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| serde_json::json!({"kernel": r.kernel, "seconds": r.ours, "reference_seconds": r.reference, "note": r.note}))
            .collect();
        return crate::print_json(&v);
    }
    println!("| kernel | edirl | reference (another sitting) | ratio to that figure | note |");
    println!("|---|---|---|---|---|");
    for r in &rows {
        let (rf, sp) = match r.reference {
            Some(x) => (fmt(x), format!("{:.0}x", x / r.ours)),
            None => ("-".into(), "-".into()),
        };
        println!("| {} | {} | {} | {} | {} |", r.kernel, fmt(r.ours), rf, sp, r.note);
    }
    // reference-tabular.md: side by side on a quiet machine the dense kernels were 230-730x.
    println!();
    println!(
        "The reference column holds the authors' code's figures from one earlier sitting on a loaded machine of this \
         kind (reference-tabular.md), not a side-by-side measurement; compare speeds only side by side."
    );
    Ok(())
}
