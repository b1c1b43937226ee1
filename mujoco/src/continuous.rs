//! `edirl continuous`: the paper's continuous experiment (Table 1 / Table 3, the budget and selection figures)
//! on the point-mass maze or a MuJoCo task, and `edirl units list|run` for an outside scheduler.
//!
//! The output folder holds everything: `sets/` (copies of the demo and test design files), `world.json` (which
//! task and sets the unit keys refer to, so `edirl units run OUT` on another machine rebuilds the same world),
//! `units/` (the content-addressed units: experts, AIRL runs, inner policies, evaluations), per method and seed
//! `rounds.jsonl`, and the tables and figures. `kill -9` at any moment and rerunning the same command loses at most
//! the units in flight.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use edirl_airl::experiment::{
    run_experiment, selection_counts, table_csv, table_markdown, Method, Plan, Profile, Report, Sets,
};
use edirl_airl::units::World;
use edirl_airl::{AirlConfig, BcConfig, Kind, PolicyMin, RimeConfig, VStar, WarmStart};
use edirl_learn::PpoConfig;
use edirl_units::{Event, Store, UnitId};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::airl_cli::airl_preset;
use crate::cli::ExpertTask;
use crate::eval_cli::evaluation_ppo;
use crate::learn::{LearnEnv, MazeLearnEnv};
use crate::pointmaze::{parse_maze_designs, MazeDesign};
use crate::{Design, EnvOptions, Task};

/// Arguments of `edirl continuous`.
#[derive(Debug, Clone, clap::Args)]
pub struct ContinuousArgs {
    /// maze | hopper | halfcheetah | swimmer | ant | walker
    #[arg(long, default_value = "maze")]
    pub task: String,
    /// Comma-separated: ed, dr, airl, gail, bc, rime.
    #[arg(long, default_value = "ed,dr,airl")]
    pub methods: String,
    /// Runs per method (seeds SEED..SEED+N-1), 1..=1000.
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// tiny (seconds: a check, not a result) | small (the maze comparison in under 2 hours on 2 cores) | paper.
    #[arg(long, default_value = "small")]
    pub profile: String,
    /// JSON overrides of the profile's fields (nested objects merge; unknown fields are errors).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The demo set (default: the authors' set of the task, shipped in assets/env-sets/).
    #[arg(long)]
    pub demo_set: Option<PathBuf>,
    /// The test set (default: the authors').
    #[arg(long)]
    pub test_set: Option<PathBuf>,
    /// Also score ED's best guess after every round and AIRL with as many demonstrations (the budget figure).
    #[arg(long)]
    pub budget: bool,
    /// Units run at once (default: the number of cores), 1..=1024; with --executor ray --address local, the
    /// local Ray instance's CPUs.
    #[arg(long)]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub executor: crate::ray::ExecutorArgs,
    /// Print the resolved profile and exit.
    #[arg(long)]
    pub print_profile: bool,
    /// Run nothing: write the tables from the units of --out that are done (a run killed part-way through its
    /// evaluations); exit 2, naming what is missing, if some are not.
    #[arg(long)]
    pub report_only: bool,
    #[arg(long, short, default_value = "edirl-continuous")]
    pub out: PathBuf,
}

/// `edirl units`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum UnitsCommand {
    /// Every unit of an output folder and where it stands.
    List { dir: PathBuf },
    /// Run the units that are not done (all, or one by id, for an outside scheduler).
    Run {
        dir: PathBuf,
        /// One unit's id (its inputs must be done).
        id: Option<String>,
        #[arg(long)]
        jobs: Option<usize>,
        #[command(flatten)]
        executor: crate::ray::ExecutorArgs,
    },
}

/// Which task and design files the unit keys (`demo:7`, `test:21`) refer to, relative to the output folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    pub task: String,
    /// Set name -> design file.
    pub sets: BTreeMap<String, String>,
}

/// The maze's designs by key.
pub struct MazeWorld {
    designs: BTreeMap<String, MazeDesign>,
}

impl World for MazeWorld {
    type E = MazeLearnEnv;
    fn task(&self) -> &str {
        "maze"
    }
    fn make(&self, key: &str, _copy: usize) -> Result<MazeLearnEnv, String> {
        MazeLearnEnv::new(self.designs.get(key).ok_or_else(|| format!("unknown design {key:?}"))?)
    }
    fn disabled(&self, key: &str) -> bool {
        self.designs.get(key).is_some_and(|d| d.disabled)
    }
}

