//! The store: a folder holding the plan and one folder per finished unit (layout in [`Store`]'s docs).

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::spec::{sha256_file, UnitId, UnitSpec};
use crate::Error;

const PLAN: &str = "plan.jsonl";
const UNITS: &str = "units";
pub(crate) const SPEC: &str = "spec.json";
pub(crate) const DONE: &str = "done.json";
pub(crate) const FAILED: &str = "failed.json";

/// How a run of a unit ended, as recorded in its folder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// The runner succeeded (`done.json`).
    Ok,
    /// The runner failed (`failed.json`).
    Failed,
}

/// The content of `done.json` (status `ok`) or `failed.json` (status `failed`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// The unit.
    pub id: UnitId,
    /// Its kind.
    pub kind: String,
    /// How the run ended.
    pub status: Status,
    /// Wall-clock seconds of the runner.
    pub seconds: f64,
    /// When the runner returned, in seconds since the Unix epoch (absent in records written before it was kept):
    /// with `seconds`, each unit's place on the run's timeline, so the wall time and the idle cores of a run can
    /// be read from its folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished_at: Option<f64>,
    /// Every output file (path relative to the unit's folder, `/`-separated) and the SHA-256 of its bytes.
    #[serde(default)]
    pub outputs: BTreeMap<String, String>,
    /// The value the runner returned, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result: Option<Value>,
    /// The runner's error message (failed runs only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The host that ran the unit.
    pub host: String,
    /// The process id that ran the unit.
    pub pid: u32,
}

/// What a unit's folder says about it.
pub(crate) enum Check {
    /// `done.json` parses and every recorded output has its recorded hash.
    Done(Record),
    /// `failed.json` parses (and the unit is not done).
    Failed(Record),
    /// Neither; the note says why when there is a folder (e.g. a corrupt output).
    NotDone(Option<String>),
}

/// The plan, loaded and checked: ids match their specs, every input unit is in the plan, no cycles.
pub(crate) struct Plan {
    pub(crate) units: Vec<(UnitId, UnitSpec)>,
    pub(crate) index: HashMap<UnitId, usize>,
}

impl Plan {
    /// Indices of the units that unit `i` takes inputs from (each once).
    pub(crate) fn deps(&self, i: usize) -> Vec<usize> {
        let mut d: Vec<usize> = self.units[i]
            .1
            .inputs
            .values()
            .filter_map(|r| r.unit_id())
            .filter_map(|u| self.index.get(u).copied())
            .collect();
        d.sort_unstable();
        d.dedup();
        d
    }
}

#[derive(Serialize, Deserialize)]
struct PlanLine {
    id: UnitId,
    spec: UnitSpec,
}

/// A folder of units: the plan, the finished units' outputs and their records. Holds no state but the path, so
/// several processes (or machines sharing the folder) can use one store; everything is read from disk on each
/// call.
///
/// ```text
/// DIR/plan.jsonl                 one {"id", "spec"} per line, in the order the units were added
/// DIR/units/<id>/spec.json       the spec (for people; the plan is what counts)
/// DIR/units/<id>/...             the unit's output files
/// DIR/units/<id>/done.json       written last: a Record with status "ok" and every output's sha256
/// DIR/units/<id>/failed.json     instead of done.json when the runner failed (a rerun retries the unit)
/// DIR/units/.<id>.partial-<pid>-<seq>-<host>/   a run in progress (or killed); never taken as done
/// ```
#[derive(Clone, Debug)]
pub struct Store {
    dir: PathBuf,
}

impl Store {
    /// Opens the store in `dir`, creating `dir` and `dir/units` if needed.
    pub fn open(dir: impl Into<PathBuf>) -> Result<Store, Error> {
        let dir = dir.into();
        let units = dir.join(UNITS);
        std::fs::create_dir_all(&units).map_err(|e| Error::io(&units, e))?;
        Ok(Store { dir })
    }

    /// The store's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The folder of a finished (or failed) unit: `DIR/units/<id>`.
    pub fn unit_dir(&self, id: &UnitId) -> PathBuf {
        self.units_dir().join(id.as_str())
    }

    fn units_dir(&self) -> PathBuf {
        self.dir.join(UNITS)
    }

