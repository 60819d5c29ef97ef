//! The report's figures, each a pure function of the values it is given so that equal
//! inputs give equal bytes, written as SVG (plotters) with a PNG beside it (resvg):
//!
//! - [`summary`]: per family, every model's H-step error per split with its 95 % interval,
//!   beside the morphology-blind floor and the no-change reference;
//! - [`error_vs_horizon`] / [`error_curves`]: error against the horizon (or the training
//!   step), one line per model with its interval as error bars;
//! - [`error_vs_multiplier`]: error against one quantity's multiplier, the training range
//!   shaded; [`error_heatmap`]: error over two multipliers;
//! - [`operator_swap`] and [`spectrum`]: the diagnostics.
//!
//! Every figure shares one style: ticks at 1-2-5 steps with short labels (`axis`), a light
//! major grid only, one fixed Okabe–Ito colour per model name (`palette`), references
//! dashed, and a legend column that names everything drawn. [`label_problems`] checks that
//! no two labels of an SVG overlap.

mod axis;
mod curves;
mod heatmap;
mod labels;
mod legend;
mod marker;
mod palette;
mod png;
mod spectrum;
mod summary;
mod swap;

use std::path::Path;

use graphop_splits::write_atomic;
use plotters::chart::MeshStyle;
use plotters::coord::Shift;
use plotters::coord::combinators::LogCoord;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::error::{Result, ResultExt as _, invalid};
use crate::references::{SIM_CANONICAL, SIM_NEAREST, SIM_TRUE};
use axis::Axis;
use legend::Entry;

pub use curves::{
    Curve, ModelPoints, MultiplierPanel, VariantPoint, error_curves, error_vs_horizon,
    error_vs_multiplier,
};
pub use heatmap::{HEATMAP_BINS, error_heatmap};
pub use labels::{EM_PER_CHAR, LabelBox, label_boxes, label_problems};
pub use png::{PNG_SCALE, SANS_FAMILIES};
pub use spectrum::{SpectrumCurve, spectrum};
pub use summary::{SummaryModel, summary};
pub use swap::{SwapCurve, operator_swap};

/// Font sizes as given to plotters (its SVG writes them divided by 1.24).
const TITLE_FONT: u32 = 20;
const CAPTION_FONT: u32 = 17;
const DESC_FONT: u32 = 16;
const TICK_FONT: u32 = 15;
pub(crate) const LEGEND_FONT: u32 = 15;

/// Height of the title band of a figure, in pixels.
const TITLE_BAND: u32 = 34;

fn font(size: u32) -> TextStyle<'static> {
    ("sans-serif", size).into_font().color(&BLACK)
}

/// Whether a model's error is drawn in the error figures: not `sim-true`, which scores ≈ 0
/// by construction (it replays the recorded simulator), nor `sim-nearest-train` and
/// `sim-canonical`, which score exactly 0 on the training (resp. canonical) morphology; on
/// a log axis those zeros would stretch it by twenty decades. The tables keep all three.
pub(crate) fn plotted(model: &str) -> bool {
    ![SIM_TRUE, SIM_NEAREST, SIM_CANONICAL].contains(&model)
}

/// Turns plotters' errors into the crate's.
trait Plot<T> {
    fn plot(self) -> Result<T>;
}

impl<T, E: std::error::Error + Send + Sync> Plot<T> for Result<T, DrawingAreaErrorKind<E>> {
    fn plot(self) -> Result<T> {
        self.map_err(|e| invalid!("plotting: {e}"))
    }
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// A plotters coordinate over an [`Axis`]: linear or log, bold grid lines and labels at
/// exactly the axis' ticks, no light (minor) lines.
struct Ticked {
    scale: Scale,
    ticks: Vec<f64>,
}

enum Scale {
    Linear(RangedCoordf64),
    Log(LogCoord<f64>),
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        match &self.scale {
            Scale::Linear(s) => s.map(value, limit),
            Scale::Log(s) => s.map(value, limit),
        }
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        match &self.scale {
            Scale::Linear(s) => s.range(),
            Scale::Log(s) => s.range(),
        }
    }
}

fn log_coord(a: &Axis) -> Ticked {
    Ticked {
        scale: Scale::Log((a.lo..a.hi).log_scale().into()),
        ticks: a.ticks.clone(),
    }
}

fn lin_coord(a: &Axis) -> Ticked {
    Ticked {
        scale: Scale::Linear((a.lo..a.hi).into()),
        ticks: a.ticks.clone(),
    }
}

/// The chart type of every figure.
type Chart<'a> = ChartContext<'a, SVGBackend<'a>, Cartesian2d<Ticked, Ticked>>;