/// A MuJoCo task's designs by key.
pub struct MujocoWorld {
    task: Task,
    designs: BTreeMap<String, Design>,
    opts: EnvOptions,
}

impl World for MujocoWorld {
    type E = LearnEnv;
    fn task(&self) -> &str {
        self.task.name()
    }
    fn make(&self, key: &str, _copy: usize) -> Result<LearnEnv, String> {
        LearnEnv::new(
            self.task,
            self.designs.get(key).ok_or_else(|| format!("unknown design {key:?}"))?,
            self.opts.clone(),
        )
    }
    fn disabled(&self, key: &str) -> bool {
        self.designs.get(key).is_some_and(|d| d.disabled)
    }
}

/// Reads a world spec's sets (paths relative to `dir`): per set, its keys in file order.
fn load_keys(task: ExpertTask, dir: &Path, spec: &WorldSpec) -> Result<BTreeMap<String, Vec<String>>, String> {
    let mut out = BTreeMap::new();
    for (name, file) in &spec.sets {
        let keys = crate::cli::set_design_keys(task, &dir.join(file))?;
        out.insert(name.clone(), keys.into_iter().map(|(k, _)| format!("{name}:{k}")).collect());
    }
    Ok(out)
}

fn maze_world(dir: &Path, spec: &WorldSpec) -> Result<MazeWorld, String> {
    let mut designs = BTreeMap::new();
    for (name, file) in &spec.sets {
        for (k, d) in parse_maze_designs(&dir.join(file)).map_err(|e| e.to_string())? {
            designs.insert(format!("{name}:{k}"), d);
        }
    }
    Ok(MazeWorld { designs })
}

fn mujoco_world(task: Task, dir: &Path, spec: &WorldSpec) -> Result<MujocoWorld, String> {
    let mut designs = BTreeMap::new();
    for (name, file) in &spec.sets {
        for d in task.parse_designs(&dir.join(file)).map_err(|e| e.to_string())? {
            designs.insert(format!("{name}:{}", d.key), d.design);
        }
    }
    // Fixed-horizon episodes for the tasks that end on falling (variable horizons bias AIRL).
    let opts = EnvOptions { terminate_when_unhealthy: false, ..EnvOptions::default() };
    Ok(MujocoWorld { task, designs, opts })
}

