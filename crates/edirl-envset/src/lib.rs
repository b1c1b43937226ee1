//! Environment sets `𝒯`: the transition functions a learner may choose for the expert's next demonstration.
//!
//! * [`StructuredSet`]: state-individual transition choices (paper Section 4.2): every state `s` has a choice
//!   set `𝒯_s` of `A x S` blocks and an environment picks one block per state. Choice 0 is the base environment.
//!   Extended value iteration exploits this structure.
//! * [`CandidateSet`]: an arbitrary finite list of transition functions with a base member; environment design
//!   scores every candidate or a sampled subset (paper Algorithm "Environment Design with Arbitrary
//!   Environments").
//!
//! Every environment has a stable [`EnvId`]: for a structured set it spells the non-base choices
//! (`"base"`, `"s3=2,s17=1"`), for a candidate set it is the candidate's name. Demonstrations carry this id.

use edirl_mdp::io::{transitions_from_dense_nested, transitions_from_nested, transitions_to_nested, FileError};
use edirl_mdp::{MdpError, Transitions};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::fmt;
use std::path::Path;
use std::sync::Arc;

/// A stable, human-readable environment identifier.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct EnvId(pub String);

impl fmt::Display for EnvId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<&str> for EnvId {
    fn from(s: &str) -> Self {
        EnvId(s.to_string())
    }
}

/// Why an environment set or an environment id was rejected.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum EnvSetError {
    #[error("unknown environment id `{id}`: {why}")]
    UnknownId { id: String, why: String },
    #[error(transparent)]
    Mdp(#[from] MdpError),
    #[error("{field}: {message}")]
    Invalid { field: String, message: String },
}

/// One member of a state's choice set: a row `T(. | s, a)` for every action.
#[derive(Debug, Clone, PartialEq)]
pub struct StateChoice {
    pub label: Option<String>,
    /// `rows[a]` lists `(s', probability)`.
    pub rows: Vec<Vec<(usize, f64)>>,
}

/// State-individual transition choices: `𝒯 = { {T_s}_s : T_s ∈ 𝒯_s }`.
#[derive(Debug, Clone, PartialEq)]
pub struct StructuredSet {
    n_states: usize,
    n_actions: usize,
    /// `choices[s][c]`; `choices[s][0]` is the base environment's block.
    choices: Vec<Vec<StateChoice>>,
    /// Whether composed environments are stored sparse.
    sparse: bool,
}

impl StructuredSet {
    /// Validate and build. Each state needs at least one choice, each choice one valid row per action.
    pub fn new(n_states: usize, n_actions: usize, choices: Vec<Vec<StateChoice>>) -> Result<Self, EnvSetError> {
        if choices.len() != n_states {
            return Err(MdpError::Dimension {
                field: "choices".into(),
                expected: format!("{n_states} states"),
                found: choices.len().to_string(),
            }
            .into());
        }
        let mut nnz = 0usize;
        for (s, cs) in choices.iter().enumerate() {
            if cs.is_empty() {
                return Err(EnvSetError::Invalid {
                    field: format!("choices[{s}]"),
                    message: "a state needs at least one choice (the base)".into(),
                });
            }
            for (c, ch) in cs.iter().enumerate() {
                if ch.rows.len() != n_actions {
                    return Err(MdpError::Dimension {
                        field: format!("choices[{s}][{c}]"),
                        expected: format!("{n_actions} actions"),
                        found: ch.rows.len().to_string(),
                    }
                    .into());
                }
                // Validate the block as a one-state slice of a transition function.
                let rows: Vec<Vec<(usize, f64)>> = ch.rows.clone();
                nnz += rows.iter().map(|r| r.len()).sum::<usize>();
                validate_block(n_states, n_actions, &rows).map_err(|e| e.within(&format!("choices[{s}][{c}]")))?;
            }
        }
        let total: usize = choices.iter().map(|c| c.len()).sum();
        let density = nnz as f64 / (total * n_actions * n_states) as f64;
        Ok(StructuredSet { n_states, n_actions, choices, sparse: density <= edirl_mdp::transitions::DENSE_THRESHOLD })
    }

