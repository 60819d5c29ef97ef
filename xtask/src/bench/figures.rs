//! SVG figures of the report (plotters): the H-step error against the horizon per family and
//! split, one line per model with its 95 % interval as error bars.

use std::path::Path;

use anyhow::{Result, anyhow};
use graphop_splits::{ConfidenceInterval, write_atomic};
use plotters::prelude::*;

/// One model's curve: `(horizon, IQM with interval)` points.
pub struct Curve {
    /// Model name.
    pub model: String,
    /// Points in increasing horizon.
    pub points: Vec<(usize, ConfidenceInterval)>,
}

const COLORS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// Writes the error-vs-horizon figure (log-log axes) to `path` atomically.
pub fn error_vs_horizon(path: &Path, title: &str, curves: &[Curve]) -> Result<()> {
    let plot_err = |e: &dyn std::fmt::Display| anyhow!("plotting {}: {e}", path.display());
    let values: Vec<f64> = curves
        .iter()
        .flat_map(|c| c.points.iter().flat_map(|(_, ci)| [ci.lo, ci.hi, ci.point]))
        .filter(|v| *v > 0.0)
        .collect();
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(0.0_f64, f64::max);
    let (lo, hi) = if values.is_empty() {
        (1e-3, 1.0)
    } else {
        (lo / 1.5, hi * 1.5)
    };
    let h_max = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|(h, _)| *h))
        .max()
        .unwrap_or(25) as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((0.8f64..h_max * 1.25).log_scale(), (lo..hi).log_scale())
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .x_desc("horizon H (steps)")
            .y_desc("normalized H-step MSE (IQM)")
            .draw()
            .map_err(|e| plot_err(&e))?;
        for (i, c) in curves.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            let pts: Vec<(f64, f64)> = c
                .points
                .iter()
                .map(|(h, ci)| (*h as f64, ci.point.max(lo)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
                .map_err(|e| plot_err(&e))?
                .label(c.model.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled())))
                .map_err(|e| plot_err(&e))?;
            chart
                .draw_series(c.points.iter().map(|(h, ci)| {
                    PathElement::new(
                        vec![(*h as f64, ci.lo.max(lo)), (*h as f64, ci.hi.max(lo))],
                        color.stroke_width(1),
                    )
                }))
                .map_err(|e| plot_err(&e))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    write_atomic(path, svg.as_bytes()).map_err(|e| anyhow!("writing {}: {e}", path.display()))
}
