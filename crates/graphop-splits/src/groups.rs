//! The body groups of a family that the split table speaks of: the torso, the limb links and
//! the distal links.

use serde::{Deserialize, Serialize};

use crate::quantity::Quantity;

/// A named group of bodies of a family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyGroup {
    /// The root body.
    Torso,
    /// Every non-torso body (the links).
    Limbs,
    /// The end links (Hopper: foot; Walker2d: both feet; HalfCheetah: bfoot and ffoot).
    Distal,
}

impl BodyGroup {
    /// The snake_case name used in the split table and the JSON manifest.
    pub fn name(self) -> &'static str {
        match self {
            BodyGroup::Torso => "torso",
            BodyGroup::Limbs => "limbs",
            BodyGroup::Distal => "distal",
        }
    }

    /// The group a quantity's family-wide multiplier applies to: the torso for `torso_mass`,
    /// the limbs for every other quantity.
    pub fn scope_of(quantity: Quantity) -> BodyGroup {
        match quantity {
            Quantity::TorsoMass => BodyGroup::Torso,
            _ => BodyGroup::Limbs,
        }
    }

    /// Whether an override of `quantity` on this group is meaningful: the group must be a proper
    /// part of the quantity's scope (an override on the whole scope is the multiplier itself,
    /// one outside it edits nothing). With the three groups this allows `distal` for the four
    /// limb quantities and nothing for `torso_mass`.
    pub fn can_override(self, quantity: Quantity) -> bool {
        matches!(
            (self, BodyGroup::scope_of(quantity)),
            (BodyGroup::Distal, BodyGroup::Limbs)
        )
    }
}

/// One family of the split table: the body groups the edits act on, with body names as in
/// its canonical MJCF model, and for a family of one's own the model file and the task.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FamilyGroups {
    /// The canonical MJCF file (absolute, or relative to the working directory); `None`:
    /// `data/models/<family>.xml`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<String>,
    /// The task, reward and termination included: one of graphop-sim's tasks (`hopper`,
    /// `walker2d`, `half_cheetah`); `None`: the task named like the family.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub task: Option<String>,
    /// The torso (root) body.
    pub torso: String,
    /// All non-torso bodies, in model order.
    pub limbs: Vec<String>,
    /// The distal links, a proper subset of `limbs`.
    pub distal: Vec<String>,
    /// The quantities that apply to the family, by table row name (at least two, no
    /// repeats); `None`: all five. Variants change no other quantity (docs/benchmark.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantities: Option<Vec<String>>,
}

impl FamilyGroups {
    /// The bodies of a group.
    pub fn bodies(&self, group: BodyGroup) -> &[String] {
        match group {
            BodyGroup::Torso => std::slice::from_ref(&self.torso),
            BodyGroup::Limbs => &self.limbs,
            BodyGroup::Distal => &self.distal,
        }
    }

    /// Whether a body belongs to a group.
    pub fn contains(&self, group: BodyGroup, body: &str) -> bool {
        self.bodies(group).iter().any(|b| b == body)
    }

    /// The quantities that apply to the family, in [`Quantity::ALL`] order (all five when the
    /// entry lists none). An unknown or repeated name, or fewer than two names, is an error
    /// message.
    pub fn quantities(&self) -> Result<Vec<Quantity>, String> {
        let Some(names) = &self.quantities else {
            return Ok(Quantity::ALL.to_vec());
        };
        let mut listed = Vec::with_capacity(names.len());
        for (i, name) in names.iter().enumerate() {
            let Some(q) = Quantity::from_name(name) else {
                let known: Vec<&str> = Quantity::ALL.iter().map(|q| q.name()).collect();
                return Err(format!(
                    "entry {i}: unknown quantity `{name}` (one of {known:?})"
                ));
            };
            if listed.contains(&q) {
                return Err(format!("entry {i}: quantity `{name}` is listed twice"));
            }
            listed.push(q);
        }
        if listed.len() < 2 {
            return Err(
                "must list at least two quantities (a multi-factor extrapolation changes two)"
                    .into(),
            );
        }
        listed.sort_unstable();
        Ok(listed)
    }

    /// Checks the groups against the bodies of the family's MJCF model (world body excluded):
    /// the torso must be one of them and the limbs exactly the others. Returns the first
    /// mismatch as a message.
    pub fn check_bodies<S: AsRef<str>>(&self, model_bodies: &[S]) -> Result<(), String> {
        let names: Vec<&str> = model_bodies.iter().map(AsRef::as_ref).collect();
        if !names.contains(&self.torso.as_str()) {
            return Err(format!("torso `{}` is not a body of the model", self.torso));
        }
        for limb in &self.limbs {
            if !names.contains(&limb.as_str()) {
                return Err(format!("limb `{limb}` is not a body of the model"));
            }
        }
        for name in &names {
            if *name != self.torso && !self.limbs.iter().any(|l| l == name) {
                return Err(format!(
                    "model body `{name}` is neither the torso nor a listed limb"
                ));
            }
        }
        Ok(())
    }

