//! The summary figure: the question the benchmark asks, for one family, in one picture.

use std::path::Path;

use graphop_splits::ConfidenceInterval;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::axis;
use super::legend::{Entry, Glyph};
use super::palette::ink;
use super::{Plot as _, canvas, chart, intervals, label_chars, lin_coord, log_coord, save, styled};
use crate::error::Result;
use crate::headline::is_reference;

/// One model's (or reference's) error on each split of a [`summary`].
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryModel {
    /// Model or reference name.
    pub model: String,
    /// Legend label (the name, or the name with what the reference is).
    pub label: String,
    /// Its IQM with 95 % interval per split, in the figure's split order (`None`: not
    /// evaluated on that split).
    pub per_split: Vec<Option<ConfidenceInterval>>,
}

/// Horizontal room per split, in pixels.
const SLOT: u32 = 132;

/// Writes the summary figure of one family to `path` atomically with its PNG: the splits
/// on the x axis; each learned model's IQM as a dot with its 95 % interval as error bars,
/// side by side within a split; each reference (`is_reference`) as a horizontal level
/// across the split (dashed but for `sim-blind`, the morphology-blind floor).
pub fn summary(
    path: &Path,
    title: &str,
    y_desc: &str,
    splits: &[String],
    models: &[SummaryModel],
) -> Result<()> {
    let y = axis::log_axis(models.iter().flat_map(|m| {
        m.per_split
            .iter()
            .flatten()
            .flat_map(|ci| [ci.lo, ci.point, ci.hi])
    }));
    let entries: Vec<Entry> = models
        .iter()
        .map(|m| {
            let i = ink(&m.model);
            let glyph = if is_reference(&m.model) {
                Glyph::Level(i.color, i.dashed && m.model != crate::references::SIM_BLIND)
            } else {
                Glyph::Interval(i)
            };
            Entry::new(m.label.clone(), glyph)
        })
        .collect();
    #[allow(clippy::cast_possible_truncation)] // a handful of splits
    let n = splits.len().max(1) as u32;
    let width = SLOT * n + 110 + super::legend::width(&entries);
    #[allow(clippy::cast_precision_loss)]
    let x = axis::Axis {
        lo: -0.5,
        hi: f64::from(n) - 0.5,
        ticks: (0..splits.len()).map(|i| i as f64).collect(),
    };
    let learned: Vec<&SummaryModel> = models.iter().filter(|m| !is_reference(&m.model)).collect();
    save(path, (width, 440), |root| {
        let area = canvas(&root, title, &entries)?;
        let mut ch = chart(&area, None, label_chars(&y), (lin_coord(&x), log_coord(&y)))?;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // a tick index
        let name = |v: &f64| splits.get(v.round() as usize).cloned().unwrap_or_default();
        styled(&mut ch)
            .disable_x_mesh()
            .x_desc("split")
            .y_desc(y_desc)
            .x_label_formatter(&name)
            .y_label_formatter(&|v| axis::tick_label(*v))
            .draw()
            .plot()?;
        let floor = |v: f64| v.max(y.lo);
        draw_levels(&mut ch, models, &floor)?;
        draw_intervals(&mut ch, &learned, &floor)?;
        Ok(())
    })
}

/// Each reference's IQM per split as a horizontal level across the split (dashed but for
/// the morphology-blind floor `sim-blind`), clamped to the axis by `floor`.
fn draw_levels(
    ch: &mut super::Chart<'_>,
    models: &[SummaryModel],
    floor: &dyn Fn(f64) -> f64,
) -> Result<()> {
    for m in models.iter().filter(|m| is_reference(&m.model)) {
        let i = ink(&m.model);
        let dashed = i.dashed && m.model != crate::references::SIM_BLIND;
        for (s, ci) in m.per_split.iter().enumerate() {
            let Some(ci) = ci else { continue };
            #[allow(clippy::cast_precision_loss)]
            let pts = vec![
                (s as f64 - 0.42, floor(ci.point)),
                (s as f64 + 0.42, floor(ci.point)),
            ];
            if dashed {
                ch.draw_series(std::iter::once(DashedPathElement::new(
                    pts,
                    6,
                    4,
                    i.color.stroke_width(2),
                )))
                .plot()?;
            } else {
                ch.draw_series(std::iter::once(PathElement::new(
                    pts,
                    i.color.stroke_width(2),
                )))
                .plot()?;
            }
        }
    }
    Ok(())
}

/// Each learned model's IQM per split as a dot with its 95 % interval, the models side by
/// side within a split.
fn draw_intervals(
    ch: &mut super::Chart<'_>,
    learned: &[&SummaryModel],
    floor: &dyn Fn(f64) -> f64,
) -> Result<()> {
    #[allow(clippy::cast_precision_loss)]
    let gap = 0.64 / learned.len().max(1) as f64;
    for (k, m) in learned.iter().enumerate() {
        let c = ink(&m.model);
        #[allow(clippy::cast_precision_loss)]
        let dx = (k as f64 - (learned.len() as f64 - 1.0) / 2.0) * gap;
        #[allow(clippy::cast_precision_loss)]
        let bars: Vec<(f64, f64, f64, f64)> = m
            .per_split
            .iter()
            .enumerate()
            .filter_map(|(s, ci)| {
                let ci = ci.as_ref()?;
                Some((s as f64 + dx, floor(ci.lo), floor(ci.point), floor(ci.hi)))
            })
            .collect();
        intervals(ch, &bars, c, 2, 9)?;
    }
    Ok(())
}
