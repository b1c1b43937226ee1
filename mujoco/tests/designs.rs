//! Every published design of every implemented task parses, applies and steps; bad designs give clear errors.
use edirl_mujoco::*;

fn set_path(task: Task, set: &str) -> std::path::PathBuf {
    reference_env_sets_dir().join(task.name()).join(format!("{set}.json"))
}

#[test]
fn model_layout_matches_design_table() {
    for task in Task::ALL {
        let m = load_model(task, &Design::base()).unwrap();
        let f = m.ffi();
        let names: Vec<_> = (1..f.nbody as usize)
            .map(|b| m.id_to_name(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, b).unwrap_or("?").to_string())
            .collect();
        eprintln!("{task:?}: nbody {} ngeom {} nu {} nq {} bodies {names:?}", f.nbody, f.ngeom, f.nu, f.nq);
        // every half-length target is a capsule
        let designs = task.parse_designs(&set_path(task, "demo")).unwrap();
        for d in &designs {
            for &g in d.design.half_lengths.keys() {
                assert_eq!(
                    m.geom_type()[g] as i32,
                    mujoco_rs::mujoco_c::mjtGeom::mjGEOM_CAPSULE as i32,
                    "{task:?} geom {g}"
                );
            }
        }
    }
}

#[test]
fn published_defaults_match_the_notes() {
    // reference-continuous.md: Hopper masses 3.67, 4.06, 2.78, 5.32; half-lengths .2, .225, .25, .195.
    let m = load_model(Task::Hopper, &Design::base()).unwrap();
    let masses: Vec<f64> = m.body_mass()[1..5].to_vec();
    for (a, b) in masses.iter().zip([3.67, 4.06, 2.78, 5.32]) {
        assert!((a - b).abs() < 0.01, "{masses:?}");
    }
    let hl: Vec<f64> = (1..5).map(|g| m.geom_size()[g][1]).collect();
    for (a, b) in hl.iter().zip([0.2, 0.225, 0.25, 0.195]) {
        assert!((a - b).abs() < 1e-9, "{hl:?}");
    }
    let c = load_model(Task::HalfCheetah, &Design::base()).unwrap();
    assert!((c.body_mass()[1] - 6.25).abs() < 0.01 && (c.geom_size()[1][1] - 0.5).abs() < 1e-9);
    let s = load_model(Task::Swimmer, &Design::base()).unwrap();
    // the notes say 34.6; the v5 XML's capsule (r .1, length 1, density 1000) weighs 35.6
    assert!((s.body_mass()[1] - 35.6).abs() < 0.01, "{}", s.body_mass()[1]);
    let a = load_model(Task::Ant, &Design::base()).unwrap();
    assert!((a.geom_size()[1][0] - 0.25).abs() < 1e-9);
    // Walker2d: torso, thigh, leg, foot, then the left leg; half-lengths as in walker2d_v5.xml.
    let w = load_model(Task::Walker2d, &Design::base()).unwrap();
    let hl: Vec<f64> = (1..8).map(|g| w.geom_size()[g][1]).collect();
    for (a, b) in hl.iter().zip([0.2, 0.225, 0.25, 0.1, 0.225, 0.25, 0.1]) {
        assert!((a - b).abs() < 1e-9, "{hl:?}");
    }
}

#[test]
fn walker_models_differ_only_in_the_right_foot_friction() {
    // v5's walker2d_v5.xml has both feet at friction 1.9; the reference's walker2d.xml (v2-v4) the right one at 0.9.
    let v5 = MujocoEnv::new(Task::Walker2d, &Design::base(), EnvOptions::default()).unwrap();
    let reference = EnvOptions { reference_walker_model: true, ..Default::default() };
    let v3 = MujocoEnv::new(Task::Walker2d, &Design::base(), reference).unwrap();
    let friction = |e: &MujocoEnv| (1..8).map(|g| e.model().geom_friction()[g][0]).collect::<Vec<f64>>();
    assert_eq!(friction(&v5), [0.9, 0.9, 0.9, 1.9, 0.9, 0.9, 1.9]);
    assert_eq!(friction(&v3), [0.9, 0.9, 0.9, 0.9, 0.9, 0.9, 1.9]);
    assert_eq!(v5.model().body_mass(), v3.model().body_mass());
}

