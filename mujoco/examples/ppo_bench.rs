//! Speed of the MuJoCo tasks under edirl-learn's PPO, and optional longer training runs.
//!
//! Benchmark (1 env on 1 rayon thread, then 2 envs on 2 threads; each in a child process, as rayon's global pool
//! size is fixed per process):
//!
//! ```text
//! cargo run --release --example ppo_bench -- [--tasks hopper,halfcheetah,swimmer] [--raw-steps 20000]
//!     [--ppo-steps 100000] [--n-envs 1|2]
//! ```
//!
//! `--tasks` takes any of hopper, halfcheetah, swimmer, ant, walker (default: the first three).
//!
//! PPO uses SB3-like settings (`PpoConfig::default()`: n_steps 2048 per env, batch 64, 10 epochs, [64, 64] tanh,
//! observation normalisation on). Wall time per million steps is extrapolated linearly from `--ppo-steps`.
//!
//! Training run (writes `env_steps,episode_return,episode_length` rows):
//!
//! ```text
//! cargo run --release --example ppo_bench -- --train walker --budget 1000000 --out walker.csv
//!     [--n-envs 1] [--seed 0] [--gamma 0.99] [--normalize-reward]
//! ```

use std::collections::HashMap;
use std::process::Command;
use std::time::Instant;

use edirl_learn::{Env, PpoConfig, VecEnv};
use edirl_mujoco::learn::LearnEnv;
use edirl_mujoco::{Design, EnvOptions, Task};

fn usage() -> ! {
    eprintln!(
        "usage: ppo_bench [--tasks hopper,halfcheetah,swimmer,ant,walker] [--raw-steps N] [--ppo-steps N]\n       \
         \x20   [--n-envs 1|2]\n       \
         ppo_bench --train TASK --budget N --out FILE.csv [--n-envs K] [--seed S] [--gamma G] [--normalize-reward]"
    );
    std::process::exit(2)
}

fn parse_args() -> HashMap<String, String> {
    let mut m = HashMap::new();
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let Some(k) = a.strip_prefix("--") else { usage() };
        if k == "normalize-reward" {
            m.insert(k.to_string(), "true".to_string());
        } else {
            m.insert(k.to_string(), it.next().unwrap_or_else(|| usage()));
        }
    }
    m
}

fn get<T: std::str::FromStr>(args: &HashMap<String, String>, k: &str, default: T) -> T {
    args.get(k).map(|v| v.parse().unwrap_or_else(|_| usage())).unwrap_or(default)
}

fn task_of(s: &str) -> Task {
    Task::from_name(s).unwrap_or_else(|| {
        eprintln!("unknown task {s}");
        usage()
    })
}

