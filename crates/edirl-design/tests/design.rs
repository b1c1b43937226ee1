//! Invariants of Bayesian regret and maximin environment design on random tiny problems.

use edirl_birl::Belief;
use edirl_design::exhaustive::exhaustive_search;
use edirl_design::{bayesian_regret, extended_value_iteration, EviOptions, PolishOptions, RegretOptions};
use edirl_envset::{StateChoice, StructuredSet};
use edirl_mdp::{point_mass, Transitions};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_row(rng: &mut ChaCha8Rng, ns: usize, sparse: bool) -> Vec<(usize, f64)> {
    if sparse {
        return vec![(rng.random_range(0..ns), 1.0)];
    }
    let w: Vec<f64> = (0..ns).map(|_| rng.random::<f64>().powi(3)).collect();
    let z: f64 = w.iter().sum();
    w.iter().enumerate().map(|(j, x)| (j, x / z)).collect()
}

/// A random structured set: `ns` states, `na` actions, `k` choices per state.
fn random_set(seed: u64, ns: usize, na: usize, k: usize, sparse: bool) -> StructuredSet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let choices = (0..ns)
        .map(|_| {
            (0..k)
                .map(|_| StateChoice { label: None, rows: (0..na).map(|_| random_row(&mut rng, ns, sparse)).collect() })
                .collect()
        })
        .collect();
    StructuredSet::new(ns, na, choices).unwrap()
}

fn random_belief(seed: u64, ns: usize, n: usize) -> Belief {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xabcdef);
    Belief::new((0..n).map(|_| (0..ns).map(|_| rng.random::<f64>()).collect()).collect()).unwrap()
}

const EXACT: RegretOptions = RegretOptions { vi_tol: 1e-10 };

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn regret_is_non_negative(seed in 0u64..10_000, ns in 2usize..7, na in 1usize..4, n in 1usize..8, sparse in any::<bool>()) {
        let set = random_set(seed, ns, na, 1, sparse);
        let t = set.compose(&set.base()).unwrap();
        let b = random_belief(seed, ns, n);
        let r = bayesian_regret(&t, &b, 0.9, &point_mass(ns, 0), EXACT);
        prop_assert!(r.regret >= -1e-8, "regret {}", r.regret);
    }

    #[test]
    fn point_mass_belief_has_zero_regret(seed in 0u64..10_000, ns in 2usize..7, na in 1usize..4) {
        let set = random_set(seed, ns, na, 1, false);
        let t = set.compose(&set.base()).unwrap();
        let b = Belief::point(random_belief(seed, ns, 1).samples[0].clone());
        let r = bayesian_regret(&t, &b, 0.9, &point_mass(ns, 0), EXACT);
        prop_assert!(r.regret.abs() < 1e-8);
    }

    #[test]
    fn extended_vi_never_below_base(seed in 0u64..10_000, ns in 2usize..6, na in 1usize..4, k in 1usize..4, n in 1usize..10, sparse in any::<bool>()) {
        let set = random_set(seed, ns, na, k, sparse);
        let b = random_belief(seed, ns, n);
        let init = point_mass(ns, 0);
        let opts = EviOptions { regret: EXACT, ..Default::default() };
        let res = extended_value_iteration(&set, &b, 0.9, &init, opts);
        let base = bayesian_regret(&set.compose(&set.base()).unwrap(), &b, 0.9, &init, EXACT).regret;
        prop_assert!(res.regret >= base - 1e-9, "evi {} < base {}", res.regret, base);
        // The reported regret is the chosen environment's exact regret.
        let again = bayesian_regret(&set.compose(&res.choice).unwrap(), &b, 0.9, &init, EXACT).regret;
        prop_assert!((again - res.regret).abs() < 1e-9);
    }
}

