//! Deterministic morphology edits (paper Section 6): each edit multiplies one canonical
//! MJCF quantity of named bodies by a factor, and [`apply`] returns the edited tree.
//!
//! Semantics, per [`Quantity`]:
//! * [`Quantity::LinkLength`] scales the contents of each named body's frame uniformly by
//!   k: capsule/cylinder half-lengths (or `fromto` end points), geom positions, the body's
//!   own joint anchors, child body positions, site positions and an explicit inertial's
//!   center. Radii stay. Every resized geom's mass is pinned to its pre-edit value (an
//!   explicit `mass`, density × volume when it was density-based), so length and mass are
//!   independent; the compiler (`inertiafromgeom`) recomputes the inertia. After all edits,
//!   each root body is shifted vertically so that the lowest geom point of its subtree at
//!   qpos0 keeps its canonical height; a root slide-z joint with a `ref` gets the same shift
//!   so that its qpos stays the absolute height.
//! * [`Quantity::LinkMass`] sets each geom mass of the named bodies to canonical mass × k
//!   (explicit `mass`; canonical = explicit mass if present, else density × volume).
//!   Inertia is never edited.
//! * [`Quantity::TorsoMass`] is `LinkMass` on the root body (`bodies` empty, or naming only
//!   root bodies).
//! * [`Quantity::JointDamping`] multiplies the effective damping (defaults applied, written
//!   explicitly) of the hinge and slide joints of the named non-root bodies — the joints
//!   that are edges of the morphology graph, never the root joints.
//! * [`Quantity::ActuatorGear`] multiplies the gear of the actuators driving the named
//!   bodies' joints; `ctrlrange` is unchanged.
//!
//! An edit with factor exactly 1 changes nothing, so the written model is byte-identical
//! to the unedited one. Mass and length edits commute. Unchanged numbers keep their text.

use crate::error::MjcfError;
use crate::frame::{self, Quat, Vec3};
use crate::inertia;
use crate::resolve::{Defaults, ResolvedGeom, ResolvedModel};
use crate::tree::{ActuatorChild, Body, BodyChild, Mjcf, Section};
use crate::value::{AttrValue, GeomType, JointType, Reals, set_attr};

/// The morphology quantity an edit scales (the rows of the paper's Table 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// Link geometry along the link.
    LinkLength,
    /// Link (geom) mass.
    LinkMass,
    /// Mass of the root body.
    TorsoMass,
    /// Damping of the limb joints.
    JointDamping,
    /// Actuator gear.
    ActuatorGear,
}

impl Quantity {
    /// Every quantity, in the order of the paper's Table 1.
    pub const ALL: [Self; 5] = [
        Self::LinkLength,
        Self::LinkMass,
        Self::TorsoMass,
        Self::JointDamping,
        Self::ActuatorGear,
    ];

    /// The quantity with the given [`Quantity::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|q| q.name() == name)
    }

    /// A short stable name (`link_length`, `link_mass`, `torso_mass`, `joint_damping`,
    /// `actuator_gear`).
    pub fn name(self) -> &'static str {
        match self {
            Self::LinkLength => "link_length",
            Self::LinkMass => "link_mass",
            Self::TorsoMass => "torso_mass",
            Self::JointDamping => "joint_damping",
            Self::ActuatorGear => "actuator_gear",
        }
    }
}

/// One edit: multiply `quantity` of `bodies` by `factor`.
#[derive(Debug, Clone, PartialEq)]
pub struct Edit {
    /// What to scale.
    pub quantity: Quantity,
    /// Names of the bodies concerned (may be empty only for [`Quantity::TorsoMass`]).
    pub bodies: Vec<String>,
    /// The multiplier, finite and > 0.
    pub factor: f64,
}

impl Edit {
    /// An edit of `quantity` on `bodies` by `factor`.
    pub fn new(quantity: Quantity, bodies: &[&str], factor: f64) -> Self {
        Self {
            quantity,
            bodies: bodies.iter().map(|b| (*b).to_string()).collect(),
            factor,
        }
    }
}

