//! A morphology variant of a family: five family-wide multipliers plus overrides on named body
//! groups, its stable id, and the MJCF edits it implies.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::SplitsError;
use crate::groups::{BodyGroup, FamilyGroups};
use crate::quantity::{Multipliers, Quantity};

/// The factor of one quantity on one body group, replacing the family-wide multiplier there
/// (e.g. the distal links' length 1.25 of the table's first composition).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Override {
    /// The body group the factor applies to.
    pub group: BodyGroup,
    /// The quantity it scales.
    pub quantity: Quantity,
    /// The multiplier of the canonical quantity on that group.
    pub value: f64,
}

/// A validated morphology: multipliers, canonical (sorted, non-redundant) overrides and the
/// number of links appended to each distal chain (0 but in the `topology` split).
///
/// Invariants: every factor is finite and positive; each override is on a group that is a
/// proper part of its quantity's scope ([`BodyGroup::can_override`]); at most one override per
/// quantity; no override equals its multiplier. Together they make the representation of a
/// morphology unique, so its id is too.
#[derive(Debug, Clone, PartialEq)]
pub struct Morphology {
    multipliers: Multipliers,
    overrides: Vec<Override>,
    extra_links: u32,
}

/// The most links a morphology may append to each distal chain.
pub const MAX_EXTRA_LINKS: u32 = 8;

/// Which part of a morphology an edit comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EditSource {
    /// The family-wide multiplier of the quantity.
    Multiplier,
    /// An override on the named group.
    Override(BodyGroup),
}

/// One MJCF edit a morphology implies: scale `quantity` on `bodies` by `factor`.
///
/// For a body, `link_length` scales its geom extent and the offsets of its children,
/// `link_mass` / `torso_mass` its mass, `joint_damping` the damping of the joint attaching it
/// to its parent, `actuator_gear` the gear of the actuator driving that joint. Inertia is not
/// an edit: the compiler recomputes it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedEdit {
    /// The quantity scaled.
    pub quantity: Quantity,
    /// The bodies it is scaled on, in the family's body order.
    pub bodies: Vec<String>,
    /// The multiplier of the canonical value.
    pub factor: f64,
    /// Where the factor comes from.
    pub source: EditSource,
}

fn check_factor(what: &str, value: f64) -> Result<(), SplitsError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SplitsError::Morphology(format!(
            "{what} must be finite and positive, got {value}"
        )))
    }
}

impl Morphology {
    /// A morphology without overrides.
    pub fn from_multipliers(multipliers: Multipliers) -> Result<Morphology, SplitsError> {
        Morphology::new(multipliers, Vec::new())
    }

    /// Validates and canonicalizes (sorts) a morphology; see the type's invariants.
    pub fn new(
        multipliers: Multipliers,
        mut overrides: Vec<Override>,
    ) -> Result<Morphology, SplitsError> {
        for q in Quantity::ALL {
            check_factor(&format!("multiplier {q}"), multipliers.get(q))?;
        }
        for o in &overrides {
            check_factor(
                &format!("override {}.{}", o.group.name(), o.quantity),
                o.value,
            )?;
            if !o.group.can_override(o.quantity) {
                return Err(SplitsError::Morphology(format!(
                    "{} cannot be overridden on group `{}` (its multiplier applies to `{}`; only a proper part of that can be overridden)",
                    o.quantity,
                    o.group.name(),
                    BodyGroup::scope_of(o.quantity).name()
                )));
            }
            if o.value == multipliers.get(o.quantity) {
                return Err(SplitsError::Morphology(format!(
                    "override {}.{} = {} equals its multiplier (drop the override)",
                    o.group.name(),
                    o.quantity,
                    o.value
                )));
            }
        }
        overrides.sort_by_key(|o| (o.quantity, o.group));
        if let Some(w) = overrides
            .windows(2)
            .find(|w| w[0].quantity == w[1].quantity)
        {
            return Err(SplitsError::Morphology(format!(
                "{} is overridden twice",
                w[0].quantity
            )));
        }
        Ok(Morphology {
            multipliers,
            overrides,
            extra_links: 0,
        })
    }