    /// A structured set whose state `s` offers the base rows plus the given alternatives.
    pub fn from_base(base: &Transitions, alternatives: Vec<Vec<StateChoice>>) -> Result<Self, EnvSetError> {
        let (ns, na) = (base.n_states(), base.n_actions());
        if alternatives.len() != ns {
            return Err(MdpError::Dimension {
                field: "alternatives".into(),
                expected: format!("{ns} states"),
                found: alternatives.len().to_string(),
            }
            .into());
        }
        let choices = alternatives
            .into_iter()
            .enumerate()
            .map(|(s, alts)| {
                let mut v = vec![StateChoice {
                    label: Some("base".into()),
                    rows: (0..na).map(|a| base.row(s, a).entries()).collect(),
                }];
                v.extend(alts);
                v
            })
            .collect();
        Self::new(ns, na, choices)
    }

    pub fn n_states(&self) -> usize {
        self.n_states
    }
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }
    /// `|𝒯_s|` for every state.
    pub fn n_choices(&self) -> Vec<usize> {
        self.choices.iter().map(|c| c.len()).collect()
    }
    pub fn choice(&self, s: usize, c: usize) -> &StateChoice {
        &self.choices[s][c]
    }
    /// `log10 |𝒯|`.
    pub fn log10_size(&self) -> f64 {
        self.choices.iter().map(|c| (c.len() as f64).log10()).sum()
    }

    /// The base environment's choice vector (all zeros).
    pub fn base(&self) -> Vec<usize> {
        vec![0; self.n_states]
    }

    /// Compose the transition function of a choice vector.
    pub fn compose(&self, choice: &[usize]) -> Result<Transitions, EnvSetError> {
        self.check_choice(choice)?;
        let mut rows = Vec::with_capacity(self.n_states * self.n_actions);
        for (s, &c) in choice.iter().enumerate() {
            rows.extend(self.choices[s][c].rows.iter().cloned());
        }
        let t = if self.sparse {
            Transitions::sparse(self.n_states, self.n_actions, rows)?
        } else {
            Transitions::from_rows(self.n_states, self.n_actions, rows)?
        };
        Ok(t)
    }

    fn check_choice(&self, choice: &[usize]) -> Result<(), EnvSetError> {
        if choice.len() != self.n_states {
            return Err(EnvSetError::Invalid {
                field: "choice".into(),
                message: format!("expected {} entries, found {}", self.n_states, choice.len()),
            });
        }
        for (s, &c) in choice.iter().enumerate() {
            if c >= self.choices[s].len() {
                return Err(EnvSetError::Invalid {
                    field: format!("choice[{s}]"),
                    message: format!("choice {c} out of range (state {s} has {})", self.choices[s].len()),
                });
            }
        }
        Ok(())
    }

    /// The stable id of a choice vector: `"base"`, or the non-base choices as `s{state}={choice}` joined by commas.
    pub fn id_of(&self, choice: &[usize]) -> EnvId {
        let parts: Vec<String> =
            choice.iter().enumerate().filter(|(_, &c)| c != 0).map(|(s, c)| format!("s{s}={c}")).collect();
        if parts.is_empty() {
            EnvId("base".into())
        } else {
            EnvId(parts.join(","))
        }
    }

    /// Parse an id produced by [`StructuredSet::id_of`].
    pub fn parse_id(&self, id: &EnvId) -> Result<Vec<usize>, EnvSetError> {
        let unknown = |why: String| EnvSetError::UnknownId { id: id.0.clone(), why };
        let mut choice = self.base();
        if id.0 == "base" {
            return Ok(choice);
        }
        for part in id.0.split(',') {
            let (s, c) = part
                .strip_prefix('s')
                .and_then(|p| p.split_once('='))
                .ok_or_else(|| unknown(format!("`{part}` is not of the form s<state>=<choice>")))?;
            let s: usize = s.parse().map_err(|_| unknown(format!("`{part}`: bad state")))?;
            let c: usize = c.parse().map_err(|_| unknown(format!("`{part}`: bad choice")))?;
            if s >= self.n_states {
                return Err(unknown(format!("state {s} out of range ({} states)", self.n_states)));
            }
            if c >= self.choices[s].len() {
                return Err(unknown(format!("state {s} has {} choices, not {}", self.choices[s].len(), c + 1)));
            }
            choice[s] = c;
        }
        // One environment, one id: reject spellings such as `s0=0` or unsorted or repeated states.
        let canonical = self.id_of(&choice);
        if canonical != *id {
            return Err(unknown(format!("not in canonical form; write `{canonical}`")));
        }
        Ok(choice)
    }

    /// A uniformly random choice vector (domain randomisation over the structured set).
    pub fn random<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<usize> {
        self.choices.iter().map(|c| rng.random_range(0..c.len())).collect()
    }

    /// Every choice vector, in lexicographic order; `None` if there are more than `limit`.
    pub fn enumerate(&self, limit: usize) -> Option<Vec<Vec<usize>>> {
        let size = self.choices.iter().try_fold(1usize, |acc, c| acc.checked_mul(c.len()))?;
        if size > limit {
            return None;
        }
        let mut out = Vec::with_capacity(size);
        let mut cur = self.base();
        loop {
            out.push(cur.clone());
            let mut s = self.n_states;
            loop {
                if s == 0 {
                    return Some(out);
                }
                s -= 1;
                cur[s] += 1;
                if cur[s] < self.choices[s].len() {
                    break;
                }
                cur[s] = 0;
            }
        }
    }
}

