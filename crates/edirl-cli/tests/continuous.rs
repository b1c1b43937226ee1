//! `edirl continuous` and `edirl units` through the binary: with the `mujoco` feature, the tiny profile on the
//! point-mass maze end to end (every method; seconds, not a result), a rerun that recomputes nothing and writes
//! the same table, `units list|run`, and bad flags answered with one line and exit 2; without the feature, a
//! one-line error. `scripts/test.sh` runs this file with `--features mujoco`.

use std::process::{Command, Output};

fn edirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl")
}

#[cfg(not(feature = "mujoco"))]
#[test]
fn continuous_without_mujoco_says_how_to_get_it() {
    for cmd in ["continuous", "units"] {
        let o = edirl(&[cmd, "--profile", "tiny"]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains("built without MuJoCo"), "{err}");
    }
}

#[cfg(feature = "mujoco")]
mod with_mujoco {
    use super::edirl;
    use serde_json::Value;

    fn ok(args: &[&str]) -> (String, String) {
        let o = edirl(args);
        assert!(o.status.success(), "edirl {args:?}: {}", String::from_utf8_lossy(&o.stderr));
        (String::from_utf8_lossy(&o.stdout).into_owned(), String::from_utf8_lossy(&o.stderr).into_owned())
    }

    fn fails(args: &[&str], want: &str) {
        let o = edirl(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "edirl {args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.contains(want), "edirl {args:?}: wanted {want:?} in {err}");
    }

    #[test]
    fn tiny_maze_experiment_end_to_end_and_rerun() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("c");
        let o = out.to_str().unwrap();
        let args = ["continuous", "--profile", "tiny", "--seeds", "2", "--methods", "ed,dr,airl,gail,bc", "--out", o];
        let (_, err) = ok(&args);
        assert!(err.contains("| ED-AIRL |") && err.contains("| BC |"), "{err}");
        let table = std::fs::read_to_string(out.join("table.csv")).unwrap();
        // 5 methods x 2 sets, 2 runs each.
        assert_eq!(table.lines().count(), 11, "{table}");
        assert!(table.lines().skip(1).all(|l| l.split(',').nth(2) == Some("2")), "{table}");
        let report: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
        // ED and DR: two rounds each, the base design first.
        for tag in ["ed/seed-0", "ed/seed-1", "dr/seed-0", "dr/seed-1"] {
            let s = report["selections"][tag].as_array().unwrap();
            assert_eq!(s.len(), 2, "{tag}");
            assert_eq!(s[0], "demo:0", "{tag}");
        }
        // The disabled design (demo:19) is never evaluated; the other 19 + 10 are.
        let run = &report["runs"][0]["sets"];
        assert_eq!(run["demo"].as_array().unwrap().len(), 19);
        assert_eq!(run["test"].as_array().unwrap().len(), 10);
        assert!(out.join("selection.png").exists() && out.join("units.csv").exists());

        // A rerun finds every unit done and writes the same table.
        let (stdout, _) = ok(&["units", "run", o]);
        let v: Value = serde_json::from_str(stdout.trim()).unwrap();
        assert_eq!((v["ran"].as_u64(), v["failed"].as_u64()), (Some(0), Some(0)), "{stdout}");
        ok(&args);
        assert_eq!(std::fs::read_to_string(out.join("table.csv")).unwrap(), table);
        let (list, _) = ok(&["units", "list", o]);
        assert!(list.contains("expert") && list.contains("evaluate") && list.contains("done"), "{list}");
        fails(&["units", "run", o, "0123"], "id");

        // --report-only: on the finished folder, the same table; with an evaluation unit gone (a run killed in
        // its evaluations), a partial table, exit 2, and nothing run; then an ordinary rerun completes it.
        let report_only: Vec<&str> = args.iter().copied().chain(["--report-only"]).collect();
        ok(&report_only);
        assert_eq!(std::fs::read_to_string(out.join("table.csv")).unwrap(), table);
        let units = std::fs::read_to_string(out.join("units.csv")).unwrap();
        assert!(units.starts_with("id,kind,seconds,started_at,finished_at\n"), "{units}");
        for l in units.lines().skip(1) {
            let f: Vec<f64> = l.split(',').skip(2).map(|x| x.parse().unwrap()).collect();
            assert!(f.len() == 3 && (f[2] - f[1] - f[0]).abs() < 1e-2 && f[2] > 1.7e9, "a unit's timeline: {l}");
        }
        let eval_id = units
            .lines()
            .find_map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f.get(1) == Some(&"evaluate")).then(|| f[0].to_string())
            })
            .expect("an evaluation unit in units.csv");
        let unit_dir = out.join("units").join("units").join(&eval_id);
        assert!(unit_dir.exists(), "{}", unit_dir.display());
        std::fs::remove_dir_all(&unit_dir).unwrap();
        let o2 = edirl(&report_only);
        let err = String::from_utf8_lossy(&o2.stderr);
        assert_eq!(o2.status.code(), Some(2), "{err}");
        assert!(err.contains("report only: 1 needed unit(s) not done"), "{err}");
        assert!(std::fs::read_to_string(out.join("table.md")).unwrap().contains("**Partial:**"));
        assert!(!unit_dir.exists(), "--report-only ran a unit");
        ok(&args);
        assert_eq!(std::fs::read_to_string(out.join("table.csv")).unwrap(), table);
        let empty = dir.path().join("empty");
        fails(&["continuous", "--profile", "tiny", "--report-only", "--out", empty.to_str().unwrap()], "--report-only");
    }

    #[test]
    fn bad_flags_are_one_line_errors() {
        let dir = tempfile::tempdir().unwrap();
        let o = dir.path().join("c");
        let o = o.to_str().unwrap();
        fails(&["continuous", "--profile", "huge", "--out", o], "--profile");
        fails(&["continuous", "--profile", "tiny", "--task", "moon", "--out", o], "--task");
        fails(&["continuous", "--profile", "tiny", "--methods", "ed,xx", "--out", o], "--methods");
        fails(&["continuous", "--profile", "tiny", "--methods", "ed,ed", "--out", o], "twice");
        fails(&["continuous", "--profile", "tiny", "--seeds", "0", "--out", o], "--seeds");
        fails(&["continuous", "--profile", "tiny", "--jobs", "0", "--out", o], "--jobs");
        let cfg = dir.path().join("cfg.json");
        std::fs::write(&cfg, r#"{"rounds": 0}"#).unwrap();
        fails(&["continuous", "--profile", "tiny", "--config", cfg.to_str().unwrap(), "--out", o], "rounds");
        std::fs::write(&cfg, r#"{"roundz": 2}"#).unwrap();
        fails(&["continuous", "--profile", "tiny", "--config", cfg.to_str().unwrap(), "--out", o], "roundz");
        std::fs::write(&cfg, r#"{"inner_warm_start": {"total_timesteps": 0}}"#).unwrap();
        fails(&["continuous", "--profile", "tiny", "--config", cfg.to_str().unwrap(), "--out", o], "inner_warm_start");
        std::fs::write(&cfg, r#"{"inner_warm_start": {"steps": 1000}}"#).unwrap();
        fails(
            &["continuous", "--profile", "tiny", "--config", cfg.to_str().unwrap(), "--out", o],
            "unknown field `steps`",
        );
        std::fs::write(&cfg, r#"{"rounds": 30}"#).unwrap();
        fails(&["continuous", "--profile", "tiny", "--config", cfg.to_str().unwrap(), "--out", o], "demos_per_design");
        fails(&["continuous", "--profile", "tiny", "--demo-set", "/nonexistent.json", "--out", o], "--demo-set");
        fails(&["units", "list", dir.path().to_str().unwrap()], "no units");
    }
}
