//! The continuous point-mass maze: published designs load and step; observation, reward, walls and the disabled
//! design behave as the reference notes (section 1) say.
use edirl_mujoco::pointmaze::*;
use edirl_mujoco::reference_env_sets_dir;
use std::time::Instant;

fn designs(set: &str) -> Vec<(String, MazeDesign)> {
    parse_maze_designs(&reference_env_sets_dir().join("maze").join(format!("{set}.json"))).unwrap()
}

fn demo(id: i64) -> MazeDesign {
    designs("demo").into_iter().map(|(_, d)| d).find(|d| d.params_id == id).unwrap()
}

/// A fresh env of `design` at the start, at rest (no reset noise).
fn at_rest(design: &MazeDesign) -> PointMaze {
    let mut e = PointMaze::new(design).unwrap();
    e.reset(0);
    e.set_state(&[0.0, 0.0], &[0.0, 0.0]);
    e
}

#[test]
fn every_published_design_loads_and_steps() {
    let (d, t) = (designs("demo"), designs("test"));
    assert_eq!(d.iter().map(|(_, d)| d.params_id).collect::<Vec<_>>(), (0..20).collect::<Vec<_>>());
    assert_eq!(t.iter().map(|(_, d)| d.params_id).collect::<Vec<_>>(), (20..30).collect::<Vec<_>>());
    let walls: Vec<usize> = d.iter().chain(&t).map(|(_, d)| d.walls().len()).collect();
    assert_eq!(&walls[..20], &[0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 2, 2, 2, 2, 0]);
    assert!(walls[20..].iter().all(|&n| (2..=4).contains(&n)), "{walls:?}");
    assert_eq!(demo(1).walls(), vec![[0.22, 0.6, 0.22, 0.1]]);
    assert!(demo(19).disabled && d.iter().filter(|(_, d)| d.disabled).count() == 1);
    for (key, design) in d.iter().chain(&t) {
        let mut e = PointMaze::new(design).unwrap();
        // 4 border capsules + the design's walls + ball + 3 targets
        assert_eq!(e.model().ffi().ngeom as usize, 8 + design.walls().len(), "{key}");
        let o = e.reset(3);
        assert_eq!(o.len(), PointMaze::OBS_DIM);
        let mut ret = 0.0;
        for i in 0..250 {
            let s = e.step(&[(i as f64 * 0.1).sin(), (i as f64 * 0.07).cos()]);
            assert!(s.obs.iter().all(|x| x.is_finite()) && !s.terminated);
            assert_eq!(s.truncated, i == 249);
            ret += s.reward;
            // inside the border (centre 0.05 from the border lines, up to the contact's give)
            assert!(s.obs[..2].iter().all(|&x| (-0.06..=0.56).contains(&x)), "{key}: {:?}", s.obs);
        }
        assert!(ret <= 3.0, "{key}: {ret}");
    }
}

#[test]
fn observation_and_one_step() {
    let mut e = PointMaze::new(&MazeDesign::base(0)).unwrap();
    assert!((e.dt() - 0.05).abs() < 1e-15);
    assert_eq!(e.action_bounds(), vec![(-1.0, 1.0); 2]);
    assert!((e.model().body_mass()[1] - 0.113).abs() < 5e-4, "ball mass {}", e.model().body_mass()[1]);
    // reset: exactly the start (qpos = 0), flags clear; reset noise on qvel only, seeded, within ±0.01
    assert_eq!(e.reset(7), vec![0.3, 0.0, 0.0, 0.0, 0.0]);
    let v = e.data().qvel().to_vec();
    assert!(v.iter().all(|x| x.abs() <= 0.01) && v.iter().any(|&x| x != 0.0), "{v:?}");
    e.reset(8);
    assert_ne!(e.data().qvel(), &v[..]);
    e.reset(7);
    assert_eq!(e.data().qvel(), &v[..]);

    // One full-force step from rest. The notes measured 0.0075 with MuJoCo 4.0.1 (on the observed xpos, which lags
    // qpos by one substep); with 3.17.0 it is 0.007490. Tolerance 2e-4.
    let mut e = at_rest(&MazeDesign::base(0));
    let s = e.step(&[1.0, 0.0]);
    let dx = s.obs[0] - 0.3;
    eprintln!("one full-force step: xpos moved {dx:.6}, qpos {:.6}", e.ball_qpos()[0] - 0.3);
    assert!((dx - 0.0075).abs() < 2e-4, "{dx}");
    assert_eq!(s.obs[1], 0.0);
    // the observation is data.xpos, one substep behind qpos
    assert!(e.ball_qpos()[0] - 0.3 > dx + 1e-3);
    // top speed about 1 m/s (force 1 / damping 1)
    let mut e = at_rest(&MazeDesign::base(0));
    e.set_state(&[-0.34, 0.0], &[0.0, 0.0]);
    for _ in 0..12 {
        e.step(&[1.0, 0.0]);
    }
    let vx = e.data().qvel()[0];
    assert!(e.obs()[0] < 0.54, "hit the border");
    assert!((vx - 1.0).abs() < 0.02, "top speed {vx}");
}

