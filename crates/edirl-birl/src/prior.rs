//! Priors over state-only rewards and the random-walk proposals of the sampler.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// A prior over rewards `r ∈ R^S`, independent across states.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Prior {
    /// Independent uniform on `[lo, hi]` per state (the paper's prior, with `[0, 1]`).
    Uniform { lo: f64, hi: f64 },
    /// Independent `N(mean, sd^2)` per state.
    Gaussian { mean: f64, sd: f64 },
}

impl Default for Prior {
    fn default() -> Self {
        Prior::Uniform { lo: 0.0, hi: 1.0 }
    }
}

impl Prior {
    /// Check the parameters.
    pub fn validate(&self) -> Result<(), String> {
        match *self {
            Prior::Uniform { lo, hi } if !(lo.is_finite() && hi.is_finite() && lo < hi) => {
                Err(format!("prior: need finite lo < hi, got [{lo}, {hi}]"))
            }
            Prior::Gaussian { mean, sd } if !(mean.is_finite() && sd.is_finite() && sd > 0.0) => {
                Err(format!("prior: need finite mean and sd > 0, got mean {mean}, sd {sd}"))
            }
            _ => Ok(()),
        }
    }

    /// Log-density up to a constant (`-inf` outside the support).
    pub fn log_density(&self, r: &[f64]) -> f64 {
        match *self {
            Prior::Uniform { lo, hi } => {
                if r.iter().all(|&x| (lo..=hi).contains(&x)) {
                    0.0
                } else {
                    f64::NEG_INFINITY
                }
            }
            Prior::Gaussian { mean, sd } => r.iter().map(|&x| -0.5 * ((x - mean) / sd).powi(2)).sum(),
        }
    }

    /// The bounds of the support, if bounded.
    pub fn bounds(&self) -> Option<(f64, f64)> {
        match *self {
            Prior::Uniform { lo, hi } => Some((lo, hi)),
            Prior::Gaussian { .. } => None,
        }
    }

    /// The centre of the prior (midpoint of the box, or the mean).
    pub fn centre(&self) -> f64 {
        match *self {
            Prior::Uniform { lo, hi } => 0.5 * (lo + hi),
            Prior::Gaussian { mean, .. } => mean,
        }
    }

    /// A typical scale of one coordinate (used to bound step-size adaptation).
    pub fn scale(&self) -> f64 {
        match *self {
            Prior::Uniform { lo, hi } => hi - lo,
            Prior::Gaussian { sd, .. } => sd,
        }
    }

    /// `n`-dimensional independent draws from the prior itself.
    pub fn sample<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<f64> {
        match *self {
            Prior::Uniform { lo, hi } => (0..n).map(|_| lo + (hi - lo) * rng.random::<f64>()).collect(),
            Prior::Gaussian { mean, sd } => (0..n)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut *rng);
                    mean + sd * z
                })
                .collect(),
        }
    }

    /// A starting point on the grid `lo + k (hi - lo) / 10` (the paper's grid prior) for the uniform prior, a
    /// draw from the prior otherwise. Only [`MoveKind::Grid`] chains start here (their lattice then contains
    /// the paper's grid); Gaussian-move chains start at [`Prior::sample`].
    pub fn initial<R: Rng + ?Sized>(&self, n: usize, rng: &mut R) -> Vec<f64> {
        match *self {
            Prior::Uniform { lo, hi } => {
                (0..n).map(|_| lo + (hi - lo) * rng.random_range(0..=10) as f64 / 10.0).collect()
            }
            Prior::Gaussian { .. } => self.sample(n, rng),
        }
    }
}

/// What a proposal does at the border of a bounded prior.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Boundary {
    /// Reflect into the box (the default). Gaussian moves stay symmetric (the reflected density
    /// `q(y | x) = sum_k phi(y - x + 2kw) + phi(y + x - 2lo + 2kw)` is symmetric in `x` and `y`); grid moves
    /// from a coordinate on the border are not, and the sampler corrects for that with
    /// [`Proposal::log_hastings`].
    #[default]
    Reflect,
    /// Clip to the box, as the paper's code does. Grid moves only: they are symmetric while the values stay on
    /// a lattice of the step that contains both bounds (e.g. step 0.1 on [0, 1] from the grid start, with
    /// adaptation off); off the lattice, irreversible moves are rejected through [`Proposal::log_hastings`].
    /// Gaussian moves with clipping would put point masses on the bounds that the continuous prior does not
    /// have, so [`Proposal::validate`] refuses that combination.
    Clip,
}