/// Applies `edits` in order and returns the edited model (the input is untouched).
pub fn apply(model: &Mjcf, edits: &[Edit]) -> Result<Mjcf, MjcfError> {
    let canonical = model.resolve()?;
    let mut out = model.clone();
    let mut lengths_changed = false;
    for edit in edits {
        let q = edit.quantity.name();
        if !edit.factor.is_finite() || edit.factor <= 0.0 {
            return Err(MjcfError::InvalidFactor {
                quantity: q,
                factor: edit.factor,
            });
        }
        let resolved = out.resolve()?;
        let bodies = target_bodies(&resolved, edit)?;
        if edit.factor == 1.0 {
            continue;
        }
        match edit.quantity {
            Quantity::LinkLength => {
                for &b in &bodies {
                    scale_length(&mut out, &resolved, b, edit.factor)?;
                }
                lengths_changed = true;
            }
            Quantity::LinkMass | Quantity::TorsoMass => {
                for &b in &bodies {
                    scale_mass(&mut out, &resolved, b, edit.factor, q)?;
                }
            }
            Quantity::JointDamping => {
                for &b in &bodies {
                    scale_damping(&mut out, &resolved, b, edit.factor, q)?;
                }
            }
            Quantity::ActuatorGear => scale_gear(&mut out, &resolved, &bodies, edit.factor, q)?,
        }
        check_edited(&out, q)?;
    }
    if lengths_changed {
        keep_floor_clearance(&mut out, &canonical)?;
    }
    Ok(out)
}

/// The edited model must still resolve with finite, non-negative physics: a factor that
/// overflows a length, mass, damping or gear is an error naming the quantity and element,
/// never an `inf` written into the model.
fn check_edited(model: &Mjcf, quantity: &'static str) -> Result<(), MjcfError> {
    let resolved = model.resolve()?;
    inertia::body_mass_properties(&resolved)?;
    let non_finite = |path: &str, field| MjcfError::EditedNonFinite {
        quantity,
        path: path.to_string(),
        field,
    };
    for b in &resolved.bodies {
        if !b.pos.iter().all(|x| x.is_finite()) {
            return Err(non_finite(&b.path, "pos"));
        }
    }
    for j in &resolved.joints {
        if !j.pos.iter().all(|x| x.is_finite()) {
            return Err(non_finite(&j.path, "pos"));
        }
        if !j.damping.is_finite() {
            return Err(non_finite(&j.path, "damping"));
        }
    }
    for a in &resolved.actuators {
        if !a.gear.iter().all(|x| x.is_finite()) {
            return Err(non_finite(&a.path, "gear"));
        }
    }
    Ok(())
}

fn target_bodies(resolved: &ResolvedModel, edit: &Edit) -> Result<Vec<usize>, MjcfError> {
    let q = edit.quantity.name();
    let mut out = Vec::with_capacity(edit.bodies.len());
    for name in &edit.bodies {
        let index = resolved
            .body_index(name)
            .ok_or_else(|| MjcfError::UnknownBody {
                quantity: q,
                name: name.clone(),
            })?;
        if out.contains(&index) {
            return Err(MjcfError::DuplicateBody {
                quantity: q,
                name: name.clone(),
            });
        }
        let is_root = resolved.bodies[index].parent.is_none();
        match edit.quantity {
            Quantity::TorsoMass if !is_root => {
                return Err(MjcfError::WrongBody {
                    quantity: q,
                    body: name.clone(),
                    reason: "is not a root body",
                });
            }
            Quantity::JointDamping if is_root => {
                return Err(MjcfError::WrongBody {
                    quantity: q,
                    body: name.clone(),
                    reason: "is a root body (root joints are never edited)",
                });
            }
            _ => {}
        }
        out.push(index);
    }
    if out.is_empty() {
        if edit.quantity == Quantity::TorsoMass {
            out = (0..resolved.bodies.len())
                .filter(|&i| resolved.bodies[i].parent.is_none())
                .collect();
        }
        if out.is_empty() {
            return Err(MjcfError::NoBodies { quantity: q });
        }
    }
    Ok(out)
}

