//! SVG figures of the report (plotters), each a pure function of the values it is given so
//! that equal inputs give equal bytes: the H-step error against the horizon per family and
//! split (one line per model with its 95 % interval as error bars), the error against each
//! quantity's multiplier with the training envelope shaded, an error heatmap over two
//! multipliers, the operator-swap agreement and the residual Jacobian spectrum.

use std::path::Path;

use crate::error::{Result, ResultExt as _, invalid};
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
    error_curves(path, title, "horizon H (steps)", curves)
}

/// Writes an error figure over any positive integer x (log-log axes, one line per curve
/// with its 95 % interval as error bars) to `path` atomically.
pub fn error_curves(path: &Path, title: &str, x_desc: &str, curves: &[Curve]) -> Result<()> {
    let plot_err = err_at(path);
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
    let h_min = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|(h, _)| *h))
        .min()
        .unwrap_or(1)
        .max(1) as f64;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(
                (h_min * 0.8..h_max * 1.25).log_scale(),
                (lo..hi).log_scale(),
            )
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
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
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

fn color(i: usize) -> RGBColor {
    COLORS[i % COLORS.len()]
}

/// Draws `chart`'s series legend at `position` (translucent white box, black border).
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .position(position)
        .draw()
}

fn err_at(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> crate::error::BenchError + '_ {
    move |e| invalid!("plotting {}: {e}", path.display())
}

/// `(lo, hi)` of the positive values, widened by a factor on the log scale (defaults when
/// there are none).
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.filter(|v| *v > 0.0 && v.is_finite()).collect();
    if v.is_empty() {
        return (1e-3, 1.0);
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(0.0_f64, f64::max);
    (lo / 1.5, hi * 1.5)
}

/// `(lo, hi)` of the values with a margin of 5 % of the span.
fn lin_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = values.filter(|v| v.is_finite()).collect();
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    (lo - pad, hi + pad)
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

/// Writes the error against one quantity's multiplier (log y), one panel per horizon: each
/// model's variants as dots, a line through its one-factor variants, the training envelope
/// `[lo, hi]` (the training split's range of the quantity) shaded.
pub fn error_vs_multiplier(
    path: &Path,
    title: &str,
    quantity: &str,
    envelope: (f64, f64),
    panels: &[MultiplierPanel],
) -> Result<()> {
    let plot_err = err_at(path);
    let xs = panels
        .iter()
        .flat_map(|p| p.models.iter().flat_map(|m| m.points.iter().map(|v| v.x)))
        .chain([envelope.0, envelope.1]);
    let (x0, x1) = lin_range(xs);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (480 * panels.len().max(1) as u32, 400))
            .into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let root = root
            .titled(title, ("sans-serif", 18))
            .map_err(|e| plot_err(&e))?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            let (lo, hi) = log_range(
                panel
                    .models
                    .iter()
                    .flat_map(|m| m.points.iter().map(|v| v.y)),
            );
            let mut chart = ChartBuilder::on(area)
                .caption(format!("H = {}", panel.horizon), ("sans-serif", 15))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, (lo..hi).log_scale())
                .map_err(|e| plot_err(&e))?;
            chart
                .configure_mesh()
                .x_desc(format!("{quantity} multiplier"))
                .y_desc("normalized H-step MSE")
                .draw()
                .map_err(|e| plot_err(&e))?;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(envelope.0, lo), (envelope.1, hi)],
                    RGBColor(200, 200, 200).mix(0.35).filled(),
                )))
                .map_err(|e| plot_err(&e))?;
            for (i, m) in panel.models.iter().enumerate() {
                let c = color(i);
                let mut line: Vec<(f64, f64)> = m
                    .points
                    .iter()
                    .filter(|v| v.one_factor)
                    .map(|v| (v.x, v.y.max(lo)))
                    .collect();
                line.sort_by(|a, b| a.0.total_cmp(&b.0));
                chart
                    .draw_series(LineSeries::new(line, c.stroke_width(2)))
                    .map_err(|e| plot_err(&e))?
                    .label(m.model.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                chart
                    .draw_series(m.points.iter().map(|v| {
                        let style = if v.one_factor {
                            c.filled()
                        } else {
                            c.stroke_width(1)
                        };
                        Circle::new((v.x, v.y.max(lo)), 3, style)
                    }))
                    .map_err(|e| plot_err(&e))?;
            }
            draw_legend(&mut chart, SeriesLabelPosition::UpperLeft).map_err(|e| plot_err(&e))?;
        }
        root.present().map_err(|e| plot_err(&e))?;
    }
    write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// A color on a blue (low) to red (high) ramp, `t` in `[0, 1]`.
fn ramp(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in 0..=255
    let ch = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(ch(49.0, 215.0), ch(54.0, 48.0), ch(149.0, 39.0))
}

/// Grid cells per axis of [`error_heatmap`].
pub const HEATMAP_BINS: usize = 8;

