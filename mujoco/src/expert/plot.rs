//! The learning-curve figure (`curve.png`): episode returns binned by environment steps, drawn at the end of
//! `expert train` and redrawn from `curve.csv` by `expert plot`.

use std::path::Path;

use edirl_learn::CurvePoint;
use serde_json::Value;

/// The learning curve binned by environment steps (at most 100 bins of equal width): the mean return of the
/// training episodes that ended in each bin, with a band of ±1 standard deviation across them.
pub(super) fn plot_curve(path: &Path, title: &str, curve: &[CurvePoint]) -> Result<(), String> {
    let series = edirl_plot::Series { name: "episode return (band: ±1 sd)".into(), ..binned_curve(curve, 100) };
    edirl_plot::line_plot_png(path, title, "environment steps", "episode return", &[series]).map_err(|e| e.to_string())
}

pub(super) fn replot(run: &Path) -> Result<(), String> {
    let (rec_path, csv_path) = (run.join("train.json"), run.join("curve.csv"));
    let rec: Value = std::fs::read(&rec_path)
        .map_err(|e| format!("--run: {}: {e}", rec_path.display()))
        .and_then(|b| serde_json::from_slice(&b).map_err(|e| format!("--run: {}: {e}", rec_path.display())))?;
    let text = std::fs::read_to_string(&csv_path).map_err(|e| format!("--run: {}: {e}", csv_path.display()))?;
    let mut curve = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let bad = || {
            format!("--run: {}: line {}: expected env_steps,episode_return,episode_length", csv_path.display(), i + 1)
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 3 {
            return Err(bad());
        }
        curve.push(CurvePoint {
            env_steps: f[0].parse().map_err(|_| bad())?,
            episode_return: f[1].parse().map_err(|_| bad())?,
            episode_length: f[2].parse().map_err(|_| bad())?,
        });
    }
    let (task, design) = (rec["task"].as_str().unwrap_or("?"), rec["design"].as_str().unwrap_or("?"));
    plot_curve(&run.join("curve.png"), &format!("{task} PPO, {design}"), &curve)
}

/// `(bin centre, mean, sd)` of the episode returns per bin of env steps; empty bins are left out.
fn binned_curve(curve: &[CurvePoint], max_bins: usize) -> edirl_plot::Series {
    let end = curve.iter().map(|p| p.env_steps).max().unwrap_or(0).max(1);
    let bins = max_bins.clamp(1, curve.len().max(1)) as u64;
    let width = end.div_ceil(bins).max(1);
    let mut acc = vec![(0usize, 0.0f64, 0.0f64); bins as usize];
    for p in curve {
        let b = ((p.env_steps.saturating_sub(1)) / width).min(bins - 1) as usize;
        let (n, sum, sq) = &mut acc[b];
        (*n, *sum, *sq) = (*n + 1, *sum + p.episode_return, *sq + p.episode_return * p.episode_return);
    }
    let mut out = edirl_plot::Series { name: String::new(), x: vec![], mean: vec![], se: Some(vec![]) };
    for (b, &(n, sum, sq)) in acc.iter().enumerate().filter(|(_, a)| a.0 > 0) {
        let mean = sum / n as f64;
        out.x.push((b as f64 + 0.5) * width as f64);
        out.mean.push(mean);
        out.se.as_mut().expect("set above").push((sq / n as f64 - mean * mean).max(0.0).sqrt());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binned_curve_by_hand() {
        let p = |env_steps, r| CurvePoint { env_steps, episode_return: r, episode_length: 1 };
        // Width 50: bin 0 gets steps 1..=50, bin 1 51..=100.
        let s = binned_curve(&[p(10, 1.0), p(50, 3.0), p(100, 5.0)], 2);
        assert_eq!(s.x, vec![25.0, 75.0]);
        assert_eq!(s.mean, vec![2.0, 5.0]);
        assert_eq!(s.se, Some(vec![1.0, 0.0]));
        assert!(binned_curve(&[], 100).x.is_empty());
    }
}
