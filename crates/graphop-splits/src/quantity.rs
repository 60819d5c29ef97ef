//! The five morphology quantities of Table `tab:morphology_splits` and a morphology's
//! multipliers of them.

use std::fmt;

use serde::{Deserialize, Serialize};

/// A morphology quantity of Table `tab:morphology_splits` (body inertia is not one: it is
/// recomputed from the edited geometry and mass).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Geometric length of a limb link (geom extent and the offsets of its children).
    LinkLength,
    /// Mass of a limb link.
    LinkMass,
    /// Mass of the torso.
    TorsoMass,
    /// Damping of the joint that attaches a limb link to its parent.
    JointDamping,
    /// Gear of the actuator that drives a limb link's joint.
    ActuatorGear,
}

impl Quantity {
    /// The quantities in the table's row order; a quantity's position is its coordinate index in
    /// the 5-D normalized space.
    pub const ALL: [Quantity; 5] = [
        Quantity::LinkLength,
        Quantity::LinkMass,
        Quantity::TorsoMass,
        Quantity::JointDamping,
        Quantity::ActuatorGear,
    ];

    /// The number of quantities (the dimension of the normalized space).
    pub const COUNT: usize = 5;

    /// The coordinate index of this quantity in [`Quantity::ALL`].
    pub fn index(self) -> usize {
        match self {
            Quantity::LinkLength => 0,
            Quantity::LinkMass => 1,
            Quantity::TorsoMass => 2,
            Quantity::JointDamping => 3,
            Quantity::ActuatorGear => 4,
        }
    }

    /// The snake_case name used in the split table and the JSON manifest.
    pub fn name(self) -> &'static str {
        match self {
            Quantity::LinkLength => "link_length",
            Quantity::LinkMass => "link_mass",
            Quantity::TorsoMass => "torso_mass",
            Quantity::JointDamping => "joint_damping",
            Quantity::ActuatorGear => "actuator_gear",
        }
    }

    /// The quantity of a table row name ([`Quantity::name`]), if there is one.
    pub fn from_name(name: &str) -> Option<Quantity> {
        Quantity::ALL.into_iter().find(|q| q.name() == name)
    }
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The five family-wide multipliers of a morphology: `torso_mass` scales the torso, the other
/// four scale every limb link (its length, mass, joint damping and actuator gear).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Multipliers {
    /// Link-length multiplier of every limb link.
    pub link_length: f64,
    /// Mass multiplier of every limb link.
    pub link_mass: f64,
    /// Mass multiplier of the torso.
    pub torso_mass: f64,
    /// Damping multiplier of every limb joint.
    pub joint_damping: f64,
    /// Gear multiplier of every actuator.
    pub actuator_gear: f64,
}

impl Multipliers {
    /// The canonical model: every multiplier 1.
    pub const CANONICAL: Multipliers = Multipliers {
        link_length: 1.0,
        link_mass: 1.0,
        torso_mass: 1.0,
        joint_damping: 1.0,
        actuator_gear: 1.0,
    };

    /// The multiplier of one quantity.
    pub fn get(&self, quantity: Quantity) -> f64 {
        match quantity {
            Quantity::LinkLength => self.link_length,
            Quantity::LinkMass => self.link_mass,
            Quantity::TorsoMass => self.torso_mass,
            Quantity::JointDamping => self.joint_damping,
            Quantity::ActuatorGear => self.actuator_gear,
        }
    }

    /// Sets the multiplier of one quantity.
    pub fn set(&mut self, quantity: Quantity, value: f64) {
        match quantity {
            Quantity::LinkLength => self.link_length = value,
            Quantity::LinkMass => self.link_mass = value,
            Quantity::TorsoMass => self.torso_mass = value,
            Quantity::JointDamping => self.joint_damping = value,
            Quantity::ActuatorGear => self.actuator_gear = value,
        }
    }

    /// The canonical model with one quantity changed.
    pub fn one_factor(quantity: Quantity, value: f64) -> Multipliers {
        let mut m = Multipliers::CANONICAL;
        m.set(quantity, value);
        m
    }

    /// The multipliers in [`Quantity::ALL`] order.
    pub fn to_array(&self) -> [f64; Quantity::COUNT] {
        Quantity::ALL.map(|q| self.get(q))
    }

    /// Multipliers from an array in [`Quantity::ALL`] order.
    pub fn from_array(values: [f64; Quantity::COUNT]) -> Multipliers {
        let mut m = Multipliers::CANONICAL;
        for q in Quantity::ALL {
            m.set(q, values[q.index()]);
        }
        m
    }
}

/// A partial set of multipliers as written in the split table; unlisted quantities are 1.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartialMultipliers {
    /// Link-length multiplier, if listed.
    pub link_length: Option<f64>,
    /// Link-mass multiplier, if listed.
    pub link_mass: Option<f64>,
    /// Torso-mass multiplier, if listed.
    pub torso_mass: Option<f64>,
    /// Joint-damping multiplier, if listed.
    pub joint_damping: Option<f64>,
    /// Actuator-gear multiplier, if listed.
    pub actuator_gear: Option<f64>,
}

impl PartialMultipliers {
    /// The listed value of one quantity.
    pub fn get(&self, quantity: Quantity) -> Option<f64> {
        match quantity {
            Quantity::LinkLength => self.link_length,
            Quantity::LinkMass => self.link_mass,
            Quantity::TorsoMass => self.torso_mass,
            Quantity::JointDamping => self.joint_damping,
            Quantity::ActuatorGear => self.actuator_gear,
        }
    }

    /// The full multipliers, with 1 for every unlisted quantity.
    pub fn complete(&self) -> Multipliers {
        let mut m = Multipliers::CANONICAL;
        for q in Quantity::ALL {
            if let Some(v) = self.get(q) {
                m.set(q, v);
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_matches_position_in_all() {
        for (i, q) in Quantity::ALL.iter().enumerate() {
            assert_eq!(q.index(), i);
        }
    }

    #[test]
    fn name_matches_serde_name() {
        for q in Quantity::ALL {
            let json = serde_json::to_string(&q).unwrap();
            assert_eq!(json, format!("\"{}\"", q.name()));
            assert_eq!(Quantity::from_name(q.name()), Some(q));
        }
        assert_eq!(Quantity::from_name("body_inertia"), None);
    }

    #[test]
    fn array_round_trip() {
        let m = Multipliers::from_array([0.8, 0.9, 1.1, 1.2, 1.3]);
        assert_eq!(m.link_length, 0.8);
        assert_eq!(m.actuator_gear, 1.3);
        assert_eq!(Multipliers::from_array(m.to_array()), m);
    }

    #[test]
    fn partial_completes_with_ones() {
        let p = PartialMultipliers {
            joint_damping: Some(1.4),
            ..Default::default()
        };
        assert_eq!(
            p.complete(),
            Multipliers::one_factor(Quantity::JointDamping, 1.4)
        );
    }
}
