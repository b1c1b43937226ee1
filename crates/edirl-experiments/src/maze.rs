//! The discrete maze experiment (paper Section 6.1, Figures 1, 2 and 6).
//!
//! The environment set is every maze obtained from a base layout by adding, removing or moving grey obstacles on
//! free cells (never on goals, lava or the start). Environment design searches it two ways and always scores the
//! mazes it proposes by their *exact* Bayesian regret:
//!
//! * **Structured (extended value iteration).** An obstacle in one cell changes its neighbours' transitions, so
//!   per-cell choices are not independent. We use the authors' formulation: the choice at a cell is the obstacle
//!   state of the cells next to it (which of its up to four blockable neighbours block its moves), plus, for a
//!   free cell, "this cell is an obstacle" (absorbing). Extended VI picks one choice per cell; the choices are
//!   turned back into consistent mazes three ways (cells that chose to be obstacles; cells any neighbour chose to
//!   treat as blocked; cells most of their neighbours treat as blocked), and each maze is scored exactly.
//!   Extended VI's choice is polished first ([`edirl_design::polish`], on by default; `polish` in the settings).
//! * **Candidates.** Random obstacle mazes at several densities, drawn afresh each round, with the start's four
//!   neighbours kept free ([`MazeLayout::random_start_protected`]).
//!
//! `both` (the default) scores the union. The designer never reads the goal cells or the true reward: it knows
//! the layout's geometry, which cells may hold obstacles (free cells; goal and lava squares "cannot be moved",
//! as the paper puts it, and cannot be covered) and the start, and protects only the start's neighbours. Mazes
//! in which no goal is reachable are not filtered out; the objective avoids useless mazes by itself (a maze that
//! walls the start in has regret near zero). Domain randomisation puts an obstacle on each free cell with
//! probability 0.3 and may wall the start off, as in the paper. The held-out test mazes, the metrics and the
//! simulated expert do use the goals.
//!
//! Maze ids: `base`, or `obstacles=12,13,40` (the full sorted obstacle set when it differs from the base's).

use edirl_birl::{seed, Belief, BirlConfig, BoltzmannExpert, PosteriorSummary, Progress, Trajectory};
use edirl_design::{
    extended_value_iteration, run_loop_with, score_candidates, Choice, Chooser, EnvironmentChooser, EviOptions,
    LoopConfig, PolishOptions, RoundRecord, SimulatedExpert,
};
use edirl_envs::maze::{Cell, MazeLayout, EAST, NORTH, N_ACTIONS, SOUTH, WEST};
use edirl_envset::{EnvId, StateChoice, StructuredSet};
use edirl_mdp::{point_mass, solve, value_at_init, EvalMethod, Policy, Transitions, ViOptions};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;
use std::sync::Arc;

/// How environment design searches the maze set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DesignMode {
    /// Extended value iteration over per-cell neighbour-obstacle choices.
    Evi,
    /// Random non-blocking candidate mazes.
    Candidates,
    /// Both, scored together.
    Both,
}

/// Settings of the maze experiment; the defaults follow the paper's text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MazeConfig {
    pub methods: Vec<Chooser>,
    pub rounds: usize,
    pub trajectories_per_round: usize,
    pub expert_beta: f64,
    pub horizon: usize,
    /// Inverse temperature of the BIRL likelihood.
    pub birl_beta: f64,
    /// MCMC steps per round over all chains (the paper: 100,000); half burn-in, half kept.
    pub mcmc_steps: usize,
    pub chains: usize,
    /// Posterior samples used for design (the paper: 750).
    pub design_samples: usize,
    pub goal_reward: f64,
    /// The paper's text says -1; the authors' code uses -10.
    pub lava_reward: f64,
    pub slip: f64,
    pub gamma: f64,
    pub design: DesignMode,
    /// Random candidate mazes scored per round (with `candidates` or `both`).
    pub candidates: usize,
    /// The polish step after extended VI (`evi` or `both`); [`PolishOptions::OFF`] turns it off.
    pub polish: PolishOptions,
    pub densities: Vec<f64>,
    /// Domain randomisation's obstacle probability per free cell.
    pub dr_density: f64,
    /// Held-out random solvable mazes for the loss.
    pub test_mazes: usize,
    /// A scaled posterior mean at or above this marks a goal as recovered.
    pub goal_threshold: f64,
    /// A scaled posterior mean at or below this marks lava as identified.
    pub lava_threshold: f64,
}

