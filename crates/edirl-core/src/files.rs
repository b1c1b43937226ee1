//! Files: one-line errors that name the file and the field, capped reads, JSON with field paths, and atomic
//! writes (a reader sees the old or the new content, never half a file), shared by every edirl crate.

use serde::de::DeserializeOwned;
use serde::Serialize;
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A problem with a file: its path and a one-line message that names the field.
#[derive(Debug, Clone, PartialEq)]
pub struct FileError {
    pub path: PathBuf,
    pub message: String,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

impl std::error::Error for FileError {}

impl FileError {
    pub fn new(path: impl AsRef<Path>, message: impl fmt::Display) -> Self {
        // Keep it to one line whatever the message.
        let message = message.to_string().replace('\n', " ");
        FileError { path: path.as_ref().to_path_buf(), message }
    }
}

/// The largest input file any edirl reader accepts: 256 MiB. The biggest real inputs (environment sets of
/// random MDPs, a long run's `rounds.jsonl`) are a few MiB; the cap turns `edirl solve /dev/zero` or a wrong path
/// into a quick error instead of a process that grows to gigabytes.
pub const MAX_INPUT_BYTES: u64 = 256 << 20;

/// Read a file to a string, refusing files over `limit` bytes (checked before reading when the size is known,
/// and while reading for pipes and devices, which never read more than `limit + 1` bytes).
pub fn read_text_capped(path: &Path, limit: u64) -> Result<String, FileError> {
    use std::io::Read;
    let cannot = |e: std::io::Error| FileError::new(path, format!("cannot read: {e}"));
    let too_big = || {
        FileError::new(path, format!("larger than the input limit of {} MiB ({limit} bytes)", limit as f64 / 1048576.0))
    };
    let file = std::fs::File::open(path).map_err(cannot)?;
    let meta = file.metadata().map_err(cannot)?;
    if meta.is_dir() {
        return Err(FileError::new(path, "cannot read: is a folder"));
    }
    if meta.is_file() && meta.len() > limit {
        return Err(too_big());
    }
    let mut bytes = Vec::with_capacity(if meta.is_file() { meta.len() as usize } else { 0 });
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes).map_err(cannot)?;
    if bytes.len() as u64 > limit {
        return Err(too_big());
    }
    String::from_utf8(bytes).map_err(|e| {
        FileError::new(
            path,
            format!("cannot read: not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// Read a file to a string (at most [`MAX_INPUT_BYTES`]).
pub fn read_text(path: &Path) -> Result<String, FileError> {
    read_text_capped(path, MAX_INPUT_BYTES)
}

/// Parse JSON text into `T`, naming the field on error.
pub fn parse_json<T: DeserializeOwned>(path: &Path, text: &str) -> Result<T, FileError> {
    let de = &mut serde_json::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        if !(field.is_empty() || field == "." || field == "?") {
            FileError::new(path, format!("{field}: {inner}"))
        } else if inner.is_data() {
            // Well-formed JSON that a type's own check refused (e.g. a belief without samples).
            FileError::new(path, inner)
        } else {
            FileError::new(path, format!("invalid JSON: {inner}"))
        }
    })
}

/// Read and parse a JSON file.
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, FileError> {
    parse_json(path, &read_text(path)?)
}

/// Parse JSON Lines text (one `T` per non-blank line), naming the line (1-based) and the field on error.
pub fn parse_json_lines<T: DeserializeOwned>(path: &Path, text: &str) -> Result<Vec<T>, FileError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_json(path, l).map_err(|e| FileError::new(path, format!("line {}: {}", i + 1, e.message))))
        .collect()
}

/// Read and parse a JSON Lines file (at most [`MAX_INPUT_BYTES`]).
pub fn read_json_lines<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, FileError> {
    parse_json_lines(path, &read_text(path)?)
}

/// Write bytes atomically: a temporary file in the same folder, flushed, then renamed over `path`.
/// A reader sees either the old or the new content, never a half-written file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(|e| FileError::new(&dir, format!("cannot create folder: {e}")))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "file".into());
    // A recognisable name with the writer's process id, so that a temporary file left by a killed process can be
    // found and removed by the next run ([`remove_stale_temps`]).
    let mut tmp = tempfile::Builder::new()
        .prefix(&format!(".{name}.{}.", std::process::id()))
        .suffix(TEMP_SUFFIX)
        .tempfile_in(&dir)
        .map_err(|e| FileError::new(path, format!("cannot write: {e}")))?;
    tmp.write_all(bytes).and_then(|_| tmp.as_file().sync_all()).map_err(|e| FileError::new(path, e))?;
    // Temporary files are created private (0600); results are ordinary files, readable like any other.
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let _ = tmp.as_file().set_permissions(std::fs::Permissions::from_mode(0o644));
    }
    tmp.persist(path).map_err(|e| FileError::new(path, format!("cannot write: {e}")))?;
    Ok(())
}

