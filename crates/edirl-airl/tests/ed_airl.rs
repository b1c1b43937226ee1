//! ED-AIRL and its baselines end to end on a toy world of PointReach designs (tiny budgets: seconds, not a
//! result): the engine, the units, the regret estimate, the caches, the tables, and a rerun after `kill -9`.

mod common;

use common::{plan, profile, Reach};
use edirl_airl::experiment::{run_experiment, table_markdown, Method, Plan, Report};
use edirl_units::Backend;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

fn run(plan: &Plan, out: &Path, started: &AtomicUsize) -> Report {
    let obs = |e: &edirl_units::Event| {
        if matches!(e, edirl_units::Event::Started { .. }) {
            started.fetch_add(1, Ordering::Relaxed);
        }
    };
    run_experiment(Arc::new(Reach::new()), plan, out, Backend::Local { jobs: 2 }, &obs, &|m| eprintln!("{m}")).unwrap()
}

/// Runs ED on the toy's four-design demo set, then again in the same folder after `change`: the two reports and
/// how many units the second run started.
fn ed_twice(change: impl FnOnce(&mut Plan)) -> (tempfile::TempDir, Report, Report, usize) {
    let dir = tempfile::tempdir().unwrap();
    let mut p = plan(vec![Method::Ed], &["base", "d1", "d2", "d3"]);
    let n = AtomicUsize::new(0);
    let first = run(&p, dir.path(), &n);
    change(&mut p);
    let before = n.load(Ordering::Relaxed);
    let second = run(&p, dir.path(), &n);
    let started = n.load(Ordering::Relaxed) - before;
    (dir, first, second, started)
}

/// The `policy` units planned in the store of the run in `dir`.
fn policy_units(dir: &Path) -> usize {
    let store = edirl_units::Store::open(dir.join("units")).unwrap();
    store.plan().unwrap().iter().filter(|(_, s)| s.kind == "policy").count()
}

#[test]
fn every_method_end_to_end_and_a_rerun_recomputes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(
        vec![Method::Ed, Method::Dr, Method::Airl, Method::Gail, Method::Bc, Method::Rime],
        &["base", "d1", "d2", "off"],
    );
    let n = AtomicUsize::new(0);
    let a = run(&p, dir.path(), &n);
    assert!(n.load(Ordering::Relaxed) > 0);
    for m in &p.methods {
        for set in ["demo", "test"] {
            let r = a.rows.iter().find(|r| r.method == *m && r.set == set).unwrap_or_else(|| panic!("{m:?} {set}"));
            assert!(r.mean.is_finite() && r.runs == 1, "{r:?}");
        }
    }
    // The disabled design is never scored; every enabled one is.
    let ed = a.runs.iter().find(|r| r.method == Method::Ed).unwrap();
    let demo: Vec<&str> = ed.sets["demo"].iter().map(|x| x.0.as_str()).collect();
    assert_eq!(demo, ["base", "d1", "d2"]);
    // ED and DR: the base design first, three distinct designs.
    for tag in ["ed/seed-0", "dr/seed-0"] {
        let s = &a.selections[tag];
        assert_eq!(s.len(), 3);
        assert_eq!(s[0], "base");
        assert!(s[1] != s[2] && !s[1..].contains(&"base".to_string()), "{s:?}");
    }
    // RIME imitates on the designs DR drew with the same seed.
    assert_eq!(a.selections["rime/seed-0"], a.selections["dr/seed-0"]);
    assert!(table_markdown(&a).contains("| ED-AIRL |") && table_markdown(&a).contains("| RIME |"));
    assert!(dir.path().join("ed/seed-0/rounds.jsonl").exists() && dir.path().join("units.csv").exists());

    // Nothing was planned that nobody needed.
    let store = edirl_units::Store::open(dir.path().join("units")).unwrap();
    let pending: Vec<_> =
        edirl_units::list(&store).unwrap().into_iter().filter(|u| u.state != edirl_units::State::Done).collect();
    assert!(pending.is_empty(), "{pending:?}");
    let again = AtomicUsize::new(0);
    let b = run(&p, dir.path(), &again);
    assert_eq!(again.load(Ordering::Relaxed), 0, "every unit was done");
    assert_eq!(table_markdown(&a), table_markdown(&b));
    assert_eq!(a.rows, b.rows);
}

