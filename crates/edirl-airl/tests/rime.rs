//! RIME on a tiny two-design task: its one policy, trained only on the experts' demonstrations, must beat a random
//! policy in both designs across seeds; and a run resumed from a JSON checkpoint, or run on another number of
//! threads, is bitwise the uninterrupted one.

use edirl_airl::{ExpertData, Rime, RimeCheckpoint, RimeConfig, RimeStats};
use edirl_learn::trajectory::rollouts;
use edirl_learn::{train, Env, GaussianPolicy, PointReach, PointReachDesign, PpoConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const TARGETS: [[f32; 2]; 2] = [[0.6, 0.6], [-0.6, 0.6]];

fn make(i: usize) -> PointReach {
    PointReach::new(PointReachDesign { target: TARGETS[i], ..PointReachDesign::default() })
}

fn expert(i: usize, seed: u64) -> GaussianPolicy {
    let cfg = PpoConfig { total_timesteps: 60_000, n_envs: 4, n_steps: 256, anneal_lr: true, ..PpoConfig::default() };
    train(|_| make(i), &cfg, seed, &(), |_| {}).unwrap().policy
}

fn config(iterations: usize) -> RimeConfig {
    let d = RimeConfig::default();
    RimeConfig {
        iterations,
        ppo: PpoConfig { n_steps: 1000, batch_size: 100, n_epochs: 10, ..d.ppo.clone() },
        disc_hidden: vec![32, 32],
        disc_batch: 128,
        passes: 2,
        warmup_iterations: 2,
        warmup_passes: 10,
        obs_norm_iterations: 5,
        ..d
    }
}

/// Mean true return of the mean action over 20 episodes (reset seeds 900..920).
fn deployed(policy: &GaussianPolicy, i: usize) -> f64 {
    let eps = rollouts(&mut make(i), policy, 20, 900, "point_reach", "d", None);
    eps.iter().map(|t| t.ret).sum::<f64>() / eps.len() as f64
}

/// Mean true return of uniform random actions over the same 20 episodes.
fn random_return(i: usize) -> f64 {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut total = 0.0;
    for e in 0..20 {
        let mut env = make(i);
        env.reset(900 + e);
        loop {
            let a = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
            let s = env.step(&a);
            total += s.reward;
            if s.truncated || s.terminated {
                break;
            }
        }
    }
    total / 20.0
}

fn experts(seed: u64) -> (Vec<ExpertData>, Vec<f64>) {
    let mut data = Vec::new();
    let mut rets = Vec::new();
    for i in 0..2 {
        let demos =
            rollouts(&mut make(i), &expert(i, seed + 10 * i as u64), 10, 5_000 + seed, "point_reach", "d", None);
        rets.push(demos.iter().map(|t| t.ret).sum::<f64>() / demos.len() as f64);
        data.push(ExpertData::from_trajectories(&demos).unwrap());
    }
    (data, rets)
}

/// One seed (about 15 s); `rime_policy_beats_random_over_seeds` runs three.
#[test]
fn rime_policy_beats_random_in_both_designs() {
    beats_random(&[1]);
}

#[test]
#[ignore]
fn rime_policy_beats_random_over_seeds() {
    beats_random(&[1, 2, 3]);
}

fn beats_random(seeds: &[u64]) {
    let random = [random_return(0), random_return(1)];
    for &seed in seeds {
        let (data, expert_ret) = experts(seed);
        let mut run = Rime::new(&config(25), data, make, seed).unwrap();
        while !run.is_done() {
            let st = run.iterate(&());
            if std::env::var("EDIRL_VERBOSE").is_ok() {
                eprintln!("{st:?}");
            }
        }
        for i in 0..2 {
            let r = deployed(run.policy(), i);
            eprintln!("seed {seed} design {i}: expert {:.2}, RIME {r:.2}, random {:.2}", expert_ret[i], random[i]);
            // At least a fifth of the way from random to expert, in both designs.
            assert!(r > random[i] + (expert_ret[i] - random[i]) / 5.0, "seed {seed} design {i}: {r:.2}");
        }
    }
}

fn no_seconds(stats: &[RimeStats]) -> Vec<RimeStats> {
    stats.iter().map(|s| RimeStats { rollout_seconds: 0.0, disc_seconds: 0.0, ppo_seconds: 0.0, ..s.clone() }).collect()
}

fn same(a: &RimeCheckpoint, b: &RimeCheckpoint) {
    assert_eq!(a.policy.policy, b.policy.policy);
    assert_eq!(a.policy.value, b.policy.value);
    assert_eq!(a.policy.curve, b.policy.curve);
    assert_eq!(a.discs, b.discs);
    assert_eq!(a.reward_rms, b.reward_rms);
    assert_eq!(no_seconds(&a.stats), no_seconds(&b.stats));
}

/// Data from cheap, untrained "experts" (the mechanics do not need good ones).
fn cheap_experts() -> Vec<ExpertData> {
    let cfg = PpoConfig { total_timesteps: 256, n_envs: 1, n_steps: 256, ..PpoConfig::default() };
    (0..2)
        .map(|i| {
            let p = train(|_| make(i), &cfg, 1, &(), |_| {}).unwrap().policy;
            ExpertData::from_trajectories(&rollouts(&mut make(i), &p, 3, 7, "point_reach", "d", None)).unwrap()
        })
        .collect()
}

fn small() -> RimeConfig {
    RimeConfig {
        ppo: PpoConfig { n_steps: 120, batch_size: 40, n_epochs: 2, ..config(4).ppo },
        disc_batch: 32,
        warmup_passes: 3,
        obs_norm_iterations: 2,
        ..config(4)
    }
}

#[test]
fn resume_from_a_json_checkpoint_is_exact() {
    let cfg = small();
    let mut whole = Rime::new(&cfg, cheap_experts(), make, 5).unwrap();
    while !whole.is_done() {
        whole.iterate(&());
    }
    let mut first = Rime::new(&cfg, cheap_experts(), make, 5).unwrap();
    // Stop inside the warm-up and before the observation statistics freeze.
    first.iterate(&());
    let json = serde_json::to_string(&first.checkpoint()).unwrap();
    drop(first);
    let ckpt: RimeCheckpoint = serde_json::from_str(&json).unwrap();
    let mut second = Rime::resume(ckpt, cheap_experts(), make).unwrap();
    assert_eq!(second.iteration(), 1);
    while !second.is_done() {
        second.iterate(&());
    }
    same(&second.checkpoint(), &whole.checkpoint());
    // A checkpoint for another number of designs is refused with a message.
    let ckpt = whole.checkpoint();
    let err = Rime::resume(ckpt, cheap_experts()[..1].to_vec(), make).err().unwrap();
    assert!(err.contains("designs"), "{err}");
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut r = Rime::new(&small(), cheap_experts(), make, 8).unwrap();
            while !r.is_done() {
                r.iterate(&());
            }
            r.checkpoint()
        })
    };
    same(&run(1), &run(3));
}