fn scaled<const N: usize>(v: [f64; N], k: f64) -> [f64; N] {
    v.map(|x| x * k)
}

/// Writes `new` into `slot` unless nothing would change: an absent attribute whose
/// effective value stays the same stays absent; an equal value keeps its text.
fn put<T: AttrValue>(slot: &mut Option<crate::value::Attr<T>>, effective: &T, new: T) {
    if slot.is_none() && *effective == new {
        return;
    }
    set_attr(slot, new);
}

/// Runs `f` on the `index`-th body (MuJoCo order).
fn with_body<R>(model: &mut Mjcf, index: usize, f: impl FnOnce(&mut Body) -> R) -> R {
    let mut f = Some(f);
    let mut out = None;
    model.for_each_body_mut(|i, body| {
        if i == index
            && let Some(f) = f.take()
        {
            out = Some(f(body));
        }
    });
    match out {
        Some(r) => r,
        None => unreachable!("body index {index} comes from resolving this model"),
    }
}

/// A geom's resolved values with its effective `fromto` and `size` entries.
type GeomShape = (ResolvedGeom, Option<[f64; 6]>, Option<Vec<f64>>);

/// Link length × `k` on body `b`: geom `fromto` or length (`size[1]`) and position, joint,
/// child-body, site and inertial positions; geom masses are pinned (written out) so that
/// the length does not change the mass.
fn scale_length(
    model: &mut Mjcf,
    resolved: &ResolvedModel,
    b: usize,
    k: f64,
) -> Result<(), MjcfError> {
    let rb = &resolved.bodies[b];
    check_length_scalable(rb)?;
    let masses: Vec<Option<f64>> = rb
        .geoms
        .iter()
        .map(|g| match (g.kind, g.mass) {
            (GeomType::Sphere, _) | (_, Some(_)) => Ok(None),
            _ => inertia::geom_mass(g).map(Some),
        })
        .collect::<Result<_, _>>()?;
    let defaults = Defaults::of(model);
    let site_class = rb.childclass.clone();
    let joints: Vec<Vec3> = rb.joints.iter().map(|&j| resolved.joints[j].pos).collect();
    let geoms = geom_shapes(model, &defaults, rb, b);
    with_body(model, b, |body| {
        let mut gi = 0;
        let mut ji = 0;
        for child in &mut body.children {
            match child {
                BodyChild::Geom(g) => {
                    scale_geom_length(g, &geoms[gi], masses[gi], k);
                    gi += 1;
                }
                BodyChild::Joint(j) => {
                    put(&mut j.attrs.pos, &joints[ji], scaled(joints[ji], k));
                    ji += 1;
                }
                BodyChild::Body(child) => {
                    let pos = child.attrs.pos.as_ref().map_or([0.0; 3], |p| *p.value());
                    put(&mut child.attrs.pos, &pos, scaled(pos, k));
                }
                BodyChild::Site(s) => scale_site_length(s, &defaults, site_class.as_deref(), k),
                BodyChild::Inertial(i) => {
                    let pos = i.attrs.pos.as_ref().map_or([0.0; 3], |p| *p.value());
                    put(&mut i.attrs.pos, &pos, scaled(pos, k));
                }
                BodyChild::Camera(_) | BodyChild::Light(_) | BodyChild::Raw(_) => {}
            }
        }
    });
    Ok(())
}

/// Link length scales spheres, capsules and cylinders only.
fn check_length_scalable(rb: &crate::resolve::ResolvedBody) -> Result<(), MjcfError> {
    for g in &rb.geoms {
        if !matches!(
            g.kind,
            GeomType::Sphere | GeomType::Capsule | GeomType::Cylinder
        ) {
            return Err(MjcfError::UnsupportedGeom {
                quantity: Quantity::LinkLength.name(),
                path: g.path.clone(),
                kind: g.kind.keyword(),
            });
        }
    }
    Ok(())
}

