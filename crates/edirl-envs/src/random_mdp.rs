//! The random-MDP experiment of the paper's appendix (Figures 4a and 4b), following the authors' code:
//!
//! * rewards `Beta(0.45, 0.6)` rounded to 0.1; every transition row `Dirichlet(1/(0.9 S), ..., 1/(0.9 S))`
//!   rounded to 5 decimals and repaired to sum to 1; start state 0; discount 0.9 ([`RandomMdp::generate`]);
//! * a perturbed row `Dirichlet((5/rho) p + 0.1)` whose L1 distance to the base row `p` lies in
//!   `[max(0.01, rho - 0.3), rho + 0.15]` ([`perturb_row`], [`RhoBand::Code`]). The paper's text instead says
//!   every row lies within `rho` of the base (`max_{s,a} |T_base(.|s,a) - T(.|s,a)|_1 <= rho`);
//!   [`RhoBand::Strict`] gives that ([`perturb_row_in`]);
//! * the demo set: per state the base block plus perturbed blocks, state-individual ([`RandomMdp::demo_set`]);
//! * the test set: the base plus fully perturbed transition functions ([`RandomMdp::test_set`]).
//!
//! The paper uses 50 states, 4 actions, 15 choices per state at `rho_demo = 0.5` and 500 test environments.
//! Unlike the reference code, `demo_set(n, ..)` really offers `n` choices per state (the code offers the base
//! plus only the first `n_demo - 1` of its `n_demo` perturbed blocks).
//!
//! Draw order, fixed so that a seed determines everything: rewards (one per state), then rows in order
//! `s * A + a`; the demo set perturbs state by state, choice by choice, action by action.

use edirl_envset::{StateChoice, StructuredSet};
use edirl_mdp::mdp::point_mass;
use edirl_mdp::{Mdp, Transitions};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Beta, Distribution, Gamma, Open01};
use serde::{Deserialize, Serialize};

/// Discount of the random-MDP experiment.
pub const GAMMA: f64 = 0.9;
/// Parameters `(alpha, beta)` of the reward distribution.
pub const REWARD_BETA: (f64, f64) = (0.45, 0.6);
/// Decimals kept in the base transition rows.
pub const ROW_DECIMALS: i32 = 5;
/// Draws [`perturb_row`] makes before settling for the draw closest to the L1 band.
pub const PERTURB_ATTEMPTS: usize = 1000;
/// Redraws of a degenerate Dirichlet sample before falling back on a one-hot row.
const DIRICHLET_REDRAWS: usize = 100;

/// A random MDP: dense transitions, a state-only reward on the 0.1 grid in `[0, 1]`, discount and start state.
#[derive(Debug, Clone, PartialEq)]
pub struct RandomMdp {
    /// Dense transition function; every row sums to 1 (within 1e-12) and is non-negative.
    pub transitions: Transitions,
    /// `reward[s]` in `{0.0, 0.1, ..., 1.0}`.
    pub reward: Vec<f64>,
    /// Discount, [`GAMMA`] = 0.9.
    pub gamma: f64,
    /// Start state, 0.
    pub start: usize,
}

impl RandomMdp {
    /// Draw a random MDP with `n_states` states and `n_actions` actions. Panics if either is zero.
    pub fn generate<R: Rng + ?Sized>(n_states: usize, n_actions: usize, rng: &mut R) -> Self {
        assert!(n_states > 0 && n_actions > 0, "a random MDP needs at least one state and one action");
        let beta = Beta::new(REWARD_BETA.0, REWARD_BETA.1).expect("valid Beta parameters");
        let reward: Vec<f64> = (0..n_states).map(|_| round_to(beta.sample(rng), 1).clamp(0.0, 1.0)).collect();
        let alpha = vec![1.0 / (0.9 * n_states as f64); n_states];
        let mut probs = Vec::with_capacity(n_states * n_actions * n_states);
        for _ in 0..n_states * n_actions {
            probs.extend(rounded_row(&dirichlet(&alpha, rng)));
        }
        let transitions = Transitions::dense(n_states, n_actions, probs).expect("rows are repaired distributions");
        RandomMdp { transitions, reward, gamma: GAMMA, start: 0 }
    }

    /// [`RandomMdp::generate`] with a `ChaCha8Rng` seeded from `seed`.
    pub fn from_seed(n_states: usize, n_actions: usize, seed: u64) -> Self {
        Self::generate(n_states, n_actions, &mut ChaCha8Rng::seed_from_u64(seed))
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.transitions.n_states()
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.transitions.n_actions()
    }