/// The profiles: `paper` (the paper's budgets, reference notes §3-§5), `small` (reference notes §6's plan for the
/// maze; the MuJoCo tasks scaled alike, untested at this size) and `tiny` (a seconds-long check of the pipeline:
/// its scores mean nothing).
pub fn profile(task: ExpertTask, name: &str) -> Result<Profile, String> {
    let preset = airl_preset(task);
    let expert = task.ppo_defaults();
    let with_iters = |n: usize| AirlConfig { iterations: n, ..preset.clone() };
    let maze = task == ExpertTask::Maze;
    let bc = BcConfig::default();
    Ok(match name {
        "paper" => {
            // (AIRL point estimate, AIRL-ME, AIRL baseline) iterations; inner RL iterations x expert batch;
            // expert steps.
            let (a, me, base, rl, batch, expert_steps): (usize, usize, usize, u64, u64, u64) = match task {
                ExpertTask::Maze => (45, 15, 35, 35, 80_000, 3_000_000),
                ExpertTask::Mujoco(Task::Hopper | Task::Walker2d) => (120, 120, 120, 200, 160_000, 17_000_000),
                ExpertTask::Mujoco(Task::HalfCheetah) => (220, 350, 220, 220, 48_371, 8_000_000),
                ExpertTask::Mujoco(Task::Swimmer) => (55, 35, 55, 200, 160_000, 18_000_000),
                ExpertTask::Mujoco(Task::Ant) => (220, 220, 220, 50, 8_192, 6_000_000),
            };
            Profile {
                name: "paper".into(),
                rounds: if maze { 10 } else { 5 },
                per_round: if maze { 5 } else { 10 },
                subset: if maze { 10 } else { 5 },
                airl: with_iters(a),
                // AIRL's discriminator settings, not the authors' AIRL-ME ones (B 512, 64 steps, 12 kept on the
                // maze): with those, DR-AIRL's rewards scored 21 / 18 against 55 / 51 (small profile, nine seeds,
                // docs/results.md 2026-12-25).
                airl_me: with_iters(me),
                airl_baseline: with_iters(base),
                gail: AirlConfig { kind: Kind::Gail, ..with_iters(base) },
                bc,
                inner_ppo: PpoConfig { total_timesteps: rl * batch, ..expert.clone() },
                rollouts: 100,
                policy_min: PolicyMin::BestGuess,
                v_star: VStar::Own,
                inner_warm_start: None,
                eval_ppo: evaluation_ppo(task),
                eval_episodes: 10,
                expert_ppo: PpoConfig { total_timesteps: expert_steps, ..expert },
                demos_per_design: 50,
                rime: crate::rime_cli::rime_preset(task),
            }
        }
        "small" => {
            // Reference notes §6: N = 5 rounds x 5 demonstrations, S = 5; AIRL 0.4M steps, AIRL-ME 0.3M per
            // design; inner policies 0.25M steps in 10k batches; evaluation 0.15M steps. Inner policies are valued
            // on the authors' 100 rollouts (not §6's 20: 25k more steps, ~10% of an inner policy's cost, for value
            // gaps with 2.2x less noise). The maze's experts are the paper profile's (3M steps, 50
            // demonstrations), not §6's 1M (the MuJoCo tasks keep 1M): at 1M the expert of demo:5 trained to 1.98
            // while its mean action, which the demonstrations use, stuck at a wall (-0.03), demo:18's stopped a
            // target short of what 3M reaches (1.97 against 2.94), and so did test:0, 3, 4 and 8's, whose levels
            // normalise the scores. The same expert units serve a paper-profile run in the same folder.
            let gen = PpoConfig { n_envs: 2, n_steps: 10_000, batch_size: 4_000, ..preset.ppo.clone() };
            let airl = |n| AirlConfig { iterations: n, ppo: gen.clone(), ..preset.clone() };
            let inner = PpoConfig {
                total_timesteps: 250_000,
                n_envs: 2,
                n_steps: 5_000,
                batch_size: 1_024,
                n_epochs: 10,
                ..expert.clone()
            };
            let eval = PpoConfig {
                total_timesteps: 150_000,
                n_envs: 2,
                n_steps: 5_000,
                batch_size: 1_024,
                n_epochs: 10,
                ..evaluation_ppo(task)
            };
            // On the maze, the best settings measured (docs/results.md, "The small profile's defaults"): every
            // AIRL 10 iterations, not §6's 20 / 15 (shorter adversarial runs give rewards that transfer better:
            // DR-AIRL and AIRL on seeds 0-2 scored far higher), inner policies warm-started for 100k steps from
            // their rewards' generators, and `V*_j` the best known policy's value. The MuJoCo tasks keep §6's
            // plan (none of this was measured there).
            let iters = |n: usize| if maze { 10 } else { n };
            Profile {
                name: "small".into(),
                rounds: 5,
                per_round: 5,
                subset: 5,
                airl: airl(iters(20)),
                airl_me: airl(iters(15)),
                airl_baseline: airl(iters(20)),
                gail: AirlConfig { kind: Kind::Gail, ..airl(20) },
                bc,
                inner_ppo: inner,
                rollouts: 100,
                policy_min: PolicyMin::BestGuess,
                v_star: if maze { VStar::BestKnown } else { VStar::Own },
                inner_warm_start: maze.then_some(WarmStart { total_timesteps: 100_000 }),
                eval_ppo: eval,
                eval_episodes: 10,
                expert_ppo: PpoConfig { total_timesteps: if maze { 3_000_000 } else { 1_000_000 }, ..expert },
                demos_per_design: if maze { 50 } else { 25 },
                // 30 iterations of 10k steps per design: as many steps per design as the small AIRL-ME (0.3M);
                // a warm-up of 20 passes in 5 iterations instead of 100 in 10 (the discriminator's cost).
                rime: RimeConfig {
                    iterations: 30,
                    ppo: PpoConfig { n_steps: 10_000, batch_size: 500, ..crate::rime_cli::rime_preset(task).ppo },
                    warmup_iterations: 5,
                    warmup_passes: 20,
                    obs_norm_iterations: 6,
                    ..crate::rime_cli::rime_preset(task)
                },
            }
        }
        "tiny" => {
            let steps = if maze { 250 } else { 100 };
            let small = |total: u64| PpoConfig {
                total_timesteps: total,
                n_envs: 2,
                n_steps: steps,
                batch_size: steps,
                n_epochs: 2,
                ..expert.clone()
            };
            let airl = |n| AirlConfig {
                iterations: n,
                ppo: small(0),
                disc_batch: 64,
                disc_steps: 2,
                snapshots: 1,
                replay_batches: 1,
                ..preset.clone()
            };
            let per = 2 * steps as u64;
            Profile {
                name: "tiny".into(),
                rounds: 2,
                per_round: 1,
                subset: 2,
                airl: airl(2),
                airl_me: airl(1),
                airl_baseline: airl(2),
                gail: AirlConfig { kind: Kind::Gail, ..airl(2) },
                bc: BcConfig { epochs: 1, ..bc },
                inner_ppo: small(per),
                rollouts: 2,
                policy_min: PolicyMin::BestGuess,
                v_star: VStar::Own,
                inner_warm_start: None,
                eval_ppo: small(per),
                eval_episodes: 1,
                expert_ppo: small(2 * per),
                demos_per_design: 2,
                rime: RimeConfig {
                    iterations: 2,
                    ppo: PpoConfig {
                        n_steps: steps,
                        batch_size: steps / 2,
                        n_epochs: 2,
                        ..crate::rime_cli::rime_preset(task).ppo
                    },
                    disc_hidden: vec![16, 16],
                    disc_batch: 64,
                    passes: 1,
                    warmup_passes: 2,
                    ..crate::rime_cli::rime_preset(task)
                },
            }
        }
        other => return Err(format!("--profile: {other:?} (expected tiny, small or paper)")),
    })
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    edirl_mdp::io::write_atomic(path, bytes).map_err(|e| e.to_string())
}

