//! Continuous-control trajectories (expert demonstrations, rollouts of learned policies): one type, one JSON Lines
//! reader and writer, and a writer of the `imitation` library's `.npz` layout. Shared by `edirl expert rollouts`,
//! adversarial IRL and the evaluation of learned rewards.
//!
//! JSON Lines, one episode per line:
//! `{"task": "hopper", "design": "SET:ID", "obs": [[..], ..], "acts": [[..], ..], "rewards": [..],
//! "terminated": false, "return": 123.4}`: `obs` has `len(acts) + 1` rows (the reset observation, then the one
//! after each step, including the last one of a truncated episode), `rewards[t]` follows `acts[t]`,
//! `terminated` is false for time-limit ends, `return` is the sum of `rewards`.

use std::path::Path;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{Env, GaussianPolicy};

/// One episode: observations `s_0..s_T`, actions `a_0..a_{T-1}`, the environment's rewards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Trajectory {
    /// The task's name (`maze`, `hopper`, ...).
    pub task: String,
    /// The design it was recorded in, as addressed by the caller (`SET:ID` or `base`).
    pub design: String,
    pub obs: Vec<Vec<f32>>,
    pub acts: Vec<Vec<f32>>,
    pub rewards: Vec<f64>,
    /// The episode ended in a terminal state (false: cut by the time limit).
    pub terminated: bool,
    /// The sum of `rewards` (written for readers; checked on read).
    #[serde(rename = "return")]
    pub ret: f64,
}

impl Trajectory {
    /// Number of steps (actions).
    pub fn len(&self) -> usize {
        self.acts.len()
    }
    pub fn is_empty(&self) -> bool {
        self.acts.is_empty()
    }

    /// Checks the shape and values; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.acts.is_empty() {
            return Err("acts: an episode needs at least one step".into());
        }
        if self.obs.len() != self.acts.len() + 1 {
            return Err(format!("obs: {} rows for {} actions (need one more)", self.obs.len(), self.acts.len()));
        }
        if self.rewards.len() != self.acts.len() {
            return Err(format!("rewards: {} values for {} actions", self.rewards.len(), self.acts.len()));
        }
        let (od, ad) = (self.obs[0].len(), self.acts[0].len());
        if od == 0 || ad == 0 {
            return Err("obs/acts: empty rows".into());
        }
        if let Some(t) = self.obs.iter().position(|o| o.len() != od) {
            return Err(format!("obs[{t}]: {} values, obs[0] has {od}", self.obs[t].len()));
        }
        if let Some(t) = self.acts.iter().position(|a| a.len() != ad) {
            return Err(format!("acts[{t}]: {} values, acts[0] has {ad}", self.acts[t].len()));
        }
        if let Some(t) = self.obs.iter().position(|o| o.iter().any(|x| !x.is_finite())) {
            return Err(format!("obs[{t}]: not finite"));
        }
        if let Some(t) = self.acts.iter().position(|a| a.iter().any(|x| !x.is_finite())) {
            return Err(format!("acts[{t}]: not finite"));
        }
        if let Some(t) = self.rewards.iter().position(|r| !r.is_finite()) {
            return Err(format!("rewards[{t}]: not finite"));
        }
        let sum: f64 = self.rewards.iter().sum();
        if (sum - self.ret).abs() > 1e-6 * (1.0 + sum.abs()) {
            return Err(format!("return: {} but the rewards sum to {sum}", self.ret));
        }
        Ok(())
    }

    pub fn obs_dim(&self) -> usize {
        self.obs.first().map_or(0, |o| o.len())
    }
    pub fn act_dim(&self) -> usize {
        self.acts.first().map_or(0, |a| a.len())
    }
}

/// `n` episodes of `policy` in `env`, episode `i` reset with `seed + i`: the mean action, or with `sampler` Gaussian
/// samples from it; actions clipped to the action box. Tagged with `task` and `design`.
pub fn rollouts<E: Env>(
    env: &mut E,
    policy: &GaussianPolicy,
    n: usize,
    seed: u64,
    task: &str,
    design: &str,
    mut sampler: Option<&mut ChaCha8Rng>,
) -> Vec<Trajectory> {
    let space = env.action_space();
    (0..n)
        .map(|i| {
            let mut t = Trajectory {
                task: task.into(),
                design: design.into(),
                obs: vec![env.reset(seed.wrapping_add(i as u64))],
                acts: vec![],
                rewards: vec![],
                terminated: false,
                ret: 0.0,
            };
            loop {
                let o = t.obs.last().expect("an episode starts with its reset observation");
                let mut a = policy.act(o, sampler.as_deref_mut());
                space.clip(&mut a);
                let s = env.step(&a);
                t.acts.push(a);
                t.obs.push(s.obs);
                t.rewards.push(s.reward);
                if s.terminated || s.truncated {
                    t.terminated = s.terminated;
                    break;
                }
            }
            t.ret = t.rewards.iter().sum();
            t
        })
        .collect()
}

/// The mean true return of `trajectories` (0 for none).
pub fn mean_return(trajectories: &[Trajectory]) -> f64 {
    trajectories.iter().map(|t| t.ret).sum::<f64>() / trajectories.len().max(1) as f64
}

