//! The `edirl_learn::Env` bridge: determinism, episode ends, designs, and a short PPO run (no performance claim).
use edirl_learn::{ActionSpace, Env, PpoConfig, VecEnv};
use edirl_mujoco::learn::{ActionBounds, LearnEnv};
use edirl_mujoco::*;

fn actions(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            (0..dim)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    ((x >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
                })
                .collect()
        })
        .collect()
}

fn rollout(env: &mut LearnEnv, seed: u64, n: usize) -> (Vec<f32>, Vec<f64>, Vec<(bool, bool)>) {
    let mut obs = env.reset(seed);
    let mut rewards = Vec::new();
    let mut ends = Vec::new();
    for a in actions(n, env.action_space().dim(), seed) {
        let s = env.step(&a);
        obs.extend(&s.obs);
        rewards.push(s.reward);
        ends.push((s.terminated, s.truncated));
        if s.terminated || s.truncated {
            break;
        }
    }
    (obs, rewards, ends)
}

#[test]
fn spaces_match_the_tasks() {
    for (task, obs, act) in [
        (Task::Hopper, 11, 3),
        (Task::HalfCheetah, 17, 6),
        (Task::Swimmer, 8, 2),
        (Task::Ant, 105, 8),
        (Task::Walker2d, 17, 6),
    ] {
        let env = LearnEnv::new(task, &Design::base(), EnvOptions::default()).unwrap();
        assert_eq!(env.obs_dim(), obs, "{task:?}");
        assert_eq!(env.action_space(), ActionSpace::Box { low: vec![-1.0; act], high: vec![1.0; act] }, "{task:?}");
    }
}

#[test]
fn reset_and_step_are_deterministic() {
    for task in Task::ALL {
        let mut a = LearnEnv::new(task, &Design::base(), EnvOptions::default()).unwrap();
        let mut b = LearnEnv::new(task, &Design::base(), EnvOptions::default()).unwrap();
        let ra = rollout(&mut a, 7, 50);
        // b first runs another episode: the outcome depends on the seed only
        rollout(&mut b, 8, 20);
        let rb = rollout(&mut b, 7, 50);
        assert_eq!(ra, rb, "{task:?}");
        assert_eq!(ra.0.len() % a.obs_dim(), 0);
        let rc = rollout(&mut a, 9, 50);
        assert_ne!(ra.0[..a.obs_dim()], rc.0[..a.obs_dim()], "{task:?}: another seed, another start");
    }
}

#[test]
fn truncates_at_the_episode_limit() {
    let opts = EnvOptions { max_steps: 25, ..Default::default() };
    let mut env = LearnEnv::new(Task::Swimmer, &Design::base(), opts).unwrap();
    let (_, rewards, ends) = rollout(&mut env, 1, 100);
    assert_eq!(rewards.len(), 25);
    assert!(ends[..24].iter().all(|&e| e == (false, false)));
    assert_eq!(ends[24], (false, true));
}

#[test]
fn hopper_terminates_when_it_falls() {
    let mut env = LearnEnv::new(Task::Hopper, &Design::base(), EnvOptions::default()).unwrap();
    // Maximal constant torques topple it well before the 1000-step limit.
    env.reset(3);
    let mut n = 0;
    let last = loop {
        let s = env.step(&[1.0, -1.0, 1.0]);
        n += 1;
        if s.terminated || s.truncated || n > 1000 {
            break s;
        }
    };
    assert!(last.terminated && !last.truncated, "after {n} steps");
    assert!(n < 200, "{n}");
    assert!(!env.inner().is_healthy());
}

#[test]
fn vec_env_runs_and_auto_resets() {
    let opts = EnvOptions { max_steps: 30, ..Default::default() };
    let mut venv = VecEnv::from_factory(2, LearnEnv::factory(Task::HalfCheetah, Design::base(), opts), 5);
    let mut episodes = 0;
    for a in actions(60, 12, 2) {
        let s = venv.step(&a);
        episodes += s.episodes.iter().flatten().count();
        assert!(s.terminated.iter().all(|t| !t));
    }
    assert_eq!(episodes, 4);
}

