//! Demonstrations: a trajectory is a list of `(state, action)` pairs tagged with the id of the environment it
//! was recorded in. On disk: JSON Lines, one trajectory per line (`docs/formats.md`).

use edirl_envset::EnvId;
use edirl_mdp::io::{write_atomic, FileError};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One demonstration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    /// The environment the expert acted in.
    pub env: EnvId,
    /// `(state, action)` pairs in order.
    pub steps: Vec<(usize, usize)>,
    /// The state reached after the last action, if recorded (used for drawing, not for inference).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<usize>,
}

impl Trajectory {
    /// Check states and actions against an environment's size.
    pub fn validate(&self, n_states: usize, n_actions: usize) -> Result<(), String> {
        for (t, &(s, a)) in self.steps.iter().enumerate() {
            if s >= n_states {
                return Err(format!("steps[{t}]: state {s} is out of range (the environment has {n_states} states)"));
            }
            if a >= n_actions {
                return Err(format!(
                    "steps[{t}]: action {a} is out of range (the environment has {n_actions} actions)"
                ));
            }
        }
        if let Some(e) = self.end {
            if e >= n_states {
                return Err(format!("end: state {e} is out of range (the environment has {n_states} states)"));
            }
        }
        Ok(())
    }
}

/// Parse JSON Lines text. Blank lines are skipped. Errors name the line.
pub fn parse_trajectories(path: &Path, text: &str) -> Result<Vec<Trajectory>, FileError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let t: Trajectory = edirl_mdp::io::parse_json(path, line)
            .map_err(|e| FileError::new(path, format!("line {}: {}", i + 1, e.message)))?;
        out.push(t);
    }
    Ok(out)
}

/// Read a JSON Lines trajectory file.
pub fn read_trajectories(path: &Path) -> Result<Vec<Trajectory>, FileError> {
    Ok(read_trajectories_numbered(path)?.0)
}

/// Read a JSON Lines trajectory file, with the file line number of every trajectory (blank lines skipped).
pub fn read_trajectories_numbered(path: &Path) -> Result<(Vec<Trajectory>, Vec<usize>), FileError> {
    let text = edirl_mdp::io::read_text(path)?;
    let lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()).map(|(i, _)| i + 1).collect();
    Ok((parse_trajectories(path, &text)?, lines))
}

/// Validate trajectories against `(n_states, n_actions)` and a set of known environment ids. `lines[i]` is the
/// file line of trajectory `i` (for messages); without it, trajectories are numbered from 1.
pub fn validate_trajectories(
    path: &Path,
    trajs: &[Trajectory],
    lines: Option<&[usize]>,
    n_states: usize,
    n_actions: usize,
    known_env: impl Fn(&EnvId) -> Result<(), String>,
) -> Result<(), FileError> {
    for (i, t) in trajs.iter().enumerate() {
        let line = lines.and_then(|l| l.get(i).copied()).unwrap_or(i + 1);
        known_env(&t.env).map_err(|e| FileError::new(path, format!("line {line}: env: {e}")))?;
        t.validate(n_states, n_actions).map_err(|e| FileError::new(path, format!("line {line}: {e}")))?;
    }
    Ok(())
}

/// Serialise to JSON Lines.
pub fn to_jsonl(trajs: &[Trajectory]) -> String {
    let mut s = String::new();
    for t in trajs {
        s.push_str(&serde_json::to_string(t).expect("trajectories serialise"));
        s.push('\n');
    }
    s
}

/// Write a JSON Lines trajectory file atomically.
pub fn write_trajectories(path: &Path, trajs: &[Trajectory]) -> Result<(), FileError> {
    write_atomic(path, to_jsonl(trajs).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let t = Trajectory { env: EnvId("base".into()), steps: vec![(0, 1), (1, 0)], end: Some(0) };
        let text = to_jsonl(&[t.clone(), t.clone()]);
        let p = Path::new("d.jsonl");
        assert_eq!(parse_trajectories(p, &text).unwrap(), vec![t.clone(), t.clone()]);
        let e = parse_trajectories(p, "{\"env\": \"base\", \"steps\": [[0, \"a\"]]}\n").unwrap_err();
        assert!(e.to_string().starts_with("d.jsonl: line 1: steps[0][1]"), "{e}");
        let e = parse_trajectories(p, "\n{oops\n").unwrap_err();
        assert!(e.to_string().starts_with("d.jsonl: line 2:"), "{e}");
        assert!(t.validate(1, 2).unwrap_err().contains("steps[1]: state 1 is out of range"));
        assert!(t.validate(2, 1).unwrap_err().contains("steps[0]: action 1 is out of range"));
        let err = validate_trajectories(p, &[t], Some(&[3]), 2, 2, |id| Err(format!("unknown environment id `{id}`")))
            .unwrap_err()
            .to_string();
        assert_eq!(err, "d.jsonl: line 3: env: unknown environment id `base`");
    }
}