impl Default for MazeConfig {
    fn default() -> Self {
        MazeConfig {
            methods: vec![Chooser::Ed, Chooser::Dr, Chooser::Fixed],
            rounds: 3,
            trajectories_per_round: 2,
            expert_beta: 30.0,
            horizon: 18,
            birl_beta: 20.0,
            mcmc_steps: 100_000,
            chains: 2,
            design_samples: 750,
            goal_reward: 1.0,
            lava_reward: -1.0,
            slip: 0.0,
            gamma: 0.9,
            design: DesignMode::Both,
            candidates: 200,
            polish: PolishOptions::default(),
            densities: vec![0.1, 0.2, 0.3],
            dr_density: 0.3,
            test_mazes: 50,
            goal_threshold: 0.8,
            lava_threshold: 0.3,
        }
    }
}

impl MazeConfig {
    /// Check every field against [`edirl_design::limits`]; messages name the field and the valid range.
    pub fn validate(&self) -> Result<(), String> {
        use edirl_design::limits::*;
        let unit = |v: f64, f: &str| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("{f}: must lie in [0, 1], got {v}"))
            }
        };
        if self.methods.is_empty() {
            return Err("methods: need at least one method".into());
        }
        if let Some(i) = (1..self.methods.len()).find(|&i| self.methods[..i].contains(&self.methods[i])) {
            return Err(format!("methods[{i}]: `{}` is listed twice", self.methods[i].name()));
        }
        check_count("rounds", self.rounds, MAX_ROUNDS)?;
        check_count("trajectories_per_round", self.trajectories_per_round, MAX_TRAJECTORIES)?;
        check_beta("expert_beta", self.expert_beta)?;
        check_count("horizon", self.horizon, MAX_HORIZON)?;
        check_demo_steps(
            "rounds, trajectories_per_round, horizon",
            self.rounds,
            self.trajectories_per_round,
            self.trajectories_per_round,
            self.horizon,
        )?;
        check_beta("birl_beta", self.birl_beta)?;
        // Chains first: `4 * chains` below must not overflow.
        check_count("chains", self.chains, MAX_CHAINS)?;
        if self.mcmc_steps < 4 * self.chains || self.mcmc_steps > MAX_MCMC_STEPS {
            return Err(format!(
                "mcmc_steps: must lie in {}..={MAX_MCMC_STEPS} (4 per chain at least), got {}",
                4 * self.chains,
                self.mcmc_steps
            ));
        }
        check_count("design_samples", self.design_samples, MAX_DESIGN_SAMPLES)?;
        check_reward("goal_reward", self.goal_reward)?;
        check_reward("lava_reward", self.lava_reward)?;
        unit(self.slip, "slip")?;
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(format!("gamma: must lie in [0, 1), got {}", self.gamma));
        }
        if self.candidates > MAX_CANDIDATES {
            return Err(format!("candidates: must lie in 0..={MAX_CANDIDATES}, got {}", self.candidates));
        }
        if self.design == DesignMode::Candidates && (self.candidates == 0 || self.densities.is_empty()) {
            // Otherwise ED would only ever see the base maze.
            return Err("candidates: design `candidates` needs at least one candidate and one density".into());
        }
        if self.densities.len() > MAX_CANDIDATES {
            return Err(format!("densities: at most {MAX_CANDIDATES} values, got {}", self.densities.len()));
        }
        if let Some((i, d)) = self.densities.iter().enumerate().find(|(_, d)| !(0.0..=1.0).contains(*d)) {
            return Err(format!("densities[{i}]: must lie in [0, 1], got {d}"));
        }
        unit(self.dr_density, "dr_density")?;
        check_count("test_mazes", self.test_mazes, MAX_TEST_ENVS)?;
        unit(self.goal_threshold, "goal_threshold")?;
        unit(self.lava_threshold, "lava_threshold")?;
        if self.polish.max_passes > 0 && self.polish.max_evals == 0 {
            return Err("polish.max_evals: need at least one when polish.max_passes is positive".into());
        }
        // What the fields imply (thinning, kept samples) must pass the loop's own check too.
        self.loop_config().validate().map_err(|e| format!("mcmc_steps, chains: the implied loop settings: {e}"))
    }

    /// The loop settings these experiment settings imply.
    pub fn loop_config(&self) -> LoopConfig {
        let per_chain = self.mcmc_steps / self.chains;
        let burn_in = per_chain / 2;
        let kept = per_chain - burn_in;
        // Keep at most 2,500 states per chain: enough for the mean and the 750 design samples.
        let thin = kept.div_ceil(2_500).max(1);
        LoopConfig {
            rounds: self.rounds,
            trajectories_per_round: self.trajectories_per_round,
            first_round_trajectories: None,
            birl: BirlConfig {
                beta: self.birl_beta,
                burn_in,
                steps: kept,
                thin,
                chains: self.chains,
                ..Default::default()
            },
            design_samples: self.design_samples,
            candidate_subset: None,
            evi: self.evi_options(),
            warm_start: false,
        }
    }

    /// Extended VI's settings: the defaults with this configuration's polish step.
    pub fn evi_options(&self) -> EviOptions {
        EviOptions { polish: self.polish, ..Default::default() }
    }
}

