//! Unit specs, their content-addressed ids and SHA-256 helpers.

use std::collections::BTreeMap;
use std::fmt;
use std::io::Read;
use std::path::Path;
use std::str::FromStr;

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;
use sha2::{Digest, Sha256};

use crate::Error;

/// Length of a [`UnitId`] in hex digits: the first 16 bytes of a SHA-256.
pub const ID_HEX_LEN: usize = 32;

/// Prefix hashed before the canonical spec, so that a future change of the canonical form can change every id
/// at once instead of silently reusing old outputs.
const ID_DOMAIN: &[u8] = b"edirl-units/1\n";

/// The id of a unit: 32 lowercase hex digits, the first 16 bytes of the SHA-256 of the spec's canonical JSON
/// (see [`UnitSpec::canonical_json`]). A pure function of the spec's content, so every machine computes the same id.
#[derive(Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct UnitId(String);

impl UnitId {
    /// Parses an id: exactly [`ID_HEX_LEN`] hex digits (upper case is accepted and lowered).
    pub fn parse(s: &str) -> Result<UnitId, Error> {
        let bad = |reason| Error::BadId { id: s.chars().take(80).collect(), reason };
        if s.len() != ID_HEX_LEN {
            return Err(bad("an id has 32 hex digits"));
        }
        if !s.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(bad("an id has only hex digits 0-9a-f"));
        }
        Ok(UnitId(s.to_ascii_lowercase()))
    }

    /// The id as its 32 hex digits.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for UnitId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl fmt::Debug for UnitId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "UnitId({})", self.0)
    }
}

impl FromStr for UnitId {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        UnitId::parse(s)
    }
}

impl Serialize for UnitId {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.0)
    }
}

impl<'de> Deserialize<'de> for UnitId {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        UnitId::parse(&s).map_err(D::Error::custom)
    }
}

/// Where one input of a unit comes from. In JSON, either `{"unit": ID, "file": NAME}` or
/// `{"path": PATH, "sha256": HEX}`.
///
/// Inputs are named by content, never by in-memory state, so a unit can run on another machine that has the
/// store's folder (or the named files) and nothing else.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum InputRef {
    /// The output file `file` (a path relative to the unit's folder, `/`-separated) of the unit `unit`.
    /// Makes this unit depend on that one.
    Unit {
        /// The unit that produces the file.
        unit: UnitId,
        /// The output file's name in that unit's folder.
        file: String,
    },
    /// A file given by path and content hash. A relative path is taken from the store's folder. The file's
    /// SHA-256 is checked each time the unit runs.
    File {
        /// The file's path (relative: from the store's folder).
        path: String,
        /// The SHA-256 of its bytes, 64 lowercase hex digits.
        sha256: String,
    },
}

impl InputRef {
    /// The output `file` of unit `unit`.
    pub fn unit(unit: &UnitId, file: impl Into<String>) -> InputRef {
        InputRef::Unit { unit: unit.clone(), file: file.into() }
    }

    /// The unit this input depends on, if any.
    pub fn unit_id(&self) -> Option<&UnitId> {
        match self {
            InputRef::Unit { unit, .. } => Some(unit),
            InputRef::File { .. } => None,
        }
    }

    fn to_value(&self) -> Value {
        let mut m = serde_json::Map::new();
        match self {
            InputRef::Unit { unit, file } => {
                m.insert("unit".into(), Value::String(unit.0.clone()));
                m.insert("file".into(), Value::String(file.clone()));
            }
            InputRef::File { path, sha256 } => {
                m.insert("path".into(), Value::String(path.clone()));
                m.insert("sha256".into(), Value::String(sha256.clone()));
            }
        }
        Value::Object(m)
    }
}

impl Serialize for InputRef {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_value().serialize(s)
    }
}

impl<'de> Deserialize<'de> for InputRef {
    // By hand rather than `#[serde(untagged)]`, whose error ("did not match any variant") names nothing.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        const SHAPE: &str = r#"an input is {"unit": ID, "file": NAME} or {"path": PATH, "sha256": HEX}"#;
        let v = Value::deserialize(d)?;
        let Value::Object(m) = v else { return Err(D::Error::custom(SHAPE)) };
        let text = |k: &str| match m.get(k) {
            Some(Value::String(s)) => Ok(s.clone()),
            _ => Err(D::Error::custom(format!("{SHAPE}: `{k}` must be a string"))),
        };
        let mut keys: Vec<&str> = m.keys().map(String::as_str).collect();
        keys.sort_unstable();
        match keys.as_slice() {
            ["file", "unit"] => Ok(InputRef::Unit {
                unit: UnitId::parse(&text("unit")?).map_err(D::Error::custom)?,
                file: text("file")?,
            }),
            ["path", "sha256"] => Ok(InputRef::File { path: text("path")?, sha256: text("sha256")? }),
            _ => Err(D::Error::custom(format!("{SHAPE}, got the keys {keys:?}"))),
        }
    }
}

