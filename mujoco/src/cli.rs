//! The `expert` commands (train a PPO expert on one design, export its demonstrations), as a library so that
//! both the `edirl-mujoco` binary and the main `edirl` binary (`edirl expert ...`) can embed them.
//!
//! Embedding: put [`ExpertCommand`] under a subcommand of your own clap parser and call [`run_expert`]:
//!
//! ```no_run
//! #[derive(clap::Parser)]
//! struct Cli {
//!     #[command(subcommand)]
//!     cmd: Top,
//! }
//! #[derive(clap::Subcommand)]
//! enum Top {
//!     #[command(subcommand)]
//!     Expert(edirl_mujoco::cli::ExpertCommand),
//! }
//! let Top::Expert(cmd) = <Cli as clap::Parser>::parse().cmd;
//! if let Err(e) = edirl_mujoco::cli::run_expert(cmd) {
//!     eprintln!("error: {e}");
//!     std::process::exit(2);
//! }
//! ```
//!
//! [`run_expert`] never exits the process and prints nothing to stdout; progress and summaries go to stderr.
//!
//! ```text
//! edirl expert train --task swimmer --design ../../shared/data/reference-env-sets/swimmer/demo.json:3 --out DIR
//! edirl expert rollouts --policy DIR/policy.json --task swimmer --design base -n 10 --out demos.jsonl
//! ```
//!
//! # Demonstration format (`expert rollouts --out FILE.jsonl`)
//!
//! JSON Lines, one episode per line, exactly `-n` episodes (no filtering by return):
//!
//! ```text
//! {"task": "swimmer", "design": "SET:ID", "obs": [[f32...]...], "acts": [[f32...]...], "rewards": [f64...],
//!  "terminated": bool, "return": f64}
//! ```
//!
//! `obs` has `len(acts) + 1` rows: the reset observation, then the observation after every step (the last one is
//! the final observation, also when the episode was truncated). `acts` are the actions sent to the environment
//! (policy mean by default, a Gaussian sample with `--stochastic`; clipped to the action box). `rewards[t]` follows
//! `acts[t]`; `terminated` is true if the episode ended by termination (not by the time limit); `return` is the sum
//! of `rewards`.
//!
//! `--npz FILE.npz` additionally writes the `imitation` library's `TrajectoryWithRew` layout (as
//! `imitation.data.types.save` / `np.savez`): `obs` `<f4 [sum(len+1), obs_dim]`, `acts` `<f4 [sum(len), act_dim]`,
//! `rews` `<f8 [sum(len)]`, `terminal` `|b1 [n]`, `indices` `<i8 [n-1]` (cumulative sums of the episode lengths
//! `len(acts)` except the last). `infos` is omitted (it would be a pickled object array).

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::learn::LearnEnv;
use crate::{Design, EnvOptions, Task};
use clap::Subcommand;
use edirl_learn::{ActionSpace, CurvePoint, Env, GaussianPolicy, PpoConfig};
use indicatif::{ProgressBar, ProgressStyle};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

