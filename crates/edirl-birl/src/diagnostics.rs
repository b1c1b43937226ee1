//! Convergence diagnostics for several chains of one scalar: split R-hat and effective sample size, following
//! Gelman et al., *Bayesian Data Analysis* (3rd ed., Section 11.4-11.5): chains are split in halves, and the ESS
//! sums multi-chain autocorrelations over Geyer's initial positive sequence. [`rank_rhat`] and [`bulk_ess`]
//! apply them to rank-normalised draws (Vehtari et al. 2021), as the sampler's summary reports them.

/// Split R-hat of `chains` (each a sequence of draws of one scalar). `1.0` for constant draws, `NaN` if fewer
/// than 4 draws per chain.
pub fn split_rhat(chains: &[&[f64]]) -> f64 {
    let halves = split(chains);
    if halves.is_empty() {
        return f64::NAN;
    }
    let n = halves[0].len() as f64;
    let (w, b) = within_between(&halves);
    if w == 0.0 {
        return if b == 0.0 { 1.0 } else { f64::INFINITY };
    }
    let var_plus = (n - 1.0) / n * w + b / n;
    (var_plus / w).sqrt()
}

/// Effective sample size of `chains` (split in halves first). Equals the total number of draws for constant
/// draws; `NaN` if fewer than 4 draws per chain.
pub fn ess(chains: &[&[f64]]) -> f64 {
    let halves = split(chains);
    if halves.is_empty() {
        return f64::NAN;
    }
    let m = halves.len();
    let n = halves[0].len();
    let total = (m * n) as f64;
    let (w, b) = within_between(&halves);
    if w == 0.0 {
        return total;
    }
    let nf = n as f64;
    let var_plus = (nf - 1.0) / nf * w + b / nf;
    // Autocovariances of every half-chain at all lags, by FFT (O(n log n); the direct sum is O(n^2) for slowly
    // mixing chains, whose autocorrelations stay positive for many lags).
    let acovs: Vec<Vec<f64>> = halves.iter().map(|c| autocovariance(c)).collect();
    // rho_t = 1 - (W - mean_j acov_j(t)) / var_plus.
    let rho = |t: usize| -> f64 {
        let acov: f64 = acovs.iter().map(|a| a[t]).sum::<f64>() / m as f64;
        1.0 - (w - acov) / var_plus
    };
    // Geyer: sum pairs (rho_{2k} + rho_{2k+1}) while positive, monotone.
    let mut sum = 0.0;
    let mut prev_pair = f64::INFINITY;
    let mut t = 0;
    while t + 1 < n {
        let pair = if t == 0 { 1.0 + rho(1) } else { rho(t) + rho(t + 1) };
        if pair <= 0.0 {
            break;
        }
        let pair = pair.min(prev_pair);
        sum += pair;
        prev_pair = pair;
        t += 2;
    }
    // tau = -1 + 2 * sum of pairs (the t = 0 pair contributes rho_0 = 1).
    let tau = (2.0 * sum - 1.0).max(1.0 / total.log10().max(1.0));
    total / tau
}

/// Rank-normalised split R-hat (Vehtari, Gelman, Simpson, Carpenter & Bürkner 2021, "Rank-normalization,
/// folding, and localization: an improved R-hat"): the larger of the split R-hat of the rank-normalised draws
/// (bulk) and of the rank-normalised distances from the median (tails). Their threshold for trusting a run is
/// 1.01. `NaN` if fewer than 4 draws per chain.
pub fn rank_rhat(chains: &[&[f64]]) -> f64 {
    let z = rank_normalise(chains);
    rank_rhat_of(chains, &z)
}

/// Bulk effective sample size (Vehtari et al. 2021): [`ess`] of the rank-normalised draws, which also exists
/// for heavy-tailed draws. They ask for at least 400 (100 per chain with four chains). `NaN` if fewer than 4
/// draws per chain.
pub fn bulk_ess(chains: &[&[f64]]) -> f64 {
    let z = rank_normalise(chains);
    let zr: Vec<&[f64]> = z.iter().map(|c| c.as_slice()).collect();
    ess(&zr)
}