/// The ending of [`write_atomic`]'s temporary files: `.NAME.PID.RANDOM.edirl-tmp`.
pub const TEMP_SUFFIX: &str = ".edirl-tmp";

/// Whether the process that wrote a temporary file named `name` is gone (or the file is an hour old, where
/// process ids cannot be checked). Also recognises the figure writer's former `.NAME.PID-N.tmp.png` files.
fn is_stale_temp(name: &str, modified: Option<std::time::SystemTime>) -> bool {
    let Some(rest) = name.strip_prefix('.') else { return false };
    let pid = if let Some(stem) = rest.strip_suffix(TEMP_SUFFIX) {
        // NAME.PID.RANDOM: the PID is the second-last dot-separated part.
        stem.rsplit('.').nth(1).and_then(|p| p.parse::<u32>().ok())
    } else if let Some(stem) = rest.strip_suffix(".tmp.png") {
        stem.rsplit('.').next().and_then(|p| p.split('-').next()).and_then(|p| p.parse::<u32>().ok())
    } else {
        return false;
    };
    let Some(pid) = pid else { return false };
    if pid == std::process::id() {
        return false;
    }
    if Path::new("/proc/self").exists() {
        return !Path::new("/proc").join(pid.to_string()).exists();
    }
    modified.and_then(|m| m.elapsed().ok()).is_some_and(|age| age > std::time::Duration::from_secs(3600))
}

/// Remove temporary files that a killed writer left in `dir` and its sub-folders down to `depth` levels (0: `dir`
/// only); returns how many were removed. Best effort: unreadable folders are skipped. Files of a live writer are
/// kept.
pub fn remove_stale_temps(dir: &Path, depth: usize) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else { return 0 };
    let mut removed = 0;
    for e in entries.flatten() {
        let Ok(ft) = e.file_type() else { continue };
        if ft.is_dir() {
            if depth > 0 {
                removed += remove_stale_temps(&e.path(), depth - 1);
            }
        } else if ft.is_file() {
            let name = e.file_name().to_string_lossy().into_owned();
            let modified = e.metadata().ok().and_then(|m| m.modified().ok());
            if is_stale_temp(&name, modified) && std::fs::remove_file(e.path()).is_ok() {
                removed += 1;
            }
        }
    }
    removed
}

/// Serialize `value` as pretty JSON and write it atomically.
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<(), FileError> {
    let mut s = serde_json::to_string_pretty(value).map_err(|e| FileError::new(path, e))?;
    s.push('\n');
    write_atomic(path, s.as_bytes())
}