fn validate_block(n_states: usize, n_actions: usize, rows: &[Vec<(usize, f64)>]) -> Result<(), MdpError> {
    // Build a 1-state-wide check by validating each row against n_states.
    for (a, row) in rows.iter().enumerate() {
        let mut sum = 0.0;
        for &(j, p) in row {
            let field = format!("transitions[{a}]");
            if j >= n_states {
                return Err(MdpError::StateOutOfRange { field, state: j, n_states });
            }
            if !p.is_finite() {
                return Err(MdpError::NotFinite { field, value: p });
            }
            if p < 0.0 {
                return Err(MdpError::Negative { field, value: p });
            }
            sum += p;
        }
        if (sum - 1.0).abs() > edirl_mdp::PROB_TOLERANCE {
            return Err(MdpError::RowSum { field: format!("transitions[{a}]"), sum, tol: edirl_mdp::PROB_TOLERANCE });
        }
    }
    let _ = n_actions;
    Ok(())
}

/// A named member of a [`CandidateSet`].
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub id: EnvId,
    pub transitions: Arc<Transitions>,
}

/// An arbitrary finite set of environments with a base member.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateSet {
    candidates: Vec<Candidate>,
    base: usize,
}

impl CandidateSet {
    /// Validate: at least one candidate, unique ids, equal shapes, `base` in range.
    pub fn new(candidates: Vec<Candidate>, base: usize) -> Result<Self, EnvSetError> {
        let first = candidates
            .first()
            .ok_or_else(|| EnvSetError::Invalid { field: "environments".into(), message: "the set is empty".into() })?;
        let (ns, na) = (first.transitions.n_states(), first.transitions.n_actions());
        let mut seen = HashSet::new();
        for (i, c) in candidates.iter().enumerate() {
            if !seen.insert(c.id.clone()) {
                return Err(EnvSetError::Invalid {
                    field: format!("environments[{i}].id"),
                    message: format!("duplicate id `{}`", c.id),
                });
            }
            if c.transitions.n_states() != ns || c.transitions.n_actions() != na {
                return Err(EnvSetError::Invalid {
                    field: format!("environments[{i}]"),
                    message: format!(
                        "shape {}x{} differs from the first environment's {ns}x{na}",
                        c.transitions.n_states(),
                        c.transitions.n_actions()
                    ),
                });
            }
        }
        if base >= candidates.len() {
            return Err(EnvSetError::Invalid {
                field: "base".into(),
                message: format!("index {base} out of range ({} environments)", candidates.len()),
            });
        }
        Ok(CandidateSet { candidates, base })
    }

