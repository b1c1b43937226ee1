//! `edirl expert ...`: with the `mujoco` feature the commands of `edirl_mujoco::cli` (trained on the point-mass
//! maze at a tiny budget, interrupted and resumed exactly, rolled out); without it, a one-line error saying how
//! to get them. `scripts/test.sh` runs this file with `--features mujoco` after the MuJoCo setup step.

use std::process::{Command, Output};

fn edirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl")
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn expert_without_mujoco_says_how_to_get_it() {
    let o = edirl(&["expert", "train", "--task", "hopper", "--design", "base", "--out", "x"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains("built without MuJoCo") && err.contains("--features mujoco"), "{err}");
}

#[cfg(feature = "mujoco")]
mod with_mujoco {
    use super::edirl;
    use serde_json::Value;

    fn ok(args: &[&str]) -> String {
        let o = edirl(args);
        assert!(o.status.success(), "edirl {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    }

    fn read(p: &std::path::Path) -> Vec<u8> {
        std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
    }

    #[test]
    fn maze_expert_trains_resumes_exactly_and_rolls_out() {
        let dir = tempfile::tempdir().unwrap();
        let (whole, sliced) = (dir.path().join("whole"), dir.path().join("sliced"));
        let (whole_s, sliced_s) = (whole.display().to_string(), sliced.display().to_string());
        // Two small PPO updates (2 copies x 500 steps each) instead of the maze's expert budget.
        let cfg = dir.path().join("ppo.json");
        std::fs::write(&cfg, r#"{"n_steps": 500, "batch_size": 250, "n_epochs": 2}"#).unwrap();
        let cfg_s = cfg.display().to_string();
        let args = |out: &str| -> Vec<String> {
            let a = ["--seed", "4", "expert", "train", "--task", "maze", "--design", "base", "--steps", "2000"];
            a.iter().chain(&["--config", &cfg_s, "--out", out]).map(|s| s.to_string()).collect()
        };
        let run = |mut a: Vec<String>, extra: &[&str]| {
            a.extend(extra.iter().map(|s| s.to_string()));
            ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
        };
        let said = run(args(&whole_s), &["--quiet"]);
        assert!(said.is_empty(), "--quiet still printed: {said}");
        run(args(&sliced_s), &["--max-updates", "1"]);
        let rec: Value = serde_json::from_slice(&read(&sliced.join("train.json"))).unwrap();
        assert_eq!((rec["complete"].as_bool(), rec["steps_done"].as_u64()), (Some(false), Some(1000)));
        let said = run(args(&sliced_s), &["--resume"]);
        assert!(said.contains("resuming exactly after 1000 steps"), "{said}");
        assert!(read(&whole.join("policy.json")) == read(&sliced.join("policy.json")), "resume is not exact");
        assert!(read(&whole.join("curve.csv")) == read(&sliced.join("curve.csv")));
        assert!(read(&whole.join("curve.png")).starts_with(b"\x89PNG"));

        let demos = dir.path().join("demos.jsonl");
        let policy = whole.join("policy.json").display().to_string();
        let demos_s = demos.display().to_string();
        ok(&[
            "expert", "rollouts", "--policy", &policy, "--task", "maze", "--design", "base", "-n", "3", "--out",
            &demos_s,
        ]);
        let text = String::from_utf8(read(&demos)).unwrap();
        let eps: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(eps.len(), 3);
        for e in &eps {
            assert_eq!((e["task"].as_str(), e["design"].as_str()), (Some("maze"), Some("base")));
            assert_eq!(e["acts"].as_array().unwrap().len(), 250);
            assert_eq!(e["obs"].as_array().unwrap().len(), 251);
        }

        // Bad input: one line, exit 2, naming the flag.
        let o = edirl(&["expert", "train", "--task", "walrus", "--design", "base", "--out", &whole_s]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("--task") && err.trim_end().lines().count() == 1, "{err}");
    }
}
