//! What would `v_star: best_known` have chosen? For every ED round of a finished `edirl continuous` run, the
//! regret estimate is recomputed from the policies the run trained (their rollouts in the store, scored under
//! every point estimate) under both rules for `V*_j` ([`VStar`]), with no new policy optimisation. The rule the
//! run used must reproduce its recorded regrets and choices (a check of this recomputation); the other rule's
//! choice is what that round would have picked given the same history. Only the first round where the two
//! differ is a clean comparison: after it, the histories diverge.
//!
//!     cargo run --release -p edirl-airl --example v_star -- RUN_DIR
//!
//! Prints one CSV row per (seed, round), then a summary on stderr. The inner minimum is the run's `policy_min`.

use edirl_airl::ed::{policy_regrets, policy_spec, values, AirlBelief};
use edirl_airl::experiment::Plan;
use edirl_airl::{LearnedReward, VStar, WarmStart};
use edirl_core::files::{read_json, read_json_lines};
use edirl_learn::trajectory;
use edirl_units::{Status, Store, UnitId};
use serde_json::Value;
use std::collections::HashMap;
use std::path::Path;

fn main() {
    if let Err(e) = run() {
        eprintln!("v_star: {e}");
        std::process::exit(2);
    }
}

fn run() -> Result<(), String> {
    let dir = std::env::args().nth(1).ok_or("usage: v_star RUN_DIR (an `edirl continuous` output folder)")?;
    let dir = Path::new(&dir);
    let store = Store::open(dir.join("units")).map_err(|e| e.to_string())?;
    let plan: Plan = read_json(&dir.join("plan.json")).map_err(|e| e.to_string())?;
    let report: Value = read_json(&dir.join("report.json")).map_err(|e| e.to_string())?;
    // Fields absent in older profiles take their defaults (afresh, the best guess's policy, the own-policy rule).
    let p = &plan.profile;
    let (inner_ppo, rollouts, warm, policy_min, run_rule) =
        (&p.inner_ppo, p.rollouts, p.inner_warm_start.clone(), p.policy_min, p.v_star);
    // The task as the units name it.
    let task = store
        .plan()
        .map_err(|e| e.to_string())?
        .iter()
        .find_map(|(_, s)| s.params.get("task").and_then(|t| t.as_str()).map(str::to_string))
        .ok_or("no unit names its task")?;
    // The designer's policy units, rebuilt as it builds them (`policy_spec`): warm-started where the profile asks
    // for it, unless the reward's generator ran in a disabled design (then the cold spec is the one in the store).
    let policy = |design: &str, reward: &UnitId, seed: u64| -> Result<UnitId, String> {
        let spec = |w: Option<&WarmStart>| policy_spec(&task, design, reward, inner_ppo, rollouts, seed, w).id();
        [warm.as_ref().map(|w| spec(Some(w))), Some(spec(None))]
            .into_iter()
            .flatten()
            .find(|id| store.done_record(id).is_some_and(|r| r.status == Status::Ok))
            .ok_or_else(|| format!("no finished policy for design {design} and reward {reward}"))
    };
    let mut rewards: HashMap<UnitId, LearnedReward> = HashMap::new();

    let candidates = report["candidates"].as_object().ok_or("report.json has no candidates (no ED run?)")?;
    println!("seed,round,candidates,recorded,own,best_known,negative_own,run_rule_matches_record,max_regret_diff");
    let (mut rounds, mut differ, mut negative_rounds, mut first_diff) = (0, 0, 0, Vec::new());
    for (tag, by_round) in candidates {
        let seed_dir = dir.join(tag);
        let seed: u64 = tag
            .rsplit("seed-")
            .next()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| format!("report.json: candidates key {tag:?} is not METHOD/seed-N"))?;
        let lines: Vec<Value> = read_json_lines(&seed_dir.join("rounds.jsonl")).map_err(|e| e.to_string())?;
        let beliefs: Vec<(String, AirlBelief)> = lines
            .into_iter()
            .map(|v| {
                let b: AirlBelief = serde_json::from_value(v["belief"].clone()).map_err(|e| e.to_string())?;
                Ok((v["design"].as_str().unwrap_or("?").to_string(), b))
            })
            .collect::<Result<_, String>>()?;
        let mut diverged = false;
        let mut rounds_sorted: Vec<(usize, &Value)> = by_round
            .as_object()
            .ok_or("candidates")?
            .iter()
            .map(|(r, c)| match r.parse::<usize>() {
                Ok(n) if n >= 2 => Ok((n, c)),
                _ => Err(format!("report.json: {tag}: round {r:?} is not a design round (2, 3, ...)")),
            })
            .collect::<Result<_, _>>()?;
        rounds_sorted.sort_by_key(|(r, _)| *r);
        for (round, cands) in rounds_sorted {
            let (recorded, _) = &beliefs.get(round - 1).ok_or(format!("{tag}: no round {round} in rounds.jsonl"))?;
            let (_, belief) = &beliefs[round - 2]; // the belief the round's designer saw
            let best = belief.best.clone().ok_or("a belief without a best guess")?;
            let cands = cands.as_array().ok_or("candidates")?;
            let mut vals = Vec::new();
            for c in cands {
                let design = c["design"].as_str().ok_or("a candidate without a design")?;
                let mut per_policy = Vec::new();
                for reward in std::iter::once(&best).chain(&belief.estimates) {
                    let id = policy(design, reward, seed)?;
                    let trajs =
                        trajectory::read_jsonl(&store.output(&id, "trajectories.jsonl").map_err(|e| e.to_string())?)?;
                    let mut under = Vec::new();
                    for est in &belief.estimates {
                        if !rewards.contains_key(est) {
                            let p = store.output(est, "reward.json").map_err(|e| e.to_string())?;
                            rewards.insert(est.clone(), LearnedReward::load_json(&p)?);
                        }
                        under.push(values(&rewards[est], &trajs));
                    }
                    per_policy.push(under);
                }
                vals.push(per_policy);
            }
            let argmax = |r: &[(Vec<f64>, f64, usize)]| {
                r.iter().enumerate().fold(0, |bi, (i, c)| if c.1 > r[bi].1 { i } else { bi })
            };
            // The run's own inner minimum (`policy_min`), under either V* rule.
            let own = policy_regrets(&vals, policy_min, VStar::Own);
            let best_known = policy_regrets(&vals, policy_min, VStar::BestKnown);
            let ran = if run_rule == VStar::Own { &own } else { &best_known };
            let diff = ran
                .iter()
                .zip(cands)
                .map(|(o, c)| (o.1 - c["regret"].as_f64().unwrap_or(f64::NAN)).abs())
                .fold(0.0, f64::max);
            let name = |i: usize| cands[i]["design"].as_str().unwrap_or("?").to_string();
            let (o, b) = (name(argmax(&own)), name(argmax(&best_known)));
            let negative = own.iter().filter(|c| c.1 < 0.0).count();
            let matches = if run_rule == VStar::Own { o == *recorded } else { b == *recorded };
            println!("{tag},{round},{},{recorded},{o},{b},{negative},{matches},{diff:.2e}", cands.len());
            rounds += 1;
            differ += usize::from(o != b);
            negative_rounds += usize::from(negative > 0);
            if o != b && !diverged {
                diverged = true;
                first_diff.push(format!("{tag} round {round}: own {o}, best_known {b}"));
            }
        }
    }
    eprintln!("{rounds} ED rounds: best_known picks another design in {differ}; own regrets < 0 in {negative_rounds}");
    for d in &first_diff {
        eprintln!("  first difference: {d}");
    }
    Ok(())
}
