//! Designs really change the physics, and the env conventions hold.
use edirl_mujoco::*;

fn torso_height_after(task: Task, design: &Design, n: usize) -> f64 {
    let mut env = MujocoEnv::new(task, design, EnvOptions::default()).unwrap();
    env.reset(0);
    // start from the exact initial pose, at rest, lifted 1 m so nothing touches the floor
    let mut q = env.qpos().to_vec();
    let v = vec![0.0; env.qvel().len()];
    let zi = if task == Task::Ant { 2 } else { 1 };
    let q0 = edirl_mujoco::load_model(task, &Design::base()).unwrap().qpos0().to_vec();
    q.copy_from_slice(&q0);
    q[zi] += 1.0;
    env.set_state(&q, &v);
    let zero = vec![0.0; env.action_dim()];
    for _ in 0..n {
        env.step(&zero);
    }
    // Height of the whole body's centre of mass (torso subtree): joint-limit forces at the initial pose (Ant's
    // ankles start outside their range) are internal, so it follows 1/2 g t^2 exactly while nothing touches the floor.
    env.data_mut().forward();
    env.data().subtree_com()[1][2]
}

#[test]
fn gravity_changes_a_free_fall() {
    for task in [Task::Hopper, Task::HalfCheetah, Task::Ant, Task::Walker2d] {
        let z0 = torso_height_after(task, &Design::base(), 0);
        // 0.2 s: even at g = -16 the fall (0.32 m) stays above the floor from a 1 m lift
        let dt = MujocoEnv::new(task, &Design::base(), EnvOptions::default()).unwrap().dt();
        let n = (0.2 / dt).round() as usize;
        let weak = Design { gravity: Some(-4.0), ..Design::base() };
        let strong = Design { gravity: Some(-16.0), ..Design::base() };
        let (dw, ds) = (z0 - torso_height_after(task, &weak, n), z0 - torso_height_after(task, &strong, n));
        let t = n as f64 * MujocoEnv::new(task, &weak, EnvOptions::default()).unwrap().dt();
        eprintln!(
            "{task:?}: fall in {t:.3}s: g=-4 {dw:.4} m, g=-16 {ds:.4} m (free fall {:.4} / {:.4})",
            2.0 * t * t,
            8.0 * t * t
        );
        // close to 1/2 g t^2 (HalfCheetah integrates with semi-implicit Euler: +5%) (the floor is out of reach for these short falls)
        assert!((dw - 0.5 * 4.0 * t * t).abs() < 0.1 * 0.5 * 4.0 * t * t, "{dw}");
        assert!((ds - 0.5 * 16.0 * t * t).abs() < 0.1 * 0.5 * 16.0 * t * t, "{ds}");
    }
}

#[test]
fn swimmer_gravity_has_no_effect() {
    // Planar swimmer: gravity acts perpendicular to its plane (a quirk the notes list).
    let run = |g: f64| {
        let mut env =
            MujocoEnv::new(Task::Swimmer, &Design { gravity: Some(g), ..Design::base() }, EnvOptions::default())
                .unwrap();
        env.reset(1);
        for _ in 0..50 {
            env.step(&[1.0, -1.0]);
        }
        env.qpos().to_vec()
    };
    let (a, b) = (run(-3.0), run(-14.0));
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-9, "{a:?} vs {b:?}");
    }
}

fn trajectory(task: Task, design: &Design, n: usize) -> Vec<f64> {
    let mut env = MujocoEnv::new(task, design, EnvOptions::default()).unwrap();
    env.reset(5);
    let a: Vec<f64> = (0..env.action_dim()).map(|i| if i % 2 == 0 { 0.8 } else { -0.6 }).collect();
    for _ in 0..n {
        env.step(&a);
    }
    env.qpos().to_vec()
}

#[test]
fn heavier_body_changes_the_dynamics() {
    for (task, body) in
        [(Task::Hopper, 4), (Task::HalfCheetah, 1), (Task::Swimmer, 3), (Task::Ant, 1), (Task::Walker2d, 4)]
    {
        let mut heavy = Design::base();
        let m0 = load_model(task, &Design::base()).unwrap().body_mass()[body];
        heavy.masses.insert(body, 3.0 * m0);
        let (a, b) = (trajectory(task, &Design::base(), 30), trajectory(task, &heavy, 30));
        let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
        eprintln!("{task:?}: body {body} x3 mass -> qpos L1 difference {diff:.4}");
        assert!(diff > 1e-3, "{task:?}: {diff}");
        // set_const was run: the subtree mass reflects the edit
        let m = load_model(task, &heavy).unwrap();
        assert!(
            (m.body_subtreemass()[0] - (load_model(task, &Design::base()).unwrap().body_subtreemass()[0] + 2.0 * m0))
                .abs()
                < 1e-9
        );
    }
}

