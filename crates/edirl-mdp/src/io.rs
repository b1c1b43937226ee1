//! File formats and file helpers shared by every edirl crate (documented in `docs/formats.md`).
//!
//! Errors are [`FileError`]s: one line, `FILE: FIELD: what is wrong`. JSON is parsed with
//! `serde_path_to_error`, so a type error names the field path (`transitions[3][1][0]`).

use crate::error::MdpError;
use crate::mdp::{point_mass, Mdp};
use crate::transitions::Transitions;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub use edirl_core::files::{
    parse_json, parse_json_lines, read_json, read_json_lines, read_text, read_text_capped, remove_stale_temps,
    write_atomic, write_json_atomic, FileError, MAX_INPUT_BYTES, TEMP_SUFFIX,
};

/// Sparse rows in file form: `[s][a]` -> list of `(next_state, probability)`.
pub type NestedRows = Vec<Vec<Vec<(usize, f64)>>>;

/// The on-disk form of an MDP. Exactly one of `transitions` (sparse) and `dense_transitions` is given, and at
/// most one of `initial` and `start`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MdpFile {
    pub n_states: usize,
    pub n_actions: usize,
    pub gamma: f64,
    /// State-only reward; may be omitted when the file only describes dynamics (e.g. for inference).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<usize>,
    /// `transitions[s][a]` is a list of `[next_state, probability]` pairs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transitions: Option<NestedRows>,
    /// `dense_transitions[s][a][next_state]` is a probability.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dense_transitions: Option<Vec<Vec<Vec<f64>>>>,
}

/// Convert nested `[s][a] -> [(s', p)]` lists into transitions, checking the shape.
pub fn transitions_from_nested(
    n_states: usize,
    n_actions: usize,
    nested: &[Vec<Vec<(usize, f64)>>],
) -> Result<Transitions, MdpError> {
    if nested.len() != n_states {
        return Err(MdpError::Dimension {
            field: "transitions".into(),
            expected: format!("{n_states} states"),
            found: nested.len().to_string(),
        });
    }
    let mut rows = Vec::with_capacity(n_states * n_actions);
    for (s, per_action) in nested.iter().enumerate() {
        if per_action.len() != n_actions {
            return Err(MdpError::Dimension {
                field: format!("transitions[{s}]"),
                expected: format!("{n_actions} actions"),
                found: per_action.len().to_string(),
            });
        }
        rows.extend(per_action.iter().cloned());
    }
    Transitions::from_rows(n_states, n_actions, rows)
}

/// Convert dense nested `[s][a][s']` probabilities into transitions.
pub fn transitions_from_dense_nested(
    n_states: usize,
    n_actions: usize,
    nested: &[Vec<Vec<f64>>],
) -> Result<Transitions, MdpError> {
    if nested.len() != n_states {
        return Err(MdpError::Dimension {
            field: "dense_transitions".into(),
            expected: format!("{n_states} states"),
            found: nested.len().to_string(),
        });
    }
    let mut probs = Vec::with_capacity(n_states * n_actions * n_states);
    for (s, per_action) in nested.iter().enumerate() {
        if per_action.len() != n_actions {
            return Err(MdpError::Dimension {
                field: format!("dense_transitions[{s}]"),
                expected: format!("{n_actions} actions"),
                found: per_action.len().to_string(),
            });
        }
        for (a, row) in per_action.iter().enumerate() {
            if row.len() != n_states {
                return Err(MdpError::Dimension {
                    field: format!("dense_transitions[{s}][{a}]"),
                    expected: format!("{n_states} probabilities"),
                    found: row.len().to_string(),
                });
            }
            probs.extend_from_slice(row);
        }
    }
    Transitions::dense(n_states, n_actions, probs).map_err(|e| {
        e.map_field(|f| match f.strip_prefix("transitions") {
            Some(rest) => format!("dense_transitions{rest}"),
            None => f,
        })
    })
}

/// Nested `[s][a] -> [(s', p)]` lists of a transition function (the sparse file form).
pub fn transitions_to_nested(t: &Transitions) -> NestedRows {
    (0..t.n_states()).map(|s| (0..t.n_actions()).map(|a| t.row(s, a).entries()).collect()).collect()
}

impl MdpFile {
    /// Validate and convert. `reward_required = false` fills a missing reward with zeros.
    pub fn into_mdp(self, reward_required: bool) -> Result<Mdp, MdpError> {
        let (ns, na) = (self.n_states, self.n_actions);
        let t = match (&self.transitions, &self.dense_transitions) {
            (Some(n), None) => transitions_from_nested(ns, na, n)?,
            (None, Some(d)) => transitions_from_dense_nested(ns, na, d)?,
            (Some(_), Some(_)) => {
                return Err(MdpError::Invalid {
                    field: "transitions".into(),
                    message: "give either `transitions` or `dense_transitions`, not both".into(),
                })
            }
            (None, None) => {
                return Err(MdpError::Invalid {
                    field: "transitions".into(),
                    message: "missing (give `transitions` or `dense_transitions`)".into(),
                })
            }
        };
        let reward = match self.reward {
            Some(r) => r,
            None if reward_required => {
                return Err(MdpError::Invalid { field: "reward".into(), message: "missing".into() })
            }
            None => vec![0.0; ns],
        };
        let initial = match (self.initial, self.start) {
            (Some(_), Some(_)) => {
                return Err(MdpError::Invalid {
                    field: "start".into(),
                    message: "give either `initial` or `start`, not both".into(),
                })
            }
            (Some(p), None) => p,
            (None, Some(s)) if s < ns => point_mass(ns, s),
            (None, Some(s)) => return Err(MdpError::StateOutOfRange { field: "start".into(), state: s, n_states: ns }),
            (None, None) => point_mass(ns, 0),
        };
        Mdp::new(t, reward, self.gamma, initial)
    }