    pub fn len(&self) -> usize {
        self.candidates.len()
    }
    pub fn is_empty(&self) -> bool {
        self.candidates.is_empty()
    }
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }
    pub fn base(&self) -> &Candidate {
        &self.candidates[self.base]
    }
    pub fn get(&self, id: &EnvId) -> Option<&Candidate> {
        self.candidates.iter().find(|c| &c.id == id)
    }

    /// `k` distinct candidate indices drawn uniformly without replacement (all of them if `k >= len`), sorted.
    pub fn sample_subset<R: Rng + ?Sized>(&self, rng: &mut R, k: usize) -> Vec<usize> {
        let n = self.candidates.len();
        if k >= n {
            return (0..n).collect();
        }
        let mut idx = rand::seq::index::sample(rng, n, k).into_vec();
        idx.sort_unstable();
        idx
    }
}

/// Either kind of environment set.
#[derive(Debug, Clone, PartialEq)]
pub enum EnvironmentSet {
    Structured(StructuredSet),
    Candidates(CandidateSet),
}

impl EnvironmentSet {
    pub fn n_states(&self) -> usize {
        match self {
            EnvironmentSet::Structured(s) => s.n_states(),
            EnvironmentSet::Candidates(c) => c.base().transitions.n_states(),
        }
    }
    pub fn n_actions(&self) -> usize {
        match self {
            EnvironmentSet::Structured(s) => s.n_actions(),
            EnvironmentSet::Candidates(c) => c.base().transitions.n_actions(),
        }
    }

    /// The base environment's id.
    pub fn base_id(&self) -> EnvId {
        match self {
            EnvironmentSet::Structured(s) => s.id_of(&s.base()),
            EnvironmentSet::Candidates(c) => c.base().id.clone(),
        }
    }

    /// The transition function of an id, or an error naming the id.
    pub fn resolve(&self, id: &EnvId) -> Result<Arc<Transitions>, EnvSetError> {
        match self {
            EnvironmentSet::Structured(s) => Ok(Arc::new(s.compose(&s.parse_id(id)?)?)),
            EnvironmentSet::Candidates(c) => c.get(id).map(|c| c.transitions.clone()).ok_or_else(|| {
                EnvSetError::UnknownId { id: id.0.clone(), why: format!("not among the {} candidates", c.len()) }
            }),
        }
    }

    /// A uniformly random member's id (domain randomisation).
    pub fn random_id<R: Rng + ?Sized>(&self, rng: &mut R) -> EnvId {
        match self {
            EnvironmentSet::Structured(s) => s.id_of(&s.random(rng)),
            EnvironmentSet::Candidates(c) => c.candidates[rng.random_range(0..c.len())].id.clone(),
        }
    }
}

// ---------------------------------------------------------------------------------------------------------
// File format

/// One choice in a structured-set file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChoiceFile {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// `transitions[a]` lists `[next_state, probability]` pairs.
    pub transitions: Vec<Vec<(usize, f64)>>,
}

/// One environment in a candidate-set file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CandidateFile {
    pub id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transitions: Option<edirl_mdp::io::NestedRows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dense_transitions: Option<Vec<Vec<Vec<f64>>>>,
}

/// The on-disk form of an environment set (`docs/formats.md`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EnvSetFile {
    /// `choices[s]` lists state `s`'s choices; the first is the base.
    Structured { n_states: usize, n_actions: usize, choices: Vec<Vec<ChoiceFile>> },
    /// `environments` with the id of the base member (default: the first).
    Candidates {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        base: Option<String>,
        environments: Vec<CandidateFile>,
    },
}

