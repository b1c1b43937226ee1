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

/// A hub (state 0) whose `k` actions lead to `k` absorbing states with rewards `0, 1/(k-1), ..., 1`; the hub's
/// reward is 1/2. With `gamma = 1/2` the hub's Q-values are its reward plus the chosen state's, so a Boltzmann
/// expert's choice frequencies measure `beta` times reward differences.
fn hub_of(k: usize) -> (Transitions, Vec<f64>) {
    let mut next: Vec<usize> = (1..=k).collect();
    for s in 1..=k {
        next.extend(vec![s; k]);
    }
    let mut truth = vec![0.5; k + 1];
    for j in 0..k {
        truth[1 + j] = j as f64 / (k - 1) as f64;
    }
    (Transitions::deterministic(k + 1, k, &next).unwrap(), truth)
}

/// Joint inference recovers the expert's inverse temperature from simulated demonstrations, as far as the model
/// identifies it. The likelihood depends on `beta * r` only up to a shift, so the data fix the *effective*
/// inverse temperature `beta * (r_max - r_min)`: its posterior mean must lie within 10 % of the truth's (5,
/// reward range 1). Under the `U[0, 1]` box the range cannot exceed 1, so beta itself sits at or above the truth,
/// pushed up by the larger prior volume of smaller-range rewards: its posterior median must lie in `[4.5, 6.5]`
/// (measured: 6.2 and 5.7 for these two seeds; 30-31 for a true 20 with 2,000 demonstrations).
#[test]
fn inferred_beta_recovers_the_effective_inverse_temperature() {
    let k = 12;
    let (t, truth) = hub_of(k);
    let t = Arc::new(t);
    for seed_ in [4, 5] {
        let expert = BoltzmannExpert { beta: 5.0, horizon: 1 };
        let mut rng = seed::rng(seed_, 0);
        let demos = expert.demonstrate(&EnvId("base".into()), &t, &truth, 0.5, &point_mass(k + 1, 0), 1000, &mut rng);
        let lik = Likelihood::new(0.5, k + 1, k, &demos, |_| Ok(t.clone())).unwrap();
        let mut c = cfg(40_000);
        c.beta = 1.5;
        c.infer_beta = Some(edirl_birl::BetaInference { lo: 0.5, hi: 50.0, step: 1.0, move_prob: 0.3 });
        let res = run_birl(&lik, &c, None, 9, &()).unwrap();
        let pairs = || res.chains.iter().flat_map(|ch| ch.samples.iter().zip(&ch.betas));
        let n = pairs().count() as f64;
        let effective = pairs().map(|(r, b)| b * (r[k] - r[1])).sum::<f64>() / n;
        let mut betas: Vec<f64> = pairs().map(|(_, &b)| b).collect();
        betas.sort_by(|a, b| a.total_cmp(b));
        let median = betas[betas.len() / 2];
        eprintln!("seed {seed_}: effective {effective:.2}, beta median {median:.2}, {:?}", res.summary.beta_mean);
        assert!((effective - 5.0).abs() < 0.5, "seed {seed_}: effective inverse temperature {effective}");
        assert!((4.5..6.5).contains(&median), "seed {seed_}: beta median {median}");
        assert!(res.summary.rhat_max < 1.05, "seed {seed_}: R-hat {}", res.summary.rhat_max);
    }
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

/// The grid kernel is lattice-restricted: from the grid start (values k/10) with step 0.1 and no adaptation it
/// samples the posterior of the paper's *discrete* grid prior (uniform on 11^3 grid rewards), which can be
/// enumerated exactly: the chains' posterior means must match it, with clipping (symmetric on the lattice) and
/// with reflection (asymmetric on the border, corrected by the Hastings term). On a stochastic MDP the sampler
/// solves each proposal by policy iteration with low-rank updates of a cached inverse.
#[test]
fn stochastic_mdp_posterior_matches_exact_enumeration() {
    use edirl_birl::prior::MoveKind;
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
    // With and without delayed acceptance (the default screens proposals with the current policies' values).
    let cases = [(Boundary::Clip, true), (Boundary::Reflect, true), (Boundary::Reflect, false)];
    for (boundary, delayed_acceptance) in cases {
        let c = BirlConfig {
            beta,
            proposal: Proposal { kind: MoveKind::Grid, step: 0.1, boundary, ..Default::default() },
            burn_in: 500,
            steps: 40_000,
            chains: 4,
            adapt: false,
            delayed_acceptance,
            ..Default::default()
        };
        let res = run_birl(&lik, &c, None, 17, &()).unwrap();
        for (s, &want) in mean.iter().enumerate() {
            let se = res.summary.sd[s] / res.summary.ess_min.sqrt();
            assert!(se < 0.01, "Monte Carlo error too large for a meaningful test: {se}");
            let got = res.summary.mean[s];
            assert!(
                (got - want).abs() < 5.0 * se,
                "{boundary:?}, delayed acceptance {delayed_acceptance}, state {s}: MCMC mean {got} vs exact {want} \
                 (se {se})"
            );
        }
    }
    // The data must be informative, or the test would only check the prior.
    assert!((mean[2] - mean[0]).abs() > 0.1, "exact means {mean:?}");
}

/// `counts[i][s * A + a]`: how often demonstration `i` took action `a` in state `s`.
fn step_counts(demos: &[Trajectory], ns: usize, na: usize) -> Vec<Vec<f64>> {
    demos
        .iter()
        .map(|d| {
            let mut c = vec![0.0; ns * na];
            for &(s, a) in &d.steps {
                c[s * na + a] += 1.0;
            }
            c
        })
        .collect()
}

/// 3 states, 2 actions, dense stochastic transitions: action 0 moves on (`s + shift mod 3`) w.p. `p_move`,
/// action 1 stays w.p. `p_stay`; the rest spreads evenly.
fn three_state(shift: usize, p_move: f64, p_stay: f64) -> Vec<f64> {
    let (ns, na) = (3, 2);
    let mut probs = vec![0.0; ns * na * ns];
    for s in 0..ns {
        for j in 0..ns {
            probs[(s * na) * ns + j] = if j == (s + shift) % ns { p_move } else { (1.0 - p_move) / 2.0 };
            probs[(s * na + 1) * ns + j] = if j == s { p_stay } else { (1.0 - p_stay) / 2.0 };
        }
    }
    probs
}

/// The log-likelihood of `counts[e][s * 2 + a]` written out from scratch (value iteration to 1e-14, Q values,
/// log-softmax), independently of the crate's `Likelihood` and of the sampler's policy-iteration path.
fn reference_log_likelihood(envs: &[Vec<f64>], counts: &[Vec<f64>], r: &[f64], gamma: f64, beta: f64) -> f64 {
    reference_ll_from_q(&reference_q(envs, r, gamma), counts, beta)
}

/// Posterior moments on `[0, 1]^3` under the uniform prior by composite 4-point Gauss-Legendre quadrature
/// with `panels` panels per axis: per coordinate (mean, sd, fourth central moment).
fn quadrature_moments(ll: &dyn Fn(&[f64]) -> f64, panels: usize) -> Vec<(f64, f64, f64)> {
    const X: [f64; 4] =
        [-0.861_136_311_594_052_6, -0.339_981_043_584_856_3, 0.339_981_043_584_856_3, 0.861_136_311_594_052_6];
    const W: [f64; 4] =
        [0.347_854_845_137_453_8, 0.652_145_154_862_546_1, 0.652_145_154_862_546_1, 0.347_854_845_137_453_8];
    let h = 1.0 / panels as f64;
    let (nodes, weights): (Vec<f64>, Vec<f64>) =
        (0..panels).flat_map(|k| (0..4).map(move |i| (h * (k as f64 + 0.5 + 0.5 * X[i]), 0.5 * h * W[i]))).unzip();
    let n = nodes.len();
    let mut pts = Vec::with_capacity(n * n * n);
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let r = [nodes[i], nodes[j], nodes[k]];
                pts.push((r, weights[i] * weights[j] * weights[k], ll(&r)));
            }
        }
    }
    let top = pts.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = pts.iter().map(|p| p.1 * (p.2 - top).exp()).sum();
    let moment =
        |s: usize, f: &dyn Fn(f64) -> f64| pts.iter().map(|p| p.1 * (p.2 - top).exp() * f(p.0[s])).sum::<f64>() / z;
    (0..3)
        .map(|s| {
            let m = moment(s, &|x| x);
            let var = moment(s, &|x| (x - m).powi(2));
            (m, var.sqrt(), moment(s, &|x| (x - m).powi(4)))
        })
        .collect()
}

