//! The single-step commands: solve, demo, birl, design.

use crate::progress::Bar;
use crate::{flags, print_json, Global};
use anyhow::{anyhow, bail, Result};
use clap::{Args, ValueEnum};
use edirl_birl::likelihood::Likelihood;
use edirl_birl::mcmc::run_birl;
use edirl_birl::prior::{MoveKind, Proposal};
use edirl_birl::trajectory::validate_trajectories;
use edirl_birl::{seed, write_trajectories, Belief, BetaInference, BirlConfig, BoltzmannExpert, Prior};
use edirl_design::exhaustive::exhaustive_search;
use edirl_design::limits;
use edirl_design::{
    bayesian_regret, extended_value_iteration, score_candidates, EviOptions, PolishOptions, RegretOptions,
};
use edirl_envset::{load_env_set, EnvId, EnvironmentSet};
use edirl_mdp::io::{load_mdp, read_json, write_json_atomic};
use edirl_mdp::{solve as solve_mdp, value_at_init, Mdp, Transitions, ViOptions};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Args)]
pub struct SolveArgs {
    /// MDP file (JSON, see docs/formats.md); must contain a reward.
    pub mdp: PathBuf,
    /// Value-iteration tolerance on the sup-norm change of a sweep, in [1e-14, 1].
    #[arg(long, default_value_t = 1e-10, value_parser = flags::tol, allow_negative_numbers = true)]
    pub tol: f64,
}

#[derive(Serialize)]
struct SolveOut {
    values: Vec<f64>,
    q: Vec<Vec<f64>>,
    policy: Vec<usize>,
    value_at_initial: f64,
    sweeps: usize,
    converged: bool,
}

pub fn solve(a: SolveArgs, g: Global) -> Result<()> {
    let m = load_mdp(&a.mdp, true)?;
    let sol = solve_mdp(&m.transitions, &m.reward, m.gamma, ViOptions::with_tol(a.tol));
    let na = m.n_actions();
    let out = SolveOut {
        value_at_initial: value_at_init(&sol.values, &m.initial),
        q: sol.q.chunks(na).map(|c| c.to_vec()).collect(),
        values: sol.values,
        policy: sol.policy,
        sweeps: sol.stats.sweeps,
        converged: sol.stats.converged,
    };
    if g.json {
        return print_json(&out);
    }
    println!("{} states, {} actions, gamma {}: {} sweeps", m.n_states(), na, m.gamma, out.sweeps);
    println!("{:>6} {:>12} {:>7}", "state", "V*", "action");
    for (s, (v, p)) in out.values.iter().zip(&out.policy).enumerate() {
        println!("{s:>6} {v:>12.6} {p:>7}");
    }
    println!("value at the initial distribution: {:.6}", out.value_at_initial);
    Ok(())
}

/// Where demonstrations are recorded or interpreted: an MDP's own dynamics, or members of an environment set.
pub struct Envs {
    pub mdp: Mdp,
    pub set: Option<EnvironmentSet>,
}

impl Envs {
    pub fn load(mdp: &Path, set: Option<&Path>, reward_required: bool) -> Result<Self> {
        let m = load_mdp(mdp, reward_required)?;
        let s = match set {
            Some(p) => {
                let s = load_env_set(p)?;
                if s.n_states() != m.n_states() || s.n_actions() != m.n_actions() {
                    bail!(
                        "{}: the set has {} states x {} actions but the MDP {} has {} x {}",
                        p.display(),
                        s.n_states(),
                        s.n_actions(),
                        mdp.display(),
                        m.n_states(),
                        m.n_actions()
                    );
                }
                Some(s)
            }
            None => None,
        };
        Ok(Envs { mdp: m, set: s })
    }

    /// The transition function of an environment id. Without a set, only `base` (the MDP's own dynamics).
    pub fn resolve(&self, id: &EnvId) -> std::result::Result<Arc<Transitions>, String> {
        match &self.set {
            Some(s) => s.resolve(id).map_err(|e| e.to_string()),
            None if id.0 == "base" => Ok(Arc::new(self.mdp.transitions.clone())),
            None => Err(format!("unknown environment id `{id}` (without --env-set only `base` exists)")),
        }
    }
}

