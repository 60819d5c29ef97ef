//! Whether a figure's text reads: no two labels (ticks, titles, legend entries) drawn over
//! each other, none cut by the canvas edge.
//!
//! A label's box is estimated from its SVG attributes alone, without a font: width
//! [`EM_PER_CHAR`] × font size per character (the mean advance of DejaVu Sans, the font
//! the PNGs are rendered with, over digits and lower-case letters), height one font size
//! from 0.76 em above the baseline to 0.24 em below it, placed by `text-anchor`, `dy`
//! (`em`, `ex` = 0.5 em, or pixels) and a `rotate(a, cx, cy)` transform.

use std::fmt;

use crate::error::{Result, ResultExt as _, bail};

/// Estimated advance per character, in font sizes.
pub const EM_PER_CHAR: f64 = 0.6;

/// One text element of an SVG and its estimated box (pixels, y down).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelBox {
    /// The text.
    pub text: String,
    /// Left edge.
    pub x0: f64,
    /// Top edge.
    pub y0: f64,
    /// Right edge.
    pub x1: f64,
    /// Bottom edge.
    pub y1: f64,
}

impl LabelBox {
    fn intersects(&self, o: &LabelBox) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
}

impl fmt::Display for LabelBox {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:?} at [{:.1}, {:.1}]×[{:.1}, {:.1}]",
            self.text, self.x0, self.x1, self.y0, self.y1
        )
    }
}

/// The estimated box of every non-empty `<text>` element of `svg`.
pub fn label_boxes(svg: &str) -> Result<Vec<LabelBox>> {
    let doc = roxmltree::Document::parse(svg)?;
    let mut out = Vec::new();
    for node in doc.descendants().filter(|n| n.has_tag_name("text")) {
        let text: String = node
            .descendants()
            .filter(|n| n.is_text())
            .filter_map(|n| n.text())
            .collect::<String>()
            .trim()
            .to_string();
        if text.is_empty() {
            continue;
        }
        let line = doc.text_pos_at(node.range().start).row;
        let b = estimate(&node, text).with_context(|| format!("<text> on line {line}"))?;
        out.push(b);
    }
    Ok(out)
}

fn number(node: &roxmltree::Node, name: &str, default: Option<f64>) -> Result<f64> {
    match (node.attribute(name), default) {
        (Some(v), _) => v
            .trim()
            .parse()
            .with_context(|| format!("attribute {name}={v:?}")),
        (None, Some(d)) => Ok(d),
        (None, None) => bail!("no attribute {name}"),
    }
}

/// `dy` in pixels for font size `size`.
fn offset(dy: &str, size: f64) -> Result<f64> {
    let dy = dy.trim();
    let (v, unit) = if let Some(v) = dy.strip_suffix("em") {
        (v, size)
    } else if let Some(v) = dy.strip_suffix("ex") {
        (v, size / 2.0)
    } else {
        (dy.strip_suffix("px").unwrap_or(dy), 1.0)
    };
    Ok(v.trim()
        .parse::<f64>()
        .with_context(|| format!("attribute dy={dy:?}"))?
        * unit)
}

fn estimate(node: &roxmltree::Node, text: String) -> Result<LabelBox> {
    let (x, y) = (number(node, "x", Some(0.0))?, number(node, "y", Some(0.0))?);
    let size = number(node, "font-size", None)?;
    let baseline = y + offset(node.attribute("dy").unwrap_or("0"), size)?;
    #[allow(clippy::cast_precision_loss)] // label lengths are small
    let w = EM_PER_CHAR * size * text.chars().count() as f64;
    let x0 = match node.attribute("text-anchor").unwrap_or("start") {
        "start" => x,
        "middle" => x - w / 2.0,
        "end" => x - w,
        other => bail!("text-anchor={other:?}"),
    };
    let (y0, y1) = (baseline - 0.76 * size, baseline + 0.24 * size);
    let corners = [(x0, y0), (x0 + w, y0), (x0, y1), (x0 + w, y1)];
    let corners = match node.attribute("transform") {
        None => corners,
        Some(t) => {
            let (a, cx, cy) = rotation(t)?;
            let (s, c) = a.to_radians().sin_cos();
            corners.map(|(px, py)| {
                let (dx, dy) = (px - cx, py - cy);
                (cx + c * dx - s * dy, cy + s * dx + c * dy)
            })
        }
    };
    let xs = corners.map(|p| p.0);
    let ys = corners.map(|p| p.1);
    Ok(LabelBox {
        text,
        x0: xs.into_iter().fold(f64::INFINITY, f64::min),
        x1: xs.into_iter().fold(f64::NEG_INFINITY, f64::max),
        y0: ys.into_iter().fold(f64::INFINITY, f64::min),
        y1: ys.into_iter().fold(f64::NEG_INFINITY, f64::max),
    })
}

