//! Maximin Latin-hypercube sampling in the unit cube, with point-wise constraints.
//!
//! A Latin hypercube of `n` points has, in every dimension, exactly one point in each of the `n`
//! strata `[i/n, (i+1)/n)`. Swapping one coordinate between two points keeps that property, so
//! the optimizer searches over such swaps. Its objective is the Morris–Mitchell criterion
//! `phi_p = sum_{i<j} d_ij^-p` (p = 20), a smooth surrogate whose minimizers maximize the
//! minimum pairwise distance; the design kept over all restarts is the one with the largest
//! minimum pairwise distance. Constraints (a point must not lie in a forbidden region) come
//! first: a swap is never accepted if it raises the number of violating points; one involving a
//! violating point is accepted if it does not raise it (a random walk that escapes plateaus);
//! any other swap is accepted if it lowers `phi_p`.

use rand::Rng;

/// The exponent of the Morris–Mitchell `phi_p` criterion.
const PHI_P: i32 = 20;

/// Distances below this are clamped in `phi_p` (coincident points cannot occur in a Latin
/// hypercube, near-coincident ones must not overflow).
const MIN_DISTANCE: f64 = 1e-12;

/// Keeps jittered coordinates this far from stratum boundaries, so that a coordinate maps back
/// to its stratum after a round trip through multiplier space.
const STRATUM_MARGIN: f64 = 1e-9;

/// A set of points in the unit cube, stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    dims: usize,
    coords: Vec<f64>,
}

impl Design {
    /// The number of points.
    pub fn len(&self) -> usize {
        self.coords.len().checked_div(self.dims).unwrap_or(0)
    }

    /// The dimension.
    #[cfg(test)]
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Point `i`.
    pub fn point(&self, i: usize) -> &[f64] {
        &self.coords[i * self.dims..(i + 1) * self.dims]
    }

    /// All points, in order.
    pub fn points(&self) -> impl Iterator<Item = &[f64]> {
        self.coords.chunks_exact(self.dims.max(1))
    }

    /// The smallest Euclidean distance between two points (infinite with fewer than two).
    pub fn min_distance(&self) -> f64 {
        let n = self.len();
        let mut best = f64::INFINITY;
        for i in 0..n {
            for j in i + 1..n {
                best = best.min(dist(self.point(i), self.point(j)));
            }
        }
        best
    }
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

fn phi_term(d: f64) -> f64 {
    d.max(MIN_DISTANCE).powi(-PHI_P)
}

/// A plain random Latin hypercube: an independent random permutation of the strata per
/// dimension, a uniform position inside each stratum.
pub fn random_lhs<R: Rng>(points: usize, dims: usize, rng: &mut R) -> Design {
    let mut coords = vec![0.0; points * dims];
    let mut strata: Vec<usize> = (0..points).collect();
    for k in 0..dims {
        // Fisher–Yates, so the draw order is fixed by this code rather than by a library.
        for i in (1..points).rev() {
            let j = rng.random_range(0..=i);
            strata.swap(i, j);
        }
        for (i, &s) in strata.iter().enumerate() {
            let jitter: f64 = rng.random_range(STRATUM_MARGIN..1.0 - STRATUM_MARGIN);
            coords[i * dims + k] = (s as f64 + jitter) / points as f64;
        }
    }
    Design { dims, coords }
}

/// Settings of the maximin search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaximinConfig {
    /// Points in the design.
    pub points: usize,
    /// Dimension of the cube.
    pub dims: usize,
    /// Independent random starts.
    pub restarts: usize,
    /// Swap proposals per start.
    pub iterations: usize,
}

/// The outcome of [`maximin_lhs`].
#[derive(Debug, Clone, PartialEq)]
pub struct MaximinDesign {
    /// The best design found.
    pub design: Design,
    /// Its minimum pairwise distance.
    pub min_distance: f64,
    /// The number of its points that violate the constraint (0 for a feasible design).
    pub violations: usize,
}

