//! Evaluation metrics shared by every model: open-loop H-step prediction error, the
//! interquartile mean and stratified-bootstrap confidence intervals (the rliable convention).
//! All are pure functions over arrays.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::SplitsError;

/// The prediction horizons the benchmark reports.
pub const HORIZONS: [usize; 4] = [1, 5, 10, 25];

/// The gymnasium v5 observation of Hopper, Walker2d and HalfCheetah (default settings): `qpos`
/// without its first entry (the root x position), then `qvel`.
pub fn gym_observation(qpos: &[f64], qvel: &[f64]) -> Vec<f64> {
    qpos.iter().skip(1).chain(qvel).copied().collect()
}

/// Open-loop rollouts: `rollouts × steps × dims` values, row-major, where step `h - 1` holds the
/// state `h` steps after the rollout's start state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rollouts<'a> {
    data: &'a [f64],
    rollouts: usize,
    steps: usize,
    dims: usize,
}

impl<'a> Rollouts<'a> {
    /// Wraps `data` of shape `rollouts × steps × dims`.
    pub fn new(
        data: &'a [f64],
        rollouts: usize,
        steps: usize,
        dims: usize,
    ) -> Result<Rollouts<'a>, SplitsError> {
        if rollouts
            .checked_mul(steps)
            .and_then(|v| v.checked_mul(dims))
            != Some(data.len())
        {
            return Err(SplitsError::Shape(format!(
                "{} values for {rollouts} rollouts × {steps} steps × {dims} dims",
                data.len()
            )));
        }
        Ok(Rollouts {
            data,
            rollouts,
            steps,
            dims,
        })
    }

    fn state(&self, rollout: usize, step: usize) -> &[f64] {
        let start = (rollout * self.steps + step) * self.dims;
        &self.data[start..start + self.dims]
    }
}

/// The H-step error at one horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HorizonError {
    /// The horizon `H`.
    pub horizon: usize,
    /// `1/(R·D) · Σ_r Σ_d ((pred[r, H-1, d] - true[r, H-1, d]) / std_d)²`: the mean squared
    /// error of the state `H` steps ahead, each dimension divided by its training-split std.
    pub nmse: f64,
}

/// Open-loop H-step prediction errors of predicted against true rollouts (both in the
/// gymnasium observation layout, see [`gym_observation`]), each dimension divided by its
/// training-split std (e.g. [`crate::Normalizer::scales`]), at each of `horizons`
/// (typically [`HORIZONS`]).
pub fn h_step_errors(
    predicted: &Rollouts<'_>,
    truth: &Rollouts<'_>,
    std: &[f64],
    horizons: &[usize],
) -> Result<Vec<HorizonError>, SplitsError> {
    if (predicted.rollouts, predicted.steps, predicted.dims)
        != (truth.rollouts, truth.steps, truth.dims)
    {
        return Err(SplitsError::Shape(format!(
            "predicted {}×{}×{} vs true {}×{}×{}",
            predicted.rollouts,
            predicted.steps,
            predicted.dims,
            truth.rollouts,
            truth.steps,
            truth.dims
        )));
    }
    if std.len() != truth.dims {
        return Err(SplitsError::Shape(format!(
            "{} stds for {} dims",
            std.len(),
            truth.dims
        )));
    }
    if let Some(s) = std.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
        return Err(SplitsError::Argument {
            name: "std",
            message: format!("every std must be finite and positive, got {s}"),
        });
    }
    if truth.rollouts == 0 || truth.dims == 0 {
        return Err(SplitsError::Empty("rollouts"));
    }
    horizons
        .iter()
        .map(|&h| {
            if h == 0 || h > truth.steps {
                return Err(SplitsError::Argument {
                    name: "horizons",
                    message: format!("horizon {h} outside 1..={}", truth.steps),
                });
            }
            let mut sum = 0.0;
            for r in 0..truth.rollouts {
                for ((p, t), s) in predicted
                    .state(r, h - 1)
                    .iter()
                    .zip(truth.state(r, h - 1))
                    .zip(std)
                {
                    let e = (p - t) / s;
                    sum += e * e;
                }
            }
            let nmse = sum / (truth.rollouts * truth.dims) as f64;
            if !nmse.is_finite() {
                return Err(SplitsError::NonFinite(format!(
                    "H={h} error is {nmse} (a prediction diverged)"
                )));
            }
            Ok(HorizonError { horizon: h, nmse })
        })
        .collect()
}