/// The base-design methods take every demonstration from the base design; ED, DR and RIME `per_round` from
/// each design they choose.
#[test]
fn the_demonstrations_each_expert_needs_depend_on_the_methods() {
    let mut p = profile();
    p.demos_per_design = p.per_round;
    p.validate(&[Method::Ed, Method::Dr, Method::Rime]).unwrap();
    for m in [Method::Airl, Method::Gail, Method::Bc] {
        let e = p.validate(&[Method::Dr, m]).unwrap_err();
        assert!(e.starts_with("demos_per_design: 2 is fewer than the budget rounds x per_round = 6"), "{e}");
    }
    p.demos_per_design = p.per_round - 1;
    let e = p.validate(&[Method::Dr]).unwrap_err();
    assert_eq!(e, "demos_per_design: 1 is fewer than per_round = 2");
}

/// In round 2 there is one estimate: a design where actions change nothing has a value gap of exactly zero
/// (common start states), an informative one does not, and ED picks the informative one.
#[test]
fn ed_picks_an_informative_design_over_a_disabled_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = plan(vec![Method::Ed], &["base", "off", "d1"]);
    p.profile.rounds = 2;
    // ED takes per_round demonstrations from each design it chooses: 2 per expert suffice for 2 rounds.
    p.profile.demos_per_design = 2;
    let n = AtomicUsize::new(0);
    let a = run(&p, dir.path(), &n);
    assert_round_2_prefers_d1_over_off(&a);
}

/// Round 2 of seed 0: the disabled design `off` has regret exactly 0, `d1` more, and ED chose `d1`.
fn assert_round_2_prefers_d1_over_off(a: &Report) {
    let scored = &a.candidates["ed/seed-0"][&2];
    let off = scored.iter().find(|c| c.design == "off").unwrap();
    let d1 = scored.iter().find(|c| c.design == "d1").unwrap();
    assert_eq!(off.regret, 0.0, "{scored:?}");
    assert!(d1.regret > 0.0, "{scored:?}");
    assert_eq!(a.selections["ed/seed-0"], ["base", "d1"]);
}

/// A policy for (design, reward, settings, seed) is trained once: in round 3 the policies optimal for the
/// round-1 estimate on the candidates of round 2 are reused.
#[test]
fn inner_policies_are_cached_across_rounds() {
    let dir = tempfile::tempdir().unwrap();
    let p = plan(vec![Method::Ed], &["base", "d1", "d2", "d3"]);
    let n = AtomicUsize::new(0);
    let a = run(&p, dir.path(), &n);
    let c = &a.candidates["ed/seed-0"];
    // Round 2: 3 candidates x (best guess + 1 estimate); round 3: 2 candidates x (best guess + 2 estimates).
    assert_eq!((c[&2].len(), c[&3].len()), (3, 2));
    let requested = 3 * 2 + 2 * 3;
    let policies = policy_units(dir.path());
    // The two round-3 candidates' policies for estimate 1 were trained in round 2.
    assert_eq!(policies, requested - 2);
    assert_eq!(a.cost["policy"].0, requested - 2);
}

