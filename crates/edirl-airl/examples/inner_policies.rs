//! How good are the regret estimate's policies? For every finished `policy` unit of a store, the mean value of
//! its rollouts under its own reward (`Σ_t g(s_t)`, what ED's regret estimate compares), their true return and
//! the unit's cost, as CSV; then, for each (design, reward) trained both afresh and warm-started
//! (`inner_warm_start`), the paired comparison.
//!
//!     cargo run --release -p edirl-airl --example inner_policies -- RUN/units > policies.csv

use edirl_airl::ed::values;
use edirl_airl::LearnedReward;
use edirl_learn::trajectory;
use edirl_units::{Status, Store};
use std::collections::BTreeMap;

fn main() {
    if let Err(e) = run() {
        eprintln!("inner_policies: {e}");
        std::process::exit(2);
    }
}

struct Row {
    value: f64,
    true_return: f64,
    seconds: f64,
}

fn run() -> Result<(), String> {
    let dir = std::env::args().nth(1).ok_or("usage: inner_policies STORE_DIR (a run's units/ folder)")?;
    let store = Store::open(&dir).map_err(|e| e.to_string())?;
    let mut rewards: BTreeMap<String, LearnedReward> = BTreeMap::new();
    // (design, reward unit) -> (cold, warm)
    let mut pairs: BTreeMap<(String, String), (Option<Row>, Option<Row>)> = BTreeMap::new();
    println!("unit,design,reward,warm,total_timesteps,value,true_return,seconds");
    for (id, spec) in store.plan().map_err(|e| e.to_string())? {
        if spec.kind != "policy" {
            continue;
        }
        let Some(rec) = store.done_record(&id) else { continue };
        if rec.status != Status::Ok {
            continue;
        }
        let reward_id = spec.inputs["reward"].unit_id().ok_or("a policy's reward is not a unit")?.clone();
        if !rewards.contains_key(reward_id.as_str()) {
            let p = store.output(&reward_id, "reward.json").map_err(|e| e.to_string())?;
            rewards.insert(reward_id.as_str().to_string(), LearnedReward::load_json(&p)?);
        }
        let trajs = trajectory::read_jsonl(&store.output(&id, "trajectories.jsonl").map_err(|e| e.to_string())?)?;
        let vals = values(&rewards[reward_id.as_str()], &trajs);
        let n = vals.len().max(1) as f64;
        let row = Row {
            value: vals.iter().sum::<f64>() / n,
            true_return: trajs.iter().map(|t| t.ret).sum::<f64>() / n,
            seconds: rec.seconds,
        };
        let design = spec.params["design"].as_str().unwrap_or("?").to_string();
        let warm = spec.inputs.contains_key("init");
        println!(
            "{id},{design},{reward_id},{warm},{},{},{},{:.1}",
            spec.params["ppo"]["total_timesteps"], row.value, row.true_return, row.seconds
        );
        let slot = pairs.entry((design, reward_id.as_str().to_string())).or_default();
        if warm {
            slot.1 = Some(row);
        } else {
            slot.0 = Some(row);
        }
    }
    let both: Vec<(&Row, &Row)> = pairs.values().filter_map(|(c, w)| Some((c.as_ref()?, w.as_ref()?))).collect();
    if both.is_empty() {
        eprintln!("no (design, reward) trained both afresh and warm-started");
        return Ok(());
    }
    let n = both.len() as f64;
    let better = both.iter().filter(|(c, w)| w.value >= c.value).count();
    // Each reward has a scale of its own: compare gaps relative to the cold policy's value.
    let mut rel: Vec<f64> = both.iter().map(|(c, w)| (w.value - c.value) / c.value.abs().max(1e-9)).collect();
    rel.sort_by(f64::total_cmp);
    let mean =
        |f: &dyn Fn(&Row) -> f64, warm: bool| both.iter().map(|p| f(if warm { p.1 } else { p.0 })).sum::<f64>() / n;
    eprintln!("{} pairs (design, reward) trained both ways:", both.len());
    eprintln!(
        "  warm value >= cold value in {better}; median relative gap (warm - cold) / |cold| {:+.3}",
        rel[rel.len() / 2]
    );
    eprintln!(
        "  mean true return: cold {:.3}, warm {:.3}; mean unit seconds: cold {:.1}, warm {:.1}",
        mean(&|r| r.true_return, false),
        mean(&|r| r.true_return, true),
        mean(&|r| r.seconds, false),
        mean(&|r| r.seconds, true)
    );
    Ok(())
}