/// Sorted copy of finite values, or an error naming `what`.
fn sorted_finite(values: &[f64], what: &'static str) -> Result<Vec<f64>, SplitsError> {
    if values.is_empty() {
        return Err(SplitsError::Empty(what));
    }
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(SplitsError::NonFinite(format!("{v} in the {what}")));
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    Ok(sorted)
}

fn iqm_of_sorted(sorted: &[f64]) -> f64 {
    let cut = sorted.len() / 4;
    let middle = &sorted[cut..sorted.len() - cut];
    middle.iter().sum::<f64>() / middle.len() as f64
}

/// The interquartile mean: the mean of the values left after removing `floor(n / 4)` of the
/// smallest and as many of the largest (`scipy.stats.trim_mean(x, 0.25)`, as rliable computes
/// it).
pub fn iqm(values: &[f64]) -> Result<f64, SplitsError> {
    Ok(iqm_of_sorted(&sorted_finite(values, "IQM input")?))
}

/// `q`-quantile of sorted values by linear interpolation between order statistics (numpy's
/// default `linear` method).
fn quantile_of_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// A point estimate with a percentile bootstrap confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConfidenceInterval {
    /// The statistic on the original data.
    pub point: f64,
    /// Lower end of the interval.
    pub lo: f64,
    /// Upper end of the interval.
    pub hi: f64,
    /// The confidence level, e.g. 0.95.
    pub level: f64,
}

/// Stratified-bootstrap confidence interval of `statistic` over pooled strata (the rliable
/// convention): each replicate resamples, with replacement, as many values as each stratum has
/// from within that stratum, pools them, and applies `statistic`; the interval is the
/// `(1 - level) / 2` and `(1 + level) / 2` percentiles of `replicates` replicates. The
/// benchmark's strata are the morphologies (rliable's tasks) and the values within a stratum
/// the runs (seeds).
pub fn stratified_bootstrap(
    strata: &[Vec<f64>],
    statistic: impl Fn(&[f64]) -> f64,
    replicates: usize,
    level: f64,
    seed: u64,
) -> Result<ConfidenceInterval, SplitsError> {
    if strata.is_empty() {
        return Err(SplitsError::Empty("strata"));
    }
    for stratum in strata {
        sorted_finite(stratum, "stratum")?;
    }
    if replicates < 2 {
        return Err(SplitsError::Argument {
            name: "replicates",
            message: format!("needs at least 2, got {replicates}"),
        });
    }
    if !(level > 0.0 && level < 1.0) {
        return Err(SplitsError::Argument {
            name: "level",
            message: format!("must lie in (0, 1), got {level}"),
        });
    }
    let pooled: Vec<f64> = strata.iter().flatten().copied().collect();
    let point = statistic(&pooled);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sample = Vec::with_capacity(pooled.len());
    let mut stats = Vec::with_capacity(replicates);
    for _ in 0..replicates {
        sample.clear();
        for stratum in strata {
            for _ in 0..stratum.len() {
                sample.push(stratum[rng.random_range(0..stratum.len())]);
            }
        }
        stats.push(statistic(&sample));
    }
    if let Some(bad) = stats.iter().find(|v| !v.is_finite()) {
        return Err(SplitsError::NonFinite(format!(
            "bootstrap replicate statistic {bad}"
        )));
    }
    stats.sort_by(f64::total_cmp);
    let tail = (1.0 - level) / 2.0;
    Ok(ConfidenceInterval {
        point,
        lo: quantile_of_sorted(&stats, tail),
        hi: quantile_of_sorted(&stats, 1.0 - tail),
        level,
    })
}

