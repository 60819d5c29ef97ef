//! An independent check of a generated split set against the table: every acceptance property
//! of the benchmark definition that does not need the simulator. `generate` is built to satisfy
//! them; this module re-derives each from the output alone (for tests and for `xtask`).

use crate::generate::SplitSet;
use crate::morphology::Morphology;
use crate::quantity::{Multipliers, Quantity};
use crate::space::Point;
use crate::table::{Corner, Side, SplitTable};
use crate::variant::Split;

/// Whether the points are one per stratum per dimension of the given quantities.
fn is_latin(points: &[Point], quantities: &[Quantity]) -> bool {
    let n = points.len();
    quantities.iter().map(|q| q.index()).all(|k| {
        let mut strata: Vec<usize> = points
            .iter()
            .map(|u| (u[k] * n as f64).floor() as usize)
            .collect();
        strata.sort_unstable();
        strata.iter().copied().eq(0..n)
    })
}

fn changed(m: &Multipliers) -> Vec<Quantity> {
    Quantity::ALL
        .into_iter()
        .filter(|&q| m.get(q) != 1.0)
        .collect()
}

/// Checks a split set; returns every violated property, one message each. "Quantities" are
/// the family's (`families.<name>.quantities`, all five by default):
///
/// - no variant changes another quantity;
/// - ids unique and equal to each morphology's id; recorded nearest distances exact;
/// - `train`: inside the envelope, one point per stratum per dimension, no overrides;
/// - `interpolation`: every factor from the listed sets (or canonical), every listed value as a
///   one-factor variant, all at least the exclusion radius from `train`;
/// - `extrapolation`: every changed factor inside an extrapolation range (hence outside the
///   envelope), one-factor variants on both sides of every quantity, the requested counts;
/// - `composition`: exactly the table's compositions that change only the family's quantities;
/// - `corner_train`: avoids every corner that applies, one point per stratum per dimension;
/// - `corner_test`: inside a corner, at least the radius from `corner_train`, each corner
///   factor value seen in `corner_train` (a point within one stratum width), every corner used;
/// - `topology`: exactly the first `spec.topology` of the table's topology parameter sets,
///   each with one appended link; every other variant has none.
pub fn audit(table: &SplitTable, set: &SplitSet) -> Result<(), Vec<String>> {
    let quantities = set
        .groups
        .quantities()
        .map_err(|message| vec![format!("families.{}.quantities: {message}", set.family)])?;
    let corners: Vec<&Corner> = table
        .corners()
        .iter()
        .filter(|c| c.applies_to(&quantities))
        .collect();
    let mut audit = Audit {
        table,
        set,
        quantities,
        corners,
        bad: Vec::new(),
    };
    let r = set.exclusion_radius;
    if r != table.exclusion_radius() {
        audit
            .bad
            .push(format!("exclusion radius {r} differs from the table's"));
    }
    audit.ids_and_distances();
    audit.train();
    audit.interpolation();
    audit.extrapolation();
    audit.compositions();
    audit.corner_split();
    audit.topology();
    if audit.bad.is_empty() {
        Ok(())
    } else {
        Err(audit.bad)
    }
}

/// One audit in progress: the set, its table, the family's quantities and the corners that
/// apply to them, and the violations found so far.
struct Audit<'a> {
    table: &'a SplitTable,
    set: &'a SplitSet,
    quantities: Vec<Quantity>,
    corners: Vec<&'a Corner>,
    bad: Vec<String>,
}