/// `policy_min: all_policies` scores a candidate by the least regret among the policies already trained there:
/// no policy is trained beyond the best-guess rule's, round 2 (one estimate) is the same, and in round 3 the
/// best guess's gaps are the same while the regret may come from an estimate's policy.
#[test]
fn all_policies_minimum_reuses_the_same_policies() {
    let (dir, best, all, started) = ed_twice(|p| p.profile.policy_min = edirl_airl::PolicyMin::AllPolicies);
    let (b, a) = (&best.candidates["ed/seed-0"], &all.candidates["ed/seed-0"]);
    assert_eq!(b[&2], a[&2], "round 2 has one estimate: the best guess's rule");
    assert!(a[&2].iter().all(|c| c.policy == 0));
    assert_eq!(b[&3].len(), a[&3].len());
    for (cb, ca) in b[&3].iter().zip(&a[&3]) {
        assert_eq!((&cb.design, &cb.gaps), (&ca.design, &ca.gaps));
        assert!(ca.policy <= 2 && ca.regret.is_finite(), "{ca:?}");
    }
    // Only the evaluation of a different choice may run anew; no inner policy does.
    let policies = policy_units(dir.path());
    assert_eq!(policies, 3 * 2 + 2 * 3 - 2, "{started} units started in the second run");
}

/// `v_star: best_known` takes each `V*_j` from the best of the policies already trained at a candidate: no new
/// policy, round 2 (one estimate, absolute gaps) is the same, and in round 3 no gap is negative and each is at
/// least the own-policy rule's.
#[test]
fn best_known_v_star_reuses_the_same_policies_and_has_no_negative_gap() {
    let (dir, own, best, _) = ed_twice(|p| p.profile.v_star = edirl_airl::VStar::BestKnown);
    let (o, b) = (&own.candidates["ed/seed-0"], &best.candidates["ed/seed-0"]);
    assert_eq!(o[&2], b[&2], "round 2 has one estimate: absolute gaps either way");
    for (co, cb) in o[&3].iter().zip(&b[&3]) {
        assert_eq!(co.design, cb.design);
        for (go, gb) in co.gaps.iter().zip(&cb.gaps) {
            assert!(*gb >= 0.0 && gb >= go, "{co:?} {cb:?}");
        }
    }
    // The rule took effect: on this toy an estimate's own policy is not the best known under its reward at some
    // candidate of round 3 (d3 under R_1: gap 0.03 against 5.5 when written).
    let raised = o[&3].iter().zip(&b[&3]).any(|(co, cb)| cb.gaps.iter().zip(&co.gaps).any(|(gb, go)| gb > go));
    assert!(raised, "{:?} {:?}", o[&3], b[&3]);
    let policies = policy_units(dir.path());
    assert_eq!(policies, 3 * 2 + 2 * 3 - 2);
}

/// An evaluation whose PPO finishes no training episode has no training return to score: its unit fails and
/// says so, instead of being scored by the mean-action return unannounced.
#[test]
fn an_evaluation_without_a_finished_episode_fails_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = plan(vec![Method::Airl], &["base", "d1"]);
    // 2 copies x 10 steps: shorter than one 30-step episode.
    p.profile.eval_ppo = edirl_learn::PpoConfig { total_timesteps: 20, n_steps: 10, batch_size: 20, ..common::ppo(0) };
    let err = run_experiment(Arc::new(Reach::new()), &p, dir.path(), Backend::Local { jobs: 2 }, &|_| {}, &|_| {})
        .map(|r| format!("{:?}", r.stopped))
        .unwrap_or_else(|e| e);
    assert!(err.contains("no training episode finished within the evaluation's 20 environment steps"), "{err}");
}

