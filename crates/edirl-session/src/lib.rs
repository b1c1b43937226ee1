//! Environment-design sessions on disk, for learning what a *person* wants (issue: a human in the loop).
//!
//! A session folder holds everything: the environment set (a maze layout, or copies of an MDP file and an
//! environment-set file), the prior and the inference and design settings, a seed, the demonstrations observed
//! so far, and the learner's current proposal. The loop of Framework 1 becomes three steps that can be run,
//! interrupted and re-run in any order without losing or duplicating anything:
//!
//! * [`Session::propose`]: BIRL on every demonstration so far, then maximin-regret design; writes
//!   `proposal.json` (and pictures for mazes). Re-running it without new demonstrations returns the same
//!   proposal; every random stream is derived from the seed and the number of demonstrations.
//! * [`Session::observe`]: validates a trajectory (states, actions, environment id, and that every step is
//!   possible under that environment's dynamics) and appends it. Each demonstration has an id (given, or a
//!   hash of its content), so submitting the same one twice records it once.
//! * [`Session::status`]: rounds so far and the current posterior summary.
//!
//! Files: `session.json` (settings), `demos.jsonl`, `history.jsonl` (one line per proposal), `proposal.json`,
//! `posterior.json`, and for mazes `proposal.png`, `posterior-mean.png`, `posterior-sd.png`. Every write is
//! atomic (temporary file + rename) and done under an exclusive lock on `.lock`, so the command line and the web
//! server can share a folder. The lock is held only while files are read or written, never through inference
//! and design: `propose` reads a snapshot, computes without the lock, and writes its result only if the
//! demonstrations and the history are still those it started from (else [`SessionError::Superseded`]). A
//! corrupted or hand-edited file gives an error naming the file and the field; files larger than
//! [`MAX_FILE_BYTES`] are refused.

use edirl_birl::{seed, BirlConfig, BoltzmannExpert, PosteriorSummary, Progress, Trajectory};
use edirl_core::engine::Proposal as EngineProposal;
use edirl_core::{Engine, EngineError, Schedule};
use edirl_design::edbirl::{BirlLearner, ChooserDesigner, TransitionCache};
use edirl_design::{Chooser, EnvironmentChooser, EviOptions, InfoOptions, RoundRecord, SetChooser};
use edirl_envs::maze::{Cell, MazeLayout};
use edirl_envset::{load_env_set, save_env_set, EnvId, EnvironmentSet};
use edirl_experiments::maze::{parse_maze_id, DesignMode, MazeChooser, MazeConfig};
use edirl_mdp::io::{load_mdp, parse_json, write_atomic, write_json_atomic, FileError, MdpFile};
use edirl_mdp::{Mdp, Transitions};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

pub const SESSION_FILE: &str = "session.json";
pub const DEMOS_FILE: &str = "demos.jsonl";
pub const HISTORY_FILE: &str = "history.jsonl";
pub const PROPOSAL_FILE: &str = "proposal.json";
pub const POSTERIOR_FILE: &str = "posterior.json";
pub const MDP_FILE: &str = "mdp.json";
pub const ENV_SET_FILE: &str = "env_set.json";
const LOCK_FILE: &str = ".lock";

/// Largest file a session reads (its own files, settings and trajectory files): 256 MiB. Larger files (or
/// endless ones such as `/dev/zero`) are refused with an error that states the limit instead of filling memory.
pub const MAX_FILE_BYTES: u64 = 256 * 1024 * 1024;

/// Read a text file of at most [`MAX_FILE_BYTES`] bytes.
pub fn read_capped(path: &Path) -> std::result::Result<String, FileError> {
    read_capped_with(path, MAX_FILE_BYTES)
}

fn read_capped_with(path: &Path, cap: u64) -> std::result::Result<String, FileError> {
    let too_big = || FileError::new(path, format!("larger than the {} MiB limit for input files", cap >> 20));
    let f = std::fs::File::open(path).map_err(|e| FileError::new(path, format!("cannot read: {e}")))?;
    // Regular files: refuse by size at once. Devices and pipes report no useful size, hence the bounded read.
    if f.metadata().is_ok_and(|m| m.is_file() && m.len() > cap) {
        return Err(too_big());
    }
    let mut bytes = Vec::new();
    f.take(cap + 1).read_to_end(&mut bytes).map_err(|e| FileError::new(path, format!("cannot read: {e}")))?;
    if bytes.len() as u64 > cap {
        return Err(too_big());
    }
    String::from_utf8(bytes).map_err(|e| FileError::new(path, format!("cannot read: not UTF-8 text ({e})")))
}

/// Write a session file atomically, refusing to grow it past what [`read_capped`] reads back.
fn write_readable(path: &Path, text: &str) -> std::result::Result<(), FileError> {
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(FileError::new(
            path,
            format!("would grow past the {} MiB limit: not written", MAX_FILE_BYTES >> 20),
        ));
    }
    write_atomic(path, text.as_bytes())
}

/// Read and parse a JSON file of at most [`MAX_FILE_BYTES`] bytes.
pub fn read_json_capped<T: DeserializeOwned>(path: &Path) -> std::result::Result<T, FileError> {
    parse_json(path, &read_capped(path)?)
}

/// Why a session step failed.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error(transparent)]
    File(#[from] FileError),
    #[error("{0}")]
    Invalid(String),
    /// Demonstration `index` (0-based) of a batch given to [`Session::observe_all`] is invalid.
    #[error("demonstration {}: {message}", index + 1)]
    Demo { index: usize, message: String },
    /// Demonstrations arrived (or another process proposed) while `propose` was computing: nothing was
    /// written; run `propose` again to include them.
    #[error("new demonstrations arrived during inference; nothing was written, propose again to include them")]
    Superseded,
}

type Result<T> = std::result::Result<T, SessionError>;

fn invalid(m: impl Into<String>) -> SessionError {
    SessionError::Invalid(m.into())
}

/// What the session learns about.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Problem {
    /// A maze: the layout as a text grid; design adds, removes or moves obstacles.
    Maze {
        grid: Vec<String>,
        #[serde(default = "one")]
        goal_reward: f64,
        #[serde(default = "minus_one")]
        lava_reward: f64,
        #[serde(default)]
        slip: f64,
        #[serde(default = "point_nine")]
        gamma: f64,
    },
    /// Any tabular problem: `mdp.json` (dynamics, discount, initial distribution; a reward, if present, drives
    /// simulated demonstrations) and `env_set.json`, copied into the session folder.
    Files,
}

fn one() -> f64 {
    1.0
}
fn minus_one() -> f64 {
    -1.0
}
fn point_nine() -> f64 {
    0.9
}

/// The simulated expert (for comparison with a person's demonstrations).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExpertModel {
    pub beta: f64,
    pub horizon: usize,
}

/// Everything in `session.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionConfig {
    pub problem: Problem,
    pub birl: BirlConfig,
    /// Posterior samples used for design.
    pub design_samples: usize,
    /// Mazes: how design searches (extended VI, random candidates, both) and how many candidates per round.
    #[serde(default = "default_design")]
    pub design: DesignMode,
    #[serde(default = "default_candidates")]
    pub candidates: usize,
    #[serde(default)]
    pub evi: EviOptions,
    /// How the next environment is chosen: `ed` (maximin regret, the default), `info` (expected information gain
    /// about the reward, beyond the paper), `dr` (uniformly at random) or `fixed` (always the base).
    #[serde(default = "default_method")]
    pub method: Chooser,
    /// The information-gain method's settings (`trajectories` and `horizon` 0: one demonstration of the expert
    /// model's horizon, what a session asks for each round).
    #[serde(default)]
    pub info: InfoOptions,
    pub expert: ExpertModel,
    pub seed: u64,
}