/// The kind of random-walk move applied to each coordinate that moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MoveKind {
    /// `N(0, step^2)` (the default): with [`Boundary::Reflect`] the chain is irreducible on the box and its
    /// stationary law is the posterior of the continuous prior.
    #[default]
    Gaussian,
    /// `±step` with equal probability (the paper's grid proposal). **Lattice-restricted**: every coordinate
    /// stays on the lattice `x0 + k step` (folded into the box) fixed by the chain's start and by the step at
    /// the end of burn-in, so the chain samples the posterior restricted to that lattice, not the continuous
    /// prior's. With step `(hi - lo) / 10`, adaptation off and the grid start ([`Prior::initial`]) that is
    /// exactly the paper's discrete grid prior on `lo + k (hi - lo) / 10`.
    Grid,
}

/// A random-walk proposal: each coordinate moves independently with probability `2 * move_prob` (the paper:
/// up by `step` with probability 0.15, down with probability 0.15), by `N(0, step^2)` or by `±step`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Proposal {
    #[serde(default)]
    pub kind: MoveKind,
    pub step: f64,
    #[serde(default = "default_move_prob")]
    pub move_prob: f64,
    #[serde(default)]
    pub boundary: Boundary,
    /// Gaussian moves with adaptation only: the probability that a step from the last quarter of burn-in on
    /// makes the *block move* instead of the per-coordinate one. Burn-in's draws (its second and third quarters)
    /// give the covariance of the coordinates the data inform; coordinates correlated by more than 1/2 form a
    /// block, and each block moves with probability `2 move_prob` at the scale of its conditional law given
    /// the rest (so a correlated pair slides along its ridge in one step), reflected exactly at the box.
    /// 0 keeps the per-coordinate move throughout, as do joint inference of beta, more than
    /// [`MAX_BLOCK_STATES`](crate::mcmc::MAX_BLOCK_STATES) informed states, and a burn-in shorter than
    /// `2 x` [`BLOCK_DRAWS_PER_STATE`](crate::mcmc::BLOCK_DRAWS_PER_STATE) steps per informed state.
    #[serde(default = "default_block_prob")]
    pub block_prob: f64,
}

fn default_move_prob() -> f64 {
    0.15
}

fn default_block_prob() -> f64 {
    1.0
}

impl Default for Proposal {
    fn default() -> Self {
        Proposal {
            kind: MoveKind::Gaussian,
            step: 0.1,
            move_prob: 0.15,
            boundary: Boundary::Reflect,
            block_prob: default_block_prob(),
        }
    }
}

impl Proposal {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.step.is_finite() && self.step > 0.0) {
            return Err(format!("proposal.step: must be positive, got {}", self.step));
        }
        if !(self.move_prob > 0.0 && self.move_prob <= 0.5) {
            return Err(format!("proposal.move_prob: must lie in (0, 0.5], got {}", self.move_prob));
        }
        if !(0.0..=1.0).contains(&self.block_prob) {
            return Err(format!("proposal.block_prob: must lie in [0, 1], got {}", self.block_prob));
        }
        if self.kind == MoveKind::Gaussian && self.boundary == Boundary::Clip {
            return Err("proposal.boundary: `clip` needs grid moves (clipped Gaussian moves pile mass on the \
                        bounds and have no Hastings correction); use `reflect`"
                .into());
        }
        Ok(())
    }

    /// Write a proposal from `r` into `out` with step `step`; returns whether any coordinate moved.
    pub fn propose<R: Rng + ?Sized>(
        &self,
        r: &[f64],
        step: f64,
        bounds: Option<(f64, f64)>,
        rng: &mut R,
        out: &mut [f64],
    ) -> bool {
        self.propose_scaled(r, step, None, bounds, rng, out)
    }

    /// [`Proposal::propose`] with a step of `step * scales[i]` for coordinate `i` (Gaussian moves only; grid
    /// moves ignore the scales). A coordinate with scale 0 never moves. The move stays symmetric: the scales
    /// are fixed while the chain's kept states are drawn.
    pub fn propose_scaled<R: Rng + ?Sized>(
        &self,
        r: &[f64],
        step: f64,
        scales: Option<&[f64]>,
        bounds: Option<(f64, f64)>,
        rng: &mut R,
        out: &mut [f64],
    ) -> bool {
        let mut moved = false;
        for (i, (o, &x)) in out.iter_mut().zip(r).enumerate() {
            let step = match (scales, self.kind) {
                (Some(sc), MoveKind::Gaussian) if sc[i] == 0.0 => {
                    *o = x;
                    continue;
                }
                (Some(sc), MoveKind::Gaussian) => step * sc[i],
                _ => step,
            };
            let u: f64 = rng.random();
            let d = if u < self.move_prob {
                match self.kind {
                    MoveKind::Grid => step,
                    MoveKind::Gaussian => {
                        step * {
                            let z: f64 = StandardNormal.sample(&mut *rng);
                            z
                        }
                    }
                }
            } else if u < 2.0 * self.move_prob {
                match self.kind {
                    MoveKind::Grid => -step,
                    MoveKind::Gaussian => {
                        step * {
                            let z: f64 = StandardNormal.sample(&mut *rng);
                            z
                        }
                    }
                }
            } else {
                *o = x;
                continue;
            };
            let y = x + d;
            *o = match bounds {
                None => y,
                Some((lo, hi)) => match self.boundary {
                    Boundary::Clip => y.clamp(lo, hi),
                    Boundary::Reflect => reflect(y, lo, hi),
                },
            };
            moved |= *o != x;
        }
        moved
    }
}