/// The default kernel (Gaussian moves reflected at the box, adapted during burn-in) targets the posterior of the
/// *continuous* uniform prior: its means and standard deviations must match exact quadrature of that posterior
/// on a 3-state, 2-action, 2-environment problem with 10 demonstration steps, within 4.5 Monte Carlo standard
/// errors from each coordinate's ESS. The tolerance is below 0.0125, so a lattice-restricted chain fails it:
/// the old default (grid moves, step adapted in burn-in) with the same settings at half the steps was off by
/// 0.038, 0.009, 0.009, 0.030 and 0.017 (largest coordinate error, seeds 0-4).
#[test]
fn default_kernel_matches_quadrature_of_the_continuous_posterior() {
    let (ns, na, gamma, beta) = (3, 2, 0.9, 5.0);
    let envs = [three_state(1, 0.7, 0.6), three_state(2, 0.8, 0.5)];
    let ts: Vec<Arc<Transitions>> =
        envs.iter().map(|p| Arc::new(Transitions::dense(ns, na, p.clone()).unwrap())).collect();
    let truth = [0.0, 0.3, 1.0];
    let mut rng = seed::rng(21, 0);
    let expert = BoltzmannExpert { beta: 10.0, horizon: 5 };
    let mut demos = Vec::new();
    for (i, t) in ts.iter().enumerate() {
        demos.extend(expert.demonstrate(&EnvId(format!("e{i}")), t, &truth, gamma, &point_mass(ns, 0), 1, &mut rng));
    }
    assert_eq!(demos.iter().map(|d| d.steps.len()).sum::<usize>(), 10);
    let counts = step_counts(&demos, ns, na);
    let lik = Likelihood::new(gamma, ns, na, &demos, |id| Ok(ts[id.0[1..].parse::<usize>().unwrap()].clone())).unwrap();
    let ll = |r: &[f64]| reference_log_likelihood(&envs, &counts, r, gamma, beta);
    // The reference is the model the sampler uses.
    for r in [[0.1, 0.5, 0.9], [0.7, 0.2, 0.4]] {
        let ours = lik.log_likelihood(&r, beta, ViOptions::with_tol(1e-13));
        assert!((ll(&r) - ours).abs() < 1e-9, "{} vs {ours}", ll(&r));
    }
    let exact = quadrature_moments(&ll, 10);
    let coarse = quadrature_moments(&ll, 6);
    for (e, c) in exact.iter().zip(&coarse) {
        assert!((e.0 - c.0).abs() < 1e-4 && (e.1 - c.1).abs() < 1e-4, "quadrature not converged: {e:?} vs {c:?}");
    }

    let c = BirlConfig { beta, burn_in: 2_000, steps: 40_000, chains: 4, ..Default::default() };
    assert_matches_quadrature(&run_birl(&lik, &c, None, 23, &()).unwrap(), &exact);
}