/// Searches for a Latin hypercube maximizing the minimum pairwise distance among those whose
/// points all avoid the `infeasible` region; see the module documentation for the method.
pub fn maximin_lhs<R: Rng, F: Fn(&[f64]) -> bool>(
    config: &MaximinConfig,
    infeasible: F,
    rng: &mut R,
) -> MaximinDesign {
    let mut best: Option<MaximinDesign> = None;
    for _ in 0..config.restarts.max(1) {
        let candidate = optimize(config, &infeasible, rng);
        let better = match &best {
            None => true,
            Some(b) => {
                candidate.violations < b.violations
                    || (candidate.violations == b.violations
                        && candidate.min_distance > b.min_distance)
            }
        };
        if better {
            best = Some(candidate);
        }
    }
    best.expect("at least one restart runs")
}

fn optimize<R: Rng, F: Fn(&[f64]) -> bool>(
    config: &MaximinConfig,
    infeasible: &F,
    rng: &mut R,
) -> MaximinDesign {
    let (n, d) = (config.points, config.dims);
    let mut design = random_lhs(n, d, rng);
    let mut violating: Vec<bool> = design.points().map(infeasible).collect();
    let mut dmat = distance_matrix(&design);
    let mut new_a = vec![0.0; d];
    let mut new_b = vec![0.0; d];
    let mut row_a = vec![0.0; n];
    let mut row_b = vec![0.0; n];
    if n >= 2 && d >= 1 {
        for _ in 0..config.iterations {
            let (a, b, k) = pick_swap(rng, &violating, d);
            new_a.copy_from_slice(design.point(a));
            new_b.copy_from_slice(design.point(b));
            std::mem::swap(&mut new_a[k], &mut new_b[k]);
            let (va, vb) = (infeasible(&new_a), infeasible(&new_b));
            let before = usize::from(violating[a]) + usize::from(violating[b]);
            let after = usize::from(va) + usize::from(vb);
            if after > before {
                continue;
            }
            let delta = swap_delta(
                &design,
                &dmat,
                (a, &new_a, &mut row_a),
                (b, &new_b, &mut row_b),
            );
            // While the design is infeasible, moves that keep the number of violations are
            // taken freely (a random walk off plateaus of the constraint); once feasible, only
            // moves that lower phi_p are.
            let repairing = before > 0;
            if after < before || repairing || delta < 0.0 {
                design.coords.swap(a * d + k, b * d + k);
                violating[a] = va;
                violating[b] = vb;
                for j in 0..n {
                    if j == a || j == b {
                        continue;
                    }
                    dmat[a * n + j] = row_a[j];
                    dmat[j * n + a] = row_a[j];
                    dmat[b * n + j] = row_b[j];
                    dmat[j * n + b] = row_b[j];
                }
                // The a–b distance is unchanged: swapping coordinate k keeps |x_ak - x_bk|.
            }
        }
    }
    let min_distance = design.min_distance();
    MaximinDesign {
        design,
        min_distance,
        violations: violating.iter().filter(|&&v| v).count(),
    }
}

/// The pairwise distances of the design's points, `n × n` row-major.
fn distance_matrix(design: &Design) -> Vec<f64> {
    let n = design.len();
    let mut dmat = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            dmat[i * n + j] = dist(design.point(i), design.point(j));
        }
    }
    dmat
}

/// A proposed move: swap coordinate `k` of points `a` and `b`. Half of the time (while some
/// point violates the constraint) `a` is a violating point; `b ≠ a` is uniform.
fn pick_swap<R: Rng>(rng: &mut R, violating: &[bool], d: usize) -> (usize, usize, usize) {
    let n = violating.len();
    let count = violating.iter().filter(|&&v| v).count();
    let a = if count > 0 && rng.random_bool(0.5) {
        let pick = rng.random_range(0..count);
        violating
            .iter()
            .enumerate()
            .filter(|(_, v)| **v)
            .nth(pick)
            .map(|(i, _)| i)
            .expect("pick < count")
    } else {
        rng.random_range(0..n)
    };
    let mut b = rng.random_range(0..n - 1);
    if b >= a {
        b += 1;
    }
    (a, b, rng.random_range(0..d))
}