    /// As an [`Mdp`] with all initial mass on the start state.
    pub fn to_mdp(&self) -> Mdp {
        Mdp::new(self.transitions.clone(), self.reward.clone(), self.gamma, point_mass(self.n_states(), self.start))
            .expect("a generated MDP is valid")
    }

    /// The base row `T(. | s, a)` as a dense vector.
    pub fn row(&self, s: usize, a: usize) -> Vec<f64> {
        dense_row(&self.transitions, s, a)
    }

    /// The demo set: state `s` offers the base block plus `n_choices_per_state - 1` perturbed blocks (labelled
    /// `perturbed-1`, ...), every action row perturbed independently at `rho_demo` ([`perturb_row`]).
    /// The paper uses 15 choices per state at `rho_demo = 0.5`. Panics if `n_choices_per_state` is 0.
    pub fn demo_set<R: Rng + ?Sized>(&self, n_choices_per_state: usize, rho_demo: f64, rng: &mut R) -> StructuredSet {
        self.demo_set_in(n_choices_per_state, rho_demo, RhoBand::Code, rng)
    }

    /// [`RandomMdp::demo_set`] with the perturbation band `band`.
    pub fn demo_set_in<R: Rng + ?Sized>(
        &self,
        n_choices_per_state: usize,
        rho_demo: f64,
        band: RhoBand,
        rng: &mut R,
    ) -> StructuredSet {
        assert!(n_choices_per_state >= 1, "every state needs at least its base choice");
        let (ns, na) = (self.n_states(), self.n_actions());
        let alternatives = (0..ns)
            .map(|s| {
                (1..n_choices_per_state)
                    .map(|c| StateChoice {
                        label: Some(format!("perturbed-{c}")),
                        rows: (0..na)
                            .map(|a| sparse_entries(&perturb_row_in(&self.row(s, a), rho_demo, band, rng)))
                            .collect(),
                    })
                    .collect()
            })
            .collect();
        StructuredSet::from_base(&self.transitions, alternatives).expect("perturbed rows are distributions")
    }

    /// The test set: the base transition function first, then `n_test` transition functions whose every row is
    /// perturbed independently at `rho_test` (dense), `n_test + 1` in all.
    pub fn test_set<R: Rng + ?Sized>(&self, n_test: usize, rho_test: f64, rng: &mut R) -> Vec<Transitions> {
        let (ns, na) = (self.n_states(), self.n_actions());
        let mut out = Vec::with_capacity(n_test + 1);
        out.push(self.transitions.clone());
        for _ in 0..n_test {
            let mut probs = Vec::with_capacity(ns * na * ns);
            for s in 0..ns {
                for a in 0..na {
                    probs.extend(perturb_row(&self.row(s, a), rho_test, rng));
                }
            }
            out.push(Transitions::dense(ns, na, probs).expect("perturbed rows are distributions"));
        }
        out
    }
}

/// `sum_i |a_i - b_i|`.
pub fn l1_distance(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum()
}

/// A Dirichlet draw with parameters `alpha` (all positive and finite; panics otherwise).
///
/// Parameters like `1/(0.9 * 50) = 0.022` make plain Gamma draws underflow to 0 (then normalising gives NaN),
/// so each component is drawn in log space, `ln G(a) = ln G(a + 1) + ln(U) / a` (Marsaglia-Tsang's boost),
/// and normalised after subtracting the maximum: the largest component is never 0. A draw whose log
/// components are all non-finite is redrawn; if that keeps happening, a one-hot vector at a uniformly chosen
/// index is returned. The result never contains NaN and sums to 1 up to rounding.
pub fn dirichlet<R: Rng + ?Sized>(alpha: &[f64], rng: &mut R) -> Vec<f64> {
    let mut x = Vec::new();
    DirichletSampler::new(alpha).sample_into(rng, &mut x);
    x
}

/// [`dirichlet`] for repeated draws with the same parameters: the Gamma distributions are set up once and the
/// buffers reused, so [`perturb_row_in`]'s rejection loop (up to [`PERTURB_ATTEMPTS`] draws per row) does no
/// set-up or allocation per draw. Draws are bitwise those of [`dirichlet`] from the same generator state.
#[derive(Debug, Clone)]
struct DirichletSampler {
    alpha: Vec<f64>,
    gammas: Vec<Gamma<f64>>,
    logs: Vec<f64>,
}