/// The id of a maze relative to the base layout.
pub fn maze_id(base: &MazeLayout, maze: &MazeLayout) -> EnvId {
    let obs = maze.obstacles();
    if obs == base.obstacles() {
        EnvId("base".into())
    } else {
        EnvId(format!("obstacles={}", obs.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(",")))
    }
}

/// The maze of an id, checking that every obstacle sits on a cell where obstacles may go.
pub fn parse_maze_id(base: &MazeLayout, id: &EnvId) -> Result<MazeLayout, String> {
    if id.0 == "base" {
        return Ok(base.clone());
    }
    let list =
        id.0.strip_prefix("obstacles=")
            .ok_or_else(|| format!("unknown maze id `{id}` (expected `base` or `obstacles=...`)"))?;
    let allowed: BTreeSet<usize> = base.free_cells().into_iter().chain(base.obstacles()).collect();
    let mut cells = Vec::new();
    for part in list.split(',').filter(|p| !p.is_empty()) {
        let s: usize = part.parse().map_err(|_| format!("maze id `{id}`: `{part}` is not a state"))?;
        if !allowed.contains(&s) {
            return Err(format!("maze id `{id}`: state {s} cannot hold an obstacle"));
        }
        cells.push(s);
    }
    let cleared = base.without_obstacles(&base.obstacles());
    Ok(cleared.with_obstacles(&cells))
}

/// Cells whose obstacle state design may change: free non-start cells and existing obstacles.
fn blockable(base: &MazeLayout) -> BTreeSet<usize> {
    base.free_cells().into_iter().chain(base.obstacles()).collect()
}

/// The neighbour of `s` in direction `d`, if on the grid.
fn neighbour(m: &MazeLayout, s: usize, d: usize) -> Option<usize> {
    let (x, y) = m.coords(s);
    let mv = edirl_envs::maze::ACTIONS[d];
    let (nx, ny) = (x as i64 + mv.dx as i64, y as i64 + mv.dy as i64);
    (nx >= 0 && ny >= 0 && nx < m.width as i64 && ny < m.height as i64).then(|| ny as usize * m.width + nx as usize)
}

const DIRS: [usize; 4] = [NORTH, EAST, SOUTH, WEST];