impl EnvSetFile {
    pub fn into_set(self) -> Result<EnvironmentSet, EnvSetError> {
        match self {
            EnvSetFile::Structured { n_states, n_actions, choices } => {
                let choices = choices
                    .into_iter()
                    .map(|cs| cs.into_iter().map(|c| StateChoice { label: c.label, rows: c.transitions }).collect())
                    .collect();
                Ok(EnvironmentSet::Structured(StructuredSet::new(n_states, n_actions, choices)?))
            }
            EnvSetFile::Candidates { base, environments } => {
                let mut cands = Vec::with_capacity(environments.len());
                for (i, e) in environments.into_iter().enumerate() {
                    let field = format!("environments[{i}]");
                    let t = match (&e.transitions, &e.dense_transitions) {
                        (Some(n), None) => {
                            let ns = n.len();
                            let na = n.first().map(|r| r.len()).unwrap_or(0);
                            transitions_from_nested(ns, na, n)
                        }
                        (None, Some(d)) => {
                            let ns = d.len();
                            let na = d.first().map(|r| r.len()).unwrap_or(0);
                            transitions_from_dense_nested(ns, na, d)
                        }
                        _ => Err(MdpError::Invalid {
                            field: String::new(),
                            message: "give exactly one of `transitions` and `dense_transitions`".into(),
                        }),
                    }
                    .map_err(|err| err.within(&field))?;
                    cands.push(Candidate { id: EnvId(e.id), transitions: Arc::new(t) });
                }
                let base_idx = match base {
                    None => 0,
                    Some(b) => cands.iter().position(|c| c.id.0 == b).ok_or_else(|| EnvSetError::Invalid {
                        field: "base".into(),
                        message: format!("no environment has id `{b}`"),
                    })?,
                };
                Ok(EnvironmentSet::Candidates(CandidateSet::new(cands, base_idx)?))
            }
        }
    }

    pub fn from_set(set: &EnvironmentSet) -> Self {
        match set {
            EnvironmentSet::Structured(s) => EnvSetFile::Structured {
                n_states: s.n_states,
                n_actions: s.n_actions,
                choices: s
                    .choices
                    .iter()
                    .map(|cs| {
                        cs.iter().map(|c| ChoiceFile { label: c.label.clone(), transitions: c.rows.clone() }).collect()
                    })
                    .collect(),
            },
            EnvironmentSet::Candidates(c) => EnvSetFile::Candidates {
                base: Some(c.base().id.0.clone()),
                environments: c
                    .candidates
                    .iter()
                    .map(|cand| CandidateFile {
                        id: cand.id.0.clone(),
                        transitions: Some(transitions_to_nested(&cand.transitions)),
                        dense_transitions: None,
                    })
                    .collect(),
            },
        }
    }
}