    /// Adds a unit to the plan and returns its id. Idempotent: a spec already in the plan is not added twice.
    /// Every unit named by an input must already be in the plan, so the plan is always in dependency order.
    pub fn add(&self, spec: &UnitSpec) -> Result<UnitId, Error> {
        spec.validate()?;
        let id = spec.id();
        let plan = self.load_plan()?;
        if plan.index.contains_key(&id) {
            return Ok(id);
        }
        for (name, input) in &spec.inputs {
            if let Some(dep) = input.unit_id() {
                if !plan.index.contains_key(dep) {
                    return Err(Error::UnknownInputUnit { unit: id, input: name.clone(), missing: dep.clone() });
                }
            }
        }
        let line = PlanLine { id: id.clone(), spec: spec.clone() };
        let mut text = serde_json::to_string(&line).map_err(|e| Error::BadSpec(e.to_string()))?;
        text.push('\n');
        let path = self.dir.join(PLAN);
        // One write of the whole line in append mode: a kill leaves the line whole or absent.
        let mut f =
            std::fs::OpenOptions::new().create(true).append(true).open(&path).map_err(|e| Error::io(&path, e))?;
        f.write_all(text.as_bytes()).map_err(|e| Error::io(&path, e))?;
        f.sync_data().map_err(|e| Error::io(&path, e))?;
        Ok(id)
    }

    /// Reads a spec from a JSON file (errors name the file) and [`add`](Self::add)s it.
    pub fn add_file(&self, path: &Path) -> Result<UnitId, Error> {
        self.add(&UnitSpec::from_file(path)?)
    }

    /// A [`File`](crate::InputRef::File) input for the file at `path` (relative: from the store's folder),
    /// with the hash of its current bytes.
    pub fn file_input(&self, path: &str) -> Result<crate::InputRef, Error> {
        let sha256 = sha256_file(&self.dir.join(path))?;
        Ok(crate::InputRef::File { path: path.to_string(), sha256 })
    }

    /// The plan's units with their ids, in the order they were added.
    pub fn plan(&self) -> Result<Vec<(UnitId, UnitSpec)>, Error> {
        Ok(self.load_plan()?.units)
    }

    /// The record of a unit if it is done (its outputs checked against their hashes), else `None`.
    pub fn done_record(&self, id: &UnitId) -> Option<Record> {
        match self.check(id) {
            Check::Done(r) => Some(r),
            _ => None,
        }
    }

    /// The path of output `file` of a done unit.
    pub fn output(&self, id: &UnitId, file: &str) -> Result<PathBuf, Error> {
        let record = self.done_record(id).ok_or_else(|| Error::NotDone(id.clone()))?;
        if !record.outputs.contains_key(file) {
            return Err(Error::MissingOutput { unit: id.clone(), file: file.to_string(), input: None });
        }
        Ok(self.unit_dir(id).join(file))
    }

    pub(crate) fn load_plan(&self) -> Result<Plan, Error> {
        let path = self.dir.join(PLAN);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(Error::io(&path, e)),
        };
        let mut units = Vec::new();
        let mut index = HashMap::new();
        for (n, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let file = format!("{}:{}", path.display(), n + 1);
            let parsed: PlanLine =
                serde_json::from_str(line).map_err(|e| Error::Parse { file: file.clone(), message: e.to_string() })?;
            let computed = parsed.spec.id();
            if computed != parsed.id {
                return Err(Error::IdMismatch { file, recorded: parsed.id, computed });
            }
            parsed.spec.validate().map_err(|e| Error::Parse { file, message: e.to_string() })?;
            // Two processes adding the same spec at once may both append it: keep the first.
            if !index.contains_key(&parsed.id) {
                index.insert(parsed.id.clone(), units.len());
                units.push((parsed.id, parsed.spec));
            }
        }
        let plan = Plan { units, index };
        check_graph(&plan)?;
        Ok(plan)
    }

    /// What the unit's folder says. Never an error: anything unreadable means "not done", with a note.
    pub(crate) fn check(&self, id: &UnitId) -> Check {
        let dir = self.unit_dir(id);
        let done = dir.join(DONE);
        match read_record(&done) {
            Ok(Some(r)) => match verify_done(&dir, id, &r) {
                Ok(()) => return Check::Done(r),
                Err(note) => return Check::NotDone(Some(note)),
            },
            Ok(None) => {}
            Err(note) => return Check::NotDone(Some(note)),
        }
        match read_record(&dir.join(FAILED)) {
            Ok(Some(r)) => Check::Failed(r),
            Ok(None) => Check::NotDone(dir.exists().then(|| "folder without done.json".to_string())),
            Err(note) => Check::NotDone(Some(note)),
        }
    }

    /// A fresh scratch folder name for a run (`tag` = `partial`) or a folder moved aside (`old`) of unit `id`.
    pub(crate) fn scratch_dir(&self, id: &UnitId, tag: &str) -> PathBuf {
        static SEQ: AtomicU64 = AtomicU64::new(0);
        let seq = SEQ.fetch_add(1, Ordering::Relaxed);
        self.units_dir().join(format!(".{id}.{tag}-{}-{seq}-{}", std::process::id(), host()))
    }

    /// Removes the scratch folders left by processes of this host that no longer exist (killed runs), and returns
    /// them. Scratch folders of other hosts, of live processes, or on systems without `/proc`, are left alone.
    pub fn clean_stale(&self) -> Result<Vec<PathBuf>, Error> {
        let units = self.units_dir();
        let mut removed = Vec::new();
        if !Path::new("/proc/self").exists() {
            return Ok(removed);
        }
        let entries = std::fs::read_dir(&units).map_err(|e| Error::io(&units, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| Error::io(&units, e))?;
            let name = entry.file_name();
            let Some((pid, h)) = name.to_str().and_then(parse_scratch) else { continue };
            if h == host() && !Path::new(&format!("/proc/{pid}")).exists() {
                let path = entry.path();
                std::fs::remove_dir_all(&path).map_err(|e| Error::io(&path, e))?;
                removed.push(path);
            }
        }
        Ok(removed)
    }

    /// Moves a finished run's scratch folder to `DIR/units/<id>`, replacing a folder there that is not done
    /// (failed, corrupt, or half-written by hand). If the unit became done meanwhile (another process ran it),
    /// the scratch folder is dropped: runs are deterministic, so both have the same outputs.
    pub(crate) fn commit(&self, id: &UnitId, scratch: &Path) -> Result<(), Error> {
        let target = self.unit_dir(id);
        let mut aside = None;
        if target.exists() {
            if let Check::Done(_) = self.check(id) {
                return remove_dir(scratch);
            }
            let old = self.scratch_dir(id, "old");
            std::fs::rename(&target, &old).map_err(|e| Error::io(&target, e))?;
            aside = Some(old);
        }
        if let Err(e) = std::fs::rename(scratch, &target) {
            // Lost a race against another process's commit.
            if let Check::Done(_) = self.check(id) {
                return remove_dir(scratch);
            }
            return Err(Error::io(&target, e));
        }
        sync_dir(&self.units_dir());
        if let Some(old) = aside {
            remove_dir(&old)?;
        }
        Ok(())
    }
}