/// The effective `fromto` and `size` of each geom of body `b` (from its class when not its
/// own), beside its resolved values.
fn geom_shapes(
    model: &Mjcf,
    defaults: &Defaults,
    rb: &crate::resolve::ResolvedBody,
    b: usize,
) -> Vec<GeomShape> {
    let body = model.bodies()[b];
    body.geoms()
        .zip(&rb.geoms)
        .map(|(g, rg)| {
            let class = g
                .attrs
                .class
                .as_ref()
                .map(|c| c.value().clone())
                .or_else(|| rb.childclass.clone())
                .unwrap_or_else(|| "main".to_string());
            let eff = g.attrs.inherit(
                &defaults
                    .class(&class)
                    .map(|c| c.geom.clone())
                    .unwrap_or_default(),
            );
            (
                rg.clone(),
                eff.fromto.map(|f| *f.value()),
                eff.size.map(|s| s.value().as_slice().to_vec()),
            )
        })
        .collect()
}

/// One geom's length × `k`: its `fromto`, or its length (`size[1]`, not for a sphere) and
/// position; a pinned mass is written out.
fn scale_geom_length(g: &mut crate::tree::Geom, shape: &GeomShape, mass: Option<f64>, k: f64) {
    let (rg, fromto, size) = shape;
    if let Some(ft) = fromto {
        put(&mut g.attrs.fromto, ft, scaled(*ft, k));
    } else {
        if rg.kind != GeomType::Sphere {
            let mut s = size.clone().unwrap_or_default();
            if s.len() < 2 {
                s.resize(2, 0.0);
            }
            let old = Reals::<3>::new(s.clone());
            s[1] *= k;
            if let (Some(old), Some(new)) = (old, Reals::<3>::new(s)) {
                put(&mut g.attrs.size, &old, new);
            }
        }
        put(&mut g.attrs.pos, &rg.pos, scaled(rg.pos, k));
    }
    if let Some(m) = mass {
        set_attr(&mut g.attrs.mass, m);
    }
}

/// One site's `fromto` or position × `k` (its class's when not its own).
fn scale_site_length(
    s: &mut crate::tree::Site,
    defaults: &Defaults,
    site_class: Option<&str>,
    k: f64,
) {
    let class = s
        .attrs
        .class
        .as_ref()
        .map(|c| c.value().clone())
        .or_else(|| site_class.map(str::to_string))
        .unwrap_or_else(|| "main".to_string());
    let eff = s.attrs.inherit(
        &defaults
            .class(&class)
            .map(|c| c.site.clone())
            .unwrap_or_default(),
    );
    if let Some(ft) = eff.fromto.map(|f| *f.value()) {
        put(&mut s.attrs.fromto, &ft, scaled(ft, k));
    } else {
        let pos = eff.pos.map_or([0.0; 3], |p| *p.value());
        put(&mut s.attrs.pos, &pos, scaled(pos, k));
    }
}

fn scale_mass(
    model: &mut Mjcf,
    resolved: &ResolvedModel,
    b: usize,
    k: f64,
    q: &'static str,
) -> Result<(), MjcfError> {
    let rb = &resolved.bodies[b];
    if rb.geoms.is_empty() {
        return Err(MjcfError::NothingToEdit {
            quantity: q,
            body: rb.name.clone().unwrap_or_default(),
            what: "geom",
        });
    }
    let masses: Vec<f64> = rb
        .geoms
        .iter()
        .map(inertia::geom_mass)
        .collect::<Result<_, _>>()?;
    with_body(model, b, |body| {
        let geoms = body.children.iter_mut().filter_map(|c| match c {
            BodyChild::Geom(g) => Some(g),
            _ => None,
        });
        for (g, m) in geoms.zip(&masses) {
            set_attr(&mut g.attrs.mass, m * k);
        }
    });
    Ok(())
}