fn default_method() -> Chooser {
    Chooser::Ed
}

fn default_design() -> DesignMode {
    DesignMode::Both
}
fn default_candidates() -> usize {
    200
}

/// Settings a new session starts from (everything but the problem and the seed), with the maze experiment's
/// defaults: 2 chains x 150,000 MCMC steps (a quarter burn-in), 750 design samples, expert inverse temperature 30.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SessionSettings {
    pub birl: BirlConfig,
    pub design_samples: usize,
    pub design: DesignMode,
    pub candidates: usize,
    pub evi: EviOptions,
    pub method: Chooser,
    pub info: InfoOptions,
    pub expert: ExpertModel,
}

impl Default for SessionSettings {
    fn default() -> Self {
        let maze = MazeConfig::default();
        let l = maze.loop_config();
        SessionSettings {
            birl: l.birl,
            design_samples: maze.design_samples,
            design: maze.design,
            candidates: maze.candidates,
            evi: EviOptions::default(),
            method: Chooser::Ed,
            info: InfoOptions::default(),
            expert: ExpertModel { beta: maze.expert_beta, horizon: maze.horizon },
        }
    }
}

/// Where a demonstration came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Human,
    Simulated,
    File,
}

/// One line of `demos.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoRecord {
    pub id: String,
    /// The proposal round it answered (0 if observed before any proposal).
    pub round: usize,
    pub source: Source,
    pub trajectory: Trajectory,
}

/// The learner's current proposal (`proposal.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Proposal {
    pub round: usize,
    pub env: EnvId,
    /// `min_pi BR` of the proposed environment under the belief it was chosen with.
    pub regret: f64,
    /// How many demonstrations the belief was built from.
    pub n_demos: usize,
    /// Mazes: the proposed maze as a text grid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maze: Option<Vec<String>>,
}

/// One line of `history.jsonl`: a proposal and the posterior it was designed with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HistoryEntry {
    pub proposal: Proposal,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub posterior: Option<PosteriorSummary>,
}

/// What [`Session::observe`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Observed {
    pub record: DemoRecord,
    /// The demonstration was already recorded (same id): nothing was added.
    pub duplicate: bool,
}

/// What [`Session::status`] reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    pub rounds: usize,
    pub n_demos: usize,
    pub proposal: Option<Proposal>,
    /// The posterior the current proposal was designed with (`None` before the first demonstration). When
    /// `stale` is true, demonstrations have arrived since and it does not include them yet.
    pub posterior: Option<PosteriorSummary>,
    /// Demonstrations arrived after the last proposal: run `propose` to update the posterior.
    pub stale: bool,
}

/// The session's files at one moment (see [`Session::snapshot`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    pub demos: Vec<DemoRecord>,
    pub history: Vec<HistoryEntry>,
    pub proposal: Option<Proposal>,
    pub posterior: Option<PosteriorSummary>,
}

impl Snapshot {
    /// The [`Status`] this snapshot shows.
    pub fn status(&self) -> Status {
        let n = self.demos.len();
        Status {
            rounds: self.history.len(),
            n_demos: n,
            proposal: self.proposal.clone(),
            posterior: self.posterior.clone(),
            stale: self.proposal.as_ref().map_or(n > 0, |p| p.n_demos != n),
        }
    }
}

/// The environment set behind a session.
enum World {
    Maze { base: MazeLayout, reward: Vec<f64>, slip: f64, gamma: f64 },
    Files { mdp: Mdp, set: EnvironmentSet },
}

/// Transition functions already resolved, by environment id (validation resolves each id once).
type Resolved = HashMap<EnvId, Arc<Transitions>>;

/// An open session folder.
pub struct Session {
    pub dir: PathBuf,
    pub config: SessionConfig,
    world: World,
}

fn file(dir: &Path, name: &str) -> PathBuf {
    dir.join(name)
}

/// A short content hash (FNV-1a, 64 bits) used as a demonstration id when none is given.
fn content_id(t: &Trajectory) -> String {
    let text = serde_json::to_string(t).expect("trajectories serialise");
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("{h:016x}")
}

impl Session {
    /// Create a maze session in `dir` (which must not hold a session yet).
    pub fn create_maze(
        dir: &Path,
        maze: &MazeLayout,
        goal: f64,
        lava: f64,
        slip: f64,
        settings: SessionSettings,
        seed: u64,
    ) -> Result<Session> {
        if !maze.reachable_goal() {
            return Err(invalid("the maze has no goal reachable from the start"));
        }
        let problem = Problem::Maze {
            grid: maze.to_text().lines().map(str::to_string).collect(),
            goal_reward: goal,
            lava_reward: lava,
            slip,
            gamma: 0.9,
        };
        Self::create(dir, problem, settings, seed, None)
    }

    /// Create a session over an MDP and an environment set (both copied into `dir`).
    pub fn create_files(
        dir: &Path,
        mdp: &Mdp,
        set: &EnvironmentSet,
        settings: SessionSettings,
        seed: u64,
    ) -> Result<Session> {
        if set.n_states() != mdp.n_states() || set.n_actions() != mdp.n_actions() {
            return Err(invalid(format!(
                "the environment set has {} states x {} actions but the MDP {} x {}",
                set.n_states(),
                set.n_actions(),
                mdp.n_states(),
                mdp.n_actions()
            )));
        }
        Self::create(dir, Problem::Files, settings, seed, Some((mdp, set)))
    }

    fn create(
        dir: &Path,
        problem: Problem,
        s: SessionSettings,
        seed: u64,
        files: Option<(&Mdp, &EnvironmentSet)>,
    ) -> Result<Session> {
        edirl_design::limits::validate_birl(&s.birl).map_err(|e| invalid(format!("settings: birl.{e}")))?;
        if s.design_samples == 0 {
            return Err(invalid("settings: design_samples: need at least one"));
        }
        s.info.validate().map_err(|e| invalid(format!("settings: info.{e}")))?;
        let cfg_path = file(dir, SESSION_FILE);
        if cfg_path.exists() {
            return Err(FileError::new(&cfg_path, "a session already exists here; use another folder").into());
        }
        std::fs::create_dir_all(dir).map_err(|e| FileError::new(dir, format!("cannot create folder: {e}")))?;
        if let Some((mdp, set)) = files {
            write_json_atomic(&file(dir, MDP_FILE), &MdpFile::from_mdp(mdp))?;
            save_env_set(&file(dir, ENV_SET_FILE), set)?;
        }
        let config = SessionConfig {
            problem,
            birl: s.birl,
            design_samples: s.design_samples,
            design: s.design,
            candidates: s.candidates,
            evi: s.evi,
            method: s.method,
            info: s.info,
            expert: s.expert,
            seed,
        };
        write_json_atomic(&cfg_path, &config)?;
        write_atomic(&file(dir, DEMOS_FILE), b"")?;
        Self::open(dir)
    }

