//! Marker shapes: the second channel beside colour, so that a figure with more models than
//! the palette has colours still tells every model apart (and a reader without colour can).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{Chart, Plot as _};
use crate::error::Result;

/// The shape of a model's points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum Marker {
    /// A dot (the four main models and every reference).
    Circle,
    /// An axis-aligned square.
    Square,
    /// An upward triangle.
    Triangle,
    /// A square standing on a corner.
    Diamond,
}

impl Marker {
    /// The shapes other than [`Marker::Circle`], for names without a fixed ink.
    pub(crate) const OTHERS: [Marker; 3] = [Marker::Square, Marker::Triangle, Marker::Diamond];

    /// The outline of the shape of radius `r` around the origin, in pixels (`None` for the
    /// circle, which plotters draws itself).
    fn outline(self, r: i32) -> Option<Vec<(i32, i32)>> {
        // A triangle of the same area as the square reads as the same size.
        let t = r + r / 3;
        match self {
            Marker::Circle => None,
            Marker::Square => Some(vec![(-r, -r), (r, -r), (r, r), (-r, r)]),
            Marker::Triangle => Some(vec![(0, -t), (t, t * 3 / 4), (-t, t * 3 / 4)]),
            Marker::Diamond => Some(vec![(0, -t), (t, 0), (0, t), (-t, 0)]),
        }
    }

    /// The outline closed for drawing: a filled polygon, or the stroked path around it.
    fn closed(self, r: i32) -> Option<Vec<(i32, i32)>> {
        let mut points = self.outline(r)?;
        points.push(points[0]);
        Some(points)
    }
}

/// Draws `marker` at each of `points` on `ch`, `r` pixels in radius.
pub(crate) fn draw_markers(
    ch: &mut Chart<'_>,
    points: impl IntoIterator<Item = (f64, f64)>,
    marker: Marker,
    r: i32,
    style: ShapeStyle,
) -> Result<()> {
    let points = points.into_iter();
    match marker.closed(r) {
        None => ch
            .draw_series(points.map(|p| Circle::new(p, r, style)))
            .map(|_| ()),
        Some(outline) if style.filled => ch
            .draw_series(points.map(|p| EmptyElement::at(p) + Polygon::new(outline.clone(), style)))
            .map(|_| ()),
        Some(outline) => ch
            .draw_series(
                points.map(|p| EmptyElement::at(p) + PathElement::new(outline.clone(), style)),
            )
            .map(|_| ()),
    }
    .plot()
}

/// Draws `marker` centred at the pixel `at` of `area` (legend glyphs).
pub(crate) fn draw_marker_at(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    at: (i32, i32),
    marker: Marker,
    r: i32,
    style: ShapeStyle,
) -> Result<()> {
    let shift = |o: Vec<(i32, i32)>| -> Vec<(i32, i32)> {
        o.into_iter().map(|(x, y)| (at.0 + x, at.1 + y)).collect()
    };
    match marker.closed(r) {
        None => area.draw(&Circle::new(at, r, style)),
        Some(o) if style.filled => area.draw(&Polygon::new(shift(o), style)),
        Some(o) => area.draw(&PathElement::new(shift(o), style)),
    }
    .plot()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shape_but_the_circle_has_a_closed_outline_inside_its_box() {
        for m in Marker::OTHERS {
            let pts = m.outline(6).unwrap();
            assert!(pts.len() >= 3, "{m:?}");
            assert!(
                pts.iter().all(|&(x, y)| x.abs() <= 8 && y.abs() <= 8),
                "{m:?}"
            );
        }
        assert_eq!(Marker::Circle.outline(6), None);
    }
}