/// A bar over units: the unit running, units done of those planned so far, and an ETA from the mean unit cost.
fn unit_bar(quiet: bool) -> ProgressBar {
    let pb = if quiet { ProgressBar::hidden() } else { ProgressBar::new(0) };
    pb.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} units | {msg} | elapsed {elapsed}")
            .expect("a valid template"),
    );
    pb
}

fn observe(pb: &ProgressBar, e: &Event) {
    match e {
        Event::Planned { to_run, .. } => pb.inc_length(*to_run as u64),
        Event::Started { kind, id } => pb.set_message(format!("running {kind} {}", &id.as_str()[..8])),
        Event::Finished { report, progress } => {
            pb.inc(1);
            let eta = progress.eta_seconds.map_or("-".into(), |s| format!("{:.0} s", s));
            pb.set_message(format!(
                "{} {}: {} | eta this batch {eta}",
                report.kind,
                &report.id.as_str()[..8],
                report.outcome
            ));
        }
    }
}

/// Ctrl-C for the command line's `edirl continuous` and `edirl units run` (not for Python, which has its own
/// handler): the first press raises [`edirl_core::interrupt`]'s flag, so no unit starts, the units in flight stop
/// at their next iteration (leaving no record: they run again next time) and the evaluations done so far still
/// make a report; a second press quits at once.
pub fn stop_gracefully_on_ctrl_c() {
    let mut presses = 0u32;
    // Without a handler (one is installed already) Ctrl-C ends the process the default way, losing only the
    // units in flight.
    let _ = ctrlc::set_handler(move || {
        presses += 1;
        if presses > 1 {
            std::process::exit(130);
        }
        edirl_core::interrupt::request();
        eprintln!("\nedirl: stopping: the units in flight stop at their next iteration (Ctrl-C again to quit now)");
    });
}

/// Runs `edirl continuous`; a partial report (stopped by Ctrl-C, a failed unit, or `--report-only` with units
/// missing) is an error naming what is not finished, after the tables are written.
pub fn run_continuous(a: ContinuousArgs, seed: u64, quiet: bool, print_json: bool) -> Result<(), String> {
    match run_continuous_outcome(a, seed, quiet, print_json)? {
        None => Ok(()),
        Some(partial) => Err(partial),
    }
}

