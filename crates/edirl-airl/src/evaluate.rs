//! Scoring a learned reward the paper's way (§6.2, App. D): a **fresh** policy optimised on the learned reward in
//! a design, then its **true** return; the normalised score `100 (R − R_random) / (R_expert − R_random)`. Judging
//! a reward by its own values is no evidence (imitation #435); only the true return of a policy trained on it is.

use edirl_learn::{trajectory, Env, GaussianPolicy, PpoConfig, RewardFn, Trainer};
use serde::{Deserialize, Serialize};

/// The true return of a policy trained on a learned reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Mean true return of the last (at most) 100 training episodes of the stochastic policy (the authors' rule).
    pub train_return: f64,
    /// Mean true return of `episodes` deterministic (mean-action) rollouts of the final policy.
    pub rollout_return: f64,
    pub env_steps: u64,
}

/// Trains a fresh PPO (`cfg`, `seed`) on copies from `make` with rewards from `reward`, then rolls out the mean
/// action for `episodes` episodes (reset seeds `seed + i`).
pub fn evaluate_reward<E: Env>(
    make: impl Fn(usize) -> E,
    cfg: &PpoConfig,
    reward: &mut dyn RewardFn,
    seed: u64,
    episodes: usize,
) -> Result<(Evaluation, GaussianPolicy), String> {
    let mut t = Trainer::new(&make, cfg, seed, None).map_err(|e| e.to_string())?;
    while !t.is_done() {
        edirl_core::interrupt::check_str()?;
        t.update_with(&(), reward);
    }
    let curve = t.curve();
    let tail = &curve[curve.len().saturating_sub(100)..];
    let train_return =
        if tail.is_empty() { f64::NAN } else { tail.iter().map(|p| p.episode_return).sum::<f64>() / tail.len() as f64 };
    let policy = t.policy().clone();
    let mut env = make(0);
    let rets: Vec<f64> =
        trajectory::rollouts(&mut env, &policy, episodes, seed, "", "", None).iter().map(|t| t.ret).collect();
    let rollout_return = rets.iter().sum::<f64>() / rets.len().max(1) as f64;
    Ok((Evaluation { train_return, rollout_return, env_steps: t.env_steps() }, policy))
}

/// The paper's normalised score: 100 at the expert's level, 0 at the untrained policy's. Check the levels with
/// [`check_levels`] first: the score divides by their difference.
pub fn normalised_score(ret: f64, random: f64, expert: f64) -> f64 {
    100.0 * (ret - random) / (expert - random)
}

/// Whether a design's levels can normalise scores, given `typical`, the median of `expert - random` over the
/// task's designs. `Err` (naming the design) when the levels are not finite or equal to within 1e-9 of their
/// magnitude: every score would be infinite or NaN. `Ok(Some(warning))` when the expert is below the random level
/// (its scores are inverted: a better return scores lower), or when its range is below a tenth of the typical one
/// (its scores magnify return differences more than ten times as much as other designs' do).
pub fn check_levels(design: &str, random: f64, expert: f64, typical: f64) -> Result<Option<String>, String> {
    let gap = expert - random;
    let scale = random.abs().max(expert.abs()).max(1.0);
    if !gap.is_finite() || gap.abs() <= 1e-9 * scale {
        let why = if gap.is_finite() { " (the expert learned nothing beyond its first update)" } else { "" };
        return Err(format!(
            "design {design:?}: expert level {expert} and random level {random} are equal or not finite, so its \
             normalised scores are undefined{why}"
        ));
    }
    Ok(if gap < 0.0 {
        Some(format!(
            "design {design:?}: the expert level {expert:.3} is below the random level {random:.3}: its normalised \
             scores are inverted"
        ))
    } else if gap < 0.1 * typical {
        Some(format!(
            "design {design:?}: expert level {expert:.3}, random level {random:.3}: a range below a tenth of the \
             designs' median ({typical:.3}), so its normalised scores magnify return differences"
        ))
    } else {
        None
    })
}