    /// The same parameters with `links` links appended to the end of each distal chain (the
    /// paper's within-family topology extension; each appended link is a copy of the chain's
    /// last link after the parameter edits, see `graphop_mjcf::append_link`). More than
    /// [`MAX_EXTRA_LINKS`] is an error (a manifest cannot ask for an unbounded model).
    pub fn with_extra_links(mut self, links: u32) -> Result<Morphology, SplitsError> {
        if links > MAX_EXTRA_LINKS {
            return Err(SplitsError::Morphology(format!(
                "extra_links = {links}: at most {MAX_EXTRA_LINKS} links can be appended"
            )));
        }
        self.extra_links = links;
        Ok(self)
    }

    /// The links appended to the end of each distal chain (0: the family's own topology).
    pub fn extra_links(&self) -> u32 {
        self.extra_links
    }

    /// The family-wide multipliers.
    pub fn multipliers(&self) -> &Multipliers {
        &self.multipliers
    }

    /// The overrides, sorted by quantity.
    pub fn overrides(&self) -> &[Override] {
        &self.overrides
    }

    /// The quantities this morphology changes on some body (a multiplier other than 1 or an
    /// override), in [`Quantity::ALL`] order.
    pub fn changed_quantities(&self) -> Vec<Quantity> {
        Quantity::ALL
            .into_iter()
            .filter(|&q| {
                self.multipliers.get(q) != 1.0
                    || self
                        .overrides
                        .iter()
                        .any(|o| o.quantity == q && o.value != 1.0)
            })
            .collect()
    }

    /// Whether every quantity this morphology changes is one of `quantities` (a family's).
    pub fn changes_only(&self, quantities: &[Quantity]) -> bool {
        self.changed_quantities()
            .iter()
            .all(|q| quantities.contains(q))
    }

    /// The factor of `quantity` on `body`: the override if the body is in an overridden group,
    /// else the multiplier if the body is in the quantity's scope, else `None`.
    pub fn factor(&self, groups: &FamilyGroups, quantity: Quantity, body: &str) -> Option<f64> {
        if !groups.contains(BodyGroup::scope_of(quantity), body) {
            return None;
        }
        let overridden = self
            .overrides
            .iter()
            .find(|o| o.quantity == quantity && groups.contains(o.group, body));
        Some(overridden.map_or(self.multipliers.get(quantity), |o| o.value))
    }

    /// The canonical text the id hashes: a version tag, the family, every multiplier and every
    /// override, one per line, floats in Rust's shortest round-trip form, and the appended
    /// links when there are any (so the ids of the family's own topology do not change).
    pub fn canonical_text(&self, family: &str) -> String {
        let mut text = String::from("graphop-morphology-v1\n");
        let _ = writeln!(text, "family={family}");
        for q in Quantity::ALL {
            let _ = writeln!(text, "{q}={:?}", self.multipliers.get(q));
        }
        for o in &self.overrides {
            let _ = writeln!(
                text,
                "override {}.{}={:?}",
                o.group.name(),
                o.quantity,
                o.value
            );
        }
        if self.extra_links > 0 {
            let _ = writeln!(text, "extra_links={}", self.extra_links);
        }
        text
    }

    /// The stable id: the first 16 hex digits (64 bits) of the SHA-256 of
    /// [`Morphology::canonical_text`].
    pub fn id(&self, family: &str) -> String {
        let digest = Sha256::digest(self.canonical_text(family).as_bytes());
        digest[..8]
            .iter()
            .fold(String::with_capacity(16), |mut s, b| {
                let _ = write!(s, "{b:02x}");
                s
            })
    }