impl DirichletSampler {
    fn new(alpha: &[f64]) -> Self {
        assert!(!alpha.is_empty(), "a Dirichlet needs at least one parameter");
        let gammas = alpha
            .iter()
            .map(|&a| {
                assert!(a > 0.0 && a.is_finite(), "Dirichlet parameter {a} must be positive and finite");
                Gamma::new(a + 1.0, 1.0).expect("shape a + 1 > 1")
            })
            .collect();
        DirichletSampler { alpha: alpha.to_vec(), gammas, logs: Vec::with_capacity(alpha.len()) }
    }

    /// One draw into `x` (cleared first).
    fn sample_into<R: Rng + ?Sized>(&mut self, rng: &mut R, x: &mut Vec<f64>) {
        x.clear();
        for _ in 0..DIRICHLET_REDRAWS {
            self.logs.clear();
            for (&a, g) in self.alpha.iter().zip(&self.gammas) {
                let u: f64 = Open01.sample(rng);
                let l = g.sample(rng).ln() + u.ln() / a;
                self.logs.push(if l.is_nan() { f64::NEG_INFINITY } else { l });
            }
            let m = self.logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !m.is_finite() {
                continue;
            }
            x.extend(self.logs.iter().map(|&l| (l - m).exp()));
            let sum: f64 = x.iter().sum();
            x.iter_mut().for_each(|v| *v /= sum);
            return;
        }
        x.resize(self.alpha.len(), 0.0);
        x[rng.random_range(0..self.alpha.len())] = 1.0;
    }
}

/// Which L1 distances from the base row a perturbation at `rho` may have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RhoBand {
    /// The authors' code: `[max(0.01, rho - 0.3), rho + 0.15]`, so rows may sit up to `rho + 0.15` from the
    /// base; after [`PERTURB_ATTEMPTS`] misses, the draw closest to the band.
    #[default]
    Code,
    /// The paper's text, "within rho": `[max(0.01, rho - 0.3), rho]`; after [`PERTURB_ATTEMPTS`] misses, the
    /// closest draw, moved towards the base row onto the band if it lies beyond `rho` (a mixture of two
    /// distributions, so still one). Every row is then at most `rho` from the base.
    Strict,
}

impl RhoBand {
    /// The band `[lo, hi]` of L1 distances at `rho`.
    pub fn bounds(self, rho: f64) -> (f64, f64) {
        let lo = (rho - 0.3).max(0.01);
        match self {
            RhoBand::Code => (lo, rho + 0.15),
            RhoBand::Strict => (lo.min(rho), rho),
        }
    }
}

/// [`perturb_row_in`] with the authors' band, [`RhoBand::Code`].
pub fn perturb_row<R: Rng + ?Sized>(p: &[f64], rho: f64, rng: &mut R) -> Vec<f64> {
    perturb_row_in(p, rho, RhoBand::Code, rng)
}

/// Perturb a distribution `p`: draws from `Dirichlet((5/rho) p + 0.1)` until one lies at L1 distance
/// `band.bounds(rho)` from `p`; after [`PERTURB_ATTEMPTS`] draws the one closest to that band is returned (for
/// [`RhoBand::Strict`], pulled back to distance `rho` if it lies beyond). `rho = 0` returns `p` unchanged.
/// Panics if `rho` is negative or not finite.
///
/// The rejection loop does not draw the zero entries of `p` one by one. They all share the parameter 0.1, and
/// their L1 contribution is just their total mass. So each attempt draws one Gamma variable per non-zero entry
/// and one, of shape `0.1 k0`, for the `k0` zero entries together. Only the accepted draw splits that mass
/// among them, by an independent `Dirichlet(0.1, ..., 0.1)`. This is exact: Gamma variables summed are a Gamma
/// of the summed shape, independent of their proportions, and acceptance depends only on the sum. Base rows of
/// the experiment have ~12 non-zero entries out of 50, so an attempt costs ~13 draws instead of 50 (and no
/// logarithms: every shape is at least 0.1, where plain Gamma draws cannot underflow).
pub fn perturb_row_in<R: Rng + ?Sized>(p: &[f64], rho: f64, band: RhoBand, rng: &mut R) -> Vec<f64> {
    RowPerturbation::new(p, rho, band).draw(rng)
}

/// [`perturb_row_in`] prepared once for one base row `p`, size `rho` and band: the Gamma samplers and the
/// band are set up in [`RowPerturbation::new`], so that the many independent perturbations of the same row (one
/// per environment of a test set) do not rebuild them. Each [`RowPerturbation::draw`] consumes the random
/// stream exactly as [`perturb_row_in`] does and returns bitwise the same row.
#[derive(Debug, Clone)]
pub struct RowPerturbation {
    p: Vec<f64>,
    rho: f64,
    band: RhoBand,
    lo: f64,
    hi: f64,
    sampler: RowSampler,
}