/// One unit of work: what to run (`kind`, looked up in a [`Registry`](crate::Registry)), with which seed and
/// parameters, on which inputs. Its [`id`](UnitSpec::id) is the hash of exactly these four fields.
///
/// ```
/// use edirl_units::UnitSpec;
/// let spec: UnitSpec = serde_json::from_str(r#"{"kind": "airl", "seed": 3, "params": {"iters": 200}}"#).unwrap();
/// assert_eq!(spec.id().as_str().len(), 32);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitSpec {
    /// The kind of work, e.g. `"airl"`; names the runner.
    pub kind: String,
    /// The seed the runner must derive all its randomness from (runs must be deterministic given the spec).
    pub seed: u64,
    /// Free-form parameters for the runner. `null` when absent.
    #[serde(default)]
    pub params: Value,
    /// Named inputs. Absent means none.
    #[serde(default)]
    pub inputs: BTreeMap<String, InputRef>,
}

impl UnitSpec {
    /// A spec with no inputs.
    pub fn new(kind: impl Into<String>, seed: u64, params: Value) -> UnitSpec {
        UnitSpec { kind: kind.into(), seed, params, inputs: BTreeMap::new() }
    }

    /// Adds (or replaces) the input `name`.
    pub fn with_input(mut self, name: impl Into<String>, input: InputRef) -> UnitSpec {
        self.inputs.insert(name.into(), input);
        self
    }

    /// Reads a spec from a JSON file; errors name the file.
    pub fn from_file(path: &Path) -> Result<UnitSpec, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        serde_json::from_str(&text)
            .map_err(|e| Error::Parse { file: path.display().to_string(), message: e.to_string() })
    }

    /// The canonical JSON the id hashes: `{"inputs","kind","params","seed"}` with every object's keys sorted by
    /// their UTF-8 bytes at every depth, no whitespace, numbers and strings as `serde_json` prints them.
    ///
    /// Sorting is done here rather than left to `serde_json::Map`, whose order becomes insertion order when any
    /// crate in a build enables its `preserve_order` feature. Note that `1` and `1.0` are different JSON and
    /// give different ids. Python's `json.dumps(spec, sort_keys=True, separators=(",", ":"), ensure_ascii=False)`
    /// gives the same text for integers, strings and plain decimals, but not always for floats with an exponent
    /// (`1e+20` against `1e20`): outside tools should take ids from this crate.
    pub fn canonical_json(&self) -> String {
        let mut inputs = serde_json::Map::new();
        for (name, input) in &self.inputs {
            inputs.insert(name.clone(), input.to_value());
        }
        let mut top = serde_json::Map::new();
        top.insert("inputs".into(), Value::Object(inputs));
        top.insert("kind".into(), Value::String(self.kind.clone()));
        top.insert("params".into(), self.params.clone());
        top.insert("seed".into(), Value::from(self.seed));
        let mut out = String::new();
        write_canonical(&Value::Object(top), &mut out);
        out
    }

    /// The unit's id: the first 16 bytes of SHA-256(`"edirl-units/1\n"` + [`canonical_json`](Self::canonical_json)).
    pub fn id(&self) -> UnitId {
        let mut h = Sha256::new();
        h.update(ID_DOMAIN);
        h.update(self.canonical_json().as_bytes());
        UnitId(hex(&h.finalize()[..ID_HEX_LEN / 2]))
    }

    /// Checks what the types do not: a non-empty kind, well-formed hashes and output names.
    pub fn validate(&self) -> Result<(), Error> {
        if self.kind.trim().is_empty() {
            return Err(Error::BadSpec("the kind is empty".into()));
        }
        for (name, input) in &self.inputs {
            match input {
                InputRef::Unit { file, .. } => {
                    if file.is_empty() || file.starts_with('/') || file.split('/').any(|p| p == ".." || p.is_empty()) {
                        return Err(Error::BadSpec(format!(
                            "input `{name}`: `{file}` is not a relative path inside a unit's folder"
                        )));
                    }
                }
                InputRef::File { sha256, .. } => {
                    if sha256.len() != 64 || !sha256.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')) {
                        return Err(Error::BadSpec(format!(
                            "input `{name}`: sha256 `{sha256}` is not 64 lowercase hex digits"
                        )));
                    }
                }
            }
        }
        Ok(())
    }
}

fn write_canonical(v: &Value, out: &mut String) {
    match v {
        Value::Object(m) => {
            let mut entries: Vec<(&String, &Value)> = m.iter().collect();
            entries.sort_by(|a, b| a.0.as_bytes().cmp(b.0.as_bytes()));
            out.push('{');
            for (i, (k, v)) in entries.into_iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                out.push_str(&Value::String(k.clone()).to_string());
                out.push(':');
                write_canonical(v, out);
            }
            out.push('}');
        }
        Value::Array(a) => {
            out.push('[');
            for (i, v) in a.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                write_canonical(v, out);
            }
            out.push(']');
        }
        scalar => out.push_str(&scalar.to_string()),
    }
}

/// Lowercase hex of `bytes`.
pub(crate) fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(DIGITS[(b >> 4) as usize] as char);
        s.push(DIGITS[(b & 15) as usize] as char);
    }
    s
}

/// The SHA-256 of a file's bytes, as 64 lowercase hex digits.
pub fn sha256_file(path: &Path) -> Result<String, Error> {
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        match f.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => h.update(&buf[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(Error::io(path, e)),
        }
    }
    Ok(hex(&h.finalize()))
}

/// The SHA-256 of `bytes`, as 64 lowercase hex digits.
pub fn sha256_bytes(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}
