//! The colours of every figure: the Okabe–Ito palette (distinguishable under the common
//! colour-vision deficiencies), one fixed colour and marker per model name so that a model
//! looks the same in every figure, references drawn dashed, and a viridis ramp for heatmaps.

use plotters::style::RGBColor;

use super::marker::Marker;

use crate::diagnostics::SIMULATOR;
use crate::pipeline::NO_CHANGE;
use crate::references::{SIM_BLIND, SIM_CANONICAL, SIM_NEAREST, SIM_TRUE};

/// Okabe–Ito: black, orange, sky blue, bluish green, yellow, blue, vermillion, reddish
/// purple.
pub(crate) const OKABE_ITO: [RGBColor; 8] = [
    RGBColor(0, 0, 0),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 158, 115),
    RGBColor(240, 228, 66),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(204, 121, 167),
];

/// Neutral grey (the no-change reference, "not evaluated" cells).
pub(crate) const GREY: RGBColor = RGBColor(153, 153, 153);

/// Paul Tol's "muted" colours, also colour-blind safe, for the ablations and for model names
/// without a fixed colour.
const MUTED: [RGBColor; 9] = [
    RGBColor(204, 102, 119),
    RGBColor(51, 34, 136),
    RGBColor(221, 204, 119),
    RGBColor(17, 119, 51),
    RGBColor(136, 204, 238),
    RGBColor(136, 34, 85),
    RGBColor(68, 170, 153),
    RGBColor(153, 153, 51),
    RGBColor(170, 68, 153),
];

/// The ablation and variant rows of the shipped profiles, each with its own muted colour
/// and marker pair, never the main models' circle (the `ablate` report draws eleven models
/// at once).
const ABLATIONS: [(&str, usize, Marker); 11] = [
    ("graphop-decoded", 0, Marker::Square),
    ("graphop-frozen", 0, Marker::Diamond),
    ("graphop-no-low-rank", 1, Marker::Triangle),
    ("graphop-no-graph-term", 2, Marker::Diamond),
    ("graphop-no-basis-norm", 3, Marker::Square),
    ("graphop-no-paired-loss", 4, Marker::Triangle),
    ("graphop-no-operator", 5, Marker::Diamond),
    ("graphop-blind-operator", 6, Marker::Square),
    ("graphop-encoder-no-simnorm", 7, Marker::Triangle),
    ("graphop-leak-static", 8, Marker::Diamond),
    ("graphop-rank-4", 5, Marker::Square),
];

/// How a name is drawn: its colour, its marker and whether it is a reference (dashed line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Ink {
    /// The colour.
    pub color: RGBColor,
    /// The shape of its points.
    pub marker: Marker,
    /// Drawn dashed: a reference rather than a learned model.
    pub dashed: bool,
}

impl Ink {
    /// A solid line with circles in `color` (series that are not models).
    pub(crate) fn line(color: RGBColor) -> Ink {
        Ink {
            color,
            marker: Marker::Circle,
            dashed: false,
        }
    }
}

/// The fixed ink of a model or reference name: the main models and references a circle in
/// their Okabe–Ito colour, the shipped ablations their entry of [`ABLATIONS`]; any other
/// name a colour of [`MUTED`] and a non-circle marker chosen by a hash of the name (the same
/// in every figure and run).
pub(crate) fn ink(name: &str) -> Ink {
    let [
        _black,
        orange,
        sky,
        green,
        _yellow,
        blue,
        vermillion,
        purple,
    ] = OKABE_ITO;
    let fixed = match name {
        "graphop" => Some((vermillion, false)),
        "gnn" => Some((blue, false)),
        "mlp" => Some((green, false)),
        "mlp-context" => Some((purple, false)),
        SIM_BLIND | SIMULATOR => Some((OKABE_ITO[0], true)),
        NO_CHANGE => Some((GREY, true)),
        SIM_NEAREST => Some((sky, true)),
        SIM_CANONICAL => Some((orange, true)),
        SIM_TRUE => Some((OKABE_ITO[4], true)),
        _ => None,
    };
    if let Some((color, dashed)) = fixed {
        let marker = Marker::Circle;
        return Ink {
            color,
            marker,
            dashed,
        };
    }
    if let Some(&(_, c, marker)) = ABLATIONS.iter().find(|a| a.0 == name) {
        let (color, dashed) = (MUTED[c], false);
        return Ink {
            color,
            marker,
            dashed,
        };
    }
    // FNV-1a: stable across runs and platforms, unlike std's hasher.
    let h = name.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    #[allow(clippy::cast_possible_truncation)] // remainders below 9 and 3
    let (c, m) = (
        (h % MUTED.len() as u64) as usize,
        ((h / MUTED.len() as u64) % Marker::OTHERS.len() as u64) as usize,
    );
    Ink {
        color: MUTED[c],
        marker: Marker::OTHERS[m],
        dashed: false,
    }
}