/// The change of `Σ φ(d_ij)` when points `a` and `b` move to `new_a` and `new_b`; the new
/// distances to every other point are written into `row_a` and `row_b`.
fn swap_delta(
    design: &Design,
    dmat: &[f64],
    (a, new_a, row_a): (usize, &[f64], &mut [f64]),
    (b, new_b, row_b): (usize, &[f64], &mut [f64]),
) -> f64 {
    let n = row_a.len();
    let mut delta = 0.0;
    for j in 0..n {
        if j == a || j == b {
            continue;
        }
        let pj = design.point(j);
        row_a[j] = dist(new_a, pj);
        row_b[j] = dist(new_b, pj);
        delta += phi_term(row_a[j]) - phi_term(dmat[a * n + j]) + phi_term(row_b[j])
            - phi_term(dmat[b * n + j]);
    }
    delta
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn is_latin(design: &Design) -> bool {
        let n = design.len();
        (0..design.dims()).all(|k| {
            let mut seen = vec![false; n];
            design.points().all(|p| {
                let s = (p[k] * n as f64).floor() as usize;
                s < n && !std::mem::replace(&mut seen[s], true)
            })
        })
    }

    fn config(points: usize) -> MaximinConfig {
        MaximinConfig {
            points,
            dims: 5,
            restarts: 4,
            iterations: 200 * points,
        }
    }

    #[test]
    fn maximin_beats_random_lhs_on_average() {
        let seeds = 8;
        let (mut maximin, mut random) = (0.0, 0.0);
        for seed in 0..seeds {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let m = maximin_lhs(&config(24), |_| false, &mut rng);
            assert!(is_latin(&m.design));
            assert_eq!(m.violations, 0);
            assert_eq!(m.min_distance, m.design.min_distance());
            maximin += m.min_distance;
            random += random_lhs(24, 5, &mut rng).min_distance();
        }
        let (maximin, random) = (maximin / seeds as f64, random / seeds as f64);
        // Measured: random ≈ 0.25, maximin ≈ 0.63 (mean over these seeds, 24 points in 5-D).
        assert!(
            maximin > 1.5 * random,
            "maximin {maximin:.3} vs random {random:.3}"
        );
    }

    #[test]
    fn constraints_are_met_when_feasible() {
        // Forbid the corner x0 > 0.6, x1 < 0.4 (a Latin hypercube avoiding it exists).
        let forbidden = |p: &[f64]| p[0] > 0.6 && p[1] < 0.4;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let m = maximin_lhs(&config(20), forbidden, &mut rng);
        assert_eq!(m.violations, 0);
        assert!(is_latin(&m.design));
        assert!(m.design.points().all(|p| !forbidden(p)));
    }

    #[test]
    fn infeasible_constraints_are_reported() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let m = maximin_lhs(&config(10), |p: &[f64]| p[0] > 0.5, &mut rng);
        // Five points must lie in the upper half of dimension 0 in any Latin hypercube.
        assert_eq!(m.violations, 5);
    }

    #[test]
    fn same_seed_same_design() {
        let a = maximin_lhs(&config(12), |_| false, &mut ChaCha8Rng::seed_from_u64(3));
        let b = maximin_lhs(&config(12), |_| false, &mut ChaCha8Rng::seed_from_u64(3));
        let c = maximin_lhs(&config(12), |_| false, &mut ChaCha8Rng::seed_from_u64(4));
        assert_eq!(a, b);
        assert_ne!(a.design, c.design);
    }

    proptest! {
        #[test]
        fn every_design_is_a_latin_hypercube(points in 1usize..40, dims in 1usize..7, seed in any::<u64>()) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let cfg = MaximinConfig { points, dims, restarts: 2, iterations: 100 };
            let m = maximin_lhs(&cfg, |p: &[f64]| p[0] < 0.3, &mut rng);
            prop_assert_eq!(m.design.len(), points);
            prop_assert!(is_latin(&m.design));
            prop_assert!(m.design.points().all(|p| p.iter().all(|x| (0.0..1.0).contains(x))));
        }
    }
}