/// [`rank_rhat`] and [`bulk_ess`] together, bitwise the same, ranking the draws once for both (the sampler
/// reports both for every coordinate after every run).
pub fn rank_rhat_and_bulk_ess(chains: &[&[f64]]) -> (f64, f64) {
    let z = rank_normalise(chains);
    let zr: Vec<&[f64]> = z.iter().map(|c| c.as_slice()).collect();
    (rank_rhat_of(chains, &z), ess(&zr))
}

/// [`rank_rhat`] given the rank-normalised draws `z` of `chains`.
fn rank_rhat_of(chains: &[&[f64]], z: &[Vec<f64>]) -> f64 {
    let zr: Vec<&[f64]> = z.iter().map(|c| c.as_slice()).collect();
    let mut all: Vec<f64> = chains.iter().flat_map(|c| c.iter().copied()).collect();
    all.sort_unstable_by(f64::total_cmp);
    let median = if all.is_empty() { 0.0 } else { 0.5 * (all[(all.len() - 1) / 2] + all[all.len() / 2]) };
    let folded: Vec<Vec<f64>> = chains.iter().map(|c| c.iter().map(|x| (x - median).abs()).collect()).collect();
    let fr: Vec<&[f64]> = folded.iter().map(|c| c.as_slice()).collect();
    let zf = rank_normalise(&fr);
    let zfr: Vec<&[f64]> = zf.iter().map(|c| c.as_slice()).collect();
    split_rhat(&zr).max(split_rhat(&zfr))
}

/// Replace every draw by `Phi^-1((rank - 3/8) / (N + 1/4))`, its normal score among all chains' `N` draws
/// (ties get their average rank).
fn rank_normalise(chains: &[&[f64]]) -> Vec<Vec<f64>> {
    let mut idx: Vec<(f64, usize, usize)> =
        chains.iter().enumerate().flat_map(|(c, x)| x.iter().enumerate().map(move |(i, &v)| (v, c, i))).collect();
    // Unstable is enough: tied draws share one score, so their order among themselves does not matter.
    idx.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let n = idx.len() as f64;
    let mut out: Vec<Vec<f64>> = chains.iter().map(|c| vec![0.0; c.len()]).collect();
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && idx[j + 1].0 == idx[i].0 {
            j += 1;
        }
        // Ranks are 1-based; tied draws share the mean of their ranks.
        let rank = 0.5 * ((i + 1) + (j + 1)) as f64;
        let z = normal_quantile((rank - 0.375) / (n + 0.25));
        for &(_, c, k) in &idx[i..=j] {
            out[c][k] = z;
        }
        i = j + 1;
    }
    out
}