/// `(angle in degrees, cx, cy)` of `rotate(a, cx, cy)` or `rotate(a)`.
fn rotation(t: &str) -> Result<(f64, f64, f64)> {
    let inner = t
        .trim()
        .strip_prefix("rotate(")
        .and_then(|r| r.strip_suffix(')'))
        .with_context(|| format!("transform={t:?} is not a rotation"))?;
    let v: Vec<f64> = inner
        .split([',', ' '])
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("transform={t:?}"))?;
    match v[..] {
        [a] => Ok((a, 0.0, 0.0)),
        [a, cx, cy] => Ok((a, cx, cy)),
        _ => bail!("transform={t:?}: rotate takes 1 or 3 numbers"),
    }
}

/// What does not read in `svg`: every pair of labels whose boxes intersect and every label
/// that leaves the canvas (the root's `width` × `height`), one message each.
pub fn label_problems(svg: &str) -> Result<Vec<String>> {
    let boxes = label_boxes(svg)?;
    let doc = roxmltree::Document::parse(svg)?;
    let root = doc.root_element();
    let (w, h) = (
        number(&root, "width", None)?,
        number(&root, "height", None)?,
    );
    let mut out = Vec::new();
    for (i, a) in boxes.iter().enumerate() {
        if a.x0 < -0.5 || a.y0 < -0.5 || a.x1 > w + 0.5 || a.y1 > h + 0.5 {
            out.push(format!("{a} leaves the {w}×{h} canvas"));
        }
        for b in &boxes[i + 1..] {
            if a.intersects(b) {
                out.push(format!("{a} overlaps {b}"));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn svg(body: &str) -> String {
        format!(r#"<svg width="200" height="100" xmlns="http://www.w3.org/2000/svg">{body}</svg>"#)
    }

    #[test]
    fn boxes_follow_anchor_baseline_and_rotation() {
        let s = svg(concat!(
            r#"<text x="100" y="10" dy="0.76em" text-anchor="middle" font-size="10">abcd</text>"#,
            r#"<text x="50" y="50" dy="0.76em" text-anchor="middle" font-size="10" "#,
            r#"transform="rotate(270, 50, 50)">abcd</text>"#
        ));
        let b = label_boxes(&s).unwrap();
        let r = |v: f64| (v * 1e6).round() / 1e6;
        assert_eq!((r(b[0].x0), r(b[0].x1)), (88.0, 112.0));
        assert_eq!((r(b[0].y0), r(b[0].y1)), (10.0, 20.0));
        // Rotated a quarter turn: 24 px tall, 10 px wide, to the right of the anchor.
        assert_eq!((r(b[1].y0), r(b[1].y1)), (38.0, 62.0));
        assert_eq!((r(b[1].x0), r(b[1].x1)), (50.0, 60.0));
    }

    #[test]
    fn neighbours_that_touch_pass_and_overlaps_and_clipping_fail() {
        let ok = svg(concat!(
            r#"<text x="10" y="10" font-size="10" dy="0.76em">0.1</text>"#,
            r#"<text x="10" y="20" font-size="10" dy="0.76em">0.2</text>"#
        ));
        assert_eq!(label_problems(&ok).unwrap(), Vec::<String>::new());
        let bad = svg(concat!(
            r#"<text x="10" y="10" font-size="10" dy="0.76em">0.0100000001</text>"#,
            r#"<text x="60" y="15" font-size="10" dy="0.76em">0.02</text>"#,
            r#"<text x="190" y="50" font-size="10">right</text>"#
        ));
        let p = label_problems(&bad).unwrap();
        assert_eq!(p.len(), 2, "{p:?}");
        assert!(
            p[0].contains("overlaps") && p[1].contains("leaves"),
            "{p:?}"
        );
    }

    #[test]
    fn unreadable_attributes_are_errors() {
        let e = label_boxes(&svg(r#"<text x="a" font-size="10">x</text>"#)).unwrap_err();
        assert!(e.chain().contains("attribute x=\"a\""), "{}", e.chain());
        let e = label_boxes(&svg(
            r#"<text font-size="10" transform="scale(2)">x</text>"#,
        ))
        .unwrap_err();
        assert!(e.chain().contains("not a rotation"), "{}", e.chain());
    }
}
