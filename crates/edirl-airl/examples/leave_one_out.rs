//! Does AIRL-ME learn from the designs it is shown? For every run of one method (DR-AIRL or ED-AIRL) in a
//! `continuous` output folder, and every design the run chose after the base: the run's final AIRL-ME reward
//! scored on that design, against AIRL-ME on the same demonstrations *without* that design's (leave one out),
//! scored there by the same evaluation (the run's own evaluation spec and seed: common random numbers, so the two
//! scores differ by the reward alone). The gain `full − loo` is what the design's demonstrations taught the
//! learner about that design. The AIRL baseline's score there (it never saw the design) is printed beside, and
//! the same difference on three control designs that neither reward saw (`test:0-2`), which measures what
//! removing a design does elsewhere and the AIRL-ME seed's noise: the gain at the left-out design minus the
//! control gain is what is specific to that design.
//!
//! The first call adds the leave-one-out AIRL-ME units and their evaluations to the folder's plan; `edirl units
//! run` runs them; a second call, once they are done, prints the table (CSV on stdout, the summary on stderr).
//! Only the learner's own data and the run's evaluation are used; the leave-one-out AIRL-ME seed is derived from
//! the full run's, so it is another draw of the same method. The AIRL-ME seed's noise is large (a whole run moves
//! by tens of points), so `REPLICATES` (default 1) trains each reward that many times, the full one with
//! `REPLICATES - 1` more seeds beside the run's own, and compares the means.
//!
//!     cargo run --release -p edirl-airl --example leave_one_out -- RUN dr [3] # plans (and prints what is done)
//!     edirl units run RUN --jobs 2                                            # the `mujoco` build of edirl
//!     cargo run --release -p edirl-airl --example leave_one_out -- RUN dr     # the table

use std::collections::HashMap;

use edirl_units::{InputRef, Status, Store, UnitId, UnitSpec};
use serde_json::Value;

/// Designs neither reward saw (test designs), where removing a design's demonstrations should matter only through
/// the other designs' share of the loss and the AIRL-ME seed: the gain there is the control.
const CONTROL: [&str; 3] = ["test:0", "test:1", "test:2"];

