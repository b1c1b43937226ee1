//! End-to-end runs of `edirl maze` and `edirl random-mdp` on tiny configurations (seconds): output shapes,
//! invariants and decodable figures.

use std::path::Path;
use std::process::Command;

fn edirl(args: &[&str]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).output().expect("run edirl");
    assert!(o.status.success(), "edirl {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

fn decodes(p: &Path) -> (u32, u32) {
    let img = image::open(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    (img.width(), img.height())
}

fn cells(grid: &[serde_json::Value], c: char) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for (y, row) in grid.iter().enumerate() {
        for (x, ch) in row.as_str().unwrap().chars().enumerate() {
            if ch == c {
                out.push((x, y));
            }
        }
    }
    out
}

#[test]
fn maze_experiment_tiny_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("maze");
    let o = out.display().to_string();
    // The tiny settings of every run in this test.
    let tiny =
        ["--rounds", "2", "--mcmc-steps", "4000", "--design-samples", "40", "--candidates", "10", "--test-mazes", "5"];
    let args: Vec<&str> =
        ["maze"].into_iter().chain(tiny).chain(["--seeds", "2", "--out", &o, "--seed", "7"]).collect();
    let stdout = edirl(&args);
    assert!(stdout.contains("figures:") && stdout.contains("ed.png"), "{stdout}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let runs = summary["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2, "two seeds");
    let base_grid: Vec<serde_json::Value> = runs[0][2]["rounds"][0]["maze"].as_array().unwrap().clone();
    for seed_runs in runs {
        let methods = seed_runs.as_array().unwrap();
        assert_eq!(methods.len(), 3);
        for m in methods {
            let rounds = m["rounds"].as_array().unwrap();
            assert_eq!(rounds.len(), 2);
            for r in rounds {
                let grid = r["maze"].as_array().unwrap();
                // The chosen maze keeps the start, the goals and the lava.
                for c in ['S', 'G', 'L'] {
                    assert_eq!(cells(grid, c), cells(&base_grid, c), "{c} moved in {}", r["env"]);
                }
                assert!(r["test_loss"].as_f64().unwrap() >= -1e-9);
                let g = r["goals_recovered"].as_u64().unwrap();
                assert!(g <= 3);
                assert_eq!(r["demonstrations"].as_array().unwrap().len(), 2);
                assert!(r["demonstrations"].as_array().unwrap().iter().all(|d| d["env"] == r["env"]));
            }
        }
        // The fixed method always shows the base maze.
        assert!(methods[2]["rounds"].as_array().unwrap().iter().all(|r| r["env"] == "base"));
    }
    // Aggregates over the two seeds: 3 methods x 2 rounds.
    let agg = summary["aggregate"].as_array().unwrap();
    assert_eq!(agg.len(), 6);
    assert!(agg.iter().all(|a| a["seeds"] == 2));
    // Figures of the first seed decode.
    let first = out.join("seed-7");
    for m in ["ed", "dr", "fixed"] {
        let (w, h) = decodes(&first.join(format!("{m}.png")));
        assert!(w > 300 && h > 300);
        for r in 1..=2 {
            for kind in ["maze", "mean", "sd"] {
                decodes(&first.join(m).join(format!("round-{r}-{kind}.png")));
            }
        }
    }
    assert!(!out.join("seed-8").join("ed.png").exists(), "figures only for the first seed by default");

    // The (seed, method) runs go side by side; each must equal the same method run alone (its own random
    // streams), apart from timings.
    let alone = dir.path().join("alone");
    let a = alone.display().to_string();
    let args: Vec<&str> = ["--quiet", "maze", "--method", "dr"]
        .into_iter()
        .chain(tiny)
        .chain(["--figures", "none", "--out", &a, "--seed", "8"])
        .collect();
    edirl(&args);
    let single: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(alone.join("summary.json")).unwrap()).unwrap();
    let timeless = |v: &serde_json::Value| {
        let mut v = v.clone();
        v.as_object_mut().unwrap().remove("seconds");
        for r in v["rounds"].as_array_mut().unwrap() {
            let r = r.as_object_mut().unwrap();
            r.remove("design_seconds");
            r.remove("inference_seconds");
        }
        v
    };
    assert_eq!(timeless(&single["runs"][0][0]), timeless(&runs[1][1]), "seed 8's DR alone and beside the others");
}