/// Each coordinate's posterior mean and sd within 4.5 Monte Carlo standard errors (from its ESS) of `exact`
/// (mean, sd, fourth central moment), the errors small enough that a lattice-restricted chain fails.
fn assert_matches_quadrature(res: &edirl_birl::mcmc::BirlResult, exact: &[(f64, f64, f64)]) {
    for (s, &(mean, sd, mu4)) in exact.iter().enumerate() {
        let series: Vec<Vec<f64>> = res.chains.iter().map(|ch| ch.samples.iter().map(|x| x[s]).collect()).collect();
        let refs: Vec<&[f64]> = series.iter().map(|x| x.as_slice()).collect();
        let n = edirl_birl::diagnostics::ess(&refs);
        let se_mean = sd / n.sqrt();
        // Delta method: var(s^2) ~ (mu4 - sd^4) / n, and sd = sqrt(s^2).
        let se_sd = (mu4 - sd.powi(4)).sqrt() / (2.0 * sd * n.sqrt());
        eprintln!(
            "state {s}: ess {n:.0}, mean {} vs {mean} (se {se_mean}), sd {} vs {sd} (se {se_sd})",
            res.summary.mean[s], res.summary.sd[s]
        );
        assert!(4.5 * se_mean < 0.0125, "state {s}: too few effective samples ({n:.0}) for a test that can fail");
        assert!(
            (res.summary.mean[s] - mean).abs() < 4.5 * se_mean,
            "state {s}: mean {} vs exact {mean} (se {se_mean})",
            res.summary.mean[s]
        );
        assert!(
            (res.summary.sd[s] - sd).abs() < 4.5 * se_sd,
            "state {s}: sd {} vs exact {sd} (se {se_sd})",
            res.summary.sd[s]
        );
    }
}