impl Proposal {
    /// `log q(from | to) - log q(to | from)`, the Hastings correction of a move `from -> to` made by
    /// [`Proposal::propose`] with `step`. Zero for symmetric cases. For grid moves in a box it counts, per moved
    /// coordinate, the `±step` moves that reach the target from either side: reflecting at a border maps both
    /// moves of a coordinate sitting on the border to the same point (so leaving the border is twice as likely
    /// as returning to it), and clipping off the step's lattice makes some moves impossible to reverse
    /// (correction `-inf`: rejected). Gaussian moves are symmetric under reflection (and without bounds); the
    /// clipped Gaussian move is refused by [`Proposal::validate`].
    pub fn log_hastings(&self, from: &[f64], to: &[f64], step: f64, bounds: Option<(f64, f64)>) -> f64 {
        let (MoveKind::Grid, Some((lo, hi))) = (self.kind, bounds) else {
            return 0.0;
        };
        let map = |y: f64| match self.boundary {
            Boundary::Clip => y.clamp(lo, hi),
            Boundary::Reflect => reflect(y, lo, hi),
        };
        // Floating-point steps do not retrace exactly (0.3 + 0.1 - 0.1 != 0.3): compare with a tolerance far
        // below any step.
        let tol = 1e-9 * step.abs().max(hi - lo).max(1.0);
        let ways = |a: f64, b: f64| [step, -step].iter().filter(|&&d| (map(a + d) - b).abs() <= tol).count() as f64;
        let mut log_ratio = 0.0;
        for (&x, &y) in from.iter().zip(to) {
            if x != y {
                let (fwd, back) = (ways(x, y), ways(y, x));
                if back == 0.0 {
                    return f64::NEG_INFINITY;
                }
                if fwd > 0.0 && fwd != back {
                    log_ratio += (back / fwd).ln();
                }
            }
        }
        log_ratio
    }
}

