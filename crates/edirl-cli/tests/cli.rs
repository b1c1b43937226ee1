//! End-to-end tests of the `edirl` binary on tiny problems: outputs, determinism, resume, and bad input
//! (exit code 2, one line naming the file and the field, no panic).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn edirl(args: &[&str], threads: usize) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl"))
        .args(args)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .expect("run edirl")
}

fn ok(args: &[&str]) -> String {
    let o = edirl(args, 2);
    assert!(o.status.success(), "edirl {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Run, expect exit 2 and a one-line message containing every `needle`.
fn fails(args: &[&str], needles: &[&str]) {
    let o = edirl(args, 2);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "edirl {args:?}: expected exit 2, got {:?}; stderr {err}", o.status.code());
    assert!(!err.contains("panicked") && !err.contains("internal error"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks `{n}`: {err}");
    }
}

/// A hub with two absorbing goals: in "a-only" action 1 (towards goal 2) leads to the dead end 3.
const MDP: &str = r#"{"n_states": 4, "n_actions": 3, "gamma": 0.9, "reward": [0, 1, 1, 0], "start": 0,
  "transitions": [[[[0, 1.0]], [[1, 1.0]], [[2, 1.0]]],
                  [[[1, 1.0]], [[1, 1.0]], [[1, 1.0]]],
                  [[[2, 1.0]], [[2, 1.0]], [[2, 1.0]]],
                  [[[3, 1.0]], [[3, 1.0]], [[3, 1.0]]]]}"#;

fn set_json() -> String {
    let member = |to1: usize, to2: usize| {
        format!(
            r#"[[[[0, 1.0]], [[{to1}, 1.0]], [[{to2}, 1.0]]], [[[1, 1.0]], [[1, 1.0]], [[1, 1.0]]],
                [[[2, 1.0]], [[2, 1.0]], [[2, 1.0]]], [[[3, 1.0]], [[3, 1.0]], [[3, 1.0]]]]"#
        )
    };
    format!(
        r#"{{"kind": "candidates", "base": "a-only", "environments": [
            {{"id": "a-only", "transitions": {}}}, {{"id": "b-only", "transitions": {}}}, {{"id": "both", "transitions": {}}}]}}"#,
        member(1, 3),
        member(3, 2),
        member(1, 2)
    )
}

struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Self {
        let d = Dir(tempfile::tempdir().unwrap());
        std::fs::write(d.p("mdp.json"), MDP).unwrap();
        std::fs::write(d.p("set.json"), set_json()).unwrap();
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

#[test]
fn solve_prints_values_and_policy() {
    let d = Dir::new();
    let out: serde_json::Value = serde_json::from_str(&ok(&["solve", &d.s("mdp.json"), "--json"])).unwrap();
    // V*(goal) = 1 / (1 - 0.9) = 10; V*(0) = 0.9 * 10 = 9.
    let v = out["values"].as_array().unwrap();
    assert!((v[1].as_f64().unwrap() - 10.0).abs() < 1e-6);
    assert!((v[0].as_f64().unwrap() - 9.0).abs() < 1e-6);
    assert_eq!(out["policy"][0], 1);
    let text = ok(&["solve", &d.s("mdp.json")]);
    assert!(text.contains("value at the initial distribution: 9.0"), "{text}");
}

#[test]
fn demo_birl_design_pipeline_is_deterministic() {
    let d = Dir::new();
    let (mdp, set) = (d.s("mdp.json"), d.s("set.json"));
    ok(&[
        "demo",
        &mdp,
        "--env-set",
        &set,
        "--env",
        "a-only",
        "-n",
        "3",
        "--horizon",
        "3",
        "-o",
        &d.s("demos.jsonl"),
        "--seed",
        "4",
    ]);
    let demos = std::fs::read_to_string(d.p("demos.jsonl")).unwrap();
    assert_eq!(demos.lines().count(), 3);
    assert!(demos.lines().all(|l| l.contains("\"env\":\"a-only\"")));
    let birl = |threads: usize, samples: &str| {
        let o = edirl(
            &[
                "birl",
                &mdp,
                "--env-set",
                &set,
                "--demos",
                &d.s("demos.jsonl"),
                "--steps",
                "600",
                "--burn-in",
                "400",
                "--chains",
                "3",
                "--samples-out",
                &d.s(samples),
                "--json",
                "--seed",
                "9",
            ],
            threads,
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let one = birl(1, "b1.json");
    let two = birl(2, "b2.json");
    assert_eq!(one, two, "same seed, different thread counts, different output");
    assert_eq!(std::fs::read(d.p("b1.json")).unwrap(), std::fs::read(d.p("b2.json")).unwrap());
    let summary: serde_json::Value = serde_json::from_str(&one).unwrap();
    assert_eq!(summary["n_samples"], 1800);
    // Goal 1 was reached in every demonstration: its mean reward is high.
    assert!(summary["mean"][1].as_f64().unwrap() > 0.6, "{summary}");
    // Having seen only "a-only", the informative next environment is one where goal 2 is reachable.
    let design: serde_json::Value =
        serde_json::from_str(&ok(&["design", &mdp, "--env-set", &set, "--belief", &d.s("b1.json"), "--json"])).unwrap();
    let env = design["env"].as_str().unwrap();
    assert!(env == "b-only" || env == "both", "{design}");
    assert!(design["regret"].as_f64().unwrap() > design["base_regret"].as_f64().unwrap());
}

fn tiny_config(d: &Dir) -> String {
    d.write(
        "run.json",
        r#"{"problem": {"kind": "files", "mdp": "mdp.json", "env_set": "set.json"},
            "methods": ["ed", "dr", "fixed"], "expert": {"beta": 30, "horizon": 3},
            "loop": {"rounds": 2, "trajectories_per_round": 1, "design_samples": 50,
                     "birl": {"beta": 20, "burn_in": 300, "steps": 300, "chains": 2}}}"#,
    )
}

#[test]
fn run_writes_results_and_resumes_exactly() {
    let d = Dir::new();
    let cfg = tiny_config(&d);
    let out = d.s("out");
    ok(&["run", &cfg, "-o", &out, "--quiet", "--seed", "3"]);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.p("out/summary.json")).unwrap()).unwrap();
    assert_eq!(summary.as_array().unwrap().len(), 3);
    for m in summary.as_array().unwrap() {
        assert_eq!(m["rounds"].as_array().unwrap().len(), 2);
    }
    let fixed = &summary[2];
    assert!(fixed["rounds"].as_array().unwrap().iter().all(|r| r["env"] == "a-only"));
    let rounds = d.p("out/ed/rounds.jsonl");
    let full = std::fs::read_to_string(&rounds).unwrap();
    assert_eq!(full.lines().count(), 2);
    // Interrupt after round 1 (drop the last line) and resume: the result is identical.
    let first: String = full.lines().next().unwrap().to_string() + "\n";
    std::fs::write(&rounds, first).unwrap();
    ok(&["run", &cfg, "-o", &out, "--quiet", "--seed", "3", "--resume", "--method", "ed"]);
    // Identical except for the wall-clock timings.
    let strip = |text: &str| -> Vec<serde_json::Value> {
        text.lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("design_seconds");
                v.as_object_mut().unwrap().remove("inference_seconds");
                v
            })
            .collect()
    };
    assert_eq!(strip(&std::fs::read_to_string(&rounds).unwrap()), strip(&full));
    // Resuming with another seed is refused.
    fails(
        &["run", &cfg, "-o", &out, "--quiet", "--seed", "4", "--resume"],
        &["config.json", "--resume", "seed = 3, this one has 4"],
    );
}