fn scale_damping(
    model: &mut Mjcf,
    resolved: &ResolvedModel,
    b: usize,
    k: f64,
    q: &'static str,
) -> Result<(), MjcfError> {
    let rb = &resolved.bodies[b];
    let joints: Vec<(bool, f64)> = rb
        .joints
        .iter()
        .map(|&j| {
            let rj = &resolved.joints[j];
            (
                matches!(rj.kind, JointType::Hinge | JointType::Slide),
                rj.damping,
            )
        })
        .collect();
    if !joints.iter().any(|(limb, _)| *limb) {
        return Err(MjcfError::NothingToEdit {
            quantity: q,
            body: rb.name.clone().unwrap_or_default(),
            what: "hinge or slide joint",
        });
    }
    with_body(model, b, |body| {
        let js = body.children.iter_mut().filter_map(|c| match c {
            BodyChild::Joint(j) => Some(j),
            _ => None,
        });
        for (j, (limb, damping)) in js.zip(&joints) {
            if *limb {
                put(&mut j.attrs.damping, damping, damping * k);
            }
        }
    });
    Ok(())
}

fn scale_gear(
    model: &mut Mjcf,
    resolved: &ResolvedModel,
    bodies: &[usize],
    k: f64,
    q: &'static str,
) -> Result<(), MjcfError> {
    let targets: Vec<bool> = resolved
        .actuators
        .iter()
        .map(|a| {
            a.joint
                .is_some_and(|j| bodies.contains(&resolved.joints[j].body))
        })
        .collect();
    for &b in bodies {
        let drives = resolved
            .actuators
            .iter()
            .any(|a| a.joint.is_some_and(|j| resolved.joints[j].body == b));
        if !drives {
            return Err(MjcfError::NothingToEdit {
                quantity: q,
                body: resolved.bodies[b].name.clone().unwrap_or_default(),
                what: "actuated joint",
            });
        }
    }
    let mut index = 0;
    for section in &mut model.sections {
        let Section::Actuator(a) = section else {
            continue;
        };
        for child in &mut a.children {
            let ActuatorChild::Actuator(act) = child else {
                continue;
            };
            if targets[index] {
                let gear = resolved.actuators[index].gear;
                let new = scaled(gear, k);
                let len = new.iter().rposition(|&g| g != 0.0).map_or(1, |i| i + 1);
                let len = len.max(
                    act.attrs
                        .gear
                        .as_ref()
                        .map_or(1, |g| g.value().as_slice().len()),
                );
                if let (Some(old), Some(new)) = (
                    Reals::<6>::new(gear[..len].to_vec()),
                    Reals::<6>::new(new[..len].to_vec()),
                ) {
                    put(&mut act.attrs.gear, &old, new);
                }
            }
            index += 1;
        }
    }
    Ok(())
}

/// World frames of all bodies at qpos0 (the model's own pos/quat chain).
pub fn body_frames(resolved: &ResolvedModel) -> Vec<(Vec3, Quat)> {
    let mut frames: Vec<(Vec3, Quat)> = Vec::with_capacity(resolved.bodies.len());
    for b in &resolved.bodies {
        let frame = match b.parent {
            None => (b.pos, b.quat),
            Some(p) => {
                let (pp, pq) = frames[p];
                (
                    frame::add(pp, frame::rotate(pq, b.pos)),
                    frame::quat_mul(pq, b.quat),
                )
            }
        };
        frames.push(frame);
    }
    frames
}

/// Height of the lowest point of a geom placed at `pos`, `quat` in the world.
fn lowest_z(g: &ResolvedGeom, pos: Vec3, quat: Quat) -> Option<f64> {
    let r = frame::quat_to_mat(quat);
    let s = g.size;
    let az = r[2][2].abs();
    Some(match g.kind {
        GeomType::Sphere => pos[2] - s[0],
        GeomType::Capsule => pos[2] - az * s[1] - s[0],
        GeomType::Cylinder => pos[2] - az * s[1] - s[0] * (1.0 - az * az).max(0.0).sqrt(),
        GeomType::Box => pos[2] - (0..3).map(|i| r[2][i].abs() * s[i]).sum::<f64>(),
        GeomType::Ellipsoid => {
            pos[2] - (0..3).map(|i| (r[2][i] * s[i]).powi(2)).sum::<f64>().sqrt()
        }
        GeomType::Plane | GeomType::Hfield | GeomType::Mesh | GeomType::Sdf => return None,
    })
}