#[derive(Args)]
pub struct DemoArgs {
    /// MDP file with the expert's (true) reward.
    pub mdp: PathBuf,
    /// Environment set the environment id refers to.
    #[arg(long)]
    pub env_set: Option<PathBuf>,
    /// Environment to demonstrate in (default: the base).
    #[arg(long)]
    pub env: Option<String>,
    /// Number of trajectories, 1..=100000.
    #[arg(short, long, default_value_t = 2, value_parser = flags::count(limits::MAX_TRAJECTORIES))]
    pub n: usize,
    /// Expert inverse temperature, in (0, 1e6].
    #[arg(long, default_value_t = 30.0, value_parser = flags::beta, allow_negative_numbers = true)]
    pub beta: f64,
    /// Steps per trajectory, 1..=100000 (and at most 10^8 steps in all).
    #[arg(long, default_value_t = 18, value_parser = flags::count(limits::MAX_HORIZON))]
    pub horizon: usize,
    /// Output file (JSON Lines); standard output if absent.
    #[arg(short, long)]
    pub out: Option<PathBuf>,
}

pub fn demo(a: DemoArgs, g: Global) -> Result<()> {
    limits::check_demo_steps("-n, --horizon", 1, a.n, a.n, a.horizon).map_err(|e| anyhow!(e))?;
    let envs = Envs::load(&a.mdp, a.env_set.as_deref(), true)?;
    let id = match (&a.env, &envs.set) {
        (Some(e), _) => EnvId(e.clone()),
        (None, Some(s)) => s.base_id(),
        (None, None) => EnvId("base".into()),
    };
    let t = envs.resolve(&id).map_err(|e| anyhow!("--env: {e}"))?;
    let expert = BoltzmannExpert { beta: a.beta, horizon: a.horizon };
    let mut rng = seed::rng(g.seed, 0);
    let m = &envs.mdp;
    let trajs = expert.demonstrate(&id, &t, &m.reward, m.gamma, &m.initial, a.n, &mut rng);
    match &a.out {
        Some(p) => {
            write_trajectories(p, &trajs)?;
            if !g.quiet {
                eprintln!("wrote {} trajectories in `{id}` to {}", trajs.len(), p.display());
            }
        }
        None => print!("{}", edirl_birl::trajectory::to_jsonl(&trajs)),
    }
    Ok(())
}

#[derive(Clone, Copy, ValueEnum)]
pub enum PriorKind {
    Uniform,
    Gaussian,
}