/// Load an environment set from JSON.
///
/// Parsed in two steps (the `kind`, then the body with the matching type) because serde's internally tagged
/// enums buffer their content and so lose the field path of an error; this way errors name the field.
pub fn load_env_set(path: &Path) -> Result<EnvironmentSet, FileError> {
    let text = edirl_mdp::io::read_text(path)?;
    let value: serde_json::Value = edirl_mdp::io::parse_json(path, &text)?;
    let kind = value.get("kind").and_then(|k| k.as_str()).map(str::to_string);
    let body = |v: serde_json::Value| {
        let mut v = v;
        if let Some(o) = v.as_object_mut() {
            o.remove("kind");
        }
        v
    };
    let f = match kind.as_deref() {
        Some("structured") => {
            let b: StructuredBody = from_value(path, body(value))?;
            EnvSetFile::Structured { n_states: b.n_states, n_actions: b.n_actions, choices: b.choices }
        }
        Some("candidates") => {
            let b: CandidatesBody = from_value(path, body(value))?;
            EnvSetFile::Candidates { base: b.base, environments: b.environments }
        }
        Some(other) => {
            return Err(FileError::new(
                path,
                format!("kind: unknown kind `{other}`, expected `structured` or `candidates`"),
            ))
        }
        None => return Err(FileError::new(path, "kind: missing (`structured` or `candidates`)")),
    };
    f.into_set().map_err(|e| FileError::new(path, e))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StructuredBody {
    n_states: usize,
    n_actions: usize,
    choices: Vec<Vec<ChoiceFile>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CandidatesBody {
    #[serde(default)]
    base: Option<String>,
    environments: Vec<CandidateFile>,
}

fn from_value<T: serde::de::DeserializeOwned>(path: &Path, v: serde_json::Value) -> Result<T, FileError> {
    serde_path_to_error::deserialize(v).map_err(|e| {
        let field = e.path().to_string();
        FileError::new(path, format!("{field}: {}", e.into_inner()))
    })
}

/// Write an environment set as JSON, atomically.
pub fn save_env_set(path: &Path, set: &EnvironmentSet) -> Result<(), FileError> {
    edirl_mdp::io::write_json_atomic(path, &EnvSetFile::from_set(set))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn tiny() -> StructuredSet {
        // 2 states, 1 action; state 0 may stay or move, state 1 may stay or move back.
        let base = Transitions::deterministic(2, 1, &[0, 1]).unwrap();
        StructuredSet::from_base(
            &base,
            vec![
                vec![StateChoice { label: None, rows: vec![vec![(1, 1.0)]] }],
                vec![StateChoice { label: None, rows: vec![vec![(0, 1.0)]] }],
            ],
        )
        .unwrap()
    }

    #[test]
    fn ids_round_trip_and_compose() {
        let s = tiny();
        assert_eq!(s.id_of(&[0, 0]).0, "base");
        let id = s.id_of(&[1, 0]);
        assert_eq!(id.0, "s0=1");
        assert_eq!(s.parse_id(&id).unwrap(), vec![1, 0]);
        let t = s.compose(&[1, 1]).unwrap();
        assert_eq!(t.row(0, 0).entries(), vec![(1, 1.0)]);
        assert_eq!(t.row(1, 0).entries(), vec![(0, 1.0)]);
        assert_eq!(s.enumerate(10).unwrap().len(), 4);
        assert!(s.enumerate(3).is_none());
    }

    #[test]
    fn bad_ids_are_errors() {
        let s = tiny();
        for bad in ["s9=1", "s0=5", "x", "s0=a", "", "s0=0", "s1=1,s0=1", "s0=1,s0=1"] {
            assert!(s.parse_id(&EnvId(bad.into())).is_err(), "{bad}");
        }
    }

    #[test]
    fn candidate_set_checks() {
        let t = Arc::new(Transitions::deterministic(2, 1, &[0, 1]).unwrap());
        let c = |id: &str| Candidate { id: EnvId(id.into()), transitions: t.clone() };
        assert!(CandidateSet::new(vec![c("a"), c("a")], 0).is_err());
        assert!(CandidateSet::new(vec![], 0).is_err());
        let set = CandidateSet::new(vec![c("a"), c("b"), c("c")], 1).unwrap();
        assert_eq!(set.base().id.0, "b");
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let sub = set.sample_subset(&mut rng, 2);
        assert_eq!(sub.len(), 2);
        assert!(sub[0] < sub[1]);
        let es = EnvironmentSet::Candidates(set);
        assert!(es.resolve(&EnvId("zz".into())).is_err());
    }

    #[test]
    fn files_round_trip_and_errors_name_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("set.json");
        let set = EnvironmentSet::Structured(tiny());
        save_env_set(&p, &set).unwrap();
        assert_eq!(load_env_set(&p).unwrap(), set);
        let bad = r#"{"kind": "structured", "n_states": 2, "n_actions": 1,
            "choices": [[{"transitions": [[[0, 1.0]]]}], [{"transitions": [[[1, 0.7]]]}]]}"#;
        std::fs::write(&p, bad).unwrap();
        let e = load_env_set(&p).unwrap_err().to_string();
        assert!(e.contains("set.json: choices[1][0].transitions[0]: probabilities sum to 0.7"), "{e}");
        let bad =
            r#"{"kind": "candidates", "base": "q", "environments": [{"id": "a", "transitions": [[[[0, 1.0]]]]}]}"#;
        std::fs::write(&p, bad).unwrap();
        let e = load_env_set(&p).unwrap_err().to_string();
        assert!(e.contains("base") && e.contains("`q`"), "{e}");
        let bad = r#"{"kind": "candidates", "environments": [{"id": "a", "transitions": [[[[0, "x"]]]]}]}"#;
        std::fs::write(&p, bad).unwrap();
        let e = load_env_set(&p).unwrap_err().to_string();
        assert!(e.contains("environments[0].transitions[0][0][0][1]"), "{e}");
        let bad = r#"{"kind": "structured", "n_states": 1, "n_actions": 1, "choices": [[{"transitions": [[[0, 1.0]]], "lable": "x"}]]}"#;
        std::fs::write(&p, bad).unwrap();
        let e = load_env_set(&p).unwrap_err().to_string();
        assert!(e.contains("choices[0][0]") && e.contains("lable"), "{e}");
        std::fs::write(&p, r#"{"kind": "other"}"#).unwrap();
        assert!(load_env_set(&p).unwrap_err().to_string().contains("set.json"));
    }
}