/// The `expert` subcommands. Arguments are the same in `edirl expert` and `edirl-mujoco expert`.
#[derive(Debug, Clone, Subcommand)]
pub enum ExpertCommand {
    /// Trains a PPO expert on one design. Writes DIR/policy.json (GaussianPolicy with its observation normaliser),
    /// DIR/curve.csv and DIR/curve.png (episode return vs env steps) and DIR/train.json (task, design, config,
    /// seed, steps done, complete). After every PPO update policy.json (the checkpoint) and then train.json are
    /// rewritten atomically (temp file + rename).
    Train {
        /// hopper | halfcheetah | swimmer | ant
        #[arg(long)]
        task: String,
        /// SET:ID, where SET is a published design file (reference-env-sets/<task>/{demo,test}.json) and ID a key
        /// in it; or `base` for the unmodified model.
        #[arg(long)]
        design: String,
        #[arg(long)]
        out: PathBuf,
        /// Environment steps (overrides `total_timesteps` of the config).
        #[arg(long)]
        steps: Option<u64>,
        /// JSON object of PpoConfig fields overriding the per-task defaults (SB3 defaults; Swimmer gamma 0.9999).
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Continue in DIR: a finished run with the same task, design, config and seed is left alone; an
        /// interrupted one (policy.json is checkpointed after every update) is warm-started from its latest policy
        /// for the remaining steps (the value network and optimiser start afresh; curve.csv covers the resumed part).
        #[arg(long)]
        resume: bool,
    },
    /// Rolls out a saved policy for exactly N episodes and writes them as JSON Lines (format in the docs of
    /// `edirl_mujoco::cli` and in mujoco/README.md), optionally also as an `imitation`-style .npz.
    Rollouts {
        #[arg(long)]
        policy: PathBuf,
        #[arg(long)]
        task: String,
        /// SET:ID or `base`, as for `train`.
        #[arg(long)]
        design: String,
        #[arg(short = 'n', long = "episodes")]
        n: usize,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        npz: Option<PathBuf>,
        /// Sample actions from the Gaussian instead of taking its mean.
        #[arg(long)]
        stochastic: bool,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

fn parse_task(s: &str) -> Result<Task, String> {
    Task::from_name(s).ok_or_else(|| format!("--task: unknown task {s:?} (expected hopper, halfcheetah, swimmer, ant)"))
}

/// `base` or `FILE:ID` (split at the last ':').
fn parse_design(task: Task, spec: &str) -> Result<Design, String> {
    if spec == "base" {
        return Ok(Design::base());
    }
    let (file, id) = spec.rsplit_once(':').ok_or_else(|| format!("--design: expected SET:ID or base, got {spec:?}"))?;
    let designs = task.parse_designs(Path::new(file)).map_err(|e| format!("--design: {e}"))?;
    designs
        .into_iter()
        .find(|d| d.key == id)
        .map(|d| d.design)
        .ok_or_else(|| format!("--design: {file}: no design {id:?}"))
}

/// Per-task PPO defaults: SB3's, except Swimmer's gamma 0.9999 (the benchmark's finding).
fn task_defaults(task: Task) -> PpoConfig {
    match task {
        Task::Swimmer => PpoConfig { gamma: 0.9999, ..PpoConfig::default() },
        _ => PpoConfig::default(),
    }
}

fn load_config(task: Task, path: Option<&Path>, steps: Option<u64>) -> Result<PpoConfig, String> {
    let mut cfg = task_defaults(task);
    if let Some(path) = path {
        let text = std::fs::read_to_string(path).map_err(|e| format!("--config: {}: {e}", path.display()))?;
        let over: Value = serde_json::from_str(&text).map_err(|e| format!("--config: {}: {e}", path.display()))?;
        let Value::Object(over) = over else {
            return Err(format!("--config: {}: expected a JSON object", path.display()));
        };
        let mut base = serde_json::to_value(&cfg).map_err(|e| e.to_string())?;
        let obj = base.as_object_mut().expect("PpoConfig is an object");
        for (k, v) in over {
            if !obj.contains_key(&k) {
                return Err(format!("--config: {}: unknown PpoConfig field {k:?}", path.display()));
            }
            obj.insert(k, v);
        }
        cfg = serde_json::from_value(base).map_err(|e| format!("--config: {}: {e}", path.display()))?;
    }
    if let Some(s) = steps {
        cfg.total_timesteps = s;
    }
    Ok(cfg)
}

/// Writes `bytes` to `path` via a temporary file in the same folder and a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("")));
    std::fs::write(&tmp, bytes).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}

fn train_record(task: Task, design: &str, cfg: &PpoConfig, seed: u64, steps_done: u64, complete: bool) -> Value {
    json!({"task": task.name(), "design": design, "config": cfg, "seed": seed, "steps_done": steps_done,
           "complete": complete})
}

fn plot_curve(path: &Path, title: &str, curve: &[CurvePoint]) -> Result<(), String> {
    let series = edirl_plot::Series {
        name: "episode return".into(),
        x: curve.iter().map(|p| p.env_steps as f64).collect(),
        mean: curve.iter().map(|p| p.episode_return).collect(),
        se: None,
    };
    edirl_plot::line_plot_png(path, title, "environment steps", "episode return", &[series]).map_err(|e| e.to_string())
}

#[allow(clippy::too_many_arguments)]
fn train(
    task: &str,
    design_spec: &str,
    out: &Path,
    steps: Option<u64>,
    config: Option<&Path>,
    seed: u64,
    resume: bool,
) -> Result<(), String> {
    let task = parse_task(task)?;
    let design = parse_design(task, design_spec)?;
    let cfg = load_config(task, config, steps)?;
    std::fs::create_dir_all(out).map_err(|e| format!("--out: {}: {e}", out.display()))?;
    let (policy_path, record_path) = (out.join("policy.json"), out.join("train.json"));
    let finished = train_record(task, design_spec, &cfg, seed, cfg.total_timesteps, true);
    // `--resume`: a finished identical run is left alone; an interrupted one (its latest policy is checkpointed
    // after every update) is warm-started from that policy for the remaining steps.
    let mut init: Option<GaussianPolicy> = None;
    let mut already = 0u64;
    if resume && policy_path.exists() {
        let prev: Value = std::fs::read(&record_path)
            .ok()
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
            .ok_or_else(|| format!("--resume: {}: missing or unreadable", record_path.display()))?;
        let mut same = prev.clone();
        same["steps_done"] = json!(cfg.total_timesteps);
        same["complete"] = json!(true);
        if same != finished {
            return Err(format!(
                "--resume: {}: holds a run with another task, design, config or seed; use another --out",
                out.display()
            ));
        }
        if prev["complete"] == json!(true) {
            eprintln!("{}: run already complete; nothing to do", out.display());
            return Ok(());
        }
        already = prev["steps_done"].as_u64().unwrap_or(0);
        init = Some(
            GaussianPolicy::load_json(&policy_path).map_err(|e| format!("--resume: {}: {e}", policy_path.display()))?,
        );
        eprintln!("{}: resuming after {already} steps from the checkpointed policy", out.display());
    }
    let mut cfg = cfg;
    let full_cfg = cfg.clone();
    cfg.total_timesteps = cfg.total_timesteps.saturating_sub(already).max(1);
    let pb = ProgressBar::new(cfg.total_timesteps);
    pb.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps {per_sec} eta {eta} {msg}")
            .map_err(|e| e.to_string())?,
    );
    let inc = |n: u64| pb.inc(n);
    let mut write_err = None;
    let mut steps_done = 0;
    let make = LearnEnv::factory(task, design, EnvOptions::default());
    let result = edirl_learn::train_from(make, &cfg, seed, &inc, init.as_ref(), |u, policy| {
        if let Some(r) = u.mean_episode_return {
            pb.set_message(format!("mean return {r:.1}"));
        }
        steps_done = already + u.env_steps;
        // Checkpoint: the latest policy, then the record saying how far it got.
        let res = serde_json::to_vec(policy)
            .map_err(|e| e.to_string())
            .and_then(|b| write_atomic(&policy_path, &b))
            .and_then(|_| {
                let rec = train_record(task, design_spec, &full_cfg, seed, steps_done, false);
                write_atomic(&record_path, &serde_json::to_vec_pretty(&rec).expect("records serialise"))
            });
        if let Err(e) = res {
            write_err.get_or_insert(e);
        }
    });
    pb.finish();
    let result = result.map_err(|e| format!("PPO: {e}"))?;
    if let Some(e) = write_err {
        return Err(e);
    }
    let policy_json = serde_json::to_vec(&result.policy).map_err(|e| e.to_string())?;
    write_atomic(&policy_path, &policy_json)?;
    let csv = out.join("curve.csv");
    edirl_learn::write_curve_csv(&csv, &result.curve).map_err(|e| format!("{}: {e}", csv.display()))?;
    plot_curve(&out.join("curve.png"), &format!("{} PPO, {design_spec}", task.name()), &result.curve)?;
    let rec = train_record(task, design_spec, &full_cfg, seed, steps_done, true);
    write_atomic(&record_path, &serde_json::to_vec_pretty(&rec).unwrap())?;
    let tail = &result.curve[result.curve.len().saturating_sub(10)..];
    let mean = tail.iter().map(|p| p.episode_return).sum::<f64>() / tail.len().max(1) as f64;
    eprintln!("{}: mean return of the last {} episodes {mean:.1}", out.display(), tail.len());
    Ok(())
}