/// [`run_continuous`], returning `Ok(Some(message))` for a partial report instead of an error: the tables and
/// `report.json` are written either way (for callers that want the partial report, as Python's
/// `continuous_experiment(report_only=True)`). Errors are the failures that leave no report.
pub fn run_continuous_outcome(
    a: ContinuousArgs,
    seed: u64,
    quiet: bool,
    print_json: bool,
) -> Result<Option<String>, String> {
    let task = ExpertTask::parse(&a.task)?;
    if a.seeds == 0 || a.seeds > 1000 {
        return Err(format!("--seeds: {}; it must be in 1..=1000", a.seeds));
    }
    let seeds: Vec<u64> = (0..a.seeds)
        .map(|i| seed.checked_add(i).ok_or("--seed: SEED + seeds overflows 2^64"))
        .collect::<Result<_, _>>()?;
    let executor = a.executor.resolve(a.jobs, &a.out)?;
    let mut methods = Vec::new();
    for m in a.methods.split(',').map(str::trim).filter(|m| !m.is_empty()) {
        let m = Method::parse(m).map_err(|e| format!("--methods: {e}"))?;
        if methods.contains(&m) {
            return Err(format!("--methods: {} is listed twice", m.name()));
        }
        methods.push(m);
    }
    if methods.is_empty() {
        return Err("--methods: name at least one of ed, dr, airl, gail, bc, rime".into());
    }
    let prof = crate::train_run::with_overrides(profile(task, &a.profile)?, a.config.as_deref())?;
    prof.validate(&methods).map_err(|e| match &a.config {
        Some(p) => format!("--config: {}: {e}", p.display()),
        None => format!("profile {}: {e}", prof.name),
    })?;
    if a.print_profile {
        println!("{}", serde_json::to_string_pretty(&prof).expect("serialises"));
        return Ok(None);
    }

    if a.report_only && !a.out.join("units").join("plan.jsonl").exists() {
        return Err(format!("--report-only: {} holds no run to report on", a.out.display()));
    }

    // The sets, copied into the output folder (the units' keys refer to these copies).
    let shipped = crate::assets_dir().join("env-sets").join(task.name());
    let demo_src = a.demo_set.clone().unwrap_or_else(|| shipped.join("demo.json"));
    let test_src = a.test_set.clone().unwrap_or_else(|| shipped.join("test.json"));
    let out = &a.out;
    std::fs::create_dir_all(out.join("sets")).map_err(|e| format!("--out: {}: {e}", out.display()))?;
    for (name, src, flag) in [("demo", &demo_src, "--demo-set"), ("test", &test_src, "--test-set")] {
        let text = edirl_mdp::io::read_text(src).map_err(|e| format!("{flag}: {e}"))?;
        crate::cli::set_design_keys(task, src).map_err(|e| format!("{flag}: {e}"))?;
        let dst = out.join("sets").join(format!("{name}.json"));
        if dst.exists() {
            let old = edirl_mdp::io::read_text(&dst).map_err(|e| e.to_string())?;
            if old != text {
                return Err(format!(
                    "{flag}: {} differs from the set this output folder was started with ({}); use another --out",
                    src.display(),
                    dst.display()
                ));
            }
        } else {
            write(&dst, text.as_bytes())?;
        }
    }
    let spec = WorldSpec {
        task: task.name().into(),
        sets: [("demo", "sets/demo.json"), ("test", "sets/test.json")]
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .into(),
    };
    write(&out.join("world.json"), &serde_json::to_vec_pretty(&spec).expect("serialises"))?;
    let keys = load_keys(task, out, &spec)?;
    let demo = keys["demo"].clone();
    let sets = Sets { base: demo.first().cloned().ok_or("--demo-set: no designs")?, demo, test: keys["test"].clone() };
    let plan = Plan { methods, seeds, profile: prof, sets, budget: a.budget };
    write(&out.join("plan.json"), &serde_json::to_vec_pretty(&plan).expect("serialises"))?;

    let pb = unit_bar(quiet);
    let obs = |e: &Event| observe(&pb, e);
    let say = |m: String| {
        // Warnings (e.g. a design whose levels cannot normalise scores well) are printed even with --quiet.
        if !quiet || m.starts_with("warning:") {
            pb.suspend(|| eprintln!("{m}"));
        }
    };
    let started = std::time::Instant::now();
    let backend = if a.report_only { edirl_units::Backend::ReportOnly } else { executor.backend() };
    let report = match task {
        ExpertTask::Maze => run_experiment(Arc::new(maze_world(out, &spec)?), &plan, out, backend, &obs, &say)?,
        ExpertTask::Mujoco(t) => {
            run_experiment(Arc::new(mujoco_world(t, out, &spec)?), &plan, out, backend, &obs, &say)?
        }
    };
    pb.finish_and_clear();
    write_outputs(out, &report, started.elapsed().as_secs_f64())?;
    if task == ExpertTask::Maze {
        maze_heatmaps(out, &report)?;
    }
    if !quiet {
        eprint!("{}", table_markdown(&report));
        eprintln!("{}: table.md, table.csv, report.json, selection.csv, units.csv", out.display());
    }
    if print_json {
        println!("{}", serde_json::to_string(&report).expect("serialises"));
    }
    Ok(report.stopped.as_ref().map(|why| {
        format!(
            "{why}; the tables in {} hold the {} run(s) scored so far ({} not finished: {}); rerun the same \
             command to finish them",
            out.display(),
            report.runs.len(),
            report.incomplete.len(),
            report.incomplete.join("; ")
        )
    }))
}

