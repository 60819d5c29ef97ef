//! Axis ranges, tick positions and tick labels of every figure.
//!
//! Log axes tick at 1, 2 and 5 times the powers of ten (fewer when the range spans many
//! decades: every power of ten, then every second, fifth, … one); linear axes tick every
//! 1, 2 or 5 times a power of ten. Both ranges end on a tick, so every axis is labelled at
//! its ends. Tick values are built from an integer mantissa and exponent and labelled by the
//! shortest decimal that reads back as the value (`0.01`, `2e-4`), never a float's
//! rounding residue such as `0.0100000001`.

/// The most ticks an axis gets.
pub(crate) const MAX_TICKS: usize = 7;

/// An axis: its range (ending on ticks) and its ticks in increasing order.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    /// Lower end of the drawn range.
    pub lo: f64,
    /// Upper end of the drawn range.
    pub hi: f64,
    /// Tick positions, `lo` and `hi` included.
    pub ticks: Vec<f64>,
}

/// `m · 10^k` rounded once (`10^|k|` is exact for the exponents of any plotted value).
fn scaled(m: f64, k: i32) -> f64 {
    if k >= 0 {
        m * 10f64.powi(k)
    } else {
        m / 10f64.powi(-k)
    }
}

/// A log axis over the positive finite `values` padded by 15 % (`[1e-3, 1]` without
/// one): the 1-2-5 ticks inside, or powers of ten every `step` decades when those would
/// be more than [`MAX_TICKS`]; a range too narrow for two 1-2-5 ticks is widened to the
/// nearest ones.
pub(crate) fn log_axis(values: impl IntoIterator<Item = f64>) -> Axis {
    let v: Vec<f64> = values
        .into_iter()
        .filter(|v| *v > 0.0 && v.is_finite())
        .collect();
    let (lo, hi) = if v.is_empty() {
        (1e-3, 1.0)
    } else {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(0.0_f64, f64::max);
        (lo / 1.15, hi * 1.15)
    };
    #[allow(clippy::cast_possible_truncation)] // a finite f64's decade fits i32
    let (k0, k1) = (lo.log10().floor() as i32 - 1, hi.log10().ceil() as i32 + 1);
    let candidates = |mantissas: &[f64], step: i32| -> Vec<f64> {
        (k0..=k1)
            .filter(|k| k.rem_euclid(step) == 0)
            .flat_map(|k| mantissas.iter().map(move |&m| scaled(m, k)))
            .collect()
    };
    let fine = candidates(&[1.0, 2.0, 5.0], 1);
    let inside =
        |c: &[f64]| -> Vec<f64> { c.iter().copied().filter(|t| *t >= lo && *t <= hi).collect() };
    let ticks = inside(&fine);
    if ticks.len() < 2 {
        return snapped(&fine, lo, hi);
    }
    if ticks.len() <= MAX_TICKS {
        return Axis { lo, hi, ticks };
    }
    let mut step = 1;
    loop {
        let ticks = inside(&candidates(&[1.0], step));
        if ticks.len() <= MAX_TICKS {
            return Axis { lo, hi, ticks };
        }
        step += 1;
    }
}

/// The axis from the last candidate at or below `lo` to the first at or above `hi`.
fn snapped(candidates: &[f64], lo: f64, hi: f64) -> Axis {
    let a = candidates
        .iter()
        .copied()
        .filter(|c| *c <= lo)
        .fold(candidates[0], f64::max);
    let b = candidates
        .iter()
        .copied()
        .filter(|c| *c >= hi)
        .fold(candidates[candidates.len() - 1], f64::min);
    Axis {
        lo: a,
        hi: b,
        ticks: candidates
            .iter()
            .copied()
            .filter(|c| *c >= a && *c <= b)
            .collect(),
    }
}

/// A linear axis over the finite `values` padded by 5 % of the span (`[0, 1]` without
/// one), ticked by [`linear_ticks`].
pub(crate) fn linear_axis(values: impl IntoIterator<Item = f64>) -> Axis {
    let v: Vec<f64> = values.into_iter().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return linear_ticks(0.0, 1.0);
    }
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.05).max(1e-3 * lo.abs().max(hi.abs()).max(1.0));
    linear_ticks(lo - pad, hi + pad)
}

