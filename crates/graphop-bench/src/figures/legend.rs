//! The legend column at the right of every figure: one row per drawn element (model,
//! reference, shaded range, marker kind), so that nothing in a figure is left unnamed and
//! the legend never covers data.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::labels::EM_PER_CHAR;
use super::marker::{Marker, draw_marker_at};
use super::palette::{GREY, Ink, ink};
use super::{LEGEND_FONT, Plot as _, font};
use crate::error::Result;

/// What a legend row shows beside its label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Glyph {
    /// A line (dashed for a reference) with the marker of a learned model.
    Series(Ink),
    /// A marker with a vertical interval (the summary's models).
    Interval(Ink),
    /// A horizontal bar (a reference level).
    Level(RGBColor, bool),
    /// A shaded band (a range of x).
    Band(RGBAColor),
    /// A hatched grey square ("not evaluated").
    Hatched,
    /// A filled dot.
    Dot(RGBColor),
    /// An open dot.
    Ring(RGBColor),
    /// An unfilled rectangle.
    Frame(RGBColor),
}

/// One legend row.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Entry {
    /// The label.
    pub label: String,
    /// What it names.
    pub glyph: Glyph,
}

impl Entry {
    /// A row for a model or reference name with its fixed ink.
    pub(crate) fn model(name: &str) -> Entry {
        Entry {
            label: name.to_string(),
            glyph: Glyph::Series(ink(name)),
        }
    }

    /// A row with `glyph`.
    pub(crate) fn new(label: impl Into<String>, glyph: Glyph) -> Entry {
        Entry {
            label: label.into(),
            glyph,
        }
    }
}

/// Left margin, glyph width and gap before the label, in pixels.
const PAD: i32 = 8;
const GLYPH: i32 = 26;
/// Height of one row.
const ROW: i32 = 22;

/// The width of the legend column for `entries` (0 without entries).
pub(crate) fn width(entries: &[Entry]) -> u32 {
    let chars = entries
        .iter()
        .map(|e| e.label.chars().count())
        .max()
        .unwrap_or(0);
    if chars == 0 {
        return 0;
    }
    #[allow(clippy::cast_precision_loss, clippy::cast_possible_truncation)]
    #[allow(clippy::cast_sign_loss)] // a few hundred pixels
    let text = (EM_PER_CHAR * f64::from(LEGEND_FONT) / 1.24 * chars as f64).ceil() as u32;
    3 * PAD.unsigned_abs() + GLYPH.unsigned_abs() + text
}

/// Draws `entries` top-down from `top` pixels into `area`.
pub(crate) fn draw(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    top: i32,
    entries: &[Entry],
) -> Result<()> {
    for (i, e) in entries.iter().enumerate() {
        #[allow(clippy::cast_possible_truncation, clippy::cast_possible_wrap)] // few rows
        let y = top + ROW * i as i32 + ROW / 2;
        glyph(area, (PAD, y), e.glyph)?;
        area.draw(&Text::new(
            e.label.clone(),
            (2 * PAD + GLYPH, y),
            font(LEGEND_FONT).pos(Pos::new(HPos::Left, VPos::Center)),
        ))
        .plot()?;
    }
    Ok(())
}

fn line(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    (x, y): (i32, i32),
    color: RGBColor,
    dashed: bool,
) -> Result<()> {
    let style = color.stroke_width(2);
    if dashed {
        area.draw(&DashedPathElement::new(
            vec![(x, y), (x + GLYPH, y)],
            5,
            3,
            style,
        ))
        .plot()
    } else {
        area.draw(&PathElement::new(vec![(x, y), (x + GLYPH, y)], style))
            .plot()
    }
}

fn glyph(area: &DrawingArea<SVGBackend<'_>, Shift>, (x, y): (i32, i32), g: Glyph) -> Result<()> {
    let mid = (x + GLYPH / 2, y);
    let square = [(x + 4, y - 7), (x + GLYPH - 4, y + 7)];
    match g {
        Glyph::Series(i) => {
            line(area, (x, y), i.color, i.dashed)?;
            if !i.dashed {
                draw_marker_at(area, mid, i.marker, 3, i.color.filled())?;
            }
        }
        Glyph::Interval(i) => {
            let style = i.color.filled().stroke_width(2);
            area.draw(&ErrorBar::new_vertical(mid.0, y - 8, y, y + 8, style, 8))
                .plot()?;
            if i.marker != Marker::Circle {
                draw_marker_at(area, mid, i.marker, 4, style)?;
            }
        }
        Glyph::Level(c, dashed) => line(area, (x, y), c, dashed)?,
        Glyph::Band(c) => area.draw(&Rectangle::new(square, c.filled())).plot()?,
        Glyph::Hatched => {
            area.draw(&Rectangle::new(square, RGBColor(224, 224, 224).filled()))
                .plot()?;
            let (x0, x1, xm) = (x + 4, x + GLYPH - 4, x + GLYPH / 2);
            for l in [
                [(x0, y + 7), (x1, y - 7)],
                [(x0, y), (xm, y - 7)],
                [(xm, y + 7), (x1, y)],
            ] {
                area.draw(&PathElement::new(l.to_vec(), GREY.stroke_width(1)))
                    .plot()?;
            }
        }
        Glyph::Dot(c) => area.draw(&Circle::new(mid, 4, c.filled())).plot()?,
        Glyph::Ring(c) => area.draw(&Circle::new(mid, 4, c.stroke_width(1))).plot()?,
        Glyph::Frame(c) => area
            .draw(&Rectangle::new(square, c.stroke_width(2)))
            .plot()?,
    }
    Ok(())
}