#[derive(Debug, Clone)]
enum RowSampler {
    /// `rho = 0`: the row itself.
    Unchanged,
    Aggregated(AggregatedDirichlet),
    Plain(DirichletSampler),
}

impl RowPerturbation {
    /// Panics if `rho` is negative or not finite (as [`perturb_row_in`]).
    pub fn new(p: &[f64], rho: f64, band: RhoBand) -> Self {
        assert!(rho >= 0.0 && rho.is_finite(), "perturbation size rho = {rho} must be finite and non-negative");
        let (lo, hi) = band.bounds(rho);
        let sampler = if rho == 0.0 {
            RowSampler::Unchanged
        } else {
            let alpha: Vec<f64> = p.iter().map(|&x| (5.0 / rho) * x.max(0.0) + 0.1).collect();
            match AggregatedDirichlet::new(p, &alpha) {
                Some(agg) => RowSampler::Aggregated(agg),
                None => RowSampler::Plain(DirichletSampler::new(&alpha)),
            }
        };
        RowPerturbation { p: p.to_vec(), rho, band, lo, hi, sampler }
    }

    /// One perturbed row (see [`perturb_row_in`]).
    pub fn draw<R: Rng + ?Sized>(&mut self, rng: &mut R) -> Vec<f64> {
        let (p, lo, hi) = (&self.p, self.lo, self.hi);
        let q = match &mut self.sampler {
            RowSampler::Unchanged => return p.clone(),
            RowSampler::Aggregated(agg) => agg.draw_in_band(p, lo, hi, rng),
            RowSampler::Plain(sampler) => plain_draw_in_band(p, sampler, lo, hi, rng),
        };
        let d = l1_distance(&q, p);
        if self.band == RhoBand::Strict && d > self.rho {
            // p + (rho / d) (q - p): a convex combination of two distributions at L1 distance rho from p.
            let w = self.rho / d;
            return p.iter().zip(&q).map(|(&a, &b)| ((1.0 - w) * a + w * b).max(0.0)).collect();
        }
        q
    }
}

/// Distance of `d` to the band `[lo, hi]`, 0 inside it.
fn band_gap(d: f64, lo: f64, hi: f64) -> f64 {
    (lo - d).max(d - hi).max(0.0)
}

/// The rejection loop on whole Dirichlet draws (the reference's algorithm), for parameters below
/// [`AggregatedDirichlet::MIN_SHAPE`]: the first draw in the band, else the closest of [`PERTURB_ATTEMPTS`].
fn plain_draw_in_band<R: Rng + ?Sized>(
    p: &[f64],
    sampler: &mut DirichletSampler,
    lo: f64,
    hi: f64,
    rng: &mut R,
) -> Vec<f64> {
    let mut q = Vec::with_capacity(p.len());
    let mut best: Option<(f64, Vec<f64>)> = None;
    for _ in 0..PERTURB_ATTEMPTS {
        sampler.sample_into(rng, &mut q);
        let gap = band_gap(l1_distance(&q, p), lo, hi);
        if gap == 0.0 {
            return q;
        }
        if best.as_ref().is_none_or(|(g, _)| gap < *g) {
            best = Some((gap, q.clone()));
        }
    }
    best.expect("at least one draw").1
}

/// `Dirichlet(alpha)` for a row `p` whose zero entries (parameter 0.1 each) are drawn as one aggregate during
/// rejection (see [`perturb_row_in`]).
#[derive(Debug, Clone)]
struct AggregatedDirichlet {
    /// Indices of the non-zero entries of `p`.
    nonzero: Vec<usize>,
    /// Indices of the zero entries.
    zero: Vec<usize>,
    /// One Gamma per non-zero entry, then (if there are zero entries) one of shape `0.1 k0`.
    gammas: Vec<Gamma<f64>>,
    /// The zero entries' own parameter (0.1), for the final split.
    zero_gamma: Option<Gamma<f64>>,
}

impl AggregatedDirichlet {
    /// Smallest parameter drawn by plain Gamma sampling: `Gamma(a + 1) U^(1/a)` keeps far from underflow for
    /// `1/a <= 10` (`U >= 2^-53`, so `U^10 >= 2^-530`). The experiment's parameters are all at least 0.1.
    const MIN_SHAPE: f64 = 0.1;

