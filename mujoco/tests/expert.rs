//! The `edirl-mujoco expert` binary: train (tiny budget), resume, rollouts (JSONL + npz), bad inputs; the MuJoCo
//! tasks and the point-mass maze.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use edirl_mujoco::reference_env_sets_dir;
use serde_json::Value;

fn bin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl-mujoco")).args(args).output().expect("spawn edirl-mujoco")
}

fn ok(args: &[&str]) {
    let o = bin(args);
    assert!(o.status.success(), "{args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
}

/// Fails with a one-line message containing `needle`.
fn fails_naming(args: &[&str], needle: &str) {
    let o = bin(args);
    assert_eq!(o.status.code(), Some(2), "{args:?}: exit code 2 for bad input");
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.trim_end().lines().count(), 1, "not one line: {err}");
    assert!(err.contains(needle), "{err:?} does not name {needle:?}");
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("edirl-mujoco-expert-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn swimmer_design() -> String {
    format!("{}:1", reference_env_sets_dir().join("swimmer/demo.json").display())
}

/// Entries of a zip with stored entries: (name, data).
fn unzip_stored(bytes: &[u8]) -> Vec<(String, Vec<u8>)> {
    let u16_at = |i: usize| u16::from_le_bytes([bytes[i], bytes[i + 1]]) as usize;
    let u32_at = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().unwrap()) as usize;
    let (mut i, mut out) = (0, Vec::new());
    while u32_at(i) == 0x0403_4b50 {
        assert_eq!(u16_at(i + 8), 0, "stored");
        let (size, name_len, extra) = (u32_at(i + 18), u16_at(i + 26), u16_at(i + 28));
        let name = String::from_utf8(bytes[i + 30..i + 30 + name_len].to_vec()).unwrap();
        let start = i + 30 + name_len + extra;
        out.push((name, bytes[start..start + size].to_vec()));
        i = start + size;
    }
    assert_eq!(u32_at(i), 0x0201_4b50, "central directory follows the entries");
    out
}

/// (descr, shape, data length) of a .npy v1.0 file.
fn npy_header(b: &[u8]) -> (String, Vec<usize>, usize) {
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
    let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
    assert_eq!((10 + hlen) % 64, 0, "header aligned to 64");
    let h = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
    assert!(h.ends_with('\n') && h.contains("'fortran_order': False"), "{h}");
    let descr = h.split("'descr': '").nth(1).unwrap().split('\'').next().unwrap().to_string();
    let shape = h.split("'shape': (").nth(1).unwrap().split(')').next().unwrap();
    let shape = shape.split(',').map(str::trim).filter(|s| !s.is_empty()).map(|s| s.parse().unwrap()).collect();
    (descr, shape, b.len() - 10 - hlen)
}