fn write_outputs(out: &Path, report: &Report, seconds: f64) -> Result<(), String> {
    let p = &report.plan;
    let mut md = format!(
        "# {} on {}: profile {}, {}\n\nNormalised scores (100 = the design's expert, 0 = its untrained \
         policy), mean ± standard error across runs; 25% / 75%: per-run quantiles across designs, averaged.\n\n",
        p.methods.iter().map(|m| m.label()).collect::<Vec<_>>().join(", "),
        report.levels.keys().next().map_or("", |_| "the demo and test sets"),
        p.profile.name,
        // A partial report scores fewer runs than planned for some methods: the table's `runs` column says how
        // many.
        if report.stopped.is_some() {
            format!("{} run(s) per method planned, fewer scored (see the runs column)", p.seeds.len())
        } else {
            format!("{} run(s) per method", p.seeds.len())
        }
    );
    if let Some(why) = &report.stopped {
        md.push_str(&format!(
            "**Partial:** the evaluations stopped short ({why}); these rows hold only the runs whose every \
             evaluation is done. Not finished: {}. Rerun the same command to finish them.\n\n",
            report.incomplete.join("; ")
        ));
    }
    md.push_str(&table_markdown(report));
    md.push_str(&format!(
        "\nWall-clock of this invocation: {seconds:.0} s (units done earlier are not recomputed).\n\n"
    ));
    md.push_str("| unit kind | units | seconds |\n|---|---|---|\n");
    for (k, (n, s)) in &report.cost {
        md.push_str(&format!("| {k} | {n} | {s:.0} |\n"));
    }
    write(&out.join("table.md"), md.as_bytes())?;
    write(&out.join("table.csv"), table_csv(report).as_bytes())?;
    write(&out.join("report.json"), &serde_json::to_vec_pretty(report).expect("serialises"))?;
    let counts = selection_counts(report);
    let mut csv = String::from("method,design,times_chosen\n");
    for (m, c) in &counts {
        for d in &p.sets.demo {
            csv.push_str(&format!("{m},{d},{}\n", c.get(d).copied().unwrap_or(0)));
        }
    }
    write(&out.join("selection.csv"), csv.as_bytes())?;
    if !counts.is_empty() {
        let x: Vec<f64> = (0..p.sets.demo.len()).map(|i| i as f64).collect();
        let series: Vec<edirl_plot::Series> = counts
            .iter()
            .map(|(m, c)| edirl_plot::Series {
                name: m.clone(),
                x: x.clone(),
                mean: p.sets.demo.iter().map(|d| c.get(d).copied().unwrap_or(0) as f64).collect(),
                se: None,
            })
            .collect();
        edirl_plot::line_plot_png(
            &out.join("selection.png"),
            "How often each demo-set design was chosen (rounds 2..N, all runs)",
            "design (index in the demo set)",
            "times chosen",
            &series,
        )
        .map_err(|e| e.to_string())?;
    }
    if !report.budget.is_empty() {
        let series: Vec<edirl_plot::Series> = report
            .budget
            .iter()
            .map(|(m, pts)| edirl_plot::Series {
                name: m.clone(),
                x: pts.iter().map(|p| p.0 as f64).collect(),
                mean: pts.iter().map(|p| p.1).collect(),
                se: Some(pts.iter().map(|p| p.2).collect()),
            })
            .collect();
        edirl_plot::line_plot_png(
            &out.join("budget.png"),
            "Demo-set score against demonstrations",
            "demonstrations",
            "normalised score",
            &series,
        )
        .map_err(|e| e.to_string())?;
        let mut csv = String::from("method,demonstrations,mean,se\n");
        for (m, pts) in &report.budget {
            for (n, mean, se) in pts {
                csv.push_str(&format!("{m},{n},{mean},{se}\n"));
            }
        }
        write(&out.join("budget.csv"), csv.as_bytes())?;
    }
    Ok(())
}

