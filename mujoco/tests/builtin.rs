//! The models compiled into the crate ([`edirl_mujoco::builtin_xml`], used by the Python extension, which ships no
//! `assets/`) step bitwise like the ones loaded from `assets/`, with the base design and a published one.
use edirl_mujoco::*;

fn trajectory(mut env: MujocoEnv, steps: usize) -> Vec<f64> {
    let mut out = env.reset(7);
    let n = env.action_dim();
    for t in 0..steps {
        // deterministic, varied actions in [-1, 1]
        let a: Vec<f64> = (0..n).map(|i| ((t * 7 + i * 3) as f64 * 0.37).sin()).collect();
        let s = env.step(&a);
        out.extend(s.obs);
        out.push(s.reward);
    }
    out
}

#[test]
fn builtin_models_step_like_the_asset_files() {
    let sets = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/env-sets");
    for task in Task::ALL {
        assert_eq!(builtin_xml(task), std::fs::read_to_string(task.xml_path()).unwrap(), "{task:?}: XML differs");
        let test = task.parse_designs(&sets.join(task.name()).join("test.json")).unwrap();
        for design in [Design::base(), test[0].design.clone()] {
            let opts = EnvOptions::default();
            let file = MujocoEnv::new(task, &design, opts.clone()).unwrap();
            let builtin = MujocoEnv::from_model(task, &design, opts, load_builtin_model(task, &design).unwrap());
            let (a, b) = (trajectory(file, 60), trajectory(builtin, 60));
            assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "{task:?} {design:?}: differs");
        }
    }
}