impl Audit<'_> {
    /// `topology`: the requested parameter sets in order, one appended link each, and no
    /// appended link anywhere else.
    fn topology(&mut self) {
        let set = self.set;
        let expected: Vec<Multipliers> =
            crate::generate::topology_parameters(self.table, &self.quantities)
                .into_iter()
                .take(set.spec.topology)
                .collect();
        let found: Vec<Multipliers> = set
            .split(Split::Topology)
            .map(|v| *v.morphology.multipliers())
            .collect();
        if found != expected {
            self.bad.push(format!(
                "topology: {} variants, not the first {} topology parameter sets",
                found.len(),
                set.spec.topology
            ));
        }
        for v in &set.variants {
            let links = v.morphology.extra_links();
            let wanted = u32::from(v.split == Split::Topology);
            if links != wanted || (wanted == 1 && !v.morphology.overrides().is_empty()) {
                self.bad.push(format!(
                    "{} {}: {links} appended links (wanted {wanted}, without overrides)",
                    v.split, v.id
                ));
            }
        }
    }

    /// The normalized points of one split.
    fn normalized(&self, split: Split) -> Vec<Point> {
        self.set
            .split(split)
            .map(|v| self.table.normalized(v.morphology.multipliers()))
            .collect()
    }

    /// Unique ids equal to the morphologies' ids, only the family's quantities changed, and exact
    /// recorded nearest distances.
    fn ids_and_distances(&mut self) {
        let table = self.table;
        let set = self.set;
        let quantities = self.quantities.as_slice();
        let mut ids: Vec<&str> = set.variants.iter().map(|v| v.id.as_str()).collect();
        ids.sort_unstable();
        ids.dedup();
        if ids.len() != set.variants.len() {
            self.bad.push("variant ids are not unique".into());
        }
        for v in &set.variants {
            if !v.morphology.changes_only(quantities) {
                self.bad.push(format!(
                    "{} {}: changes a quantity that does not apply to the family",
                    v.split, v.id
                ));
            }
            if v.id != v.morphology.id(&set.family) {
                self.bad
                    .push(format!("{}: id does not match its morphology", v.id));
            }
            let d = set
                .split(v.split.training_split())
                .filter(|t| t.id != v.id)
                .map(|t| table.distance(&set.groups, &v.morphology, &t.morphology))
                .fold(f64::INFINITY, f64::min);
            if v.nearest_train_distance != d {
                self.bad.push(format!(
                    "{}: recorded nearest distance {} but it is {d}",
                    v.id, v.nearest_train_distance
                ));
            }
        }
    }

    /// `train`: the requested count, inside the envelope, no overrides, Latin.
    fn train(&mut self) {
        let spec = &self.set.spec;
        let table = self.table;
        let set = self.set;
        let quantities = self.quantities.as_slice();
        if set.count(Split::Train) != spec.train {
            self.bad.push(format!(
                "{} train variants, {} asked",
                set.count(Split::Train),
                spec.train
            ));
        }
        for v in set.split(Split::Train) {
            let m = v.morphology.multipliers();
            for q in Quantity::ALL {
                if !table.quantity(q).envelope.contains(m.get(q)) {
                    self.bad.push(format!(
                        "train {}: {q}={} outside the envelope",
                        v.id,
                        m.get(q)
                    ));
                }
            }
            if !v.morphology.overrides().is_empty() {
                self.bad.push(format!("train {}: has overrides", v.id));
            }
        }
        if !is_latin(&self.normalized(Split::Train), quantities) {
            self.bad
                .push("train is not one point per stratum per dimension".into());
        }
    }

    /// `interpolation`: listed factors only, every listed value as a one-factor variant, outside
    /// the exclusion radius.
    fn interpolation(&mut self) {
        let spec = &self.set.spec;
        let r = self.set.exclusion_radius;
        let table = self.table;
        let set = self.set;
        let quantities = self.quantities.as_slice();
        let listed: usize = quantities
            .iter()
            .map(|&q| table.quantity(q).interpolation.len())
            .sum();
        if set.count(Split::Interpolation) != listed + spec.interpolation_combinations {
            self.bad.push(format!(
                "{} interpolation variants, expected {listed} one-factor + {} combinations",
                set.count(Split::Interpolation),
                spec.interpolation_combinations
            ));
        }
        for &q in quantities {
            for &value in &table.quantity(q).interpolation {
                let one = Multipliers::one_factor(q, value);
                if !set.split(Split::Interpolation).any(|v| {
                    *v.morphology.multipliers() == one && v.morphology.overrides().is_empty()
                }) {
                    self.bad.push(format!(
                        "interpolation: one-factor variant {q}={value} missing"
                    ));
                }
            }
        }
        for v in set.split(Split::Interpolation) {
            let m = v.morphology.multipliers();
            for q in Quantity::ALL {
                let value = m.get(q);
                if !(table.quantity(q).interpolation.contains(&value) || value == 1.0) {
                    self.bad
                        .push(format!("interpolation {}: {q}={value} not listed", v.id));
                }
            }
            if !v.morphology.overrides().is_empty() {
                self.bad
                    .push(format!("interpolation {}: has overrides", v.id));
            }
            if v.nearest_train_distance < r {
                self.bad.push(format!(
                    "interpolation {}: {:.4} from train, inside the exclusion radius",
                    v.id, v.nearest_train_distance
                ));
            }
        }
    }

    /// `extrapolation`: the requested counts, every changed factor in an extrapolation range, one-
    /// factor variants on both sides.
    fn extrapolation(&mut self) {
        let spec = &self.set.spec;
        let table = self.table;
        let set = self.set;
        let quantities = self.quantities.as_slice();
        let one_factor = quantities.len() * 2 * spec.extrapolation_per_side;
        let singles = set
            .split(Split::Extrapolation)
            .filter(|v| changed(v.morphology.multipliers()).len() == 1)
            .count();
        let multis = set.count(Split::Extrapolation) - singles;
        if (singles, multis) != (one_factor, spec.extrapolation_multi_factor) {
            self.bad.push(format!(
                "extrapolation: {singles} one-factor and {multis} multi-factor variants, expected {one_factor} and {}",
                spec.extrapolation_multi_factor
            ));
        }
        for v in set.split(Split::Extrapolation) {
            let m = v.morphology.multipliers();
            let c = changed(m);
            if c.is_empty() || !v.morphology.overrides().is_empty() {
                self.bad
                    .push(format!("extrapolation {}: not a multiplier change", v.id));
            }
            for q in c {
                let s = table.quantity(q);
                if !s.in_extrapolation(m.get(q)) || s.envelope.contains(m.get(q)) {
                    self.bad.push(format!(
                        "extrapolation {}: {q}={} not in an extrapolation range",
                        v.id,
                        m.get(q)
                    ));
                }
            }
        }
        for &q in quantities {
            for side in [Side::Low, Side::High] {
                let range = table.quantity(q).extrapolation(side);
                if !set.split(Split::Extrapolation).any(|v| {
                    let m = v.morphology.multipliers();
                    changed(m) == [q] && range.contains(m.get(q))
                }) {
                    self.bad.push(format!(
                        "extrapolation: no one-factor {q} variant on the {side:?} side"
                    ));
                }
            }
        }
    }

    /// `composition`: exactly the table's rows that apply to the family.
    fn compositions(&mut self) {
        let table = self.table;
        let set = self.set;
        let quantities = self.quantities.as_slice();
        let got: Vec<&Morphology> = set
            .split(Split::Composition)
            .map(|v| &v.morphology)
            .collect();
        let rows: Vec<&Morphology> = table
            .compositions()
            .iter()
            .filter(|c| c.applies_to(quantities))
            .map(|c| &c.morphology)
            .collect();
        if got != rows {
            self.bad
                .push("compositions differ from the table's rows".into());
        }
    }

    /// `corner_train` and `corner_test`: counts, Latin, corners avoided or entered, radius, factor
    /// values seen, every corner used.
    fn corner_split(&mut self) {
        let spec = &self.set.spec;
        let r = self.set.exclusion_radius;
        let table = self.table;
        let set = self.set;
        let quantities = self.quantities.as_slice();
        let corners = self.corners.as_slice();
        let corner_train = self.normalized(Split::CornerTrain);
        if corner_train.len() != spec.corner_train
            || set.count(Split::CornerTest) != spec.corner_test
        {
            self.bad.push(format!(
                "{} corner_train and {} corner_test variants, {} and {} asked",
                corner_train.len(),
                set.count(Split::CornerTest),
                spec.corner_train,
                spec.corner_test
            ));
        }
        if !corner_train.is_empty() && !is_latin(&corner_train, quantities) {
            self.bad
                .push("corner_train is not one point per stratum per dimension".into());
        }
        if corner_train
            .iter()
            .any(|u| corners.iter().any(|c| c.contains(u)))
        {
            self.bad
                .push("a corner_train point lies in a left-out corner".into());
        }
        let width = 1.0 / corner_train.len().max(1) as f64;
        for v in set.split(Split::CornerTest) {
            let u = table.normalized(v.morphology.multipliers());
            let Some(corner) = corners.iter().find(|c| c.contains(&u)) else {
                self.bad
                    .push(format!("corner_test {}: not inside a corner", v.id));
                continue;
            };
            if v.nearest_train_distance < r {
                self.bad.push(format!(
                    "corner_test {}: {:.4} from corner_train, inside the exclusion radius",
                    v.id, v.nearest_train_distance
                ));
            }
            for &(q, _) in &corner.sides {
                let k = q.index();
                if !corner_train.iter().any(|t| (t[k] - u[k]).abs() <= width) {
                    self.bad.push(format!(
                        "corner_test {}: its {q} value is not seen in corner_train",
                        v.id
                    ));
                }
            }
        }
        if spec.corner_test >= corners.len() {
            for c in corners {
                if !set
                    .split(Split::CornerTest)
                    .any(|v| c.contains(&table.normalized(v.morphology.multipliers())))
                {
                    self.bad
                        .push(format!("corner `{}` has no corner_test variant", c.name));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{SplitSpec, generate};
    use crate::table::tests::shipped;

    fn set() -> (SplitTable, SplitSet) {
        let table = shipped();
        let spec = SplitSpec {
            lhs_restarts: 2,
            lhs_iterations_per_point: 100,
            topology: 3,
            ..SplitSpec::new(12, 6, 2, 4, 12, 4)
        };
        let set = generate(&table, "walker2d", &spec, 9).unwrap();
        (table, set)
    }

    fn find(set: &SplitSet, split: Split) -> usize {
        set.variants.iter().position(|v| v.split == split).unwrap()
    }

    #[test]
    fn generated_set_passes() {
        let (table, set) = set();
        assert_eq!(audit(&table, &set), Ok(()));
    }

    /// Each tampering breaks the property the audit names (so the audit can fail).
    #[test]
    fn tampered_sets_fail() {
        let (table, set) = set();
        let expect = |s: &SplitSet, needle: &str| {
            let errors = audit(&table, s).unwrap_err();
            assert!(
                errors.iter().any(|e| e.contains(needle)),
                "{needle} not in {errors:?}"
            );
        };
        let replace = |s: &mut SplitSet, i: usize, m: Multipliers| {
            s.variants[i].morphology = Morphology::from_multipliers(m).unwrap();
            s.variants[i].id = s.variants[i].morphology.id(&s.family);
        };

        let mut s = set.clone();
        let i = find(&s, Split::Train);
        let mut m = *s.variants[i].morphology.multipliers();
        m.link_mass = 1.3;
        replace(&mut s, i, m);
        expect(&s, "outside the envelope");

        let mut s = set.clone();
        let i = find(&s, Split::Interpolation);
        s.variants[i].nearest_train_distance = 0.01;
        expect(&s, "recorded nearest distance");

        let mut s = set.clone();
        let i = find(&s, Split::Train);
        s.variants[i].morphology = s.variants[i]
            .morphology
            .clone()
            .with_extra_links(1)
            .unwrap();
        s.variants[i].id = s.variants[i].morphology.id(&s.family);
        expect(&s, "appended links");

        let mut s = set.clone();
        let i = find(&s, Split::Topology);
        s.variants.remove(i);
        expect(&s, "topology: 2 variants");

        let mut s = set.clone();
        let train = *s.variants[find(&s, Split::Train)].morphology.multipliers();
        let i = find(&s, Split::Interpolation) + 20;
        replace(&mut s, i, train);
        expect(&s, "not listed");

        let mut s = set.clone();
        let i = find(&s, Split::Extrapolation);
        replace(
            &mut s,
            i,
            Multipliers::one_factor(Quantity::LinkLength, 1.22),
        );
        expect(&s, "not in an extrapolation range");

        let mut s = set.clone();
        let i = find(&s, Split::Composition);
        s.variants.remove(i);
        expect(&s, "compositions differ");

        let mut s = set.clone();
        let i = find(&s, Split::CornerTest);
        replace(&mut s, i, Multipliers::CANONICAL);
        expect(&s, "not inside a corner");

        let mut s = set.clone();
        s.groups.quantities = Some(
            ["link_length", "link_mass", "torso_mass", "actuator_gear"]
                .map(String::from)
                .to_vec(),
        );
        expect(&s, "does not apply to the family");

        let mut s = set;
        let i = find(&s, Split::CornerTrain);
        let mut m = *s.variants[i].morphology.multipliers();
        m.link_length = 1.19;
        m.actuator_gear = 0.81;
        replace(&mut s, i, m);
        expect(&s, "lies in a left-out corner");
    }
}