#[derive(Args)]
pub struct BirlArgs {
    /// MDP file: the base dynamics, discount and initial distribution (its reward, if any, is ignored).
    pub mdp: PathBuf,
    /// Demonstrations (JSON Lines), each tagged with its environment id.
    #[arg(long)]
    pub demos: PathBuf,
    /// Environment set the demonstrations' ids refer to.
    #[arg(long)]
    pub env_set: Option<PathBuf>,
    /// Inverse temperature of the likelihood, in (0, 1e6].
    #[arg(long, default_value_t = 20.0, value_parser = flags::beta, allow_negative_numbers = true)]
    pub beta: f64,
    /// Infer the expert's inverse temperature too, with a uniform prior on LO:HI.
    #[arg(long, value_name = "LO:HI")]
    pub infer_beta: Option<String>,
    /// Steps per chain after burn-in, 1..=10^9.
    #[arg(long, default_value_t = 5000, value_parser = flags::count(limits::MAX_MCMC_STEPS))]
    pub steps: usize,
    /// Burn-in steps per chain (step size adapts here only), 0..=10^9.
    #[arg(long, default_value_t = 5000, value_parser = flags::count0(limits::MAX_MCMC_STEPS))]
    pub burn_in: usize,
    /// Chains, 1..=1024.
    #[arg(long, default_value_t = 2, value_parser = flags::count(limits::MAX_CHAINS))]
    pub chains: usize,
    /// Keep every THIN-th step (at most 10^6 samples are kept over all chains).
    #[arg(long, default_value_t = 1, value_parser = flags::count(limits::MAX_MCMC_STEPS))]
    pub thin: usize,
    #[arg(long, value_enum, default_value_t = PriorKind::Uniform)]
    pub prior: PriorKind,
    /// Uniform prior bounds / Gaussian prior mean and standard deviation.
    #[arg(long, default_value_t = 0.0, value_parser = flags::finite, allow_negative_numbers = true)]
    pub prior_lo: f64,
    #[arg(long, default_value_t = 1.0, value_parser = flags::finite, allow_negative_numbers = true)]
    pub prior_hi: f64,
    #[arg(long, default_value_t = 0.0, value_parser = flags::finite, allow_negative_numbers = true)]
    pub prior_mean: f64,
    #[arg(long, default_value_t = 1.0, value_parser = flags::positive, allow_negative_numbers = true)]
    pub prior_sd: f64,
    /// Initial proposal step.
    #[arg(long, default_value_t = 0.1, value_parser = flags::positive, allow_negative_numbers = true)]
    pub step: f64,
    /// Grid (+-step) instead of Gaussian moves. Lattice-restricted: samples the posterior restricted to the
    /// lattice the start and the adapted step define, not the continuous prior's.
    #[arg(long, conflicts_with = "gaussian_moves")]
    pub grid_moves: bool,
    /// Gaussian moves reflected at the prior's bounds (the default; kept for old scripts).
    #[arg(long, hide = true)]
    pub gaussian_moves: bool,
    /// Write the posterior samples here (JSON `{"samples": [[...], ...]}`; input of `edirl design`).
    #[arg(long)]
    pub samples_out: Option<PathBuf>,
    /// Write the summary here (JSON).
    #[arg(short, long)]
    pub out: Option<PathBuf>,
}

pub fn parse_range(s: &str, flag: &str) -> Result<(f64, f64)> {
    let (a, b) = s.split_once(':').ok_or_else(|| anyhow!("{flag}: expected LO:HI, got `{s}`"))?;
    let lo: f64 = a.trim().parse().map_err(|_| anyhow!("{flag}: `{a}` is not a number"))?;
    let hi: f64 = b.trim().parse().map_err(|_| anyhow!("{flag}: `{b}` is not a number"))?;
    Ok((lo, hi))
}

/// A [`limits::validate_birl`] message with the config field replaced by the flag that set it.
fn birl_flag(e: &str) -> String {
    let (field, rest) = e.split_once(':').unwrap_or(("", e));
    let flag = match field {
        "beta" => "--beta",
        "chains" => "--chains",
        "steps" => "--steps",
        "burn_in" => "--burn-in",
        "thin" => "--thin",
        "prior" => "--prior-lo, --prior-hi, --prior-mean, --prior-sd",
        "prior.lo" => "--prior-lo",
        "prior.hi" => "--prior-hi",
        "prior.mean" => "--prior-mean",
        "prior.sd" => "--prior-sd",
        "infer_beta.hi" => "--infer-beta",
        "proposal.step" => "--step",
        "infer_beta" => "--infer-beta",
        _ => return e.to_string(),
    };
    format!("{flag}:{rest}")
}