/// Drives the ball towards `goal` (P-control on the observed position), checking each step's reward against a hand
/// computation from the previous observation; returns (steps, total target reward, total action cost).
fn drive(e: &mut PointMaze, goal: [f64; 2], max: usize) -> (usize, f64, f64) {
    let mut obs = e.obs();
    let (mut hits, mut cost) = (0.0, 0.0);
    for i in 0..max {
        let a = [((goal[0] - obs[0]) * 20.0).clamp(-1.0, 1.0), ((goal[1] - obs[1]) * 20.0).clamp(-1.0, 1.0)];
        let targets = e.targets();
        let s = e.step(&a);
        let c = 0.001 * (a[0] * a[0] + a[1] * a[1]);
        // hand computation of the target part, from the pre-step observation and targets
        let near = targets.iter().position(|t| {
            let d = ((obs[0] - t[0]).powi(2) + (obs[1] - t[1]).powi(2) + t[2] * t[2]).sqrt();
            d > 1e-8 && d <= 0.075
        });
        let want = if near.is_some() { 1.0 } else { 0.0 } - c;
        assert!((s.reward - want).abs() < 1e-15, "step {i}: {} vs {want}", s.reward);
        if let Some(t) = near {
            assert_eq!(s.obs[2 + t], 1.0);
            assert_eq!(obs[2 + t], 0.0);
            assert_eq!(e.targets()[t], TARGET_GONE);
        }
        hits += s.reward + c;
        cost += c;
        obs = s.obs;
        let d = ((obs[0] - goal[0]).powi(2) + (obs[1] - goal[1]).powi(2)).sqrt();
        if d < 0.005 {
            return (i + 1, hits, cost);
        }
    }
    (max, hits, cost)
}

#[test]
fn a_target_pays_once() {
    let mut e = at_rest(&MazeDesign::base(0));
    // to T0 at (0, .3), sit on it for a while (it has moved away: no more reward), then to T1 and T2
    let (n, hits, cost) = drive(&mut e, [0.02, 0.3], 100);
    eprintln!("T0 reached in {n} steps, action cost {cost:.5}");
    assert!(n < 100);
    assert!((hits - 1.0).abs() < 1e-12, "{hits}");
    assert_eq!(e.obs()[2..], [1.0, 0.0, 0.0]);
    let (_, hits, _) = drive(&mut e, [0.0, 0.3], 30);
    assert!(hits.abs() < 1e-12);
    for (goal, flags) in [([0.5, 0.3], [1.0, 1.0, 0.0]), ([0.3, 0.5], [1.0; 3])] {
        let (n, hits, _) = drive(&mut e, goal, 100);
        assert!(n < 100 && (hits - 1.0).abs() < 1e-12, "{goal:?}: {n} {hits}");
        assert_eq!(e.obs()[2..], flags);
    }
    // reset clears the flags and puts the targets back
    assert_eq!(e.reset(1)[2..], [0.0; 3]);
    assert_eq!(e.targets(), TARGETS);
    // the reference's lower bound: a ball exactly on a target (distance 0) is not paid
    e.set_state(&[-0.3, 0.3], &[0.0, 0.0]);
    assert_eq!(e.obs()[..2], [0.0, 0.3]);
    let s = e.step(&[0.0, 0.0]);
    assert_eq!(s.reward, 0.0);
    assert_eq!(s.obs[2..], [0.0; 3]);
}

#[test]
fn walls_block_the_ball() {
    // demo 3: wall (.1, .4)-(.6, .4); push straight up from the start for 2 s.
    let mut e = at_rest(&demo(3));
    let mut ys = vec![];
    for _ in 0..40 {
        ys.push(e.step(&[0.0, 1.0]).obs[1]);
    }
    let gap = 0.4 - ys.iter().cloned().fold(f64::MIN, f64::max);
    eprintln!("closest approach to the wall line: {gap:.5} (rest {:.5})", 0.4 - ys[39]);
    // 0.05 = ball + wall radius; the contact margins (0.002 each) hold it a little further off: 0.0537 measured.
    assert!((0.0495..0.056).contains(&gap), "{gap}");
    // without the wall it passes y = 0.4
    let mut e = at_rest(&MazeDesign::base(0));
    for _ in 0..40 {
        e.step(&[0.0, 1.0]);
    }
    assert!(e.obs()[1] > 0.5 - 0.06);
    // a diagonal wall: demo 6, (.6, .6)-(.1, .1), i.e. the line y = x; push towards it along the normal (-1, 1)
    let mut e = at_rest(&demo(6));
    for _ in 0..40 {
        e.step(&[-1.0, 1.0]);
    }
    let o = e.obs();
    let dist = (o[0] - o[1]).abs() / 2f64.sqrt();
    assert!((0.0495..0.056).contains(&dist) && o[0] > o[1], "{o:?}: {dist}");
    // test 22 (params_id 22): the start overlaps wall_4 and the ball is pushed out below it on the first step
    let t22 = designs("test").into_iter().map(|(_, d)| d).find(|d| d.params_id == 22).unwrap();
    let mut e = at_rest(&t22);
    let y0 = e.obs()[1];
    e.step(&[0.0, 0.0]);
    e.step(&[0.0, 0.0]);
    eprintln!("test 22: y {y0} -> {:.4} after two zero-action steps", e.obs()[1]);
    assert!(e.obs()[1] < y0);
}