/// The axis `[lo, hi]` with ticks every 1, 2 or 5 times a power of ten inside it, the
/// finest spacing that gives at most [`MAX_TICKS`].
pub(crate) fn linear_ticks(lo: f64, hi: f64) -> Axis {
    #[allow(clippy::cast_precision_loss, clippy::cast_possible_truncation)] // small counts
    let mut k = ((hi - lo).max(1e-12) / MAX_TICKS as f64).log10().floor() as i32;
    loop {
        for step in [1.0, 2.0, 5.0].map(|m| scaled(m, k)) {
            #[allow(clippy::cast_possible_truncation)] // at most (hi - lo) / step + 1 ticks
            let (i0, i1) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
            if i1 - i0 < MAX_TICKS as i64 {
                #[allow(clippy::cast_precision_loss)] // |i| < 2^53
                let ticks = (i0..=i1).map(|i| clean(i as f64 * step)).collect();
                return Axis { lo, hi, ticks };
            }
        }
        k += 1;
    }
}

/// `v` with the residue of a product of decimals removed (`3 · 0.1` becomes `0.3`).
fn clean(v: f64) -> f64 {
    tick_label(v).parse().unwrap_or(v)
}

/// The shortest decimal that reads back as `v` to 9 significant digits: plain notation for
/// magnitudes in `[1e-3, 1e5)` (`0.002`, `250`), else scientific (`2e-4`, `1.5e6`); `0`
/// for zero.
pub(crate) fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return if v.is_finite() {
            "0".into()
        } else {
            format!("{v}")
        };
    }
    let close = |s: &str| {
        s.parse::<f64>()
            .is_ok_and(|r| (r - v).abs() <= 1e-9 * v.abs())
    };
    let plain = (1e-3..1e5).contains(&v.abs());
    for p in 0..=12 {
        let s = if plain {
            format!("{v:.p$}")
        } else {
            format!("{v:.p$e}")
        };
        if close(&s) {
            return s;
        }
    }
    format!("{v:e}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn log_ticks_are_one_two_five_with_short_labels() {
        let a = log_axis([0.012, 0.3]);
        let labels: Vec<String> = a.ticks.iter().map(|t| tick_label(*t)).collect();
        assert_eq!(labels, ["0.02", "0.05", "0.1", "0.2"]);
        // Too narrow for two ticks inside: widened to the neighbouring ones.
        let b = log_axis([0.21, 0.35]);
        assert_eq!((b.lo, b.hi, b.ticks.len()), (0.1, 0.5, 3));
    }

    #[test]
    fn wide_log_ranges_tick_at_powers_of_ten() {
        let a = log_axis([3e-9, 0.7]);
        let labels: Vec<String> = a.ticks.iter().map(|t| tick_label(*t)).collect();
        assert_eq!(labels, ["1e-8", "1e-6", "1e-4", "0.01"]);
    }

    #[test]
    fn linear_ticks_are_round() {
        let a = linear_axis([0.62, 1.41]);
        let labels: Vec<String> = a.ticks.iter().map(|t| tick_label(*t)).collect();
        assert_eq!(labels, ["0.6", "0.8", "1", "1.2", "1.4"]);
        let c = linear_ticks(-1.05, 1.05);
        let labels: Vec<String> = c.ticks.iter().map(|t| tick_label(*t)).collect();
        assert_eq!(labels, ["-1", "-0.5", "0", "0.5", "1"]);
    }

    #[test]
    fn labels_drop_float_residue() {
        assert_eq!(tick_label(0.1 * 0.1), "0.01");
        assert_eq!(tick_label(1.0000000000000002e-6), "1e-6");
        assert_eq!(tick_label(0.30000000000000004), "0.3");
        assert_eq!(tick_label(2000.0), "2000");
        assert_eq!(tick_label(-0.5), "-0.5");
        assert_eq!(tick_label(1.5e6), "1.5e6");
    }

    proptest! {
        #[test]
        fn log_axes_cover_their_values(a in -12.0f64..6.0, span in 0.0f64..14.0) {
            let (lo, hi) = (10f64.powf(a), 10f64.powf(a + span));
            let axis = log_axis([lo, hi]);
            prop_assert!(axis.lo <= lo && axis.hi >= hi);
            prop_assert!(axis.ticks.len() >= 2 && axis.ticks.len() <= MAX_TICKS);
            prop_assert!(axis.ticks.windows(2).all(|w| w[0] < w[1]));
            for t in &axis.ticks {
                prop_assert!(tick_label(*t).len() <= 5, "{}", tick_label(*t));
            }
        }

        #[test]
        fn linear_axes_cover_their_values(a in -1e4f64..1e4, span in 1e-6f64..1e4) {
            let axis = linear_axis([a, a + span]);
            prop_assert!(axis.lo <= a && axis.hi >= a + span);
            prop_assert!(axis.ticks.len() >= 2 && axis.ticks.len() <= MAX_TICKS);
            prop_assert!(axis.ticks.windows(2).all(|w| w[0] < w[1]));
        }
    }
}
