//! Error curves: against the horizon or the training step (log-log), and against one
//! quantity's multiplier (log y) with the training range shaded.

use std::path::Path;

use graphop_splits::ConfidenceInterval;
use plotters::prelude::*;

use super::axis::{self, Axis};
use super::legend::{Entry, Glyph};
use super::palette::{GREY, Ink, ink};
use super::{
    Area, Plot as _, canvas, chart, intervals, label_chars, lin_coord, log_coord, mesh, plotted,
    polyline, save, tick,
};
use crate::error::Result;

/// One model's curve: `(x, IQM with interval)` points in increasing x.
pub struct Curve {
    /// Model name.
    pub model: String,
    /// Points in increasing x (horizon or training step).
    pub points: Vec<(usize, ConfidenceInterval)>,
}

/// Writes the error-vs-horizon figure (log-log axes) to `path` atomically, with its PNG.
pub fn error_vs_horizon(path: &Path, title: &str, curves: &[Curve]) -> Result<()> {
    error_curves(path, title, "horizon H (steps)", curves)
}

/// Writes an error figure over any positive integer x (log-log axes) to `path` atomically,
/// with its PNG: one line per curve in its model's colour with the 95 % interval as error
/// bars; references dashed without markers.
pub fn error_curves(path: &Path, title: &str, x_desc: &str, curves: &[Curve]) -> Result<()> {
    let curves: Vec<&Curve> = curves.iter().filter(|c| plotted(&c.model)).collect();
    #[allow(clippy::cast_precision_loss)] // steps and horizons are far below 2^53
    let x = axis::log_axis(
        curves
            .iter()
            .flat_map(|c| c.points.iter().map(|p| p.0 as f64)),
    );
    let y = axis::log_axis(
        curves
            .iter()
            .flat_map(|c| c.points.iter().flat_map(|(_, ci)| [ci.lo, ci.hi, ci.point])),
    );
    let entries: Vec<Entry> = curves.iter().map(|c| Entry::model(&c.model)).collect();
    save(path, (760, 440), |root| {
        let area = canvas(&root, title, &entries)?;
        let mut ch = chart(&area, None, label_chars(&y), (log_coord(&x), log_coord(&y)))?;
        mesh(&mut ch, (x_desc, "normalized H-step MSE (IQM)"), &tick)?;
        let floor = |v: f64| v.max(y.lo);
        for c in &curves {
            let i = ink(&c.model);
            #[allow(clippy::cast_precision_loss)]
            let pts: Vec<(f64, f64)> = c
                .points
                .iter()
                .map(|(h, ci)| (*h as f64, floor(ci.point)))
                .collect();
            polyline(&mut ch, pts, i.color, i.dashed)?;
            if i.dashed {
                continue;
            }
            #[allow(clippy::cast_precision_loss)]
            let bars: Vec<(f64, f64, f64, f64)> = c
                .points
                .iter()
                .map(|(h, ci)| (*h as f64, floor(ci.lo), floor(ci.point), floor(ci.hi)))
                .collect();
            intervals(&mut ch, &bars, i, 1, 7)?;
        }
        Ok(())
    })
}

/// One variant's result in an error-vs-multiplier panel.
#[derive(Debug, Clone, PartialEq)]
pub struct VariantPoint {
    /// The factor of the plotted quantity.
    pub x: f64,
    /// The error (mean over seeds).
    pub y: f64,
    /// Whether every other quantity is canonical (the point lies on the one-factor curve).
    pub one_factor: bool,
}

/// One model's points in a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelPoints {
    /// Model name.
    pub model: String,
    /// Its variants.
    pub points: Vec<VariantPoint>,
}

/// One panel of [`error_vs_multiplier`]: a horizon and every model's points.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiplierPanel {
    /// The horizon H.
    pub horizon: usize,
    /// The models.
    pub models: Vec<ModelPoints>,
}

/// Writes the error against one quantity's multiplier (log y), one panel per horizon, to
/// `path` atomically with its PNG: each model's variants as dots (filled: the one-factor
/// variants, joined by a line; open: the others), the training range `[lo, hi]` of the
/// quantity shaded over that x range.
pub fn error_vs_multiplier(
    path: &Path,
    title: &str,
    quantity: &str,
    envelope: (f64, f64),
    panels: &[MultiplierPanel],
) -> Result<()> {
    let x = axis::linear_axis(
        panels
            .iter()
            .flat_map(|p| p.models.iter().flat_map(|m| m.points.iter().map(|v| v.x)))
            .chain([envelope.0, envelope.1]),
    );
    let mut models: Vec<&str> = Vec::new();
    for m in panels.iter().flat_map(|p| &p.models) {
        if plotted(&m.model) && !models.contains(&m.model.as_str()) {
            models.push(&m.model);
        }
    }
    let mut entries: Vec<Entry> = models.iter().map(|m| Entry::model(m)).collect();
    entries.extend([
        Entry::new("one-factor variant", Glyph::Dot(GREY)),
        Entry::new("other variant", Glyph::Ring(GREY)),
        Entry::new("training range", Glyph::Band(ENVELOPE)),
    ]);
    #[allow(clippy::cast_possible_truncation)] // a handful of panels
    let width = 460 * panels.len().max(1) as u32 + super::legend::width(&entries);
    save(path, (width, 440), |root| {
        let area = canvas(&root, title, &entries)?;
        let areas = area.split_evenly((1, panels.len().max(1)));
        for (panel, area) in panels.iter().zip(&areas) {
            multiplier_panel(area, panel, &x, &format!("{quantity} multiplier"), envelope)?;
        }
        Ok(())
    })
}

/// The training envelope's shade.
const ENVELOPE: RGBAColor = RGBAColor(0, 114, 178, 0.12);

fn multiplier_panel(
    area: &Area<'_>,
    panel: &MultiplierPanel,
    x: &Axis,
    x_desc: &str,
    envelope: (f64, f64),
) -> Result<()> {
    let models: Vec<&ModelPoints> = panel.models.iter().filter(|m| plotted(&m.model)).collect();
    let y = axis::log_axis(models.iter().flat_map(|m| m.points.iter().map(|v| v.y)));
    let caption = format!("H = {}", panel.horizon);
    let mut ch = chart(
        area,
        Some(&caption),
        label_chars(&y),
        (lin_coord(x), log_coord(&y)),
    )?;
    ch.draw_series(std::iter::once(Rectangle::new(
        [(envelope.0, y.lo), (envelope.1, y.hi)],
        ENVELOPE.filled(),
    )))
    .plot()?;
    mesh(&mut ch, (x_desc, "normalized H-step MSE"), &tick)?;
    for m in models {
        let Ink {
            color: c,
            marker,
            dashed,
        } = ink(&m.model);
        let mut line: Vec<(f64, f64)> = m
            .points
            .iter()
            .filter(|v| v.one_factor)
            .map(|v| (v.x, v.y.max(y.lo)))
            .collect();
        line.sort_by(|a, b| a.0.total_cmp(&b.0));
        polyline(&mut ch, line, c, dashed)?;
        for one_factor in [true, false] {
            let style = if one_factor {
                c.filled()
            } else {
                c.stroke_width(1)
            };
            let pts = m.points.iter().filter(|v| v.one_factor == one_factor);
            let pts = pts.map(|v| (v.x, v.y.max(y.lo)));
            super::marker::draw_markers(&mut ch, pts, marker, 3, style)?;
        }
    }
    Ok(())
}