#[test]
fn every_published_design_loads_and_steps() {
    for task in Task::ALL {
        for set in ["demo", "test"] {
            let path = set_path(task, set);
            let designs = task.parse_designs(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(designs.len() >= 10, "{}", path.display());
            for nd in &designs {
                let mut env = MujocoEnv::new(task, &nd.design, EnvOptions::default())
                    .unwrap_or_else(|e| panic!("{} {}: {e}", path.display(), nd.key));
                let m = env.model();
                if let Some(g) = nd.design.gravity {
                    assert_eq!(m.opt().gravity[2], g);
                }
                for (&b, &mass) in &nd.design.masses {
                    assert_eq!(m.body_mass()[b], mass);
                }
                for (&g, &h) in &nd.design.half_lengths {
                    assert_eq!(m.geom_size()[g][1], h);
                }
                let obs = env.reset(7);
                assert_eq!(obs.len(), env.obs_dim());
                let a: Vec<f64> = (0..env.action_dim()).map(|i| if i % 2 == 0 { 0.5 } else { -0.5 }).collect();
                for _ in 0..20 {
                    let s = env.step(&a);
                    assert_eq!(s.obs.len(), env.obs_dim());
                    assert!(s.obs.iter().all(|x| x.is_finite()) && s.reward.is_finite(), "{task:?} {}", nd.key);
                    if s.terminated {
                        break;
                    }
                }
            }
            eprintln!("{task:?} {set}: {} designs ok", designs.len());
        }
    }
}

#[test]
fn published_set_quirks() {
    // demo: id 0 base, id 19 disabled; Swimmer 19 has no params_id; Ant 1-3 disable legs.
    for task in Task::ALL {
        let demo = task.parse_designs(&set_path(task, "demo")).unwrap();
        assert_eq!(demo.len(), 20);
        assert_eq!(demo[0].design.masses.len(), 0);
        assert!(demo[19].design.disabled, "{task:?}");
        assert!(demo[..19].iter().all(|d| !d.design.disabled));
        let test = task.parse_designs(&set_path(task, "test")).unwrap();
        // Keys differ between files; params_id is the id: 20..29, but Walker's test ids are 0..10 and collide with
        // its demo ids (a quirk of the published sets). Designs are addressed as FILE:ID, so that is harmless here.
        let ids = if task == Task::Walker2d { 0..11 } else { 20..30 };
        assert_eq!(test.iter().map(|d| d.design.params_id.unwrap()).collect::<Vec<_>>(), ids.collect::<Vec<_>>());
        assert_eq!(
            demo.iter().take(19).map(|d| d.design.params_id.unwrap()).collect::<Vec<_>>(),
            (0..19).collect::<Vec<_>>()
        );
    }
    let sw = Task::Swimmer.parse_designs(&set_path(Task::Swimmer, "demo")).unwrap();
    assert_eq!(sw[19].design.params_id, None);
    assert!(!sw[1].design.unapplied.is_empty(), "thickness_XX_x is kept but not applied");
    let ant = Task::Ant.parse_designs(&set_path(Task::Ant, "demo")).unwrap();
    assert_eq!(ant[1].design.disabled_legs, vec![1]);
    assert_eq!(ant[2].design.disabled_legs, vec![2]);
    assert_eq!(ant[3].design.disabled_legs, vec![1, 2]);
    let env = MujocoEnv::new(Task::Ant, &ant[3].design, EnvOptions::default()).unwrap();
    let b = env.action_bounds();
    assert_eq!(&b[..4], &[(0.0, 0.0); 4]);
    assert_eq!(&b[4..], &[(-1.0, 1.0); 4]);
}

#[test]
fn disabled_design_ignores_actions() {
    let demo = Task::Hopper.parse_designs(&set_path(Task::Hopper, "demo")).unwrap();
    let mut off = MujocoEnv::new(Task::Hopper, &demo[19].design, EnvOptions::default()).unwrap();
    let mut zero =
        MujocoEnv::new(Task::Hopper, &Design { disabled: false, ..demo[19].design.clone() }, EnvOptions::default())
            .unwrap();
    off.reset(3);
    zero.reset(3);
    for _ in 0..30 {
        off.step(&[1.0, -1.0, 1.0]);
        zero.step(&[0.0, 0.0, 0.0]);
    }
    for (a, b) in off.qpos().iter().zip(zero.qpos()) {
        assert!((a - b).abs() < 1e-12);
    }
    assert!(off.action_bounds().iter().all(|&b| b == (0.0, 0.0)));
}

fn err_of(task: Task, json: &str) -> String {
    parse_design_str(task, json, "FILE").unwrap_err().to_string()
}

#[test]
fn bad_designs_give_clear_errors() {
    assert_eq!(
        err_of(Task::Hopper, r#"{"3": {"mass_torso": 1.0}}"#),
        r#"FILE: "3".mass_torso: unknown body (expected mass_02..mass_05)"#
    );
    assert!(err_of(Task::Hopper, r#"{"3": {"mass_06": 1.0}}"#).starts_with(r#"FILE: "3".mass_06: unknown body"#));
    assert!(err_of(Task::Hopper, r#"{"3": {"mass_01": 1.0}}"#).starts_with(r#"FILE: "3".mass_01: unknown body"#));
    assert_eq!(
        err_of(Task::Hopper, r#"{"1": {"mass_02": -2.0}}"#),
        r#"FILE: "1".mass_02: mass must be positive and finite, got -2"#
    );
    assert!(err_of(Task::Hopper, r#"{"1": {"mass_02": 0}}"#).contains("positive"));
    assert!(err_of(Task::Hopper, r#"{"1": {"mass_02": "heavy"}}"#).contains("must be a number or null"));
    assert_eq!(err_of(Task::Hopper, r#"{"1": {"friction": 1.0}}"#), r#"FILE: "1".friction: unknown field"#);
    assert!(err_of(Task::Hopper, r#"{"1": {"thickness_02_x": 0.1}}"#)
        .starts_with(r#"FILE: "1".thickness_02_x: unknown field"#));
    assert!(err_of(Task::Hopper, r#"{"1": {"thickness_09_y": 0.1}}"#).contains("unknown geom"));
    assert!(
        err_of(Task::Ant, r#"{"1": {"thickness_02_y": 0.1}}"#).contains("unknown geom"),
        "ant geom 1 is the torso sphere"
    );
    assert!(err_of(Task::Hopper, r#"{"1": {"disable_leg1": true}}"#).contains("unknown field"));
    assert!(err_of(Task::Ant, r#"{"1": {"disable_leg5": true}}"#).contains("unknown leg"));
    assert!(err_of(Task::Hopper, r#"{"1": {"disabled": 1}}"#).contains("boolean"));
    assert!(err_of(Task::Hopper, r#"{"1": {"gravity": -9.8,}}"#).starts_with("FILE: malformed JSON"));
    assert!(err_of(Task::Hopper, r#"[1, 2]"#).contains("expected a JSON object"));
    assert!(err_of(Task::Hopper, r#"{"1": 5}"#).starts_with(r#"FILE: "1": a design must be a JSON object"#));
    let missing = Task::Hopper.parse_designs(std::path::Path::new("/nonexistent/demo.json")).unwrap_err().to_string();
    assert!(missing.starts_with("/nonexistent/demo.json: cannot read"), "{missing}");
    // nulls are defaults
    let ok =
        parse_design_str(Task::Hopper, r#"{"0": {"gravity": null, "mass_02": null, "disabled": false}}"#, "F").unwrap();
    assert_eq!(ok[0].design, Design::base());
}

/// Loading half_cheetah.xml (which uses the deprecated `settotalmass`) leaves no MUJOCO_LOG.TXT behind: the
/// crate's warning handler replaces MuJoCo's default one, which appends to that file in the working directory.
#[test]
fn loading_models_writes_no_mujoco_log() {
    let log = std::env::current_dir().unwrap().join("MUJOCO_LOG.TXT");
    let _ = std::fs::remove_file(&log);
    let env = MujocoEnv::new(Task::HalfCheetah, &Design::base(), EnvOptions::default()).unwrap();
    drop(env);
    assert!(!log.exists(), "{} was written", log.display());
}