/// The sampler's path for mazes (single-successor transitions: value iteration over the states the
/// demonstrations can reach, started from the exact values of the current reward's greedy policy) targets the
/// same continuous posterior: means and sds against exact quadrature, as above. Environment a: 0 <-> 1 on action
/// 0, stay on action 1, and state 2 (absorbing) cannot be reached from the demonstrations' states, so a solves
/// only {0, 1}; environment b: the cycle 0 -> 1 -> 2 -> 0 on action 0, stay on action 1.
#[test]
fn deterministic_environments_match_quadrature_of_the_continuous_posterior() {
    let (ns, na, gamma, beta) = (3, 2, 0.9, 5.0);
    let nexts = [[1, 0, 0, 1, 2, 2], [1, 0, 2, 1, 0, 2]];
    let envs: Vec<Vec<f64>> = nexts
        .iter()
        .map(|next| {
            let mut p = vec![0.0; ns * na * ns];
            next.iter().enumerate().for_each(|(row, &j)| p[row * ns + j] = 1.0);
            p
        })
        .collect();
    let ts: Vec<Arc<Transitions>> =
        nexts.iter().map(|next| Arc::new(Transitions::deterministic(ns, na, next).unwrap())).collect();
    let truth = [0.0, 0.3, 1.0];
    let mut rng = seed::rng(31, 0);
    let expert = BoltzmannExpert { beta: 10.0, horizon: 5 };
    let mut demos = Vec::new();
    for (i, t) in ts.iter().enumerate() {
        demos.extend(expert.demonstrate(&EnvId(format!("e{i}")), t, &truth, gamma, &point_mass(ns, 0), 1, &mut rng));
    }
    let counts = step_counts(&demos, ns, na);
    let lik = Likelihood::new(gamma, ns, na, &demos, |id| Ok(ts[id.0[1..].parse::<usize>().unwrap()].clone())).unwrap();
    assert_eq!(lik.closed_states(0), [0, 1], "environment a must exercise the reachable-states solve");
    let ll = |r: &[f64]| reference_log_likelihood(&envs, &counts, r, gamma, beta);
    for r in [[0.1, 0.5, 0.9], [0.7, 0.2, 0.4]] {
        let ours = lik.log_likelihood(&r, beta, ViOptions::with_tol(1e-13));
        assert!((ll(&r) - ours).abs() < 1e-9, "{} vs {ours}", ll(&r));
    }
    // The likelihood has kinks where a greedy action switches, so quadrature converges only as h^2 here: 6 and
    // 10 panels differ by up to 1.5e-3, 10 and 16 by up to 5e-4 (measured), below a tenth of the Monte Carlo
    // tolerance (4.5 standard errors, >= 4.5e-3 at these ESS).
    let exact = quadrature_moments(&ll, 10);
    let coarse = quadrature_moments(&ll, 6);
    for (e, c) in exact.iter().zip(&coarse) {
        assert!((e.0 - c.0).abs() < 2e-3 && (e.1 - c.1).abs() < 2e-3, "quadrature not converged: {e:?} vs {c:?}");
    }
    assert!((exact[2].0 - exact[0].0).abs() > 0.1, "the data must be informative: exact means {exact:?}");
    let c = BirlConfig { beta, burn_in: 2_000, steps: 40_000, chains: 4, ..Default::default() };
    assert_matches_quadrature(&run_birl(&lik, &c, None, 37, &()).unwrap(), &exact);
}

