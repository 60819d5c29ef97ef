//! The normalized morphology space: each quantity's training envelope mapped onto `[0, 1]`,
//! and the distance between morphologies in it.

use crate::groups::{BodyGroup, FamilyGroups};
use crate::morphology::Morphology;
use crate::quantity::{Multipliers, Quantity};
use crate::table::SplitTable;

/// A point of the normalized space, in [`Quantity::ALL`] order.
pub type Point = [f64; Quantity::COUNT];

/// The Euclidean distance between two normalized points.
pub fn euclidean(a: &Point, b: &Point) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

impl SplitTable {
    /// The normalized coordinate of a multiplier: `(v - lo) / (hi - lo)` over the quantity's
    /// envelope (inside the envelope iff in `[0, 1]`).
    pub fn normalize(&self, quantity: Quantity, value: f64) -> f64 {
        let env = self.quantity(quantity).envelope;
        (value - env.lo) / env.width()
    }

    /// The multiplier at a normalized coordinate (inverse of [`SplitTable::normalize`]).
    pub fn denormalize(&self, quantity: Quantity, u: f64) -> f64 {
        let env = self.quantity(quantity).envelope;
        env.lo + u * env.width()
    }

    /// The normalized point of a set of multipliers.
    pub fn normalized(&self, m: &Multipliers) -> Point {
        Quantity::ALL.map(|q| self.normalize(q, m.get(q)))
    }

    /// The multipliers at a normalized point.
    pub fn denormalized(&self, u: &Point) -> Multipliers {
        Multipliers::from_array(Quantity::ALL.map(|q| self.denormalize(q, u[q.index()])))
    }

    /// The distance between two morphologies of a family in normalized space.
    ///
    /// Per quantity, the coordinate difference is the largest normalized difference of that
    /// quantity's factor over the bodies it applies to (so an override on the distal links
    /// counts where it differs); the quantities combine in Euclidean fashion. Without overrides
    /// this is the Euclidean distance of the normalized multipliers. It is a metric (an L2
    /// combination of per-quantity L∞ norms).
    pub fn distance(&self, groups: &FamilyGroups, a: &Morphology, b: &Morphology) -> f64 {
        if a.overrides().is_empty() && b.overrides().is_empty() {
            return euclidean(
                &self.normalized(a.multipliers()),
                &self.normalized(b.multipliers()),
            );
        }
        Quantity::ALL
            .iter()
            .map(|&q| {
                let d = groups
                    .bodies(BodyGroup::scope_of(q))
                    .iter()
                    .filter_map(|body| {
                        let fa = a.factor(groups, q, body)?;
                        let fb = b.factor(groups, q, body)?;
                        Some((self.normalize(q, fa) - self.normalize(q, fb)).abs())
                    })
                    .fold(0.0, f64::max);
                d * d
            })
            .sum::<f64>()
            .sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::morphology::Override;
    use crate::table::tests::shipped;
    use proptest::prelude::*;

    #[test]
    fn envelope_maps_to_unit_interval() {
        let t = shipped();
        for q in Quantity::ALL {
            let env = t.quantity(q).envelope;
            assert!((t.normalize(q, env.lo)).abs() < 1e-12);
            assert!((t.normalize(q, env.hi) - 1.0).abs() < 1e-12);
            // Every shipped envelope is symmetric about the canonical value.
            assert!((t.normalize(q, 1.0) - 0.5).abs() < 1e-12);
        }
    }

    #[test]
    fn override_distance_counts_the_differing_bodies() {
        let t = shipped();
        let g = t.family("hopper").unwrap();
        let canonical = Morphology::from_multipliers(Multipliers::CANONICAL).unwrap();
        let distal = Morphology::new(
            Multipliers::CANONICAL,
            vec![Override {
                group: BodyGroup::Distal,
                quantity: Quantity::LinkLength,
                value: 1.25,
            }],
        )
        .unwrap();
        let all = Morphology::from_multipliers(Multipliers::one_factor(Quantity::LinkLength, 1.25))
            .unwrap();
        // 1.25 is 0.625 normalized units above the canonical 1.0 on the length axis.
        assert!((t.distance(g, &canonical, &distal) - 0.625).abs() < 1e-12);
        assert!((t.distance(g, &canonical, &all) - 0.625).abs() < 1e-12);
        // The distal-only variant differs from the all-limbs one on thigh and leg.
        assert!((t.distance(g, &distal, &all) - 0.625).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn distance_is_a_metric(
            a in proptest::array::uniform5(0.5f64..1.5),
            b in proptest::array::uniform5(0.5f64..1.5),
            c in proptest::array::uniform5(0.5f64..1.5),
            oa in 0.5f64..1.5,
            ob in 0.5f64..1.5,
        ) {
            let t = shipped();
            let g = t.family("walker2d").unwrap();
            let with = |m: [f64; 5], o: f64| {
                let m = Multipliers::from_array(m);
                let ov = (o != m.link_mass).then_some(Override {
                    group: BodyGroup::Distal,
                    quantity: Quantity::LinkMass,
                    value: o,
                });
                Morphology::new(m, ov.into_iter().collect()).unwrap()
            };
            let (a, b, c) = (with(a, oa), with(b, ob), Morphology::from_multipliers(Multipliers::from_array(c)).unwrap());
            let ab = t.distance(g, &a, &b);
            prop_assert!((ab - t.distance(g, &b, &a)).abs() < 1e-12);
            prop_assert!(t.distance(g, &a, &a) == 0.0);
            prop_assert!(ab <= t.distance(g, &a, &c) + t.distance(g, &c, &b) + 1e-12);
        }

        #[test]
        fn normalize_round_trips(v in 0.3f64..2.0) {
            let t = shipped();
            for q in Quantity::ALL {
                prop_assert!((t.denormalize(q, t.normalize(q, v)) - v).abs() < 1e-12);
            }
        }
    }
}