/// Reads trajectories from JSON Lines (blank lines skipped). Every episode is validated and all must have the
/// same observation and action sizes; errors are one line naming the file, the line and the field.
pub fn read_jsonl(path: &Path) -> Result<Vec<Trajectory>, String> {
    let text = edirl_core::files::read_text(path).map_err(|e| e.to_string())?;
    let mut out: Vec<Trajectory> = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = |msg: String| format!("{}: line {}: {msg}", path.display(), k + 1);
        let t: Trajectory = serde_json::from_str(line).map_err(|e| at(e.to_string()))?;
        t.validate().map_err(at)?;
        if let Some(first) = out.first() {
            if (t.obs_dim(), t.act_dim()) != (first.obs_dim(), first.act_dim()) {
                return Err(at(format!(
                    "obs/acts have {}/{} values per row, earlier lines {}/{}",
                    t.obs_dim(),
                    t.act_dim(),
                    first.obs_dim(),
                    first.act_dim()
                )));
            }
        }
        out.push(t);
    }
    if out.is_empty() {
        return Err(format!("{}: no trajectories", path.display()));
    }
    Ok(out)
}

/// JSON Lines text of `trajectories` (the format [`read_jsonl`] reads).
pub fn to_jsonl(trajectories: &[Trajectory]) -> String {
    let mut s = String::new();
    for t in trajectories {
        s.push_str(&serde_json::to_string(t).expect("trajectories serialise"));
        s.push('\n');
    }
    s
}

/// Writes [`to_jsonl`] atomically (a crash never leaves half a file).
pub fn write_jsonl(path: &Path, trajectories: &[Trajectory]) -> Result<(), String> {
    edirl_core::files::write_atomic(path, to_jsonl(trajectories).as_bytes()).map_err(|e| e.to_string())
}

/// One `.npy` file (format 1.0): magic, header padded to a multiple of 64 bytes, then C-order data.
fn npy(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let shape_s = match shape {
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape_s}, }}");
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat(total.div_ceil(64) * 64 - total));
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

/// CRC-32 (IEEE 802.3, reflected, as zip uses). Bitwise: the few megabytes of an `.npz` need no table.
fn crc32(data: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 { (crc >> 1) ^ 0xEDB8_8320 } else { crc >> 1 };
        }
    }
    !crc
}

/// A zip archive with stored (uncompressed) entries, as `np.savez` writes and `np.load` reads it. Classic zip
/// only (no zip64): an archive that would pass 4 GiB, or 65,535 entries, is refused rather than written corrupt.
fn zip_stored(entries: &[(String, Vec<u8>)]) -> Result<Vec<u8>, String> {
    let total: u64 = entries.iter().map(|(n, d)| 76 + 2 * n.len() as u64 + d.len() as u64).sum::<u64>() + 22;
    if total > u32::MAX as u64 || entries.len() > u16::MAX as usize {
        return Err(format!("the archive would be {total} bytes; this writer has no zip64 and stops at 4 GiB"));
    }
    let (mut out, mut central) = (Vec::new(), Vec::new());
    for (name, data) in entries {
        let (crc, size, offset) = (crc32(data), data.len() as u32, out.len() as u32);
        let common = |v: &mut Vec<u8>| {
            v.extend_from_slice(&20u16.to_le_bytes()); // version needed
            v.extend_from_slice(&0u16.to_le_bytes()); // flags
            v.extend_from_slice(&0u16.to_le_bytes()); // method: stored
            v.extend_from_slice(&0u16.to_le_bytes()); // time
            v.extend_from_slice(&0x21u16.to_le_bytes()); // date 1980-01-01
            v.extend_from_slice(&crc.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&(name.len() as u16).to_le_bytes());
            v.extend_from_slice(&0u16.to_le_bytes()); // extra length
        };
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(data);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // version made by
        common(&mut central);
        central.extend_from_slice(&[0u8; 6]); // comment len, disk, internal attrs
        central.extend_from_slice(&0u32.to_le_bytes()); // external attrs
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name.as_bytes());
    }
    let cd_offset = out.len() as u32;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0u8; 4]);
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    out.extend_from_slice(&(central.len() as u32).to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes());
    Ok(out)
}