/// Where two JSON records differ (a resume's check against the run it would continue), as `(path, old, new)`
/// leaves in order: objects are compared key by key (the new side's keys, then those only the old side has, `None`
/// where a side lacks the key), anything else as a whole.
pub fn json_differences<'a>(
    old: &'a serde_json::Value,
    new: &'a serde_json::Value,
) -> Vec<(String, Option<&'a serde_json::Value>, Option<&'a serde_json::Value>)> {
    use serde_json::Value;
    type Diffs<'a> = Vec<(String, Option<&'a Value>, Option<&'a Value>)>;
    fn walk<'a>(path: &str, old: Option<&'a Value>, new: Option<&'a Value>, out: &mut Diffs<'a>) {
        if old == new {
            return;
        }
        if let (Some(Value::Object(a)), Some(Value::Object(b))) = (old, new) {
            for k in b.keys().chain(a.keys().filter(|k| !b.contains_key(*k))) {
                let p = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                walk(&p, a.get(k), b.get(k), out);
            }
            return;
        }
        out.push((path.to_string(), old, new));
    }
    let mut out = Vec::new();
    walk("", Some(old), Some(new), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_are_capped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.json");
        std::fs::write(&p, vec![b' '; 100]).unwrap();
        assert_eq!(read_text_capped(&p, 100).unwrap().len(), 100);
        let e = read_text_capped(&p, 99).unwrap_err().to_string();
        assert!(e.contains("big.json") && e.contains("input limit") && e.contains("99 bytes"), "{e}");
        // A device of unknown size stops after limit + 1 bytes.
        #[cfg(unix)]
        {
            let e = read_text_capped(Path::new("/dev/zero"), 1000).unwrap_err().to_string();
            assert!(e.contains("/dev/zero") && e.contains("input limit"), "{e}");
        }
        let e = read_text(dir.path()).unwrap_err().to_string();
        assert!(e.contains("folder"), "{e}");
        std::fs::write(&p, [0xff, 0xfe]).unwrap();
        assert!(read_text(&p).unwrap_err().to_string().contains("not UTF-8"));
    }

    #[test]
    fn json_lines_skip_blank_lines_and_name_the_bad_one() {
        #[derive(serde::Deserialize, Debug, PartialEq)]
        struct Row {
            a: u32,
        }
        let p = Path::new("rows.jsonl");
        let rows: Vec<Row> = parse_json_lines(p, "{\"a\": 1}\n\n  \n{\"a\": 2}\n").unwrap();
        assert_eq!(rows, vec![Row { a: 1 }, Row { a: 2 }]);
        let e = parse_json_lines::<Row>(p, "{\"a\": 1}\n\n{\"a\": -1}\n").unwrap_err().to_string();
        assert!(e.starts_with("rows.jsonl: line 3: a: "), "{e}");
        assert!(parse_json_lines::<Row>(p, "").unwrap().is_empty());
    }

    #[test]
    fn stale_temporary_files_are_removed_and_live_ones_kept() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("a").join("b");
        std::fs::create_dir_all(&sub).unwrap();
        // No process has id 2^32 - 2 (Linux caps ids at 2^22); our own id is alive.
        let dead = format!(".x.json.{}.Ab12{TEMP_SUFFIX}", u32::MAX - 1);
        let live = format!(".x.json.{}.Ab12{TEMP_SUFFIX}", std::process::id());
        let old_png = format!(".ed.png.{}-3.tmp.png", u32::MAX - 1);
        for n in [&dead, &live, &old_png, &"keep.json".to_string(), &".hidden".to_string()] {
            std::fs::write(sub.join(n), b"x").unwrap();
        }
        assert_eq!(remove_stale_temps(dir.path(), 0), 0, "depth 0 does not descend");
        let expected = if Path::new("/proc/self").exists() { 2 } else { 0 };
        assert_eq!(remove_stale_temps(dir.path(), 2), expected);
        assert!(sub.join(&live).exists() && sub.join("keep.json").exists() && sub.join(".hidden").exists());
        assert_eq!(sub.join(&dead).exists(), expected == 0);
    }

    #[test]
    fn atomic_write_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            assert_eq!(std::fs::metadata(&p).unwrap().permissions().mode() & 0o777, 0o644);
        }
    }
}
