//! What the imitation-learning commands `airl train`, `gail train` and `rime train` share: their common flags
//! ([`RunArgs`]), the demonstration files and the designs they name ([`load_demos`], [`demo_designs`]), a preset
//! with `--config` overrides ([`with_overrides`]), the run folder with its record and exact `--resume`
//! ([`open_run`]), and the progress bar over environment steps ([`steps_bar`]).

use std::path::{Path, PathBuf};

use edirl_learn::{trajectory, Trajectory};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{de::DeserializeOwned, Serialize};
use serde_json::{json, Value};

use crate::cli::{parse_design_spec, ExpertTask};
use crate::learn::{LearnEnv, MazeLearnEnv};
use crate::pointmaze::MazeDesign;
use crate::{Design, EnvOptions, Task};

/// The flags every imitation-learning `train` command takes.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// maze | hopper | halfcheetah | swimmer | ant | walker
    #[arg(long)]
    pub task: String,
    /// A demonstrations file written by `edirl expert rollouts` (JSON Lines), one per design; repeat the flag for
    /// several designs (AIRL-ME, RIME). The design is read from the file (every line must name the same task and
    /// design).
    #[arg(long = "demos", required = true)]
    pub demos: Vec<PathBuf>,
    /// Use only the first K demonstrations of each file (the paper: 10 per design on MuJoCo, 5 on the maze).
    #[arg(long)]
    pub max_demos: Option<usize>,
    /// The run folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Iterations (overrides the preset's).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// JSON object of config fields overriding the per-task preset (AirlConfig for airl and gail, RimeConfig for
    /// rime; `ppo` may be a partial object of PpoConfig fields); unknown fields are refused.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue an interrupted run in --out exactly; a finished identical run is left alone.
    #[arg(long)]
    pub resume: bool,
    /// Stop after this many iterations in this invocation (continue with --resume).
    #[arg(long)]
    pub max_iterations: Option<usize>,
    /// Hopper, Walker2d, Ant: no early termination when the robot falls (fixed 1000-step horizons; variable
    /// horizons bias adversarial IRL). The paper kept gymnasium's default (terminate).
    #[arg(long)]
    pub fixed_horizon: bool,
}

/// Merges a JSON object of overrides into `base`'s JSON (one level deep for objects such as `ppo`), refusing
/// unknown fields with their path.
pub(crate) fn merge(base: &mut Value, over: &Value, path: &str) -> Result<(), String> {
    let (Value::Object(b), Value::Object(o)) = (base, over) else {
        return Err(format!("{path}: expected a JSON object"));
    };
    for (k, v) in o {
        let here = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
        match b.get_mut(k) {
            None => return Err(format!("unknown field {here:?}")),
            Some(slot @ Value::Object(_)) if v.is_object() => merge(slot, v, &here)?,
            Some(slot) => *slot = v.clone(),
        }
    }
    Ok(())
}

/// `preset` with the `--config` file's fields merged in (errors name the file and the field).
pub(crate) fn with_overrides<T: Serialize + DeserializeOwned>(preset: T, config: Option<&Path>) -> Result<T, String> {
    let Some(path) = config else { return Ok(preset) };
    let text = edirl_mdp::io::read_text(path).map_err(|e| format!("--config: {e}"))?;
    let over: Value = serde_json::from_str(&text).map_err(|e| format!("--config: {}: {e}", path.display()))?;
    let mut base = serde_json::to_value(&preset).map_err(|e| e.to_string())?;
    merge(&mut base, &over, "").map_err(|e| format!("--config: {}: {e}", path.display()))?;
    serde_json::from_value(base).map_err(|e| format!("--config: {}: {e}", path.display()))
}