/// The standard normal quantile function (Acklam's rational approximation, relative error below 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] =
        [7.784_695_709_041_462e-3, 3.224_671_290_700_398e-1, 2.445_134_137_142_996, 3.754_408_661_907_416];
    if !(p > 0.0 && p < 1.0) {
        return if p == 0.0 {
            f64::NEG_INFINITY
        } else if p == 1.0 {
            f64::INFINITY
        } else {
            f64::NAN
        };
    }
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// `acov[t] = (1/n) sum_{i < n - t} (x_i - mean)(x_{i+t} - mean)` for every lag, by zero-padded FFT.
fn autocovariance(x: &[f64]) -> Vec<f64> {
    use rustfft::num_complex::Complex;
    let n = x.len();
    let mu = mean(x);
    let len = (2 * n).next_power_of_two();
    let mut buf: Vec<Complex<f64>> = x.iter().map(|&v| Complex::new(v - mu, 0.0)).collect();
    buf.resize(len, Complex::new(0.0, 0.0));
    // Planning costs more than a transform of this size: plans are cached per thread (a plan depends only on
    // the length, so results do not depend on which thread ran first).
    thread_local! {
        static PLANNER: std::cell::RefCell<(rustfft::FftPlanner<f64>, Vec<Complex<f64>>)> =
            std::cell::RefCell::new((rustfft::FftPlanner::new(), Vec::new()));
    }
    PLANNER.with(|p| {
        let (planner, scratch) = &mut *p.borrow_mut();
        let (fwd, inv) = (planner.plan_fft_forward(len), planner.plan_fft_inverse(len));
        let need = fwd.get_inplace_scratch_len().max(inv.get_inplace_scratch_len());
        if scratch.len() < need {
            scratch.resize(need, Complex::new(0.0, 0.0));
        }
        fwd.process_with_scratch(&mut buf, &mut scratch[..need]);
        for z in buf.iter_mut() {
            *z = Complex::new(z.norm_sqr(), 0.0);
        }
        inv.process_with_scratch(&mut buf, &mut scratch[..need]);
    });
    buf[..n].iter().map(|z| z.re / len as f64 / n as f64).collect()
}

