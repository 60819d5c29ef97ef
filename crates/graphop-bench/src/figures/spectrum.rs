//! The residual spectrum of the transition Jacobian.

use std::path::Path;

use plotters::prelude::*;

use super::axis;
use super::legend::{Entry, Glyph};
use super::palette::ink;
use super::{
    Plot as _, canvas, chart, intervals, label_chars, lin_coord, log_coord, mesh, polyline, save,
    tick,
};

/// The rank line's grey.
const RANK: RGBColor = RGBColor(128, 128, 128);
use crate::error::Result;

/// One Jacobian's residual spectrum: `(index, mean, min, max)` of the normalized singular
/// values over the states.
#[derive(Debug, Clone, PartialEq)]
pub struct SpectrumCurve {
    /// `simulator` or a model name.
    pub name: String,
    /// Points by singular-value index (1-based).
    pub points: Vec<(usize, f64, f64, f64)>,
}

/// Writes the residual-spectrum figure to `path` atomically with its PNG: normalized
/// residual singular values against their index (log y), mean over states with the
/// min–max range as bars, one line per Jacobian (the simulator's dashed black); a vertical
/// line marks the model's rank r. Values below 1e-8 of the largest are rounding noise and
/// not drawn.
pub fn spectrum(path: &Path, title: &str, curves: &[SpectrumCurve], rank: usize) -> Result<()> {
    let values: Vec<f64> = curves
        .iter()
        .flat_map(|c| c.points.iter().flat_map(|p| [p.1, p.2, p.3]))
        .collect();
    let cutoff = 1e-8 * values.iter().copied().fold(0.0_f64, f64::max);
    let y = axis::log_axis(values.into_iter().filter(|v| *v >= cutoff));
    let k_max = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .max()
        .unwrap_or(1);
    #[allow(clippy::cast_precision_loss)] // a few dozen indices
    let x = axis::linear_ticks(0.5, k_max as f64 + 0.5);
    let mut entries: Vec<Entry> = curves.iter().map(|c| Entry::model(&c.name)).collect();
    entries.push(Entry::new(
        format!("rank r = {rank}"),
        Glyph::Level(RANK, false),
    ));
    save(path, (760, 440), |root| {
        let area = canvas(&root, title, &entries)?;
        let mut ch = chart(&area, None, label_chars(&y), (lin_coord(&x), log_coord(&y)))?;
        mesh(
            &mut ch,
            ("residual singular value index k", "σ_k(residual) / ‖J‖_F"),
            &tick,
        )?;
        #[allow(clippy::cast_precision_loss)]
        let r = rank as f64;
        ch.draw_series(std::iter::once(PathElement::new(
            vec![(r, y.lo), (r, y.hi)],
            RANK.stroke_width(1),
        )))
        .plot()?;
        let floor = |v: f64| v.max(y.lo);
        for c in curves {
            let i = ink(&c.name);
            // Below the cutoff a singular value is rounding noise: not drawn.
            let shown: Vec<&(usize, f64, f64, f64)> =
                c.points.iter().filter(|p| p.1 >= cutoff).collect();
            #[allow(clippy::cast_precision_loss)]
            let pts: Vec<(f64, f64)> = shown.iter().map(|p| (p.0 as f64, p.1)).collect();
            polyline(&mut ch, pts, i.color, i.dashed)?;
            #[allow(clippy::cast_precision_loss)]
            let bars: Vec<(f64, f64, f64, f64)> = shown
                .iter()
                .map(|p| (p.0 as f64, floor(p.2), floor(p.1), floor(p.3)))
                .collect();
            intervals(&mut ch, &bars, i, 1, 6)?;
        }
        Ok(())
    })
}
