//! `edirl session observe` and `edirl serve` end to end: a batch of demonstrations is recorded all or nothing,
//! demonstrations must start at the start state, oversized input is refused, and `serve` warns when it
//! listens beyond loopback.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};

fn edirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args).env("RAYON_NUM_THREADS", "2").output().expect("run edirl")
}

fn ok(args: &[&str]) -> String {
    let o = edirl(args);
    assert!(o.status.success(), "edirl {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

/// Run, expect exit 2 and a one-line message containing every `needle`.
fn fails(args: &[&str], needles: &[&str]) {
    let o = edirl(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "edirl {args:?}: expected exit 2, got {:?}; stderr {err}", o.status.code());
    assert!(!err.contains("panicked") && !err.contains("internal error"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line expected: {err}");
    for n in needles {
        assert!(err.contains(n), "stderr lacks `{n}`: {err}");
    }
}

fn demos_in(dir: &Path) -> usize {
    std::fs::read_to_string(dir.join("demos.jsonl")).unwrap().lines().filter(|l| !l.trim().is_empty()).count()
}

/// A walk in the base maze of `original` (start state 10): `n` times "stay", or east then stay.
fn walk(n: usize, east: bool) -> String {
    let mut steps: Vec<String> = Vec::new();
    let mut s = 10;
    if east {
        steps.push("[10, 2]".into());
        s = 11;
    }
    steps.extend(std::iter::repeat_n(format!("[{s}, 0]"), n));
    format!(r#"{{"env": "base", "steps": [{}], "end": {s}}}"#, steps.join(", "))
}

#[test]
fn observe_records_all_lines_or_none() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let d = dir.to_str().unwrap();
    ok(&["session", "new", d, "--maze", "original"]);
    // Two good lines, a blank one, then a bad one (an impossible move): exit 2, the file and its line 4 are
    // named, and nothing is recorded.
    let bad = tmp.path().join("bad.jsonl");
    std::fs::write(
        &bad,
        format!("{}\n{}\n\n{}\n", walk(1, false), walk(2, true), r#"{"env": "base", "steps": [[10, 2]], "end": 12}"#),
    )
    .unwrap();
    fails(
        &["session", "observe", d, "--trajectory", bad.to_str().unwrap()],
        &["bad.jsonl: line 4: steps[0]: action 2 in state 10 cannot lead to state 12", "nothing was recorded"],
    );
    assert_eq!(demos_in(&dir), 0, "lines before the bad one were recorded");
    // A demonstration that does not start at the start state.
    let late = tmp.path().join("late.jsonl");
    std::fs::write(&late, format!("{}\n{}\n", walk(1, false), r#"{"env": "base", "steps": [[11, 0]], "end": 11}"#))
        .unwrap();
    fails(
        &["session", "observe", d, "--trajectory", late.to_str().unwrap()],
        &["late.jsonl: line 2: steps[0]: the demonstration starts in state 11, not at the maze's start state 10"],
    );
    assert_eq!(demos_in(&dir), 0);
    // Many good lines and a repeat of line 1 in one go: each recorded once.
    let many = tmp.path().join("many.jsonl");
    let mut text: String = (1..=300).map(|n| walk(n, n % 2 == 0) + "\n").collect();
    text.push_str(&walk(1, false));
    std::fs::write(&many, text).unwrap();
    let out: serde_json::Value =
        serde_json::from_str(&ok(&["--json", "session", "observe", d, "--trajectory", many.to_str().unwrap()]))
            .unwrap();
    let out = out.as_array().unwrap();
    assert_eq!(out.len(), 301);
    assert_eq!(out.iter().map(|o| o["duplicate"] == true).collect::<Vec<_>>(), [vec![false; 300], vec![true]].concat());
    assert_eq!(demos_in(&dir), 300);
}

#[test]
fn oversized_trajectory_files_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let d = dir.to_str().unwrap();
    ok(&["session", "new", d, "--maze", "original"]);
    let big = tmp.path().join("big.jsonl");
    std::fs::File::create(&big).unwrap().set_len(300 << 20).unwrap(); // sparse: no disk space used
    fails(&["session", "observe", d, "--trajectory", big.to_str().unwrap()], &["big.jsonl", "256 MiB limit"]);
    #[cfg(unix)]
    fails(&["session", "observe", d, "--trajectory", "/dev/zero"], &["/dev/zero", "256 MiB limit"]);
}

/// Start `edirl serve` and return its first line on stderr (or stdout's "serving" line), then stop it.
fn serve_first_lines(dir: &str, bind: &str) -> (String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_edirl"))
        .args(["serve", dir, "--bind", bind])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run edirl serve");
    // The warning, if any, comes before the "serving" line, which comes once the socket is bound.
    let mut out = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut out).unwrap();
    child.kill().unwrap();
    child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    (out, err)
}

#[test]
fn serve_warns_beyond_loopback() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let d = dir.to_str().unwrap();
    ok(&["session", "new", d, "--maze", "original"]);
    let (out, err) = serve_first_lines(d, "127.0.0.1:0");
    assert!(out.starts_with("serving"), "{out}");
    assert!(!err.contains("warning"), "{err}");
    let (out, err) = serve_first_lines(d, "0.0.0.0:0");
    assert!(out.starts_with("serving"), "{out}");
    assert_eq!(err.lines().filter(|l| l.contains("warning")).count(), 1, "{err}");
    assert!(err.contains("other machines can reach"), "{err}");
}

#[test]
fn session_new_takes_the_design_method() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("s");
    let ds = d.to_str().unwrap();
    ok(&["--quiet", "session", "new", ds, "--maze", "original", "--method", "info"]);
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("session.json")).unwrap()).unwrap();
    assert_eq!(cfg["method"], "info");
    // The default is maximin regret; an unknown method is refused before anything is written.
    let e = dir.path().join("e");
    ok(&["--quiet", "session", "new", e.to_str().unwrap(), "--maze", "original"]);
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(e.join("session.json")).unwrap()).unwrap();
    assert_eq!(cfg["method"], "ed");
    let bad = dir.path().join("bad");
    let o = edirl(&["session", "new", bad.to_str().unwrap(), "--maze", "original", "--method", "greedy"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--method"));
    assert!(!bad.exists());
}
