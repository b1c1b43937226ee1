//! The empirical belief `P̂` (paper Algorithm 1, line 4) and the posterior summary reported to users.

use serde::{Deserialize, Serialize};

/// An empirical distribution over rewards: equally weighted samples. Deserialising goes through
/// [`Belief::new`], so a belief read from a file has at least one sample, equal lengths and finite values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, try_from = "BeliefFile")]
pub struct Belief {
    pub samples: Vec<Vec<f64>>,
}

/// The file form of a [`Belief`], before [`Belief::new`]'s check.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BeliefFile {
    samples: Vec<Vec<f64>>,
}

impl TryFrom<BeliefFile> for Belief {
    type Error = String;
    fn try_from(f: BeliefFile) -> Result<Self, String> {
        Belief::new(f.samples)
    }
}

impl Belief {
    /// A belief from reward samples: at least one, all of one length, every value finite.
    pub fn new(samples: Vec<Vec<f64>>) -> Result<Self, String> {
        let n = samples.first().map(|s| s.len()).ok_or("a belief needs at least one sample")?;
        for (i, s) in samples.iter().enumerate() {
            if s.len() != n {
                return Err(format!("samples[{i}]: expected {n} values, found {}", s.len()));
            }
            if let Some(j) = s.iter().position(|x| !x.is_finite()) {
                return Err(format!("samples[{i}][{j}]: {} is not a finite number", s[j]));
            }
        }
        Ok(Belief { samples })
    }

    /// A point mass on one reward.
    pub fn point(reward: Vec<f64>) -> Self {
        Belief { samples: vec![reward] }
    }

    pub fn n_states(&self) -> usize {
        self.samples[0].len()
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The posterior mean `r̄`.
    pub fn mean(&self) -> Vec<f64> {
        let n = self.samples.len() as f64;
        let mut m = vec![0.0; self.n_states()];
        for s in &self.samples {
            for (a, b) in m.iter_mut().zip(s) {
                *a += b;
            }
        }
        m.iter_mut().for_each(|x| *x /= n);
        m
    }

    /// Per-state standard deviation.
    pub fn sd(&self) -> Vec<f64> {
        let mu = self.mean();
        let n = self.samples.len() as f64;
        let mut v = vec![0.0; mu.len()];
        for s in &self.samples {
            for ((a, b), m) in v.iter_mut().zip(s).zip(&mu) {
                *a += (b - m).powi(2);
            }
        }
        v.iter().map(|x| (x / (n - 1.0).max(1.0)).sqrt()).collect()
    }

    /// `k` samples evenly spaced through the list (all of them if `k >= len`).
    pub fn subsample(&self, k: usize) -> Belief {
        let n = self.samples.len();
        if k >= n || k == 0 {
            return self.clone();
        }
        let samples = (0..k).map(|i| self.samples[i * n / k].clone()).collect();
        Belief { samples }
    }
}

/// Serde for diagnostics that may be NaN or infinite (JSON has no such numbers): written as `null`, read back
/// as NaN.
pub mod nullable_f64 {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_finite() {
            s.serialize_f64(*x)
        } else {
            s.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// What a BIRL run reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosteriorSummary {
    pub mean: Vec<f64>,
    pub sd: Vec<f64>,
    /// The highest-posterior reward visited by any chain.
    pub map: Vec<f64>,
    #[serde(with = "nullable_f64")]
    pub map_log_posterior: f64,
    /// Largest rank-normalised split R-hat (bulk or tail, Vehtari et al. 2021) over the reward coordinates
    /// (and beta, if inferred). Their threshold is 1.01.
    #[serde(with = "nullable_f64")]
    pub rhat_max: f64,
    /// Smallest bulk effective sample size (of the rank-normalised draws) over the coordinates.
    #[serde(with = "nullable_f64")]
    pub ess_min: f64,
    /// Mean bulk effective sample size over the coordinates.
    #[serde(with = "nullable_f64")]
    pub ess_mean: f64,
    /// Acceptance rate after burn-in, over all chains.
    pub acceptance: f64,
    pub n_samples: usize,
    pub n_chains: usize,
    /// Posterior mean of the expert's inverse temperature, when it was inferred.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta_mean: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub beta_sd: Option<f64>,
    /// The proposal step size after burn-in adaptation, per chain.
    pub final_step: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deserialising_applies_the_constructor_check() {
        let ok: Belief = serde_json::from_str(r#"{"samples": [[0.5, 1.0], [0.0, 0.25]]}"#).unwrap();
        assert_eq!(ok, Belief::new(vec![vec![0.5, 1.0], vec![0.0, 0.25]]).unwrap());
        for (text, needle) in [
            (r#"{"samples": []}"#, "at least one sample"),
            (r#"{"samples": [[0.5, 1.0], [0.0]]}"#, "samples[1]: expected 2 values"),
            (r#"{"samples": [[0.5]], "extra": 1}"#, "extra"),
        ] {
            let e = serde_json::from_str::<Belief>(text).unwrap_err().to_string();
            assert!(e.contains(needle), "{text}: {e}");
        }
    }
}
