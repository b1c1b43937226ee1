//! Line plots with markers and mean ± se bands ([`line_plot_png`], e.g. loss over rounds, paper Figure 4), and
//! their axis ticks.

use crate::colour::SERIES_PALETTE;
use crate::error::PlotError;
use crate::grid::TITLE_SIZE;
use crate::output::{draw_err, input_err, write_png, FONT};
use plotters::prelude::*;
use std::path::Path;

/// One line of [`line_plot_png`]: points `(x[i], mean[i])` in the given order, with an optional band
/// `mean[i] ± se[i]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// x coordinates.
    pub x: Vec<f64>,
    /// y coordinates (same length as `x`).
    pub mean: Vec<f64>,
    /// Optional half-widths of the band (same length as `x`; the absolute value is used).
    pub se: Option<Vec<f64>>,
}

/// A padded axis range over the finite values of `it`; `(0, 1)` when there are none.
pub(crate) fn axis_range(it: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        it.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 0.0 && span.is_finite() { span * 0.06 } else { (lo.abs() * 0.1).max(0.5) };
    let (a, b) = (lo - pad, hi + pad);
    if a.is_finite() && b.is_finite() && b > a {
        (a, b)
    } else {
        (lo.max(-f64::MAX / 4.0) - 1.0, hi.min(f64::MAX / 4.0) + 1.0)
    }
}

/// Runs of consecutive indices where `ok(i)` holds.
pub(crate) fn runs(n: usize, ok: impl Fn(usize) -> bool) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = None;
    for i in 0..=n {
        match (i < n && ok(i), start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                out.push(s..i);
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// Series longer than this are drawn without point markers.
pub(crate) const MAX_MARKED_POINTS: usize = 60;

/// Axis tick text: integers without a trailing `.0`, large values as `250k` / `1.5M`, others with up to 3
/// significant decimals.
pub fn axis_tick_label(v: f64) -> String {
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    let a = v.abs();
    if a >= 1e6 {
        format!("{}M", trim(format!("{:.2}", v / 1e6)))
    } else if a >= 1e4 {
        format!("{}k", trim(format!("{:.1}", v / 1e3)))
    } else if v == v.round() {
        format!("{v:.0}")
    } else if a >= 1.0 {
        trim(format!("{v:.2}"))
    } else {
        trim(format!("{v:.3}"))
    }
}

/// Write a line plot of `series` to `path` (PNG, 800x500 px).
///
/// Each series is a line (with circle markers if it has at most 60 points) through its points in the given order, a translucent band
/// `mean ± |se|` when `se` is given, and a legend entry. Points with a non-finite x or mean break the line (and
/// the band, as do non-finite se). Axis ranges cover all finite points and band edges with a small margin; a
/// single point or a constant series gets a range around its value; no finite data gives `[0, 1]`.
/// Errors: `mean` or `se` lengths differing from `x`'s.
pub fn line_plot_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    for s in series {
        if s.mean.len() != s.x.len() || s.se.as_ref().is_some_and(|se| se.len() != s.x.len()) {
            return Err(input_err(
                path,
                format!(
                    "series {:?}: {} x values, {} means, {} se values",
                    s.name,
                    s.x.len(),
                    s.mean.len(),
                    s.se.as_ref().map_or("no".to_string(), |se| se.len().to_string())
                ),
            ));
        }
    }
    let xr = axis_range(series.iter().flat_map(|s| s.x.iter().copied()));
    let yr = axis_range(series.iter().flat_map(|s| {
        (0..s.x.len()).filter(|&i| s.x[i].is_finite()).flat_map(move |i| {
            let m = s.mean[i];
            let e = s.se.as_ref().map_or(0.0, |se| if se[i].is_finite() { se[i].abs() } else { 0.0 });
            [m - e, m + e]
        })
    }));
    write_png(path, (800, 500), |root| {
        let area = root.margin(6, 6, 6, 14);
        let mut chart = ChartBuilder::on(&area)
            .caption(title, (FONT, TITLE_SIZE))
            .margin(10)
            .x_label_area_size(48)
            .y_label_area_size(68)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .x_label_formatter(&|v| axis_tick_label(*v))
            .y_label_formatter(&|v| axis_tick_label(*v))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()
            .map_err(draw_err)?;
        for (k, s) in series.iter().enumerate() {
            let colour = SERIES_PALETTE[k % SERIES_PALETTE.len()];
            let ok = |i: usize| s.x[i].is_finite() && s.mean[i].is_finite();
            if let Some(se) = &s.se {
                for r in runs(s.x.len(), |i| ok(i) && se[i].is_finite()) {
                    if r.len() == 1 {
                        // A band needs two points; show a lone point's se as an error bar.
                        let (x, m, e) = (s.x[r.start], s.mean[r.start], se[r.start].abs());
                        let bar = PathElement::new(vec![(x, m - e), (x, m + e)], colour.mix(0.5).stroke_width(3));
                        chart.draw_series(std::iter::once(bar)).map_err(draw_err)?;
                        continue;
                    }
                    let upper = r.clone().map(|i| (s.x[i], s.mean[i] + se[i].abs()));
                    let lower = r.clone().rev().map(|i| (s.x[i], s.mean[i] - se[i].abs()));
                    let poly: Vec<(f64, f64)> = upper.chain(lower).collect();
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, colour.mix(0.2).filled())))
                        .map_err(draw_err)?;
                }
            }
            for r in runs(s.x.len(), ok) {
                let pts: Vec<(f64, f64)> = r.map(|i| (s.x[i], s.mean[i])).collect();
                chart.draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2))).map_err(draw_err)?;
                // Markers help on a few points and only clutter a dense curve.
                if s.x.len() <= MAX_MARKED_POINTS {
                    chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, colour.filled()))).map_err(draw_err)?;
                }
            }
            // A legend entry even for a series without finite points.
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(draw_err)?
                .label(s.name.clone())
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (20, 0)], colour.stroke_width(2))
                        + Circle::new((10, 0), 4, colour.filled())
                });
        }
        if !series.is_empty() {
            // Keep the legend off the curves' ends: bottom right when they end in the upper half (learning curves).
            let last = series.iter().filter_map(|s| s.mean.iter().rev().find(|m| m.is_finite()).copied());
            let (n, sum) = last.fold((0, 0.0), |(n, t), m| (n + 1, t + m));
            let high = n > 0 && sum / n as f64 > 0.5 * (yr.0 + yr.1);
            chart
                .configure_series_labels()
                .position(if high { SeriesLabelPosition::LowerRight } else { SeriesLabelPosition::UpperRight })
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()
                .map_err(draw_err)?;
        }
        Ok(())
    })
}