/// A warm start puts only the first chain at the given reward; the others start from prior draws, so chains
/// that cannot move away from their starts show up in split R-hat.
#[test]
fn warm_started_chains_start_dispersed() {
    let t = Arc::new(corridor(5));
    let expert = BoltzmannExpert { beta: 30.0, horizon: 6 };
    let demos = expert.demonstrate(
        &EnvId("base".into()),
        &t,
        &[0.0, 0.0, 1.0, 0.0, 0.0],
        0.9,
        &point_mass(5, 0),
        2,
        &mut seed::rng(3, 0),
    );
    let lik = Likelihood::new(0.9, 5, 3, &demos, |_| Ok(t.clone())).unwrap();
    let mut c = cfg(0);
    // Tiny fixed steps: every chain keeps the differences between coordinates it started with (the exact
    // moves along (1, ..., 1) change only their common level).
    (c.burn_in, c.steps, c.chains, c.adapt) = (0, 40, 3, false);
    c.proposal.step = 1e-6;
    let init = [0.5; 5];
    let res = run_birl(&lik, &c, Some(&init), 1, &()).unwrap();
    let spread = |r: &[f64]| {
        r.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - r.iter().cloned().fold(f64::INFINITY, f64::min)
    };
    let first: Vec<&Vec<f64>> = res.chains.iter().map(|ch| &ch.samples[0]).collect();
    assert!(spread(first[0]) < 1e-4, "{:?}", first[0]);
    for f in &first[1..] {
        assert!(spread(f) > 0.05, "{f:?}");
    }
    let diffs: Vec<Vec<f64>> = res.chains.iter().map(|ch| ch.samples.iter().map(|r| r[1] - r[0]).collect()).collect();
    let refs: Vec<&[f64]> = diffs.iter().map(|d| d.as_slice()).collect();
    assert!(edirl_birl::diagnostics::split_rhat(&refs) > 2.0);
}

/// Coordinates the data cannot inform (goal B is unreachable in "a-only") are drawn afresh from the prior for
/// every kept state: independent uniform draws, with the full effective sample size.
#[test]
fn uninformed_coordinates_are_independent_prior_draws() {
    let truth = [0.0, 1.0, 1.0, 0.0];
    let demos = BoltzmannExpert { beta: 30.0, horizon: 2 }.demonstrate(
        &EnvId("a-only".into()),
        &hub(true),
        &truth,
        0.9,
        &point_mass(4, 0),
        3,
        &mut seed::rng(2, 0),
    );
    let t = Arc::new(hub(true));
    let lik = Likelihood::new(0.9, 4, 4, &demos, |_| Ok(t.clone())).unwrap();
    assert_eq!(lik.relevant_states(), [true, true, false, true]);
    let res = run_birl(&lik, &cfg(4000), None, 5, &()).unwrap();
    let series: Vec<Vec<f64>> = res.chains.iter().map(|c| c.samples.iter().map(|x| x[2]).collect()).collect();
    let refs: Vec<&[f64]> = series.iter().map(|x| x.as_slice()).collect();
    let n = res.belief.len() as f64;
    assert!(edirl_birl::diagnostics::bulk_ess(&refs) > 0.8 * n);
    // Uniform on [0, 1]: mean 1/2 (se 0.29 / sqrt(n)), sd 0.2887.
    assert!((res.summary.mean[2] - 0.5).abs() < 4.0 * 0.2887 / n.sqrt(), "{}", res.summary.mean[2]);
    assert!((res.summary.sd[2] - 0.2887).abs() < 0.01, "{}", res.summary.sd[2]);
}

