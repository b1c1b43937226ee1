//! Exact snapshots (`edirl_learn::Env::snapshot` / `restore`): a restored copy steps bitwise like the original, for
//! every MuJoCo task and the point-mass maze; malformed snapshots give errors naming the field, not panics.
use edirl_learn::{Env, Step, VecEnv};
use edirl_mujoco::learn::{LearnEnv, MazeLearnEnv};
use edirl_mujoco::pointmaze::{parse_maze_designs, MazeDesign};
use edirl_mujoco::*;
use serde_json::Value;

/// A fixed, varied action sequence in [-1, 1].
fn action(t: usize, dim: usize) -> Vec<f32> {
    (0..dim).map(|i| (t as f32 * 0.37 + i as f32 * 1.3).sin() * 0.9).collect()
}

/// Bit patterns of a step: observations, reward and both flags.
fn bits(s: &Step) -> (Vec<u32>, u64, bool, bool) {
    (s.obs.iter().map(|x| x.to_bits()).collect(), s.reward.to_bits(), s.terminated, s.truncated)
}

/// The snapshot after a round trip through JSON text, as in a checkpoint file.
fn through_text(snap: Value) -> Value {
    serde_json::from_str(&serde_json::to_string(&snap).unwrap()).unwrap()
}

/// Steps `env` 30 times, snapshots it, restores into `fresh` (first moved elsewhere by another episode), then steps
/// both 30 more times and checks every step bitwise, then the next reset.
fn check_exact<E: Env>(name: &str, mut env: E, mut fresh: E, seed: u64) {
    let dim = env.action_space().dim();
    env.reset(seed);
    for t in 0..30 {
        env.step(&action(t, dim));
    }
    fresh.reset(seed + 1);
    for t in 0..7 {
        fresh.step(&action(t + 100, dim));
    }
    let snap = env.snapshot().unwrap_or_else(|| panic!("{name}: no snapshot"));
    fresh.restore(&through_text(snap.clone())).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(fresh.snapshot().unwrap(), snap, "{name}: the restored copy snapshots the same");
    for t in 30..60 {
        let a = action(t, dim);
        assert_eq!(bits(&env.step(&a)), bits(&fresh.step(&a)), "{name}: step {t}");
    }
    assert_eq!(env.reset(seed + 2), fresh.reset(seed + 2), "{name}: next reset");
    let a = action(0, dim);
    assert_eq!(bits(&env.step(&a)), bits(&fresh.step(&a)), "{name}: first step after the reset");
}

fn design(task: Task, set: &str, key: &str) -> Design {
    let path = reference_env_sets_dir().join(task.name()).join(format!("{set}.json"));
    task.parse_designs(&path).unwrap().into_iter().find(|d| d.key == key).unwrap().design
}

fn maze(set: &str, key: &str) -> MazeDesign {
    let path = reference_env_sets_dir().join("maze").join(format!("{set}.json"));
    parse_maze_designs(&path).unwrap().into_iter().find(|(k, _)| k == key).unwrap().1
}

#[test]
fn mujoco_tasks_resume_bitwise() {
    // Hopper and Ant as the brief's cases, on a published design (contacts with the floor: the solver's warm start
    // matters); the other tasks too, on their base model.
    for (task, d) in [(Task::Hopper, design(Task::Hopper, "demo", "5")), (Task::Ant, design(Task::Ant, "test", "3"))]
        .into_iter()
        .chain([Task::HalfCheetah, Task::Swimmer, Task::Walker2d].map(|t| (t, Design::base())))
    {
        let make = || LearnEnv::new(task, &d, EnvOptions::default()).unwrap();
        check_exact(task.name(), make(), make(), 3);
    }
}

#[test]
fn maze_resumes_bitwise_with_targets_found() {
    let d = maze("demo", "3");
    let make = || MazeLearnEnv::new(&d).unwrap();
    // Drive towards target 1 at (.5, .3) first, so a discovered flag is part of the snapshot.
    let mut env = make();
    env.reset(1);
    for _ in 0..30 {
        env.step(&[0.6, 0.9]);
    }
    assert_eq!(env.inner().flags(), [false, true, false], "target 1 found in the first 30 steps");
    let mut copy = make();
    copy.restore(&through_text(env.snapshot().unwrap())).unwrap();
    assert_eq!((copy.inner().flags(), copy.inner().targets()), (env.inner().flags(), env.inner().targets()));
    assert_eq!(copy.inner().elapsed_steps(), 30);
    for t in 30..260 {
        let a = action(t, 2);
        assert_eq!(bits(&env.step(&a)), bits(&copy.step(&a)), "step {t}");
    }
    // And the generic check (it ends on the 250-step truncation flag, which both report).
    check_exact("maze", make(), make(), 5);
    check_exact(
        "maze test 2",
        MazeLearnEnv::new(&maze("test", "2")).unwrap(),
        MazeLearnEnv::new(&maze("test", "2")).unwrap(),
        9,
    );
}

