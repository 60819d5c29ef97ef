//! The error heatmap over two multipliers.

use std::path::Path;

use plotters::prelude::*;

use super::axis::{self, Axis};
use super::legend::{Entry, Glyph};
use super::palette::{GREY, viridis};
use super::{Area, Chart, Plot as _, chart, label_chars, lin_coord, log_coord, mesh, save, tick};
use crate::error::Result;

/// Grid cells per axis of [`error_heatmap`].
pub const HEATMAP_BINS: usize = 8;

/// Writes an error heatmap over two multipliers to `path` atomically with its PNG: the
/// variants binned on a [`HEATMAP_BINS`]² grid over their range, each cell coloured (viridis)
/// by the geometric mean of its variants' errors on a log colour bar, cells without a
/// variant hatched grey ("not evaluated"), the training morphologies as black dots, the
/// test variants as open dots and the training envelope as a rectangle.
pub fn error_heatmap(
    path: &Path,
    title: &str,
    axes: (&str, &str),
    points: &[(f64, f64, f64)],
    train: &[(f64, f64)],
    envelope: ((f64, f64), (f64, f64)),
) -> Result<()> {
    let x = axis::linear_axis(points.iter().map(|p| p.0).chain(train.iter().map(|p| p.0)));
    let y = axis::linear_axis(points.iter().map(|p| p.1).chain(train.iter().map(|p| p.1)));
    let means = cell_means(points, &x, &y);
    let bar = axis::log_axis(means.iter().flatten().map(|m| 10f64.powf(*m)));
    let entries = [
        Entry::new("not evaluated", Glyph::Hatched),
        Entry::new("training morphology", Glyph::Dot(BLACK)),
        Entry::new("test variant", Glyph::Ring(BLACK)),
        Entry::new("training range", Glyph::Frame(BLACK)),
    ];
    save(path, (820, 500), |root| {
        let area = super::canvas(&root, title, &entries)?;
        let w = area.dim_in_pixel().0;
        let (left, right) = area.split_horizontally(w.saturating_sub(120));
        let mut ch = chart(&left, None, label_chars(&y), (lin_coord(&x), lin_coord(&y)))?;
        mesh(
            &mut ch,
            (
                &format!("{} multiplier", axes.0),
                &format!("{} multiplier", axes.1),
            ),
            &tick,
        )?;
        let color = |m: f64| {
            let (a, b) = (bar.lo.log10(), bar.hi.log10());
            viridis((m - a) / (b - a))
        };
        let bins = HEATMAP_BINS;
        #[allow(clippy::cast_precision_loss)]
        let edge = |i: usize, a: &Axis| a.lo + (a.hi - a.lo) * i as f64 / bins as f64;
        for (k, m) in means.iter().enumerate() {
            let (i, j) = (k / bins, k % bins);
            let (x0, x1, y0, y1) = (edge(i, &x), edge(i + 1, &x), edge(j, &y), edge(j + 1, &y));
            match m {
                Some(v) => {
                    ch.draw_series(std::iter::once(Rectangle::new(
                        [(x0, y0), (x1, y1)],
                        color(*v).filled(),
                    )))
                    .plot()?;
                }
                None => hatch(&mut ch, (x0, x1), (y0, y1))?,
            }
        }
        let ((ex0, ex1), (ey0, ey1)) = envelope;
        ch.draw_series(std::iter::once(Rectangle::new(
            [(ex0, ey0), (ex1, ey1)],
            BLACK.stroke_width(2),
        )))
        .plot()?;
        ch.draw_series(train.iter().flat_map(|&p| {
            [
                Circle::new(p, 5, WHITE.filled()),
                Circle::new(p, 4, BLACK.filled()),
            ]
        }))
        .plot()?;
        ch.draw_series(points.iter().flat_map(|&(x, y, _)| {
            [
                Circle::new((x, y), 3, WHITE.filled()),
                Circle::new((x, y), 3, BLACK.stroke_width(1)),
            ]
        }))
        .plot()?;
        colour_bar(&right, &bar, color)
    })
}

/// The mean log10 error of the variants in each cell (x-major), `None` where none falls.
fn cell_means(points: &[(f64, f64, f64)], x: &Axis, y: &Axis) -> Vec<Option<f64>> {
    let bins = HEATMAP_BINS;
    let cell = |v: f64, a: &Axis| {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // clamped below
        let i = (((v - a.lo) / (a.hi - a.lo)) * bins as f64)
            .floor()
            .max(0.0) as usize;
        i.min(bins - 1)
    };
    let mut sums = vec![(0.0, 0usize); bins * bins];
    for &(px, py, v) in points.iter().filter(|p| p.2 > 0.0) {
        let s = &mut sums[cell(px, x) * bins + cell(py, y)];
        s.0 += v.log10();
        s.1 += 1;
    }
    #[allow(clippy::cast_precision_loss)]
    sums.iter()
        .map(|&(s, n)| (n > 0).then(|| s / n as f64))
        .collect()
}

/// The opaque light grey under the hatching (hides the grid).
const HATCH_FILL: RGBColor = RGBColor(224, 224, 224);

/// A grey cell with diagonal hatching.
fn hatch(ch: &mut Chart<'_>, (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Result<()> {
    ch.draw_series(std::iter::once(Rectangle::new(
        [(x0, y0), (x1, y1)],
        HATCH_FILL.filled(),
    )))
    .plot()?;
    let (w, h) = (x1 - x0, y1 - y0);
    let lines = [-0.5, 0.0, 0.5].map(|s: f64| {
        if s >= 0.0 {
            vec![(x0 + s * w, y0), (x1, y0 + (1.0 - s) * h)]
        } else {
            vec![(x0, y0 - s * h), (x0 + (1.0 + s) * w, y1)]
        }
    });
    ch.draw_series(
        lines
            .into_iter()
            .map(|l| PathElement::new(l, GREY.stroke_width(1))),
    )
    .plot()?;
    Ok(())
}

/// The log colour bar of the heatmap.
fn colour_bar(area: &Area<'_>, bar: &Axis, color: impl Fn(f64) -> RGBColor) -> Result<()> {
    let mut ch = ChartBuilder::on(area)
        .margin_top(10)
        .margin_bottom(58)
        .margin_right(4)
        .y_label_area_size(70)
        .build_cartesian_2d(lin_coord(&axis::linear_ticks(0.0, 1.0)), log_coord(bar))
        .plot()?;
    let steps = 60;
    let (a, b) = (bar.lo.log10(), bar.hi.log10());
    #[allow(clippy::cast_precision_loss)]
    let at = |s: usize| a + (b - a) * s as f64 / steps as f64;
    ch.draw_series((0..steps).map(|s| {
        Rectangle::new(
            [(0.0, 10f64.powf(at(s))), (1.0, 10f64.powf(at(s + 1)))],
            color(0.5 * (at(s) + at(s + 1))).filled(),
        )
    }))
    .plot()?;
    ch.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc("MSE (geometric mean)")
        .y_label_formatter(&|v| axis::tick_label(*v))
        .label_style(super::font(super::TICK_FONT))
        .axis_desc_style(super::font(super::DESC_FONT))
        .draw()
        .plot()
}