/// One state's rows when the neighbours in `blocked` block (and walls always do), with slip.
fn rows_with_blocked(m: &MazeLayout, s: usize, blocked: &BTreeSet<usize>, slip: f64) -> Vec<Vec<(usize, f64)>> {
    let dest = |d: usize| -> usize {
        if d == edirl_envs::maze::STAY {
            return s;
        }
        match neighbour(m, s, d) {
            Some(n) if !m.cells[n].blocks() && !blocked.contains(&n) => n,
            _ => s,
        }
    };
    (0..N_ACTIONS)
        .map(|a| {
            let mut row = vec![(dest(a), 1.0 - slip)];
            if slip > 0.0 {
                for d in DIRS {
                    row.push((dest(d), slip / 4.0));
                }
            }
            row.retain(|e| e.1 > 0.0);
            row
        })
        .collect()
}

/// The structured relaxation of the maze set (see the module docs), with, for every state and choice, the
/// neighbours it blocks (`None` for "this cell is an obstacle").
pub struct MazeStructure {
    pub set: StructuredSet,
    pub meaning: Vec<Vec<Option<Vec<usize>>>>,
}

/// Build the structured relaxation of the maze set around `base` (obstacles cleared: choices re-add them).
pub fn maze_structure(base: &MazeLayout, slip: f64) -> MazeStructure {
    let free = base.without_obstacles(&base.obstacles());
    let can_block = blockable(base);
    let ns = free.n_states();
    let mut choices = Vec::with_capacity(ns);
    let mut meaning = Vec::with_capacity(ns);
    for s in 0..ns {
        if free.cells[s].blocks() {
            choices.push(vec![StateChoice { label: Some("wall".into()), rows: vec![vec![(s, 1.0)]; N_ACTIONS] }]);
            meaning.push(vec![None]);
            continue;
        }
        let nbrs: Vec<usize> =
            DIRS.iter().filter_map(|&d| neighbour(&free, s, d)).filter(|n| can_block.contains(n)).collect();
        let mut cs = Vec::new();
        let mut ms = Vec::new();
        for mask in 0u32..(1 << nbrs.len()) {
            let blocked: BTreeSet<usize> =
                nbrs.iter().enumerate().filter(|(i, _)| mask & (1 << i) != 0).map(|(_, &n)| n).collect();
            cs.push(StateChoice { label: None, rows: rows_with_blocked(&free, s, &blocked, slip) });
            ms.push(Some(blocked.into_iter().collect()));
        }
        if can_block.contains(&s) {
            cs.push(StateChoice { label: Some("obstacle".into()), rows: vec![vec![(s, 1.0)]; N_ACTIONS] });
            ms.push(None);
        }
        choices.push(cs);
        meaning.push(ms);
    }
    let set = StructuredSet::new(ns, N_ACTIONS, choices).expect("maze rows are valid distributions");
    MazeStructure { set, meaning }
}

impl MazeStructure {
    /// Consistent mazes read off a choice vector: obstacles where cells chose to be obstacles; where any
    /// neighbour treats a cell as blocked; where most of its neighbours do.
    pub fn to_mazes(&self, base: &MazeLayout, choice: &[usize]) -> Vec<MazeLayout> {
        let free = base.without_obstacles(&base.obstacles());
        let can_block = blockable(base);
        let mut own = BTreeSet::new();
        let mut votes_for = vec![0usize; free.n_states()];
        let mut votes_against = vec![0usize; free.n_states()];
        for (s, &c) in choice.iter().enumerate() {
            match &self.meaning[s][c] {
                None if can_block.contains(&s) => {
                    own.insert(s);
                }
                None => {}
                Some(blocked) => {
                    for d in DIRS {
                        if let Some(n) = neighbour(&free, s, d).filter(|n| can_block.contains(n)) {
                            if blocked.contains(&n) {
                                votes_for[n] += 1;
                            } else {
                                votes_against[n] += 1;
                            }
                        }
                    }
                }
            }
        }
        let any: BTreeSet<usize> =
            own.iter().copied().chain((0..votes_for.len()).filter(|&n| votes_for[n] > 0)).collect();
        let most: BTreeSet<usize> =
            own.iter().copied().chain((0..votes_for.len()).filter(|&n| votes_for[n] > votes_against[n])).collect();
        let mut out: Vec<MazeLayout> = Vec::new();
        for cells in [own, any, most] {
            let v: Vec<usize> = cells.into_iter().collect();
            let m = free.with_obstacles(&v);
            if !out.contains(&m) {
                out.push(m);
            }
        }
        out
    }
}