pub fn birl(a: BirlArgs, g: Global) -> Result<()> {
    let prior = match a.prior {
        PriorKind::Uniform => Prior::Uniform { lo: a.prior_lo, hi: a.prior_hi },
        PriorKind::Gaussian => Prior::Gaussian { mean: a.prior_mean, sd: a.prior_sd },
    };
    let infer_beta = match &a.infer_beta {
        Some(s) => {
            let (lo, hi) = parse_range(s, "--infer-beta")?;
            Some(BetaInference { lo, hi, step: (hi - lo) / 20.0, move_prob: 0.2 })
        }
        None => None,
    };
    let cfg = BirlConfig {
        beta: a.beta,
        prior,
        proposal: Proposal {
            kind: if a.grid_moves { MoveKind::Grid } else { MoveKind::Gaussian },
            step: a.step,
            ..Default::default()
        },
        burn_in: a.burn_in,
        steps: a.steps,
        thin: a.thin,
        chains: a.chains,
        infer_beta,
        ..Default::default()
    };
    limits::validate_birl(&cfg).map_err(|e| anyhow!("{}", birl_flag(&e)))?;
    // Files are read only once the flags are known to be good.
    let envs = Envs::load(&a.mdp, a.env_set.as_deref(), false)?;
    let (trajs, lines) = edirl_birl::trajectory::read_trajectories_numbered(&a.demos)?;
    let (ns, na) = (envs.mdp.n_states(), envs.mdp.n_actions());
    validate_trajectories(&a.demos, &trajs, Some(&lines), ns, na, |id| envs.resolve(id).map(|_| ()))?;
    if trajs.is_empty() && !g.quiet {
        eprintln!("note: {} holds no trajectories; sampling the prior", a.demos.display());
    }
    let lik = Likelihood::new(envs.mdp.gamma, ns, na, &trajs, |id| envs.resolve(id))
        .map_err(|e| anyhow!("{}: {e}", a.demos.display()))?;
    let bar = Bar::new((cfg.chains * (cfg.burn_in + cfg.steps)) as u64, "MCMC", g.quiet || g.json);
    let res = run_birl(&lik, &cfg, None, g.seed, &bar).map_err(|e| anyhow!("{e}"))?;
    bar.finish();
    if let Some(p) = &a.samples_out {
        write_json_atomic(p, &res.belief)?;
    }
    if let Some(p) = &a.out {
        write_json_atomic(p, &res.summary)?;
    }
    if g.json {
        return print_json(&res.summary);
    }
    let s = &res.summary;
    println!(
        "{} trajectories in {} environments; {} samples from {} chains; acceptance {:.3}, max R-hat {:.3}, min ESS {:.0}",
        trajs.len(),
        lik.envs.len(),
        s.n_samples,
        s.n_chains,
        s.acceptance,
        s.rhat_max,
        s.ess_min
    );
    if let Some(b) = s.beta_mean {
        println!("inverse temperature: {b:.2} +- {:.2}", s.beta_sd.unwrap_or(0.0));
    }
    println!("{:>6} {:>8} {:>8} {:>8}", "state", "mean", "sd", "MAP");
    for st in 0..ns {
        println!("{st:>6} {:>8.3} {:>8.3} {:>8.3}", s.mean[st], s.sd[st], s.map[st]);
    }
    Ok(())
}

#[derive(Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum DesignMethod {
    /// Extended value iteration for structured sets, scoring for candidate sets.
    Auto,
    /// Extended value iteration (structured sets only).
    Evi,
    /// Score every candidate (or --subset of them).
    Score,
    /// Brute force over every member of a tiny structured set.
    Exhaustive,
}

#[derive(Args)]
pub struct DesignArgs {
    /// MDP file: discount and initial distribution.
    pub mdp: PathBuf,
    #[arg(long)]
    pub env_set: PathBuf,
    /// Posterior samples (JSON `{"samples": [[...], ...]}`, as written by `edirl birl --samples-out`).
    #[arg(long)]
    pub belief: PathBuf,
    /// Use this many samples, evenly spaced (all by default, and all if the file holds fewer); at least 1.
    #[arg(long, value_parser = flags::count(limits::MAX_KEPT_SAMPLES))]
    pub samples: Option<usize>,
    #[arg(long, value_enum, default_value_t = DesignMethod::Auto)]
    pub method: DesignMethod,
    /// Score a random subset of this many candidates (candidate sets), or this many random members (structured
    /// sets with --method score, default 100); 1..=10000.
    #[arg(long, value_parser = flags::count(limits::MAX_CANDIDATES))]
    pub subset: Option<usize>,
    /// Value-iteration tolerance of the regret computations, in [1e-14, 1].
    #[arg(long, default_value_t = 1e-7, value_parser = flags::tol, allow_negative_numbers = true)]
    pub tol: f64,
    /// Extended VI only, without the polish step (local search over single-state changes by exact regret).
    #[arg(long)]
    pub no_polish: bool,
}

#[derive(Serialize)]
struct DesignOut {
    env: EnvId,
    regret: f64,
    base_regret: f64,
    method: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    extended_vi: Option<edirl_design::EviResult>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    scores: Vec<edirl_design::Scored>,
}

