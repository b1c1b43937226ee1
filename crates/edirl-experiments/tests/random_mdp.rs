//! End-to-end tests of the random-MDP experiment on a tiny config (seconds), plus an ignored paper-scale timing
//! of one instance:
//!
//! ```text
//! cargo test -p edirl-experiments --release --test random_mdp -- --ignored --nocapture
//! ```

use edirl_birl::BirlConfig;
use edirl_design::Chooser;
use edirl_experiments::random_mdp::{
    environment_loss, instance_mdp, instance_sweep_set, instance_sweep_spec, instance_test_set, run_experiment,
    run_instance, test_set_losses, write_csv, ExperimentResult, RandomMdpConfig,
};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

fn tiny() -> RandomMdpConfig {
    RandomMdpConfig {
        n_states: 8,
        n_actions: 2,
        choices_per_state: 3,
        n_test: 20,
        rho_sweep: vec![0.0, 0.5, 1.0],
        rounds: 3,
        birl: BirlConfig { beta: 20.0, burn_in: 100, steps: 200, chains: 2, ..Default::default() },
        design_samples: 50,
        instances: 2,
        ..Default::default()
    }
}

/// The result with wall times zeroed (everything else must be reproducible).
fn untimed(mut r: ExperimentResult) -> ExperimentResult {
    r.seconds = 0.0;
    for i in &mut r.instances {
        i.eval_seconds = 0.0;
        for m in &mut i.methods {
            m.loop_seconds = 0.0;
            for rec in &mut m.rounds {
                rec.design_seconds = 0.0;
                rec.inference_seconds = 0.0;
            }
        }
    }
    r
}

fn run_on(threads: usize, cfg: &RandomMdpConfig, seed: u64) -> ExperimentResult {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| untimed(run_experiment(cfg, seed, &()).unwrap()))
}