fn remove_dir(path: &Path) -> Result<(), Error> {
    match std::fs::remove_dir_all(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// `.<id>.<tag>-<pid>-<seq>-<host>` -> (pid, host).
fn parse_scratch(name: &str) -> Option<(u32, &str)> {
    let rest = name.strip_prefix('.')?;
    let (id, rest) = rest.split_once('.')?;
    UnitId::parse(id).ok()?;
    let mut parts = rest.splitn(4, '-');
    let tag = parts.next()?;
    if tag != "partial" && tag != "old" {
        return None;
    }
    let pid = parts.next()?.parse().ok()?;
    parts.next()?.parse::<u64>().ok()?;
    Some((pid, parts.next()?))
}

/// The host's name (for records and scratch folders), with anything but `[A-Za-z0-9._-]` replaced by `_`.
pub(crate) fn host() -> &'static str {
    static HOST: OnceLock<String> = OnceLock::new();
    HOST.get_or_init(|| {
        let raw = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .ok()
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_default();
        let h: String = raw
            .trim()
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') { c } else { '_' })
            .collect();
        if h.is_empty() {
            "localhost".into()
        } else {
            h
        }
    })
}

/// `Ok(None)` if the file does not exist; `Err(note)` if it cannot be read or parsed.
fn read_record(path: &Path) -> Result<Option<Record>, String> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    serde_json::from_str(&text).map(Some).map_err(|e| format!("{}: {e}", path.display()))
}

fn verify_done(dir: &Path, id: &UnitId, r: &Record) -> Result<(), String> {
    if &r.id != id {
        return Err(format!("{DONE} records unit {} instead", r.id));
    }
    if r.status != Status::Ok {
        return Err(format!("{DONE} has status failed"));
    }
    for (name, want) in &r.outputs {
        match sha256_file(&dir.join(name)) {
            Ok(got) if &got == want => {}
            Ok(_) => return Err(format!("output {name}: sha256 differs from {DONE}'s")),
            Err(e) => return Err(format!("output {name}: {e}")),
        }
    }
    Ok(())
}

/// Every file under `root` (recursively) but the top-level `spec.json`, with its SHA-256.
pub(crate) fn hash_outputs(root: &Path) -> Result<BTreeMap<String, String>, Error> {
    let mut out = BTreeMap::new();
    let mut stack = vec![(root.to_path_buf(), String::new())];
    while let Some((dir, prefix)) = stack.pop() {
        let entries = std::fs::read_dir(&dir).map_err(|e| Error::io(&dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| Error::io(&dir, e))?;
            let path = entry.path();
            let name = entry
                .file_name()
                .into_string()
                .map_err(|n| Error::io(&path, std::io::Error::other(format!("output name {n:?} is not UTF-8"))))?;
            let rel = format!("{prefix}{name}");
            let meta = std::fs::metadata(&path).map_err(|e| Error::io(&path, e))?;
            if meta.is_dir() {
                stack.push((path, format!("{rel}/")));
            } else if rel != SPEC {
                out.insert(rel, sha256_file(&path)?);
            }
        }
    }
    Ok(out)
}

