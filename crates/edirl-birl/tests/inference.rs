//! Statistical checks of multi-environment BIRL with fixed seeds.

use edirl_birl::{run_birl, seed, BirlConfig, BoltzmannExpert, Likelihood, Trajectory};
use edirl_envset::EnvId;
use edirl_mdp::{point_mass, solve, Transitions, ViOptions};
use std::sync::Arc;

/// A corridor 0..n-1 with actions stay / left / right.
fn corridor(n: usize) -> Transitions {
    let mut next = Vec::new();
    for s in 0..n {
        next.extend([s, s.saturating_sub(1), (s + 1).min(n - 1)]);
    }
    Transitions::deterministic(n, 3, &next).unwrap()
}

fn cfg(steps: usize) -> BirlConfig {
    BirlConfig { beta: 10.0, burn_in: steps / 2, steps: steps / 2, chains: 2, ..Default::default() }
}

#[test]
fn posterior_mean_recovers_optimal_behaviour_on_a_corridor() {
    let t = Arc::new(corridor(6));
    let truth = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let expert = BoltzmannExpert { beta: 30.0, horizon: 8 };
    let mut rng = seed::rng(1, 0);
    let id = EnvId("base".into());
    let demos = expert.demonstrate(&id, &t, &truth, 0.9, &point_mass(6, 0), 3, &mut rng);
    let lik = Likelihood::new(0.9, 6, 3, &demos, |_| Ok(t.clone())).unwrap();
    let res = run_birl(&lik, &cfg(6000), None, 11, &()).unwrap();
    let mean = &res.summary.mean;
    let want = solve(&t, &truth, 0.9, ViOptions::default()).policy;
    let got = solve(&t, mean, 0.9, ViOptions::default()).policy;
    // The expert walks right from 0 to 5 and then stays: behaviour at every state must match.
    assert_eq!(got, want, "posterior mean {mean:?}");
    assert!(mean[5] > 0.7, "goal reward {}", mean[5]);
    assert!(res.summary.acceptance > 0.05 && res.summary.acceptance < 0.9, "{}", res.summary.acceptance);
    assert!(res.summary.rhat_max < 1.2, "rhat {} {:?}", res.summary.rhat_max, res.summary);
}

/// A hub (state 0) with two goals A = 1 and B = 2 and a dead end 3; actions 0 stay, 1 to A, 2 to B, 3 to the
/// dead end. Non-hub states are absorbing. In environment "a-only" the way to B leads to the dead end; in
/// "b-only" the way to A does.
fn hub(block_b: bool) -> Transitions {
    let (to_a, to_b) = if block_b { (1, 3) } else { (3, 2) };
    let mut next = vec![0, to_a, to_b, 3];
    for s in 1..4 {
        next.extend([s; 4]);
    }
    Transitions::deterministic(4, 4, &next).unwrap()
}

fn prob_b_beats_dead_end(demos: &[Trajectory]) -> (f64, f64) {
    let a = Arc::new(hub(true));
    let b = Arc::new(hub(false));
    let lik = Likelihood::new(0.9, 4, 4, demos, |id| Ok(if id.0 == "a-only" { a.clone() } else { b.clone() })).unwrap();
    let res = run_birl(&lik, &cfg(8000), None, 5, &()).unwrap();
    let p = res.belief.samples.iter().filter(|r| r[2] > r[3]).count() as f64 / res.belief.len() as f64;
    (p, res.summary.sd[2])
}

#[test]
fn two_environments_identify_what_one_cannot() {
    let truth = [0.0, 1.0, 1.0, 0.0];
    let expert = BoltzmannExpert { beta: 30.0, horizon: 2 };
    let mut rng = seed::rng(2, 0);
    let init = point_mass(4, 0);
    let a_demos = expert.demonstrate(&EnvId("a-only".into()), &hub(true), &truth, 0.9, &init, 3, &mut rng);
    let b_demos = expert.demonstrate(&EnvId("b-only".into()), &hub(false), &truth, 0.9, &init, 3, &mut rng);
    // From "a-only" alone, goal B is never reachable: its reward stays at the prior (P(r_B > r_3) near 1/2).
    let (p_one, sd_one) = prob_b_beats_dead_end(&a_demos);
    assert!((0.3..0.7).contains(&p_one), "one environment: P = {p_one}");
    let both: Vec<Trajectory> = a_demos.iter().chain(&b_demos).cloned().collect();
    let (p_two, sd_two) = prob_b_beats_dead_end(&both);
    assert!(p_two > 0.9, "two environments: P = {p_two}");
    assert!(sd_two < sd_one, "sd {sd_two} vs {sd_one}");
}

#[test]
fn same_seed_same_samples_whatever_the_thread_count() {
    let t = Arc::new(corridor(5));
    let truth = [0.0, 0.0, 1.0, 0.0, 0.0];
    let expert = BoltzmannExpert { beta: 30.0, horizon: 6 };
    let mut rng = seed::rng(3, 0);
    let demos = expert.demonstrate(&EnvId("base".into()), &t, &truth, 0.9, &point_mass(5, 0), 2, &mut rng);
    let lik = Likelihood::new(0.9, 5, 3, &demos, |_| Ok(t.clone())).unwrap();
    let mut c = cfg(1000);
    c.chains = 3;
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| run_birl(&lik, &c, None, 42, &()).unwrap())
    };
    let one = run(1);
    let two = run(2);
    assert_eq!(one.belief, two.belief);
    assert_eq!(one.summary, two.summary);
    let other = pool_free_run(&lik, &c, 43);
    assert_ne!(one.belief, other, "a different seed must give different samples");
}