/// A warning when a design's demonstrations fall short of what its expert learned: their mean true return
/// `demo_return` is below the middle of the expert's `random`..`expert` range. The level is the stochastic
/// training policy's, the demonstrations are its mean action's (the authors' protocol), and the two can part:
/// a 1M-step maze expert on demo design 5 trained to 1.98 while its mean action stuck at a wall (-0.03), so every
/// method fed that design learned from a failure.
pub fn check_demonstrations(design: &str, demo_return: f64, random: f64, expert: f64) -> Option<String> {
    let gap = expert - random;
    (gap > 0.0 && (demo_return.is_nan() || demo_return < random + 0.5 * gap)).then(|| {
        format!(
            "design {design:?}: the expert's demonstrations return {demo_return:.3} on average, against its training \
             level {expert:.3} (random {random:.3}): they do not show what the expert learned (train the experts \
             longer: expert_ppo.total_timesteps)"
        )
    })
}

/// The median of `expert - random` over `levels` (`(random, expert)` pairs; NaN if empty).
pub fn median_level_range(levels: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    let gaps: Vec<f64> = levels.into_iter().map(|(r, e)| e - r).collect();
    quantile(&gaps, 0.5)
}

/// The `q`-quantile (linear interpolation between order statistics, numpy's default) of `values`.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn score_and_quantiles_by_hand() {
        assert_eq!(normalised_score(2.0, 1.0, 3.0), 50.0);
        assert_eq!(normalised_score(0.0, 1.0, 3.0), -50.0);
    }

    #[test]
    fn demonstrations_below_the_middle_of_the_range_are_flagged() {
        // demo:5 of the 1M-step maze experts: level 1.977, random 0.664, demonstrations -0.03.
        let w = check_demonstrations("demo:5", -0.03, 0.664, 1.977).expect("flagged");
        assert!(w.starts_with("design \"demo:5\": the expert's demonstrations return -0.030"), "{w}");
        // test:3 of the same run: 1.21 against 0.263..1.596 (above the middle, 0.93): not flagged.
        assert_eq!(check_demonstrations("test:3", 1.21, 0.263, 1.596), None);
        assert_eq!(check_demonstrations("base", 2.98, 1.15, 2.74), None);
        assert!(check_demonstrations("x", 0.9, 0.0, 2.0).is_some());
        assert!(check_demonstrations("x", f64::NAN, 0.0, 2.0).is_some(), "NaN is not a pass");
        // Inverted or empty ranges are check_levels' business.
        assert_eq!(check_demonstrations("x", -5.0, 2.0, 1.0), None);
    }

    #[test]
    fn levels_that_cannot_normalise_are_refused_and_doubtful_ones_flagged() {
        assert_eq!(check_levels("base", 1.0, 3.0, 2.0), Ok(None));
        assert_eq!(check_levels("base", -50.0, 20.0, 2.0), Ok(None));
        for (r, e) in [(2.0, 2.0), (1e6, 1e6 + 1e-4), (f64::NAN, 1.0), (0.0, f64::INFINITY)] {
            let err = check_levels("demo:14", r, e, 2.0).unwrap_err();
            assert!(err.starts_with("design \"demo:14\": expert level"), "{err}");
        }
        let inverted = check_levels("demo:3", 5.0, 1.0, 2.0).unwrap().unwrap();
        assert!(inverted.contains("inverted"), "{inverted}");
        // The maze's demo 14 in one run: -0.258 / -0.205 against a median range of about 1.3.
        let narrow = check_levels("demo:14", -0.258, -0.205, 1.3).unwrap().unwrap();
        assert!(narrow.contains("below a tenth"), "{narrow}");
        assert_eq!(check_levels("demo:14", -0.258, -0.205, 0.5), Ok(None));
        assert_eq!(median_level_range([(0.0, 1.0), (0.0, 3.0), (1.0, 2.0)]), 1.0);
        let v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!((quantile(&v, 0.25) - 1.75).abs() < 1e-12);
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!(quantile(&[], 0.5).is_nan());
    }
}