/// Environment design over obstacle mazes (ED), domain randomisation (DR) or the fixed base maze.
pub struct MazeChooser {
    pub base: MazeLayout,
    pub method: Chooser,
    pub cfg: MazeConfig,
    /// Extended VI's and the regret solver's settings (from `cfg` unless set otherwise, as a session does).
    pub evi: EviOptions,
    structure: Option<MazeStructure>,
    /// The mazes scored in the last ED round, with their regrets (for reports).
    pub last_scores: Vec<(EnvId, f64)>,
}

impl MazeChooser {
    pub fn new(base: MazeLayout, method: Chooser, cfg: MazeConfig) -> Self {
        let structure =
            (method == Chooser::Ed && cfg.design != DesignMode::Candidates).then(|| maze_structure(&base, cfg.slip));
        MazeChooser { base, method, evi: cfg.evi_options(), cfg, structure, last_scores: Vec::new() }
    }
}

impl EnvironmentChooser for MazeChooser {
    fn choose(
        &mut self,
        _round: usize,
        belief: &Belief,
        gamma: f64,
        initial: &[f64],
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Result<Choice, String> {
        let maze = match self.method {
            Chooser::Fixed => self.base.clone(),
            Chooser::Dr => self.base.random_obstacles(self.cfg.dr_density, rng),
            Chooser::Ed => {
                let mut pool: Vec<MazeLayout> = vec![self.base.clone()];
                if let Some(st) = &self.structure {
                    let res = extended_value_iteration(&st.set, belief, gamma, initial, self.evi);
                    pool.extend(st.to_mazes(&self.base, &res.choice));
                    // The relaxation's regret is not the maze's: keep extended VI's own choice's mazes too, so
                    // polishing can only add candidates.
                    if let Some(p) = &res.polish {
                        pool.extend(st.to_mazes(&self.base, &p.start));
                    }
                }
                if self.cfg.design != DesignMode::Evi && !self.cfg.densities.is_empty() {
                    for i in 0..self.cfg.candidates {
                        let d = self.cfg.densities[i % self.cfg.densities.len()];
                        pool.push(self.base.random_start_protected(d, rng));
                    }
                }
                // Distinct mazes (the base first, so it is never empty). No filter on goal reachability: that
                // would use the reward the learner is inferring.
                let mut seen = BTreeSet::new();
                pool.retain(|m| seen.insert(m.obstacles()));
                let slip = self.cfg.slip;
                let ts: Vec<(EnvId, Transitions)> =
                    pool.iter().map(|m| (maze_id(&self.base, m), m.transitions(slip))).collect();
                let refs: Vec<(EnvId, &Transitions)> = ts.iter().map(|(id, t)| (id.clone(), t)).collect();
                let (scored, best) = score_candidates(&refs, belief, gamma, initial, self.evi.regret, &());
                self.last_scores = scored.iter().map(|sc| (sc.id.clone(), sc.regret)).collect();
                let (id, t) = ts.into_iter().nth(best).expect("best is an index of the pool");
                return Ok(Choice { env: id, transitions: Arc::new(t), regret: Some(scored[best].regret) });
            }
        };
        Ok(Choice {
            env: maze_id(&self.base, &maze),
            transitions: Arc::new(maze.transitions(self.cfg.slip)),
            regret: None,
        })
    }

    fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>, String> {
        Ok(Arc::new(parse_maze_id(&self.base, id)?.transitions(self.cfg.slip)))
    }
}

/// What a round's posterior recovers of the true reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recovery {
    /// Goal cells whose scaled posterior mean is at least the goal threshold.
    pub goals_recovered: usize,
    pub goals: usize,
    /// Lava cells whose scaled posterior mean is at most the lava threshold.
    pub lava_identified: usize,
    pub lava: usize,
    /// The scaled posterior mean (as drawn in the heatmaps; NaN on walls).
    pub scaled_mean: Vec<f64>,
}