/// The bytes of the `imitation` library's saved `TrajectoryWithRew` layout (`np.savez`): `obs` `<f4
/// [sum(len+1), obs_dim]`, `acts` `<f4 [sum(len), act_dim]`, `rews` `<f8 [sum(len)]`, `terminal` `|b1 [n]`,
/// `indices` `<i8 [n-1]` (cumulative episode lengths but the last). `infos` (a pickled object array there) is
/// omitted.
pub fn to_npz(trajectories: &[Trajectory]) -> Result<Vec<u8>, String> {
    let eps = trajectories;
    let (obs_dim, act_dim) = eps.first().map_or((0, 0), |t| (t.obs_dim(), t.act_dim()));
    let f32s = |rows: &mut dyn Iterator<Item = &f32>| rows.flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let n_obs: usize = eps.iter().map(|e| e.obs.len()).sum();
    let n_act: usize = eps.iter().map(|e| e.acts.len()).sum();
    let obs = f32s(&mut eps.iter().flat_map(|e| e.obs.iter().flatten()));
    let acts = f32s(&mut eps.iter().flat_map(|e| e.acts.iter().flatten()));
    let rews: Vec<u8> = eps.iter().flat_map(|e| e.rewards.iter()).flat_map(|r| r.to_le_bytes()).collect();
    let terminal: Vec<u8> = eps.iter().map(|e| e.terminated as u8).collect();
    let mut cum = 0i64;
    let indices: Vec<u8> = eps[..eps.len().saturating_sub(1)]
        .iter()
        .flat_map(|e| {
            cum += e.acts.len() as i64;
            cum.to_le_bytes()
        })
        .collect();
    let entries = vec![
        ("obs.npy".to_string(), npy("<f4", &[n_obs, obs_dim], &obs)),
        ("acts.npy".to_string(), npy("<f4", &[n_act, act_dim], &acts)),
        ("rews.npy".to_string(), npy("<f8", &[n_act], &rews)),
        ("terminal.npy".to_string(), npy("|b1", &[eps.len()], &terminal)),
        ("indices.npy".to_string(), npy("<i8", &[eps.len().saturating_sub(1)], &indices)),
    ];
    zip_stored(&entries)
}

/// Writes [`to_npz`] atomically.
pub fn write_npz(path: &Path, trajectories: &[Trajectory]) -> Result<(), String> {
    edirl_core::files::write_atomic(path, &to_npz(trajectories)?).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(n: usize, seed: f32) -> Trajectory {
        let obs: Vec<Vec<f32>> = (0..=n).map(|t| vec![t as f32 * seed, -(t as f32)]).collect();
        let acts: Vec<Vec<f32>> = (0..n).map(|t| vec![0.5 * t as f32]).collect();
        let rewards: Vec<f64> = (0..n).map(|t| 0.25 * t as f64).collect();
        let ret = rewards.iter().sum();
        Trajectory { task: "toy".into(), design: "base".into(), obs, acts, rewards, terminated: n == 2, ret }
    }

    #[test]
    fn crc32_known_answer() {
        // The CRC-32 check value of the catalogue of parametrised CRCs.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32(b""), 0);
    }

    #[test]
    fn jsonl_round_trip_and_errors() {
        let dir = std::env::temp_dir().join(format!("edirl-traj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("demos.jsonl");
        let eps = vec![episode(3, 1.0), episode(2, 0.5)];
        write_jsonl(&path, &eps).unwrap();
        assert_eq!(read_jsonl(&path).unwrap(), eps);

        let bad = |text: &str, want: &str| {
            std::fs::write(&path, text).unwrap();
            let err = read_jsonl(&path).unwrap_err();
            assert!(err.contains(want) && err.contains("demos.jsonl"), "{err} (want {want})");
        };
        let line = to_jsonl(&eps[..1]);
        bad("", "no trajectories");
        bad("{not json\n", "line 1");
        bad(&line.replace("\"return\":", "\"extra\":1,\"return\":"), "unknown field");
        let mut short = eps[0].clone();
        short.obs.pop();
        bad(&format!("{line}{}", to_jsonl(&[short])), "line 2: obs: 3 rows for 3 actions");
        let mut wide = eps[0].clone();
        wide.obs.iter_mut().for_each(|o| o.push(1.0));
        bad(&format!("{line}{}", to_jsonl(&[wide])), "line 2: obs/acts have 3/1");
        let mut nan = eps[0].clone();
        nan.ret = 99.0;
        bad(&to_jsonl(&[nan]), "return: 99");
        bad(&line.replace("[0.0,-0.0]", "[NaN,0.0]"), "line 1");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn npz_layout() {
        let eps = vec![episode(3, 1.0), episode(2, 0.5)];
        let z = to_npz(&eps).unwrap();
        // Local header of the first entry, then its name.
        assert_eq!(&z[..4], &0x0403_4b50u32.to_le_bytes());
        assert_eq!(&z[30..37], b"obs.npy");
        // The first .npy: magic and a header that says the shape (3 + 1 + 2 + 1 = 7 rows of 2).
        assert_eq!(&z[37..43], b"\x93NUMPY");
        let header_len = u16::from_le_bytes([z[45], z[46]]) as usize;
        let header = std::str::from_utf8(&z[47..47 + header_len]).unwrap();
        assert!(header.contains("'shape': (7, 2)") && header.contains("'<f4'"), "{header}");
        assert_eq!((10 + header_len) % 64, 0, "npy headers align to 64 bytes");
        // The stored CRC is the CRC of the stored data.
        let size = u32::from_le_bytes(z[18..22].try_into().unwrap()) as usize;
        let crc = u32::from_le_bytes(z[14..18].try_into().unwrap());
        assert_eq!(crc, crc32(&z[37..37 + size]));
        // End of central directory: five entries.
        let eocd = &z[z.len() - 22..];
        assert_eq!(&eocd[..4], &0x0605_4b50u32.to_le_bytes());
        assert_eq!(u16::from_le_bytes([eocd[10], eocd[11]]), 5);
    }
}