#[test]
fn vec_env_restores_exactly() {
    // What PPO's checkpoints use: every copy's snapshot through VecEnv.
    let make = LearnEnv::factory(Task::Hopper, Design::base(), EnvOptions { max_steps: 40, ..Default::default() });
    let mut a = VecEnv::from_factory(2, make.clone(), 11);
    let mut b = VecEnv::from_factory(2, make, 12);
    let act = |t: usize| [action(t, 3), action(t + 50, 3)].concat();
    for t in 0..25 {
        a.step(&act(t));
    }
    let snap: edirl_learn::VecEnvSnapshot =
        serde_json::from_str(&serde_json::to_string(&a.snapshot()).unwrap()).unwrap();
    assert!(b.restore(&snap).unwrap(), "every copy restored exactly");
    for t in 25..100 {
        let (sa, sb) = (a.step(&act(t)).clone(), b.step(&act(t)).clone());
        assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "step {t}");
    }
}

#[test]
fn malformed_snapshots_are_errors() {
    let mut hopper = LearnEnv::new(Task::Hopper, &Design::base(), EnvOptions::default()).unwrap();
    hopper.step(&[0.1, 0.2, 0.3]);
    let good = hopper.snapshot().unwrap();
    let before = hopper.snapshot().unwrap();
    let err = |env: &mut dyn FnMut(&Value) -> Result<(), String>, snap: Value| env(&snap).unwrap_err();
    let mut restore = |s: &Value| hopper.restore(s);
    let mut short = good.clone();
    short["state"].as_array_mut().unwrap().pop();
    let e = err(&mut restore, short);
    assert!(e.contains("state: expected") && e.contains("numbers, got"), "{e}");
    let mut bad = good.clone();
    bad["xpos"] = serde_json::json!([1.0, 2.0]);
    assert!(err(&mut restore, bad).contains("xpos: expected 15 numbers, got 2"));
    let mut bad = good.clone();
    bad["state"][3] = serde_json::json!("x");
    assert!(err(&mut restore, bad).contains("state: [3] must be a number"));
    let mut bad = good.clone();
    bad["steps"] = serde_json::json!(-1);
    assert!(err(&mut restore, bad).contains("steps: expected a non-negative integer"));
    let mut bad = good.clone();
    bad.as_object_mut().unwrap().remove("cfrc_ext");
    assert!(err(&mut restore, bad).contains("field \"cfrc_ext\" missing"));
    assert!(err(&mut restore, serde_json::json!([1, 2])).contains("expected a JSON object"));
    let ant = LearnEnv::new(Task::Ant, &Design::base(), EnvOptions::default()).unwrap();
    assert!(err(&mut restore, ant.snapshot().unwrap()).contains("task: \"ant\", but this environment is \"hopper\""));
    let maze_env = MazeLearnEnv::new(&MazeDesign::base(0)).unwrap();
    assert!(err(&mut restore, maze_env.snapshot().unwrap()).contains("env: \"point_maze\", expected \"mujoco\""));
    // A failed restore leaves the environment as it was.
    assert_eq!(hopper.snapshot().unwrap(), before);

    let mut m = MazeLearnEnv::new(&MazeDesign::base(0)).unwrap();
    let good = m.snapshot().unwrap();
    let mut restore = |s: &Value| m.restore(s);
    let mut short = good.clone();
    short["xpos"].as_array_mut().unwrap().push(serde_json::json!(0.0));
    assert!(err(&mut restore, short).contains("point-maze snapshot: xpos: expected"));
    let mut bad = good.clone();
    bad["flags"] = serde_json::json!([true, false]);
    assert!(err(&mut restore, bad).contains("flags: expected 3 booleans"));
    assert!(err(&mut restore, hopper_snapshot()).contains("env: \"mujoco\", expected \"point_maze\""));
}

fn hopper_snapshot() -> Value {
    LearnEnv::new(Task::Hopper, &Design::base(), EnvOptions::default()).unwrap().snapshot().unwrap()
}
