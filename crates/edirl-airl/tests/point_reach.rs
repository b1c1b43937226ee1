//! AIRL on a tiny task must learn a reward that a *fresh* policy can be trained on: across seeds, PPO on the
//! learned reward reaches a higher true return than PPO on random rewards of the same architecture. A real
//! statistical check of the whole pipeline (expert, demonstrations, discriminator, generator, snapshots,
//! evaluation), not "it runs".

use edirl_airl::evaluate::evaluate_reward;
use edirl_airl::{AirlConfig, AirlMe, ExpertData, InputNorm, LearnedReward, LearnedRewardFn, RewardScale};
use edirl_learn::trajectory::rollouts;
use edirl_learn::{train, Activation, GaussianPolicy, Mlp, PointReach, PointReachDesign, PpoConfig};

fn ppo(steps: u64) -> PpoConfig {
    PpoConfig { total_timesteps: steps, n_envs: 4, n_steps: 256, anneal_lr: true, ..PpoConfig::default() }
}

fn expert(seed: u64) -> GaussianPolicy {
    train(|_| PointReach::new(PointReachDesign::default()), &ppo(60_000), seed, &(), |_| {}).unwrap().policy
}

fn airl_config(iterations: usize) -> AirlConfig {
    AirlConfig {
        iterations,
        ppo: ppo(0),
        disc_batch: 256,
        disc_steps: 8,
        replay_batches: 5,
        snapshots: 5,
        ..AirlConfig::default()
    }
}

struct Outcome {
    airl: f64,
    random: f64,
    expert: f64,
}

fn run(seed: u64) -> Outcome {
    let make = |_: usize| PointReach::new(PointReachDesign::default());
    let pol = expert(seed);
    let demos = rollouts(&mut make(0), &pol, 20, 10_000 + seed, "point_reach", "base", None);
    let expert_ret = demos.iter().map(|t| t.ret).sum::<f64>() / demos.len() as f64;
    let data = ExpertData::from_trajectories(&demos).unwrap();
    let cfg = airl_config(40);
    let mut airl = AirlMe::new(&cfg, vec![data], |_, _| make(0), seed).unwrap();
    while !airl.is_done() {
        let st = airl.iterate(&());
        if std::env::var("EDIRL_VERBOSE").is_ok() {
            eprintln!("{}", st.csv_row());
        }
    }
    let learned = airl.learned_reward("point_reach", &["base".into()]).unwrap();
    assert_eq!(learned.config.as_ref(), Some(airl.config()), "the reward records how it was trained");
    let eval = |r: LearnedReward, s: u64| {
        let mut f = LearnedRewardFn::new(r, RewardScale::Online);
        evaluate_reward(make, &ppo(60_000), &mut f, s, 10).unwrap().0.rollout_return
    };
    // Random rewards of the same architecture and input transform (three per seed: one random network can
    // happen to point the right way on a task this small).
    let random: f64 = (0..3)
        .map(|j| {
            let r = LearnedReward {
                snapshots: vec![Mlp::new(&[6, 32, 32, 1], Activation::Relu, 77 + 10 * seed + j)],
                input: InputNorm::identity(6),
                ..learned.clone()
            };
            eval(r, 500 + seed)
        })
        .sum::<f64>()
        / 3.0;
    Outcome { airl: eval(learned, 500 + seed), random, expert: expert_ret }
}

#[test]
fn airl_reward_trains_better_policies_than_random_rewards() {
    let seeds = [1u64, 2, 3];
    let outs: Vec<Outcome> = seeds.iter().map(|&s| run(s)).collect();
    for (s, o) in seeds.iter().zip(&outs) {
        eprintln!(
            "seed {s}: expert {:.2}, PPO on AIRL reward {:.2}, PPO on a random reward {:.2}",
            o.expert, o.airl, o.random
        );
    }
    let mean = |f: &dyn Fn(&Outcome) -> f64| outs.iter().map(f).sum::<f64>() / outs.len() as f64;
    let (a, r, e) = (mean(&|o| o.airl), mean(&|o| o.random), mean(&|o| o.expert));
    // Normalised against the expert: the AIRL-trained policy must close at least half of the gap between
    // random rewards and the expert on average, and beat the random reward in every seed.
    assert!(outs.iter().all(|o| o.airl > o.random), "AIRL lost to the random rewards in some seed");
    assert!((a - r) > 0.5 * (e - r), "AIRL {a:.2} vs random {r:.2}, expert {e:.2}");
}

fn two_design_run(threads: usize, interrupt_at: Option<usize>) -> (Vec<f32>, String) {
    let designs = [PointReachDesign::default(), PointReachDesign { mass: 3.0, ..PointReachDesign::default() }];
    let make = move |k: usize, _i: usize| PointReach::new(designs[k]);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        // A cheap "expert": the untrained policy of a short PPO run is enough for determinism checks.
        let pol = train(|_| make(0, 0), &ppo(2_048), 5, &(), |_| {}).unwrap().policy;
        let experts: Vec<ExpertData> = (0..2)
            .map(|k| {
                ExpertData::from_trajectories(&rollouts(&mut make(k, 0), &pol, 3, 40 + k as u64, "t", "d", None))
                    .unwrap()
            })
            .collect();
        let cfg = AirlConfig { ppo: PpoConfig { n_envs: 2, n_steps: 128, ..ppo(0) }, ..airl_config(4) };
        let mut run = AirlMe::new(&cfg, experts.clone(), make, 11).unwrap();
        while !run.is_done() {
            if Some(run.iteration()) == interrupt_at {
                let json = serde_json::to_string(&run.checkpoint()).unwrap();
                run = AirlMe::resume(serde_json::from_str(&json).unwrap(), experts.clone(), make).unwrap();
            }
            run.iterate(&());
        }
        let r = run.learned_reward("t", &["a".into(), "b".into()]).unwrap();
        let csv = edirl_airl::stats_csv(run.stats());
        // Timings differ between runs: compare the deterministic columns only.
        let det: Vec<String> = csv.lines().map(|l| l.split(',').take(8).collect::<Vec<_>>().join(",")).collect();
        (r.snapshots.iter().flat_map(|g| g.params().to_vec()).collect(), det.join("\n"))
    })
}

/// AIRL-ME over two designs gives bitwise the same reward and statistics at 1 and 2 threads, and after a
/// checkpoint / resume through JSON midway.
#[test]
fn airl_me_is_thread_count_independent_and_resumes_exactly() {
    let one = two_design_run(1, None);
    let two = two_design_run(2, None);
    assert_eq!(one, two, "results depend on the thread count");
    let resumed = two_design_run(2, Some(2));
    assert_eq!(one, resumed, "a resumed run differs from the uninterrupted one");
}
