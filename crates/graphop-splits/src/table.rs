//! The split table (`data/splits.toml`): Table `tab:morphology_splits` of the paper as data,
//! parsed with serde and validated field by field.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::SplitsError;
use crate::groups::FamilyGroups;
use crate::morphology::{Morphology, Override};
use crate::quantity::{PartialMultipliers, Quantity};

/// Smallest multiplier a table may name: a tenth of the canonical value.
pub const MIN_MULTIPLIER: f64 = 0.1;
/// Largest multiplier a table may name: ten times the canonical value. The paper's table
/// spans 0.40–1.60; the bounds keep a table from writing models with link lengths of
/// 1e300 (`extrapolation_high = [1.25, 1e300]` used to be accepted).
pub const MAX_MULTIPLIER: f64 = 10.0;

/// A closed interval `[lo, hi]` of multipliers, written `[lo, hi]` in TOML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "[f64; 2]", into = "[f64; 2]")]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl From<[f64; 2]> for Interval {
    fn from([lo, hi]: [f64; 2]) -> Interval {
        Interval { lo, hi }
    }
}

impl From<Interval> for [f64; 2] {
    fn from(i: Interval) -> [f64; 2] {
        [i.lo, i.hi]
    }
}

impl Interval {
    /// `hi - lo`.
    pub fn width(&self) -> f64 {
        self.hi - self.lo
    }

    /// Whether `lo <= v <= hi`.
    pub fn contains(&self, v: f64) -> bool {
        self.lo <= v && v <= self.hi
    }

    /// Whether `lo < v < hi`.
    pub fn contains_strictly(&self, v: f64) -> bool {
        self.lo < v && v < self.hi
    }
}

/// One row of the table: a quantity's training envelope, interpolation set and extrapolation
/// ranges.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuantitySpec {
    /// The training envelope; it maps onto `[0, 1]` in normalized space.
    pub envelope: Interval,
    /// The interpolation set, strictly increasing, strictly inside the envelope.
    pub interpolation: Vec<f64>,
    /// The extrapolation range below the envelope.
    pub extrapolation_low: Interval,
    /// The extrapolation range above the envelope.
    pub extrapolation_high: Interval,
}

impl QuantitySpec {
    /// The extrapolation range on one side of the envelope.
    pub fn extrapolation(&self, side: Side) -> Interval {
        match side {
            Side::Low => self.extrapolation_low,
            Side::High => self.extrapolation_high,
        }
    }

    /// Whether a multiplier lies in either extrapolation range.
    pub fn in_extrapolation(&self, v: f64) -> bool {
        self.extrapolation_low.contains(v) || self.extrapolation_high.contains(v)
    }
}

/// One side of a training envelope.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    /// Below the canonical value.
    Low,
    /// Above the canonical value.
    High,
}

/// A held-out composition of the table's last column.
#[derive(Debug, Clone, PartialEq)]
pub struct Composition {
    /// A short name, unique in the table.
    pub name: String,
    /// The table rows that list this composition.
    pub table_rows: Vec<Quantity>,
    /// The morphology it names.
    pub morphology: Morphology,
}

impl Composition {
    /// Whether the composition applies to a family with these quantities: it changes no
    /// other quantity (else the family drops it).
    pub fn applies_to(&self, quantities: &[Quantity]) -> bool {
        self.morphology.changes_only(quantities)
    }
}

/// A corner of the normalized envelope left out of the `corner_train` design (the
/// compositional split): for each named quantity, the `width` fraction on the named side.
#[derive(Debug, Clone, PartialEq)]
pub struct Corner {
    /// A short name, unique in the table.
    pub name: String,
    /// The quantities spanning the corner and the side of each.
    pub sides: Vec<(Quantity, Side)>,
    /// The fraction of each named quantity's normalized envelope the corner takes, in (0, 0.5].
    pub width: f64,
}