fn pool_free_run(lik: &Likelihood, c: &BirlConfig, seed: u64) -> edirl_birl::Belief {
    run_birl(lik, c, None, seed, &()).unwrap().belief
}

#[test]
fn inferring_beta_moves_towards_a_sharp_expert() {
    let t = Arc::new(corridor(6));
    let truth = [0.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    let expert = BoltzmannExpert { beta: 50.0, horizon: 10 };
    let mut rng = seed::rng(4, 0);
    let demos = expert.demonstrate(&EnvId("base".into()), &t, &truth, 0.9, &point_mass(6, 0), 4, &mut rng);
    let lik = Likelihood::new(0.9, 6, 3, &demos, |_| Ok(t.clone())).unwrap();
    let mut c = cfg(8000);
    c.beta = 5.0;
    c.infer_beta = Some(edirl_birl::BetaInference { lo: 1.0, hi: 100.0, step: 5.0, move_prob: 0.3 });
    let res = run_birl(&lik, &c, None, 9, &()).unwrap();
    let b = res.summary.beta_mean.unwrap();
    assert!(b > 15.0, "inferred beta {b}");
}

#[test]
fn bad_config_is_an_error() {
    let t = Arc::new(corridor(3));
    let lik = Likelihood::new(0.9, 3, 3, &[], |_| Ok(t.clone())).unwrap();
    let mut c = cfg(100);
    c.chains = 0;
    assert!(run_birl(&lik, &c, None, 0, &()).is_err());
    let mut c = cfg(100);
    c.beta = f64::NAN;
    assert!(run_birl(&lik, &c, None, 0, &()).is_err());
    // No data: the sampler draws from the prior.
    let res = run_birl(&lik, &cfg(2000), None, 0, &()).unwrap();
    assert!(res.summary.mean.iter().all(|m| (m - 0.5).abs() < 0.2), "{:?}", res.summary.mean);
}

/// On a stochastic MDP the sampler solves each proposal by policy iteration with low-rank updates of a cached
/// inverse. On the grid (values k/10, step 0.1, clipped, no adaptation: a symmetric proposal) the target is the
/// posterior over 11^3 grid rewards, which can be enumerated exactly: the chains' posterior means must match.
#[test]
fn stochastic_mdp_posterior_matches_exact_enumeration() {
    use edirl_birl::{Boundary, Proposal};
    // 3 states, 2 actions: action 0 moves on (s + 1 mod 3) w.p. 0.7, action 1 stays w.p. 0.6; the rest spread.
    let (ns, na) = (3, 2);
    let mut probs = vec![0.0; ns * na * ns];
    for s in 0..ns {
        for j in 0..ns {
            probs[(s * na) * ns + j] = if j == (s + 1) % ns { 0.7 } else { 0.15 };
            probs[(s * na + 1) * ns + j] = if j == s { 0.6 } else { 0.2 };
        }
    }
    let t = Arc::new(Transitions::dense(ns, na, probs).unwrap());
    assert!(edirl_mdp::PolicySolver::suits(&t));
    let truth = [0.0, 0.3, 1.0];
    let mut rng = seed::rng(5, 0);
    let demos = BoltzmannExpert { beta: 10.0, horizon: 6 }.demonstrate(
        &EnvId("base".into()),
        &t,
        &truth,
        0.9,
        &point_mass(ns, 0),
        3,
        &mut rng,
    );
    let lik = Likelihood::new(0.9, ns, na, &demos, |_| Ok(t.clone())).unwrap();
    let beta = 5.0;
    // Exact posterior means over the grid (uniform prior).
    let (mut z, mut mean) = (0.0, [0.0; 3]);
    let lls: Vec<(Vec<f64>, f64)> = (0..11 * 11 * 11)
        .map(|i| {
            let r = vec![(i % 11) as f64 / 10.0, (i / 11 % 11) as f64 / 10.0, (i / 121) as f64 / 10.0];
            let ll = lik.log_likelihood(&r, beta, ViOptions::with_tol(1e-13));
            (r, ll)
        })
        .collect();
    let top = lls.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
    for (r, ll) in &lls {
        let w = (ll - top).exp();
        z += w;
        for (m, x) in mean.iter_mut().zip(r) {
            *m += w * x;
        }
    }
    mean.iter_mut().for_each(|m| *m /= z);
    // Clip (symmetric on the lattice) and Reflect (asymmetric on the border, corrected by the Hastings term).
    for boundary in [Boundary::Clip, Boundary::Reflect] {
        let c = BirlConfig {
            beta,
            proposal: Proposal { step: 0.1, boundary, ..Default::default() },
            burn_in: 500,
            steps: 25_000,
            chains: 4,
            adapt: false,
            ..Default::default()
        };
        let res = run_birl(&lik, &c, None, 17, &()).unwrap();
        for (s, &want) in mean.iter().enumerate() {
            let se = res.summary.sd[s] / res.summary.ess_min.sqrt();
            assert!(se < 0.01, "Monte Carlo error too large for a meaningful test: {se}");
            let got = res.summary.mean[s];
            assert!(
                (got - want).abs() < 5.0 * se,
                "{boundary:?}, state {s}: MCMC mean {got} vs exact {want} (se {se})"
            );
        }
    }
    // The data must be informative, or the test would only check the prior.
    assert!((mean[2] - mean[0]).abs() > 0.1, "exact means {mean:?}");
}