#[test]
fn maze_experiment_on_a_user_layout_with_resume() {
    let dir = tempfile::tempdir().unwrap();
    let layout = dir.path().join("small.maze");
    std::fs::write(&layout, "#######\n#S...G#\n#.#.#.#\n#..L..#\n#G....#\n#######\n").unwrap();
    let out = dir.path().join("o");
    let (l, o) = (layout.display().to_string(), out.display().to_string());
    let args = [
        "maze",
        "--layout",
        &l,
        "--method",
        "ed",
        "--rounds",
        "2",
        "--mcmc-steps",
        "2000",
        "--design-samples",
        "20",
        "--candidates",
        "5",
        "--test-mazes",
        "3",
        "--horizon",
        "8",
        "--out",
        &o,
        "--quiet",
    ];
    edirl(&args);
    let rounds = out.join("ed").join("rounds.jsonl");
    let full = std::fs::read_to_string(&rounds).unwrap();
    assert_eq!(full.lines().count(), 2);
    std::fs::write(&rounds, full.lines().next().unwrap().to_string() + "\n").unwrap();
    let mut resumed = args.to_vec();
    resumed.push("--resume");
    edirl(&resumed);
    let again = std::fs::read_to_string(&rounds).unwrap();
    let strip = |t: &str| -> Vec<serde_json::Value> {
        t.lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                let o = v.as_object_mut().unwrap();
                o.remove("design_seconds");
                o.remove("inference_seconds");
                v
            })
            .collect()
    };
    assert_eq!(strip(&again), strip(&full), "a resumed run continues exactly");
}

/// Beyond the paper: the information-gain method and joint inference of the expert's inverse temperature run
/// from the maze command; the summary carries the inferred beta, and a start outside its interval is refused.
#[test]
fn maze_experiment_with_information_gain_and_inferred_beta() {
    let dir = tempfile::tempdir().unwrap();
    let layout = dir.path().join("small.maze");
    std::fs::write(&layout, "#######\n#S...G#\n#.#.#.#\n#..L..#\n#G....#\n#######\n").unwrap();
    let out = dir.path().join("o");
    let (l, o) = (layout.display().to_string(), out.display().to_string());
    let mut args = vec![
        "maze",
        "--layout",
        &l,
        "--method",
        "info",
        "--rounds",
        "2",
        "--mcmc-steps",
        "2000",
        "--design-samples",
        "20",
        "--candidates",
        "5",
        "--test-mazes",
        "3",
        "--horizon",
        "8",
        "--infer-beta",
        "1:100",
        "--out",
        &o,
        "--quiet",
    ];
    edirl(&args);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let agg = summary["aggregate"].as_array().unwrap();
    assert_eq!(agg.len(), 2);
    assert_eq!(agg[0]["method"], "info");
    let beta = agg[1]["beta"][0].as_f64().expect("the inferred beta");
    assert!((1.0..=100.0).contains(&beta), "{beta}");
    assert!(out.join("info").join("rounds.jsonl").exists());
    args.extend(["--birl-beta", "500"]);
    let o2 = dir.path().join("o2").display().to_string();
    let n = args.iter().position(|a| *a == "--out").unwrap();
    args[n + 1] = &o2;
    let bad = std::process::Command::new(env!("CARGO_BIN_EXE_edirl")).args(&args).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("infer_beta") && err.lines().count() == 1, "{err}");
}

#[test]
fn random_mdp_experiment_tiny_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let o = out.display().to_string();
    edirl(&[
        "random-mdp",
        "--instances",
        "2",
        "--states",
        "8",
        "--actions",
        "2",
        "--rounds",
        "3",
        "--choices",
        "3",
        "--n-test",
        "10",
        "--mcmc-steps",
        "300",
        "--burn-in",
        "200",
        "--design-samples",
        "30",
        "--out",
        &o,
        "--quiet",
    ]);
    let by_round = std::fs::read_to_string(out.join("loss_by_round.csv")).unwrap();
    let lines: Vec<&str> = by_round.lines().collect();
    assert_eq!(lines[0], "method,round,mean,se,n");
    assert_eq!(lines.len(), 1 + 3 * 3, "3 methods x 3 rounds");
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(',').collect();
        let mean: f64 = f[2].parse().unwrap();
        assert!(mean.is_finite() && mean >= -1e-9, "{l}");
        assert_eq!(f[4], "2");
    }
    let by_rho = std::fs::read_to_string(out.join("loss_by_rho.csv")).unwrap();
    assert_eq!(by_rho.lines().count(), 1 + 3 * 11, "3 methods x 11 rho values");
    for p in ["loss_by_round.png", "loss_by_rho.png"] {
        let (w, h) = decodes(&out.join(p));
        assert!(w >= 400 && h >= 300);
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["instances"].as_array().unwrap().len(), 2);
    // Resume reuses the saved instances and reproduces the CSV.
    edirl(&[
        "random-mdp",
        "--instances",
        "2",
        "--states",
        "8",
        "--actions",
        "2",
        "--rounds",
        "3",
        "--choices",
        "3",
        "--n-test",
        "10",
        "--mcmc-steps",
        "300",
        "--burn-in",
        "200",
        "--design-samples",
        "30",
        "--out",
        &o,
        "--quiet",
        "--resume",
    ]);
    assert_eq!(std::fs::read_to_string(out.join("loss_by_round.csv")).unwrap(), by_round);
}