/// Extended VI against brute force on 200 random tiny sets (4 states, 2 actions, 3 choices: 81 environments).
/// Stated gap: on average extended VI attains at least 90% of the maximin regret, and never less than 50%
/// on any instance where the maximin regret exceeds 1e-3.
#[test]
fn extended_vi_is_close_to_exhaustive_search() {
    let (ns, na, k) = (4, 2, 3);
    let mut ratios = Vec::new();
    for seed in 0..200u64 {
        let set = random_set(seed, ns, na, k, seed % 2 == 0);
        let b = random_belief(seed, ns, 8);
        let init = point_mass(ns, 0);
        let best = exhaustive_search(&set, &b, 0.9, &init, EXACT, 1000).unwrap();
        let evi = extended_value_iteration(&set, &b, 0.9, &init, EviOptions { regret: EXACT, ..Default::default() });
        assert!(evi.regret <= best.regret + 1e-9, "extended VI beat brute force: {} > {}", evi.regret, best.regret);
        if best.regret > 1e-3 {
            let ratio = evi.regret / best.regret;
            assert!(ratio >= 0.5, "seed {seed}: ratio {ratio}");
            ratios.push(ratio);
        }
    }
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    let optimal = ratios.iter().filter(|&&r| r > 1.0 - 1e-9).count();
    eprintln!("extended VI / exhaustive: mean ratio {mean:.4}, optimal on {optimal}/{} instances", ratios.len());
    assert!(mean >= 0.9, "mean ratio {mean}");
}

/// Hits of the brute-force maximin (within `tol`) over `seeds` random sets, with and without polish, and the
/// regret gaps of extended VI alone.
fn maximin_hits(seeds: std::ops::Range<u64>, ns: usize, na: usize, k: usize, n: usize) -> (usize, usize, Vec<f64>) {
    let tol = 1e-7;
    let (mut plain_hits, mut polished_hits, mut gaps) = (0, 0, Vec::new());
    for seed in seeds {
        let set = random_set(seed, ns, na, k, seed % 2 == 0);
        let b = random_belief(seed, ns, n);
        let init = point_mass(ns, 0);
        let best = exhaustive_search(&set, &b, 0.9, &init, EXACT, 100_000).unwrap();
        let plain = EviOptions { regret: EXACT, polish: PolishOptions::OFF, ..Default::default() };
        let evi = extended_value_iteration(&set, &b, 0.9, &init, plain);
        let pol = extended_value_iteration(&set, &b, 0.9, &init, EviOptions { regret: EXACT, ..Default::default() });
        assert!(pol.regret >= evi.regret - 1e-12, "seed {seed}: polish lowered the regret");
        assert!(pol.regret <= best.regret + 1e-9, "seed {seed}: beat brute force");
        plain_hits += usize::from(evi.regret >= best.regret - tol);
        polished_hits += usize::from(pol.regret >= best.regret - tol);
        gaps.push(best.regret - evi.regret);
    }
    (plain_hits, polished_hits, gaps)
}

/// The yardstick: 20 seeded random tiny sets (4 states, 2 actions, 3 choices per state, 81 environments,
/// every other one deterministic; 8 belief samples). Extended VI alone finds the brute-force maximin on 9 of them
/// (mean regret gap 0.043, max 0.25); with the polish step (the default) it must find it, within 1e-7, on at
/// least 19. The same on 5-state sets (243 environments), where extended VI alone finds 6.
#[test]
fn polished_extended_vi_finds_the_maximin_on_tiny_sets() {
    for ns in [4, 5] {
        let (plain, polished, gaps) = maximin_hits(0..20, ns, 2, 3, 8);
        let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
        let max = gaps.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "{ns} states: extended VI alone {plain}/20 (mean gap {mean:.3}, max {max:.3}), polished {polished}/20"
        );
        assert!(polished >= 19, "{ns} states: polished extended VI found the maximin on {polished}/20");
        // The yardstick must be one that extended VI alone fails, or the test would not test the polish step.
        assert!(plain <= 12, "{ns} states: extended VI alone already finds {plain}/20");
    }
}