struct Episode {
    obs: Vec<Vec<f32>>,
    acts: Vec<Vec<f32>>,
    rewards: Vec<f64>,
    terminated: bool,
}

#[allow(clippy::too_many_arguments)]
fn rollouts(
    policy: &Path,
    task: &str,
    design_spec: &str,
    n: usize,
    out: &Path,
    npz: Option<&Path>,
    stochastic: bool,
    seed: u64,
) -> Result<(), String> {
    let task = parse_task(task)?;
    let design = parse_design(task, design_spec)?;
    if !policy.is_file() {
        return Err(format!("--policy: {}: no such file", policy.display()));
    }
    let pi = GaussianPolicy::load_json(policy).map_err(|e| format!("--policy: {}: {e}", policy.display()))?;
    let mut env = LearnEnv::new(task, &design, EnvOptions::default())?;
    if pi.obs_dim() != env.obs_dim() || pi.action_dim() != env.action_space().dim() {
        return Err(format!(
            "--policy: {}: obs/action dims {}/{} do not match {} ({}/{})",
            policy.display(),
            pi.obs_dim(),
            pi.action_dim(),
            task.name(),
            env.obs_dim(),
            env.action_space().dim()
        ));
    }
    let space: ActionSpace = env.action_space();
    let mut rng = seeded_rng(seed);
    let mut w =
        std::io::BufWriter::new(std::fs::File::create(out).map_err(|e| format!("--out: {}: {e}", out.display()))?);
    let mut episodes = Vec::with_capacity(n);
    for i in 0..n {
        let mut ep = Episode {
            obs: vec![env.reset(seed.wrapping_add(i as u64))],
            acts: vec![],
            rewards: vec![],
            terminated: false,
        };
        loop {
            let o = ep.obs.last().unwrap();
            let mut a = if stochastic { pi.act(o, Some(&mut rng)) } else { pi.act::<ChaCha8Rng>(o, None) };
            space.clip(&mut a);
            let s = env.step(&a);
            ep.acts.push(a);
            ep.obs.push(s.obs);
            ep.rewards.push(s.reward);
            if s.terminated || s.truncated {
                ep.terminated = s.terminated;
                break;
            }
        }
        let line = json!({"task": task.name(), "design": design_spec, "obs": ep.obs, "acts": ep.acts,
                          "rewards": ep.rewards, "terminated": ep.terminated,
                          "return": ep.rewards.iter().sum::<f64>()});
        writeln!(w, "{line}").map_err(|e| format!("--out: {}: {e}", out.display()))?;
        episodes.push(ep);
    }
    w.flush().map_err(|e| format!("--out: {}: {e}", out.display()))?;
    if let Some(npz) = npz {
        write_npz(npz, &episodes, env.obs_dim(), space.dim()).map_err(|e| format!("--npz: {}: {e}", npz.display()))?;
    }
    Ok(())
}