/// PointReach with an optional empty action box (the paper's disabled design) or a third action value.
struct Boxed {
    inner: PointReach,
    low_high: (f32, f32),
    dims: usize,
}

impl Env for Boxed {
    type Design = PointReachDesign;
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }
    fn action_space(&self) -> edirl_learn::ActionSpace {
        edirl_learn::ActionSpace::Box { low: vec![self.low_high.0; self.dims], high: vec![self.low_high.1; self.dims] }
    }
    fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.inner.reset(seed)
    }
    fn step(&mut self, a: &[f32]) -> edirl_learn::Step {
        let mut a = a[..2].to_vec();
        a.iter_mut().for_each(|x| *x = x.clamp(self.low_high.0, self.low_high.1));
        self.inner.step(&a)
    }
    fn design(&self) -> PointReachDesign {
        self.inner.design()
    }
    fn set_design(&mut self, d: PointReachDesign) -> Result<(), String> {
        self.inner.set_design(d)
    }
}

/// A disabled design (empty action box) among RIME's designs runs (its box differs from the others'); designs
/// with different action sizes are refused with a message, not a panic.
#[test]
fn a_disabled_design_shares_the_policy_and_mismatched_sizes_are_refused() {
    let boxed = |i: usize| Boxed { inner: make(0), low_high: if i == 1 { (0.0, 0.0) } else { (-1.0, 1.0) }, dims: 2 };
    let mut r = Rime::new(&small(), cheap_experts(), boxed, 2).unwrap();
    let st = r.iterate(&());
    assert_eq!(st.argmin_share.len(), 2);
    assert!((st.argmin_share.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    let odd = |i: usize| Boxed { inner: make(0), low_high: (-1.0, 1.0), dims: 2 + i };
    let err = Rime::new(&small(), cheap_experts(), odd, 2).err().unwrap();
    assert!(err.contains("design 1"), "{err}");
}