#[test]
fn designs_round_trip_and_apply() {
    let path = reference_env_sets_dir().join("ant/test.json");
    let designs = Task::Ant.parse_designs(&path).unwrap();
    for nd in &designs {
        let json = serde_json::to_string(&nd.design).unwrap();
        let back: Design = serde_json::from_str(&json).unwrap();
        assert_eq!(back, nd.design, "{json}");
    }
    // A disabled leg shows in the design-derived box but not in the base one.
    let legs = Design { disabled_legs: vec![2], ..Design::base() };
    let mut env = LearnEnv::new(Task::Ant, &Design::base(), EnvOptions::default()).unwrap();
    env.set_design(legs.clone()).unwrap();
    assert_eq!(env.design(), legs);
    let ActionSpace::Box { low, high } = env.action_space() else { panic!() };
    assert_eq!((low[2], high[2], low[3], high[3], low[0], high[0]), (0.0, 0.0, 0.0, 0.0, -1.0, 1.0));
    let base = LearnEnv::with_bounds(Task::Ant, &legs, EnvOptions::default(), ActionBounds::Base).unwrap();
    assert_eq!(base.action_space(), ActionSpace::Box { low: vec![-1.0; 8], high: vec![1.0; 8] });
    // Gravity from a design is in effect after set_design.
    let mut h = LearnEnv::new(Task::Hopper, &Design::base(), EnvOptions::default()).unwrap();
    h.set_design(Design { gravity: Some(-3.0), ..Design::base() }).unwrap();
    assert_eq!(h.inner().model().opt().gravity[2], -3.0);
    assert!(serde_json::from_str::<Design>(r#"{"mass": 1}"#).is_err());
}

#[test]
fn short_ppo_run_produces_a_learning_curve() {
    let cfg = PpoConfig { total_timesteps: 4096, n_steps: 1024, n_envs: 2, ..Default::default() };
    let opts = EnvOptions { max_steps: 200, ..Default::default() };
    let run = || {
        let mut updates = Vec::new();
        let out =
            edirl_learn::train(LearnEnv::factory(Task::Swimmer, Design::base(), opts.clone()), &cfg, 11, &(), |u| {
                updates.push(u.clone())
            })
            .unwrap();
        (out, updates)
    };
    let (out, updates) = run();
    assert_eq!(updates.len(), 2);
    assert_eq!(updates.last().unwrap().env_steps, 4096);
    assert_eq!(out.curve.len(), 20, "2 copies x 2048 steps / 200-step episodes");
    assert!(out.curve.iter().all(|p| p.episode_length == 200 && p.episode_return.is_finite()));
    let (again, _) = run();
    assert_eq!(out.curve, again.curve, "deterministic for a seed");
    let file = std::env::temp_dir().join(format!("edirl-mujoco-learn-{}.csv", std::process::id()));
    edirl_learn::write_curve_csv(&file, &out.curve).unwrap();
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::remove_file(&file).ok();
    assert_eq!(text.lines().count(), 21);
}

/// The point-mass maze through the bridge: every published design works, episodes truncate at 250 steps, a
/// disabled design has an empty action box, and a short PPO run on it completes.
#[test]
fn point_mass_maze_through_the_bridge() {
    use edirl_mujoco::learn::MazeLearnEnv;
    use edirl_mujoco::pointmaze::{parse_maze_designs, MAX_STEPS};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/reference-env-sets/maze");
    let demo = parse_maze_designs(&root.join("demo.json")).unwrap();
    for (_, d) in &demo {
        let mut env = MazeLearnEnv::new(d).unwrap();
        assert_eq!(env.reset(1).len(), 5);
        let space = env.action_space();
        if d.disabled {
            assert!(matches!(&space, ActionSpace::Box { low, high } if low.iter().chain(high).all(|&x| x == 0.0)));
        }
        let mut steps = 0;
        loop {
            let s = env.step(&[1.0, 1.0]);
            steps += 1;
            assert!(!s.terminated);
            if s.truncated {
                break;
            }
        }
        assert_eq!(steps, MAX_STEPS);
    }
    let base = demo[0].1.clone();
    let cfg = PpoConfig {
        n_envs: 2,
        n_steps: 500,
        batch_size: 100,
        n_epochs: 2,
        total_timesteps: 2_000,
        ..PpoConfig::default()
    };
    let out = edirl_learn::train(MazeLearnEnv::factory(base), &cfg, 3, &(), |_| {}).unwrap();
    assert!(!out.curve.is_empty());
}