/// Score a posterior mean against the layout's goals and lava.
pub fn recovery(base: &MazeLayout, mean: &[f64], cfg: &MazeConfig) -> Recovery {
    let mask: Vec<bool> = base.cells.iter().map(|c| *c != Cell::Wall).collect();
    // The same scaling as the heatmaps, so the metric and the figure agree.
    let scaled = edirl_plot::scale_min_max_rounded(mean, &mask);
    let goals = base.cells_of(Cell::Goal);
    let lava = base.cells_of(Cell::Lava);
    Recovery {
        goals_recovered: goals.iter().filter(|&&s| scaled[s] >= cfg.goal_threshold - 1e-9).count(),
        goals: goals.len(),
        lava_identified: lava.iter().filter(|&&s| scaled[s] <= cfg.lava_threshold + 1e-9).count(),
        lava: lava.len(),
        scaled_mean: scaled,
    }
}

/// The held-out test mazes: random non-blocking mazes at the configured densities, from their own seed stream.
pub fn test_mazes(base: &MazeLayout, cfg: &MazeConfig, seed: u64) -> Vec<MazeLayout> {
    let mut rng = seed::rng(seed, 4_242);
    let dens = if cfg.densities.is_empty() { vec![0.2] } else { cfg.densities.clone() };
    (0..cfg.test_mazes).map(|i| base.random_nonblocking(dens[i % dens.len()], &mut rng)).collect()
}

/// Mean over the test mazes of `V*_true(start) - V^{pi_mean}_true(start)`, with `pi_mean` optimal for `mean`.
pub fn test_loss(tests: &[MazeLayout], truth: &[f64], mean: &[f64], cfg: &MazeConfig, start: usize) -> f64 {
    if tests.is_empty() {
        return f64::NAN;
    }
    let vi = ViOptions::with_tol(1e-10);
    let losses: Vec<f64> = tests
        .par_iter()
        .map(|m| {
            let t = m.transitions(cfg.slip);
            let init = point_mass(t.n_states(), start);
            let best = solve(&t, truth, cfg.gamma, vi);
            let pi = solve(&t, mean, cfg.gamma, vi).policy;
            let v = edirl_mdp::policy_evaluation(
                &t,
                truth,
                cfg.gamma,
                &Policy::Deterministic(pi),
                EvalMethod::Iterative(vi),
            )
            .expect("valid policy");
            value_at_init(&best.values, &init) - value_at_init(&v, &init)
        })
        .collect();
    losses.iter().sum::<f64>() / losses.len() as f64
}

/// One round of one method, with the maze and the metrics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MazeRound {
    pub round: usize,
    pub env: EnvId,
    /// The chosen maze as a text grid.
    pub maze: Vec<String>,
    pub regret: f64,
    pub goals_recovered: usize,
    pub lava_identified: usize,
    pub test_loss: f64,
    pub demonstrations: Vec<Trajectory>,
    pub posterior: PosteriorSummary,
    pub design_seconds: f64,
    pub inference_seconds: f64,
}

/// One method's rounds in one seed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MethodRun {
    pub method: Chooser,
    pub rounds: Vec<MazeRound>,
    pub seconds: f64,
}