fn seeded_rng(seed: u64) -> ChaCha8Rng {
    use rand::SeedableRng;
    ChaCha8Rng::seed_from_u64(seed)
}

/// One `.npy` file (format 1.0): magic, header padded to a multiple of 64 bytes, then C-order data.
fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let shape_s = match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat(total.div_ceil(64) * 64 - total));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

/// A zip archive with stored (uncompressed) entries, as `np.savez` reads it.
fn zip_stored(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
    let (mut out, mut central) = (Vec::new(), Vec::new());
    for (name, data) in entries {
        let (crc, size, offset) = (crc32(data), data.len() as u32, out.len() as u32);
        let common = |v: &mut Vec<u8>| {
            v.extend_from_slice(&20u16.to_le_bytes()); // version needed
            v.extend_from_slice(&0u16.to_le_bytes()); // flags
            v.extend_from_slice(&0u16.to_le_bytes()); // method: stored
            v.extend_from_slice(&0u16.to_le_bytes()); // time
            v.extend_from_slice(&0x21u16.to_le_bytes()); // date 1980-01-01
            v.extend_from_slice(&crc.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&(name.len() as u16).to_le_bytes());
            v.extend_from_slice(&0u16.to_le_bytes()); // extra length
        };
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(data);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // version made by
        common(&mut central);
        central.extend_from_slice(&[0u8; 6]); // comment len, disk, internal attrs
        central.extend_from_slice(&0u32.to_le_bytes()); // external attrs
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name.as_bytes());
    }
    let cd_offset = out.len() as u32;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0u8; 4]);
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(central.len() as u32).to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    out
}