impl Corner {
    /// Whether the corner applies to a family with these quantities: every quantity spanning
    /// it is one of them (else the family drops it).
    pub fn applies_to(&self, quantities: &[Quantity]) -> bool {
        self.sides.iter().all(|(q, _)| quantities.contains(q))
    }

    /// Whether a normalized point lies strictly inside the corner: `u > 1 - width` for every
    /// `high` quantity and `u < width` for every `low` one.
    pub fn contains(&self, u: &[f64; Quantity::COUNT]) -> bool {
        self.sides.iter().all(|&(q, side)| match side {
            Side::High => u[q.index()] > 1.0 - self.width,
            Side::Low => u[q.index()] < self.width,
        })
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDesign {
    exclusion_radius: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawQuantities {
    link_length: QuantitySpec,
    link_mass: QuantitySpec,
    torso_mass: QuantitySpec,
    joint_damping: QuantitySpec,
    actuator_gear: QuantitySpec,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawComposition {
    name: String,
    table_rows: Vec<Quantity>,
    #[serde(default)]
    multipliers: PartialMultipliers,
    #[serde(default)]
    overrides: Vec<Override>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSides {
    link_length: Option<Side>,
    link_mass: Option<Side>,
    torso_mass: Option<Side>,
    joint_damping: Option<Side>,
    actuator_gear: Option<Side>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCorner {
    name: String,
    sides: RawSides,
    width: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTable {
    design: RawDesign,
    quantities: RawQuantities,
    compositions: Vec<RawComposition>,
    #[serde(default)]
    corners: Vec<RawCorner>,
    families: BTreeMap<String, FamilyGroups>,
}

/// The validated split table.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitTable {
    exclusion_radius: f64,
    quantities: [QuantitySpec; Quantity::COUNT],
    compositions: Vec<Composition>,
    corners: Vec<Corner>,
    families: BTreeMap<String, FamilyGroups>,
}

struct Checker<'a> {
    origin: &'a str,
}

impl Checker<'_> {
    fn fail(&self, field: impl Into<String>, message: impl Into<String>) -> SplitsError {
        SplitsError::Invalid {
            origin: self.origin.to_string(),
            field: field.into(),
            message: message.into(),
        }
    }

    /// A multiplier must be finite and within [`MIN_MULTIPLIER`, `MAX_MULTIPLIER`].
    fn finite(&self, field: &str, v: f64) -> Result<(), SplitsError> {
        if (MIN_MULTIPLIER..=MAX_MULTIPLIER).contains(&v) {
            Ok(())
        } else {
            Err(self.fail(
                field,
                format!(
                    "multipliers must be finite and within [{MIN_MULTIPLIER}, {MAX_MULTIPLIER}] \
                     of the canonical value, got {v}"
                ),
            ))
        }
    }

    fn quantity(&self, q: Quantity, spec: &QuantitySpec) -> Result<(), SplitsError> {
        let base = format!("quantities.{q}");
        let env = spec.envelope;
        let field = format!("{base}.envelope");
        self.finite(&field, env.lo)?;
        self.finite(&field, env.hi)?;
        if !(env.lo < 1.0 && 1.0 < env.hi) {
            return Err(self.fail(
                field,
                format!(
                    "must contain the canonical value 1 strictly inside, got [{}, {}]",
                    env.lo, env.hi
                ),
            ));
        }
        if spec.interpolation.is_empty() {
            return Err(self.fail(format!("{base}.interpolation"), "must not be empty"));
        }
        for (i, &v) in spec.interpolation.iter().enumerate() {
            let field = format!("{base}.interpolation[{i}]");
            self.finite(&field, v)?;
            if !env.contains_strictly(v) {
                return Err(self.fail(
                    field,
                    format!(
                        "{v} is not strictly inside the envelope [{}, {}]",
                        env.lo, env.hi
                    ),
                ));
            }
            if i > 0 && v <= spec.interpolation[i - 1] {
                return Err(self.fail(field, "values must be strictly increasing"));
            }
        }
        for side in [Side::Low, Side::High] {
            let range = spec.extrapolation(side);
            let field = match side {
                Side::Low => format!("{base}.extrapolation_low"),
                Side::High => format!("{base}.extrapolation_high"),
            };
            self.finite(&field, range.lo)?;
            self.finite(&field, range.hi)?;
            if range.lo >= range.hi {
                return Err(self.fail(
                    field,
                    format!("needs lo < hi, got [{}, {}]", range.lo, range.hi),
                ));
            }
            let outside = match side {
                Side::Low => range.hi < env.lo,
                Side::High => range.lo > env.hi,
            };
            if !outside {
                return Err(self.fail(
                    field,
                    format!(
                        "[{}, {}] must lie strictly {} the envelope [{}, {}]",
                        range.lo,
                        range.hi,
                        if side == Side::Low { "below" } else { "above" },
                        env.lo,
                        env.hi
                    ),
                ));
            }
        }
        Ok(())
    }

    /// `[[compositions]]`: named, unique, at least two factors changed, every table row
    /// listed by exactly one composition.
    fn compositions(&self, raw: Vec<RawComposition>) -> Result<Vec<Composition>, SplitsError> {
        let mut compositions: Vec<Composition> = Vec::new();
        let mut row_owner: BTreeMap<Quantity, usize> = BTreeMap::new();
        for (i, c) in raw.into_iter().enumerate() {
            let morphology = self.composition(i, &c, &compositions, &mut row_owner)?;
            compositions.push(Composition {
                name: c.name,
                table_rows: c.table_rows,
                morphology,
            });
        }
        if let Some(missing) = Quantity::ALL.iter().find(|q| !row_owner.contains_key(q)) {
            return Err(self.fail(
                "compositions",
                format!("no composition lists table row `{missing}`"),
            ));
        }
        Ok(compositions)
    }

    /// The checks of `compositions[i]` against the earlier ones; its morphology.
    fn composition(
        &self,
        i: usize,
        c: &RawComposition,
        compositions: &[Composition],
        row_owner: &mut BTreeMap<Quantity, usize>,
    ) -> Result<Morphology, SplitsError> {
        let base = format!("compositions[{i}]");
        if c.name.is_empty() {
            return Err(self.fail(format!("{base}.name"), "must not be empty"));
        }
        if compositions.iter().any(|o| o.name == c.name) {
            return Err(self.fail(
                format!("{base}.name"),
                format!("`{}` is used twice", c.name),
            ));
        }
        if c.table_rows.is_empty() {
            return Err(self.fail(
                format!("{base}.table_rows"),
                "must name at least one table row",
            ));
        }
        for &row in &c.table_rows {
            if let Some(other) = row_owner.insert(row, i) {
                return Err(self.fail(
                    format!("{base}.table_rows"),
                    format!("row `{row}` is already listed by compositions[{other}]"),
                ));
            }
        }
        let morphology = Morphology::new(c.multipliers.complete(), c.overrides.clone())
            .map_err(|e| self.fail(base.clone(), e.to_string()))?;
        for q in Quantity::ALL {
            self.finite(
                &format!("{base}.multipliers.{q}"),
                morphology.multipliers().get(q),
            )?;
        }
        for o in morphology.overrides() {
            self.finite(&format!("{base}.overrides.{}", o.quantity), o.value)?;
        }
        let changed = Quantity::ALL
            .iter()
            .filter(|&&q| morphology.multipliers().get(q) != 1.0)
            .count()
            + morphology.overrides().len();
        if changed < 2 {
            return Err(self.fail(base, "a composition must change at least two factors"));
        }
        if let Some(dup) = compositions.iter().find(|o| o.morphology == morphology) {
            return Err(self.fail(
                base,
                format!(
                    "names the same combination as `{}` (list both rows in one composition)",
                    dup.name
                ),
            ));
        }
        Ok(morphology)
    }

    /// `[[corners]]`: named, unique, spanning at least two quantities no other corner spans,
    /// width in `(0, 0.5]`.
    fn corners(&self, raw: Vec<RawCorner>) -> Result<Vec<Corner>, SplitsError> {
        let mut corners: Vec<Corner> = Vec::new();
        for (i, c) in raw.into_iter().enumerate() {
            let sides = self.corner_sides(i, &c, &corners)?;
            corners.push(Corner {
                name: c.name,
                sides,
                width: c.width,
            });
        }
        Ok(corners)
    }

    /// The checks of `corners[i]` against the earlier ones; its sides.
    fn corner_sides(
        &self,
        i: usize,
        c: &RawCorner,
        corners: &[Corner],
    ) -> Result<Vec<(Quantity, Side)>, SplitsError> {
        let base = format!("corners[{i}]");
        if c.name.is_empty() || corners.iter().any(|o| o.name == c.name) {
            return Err(self.fail(
                format!("{base}.name"),
                format!("must be non-empty and unique, got `{}`", c.name),
            ));
        }
        let s = &c.sides;
        let sides: Vec<(Quantity, Side)> = [
            (Quantity::LinkLength, s.link_length),
            (Quantity::LinkMass, s.link_mass),
            (Quantity::TorsoMass, s.torso_mass),
            (Quantity::JointDamping, s.joint_damping),
            (Quantity::ActuatorGear, s.actuator_gear),
        ]
        .into_iter()
        .filter_map(|(q, side)| side.map(|side| (q, side)))
        .collect();
        if sides.len() < 2 {
            return Err(self.fail(
                format!("{base}.sides"),
                "a corner must span at least two quantities (else it removes values, not a combination)",
            ));
        }
        if !(c.width > 0.0 && c.width <= 0.5) {
            return Err(self.fail(
                format!("{base}.width"),
                format!(
                    "must lie in (0, 0.5] so that a Latin hypercube avoiding it exists, got {}",
                    c.width
                ),
            ));
        }
        for other in corners {
            if let Some((q, _)) = sides
                .iter()
                .find(|(q, _)| other.sides.iter().any(|(p, _)| p == q))
            {
                return Err(self.fail(
                    format!("{base}.sides"),
                    format!(
                        "quantity `{q}` is already spanned by corner `{}`",
                        other.name
                    ),
                ));
            }
        }
        Ok(sides)
    }

    /// `[families]`: at least one, each valid.
    fn families(&self, families: &BTreeMap<String, FamilyGroups>) -> Result<(), SplitsError> {
        if families.is_empty() {
            return Err(self.fail("families", "must define at least one family"));
        }
        for (name, groups) in families {
            groups.validate().map_err(|(field, message)| {
                self.fail(format!("families.{name}.{field}"), message)
            })?;
        }
        Ok(())
    }
}

impl SplitTable {
    /// Reads and validates a split table file.
    pub fn from_path(path: impl AsRef<Path>) -> Result<SplitTable, SplitsError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SplitsError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        SplitTable::parse(&text, &path.display().to_string())
    }

    /// Parses and validates split-table text; `origin` (a file name) prefixes every error.
    pub fn parse(text: &str, origin: &str) -> Result<SplitTable, SplitsError> {
        let raw: RawTable = toml::from_str(text).map_err(|e| SplitsError::Parse {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        let check = Checker { origin };

        let r = raw.design.exclusion_radius;
        if !(r.is_finite() && r > 0.0 && r < 1.0) {
            return Err(check.fail(
                "design.exclusion_radius",
                format!("must lie in (0, 1) (normalized units), got {r}"),
            ));
        }

        let q = raw.quantities;
        let quantities = [
            q.link_length,
            q.link_mass,
            q.torso_mass,
            q.joint_damping,
            q.actuator_gear,
        ];
        for quantity in Quantity::ALL {
            check.quantity(quantity, &quantities[quantity.index()])?;
        }

        let compositions = check.compositions(raw.compositions)?;
        let corners = check.corners(raw.corners)?;
        check.families(&raw.families)?;

        Ok(SplitTable {
            exclusion_radius: r,
            quantities,
            compositions,
            corners,
            families: raw.families,
        })
    }

    /// The exclusion radius (normalized units) between interpolation and training morphologies.
    pub fn exclusion_radius(&self) -> f64 {
        self.exclusion_radius
    }

    /// The table row of a quantity.
    pub fn quantity(&self, quantity: Quantity) -> &QuantitySpec {
        &self.quantities[quantity.index()]
    }

    /// The held-out compositions, in table order.
    pub fn compositions(&self) -> &[Composition] {
        &self.compositions
    }

    /// The corners left out of the `corner_train` design.
    pub fn corners(&self) -> &[Corner] {
        &self.corners
    }

    /// The body groups of a family.
    pub fn family(&self, family: &str) -> Result<&FamilyGroups, SplitsError> {
        self.families
            .get(family)
            .ok_or_else(|| SplitsError::UnknownFamily {
                family: family.to_string(),
                known: self.families.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }

    /// The task of a family: its entry's `task`, else the task named like the family.
    pub fn task(&self, family: &str) -> Result<graphop_sim::Task, SplitsError> {
        let groups = self.family(family)?;
        // `validate` checked an entry's own task name.
        groups
            .task
            .as_deref()
            .unwrap_or(family)
            .parse()
            .map_err(|_| SplitsError::NoTask {
                family: family.to_string(),
            })
    }

    /// The family names, sorted.
    pub fn family_names(&self) -> impl Iterator<Item = &str> {
        self.families.keys().map(String::as_str)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::groups::BodyGroup;
    use crate::quantity::Multipliers;
    use proptest::prelude::*;

    /// The shipped table text.
    pub(crate) const SHIPPED: &str = include_str!("../../../data/splits.toml");

    pub(crate) fn shipped() -> SplitTable {
        SplitTable::parse(SHIPPED, "data/splits.toml").unwrap()
    }

    fn expect_invalid(text: &str, field: &str) {
        match SplitTable::parse(text, "t.toml") {
            Err(SplitsError::Invalid {
                field: f, origin, ..
            }) => {
                assert_eq!(f, field);
                assert_eq!(origin, "t.toml");
            }
            other => panic!("expected Invalid({field}), got {other:?}"),
        }
    }

    #[test]
    fn shipped_table_matches_the_paper() {
        let t = shipped();
        let env = |q| t.quantity(q).envelope;
        assert_eq!(env(Quantity::LinkLength), Interval { lo: 0.8, hi: 1.2 });
        assert_eq!(env(Quantity::LinkMass), Interval { lo: 0.75, hi: 1.25 });
        assert_eq!(env(Quantity::TorsoMass), Interval { lo: 0.8, hi: 1.2 });
        assert_eq!(env(Quantity::JointDamping), Interval { lo: 0.7, hi: 1.3 });
        assert_eq!(env(Quantity::ActuatorGear), Interval { lo: 0.8, hi: 1.2 });
        assert_eq!(
            t.quantity(Quantity::TorsoMass).interpolation,
            [0.9, 1.0, 1.1]
        );
        assert_eq!(
            t.quantity(Quantity::ActuatorGear).interpolation,
            [0.9, 0.95, 1.05, 1.1]
        );
        assert_eq!(
            t.quantity(Quantity::JointDamping).extrapolation_low,
            Interval { lo: 0.4, hi: 0.6 }
        );
        assert_eq!(
            t.quantity(Quantity::LinkMass).extrapolation_high,
            Interval { lo: 1.3, hi: 1.5 }
        );
        assert_eq!(t.compositions().len(), 4);
        let first = &t.compositions()[0].morphology;
        assert_eq!(first.multipliers().actuator_gear, 0.7);
        assert_eq!(
            first.overrides(),
            [Override {
                group: BodyGroup::Distal,
                quantity: Quantity::LinkLength,
                value: 1.25
            }]
        );
        assert_eq!(
            t.compositions()[2].morphology.multipliers(),
            &Multipliers {
                torso_mass: 1.3,
                link_mass: 0.7,
                ..Multipliers::CANONICAL
            }
        );
        assert_eq!(t.family("hopper").unwrap().distal, ["foot"]);
        assert_eq!(
            t.family("half_cheetah").unwrap().limbs,
            ["bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"]
        );
        assert_eq!(
            t.family_names().collect::<Vec<_>>(),
            ["ant", "half_cheetah", "hopper", "swimmer", "walker2d"]
        );
        assert_eq!(t.family("swimmer").unwrap().distal, ["back"]);
        assert_eq!(
            t.family("swimmer").unwrap().quantities().unwrap(),
            [
                Quantity::LinkLength,
                Quantity::LinkMass,
                Quantity::TorsoMass,
                Quantity::ActuatorGear
            ]
        );
        assert_eq!(
            t.family("ant").unwrap().quantities().unwrap(),
            Quantity::ALL
        );
        assert_eq!(t.family("ant").unwrap().limbs.len(), 12);
        assert_eq!(t.task("ant").unwrap(), graphop_sim::Task::Ant);
        assert!(matches!(
            t.family("humanoid"),
            Err(SplitsError::UnknownFamily { .. })
        ));
    }

    /// The observation the benchmark notes make: every composition factor lies outside the
    /// training envelope and inside an extrapolation range, so the split is joint extrapolation.
    #[test]
    fn every_composition_factor_is_an_extrapolation() {
        let t = shipped();
        for c in t.compositions() {
            let m = &c.morphology;
            let mut factors: Vec<(Quantity, f64)> = Quantity::ALL
                .iter()
                .filter(|&&q| m.multipliers().get(q) != 1.0)
                .map(|&q| (q, m.multipliers().get(q)))
                .collect();
            factors.extend(m.overrides().iter().map(|o| (o.quantity, o.value)));
            for (q, v) in factors {
                let spec = t.quantity(q);
                assert!(!spec.envelope.contains(v), "{}: {q}={v}", c.name);
                assert!(spec.in_extrapolation(v), "{}: {q}={v}", c.name);
            }
        }
    }

    #[test]
    fn syntax_and_schema_errors_carry_a_location() {
        let text = SHIPPED.replace(
            "exclusion_radius = 0.10",
            "exclusion_radius = 0.10\nradius = 1",
        );
        let err = SplitTable::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(err.contains("t.toml") && err.contains("radius"), "{err}");
        assert!(err.contains("line"), "{err}");
        let text = SHIPPED.replace("[quantities.torso_mass]", "[quantities.torso_masses]");
        let err = SplitTable::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(err.contains("torso_masses"), "{err}");
        let text = SHIPPED.replace(
            "group = \"distal\", quantity = \"link_mass\"",
            "group = \"feet\", quantity = \"link_mass\"",
        );
        let err = SplitTable::parse(&text, "t.toml").unwrap_err().to_string();
        assert!(err.contains("feet"), "{err}");
    }

    #[test]
    fn range_errors_name_the_field() {
        expect_invalid(
            &SHIPPED.replace("envelope = [0.70, 1.30]", "envelope = [1.05, 1.30]"),
            "quantities.joint_damping.envelope",
        );
        expect_invalid(
            &SHIPPED.replace(
                "interpolation = [0.90, 1.00, 1.10]",
                "interpolation = [0.90, 1.00, 1.20]",
            ),
            "quantities.torso_mass.interpolation[2]",
        );
        expect_invalid(
            &SHIPPED.replace(
                "interpolation = [0.90, 1.00, 1.10]",
                "interpolation = [1.00, 0.90, 1.10]",
            ),
            "quantities.torso_mass.interpolation[1]",
        );
        expect_invalid(
            &SHIPPED.replace(
                "extrapolation_low = [0.40, 0.60]",
                "extrapolation_low = [0.40, 0.75]",
            ),
            "quantities.joint_damping.extrapolation_low",
        );
        expect_invalid(
            &SHIPPED.replace(
                "extrapolation_high = [1.30, 1.50]",
                "extrapolation_high = [1.20, 1.50]",
            ),
            "quantities.link_mass.extrapolation_high",
        );
        expect_invalid(
            &SHIPPED.replace("exclusion_radius = 0.10", "exclusion_radius = -0.1"),
            "design.exclusion_radius",
        );
        expect_invalid(
            &SHIPPED.replacen("width = 0.40", "width = 0.60", 1),
            "corners[0].width",
        );
        expect_invalid(
            &SHIPPED.replace(
                "distal = [\"bfoot\", \"ffoot\"]",
                "distal = [\"bfoot\", \"tail\"]",
            ),
            "families.half_cheetah.distal",
        );
        let swimmer =
            "quantities = [\"link_length\", \"link_mass\", \"torso_mass\", \"actuator_gear\"]";
        assert!(SHIPPED.contains(swimmer));
        for bad in [
            "quantities = [\"link_length\", \"link_masses\"]",
            "quantities = [\"link_length\", \"link_length\"]",
            "quantities = [\"link_length\"]",
        ] {
            expect_invalid(
                &SHIPPED.replace(swimmer, bad),
                "families.swimmer.quantities",
            );
        }
        let err = SplitTable::parse(
            &SHIPPED.replace(swimmer, "quantities = [\"link_length\", \"link_masses\"]"),
            "t.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("link_masses") && err.contains("t.toml"),
            "{err}"
        );
    }

    #[test]
    fn regression_multipliers_are_bounded() {
        // [1.25, 1e300] was accepted and wrote models with 1e300 link lengths.
        let high = SHIPPED.replace(
            "extrapolation_high = [1.25, 1.40]",
            "extrapolation_high = [1.25, 1e300]",
        );
        assert_ne!(high, SHIPPED);
        expect_invalid(&high, "quantities.link_length.extrapolation_high");
        let err = SplitTable::parse(&high, "t.toml").unwrap_err().to_string();
        assert!(err.contains("within [0.1, 10]"), "{err}");
        expect_invalid(
            &SHIPPED.replace(
                "extrapolation_low = [0.40, 0.60]",
                "extrapolation_low = [0.05, 0.60]",
            ),
            "quantities.joint_damping.extrapolation_low",
        );
        assert!(
            SplitTable::parse(
                &SHIPPED.replace(
                    "extrapolation_high = [1.25, 1.40]",
                    "extrapolation_high = [1.25, 10.0]",
                ),
                "t.toml"
            )
            .is_ok()
        );
    }

    #[test]
    fn composition_rules_are_enforced() {
        // The duplicated combination of the paper's first and last rows, kept twice.
        let split_rows = SHIPPED.replace(
            "table_rows = [\"link_length\", \"actuator_gear\"]\nmultipliers = { actuator_gear = 0.70 }\noverrides = [{ group = \"distal\", quantity = \"link_length\", value = 1.25 }]",
            "table_rows = [\"link_length\"]\nmultipliers = { actuator_gear = 0.70 }\noverrides = [{ group = \"distal\", quantity = \"link_length\", value = 1.25 }]\n\n[[compositions]]\nname = \"gear_with_distal_length\"\ntable_rows = [\"actuator_gear\"]\nmultipliers = { actuator_gear = 0.70 }\noverrides = [{ group = \"distal\", quantity = \"link_length\", value = 1.25 }]",
        );
        assert_ne!(split_rows, SHIPPED);
        expect_invalid(&split_rows, "compositions[1]");
        // A row listed twice: reported at its second owner.
        expect_invalid(
            &SHIPPED.replace(
                "table_rows = [\"link_mass\"]",
                "table_rows = [\"link_mass\", \"torso_mass\"]",
            ),
            "compositions[2].table_rows",
        );
        // A row nobody lists.
        expect_invalid(
            &SHIPPED.replace("table_rows = [\"joint_damping\"]", "table_rows = []"),
            "compositions[3].table_rows",
        );
        // An override the scope rules forbid.
        expect_invalid(
            &SHIPPED.replace(
                "group = \"distal\", quantity = \"link_mass\"",
                "group = \"torso\", quantity = \"link_mass\"",
            ),
            "compositions[1]",
        );
    }

    #[test]
    fn corner_membership_is_strict() {
        let t = shipped();
        let corner = &t.corners()[0];
        let mut u = [0.5; Quantity::COUNT];
        u[Quantity::LinkLength.index()] = 0.95;
        u[Quantity::ActuatorGear.index()] = 0.05;
        assert!(corner.contains(&u));
        u[Quantity::ActuatorGear.index()] = corner.width;
        assert!(!corner.contains(&u));
        u[Quantity::ActuatorGear.index()] = 0.05;
        u[Quantity::LinkLength.index()] = 1.0 - corner.width;
        assert!(!corner.contains(&u));
    }

    proptest! {
        /// A link_length row parses iff it satisfies the documented range rules; otherwise the
        /// error names a field of that row.
        #[test]
        fn quantity_rows_parse_iff_valid(
            (a, b) in (-0.1f64..0.45, -0.1f64..0.45),
            fractions in proptest::collection::vec(-0.1f64..1.1, 1..5),
            (gap_low, len_low) in (-0.05f64..0.2, -0.05f64..0.3),
            (gap_high, len_high) in (-0.05f64..0.2, -0.05f64..0.3),
        ) {
            // Parameterized around a valid row so that both outcomes occur often.
            let env = (1.0 - a, 1.0 + b);
            let interp: Vec<f64> = fractions.iter().map(|f| env.0 + f * (env.1 - env.0)).collect();
            let low = (env.0 - gap_low - len_low, env.0 - gap_low);
            let high = (env.1 + gap_high, env.1 + gap_high + len_high);
            let row = format!(
                "[quantities.link_length]\nenvelope = [{:?}, {:?}]\ninterpolation = {:?}\n\
                 extrapolation_low = [{:?}, {:?}]\nextrapolation_high = [{:?}, {:?}]\n",
                env.0, env.1, interp, low.0, low.1, high.0, high.1
            );
            let shipped_row = "[quantities.link_length]\nenvelope = [0.80, 1.20]\n\
                interpolation = [0.85, 0.95, 1.05, 1.15]\nextrapolation_low = [0.60, 0.75]\n\
                extrapolation_high = [1.25, 1.40]\n";
            prop_assert!(SHIPPED.contains(shipped_row));
            let text = SHIPPED.replace(shipped_row, &row);
            let valid = env.0 < 1.0
                && 1.0 < env.1
                && interp.iter().all(|&v| env.0 < v && v < env.1)
                && interp.windows(2).all(|w| w[0] < w[1])
                && MIN_MULTIPLIER <= low.0
                && low.0 < low.1
                && low.1 < env.0
                && high.0 < high.1
                && high.0 > env.1;
            match SplitTable::parse(&text, "p.toml") {
                Ok(t) => {
                    prop_assert!(valid);
                    prop_assert_eq!(&t.quantity(Quantity::LinkLength).interpolation, &interp);
                }
                Err(SplitsError::Invalid { field, .. }) => {
                    prop_assert!(!valid);
                    prop_assert!(field.starts_with("quantities.link_length."), "{}", field);
                }
                Err(other) => prop_assert!(false, "unexpected error {}", other),
            }
        }
    }
}