/// Draws the SVG of `size` with `draw` and writes it to `path` with its PNG beside it
/// (`path` with extension `png`), both atomically.
fn save(path: &Path, size: (u32, u32), draw: impl FnOnce(Area<'_>) -> Result<()>) -> Result<()> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        root.fill(&WHITE).plot()?;
        draw(root.clone()).with_context(|| format!("drawing {}", path.display()))?;
        root.present().plot()?;
    }
    let svg = without_zero_length_lines(&svg);
    write_atomic(path, svg.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    let png_path = path.with_extension("png");
    let png = png::render(&svg).with_context(|| format!("rendering {}", png_path.display()))?;
    write_atomic(&png_path, &png).with_context(|| format!("writing {}", png_path.display()))
}

/// `svg` without its `<polyline>` elements whose points all coincide: plotters' dashed lines
/// leave such a dash where a dash rounds to zero pixels; it draws nothing, and the PNG
/// renderer warns that it cannot stroke it.
fn without_zero_length_lines(svg: &str) -> String {
    let degenerate = |line: &str| {
        let Some(start) = line.find("points=\"") else {
            return false;
        };
        let rest = &line[start + 8..];
        let points = rest.split('"').next().unwrap_or("");
        let mut it = points.split_whitespace();
        let first = it.next();
        first.is_some() && it.all(|p| Some(p) == first)
    };
    let mut out = String::with_capacity(svg.len());
    for line in svg.split_inclusive('\n') {
        if !(line.trim_start().starts_with("<polyline") && degenerate(line)) {
            out.push_str(line);
        }
    }
    out
}

/// Splits `root` into the title band, the plot area and the legend column (drawn), and
/// returns the plot area.
fn canvas<'a>(root: &Area<'a>, title: &str, legend: &[Entry]) -> Result<Area<'a>> {
    let (band, body) = root.split_vertically(TITLE_BAND);
    band.draw(&Text::new(
        title.to_string(),
        (12, 8),
        font(TITLE_FONT).pos(Pos::new(HPos::Left, VPos::Top)),
    ))
    .plot()?;
    let w = body.dim_in_pixel().0;
    let (plot, side) = body.split_horizontally(w.saturating_sub(legend::width(legend)));
    legend::draw(&side, 12, legend)?;
    Ok(plot)
}

/// A chart on `area` with the given axes, room for tick labels of `y_chars` characters and
/// an optional caption.
fn chart<'a>(
    area: &Area<'a>,
    caption: Option<&str>,
    y_chars: usize,
    (x, y): (Ticked, Ticked),
) -> Result<Chart<'a>> {
    let mut b = ChartBuilder::on(area);
    if let Some(c) = caption {
        b.caption(c, font(CAPTION_FONT));
    }
    #[allow(clippy::cast_precision_loss, clippy::cast_possible_truncation)]
    #[allow(clippy::cast_sign_loss)] // a few characters
    let tick_w = (EM_PER_CHAR * f64::from(TICK_FONT) / 1.24 * y_chars as f64).ceil() as u32;
    b.margin(10)
        .margin_right(18)
        .x_label_area_size(48)
        .y_label_area_size(tick_w + 34)
        .build_cartesian_2d(x, y)
        .plot()
}

/// The longest tick label of `a`, in characters.
fn label_chars(a: &Axis) -> usize {
    a.ticks
        .iter()
        .map(|t| axis::tick_label(*t).chars().count())
        .max()
        .unwrap_or(1)
}

/// The mesh of `chart` in the figures' style: tick and description fonts, a light major
/// grid only.
fn styled<'a, 'b>(chart: &'b mut Chart<'a>) -> MeshStyle<'a, 'b, Ticked, Ticked, SVGBackend<'a>> {
    let mut m = chart.configure_mesh();
    m.label_style(font(TICK_FONT))
        .axis_desc_style(font(DESC_FONT))
        .bold_line_style(BLACK.mix(0.1))
        .light_line_style(TRANSPARENT)
        .axis_style(BLACK.mix(0.8));
    m
}

/// The grid, the axes, their descriptions and tick labels (`x_label` formats the x ticks;
/// the y ticks get [`axis::tick_label`]).
fn mesh(
    chart: &mut Chart<'_>,
    (x_desc, y_desc): (&str, &str),
    x_label: &dyn Fn(&f64) -> String,
) -> Result<()> {
    styled(chart)
        .x_desc(x_desc)
        .y_desc(y_desc)
        .x_label_formatter(x_label)
        .y_label_formatter(&tick)
        .draw()
        .plot()
}

/// A polyline through `points` in `color`, dashed for a reference; points on the same
/// pixel as the previous one are dropped and nothing is drawn for fewer than two (a
/// zero-length stroke cannot be rendered).
fn polyline(
    ch: &mut Chart<'_>,
    mut points: Vec<(f64, f64)>,
    color: RGBColor,
    dashed: bool,
) -> Result<()> {
    points.dedup_by(|b, a| ch.backend_coord(b) == ch.backend_coord(a));
    if points.len() < 2 {
        return Ok(());
    }
    let style = color.stroke_width(2);
    if dashed {
        ch.draw_series(DashedLineSeries::new(points, 6, 4, style))
            .plot()?;
    } else {
        ch.draw_series(LineSeries::new(points, style)).plot()?;
    }
    Ok(())
}

