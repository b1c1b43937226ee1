//! The paper's continuous experiment (§6.2, Table 1): ED-AIRL, DR-AIRL, AIRL, GAIL, BC and RIME with the same
//! demonstration budget, each learned reward scored on every design of the demo and test sets. Every expensive
//! step is a unit ([`crate::units`]) in one store under the output folder, so a killed run continues where it
//! stopped and reruns recompute nothing.

use crate::airl::AirlConfig;
use crate::bc::BcConfig;
use crate::ed::fnv;
use crate::ed::{
    airl_spec, demo_input, AirlBelief, AirlDesigner, AirlLearner, Candidate, Executor, PolicyMin, RecordedExpert, Rule,
    VStar, WarmStart,
};
use crate::evaluate::{check_demonstrations, check_levels, median_level_range, normalised_score, quantile};
use crate::rime::RimeConfig;
use crate::units::{Level, UnitEvaluation, World};
use edirl_core::{Engine, Round, Schedule};
use edirl_learn::trajectory::{self, Trajectory};
use edirl_learn::PpoConfig;
use edirl_units::{Backend, Event, InputRef, Registry, Store, UnitId, UnitSpec};
use serde::{Deserialize, Serialize};
use serde_json::json;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::Arc;

/// The methods of Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    Ed,
    Dr,
    Airl,
    Gail,
    Bc,
    /// RIME+WSD on the designs DR-AIRL draws ([`rime_designs`]), deployed by its mean action.
    Rime,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Ed => "ed",
            Method::Dr => "dr",
            Method::Airl => "airl",
            Method::Gail => "gail",
            Method::Bc => "bc",
            Method::Rime => "rime",
        }
    }

    /// The name in the paper's tables.
    pub fn label(self) -> &'static str {
        match self {
            Method::Ed => "ED-AIRL",
            Method::Dr => "DR-AIRL",
            Method::Airl => "AIRL",
            Method::Gail => "GAIL",
            Method::Bc => "BC",
            Method::Rime => "RIME",
        }
    }

    pub fn parse(s: &str) -> Result<Method, String> {
        match s {
            "ed" => Ok(Method::Ed),
            "dr" => Ok(Method::Dr),
            "airl" => Ok(Method::Airl),
            "gail" => Ok(Method::Gail),
            "bc" => Ok(Method::Bc),
            "rime" => Ok(Method::Rime),
            _ => Err(format!("unknown method {s:?} (ed, dr, airl, gail, bc, rime)")),
        }
    }
}

/// Budgets and settings of one experiment (the CLI's `--profile`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    pub name: String,
    /// Rounds N of ED and DR (the base design first).
    pub rounds: usize,
    /// Demonstrations per round k (every method sees N k in all).
    pub per_round: usize,
    /// Candidates scored per ED round (S).
    pub subset: usize,
    /// Point estimates.
    pub airl: AirlConfig,
    /// Best guesses over two or more designs (ED, DR).
    pub airl_me: AirlConfig,
    /// The AIRL baseline (base design, N k demonstrations).
    pub airl_baseline: AirlConfig,
    pub gail: AirlConfig,
    pub bc: BcConfig,
    /// The regret estimate's policy optimisations.
    pub inner_ppo: PpoConfig,
    /// Stochastic rollouts per inner policy.
    pub rollouts: usize,
    /// Which of a candidate's policies stand for the inner minimum of its regret (absent in older profiles:
    /// the best guess's alone, the authors' rule).
    #[serde(default)]
    pub policy_min: PolicyMin,
    /// What stands for `V*_j` in ED's value gaps ([`VStar`]; absent in older profiles: the estimate's own policy,
    /// the authors' rule).
    #[serde(default)]
    pub v_star: VStar,
    /// Start the regret estimate's policies from their rewards' AIRL generators ([`WarmStart`]; `null` or
    /// absent, as in older profiles: afresh, the paper's way).
    #[serde(default)]
    pub inner_warm_start: Option<WarmStart>,
    /// The evaluation's fresh PPO on a learned reward.
    pub eval_ppo: PpoConfig,
    /// Mean-action episodes of the evaluation (and of GAIL's and BC's deployment).
    pub eval_episodes: usize,
    /// Each design's expert.
    pub expert_ppo: PpoConfig,
    /// Demonstrations rolled out per expert (at least N k).
    pub demos_per_design: usize,
    /// RIME on N designs with k demonstrations each (absent in older profiles: the defaults).
    #[serde(default)]
    pub rime: RimeConfig,
}