/// Writes an error heatmap over two multipliers: the variants binned on a
/// [`HEATMAP_BINS`]² grid over their range, each non-empty cell colored by the mean log10
/// error of its variants (color bar at the right), the training morphologies as black dots
/// and the training envelope as a rectangle.
pub fn error_heatmap(
    path: &Path,
    title: &str,
    axes: (&str, &str),
    points: &[(f64, f64, f64)],
    train: &[(f64, f64)],
    envelope: ((f64, f64), (f64, f64)),
) -> Result<()> {
    let plot_err = err_at(path);
    let (x0, x1) = lin_range(points.iter().map(|p| p.0).chain(train.iter().map(|p| p.0)));
    let (y0, y1) = lin_range(points.iter().map(|p| p.1).chain(train.iter().map(|p| p.1)));
    let bins = HEATMAP_BINS;
    let cell = |v: f64, lo: f64, hi: f64| {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let i = (((v - lo) / (hi - lo)) * bins as f64).floor().max(0.0) as usize;
        i.min(bins - 1)
    };
    let mut sums = vec![(0.0, 0usize); bins * bins];
    for &(x, y, v) in points.iter().filter(|p| p.2 > 0.0) {
        let s = &mut sums[cell(x, x0, x1) * bins + cell(y, y0, y1)];
        s.0 += v.log10();
        s.1 += 1;
    }
    #[allow(clippy::cast_precision_loss)]
    let means: Vec<Option<f64>> = sums
        .iter()
        .map(|&(s, n)| (n > 0).then(|| s / n as f64))
        .collect();
    let present: Vec<f64> = means.iter().flatten().copied().collect();
    let lo = present.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = present.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if present.is_empty() {
        (0.0, 1.0)
    } else if hi - lo < 1e-9 {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    };
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (620, 460)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let root = root
            .titled(title, ("sans-serif", 18))
            .map_err(|e| plot_err(&e))?;
        let (left, right) = root.split_horizontally(530);
        let mut chart = ChartBuilder::on(&left)
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .x_desc(format!("{} multiplier", axes.0))
            .y_desc(format!("{} multiplier", axes.1))
            .draw()
            .map_err(|e| plot_err(&e))?;
        #[allow(clippy::cast_precision_loss)]
        let edge = |i: usize, a: f64, b: f64| a + (b - a) * i as f64 / bins as f64;
        chart
            .draw_series(means.iter().enumerate().filter_map(|(k, m)| {
                let (i, j) = (k / bins, k % bins);
                m.map(|v| {
                    Rectangle::new(
                        [
                            (edge(i, x0, x1), edge(j, y0, y1)),
                            (edge(i + 1, x0, x1), edge(j + 1, y0, y1)),
                        ],
                        ramp((v - lo) / (hi - lo)).filled(),
                    )
                })
            }))
            .map_err(|e| plot_err(&e))?;
        let ((ex0, ex1), (ey0, ey1)) = envelope;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(ex0, ey0), (ex1, ey1)],
                BLACK.stroke_width(2),
            )))
            .map_err(|e| plot_err(&e))?;
        chart
            .draw_series(train.iter().map(|&p| Circle::new(p, 3, BLACK.filled())))
            .map_err(|e| plot_err(&e))?;
        chart
            .draw_series(
                points
                    .iter()
                    .map(|&(x, y, _)| Circle::new((x, y), 2, WHITE.stroke_width(1))),
            )
            .map_err(|e| plot_err(&e))?;
        let mut bar = ChartBuilder::on(&right)
            .margin_top(10)
            .margin_bottom(46)
            .margin_right(6)
            .right_y_label_area_size(44)
            .caption("log10 MSE", ("sans-serif", 12))
            .build_cartesian_2d(0.0..1.0, lo..hi)
            .map_err(|e| plot_err(&e))?;
        bar.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_labels(6)
            .y_label_formatter(&|y| format!("{y:.2}"))
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| plot_err(&e))?;
        let steps = 40;
        #[allow(clippy::cast_precision_loss)]
        bar.draw_series((0..steps).map(|s| {
            let a = lo + (hi - lo) * s as f64 / steps as f64;
            let b = lo + (hi - lo) * (s + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                ramp(s as f64 / (steps - 1) as f64).filled(),
            )
        }))
        .map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// One quantity's operator-swap curve: `(multiplier, cosine, magnitude ratio)` points.
#[derive(Debug, Clone, PartialEq)]
pub struct SwapCurve {
    /// The quantity changed.
    pub quantity: String,
    /// Points in increasing multiplier.
    pub points: Vec<(f64, f64, f64)>,
}

