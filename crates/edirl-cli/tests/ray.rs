//! `--executor ray` through the binary. The flag checks and the "ray is not installed" message need no Ray and run
//! always (with the `mujoco` feature). The runs on a real local Ray instance (two CPUs, loopback only) are ignored
//! by default, since they need a Python with `ray`: `scripts/test-ray.sh` installs it in a venv and runs them with
//! `EDIRL_RAY_PYTHON` set. They check that a tiny maze experiment on Ray gives the outputs of the local executor
//! (the SHA-256 of every output in `done.json`), that a rerun runs nothing, and that a lost Ray worker costs only
//! its unit (Ray retries it; its half-written scratch folder is cleaned), and that Ctrl-C cancels the units in
//! flight and a rerun completes the run.

#![cfg(feature = "mujoco")]

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

fn edirl<S: AsRef<str>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_edirl")).args(args.iter().map(|s| s.as_ref())).output().expect("run edirl")
}

fn ok(args: &[&str]) -> String {
    let o = edirl(args);
    assert!(o.status.success(), "edirl {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn fails<S: AsRef<str> + std::fmt::Debug>(args: &[S], want: &str) {
    let o = edirl(args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "edirl {args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(want), "edirl {args:?}: wanted {want:?} in {err}");
}

const TINY: [&str; 9] =
    ["--quiet", "continuous", "--task", "maze", "--profile", "tiny", "--methods", "airl", "--seeds"];

fn tiny(out: &Path, extra: &[&str]) -> String {
    let mut args: Vec<&str> = TINY.to_vec();
    args.extend(["1", "--out", out.to_str().unwrap()]);
    args.extend(extra);
    ok(&args)
}

#[test]
fn executor_flags_are_checked_with_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c");
    let o = out.to_str().unwrap();
    let base = ["--quiet", "continuous", "--profile", "tiny", "--out", o];
    let with = |extra: &[&str]| -> Vec<String> { base.iter().chain(extra).map(|s| s.to_string()).collect() };
    fails(&with(&["--executor", "moon"]), "--executor");
    fails(&with(&["--address", "ray://head:10001"]), "--address: only with --executor ray");
    fails(&with(&["--ray-python", "python3"]), "--ray-python: only with --executor ray");
    fails(&with(&["--executor", "ray", "--address", "ray://head:10001", "--jobs", "2"]), "--jobs");
    fails(&with(&["--executor", "ray", "--jobs", "0"]), "--jobs");
    fails(&with(&["--executor", "ray", "--ray-binary", "/nonexistent/edirl"]), "--ray-binary");
    fails(
        &with(&["--executor", "ray", "--ray-python", "/nonexistent/python3"]),
        "--ray-python /nonexistent/python3: cannot start it",
    );
    // A Python without ray: the same python3 without its site packages (`-S`).
    let py = dir.path().join("python-without-ray");
    std::fs::write(&py, "#!/bin/sh\nexec python3 -S \"$@\"\n").unwrap();
    make_executable(&py);
    fails(&with(&["--executor", "ray", "--ray-python", py.to_str().unwrap()]), "ray is not installed in ");
    fails(&with(&["--executor", "ray", "--ray-python", py.to_str().unwrap()]), ": pip install ray");
    // `units run DIR ID` is what a worker runs: one unit, here, whatever the executor.
    tiny(&out, &[]);
    fails(&["units", "run", o, "0123456789abcdef0123456789abcdef", "--executor", "ray"], "drop the ID");
    fails(&["units", "run", o, "--address", "local"], "--address: only with --executor ray");
}

fn make_executable(p: &Path) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755)).unwrap();
}

fn ray_python() -> String {
    std::env::var("EDIRL_RAY_PYTHON")
        .expect("EDIRL_RAY_PYTHON: the Python with ray installed (scripts/test-ray.sh sets it)")
}

/// Every done unit of the folder `out`: id -> (kind, output hashes, pid). `disc.csv`'s hash is replaced by a hash of
/// its columns but the `*_seconds` ones (wall-clock timings, which differ between any two runs).
fn units_of(out: &Path) -> BTreeMap<String, (String, BTreeMap<String, String>, u64)> {
    let mut m = BTreeMap::new();
    for e in std::fs::read_dir(out.join("units/units")).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().into_string().unwrap();
        assert!(!name.starts_with('.'), "a scratch folder was left: {name}");
        let r: Value = serde_json::from_str(&std::fs::read_to_string(e.path().join("done.json")).unwrap()).unwrap();
        let mut outputs: BTreeMap<String, String> = serde_json::from_value(r["outputs"].clone()).unwrap();
        if outputs.contains_key("disc.csv") {
            outputs.insert("disc.csv".into(), untimed_csv(&e.path().join("disc.csv")));
        }
        m.insert(name, (r["kind"].as_str().unwrap().to_string(), outputs, r["pid"].as_u64().unwrap()));
    }
    m
}

