//! Topology edits for the paper's within-family topology extension (Sec. 3: "the benchmark
//! separates interpolation, parameter extrapolation, held-out parameter combinations, and
//! within-family topology extension"): [`append_link`] gives a chain one more link.

use crate::error::{Location, MjcfError};
use crate::tree::{ActuatorChild, Body, BodyChild, Mjcf, Section};
use crate::value::Attr;

/// What the errors of this module name as the edit.
const EDIT: &str = "append_link";

/// The model with one more link at the end of a chain: a copy of the leaf body `distal`
/// (its geoms, joints, inertial, sites, cameras and lights, with the same attributes),
/// attached to `distal` as its only child body and named `name`.
///
/// The copy sits in `distal`'s frame where `distal` sits in its parent's (the same `pos` and
/// orientation), so a chain of equal links such as Swimmer's grows by one equal link. Every
/// typed actuator that drives a joint of `distal` is copied right after itself, driving the
/// copied joint. Named elements of the copy are renamed `<name of the original>_<name>`; an
/// actuator's copy likewise. Tendons, sensors and contact pairs are not copied. The result is
/// resolved once, so a name clash or an invalid copy is an error here, not later in MuJoCo.
///
/// Errors: `distal` is unknown, a root body or not a leaf; `name` or a copied joint's name
/// is taken.
pub fn append_link(model: &Mjcf, distal: &str, name: &str) -> Result<Mjcf, MjcfError> {
    let resolved = model.resolve()?;
    let index = resolved
        .body_index(distal)
        .ok_or_else(|| MjcfError::UnknownBody {
            quantity: EDIT,
            name: distal.to_string(),
        })?;
    let wrong = |reason| MjcfError::WrongBody {
        quantity: EDIT,
        body: distal.to_string(),
        reason,
    };
    if resolved.bodies[index].parent.is_none() {
        return Err(wrong("is a root body (a chain grows at a link)"));
    }
    if resolved.children(index).next().is_some() {
        return Err(wrong(
            "has child bodies (only a chain's last link is copied)",
        ));
    }
    if let Some(taken) = resolved.body_index(name) {
        let b = &resolved.bodies[taken];
        return Err(MjcfError::DuplicateName {
            at: Location::new(&b.span, &b.path),
            kind: "body",
            name: name.to_string(),
        });
    }
    let mut out = model.clone();
    let mut joints = Vec::new();
    out.for_each_body_mut(|i, body| {
        if i == index {
            let link = copy_link(body, name);
            joints = joint_names(body);
            body.children.push(BodyChild::Body(link));
        }
    });
    for joint in &joints {
        let copy = format!("{joint}_{name}");
        if let Some(taken) = resolved.joint_index(&copy) {
            let j = &resolved.joints[taken];
            return Err(MjcfError::DuplicateName {
                at: Location::new(&j.span, &j.path),
                kind: "joint",
                name: copy,
            });
        }
    }
    copy_actuators(&mut out, &joints, name);
    out.resolve()?;
    Ok(out)
}

/// A copy of the leaf `body` named `name`, its named elements renamed.
fn copy_link(body: &Body, name: &str) -> Body {
    let mut link = body.clone();
    link.attrs.name = Some(Attr::new(name.to_string()));
    for child in &mut link.children {
        match child {
            BodyChild::Geom(g) => rename(&mut g.attrs.name, name),
            BodyChild::Joint(j) => rename(&mut j.attrs.name, name),
            BodyChild::Site(s) => rename(&mut s.attrs.name, name),
            BodyChild::Camera(c) | BodyChild::Light(c) => rename(&mut c.attrs.name, name),
            BodyChild::Body(_) | BodyChild::Inertial(_) | BodyChild::Raw(_) => {}
        }
    }
    link
}

/// `<original>_<suffix>` in place of a name, if there is one.
fn rename(slot: &mut Option<Attr<String>>, suffix: &str) {
    if let Some(a) = slot {
        *a = Attr::new(format!("{}_{suffix}", a.value()));
    }
}

/// Names of the joints directly in `body`.
fn joint_names(body: &Body) -> Vec<String> {
    body.children
        .iter()
        .filter_map(|c| match c {
            BodyChild::Joint(j) => j.attrs.name.as_ref().map(|n| n.value().clone()),
            _ => None,
        })
        .collect()
}