/// Reflect `y` into `[lo, hi]` (repeatedly, for steps larger than the box).
pub fn reflect(y: f64, lo: f64, hi: f64) -> f64 {
    let w = hi - lo;
    if w <= 0.0 {
        return lo;
    }
    let mut z = (y - lo).rem_euclid(2.0 * w);
    if z > w {
        z = 2.0 * w - z;
    }
    lo + z
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn reflect_hand_cases() {
        assert!((reflect(1.05, 0.0, 1.0) - 0.95).abs() < 1e-12);
        assert!((reflect(-0.2, 0.0, 1.0) - 0.2).abs() < 1e-12);
        assert!((reflect(2.5, 0.0, 1.0) - 0.5).abs() < 1e-12);
        assert_eq!(reflect(0.3, 0.0, 1.0), 0.3);
    }

    #[test]
    fn uniform_prior_density() {
        let p = Prior::Uniform { lo: 0.0, hi: 1.0 };
        assert_eq!(p.log_density(&[0.0, 1.0, 0.5]), 0.0);
        assert_eq!(p.log_density(&[1.1]), f64::NEG_INFINITY);
        assert!(Prior::Uniform { lo: 1.0, hi: 0.0 }.validate().is_err());
        assert!(Prior::Gaussian { mean: 0.0, sd: 0.0 }.validate().is_err());
    }

    #[test]
    fn hastings_correction_by_hand() {
        let g = |boundary| Proposal { kind: MoveKind::Grid, step: 0.1, move_prob: 0.15, boundary, block_prob: 0.0 };
        let b = Some((0.0, 1.0));
        let r = g(Boundary::Reflect);
        // From the border both moves land on 0.9; from 0.9 one move of two returns.
        assert!((r.log_hastings(&[1.0], &[0.9], 0.1, b) - 0.5f64.ln()).abs() < 1e-12);
        assert!((r.log_hastings(&[0.9], &[1.0], 0.1, b) - 2.0f64.ln()).abs() < 1e-12);
        assert_eq!(r.log_hastings(&[0.3], &[0.4], 0.1, b), 0.0);
        assert_eq!(r.log_hastings(&[0.3, 0.5], &[0.4, 0.5], 0.1, None), 0.0);
        // Clip on the lattice is symmetric; off it (0.95 -> 1.0 cannot be undone) the move is rejected.
        let c = g(Boundary::Clip);
        assert_eq!(c.log_hastings(&[1.0], &[0.9], 0.1, b), 0.0);
        assert_eq!(c.log_hastings(&[0.95], &[1.0], 0.1, b), f64::NEG_INFINITY);
        let gauss = Proposal { kind: MoveKind::Gaussian, ..r };
        assert_eq!(gauss.log_hastings(&[1.0], &[0.9], 0.1, b), 0.0);
    }

    #[test]
    fn clipped_gaussian_moves_are_refused() {
        let p = Proposal { boundary: Boundary::Clip, ..Default::default() };
        assert!(p.validate().unwrap_err().starts_with("proposal.boundary:"));
        assert!(Proposal { kind: MoveKind::Grid, ..p }.validate().is_ok());
        assert!(Proposal::default().validate().is_ok());
    }

    /// With a flat target every move is accepted, so the proposal's own chain must leave the uniform law
    /// invariant. Reflected Gaussian moves do (the histogram is flat and nothing sticks to the bounds); clipped
    /// ones put an atom on each bound, which is why they are refused.
    #[test]
    fn reflected_gaussian_moves_keep_the_uniform_law() {
        let mut rng = crate::seed::rng(3, 0);
        let b = Some((0.0, 1.0));
        let run = |boundary, rng: &mut rand_chacha::ChaCha8Rng| {
            let p = Proposal { kind: MoveKind::Gaussian, step: 0.3, move_prob: 0.5, boundary, block_prob: 0.0 };
            let (mut x, mut y) = (vec![0.5], vec![0.0]);
            let (mut bins, mut on_bound) = ([0usize; 10], 0usize);
            let n = 200_000;
            for _ in 0..n {
                p.propose(&x, p.step, b, rng, &mut y);
                x.copy_from_slice(&y);
                bins[((x[0] * 10.0) as usize).min(9)] += 1;
                on_bound += (x[0] == 0.0 || x[0] == 1.0) as usize;
            }
            (bins.map(|c| c as f64 / n as f64), on_bound as f64 / n as f64)
        };
        let (bins, on_bound) = run(Boundary::Reflect, &mut rng);
        // Bin frequencies have sd ~ 0.0007 x sqrt(autocorrelation time ~ 10): 0.01 is > 4 sd.
        assert!(bins.iter().all(|f| (f - 0.1).abs() < 0.01), "{bins:?}");
        assert_eq!(on_bound, 0.0);
        let (_, clipped_on_bound) = run(Boundary::Clip, &mut rng);
        assert!(clipped_on_bound > 0.05, "{clipped_on_bound}");
    }

    proptest! {
        #[test]
        fn proposals_stay_in_the_box(x in proptest::collection::vec(0.0f64..=1.0, 1..20), step in 0.01f64..3.0, seed in 0u64..1000) {
            let mut rng = crate::seed::rng(seed, 0);
            for boundary in [Boundary::Reflect, Boundary::Clip] {
                for kind in [MoveKind::Grid, MoveKind::Gaussian] {
                    let p = Proposal { kind, step, move_prob: 0.15, boundary, block_prob: 0.0 };
                    let mut out = vec![0.0; x.len()];
                    p.propose(&x, step, Some((0.0, 1.0)), &mut rng, &mut out);
                    prop_assert!(out.iter().all(|v| (0.0..=1.0).contains(v)));
                }
            }
        }
    }
}