fn untimed_csv(p: &Path) -> String {
    let text = std::fs::read_to_string(p).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len()).filter(|&i| !header[i].ends_with("_seconds")).collect();
    assert!(keep.len() < header.len(), "disc.csv has timing columns: {header:?}");
    let rows = text.lines().map(|l| {
        let f: Vec<&str> = l.split(',').collect();
        keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
    });
    rows.collect::<Vec<_>>().join("\n")
}

fn same_outputs(a: &Path, b: &Path) {
    let (ua, ub) = (units_of(a), units_of(b));
    assert_eq!(ua.keys().collect::<Vec<_>>(), ub.keys().collect::<Vec<_>>(), "the same units");
    for (id, (kind, outputs, _)) in &ua {
        assert_eq!(outputs, &ub[id].1, "unit {id} ({kind}): outputs differ");
    }
}

/// The tiny experiment into `out` on a local Ray instance with 2 CPUs, started in the background (stderr piped).
fn spawn_tiny_on_local_ray(out: &Path, py: &str, stdout: std::process::Stdio) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_edirl"))
        .args(TINY)
        .args(["1", "--out", out.to_str().unwrap(), "--executor", "ray", "--address", "local", "--jobs", "2"])
        .args(["--ray-python", py])
        .stdout(stdout)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
#[ignore = "needs Python with ray: scripts/test-ray.sh"]
fn a_tiny_experiment_on_local_ray_matches_the_local_executor_and_a_rerun_runs_nothing() {
    let py = ray_python();
    let dir = tempfile::tempdir().unwrap();
    let (local, ray) = (dir.path().join("local"), dir.path().join("ray"));
    tiny(&local, &[]);
    let child = spawn_tiny_on_local_ray(&ray, &py, std::process::Stdio::piped());
    let pid = child.id() as u64;
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    same_outputs(&local, &ray);
    assert_eq!(std::fs::read(local.join("table.csv")).unwrap(), std::fs::read(ray.join("table.csv")).unwrap());
    // Every unit ran in a Ray task's `edirl units run`, none in the experiment's own process.
    let units = units_of(&ray);
    assert!(units.len() > 30, "{} units", units.len());
    assert!(units.values().all(|u| u.2 != pid), "a unit ran in the driver's process {pid}");
    // (The local executor ran them all in its own process.)
    let local_pids: std::collections::BTreeSet<u64> = units_of(&local).values().map(|u| u.2).collect();
    assert_eq!(local_pids.len(), 1);

    // Reruns: nothing runs (Ray is not even started), and no done.json changes.
    let before: Vec<Vec<u8>> =
        units.keys().map(|id| std::fs::read(ray.join("units/units").join(id).join("done.json")).unwrap()).collect();
    let o = ray.to_str().unwrap();
    let s = ok(&["--quiet", "units", "run", o, "--executor", "ray", "--ray-python", &py]);
    let v: Value = serde_json::from_str(s.trim()).unwrap();
    assert_eq!((v["ran"].as_u64(), v["already_done"].as_u64()), (Some(0), Some(units.len() as u64)), "{s}");
    tiny(&ray, &["--executor", "ray", "--ray-python", &py]);
    let after: Vec<Vec<u8>> =
        units.keys().map(|id| std::fs::read(ray.join("units/units").join(id).join("done.json")).unwrap()).collect();
    assert!(before == after, "a rerun rewrote a done.json");
}