pub fn load_belief(path: &Path, n_states: usize) -> Result<Belief> {
    // Deserialising checks the samples (at least one, equal lengths, finite values).
    let b: Belief = read_json(path)?;
    if b.n_states() != n_states {
        bail!("{}: samples[0]: expected {n_states} values (one per state), found {}", path.display(), b.n_states());
    }
    Ok(b)
}

pub fn design(a: DesignArgs, g: Global) -> Result<()> {
    let envs = Envs::load(&a.mdp, Some(&a.env_set), false)?;
    let set = envs.set.as_ref().expect("loaded");
    let m = &envs.mdp;
    let mut belief = load_belief(&a.belief, m.n_states())?;
    if let Some(k) = a.samples {
        belief = belief.subsample(k);
    }
    let opts = RegretOptions { vi_tol: a.tol };
    let base = envs.resolve(&set.base_id()).map_err(|e| anyhow!(e))?;
    let base_regret = bayesian_regret(&base, &belief, m.gamma, &m.initial, opts).regret;
    let mut out = DesignOut {
        env: set.base_id(),
        regret: base_regret,
        base_regret,
        method: "",
        extended_vi: None,
        scores: vec![],
    };
    let set_path = a.env_set.display().to_string();
    match (a.method, set) {
        (DesignMethod::Auto | DesignMethod::Evi, EnvironmentSet::Structured(s)) => {
            let r = extended_value_iteration(
                s,
                &belief,
                m.gamma,
                &m.initial,
                EviOptions {
                    regret: opts,
                    polish: if a.no_polish { PolishOptions::OFF } else { PolishOptions::default() },
                    ..Default::default()
                },
            );
            out.env = r.id.clone();
            out.regret = r.regret;
            out.method = "extended_vi";
            out.extended_vi = Some(r);
        }
        (DesignMethod::Evi, EnvironmentSet::Candidates(_)) => {
            bail!("{set_path}: --method evi needs a structured set (kind `structured`); use --method score")
        }
        (DesignMethod::Exhaustive, EnvironmentSet::Structured(s)) => {
            let best = exhaustive_search(s, &belief, m.gamma, &m.initial, opts, 1_000_000).ok_or_else(|| {
                anyhow!("{set_path}: too many environments for --method exhaustive (10^{:.1})", s.log10_size())
            })?;
            out.env = best.id;
            out.regret = best.regret;
            out.method = "exhaustive";
        }
        (_, set) => {
            let mut rng = seed::rng(g.seed, 1);
            let envs_list: Vec<(EnvId, Arc<Transitions>)> = match set {
                EnvironmentSet::Candidates(c) => {
                    let idx = match a.subset {
                        Some(k) => c.sample_subset(&mut rng, k),
                        None => (0..c.len()).collect(),
                    };
                    idx.iter().map(|&i| (c.candidates()[i].id.clone(), c.candidates()[i].transitions.clone())).collect()
                }
                EnvironmentSet::Structured(s) => {
                    // Scoring a structured set: the base plus random members.
                    let k = a.subset.unwrap_or(100);
                    let mut v = vec![(s.id_of(&s.base()), base.clone())];
                    for _ in 1..k {
                        let c = s.random(&mut rng);
                        v.push((s.id_of(&c), Arc::new(s.compose(&c).map_err(|e| anyhow!("{e}"))?)));
                    }
                    v
                }
            };
            let refs: Vec<(EnvId, &Transitions)> = envs_list.iter().map(|(i, t)| (i.clone(), &**t)).collect();
            let bar = Bar::new(refs.len() as u64, "candidates", g.quiet || g.json);
            let (scored, best) = score_candidates(&refs, &belief, m.gamma, &m.initial, opts, &bar);
            bar.finish();
            out.env = scored[best].id.clone();
            out.regret = scored[best].regret;
            out.method = "score";
            out.scores = scored;
        }
    }
    if g.json {
        return print_json(&out);
    }
    println!(
        "chosen environment: {}\nBayesian regret: {:.6} (base environment: {:.6}; method {}; {} samples)",
        out.env,
        out.regret,
        out.base_regret,
        out.method,
        belief.len()
    );
    Ok(())
}
