//! `edirl rime train` and `edirl continuous --methods rime` through the binary: with the `mujoco` feature, a tiny
//! RIME run on two maze designs, an interrupted run resumed bitwise, `evaluate --policy` of its policy, bad input
//! answered with one line and exit 2, and the tiny continuous experiment with RIME beside DR-AIRL (seconds, not a
//! result); without the feature, a one-line error.

use std::process::{Command, Output};

fn edirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl")
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn rime_without_mujoco_says_how_to_get_it() {
    let o = edirl(&["rime", "train"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("built without MuJoCo"), "{err}");
}

#[cfg(feature = "mujoco")]
mod with_mujoco {
    use super::edirl;
    use serde_json::Value;
    use std::path::Path;

    fn ok(args: &[&str]) -> String {
        let o = edirl(args);
        assert!(o.status.success(), "edirl {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    }

    fn fails(args: &[&str], want: &str) {
        let o = edirl(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "edirl {args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(want) && !err.contains("panicked"), "want {want:?} in: {err}");
    }

    fn read(p: &Path) -> Vec<u8> {
        std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    /// Demonstrations of a tiny maze policy in `design`.
    fn demos(dir: &Path, design: &str, name: &str) -> String {
        let pol = dir.join("expert");
        if !pol.join("policy.json").exists() {
            let cfg = dir.join("ppo.json");
            std::fs::write(&cfg, r#"{"n_steps": 500, "batch_size": 250, "n_epochs": 1}"#).unwrap();
            let (c, o) = (cfg.display().to_string(), pol.display().to_string());
            ok(&[
                "--quiet", "expert", "train", "--task", "maze", "--design", "base", "--steps", "1000", "--config", &c,
                "--out", &o,
            ]);
        }
        let out = dir.join(name).display().to_string();
        let p = pol.join("policy.json").display().to_string();
        ok(&["expert", "rollouts", "--policy", &p, "--task", "maze", "--design", design, "-n", "2", "--out", &out]);
        out
    }

    #[test]
    fn maze_rime_trains_resumes_exactly_and_refuses_bad_input() {
        let dir = tempfile::tempdir().unwrap();
        let d0 = demos(dir.path(), "base", "base.jsonl");
        let sets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/reference-env-sets/maze/demo.json");
        let d1 =
            if sets.exists() { demos(dir.path(), &format!("{}:3", sets.display()), "three.jsonl") } else { d0.clone() };
        let cfg = dir.path().join("rime.json");
        std::fs::write(
            &cfg,
            r#"{"iterations": 3, "disc_hidden": [16, 16], "disc_batch": 64, "passes": 1, "warmup_iterations": 1,
                "warmup_passes": 2, "obs_norm_iterations": 2, "ppo": {"n_steps": 250, "batch_size": 125, "n_epochs": 1}}"#,
        )
        .unwrap();
        let c = cfg.display().to_string();
        let (whole, sliced) = (dir.path().join("whole"), dir.path().join("sliced"));
        let (w, s) = (whole.display().to_string(), sliced.display().to_string());
        let base = ["--seed", "3", "rime", "train", "--task", "maze", "--demos", &d0, "--demos", &d1, "--config", &c];
        let o = edirl(&[&["--quiet", "--json"], &base[..], &["--out", &w]].concat());
        assert!(o.status.success() && o.stderr.is_empty(), "{}", String::from_utf8_lossy(&o.stderr));
        let summary: Value = serde_json::from_slice(&o.stdout).expect("--json prints one JSON object");
        assert_eq!(summary["run"]["iterations_done"], 3);
        assert_eq!(summary["run"]["method"], "rime");
        assert_eq!(summary["last"]["argmin_share"].as_array().unwrap().len(), 2);
        ok(&[&base[..], &["--out", &s, "--max-iterations", "1"]].concat());
        let rec: Value = serde_json::from_slice(&read(&sliced.join("run.json"))).unwrap();
        assert_eq!((rec["complete"].as_bool(), rec["iterations_done"].as_u64()), (Some(false), Some(1)));
        let said = ok(&[&base[..], &["--out", &s, "--resume"]].concat());
        assert!(said.contains("resuming exactly after iteration 1"), "{said}");
        assert!(read(&whole.join("policy.json")) == read(&sliced.join("policy.json")), "resume is not exact");
        let csv = String::from_utf8(read(&whole.join("rime.csv"))).unwrap();
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(csv.lines().next().unwrap().contains(",return_1,argmin_0,argmin_1,"), "{csv}");
        // A finished run is left alone; a resume with another seed is refused; a used folder too.
        assert!(ok(&[&base[..], &["--out", &s, "--resume"]].concat()).contains("already complete"));
        let mut other = base.to_vec();
        other[1] = "4";
        fails(&[&other[..], &["--out", &s, "--resume"]].concat(), "another");
        fails(&[&base[..], &["--out", &s]].concat(), "--resume");

        // The policy deployed by its mean action with `evaluate --policy`.
        let ev = dir.path().join("eval").display().to_string();
        let p = whole.join("policy.json").display().to_string();
        ok(&[
            "--quiet",
            "evaluate",
            "--task",
            "maze",
            "--policy",
            &p,
            "--design",
            "base",
            "--episodes",
            "1",
            "--out",
            &ev,
        ]);
        assert!(dir.path().join("eval/evaluation.json").exists());

        // Bad input: one line naming the flag or field, exit 2.
        let o = dir.path().join("bad").display().to_string();
        fails(&["rime", "train", "--task", "walrus", "--demos", &d0, "--out", &o], "--task");
        fails(&["rime", "train", "--task", "hopper", "--demos", &d0, "--out", &o], "--demos");
        fails(&["rime", "train", "--task", "maze", "--demos", "/nonexistent.jsonl", "--out", &o], "nonexistent");
        fails(&["rime", "train", "--task", "maze", "--demos", &d0, "--out", &o, "--max-demos", "0"], "--max-demos");
        fails(&["rime", "train", "--task", "maze", "--demos", &d0, "--out", &o, "--iterations", "0"], "iterations");
        let bad = dir.path().join("bad.json");
        for (text, want) in [
            (r#"{"disc_batch": 0}"#, "disc_batch"),
            (r#"{"grad_penalty": -1}"#, "grad_penalty"),
            (r#"{"ppo": {"normalize_reward": true}}"#, "ppo.normalize_reward"),
            (r#"{"ppo": {"nope": 1}}"#, "ppo.nope"),
            (r#"[1]"#, "object"),
        ] {
            std::fs::write(&bad, text).unwrap();
            let b = bad.display().to_string();
            fails(&["rime", "train", "--task", "maze", "--demos", &d0, "--out", &o, "--config", &b], want);
        }
    }

    #[test]
    fn tiny_continuous_experiment_with_rime() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("c");
        let o = out.to_str().unwrap();
        let err = ok(&["continuous", "--profile", "tiny", "--seeds", "1", "--methods", "dr,rime", "--out", o]);
        assert!(err.contains("| RIME |") && err.contains("| DR-AIRL |"), "{err}");
        let report: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        // RIME imitates on DR's designs: the base, then one drawn from the pool.
        assert_eq!(report["selections"]["rime/seed-0"], report["selections"]["dr/seed-0"]);
        assert_eq!(report["selections"]["rime/seed-0"][0], "demo:0");
        let table = std::fs::read_to_string(out.join("table.csv")).unwrap();
        assert!(
            table.lines().any(|l| l.starts_with("rime,demo,1,"))
                && table.lines().any(|l| l.starts_with("rime,test,1,"))
        );
        let sel = std::fs::read_to_string(out.join("selection.csv")).unwrap();
        assert!(sel.lines().filter(|l| l.starts_with("rime,")).count() >= 19, "{sel}");
        fails(&["continuous", "--profile", "tiny", "--methods", "rime,rime", "--out", o], "twice");
    }
}
