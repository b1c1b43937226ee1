//! Issue #9: every numeric flag and config field has a stated range. Each bad value below must give exit code 2
//! and one line that names the flag or field and states the limit, with no panic, no hang and no allocation
//! abort; `--resume` must refuse any change of settings; stale temporary files are cleaned.

use std::path::PathBuf;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn edirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl")
}

/// Exit 2, exactly one line, no panic text, and every needle present.
fn refused(args: &[&str], needles: &[&str]) {
    let o = edirl(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "edirl {args:?}: exit {:?}, stderr {err}", o.status.code());
    assert!(!err.contains("panicked") && !err.contains("internal error"), "edirl {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "edirl {args:?}: one line expected: {err}");
    for n in needles {
        assert!(err.contains(n), "edirl {args:?}: stderr lacks `{n}`: {err}");
    }
}

const MDP: &str = r#"{"n_states": 4, "n_actions": 3, "gamma": 0.9, "reward": [0, 1, 1, 0], "start": 0,
  "transitions": [[[[0, 1.0]], [[1, 1.0]], [[2, 1.0]]],
                  [[[1, 1.0]], [[1, 1.0]], [[1, 1.0]]],
                  [[[2, 1.0]], [[2, 1.0]], [[2, 1.0]]],
                  [[[3, 1.0]], [[3, 1.0]], [[3, 1.0]]]]}"#;

const SET: &str = r#"{"kind": "candidates", "base": "a", "environments": [
  {"id": "a", "transitions": [[[[0, 1.0]], [[1, 1.0]], [[3, 1.0]]], [[[1, 1.0]], [[1, 1.0]], [[1, 1.0]]],
                              [[[2, 1.0]], [[2, 1.0]], [[2, 1.0]]], [[[3, 1.0]], [[3, 1.0]], [[3, 1.0]]]]},
  {"id": "b", "transitions": [[[[0, 1.0]], [[3, 1.0]], [[2, 1.0]]], [[[1, 1.0]], [[1, 1.0]], [[1, 1.0]]],
                              [[[2, 1.0]], [[2, 1.0]], [[2, 1.0]]], [[[3, 1.0]], [[3, 1.0]], [[3, 1.0]]]]}]}"#;

/// A tiny `edirl run` config with `edit` spliced into its `loop` object.
fn run_config(loop_extra: &str, expert: &str) -> String {
    format!(
        r#"{{"problem": {{"kind": "files", "mdp": "mdp.json", "env_set": "set.json"}}, "methods": ["ed"],
            "expert": {expert}, "loop": {{"rounds": 1, "trajectories_per_round": 1, "design_samples": 10,
            "birl": {{"beta": 20, "burn_in": 50, "steps": 50, "chains": 1}}{loop_extra}}}}}"#
    )
}

struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Self {
        let d = Dir(tempfile::tempdir().unwrap());
        d.write("mdp.json", MDP);
        d.write("set.json", SET);
        d.write("belief.json", r#"{"samples": [[0, 1, 0, 0], [0, 0, 1, 0]]}"#);
        d
    }
    fn p(&self, name: &str) -> PathBuf {
        self.0.path().join(name)
    }
    fn s(&self, name: &str) -> String {
        self.p(name).display().to_string()
    }
    fn write(&self, name: &str, text: &str) -> String {
        std::fs::write(self.p(name), text).unwrap();
        self.s(name)
    }
}

const HUGE: &str = "18446744073709551615"; // 2^64 - 1
const PAST: &str = "18446744073709551616"; // 2^64

