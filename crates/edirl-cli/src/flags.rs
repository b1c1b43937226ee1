//! Value parsers for numeric flags: every flag has a stated range (the limits of `edirl_design::limits`, shared
//! with the config files), and a value outside it is refused by clap with a one-line message that names the
//! flag and the range (exit code 2), before any work or allocation.

use edirl_design::limits::{MAX_ABS_REWARD, MAX_BETA, MIN_TOL};

/// A whole number in `lo..=hi`; anything else (including numbers past 2^64) is refused with the range.
fn whole(s: &str, lo: u64, hi: u64) -> Result<u64, String> {
    let t = s.trim();
    let t = t.strip_prefix('+').unwrap_or(t);
    if t.is_empty() || !t.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("not a whole number; must lie in {lo}..={hi}"));
    }
    match t.parse::<u64>() {
        Ok(v) if (lo..=hi).contains(&v) => Ok(v),
        _ => Err(format!("must lie in {lo}..={hi}")),
    }
}

/// An integer count in `1..=max`.
pub fn count(max: usize) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |s| whole(s, 1, max as u64).map(|v| v as usize)
}

/// An integer in `0..=max`.
pub fn count0(max: usize) -> impl Fn(&str) -> Result<usize, String> + Clone + Send + Sync + 'static {
    move |s| whole(s, 0, max as u64).map(|v| v as usize)
}

/// A `u64` count in `1..=max`.
pub fn count_u64(max: u64) -> impl Fn(&str) -> Result<u64, String> + Clone + Send + Sync + 'static {
    move |s| whole(s, 1, max)
}

fn number(s: &str) -> Result<f64, String> {
    s.trim().parse::<f64>().map_err(|_| format!("`{s}` is not a number"))
}

/// An inverse temperature in `(0, MAX_BETA]`.
pub fn beta(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v > 0.0 && v <= MAX_BETA {
        Ok(v)
    } else {
        Err(format!("must lie in (0, {MAX_BETA:e}]"))
    }
}

/// `LO:HI` with `0 < LO < HI <= MAX_BETA`: joint inference of the expert's inverse temperature with a uniform
/// prior on `[LO, HI]`, random-walk steps of `(HI - LO) / 20` on 20 % of the steps (the `edirl birl` defaults).
pub fn beta_range(s: &str) -> Result<edirl_birl::BetaInference, String> {
    let (a, b) = s.split_once(':').ok_or_else(|| format!("expected LO:HI, got `{s}`"))?;
    let (lo, hi) = (beta(a)?, beta(b)?);
    if lo >= hi {
        return Err(format!("need LO < HI, got {lo}:{hi}"));
    }
    Ok(edirl_birl::BetaInference { lo, hi, step: (hi - lo) / 20.0, move_prob: 0.2 })
}

/// A value-iteration tolerance in `[MIN_TOL, 1]`.
pub fn tol(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if (MIN_TOL..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("must lie in [{MIN_TOL:e}, 1]"))
    }
}

/// A probability in `[0, 1]`.
pub fn unit(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err("must lie in [0, 1]".into())
    }
}

/// A fraction in `[0, 1)` (a share that must leave something over, e.g. burn-in of a chain).
pub fn fraction(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if (0.0..1.0).contains(&v) {
        Ok(v)
    } else {
        Err("must lie in [0, 1)".into())
    }
}

/// A reward in `[-MAX_ABS_REWARD, MAX_ABS_REWARD]`.
pub fn reward(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v.abs() <= MAX_ABS_REWARD {
        Ok(v)
    } else {
        Err(format!("must lie in [-{MAX_ABS_REWARD:e}, {MAX_ABS_REWARD:e}]"))
    }
}

/// A finite number.
pub fn finite(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err("must be a finite number".into())
    }
}

/// A finite non-negative number.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err("must be finite and non-negative".into())
    }
}

/// A finite positive number.
pub fn positive(s: &str) -> Result<f64, String> {
    let v = number(s)?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err("must be finite and positive".into())
    }
}

/// clap's message for a parse error as one line (clap prints several: the error, a tip, the usage): the first
/// paragraph, its lines joined, without the `error: ` prefix.
pub fn one_line(rendered: &str) -> String {
    let first = rendered.trim_start().split("\n\n").next().unwrap_or("");
    let joined: Vec<&str> = first.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
    let line = joined.join(" ");
    line.strip_prefix("error: ").unwrap_or(&line).to_string()
}

/// The first place where two JSON values differ, as `(path, old, new)` ([`edirl_core::files::json_differences`]'s
/// order; long values shortened, a missing key "absent").
pub fn first_difference(old: &serde_json::Value, new: &serde_json::Value) -> Option<(String, String, String)> {
    fn short(v: Option<&serde_json::Value>) -> String {
        let s = v.map_or("absent".to_string(), |v| v.to_string());
        if s.chars().count() > 60 {
            s.chars().take(57).collect::<String>() + "..."
        } else {
            s
        }
    }
    let (path, old, new) = edirl_core::files::json_differences(old, new).into_iter().next()?;
    Some((path, short(old), short(new)))
}

/// `--resume`'s check: the folder's stamp (`stamp_path`, as written by a previous run) must equal `stamp` in
/// everything that affects results; otherwise an error naming the first differing setting.
pub fn check_resume_stamp(
    stamp_path: &std::path::Path,
    old: &serde_json::Value,
    new: &serde_json::Value,
) -> anyhow::Result<()> {
    if let Some((path, was, now)) = first_difference(old, new) {
        anyhow::bail!(
            "{}: --resume: the folder holds a run with {path} = {was}, this one has {now}; resume with the same \
             settings or use another --out",
            stamp_path.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn first_difference_names_the_path() {
        let a = json!({"layout": "x", "settings": {"rounds": 3, "lava_reward": -1.0}, "seed": 0});
        let mut b = a.clone();
        assert_eq!(first_difference(&a, &b), None);
        b["settings"]["lava_reward"] = json!(-10.0);
        assert_eq!(first_difference(&a, &b), Some(("settings.lava_reward".into(), "-1.0".into(), "-10.0".into())));
        let c = json!({"layout": "x", "settings": {"rounds": 3}, "seed": 0});
        assert_eq!(first_difference(&a, &c).unwrap().0, "settings.lava_reward");
        assert_eq!(first_difference(&a, &c).unwrap().2, "absent");
    }

    #[test]
    fn counts_state_their_range_whatever_the_input() {
        let c = count(1000);
        assert_eq!(c("7"), Ok(7));
        assert_eq!(c("1000"), Ok(1000));
        for bad in ["0", "1001", "18446744073709551616", "99999999999999999999999"] {
            assert_eq!(c(bad), Err("must lie in 1..=1000".into()), "{bad}");
        }
        for bad in ["-1", "1e3", "x", ""] {
            assert_eq!(c(bad), Err("not a whole number; must lie in 1..=1000".into()), "{bad}");
        }
        assert_eq!(count0(5)("0"), Ok(0));
    }

    #[test]
    fn clap_errors_become_one_line() {
        let e = "error: invalid value '0' for '--seeds <SEEDS>': 0 is not in 1..=1000000\n\nFor more information, \
                 try '--help'.\n";
        assert_eq!(one_line(e), "invalid value '0' for '--seeds <SEEDS>': 0 is not in 1..=1000000");
        let e = "error: the following required arguments were not provided:\n  --demos <DEMOS>\n\nUsage: x\n";
        assert_eq!(one_line(e), "the following required arguments were not provided: --demos <DEMOS>");
    }
}