/// Run one method for one seed. `on_round` sees each finished round (to write figures and results as they come);
/// `resume` holds rounds already done.
#[allow(clippy::too_many_arguments)]
pub fn run_method(
    base: &MazeLayout,
    cfg: &MazeConfig,
    method: Chooser,
    seed: u64,
    tests: &[MazeLayout],
    resume: &[RoundRecord],
    progress: &dyn Progress,
    on_round: &mut dyn FnMut(&MazeRound) -> Result<(), String>,
) -> Result<MethodRun, String> {
    cfg.validate()?;
    let truth = base.reward(cfg.goal_reward, cfg.lava_reward);
    let ns = base.n_states();
    let start = base.start_state();
    let initial = point_mass(ns, start);
    let mut expert = SimulatedExpert {
        expert: BoltzmannExpert { beta: cfg.expert_beta, horizon: cfg.horizon },
        reward: truth.clone(),
        gamma: cfg.gamma,
        initial: initial.clone(),
        seed: seed::derive(seed, 5),
    };
    let mut chooser = MazeChooser::new(base.clone(), method, cfg.clone());
    let lcfg = cfg.loop_config();
    let started = std::time::Instant::now();
    let mut rounds = Vec::new();
    let mut hook = |rec: &RoundRecord, _b: &Belief| -> Result<(), String> {
        let maze = parse_maze_id(base, &rec.env)?;
        let rec_metrics = recovery(base, &rec.posterior.mean, cfg);
        let r = MazeRound {
            round: rec.round,
            env: rec.env.clone(),
            maze: maze.to_text().lines().map(str::to_string).collect(),
            regret: rec.chosen_regret.unwrap_or(f64::NAN),
            goals_recovered: rec_metrics.goals_recovered,
            lava_identified: rec_metrics.lava_identified,
            test_loss: test_loss(tests, &truth, &rec.posterior.mean, cfg, start),
            demonstrations: rec.demonstrations.clone(),
            posterior: rec.posterior.clone(),
            design_seconds: rec.design_seconds,
            inference_seconds: rec.inference_seconds,
        };
        on_round(&r)?;
        rounds.push(r);
        Ok(())
    };
    // Resumed rounds are re-reported through the hook so that the caller's records are complete.
    for rec in resume {
        hook(rec, &Belief::point(rec.posterior.mean.clone()))?;
    }
    run_loop_with(
        &mut chooser,
        ns,
        N_ACTIONS,
        cfg.gamma,
        &initial,
        &lcfg,
        &mut expert,
        seed::derive(seed, method.stream_tag()),
        resume,
        progress,
        &mut hook,
    )
    .map_err(|e| e.to_string())?;
    Ok(MethodRun { method, rounds, seconds: started.elapsed().as_secs_f64() })
}

pub use edirl_core::stats::mean_se;

/// Per method and round, means and standard errors over seeds.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Aggregate {
    pub method: Chooser,
    pub round: usize,
    pub seeds: usize,
    pub goals_recovered: (f64, f64),
    pub lava_identified: (f64, f64),
    pub test_loss: (f64, f64),
    pub regret: (f64, f64),
}