#[test]
fn every_bad_flag_is_refused_with_its_range() {
    let d = Dir::new();
    let (mdp, set, belief, demos) = (d.s("mdp.json"), d.s("set.json"), d.s("belief.json"), d.s("demos.jsonl"));
    d.write("demos.jsonl", "");
    let out = d.s("out");
    let demo = |extra: &[&str]| [&["demo", mdp.as_str()][..], extra].concat().iter().map(|s| s.to_string()).collect();
    let birl = |extra: &[&str]| {
        [&["birl", mdp.as_str(), "--demos", demos.as_str()][..], extra].concat().iter().map(|s| s.to_string()).collect()
    };
    let design = |extra: &[&str]| {
        [&["design", mdp.as_str(), "--env-set", set.as_str(), "--belief", belief.as_str()][..], extra]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect()
    };
    let maze =
        |extra: &[&str]| [&["maze", "-o", out.as_str()][..], extra].concat().iter().map(|s| s.to_string()).collect();
    let rmdp = |extra: &[&str]| {
        [&["random-mdp", "-o", out.as_str()][..], extra].concat().iter().map(|s| s.to_string()).collect()
    };
    let cases: Vec<(Vec<String>, Vec<&str>)> = vec![
        (vec!["solve".into(), mdp.clone(), "--tol".into(), "0".into()], vec!["--tol", "[1e-14, 1]"]),
        (vec!["solve".into(), mdp.clone(), "--tol=-1".into()], vec!["--tol"]),
        (vec!["solve".into(), mdp.clone(), "--tol".into(), "NaN".into()], vec!["--tol"]),
        (vec!["solve".into(), mdp.clone(), "--seed".into(), PAST.into()], vec!["--seed"]),
        (demo(&["-n", "0"]), vec!["--n", "1..=100000"]),
        (demo(&["-n", "10000000000"]), vec!["--n", "1..=100000"]),
        (demo(&["--horizon", HUGE]), vec!["--horizon", "1..=100000"]),
        (demo(&["--horizon", "0"]), vec!["--horizon"]),
        (demo(&["-n", "100000", "--horizon", "100000"]), vec!["-n, --horizon", "limit of 100000000"]),
        (demo(&["--beta", "0"]), vec!["--beta", "(0, 1e6]"]),
        (demo(&["--beta", "inf"]), vec!["--beta"]),
        (birl(&["--chains", HUGE]), vec!["--chains", "1..=1024"]),
        (birl(&["--chains", "0"]), vec!["--chains"]),
        (birl(&["--steps", PAST]), vec!["--steps", "1..=1000000000"]),
        (birl(&["--burn-in", "10000000000"]), vec!["--burn-in", "0..=1000000000"]),
        (birl(&["--thin", "0"]), vec!["--thin"]),
        (birl(&["--steps", "100000000"]), vec!["--thin", "limit of 1000000"]),
        (birl(&["--beta", "-3"]), vec!["--beta"]),
        (birl(&["--step", "0"]), vec!["--step"]),
        (birl(&["--prior-sd", "0"]), vec!["--prior-sd"]),
        (birl(&["--prior-lo", "NaN"]), vec!["--prior-lo"]),
        (birl(&["--prior-lo", "2"]), vec!["--prior-lo", "lo < hi"]),
        (birl(&["--prior-hi", "1e300"]), vec!["--prior-hi", "1e6"]),
        (birl(&["--infer-beta", "1:1e300"]), vec!["--infer-beta", "1e6"]),
        (design(&["--samples", "0"]), vec!["--samples", "1..="]),
        (design(&["--subset", "0"]), vec!["--subset", "1..=10000"]),
        (design(&["--subset", HUGE]), vec!["--subset", "1..=10000"]),
        (design(&["--tol", "0"]), vec!["--tol"]),
        (maze(&["--seeds", "0"]), vec!["--seeds", "1..=1000000"]),
        (maze(&["--seeds", HUGE]), vec!["--seeds", "1..=1000000"]),
        (maze(&["--seeds", "2", "--seed", HUGE]), vec!["--seed, --seeds", "must not exceed"]),
        (maze(&["--test-mazes", "0"]), vec!["--test-mazes", "1..=100000"]),
        (maze(&["--test-mazes", PAST]), vec!["--test-mazes", "1..=100000"]),
        (maze(&["--horizon", HUGE]), vec!["--horizon", "1..=100000"]),
        (maze(&["--design-samples", "10000000000"]), vec!["--design-samples", "1..=100000"]),
        (maze(&["--trajectories", HUGE]), vec!["--trajectories", "1..=100000"]),
        (maze(&["--chains", HUGE]), vec!["--chains", "1..=1024"]),
        (maze(&["--rounds", "0"]), vec!["--rounds", "1..=10000"]),
        (maze(&["--mcmc-steps", "7", "--chains", "2"]), vec!["mcmc_steps", "8..="]),
        (maze(&["--burn-in-fraction", "-0.5"]), vec!["--burn-in-fraction", "[0, 1)"]),
        (maze(&["--burn-in-fraction", "1"]), vec!["--burn-in-fraction", "[0, 1)"]),
        (maze(&["--candidates", HUGE]), vec!["--candidates", "0..=10000"]),
        (maze(&["--design", "candidates", "--candidates", "0"]), vec!["candidates:"]),
        (maze(&["--slip", "1.5"]), vec!["--slip", "[0, 1]"]),
        (maze(&["--lava=-1e300"]), vec!["--lava", "1e6"]),
        (maze(&["--expert-beta", "0"]), vec!["--expert-beta"]),
        (maze(&["--birl-beta", "1e9"]), vec!["--birl-beta"]),
        (maze(&["--rounds", "10000", "--horizon", "100000"]), vec!["horizon", "limit of 100000000"]),
        (rmdp(&["--states", HUGE]), vec!["--states", "1..=10000"]),
        (rmdp(&["--states", "5000"]), vec!["n_states, n_actions, choices_per_state", "limit of 50000000"]),
        (rmdp(&["--actions", "0"]), vec!["--actions"]),
        (rmdp(&["--instances", PAST]), vec!["--instances", "1..=10000"]),
        (rmdp(&["--n-test", HUGE]), vec!["--n-test", "0..=99999"]),
        (rmdp(&["--rho-test=-1"]), vec!["--rho-test"]),
        (rmdp(&["--choices", "0"]), vec!["--choices"]),
        (rmdp(&["--mcmc-steps", "0"]), vec!["--mcmc-steps"]),
        (rmdp(&["--burn-in", HUGE]), vec!["--burn-in"]),
        (rmdp(&["--design-samples", "0"]), vec!["--design-samples"]),
        (rmdp(&["--rounds", HUGE]), vec!["--rounds"]),
        // Unknown flags and missing arguments are one line too.
        (vec!["solve".into(), mdp.clone(), "--tolerance".into(), "1".into()], vec!["--tolerance"]),
        (vec!["birl".into(), mdp.clone()], vec!["--demos"]),
    ];
    for (args, needles) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, needles);
    }
    assert!(!d.p("out").exists(), "nothing was started");
}