fn main() {
    if let Err(e) = run() {
        eprintln!("leave_one_out: {e}");
        std::process::exit(2);
    }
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

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: leave_one_out RUN METHOD [REPLICATES] (RUN: a `continuous` output folder; METHOD: dr or \
                 ed; REPLICATES: seeds of each reward, 1-20, default 1)";
    let dir = std::path::PathBuf::from(args.next().ok_or(usage)?);
    let method = args.next().ok_or(usage)?;
    let replicates: usize = match args.next() {
        None => 1,
        Some(a) => a.parse().ok().filter(|r| (1..=20).contains(r)).ok_or(usage)?,
    };
    let report_path = dir.join("report.json");
    let report: Value = edirl_core::files::read_json(&report_path).map_err(|e| e.to_string())?;
    let store = Store::open(dir.join("units")).map_err(|e| e.to_string())?;
    let plan: HashMap<UnitId, UnitSpec> = store.plan().map_err(|e| e.to_string())?.into_iter().collect();
    let field = |v: &Value, k: &str| v.get(k).cloned().ok_or_else(|| format!("{}: no `{k}`", report_path.display()));
    let levels = field(&report, "levels")?;
    let runs = field(&report, "runs")?;
    let runs = runs.as_array().ok_or("report.json: `runs` is not a list")?;
    let budget = runs.iter().filter_map(|r| r["demos"].as_u64()).max().ok_or("report.json: no runs")?;
    // A run's score per design, from the report (demo and test sets).
    let scores = |r: &Value| -> HashMap<String, f64> {
        let mut m = HashMap::new();
        for set in ["demo", "test"] {
            for x in r["sets"][set].as_array().into_iter().flatten() {
                if let (Some(d), Some(s)) = (x[0].as_str(), x[2].as_f64()) {
                    m.insert(d.to_string(), s);
                }
            }
        }
        m
    };
    let airl: HashMap<u64, HashMap<String, f64>> = runs
        .iter()
        .filter(|r| r["method"] == "airl" && r["demos"].as_u64() == Some(budget))
        .filter_map(|r| Some((r["seed"].as_u64()?, scores(r))))
        .collect();
    // The evaluate unit of a reward at a design.
    let eval_of = |reward: &UnitId, design: &str| {
        plan.iter().find(|(_, s)| {
            s.kind == "evaluate"
                && s.params["design"] == design
                && s.inputs.get("reward").and_then(|i| i.unit_id()) == Some(reward)
        })
    };
    let score_of = |id: &UnitId, design: &str| -> Result<Option<f64>, String> {
        let Some(rec) = store.done_record(id) else { return Ok(None) };
        if rec.status != Status::Ok {
            return Err(format!("unit {id} failed"));
        }
        let r = rec
            .result
            .as_ref()
            .and_then(|v| v["train_return"].as_f64())
            .ok_or_else(|| format!("unit {id}: no train_return"))?;
        let (lo, hi) = (levels[design]["random"].as_f64(), levels[design]["expert"].as_f64());
        let (lo, hi) = lo.zip(hi).ok_or_else(|| format!("report.json: no levels for {design}"))?;
        Ok(Some(100.0 * (r - lo) / (hi - lo)))
    };

    // The units this call added to the plan (a set: a control's evaluation serves every pair of its run).
    let (mut added, mut waiting) = (std::collections::HashSet::new(), 0usize);
    // (seed, design, full, leave-one-out, AIRL there, the mean gain on the control designs), replicate means
    let mut rows: Vec<(u64, String, f64, f64, Option<f64>, f64)> = Vec::new();
    println!("seed,design,full,leave_one_out,gain,airl,control_gain,replicates");
    for r in runs.iter().filter(|r| r["method"] == method.as_str() && r["demos"].as_u64() == Some(budget)) {
        let seed = r["seed"].as_u64().ok_or("report.json: a run without a seed")?;
        let unit =
            UnitId::parse(r["unit"].as_str().ok_or("report.json: a run without a unit")?).map_err(|e| e.to_string())?;
        let spec = plan.get(&unit).ok_or_else(|| format!("unit {unit} is not in the plan"))?;
        let designs: Vec<String> = spec.params["designs"]
            .as_array()
            .ok_or_else(|| format!("unit {unit}: no designs"))?
            .iter()
            .filter_map(|d| d.as_str().map(String::from))
            .collect();
        let full_scores = scores(r);
        // The full reward: the run's own AIRL-ME, then `replicates - 1` more draws of its seed (shared by the
        // run's pairs).
        let mut fulls = vec![unit.clone()];
        for k in 1..replicates {
            let mut f = spec.clone();
            f.seed = edirl_core::seed::derive(spec.seed, 0x2_0000_u64 + k as u64);
            let id = store.add(&f).map_err(|e| e.to_string())?;
            if !plan.contains_key(&id) {
                added.insert(id.clone());
            }
            fulls.push(id);
        }
        for j in 1..designs.len() {
            let d = &designs[j];
            // A disabled design is not scored.
            let Some(full_eval) = eval_of(&unit, d) else { continue };
            // The left-out design, then the control designs (which neither reward saw): the run's own
            // evaluation specs, so every reward is scored with the same evaluation seed.
            let evals: Vec<(&UnitId, &UnitSpec)> =
                std::iter::once(full_eval).chain(CONTROL.iter().filter_map(|c| eval_of(&unit, c))).collect();
            if evals.len() != 1 + CONTROL.len() {
                return Err(format!("run {unit}: not every control design {CONTROL:?} is evaluated"));
            }
            let mut without = spec.clone();
            without.params["designs"] = Value::from(
                designs.iter().enumerate().filter(|(i, _)| *i != j).map(|(_, d)| d.clone()).collect::<Vec<_>>(),
            );
            without.inputs = (0..designs.len())
                .filter(|&i| i != j)
                .enumerate()
                .map(|(k, i)| (format!("demos-{k}"), spec.inputs[&format!("demos-{i}")].clone()))
                .collect();
            let mut loos = Vec::new();
            for k in 0..replicates {
                let mut loo = without.clone();
                // k = 0 is the seed of a single-replicate call, so its units are reused.
                loo.seed = edirl_core::seed::derive(spec.seed, 0x1_00_u64 + j as u64 + 0x1_0000 * k as u64);
                let id = store.add(&loo).map_err(|e| e.to_string())?;
                if !plan.contains_key(&id) {
                    added.insert(id.clone());
                }
                loos.push(id);
            }
            // Per evaluation point, the mean score over the replicates of each reward (None: not all done).
            let mut means: Vec<Option<(f64, f64)>> = Vec::new();
            for (k, (eval_id, eval_spec)) in evals.iter().enumerate() {
                let at = eval_spec.params["design"].as_str().unwrap_or_default().to_string();
                let mut score = |reward: &UnitId| -> Result<Option<f64>, String> {
                    if reward == &unit {
                        let own = score_of(eval_id, &at)?;
                        return Ok(own.or(if k == 0 { full_scores.get(d).copied() } else { None }));
                    }
                    let eval = (*eval_spec).clone().with_input("reward", InputRef::unit(reward, "reward.json"));
                    let id = store.add(&eval).map_err(|e| e.to_string())?;
                    if !plan.contains_key(&id) {
                        added.insert(id.clone());
                    }
                    score_of(&id, &at)
                };
                let mut mean_of = |ids: &[UnitId]| -> Result<Option<f64>, String> {
                    let mut v = Vec::new();
                    for id in ids {
                        v.push(score(id)?);
                    }
                    Ok(v.into_iter().collect::<Option<Vec<f64>>>().map(|v| mean_se(&v).0))
                };
                let f = mean_of(&fulls)?;
                let l = mean_of(&loos)?;
                means.push(f.zip(l));
            }
            match means.into_iter().collect::<Option<Vec<(f64, f64)>>>() {
                Some(p) => {
                    let (f, l) = p[0];
                    let control = p[1..].iter().map(|(f, l)| f - l).sum::<f64>() / CONTROL.len() as f64;
                    let a = airl.get(&seed).and_then(|m| m.get(d)).copied();
                    println!(
                        "{seed},{d},{f:.2},{l:.2},{:.2},{},{control:.2},{replicates}",
                        f - l,
                        a.map_or(String::new(), |a| format!("{a:.2}"))
                    );
                    rows.push((seed, d.clone(), f, l, a, control));
                }
                None => waiting += 1,
            }
        }
    }
    if waiting > 0 {
        eprintln!(
            "{waiting} leave-one-out evaluations are not done ({} units newly planned): run `edirl units run {}`",
            added.len(),
            dir.display()
        );
        return Ok(());
    }
    if rows.is_empty() {
        return Err(format!("no {method} run chose a scored design after the base"));
    }
    let gain: Vec<f64> = rows.iter().map(|r| r.2 - r.3).collect();
    let (m, se) = mean_se(&gain);
    let (cm, cse) = mean_se(&rows.iter().map(|r| r.5).collect::<Vec<_>>());
    let (dm, dse) = mean_se(&rows.iter().map(|r| r.2 - r.3 - r.5).collect::<Vec<_>>());
    eprintln!(
        "{} (seed, design) pairs: full {:.1}, leave-one-out {:.1}, gain {m:+.1} ± {se:.1} (higher in {} of {})",
        rows.len(),
        mean_se(&rows.iter().map(|r| r.2).collect::<Vec<_>>()).0,
        mean_se(&rows.iter().map(|r| r.3).collect::<Vec<_>>()).0,
        gain.iter().filter(|g| **g > 0.0).count(),
        rows.len()
    );
    eprintln!(
        "  on the control designs {CONTROL:?} (neither reward saw them): gain {cm:+.1} ± {cse:.1}; gain at the \
         left-out design minus the control gain {dm:+.1} ± {dse:.1}"
    );
    // Where the learner did badly without the design (the designs ED asks for), did the design's demonstrations help?
    // The split selects on a noisy score, so it shows regression to the mean as well: more replicates shrink that.
    let mut loo_sorted: Vec<f64> = rows.iter().map(|r| r.3).collect();
    loo_sorted.sort_by(f64::total_cmp);
    let median = loo_sorted[loo_sorted.len() / 2];
    for (name, low) in [("leave-one-out below its median", true), ("leave-one-out at or above its median", false)] {
        let part: Vec<_> = rows.iter().filter(|r| (r.3 < median) == low).collect();
        let g: Vec<f64> = part.iter().map(|r| r.2 - r.3).collect();
        let (m, se) = mean_se(&g);
        let with_airl: Vec<_> = part.iter().filter_map(|r| r.4.map(|a| (r.2, a))).collect();
        eprintln!(
            "  {name} ({} pairs, median {median:.1}): gain {m:+.1} ± {se:.1}; full {:.1} vs AIRL {:.1} there",
            part.len(),
            mean_se(&with_airl.iter().map(|x| x.0).collect::<Vec<_>>()).0,
            mean_se(&with_airl.iter().map(|x| x.1).collect::<Vec<_>>()).0
        );
    }
    Ok(())
}