#[test]
fn tiny_experiment_end_to_end() {
    let cfg = tiny();
    let seed = 7;
    let done = AtomicU64::new(0);
    let progress = |n: u64| {
        done.fetch_add(n, Ordering::Relaxed);
    };
    let res = run_experiment(&cfg, seed, &progress).unwrap();
    assert_eq!(done.load(Ordering::Relaxed), cfg.progress_total());

    // Shapes.
    assert_eq!(res.instances.len(), 2);
    assert_eq!(res.summary.len(), 3);
    for (m, s) in res.summary.iter().enumerate() {
        assert_eq!(s.method, cfg.methods[m]);
        assert_eq!(s.by_round.len(), 3);
        assert_eq!(s.by_rho.len(), 3);
        assert_eq!(s.rho, cfg.rho_sweep);
        for st in s.by_round.iter().chain(&s.by_rho) {
            assert_eq!(st.n, 2);
            assert!(st.mean.is_finite() && st.mean >= -1e-9, "{st:?}");
            assert!(st.se.is_finite() && st.se >= 0.0);
        }
    }
    for (i, inst) in res.instances.iter().enumerate() {
        assert_eq!(inst.instance, i);
        assert_eq!(inst.true_reward.len(), 8);
        assert_eq!(inst.methods.len(), 3);
        for (m, run) in inst.methods.iter().enumerate() {
            assert_eq!(run.method, cfg.methods[m]);
            assert_eq!(run.rounds.len(), 3);
            assert_eq!(run.rounds[0].demonstrations.len(), 2, "two trajectories in round 1");
            assert_eq!(run.rounds[1].demonstrations.len(), 1);
            assert_eq!(run.rounds[0].demonstrations[0].steps.len(), 10);
            assert_eq!(run.rounds[0].demonstrations[0].steps[0].0, 0, "the expert starts in state 0");
            assert_eq!(run.rounds[2].posterior.n_samples, 400);
            for x in run.loss_by_round.iter().chain(&run.base_loss_by_round).chain(&run.loss_by_rho) {
                assert!(x.is_finite() && *x >= -1e-9, "loss {x}");
            }
            assert_eq!((run.loss_by_round.len(), run.base_loss_by_round.len(), run.loss_by_rho.len()), (3, 3, 3));
            if run.method == Chooser::Fixed {
                assert!(run.rounds.iter().all(|r| r.env.0 == "base"));
            }
        }
        // The means over instances are the summary.
        let mean0 = (res.instances[0].methods[0].loss_by_round[1] + res.instances[1].methods[0].loss_by_round[1]) / 2.0;
        assert!((res.summary[0].by_round[1].mean - mean0).abs() < 1e-15);
    }

    // At rho = 0 every test environment is the base: the sweep's loss is the base environment's loss.
    for inst in &res.instances {
        let mdp = instance_mdp(&cfg, inst.instance, seed);
        assert_eq!(mdp.reward, inst.true_reward);
        assert!(instance_sweep_set(&cfg, &mdp, inst.instance, seed, 0.0).iter().all(|t| *t == mdp.transitions));
        for run in &inst.methods {
            let last = &run.rounds.last().unwrap().posterior.mean;
            let base = environment_loss(&mdp.transitions, &mdp.reward, last, mdp.gamma);
            assert!((run.loss_by_rho[0] - base).abs() < 1e-12, "{} vs {base}", run.loss_by_rho[0]);
            // The policy-iteration path of the test-set losses agrees with the value-iteration one to rounding.
            assert!((run.base_loss_by_round[2] - base).abs() < 1e-12, "{} vs {base}", run.base_loss_by_round[2]);
            // The per-round loss is the plain average over the rho_test set.
            let test = instance_test_set(&cfg, &mdp, inst.instance, seed);
            assert_eq!(test.len(), 21);
            let avg = test.iter().map(|t| environment_loss(t, &mdp.reward, last, mdp.gamma)).sum::<f64>() / 21.0;
            assert!((run.loss_by_round[2] - avg).abs() < 1e-12);
        }
    }

    // Files.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    write_csv(&res, &out).unwrap();
    let by_round = std::fs::read_to_string(out.join("loss_by_round.csv")).unwrap();
    let lines: Vec<&str> = by_round.lines().collect();
    assert_eq!(lines[0], "method,round,mean,se,n");
    assert_eq!(lines.len(), 1 + 3 * 3);
    assert!(lines[1].starts_with("ed,1,"));
    assert!(lines[9].starts_with("fixed,3,") && lines[9].ends_with(",2"));
    let by_rho = std::fs::read_to_string(out.join("loss_by_rho.csv")).unwrap();
    let lines: Vec<&str> = by_rho.lines().collect();
    assert_eq!(lines[0], "method,rho,mean,se,n");
    assert_eq!(lines.len(), 1 + 3 * 3);
    assert!(lines[2].starts_with("ed,0.5,"));
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), 5);
        assert!(f[2].parse::<f64>().unwrap().is_finite());
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(json["summary"].as_array().unwrap().len(), 3);
    assert_eq!(json["config"]["n_states"], 8);
}

#[test]
fn reproducible_across_seeds_and_thread_counts() {
    let cfg = RandomMdpConfig { instances: 1, ..tiny() };
    let a = run_on(1, &cfg, 3);
    let b = run_on(2, &cfg, 3);
    assert_eq!(a, b, "1 vs 2 threads");
    assert_eq!(a, run_on(2, &cfg, 3), "same seed");
    let c = run_on(2, &cfg, 4);
    assert_ne!(a.instances[0].true_reward, c.instances[0].true_reward, "another seed, another MDP");
}

#[test]
fn instances_are_independent_of_the_instance_count() {
    let cfg = tiny();
    let one = run_instance(&cfg, 1, 5, &()).unwrap();
    let all = run_experiment(&cfg, 5, &()).unwrap();
    assert_eq!(one.methods[0].loss_by_round, all.instances[1].methods[0].loss_by_round);
    assert_eq!(one.methods[2].loss_by_rho, all.instances[1].methods[2].loss_by_rho);
}

