//! The operator-swap figure: how a model's predicted change between two morphologies
//! agrees with the simulator's.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::axis::{self, Axis};
use super::legend::{Entry, Glyph};
use super::palette::{Ink, series};
use super::{
    Area, Plot as _, canvas, chart, label_chars, lin_coord, log_coord, mesh, polyline, save, tick,
};
use crate::error::Result;

/// One quantity's operator-swap curve: `(multiplier, cosine, magnitude ratio)` points.
#[derive(Debug, Clone, PartialEq)]
pub struct SwapCurve {
    /// The quantity changed.
    pub quantity: String,
    /// Points in increasing multiplier.
    pub points: Vec<(f64, f64, f64)>,
}

/// Writes the operator-swap figure to `path` atomically with its PNG: one row per model,
/// the cosine between the model's and the simulator's change (left) and the magnitude
/// ratio (right, log, 1 marked) against the multiplier, one colour per quantity.
pub fn operator_swap(path: &Path, title: &str, models: &[(String, Vec<SwapCurve>)]) -> Result<()> {
    let rows = models.len().max(1);
    let x = axis::linear_axis(
        models
            .iter()
            .flat_map(|(_, c)| c.iter().flat_map(|q| q.points.iter().map(|p| p.0))),
    );
    let ratio = axis::log_axis(
        models
            .iter()
            .flat_map(|(_, c)| c.iter().flat_map(|q| q.points.iter().map(|p| p.2)))
            .chain([1.0]),
    );
    let mut quantities: Vec<&str> = Vec::new();
    for q in models.iter().flat_map(|(_, c)| c) {
        if !quantities.contains(&q.quantity.as_str()) {
            quantities.push(&q.quantity);
        }
    }
    let entries: Vec<Entry> = quantities
        .iter()
        .enumerate()
        .map(|(i, q)| Entry::new(*q, Glyph::Series(Ink::line(series(i)))))
        .collect();
    let colour = |q: &str| series(quantities.iter().position(|n| *n == q).unwrap_or(0));
    #[allow(clippy::cast_possible_truncation)] // a handful of models
    let height = super::TITLE_BAND + 320 * rows as u32;
    save(path, (1000, height), |root| {
        let area = canvas(&root, title, &entries)?;
        let areas = area.split_evenly((rows, 2));
        for (m, (name, curves)) in models.iter().enumerate() {
            let cosine = axis::linear_ticks(-1.05, 1.05);
            let panels = [
                (&areas[2 * m], format!("{name}: cosine"), &cosine, false),
                (
                    &areas[2 * m + 1],
                    format!("{name}: norm ratio"),
                    &ratio,
                    true,
                ),
            ];
            for (area, caption, y, log) in panels {
                let lines: Vec<Line> = curves
                    .iter()
                    .map(|q| {
                        let pts = q.points.iter();
                        let pts = if log {
                            pts.map(|p| (p.0, p.2.max(y.lo))).collect()
                        } else {
                            pts.map(|p| (p.0, p.1)).collect()
                        };
                        (q.quantity.clone(), pts)
                    })
                    .collect();
                panel(area, &caption, &x, y, log, &lines, &colour)?;
            }
        }
        Ok(())
    })
}

/// A quantity and its points in one panel.
type Line = (String, Vec<(f64, f64)>);

/// One panel: a line with dots per quantity, and the agreement level (1) dashed.
fn panel(
    area: &Area<'_>,
    caption: &str,
    x: &Axis,
    y: &Axis,
    log: bool,
    lines: &[Line],
    colour: &dyn Fn(&str) -> RGBColor,
) -> Result<()> {
    let coord = if log { log_coord(y) } else { lin_coord(y) };
    let mut ch = chart(area, Some(caption), label_chars(y), (lin_coord(x), coord))?;
    mesh(&mut ch, ("multiplier", ""), &tick)?;
    ch.draw_series(std::iter::once(DashedPathElement::new(
        vec![(x.lo, 1.0), (x.hi, 1.0)],
        5,
        4,
        BLACK.mix(0.5).stroke_width(1),
    )))
    .plot()?;
    for (q, pts) in lines {
        let c = colour(q);
        polyline(&mut ch, pts.clone(), c, false)?;
        ch.draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .plot()?;
    }
    Ok(())
}