    /// Open an existing session folder, validating its settings.
    pub fn open(dir: &Path) -> Result<Session> {
        let cfg_path = file(dir, SESSION_FILE);
        if !cfg_path.exists() {
            return Err(FileError::new(&cfg_path, "no session here (create one with `edirl session new`)").into());
        }
        let config: SessionConfig = read_json_capped(&cfg_path)?;
        edirl_design::limits::validate_birl(&config.birl)
            .map_err(|e| FileError::new(&cfg_path, format!("birl.{e}")))?;
        if config.design_samples == 0 {
            return Err(FileError::new(&cfg_path, "design_samples: need at least one").into());
        }
        {
            use edirl_design::limits::*;
            let bad = |m: String| SessionError::from(FileError::new(&cfg_path, m));
            check_beta("expert.beta", config.expert.beta).map_err(bad)?;
            check_count("expert.horizon", config.expert.horizon, MAX_HORIZON).map_err(bad)?;
            check_count("candidates", config.candidates, MAX_CANDIDATES).map_err(bad)?;
            config.evi.validate().map_err(|e| bad(format!("evi.{e}")))?;
            config.info.validate().map_err(|e| bad(format!("info.{e}")))?;
        }
        let world = match &config.problem {
            Problem::Maze { grid, goal_reward, lava_reward, slip, gamma } => {
                let base =
                    MazeLayout::from_grid(grid).map_err(|e| FileError::new(&cfg_path, format!("problem.grid: {e}")))?;
                if !(0.0..=1.0).contains(slip) || !(0.0..1.0).contains(gamma) {
                    return Err(
                        FileError::new(&cfg_path, "problem: slip must lie in [0, 1] and gamma in [0, 1)").into()
                    );
                }
                World::Maze { reward: base.reward(*goal_reward, *lava_reward), base, slip: *slip, gamma: *gamma }
            }
            Problem::Files => {
                let mdp = load_mdp(&file(dir, MDP_FILE), false)?;
                let set = load_env_set(&file(dir, ENV_SET_FILE))?;
                if set.n_states() != mdp.n_states() || set.n_actions() != mdp.n_actions() {
                    return Err(FileError::new(file(dir, ENV_SET_FILE), "its shape differs from mdp.json's").into());
                }
                World::Files { mdp, set }
            }
        };
        Ok(Session { dir: dir.to_path_buf(), config, world })
    }

    pub fn n_states(&self) -> usize {
        match &self.world {
            World::Maze { base, .. } => base.n_states(),
            World::Files { mdp, .. } => mdp.n_states(),
        }
    }

    pub fn n_actions(&self) -> usize {
        match &self.world {
            World::Maze { .. } => edirl_envs::maze::N_ACTIONS,
            World::Files { mdp, .. } => mdp.n_actions(),
        }
    }

    pub fn gamma(&self) -> f64 {
        match &self.world {
            World::Maze { gamma, .. } => *gamma,
            World::Files { mdp, .. } => mdp.gamma,
        }
    }

    pub fn initial(&self) -> Vec<f64> {
        match &self.world {
            World::Maze { base, .. } => edirl_mdp::point_mass(base.n_states(), base.start_state()),
            World::Files { mdp, .. } => mdp.initial.clone(),
        }
    }

    /// The maze layout, for maze sessions.
    pub fn maze(&self) -> Option<&MazeLayout> {
        match &self.world {
            World::Maze { base, .. } => Some(base),
            World::Files { .. } => None,
        }
    }

    /// The maze of an environment id, for maze sessions.
    pub fn maze_of(&self, id: &EnvId) -> Result<Option<MazeLayout>> {
        match &self.world {
            World::Maze { base, .. } => parse_maze_id(base, id).map(Some).map_err(invalid),
            World::Files { .. } => Ok(None),
        }
    }

    /// The reward that drives simulated demonstrations, if the session has one (mazes: goals and lava; files:
    /// the MDP file's reward if it had a non-zero one).
    pub fn simulated_reward(&self) -> Option<Vec<f64>> {
        match &self.world {
            World::Maze { reward, .. } => Some(reward.clone()),
            World::Files { mdp, .. } => mdp.reward.iter().any(|&r| r != 0.0).then(|| mdp.reward.clone()),
        }
    }

    /// The transition function of an environment id.
    pub fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>> {
        match &self.world {
            World::Maze { base, slip, .. } => {
                Ok(Arc::new(parse_maze_id(base, id).map_err(invalid)?.transitions(*slip)))
            }
            World::Files { set, .. } => set.resolve(id).map_err(|e| invalid(e.to_string())),
        }
    }