/// Interrupted by `kill -9` in the middle of the units, rerun: the same tables as an uninterrupted run.
#[test]
fn kill_9_during_a_unit_then_rerun_gives_the_same_tables() {
    let killed = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut child = std::process::Command::new(exe)
        .args(["--exact", "child_runs_the_experiment", "--ignored", "--nocapture"])
        .env("EDIRL_ED_AIRL_CHILD_OUT", killed.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Wait for a few finished units (experts), then kill in the middle of the next ones.
    let units = killed.path().join("units").join("units");
    let t0 = std::time::Instant::now();
    loop {
        let done = std::fs::read_dir(&units)
            // Committed units only: a scratch folder (`.<id>.partial-...`) holds its done.json before it is
            // renamed into place, and a kill then leaves one fewer unit done than counted.
            .map(|d| {
                d.flatten()
                    .filter(|e| {
                        !e.file_name().to_string_lossy().starts_with('.') && e.path().join("done.json").exists()
                    })
                    .count()
            })
            .unwrap_or(0);
        if done >= 4 || t0.elapsed().as_secs() > 120 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(child.try_wait().unwrap().is_none(), "the child finished before it could be killed");
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let store = edirl_units::Store::open(killed.path().join("units")).unwrap();
    let listed = edirl_units::list(&store).unwrap();
    let done = listed.iter().filter(|u| u.state == edirl_units::State::Done).count();
    assert!(done >= 4 && done < listed.len(), "killed with {done} of {} units done", listed.len());
    let p = plan(vec![Method::Ed, Method::Airl], &["base", "d1", "d2"]);
    let n = AtomicUsize::new(0);
    let resumed = run(&p, killed.path(), &n);
    let fresh_dir = tempfile::tempdir().unwrap();
    let fresh = run(&p, fresh_dir.path(), &AtomicUsize::new(0));
    assert_eq!(resumed.rows, fresh.rows);
    assert_eq!(resumed.selections, fresh.selections);
}

#[test]
#[ignore = "run by kill_9_during_a_unit_then_rerun_gives_the_same_tables as a child process"]
fn child_runs_the_experiment() {
    let Ok(out) = std::env::var("EDIRL_ED_AIRL_CHILD_OUT") else { return };
    let p = plan(vec![Method::Ed, Method::Airl], &["base", "d1", "d2"]);
    run(&p, Path::new(&out), &AtomicUsize::new(0));
}

/// Every number in a JSON value, in order (a policy file's parameters).
fn numbers(v: &serde_json::Value, out: &mut Vec<f64>) {
    match v {
        serde_json::Value::Number(n) => out.push(n.as_f64().unwrap()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| numbers(x, out)),
        serde_json::Value::Object(m) => m.values().for_each(|x| numbers(x, out)),
        _ => {}
    }
}

fn policy_numbers(path: &Path) -> Vec<f64> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    let mut out = Vec::new();
    numbers(&v["mean"], &mut out);
    out
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt()
}

/// `inner_warm_start`: every inner policy starts from its reward's own AIRL generator (input `init`: the reward
/// unit's `policy-0.json`) and trains the warm budget, so after one PPO update it is still near that generator
/// while the cold policy of the same design is far from it; a design where actions change nothing keeps a value
/// gap of exactly zero, and ED still picks the informative one. A generator of another shape is refused up front.
#[test]
fn warm_started_inner_policies_start_from_their_rewards_generators() {
    let dir = tempfile::tempdir().unwrap();
    let mut p = plan(vec![Method::Ed], &["base", "off", "d1"]);
    p.profile.rounds = 2;
    p.profile.demos_per_design = 2;
    let n = AtomicUsize::new(0);
    let cold = run(&p, dir.path(), &n);
    // One update of 2 x 240 steps.
    p.profile.inner_warm_start = Some(edirl_airl::WarmStart { total_timesteps: 480 });
    let warm = run(&p, dir.path(), &n);
    assert_round_2_prefers_d1_over_off(&warm);
    assert_eq!(cold.selections["ed/seed-0"], ["base", "d1"]);

    let store = edirl_units::Store::open(dir.path().join("units")).unwrap();
    let policies: Vec<_> = store.plan().unwrap().into_iter().filter(|(_, s)| s.kind == "policy").collect();
    let (warm_units, cold_units): (Vec<_>, Vec<_>) = policies.iter().partition(|(_, s)| s.inputs.contains_key("init"));
    // Round 2: 2 candidates x (best guess + 1 estimate), cold and warm.
    assert_eq!((warm_units.len(), cold_units.len()), (4, 4));
    for (id, spec) in &warm_units {
        assert_eq!(spec.params["ppo"]["total_timesteps"], 480);
        let reward = spec.inputs["reward"].unit_id().unwrap();
        assert_eq!(spec.inputs["init"], edirl_units::InputRef::unit(reward, "policy-0.json"));
        let generator = policy_numbers(&store.output(reward, "policy-0.json").unwrap());
        let trained = policy_numbers(&store.output(id, "policy.json").unwrap());
        // The cold policy for the same design and reward (same seeds, fresh network).
        let (cold_id, _) = cold_units
            .iter()
            .find(|(_, c)| c.params["design"] == spec.params["design"] && c.inputs["reward"] == spec.inputs["reward"])
            .unwrap();
        let fresh = policy_numbers(&store.output(cold_id, "policy.json").unwrap());
        let (near, far) = (distance(&trained, &generator), distance(&fresh, &generator));
        assert!(near < 0.1 * far, "warm {near} against cold {far} from the generator");
    }

    let mut bad = p.profile.clone();
    bad.airl_me.ppo.hidden = vec![8];
    let e = bad.validate(&[Method::Ed]).unwrap_err();
    assert!(e.starts_with("inner_warm_start: airl_me.ppo's policy (hidden [8]"), "{e}");
    bad = p.profile.clone();
    bad.inner_warm_start = Some(edirl_airl::WarmStart { total_timesteps: 0 });
    let e = bad.validate(&[Method::Ed]).unwrap_err();
    assert!(e.starts_with("inner_warm_start: "), "{e}");
}

/// A point estimate learned in a disabled design has a generator that learned nothing about acting: its inner
/// policies start afresh with `inner_ppo`'s budget, while the other rewards' start warm. (`SEED_OFF_FIRST` makes round 2's
/// single candidate the disabled design, so ED must choose it; the selection is checked, so a change of the random
/// streams that stops exercising the case fails here instead of passing vacuously.)
#[test]
fn a_generator_of_a_disabled_design_starts_no_inner_policy() {
    const SEED_OFF_FIRST: u64 = 0;
    let dir = tempfile::tempdir().unwrap();
    let mut p = plan(vec![Method::Ed], &["base", "off", "d1"]);
    p.seeds = vec![SEED_OFF_FIRST];
    p.profile.subset = 1;
    p.profile.inner_warm_start = Some(edirl_airl::WarmStart { total_timesteps: 480 });
    let n = AtomicUsize::new(0);
    let a = run(&p, dir.path(), &n);
    let tag = format!("ed/seed-{SEED_OFF_FIRST}");
    assert_eq!(a.selections[&tag], ["base", "off", "d1"]);
    let store = edirl_units::Store::open(dir.path().join("units")).unwrap();
    let plan = store.plan().unwrap();
    // The point estimate on `off`: the AIRL unit whose only design is `off`.
    let off_estimate = plan
        .iter()
        .find(|(_, s)| s.kind == "airl" && s.params["designs"] == serde_json::json!(["off"]))
        .map(|(id, _)| id.clone())
        .expect("a point estimate on the disabled design");
    let policies: Vec<&edirl_units::UnitSpec> =
        plan.iter().filter(|(_, s)| s.kind == "policy").map(|(_, s)| s).collect();
    let (from_off, others): (Vec<&edirl_units::UnitSpec>, Vec<&edirl_units::UnitSpec>) =
        policies.into_iter().partition(|s| s.inputs["reward"].unit_id() == Some(&off_estimate));
    assert_eq!(from_off.len(), 1, "round 3's candidate d1 under the estimate on off");
    assert!(!from_off[0].inputs.contains_key("init"));
    assert_eq!(from_off[0].params["ppo"]["total_timesteps"], p.profile.inner_ppo.total_timesteps);
    assert!(!others.is_empty() && others.iter().all(|s| s.inputs.contains_key("init")), "{others:?}");
}