    /// The MJCF edits this morphology implies on a family: per quantity (table order), one edit
    /// per distinct factor other than 1, listing the bodies it applies to in the family's order.
    /// Multipliers apply to all limb links (`torso_mass` to the torso), overrides to their group.
    pub fn edits(&self, groups: &FamilyGroups) -> Vec<PlannedEdit> {
        let mut edits = Vec::new();
        for q in Quantity::ALL {
            let scope = groups.bodies(BodyGroup::scope_of(q));
            let mut sources: Vec<(EditSource, f64)> = Vec::new();
            if self.multipliers.get(q) != 1.0 {
                sources.push((EditSource::Multiplier, self.multipliers.get(q)));
            }
            for o in self.overrides.iter().filter(|o| o.quantity == q) {
                if o.value != 1.0 {
                    sources.push((EditSource::Override(o.group), o.value));
                }
            }
            for (source, factor) in sources {
                let bodies: Vec<String> = scope
                    .iter()
                    .filter(|b| {
                        let overridden_by = self
                            .overrides
                            .iter()
                            .find(|o| o.quantity == q && groups.contains(o.group, b))
                            .map(|o| o.group);
                        match source {
                            EditSource::Multiplier => overridden_by.is_none(),
                            EditSource::Override(g) => overridden_by == Some(g),
                        }
                    })
                    .cloned()
                    .collect();
                if !bodies.is_empty() {
                    edits.push(PlannedEdit {
                        quantity: q,
                        bodies,
                        factor,
                        source,
                    });
                }
            }
        }
        edits
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn walker() -> FamilyGroups {
        FamilyGroups {
            model: None,
            task: None,
            torso: "torso".into(),
            limbs: [
                "thigh",
                "leg",
                "foot",
                "thigh_left",
                "leg_left",
                "foot_left",
            ]
            .map(String::from)
            .to_vec(),
            distal: vec!["foot".into(), "foot_left".into()],
            quantities: None,
        }
    }

    fn distal_length(value: f64) -> Override {
        Override {
            group: BodyGroup::Distal,
            quantity: Quantity::LinkLength,
            value,
        }
    }

    #[test]
    fn changed_quantities_include_overrides() {
        let m = Morphology::new(
            Multipliers::one_factor(Quantity::ActuatorGear, 0.7),
            vec![distal_length(1.25)],
        )
        .unwrap();
        assert_eq!(
            m.changed_quantities(),
            [Quantity::LinkLength, Quantity::ActuatorGear]
        );
        assert!(m.changes_only(&[Quantity::LinkLength, Quantity::ActuatorGear]));
        assert!(!m.changes_only(&[Quantity::ActuatorGear, Quantity::LinkMass]));
        let canonical = Morphology::from_multipliers(Multipliers::CANONICAL).unwrap();
        assert!(canonical.changed_quantities().is_empty());
    }

    #[test]
    fn rejects_bad_factors_and_redundant_overrides() {
        assert!(
            Morphology::from_multipliers(Multipliers::one_factor(Quantity::LinkMass, 0.0)).is_err()
        );
        assert!(
            Morphology::from_multipliers(Multipliers::one_factor(Quantity::LinkMass, f64::NAN))
                .is_err()
        );
        let on_limbs = Override {
            group: BodyGroup::Limbs,
            ..distal_length(1.25)
        };
        assert!(Morphology::new(Multipliers::CANONICAL, vec![on_limbs]).is_err());
        let on_torso = Override {
            group: BodyGroup::Torso,
            quantity: Quantity::TorsoMass,
            value: 1.3,
        };
        assert!(Morphology::new(Multipliers::CANONICAL, vec![on_torso]).is_err());
        assert!(Morphology::new(Multipliers::CANONICAL, vec![distal_length(1.0)]).is_err());
        assert!(
            Morphology::new(
                Multipliers::CANONICAL,
                vec![distal_length(1.25), distal_length(1.3)]
            )
            .is_err()
        );
    }

    #[test]
    fn factor_resolves_overrides_and_scope() {
        let g = walker();
        let m = Morphology::new(
            Multipliers::one_factor(Quantity::ActuatorGear, 0.7),
            vec![distal_length(1.25)],
        )
        .unwrap();
        assert_eq!(m.factor(&g, Quantity::LinkLength, "foot_left"), Some(1.25));
        assert_eq!(m.factor(&g, Quantity::LinkLength, "thigh"), Some(1.0));
        assert_eq!(m.factor(&g, Quantity::ActuatorGear, "leg"), Some(0.7));
        assert_eq!(m.factor(&g, Quantity::LinkLength, "torso"), None);
        assert_eq!(m.factor(&g, Quantity::TorsoMass, "torso"), Some(1.0));
        assert_eq!(m.factor(&g, Quantity::TorsoMass, "thigh"), None);
    }

    #[test]
    fn edits_of_the_first_composition() {
        let g = walker();
        let m = Morphology::new(
            Multipliers::one_factor(Quantity::ActuatorGear, 0.7),
            vec![distal_length(1.25)],
        )
        .unwrap();
        let edits = m.edits(&g);
        assert_eq!(
            edits,
            vec![
                PlannedEdit {
                    quantity: Quantity::LinkLength,
                    bodies: vec!["foot".into(), "foot_left".into()],
                    factor: 1.25,
                    source: EditSource::Override(BodyGroup::Distal),
                },
                PlannedEdit {
                    quantity: Quantity::ActuatorGear,
                    bodies: g.limbs.clone(),
                    factor: 0.7,
                    source: EditSource::Multiplier,
                },
            ]
        );
    }

    #[test]
    fn edits_split_multiplier_and_override_bodies() {
        let g = walker();
        let m = Morphology::new(
            Multipliers::one_factor(Quantity::LinkLength, 0.9),
            vec![distal_length(1.25)],
        )
        .unwrap();
        let edits = m.edits(&g);
        assert_eq!(edits.len(), 2);
        assert_eq!(edits[0].bodies, ["thigh", "leg", "thigh_left", "leg_left"]);
        assert_eq!(edits[0].factor, 0.9);
        assert_eq!(edits[1].bodies, ["foot", "foot_left"]);
        assert!(
            Morphology::from_multipliers(Multipliers::CANONICAL)
                .unwrap()
                .edits(&g)
                .is_empty()
        );
    }

    #[test]
    fn id_is_stable_and_depends_on_everything() {
        let m = Morphology::new(
            Multipliers::one_factor(Quantity::ActuatorGear, 0.7),
            vec![distal_length(1.25)],
        )
        .unwrap();
        let id = m.id("hopper");
        assert_eq!(id.len(), 16);
        assert!(id.chars().all(|c| c.is_ascii_hexdigit()));
        assert_eq!(id, m.clone().id("hopper"));
        assert_ne!(id, m.id("walker2d"));
        let no_override =
            Morphology::from_multipliers(Multipliers::one_factor(Quantity::ActuatorGear, 0.7))
                .unwrap();
        assert_ne!(id, no_override.id("hopper"));
        // Pinned: the id must not change across versions of this crate.
        assert_eq!(
            m.canonical_text("hopper"),
            "graphop-morphology-v1\nfamily=hopper\nlink_length=1.0\nlink_mass=1.0\n\
             torso_mass=1.0\njoint_damping=1.0\nactuator_gear=0.7\n\
             override distal.link_length=1.25\n"
        );
    }

    proptest! {
        #[test]
        fn edits_cover_exactly_the_non_unit_factors(
            values in proptest::array::uniform5(prop_oneof![Just(1.0), 0.5f64..1.5]),
            distal in prop_oneof![Just(None), (0.5f64..1.5).prop_map(Some)],
        ) {
            let g = walker();
            let multipliers = Multipliers::from_array(values);
            let overrides: Vec<Override> = distal
                .filter(|v| *v != multipliers.link_mass)
                .map(|value| Override { group: BodyGroup::Distal, quantity: Quantity::LinkMass, value })
                .into_iter()
                .collect();
            let m = Morphology::new(multipliers, overrides).unwrap();
            let edits = m.edits(&g);
            for q in Quantity::ALL {
                for body in g.bodies(BodyGroup::scope_of(q)) {
                    let f = m.factor(&g, q, body).unwrap();
                    let hits: Vec<&PlannedEdit> = edits
                        .iter()
                        .filter(|e| e.quantity == q && e.bodies.contains(body))
                        .collect();
                    if f == 1.0 {
                        prop_assert!(hits.is_empty());
                    } else {
                        prop_assert_eq!(hits.len(), 1);
                        prop_assert_eq!(hits[0].factor, f);
                    }
                }
            }
        }

        #[test]
        fn override_order_does_not_change_the_id(a in 0.5f64..0.99, b in 1.01f64..1.5) {
            let o1 = distal_length(a);
            let o2 = Override { group: BodyGroup::Distal, quantity: Quantity::JointDamping, value: b };
            let m1 = Morphology::new(Multipliers::CANONICAL, vec![o1, o2]).unwrap();
            let m2 = Morphology::new(Multipliers::CANONICAL, vec![o2, o1]).unwrap();
            prop_assert_eq!(m1.id("hopper"), m2.id("hopper"));
        }
    }
}