fn split<'a>(chains: &[&'a [f64]]) -> Vec<&'a [f64]> {
    let n = chains.iter().map(|c| c.len()).min().unwrap_or(0) / 2;
    if n < 2 {
        return Vec::new();
    }
    chains
        .iter()
        .flat_map(|c| {
            let c = &c[c.len() - 2 * n..];
            [&c[..n], &c[n..]]
        })
        .collect()
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Within-chain variance `W` and between-chain variance `B` (as `n * var(means)`).
fn within_between(chains: &[&[f64]]) -> (f64, f64) {
    let m = chains.len() as f64;
    let n = chains[0].len() as f64;
    let means: Vec<f64> = chains.iter().map(|c| mean(c)).collect();
    let grand = means.iter().sum::<f64>() / m;
    let w = chains
        .iter()
        .zip(&means)
        .map(|(c, &mu)| c.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (n - 1.0))
        .sum::<f64>()
        / m;
    let b = if m > 1.0 { n * means.iter().map(|mu| (mu - grand).powi(2)).sum::<f64>() / (m - 1.0) } else { 0.0 };
    (w, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn iid_draws_have_rhat_near_one_and_full_ess() {
        let mut rng = crate::seed::rng(7, 0);
        let chains: Vec<Vec<f64>> = (0..4).map(|_| (0..1000).map(|_| rng.random::<f64>()).collect()).collect();
        let refs: Vec<&[f64]> = chains.iter().map(|c| c.as_slice()).collect();
        let r = split_rhat(&refs);
        assert!((r - 1.0).abs() < 0.02, "rhat {r}");
        let e = ess(&refs);
        assert!(e > 3000.0 && e < 5500.0, "ess {e}");
    }

    #[test]
    fn disagreeing_chains_have_large_rhat() {
        let mut rng = crate::seed::rng(8, 0);
        let a: Vec<f64> = (0..500).map(|_| rng.random::<f64>()).collect();
        let b: Vec<f64> = (0..500).map(|_| 5.0 + rng.random::<f64>()).collect();
        assert!(split_rhat(&[&a, &b]) > 3.0);
    }

    #[test]
    fn autocorrelated_chain_has_small_ess() {
        // AR(1) with phi = 0.9: ESS/n ≈ (1 - phi) / (1 + phi) ≈ 0.053.
        let mut rng = crate::seed::rng(9, 0);
        let mut x = 0.0;
        let c: Vec<f64> = (0..20000)
            .map(|_| {
                x = 0.9 * x + rng.random::<f64>() - 0.5;
                x
            })
            .collect();
        let e = ess(&[&c]);
        assert!(e > 0.03 * 20000.0 && e < 0.08 * 20000.0, "ess {e}");
    }

    #[test]
    fn fft_autocovariance_matches_the_direct_sum() {
        let mut rng = crate::seed::rng(10, 0);
        let x: Vec<f64> = (0..37).map(|_| rng.random::<f64>()).collect();
        let mu = mean(&x);
        let fast = autocovariance(&x);
        for t in 0..x.len() {
            let direct: f64 = (0..x.len() - t).map(|i| (x[i] - mu) * (x[i + t] - mu)).sum::<f64>() / x.len() as f64;
            assert!((fast[t] - direct).abs() < 1e-12, "lag {t}: {} vs {direct}", fast[t]);
        }
    }

    #[test]
    fn joint_rank_diagnostics_equal_the_separate_ones_with_ties() {
        // Draws on a coarse grid, so many ties (shared average ranks), and chains that disagree.
        let mut rng = crate::seed::rng(12, 0);
        let chains: Vec<Vec<f64>> = (0..3)
            .map(|c| (0..300).map(|_| (rng.random::<f64>() * 8.0).floor() + if c == 2 { 1.0 } else { 0.0 }).collect())
            .collect();
        let refs: Vec<&[f64]> = chains.iter().map(|c| c.as_slice()).collect();
        let (r, e) = rank_rhat_and_bulk_ess(&refs);
        assert_eq!(r.to_bits(), rank_rhat(&refs).to_bits());
        assert_eq!(e.to_bits(), bulk_ess(&refs).to_bits());
        assert!(r > 1.01 && e.is_finite(), "r {r}, e {e}");
        // Ties share one score, whatever their order.
        let z = rank_normalise(&refs);
        for (c, x) in refs.iter().enumerate() {
            for (i, &v) in x.iter().enumerate() {
                let same = refs[0].iter().position(|&w| w == v).map(|k| z[0][k]);
                assert!(same.is_none_or(|s| s == z[c][i]), "tied draws must share a score");
            }
        }
    }

    #[test]
    fn normal_quantiles() {
        for (p, z) in
            [(0.5, 0.0), (0.975, 1.959_963_984_540_054), (0.01, -2.326_347_874_040_841), (1e-6, -4.753_424_308_822_899)]
        {
            assert!((normal_quantile(p) - z).abs() < 1e-8 * z.abs().max(1.0), "{p}: {}", normal_quantile(p));
            assert!((normal_quantile(1.0 - p) + z).abs() < 1e-8 * z.abs().max(1.0));
        }
    }

    #[test]
    fn rank_diagnostics_see_what_plain_ones_miss() {
        let mut rng = crate::seed::rng(11, 0);
        let iid: Vec<Vec<f64>> = (0..4).map(|_| (0..1000).map(|_| rng.random::<f64>()).collect()).collect();
        let refs: Vec<&[f64]> = iid.iter().map(|c| c.as_slice()).collect();
        assert!((rank_rhat(&refs) - 1.0).abs() < 0.01, "{}", rank_rhat(&refs));
        let e = bulk_ess(&refs);
        assert!(e > 3000.0 && e < 5500.0, "bulk ess {e}");
        // Same location, different spread: the plain split R-hat barely moves, the folded one does.
        let wide: Vec<Vec<f64>> = iid
            .iter()
            .enumerate()
            .map(|(c, x)| x.iter().map(|v| (v - 0.5) * if c == 0 { 4.0 } else { 1.0 }).collect())
            .collect();
        let wr: Vec<&[f64]> = wide.iter().map(|c| c.as_slice()).collect();
        assert!(split_rhat(&wr) < 1.02, "{}", split_rhat(&wr));
        assert!(rank_rhat(&wr) > 1.1, "{}", rank_rhat(&wr));
    }

    #[test]
    fn constant_and_short_chains() {
        assert_eq!(split_rhat(&[&[1.0; 10], &[1.0; 10]]), 1.0);
        assert_eq!(ess(&[&[1.0; 10]]), 10.0);
        assert!(split_rhat(&[&[1.0, 2.0]]).is_nan());
    }
}