/// `Q(s, a)` per environment (value iteration to 1e-14), written out from scratch, so that many inverse
/// temperatures can share one solve.
fn reference_q(envs: &[Vec<f64>], r: &[f64], gamma: f64) -> Vec<Vec<f64>> {
    let (ns, na) = (3, 2);
    envs.iter()
        .map(|p| {
            let q = |v: &[f64], s: usize, a: usize| {
                r[s] + gamma * (0..ns).map(|j| p[(s * na + a) * ns + j] * v[j]).sum::<f64>()
            };
            let mut v = vec![0.0; ns];
            loop {
                let nv: Vec<f64> =
                    (0..ns).map(|s| (0..na).map(|a| q(&v, s, a)).fold(f64::NEG_INFINITY, f64::max)).collect();
                let d = nv.iter().zip(&v).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                v = nv;
                if d < 1e-14 {
                    break;
                }
            }
            (0..ns * na).map(|i| q(&v, i / na, i % na)).collect()
        })
        .collect()
}

fn reference_ll_from_q(q: &[Vec<f64>], counts: &[Vec<f64>], beta: f64) -> f64 {
    let na = 2;
    let mut total = 0.0;
    for (qe, c) in q.iter().zip(counts) {
        for (qs, cs) in qe.chunks_exact(na).zip(c.chunks_exact(na)) {
            let b: Vec<f64> = qs.iter().map(|x| beta * x).collect();
            let m = b.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lse = m + b.iter().map(|x| (x - m).exp()).sum::<f64>().ln();
            total += b.iter().zip(cs).map(|(x, n)| n * (x - lse)).sum::<f64>();
        }
    }
    total
}

/// Joint posterior moments of `(r_0, r_1, r_2, beta)` under `U[0, 1]^3 x U[lo, hi]` by composite 4-point
/// Gauss-Legendre quadrature with `panels` panels per axis.
fn joint_quadrature_moments(
    envs: &[Vec<f64>],
    counts: &[Vec<f64>],
    gamma: f64,
    (lo, hi): (f64, f64),
    panels: usize,
) -> Vec<(f64, f64, f64)> {
    const X: [f64; 4] =
        [-0.861_136_311_594_052_6, -0.339_981_043_584_856_3, 0.339_981_043_584_856_3, 0.861_136_311_594_052_6];
    const W: [f64; 4] =
        [0.347_854_845_137_453_8, 0.652_145_154_862_546_1, 0.652_145_154_862_546_1, 0.347_854_845_137_453_8];
    let rule = |a: f64, b: f64| -> Vec<(f64, f64)> {
        let h = (b - a) / panels as f64;
        (0..panels).flat_map(|k| (0..4).map(move |i| (a + h * (k as f64 + 0.5 + 0.5 * X[i]), 0.5 * h * W[i]))).collect()
    };
    let (rn, bn) = (rule(0.0, 1.0), rule(lo, hi));
    let mut pts: Vec<([f64; 4], f64, f64)> = Vec::with_capacity(rn.len().pow(3) * bn.len());
    for &(x, wx) in &rn {
        for &(y, wy) in &rn {
            for &(z, wz) in &rn {
                let q = reference_q(envs, &[x, y, z], gamma);
                for &(b, wb) in &bn {
                    pts.push(([x, y, z, b], wx * wy * wz * wb, reference_ll_from_q(&q, counts, b)));
                }
            }
        }
    }
    let top = pts.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
    let z: f64 = pts.iter().map(|p| p.1 * (p.2 - top).exp()).sum();
    let moment =
        |s: usize, f: &dyn Fn(f64) -> f64| pts.iter().map(|p| p.1 * (p.2 - top).exp() * f(p.0[s])).sum::<f64>() / z;
    (0..4)
        .map(|s| {
            let m = moment(s, &|x| x);
            let var = moment(s, &|x| (x - m).powi(2));
            (m, var.sqrt(), moment(s, &|x| (x - m).powi(4)))
        })
        .collect()
}