#[test]
fn test_sets_are_generated_environment_by_environment() {
    let cfg = RandomMdpConfig { n_states: 12, n_actions: 3, n_test: 6, ..tiny() };
    let mdp = instance_mdp(&cfg, 0, 9);
    let spec = instance_sweep_spec(&cfg, 0, 9, 0.5);
    let set = instance_sweep_set(&cfg, &mdp, 0, 9, 0.5);
    assert_eq!(set.len(), 7);
    assert_eq!(set[0], mdp.transitions);
    for (j, t) in set.iter().enumerate() {
        assert_eq!(*t, spec.environment(&mdp, j));
    }
    for t in &set[1..] {
        assert_ne!(*t, mdp.transitions);
        for s in 0..12 {
            for a in 0..3 {
                let mut q = [0.0; 12];
                for (k, p) in t.row(s, a).entries() {
                    q[k] = p;
                }
                let d: f64 = q.iter().zip(mdp.row(s, a)).map(|(x, y)| (x - y).abs()).sum();
                assert!(d <= 0.65 + 1e-9, "L1 {d}");
            }
        }
    }
    assert_ne!(set[1], set[2]);
    assert_ne!(set[1], instance_sweep_set(&cfg, &mdp, 0, 9, 0.6)[1], "another rho, another set");
    // Streamed and materialised evaluation agree exactly.
    let est: Vec<f64> = (0..12).map(|s| (s % 3) as f64 / 2.0).collect();
    let streamed = spec.losses(&mdp, &[&est, &mdp.reward]);
    assert_eq!(streamed, test_set_losses(&set, &mdp.reward, &[&est, &mdp.reward], mdp.gamma));
    assert!(streamed[0] > 0.0 && streamed[1].abs() < 1e-12, "{streamed:?}");
}

#[test]
fn bad_configs_are_rejected() {
    let cfg = RandomMdpConfig { rounds: 0, ..tiny() };
    assert_eq!(run_experiment(&cfg, 1, &()).unwrap_err().to_string(), "rounds: must lie in 1..=10000, got 0");
    let cfg = RandomMdpConfig { n_test: 3, rho_test: f64::INFINITY, ..tiny() };
    assert!(run_instance(&cfg, 0, 1, &()).unwrap_err().to_string().starts_with("rho_test:"));
}

/// Paper scale, one instance (50 states, 15 choices, 10 rounds, 500 test environments, 11 sweep points).
#[test]
#[ignore = "paper scale: about 100 s in release mode on 2 cores"]
fn paper_scale_one_instance() {
    let cfg = RandomMdpConfig::default();
    let t0 = Instant::now();
    let res = run_instance(&cfg, 0, 1, &()).unwrap();
    println!("one paper-scale instance: {:.1} s (evaluation {:.1} s)", t0.elapsed().as_secs_f64(), res.eval_seconds);
    for m in &res.methods {
        let design: f64 = m.rounds.iter().map(|r| r.design_seconds).sum();
        let inference: f64 = m.rounds.iter().map(|r| r.inference_seconds).sum();
        println!(
            "{:>5}: loop {:.1} s (design {:.1} s, inference {:.1} s); loss by round {:?}; by rho {:?}; rhat {:.3}",
            m.method.name(),
            m.loop_seconds,
            design,
            inference,
            m.loss_by_round.iter().map(|x| (x * 1e4).round() / 1e4).collect::<Vec<_>>(),
            m.loss_by_rho.iter().map(|x| (x * 1e4).round() / 1e4).collect::<Vec<_>>(),
            m.rounds.last().unwrap().posterior.rhat_max,
        );
        assert!(m.loss_by_round.iter().chain(&m.loss_by_rho).all(|x| x.is_finite() && *x >= -1e-9));
    }
}