/// Reads the demonstration files: per file its design and trajectories (the first `max_demos`).
pub(crate) fn load_demos(
    task: ExpertTask,
    files: &[PathBuf],
    max_demos: Option<usize>,
) -> Result<Vec<(String, Vec<Trajectory>)>, String> {
    if max_demos == Some(0) {
        return Err("--max-demos: 0; it must be at least 1".into());
    }
    let mut out = Vec::new();
    for path in files {
        let mut t = trajectory::read_jsonl(path).map_err(|e| format!("--demos: {e}"))?;
        let design = t[0].design.clone();
        if let Some(k) = t.iter().position(|x| x.task != task.name() || x.design != design) {
            return Err(format!(
                "--demos: {}: line {}: task/design {:?}/{:?}, the file starts with {:?}/{design:?} and --task is {}",
                path.display(),
                k + 1,
                t[k].task,
                t[k].design,
                t[0].task,
                task.name()
            ));
        }
        if let Some(k) = max_demos {
            t.truncate(k);
        }
        out.push((design, t));
    }
    Ok(out)
}

/// The designs the demonstration files name, each checked to build an environment.
pub(crate) enum DemoDesigns {
    Mujoco(Task, Vec<Design>, EnvOptions),
    Maze(Vec<MazeDesign>),
}

impl DemoDesigns {
    /// Design `k`'s environment (checked to build by [`demo_designs`]).
    pub(crate) fn mujoco(t: Task, designs: &[Design], opts: &EnvOptions, k: usize) -> LearnEnv {
        LearnEnv::new(t, &designs[k], opts.clone()).expect("checked by demo_designs")
    }

    /// Design `k`'s maze (checked to build by [`demo_designs`]).
    pub(crate) fn maze(designs: &[MazeDesign], k: usize) -> MazeLearnEnv {
        MazeLearnEnv::new(&designs[k]).expect("checked by demo_designs")
    }
}

/// Parses and checks the design of every demonstration file; `fixed_horizon` turns off early termination.
pub(crate) fn demo_designs(
    task: ExpertTask,
    demos: &[(String, Vec<Trajectory>)],
    fixed_horizon: bool,
) -> Result<DemoDesigns, String> {
    let bad = |spec: &str, e: String| format!("--demos: design {spec:?}: {e}");
    match task {
        ExpertTask::Mujoco(t) => {
            let opts = EnvOptions { terminate_when_unhealthy: !fixed_horizon, ..EnvOptions::default() };
            let mut designs = Vec::new();
            for (spec, _) in demos {
                let d = parse_design_spec(t, spec).map_err(|e| bad(spec, e.to_string()))?;
                LearnEnv::new(t, &d, opts.clone()).map_err(|e| bad(spec, e.to_string()))?;
                designs.push(d);
            }
            Ok(DemoDesigns::Mujoco(t, designs, opts))
        }
        ExpertTask::Maze => {
            let mut designs = Vec::new();
            for (spec, _) in demos {
                let d = crate::cli::parse_maze_design_spec(spec).map_err(|e| bad(spec, e.to_string()))?;
                MazeLearnEnv::new(&d).map_err(|e| bad(spec, e.to_string()))?;
                designs.push(d);
            }
            Ok(DemoDesigns::Maze(designs))
        }
    }
}

/// How a run folder starts.
pub(crate) enum Start<C> {
    /// Nothing there: a new run.
    Fresh,
    /// `--resume` of an unfinished identical run, from its checkpoint.
    Resume(C),
    /// `--resume` of a finished identical run: nothing to do.
    Complete,
}