    /// Validates the group structure: non-empty unique names, the torso not a limb, the distal
    /// links a non-empty proper subset of the limbs. Returns `(field, message)` on failure.
    pub(crate) fn validate(&self) -> Result<(), (&'static str, String)> {
        if self.torso.is_empty() {
            return Err(("torso", "must not be empty".into()));
        }
        if let Some(task) = &self.task
            && task.parse::<graphop_sim::Task>().is_err()
        {
            let known: Vec<&str> = graphop_sim::Task::ALL.iter().map(|t| t.name()).collect();
            return Err(("task", format!("unknown task `{task}` (one of {known:?})")));
        }
        if self.model.as_deref() == Some("") {
            return Err(("model", "must not be empty".into()));
        }
        self.quantities()
            .map_err(|message| ("quantities", message))?;
        if self.limbs.is_empty() {
            return Err(("limbs", "must list at least one body".into()));
        }
        for (field, list) in [("limbs", &self.limbs), ("distal", &self.distal)] {
            for (i, name) in list.iter().enumerate() {
                if name.is_empty() {
                    return Err((field, format!("entry {i} is empty")));
                }
                if list[..i].contains(name) {
                    return Err((field, format!("body `{name}` is listed twice")));
                }
            }
        }
        if self.limbs.contains(&self.torso) {
            return Err((
                "limbs",
                format!("the torso `{}` must not be a limb", self.torso),
            ));
        }
        if self.distal.is_empty() {
            return Err(("distal", "must list at least one body".into()));
        }
        if let Some(d) = self.distal.iter().find(|d| !self.limbs.contains(d)) {
            return Err(("distal", format!("`{d}` is not one of the limbs")));
        }
        if self.distal.len() == self.limbs.len() {
            return Err((
                "distal",
                "must be a proper subset of the limbs (an override on all limbs is a multiplier)"
                    .into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hopper() -> FamilyGroups {
        FamilyGroups {
            model: None,
            task: None,
            torso: "torso".into(),
            limbs: vec!["thigh".into(), "leg".into(), "foot".into()],
            distal: vec!["foot".into()],
            quantities: None,
        }
    }

    #[test]
    fn scope_and_override_rules() {
        assert_eq!(BodyGroup::scope_of(Quantity::TorsoMass), BodyGroup::Torso);
        assert_eq!(BodyGroup::scope_of(Quantity::LinkLength), BodyGroup::Limbs);
        assert!(BodyGroup::Distal.can_override(Quantity::LinkLength));
        assert!(!BodyGroup::Limbs.can_override(Quantity::LinkLength));
        assert!(!BodyGroup::Torso.can_override(Quantity::TorsoMass));
        assert!(!BodyGroup::Distal.can_override(Quantity::TorsoMass));
    }

    #[test]
    fn valid_groups_pass_and_bodies_check() {
        let g = hopper();
        assert_eq!(g.validate(), Ok(()));
        assert!(g.check_bodies(&["torso", "thigh", "leg", "foot"]).is_ok());
        let err = g.check_bodies(&["torso", "thigh", "leg"]).unwrap_err();
        assert!(err.contains("foot"), "{err}");
        let err = g
            .check_bodies(&["torso", "thigh", "leg", "foot", "toe"])
            .unwrap_err();
        assert!(err.contains("toe"), "{err}");
    }

    #[test]
    fn invalid_groups_name_the_field() {
        let mut g = hopper();
        g.distal = vec!["heel".into()];
        assert_eq!(g.validate().unwrap_err().0, "distal");
        let mut g = hopper();
        g.limbs.push("torso".into());
        assert_eq!(g.validate().unwrap_err().0, "limbs");
        let mut g = hopper();
        g.distal = g.limbs.clone();
        assert_eq!(g.validate().unwrap_err().0, "distal");
        let mut g = hopper();
        g.limbs.push("leg".into());
        assert_eq!(g.validate().unwrap_err().0, "limbs");
    }

    #[test]
    fn quantities_default_to_all_and_are_checked() {
        let mut g = hopper();
        assert_eq!(g.quantities().unwrap(), Quantity::ALL);
        g.quantities = Some(vec!["actuator_gear".into(), "link_length".into()]);
        assert_eq!(
            g.quantities().unwrap(),
            [Quantity::LinkLength, Quantity::ActuatorGear]
        );
        for bad in [
            vec!["link_length", "body_inertia"],
            vec!["link_length", "link_length"],
            vec!["link_length"],
        ] {
            g.quantities = Some(bad.iter().map(|s| s.to_string()).collect());
            assert_eq!(g.validate().unwrap_err().0, "quantities", "{bad:?}");
        }
    }
}