/// The IQM of the pooled strata with its stratified-bootstrap confidence interval.
pub fn iqm_with_ci(
    strata: &[Vec<f64>],
    replicates: usize,
    level: f64,
    seed: u64,
) -> Result<ConfidenceInterval, SplitsError> {
    stratified_bootstrap(
        strata,
        |values| {
            let mut sorted = values.to_vec();
            sorted.sort_by(f64::total_cmp);
            iqm_of_sorted(&sorted)
        },
        replicates,
        level,
        seed,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand_distr::{Distribution, Normal};
    use std::cell::RefCell;

    #[test]
    fn gym_observation_drops_root_x() {
        assert_eq!(
            gym_observation(&[9.0, 1.0, 2.0], &[3.0, 4.0, 5.0]),
            [1.0, 2.0, 3.0, 4.0, 5.0]
        );
    }

    #[test]
    fn h_step_error_known_values() {
        // 2 rollouts, 3 steps, 2 dims.
        let truth = vec![0.0; 12];
        let mut pred = vec![0.0; 12];
        // Step 2 (H = 3) of rollout 1: errors (2, 4) with stds (1, 2) -> normalized (2, 2).
        pred[(3 + 2) * 2] = 2.0;
        pred[(3 + 2) * 2 + 1] = 4.0;
        let p = Rollouts::new(&pred, 2, 3, 2).unwrap();
        let t = Rollouts::new(&truth, 2, 3, 2).unwrap();
        let e = h_step_errors(&p, &t, &[1.0, 2.0], &[1, 3]).unwrap();
        assert_eq!(
            e[0],
            HorizonError {
                horizon: 1,
                nmse: 0.0
            }
        );
        assert_eq!(
            e[1],
            HorizonError {
                horizon: 3,
                nmse: 8.0 / 4.0
            }
        );
    }

    #[test]
    fn h_step_error_rejects_bad_input() {
        let a = vec![0.0; 12];
        let r = Rollouts::new(&a, 2, 3, 2).unwrap();
        let other = Rollouts::new(&a, 3, 2, 2).unwrap();
        assert!(Rollouts::new(&a, 2, 3, 3).is_err());
        assert!(matches!(
            h_step_errors(&r, &other, &[1.0; 2], &[1]),
            Err(SplitsError::Shape(_))
        ));
        assert!(matches!(
            h_step_errors(&r, &r, &[1.0], &[1]),
            Err(SplitsError::Shape(_))
        ));
        assert!(matches!(
            h_step_errors(&r, &r, &[1.0, 0.0], &[1]),
            Err(SplitsError::Argument { name: "std", .. })
        ));
        assert!(matches!(
            h_step_errors(&r, &r, &[1.0; 2], &[4]),
            Err(SplitsError::Argument {
                name: "horizons",
                ..
            })
        ));
        assert!(matches!(
            h_step_errors(&r, &r, &[1.0; 2], &[0]),
            Err(SplitsError::Argument {
                name: "horizons",
                ..
            })
        ));
        let mut inf = a.clone();
        inf[0] = f64::INFINITY;
        let p = Rollouts::new(&inf, 2, 3, 2).unwrap();
        assert!(matches!(
            h_step_errors(&p, &r, &[1.0; 2], &[1]),
            Err(SplitsError::NonFinite(_))
        ));
    }

    #[test]
    fn iqm_matches_scipy_trim_mean() {
        // scipy.stats.trim_mean(range(20), 0.25) == 9.5
        let v: Vec<f64> = (0..20).map(f64::from).collect();
        assert_eq!(iqm(&v).unwrap(), 9.5);
        // n = 5: one value cut from each end.
        assert_eq!(iqm(&[100.0, 1.0, 2.0, 3.0, -100.0]).unwrap(), 2.0);
        // n < 4: nothing is cut.
        assert_eq!(iqm(&[1.0, 2.0, 6.0]).unwrap(), 3.0);
        assert!(matches!(iqm(&[]), Err(SplitsError::Empty(_))));
        assert!(matches!(
            iqm(&[1.0, f64::NAN]),
            Err(SplitsError::NonFinite(_))
        ));
    }

    #[test]
    fn bootstrap_resamples_within_strata() {
        // Stratum i holds values in [10 i, 10 i + 1): a replicate must hold exactly as many
        // values from each stratum's range as that stratum has.
        let strata: Vec<Vec<f64>> = (0..4)
            .map(|i| {
                (0..(i + 2))
                    .map(|j| 10.0 * i as f64 + 0.1 * j as f64)
                    .collect()
            })
            .collect();
        let ok = RefCell::new(true);
        let ci = stratified_bootstrap(
            &strata,
            |sample| {
                for (i, stratum) in strata.iter().enumerate() {
                    let lo = 10.0 * i as f64;
                    let count = sample
                        .iter()
                        .filter(|v| (lo..lo + 1.0).contains(*v))
                        .count();
                    if count != stratum.len() {
                        *ok.borrow_mut() = false;
                    }
                }
                sample.iter().sum::<f64>() / sample.len() as f64
            },
            200,
            0.95,
            3,
        )
        .unwrap();
        assert!(*ok.borrow());
        assert!(ci.lo <= ci.point && ci.point <= ci.hi);
    }

    #[test]
    fn bootstrap_is_seeded_and_degenerate_data_gives_a_point() {
        let strata: Vec<Vec<f64>> = (0..3)
            .map(|i| (0..9).map(|j| (1.7 * f64::from(i * 9 + j)).sin()).collect())
            .collect();
        let a = iqm_with_ci(&strata, 500, 0.95, 1).unwrap();
        assert_eq!(a, iqm_with_ci(&strata, 500, 0.95, 1).unwrap());
        assert_ne!(a, iqm_with_ci(&strata, 500, 0.95, 2).unwrap());
        let pooled: Vec<f64> = strata.iter().flatten().copied().collect();
        assert_eq!(a.point, iqm(&pooled).unwrap());
        let constant = vec![vec![2.5; 3], vec![2.5; 4]];
        let c = iqm_with_ci(&constant, 100, 0.95, 1).unwrap();
        assert_eq!((c.lo, c.point, c.hi), (2.5, 2.5, 2.5));
        assert!(iqm_with_ci(&[], 100, 0.95, 1).is_err());
        assert!(iqm_with_ci(&[vec![]], 100, 0.95, 1).is_err());
        assert!(iqm_with_ci(&strata, 1, 0.95, 1).is_err());
        assert!(iqm_with_ci(&strata, 100, 1.0, 1).is_err());
    }

    /// The 95 % interval of the IQM of symmetric data covers the true centre about 95 % of the
    /// time (percentile bootstrap is slightly liberal at small n).
    #[test]
    fn bootstrap_interval_has_nominal_coverage() {
        let normal = Normal::new(3.0, 1.0).unwrap();
        let trials = 200;
        let mut covered = 0;
        for trial in 0..trials {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 + trial);
            let strata: Vec<Vec<f64>> = (0..8)
                .map(|_| (0..10).map(|_| normal.sample(&mut rng)).collect())
                .collect();
            let ci = iqm_with_ci(&strata, 400, 0.95, trial).unwrap();
            if ci.lo <= 3.0 && 3.0 <= ci.hi {
                covered += 1;
            }
        }
        let rate = covered as f64 / trials as f64;
        assert!((0.88..=0.99).contains(&rate), "coverage {rate}");
    }

    proptest! {
        #[test]
        fn iqm_lies_between_the_quartiles(values in proptest::collection::vec(-1e6f64..1e6, 1..80)) {
            let m = iqm(&values).unwrap();
            let mut s = values.clone();
            s.sort_by(f64::total_cmp);
            let cut = s.len() / 4;
            prop_assert!(s[cut] - 1e-6 <= m && m <= s[s.len() - 1 - cut] + 1e-6);
        }

        #[test]
        fn iqm_ignores_the_outer_quarters(values in proptest::collection::vec(-1e3f64..1e3, 8..40), shift in 1e3f64..1e6) {
            let mut s = values.clone();
            s.sort_by(f64::total_cmp);
            let cut = s.len() / 4;
            let before = iqm(&s).unwrap();
            // Push the largest quarter further out: the IQM does not move.
            let n = s.len();
            for v in &mut s[n - cut..] {
                *v += shift;
            }
            prop_assert!((iqm(&s).unwrap() - before).abs() < 1e-9);
        }

        #[test]
        fn error_scales_with_the_inverse_square_of_std(
            diff in proptest::collection::vec(-10.0f64..10.0, 2 * 25 * 3),
            scale in 0.1f64..10.0,
        ) {
            let truth = vec![0.0; diff.len()];
            let p = Rollouts::new(&diff, 2, 25, 3).unwrap();
            let t = Rollouts::new(&truth, 2, 25, 3).unwrap();
            let a = h_step_errors(&p, &t, &[1.0; 3], &HORIZONS).unwrap();
            let b = h_step_errors(&p, &t, &[scale; 3], &HORIZONS).unwrap();
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x.nmse / (scale * scale) - y.nmse).abs() <= 1e-9 * x.nmse.max(1.0));
            }
        }
    }
}