/// The `i`-th colour of a figure whose series are not models (quantities): Okabe–Ito
/// without black and yellow, which are kept for references and read poorly on white.
pub(crate) fn series(i: usize) -> RGBColor {
    const SERIES: [usize; 6] = [6, 5, 3, 7, 1, 2];
    OKABE_ITO[SERIES[i % SERIES.len()]]
}

/// Viridis (perceptually uniform, colour-blind safe) at `t` in `[0, 1]`, interpolated
/// linearly between nine of its samples.
pub(crate) fn viridis(t: f64) -> RGBColor {
    const V: [(u8, u8, u8); 9] = [
        (68, 1, 84),
        (71, 44, 122),
        (59, 82, 139),
        (44, 114, 142),
        (33, 145, 140),
        (40, 174, 128),
        (94, 201, 98),
        (173, 220, 48),
        (253, 231, 37),
    ];
    let x = t.clamp(0.0, 1.0) * (V.len() - 1) as f64;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in 0..=8
    let i = (x.floor() as usize).min(V.len() - 2);
    let f = x - i as f64;
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)] // in 0..=255
    let mix = |a: u8, b: u8| (f64::from(a) + (f64::from(b) - f64::from(a)) * f).round() as u8;
    let (a, b) = (V[i], V[i + 1]);
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_known_name_has_its_own_colour() {
        let names = [
            "graphop",
            "gnn",
            "mlp",
            "mlp-context",
            SIM_BLIND,
            NO_CHANGE,
            SIM_NEAREST,
            SIM_CANONICAL,
            SIM_TRUE,
        ];
        for (i, a) in names.iter().enumerate() {
            for b in &names[i + 1..] {
                assert_ne!(ink(a).color, ink(b).color, "{a} and {b}");
            }
        }
        assert!(!ink("graphop").dashed && ink(SIM_BLIND).dashed);
        assert_eq!(ink("graphop-rank-4"), ink("graphop-rank-4"));
        assert_ne!(ink("graphop-rank-4").marker, Marker::Circle);
    }

    /// Every model of every shipped profile (the `ablate` report draws eleven at once) and
    /// every reference looks different from every other: colour, marker or dash.
    #[test]
    fn every_shipped_model_has_its_own_ink() {
        let root = crate::test_root();
        let mut names: Vec<String> = [SIM_BLIND, NO_CHANGE, SIM_NEAREST, SIM_CANONICAL, SIM_TRUE]
            .map(String::from)
            .to_vec();
        for p in ["smoke", "quick", "standard", "ablate", "paper"] {
            let path = root.join(format!("data/profiles/{p}.toml"));
            let profile = crate::profile::Profile::load(&path).unwrap();
            names.extend(profile.models.iter().map(|m| m.name.clone()));
        }
        names.sort();
        names.dedup();
        for (i, a) in names.iter().enumerate() {
            for b in &names[i + 1..] {
                assert_ne!(ink(a), ink(b), "{a} and {b} look the same");
            }
        }
    }

    #[test]
    fn viridis_runs_dark_to_light() {
        assert_eq!(viridis(0.0), RGBColor(68, 1, 84));
        assert_eq!(viridis(1.0), RGBColor(253, 231, 37));
        let lum =
            |c: RGBColor| 0.3 * f64::from(c.0) + 0.59 * f64::from(c.1) + 0.11 * f64::from(c.2);
        assert!(
            (0..10)
                .all(|i| lum(viridis(f64::from(i) / 10.0)) < lum(viridis(f64::from(i + 1) / 10.0)))
        );
    }
}