impl Profile {
    /// Checks what the unit runners would only find out later, for a run of `methods`: the base-design
    /// methods (AIRL, GAIL, BC) take all `rounds x per_round` demonstrations from the base design, while ED, DR
    /// and RIME take `per_round` from each design they choose (each at most once), so the demonstrations each
    /// expert must roll out depend on the methods.
    pub fn validate(&self, methods: &[Method]) -> Result<(), String> {
        let pos = |f: &str, v: usize| if v == 0 { Err(format!("{f}: must be at least 1")) } else { Ok(()) };
        pos("rounds", self.rounds)?;
        pos("per_round", self.per_round)?;
        pos("subset", self.subset)?;
        pos("rollouts", self.rollouts)?;
        pos("eval_episodes", self.eval_episodes)?;
        let base_methods = methods.iter().any(|m| matches!(m, Method::Airl | Method::Gail | Method::Bc));
        if base_methods && self.demos_per_design < self.rounds * self.per_round {
            return Err(format!(
                "demos_per_design: {} is fewer than the budget rounds x per_round = {} (AIRL, GAIL and BC take them \
                 all from the base design)",
                self.demos_per_design,
                self.rounds * self.per_round
            ));
        }
        if self.demos_per_design < self.per_round {
            return Err(format!(
                "demos_per_design: {} is fewer than per_round = {}",
                self.demos_per_design, self.per_round
            ));
        }
        for (f, c) in [
            ("airl", &self.airl),
            ("airl_me", &self.airl_me),
            ("airl_baseline", &self.airl_baseline),
            ("gail", &self.gail),
        ] {
            c.validate().map_err(|e| format!("{f}.{e}"))?;
        }
        self.bc.validate().map_err(|e| format!("bc.{e}"))?;
        self.rime.validate().map_err(|e| format!("rime.{e}"))?;
        for (f, c) in [("inner_ppo", &self.inner_ppo), ("eval_ppo", &self.eval_ppo), ("expert_ppo", &self.expert_ppo)] {
            c.validate().map_err(|e| format!("{f}.{e}"))?;
        }
        if let (Some(w), true) = (&self.inner_warm_start, methods.contains(&Method::Ed)) {
            let warm = PpoConfig { total_timesteps: w.total_timesteps, ..self.inner_ppo.clone() };
            warm.validate().map_err(|e| format!("inner_warm_start: {e}"))?;
            // A warm start takes the generator's network as it is: it must have the inner policies' shape. ED's
            // rewards come from point estimates (`airl`) and best guesses (`airl_me`, also with one design).
            let inner = &self.inner_ppo;
            for (f, c) in [("airl", &self.airl), ("airl_me", &self.airl_me)] {
                if c.ppo.hidden != inner.hidden
                    || c.ppo.activation != inner.activation
                    || c.ppo.normalize_obs != inner.normalize_obs
                {
                    return Err(format!(
                        "inner_warm_start: {f}.ppo's policy (hidden {:?}, activation {:?}, normalize_obs {}) differs \
                         from inner_ppo's (hidden {:?}, activation {:?}, normalize_obs {}), so its generators cannot \
                         start the inner policies",
                        c.ppo.hidden,
                        c.ppo.activation,
                        c.ppo.normalize_obs,
                        inner.hidden,
                        inner.activation,
                        inner.normalize_obs
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The designs: the base, the demo set (the pool ED and DR choose from) and the held-out test set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sets {
    pub base: String,
    pub demo: Vec<String>,
    pub test: Vec<String>,
}

/// What to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    pub methods: Vec<Method>,
    pub seeds: Vec<u64>,
    pub profile: Profile,
    pub sets: Sets,
    /// Also score ED's best guess after every round and AIRL with as many demonstrations (the budget figure).
    pub budget: bool,
}

/// One learned reward's (or deployed policy's) scores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunScores {
    pub method: Method,
    pub seed: u64,
    /// Demonstrations it was learned from.
    pub demos: usize,
    /// The unit scored: an `airl` unit (its `reward.json`), or the unit whose policy was deployed.
    pub unit: UnitId,
    /// Per set name (`demo`, `test`), per design: (return, normalised score).
    pub sets: BTreeMap<String, Vec<(String, f64, f64)>>,
}

impl RunScores {
    /// Mean, 25 % and 75 % quantile of a set's scores.
    pub fn summary(&self, set: &str) -> Option<(f64, f64, f64)> {
        let s: Vec<f64> = self.sets.get(set)?.iter().map(|x| x.2).collect();
        (!s.is_empty()).then(|| (s.iter().sum::<f64>() / s.len() as f64, quantile(&s, 0.25), quantile(&s, 0.75)))
    }
}

/// A table row: a method on a set, over runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub method: Method,
    pub set: String,
    pub runs: usize,
    /// Mean over runs of the per-run mean score.
    pub mean: f64,
    /// Standard error of that mean across runs.
    pub se: f64,
    /// Per-run 25 % / 75 % quantiles across designs, averaged over runs (the paper's Table 3).
    pub q25: f64,
    pub q75: f64,
}

/// Everything an experiment produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Report {
    pub plan: Plan,
    pub levels: BTreeMap<String, Level>,
    pub rows: Vec<Row>,
    pub runs: Vec<RunScores>,
    /// Per method (ED, DR) and seed, the designs chosen in order.
    pub selections: BTreeMap<String, Vec<String>>,
    /// ED's scored candidates per seed and round.
    pub candidates: BTreeMap<String, BTreeMap<usize, Vec<Candidate>>>,
    /// The budget figure: per method, (demonstrations, mean demo-set score, se) points.
    pub budget: BTreeMap<String, Vec<(usize, f64, f64)>>,
    /// Per unit kind: units and seconds (the cost of every unit is in `units.csv`).
    pub cost: BTreeMap<String, (usize, f64)>,
    /// Why the evaluations stopped short (an interrupt, a failed unit), if they did: then the tables hold only
    /// the runs whose every evaluation is done, and [`Report::incomplete`] names the others.
    #[serde(default)]
    pub stopped: Option<String>,
    /// The runs left out of the tables because some of their evaluations are not done (`method/seed-S, N
    /// demonstrations: k of n evaluations`); empty for a finished experiment.
    #[serde(default)]
    pub incomplete: Vec<String>,
}

/// Runs the plan with the units in `out/units`, on `backend` (`Backend::Local { jobs }`, or a cluster's
/// launcher: the same outputs). `observer` sees every unit event (for a progress bar), `say` gets one line per
/// finished round and stage.
pub fn run_experiment<W: World>(
    world: Arc<W>,
    plan: &Plan,
    out: &Path,
    backend: Backend<'_>,
    observer: &(dyn Fn(&Event) + Sync),
    say: &dyn Fn(String),
) -> Result<Report, String> {
    let p = &plan.profile;
    p.validate(&plan.methods).map_err(|e| format!("profile {}: {e}", p.name))?;
    if plan.methods.is_empty() || plan.seeds.is_empty() {
        return Err("need at least one method and one seed".into());
    }
    let task = world.task().to_string();
    let store = Store::open(out.join("units")).map_err(|e| e.to_string())?;
    let registry: Registry = crate::units::registry(world.clone());
    let exec = Executor { store: &store, registry: &registry, backend, observer };
    let add = |s: &UnitSpec| store.add(s).map_err(|e| e.to_string());

    // 1. An expert for every design, its demonstrations and levels (independent of the run seeds: one expert
    //    set, as in the paper).
    let mut all: Vec<String> = vec![plan.sets.base.clone()];
    for d in plan.sets.demo.iter().chain(&plan.sets.test) {
        if !all.contains(d) {
            all.push(d.clone());
        }
    }
    let mut expert_ids = Vec::new();
    for d in &all {
        world.make(d, 0).map_err(|e| format!("design {d:?}: {e}"))?;
        let params = json!({"task": task, "design": d, "ppo": p.expert_ppo, "demos": p.demos_per_design});
        expert_ids.push(add(&UnitSpec::new("expert", fnv(d), params))?);
    }
    say(format!("experts: {} designs", all.len()));
    exec.run(expert_ids.clone())?;
    let mut demos: HashMap<String, Arc<Vec<Trajectory>>> = HashMap::new();
    let mut levels = BTreeMap::new();
    for (d, id) in all.iter().zip(&expert_ids) {
        let path = store.output(id, "demos.jsonl").map_err(|e| e.to_string())?;
        demos.insert(d.clone(), Arc::new(trajectory::read_jsonl(&path)?));
        let lp = store.output(id, "level.json").map_err(|e| e.to_string())?;
        let level: Option<Level> = edirl_core::files::read_json(&lp).map_err(|e| e.to_string())?;
        if let Some(l) = level {
            levels.insert(d.clone(), l);
        }
    }
    // Scores divide by each design's expert - random range: refuse ranges of zero, flag doubtful ones.
    let typical = median_level_range(levels.values().map(|l: &Level| (l.random, l.expert)));
    for (d, l) in &levels {
        if let Some(w) = check_levels(d, l.random, l.expert, typical)? {
            say(format!("warning: {w}"));
        }
        // Only the base's and the demo set's demonstrations are learned from (a test design's expert gives levels).
        if *d != plan.sets.base && !plan.sets.demo.contains(d) {
            continue;
        }
        if let Some(w) = check_demonstrations(d, trajectory::mean_return(&demos[d]), l.random, l.expert) {
            say(format!("warning: {w}"));
        }
    }
    let budget = p.rounds * p.per_round;

    // 2. Every method and seed: the learned reward (or policy) to score.
    let mut selections = BTreeMap::new();
    let mut candidates = BTreeMap::new();
    // (method, seed, demos, what is scored)
    let mut scored: Vec<(Method, u64, usize, Scored)> = Vec::new();
    for &method in &plan.methods {
        for &seed in &plan.seeds {
            let run_seed = edirl_core::seed::derive(seed, fnv(method.name()) & 0xffff);
            let tag = format!("{}/seed-{seed}", method.name());
            match method {
                Method::Ed | Method::Dr | Method::Airl => {
                    let (rule, rounds, per_round) = match method {
                        Method::Ed => (Rule::Ed, p.rounds, p.per_round),
                        Method::Dr => (Rule::Dr, p.rounds, p.per_round),
                        _ => (Rule::Fixed, 1, budget),
                    };
                    // ED and DR share the seed's streams; AIRL's single run is its own.
                    let learner_seed = if method == Method::Airl { run_seed } else { seed };
                    let learner = AirlLearner {
                        world: &*world,
                        store: &store,
                        seed: learner_seed,
                        airl: p.airl.clone(),
                        airl_me: p.airl_me.clone(),
                        best_single: if method == Method::Airl { p.airl_baseline.clone() } else { p.airl_me.clone() },
                        estimates: method == Method::Ed,
                    };
                    let designer = AirlDesigner {
                        rule,
                        world: &*world,
                        exec: Executor { store: &store, registry: &registry, backend, observer },
                        base: plan.sets.base.clone(),
                        pool: plan.sets.demo.clone(),
                        subset: p.subset,
                        inner_ppo: p.inner_ppo.clone(),
                        rollouts: p.rollouts,
                        policy_min: p.policy_min,
                        v_star: p.v_star,
                        warm_start: p.inner_warm_start.clone(),
                        seed,
                        scored: HashMap::new(),
                    };
                    let schedule = Schedule { rounds, per_round, first_round: None };
                    let mut engine = Engine::new(learner, designer, schedule, run_seed);
                    let mut expert = RecordedExpert { demos: demos.clone(), used: HashMap::new() };
                    let dir = out.join(method.name()).join(format!("seed-{seed}"));
                    let mut lines = String::new();
                    engine
                        .run(&mut expert, &mut |r: &Round<String, Trajectory, AirlBelief>, _b| {
                            say(format!(
                                "{tag}: round {}: design {}{}",
                                r.round,
                                r.env,
                                r.chosen_regret.map_or(String::new(), |x| format!(" (regret estimate {x:.3})"))
                            ));
                            let brief = json!({"round": r.round, "design": r.env, "regret": r.chosen_regret,
                                               "demonstrations": r.demonstrations.len(), "belief": r.posterior});
                            lines.push_str(&brief.to_string());
                            lines.push('\n');
                            edirl_core::files::write_atomic(&dir.join("rounds.jsonl"), lines.as_bytes())
                                .map_err(|e| e.to_string())
                        })
                        .map_err(|e| format!("{tag}: {e}"))?;
                    let rounds = engine.rounds();
                    if method != Method::Airl {
                        selections.insert(tag.clone(), rounds.iter().map(|r| r.env.clone()).collect());
                    }
                    if method == Method::Ed {
                        candidates.insert(tag.clone(), engine.designer.scored.clone().into_iter().collect());
                    }
                    let best_of = |r: &Round<String, Trajectory, AirlBelief>| -> Result<UnitId, String> {
                        r.posterior.add(&store, r.posterior.best.as_ref().ok_or("no best guess")?)
                    };
                    let last = rounds.last().ok_or("no rounds")?;
                    scored.push((method, seed, budget, Scored::Reward(best_of(last)?)));
                    if plan.budget && method == Method::Ed {
                        for r in &rounds[..rounds.len() - 1] {
                            scored.push((method, seed, r.round * p.per_round, Scored::Reward(best_of(r)?)));
                        }
                    }
                }
                Method::Rime => {
                    let designs = rime_designs(&plan.sets.base, &plan.sets.demo, p.rounds, seed)?;
                    let mut spec =
                        UnitSpec::new("rime", run_seed, json!({"task": task, "designs": designs, "config": p.rime}));
                    for (k, d) in designs.iter().enumerate() {
                        let ds = demos.get(d).ok_or_else(|| format!("design {d:?}: no demonstrations"))?;
                        spec = spec.with_input(format!("demos-{k}"), demo_input(&store, &ds[..p.per_round])?);
                    }
                    let id = add(&spec)?;
                    say(format!("{tag}: designs {}", designs.join(", ")));
                    selections.insert(tag.clone(), designs);
                    scored.push((method, seed, budget, Scored::Policy(id, "policy.json")));
                }
                Method::Gail | Method::Bc => {
                    let base = &plan.sets.base;
                    let d = demos.get(base).ok_or("no base demonstrations")?;
                    let group = vec![(base.clone(), d[..budget].to_vec())];
                    let spec = if method == Method::Gail {
                        airl_spec(&store, &task, &group, &p.gail, run_seed)?
                    } else {
                        UnitSpec::new("bc", run_seed, json!({"task": task, "designs": [base], "config": p.bc}))
                            .with_input("demos-0", demo_input(&store, &group[0].1)?)
                    };
                    let id = add(&spec)?;
                    let file = if method == Method::Gail { "policy-0.json" } else { "policy.json" };
                    scored.push((method, seed, budget, Scored::Policy(id, file)));
                }
            }
        }
    }
    if plan.budget && plan.methods.contains(&Method::Airl) {
        // AIRL on the base design with as many demonstrations as ED had after each round.
        for &seed in &plan.seeds {
            let run_seed = edirl_core::seed::derive(seed, fnv("airl") & 0xffff);
            for n in (1..p.rounds).map(|r| r * p.per_round) {
                let base = &plan.sets.base;
                let group = vec![(base.clone(), demos[base][..n].to_vec())];
                let id = add(&airl_spec(&store, &task, &group, &p.airl_baseline, run_seed)?)?;
                scored.push((Method::Airl, seed, n, Scored::Reward(id)));
            }
        }
    }

    // 3. Evaluations: every scored reward or policy on every enabled design of both sets, all in parallel.
    let sets: Vec<(&str, &Vec<String>)> = vec![("demo", &plan.sets.demo), ("test", &plan.sets.test)];
    let mut evals: Vec<Vec<(String, String, UnitId)>> = Vec::new();
    let mut all_evals = Vec::new();
    for (method, seed, n, what) in &scored {
        let full = *n == budget;
        let mut row = Vec::new();
        for (set, keys) in &sets {
            if !full && *set != "demo" {
                continue;
            }
            for d in keys.iter().filter(|d| !world.disabled(d)) {
                let eval_seed = edirl_core::seed::derive(*seed, fnv(d));
                let spec = match what {
                    Scored::Reward(r) => UnitSpec::new(
                        "evaluate",
                        eval_seed,
                        json!({"task": task, "design": d, "ppo": p.eval_ppo, "episodes": p.eval_episodes}),
                    )
                    .with_input("reward", InputRef::unit(r, "reward.json")),
                    Scored::Policy(u, file) => UnitSpec::new(
                        "deploy",
                        eval_seed,
                        json!({"task": task, "design": d, "episodes": p.eval_episodes}),
                    )
                    .with_input("policy", InputRef::unit(u, *file)),
                };
                let id = add(&spec)?;
                all_evals.push(id.clone());
                row.push((set.to_string(), d.clone(), id));
            }
        }
        let _ = method;
        evals.push(row);
    }
    say(format!("evaluations: {} units", all_evals.len()));
    // An interrupt or a failed evaluation still leaves a report: of the runs whose every evaluation is done
    // (units run in plan order, so runs finish one after another), so a long run stopped part-way keeps its table.
    let stopped = exec.run(all_evals).err();

    // 4. Scores and tables.
    let mut runs = Vec::new();
    let mut budget_runs = Vec::new();
    let mut incomplete = Vec::new();
    for ((method, seed, n, what), row) in scored.iter().zip(&evals) {
        let done = row.iter().filter(|(_, _, id)| store.done_record(id).is_some()).count();
        if done < row.len() {
            incomplete.push(format!(
                "{}/seed-{seed}, {n} demonstrations: {done} of {} evaluations",
                method.name(),
                row.len()
            ));
            continue;
        }
        let mut by_set: BTreeMap<String, Vec<(String, f64, f64)>> = BTreeMap::new();
        for (set, d, id) in row {
            let path = store.output(id, "evaluation.json").map_err(|e| e.to_string())?;
            let e: UnitEvaluation = edirl_core::files::read_json(&path).map_err(|e| e.to_string())?;
            let l = levels.get(d).ok_or_else(|| format!("design {d:?}: no expert level"))?;
            let ret = e.scored_return();
            by_set.entry(set.clone()).or_default().push((d.clone(), ret, normalised_score(ret, l.random, l.expert)));
        }
        let unit = match what {
            Scored::Reward(u) | Scored::Policy(u, _) => u.clone(),
        };
        let r = RunScores { method: *method, seed: *seed, demos: *n, unit, sets: by_set };
        if *n == budget {
            runs.push(r.clone());
        }
        budget_runs.push(r);
    }
    let mut rows = Vec::new();
    for &method in &plan.methods {
        for (set, _) in &sets {
            let per: Vec<(f64, f64, f64)> =
                runs.iter().filter(|r| r.method == method).filter_map(|r| r.summary(set)).collect();
            if per.is_empty() {
                continue;
            }
            let means: Vec<f64> = per.iter().map(|x| x.0).collect();
            let (mean, se) = edirl_core::stats::mean_se(&means);
            let k = per.len() as f64;
            rows.push(Row {
                method,
                set: set.to_string(),
                runs: per.len(),
                mean,
                se,
                q25: per.iter().map(|x| x.1).sum::<f64>() / k,
                q75: per.iter().map(|x| x.2).sum::<f64>() / k,
            });
        }
    }
    let mut budget_fig = BTreeMap::new();
    if plan.budget {
        for method in [Method::Ed, Method::Airl] {
            let mut by_n: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
            for r in budget_runs.iter().filter(|r| r.method == method) {
                if let Some((m, _, _)) = r.summary("demo") {
                    by_n.entry(r.demos).or_default().push(m);
                }
            }
            let pts = by_n
                .into_iter()
                .map(|(n, v)| {
                    let (m, se) = edirl_core::stats::mean_se(&v);
                    (n, m, se)
                })
                .collect::<Vec<_>>();
            if !pts.is_empty() {
                budget_fig.insert(method.label().to_string(), pts);
            }
        }
    }
    let mut cost: BTreeMap<String, (usize, f64)> = BTreeMap::new();
    // started_at / finished_at (Unix seconds) place each unit on the timeline; empty for units recorded before
    // `Record::finished_at` existed.
    let mut units_csv = String::from("id,kind,seconds,started_at,finished_at\n");
    for (id, spec) in store.plan().map_err(|e| e.to_string())? {
        if let Some(r) = store.done_record(&id) {
            let c = cost.entry(spec.kind.clone()).or_default();
            c.0 += 1;
            c.1 += r.seconds;
            let (start, end) = r
                .finished_at
                .map_or((String::new(), String::new()), |f| (format!("{:.3}", f - r.seconds), format!("{f:.3}")));
            units_csv.push_str(&format!("{id},{},{:.3},{start},{end}\n", spec.kind, r.seconds));
        }
    }
    edirl_core::files::write_atomic(&out.join("units.csv"), units_csv.as_bytes()).map_err(|e| e.to_string())?;
    Ok(Report {
        plan: plan.clone(),
        levels,
        rows,
        runs,
        selections,
        candidates,
        budget: budget_fig,
        cost,
        stopped,
        incomplete,
    })
}

/// RIME's designs for a run seed: those DR-AIRL draws with the same seed (the paper: "we select environments
/// from the demo set analogously to DR-AIRL"): the base, then `rounds - 1` designs drawn uniformly without
/// replacement from the rest of the pool, by the very streams DR's rounds use, so RIME and DR see the same designs.
pub fn rime_designs(base: &str, pool: &[String], rounds: usize, seed: u64) -> Result<Vec<String>, String> {
    use rand::Rng;
    let dr_seed = edirl_core::seed::derive(seed, fnv(Method::Dr.name()) & 0xffff);
    let mut chosen = vec![base.to_string()];
    for round in 2..=rounds {
        let remaining: Vec<&String> = pool.iter().filter(|d| **d != base && !chosen.contains(d)).collect();
        if remaining.is_empty() {
            return Err("every design of the pool has been chosen; use fewer rounds".into());
        }
        let mut rng = edirl_core::Stream::Design(round).rng(dr_seed);
        chosen.push(remaining[rng.random_range(0..remaining.len())].clone());
    }
    Ok(chosen)
}

/// What a method's run is scored by.
#[derive(Debug, Clone)]
enum Scored {
    /// A learned reward (`reward.json` of an `airl` unit): evaluated by a fresh PPO.
    Reward(UnitId),
    /// A policy file of a unit (GAIL's generator, BC): deployed as it is.
    Policy(UnitId, &'static str),
}

/// Table 1's layout: one row per method, `mean ± se` per set; and Table 3's quantiles.
pub fn table_markdown(report: &Report) -> String {
    let mut s =
        String::from("| method | demo | test | demo 25% / 75% | test 25% / 75% | runs |\n|---|---|---|---|---|---|\n");
    for &m in &report.plan.methods {
        let cell = |set: &str| report.rows.iter().find(|r| r.method == m && r.set == set);
        let f = |r: Option<&Row>| r.map_or("-".to_string(), |r| format!("{:.0} ± {:.0}", r.mean, r.se));
        let q = |r: Option<&Row>| r.map_or("-".to_string(), |r| format!("{:.0} / {:.0}", r.q25, r.q75));
        let runs = cell("demo").map_or(0, |r| r.runs);
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {runs} |\n",
            m.label(),
            f(cell("demo")),
            f(cell("test")),
            q(cell("demo")),
            q(cell("test"))
        ));
    }
    s
}

/// The rows as CSV.
pub fn table_csv(report: &Report) -> String {
    let mut s = String::from("method,set,runs,mean,se,q25,q75\n");
    for r in &report.rows {
        s.push_str(&format!("{},{},{},{},{},{},{}\n", r.method.name(), r.set, r.runs, r.mean, r.se, r.q25, r.q75));
    }
    s
}

/// How often each design was chosen (rounds after the first), per method, over seeds.
pub fn selection_counts(report: &Report) -> BTreeMap<String, BTreeMap<String, usize>> {
    let mut out: BTreeMap<String, BTreeMap<String, usize>> = BTreeMap::new();
    for (tag, designs) in &report.selections {
        let method = tag.split('/').next().unwrap_or(tag).to_string();
        let m = out.entry(method).or_default();
        for d in designs.iter().skip(1) {
            *m.entry(d.clone()).or_default() += 1;
        }
    }
    out
}
