//! `expert all`: an expert and demonstrations for every design of some design files, and each design's random and
//! expert levels (`levels.json`).

use std::path::{Path, PathBuf};

use super::rollouts::rollouts;
use super::task::{set_design_keys, ExpertTask};
use super::train::train;
use super::write_atomic;
use serde_json::{json, Value};

/// `expert all`: see [`ExpertCommand::All`](super::ExpertCommand::All).
#[allow(clippy::too_many_arguments)]
pub(super) fn all_designs(
    task_name: &str,
    sets: &[PathBuf],
    out: &Path,
    steps: Option<u64>,
    config: Option<&Path>,
    n: usize,
    seed: u64,
    quiet: bool,
) -> Result<(), String> {
    let task = ExpertTask::parse(task_name)?;
    if n == 0 {
        return Err("--episodes: 0; it must be at least 1".into());
    }
    // (spec, folder name, disabled) for every design of every set.
    let mut designs = Vec::new();
    for set in sets {
        let stem = set.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let keyed = set_design_keys(task, set)?;
        for (key, disabled) in keyed {
            designs.push((format!("{}:{key}", set.display()), format!("{stem}-{key}"), disabled));
        }
    }
    let (experts, demos) = (out.join("experts"), out.join("demos"));
    std::fs::create_dir_all(&demos).map_err(|e| format!("--out: {}: {e}", demos.display()))?;
    let mut levels = serde_json::Map::new();
    let mut first_policy: Option<PathBuf> = None;
    let total = designs.iter().filter(|d| !d.2).count();
    for (done, (spec, name, _)) in designs.iter().filter(|d| !d.2).enumerate() {
        if !quiet {
            eprintln!("expert {}/{total}: {spec}", done + 1);
        }
        let dir = experts.join(name);
        let run = super::train::Run { seed, resume: true, max_updates: None, quiet: true, fixed_horizon: false };
        train(task_name, spec, &dir, steps, config, run)?;
        let policy = dir.join("policy.json");
        rollouts(&policy, task_name, spec, n, &demos.join(format!("{name}.jsonl")), None, false, seed)?;
        let curve = edirl_mdp::io::read_text(&dir.join("curve.csv")).map_err(|e| e.to_string())?;
        let rec: Value = edirl_mdp::io::read_json(&dir.join("train.json")).map_err(|e| e.to_string())?;
        let batch = rec["config"]["n_envs"].as_u64().unwrap_or(1) * rec["config"]["n_steps"].as_u64().unwrap_or(1);
        let (random, expert) = first_last_update_returns(&curve, batch)
            .ok_or_else(|| format!("{}: no finished episode in the first or last update", dir.display()))?;
        levels.insert(spec.clone(), json!({"random": random, "expert": expert}));
        first_policy.get_or_insert(policy);
    }
    let policy = first_policy.ok_or("--set: every design is disabled: no expert to train")?;
    for (spec, name, _) in designs.iter().filter(|d| d.2) {
        rollouts(&policy, task_name, spec, n, &demos.join(format!("{name}.jsonl")), None, false, seed)?;
    }
    write_atomic(&out.join("levels.json"), &serde_json::to_vec_pretty(&Value::Object(levels)).expect("serialises"))?;
    if !quiet {
        eprintln!("{}: {total} experts, demonstrations for {} designs, levels.json", out.display(), designs.len());
    }
    Ok(())
}

/// Mean return of the episodes that ended during the first and during the last update (`batch` steps each) of a
/// `curve.csv`.
fn first_last_update_returns(csv: &str, batch: u64) -> Option<(f64, f64)> {
    let rows: Vec<(u64, f64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            Some((it.next()?.parse().ok()?, it.next()?.parse().ok()?))
        })
        .collect();
    let last_step = rows.last()?.0;
    let end = last_step.div_ceil(batch) * batch;
    let mean = |v: Vec<f64>| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let first = mean(rows.iter().filter(|r| r.0 <= batch).map(|r| r.1).collect())?;
    let last = mean(rows.iter().filter(|r| r.0 > end.saturating_sub(batch)).map(|r| r.1).collect())?;
    Some((first, last))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_and_last_update_returns_by_hand() {
        let csv = "env_steps,episode_return,episode_length\n50,1,50\n100,3,50\n150,10,50\n250,20,50\n300,30,50\n";
        // Batches of 100 steps: update 1 ends episodes at 50 and 100, update 3 (201..=300) at 250 and 300.
        assert_eq!(first_last_update_returns(csv, 100), Some((2.0, 25.0)));
        assert_eq!(first_last_update_returns("env_steps,episode_return,episode_length\n", 100), None);
    }
}