#[test]
fn train_resume_rollouts_and_bad_inputs() {
    let dir = tmp("run");
    let out = dir.join("expert");
    let (design, out_s) = (swimmer_design(), out.display().to_string());
    let train = ["expert", "train", "--task", "swimmer", "--design", &design, "--out", &out_s, "--steps", "4096"];
    ok(&train);
    for f in ["policy.json", "curve.csv", "curve.png", "train.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let png = std::fs::read(out.join("curve.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    assert!(csv.starts_with("env_steps,episode_return,episode_length\n") && csv.lines().count() >= 2, "{csv}");
    let rec: Value = serde_json::from_slice(&std::fs::read(out.join("train.json")).unwrap()).unwrap();
    assert_eq!(rec["task"], "swimmer");
    assert_eq!(rec["design"], design.as_str());
    assert_eq!(rec["config"]["gamma"], 0.9999);
    assert_eq!(rec["seed"], 0);
    assert_eq!(rec["complete"], true);
    assert!(rec["steps_done"].as_u64().unwrap() >= 4096);

    // `expert plot` redraws the figure from curve.csv; a folder without a run is a one-line error.
    std::fs::remove_file(out.join("curve.png")).unwrap();
    ok(&["expert", "plot", "--run", &out_s]);
    assert_eq!(&std::fs::read(out.join("curve.png")).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    fails_naming(&["expert", "plot", "--run", &dir.join("nothing").display().to_string()], "--run");

    // --resume on the finished run: nothing to do; on a different budget: refused (cannot continue a run).
    let policy_before = std::fs::read(out.join("policy.json")).unwrap();
    ok(&[&train[..], &["--resume"]].concat());
    assert_eq!(std::fs::read(out.join("policy.json")).unwrap(), policy_before);
    let mut longer = train;
    longer[9] = "8192";
    fails_naming(&[&longer[..], &["--resume"]].concat(), "--resume");
    // Interrupted after one of the two updates, then resumed: bitwise the uninterrupted run.
    let sliced = dir.join("sliced");
    let sliced_s = sliced.display().to_string();
    let mut train2 = train;
    train2[7] = &sliced_s;
    ok(&[&train2[..], &["--max-updates", "1"]].concat());
    let rec1: Value = serde_json::from_slice(&std::fs::read(sliced.join("train.json")).unwrap()).unwrap();
    assert_eq!(rec1["complete"], false);
    assert_eq!(rec1["steps_done"], 2048);
    assert!(!sliced.join("curve.png").exists(), "the figure comes with the finished run");
    ok(&[&train2[..], &["--resume"]].concat());
    let rec2: Value = serde_json::from_slice(&std::fs::read(sliced.join("train.json")).unwrap()).unwrap();
    assert_eq!(rec2, rec);
    assert!(std::fs::read(sliced.join("policy.json")).unwrap() == policy_before, "resume is not exact");
    assert!(std::fs::read(sliced.join("curve.csv")).unwrap() == std::fs::read(out.join("curve.csv")).unwrap());

    // Rollouts: exactly 3 episodes, obs = acts + 1, npz arrays consistent with the JSONL.
    let (jsonl, npz) = (dir.join("demos.jsonl"), dir.join("demos.npz"));
    let policy = out.join("policy.json").display().to_string();
    let (jsonl_s, npz_s) = (jsonl.display().to_string(), npz.display().to_string());
    let roll = ["expert", "rollouts", "--policy", &policy, "--task", "swimmer", "--design", &design, "-n", "3"];
    ok(&[&roll[..], &["--out", &jsonl_s, "--npz", &npz_s]].concat());
    let eps: Vec<Value> =
        std::fs::read_to_string(&jsonl).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(eps.len(), 3);
    let mut lens = vec![];
    for e in &eps {
        let (obs, acts, rews) = (e["obs"].as_array().unwrap(), e["acts"].as_array().unwrap(), e["rewards"].as_array());
        assert_eq!(obs.len(), acts.len() + 1);
        assert_eq!(rews.unwrap().len(), acts.len());
        assert_eq!(obs[0].as_array().unwrap().len(), 8);
        assert_eq!(acts[0].as_array().unwrap().len(), 2);
        assert_eq!(e["task"], "swimmer");
        assert!(e["terminated"].is_boolean());
        let sum: f64 = rews.unwrap().iter().map(|r| r.as_f64().unwrap()).sum();
        assert!((sum - e["return"].as_f64().unwrap()).abs() < 1e-9);
        lens.push(acts.len());
    }
    let entries = unzip_stored(&std::fs::read(&npz).unwrap());
    let names: Vec<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["obs.npy", "acts.npy", "rews.npy", "terminal.npy", "indices.npy"]);
    let total: usize = lens.iter().sum();
    let expect: [(&str, Vec<usize>, usize); 5] = [
        ("<f4", vec![total + 3, 8], 4),
        ("<f4", vec![total, 2], 4),
        ("<f8", vec![total], 8),
        ("|b1", vec![3], 1),
        ("<i8", vec![2], 8),
    ];
    for ((name, data), (descr, shape, item)) in entries.iter().zip(expect) {
        let (d, s, n) = npy_header(data);
        assert_eq!((d.as_str(), &s), (descr, &shape), "{name}");
        assert_eq!(n, shape.iter().product::<usize>() * item, "{name} data length");
    }
    let idx = &entries[4].1[entries[4].1.len() - 16..];
    assert_eq!(i64::from_le_bytes(idx[..8].try_into().unwrap()) as usize, lens[0]);
    assert_eq!(i64::from_le_bytes(idx[8..].try_into().unwrap()) as usize, lens[0] + lens[1]);

    // Bad inputs.
    let bad_out = dir.join("bad").display().to_string();
    fails_naming(&["expert", "train", "--task", "humanoid", "--design", "base", "--out", &bad_out], "--task");
    let unknown = format!("{}:nope", reference_env_sets_dir().join("swimmer/demo.json").display());
    fails_naming(&["expert", "train", "--task", "swimmer", "--design", &unknown, "--out", &bad_out], "\"nope\"");
    let missing = dir.join("missing/policy.json").display().to_string();
    fails_naming(
        &[
            "expert", "rollouts", "--policy", &missing, "--task", "swimmer", "--design", "base", "-n", "1", "--out",
            &jsonl_s,
        ],
        &missing,
    );
    assert!(!Path::new(&bad_out).join("policy.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Reads a JSON Lines file of episodes.
fn read_jsonl(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

#[test]
fn fixed_horizon_training_never_ends_an_episode_early() {
    let dir = tmp("fixed");
    let design = format!("{}:1", reference_env_sets_dir().join("hopper/demo.json").display());
    let lengths = |out: &Path| -> Vec<u64> {
        let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
        csv.lines().skip(1).map(|l| l.rsplit(',').next().unwrap().parse().unwrap()).collect()
    };
    let run = |name: &str, extra: &[&str]| -> PathBuf {
        let out = dir.join(name);
        let o = out.display().to_string();
        ok(&[&["expert", "train", "--task", "hopper", "--design", &design, "--out", &o, "--steps", "4096"], extra]
            .concat());
        out
    };
    // An untrained Hopper falls within a few dozen steps: early termination ends those episodes there ...
    let terminating = lengths(&run("terminating", &[]));
    assert!(terminating.iter().any(|&n| n < 200), "{terminating:?}");
    // ... while with fixed horizons every finished episode lasts the full 1,000 steps (4 in 4,096 steps).
    let fixed_dir = run("fixed", &["--fixed-horizon"]);
    let fixed = lengths(&fixed_dir);
    assert_eq!(fixed, [1000, 1000, 1000, 1000]);
    let rec: Value = serde_json::from_slice(&std::fs::read(fixed_dir.join("train.json")).unwrap()).unwrap();
    assert_eq!(rec["fixed_horizon"], true);
    // A resume must ask for the same horizons; the maze has nothing to fix.
    let o = fixed_dir.display().to_string();
    fails_naming(
        &["expert", "train", "--task", "hopper", "--design", &design, "--out", &o, "--steps", "4096", "--resume"],
        "--resume",
    );
    let maze = format!("{}:0", reference_env_sets_dir().join("maze/demo.json").display());
    let m = dir.join("maze").display().to_string();
    fails_naming(
        &["expert", "train", "--task", "maze", "--design", &maze, "--out", &m, "--fixed-horizon"],
        "--fixed-horizon",
    );
}

#[test]
fn maze_expert_trains_and_rolls_out() {
    let dir = tmp("maze");
    let out = dir.join("expert");
    let design = format!("{}:3", reference_env_sets_dir().join("maze/demo.json").display());
    // A tiny budget: 2 updates of 2 x 1,000 steps (the maze defaults collect 80,000 steps per update).
    let cfg = dir.join("ppo.json");
    std::fs::write(&cfg, r#"{"n_steps": 1000, "batch_size": 500, "n_epochs": 2}"#).unwrap();
    let (out_s, cfg_s) = (out.display().to_string(), cfg.display().to_string());
    let train = ["expert", "train", "--task", "maze", "--design", &design, "--out", &out_s, "--steps", "4000"];
    ok(&[&train[..], &["--config", &cfg_s]].concat());
    for f in ["policy.json", "curve.csv", "curve.png", "train.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let rec: Value = serde_json::from_slice(&std::fs::read(out.join("train.json")).unwrap()).unwrap();
    assert_eq!((rec["task"].as_str(), rec["design"].as_str()), (Some("maze"), Some(design.as_str())));
    assert_eq!(rec["complete"], true);
    assert_eq!(rec["steps_done"], 4000);
    // The maze's own defaults, with the overrides.
    let c = &rec["config"];
    assert_eq!(
        (c["gamma"].as_f64(), c["gae_lambda"].as_f64(), c["clip_range"].as_f64()),
        (Some(0.995), Some(1.0), Some(0.1f32 as f64))
    );
    assert_eq!((c["n_envs"].as_u64(), c["n_steps"].as_u64(), c["n_epochs"].as_u64()), (Some(2), Some(1000), Some(2)));
    assert_eq!(c["normalize_obs"], false);
    let csv = std::fs::read_to_string(out.join("curve.csv")).unwrap();
    // 4,000 steps of 250-step episodes: 16 complete episodes.
    assert_eq!(csv.lines().skip(1).filter(|l| l.ends_with(",250")).count(), 16, "{csv}");

    // Rollouts: exactly 4 episodes of 250 steps, 5-d observations, 2-d actions, tagged with the design.
    let (jsonl, npz) = (dir.join("demos.jsonl"), dir.join("demos.npz"));
    let policy = out.join("policy.json").display().to_string();
    let (jsonl_s, npz_s) = (jsonl.display().to_string(), npz.display().to_string());
    let roll = ["expert", "rollouts", "--policy", &policy, "--task", "maze", "--design", &design, "-n", "4"];
    ok(&[&roll[..], &["--out", &jsonl_s, "--npz", &npz_s, "--stochastic", "--seed", "5"]].concat());
    let eps = read_jsonl(&jsonl);
    assert_eq!(eps.len(), 4);
    for e in &eps {
        let (obs, acts, rews) = (e["obs"].as_array().unwrap(), e["acts"].as_array().unwrap(), e["rewards"].as_array());
        assert_eq!((obs.len(), acts.len(), rews.unwrap().len()), (251, 250, 250));
        assert!(obs.iter().all(|o| o.as_array().unwrap().len() == 5));
        assert!(acts.iter().flat_map(|a| a.as_array().unwrap()).all(|x| x.as_f64().unwrap().abs() <= 1.0));
        assert_eq!((e["task"].as_str(), e["design"].as_str()), (Some("maze"), Some(design.as_str())));
        assert_eq!(e["terminated"], false, "the maze never terminates");
        // The reset observation is the start (0.3, 0) with no target found.
        // Observations are f32, written in f32's shortest round-tripping form ("0.3", not 0.30000001192092896).
        let first: Vec<f32> = obs[0].as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
        assert_eq!(first, vec![0.3f32, 0.0, 0.0, 0.0, 0.0]);
        let sum: f64 = rews.unwrap().iter().map(|r| r.as_f64().unwrap()).sum();
        assert!((sum - e["return"].as_f64().unwrap()).abs() < 1e-9 && sum <= 3.0);
    }
    let entries = unzip_stored(&std::fs::read(&npz).unwrap());
    let shapes: Vec<(String, Vec<usize>)> = entries.iter().map(|(_, d)| (npy_header(d).0, npy_header(d).1)).collect();
    let want =
        [("<f4", vec![4 * 251, 5]), ("<f4", vec![1000, 2]), ("<f8", vec![1000]), ("|b1", vec![4]), ("<i8", vec![3])];
    for ((d, s), (wd, ws)) in shapes.iter().zip(&want) {
        assert_eq!((d.as_str(), s), (*wd, ws));
    }
    let idx = &entries[4].1[entries[4].1.len() - 24..];
    let idx: Vec<i64> = idx.chunks(8).map(|c| i64::from_le_bytes(c.try_into().unwrap())).collect();
    assert_eq!(idx, [250, 500, 750]);

    // `base` is the wall-free maze; the policy fits it too (same spaces).
    let base_jsonl = dir.join("base.jsonl").display().to_string();
    ok(&[
        "expert",
        "rollouts",
        "--policy",
        &policy,
        "--task",
        "maze",
        "--design",
        "base",
        "-n",
        "1",
        "--out",
        &base_jsonl,
    ]);
    let base = read_jsonl(Path::new(&base_jsonl));
    assert_eq!((base.len(), base[0]["design"].as_str()), (1, Some("base")));

    // Bad maze inputs name the field: an unknown id, a MuJoCo design file, a policy of another task.
    let unknown = format!("{}:99", reference_env_sets_dir().join("maze/demo.json").display());
    let bad_out = dir.join("bad").display().to_string();
    fails_naming(&["expert", "train", "--task", "maze", "--design", &unknown, "--out", &bad_out], "\"99\"");
    let hopper_set = format!("{}:3", reference_env_sets_dir().join("hopper/demo.json").display());
    fails_naming(
        &["expert", "train", "--task", "maze", "--design", &hopper_set, "--out", &bad_out],
        "\"0\".gravity: unknown field",
    );
    let swimmer = tmp("maze-swimmer");
    let sw_out = swimmer.join("expert").display().to_string();
    ok(&["expert", "train", "--task", "swimmer", "--design", "base", "--out", &sw_out, "--steps", "2048"]);
    let sw_policy = swimmer.join("expert/policy.json").display().to_string();
    fails_naming(
        &[
            "expert",
            "rollouts",
            "--policy",
            &sw_policy,
            "--task",
            "maze",
            "--design",
            "base",
            "-n",
            "1",
            "--out",
            &base_jsonl,
        ],
        "do not match maze",
    );
    assert!(!Path::new(&bad_out).join("policy.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&swimmer);
}