#[test]
fn every_bad_config_field_is_refused_before_any_work() {
    let d = Dir::new();
    let expert = r#"{"beta": 30, "horizon": 3}"#;
    let cases: Vec<(String, &str)> = vec![
        // Used to run every regret solve to its cap of 1,000,000 sweeps.
        (
            run_config(
                r#", "evi": {"tol": 1e-6, "max_sweeps": 200, "max_evaluated": 16, "regret": {"vi_tol": 0}}"#,
                expert,
            ),
            "loop.evi.regret.vi_tol: must lie in [1e-14, 1]",
        ),
        (
            run_config(
                r#", "evi": {"tol": 1e-6, "max_sweeps": 200, "max_evaluated": 16, "regret": {"vi_tol": -1}}"#,
                expert,
            ),
            "loop.evi.regret.vi_tol:",
        ),
        (run_config(r#", "evi": {"tol": 0, "max_sweeps": 200, "max_evaluated": 16}"#, expert), "loop.evi.tol:"),
        (run_config(r#", "evi": {"tol": 1e-6, "max_sweeps": 0, "max_evaluated": 16}"#, expert), "loop.evi.max_sweeps:"),
        // Used to index an empty score list.
        (run_config(r#", "candidate_subset": 0"#, expert), "loop.candidate_subset: must lie in 1..=10000"),
        (run_config(r#", "first_round_trajectories": 0"#, expert), "loop.first_round_trajectories:"),
        (run_config("", r#"{"beta": 0, "horizon": 3}"#), "expert.beta: must lie in (0, 1e6]"),
        (run_config("", r#"{"beta": 30, "horizon": 0}"#), "expert.horizon: must lie in 1..=100000"),
        (run_config("", &format!(r#"{{"beta": 30, "horizon": {HUGE}}}"#)), "expert.horizon:"),
        (run_config("", expert).replace(r#""rounds": 1"#, r#""rounds": 0"#), "loop.rounds: must lie in 1..=10000"),
        (run_config("", expert).replace(r#""design_samples": 10"#, r#""design_samples": 0"#), "loop.design_samples:"),
        (run_config("", expert).replace(r#""chains": 1"#, &format!(r#""chains": {HUGE}"#)), "loop.birl.chains:"),
        (run_config("", expert).replace(r#""methods": ["ed"]"#, r#""methods": ["ed", "ed"]"#), "methods[1]:"),
        (
            run_config("", expert).replace(
                r#""kind": "files", "mdp": "mdp.json", "env_set": "set.json""#,
                r#""kind": "maze", "layout": "original", "candidates": 0"#,
            ),
            "problem.candidates: must lie in 1..=10000",
        ),
        (
            run_config("", expert).replace(
                r#""kind": "files", "mdp": "mdp.json", "env_set": "set.json""#,
                r#""kind": "maze", "layout": "original", "gamma": 1.0"#,
            ),
            "problem.gamma:",
        ),
    ];
    for (i, (text, needle)) in cases.iter().enumerate() {
        let cfg = d.write(&format!("run{i}.json"), text);
        let out = d.s(&format!("out{i}"));
        let t = Instant::now();
        refused(&["run", &cfg, "-o", &out, "--quiet"], &[&format!("run{i}.json"), needle]);
        assert!(t.elapsed() < Duration::from_secs(60), "case {i} took {:?}", t.elapsed());
        assert!(!d.p(&format!("out{i}")).exists(), "case {i}: refused before creating the output folder");
    }
    // Maze and random-MDP settings files.
    let m = d.write("maze.json", r#"{"test_mazes": 0}"#);
    refused(&["maze", "--config", &m, "-o", &d.s("mo")], &["maze.json", "test_mazes: must lie in 1..=100000"]);
    let m = d.write("maze2.json", &format!(r#"{{"chains": {HUGE}}}"#));
    refused(&["maze", "--config", &m, "-o", &d.s("mo")], &["maze2.json", "chains: must lie in 1..=1024"]);
    let r = d.write(
        "rmdp.json",
        r#"{"evi": {"tol": 1e-6, "max_sweeps": 200, "max_evaluated": 16, "regret": {"vi_tol": 0}}}"#,
    );
    refused(&["random-mdp", "--config", &r, "-o", &d.s("ro")], &["rmdp.json", "evi.regret.vi_tol:"]);
    let r = d.write("rmdp2.json", r#"{"n_states": 100000}"#);
    refused(&["random-mdp", "--config", &r, "-o", &d.s("ro")], &["rmdp2.json", "n_states: must lie in 1..=10000"]);
    // A belief is checked by its constructor when read.
    let b = d.write("empty.json", r#"{"samples": []}"#);
    refused(
        &["design", &d.s("mdp.json"), "--env-set", &d.s("set.json"), "--belief", &b],
        &["empty.json", "at least one sample"],
    );
    let b = d.write("ragged.json", r#"{"samples": [[0, 1, 0, 0], [0, 1]]}"#);
    refused(
        &["design", &d.s("mdp.json"), "--env-set", &d.s("set.json"), "--belief", &b],
        &["ragged.json", "samples[1]"],
    );
}

#[test]
fn unbounded_inputs_are_refused_quickly() {
    let t = Instant::now();
    refused(&["solve", "/dev/zero"], &["/dev/zero", "input limit of 256 MiB"]);
    // Generous: reading 256 MiB of zeros takes well under a second; growing without a cap took minutes.
    assert!(t.elapsed() < Duration::from_secs(60), "{:?}", t.elapsed());
    let d = Dir::new();
    refused(&["solve", &d.s("")], &["folder"]);
}

#[test]
fn errors_inside_the_loop_name_the_file_not_the_config() {
    let d = Dir::new();
    let cfg = d.write("run.json", &run_config("", r#"{"beta": 30, "horizon": 3}"#));
    // The results file cannot be written: a folder stands in its place.
    std::fs::create_dir_all(d.p("out/ed/rounds.jsonl")).unwrap();
    let o = edirl(&["run", &cfg, "-o", &d.s("out"), "--quiet"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("rounds.jsonl") && err.contains("cannot write"), "{err}");
    assert!(!err.contains("run.json") && !err.contains("loop."), "blames the config: {err}");
}

#[test]
fn maze_resume_refuses_any_change_of_settings_and_stale_temporaries_are_removed() {
    let d = Dir::new();
    let layout = d.write("small.maze", "#######\n#S...G#\n#.#.#.#\n#..L..#\n#G....#\n#######\n");
    let out = d.s("o");
    // Temporary files a killed run left (no process has id 2^32 - 2), and one that is not a temporary.
    std::fs::create_dir_all(d.p("o/ed")).unwrap();
    let stale =
        [d.p("o/.settings.json.4294967294.Xy12ab.edirl-tmp"), d.p("o/ed/.round-1-maze.png.4294967294-0.tmp.png")];
    for p in &stale {
        std::fs::write(p, b"x").unwrap();
    }
    std::fs::write(d.p("o/ed/.keep"), b"x").unwrap();
    let base = [
        "maze",
        "--layout",
        &layout,
        "--method",
        "ed",
        "--rounds",
        "2",
        "--mcmc-steps",
        "800",
        "--design-samples",
        "10",
        "--candidates",
        "3",
        "--test-mazes",
        "2",
        "--horizon",
        "6",
        "--out",
        &out,
        "--quiet",
        "--figures",
        "none",
    ];
    let o = edirl(&base);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for p in &stale {
        assert!(!p.exists(), "{} survived", p.display());
    }
    assert!(d.p("o/ed/.keep").exists());
    let settings = std::fs::read_to_string(d.p("o/settings.json")).unwrap();
    let summary = std::fs::read_to_string(d.p("o/summary.json")).unwrap();
    // `base` with `--resume` and some flags' values replaced (or added).
    let with = |changes: &[(&str, &str)]| -> Vec<String> {
        let mut v: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        v.push("--resume".into());
        for (flag, value) in changes {
            match v.iter().position(|a| a == flag) {
                Some(i) => v[i + 1] = value.to_string(),
                None => v.extend([flag.to_string(), value.to_string()]),
            }
        }
        v
    };
    let changed = d.write("changed.maze", "#######\n#S...G#\n#.#.#.#\n#..L..#\n#G...L#\n#######\n");
    // Each change of a setting that affects results is refused, naming it (it used to be silently kept).
    for (changes, field) in [
        (&[("--lava", "-10")][..], "settings.lava_reward = -1.0, this one has -10.0"),
        (&[("--slip", "0.1")][..], "settings.slip"),
        (&[("--mcmc-steps", "1200")][..], "settings.mcmc_steps"),
        (&[("--burn-in-fraction", "0.5")][..], "settings.burn_in_fraction"),
        (&[("--expert-beta", "5")][..], "settings.expert_beta"),
        (&[("--test-mazes", "3")][..], "settings.test_mazes"),
        (&[("--rounds", "3")][..], "settings.rounds"),
        (&[("--seed", "1")][..], "seed"),
        (&[("--layout", changed.as_str())][..], "layout"),
    ] {
        let args = with(changes);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        refused(&args, &["settings.json", "--resume", field]);
    }
    // Nothing was overwritten by the refused runs.
    assert_eq!(std::fs::read_to_string(d.p("o/settings.json")).unwrap(), settings);
    assert_eq!(std::fs::read_to_string(d.p("o/summary.json")).unwrap(), summary);
    // The same settings resume (nothing left to do).
    let args = with(&[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = edirl(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A folder from before `burn_in_fraction` (its stamp lacks the field) burned in half of each chain: it resumes
    // with --burn-in-fraction 0.5 and is refused with the new default.
    let mut stamp: serde_json::Value = serde_json::from_str(&settings).unwrap();
    stamp["settings"].as_object_mut().unwrap().remove("burn_in_fraction");
    std::fs::write(d.p("o/settings.json"), serde_json::to_string_pretty(&stamp).unwrap()).unwrap();
    refused(&args, &["settings.json", "--resume", "settings.burn_in_fraction = 0.5"]);
    let old = with(&[("--burn-in-fraction", "0.5")]);
    let old: Vec<&str> = old.iter().map(String::as_str).collect();
    let o = edirl(&old);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