#[test]
fn disabled_design_does_not_move() {
    let d = demo(19);
    let mut e = PointMaze::new(&d).unwrap();
    assert_eq!(e.action_bounds(), vec![(0.0, 0.0); 2]);
    let mut z = PointMaze::new(&d).unwrap();
    e.reset(4);
    z.reset(4);
    for _ in 0..100 {
        let (a, b) = (e.step(&[1.0, -1.0]), z.step(&[0.0, 0.0]));
        assert_eq!(a.obs, b.obs);
        // the action cost is charged on the action as given (clip to action_bounds to get RLlib's zero cost)
        assert!((a.reward - (b.reward - 0.002)).abs() < 1e-15);
    }
    // only the reset velocity (|v| <= 0.01, damped with time constant m/b = 0.113 s) moves it: < 1.2 mm
    let o = e.obs();
    assert!((o[0] - 0.3).abs() < 1.2e-3 && o[1].abs() < 1.2e-3, "{o:?}");
}

#[test]
fn bad_designs_give_clear_errors() {
    let parse = |s: &str| parse_maze_designs_str(s, "maze.json").unwrap_err().to_string();
    let cases = [
        ("{\"0\": {\"params_id\": 0, \"wall_5\": true}}", "maze.json: \"0\".wall_5: unknown field"),
        ("{\"0\": {\"params_id\": 0, \"wall_1_z1\": 0.1}}", "\"0\".wall_1_z1: unknown field"),
        ("{\"0\": {\"params_id\": 0, \"mass\": 1}}", "\"0\".mass: unknown field"),
        ("{\"0\": {\"params_id\": 0, \"disabled\": 1}}", "\"0\".disabled: must be a boolean"),
        ("{\"0\": {\"params_id\": 0, \"wall_2_x1\": \"a\"}}", "\"0\".wall_2_x1: must be a number"),
        ("{\"0\": {\"params_id\": 1.5}}", "\"0\".params_id: must be an integer"),
        ("{\"0\": {\"disabled\": false}}", "\"0\".params_id: missing field"),
        ("{\"0\": {\"params_id\": 0, \"wall_1\": true, \"wall_1_x1\": 0}}", "\"0\".wall_1_y1: missing"),
        (
            "{\"0\": {\"params_id\": 0, \"wall_1\": true, \"wall_1_x1\": 0, \"wall_1_y1\": 0, \"wall_1_x2\": 0, \
             \"wall_1_y2\": 0}}",
            "\"0\".wall_1: wall has zero length",
        ),
        ("{\"0\": [1]}", "\"0\": must be a JSON object"),
        ("[1]", "maze.json: expected a JSON object"),
        ("{\"0\": {", "maze.json: malformed JSON"),
    ];
    for (json, want) in cases {
        let got = parse(json);
        assert!(got.contains(want), "{json}: {got}");
    }
    let err = parse_maze_designs(std::path::Path::new("/nonexistent/maze.json")).unwrap_err().to_string();
    assert!(err.starts_with("/nonexistent/maze.json: cannot read"), "{err}");
    // serde also rejects unknown fields directly, and a design round-trips
    assert!(serde_json::from_str::<MazeDesign>("{\"params_id\": 0, \"foo\": 1}").is_err());
    let d = demo(15);
    assert_eq!(serde_json::from_str::<MazeDesign>(&serde_json::to_string(&d).unwrap()).unwrap(), d);
    // the MJCF of a design is plain XML naming its walls
    let xml = mjcf(&d);
    assert!(xml.contains("name=\"wall_1\"") && xml.contains("name=\"wall_2\"") && !xml.contains("wall_3"));
}

#[test]
fn env_is_send() {
    fn is_send<T: Send>() {}
    is_send::<PointMaze>();
}

/// `cargo test --release --test pointmaze -- --ignored --nocapture`
#[test]
#[ignore]
fn steps_per_second() {
    let mut e = PointMaze::new(&demo(15)).unwrap();
    let mut x = 12345u64;
    let mut r = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let n = 200_000;
    let t = Instant::now();
    for i in 0..n {
        let s = e.step(&[r(), r()]);
        if s.truncated {
            e.reset(i as u64);
        }
    }
    eprintln!("point maze: {:.0} env steps/s (frame skip {FRAME_SKIP})", n as f64 / t.elapsed().as_secs_f64());
}

#[test]
fn base_design_is_demo_zero() {
    // `--design base` of `expert --task maze` is MazeDesign::base(0): the same model as demo.json:0 (which lists
    // its switched-off walls with zero coordinates).
    assert_eq!(mjcf(&MazeDesign::base(0)), mjcf(&demo(0)));
    assert!(demo(0).walls().is_empty() && !demo(0).disabled);
}
