//! How good are the regret estimate's policies? For every finished `policy` unit of a store, the mean value of
//! its rollouts under its own reward (`Σ_t g(s_t)`, what ED's regret estimate compares), their true return and
//! the unit's cost, as CSV; then, for each (design, reward) trained both afresh and warm-started
//! (`inner_warm_start`), the paired comparison, per warm budget. Exact ties (a disabled design, where every
//! policy visits the same states) are left out of the comparison.
//!
//!     cargo run --release -p edirl-airl --example inner_policies -- RUN/units > policies.csv

use edirl_airl::ed::values;
use edirl_airl::LearnedReward;
use edirl_learn::trajectory;
use edirl_units::{Status, Store};
use std::collections::{BTreeMap, BTreeSet};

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

/// The mean and its standard error.
fn mean_se(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    if x.len() < 2 {
        return (m, f64::NAN);
    }
    let var = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

type Pairs = BTreeMap<(String, String), (Option<Row>, BTreeMap<u64, Row>)>;

fn run() -> Result<(), String> {
    let dir = std::env::args().nth(1).ok_or("usage: inner_policies STORE_DIR (a run's units/ folder)")?;
    let store = Store::open(&dir).map_err(|e| e.to_string())?;
    let mut rewards: BTreeMap<String, LearnedReward> = BTreeMap::new();
    // (design, reward unit) -> (cold, warm by budget); two cold budgets in one store are refused.
    let mut pairs: Pairs = BTreeMap::new();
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
        let key = reward_id.as_str().to_string();
        if !rewards.contains_key(&key) {
            let p = store.output(&reward_id, "reward.json").map_err(|e| e.to_string())?;
            rewards.insert(key.clone(), LearnedReward::load_json(&p)?);
        }
        let trajs = trajectory::read_jsonl(&store.output(&id, "trajectories.jsonl").map_err(|e| e.to_string())?)?;
        let vals = values(&rewards[&key], &trajs);
        let n = vals.len().max(1) as f64;
        let row = Row {
            value: vals.iter().sum::<f64>() / n,
            true_return: trajs.iter().map(|t| t.ret).sum::<f64>() / n,
            seconds: rec.seconds,
        };
        let design = spec.params["design"].as_str().unwrap_or("?").to_string();
        let warm = spec.inputs.contains_key("init");
        let steps = spec.params["ppo"]["total_timesteps"].as_u64().ok_or("a policy without ppo.total_timesteps")?;
        println!("{id},{design},{key},{warm},{steps},{},{},{:.1}", row.value, row.true_return, row.seconds);
        let slot = pairs.entry((design.clone(), key.clone())).or_default();
        if warm {
            slot.1.insert(steps, row);
        } else if slot.0.replace(row).is_some() {
            return Err(format!("two cold policies for design {design} and reward {key} (two inner_ppo budgets?)"));
        }
    }
    let budgets: BTreeSet<u64> = pairs.values().flat_map(|(_, w)| w.keys().copied()).collect();
    if budgets.is_empty() {
        eprintln!("no warm-started policy in this store");
    }
    for budget in budgets {
        compare(&pairs, budget);
    }
    Ok(())
}

fn compare(pairs: &Pairs, budget: u64) {
    let all: Vec<(&Row, &Row)> = pairs.values().filter_map(|(c, w)| Some((c.as_ref()?, w.get(&budget)?))).collect();
    let ties = all.iter().filter(|(c, w)| c.value == w.value).count();
    let both: Vec<(&Row, &Row)> = all.into_iter().filter(|(c, w)| c.value != w.value).collect();
    if both.is_empty() {
        eprintln!("warm budget {budget}: no (design, reward) trained both ways but exact ties ({ties})");
        return;
    }
    let n = both.len();
    let better = both.iter().filter(|(c, w)| w.value > c.value).count();
    // Each reward has a scale of its own: compare gaps relative to the cold policy's value.
    let mut rel: Vec<f64> = both.iter().map(|(c, w)| (w.value - c.value) / c.value.abs().max(1e-9)).collect();
    let (rel_mean, rel_se) = mean_se(&rel);
    rel.sort_by(f64::total_cmp);
    let true_gap: Vec<f64> = both.iter().map(|(c, w)| w.true_return - c.true_return).collect();
    let (tg_mean, tg_se) = mean_se(&true_gap);
    let secs = |warm: bool| both.iter().map(|p| if warm { p.1.seconds } else { p.0.seconds }).sum::<f64>() / n as f64;
    eprintln!("warm budget {budget}: {n} pairs (design, reward) trained both ways ({ties} exact ties left out)");
    eprintln!(
        "  warm value > cold in {better}; relative gap (warm - cold) / |cold|: mean {rel_mean:+.3} ± {rel_se:.3} (se), \
         median {:+.3}",
        rel[n / 2]
    );
    eprintln!("  true return, warm - cold: {tg_mean:+.3} ± {tg_se:.3} (se)");
    eprintln!("  mean unit seconds: cold {:.1}, warm {:.1} (each in its own sitting)", secs(false), secs(true));
}