/// Writes `bytes` to `dir/name` atomically: a temporary file in `dir`, fsync, rename, fsync of `dir`.
pub(crate) fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), Error> {
    let target = dir.join(name);
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(|e| Error::io(dir, e))?;
    tmp.write_all(bytes).map_err(|e| Error::io(tmp.path(), e))?;
    tmp.as_file().sync_all().map_err(|e| Error::io(tmp.path(), e))?;
    tmp.persist(&target).map_err(|e| Error::io(&target, e.error))?;
    sync_dir(dir);
    Ok(())
}

/// Best effort: some platforms cannot fsync a folder, and the hashes in `done.json` catch what a crash loses.
fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// Every input unit is in the plan and there is no cycle; errors name the unit.
fn check_graph(plan: &Plan) -> Result<(), Error> {
    for (id, spec) in &plan.units {
        for (name, input) in &spec.inputs {
            if let Some(dep) = input.unit_id() {
                if !plan.index.contains_key(dep) {
                    return Err(Error::UnknownInputUnit {
                        unit: id.clone(),
                        input: name.clone(),
                        missing: dep.clone(),
                    });
                }
            }
        }
    }
    let deps: Vec<Vec<usize>> = (0..plan.units.len()).map(|i| plan.deps(i)).collect();
    find_cycle(&deps).map_or(Ok(()), |i| Err(Error::Cycle(plan.units[i].0.clone())))
}

/// A node on a cycle of the graph `deps` (node -> nodes it depends on), if there is one. Iterative DFS.
fn find_cycle(deps: &[Vec<usize>]) -> Option<usize> {
    // 0 = unvisited, 1 = on the stack, 2 = finished.
    let mut color = vec![0u8; deps.len()];
    for start in 0..deps.len() {
        if color[start] != 0 {
            continue;
        }
        let mut stack = vec![(start, 0usize)];
        color[start] = 1;
        while let Some((node, next)) = stack.last_mut() {
            if let Some(&d) = deps[*node].get(*next) {
                *next += 1;
                match color[d] {
                    0 => {
                        color[d] = 1;
                        stack.push((d, 0));
                    }
                    1 => return Some(d),
                    _ => {}
                }
            } else {
                color[*node] = 2;
                stack.pop();
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_cycle_finds_a_node_of_the_cycle_and_none_in_a_dag() {
        assert_eq!(find_cycle(&[vec![], vec![0], vec![0, 1]]), None);
        // 0 -> 1 -> 2 -> 1: node 1 is on the cycle.
        assert_eq!(find_cycle(&[vec![1], vec![2], vec![1]]), Some(1));
        assert_eq!(find_cycle(&[vec![0]]), Some(0));
    }

    #[test]
    fn check_graph_names_the_unit_of_a_cycle() {
        // Content-addressed ids make a real cycle unconstructible; fake one with made-up ids.
        let a = UnitId::parse(&"a".repeat(32)).unwrap();
        let b = UnitId::parse(&"b".repeat(32)).unwrap();
        let spec_a = UnitSpec::new("k", 0, Value::Null).with_input("x", crate::InputRef::unit(&b, "o"));
        let spec_b = UnitSpec::new("k", 0, Value::Null).with_input("x", crate::InputRef::unit(&a, "o"));
        let plan = Plan {
            units: vec![(a.clone(), spec_a), (b.clone(), spec_b)],
            index: [(a.clone(), 0), (b, 1)].into_iter().collect(),
        };
        let err = check_graph(&plan).unwrap_err().to_string();
        assert!(err.contains("cycle") && (err.contains(a.as_str()) || err.contains(&"b".repeat(32))), "{err}");
    }

    #[test]
    fn scratch_names_parse_back_and_others_do_not() {
        let id = "0123456789abcdef0123456789abcdef";
        assert_eq!(parse_scratch(&format!(".{id}.partial-42-7-my-host.lan")), Some((42, "my-host.lan")));
        assert_eq!(parse_scratch(&format!(".{id}.old-1-0-h")), Some((1, "h")));
        assert_eq!(parse_scratch(id), None);
        assert_eq!(parse_scratch(&format!(".{id}.other-1-0-h")), None);
        assert_eq!(parse_scratch(&format!(".{id}.partial-x-0-h")), None);
        assert_eq!(parse_scratch(".tmpabc"), None);
    }
}