/// The maze's learned rewards as heatmaps, like the paper's `heatmaptree` figures: `g(x, y, d0, d1, d2)` on a 20 x
/// 20 grid over the arena `[-0.1, 0.6]²` for each of the 8 discovered-flag combinations, per method (the first
/// seed's final learned reward of ED, DR and AIRL): `heatmaps/<method>-seed-<s>-flags-<d0d1d2>.png` and one CSV with
/// every value (`heatmaps/g.csv`). The cell marked S holds the ball's start (0.3, 0). Colours span each reward's
/// own range over all 8 panels.
fn maze_heatmaps(out: &Path, report: &Report) -> Result<(), String> {
    const N: usize = 20;
    let (lo, hi) = (-0.1f32, 0.6f32);
    let step = (hi - lo) / N as f32;
    let centre = |i: usize| lo + (i as f32 + 0.5) * step;
    // Row r (top first) is y = centre(N - 1 - r); the start (0.3, 0) falls in column 11, row 17.
    let (sx, sy) = (((0.3 - lo) / step) as usize, N - 1 - ((0.0 - lo) / step) as usize);
    let grid: Vec<String> =
        (0..N).map(|r| (0..N).map(|c| if (c, r) == (sx, sy) { 'S' } else { '.' }).collect()).collect();
    let layout = edirl_envs::maze::MazeLayout::from_grid(&grid).map_err(|e| e.to_string())?;
    let store = Store::open(out.join("units")).map_err(|e| e.to_string())?;
    let dir = out.join("heatmaps");
    let mut csv = String::from("method,seed,d0,d1,d2,x,y,g\n");
    let mut seen = std::collections::BTreeSet::new();
    for run in &report.runs {
        if !matches!(run.method, Method::Ed | Method::Dr | Method::Airl) || !seen.insert(run.method) {
            continue;
        }
        let path = store.output(&run.unit, "reward.json").map_err(|e| e.to_string())?;
        let reward = edirl_airl::LearnedReward::load_json(&path)?;
        let mut panels = Vec::new();
        for flags in 0..8u8 {
            let f = [flags >> 2 & 1, flags >> 1 & 1, flags & 1].map(|b| b as f32);
            let mut obs = Vec::with_capacity(N * N * 5);
            for r in 0..N {
                for c in 0..N {
                    obs.extend([centre(c), centre(N - 1 - r), f[0], f[1], f[2]]);
                }
            }
            let g: Vec<f64> = reward.eval(&obs).into_iter().map(f64::from).collect();
            for r in 0..N {
                for c in 0..N {
                    let (m, s) = (run.method.name(), run.seed);
                    let (x, y, v) = (centre(c), centre(N - 1 - r), g[r * N + c]);
                    csv.push_str(&format!("{m},{s},{},{},{},{x:.4},{y:.4},{v}\n", f[0], f[1], f[2]));
                }
            }
            panels.push((f, g));
        }
        let all = panels.iter().flat_map(|p| p.1.iter().copied());
        let (mn, mx) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
        for (f, g) in &panels {
            let name = format!("{}-seed-{}-flags-{}{}{}.png", run.method.name(), run.seed, f[0], f[1], f[2]);
            let title = format!(
                "{} g(x, y), targets found d0 d1 d2 = {} {} {}",
                run.method.label(),
                f[0] as u8,
                f[1] as u8,
                f[2] as u8
            );
            edirl_plot::heatmap_png(
                &dir.join(name),
                &layout,
                g,
                Some(&title),
                edirl_plot::HeatScale::Raw { lo: mn, hi: mx },
            )
            .map_err(|e| e.to_string())?;
        }
    }
    write(&dir.join("g.csv"), csv.as_bytes())
}

