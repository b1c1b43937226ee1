//! `cargo test --release --test bench -- --ignored --nocapture`: raw mj_step/s and env steps/s per task.
use edirl_mujoco::*;
use std::time::Instant;

#[test]
#[ignore]
fn steps_per_second() {
    eprintln!("mujoco {}", mujoco_rs::mujoco_version());
    for task in Task::ALL {
        let mut env = MujocoEnv::new(task, &Design::base(), EnvOptions::default()).unwrap();
        let nu = env.action_dim();
        let mut x = 12345u64;
        let mut rand_action = || {
            (0..nu)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
                })
                .collect::<Vec<f64>>()
        };
        env.reset(0);
        let n_raw = 40_000;
        let t = Instant::now();
        for i in 0..n_raw / 100 {
            env.raw_steps(&rand_action(), 100);
            if i % 10 == 9 {
                env.reset(i as u64);
            }
        }
        let raw = n_raw as f64 / t.elapsed().as_secs_f64();
        let n_env = 10_000;
        env.reset(0);
        let t = Instant::now();
        for i in 0..n_env {
            let s = env.step(&rand_action());
            if s.terminated || s.truncated {
                env.reset(i as u64);
            }
        }
        let es = n_env as f64 / t.elapsed().as_secs_f64();
        eprintln!("{task:?}: {raw:>8.0} mj_step/s, {es:>8.0} env steps/s (frame skip {})", task.frame_skip());
    }
}