    fn lock(&self) -> Result<std::fs::File> {
        let p = file(&self.dir, LOCK_FILE);
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&p)
            .map_err(|e| FileError::new(&p, format!("cannot open the lock file: {e}")))?;
        f.lock().map_err(|e| FileError::new(&p, format!("cannot lock: {e}")))?;
        Ok(f)
    }

    /// Every recorded demonstration (read once, each line validated; linear in the file's size).
    pub fn demos(&self) -> Result<Vec<DemoRecord>> {
        self.demos_with(&mut HashMap::new())
    }

    fn demos_with(&self, cache: &mut Resolved) -> Result<Vec<DemoRecord>> {
        let p = file(&self.dir, DEMOS_FILE);
        if !p.exists() {
            return Ok(Vec::new());
        }
        let text = read_capped(&p)?;
        let mut out = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let r: DemoRecord =
                parse_json(&p, line).map_err(|e| FileError::new(&p, format!("line {}: {}", i + 1, e.message)))?;
            self.check_with(&r.trajectory, cache).map_err(|e| FileError::new(&p, format!("line {}: {e}", i + 1)))?;
            out.push(r);
        }
        Ok(out)
    }

    /// The current proposal, if any.
    pub fn proposal(&self) -> Result<Option<Proposal>> {
        let p = file(&self.dir, PROPOSAL_FILE);
        if !p.exists() {
            return Ok(None);
        }
        Ok(Some(read_json_capped(&p)?))
    }

    /// Every proposal so far, with the posterior it was designed with.
    pub fn history(&self) -> Result<Vec<HistoryEntry>> {
        let p = file(&self.dir, HISTORY_FILE);
        if !p.exists() {
            return Ok(Vec::new());
        }
        Ok(edirl_mdp::io::parse_json_lines(&p, &read_capped(&p)?)?)
    }

    /// The posterior after the demonstrations the current proposal was built from.
    pub fn posterior(&self) -> Result<Option<PosteriorSummary>> {
        let p = file(&self.dir, POSTERIOR_FILE);
        if !p.exists() {
            return Ok(None);
        }
        Ok(Some(read_json_capped(&p)?))
    }

    /// Check a trajectory: states and actions in range, a start where an episode can start (the maze's start
    /// state; a state of positive initial probability in `mdp.json`), a known environment, and every step
    /// possible under that environment's dynamics (the next recorded state has positive probability).
    pub fn check(&self, t: &Trajectory) -> std::result::Result<(), String> {
        self.check_with(t, &mut HashMap::new())
    }

    /// [`Session::check`], resolving each environment id once per `cache`.
    fn check_with(&self, t: &Trajectory, cache: &mut Resolved) -> std::result::Result<(), String> {
        t.validate(self.n_states(), self.n_actions())?;
        if let Some(&(s0, _)) = t.steps.first() {
            match &self.world {
                World::Maze { base, .. } if s0 != base.start_state() => {
                    return Err(format!(
                        "steps[0]: the demonstration starts in state {s0}, not at the maze's start state {}",
                        base.start_state()
                    ));
                }
                World::Files { mdp, .. } if mdp.initial[s0] <= 0.0 => {
                    return Err(format!(
                        "steps[0]: the demonstration starts in state {s0}, which has initial probability 0 in {MDP_FILE}"
                    ));
                }
                _ => {}
            }
        }
        let tr = match cache.get(&t.env) {
            Some(tr) => tr.clone(),
            None => {
                let tr = self.resolve(&t.env).map_err(|e| format!("env: {e}"))?;
                cache.insert(t.env.clone(), tr.clone());
                tr
            }
        };
        let next_states: Vec<usize> = t.steps.iter().skip(1).map(|s| s.0).chain(t.end).collect();
        for (i, (&(s, a), &n)) in t.steps.iter().zip(&next_states).enumerate() {
            if !tr.row(s, a).entries().iter().any(|&(j, p)| j == n && p > 0.0) {
                return Err(format!(
                    "steps[{i}]: action {a} in state {s} cannot lead to state {n} in environment `{}`",
                    t.env
                ));
            }
        }
        Ok(())
    }

    /// Record a demonstration (see the module docs). `id` makes re-submission idempotent; by default the
    /// content hash.
    pub fn observe(&self, t: Trajectory, id: Option<String>, source: Source) -> Result<Observed> {
        match self.observe_all(vec![(t, id)], source) {
            Ok(mut v) => Ok(v.remove(0)),
            Err(SessionError::Demo { message, .. }) => Err(invalid(message)),
            Err(e) => Err(e),
        }
    }

    /// Record several demonstrations, all or nothing: every one is validated first (an invalid one gives
    /// [`SessionError::Demo`] with its index and nothing is recorded), then the new ones are written in one
    /// atomic write. Linear in the size of the batch and of `demos.jsonl`. Repeated ids (already recorded, or
    /// earlier in the batch) are reported as duplicates and recorded once.
    pub fn observe_all(&self, items: Vec<(Trajectory, Option<String>)>, source: Source) -> Result<Vec<Observed>> {
        // Validation needs only the (immutable) environment set: done before taking the lock.
        let mut cache = HashMap::new();
        let mut checked = Vec::with_capacity(items.len());
        for (index, (t, id)) in items.into_iter().enumerate() {
            let demo_err = |message: String| SessionError::Demo { index, message };
            if t.steps.is_empty() {
                return Err(demo_err("steps: a demonstration needs at least one step".into()));
            }
            self.check_with(&t, &mut cache).map_err(demo_err)?;
            let id = id.unwrap_or_else(|| content_id(&t));
            if id.is_empty() || id.len() > 128 || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
            {
                return Err(demo_err("id: 1-128 characters from [A-Za-z0-9_-]".into()));
            }
            checked.push((t, id));
        }
        let _lock = self.lock()?;
        let mut demos = self.demos_with(&mut cache)?;
        let history = self.history()?;
        // The latest proposal made in each environment (a walk may arrive in an older maze after a new
        // proposal); else the current round.
        let mut round_of: HashMap<&EnvId, usize> = HashMap::new();
        for h in &history {
            round_of.insert(&h.proposal.env, h.proposal.round);
        }
        let mut index_of: HashMap<String, usize> = demos.iter().enumerate().map(|(i, d)| (d.id.clone(), i)).collect();
        let n_before = demos.len();
        let mut out = Vec::with_capacity(checked.len());
        for (t, id) in checked {
            if let Some(&i) = index_of.get(&id) {
                out.push(Observed { record: demos[i].clone(), duplicate: true });
                continue;
            }
            let round = round_of.get(&t.env).copied().unwrap_or(history.len());
            let record = DemoRecord { id: id.clone(), round, source, trajectory: t };
            index_of.insert(id, demos.len());
            demos.push(record.clone());
            out.push(Observed { record, duplicate: false });
        }
        if demos.len() > n_before {
            let mut text = String::new();
            for d in &demos {
                text.push_str(&serde_json::to_string(d).expect("records serialise"));
                text.push('\n');
            }
            write_readable(&file(&self.dir, DEMOS_FILE), &text)?;
        }
        Ok(out)
    }

    /// A demonstration by the simulated Boltzmann expert in the current proposal (or the base environment).
    pub fn simulate(&self) -> Result<Trajectory> {
        let reward =
            self.simulated_reward().ok_or_else(|| invalid("this session has no reward to simulate an expert with"))?;
        let env = match self.proposal()? {
            Some(p) => p.env,
            None => self.base_id(),
        };
        let t = self.resolve(&env)?;
        let n = self.demos()?.len() as u64;
        let mut rng = seed::rng(self.config.seed, 50_000 + n);
        let e = BoltzmannExpert { beta: self.config.expert.beta, horizon: self.config.expert.horizon };
        Ok(e.demonstrate(&env, &t, &reward, self.gamma(), &self.initial(), 1, &mut rng).remove(0))
    }

    /// The base environment's id.
    pub fn base_id(&self) -> EnvId {
        match &self.world {
            World::Maze { .. } => EnvId("base".into()),
            World::Files { set, .. } => set.base_id(),
        }
    }

    /// Inference on every demonstration, then design (see the module docs). Idempotent.
    ///
    /// The session lock is held only while reading the snapshot it starts from and while writing the result,
    /// so demonstrations can be recorded meanwhile. If any were (or another process wrote a proposal for other
    /// demonstrations), nothing is written and the result is [`SessionError::Superseded`]: a stale proposal
    /// never overwrites newer state.
    pub fn propose(&self, progress: &dyn Progress) -> Result<Proposal> {
        let (demos, history) = {
            let _lock = self.lock()?;
            let demos = self.demos()?;
            if let Some(p) = self.proposal()? {
                if p.n_demos == demos.len() {
                    return Ok(p);
                }
            }
            let history = self.history()?;
            // Interrupted between writing the history and the proposal: the history's newest proposal stands.
            if let Some(h) = history.last().filter(|h| h.proposal.n_demos == demos.len()) {
                write_json_atomic(&file(&self.dir, PROPOSAL_FILE), &h.proposal)?;
                return Ok(h.proposal.clone());
            }
            (demos, history)
        };
        let n = demos.len();
        let (proposal_env, regret, summary) = self.design_with_engine(&demos, &history, progress)?;
        let round = history.len() + 1;
        // Superseded meanwhile? Then nothing is written (checked again under the lock below).
        if !self.same_demos(&demos)? {
            return Err(SessionError::Superseded);
        }
        let maze = self.maze_of(&proposal_env)?;
        let proposal = Proposal {
            round,
            env: proposal_env,
            regret,
            n_demos: n,
            maze: maze.as_ref().map(|m| m.to_text().lines().map(str::to_string).collect()),
        };
        let _lock = self.lock()?;
        // The revision check: the demonstrations and the history must be those we started from.
        if !self.same_demos(&demos)? {
            return Err(SessionError::Superseded);
        }
        if self.history()?.len() != history.len() {
            // Another process proposed for these same demonstrations meanwhile (the result is deterministic).
            return match self.proposal()? {
                Some(p) if p.n_demos == n => Ok(p),
                _ => Err(SessionError::Superseded),
            };
        }
        // Figures first, then the posterior, history and proposal: an interruption anywhere leaves a state that
        // the next `propose` recomputes identically.
        if let (Some(m), Some(base)) = (&maze, self.maze()) {
            edirl_plot::maze_png(
                &file(&self.dir, "proposal.png"),
                m,
                &[],
                Some(&format!("round {round}: proposed maze")),
            )
            .map_err(|e| invalid(e.to_string()))?;
            if let Some(s) = &summary {
                write_posterior_figures(&self.dir, base, s).map_err(|e| invalid(e.to_string()))?;
            }
        }
        match &summary {
            Some(s) => write_json_atomic(&file(&self.dir, POSTERIOR_FILE), s)?,
            None => {
                let _ = std::fs::remove_file(file(&self.dir, POSTERIOR_FILE));
            }
        }
        let mut hist_text = String::new();
        for h in history
            .iter()
            .chain(std::iter::once(&HistoryEntry { proposal: proposal.clone(), posterior: summary.clone() }))
        {
            hist_text.push_str(&serde_json::to_string(h).expect("history serialises"));
            hist_text.push('\n');
        }
        write_readable(&file(&self.dir, HISTORY_FILE), &hist_text)?;
        write_json_atomic(&file(&self.dir, PROPOSAL_FILE), &proposal)?;
        Ok(proposal)
    }

    /// Inference and design for the next proposal on the [`Engine`] that `edirl run` uses: the history's
    /// proposals are its rounds, the demonstrations observed while a proposal was the newest are that round's
    /// (in arrival order, whichever maze a walk was in), those before the first proposal its prelude. Round `k`'s
    /// update and design use the engine's streams, so a session fed the demonstrations of an `edirl run` round by
    /// round proposes what that run chose. Returns the environment, its regret and the posterior designed with.
    fn design_with_engine(
        &self,
        demos: &[DemoRecord],
        history: &[HistoryEntry],
        progress: &dyn Progress,
    ) -> Result<(EnvId, f64, Option<PosteriorSummary>)> {
        let hist_file = file(&self.dir, HISTORY_FILE);
        let hist_err =
            |i: usize, m: String| SessionError::File(FileError::new(&hist_file, format!("line {}: {m}", i + 1)));
        // Where each proposal's round starts in the demonstrations.
        let cuts: Vec<usize> = history.iter().map(|h| h.proposal.n_demos).collect();
        for (i, w) in cuts.windows(2).enumerate() {
            if w[1] <= w[0] {
                return Err(hist_err(i + 1, format!("proposal.n_demos: {} does not follow {}", w[1], w[0])));
            }
        }
        if let Some((i, &c)) = cuts.iter().enumerate().find(|(_, &c)| c > demos.len()) {
            return Err(hist_err(i, format!("proposal.n_demos: {c} but {} demonstrations are recorded", demos.len())));
        }
        let trajs: Vec<Trajectory> = demos.iter().map(|d| d.trajectory.clone()).collect();
        let cache: TransitionCache = Rc::default();
        for id in trajs.iter().map(|t| &t.env).chain(history.iter().map(|h| &h.proposal.env)) {
            if !cache.borrow().contains_key(id) {
                let t = self.resolve(id)?;
                cache.borrow_mut().insert(id.clone(), t);
            }
        }
        let mut records: Vec<RoundRecord> = Vec::new();
        for (k, h) in history.iter().enumerate().take(history.len().saturating_sub(1)) {
            let posterior = history[k + 1].posterior.clone().ok_or_else(|| {
                hist_err(k + 1, "posterior: missing, but demonstrations came before this proposal".into())
            })?;
            records.push(RoundRecord {
                round: k + 1,
                env: h.proposal.env.clone(),
                chosen_regret: Some(h.proposal.regret),
                demonstrations: trajs[cuts[k]..cuts[k + 1]].to_vec(),
                posterior,
                design_seconds: 0.0,
                inference_seconds: 0.0,
            });
        }
        let open = history.last().map(|h| {
            let p = EngineProposal {
                round: history.len(),
                env: h.proposal.env.clone(),
                regret: Some(h.proposal.regret),
                n: 1,
                based_on: h.proposal.n_demos,
                design_seconds: 0.0,
            };
            (p, trajs[h.proposal.n_demos..].to_vec())
        });
        let prelude = trajs[..cuts.first().copied().unwrap_or(trajs.len())].to_vec();

        let (ns, na, gamma, initial) = (self.n_states(), self.n_actions(), self.gamma(), self.initial());
        let learner = BirlLearner {
            n_states: ns,
            n_actions: na,
            gamma,
            birl: &self.config.birl,
            prior_samples: self.config.design_samples,
            warm_start: false,
            cache: cache.clone(),
            progress,
        };
        let mut maze_chooser;
        let mut set_chooser;
        // A session asks for one demonstration per round, of the expert model's horizon.
        let info = self.config.info.resolved(1, self.config.expert.horizon);
        let chooser: &mut dyn EnvironmentChooser = match &self.world {
            World::Maze { base, slip, gamma, .. } => {
                let cfg = MazeConfig {
                    slip: *slip,
                    gamma: *gamma,
                    design: self.config.design,
                    candidates: self.config.candidates,
                    design_samples: self.config.design_samples,
                    polish: self.config.evi.polish,
                    birl_beta: self.config.birl.beta,
                    trajectories_per_round: 1,
                    horizon: self.config.expert.horizon,
                    info,
                    ..Default::default()
                };
                maze_chooser = MazeChooser::new(base.clone(), self.config.method, cfg);
                maze_chooser.evi = self.config.evi;
                &mut maze_chooser
            }
            World::Files { set, .. } => {
                let info = edirl_design::InfoCriterion { opts: info, beta: self.config.birl.beta };
                set_chooser =
                    SetChooser { set, method: self.config.method, evi: self.config.evi, candidate_subset: None, info };
                &mut set_chooser
            }
        };
        let designer = ChooserDesigner {
            chooser,
            design_samples: self.config.design_samples,
            gamma,
            initial: &initial,
            regret: self.config.evi.regret,
            cache,
        };
        let schedule = Schedule { rounds: usize::MAX, per_round: 1, first_round: None };
        let mut engine = Engine::new(learner, designer, schedule, self.config.seed);
        let engine_err = |e: EngineError| match e {
            EngineError::Design(m) => invalid(m),
            e => invalid(e.to_string()),
        };
        engine.restore(prelude, records, open).map_err(engine_err)?;
        // Inference first (closing the open round, or on the prelude); superseded already? Then skip design,
        // which can take as long as inference.
        if engine.pending().is_some() {
            engine.close_round().map_err(engine_err)?;
        } else {
            engine.belief().map_err(engine_err)?;
        }
        if !self.same_demos(demos)? {
            return Err(SessionError::Superseded);
        }
        let p = engine.propose().map_err(engine_err)?.clone();
        let regret = p.regret.ok_or_else(|| invalid("design: no regret computed"))?;
        Ok((p.env, regret, engine.summary().cloned()))
    }

    /// Whether `demos.jsonl` still holds exactly `demos` (by id, in order; records are only ever appended, so
    /// equal ids mean equal content). The caller holds the lock, or takes a peek that is re-checked under it.
    fn same_demos(&self, demos: &[DemoRecord]) -> Result<bool> {
        let now = self.demos()?;
        Ok(now.len() == demos.len() && now.iter().zip(demos).all(|(a, b)| a.id == b.id))
    }

    /// Rounds so far and the current posterior summary.
    pub fn status(&self) -> Result<Status> {
        Ok(self.snapshot()?.status())
    }

    /// Every session file, read together under the lock (a consistent view while other processes write).
    pub fn snapshot(&self) -> Result<Snapshot> {
        let _lock = self.lock()?;
        Ok(Snapshot {
            demos: self.demos()?,
            history: self.history()?,
            proposal: self.proposal()?,
            posterior: self.posterior()?,
        })
    }

    /// The scaled posterior mean as drawn in the heatmaps (mazes; NaN on walls).
    pub fn scaled(&self, mean: &[f64]) -> Option<Vec<f64>> {
        self.maze().map(|m| {
            let mask: Vec<bool> = m.cells.iter().map(|c| *c != Cell::Wall).collect();
            edirl_plot::scale_min_max_rounded(mean, &mask)
        })
    }
}