#[test]
fn bad_inputs_give_one_line_errors() {
    let d = Dir::new();
    let mdp = d.s("mdp.json");
    let set = d.s("set.json");
    // Malformed JSON.
    let bad = d.write("bad.json", "{\"n_states\": 2,");
    fails(&["solve", &bad], &["bad.json"]);
    // A row that does not sum to 1.
    let bad = d.write(
        "row.json",
        &MDP.replace("[[[1, 1.0]], [[1, 1.0]], [[1, 1.0]]]", "[[[1, 0.5]], [[1, 1.0]], [[1, 1.0]]]"),
    );
    fails(&["solve", &bad], &["row.json", "transitions[1][0]", "sum to 0.5"]);
    // NaN is not JSON; a string where a number belongs names the field.
    let bad = d.write("nan.json", &MDP.replace("\"reward\": [0, 1, 1, 0]", "\"reward\": [0, NaN, 1, 0]"));
    fails(&["solve", &bad], &["nan.json"]);
    let bad = d.write("str.json", &MDP.replace("\"reward\": [0, 1, 1, 0]", "\"reward\": [0, \"x\", 1, 0]"));
    fails(&["solve", &bad], &["str.json", "reward[1]"]);
    // Missing file.
    fails(&["solve", &d.s("nope.json")], &["nope.json", "cannot read"]);
    // Trajectories: state and action out of range, unknown environment, malformed line.
    let t = d.write("t1.jsonl", "{\"env\": \"a-only\", \"steps\": [[9, 0]]}\n");
    fails(&["birl", &mdp, "--env-set", &set, "--demos", &t], &["t1.jsonl", "line 1", "state 9 is out of range"]);
    let t = d.write(
        "t2.jsonl",
        "{\"env\": \"a-only\", \"steps\": [[0, 0]]}\n\n{\"env\": \"a-only\", \"steps\": [[0, 7]]}\n",
    );
    fails(&["birl", &mdp, "--env-set", &set, "--demos", &t], &["t2.jsonl", "line 3", "action 7 is out of range"]);
    let t = d.write("t3.jsonl", "{\"env\": \"zzz\", \"steps\": [[0, 0]]}\n");
    fails(&["birl", &mdp, "--env-set", &set, "--demos", &t], &["t3.jsonl", "line 1", "env", "zzz"]);
    let t = d.write("t4.jsonl", "{\"env\": \"a-only\", \"steps\": [[0, 0]\n");
    fails(&["birl", &mdp, "--env-set", &set, "--demos", &t], &["t4.jsonl", "line 1"]);
    // Environment sets: duplicate ids, unknown base, wrong kind.
    let s = d.write("s1.json", &set_json().replace("\"id\": \"both\"", "\"id\": \"b-only\""));
    fails(&["design", &mdp, "--env-set", &s, "--belief", &mdp], &["s1.json", "duplicate id"]);
    let s = d.write("s2.json", &set_json().replace("\"base\": \"a-only\"", "\"base\": \"nowhere\""));
    fails(&["demo", &mdp, "--env-set", &s], &["s2.json", "base", "nowhere"]);
    // Unknown environment id on the command line.
    fails(&["demo", &mdp, "--env-set", &set, "--env", "mystery"], &["--env", "mystery"]);
    // Belief with the wrong dimension.
    let b = d.write("belief.json", "{\"samples\": [[0.1, 0.2]]}");
    fails(&["design", &mdp, "--env-set", &set, "--belief", &b], &["belief.json", "samples[0]"]);
    // Config errors name the file and field.
    let c = d.write("c.json", "{\"problem\": {\"kind\": \"maze\", \"layout\": \"original\"}, \"methods\": [\"ed\"], \"expert\": {\"beta\": 30, \"horizon\": 3}, \"loop\": {\"rounds\": 1, \"trajectories_per_round\": 1, \"design_samples\": 5, \"birl\": {\"beta\": 20, \"burn_in\": 10, \"steps\": 10, \"chains\": 0}}}");
    fails(&["run", &c, "-o", &d.s("o2"), "--quiet"], &["c.json", "chains"]);
    let c = d.write("c2.json", "{\"problem\": {\"kind\": \"maze\", \"layuot\": \"original\"}}");
    fails(&["run", &c, "-o", &d.s("o3"), "--quiet"], &["c2.json", "layuot"]);
    // Bad numbers on the command line.
    fails(&["solve", &mdp, "--tol=-1"], &["--tol"]);
    assert!(Path::new(&mdp).exists());
}

