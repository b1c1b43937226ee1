//! Text placement: anchored labels, text widths and title strips.

use crate::grid::{PAD, TITLE_SIZE};
use crate::output::{draw_err, ensure_font, Area, Drawn, FONT};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Draw `s` with its horizontal anchor `h` at `x` and the middle of a digit/capital line at `y`.
///
/// `plotters`' `ab_glyph` path puts the baseline half a font size below the layout box's top, so `VPos::Center`
/// sits too high; anchor at the top and shift by the measured offset instead.
pub(crate) fn text(area: &Area, s: &str, (x, y): (i32, i32), size: f64, colour: RGBColor, h: HPos) -> Drawn {
    let style = TextStyle::from((FONT, size).into_font()).color(&colour).pos(Pos::new(h, VPos::Top));
    area.draw_text(s, &style, (x, y - (0.19 * size).round() as i32)).map_err(draw_err)
}

pub(crate) fn text_width(s: &str, size: f64) -> u32 {
    if !ensure_font() {
        return (s.chars().count() as f64 * size * 0.6) as u32;
    }
    (FONT, size).into_font().box_size(s).map(|(w, _)| w).unwrap_or((s.chars().count() as f64 * size * 0.6) as u32)
}

/// `width`, widened if needed so that `title` fits.
pub(crate) fn title_fit(width: u32, title: Option<&str>) -> u32 {
    title.map_or(width, |t| width.max(text_width(t, TITLE_SIZE) + 2 * PAD))
}

/// Split off a title strip of `height` pixels at the top and draw `title` centred in it.
pub(crate) fn titled<'a>(area: &Area<'a>, title: Option<&str>, height: u32, size: f64) -> Result<Area<'a>, String> {
    match title {
        Some(t) if !t.is_empty() => {
            let (top, rest) = area.split_vertically(height);
            let (w, h) = top.dim_in_pixel();
            text(&top, t, (w as i32 / 2, h as i32 / 2), size, BLACK, HPos::Center)?;
            Ok(rest)
        }
        _ => Ok(area.clone()),
    }
}
