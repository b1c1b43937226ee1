//! Interrupting a run on an outside launcher ([`edirl_units::ProcessLauncher`], the Ray driver's protocol): the
//! launcher's process is asked to cancel the batch (`{"cancel": true}`) and the run ends with
//! [`Error::Interrupted`], even when the launcher dies while it cancels; a run interrupted before it starts launches
//! nothing. Its own test binary, because the
//! interrupt flag is process-wide.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use edirl_units::{run_external, Error, ProcessLauncher, Registry, ResolvedInputs, Store, UnitSpec};
use serde_json::{json, Value};

fn toy(_spec: &UnitSpec, _inputs: &ResolvedInputs, out: &Path) -> Result<Option<Value>, String> {
    std::fs::write(out.join("out.json"), "{}").map_err(|e| e.to_string())?;
    Ok(None)
}

/// A launcher process that never runs anything: it logs every line it reads to `log`, and when it is asked to
/// cancel runs the shell commands `on_cancel`.
fn launcher(log: &Path, on_cancel: &str) -> Command {
    let mut cmd = Command::new("sh");
    let script = format!(
        r#"echo '{{"event":"ready","cpus":1}}'
           while read -r line; do
             echo "$line" >> "$0"
             case "$line" in *cancel*) {on_cancel};; esac
           done"#
    );
    cmd.args(["-c", &script]).arg(log);
    cmd
}

/// Ends a batch only when it is asked to cancel it.
fn stubborn(log: &Path) -> Command {
    launcher(log, r#"echo '{"event":"batch_done"}'"#)
}

/// Dies while it cancels (as a Ray driver was seen to, with status 1 mid-shutdown).
fn crashing(log: &Path) -> Command {
    launcher(log, "echo 'a crash in shutdown' >&2; exit 1")
}

#[test]
fn an_interrupt_cancels_the_launchers_batch_and_one_before_the_run_launches_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path().join("store")).unwrap();
    let a = store.add(&UnitSpec::new("toy", 1, json!({"name": "a"}))).unwrap();
    store.add(&UnitSpec::new("toy", 2, json!({"name": "b"}))).unwrap();
    let registry = Registry::new().with("toy", toy);
    let log = dir.path().join("launcher.log");

    let launcher = ProcessLauncher::new("the stubborn launcher", stubborn(&log));
    let start = Instant::now();
    let asker = std::thread::spawn(|| {
        std::thread::sleep(Duration::from_millis(300));
        edirl_core::interrupt::request();
    });
    let err = run_external(&store, &registry, &launcher, None, &mut |_| {}).unwrap_err();
    asker.join().unwrap();
    assert!(matches!(err, Error::Interrupted), "{err:?}");
    assert!(start.elapsed() < Duration::from_secs(10), "{:?}", start.elapsed());
    let lines: Vec<Value> =
        std::fs::read_to_string(&log).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert_eq!(lines[0]["jobs"][0]["id"], json!(a.to_string()));
    assert_eq!(lines[1], json!({"cancel": true}));
    assert!(store.done_record(&a).is_none());

    // Still requested: a new run launches nothing (the launcher's process is never started).
    let never = dir.path().join("never.log");
    let idle = ProcessLauncher::new("the idle launcher", stubborn(&never));
    let err = run_external(&store, &registry, &idle, None, &mut |_| {}).unwrap_err();
    assert!(matches!(err, Error::Interrupted), "{err:?}");
    assert!(!never.exists());
    edirl_core::interrupt::clear();

    // A launcher that dies while it cancels: still an interrupted run (what was asked for), not its error.
    let crash_log = dir.path().join("crash.log");
    let launcher = ProcessLauncher::new("the crashing launcher", crashing(&crash_log));
    let asker = std::thread::spawn(|| {
        std::thread::sleep(Duration::from_millis(300));
        edirl_core::interrupt::request();
    });
    let err = run_external(&store, &registry, &launcher, None, &mut |_| {}).unwrap_err();
    asker.join().unwrap();
    assert!(matches!(err, Error::Interrupted), "{err:?}");
    assert!(std::fs::read_to_string(&crash_log).unwrap().contains("cancel"));
    edirl_core::interrupt::clear();
}