/// Lowest geom point at qpos0 of the subtree of each root body (`None` without geoms).
pub fn lowest_points(resolved: &ResolvedModel) -> Vec<(usize, Option<f64>)> {
    let frames = body_frames(resolved);
    let mut root_of = vec![0; resolved.bodies.len()];
    for (i, b) in resolved.bodies.iter().enumerate() {
        root_of[i] = b.parent.map_or(i, |p| root_of[p]);
    }
    let mut out: Vec<(usize, Option<f64>)> = (0..resolved.bodies.len())
        .filter(|&i| resolved.bodies[i].parent.is_none())
        .map(|i| (i, None))
        .collect();
    for (i, b) in resolved.bodies.iter().enumerate() {
        let (bp, bq) = frames[i];
        for g in &b.geoms {
            let pos = frame::add(bp, frame::rotate(bq, g.pos));
            let quat = frame::quat_mul(bq, g.quat);
            if let Some(z) = lowest_z(g, pos, quat)
                && let Some(slot) = out.iter_mut().find(|(r, _)| *r == root_of[i])
            {
                slot.1 = Some(slot.1.map_or(z, |m: f64| m.min(z)));
            }
        }
    }
    out
}

fn keep_floor_clearance(model: &mut Mjcf, canonical: &ResolvedModel) -> Result<(), MjcfError> {
    let before = lowest_points(canonical);
    let resolved = model.resolve()?;
    let after = lowest_points(&resolved);
    for ((root, old), (_, new)) in before.into_iter().zip(after) {
        let (Some(old), Some(new)) = (old, new) else {
            continue;
        };
        let shift = old - new;
        if shift == 0.0 {
            continue;
        }
        let rb = &resolved.bodies[root];
        let slide_z: Vec<Option<f64>> = rb
            .joints
            .iter()
            .map(|&j| {
                let rj = &resolved.joints[j];
                let vertical = rj.kind == JointType::Slide && (rj.axis[2] - 1.0).abs() < 1e-12;
                (vertical && rj.has_reference).then_some(rj.reference)
            })
            .collect();
        let pos = rb.pos;
        with_body(model, root, |body| {
            set_attr(&mut body.attrs.pos, [pos[0], pos[1], pos[2] + shift]);
            let js = body.children.iter_mut().filter_map(|c| match c {
                BodyChild::Joint(j) => Some(j),
                _ => None,
            });
            for (j, reference) in js.zip(&slide_z) {
                if let Some(r) = reference {
                    set_attr(&mut j.attrs.reference, r + shift);
                }
            }
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::inertia::body_mass_properties;
    use crate::tests::{MODELS, canonical};
    use proptest::prelude::*;

    fn model(name: &str) -> Mjcf {
        Mjcf::parse_str(&canonical(name)).unwrap()
    }

    /// Limb bodies (non-root) of each canonical model.
    fn limbs(name: &str) -> Vec<String> {
        let r = model(name).resolve().unwrap();
        r.bodies
            .iter()
            .filter(|b| b.parent.is_some())
            .map(|b| b.name.clone().unwrap())
            .collect()
    }

    fn masses(m: &Mjcf) -> Vec<f64> {
        body_mass_properties(&m.resolve().unwrap())
            .unwrap()
            .iter()
            .map(|p| p.mass)
            .collect()
    }

    const QUANTITIES: [Quantity; 5] = [
        Quantity::LinkLength,
        Quantity::LinkMass,
        Quantity::TorsoMass,
        Quantity::JointDamping,
        Quantity::ActuatorGear,
    ];

    fn edit_all(name: &str, quantity: Quantity, factor: f64) -> Edit {
        let bodies = if quantity == Quantity::TorsoMass {
            Vec::new()
        } else {
            limbs(name)
        };
        Edit {
            quantity,
            bodies,
            factor,
        }
    }

    #[test]
    fn quantity_names_round_trip() {
        for q in Quantity::ALL {
            assert_eq!(Quantity::from_name(q.name()), Some(q));
        }
        assert_eq!(Quantity::from_name("inertia"), None);
    }

    #[test]
    fn factor_one_is_byte_identical() {
        for name in MODELS {
            let m = model(name);
            let text = m.to_mjcf_string();
            for q in QUANTITIES {
                let edited = apply(&m, &[edit_all(name, q, 1.0)]).unwrap();
                assert_eq!(edited.to_mjcf_string(), text, "{name} {q:?}");
            }
        }
    }

    #[test]
    fn bad_factors_and_names_are_typed_errors() {
        let m = model("hopper");
        for f in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                apply(&m, &[Edit::new(Quantity::LinkMass, &["foot"], f)]),
                Err(MjcfError::InvalidFactor { .. })
            ));
        }
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::LinkMass, &["hand"], 1.1)]),
            Err(MjcfError::UnknownBody { .. })
        ));
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::LinkMass, &["hand"], 1.0)]),
            Err(MjcfError::UnknownBody { .. })
        ));
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::LinkMass, &["foot", "foot"], 1.1)]),
            Err(MjcfError::DuplicateBody { .. })
        ));
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::LinkMass, &[], 1.1)]),
            Err(MjcfError::NoBodies { .. })
        ));
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::TorsoMass, &["foot"], 1.1)]),
            Err(MjcfError::WrongBody { .. })
        ));
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::JointDamping, &["torso"], 1.1)]),
            Err(MjcfError::WrongBody { .. })
        ));
        assert!(matches!(
            apply(&m, &[Edit::new(Quantity::ActuatorGear, &["torso"], 1.1)]),
            Err(MjcfError::NothingToEdit { .. })
        ));
    }

    #[test]
    fn regression_overflowing_factors_are_errors_not_infinite_values() {
        // Lengths of 1e308 overflow the inertia; gears of 1e308 × 200 overflow to inf.
        let m = model("hopper");
        let length = apply(&m, &[edit_all("hopper", Quantity::LinkLength, 1e308)]);
        assert!(
            matches!(length, Err(MjcfError::Unphysical { .. })),
            "{length:?}"
        );
        let gear = apply(&m, &[edit_all("hopper", Quantity::ActuatorGear, 1e308)]);
        assert!(
            matches!(gear, Err(MjcfError::EditedNonFinite { field: "gear", .. })),
            "{gear:?}"
        );
    }

    #[test]
    fn damping_scales_limb_joints_only_and_gear_keeps_ctrlrange() {
        for name in MODELS {
            let m = model(name);
            let before = m.resolve().unwrap();
            let edited = apply(
                &m,
                &[
                    edit_all(name, Quantity::JointDamping, 1.3),
                    edit_all(name, Quantity::ActuatorGear, 0.7),
                ],
            )
            .unwrap();
            let after = edited.resolve().unwrap();
            for (a, b) in before.joints.iter().zip(&after.joints) {
                let root = before.bodies[a.body].parent.is_none();
                let want = if root { a.damping } else { a.damping * 1.3 };
                assert_eq!(b.damping, want, "{name} {:?}", a.name);
                assert_eq!((a.armature, a.stiffness), (b.armature, b.stiffness));
            }
            for (a, b) in before.actuators.iter().zip(&after.actuators) {
                assert_eq!(b.gear[0], a.gear[0] * 0.7);
                assert_eq!(a.ctrlrange, b.ctrlrange);
            }
            assert_eq!(
                masses(&m),
                masses(&edited),
                "{name}: damping and gear leave masses"
            );
        }
    }

    #[test]
    fn length_edit_keeps_floor_clearance_and_root_height_reference() {
        for name in MODELS {
            let m = model(name);
            let before = m.resolve().unwrap();
            let edited = apply(&m, &[edit_all(name, Quantity::LinkLength, 1.2)]).unwrap();
            let after = edited.resolve().unwrap();
            let (old, new) = (
                lowest_points(&before)[0].1.unwrap(),
                lowest_points(&after)[0].1.unwrap(),
            );
            assert!(
                (old - new).abs() < 1e-12,
                "{name}: lowest point {old} -> {new}"
            );
            let rootz = before.joint_index("rootz").unwrap();
            let shift = after.bodies[0].pos[2] - before.bodies[0].pos[2];
            assert!(shift > 0.0, "{name}: longer legs lift the torso");
            if before.joints[rootz].has_reference {
                assert_eq!(
                    after.joints[rootz].reference, after.bodies[0].pos[2],
                    "{name}: qpos[1] stays the absolute height"
                );
            } else {
                assert!(!after.joints[rootz].has_reference);
            }
            let text = edited.to_mjcf_string();
            assert!(
                !text.contains("inertial"),
                "inertia is left to the compiler"
            );
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        /// Link mass k multiplies the node mass by k (and touches no other body).
        #[test]
        fn mass_factor_scales_body_mass(which in 0usize..3, pick in any::<prop::sample::Index>(), k in 0.5f64..1.5) {
            let name = MODELS[which];
            let limbs = limbs(name);
            let body = &limbs[pick.index(limbs.len())];
            let m = model(name);
            let edited = apply(&m, &[Edit::new(Quantity::LinkMass, &[body.as_str()], k)]).unwrap();
            let index = m.resolve().unwrap().body_index(body).unwrap();
            for (i, (a, b)) in masses(&m).iter().zip(masses(&edited)).enumerate() {
                let want = if i == index { a * k } else { *a };
                prop_assert!((b - want).abs() <= 1e-12 * want, "{} body {}: {} vs {}", name, i, b, want);
            }
        }

        /// Link length k multiplies the link's geom length and its children's offsets by k,
        /// pins its mass, and commutes with a mass edit; written text parses back to the tree.
        #[test]
        fn length_factor_scales_link_length(which in 0usize..3, pick in any::<prop::sample::Index>(), k in 0.6f64..1.4, km in 0.5f64..1.5) {
            let name = MODELS[which];
            let limbs = limbs(name);
            let body = limbs[pick.index(limbs.len())].as_str();
            let m = model(name);
            let before = m.resolve().unwrap();
            let length = Edit::new(Quantity::LinkLength, &[body], k);
            let mass = Edit::new(Quantity::LinkMass, &[body], km);
            let edited = apply(&m, std::slice::from_ref(&length)).unwrap();
            let after = edited.resolve().unwrap();
            let b = before.body_index(body).unwrap();
            for (g0, g1) in before.bodies[b].geoms.iter().zip(&after.bodies[b].geoms) {
                prop_assert!((g1.size[1] - k * g0.size[1]).abs() <= 1e-12 * g0.size[1]);
                prop_assert_eq!(g1.size[0], g0.size[0]);
            }
            for c in before.children(b) {
                for axis in 0..3 {
                    prop_assert!((after.bodies[c].pos[axis] - k * before.bodies[c].pos[axis]).abs() < 1e-12);
                }
            }
            let (m0, m1) = (masses(&m), masses(&edited));
            prop_assert!((m1[b] - m0[b]).abs() <= 1e-12 * m0[b], "length pins the mass");
            let lm_tree = apply(&m, &[length.clone(), mass.clone()]).unwrap();
            let lm = lm_tree.to_mjcf_string();
            let ml = apply(&m, &[mass, length]).unwrap().to_mjcf_string();
            prop_assert_eq!(&lm, &ml, "mass and length edits commute");
            let reparsed = Mjcf::parse_str(&lm).unwrap();
            prop_assert_eq!(&reparsed, &lm_tree, "write -> parse is the identity on the edited tree");
            prop_assert_eq!(reparsed.to_mjcf_string(), lm);
        }
    }
}