#[test]
fn half_length_changes_contacts() {
    // A much longer foot capsule changes how the hopper lands.
    let mut long = Design::base();
    long.half_lengths.insert(4, 0.5);
    let (a, b) = (trajectory(Task::Hopper, &Design::base(), 60), trajectory(Task::Hopper, &long, 60));
    let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
    assert!(diff > 1e-3, "{diff}");
    let m = load_model(Task::Hopper, &long).unwrap();
    assert!((m.geom_rbound()[4] - 0.56).abs() < 1e-12);
    // The same for the walker's right foot (geom 4, half-length .1 -> .3).
    let mut long = Design::base();
    long.half_lengths.insert(4, 0.3);
    let (a, b) = (trajectory(Task::Walker2d, &Design::base(), 60), trajectory(Task::Walker2d, &long, 60));
    let diff: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
    assert!(diff > 1e-3, "walker: {diff}");
}

#[test]
fn published_walker_designs_change_the_dynamics() {
    let path = reference_env_sets_dir().join("walker/demo.json");
    let demo = Task::Walker2d.parse_designs(&path).unwrap();
    let base = trajectory(Task::Walker2d, &demo[0].design, 40);
    assert_eq!(base, trajectory(Task::Walker2d, &Design::base(), 40), "demo 0 is the base model (g = -9.81)");
    for nd in &demo[1..19] {
        let t = trajectory(Task::Walker2d, &nd.design, 40);
        let diff: f64 = base.iter().zip(&t).map(|(x, y)| (x - y).abs()).sum();
        assert!(diff > 1e-3, "walker demo {}: {diff}", nd.key);
    }
}

#[test]
fn conventions() {
    for task in Task::ALL {
        let env = MujocoEnv::new(task, &Design::base(), EnvOptions::default()).unwrap();
        let (dt, nu) = (env.dt(), env.action_dim());
        let want = match task {
            Task::Hopper => (0.008, 3, 11),
            Task::HalfCheetah => (0.05, 6, 17),
            Task::Swimmer => (0.04, 2, 8),
            Task::Ant => (0.05, 8, 105),
            Task::Walker2d => (0.008, 6, 17),
        };
        assert!((dt - want.0).abs() < 1e-12 && nu == want.1 && env.obs().len() == want.2, "{task:?}");
    }
    // reset is seeded
    let mut e = MujocoEnv::new(Task::HalfCheetah, &Design::base(), EnvOptions::default()).unwrap();
    let (a, b, c) = (e.reset(1), e.reset(2), e.reset(1));
    assert_eq!(a, c);
    assert_ne!(a, b);
    // truncation at max_steps; no termination for cheetah
    let mut e =
        MujocoEnv::new(Task::HalfCheetah, &Design::base(), EnvOptions { max_steps: 1000, ..Default::default() })
            .unwrap();
    e.reset(0);
    let mut n = 0;
    loop {
        let s = e.step(&[0.3; 6]);
        n += 1;
        assert!(!s.terminated);
        if s.truncated {
            break;
        }
    }
    assert_eq!(n, 1000);
    // reward = x_velocity - 0.1 |a|^2
    let s = e.step(&[0.5; 6]);
    assert!((s.reward - (s.x_velocity - 0.1 * 6.0 * 0.25)).abs() < 1e-12);
    // hopper: zero action falls over and terminates well before 1000 steps; reward = v + 1 - 1e-3|a|^2 while healthy
    let mut h = MujocoEnv::new(Task::Hopper, &Design::base(), EnvOptions::default()).unwrap();
    h.reset(0);
    let mut t = None;
    for i in 0..1000 {
        let s = h.step(&[0.0; 3]);
        assert!(s.obs[5..].iter().all(|v| v.abs() <= 10.0), "qvel clipped");
        if s.terminated {
            t = Some(i);
            assert!((s.reward - s.x_velocity).abs() < 1e-12, "no healthy reward on the unhealthy step");
            break;
        }
        assert!((s.reward - (s.x_velocity + 1.0)).abs() < 1e-12);
    }
    assert!(t.is_some(), "hopper with zero action should fall");
    // swimmer reference observation: 10-d, obs[0]/10 and obs[1]/4 in step only
    let mut s = MujocoEnv::new(
        Task::Swimmer,
        &Design::base(),
        EnvOptions { reference_swimmer_obs: true, ..Default::default() },
    )
    .unwrap();
    let o = s.reset(0);
    assert_eq!(o.len(), 10);
    assert_eq!(o[0], s.qpos()[0]);
    let st = s.step(&[1.0, 1.0]);
    assert!((st.obs[0] - s.qpos()[0] / 10.0).abs() < 1e-15 && (st.obs[1] - s.qpos()[1] / 4.0).abs() < 1e-15);
}