#[test]
fn structured_set_design_with_extended_vi_and_exhaustive_agree_on_a_tiny_set() {
    let d = Dir::new();
    let choice = |t1: usize, t2: usize| format!(r#"{{"transitions": [[[0, 1.0]], [[{t1}, 1.0]], [[{t2}, 1.0]]]}}"#);
    let absorbing = |s: usize| format!(r#"[{{"transitions": [[[{s}, 1.0]], [[{s}, 1.0]], [[{s}, 1.0]]]}}]"#);
    let set = format!(
        r#"{{"kind": "structured", "n_states": 4, "n_actions": 3, "choices": [[{}, {}, {}], {}, {}, {}]}}"#,
        choice(1, 3),
        choice(3, 2),
        choice(1, 2),
        absorbing(1),
        absorbing(2),
        absorbing(3)
    );
    let set = d.write("structured.json", &set);
    let b = d.write("b.json", "{\"samples\": [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0.5, 0.5, 0]]}");
    let mdp = d.s("mdp.json");
    let evi: serde_json::Value =
        serde_json::from_str(&ok(&["design", &mdp, "--env-set", &set, "--belief", &b, "--json"])).unwrap();
    let ex: serde_json::Value = serde_json::from_str(&ok(&[
        "design",
        &mdp,
        "--env-set",
        &set,
        "--belief",
        &b,
        "--method",
        "exhaustive",
        "--json",
    ]))
    .unwrap();
    assert_eq!(evi["env"], "s0=2", "{evi}");
    assert_eq!(ex["env"], evi["env"]);
    assert!((evi["regret"].as_f64().unwrap() - ex["regret"].as_f64().unwrap()).abs() < 1e-9);
}

#[test]
fn session_commands_end_to_end() {
    let d = Dir::new();
    let dir = d.s("sess");
    let settings = d.write(
        "settings.json",
        r#"{"birl": {"beta": 20, "burn_in": 300, "steps": 300, "chains": 2}, "design_samples": 30, "candidates": 5}"#,
    );
    ok(&["session", "new", &dir, "--maze", "original", "--config", &settings, "--seed", "2"]);
    fails(&["session", "new", &dir, "--maze", "original"], &["session.json", "already exists"]);
    let p: serde_json::Value = serde_json::from_str(&ok(&["session", "propose", &dir, "--json"])).unwrap();
    assert_eq!(p["round"], 1);
    // Re-running propose without new demonstrations returns the same proposal.
    let again: serde_json::Value = serde_json::from_str(&ok(&["session", "propose", &dir, "--json"])).unwrap();
    assert_eq!(p, again);
    ok(&["session", "observe", &dir, "--simulate"]);
    // A trajectory file with an impossible move is refused with the file named.
    let env = p["env"].as_str().unwrap();
    let bad = d.write("bad.jsonl", &format!("{{\"env\": \"{env}\", \"steps\": [[10, 2]], \"end\": 12}}\n"));
    fails(&["session", "observe", &dir, "--trajectory", &bad], &["bad.jsonl", "line 1", "cannot lead to state"]);
    let st: serde_json::Value = serde_json::from_str(&ok(&["session", "status", &dir, "--json"])).unwrap();
    assert_eq!(st["n_demos"], 1);
    assert_eq!(st["stale"], true);
    let p2: serde_json::Value = serde_json::from_str(&ok(&["session", "propose", &dir, "--json"])).unwrap();
    assert_eq!(p2["round"], 2);
    let text = ok(&["session", "status", &dir]);
    assert!(text.contains("2 rounds, 1 demonstrations"), "{text}");
    assert!(d.p("sess/posterior-mean.png").exists());
    // A hand-edited session file is named.
    std::fs::write(d.p("sess/proposal.json"), "{\"round\": \"x\"}").unwrap();
    fails(&["session", "status", &dir], &["proposal.json", "round"]);
    fails(&["serve", &d.s("nowhere")], &["session.json", "no session here"]);
}