fn write_npz(path: &Path, eps: &[Episode], obs_dim: usize, act_dim: usize) -> Result<(), String> {
    let f32s = |rows: &mut dyn Iterator<Item = &f32>| rows.flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let n_obs: usize = eps.iter().map(|e| e.obs.len()).sum();
    let n_act: usize = eps.iter().map(|e| e.acts.len()).sum();
    let obs = f32s(&mut eps.iter().flat_map(|e| e.obs.iter().flatten()));
    let acts = f32s(&mut eps.iter().flat_map(|e| e.acts.iter().flatten()));
    let rews: Vec<u8> = eps.iter().flat_map(|e| e.rewards.iter()).flat_map(|r| r.to_le_bytes()).collect();
    let terminal: Vec<u8> = eps.iter().map(|e| e.terminated as u8).collect();
    let mut cum = 0i64;
    let indices: Vec<u8> = eps[..eps.len().saturating_sub(1)]
        .iter()
        .flat_map(|e| {
            cum += e.acts.len() as i64;
            cum.to_le_bytes()
        })
        .collect();
    let entries = vec![
        ("obs.npy".to_string(), npy("<f4", &[n_obs, obs_dim], &obs)),
        ("acts.npy".to_string(), npy("<f4", &[n_act, act_dim], &acts)),
        ("rews.npy".to_string(), npy("<f8", &[n_act], &rews)),
        ("terminal.npy".to_string(), npy("|b1", &[eps.len()], &terminal)),
        ("indices.npy".to_string(), npy("<i8", &[eps.len().saturating_sub(1)], &indices)),
    ];
    write_atomic(path, &zip_stored(&entries))
}

/// Runs one `expert` subcommand. Errors are one line naming the flag (and file, field) at fault; the caller
/// prints them (the binaries as `error: ...` with exit code 2).
pub fn run_expert(cmd: ExpertCommand) -> Result<(), String> {
    match cmd {
        ExpertCommand::Train { task, design, out, steps, config, seed, resume } => {
            train(&task, &design, &out, steps, config.as_deref(), seed, resume)
        }
        ExpertCommand::Rollouts { policy, task, design, n, out, npz, stochastic, seed } => {
            rollouts(&policy, &task, &design, n, &out, npz.as_deref(), stochastic, seed)
        }
    }
}
