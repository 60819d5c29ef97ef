//! Finite-difference Jacobians and their convergence checks.

use faer::Mat;

use crate::error::{Result, ensure};

/// Central, forward and backward difference Jacobians of `f` at `x` (columns per coordinate,
/// the increment form `∂(f(x) − x)/∂x` when `increment`), with steps `h_i = rel·max(1, |x_i|)`.
pub(super) struct Differences {
    pub(super) central: Mat<f64>,
    forward: Mat<f64>,
    backward: Mat<f64>,
}

pub(super) fn differences(
    x: &[f64],
    rel: f64,
    increment: bool,
    mut f: impl FnMut(&[Vec<f64>]) -> Result<Vec<Vec<f64>>>,
) -> Result<Differences> {
    let n = x.len();
    let mut points = vec![x.to_vec()];
    let steps: Vec<f64> = x.iter().map(|v| rel * v.abs().max(1.0)).collect();
    for i in 0..n {
        for sign in [1.0, -1.0] {
            let mut p = x.to_vec();
            p[i] += sign * steps[i];
            points.push(p);
        }
    }
    let values = f(&points)?;
    ensure!(
        values.len() == points.len(),
        "transition returned {} states for {} inputs",
        values.len(),
        points.len()
    );
    let m = values[0].len();
    ensure!(m == n, "transition maps {n} coordinates to {m}");
    let (mut central, mut forward, mut backward) = (
        Mat::<f64>::zeros(n, n),
        Mat::<f64>::zeros(n, n),
        Mat::<f64>::zeros(n, n),
    );
    for i in 0..n {
        let (plus, minus) = (&values[1 + 2 * i], &values[2 + 2 * i]);
        let id = |r: usize| if increment && r == i { 1.0 } else { 0.0 };
        for r in 0..n {
            central[(r, i)] = (plus[r] - minus[r]) / (2.0 * steps[i]) - id(r);
            forward[(r, i)] = (plus[r] - values[0][r]) / steps[i] - id(r);
            backward[(r, i)] = (values[0][r] - minus[r]) / steps[i] - id(r);
        }
    }
    Ok(Differences {
        central,
        forward,
        backward,
    })
}

/// Sanity measures of a finite-difference Jacobian: the relative change when the step grows
/// by [`STEP_RATIO`](super::STEP_RATIO), and the forward–backward asymmetry `‖J_f − J_b‖ / (2‖J_c‖)` (large at
/// kinks such as contact changes).
pub(super) fn fd_checks(fine: &Differences, coarse: &Differences) -> (f64, f64) {
    let norm = fine.central.norm_l2().max(f64::MIN_POSITIVE);
    let diff = |a: &Mat<f64>, b: &Mat<f64>| (a - b).norm_l2();
    (
        diff(&fine.central, &coarse.central) / norm,
        diff(&fine.forward, &fine.backward) / (2.0 * norm),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn central_differences_of_a_known_map() {
        // f(x) = x + (x0 x1, sin x1): increment Jacobian [[x1, x0], [0, cos x1]].
        let x = [0.7, -1.3];
        let f = |p: &[Vec<f64>]| -> Result<Vec<Vec<f64>>> {
            Ok(p.iter()
                .map(|v| vec![v[0] + v[0] * v[1], v[1] + v[1].sin()])
                .collect())
        };
        let fine = differences(&x, 1e-6, true, f).unwrap();
        let coarse = differences(&x, 1e-5, true, f).unwrap();
        let want = [[x[1], x[0]], [0.0, x[1].cos()]];
        for (r, row) in want.iter().enumerate() {
            for (c, w) in row.iter().enumerate() {
                assert!((fine.central[(r, c)] - w).abs() < 1e-8);
            }
        }
        let (step, asym) = fd_checks(&fine, &coarse);
        assert!(step < 1e-6 && asym < 1e-5, "{step} {asym}");
        // A kink (|x|) shows up as forward-backward asymmetry.
        let kink = |p: &[Vec<f64>]| -> Result<Vec<Vec<f64>>> {
            Ok(p.iter().map(|v| vec![v[0].abs(), v[1]]).collect())
        };
        let k = differences(&[0.0, 1.0], 1e-6, false, kink).unwrap();
        let (_, asym) = fd_checks(&k, &k);
        assert!(asym > 0.4, "{asym}");
    }
}
