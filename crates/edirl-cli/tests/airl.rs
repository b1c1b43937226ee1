//! `edirl airl train` / `edirl gail train` through the binary: with the `mujoco` feature, a tiny AIRL run on the
//! point-mass maze from demonstrations of an (untrained) policy, interrupted and resumed bitwise, AIRL-ME over two
//! designs, GAIL, and bad input answered with one line and exit 2; without the feature, a one-line error.
//! `scripts/test.sh` runs this file with `--features mujoco`.

use std::process::{Command, Output};

fn edirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl")
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn airl_without_mujoco_says_how_to_get_it() {
    for cmd in ["airl", "gail"] {
        let o = edirl(&[cmd, "train", "--task", "maze", "--demos", "d.jsonl", "--out", "x"]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("built without MuJoCo") && err.contains("--features mujoco"), "{err}");
    }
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

    /// A tiny policy and its demonstrations in `design` (the sets' files are not needed for `base`).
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
    fn maze_airl_trains_resumes_exactly_and_refuses_bad_input() {
        let dir = tempfile::tempdir().unwrap();
        let d = demos(dir.path(), "base", "base.jsonl");
        // Three iterations of 2 x 300 steps, small discriminator batches.
        let cfg = dir.path().join("airl.json");
        std::fs::write(
            &cfg,
            r#"{"iterations": 3, "disc_batch": 64, "disc_steps": 2, "ppo": {"n_steps": 300, "batch_size": 150, "n_epochs": 1}}"#,
        )
        .unwrap();
        let c = cfg.display().to_string();
        let (whole, sliced) = (dir.path().join("whole"), dir.path().join("sliced"));
        let (w, s) = (whole.display().to_string(), sliced.display().to_string());
        let o = super::edirl(&[
            "--seed", "3", "--quiet", "--json", "airl", "train", "--task", "maze", "--demos", &d, "--config", &c,
            "--out", &w,
        ]);
        assert!(o.status.success() && o.stderr.is_empty(), "--quiet printed: {}", String::from_utf8_lossy(&o.stderr));
        let summary: Value = serde_json::from_slice(&o.stdout).expect("--json prints one JSON object");
        assert_eq!(summary["run"]["iterations_done"], 3);
        assert_eq!(summary["last"]["iteration"], 3);
        ok(&[
            "--seed",
            "3",
            "airl",
            "train",
            "--task",
            "maze",
            "--demos",
            &d,
            "--config",
            &c,
            "--out",
            &s,
            "--max-iterations",
            "1",
        ]);
        let rec: Value = serde_json::from_slice(&read(&sliced.join("run.json"))).unwrap();
        assert_eq!((rec["complete"].as_bool(), rec["iterations_done"].as_u64()), (Some(false), Some(1)));
        assert_eq!(rec["method"], "airl");
        assert_eq!(rec["reward_mode"], "paper");
        let said = ok(&[
            "--seed", "3", "airl", "train", "--task", "maze", "--demos", &d, "--config", &c, "--out", &s, "--resume",
        ]);
        assert!(said.contains("resuming exactly after iteration 1"), "{said}");
        assert!(read(&whole.join("reward.json")) == read(&sliced.join("reward.json")), "resume is not exact");
        assert!(read(&whole.join("policy-0.json")) == read(&sliced.join("policy-0.json")));
        let csv = String::from_utf8(read(&whole.join("disc.csv"))).unwrap();
        assert_eq!(csv.lines().count(), 4, "{csv}");
        assert!(csv.starts_with("iteration,env_steps,disc_loss,disc_accuracy,expert_d,generator_d,true_return"));
        let reward: Value = serde_json::from_slice(&read(&whole.join("reward.json"))).unwrap();
        assert_eq!(reward["snapshots"].as_array().unwrap().len(), 3, "maze preset: the last 3 snapshots");

        // A resume with another seed or config is refused; a new run in a used folder too.
        fails(
            &["--seed", "4", "airl", "train", "--task", "maze", "--demos", &d, "--config", &c, "--out", &s, "--resume"],
            "seed: 3 recorded, 4 now",
        );
        fails(
            &["--seed", "3", "airl", "train", "--task", "maze", "--demos", &d, "--config", &c, "--out", &s],
            "--resume",
        );

        // AIRL-ME over two designs of the published set, and GAIL.
        let sets = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/reference-env-sets/maze/demo.json");
        if sets.exists() {
            let d3 = demos(dir.path(), &format!("{}:3", sets.display()), "three.jsonl");
            let me = dir.path().join("me").display().to_string();
            ok(&[
                "--quiet", "airl", "train", "--task", "maze", "--demos", &d, "--demos", &d3, "--config", &c, "--out",
                &me,
            ]);
            let rec: Value = serde_json::from_slice(&read(&dir.path().join("me/run.json"))).unwrap();
            assert_eq!(rec["method"], "airl-me");
            assert!(dir.path().join("me/policy-1.json").exists());
        }
        let gail = dir.path().join("gail").display().to_string();
        ok(&["--quiet", "gail", "train", "--task", "maze", "--demos", &d, "--config", &c, "--out", &gail]);
        assert!(!dir.path().join("gail/reward.json").exists(), "GAIL has no state-only reward");

        // Bad input: one line naming the flag or field, exit 2.
        let o = dir.path().join("bad").display().to_string();
        fails(&["airl", "train", "--task", "walrus", "--demos", &d, "--out", &o], "--task");
        fails(&["airl", "train", "--task", "hopper", "--demos", &d, "--out", &o], "--demos");
        fails(&["airl", "train", "--task", "maze", "--demos", "/nonexistent.jsonl", "--out", &o], "nonexistent");
        fails(&["airl", "train", "--task", "maze", "--demos", &d, "--out", &o, "--max-demos", "0"], "--max-demos");
        fails(&["airl", "train", "--task", "maze", "--demos", &d, "--out", &o, "--iterations", "0"], "iterations");
        fails(&["airl", "train", "--task", "maze", "--demos", &d, "--out", &o, "--reward-mode", "x"], "--reward-mode");
        let bad = dir.path().join("bad.json");
        for (text, want) in [
            (r#"{"disc_batch": 0}"#, "disc_batch"),
            (r#"{"ppo": {"hidden": [0]}}"#, "ppo.hidden"),
            (r#"{"ppo": {"nope": 1}}"#, "ppo.nope"),
            (r#"{"gamma": -1}"#, "gamma"),
            (r#"[1]"#, "object"),
        ] {
            std::fs::write(&bad, text).unwrap();
            let b = bad.display().to_string();
            fails(&["airl", "train", "--task", "maze", "--demos", &d, "--out", &o, "--config", &b], want);
        }
        fails(&["gail", "train", "--task", "maze", "--demos", &d, "--out", &o, "--reward-mode", "authors"], "authors");
        let broken = dir.path().join("broken.jsonl");
        std::fs::write(&broken, "{\"task\": \"maze\"}\n").unwrap();
        fails(&["airl", "train", "--task", "maze", "--demos", &broken.display().to_string(), "--out", &o], "line 1");
    }

    /// `expert all` on a two-design set (one disabled), `evaluate` of a learned reward and of a deployed policy
    /// with the levels it wrote, `bc train`; bad input refused.
    #[test]
    fn maze_experts_levels_evaluation_and_bc() {
        let dir = tempfile::tempdir().unwrap();
        let set = dir.path().join("tiny.json");
        std::fs::write(&set, r#"{"0": {"params_id": 0}, "1": {"params_id": 1, "disabled": true}}"#).unwrap();
        let cfg = dir.path().join("ppo.json");
        std::fs::write(&cfg, r#"{"n_steps": 500, "batch_size": 250, "n_epochs": 1}"#).unwrap();
        let (s, c) = (set.display().to_string(), cfg.display().to_string());
        let all = dir.path().join("all");
        let a = all.display().to_string();
        let args = [
            "--quiet", "expert", "all", "--task", "maze", "--set", &s, "--out", &a, "--steps", "2000", "--config", &c,
            "-n", "2",
        ];
        ok(&args);
        let levels: Value = serde_json::from_slice(&read(&all.join("levels.json"))).unwrap();
        let key = format!("{s}:0");
        assert!(levels[&key]["random"].is_f64() && levels[&key]["expert"].is_f64(), "{levels}");
        assert!(levels.get(format!("{s}:1")).is_none(), "a disabled design has no levels");
        let demos1 = String::from_utf8(read(&all.join("demos/tiny-1.jsonl"))).unwrap();
        assert_eq!(demos1.lines().count(), 2, "the disabled design still gets demonstrations");
        let before = read(&all.join("experts/tiny-0/policy.json"));
        ok(&args);
        assert!(before == read(&all.join("experts/tiny-0/policy.json")), "a rerun retrains a finished expert");

        // BC on the demonstrations, deployed with the levels; a learned reward scored by a fresh PPO.
        let d0 = all.join("demos/tiny-0.jsonl").display().to_string();
        let bc = dir.path().join("bc.json").display().to_string();
        ok(&["--quiet", "bc", "train", "--task", "maze", "--demos", &d0, "--out", &bc]);
        let lv = all.join("levels.json").display().to_string();
        let ev = dir.path().join("ev-bc");
        let e = ev.display().to_string();
        ok(&[
            "--quiet",
            "evaluate",
            "--task",
            "maze",
            "--policy",
            &bc,
            "--set",
            &s,
            "--levels",
            &lv,
            "--episodes",
            "2",
            "--out",
            &e,
        ]);
        let out: Value = serde_json::from_slice(&read(&ev.join("evaluation.json"))).unwrap();
        let rows = out["designs"].as_array().unwrap();
        assert_eq!(rows.len(), 1, "only the enabled design is scored: {out}");
        assert!(rows[0]["score"].is_f64() && rows[0]["train_return"].is_null());
        assert!(out["sets"]["tiny"]["mean"].is_f64());
        assert!(String::from_utf8(read(&ev.join("evaluation.md"))).unwrap().contains("| tiny |"));

        let airl_cfg = dir.path().join("airl.json");
        std::fs::write(&airl_cfg, r#"{"iterations": 2, "disc_batch": 64, "disc_steps": 2, "ppo": {"n_steps": 300, "batch_size": 150, "n_epochs": 1}}"#).unwrap();
        let run = dir.path().join("airl").display().to_string();
        ok(&[
            "--quiet",
            "airl",
            "train",
            "--task",
            "maze",
            "--demos",
            &d0,
            "--config",
            &airl_cfg.display().to_string(),
            "--out",
            &run,
        ]);
        // AIRL-ME over the enabled and the disabled design (no action has an effect there).
        let d1 = all.join("demos/tiny-1.jsonl").display().to_string();
        let me = dir.path().join("me-disabled");
        let m = me.display().to_string();
        ok(&[
            "--quiet",
            "airl",
            "train",
            "--task",
            "maze",
            "--demos",
            &d0,
            "--demos",
            &d1,
            "--config",
            &airl_cfg.display().to_string(),
            "--out",
            &m,
        ]);
        let rec: Value = serde_json::from_slice(&read(&me.join("run.json"))).unwrap();
        assert_eq!((rec["method"].as_str(), rec["complete"].as_bool()), (Some("airl-me"), Some(true)));
        let csv = String::from_utf8(read(&me.join("disc.csv"))).unwrap();
        assert!(!csv.contains("NaN") && !csv.contains("nan"), "{csv}");
        let reward = dir.path().join("airl/reward.json").display().to_string();
        let ev2 = dir.path().join("ev-airl");
        let e2 = ev2.display().to_string();
        ok(&[
            "--quiet",
            "evaluate",
            "--task",
            "maze",
            "--reward",
            &reward,
            "--design",
            "base",
            "--steps",
            "1200",
            "--episodes",
            "1",
            "--out",
            &e2,
        ]);
        let out: Value = serde_json::from_slice(&read(&ev2.join("evaluation.json"))).unwrap();
        assert!(out["designs"][0]["train_return"].is_f64(), "{out}");
        assert_eq!(out["ppo"]["total_timesteps"], 1200);

        let o = dir.path().join("bad").display().to_string();
        fails(&["evaluate", "--task", "maze", "--design", "base", "--out", &o], "--reward");
        fails(&["evaluate", "--task", "maze", "--policy", &bc, "--out", &o], "--set");
        fails(
            &["evaluate", "--task", "maze", "--policy", &bc, "--design", "base", "--episodes", "0", "--out", &o],
            "--episodes",
        );
        fails(
            &["evaluate", "--task", "maze", "--policy", &bc, "--design", "base", "--levels", &s, "--out", &o],
            "--levels",
        );
        fails(&["evaluate", "--task", "maze", "--reward", &bc, "--design", "base", "--out", &o], "--reward");
        fails(&["bc", "train", "--task", "hopper", "--demos", &d0, "--out", &o], "--demos");
        fails(&["expert", "all", "--task", "maze", "--set", &s, "--out", &o, "-n", "0"], "--episodes");
    }

    #[test]
    fn hopper_fixed_horizon_reaches_the_generator() {
        // An untrained Hopper falls within ~100 steps, so two iterations of 300 steps finish episodes when the
        // robot may fall, and none when --fixed-horizon runs every episode to its 1000-step limit.
        let dir = tempfile::tempdir().unwrap();
        let pol = dir.path().join("expert");
        let cfg = dir.path().join("ppo.json");
        std::fs::write(&cfg, r#"{"n_steps": 256, "batch_size": 128, "n_epochs": 1}"#).unwrap();
        let (c, po) = (cfg.display().to_string(), pol.display().to_string());
        ok(&[
            "--quiet", "expert", "train", "--task", "hopper", "--design", "base", "--steps", "256", "--config", &c,
            "--out", &po,
        ]);
        let d = dir.path().join("d.jsonl").display().to_string();
        let p = pol.join("policy.json").display().to_string();
        ok(&["expert", "rollouts", "--policy", &p, "--task", "hopper", "--design", "base", "-n", "1", "--out", &d]);
        let acfg = dir.path().join("airl.json");
        std::fs::write(
            &acfg,
            r#"{"iterations": 2, "disc_batch": 64, "disc_steps": 1, "ppo": {"n_envs": 1, "n_steps": 300, "batch_size": 150, "n_epochs": 1}}"#,
        )
        .unwrap();
        let ac = acfg.display().to_string();
        let finished = |fixed: bool| -> usize {
            let out = dir.path().join(format!("airl-{fixed}"));
            let o = out.display().to_string();
            let mut args =
                vec!["--quiet", "airl", "train", "--task", "hopper", "--demos", &d, "--config", &ac, "--out", &o];
            if fixed {
                args.push("--fixed-horizon");
            }
            ok(&args);
            let rec: Value = serde_json::from_slice(&read(&out.join("run.json"))).unwrap();
            assert_eq!(rec["fixed_horizon"], fixed);
            let csv = String::from_utf8(read(&out.join("disc.csv"))).unwrap();
            // true_return (column 7) is empty when no generator episode ended in that iteration.
            csv.lines().skip(1).filter(|l| !l.split(',').nth(6).unwrap_or("").is_empty()).count()
        };
        assert!(finished(false) > 0, "an untrained Hopper should fall within 600 steps");
        assert_eq!(finished(true), 0, "--fixed-horizon: no episode may end before 1000 steps");
    }
}
