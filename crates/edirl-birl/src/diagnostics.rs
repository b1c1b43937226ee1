//! Convergence diagnostics for several chains of one scalar: split R-hat and effective sample size, following
//! Gelman et al., *Bayesian Data Analysis* (3rd ed., Section 11.4-11.5): chains are split in halves, and the ESS
//! sums multi-chain autocorrelations over Geyer's initial positive sequence.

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
    fn constant_and_short_chains() {
        assert_eq!(split_rhat(&[&[1.0; 10], &[1.0; 10]]), 1.0);
        assert_eq!(ess(&[&[1.0; 10]]), 10.0);
        assert!(split_rhat(&[&[1.0, 2.0]]).is_nan());
    }
}