/// After every typed actuator driving one of `joints`, a copy driving the renamed joint.
fn copy_actuators(model: &mut Mjcf, joints: &[String], suffix: &str) {
    for section in &mut model.sections {
        let Section::Actuator(actuators) = section else {
            continue;
        };
        let mut children = Vec::with_capacity(actuators.children.len() + joints.len());
        for child in actuators.children.drain(..) {
            let copy = match &child {
                ActuatorChild::Actuator(a)
                    if a.attrs
                        .joint
                        .as_ref()
                        .is_some_and(|j| joints.contains(j.value())) =>
                {
                    let mut c = a.clone();
                    rename(&mut c.attrs.joint, suffix);
                    rename(&mut c.attrs.name, suffix);
                    Some(ActuatorChild::Actuator(c))
                }
                _ => None,
            };
            children.push(child);
            children.extend(copy);
        }
        actuators.children = children;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CHAIN: &str = r#"<mujoco model="chain">
  <worldbody>
    <body name="torso">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom name="t" type="capsule" fromto="1 0 0 0 0 0" size="0.1"/>
      <body name="mid" pos="0 0 0">
        <joint name="j1" axis="0 0 1"/>
        <geom name="m" type="capsule" fromto="0 0 0 -1 0 0" size="0.1"/>
        <body name="back" pos="-1 0 0">
          <joint name="j2" axis="0 0 1" damping="0.5"/>
          <geom name="b" type="capsule" fromto="0 0 0 -1 0 0" size="0.1"/>
          <site name="tip" pos="-1 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="a1" joint="j1" gear="150"/>
    <motor name="a2" joint="j2" gear="150"/>
  </actuator>
</mujoco>"#;

    fn chain() -> Mjcf {
        Mjcf::parse_str(CHAIN).unwrap()
    }

    #[test]
    fn a_chain_grows_by_one_equal_link() {
        let out = append_link(&chain(), "back", "back2").unwrap();
        let r = out.resolve().unwrap();
        let names: Vec<_> = r.bodies.iter().map(|b| b.name.clone().unwrap()).collect();
        assert_eq!(names, ["torso", "mid", "back", "back2"]);
        let back = r.body_index("back").unwrap();
        let new = r.body_index("back2").unwrap();
        assert_eq!(r.bodies[new].parent, Some(back));
        assert_eq!(r.bodies[new].pos, r.bodies[back].pos);
        let joint = r.joint_index("j2_back2").unwrap();
        assert_eq!(
            r.joints[joint].damping,
            r.joints[r.joint_index("j2").unwrap()].damping
        );
        let actuators: Vec<_> = out
            .actuators()
            .map(|a| {
                let joint = a.attrs.joint.as_ref().unwrap().value().clone();
                (a.attrs.name.as_ref().unwrap().value().clone(), joint)
            })
            .collect();
        let want = [("a1", "j1"), ("a2", "j2"), ("a2_back2", "j2_back2")];
        let want: Vec<_> = want.map(|(a, j)| (a.to_string(), j.to_string())).into();
        assert_eq!(actuators, want);
        // The copy has the same mass properties as the link it copies.
        let masses = crate::body_mass_properties(&r).unwrap();
        let mass = |i: usize| masses[i].mass;
        assert_eq!(mass(new), mass(back));
        // The written model parses back to the same bodies and joints.
        let back_again = Mjcf::parse_str(&out.to_mjcf_string())
            .unwrap()
            .resolve()
            .unwrap();
        let body_names = |m: &crate::ResolvedModel| -> Vec<_> {
            m.bodies
                .iter()
                .map(|b| (b.name.clone(), b.parent))
                .collect()
        };
        assert_eq!(body_names(&back_again), body_names(&r));
        assert_eq!(back_again.joints.len(), r.joints.len());
    }

    #[test]
    fn growing_twice_names_every_copy_apart() {
        let once = append_link(&chain(), "back", "back2").unwrap();
        let twice = append_link(&once, "back2", "back3").unwrap();
        let r = twice.resolve().unwrap();
        assert_eq!(r.bodies.len(), 5);
        assert!(r.joint_index("j2_back2_back3").is_some());
        assert_eq!(twice.actuators().count(), 4);
    }

    #[test]
    fn only_a_chains_last_link_grows() {
        let err = |distal, name| append_link(&chain(), distal, name).unwrap_err().to_string();
        assert_eq!(err("tail", "x"), "append_link: unknown body `tail`");
        assert!(
            err("torso", "x").contains("is a root body"),
            "{}",
            err("torso", "x")
        );
        assert!(
            err("mid", "x").contains("has child bodies"),
            "{}",
            err("mid", "x")
        );
        assert!(
            err("back", "mid").contains("duplicate body name `mid`"),
            "{}",
            err("back", "mid")
        );
    }
}