/// Each `(x, lo, mid, hi)` as the ink's marker at `mid` with its interval as a capped bar
/// (the marker alone where the interval has no width: a zero-length stroke cannot be
/// rendered).
fn intervals(
    ch: &mut Chart<'_>,
    points: &[(f64, f64, f64, f64)],
    ink: palette::Ink,
    stroke: u32,
    width: u32,
) -> Result<()> {
    let style = ink.color.filled().stroke_width(stroke);
    ch.draw_series(
        points
            .iter()
            .filter(|p| p.3 > p.1)
            .map(|&(x, lo, mid, hi)| ErrorBar::new_vertical(x, lo, mid, hi, style, width)),
    )
    .plot()?;
    #[allow(clippy::cast_possible_wrap)] // a few pixels
    let r = (width / 2) as i32;
    let mids = points.iter().map(|&(x, _, mid, _)| (x, mid));
    marker::draw_markers(ch, mids, ink.marker, r, style)
}

/// [`axis::tick_label`] as a plotters formatter.
fn tick(v: &f64) -> String {
    axis::tick_label(*v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_length_dashes_are_dropped_and_nothing_else() {
        let svg = "<svg>\n<polyline stroke=\"#000000\" points=\"884,251 884,251 \"/>\n\
                   <polyline stroke=\"#000000\" points=\"1,2 3,4 \"/>\n<text>884,251</text>\n</svg>\n";
        let kept = without_zero_length_lines(svg);
        assert!(!kept.contains("884,251 884,251"), "{kept}");
        assert!(kept.contains("1,2 3,4") && kept.contains("<text>884,251</text>"));
        assert_eq!(kept.lines().count(), 4);
    }

    /// A panel as `error_vs_multiplier` drew it before this style (the H = 1 panel of the
    /// `quick` figure `error_vs_multiplier_hopper_actuator_gear.svg`, whose errors spanned
    /// 2e-16 (`sim-true`) to 0.03): plotters' own key points and labels on a log axis, such
    /// as `0.0010000000000000002`.
    fn old_panel(svg: &mut String) {
        let root = SVGBackend::with_string(svg, (480, 400)).into_drawing_area();
        root.fill(&WHITE).unwrap();
        let mut chart = ChartBuilder::on(&root)
            .caption("H = 1", ("sans-serif", 15))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(0.6..1.6, (2e-16..0.03).log_scale())
            .unwrap();
        chart
            .configure_mesh()
            .x_desc("actuator gear multiplier")
            .y_desc("normalized H-step MSE")
            .draw()
            .unwrap();
        root.present().unwrap();
    }

    /// Every committed figure of `docs/results/*/figures/` reads and has its PNG.
    #[test]
    fn committed_figures_pass_the_overlap_check() {
        let mut checked = 0;
        let mut problems = Vec::new();
        for results in std::fs::read_dir(crate::test_root().join("docs/results")).unwrap() {
            let Ok(figures) = std::fs::read_dir(results.unwrap().path().join("figures")) else {
                continue;
            };
            for f in figures {
                let path = f.unwrap().path();
                if path.extension().is_some_and(|e| e == "svg") {
                    let svg = std::fs::read_to_string(&path).unwrap();
                    for p in label_problems(&svg).unwrap() {
                        problems.push(format!("{}: {p}", path.display()));
                    }
                    assert!(
                        path.with_extension("png").is_file(),
                        "no PNG beside {}",
                        path.display()
                    );
                    checked += 1;
                }
            }
        }
        assert!(checked > 0, "no committed figures found");
        assert!(
            problems.is_empty(),
            "{} problems:\n{}",
            problems.len(),
            problems.join("\n")
        );
    }

    #[test]
    fn the_old_tick_labels_fail_the_overlap_check() {
        let mut svg = String::new();
        old_panel(&mut svg);
        let problems = label_problems(&svg).unwrap();
        assert!(
            problems.iter().any(|p| p.contains("overlaps")),
            "old axis passed: {problems:?}\n{svg}"
        );
    }

    #[test]
    fn the_same_panel_in_the_new_style_passes() {
        let dir = std::env::temp_dir().join(format!("graphop-figures-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("panel.svg");
        let points = |y: f64| VariantPoint {
            x: 0.6 + y.log10().abs() / 16.0,
            y,
            one_factor: true,
        };
        let panel = MultiplierPanel {
            horizon: 1,
            models: vec![ModelPoints {
                model: "graphop".into(),
                points: [2e-16, 1e-9, 0.03].map(points).to_vec(),
            }],
        };
        error_vs_multiplier(
            &path,
            "hopper: error vs actuator_gear",
            "actuator gear",
            (0.8, 1.2),
            &[panel],
        )
        .unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert_eq!(label_problems(&svg).unwrap(), Vec::<String>::new());
        assert!(path.with_extension("png").is_file());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