/// Where a belief is unsure which of two goals pays, the environment that forces the expert to choose between
/// them has the highest regret; the uninformative ones (goals walled off) have none.
#[test]
fn maximin_environment_is_the_informative_one() {
    // Hub 0, goals 1 and 2; per hub choice: 0 = only goal 1 reachable, 1 = only goal 2, 2 = both.
    let rows = |to_a: usize, to_b: usize| StateChoice { label: None, rows: vec![vec![(to_a, 1.0)], vec![(to_b, 1.0)]] };
    let stay = |s: usize| vec![StateChoice { label: None, rows: vec![vec![(s, 1.0)], vec![(s, 1.0)]] }];
    let set = StructuredSet::new(3, 2, vec![vec![rows(1, 1), rows(2, 2), rows(1, 2)], stay(1), stay(2)]).unwrap();
    let b = Belief::new(vec![vec![0.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]]).unwrap();
    let init = point_mass(3, 0);
    let res = extended_value_iteration(&set, &b, 0.9, &init, EviOptions::default());
    assert_eq!(res.choice, vec![2, 0, 0], "{res:?}");
    let only_a = bayesian_regret(&set.compose(&[0, 0, 0]).unwrap(), &b, 0.9, &init, EXACT).regret;
    assert!(only_a.abs() < 1e-9);
    assert!(res.regret > 1.0, "{}", res.regret);
}

/// The information criterion over the same structured set picks an environment where both goals are
/// reachable (the expert's choice there tells which one is better), over one where only one is; through the
/// loop (`Chooser::Info` on the set) it does so from round 1, with the expert model's horizon filled in.
#[test]
fn information_gain_prefers_the_informative_environment() {
    use edirl_design::{run_loop, Chooser, InfoOptions, LoopConfig, SimulatedExpert};
    use edirl_envset::EnvironmentSet;
    let rows = |to_a: usize, to_b: usize| StateChoice { label: None, rows: vec![vec![(to_a, 1.0)], vec![(to_b, 1.0)]] };
    let stay = |s: usize| vec![StateChoice { label: None, rows: vec![vec![(s, 1.0)], vec![(s, 1.0)]] }];
    let set = StructuredSet::new(3, 2, vec![vec![rows(1, 1), rows(2, 2), rows(1, 2)], stay(1), stay(2)]).unwrap();
    let b = Belief::new(vec![vec![0.0, 1.0, 0.0], vec![0.0, 0.0, 1.0]]).unwrap();
    let init = point_mass(3, 0);
    let crit = edirl_design::InfoCriterion {
        opts: InfoOptions { samples: 2, trajectories: 2, horizon: 2, candidates: 1 },
        beta: 50.0,
    };
    let eig = |c: &[usize]| edirl_design::expected_information_gain(&set.compose(c).unwrap(), &b, 0.9, &init, &crit, 1);
    assert!(eig(&[0, 0, 0]).abs() < 1e-12 && eig(&[1, 0, 0]).abs() < 1e-12, "one goal reachable: nothing learnt");
    assert!((eig(&[2, 0, 0]) - 2f64.ln()).abs() < 1e-6, "{}", eig(&[2, 0, 0]));

    let want = set.id_of(&[2, 0, 0]);
    let set = EnvironmentSet::Structured(set);
    let cfg = LoopConfig {
        rounds: 1,
        trajectories_per_round: 1,
        birl: edirl_birl::BirlConfig { beta: 20.0, burn_in: 200, steps: 200, ..Default::default() },
        design_samples: 50,
        info: InfoOptions { samples: 50, horizon: 2, candidates: 30, ..Default::default() },
        ..Default::default()
    };
    let mut expert = SimulatedExpert {
        expert: edirl_birl::BoltzmannExpert { beta: 20.0, horizon: 2 },
        reward: vec![0.0, 1.0, 0.0],
        gamma: 0.9,
        initial: init.clone(),
        seed: 1,
    };
    let res = run_loop(&set, 0.9, &init, Chooser::Info, &cfg, &mut expert, 3, &[], &(), &mut |_, _| Ok(())).unwrap();
    assert_eq!(res.rounds[0].env, want);
    let mut no_horizon = cfg.clone();
    no_horizon.info.horizon = 0;
    let e = run_loop(&set, 0.9, &init, Chooser::Info, &no_horizon, &mut expert, 3, &[], &(), &mut |_, _| Ok(()));
    assert!(e.err().expect("the horizon is needed").to_string().contains("info.horizon"));
}

#[test]
fn compose_rejects_bad_choice() {
    let set = random_set(1, 3, 2, 2, true);
    assert!(set.compose(&[0, 5, 0]).is_err());
    let _ = Transitions::deterministic(1, 1, &[0]).unwrap();
}