    /// The file form of an MDP (sparse transitions when the MDP is stored sparse).
    pub fn from_mdp(m: &Mdp) -> Self {
        let (transitions, dense_transitions) = if m.transitions.is_sparse() {
            (Some(transitions_to_nested(&m.transitions)), None)
        } else {
            let (ns, na) = (m.n_states(), m.n_actions());
            let d = (0..ns)
                .map(|s| {
                    (0..na)
                        .map(|a| {
                            let mut row = vec![0.0; ns];
                            for (j, p) in m.transitions.row(s, a).entries() {
                                row[j] = p;
                            }
                            row
                        })
                        .collect()
                })
                .collect();
            (None, Some(d))
        };
        MdpFile {
            n_states: m.n_states(),
            n_actions: m.n_actions(),
            gamma: m.gamma,
            reward: Some(m.reward.clone()),
            initial: Some(m.initial.clone()),
            start: None,
            transitions,
            dense_transitions,
        }
    }
}

/// Load an MDP from a JSON file; see [`MdpFile`].
pub fn load_mdp(path: &Path, reward_required: bool) -> Result<Mdp, FileError> {
    let f: MdpFile = read_json(path)?;
    f.into_mdp(reward_required).map_err(|e| FileError::new(path, e))
}

/// Parse an MDP from JSON text (the `path` is only used in messages).
pub fn parse_mdp(path: &Path, text: &str, reward_required: bool) -> Result<Mdp, FileError> {
    let f: MdpFile = parse_json(path, text)?;
    f.into_mdp(reward_required).map_err(|e| FileError::new(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"n_states": 2, "n_actions": 2, "gamma": 0.9, "reward": [0, 1], "start": 0,
        "transitions": [[[[0, 1.0]], [[1, 1.0]]], [[[1, 1.0]], [[0, 0.5], [1, 0.5]]]]}"#;

    fn err(text: &str) -> String {
        parse_mdp(Path::new("m.json"), text, true).unwrap_err().to_string()
    }

    #[test]
    fn parses_and_round_trips() {
        let m = parse_mdp(Path::new("m.json"), GOOD, true).unwrap();
        assert_eq!(m.n_states(), 2);
        assert_eq!(m.initial, vec![1.0, 0.0]);
        let back = serde_json::to_string(&MdpFile::from_mdp(&m)).unwrap();
        let m2 = parse_mdp(Path::new("m.json"), &back, true).unwrap();
        assert_eq!(m, m2);
    }

    #[test]
    fn bad_inputs_name_file_and_field() {
        let e = err(&GOOD.replace("[[0, 0.5], [1, 0.5]]", "[[0, 0.5], [1, 0.4]]"));
        assert!(e.starts_with("m.json: transitions[1][1]: probabilities sum to 0.9"), "{e}");
        let e = err(&GOOD.replace("[[1, 1.0]], [[0, 0.5]", "[[7, 1.0]], [[0, 0.5]"));
        assert!(e.contains("transitions[1][0]") && e.contains("state 7 is out of range"), "{e}");
        let e = err(&GOOD.replace("\"gamma\": 0.9", "\"gamma\": 1.0"));
        assert!(e.contains("gamma"), "{e}");
        let e = err(&GOOD.replace("[0, 1]", "[0, \"x\"]"));
        assert!(e.starts_with("m.json: reward[1]:"), "{e}");
        let e = err(&GOOD.replace("\"reward\": [0, 1]", "\"reward\": [0]"));
        assert!(e.contains("reward") && e.contains("one per state"), "{e}");
        let e = err(&GOOD.replace("\"start\": 0", "\"start\": 5"));
        assert!(e.contains("start") && e.contains("out of range"), "{e}");
        let e = err("{not json");
        assert!(e.starts_with("m.json: "), "{e}");
        let e = err(&GOOD.replace("\"gamma\"", "\"gamm\""));
        assert!(e.contains("gamm"), "{e}");
        let e = err(&GOOD.replace("\"transitions\"", "\"transitionz\""));
        assert!(e.contains("transitionz"), "{e}");
    }

    #[test]
    fn dense_form() {
        let text = r#"{"n_states": 2, "n_actions": 1, "gamma": 0.5, "reward": [1, 0],
            "dense_transitions": [[[0.5, 0.5]], [[0.0, 1.0]]]}"#;
        let m = parse_mdp(Path::new("d.json"), text, true).unwrap();
        assert!(!m.transitions.is_sparse());
        let e = parse_mdp(Path::new("d.json"), &text.replace("[[0.0, 1.0]]", "[[0.1, 1.0]]"), true).unwrap_err();
        assert!(e.to_string().contains("dense_transitions[1][0]"), "{e}");
        let e = parse_mdp(Path::new("d.json"), &text.replace("[[0.5, 0.5]]", "[[1.5, -0.5]]"), true).unwrap_err();
        assert!(e.to_string().contains("dense_transitions[0][0][1]") && e.to_string().contains("negative"), "{e}");
    }
}