/// Aggregate runs over seeds (`runs[seed]` lists the methods).
pub fn aggregate(runs: &[Vec<MethodRun>]) -> Vec<Aggregate> {
    let mut out = Vec::new();
    let Some(first) = runs.first() else { return out };
    for (mi, m) in first.iter().enumerate() {
        for (ri, r) in m.rounds.iter().enumerate() {
            let pick = |f: &dyn Fn(&MazeRound) -> f64| -> (f64, f64) {
                let xs: Vec<f64> =
                    runs.iter().filter_map(|s| s.get(mi).and_then(|m| m.rounds.get(ri))).map(f).collect();
                mean_se(&xs)
            };
            out.push(Aggregate {
                method: m.method,
                round: r.round,
                seeds: runs.len(),
                goals_recovered: pick(&|r| r.goals_recovered as f64),
                lava_identified: pick(&|r| r.lava_identified as f64),
                test_loss: pick(&|r| r.test_loss),
                regret: pick(&|r| r.regret),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_round_trip_and_reject_bad_cells() {
        let base = MazeLayout::original();
        let free = base.free_cells();
        let m = base.with_obstacles(&[free[3], free[10]]);
        let id = maze_id(&base, &m);
        assert_eq!(parse_maze_id(&base, &id).unwrap(), m);
        assert_eq!(maze_id(&base, &base).0, "base");
        assert!(parse_maze_id(&base, &EnvId("obstacles=0".into())).is_err(), "a wall cell");
        assert!(parse_maze_id(&base, &EnvId(format!("obstacles={}", base.start_state()))).is_err());
        assert!(parse_maze_id(&base, &EnvId("obstacles=x".into())).is_err());
        assert!(parse_maze_id(&base, &EnvId("mystery".into())).is_err());
    }

    #[test]
    fn structure_base_choice_is_the_base_maze() {
        let base = MazeLayout::original();
        let st = maze_structure(&base, 0.0);
        let t = st.set.compose(&st.set.base()).unwrap();
        assert_eq!(t, base.transitions(0.0));
        // Every choice vector maps back to mazes that keep start, goals and lava.
        let mut rng = seed::rng(1, 0);
        for _ in 0..20 {
            let c = st.set.random(&mut rng);
            for m in st.to_mazes(&base, &c) {
                assert_eq!(m.start, base.start);
                assert_eq!(m.cells_of(Cell::Goal), base.cells_of(Cell::Goal));
                assert_eq!(m.cells_of(Cell::Lava), base.cells_of(Cell::Lava));
            }
        }
    }

    /// A proposal: the maze, its regret and the scored pool.
    type Proposal = (EnvId, Option<f64>, Vec<(EnvId, f64)>);

    /// The designer's proposals over three rounds for `base`.
    fn ed_proposals(base: &MazeLayout, cfg: &MazeConfig, b: &Belief) -> Vec<Proposal> {
        let mut ch = MazeChooser::new(base.clone(), Chooser::Ed, cfg.clone());
        let init = point_mass(81, base.start_state());
        let mut rng = seed::rng(3, 1);
        (0..3)
            .map(|round| {
                let c = ch.choose(round + 1, b, 0.9, &init, &mut rng).unwrap();
                (c.env, c.regret, ch.last_scores.clone())
            })
            .collect()
    }

    #[test]
    fn ed_does_not_read_the_goals() {
        // The same layout with its goals relabelled as lava has the same transitions and the same cells open to
        // obstacles, so a designer that never reads the goals proposes exactly the same mazes. (The former
        // filter on goal reachability failed this: with no goal left it had no maze to propose.)
        let base = MazeLayout::original();
        let no_goals = MazeLayout::parse(&base.to_text().replace('G', "L")).unwrap();
        assert!(!no_goals.reachable_goal());
        let cfg =
            MazeConfig { candidates: 30, polish: PolishOptions { max_passes: 2, max_evals: 8 }, ..Default::default() };
        let mut rng = seed::rng(3, 0);
        let samples = (0..20).map(|_| (0..81).map(|_| rand::Rng::random::<f64>(&mut rng)).collect()).collect();
        let b = Belief::new(samples).unwrap();
        let with = ed_proposals(&base, &cfg, &b);
        assert_eq!(with, ed_proposals(&no_goals, &cfg, &b));
        // The objective alone keeps the designer away from useless mazes: a maze that walls the start in has no
        // regret, the chosen ones have the highest in their pools.
        let walled_in = base.with_obstacles(&[11, 19]).transitions(0.0);
        let init = point_mass(81, base.start_state());
        let r0 =
            edirl_design::bayesian_regret(&walled_in, &b, 0.9, &init, edirl_design::RegretOptions::default()).regret;
        assert!(r0.abs() < 1e-5, "{r0}");
        for (env, regret, pool) in &with {
            assert!(regret.unwrap() > 0.1, "{env}: {regret:?}");
            assert!(pool.len() > 10);
            assert!(pool.iter().all(|(_, r)| *r <= regret.unwrap()));
        }
    }

    #[test]
    fn dr_may_block_but_keeps_protected_cells() {
        let base = MazeLayout::original();
        let cfg = MazeConfig::default();
        let mut ch = MazeChooser::new(base.clone(), Chooser::Dr, cfg);
        let mut rng = seed::rng(4, 0);
        let b = Belief::point(vec![0.5; 81]);
        let init = point_mass(81, base.start_state());
        for _ in 0..10 {
            let c = ch.choose(1, &b, 0.9, &init, &mut rng).unwrap();
            let m = parse_maze_id(&base, &c.env).unwrap();
            assert_eq!(m.cells_of(Cell::Goal), base.cells_of(Cell::Goal));
            assert_eq!(m.start, base.start);
        }
    }
}