    /// `None` if some parameter is below [`Self::MIN_SHAPE`] or the zero entries' parameters differ.
    fn new(p: &[f64], alpha: &[f64]) -> Option<Self> {
        if alpha.iter().any(|&a| !(a >= Self::MIN_SHAPE && a.is_finite())) {
            return None;
        }
        let (zero, nonzero): (Vec<usize>, Vec<usize>) = (0..p.len()).partition(|&i| p[i] <= 0.0);
        let a0 = zero.first().map(|&i| alpha[i]);
        if zero.iter().any(|&i| Some(alpha[i]) != a0) {
            return None;
        }
        let mut gammas: Vec<Gamma<f64>> =
            nonzero.iter().map(|&i| Gamma::new(alpha[i], 1.0).expect("shape >= 0.1")).collect();
        if let Some(a0) = a0 {
            gammas.push(Gamma::new(a0 * zero.len() as f64, 1.0).expect("shape >= 0.1"));
        }
        let zero_gamma = a0.map(|a0| Gamma::new(a0, 1.0).expect("shape >= 0.1"));
        Some(AggregatedDirichlet { nonzero, zero, gammas, zero_gamma })
    }

    /// The first draw whose L1 distance to `p` lies in `[lo, hi]`, else the closest of [`PERTURB_ATTEMPTS`].
    fn draw_in_band<R: Rng + ?Sized>(&mut self, p: &[f64], lo: f64, hi: f64, rng: &mut R) -> Vec<f64> {
        let mut x = vec![0.0; self.gammas.len()];
        let mut best: Option<(f64, Vec<f64>)> = None;
        for _ in 0..PERTURB_ATTEMPTS {
            for (v, g) in x.iter_mut().zip(&self.gammas) {
                *v = g.sample(rng);
            }
            let total: f64 = x.iter().sum();
            if !(total > 0.0 && total.is_finite()) {
                continue;
            }
            x.iter_mut().for_each(|v| *v /= total);
            let mut d: f64 = self.nonzero.iter().zip(&x).map(|(&i, &v)| (v - p[i]).abs()).sum();
            if !self.zero.is_empty() {
                d += x[self.nonzero.len()];
            }
            let gap = band_gap(d, lo, hi);
            if gap == 0.0 {
                return self.expand(&x, p.len(), rng);
            }
            if best.as_ref().is_none_or(|(g, _)| gap < *g) {
                best = Some((gap, x.clone()));
            }
        }
        match best {
            Some((_, x)) => self.expand(&x, p.len(), rng),
            // Every total degenerate (not reachable with shapes >= 0.1): the base row itself.
            None => p.to_vec(),
        }
    }

    /// The full row from the aggregated draw `x`: the zero entries' mass split by `Dirichlet(0.1, ..., 0.1)`.
    fn expand<R: Rng + ?Sized>(&self, x: &[f64], n: usize, rng: &mut R) -> Vec<f64> {
        let mut q = vec![0.0; n];
        for (&i, &v) in self.nonzero.iter().zip(x) {
            q[i] = v;
        }
        if let Some(g) = &self.zero_gamma {
            let mass = x[self.nonzero.len()];
            let mut sum = 0.0;
            for &i in &self.zero {
                q[i] = g.sample(rng);
                sum += q[i];
            }
            if sum > 0.0 && sum.is_finite() {
                for &i in &self.zero {
                    q[i] *= mass / sum;
                }
            } else {
                // Not reachable with shape 0.1 (see MIN_SHAPE); an even split keeps the row a distribution.
                for &i in &self.zero {
                    q[i] = mass / self.zero.len() as f64;
                }
            }
        }
        q
    }
}

/// Round to `decimals` decimals.
fn round_to(x: f64, decimals: i32) -> f64 {
    let f = 10f64.powi(decimals);
    (x * f).round() / f
}

/// Round a distribution to [`ROW_DECIMALS`] decimals and put the rounding residual on the largest entry, so
/// that it sums to 1; falls back on a one-hot row at the largest entry should the repair go negative (it
/// cannot for fewer than 10^5 / 2 states, the residual being at most `S * 0.5e-5` and the largest entry at
/// least `1/S`).
fn rounded_row(p: &[f64]) -> Vec<f64> {
    let mut q: Vec<f64> = p.iter().map(|&x| round_to(x, ROW_DECIMALS)).collect();
    let imax = argmax(&q);
    let residual = 1.0 - q.iter().sum::<f64>();
    q[imax] += residual;
    if q.iter().any(|&x| x.is_nan() || x < 0.0) {
        let mut one_hot = vec![0.0; p.len()];
        one_hot[argmax(p)] = 1.0;
        return one_hot;
    }
    q
}