/// Uniform actions in [-1, 1] from xorshift64.
struct RandomActions(u64);
impl RandomActions {
    fn fill(&mut self, a: &mut [f32]) {
        for v in a {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            *v = (self.0 >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0;
        }
    }
}

fn make(task: Task) -> impl Fn(usize) -> LearnEnv + Clone {
    LearnEnv::factory(task, Design::base(), EnvOptions::default())
}

/// Env steps/s with random actions: a plain loop over one env (n_envs 1 only) and through a VecEnv.
fn raw_speed(task: Task, n_envs: usize, steps: usize) -> (Option<f64>, f64) {
    let mut rng = RandomActions(0x1234_5678_9abc_def1);
    let direct = (n_envs == 1).then(|| {
        let mut env = make(task)(0);
        let mut a = vec![0.0; env.action_space().dim()];
        env.reset(0);
        let t = Instant::now();
        for i in 0..steps {
            rng.fill(&mut a);
            let s = env.step(&a);
            if s.terminated || s.truncated {
                env.reset(i as u64);
            }
        }
        steps as f64 / t.elapsed().as_secs_f64()
    });
    let mut venv = VecEnv::from_factory(n_envs, make(task), 0);
    let mut a = vec![0.0; n_envs * venv.action_space().dim()];
    let iters = steps / n_envs;
    let t = Instant::now();
    for _ in 0..iters {
        rng.fill(&mut a);
        venv.step(&a);
    }
    (direct, (iters * n_envs) as f64 / t.elapsed().as_secs_f64())
}

struct PpoSpeed {
    steps: u64,
    seconds: f64,
    rollout: f64,
    optimise: f64,
    last_returns: f64,
}

fn ppo_speed(task: Task, cfg: &PpoConfig, seed: u64) -> PpoSpeed {
    let (mut rollout, mut optimise, mut steps) = (0.0, 0.0, 0);
    let t = Instant::now();
    let out = edirl_learn::train(make(task), cfg, seed, &(), |u| {
        rollout += u.rollout_seconds;
        optimise += u.optimise_seconds;
        steps = u.env_steps;
    })
    .expect("PPO");
    let seconds = t.elapsed().as_secs_f64();
    let tail = &out.curve[out.curve.len().saturating_sub(10)..];
    let last_returns = tail.iter().map(|p| p.episode_return).sum::<f64>() / tail.len().max(1) as f64;
    PpoSpeed { steps, seconds, rollout, optimise, last_returns }
}

fn bench(args: &HashMap<String, String>, n_envs: usize) {
    let tasks: Vec<Task> =
        args.get("tasks").map_or("hopper,halfcheetah,swimmer", |s| s.as_str()).split(',').map(task_of).collect();
    let raw_steps: usize = get(args, "raw-steps", 20_000);
    let ppo_steps: u64 = get(args, "ppo-steps", 100_000);
    println!(
        "n_envs {n_envs}, rayon threads {}, raw {raw_steps} steps, PPO {ppo_steps} steps (SB3-like defaults)",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_default()
    );
    println!(
        "{:<12} {:>6} {:>12} {:>12} {:>10} {:>10} {:>9} {:>8} {:>12} {:>10}",
        "task",
        "n_envs",
        "raw_direct",
        "raw_vecenv",
        "ppo_step/s",
        "ppo_steps",
        "wall_s",
        "rollout%",
        "s_per_1M(ex)",
        "ret_last10"
    );
    for task in tasks {
        let (direct, vec) = raw_speed(task, n_envs, raw_steps);
        let cfg = PpoConfig { total_timesteps: ppo_steps, n_envs, ..Default::default() };
        let p = ppo_speed(task, &cfg, 0);
        println!(
            "{:<12} {:>6} {:>12} {:>12.0} {:>10.0} {:>10} {:>9.1} {:>8.0} {:>12.0} {:>10.1}",
            task.name(),
            n_envs,
            direct.map_or("-".to_string(), |d| format!("{d:.0}")),
            vec,
            p.steps as f64 / p.seconds,
            p.steps,
            p.seconds,
            100.0 * p.rollout / (p.rollout + p.optimise),
            p.seconds / p.steps as f64 * 1e6,
            p.last_returns
        );
    }
}

fn train(args: &HashMap<String, String>) {
    let task = task_of(&args["train"]);
    let out_path = args.get("out").cloned().unwrap_or_else(|| usage());
    let cfg = PpoConfig {
        total_timesteps: get(args, "budget", 1_000_000),
        n_envs: get(args, "n-envs", 1),
        gamma: get(args, "gamma", 0.99),
        normalize_reward: args.contains_key("normalize-reward"),
        ..Default::default()
    };
    let seed = get(args, "seed", 0);
    eprintln!("training {task:?} for {} steps: {cfg:?}", cfg.total_timesteps);
    let t = Instant::now();
    let out = edirl_learn::train(make(task), &cfg, seed, &(), |u| {
        if u.update % 10 == 0 || u.update == u.n_updates {
            eprintln!(
                "update {:>4}/{} steps {:>8} mean return {:>8.1} std {:.3} ({:.0} s)",
                u.update,
                u.n_updates,
                u.env_steps,
                u.mean_episode_return.unwrap_or(f64::NAN),
                u.std_mean,
                t.elapsed().as_secs_f64()
            );
        }
    })
    .expect("PPO");
    edirl_learn::write_curve_csv(&out_path, &out.curve).expect("write CSV");
    let tail = &out.curve[out.curve.len().saturating_sub(10)..];
    let mean = tail.iter().map(|p| p.episode_return).sum::<f64>() / tail.len().max(1) as f64;
    println!(
        "{task:?}: {} steps in {:.0} s; mean return of the last {} episodes {mean:.1}; curve -> {out_path}",
        cfg.total_timesteps,
        t.elapsed().as_secs_f64(),
        tail.len()
    );
}

fn main() {
    let args = parse_args();
    if args.contains_key("train") {
        return train(&args);
    }
    match args.get("n-envs") {
        Some(n) => {
            let n_envs: usize = n.parse().unwrap_or_else(|_| usage());
            if std::env::var("RAYON_NUM_THREADS").ok().as_deref() == Some(n.as_str()) {
                bench(&args, n_envs);
            } else {
                // Re-run with a rayon pool of n_envs threads.
                let status = Command::new(std::env::current_exe().unwrap())
                    .args(std::env::args().skip(1))
                    .env("RAYON_NUM_THREADS", n)
                    .status()
                    .expect("spawn");
                std::process::exit(status.code().unwrap_or(1));
            }
        }
        None => {
            for n in ["1", "2"] {
                let status = Command::new(std::env::current_exe().unwrap())
                    .args(std::env::args().skip(1))
                    .args(["--n-envs", n])
                    .env("RAYON_NUM_THREADS", n)
                    .status()
                    .expect("spawn");
                assert!(status.success());
            }
        }
    }
}