/// Opens `out` for a run whose record, finished, is `finished` (`iterations_done` = all, `complete` true):
/// without `--resume` the folder must not hold a run; with it, the run there must be the same one (task,
/// demonstrations, config, seed), and its checkpoint is read.
pub(crate) fn open_run<C: DeserializeOwned>(out: &Path, resume: bool, finished: &Value) -> Result<Start<C>, String> {
    std::fs::create_dir_all(out).map_err(|e| format!("--out: {}: {e}", out.display()))?;
    let (record_path, ckpt_path) = (out.join("run.json"), out.join("checkpoint.json"));
    if !record_path.exists() {
        return Ok(Start::Fresh);
    }
    if !resume {
        return Err(format!("--out: {} holds a run already; pass --resume or use another folder", out.display()));
    }
    let prev: Value = edirl_mdp::io::read_json(&record_path).map_err(|e| format!("--resume: {e}"))?;
    let mut same = prev.clone();
    same["iterations_done"] = finished["iterations_done"].clone();
    same["complete"] = json!(true);
    if same != *finished {
        return Err(format!(
            "--resume: {}: holds a run with another task, demonstrations, config or seed ({}); use another --out",
            out.display(),
            what_differs(&same, finished)
        ));
    }
    if prev["complete"] == json!(true) {
        return Ok(Start::Complete);
    }
    let ckpt: C = edirl_mdp::io::read_json(&ckpt_path).map_err(|e| format!("--resume: {e}"))?;
    Ok(Start::Resume(ckpt))
}

/// The first few differences between a run's record and the one a resume would write, for the refusal (presets
/// change between versions; the run's own config is in its record).
pub(crate) fn what_differs(recorded: &Value, now: &Value) -> String {
    let short = |v: Option<&Value>| {
        let s = v.unwrap_or(&Value::Null).to_string();
        if s.len() > 40 {
            s.chars().take(37).collect::<String>() + "..."
        } else {
            s
        }
    };
    let diffs = edirl_core::files::json_differences(recorded, now);
    let more = if diffs.len() > 4 { format!(" and {} more", diffs.len() - 4) } else { String::new() };
    let shown: Vec<String> =
        diffs.iter().take(4).map(|(p, a, b)| format!("{p}: {} recorded, {} now", short(*a), short(*b))).collect();
    format!("{}{more}; the run's own settings are in its run.json", shown.join("; "))
}

/// A bar over `total` environment steps, at `done` (hidden when `quiet`).
pub(crate) fn steps_bar(quiet: bool, total: u64, done: u64) -> Result<ProgressBar, String> {
    let pb = if quiet { ProgressBar::hidden() } else { ProgressBar::new(total) };
    pb.set_style(
        ProgressStyle::with_template("{bar:30} it {msg} {pos}/{len} steps {per_sec} eta {eta}")
            .map_err(|e| e.to_string())?,
    );
    pb.set_position(done);
    Ok(pb)
}

/// The bar's message after an iteration.
pub(crate) fn bar_message(iteration: usize, iterations: usize, accuracy: f64, true_return: Option<f64>) -> String {
    format!(
        "{iteration}/{iterations} | disc acc {accuracy:.2} | true return {}",
        true_return.map_or("-".into(), |r| format!("{r:.2}"))
    )
}

pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    edirl_mdp::io::write_atomic(path, bytes).map_err(|e| e.to_string())
}

/// A short content hash (FNV-1a, 64 bit) for run records: not cryptographic, only to notice a changed input.
pub(crate) fn content_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refused_resume_names_what_differs() {
        let rec = json!({"seed": 3, "config": {"disc_batch": 128, "ppo": {"n_steps": 300}}, "task": "maze"});
        let now =
            json!({"seed": 3, "config": {"disc_batch": 512, "ppo": {"n_steps": 300}, "new": true}, "task": "maze"});
        let msg = what_differs(&rec, &now);
        assert!(
            msg.starts_with("config.disc_batch: 128 recorded, 512 now; config.new: null recorded, true now"),
            "{msg}"
        );
        let many = json!({"a": "x".repeat(100), "b": 2, "c": 3, "d": 4, "e": 5});
        let msg = what_differs(&json!({}), &many);
        assert!(msg.contains(" and 1 more;"), "{msg}");
        assert!(
            msg.starts_with("a: null recorded, \"xxx") && msg.contains("x... now; b: null recorded, 2 now"),
            "{msg}"
        );
        assert!(!msg.contains(&"x".repeat(50)), "long values are shortened: {msg}");
    }
}