/// Index of the first largest entry.
fn argmax(x: &[f64]) -> usize {
    let mut best = 0;
    for (i, &v) in x.iter().enumerate() {
        if v > x[best] {
            best = i;
        }
    }
    best
}

fn dense_row(t: &Transitions, s: usize, a: usize) -> Vec<f64> {
    let mut row = vec![0.0; t.n_states()];
    for (j, p) in t.row(s, a).iter() {
        row[j] = p;
    }
    row
}

fn sparse_entries(row: &[f64]) -> Vec<(usize, f64)> {
    row.iter().enumerate().filter(|(_, &p)| p != 0.0).map(|(j, &p)| (j, p)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    fn check_rows(t: &Transitions) {
        for s in 0..t.n_states() {
            for a in 0..t.n_actions() {
                let row = dense_row(t, s, a);
                assert!(row.iter().all(|&p| p >= 0.0 && p.is_finite()), "row ({s}, {a}): {row:?}");
                let sum: f64 = row.iter().sum();
                assert!((sum - 1.0).abs() < 1e-9, "row ({s}, {a}) sums to {sum}");
            }
        }
    }

    #[test]
    fn generated_mdp_has_the_reference_shape() {
        let m = RandomMdp::generate(50, 4, &mut rng(1));
        assert_eq!((m.n_states(), m.n_actions(), m.gamma, m.start), (50, 4, 0.9, 0));
        assert!(!m.transitions.is_sparse());
        check_rows(&m.transitions);
        for &r in &m.reward {
            assert!((0.0..=1.0).contains(&r));
            assert!((r * 10.0 - (r * 10.0).round()).abs() < 1e-12, "{r} is not on the 0.1 grid");
        }
        // Beta(0.45, 0.6) has mean 0.43 and is U-shaped: over 50 states both ends of the grid show up.
        let mean = m.reward.iter().sum::<f64>() / 50.0;
        assert!((0.25..0.6).contains(&mean), "mean reward {mean}");
        // All but the largest entry of a base row sit on the 1e-5 grid.
        for s in 0..50 {
            let row = m.row(s, 0);
            let imax = argmax(&row);
            for (j, &p) in row.iter().enumerate() {
                if j != imax {
                    assert!((p * 1e5 - (p * 1e5).round()).abs() < 1e-6, "{p}");
                }
            }
        }
        // Tiny Dirichlet parameters make rows concentrated: most entries round to zero.
        let zeros = (0..50).flat_map(|s| m.row(s, 1)).filter(|&p| p == 0.0).count();
        assert!(zeros > 50 * 50 / 2, "{zeros} zero entries");
        m.to_mdp().validate().unwrap();
    }

    #[test]
    fn same_seed_same_mdp() {
        let a = RandomMdp::from_seed(20, 3, 42);
        assert_eq!(a, RandomMdp::generate(20, 3, &mut rng(42)));
        assert_ne!(a, RandomMdp::from_seed(20, 3, 43));
        let (d1, d2) = (a.demo_set(3, 0.5, &mut rng(5)), a.demo_set(3, 0.5, &mut rng(5)));
        assert_eq!(d1, d2);
        assert_eq!(a.test_set(2, 0.3, &mut rng(6)), a.test_set(2, 0.3, &mut rng(6)));
    }

    #[test]
    fn dirichlet_never_degenerates() {
        let mut r = rng(9);
        // Parameters far below the reference's 0.022: plain Gamma draws would all underflow.
        for alpha in [vec![1e-3; 50], vec![1e-6; 5], vec![0.02; 1], vec![500.0, 0.1, 0.1]] {
            for _ in 0..200 {
                let x = dirichlet(&alpha, &mut r);
                assert!(x.iter().all(|&v| v.is_finite() && v >= 0.0));
                assert!((x.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            }
        }
        // Mean of Dirichlet(1, 2, 7) is (0.1, 0.2, 0.7).
        let n = 4000;
        let mut mean = [0.0; 3];
        for _ in 0..n {
            for (m, v) in mean.iter_mut().zip(dirichlet(&[1.0, 2.0, 7.0], &mut r)) {
                *m += v / n as f64;
            }
        }
        for (m, e) in mean.iter().zip([0.1, 0.2, 0.7]) {
            assert!((m - e).abs() < 0.01, "{mean:?}");
        }
    }

    #[test]
    fn rounding_repair_by_hand() {
        let q = rounded_row(&[0.333334, 0.333333, 0.333333]);
        assert_eq!(q[1], 0.33333);
        assert_eq!(q[2], 0.33333);
        assert!((q[0] - 0.33334).abs() < 1e-15);
        assert!((q.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        let q = rounded_row(&[1e-9, 1.0 - 1e-9]);
        assert_eq!(q, vec![0.0, 1.0]);
    }

    #[test]
    fn perturbations_land_in_the_l1_band() {
        let m = RandomMdp::from_seed(50, 4, 3);
        let mut r = rng(11);
        for rho in [0.1, 0.5, 1.0] {
            let (lo, hi) = ((rho - 0.3f64).max(0.01), rho + 0.15);
            let mut inside = 0;
            let total = 100;
            for i in 0..total {
                let p = m.row(i % 50, i % 4);
                let q = perturb_row(&p, rho, &mut r);
                assert!(q.iter().all(|&v| v >= 0.0) && (q.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                let d = l1_distance(&p, &q);
                if (lo..=hi).contains(&d) {
                    inside += 1;
                }
            }
            assert!(inside >= 98, "rho {rho}: only {inside}/{total} in [{lo}, {hi}]");
        }
        let p = m.row(0, 0);
        assert_eq!(perturb_row(&p, 0.0, &mut r), p);
    }

    /// The aggregated sampler of `perturb_row_in` draws from the same distribution as the plain rejection loop
    /// over whole Dirichlet draws: per-entry means and second moments (which an even split of the zero entries'
    /// mass, or a wrong aggregate shape, would break), and the mean and spread of the L1 distance agree within
    /// five standard errors, for several rho and both bands.
    #[test]
    fn aggregated_perturbation_matches_plain_rejection() {
        let m = RandomMdp::from_seed(50, 4, 3);
        let p = m.row(0, 0);
        let zeros = p.iter().filter(|&&x| x == 0.0).count();
        assert!(zeros > 20, "the row under test needs zero entries, has {zeros}");
        let n = 6_000;
        for (rho, band) in [(0.5, RhoBand::Code), (0.1, RhoBand::Code), (1.0, RhoBand::Strict)] {
            let (lo, hi) = band.bounds(rho);
            let alpha: Vec<f64> = p.iter().map(|&x| (5.0 / rho) * x + 0.1).collect();
            let (mut r1, mut r2) = (rng(21), rng(22));
            // Moments: per entry E[q], E[q^2], then E[d], E[d^2] for the L1 distance d.
            let moments = |draw: &mut dyn FnMut() -> Vec<f64>| {
                let mut acc = vec![0.0; 2 * 50 + 2];
                let mut acc2 = vec![0.0; 2 * 50 + 2];
                for _ in 0..n {
                    let q = draw();
                    let d = l1_distance(&q, &p);
                    let feats: Vec<f64> = q.iter().copied().chain(q.iter().map(|v| v * v)).chain([d, d * d]).collect();
                    for ((a, a2), f) in acc.iter_mut().zip(acc2.iter_mut()).zip(feats) {
                        *a += f / n as f64;
                        *a2 += f * f / n as f64;
                    }
                }
                let var: Vec<f64> = acc.iter().zip(&acc2).map(|(m, m2)| (m2 - m * m).max(0.0) / n as f64).collect();
                (acc, var)
            };
            let (fast, fast_var) = moments(&mut || perturb_row_in(&p, rho, band, &mut r1));
            let mut sampler = DirichletSampler::new(&alpha);
            let (plain, plain_var) = moments(&mut || {
                // The strict band's pull-back only acts on fallbacks, which these rho do not reach.
                plain_draw_in_band(&p, &mut sampler, lo, hi, &mut r2)
            });
            for k in 0..fast.len() {
                let se = (fast_var[k] + plain_var[k]).sqrt();
                assert!(
                    (fast[k] - plain[k]).abs() <= 5.0 * se + 1e-12,
                    "rho {rho}, feature {k}: {} vs {} (se {se})",
                    fast[k],
                    plain[k]
                );
            }
        }
    }

    #[test]
    fn prepared_row_perturbations_draw_bitwise_what_perturb_row_in_draws() {
        // One prepared sampler reused over many draws (as the test sets do) against a fresh perturb_row_in per
        // draw from the same stream, for both bands, rho 0, and a row with a zero entry whose parameter falls
        // below the aggregated sampler's minimum shape at rho 80 (the plain loop).
        let base = dirichlet(&[0.3; 12], &mut rng(31));
        let mut sparse = base.clone();
        sparse[2] = 0.0;
        sparse[7] = 0.0;
        let total: f64 = sparse.iter().sum();
        sparse.iter_mut().for_each(|x| *x /= total);
        for p in [base, sparse] {
            for band in [RhoBand::Code, RhoBand::Strict] {
                for rho in [0.0, 0.1, 0.5, 1.5, 80.0] {
                    let mut prepared = RowPerturbation::new(&p, rho, band);
                    let (mut r1, mut r2) = (rng(32), rng(32));
                    for _ in 0..50 {
                        assert_eq!(prepared.draw(&mut r1), perturb_row_in(&p, rho, band, &mut r2), "rho {rho}");
                    }
                }
            }
        }
    }

    #[test]
    fn strict_band_stays_within_rho() {
        let m = RandomMdp::from_seed(50, 4, 3);
        let mut r = rng(12);
        let mut beyond_code = 0;
        for rho in [0.05, 0.2, 0.5, 1.0, 1.5] {
            let (lo, hi) = RhoBand::Strict.bounds(rho);
            assert_eq!(hi, rho);
            for i in 0..100 {
                let p = m.row(i % 50, i % 4);
                let q = perturb_row_in(&p, rho, RhoBand::Strict, &mut r);
                assert!(q.iter().all(|&v| v >= 0.0) && (q.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                let d = l1_distance(&p, &q);
                assert!(d <= rho + 1e-12, "rho {rho}: L1 {d}");
                assert!(d >= lo - 1e-12 || d == 0.0, "rho {rho}: L1 {d} below {lo}");
                let c = perturb_row(&p, rho, &mut r);
                beyond_code += usize::from(l1_distance(&p, &c) > rho);
            }
        }
        // The code's band does put rows beyond rho (what the strict mode is for).
        assert!(beyond_code > 50, "{beyond_code}");
        // The fallback: a band no Dirichlet draw reaches (rho so small that draws are far) is pulled back.
        let p = vec![0.5, 0.5];
        let q = perturb_row_in(&p, 1e-9, RhoBand::Strict, &mut r);
        assert!(l1_distance(&p, &q) <= 1e-9 + 1e-15);
        let d = m.demo_set_in(3, 0.5, RhoBand::Strict, &mut rng(2));
        for s in 0..50 {
            for a in 0..4 {
                let mut q = vec![0.0; 50];
                for &(j, x) in &d.choice(s, 2).rows[a] {
                    q[j] = x;
                }
                assert!(l1_distance(&q, &m.row(s, a)) <= 0.5 + 1e-12);
            }
        }
    }

    #[test]
    fn demo_and_test_sets() {
        let m = RandomMdp::from_seed(10, 3, 4);
        let demo = m.demo_set(15, 0.5, &mut rng(2));
        assert_eq!((demo.n_states(), demo.n_actions()), (10, 3));
        assert_eq!(demo.n_choices(), vec![15; 10]);
        assert_eq!(demo.compose(&demo.base()).unwrap(), m.transitions);
        assert_eq!(demo.choice(3, 0).label.as_deref(), Some("base"));
        assert_eq!(demo.choice(3, 14).label.as_deref(), Some("perturbed-14"));
        // Each action row of a perturbed block is its own draw, near the base row.
        let c = demo.choice(3, 7);
        for a in 0..3 {
            let mut q = vec![0.0; 10];
            for &(j, p) in &c.rows[a] {
                q[j] = p;
            }
            let d = l1_distance(&q, &m.row(3, a));
            assert!((0.2..=0.65).contains(&d), "L1 {d}");
        }
        assert_ne!(c.rows[0], c.rows[1]);
        let mixed = demo.compose(&[1, 2, 3, 4, 5, 6, 7, 8, 9, 14]).unwrap();
        check_rows(&mixed);
        assert_eq!(m.demo_set(1, 0.5, &mut rng(2)).n_choices(), vec![1; 10]);

        let test = m.test_set(4, 0.8, &mut rng(3));
        assert_eq!(test.len(), 5);
        assert_eq!(test[0], m.transitions);
        for t in &test[1..] {
            check_rows(t);
            for s in 0..10 {
                let d = l1_distance(&dense_row(t, s, 1), &m.row(s, 1));
                assert!(d > 0.0);
            }
        }
        assert_ne!(test[1], test[2]);
    }
}
