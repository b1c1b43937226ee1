//! Helpers for exact environment snapshots ([`crate::MujocoEnv::snapshot`], [`crate::pointmaze::PointMaze::snapshot`]).
//!
//! Numbers are stored as JSON numbers, which round-trip `f64` bitwise (serde_json's `float_roundtrip` is on, and its
//! printer writes the shortest representation that parses back to the same value, `-0.0` included). JSON has no
//! NaN or infinities, so those are stored as the strings `"NaN"`, `"inf"` and `"-inf"` (a simulation that blew up
//! still snapshots).

use mujoco_rs::prelude::{MjData, MjModel, MjtState};
use serde_json::{Map, Value};

/// MuJoCo's full integration state: time, qpos, qvel, act, history, the constraint solver's warm start (so the next
/// step's solver starts where the original's would), ctrl, applied forces, equality flags, mocap, userdata, plugins.
pub(crate) const STATE_SPEC: u32 = MjtState::mjSTATE_INTEGRATION as u32;

/// `xs` as a JSON array (non-finite values as strings).
pub(crate) fn numbers(xs: impl IntoIterator<Item = f64>) -> Value {
    Value::Array(
        xs.into_iter()
            .map(|x| match serde_json::Number::from_f64(x) {
                Some(n) => Value::Number(n),
                None if x.is_nan() => Value::String("NaN".into()),
                None if x > 0.0 => Value::String("inf".into()),
                None => Value::String("-inf".into()),
            })
            .collect(),
    )
}

/// The snapshot as an object, or an error.
pub(crate) fn object<'a>(snapshot: &'a Value, what: &str) -> Result<&'a Map<String, Value>, String> {
    snapshot.as_object().ok_or_else(|| format!("{what} snapshot: expected a JSON object"))
}

/// Field `key` of the snapshot object.
pub(crate) fn field<'a>(obj: &'a Map<String, Value>, what: &str, key: &str) -> Result<&'a Value, String> {
    obj.get(key).ok_or_else(|| format!("{what} snapshot: field {key:?} missing"))
}

/// Field `key` as exactly `len` numbers.
pub(crate) fn numbers_of(obj: &Map<String, Value>, what: &str, key: &str, len: usize) -> Result<Vec<f64>, String> {
    let err = |m: String| format!("{what} snapshot: {key}: {m}");
    let arr = field(obj, what, key)?.as_array().ok_or_else(|| err("expected an array of numbers".into()))?;
    if arr.len() != len {
        return Err(err(format!("expected {len} numbers, got {}", arr.len())));
    }
    arr.iter()
        .enumerate()
        .map(|(i, v)| match v {
            Value::Number(n) => n.as_f64().ok_or_else(|| err(format!("[{i}] is not a number"))),
            Value::String(s) if s == "NaN" => Ok(f64::NAN),
            Value::String(s) if s == "inf" => Ok(f64::INFINITY),
            Value::String(s) if s == "-inf" => Ok(f64::NEG_INFINITY),
            other => Err(err(format!("[{i}] must be a number, got {other}"))),
        })
        .collect()
}

/// Field `key` as a non-negative integer.
pub(crate) fn count_of(obj: &Map<String, Value>, what: &str, key: &str) -> Result<usize, String> {
    let v = field(obj, what, key)?;
    v.as_u64()
        .and_then(|n| usize::try_from(n).ok())
        .ok_or_else(|| format!("{what} snapshot: {key}: expected a non-negative integer, got {v}"))
}

/// Field `key` as a string.
pub(crate) fn str_of<'a>(obj: &'a Map<String, Value>, what: &str, key: &str) -> Result<&'a str, String> {
    let v = field(obj, what, key)?;
    v.as_str().ok_or_else(|| format!("{what} snapshot: {key}: expected a string, got {v}"))
}

/// The integration state of `data` ([`STATE_SPEC`]).
pub(crate) fn read_state(data: &MjData<Box<MjModel>>) -> Vec<f64> {
    let mut buf = vec![0.0; data.model().state_size(STATE_SPEC)];
    data.read_state_into(STATE_SPEC, &mut buf);
    buf
}

/// Length of the integration state of `data`'s model.
pub(crate) fn state_len(data: &MjData<Box<MjModel>>) -> usize {
    data.model().state_size(STATE_SPEC)
}

/// Writes an integration state (of length [`state_len`], checked by the caller) and the derived quantities that the
/// environments read before their next physics step (`xpos`; `cfrc_ext` for Ant's observation).
///
/// The other derived quantities are recomputed from the restored positions by `mj_forward` (the original's come from
/// the last substep's forward pass, one substep behind); no `step` reads them. The state is written again after
/// `mj_forward`, so whatever `mj_forward` may touch, the next `mj_step` starts from exactly the saved state.
pub(crate) fn write_state(
    data: &mut MjData<Box<MjModel>>,
    state: &[f64],
    xpos: &[f64],
    cfrc_ext: &[f64],
) -> Result<(), String> {
    data.set_state(state, STATE_SPEC).map_err(|e| format!("MuJoCo state: {e}"))?;
    data.forward();
    data.set_state(state, STATE_SPEC).map_err(|e| format!("MuJoCo state: {e}"))?;
    for (dst, src) in data.xpos_mut().iter_mut().zip(xpos.chunks_exact(3)) {
        dst.copy_from_slice(src);
    }
    for (dst, src) in data.cfrc_ext_mut().iter_mut().zip(cfrc_ext.chunks_exact(6)) {
        dst.copy_from_slice(src);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_round_trip_bitwise_through_json_text() {
        let xs = [0.0, -0.0, 0.1, 1.0 / 3.0, -2.5e-310, f64::MIN_POSITIVE, f64::MAX, 1e300, f64::NAN, f64::INFINITY];
        let xs: Vec<f64> = xs.into_iter().chain([f64::NEG_INFINITY, 0.1 + 0.2, -7.0]).collect();
        let text = serde_json::to_string(&serde_json::json!({ "x": numbers(xs.iter().copied()) })).unwrap();
        let back: Value = serde_json::from_str(&text).unwrap();
        let ys = numbers_of(back.as_object().unwrap(), "test", "x", xs.len()).unwrap();
        for (x, y) in xs.iter().zip(&ys) {
            assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()), "{x:e} -> {text} -> {y:e}");
        }
        let obj = back.as_object().unwrap();
        assert_eq!(
            numbers_of(obj, "test", "x", 3).unwrap_err(),
            format!("test snapshot: x: expected 3 numbers, got {}", xs.len())
        );
        assert_eq!(numbers_of(obj, "test", "y", 3).unwrap_err(), "test snapshot: field \"y\" missing");
    }
}