/// Writes the operator-swap figure: one row per model, the cosine between the model's and
/// the simulator's change (left) and the magnitude ratio (right, log) against the
/// multiplier, one line per quantity.
pub fn operator_swap(path: &Path, title: &str, models: &[(String, Vec<SwapCurve>)]) -> Result<()> {
    let plot_err = err_at(path);
    let rows = models.len().max(1);
    let xs = models
        .iter()
        .flat_map(|(_, c)| c.iter().flat_map(|q| q.points.iter().map(|p| p.0)));
    let (x0, x1) = lin_range(xs);
    let (r0, r1) = log_range(
        models
            .iter()
            .flat_map(|(_, c)| c.iter().flat_map(|q| q.points.iter().map(|p| p.2))),
    );
    let mut svg = String::new();
    {
        #[allow(clippy::cast_possible_truncation)]
        let root =
            SVGBackend::with_string(&mut svg, (900, 40 + 300 * rows as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let root = root
            .titled(title, ("sans-serif", 18))
            .map_err(|e| plot_err(&e))?;
        let areas = root.split_evenly((rows, 2));
        for (m, (name, curves)) in models.iter().enumerate() {
            let mut cos = ChartBuilder::on(&areas[2 * m])
                .caption(
                    format!("{name}: cosine(model change, simulator change)"),
                    ("sans-serif", 13),
                )
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(44)
                .build_cartesian_2d(x0..x1, -1.05..1.05)
                .map_err(|e| plot_err(&e))?;
            cos.configure_mesh()
                .x_desc("multiplier")
                .draw()
                .map_err(|e| plot_err(&e))?;
            let mut mag = ChartBuilder::on(&areas[2 * m + 1])
                .caption(
                    format!("{name}: |model change| / |simulator change|"),
                    ("sans-serif", 13),
                )
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(50)
                .build_cartesian_2d(x0..x1, (r0..r1).log_scale())
                .map_err(|e| plot_err(&e))?;
            mag.configure_mesh()
                .x_desc("multiplier")
                .draw()
                .map_err(|e| plot_err(&e))?;
            for (i, q) in curves.iter().enumerate() {
                let c = color(i);
                let pc: Vec<(f64, f64)> = q.points.iter().map(|p| (p.0, p.1)).collect();
                cos.draw_series(LineSeries::new(pc.clone(), c.stroke_width(2)))
                    .map_err(|e| plot_err(&e))?
                    .label(q.quantity.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
                cos.draw_series(pc.iter().map(|&p| Circle::new(p, 3, c.filled())))
                    .map_err(|e| plot_err(&e))?;
                let pm: Vec<(f64, f64)> = q.points.iter().map(|p| (p.0, p.2.max(r0))).collect();
                mag.draw_series(LineSeries::new(pm.clone(), c.stroke_width(2)))
                    .map_err(|e| plot_err(&e))?;
                mag.draw_series(pm.iter().map(|&p| Circle::new(p, 3, c.filled())))
                    .map_err(|e| plot_err(&e))?;
            }
            draw_legend(&mut cos, SeriesLabelPosition::LowerLeft).map_err(|e| plot_err(&e))?;
        }
        root.present().map_err(|e| plot_err(&e))?;
    }
    write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

/// One Jacobian's residual spectrum: `(index, mean, min, max)` of the normalized singular
/// values over the states.
#[derive(Debug, Clone, PartialEq)]
pub struct SpectrumCurve {
    /// `simulator` or a model name.
    pub name: String,
    /// Points by singular-value index (1-based).
    pub points: Vec<(usize, f64, f64, f64)>,
}

/// Writes the residual-spectrum figure: normalized residual singular values against their
/// index (log y), mean over states with the min–max range as bars, one line per Jacobian;
/// a vertical line marks the model's rank r.
pub fn spectrum(path: &Path, title: &str, curves: &[SpectrumCurve], rank: usize) -> Result<()> {
    let plot_err = err_at(path);
    let (lo, hi) = log_range(
        curves
            .iter()
            .flat_map(|c| c.points.iter().flat_map(|p| [p.1, p.2, p.3])),
    );
    let lo = lo.max(hi * 1e-8);
    let k_max = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .max()
        .unwrap_or(1);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_err(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5f64..k_max as f64 + 0.5, (lo..hi).log_scale())
            .map_err(|e| plot_err(&e))?;
        chart
            .configure_mesh()
            .x_desc("residual singular value index k")
            .y_desc("σ_k(residual) / ‖J‖_F")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0e}"))
            .draw()
            .map_err(|e| plot_err(&e))?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(rank as f64, lo), (rank as f64, hi)],
                BLACK.mix(0.5).stroke_width(1),
            )))
            .map_err(|e| plot_err(&e))?
            .label(format!("r = {rank}"))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        for (i, c) in curves.iter().enumerate() {
            let col = color(i);
            let pts: Vec<(f64, f64)> = c.points.iter().map(|p| (p.0 as f64, p.1.max(lo))).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(|e| plot_err(&e))?
                .label(c.name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
            chart
                .draw_series(c.points.iter().map(|p| {
                    PathElement::new(
                        vec![(p.0 as f64, p.2.max(lo)), (p.0 as f64, p.3.max(lo))],
                        col.stroke_width(1),
                    )
                }))
                .map_err(|e| plot_err(&e))?;
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight).map_err(|e| plot_err(&e))?;
        root.present().map_err(|e| plot_err(&e))?;
    }
    write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))
}