#[test]
fn env_is_send() {
    fn is_send<T: Send>() {}
    is_send::<MujocoEnv>();
    let h = std::thread::spawn(|| {
        let mut e = MujocoEnv::new(Task::Swimmer, &Design::base(), EnvOptions::default()).unwrap();
        e.step(&[0.1, 0.1]).reward
    });
    assert!(h.join().unwrap().is_finite());
}

#[test]
fn walker_conventions() {
    // Walker2d-v5: reward = dx/dt + 1 (while healthy) - 1e-3 |a|^2; terminated once z leaves (.8, 2) or the torso
    // angle leaves (-1, 1); qvel clipped to ±10 in the observation; reset noise U(±5e-3) on qpos and qvel.
    let mut w = MujocoEnv::new(Task::Walker2d, &Design::base(), EnvOptions::default()).unwrap();
    let o = w.reset(4);
    let q0 = load_model(Task::Walker2d, &Design::base()).unwrap().qpos0().to_vec();
    assert_eq!(o.len(), 17);
    assert!(w.qpos().iter().zip(&q0).all(|(q, q0)| (q - q0).abs() <= 5e-3), "qpos noise");
    assert!(w.qvel().iter().all(|v| v.abs() <= 5e-3) && w.qvel().iter().any(|&v| v != 0.0), "qvel noise");
    assert_eq!(&o[..8], &w.qpos()[1..]);
    let a = [0.5, -0.5, 0.5, -0.5, 0.5, -0.5];
    let mut end = None;
    for i in 0..1000 {
        let s = w.step(&a);
        assert!(s.obs[8..].iter().all(|v| v.abs() <= 10.0), "qvel clipped");
        let (z, angle) = (w.qpos()[1], w.qpos()[2]);
        let healthy = 0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0;
        assert_eq!(s.terminated, !healthy);
        let want = s.x_velocity + if healthy { 1.0 } else { 0.0 } - 1e-3 * 1.5;
        assert!((s.reward - want).abs() < 1e-12, "{i}: {} vs {want}", s.reward);
        if s.terminated {
            end = Some(i);
            break;
        }
    }
    assert!(end.is_some(), "constant torques topple the walker");
}

/// With `terminate_when_unhealthy` off, Hopper and Walker2d run to the time limit although they fall (fixed
/// horizons for adversarial IRL); with the default they terminate, and the rewards of the steps both runs share are
/// identical. (Ant goes through the same line of `MujocoEnv::step`; full torque does not topple it in 300 steps.)
#[test]
fn fixed_horizon_option_removes_early_termination() {
    for task in [Task::Hopper, Task::Walker2d] {
        let run = |terminate: bool| {
            let opts = EnvOptions { max_steps: 300, terminate_when_unhealthy: terminate, ..Default::default() };
            let mut env = MujocoEnv::new(task, &Design::base(), opts).unwrap();
            env.reset(3);
            let n_act = env.action_dim();
            let mut rewards = Vec::new();
            loop {
                // Full torque on every actuator: the robot falls over well within 300 steps.
                let s = env.step(&vec![1.0; n_act]);
                rewards.push(s.reward);
                if s.terminated || s.truncated {
                    return (rewards, s.terminated);
                }
            }
        };
        let (early, terminated) = run(true);
        let (fixed, fixed_terminated) = run(false);
        assert!(terminated && early.len() < 300, "{task:?} did not fall: {} steps", early.len());
        assert!(
            !fixed_terminated && fixed.len() == 300,
            "{task:?}: {} steps, terminated {fixed_terminated}",
            fixed.len()
        );
        assert_eq!(&fixed[..early.len()], &early[..], "{task:?}: shared steps differ");
    }
}