/// Joint inference of the reward and the expert's inverse temperature (beta moves, reward moves and the
/// ridge-sliding scale move together) targets the joint posterior: means and standard deviations of the three
/// rewards and of beta match exact 4-D quadrature within 4.5 Monte Carlo standard errors (each below a tenth of
/// the posterior sd). The test sees the scale move's Jacobian: with its exponent off by one (`c^(n-1)` for
/// `c^(n-2)`) r_0's mean came out 0.199 against the exact 0.211, 12 standard errors off.
#[test]
fn joint_beta_inference_matches_quadrature_of_the_joint_posterior() {
    let (ns, na, gamma) = (3, 2, 0.9);
    let (lo, hi) = (1.0, 20.0);
    let envs = [three_state(1, 0.7, 0.6), three_state(2, 0.8, 0.5)];
    let ts: Vec<Arc<Transitions>> =
        envs.iter().map(|p| Arc::new(Transitions::dense(ns, na, p.clone()).unwrap())).collect();
    let truth = [0.0, 0.3, 1.0];
    let mut rng = seed::rng(21, 0);
    let expert = BoltzmannExpert { beta: 10.0, horizon: 5 };
    let mut demos = Vec::new();
    for (i, t) in ts.iter().enumerate() {
        demos.extend(expert.demonstrate(&EnvId(format!("e{i}")), t, &truth, gamma, &point_mass(ns, 0), 2, &mut rng));
    }
    let counts: Vec<Vec<f64>> = (0..2)
        .map(|i| {
            let mut c = vec![0.0; ns * na];
            for d in &demos[2 * i..2 * i + 2] {
                for &(s, a) in &d.steps {
                    c[s * na + a] += 1.0;
                }
            }
            c
        })
        .collect();
    let lik = Likelihood::new(gamma, ns, na, &demos, |id| Ok(ts[id.0[1..].parse::<usize>().unwrap()].clone())).unwrap();
    let q = reference_q(&envs, &[0.2, 0.6, 0.9], gamma);
    let ours = lik.log_likelihood(&[0.2, 0.6, 0.9], 7.0, ViOptions::with_tol(1e-13));
    assert!((reference_ll_from_q(&q, &counts, 7.0) - ours).abs() < 1e-9, "the reference is the sampler's model");
    let exact = joint_quadrature_moments(&envs, &counts, gamma, (lo, hi), 6);
    let coarse = joint_quadrature_moments(&envs, &counts, gamma, (lo, hi), 4);
    for (e, c) in exact.iter().zip(&coarse) {
        assert!((e.0 - c.0).abs() < 2e-3 * e.0.max(1.0), "quadrature not converged: {e:?} vs {c:?}");
    }

    let mut c = BirlConfig { beta: 5.0, burn_in: 2_000, steps: 40_000, chains: 4, ..Default::default() };
    c.infer_beta = Some(edirl_birl::BetaInference { lo, hi, step: 1.0, move_prob: 0.3 });
    let res = run_birl(&lik, &c, None, 23, &()).unwrap();
    let value = |x: &[f64], b: f64, s: usize| if s < 3 { x[s] } else { b };
    for (s, &(mean, sd, mu4)) in exact.iter().enumerate() {
        let series: Vec<Vec<f64>> = res
            .chains
            .iter()
            .map(|ch| ch.samples.iter().zip(&ch.betas).map(|(x, &b)| value(x, b, s)).collect())
            .collect();
        let refs: Vec<&[f64]> = series.iter().map(|x| x.as_slice()).collect();
        let n = edirl_birl::diagnostics::ess(&refs);
        let all: Vec<f64> = series.concat();
        let got_mean = all.iter().sum::<f64>() / all.len() as f64;
        let got_sd = (all.iter().map(|x| (x - got_mean).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
        let se_mean = sd / n.sqrt();
        let se_sd = (mu4 - sd.powi(4)).sqrt() / (2.0 * sd * n.sqrt());
        eprintln!(
            "coordinate {s}: ess {n:.0}, mean {got_mean} vs {mean} (se {se_mean}), sd {got_sd} vs {sd} (se {se_sd})"
        );
        assert!(4.5 * se_mean < 0.1 * sd, "coordinate {s}: too few effective samples ({n:.0})");
        assert!(
            (got_mean - mean).abs() < 4.5 * se_mean,
            "coordinate {s}: mean {got_mean} vs exact {mean} (se {se_mean})"
        );
        assert!((got_sd - sd).abs() < 4.5 * se_sd, "coordinate {s}: sd {got_sd} vs exact {sd} (se {se_sd})");
    }
}