/// `posterior-mean.png` (scaled as in the paper) and `posterior-sd.png`.
pub fn write_posterior_figures(
    dir: &Path,
    base: &MazeLayout,
    s: &PosteriorSummary,
) -> std::result::Result<(), edirl_plot::PlotError> {
    edirl_plot::heatmap_png(
        &file(dir, "posterior-mean.png"),
        base,
        &s.mean,
        Some("posterior mean (scaled)"),
        edirl_plot::HeatScale::MinMaxRounded,
    )?;
    let hi = s.sd.iter().cloned().fold(0.0, f64::max).max(1e-9);
    edirl_plot::heatmap_png(
        &file(dir, "posterior-sd.png"),
        base,
        &s.sd,
        Some("posterior sd"),
        edirl_plot::HeatScale::Raw { lo: 0.0, hi },
    )
}

/// Read the settings of a new session: defaults, overridden by a JSON file if given.
pub fn read_settings(path: Option<&Path>) -> Result<SessionSettings> {
    Ok(match path {
        Some(p) => read_json_capped(p)?,
        None => SessionSettings::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SessionSettings {
        let mut s = SessionSettings::default();
        s.birl.burn_in = 300;
        s.birl.steps = 300;
        s.birl.thin = 1;
        s.design_samples = 30;
        s.candidates = 5;
        s
    }

    #[test]
    fn maze_session_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("s");
        let s = Session::create_maze(&d, &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
        assert!(Session::create_maze(&d, &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).is_err(), "exists");
        let p1 = s.propose(&()).unwrap();
        assert_eq!(p1.round, 1);
        assert_eq!(s.propose(&()).unwrap(), p1, "idempotent without new demonstrations");
        let t = s.simulate().unwrap();
        assert_eq!(t.env, p1.env);
        let o = s.observe(t.clone(), None, Source::Simulated).unwrap();
        assert!(!o.duplicate);
        assert_eq!(o.record.round, 1);
        assert!(s.observe(t.clone(), None, Source::Simulated).unwrap().duplicate, "same content, same id");
        assert_eq!(s.demos().unwrap().len(), 1);
        assert!(s.status().unwrap().stale);
        let p2 = s.propose(&()).unwrap();
        assert_eq!(p2.round, 2);
        assert_eq!(p2.n_demos, 1);
        assert!(d.join("posterior-mean.png").exists() && d.join("proposal.png").exists());
        let st = s.status().unwrap();
        assert_eq!((st.rounds, st.n_demos, st.stale), (2, 1, false));
        // A walk in the round-1 maze that arrives after round 2 was proposed is filed under round 1.
        if p2.env != p1.env {
            let mut late = t.clone();
            late.steps.truncate(1);
            late.end = Some(s.resolve(&p1.env).unwrap().row(late.steps[0].0, late.steps[0].1).entries()[0].0);
            assert_eq!(s.observe(late, None, Source::Human).unwrap().record.round, 1);
        }
        // Reopening gives the same state.
        let again = Session::open(&d).unwrap();
        assert_eq!(again.proposal().unwrap(), Some(p2));
    }

    /// `method` chooses the designer: information gain and the fixed base work on mazes and on files, each
    /// proposal is reproducible (reopening and proposing again gives it back), and `fixed` always proposes the
    /// base; an unknown method is refused with the field.
    #[test]
    fn sessions_design_by_the_configured_method() {
        let dir = tempfile::tempdir().unwrap();
        for (k, method) in [Chooser::Info, Chooser::Fixed, Chooser::Dr].into_iter().enumerate() {
            let mut st = small();
            st.method = method;
            st.info.samples = 8;
            st.info.candidates = 4;
            let d = dir.path().join(format!("m{k}"));
            let s = Session::create_maze(&d, &MazeLayout::original(), 1.0, -1.0, 0.0, st, 3).unwrap();
            let p1 = s.propose(&()).unwrap();
            let t = s.simulate().unwrap();
            s.observe(t, None, Source::Simulated).unwrap();
            let p2 = s.propose(&()).unwrap();
            assert_eq!(p2.round, 2, "{method:?}");
            if method == Chooser::Fixed {
                assert_eq!((p1.env.0.as_str(), p2.env.0.as_str()), ("base", "base"));
            }
            assert!(p2.regret.is_finite() && p2.regret >= -1e-9, "{method:?}: the designer records the regret");
            let again = Session::open(&d).unwrap();
            assert_eq!(again.config.method, method);
            assert_eq!(again.proposal().unwrap(), Some(p2), "{method:?}");
        }
        let d = dir.path().join("bad");
        Session::create_maze(&d, &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
        let p = d.join(SESSION_FILE);
        let mut cfg: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        cfg["method"] = "greedy".into();
        std::fs::write(&p, cfg.to_string()).unwrap();
        let e = Session::open(&d).err().unwrap().to_string();
        assert!(e.contains("session.json") && e.contains("method"), "{e}");
        let mut bad = small();
        bad.info.samples = 0;
        let e = Session::create_maze(&dir.path().join("b2"), &MazeLayout::original(), 1.0, -1.0, 0.0, bad, 3)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("info.samples"), "{e}");
    }

    /// A person's rationality is unknown: with `birl.infer_beta` a session infers it with the reward, and the
    /// history records its posterior; a start outside the prior's interval is refused with the field.
    #[test]
    fn a_session_can_infer_the_person_s_inverse_temperature() {
        let dir = tempfile::tempdir().unwrap();
        let mut settings = small();
        settings.birl.infer_beta = Some(edirl_birl::BetaInference { lo: 1.0, hi: 100.0, step: 5.0, move_prob: 0.2 });
        let s =
            Session::create_maze(&dir.path().join("s"), &MazeLayout::original(), 1.0, -1.0, 0.0, settings, 3).unwrap();
        s.propose(&()).unwrap();
        let t = s.simulate().unwrap();
        s.observe(t, None, Source::Simulated).unwrap();
        s.propose(&()).unwrap();
        let last = s.history().unwrap().pop().unwrap();
        let b = last.posterior.expect("a posterior after demonstrations").beta_mean.expect("beta inferred");
        assert!((1.0..=100.0).contains(&b), "{b}");
        let mut bad = small();
        bad.birl.beta = 200.0;
        bad.birl.infer_beta = Some(edirl_birl::BetaInference { lo: 1.0, hi: 100.0, step: 5.0, move_prob: 0.2 });
        let e = Session::create_maze(&dir.path().join("t"), &MazeLayout::original(), 1.0, -1.0, 0.0, bad, 3)
            .err()
            .expect("beta outside the prior's interval")
            .to_string();
        assert!(e.contains("infer_beta"), "{e}");
    }

    /// A session is Algorithm 1 on the same engine as `edirl run`: fed an `edirl run`'s demonstrations round by
    /// round, it proposes exactly what that run chose (environments and regrets), with the same settings and seed.
    #[test]
    fn a_session_fed_a_runs_demonstrations_proposes_what_the_run_chose() {
        use edirl_design::{run_loop_with, LoopConfig, SimulatedExpert};
        let settings = small();
        let maze = MazeLayout::original();
        let seed = 11;
        let lcfg = LoopConfig {
            rounds: 3,
            trajectories_per_round: 2,
            first_round_trajectories: None,
            birl: settings.birl.clone(),
            design_samples: settings.design_samples,
            candidate_subset: None,
            evi: settings.evi,
            warm_start: false,
            info: Default::default(),
        };
        let mcfg = MazeConfig {
            design: settings.design,
            candidates: settings.candidates,
            design_samples: settings.design_samples,
            polish: settings.evi.polish,
            ..Default::default()
        };
        let mut chooser = MazeChooser::new(maze.clone(), Chooser::Ed, mcfg.clone());
        chooser.evi = settings.evi;
        let initial = edirl_mdp::point_mass(maze.n_states(), maze.start_state());
        let mut expert = SimulatedExpert {
            expert: BoltzmannExpert { beta: 30.0, horizon: 18 },
            reward: maze.reward(1.0, -1.0),
            gamma: mcfg.gamma,
            initial: initial.clone(),
            seed: 5,
        };
        let run = run_loop_with(
            &mut chooser,
            maze.n_states(),
            edirl_envs::maze::N_ACTIONS,
            mcfg.gamma,
            &initial,
            &lcfg,
            &mut expert,
            seed,
            &[],
            &(),
            &mut |_, _| Ok(()),
        )
        .unwrap();

        let dir = tempfile::tempdir().unwrap();
        let s = Session::create_maze(dir.path(), &maze, 1.0, -1.0, 0.0, settings, seed).unwrap();
        for rec in &run.rounds {
            let p = s.propose(&()).unwrap();
            assert_eq!((p.round, &p.env), (rec.round, &rec.env), "round {}", rec.round);
            assert_eq!(Some(p.regret), rec.chosen_regret, "round {}", rec.round);
            // Explicit ids: two identical walks are two demonstrations, as in the run.
            let items =
                rec.demonstrations.iter().enumerate().map(|(i, t)| (t.clone(), Some(format!("r{}-{i}", rec.round))));
            s.observe_all(items.collect(), Source::Simulated).unwrap();
        }
        s.propose(&()).unwrap();
        assert_eq!(s.posterior().unwrap().unwrap(), run.rounds.last().unwrap().posterior);
    }

    /// Every setting is checked when a session is opened (`expert.beta <= 0` used to be accepted).
    #[test]
    fn bad_settings_are_refused_with_the_field() {
        use serde_json::Value;
        for (edit, field) in [
            (Box::new(|c: &mut Value| c["expert"]["beta"] = 0.0.into()) as Box<dyn Fn(&mut Value)>, "expert.beta"),
            (Box::new(|c: &mut Value| c["expert"]["beta"] = (-3.0).into()), "expert.beta"),
            (Box::new(|c: &mut Value| c["expert"]["horizon"] = 0.into()), "expert.horizon"),
            (Box::new(|c: &mut Value| c["candidates"] = 0.into()), "candidates"),
            (Box::new(|c: &mut Value| c["evi"]["regret"]["vi_tol"] = 0.0.into()), "evi.regret.vi_tol"),
        ] {
            let dir = tempfile::tempdir().unwrap();
            Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
            let p = dir.path().join(SESSION_FILE);
            let mut cfg: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
            edit(&mut cfg);
            std::fs::write(&p, cfg.to_string()).unwrap();
            let e = Session::open(dir.path()).err().unwrap().to_string();
            assert!(e.contains("session.json") && e.contains(field), "{field}: {e}");
        }
    }

    #[test]
    fn impossible_and_malformed_demonstrations_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let s = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
        let start = MazeLayout::original().start_state();
        // Moving east from the start leads to start + 1, not start + 2.
        let jump = Trajectory { env: EnvId("base".into()), steps: vec![(start, 2)], end: Some(start + 2) };
        let e = s.observe(jump, None, Source::Human).unwrap_err().to_string();
        assert!(e.contains("cannot lead to state"), "{e}");
        let unknown = Trajectory { env: EnvId("nowhere".into()), steps: vec![(start, 0)], end: Some(start) };
        assert!(s.observe(unknown, None, Source::Human).unwrap_err().to_string().contains("env"));
        let bad_id = Trajectory { env: EnvId("base".into()), steps: vec![(start, 0)], end: Some(start) };
        assert!(s.observe(bad_id, Some("../x".into()), Source::Human).is_err());
        // A hand-edited demos file names the file and line.
        std::fs::write(dir.path().join(DEMOS_FILE), "{\"id\": 1}\n").unwrap();
        let e = s.demos().unwrap_err().to_string();
        assert!(e.contains("demos.jsonl: line 1"), "{e}");
        std::fs::write(dir.path().join(SESSION_FILE), "{}").unwrap();
        let e = Session::open(dir.path()).err().unwrap().to_string();
        assert!(e.contains("session.json"), "{e}");
    }

    fn stay(env: &str, start: usize, n: usize) -> Trajectory {
        Trajectory { env: EnvId(env.into()), steps: vec![(start, 0); n], end: Some(start) }
    }

    #[test]
    fn observe_all_is_all_or_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let s = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
        let start = MazeLayout::original().start_state();
        let good = vec![(stay("base", start, 1), None), (stay("base", start, 2), None)];
        let mut batch = good.clone();
        batch.push((stay("base", start + 1, 1), None)); // not at the start state
        batch.push((stay("base", start, 3), None));
        match s.observe_all(batch, Source::File) {
            Err(SessionError::Demo { index: 2, message }) => assert!(message.contains("start state"), "{message}"),
            other => panic!("expected demonstration 3 to be refused, got {other:?}"),
        }
        assert!(s.demos().unwrap().is_empty(), "nothing is recorded when one demonstration is bad");
        // Good ones, with a repeat inside the batch and one already recorded: each recorded once.
        s.observe(stay("base", start, 1), None, Source::Human).unwrap();
        let mut batch = good;
        batch.push((stay("base", start, 2), None));
        let out = s.observe_all(batch, Source::File).unwrap();
        assert_eq!(out.iter().map(|o| o.duplicate).collect::<Vec<_>>(), [true, false, true]);
        assert_eq!(s.demos().unwrap().len(), 2);
    }

    #[test]
    fn demonstrations_start_at_the_start_state() {
        let dir = tempfile::tempdir().unwrap();
        let s = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
        let start = MazeLayout::original().start_state();
        // A possible walk (east from the start's neighbour), but not from the start.
        let t = Trajectory { env: EnvId("base".into()), steps: vec![(start + 1, 2)], end: Some(start + 2) };
        let e = s.observe(t, None, Source::Human).unwrap_err().to_string();
        assert!(e.contains(&format!("starts in state {}, not at the maze's start state {start}", start + 1)), "{e}");
        // A hand-edited demos file with such a line is refused on reading, naming the line.
        let rec = DemoRecord { id: "x".into(), round: 0, source: Source::File, trajectory: stay("base", start + 1, 1) };
        std::fs::write(dir.path().join(DEMOS_FILE), format!("\n{}\n", serde_json::to_string(&rec).unwrap())).unwrap();
        let e = s.demos().unwrap_err().to_string();
        assert!(e.contains("demos.jsonl: line 2: steps[0]"), "{e}");
    }

    #[test]
    fn reads_are_capped() {
        let dir = tempfile::tempdir().unwrap();
        // A sparse file just over the limit is refused by its size, without reading it.
        let big = dir.path().join("big.jsonl");
        std::fs::File::create(&big).unwrap().set_len(MAX_FILE_BYTES + 1).unwrap();
        let e = read_capped(&big).unwrap_err().to_string();
        assert!(e.contains("big.jsonl: larger than the 256 MiB limit"), "{e}");
        // An endless device is cut off at the limit (a small one here).
        #[cfg(unix)]
        {
            let e = read_capped_with(Path::new("/dev/zero"), 1 << 20).unwrap_err().to_string();
            assert!(e.contains("/dev/zero: larger than the 1 MiB limit"), "{e}");
        }
        std::fs::write(&big, "fits").unwrap();
        assert_eq!(read_capped_with(&big, 4).unwrap(), "fits");
        assert!(read_capped_with(&big, 3).is_err());
    }

    /// Progress that blocks the first caller until released: holds `propose` in the middle of inference.
    struct Gate {
        started: std::sync::Mutex<Option<std::sync::mpsc::Sender<()>>>,
        go: std::sync::Mutex<std::sync::mpsc::Receiver<()>>,
    }

    impl Progress for Gate {
        fn inc(&self, _n: u64) {
            let first = self.started.lock().unwrap().take();
            if let Some(tx) = first {
                let _ = tx.send(());
                let _ = self.go.lock().unwrap().recv();
            }
        }
    }

    #[test]
    fn demonstrations_are_recorded_during_inference_and_never_overwritten() {
        use std::sync::mpsc::channel;
        let dir = tempfile::tempdir().unwrap();
        let s = Session::create_maze(dir.path(), &MazeLayout::original(), 1.0, -1.0, 0.0, small(), 3).unwrap();
        let start = MazeLayout::original().start_state();
        let p1 = s.propose(&()).unwrap();
        s.observe(s.simulate().unwrap(), None, Source::Simulated).unwrap();
        let (started_tx, started_rx) = channel();
        let (go_tx, go_rx) = channel();
        let gate = Gate { started: std::sync::Mutex::new(Some(started_tx)), go: std::sync::Mutex::new(go_rx) };
        std::thread::scope(|scope| {
            let job = scope.spawn(|| s.propose(&gate));
            started_rx.recv().expect("inference started");
            // Inference is now paused in the middle: a demonstration must be recorded without waiting for it.
            let (done_tx, done_rx) = channel();
            let s = &s;
            let walk = stay(&p1.env.0, start, 2);
            scope.spawn(move || done_tx.send(s.observe(walk, None, Source::Human)));
            // Generous: this only catches an observe that waits for the paused job (which would be forever).
            let observed = done_rx.recv_timeout(std::time::Duration::from_secs(60));
            go_tx.send(()).unwrap();
            let observed = observed.expect("observe waited for the running inference (the lock is held through it)");
            assert!(!observed.unwrap().duplicate);
            match job.join().unwrap() {
                Err(SessionError::Superseded) => {}
                other => panic!("a job that started before the new demonstration wrote {other:?}"),
            }
        });
        // The stale result was not written; the demonstrations are both there and the next propose uses them.
        assert_eq!(s.proposal().unwrap(), Some(p1));
        let st = s.status().unwrap();
        assert_eq!((st.rounds, st.n_demos, st.stale), (1, 2, true));
        let p2 = s.propose(&()).unwrap();
        assert_eq!((p2.round, p2.n_demos), (2, 2));
    }

    #[test]
    fn files_session() {
        let dir = tempfile::tempdir().unwrap();
        // Hub with two goals; the set offers "a-only" and "b-only".
        let rows = |to1: usize, to2: usize| -> Vec<Vec<(usize, f64)>> {
            let mut r = vec![vec![(0, 1.0)], vec![(to1, 1.0)], vec![(to2, 1.0)]];
            for s in 1..4 {
                r.extend([vec![(s, 1.0)], vec![(s, 1.0)], vec![(s, 1.0)]]);
            }
            r
        };
        let a = Transitions::sparse(4, 3, rows(1, 3)).unwrap();
        let b = Transitions::sparse(4, 3, rows(3, 2)).unwrap();
        let mdp = Mdp::new(a.clone(), vec![0.0, 1.0, 1.0, 0.0], 0.9, edirl_mdp::point_mass(4, 0)).unwrap();
        let set = EnvironmentSet::Candidates(
            edirl_envset::CandidateSet::new(
                vec![
                    edirl_envset::Candidate { id: EnvId("a-only".into()), transitions: Arc::new(a) },
                    edirl_envset::Candidate { id: EnvId("b-only".into()), transitions: Arc::new(b) },
                ],
                0,
            )
            .unwrap(),
        );
        let mut st = small();
        st.expert.horizon = 3;
        let s = Session::create_files(&dir.path().join("f"), &mdp, &set, st, 1).unwrap();
        s.propose(&()).unwrap();
        let t = s.simulate().unwrap();
        s.observe(t, None, Source::Simulated).unwrap();
        // The MDP starts in state 0 only.
        let e = s.observe(stay("a-only", 1, 1), None, Source::Human).unwrap_err().to_string();
        assert!(e.contains("starts in state 1, which has initial probability 0 in mdp.json"), "{e}");
        let p = s.propose(&()).unwrap();
        assert_eq!(p.round, 2);
        assert!(p.maze.is_none());
        // The information-gain designer on the candidate set: it needs the horizon, which the session fills in.
        let mut st = small();
        st.expert.horizon = 3;
        st.method = Chooser::Info;
        st.info.samples = 8;
        let s = Session::create_files(&dir.path().join("i"), &mdp, &set, st, 1).unwrap();
        s.propose(&()).unwrap();
        let t = s.simulate().unwrap();
        s.observe(t, None, Source::Simulated).unwrap();
        let p = s.propose(&()).unwrap();
        assert!(p.round == 2 && ["a-only", "b-only"].contains(&p.env.0.as_str()), "{p:?}");
    }
}