#[test]
#[ignore = "needs Python with ray: scripts/test-ray.sh"]
fn a_lost_worker_costs_only_its_unit_and_a_half_written_unit_is_rerun() {
    let py = ray_python();
    let dir = tempfile::tempdir().unwrap();
    let (reference, work) = (dir.path().join("reference"), dir.path().join("work"));
    tiny(&reference, &[]);
    tiny(&work, &[]);
    let units = units_of(&work);
    // Undo every evaluation, and leave the AIRL run half-written (a folder without done.json).
    let evals: Vec<&String> = units.iter().filter(|(_, u)| u.0 == "evaluate").map(|(id, _)| id).collect();
    let airl: Vec<&String> = units.iter().filter(|(_, u)| u.0 == "airl").map(|(id, _)| id).collect();
    assert!(evals.len() > 2 && airl.len() == 1);
    let udir = |id: &str| work.join("units/units").join(id);
    for id in &evals {
        std::fs::remove_dir_all(udir(id)).unwrap();
    }
    std::fs::remove_file(udir(airl[0]).join("done.json")).unwrap();
    std::fs::write(udir(airl[0]).join("reward.json"), "{\"half").unwrap();

    // The worker's binary: the real edirl, except that the first attempt at the lost unit leaves a scratch folder
    // the way a run killed mid-way does and then kills its Ray worker process (SIGKILL), and itself.
    let lost = evals[0];
    let log = dir.path().join("attempts.log");
    let wrapper = dir.path().join("edirl-wrapper");
    let script = format!(
        r#"#!/bin/sh
# args: --quiet units run DIR ID
echo "$5" >> '{log}'
if [ "$5" = '{lost}' ] && [ ! -e '{marker}' ]; then
    touch '{marker}'
    host=$(tr -d '\n' < /proc/sys/kernel/hostname | tr -c 'A-Za-z0-9._-' '_')
    mkdir -p "$4/units/.$5.partial-$$-0-$host"
    echo '{{"half' > "$4/units/.$5.partial-$$-0-$host/evaluation.json"
    kill -9 $PPID
    kill -9 $$
fi
exec '{bin}' "$@"
"#,
        log = log.display(),
        lost = lost,
        marker = dir.path().join("lost-once").display(),
        bin = env!("CARGO_BIN_EXE_edirl"),
    );
    std::fs::write(&wrapper, script).unwrap();
    make_executable(&wrapper);
    let o = work.to_str().unwrap();
    let w = wrapper.to_str().unwrap();
    let s =
        ok(&["--quiet", "units", "run", o, "--executor", "ray", "--jobs", "2", "--ray-python", &py, "--ray-binary", w]);
    let v: Value = serde_json::from_str(s.trim()).unwrap();
    assert_eq!(v["ran"].as_u64(), Some(evals.len() as u64 + 1), "{s}");
    assert_eq!(v["failed"].as_u64(), Some(0), "{s}");
    let attempts = std::fs::read_to_string(&log).unwrap();
    let count = |id: &str| attempts.lines().filter(|l| *l == id).count();
    assert_eq!(count(lost), 2, "the lost unit ran again, once");
    assert!(evals[1..].iter().all(|id| count(id) == 1) && count(airl[0]) == 1, "{attempts}");
    assert_eq!(attempts.lines().count(), evals.len() + 2, "nothing done was run again");
    // No scratch folder is left (units_of checks) and the outputs are those of an uninterrupted run.
    same_outputs(&reference, &work);
}

#[test]
#[ignore = "needs Python with ray: scripts/test-ray.sh"]
fn ctrl_c_cancels_the_ray_units_in_flight_and_a_rerun_completes_the_run() {
    let py = ray_python();
    let dir = tempfile::tempdir().unwrap();
    let (reference, work) = (dir.path().join("reference"), dir.path().join("work"));
    tiny(&reference, &[]);
    let mut child = spawn_tiny_on_local_ray(&work, &py, std::process::Stdio::null());
    // Once units run on Ray (the first done.json), SIGINT to the edirl process alone (not its process group:
    // the Ray driver must hear of it from edirl, as when Python's Ctrl-C handler raises the flag).
    let done = |p: &Path| -> usize {
        std::fs::read_dir(p.join("units/units"))
            .map(|d| d.filter_map(Result::ok).filter(|e| e.path().join("done.json").exists()).count())
            .unwrap_or(0)
    };
    let start = std::time::Instant::now();
    while done(&work) == 0 {
        assert!(start.elapsed().as_secs() < 300, "no unit finished on Ray");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let sent = std::time::Instant::now();
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(2), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    assert!(sent.elapsed().as_secs() < 60, "took {:?} to stop", sent.elapsed());
    let cut = done(&work);
    let all = units_of(&reference).len();
    assert!(cut < all, "interrupted after every unit had run ({cut} of {all})");
    let failed = std::fs::read_dir(work.join("units/units"))
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.path().join("failed.json").exists())
        .count();
    assert_eq!(failed, 0, "a cancelled unit must leave no failure record");
    // No unit process of this folder runs on (the cancelled tasks killed theirs).
    std::thread::sleep(std::time::Duration::from_secs(2));
    let ps = Command::new("pgrep").args(["-f", &format!("units run {}", work.display())]).output().unwrap();
    assert!(ps.stdout.is_empty(), "unit processes still run: {}", String::from_utf8_lossy(&ps.stdout));

    tiny(&work, &["--executor", "ray", "--ray-python", &py]);
    same_outputs(&reference, &work);
    assert_eq!(std::fs::read(reference.join("table.csv")).unwrap(), std::fs::read(work.join("table.csv")).unwrap());
}