/// Runs `edirl units`.
pub fn run_units(cmd: UnitsCommand, quiet: bool) -> Result<(), String> {
    match cmd {
        UnitsCommand::List { dir } => {
            let store = open_store(&dir)?;
            print!("{}", edirl_units::list_table(&store).map_err(|e| e.to_string())?);
            Ok(())
        }
        UnitsCommand::Run { dir, id, jobs, executor } => {
            let store = open_store(&dir)?;
            if id.is_some() && executor.executor != "local" {
                return Err(format!(
                    "--executor {}: runs every unit that is not done; drop the ID (a worker runs one unit with \
                     `edirl units run DIR ID`)",
                    executor.executor
                ));
            }
            let executor = executor.resolve(jobs, &dir)?;
            let spec: WorldSpec = edirl_mdp::io::read_json(&dir.join("world.json")).map_err(|e| e.to_string())?;
            let task = ExpertTask::parse(&spec.task)
                .map_err(|e| format!("{}: task: {e}", dir.join("world.json").display()))?;
            let registry = match task {
                ExpertTask::Maze => edirl_airl::units::registry(Arc::new(maze_world(&dir, &spec)?)),
                ExpertTask::Mujoco(t) => edirl_airl::units::registry(Arc::new(mujoco_world(t, &dir, &spec)?)),
            };
            match id {
                Some(id) => {
                    let id: UnitId = id.parse().map_err(|e: edirl_units::Error| e.to_string())?;
                    let r = edirl_units::run_one(&store, &registry, &id).map_err(|e| e.to_string())?;
                    println!("{}: {} ({})", r.id, r.outcome, r.kind);
                    if matches!(r.outcome, edirl_units::Outcome::Failed { .. }) {
                        return Err(format!("unit {} failed", r.id));
                    }
                }
                None => {
                    let pb = unit_bar(quiet);
                    let s = executor
                        .backend()
                        .run(&store, &registry, None, &mut |e| observe(&pb, e))
                        .map_err(|e| e.to_string())?;
                    pb.finish_and_clear();
                    println!(
                        "{}",
                        json!({"ran": s.ran(), "already_done": s.already_done(), "failed": s.failed(), "blocked": s.blocked()})
                    );
                    if let Some(first) = edirl_units::first_failure(&s) {
                        return Err(format!("{} unit(s) failed, {} blocked; first: {first}", s.failed(), s.blocked()));
                    }
                }
            }
            Ok(())
        }
    }
}

fn open_store(dir: &Path) -> Result<Store, String> {
    let units = dir.join("units");
    if !units.join("plan.jsonl").exists() {
        return Err(format!("{}: no units here (expected the output folder of `edirl continuous`)", dir.display()));
    }
    Store::open(units).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The small profile's maze experts are the paper's: one folder serves both without training them twice.
    #[test]
    fn the_small_profiles_maze_experts_are_the_paper_ones() {
        let (small, paper) = (profile(ExpertTask::Maze, "small").unwrap(), profile(ExpertTask::Maze, "paper").unwrap());
        assert_eq!((&small.expert_ppo, small.demos_per_design), (&paper.expert_ppo, paper.demos_per_design));
        assert_eq!(small.expert_ppo.total_timesteps, 3_000_000);
        let hopper = profile(ExpertTask::Mujoco(Task::Hopper), "small").unwrap();
        assert_eq!((hopper.expert_ppo.total_timesteps, hopper.demos_per_design), (1_000_000, 25));
        for p in [small, paper, hopper] {
            p.validate(&[Method::Ed, Method::Dr, Method::Airl]).unwrap();
        }
    }

    /// The small maze profile carries the best settings measured (docs/results.md), the MuJoCo tasks §6's plan and
    /// the paper profile the paper's rules.
    #[test]
    fn the_small_maze_profile_has_the_best_measured_settings() {
        let small = profile(ExpertTask::Maze, "small").unwrap();
        let iters = |p: &Profile| (p.airl.iterations, p.airl_me.iterations, p.airl_baseline.iterations);
        assert_eq!(iters(&small), (10, 10, 10));
        assert_eq!(
            (small.v_star, small.inner_warm_start),
            (VStar::BestKnown, Some(WarmStart { total_timesteps: 100_000 }))
        );
        let hopper = profile(ExpertTask::Mujoco(Task::Hopper), "small").unwrap();
        assert_eq!(iters(&hopper), (20, 15, 20));
        assert_eq!((hopper.v_star, hopper.inner_warm_start), (VStar::Own, None));
        let paper = profile(ExpertTask::Maze, "paper").unwrap();
        assert_eq!((iters(&paper), paper.v_star, paper.inner_warm_start), ((45, 15, 35), VStar::Own, None));
    }
}
