//! MuJoCo default resolution: class inheritance, `childclass`, element-local overrides and
//! MuJoCo's built-in defaults, giving the effective value of every attribute that the
//! morphology graph and the edits need, in MuJoCo's body and joint order.

use std::collections::HashMap;

use crate::error::{Location, MjcfError, Span};
use crate::frame::{self, Orientation, Quat, Vec3};
use crate::parse::{class_name, label_paths};
use crate::tree::{
    ActuatorAttrs, ActuatorChild, Body, BodyChild, DefaultChild, DefaultClass, GeomAttrs,
    InertialAttrs, JointAttrs, Mjcf, Section, SiteAttrs,
};
use crate::value::{ActuatorKind, Angle, Attr, Coordinate, GeomType, JointType, TriBool};

/// MuJoCo's built-in geom friction (slide, spin, roll).
pub const DEFAULT_FRICTION: [f64; 3] = [1.0, 0.005, 0.0001];
/// MuJoCo's built-in geom density (kg/m^3).
pub const DEFAULT_DENSITY: f64 = 1000.0;
/// MuJoCo's built-in actuator gear.
pub const DEFAULT_GEAR: [f64; 6] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];

/// The effective attributes of one default class (after inheritance).
#[derive(Debug, Clone, Default)]
pub struct ClassDefaults {
    /// Geom defaults.
    pub geom: GeomAttrs,
    /// Joint defaults.
    pub joint: JointAttrs,
    /// Site defaults.
    pub site: SiteAttrs,
    /// Actuator defaults (shared by all actuator kinds).
    pub actuator: ActuatorAttrs,
}

/// All default classes of a model, by name (`main` is the top-level class).
#[derive(Debug, Clone, Default)]
pub struct Defaults {
    classes: HashMap<String, ClassDefaults>,
}

impl Defaults {
    /// Collects the classes of `model` with inheritance applied.
    pub fn of(model: &Mjcf) -> Self {
        fn walk(
            class: &DefaultClass,
            top: bool,
            parent: &ClassDefaults,
            out: &mut HashMap<String, ClassDefaults>,
        ) {
            let mut own = parent.clone();
            let mut nested = Vec::new();
            for child in &class.children {
                match child {
                    DefaultChild::Geom(g) => own.geom = g.attrs.inherit(&own.geom),
                    DefaultChild::Joint(j) => own.joint = j.attrs.inherit(&own.joint),
                    DefaultChild::Site(s) => own.site = s.attrs.inherit(&own.site),
                    DefaultChild::Actuator(a) => own.actuator = a.attrs.inherit(&own.actuator),
                    DefaultChild::Class(c) => nested.push(c),
                    DefaultChild::Raw(_) => {}
                }
            }
            for c in nested {
                walk(c, false, &own, out);
            }
            out.insert(class_name(class, top), own);
        }
        let mut classes = HashMap::new();
        for section in &model.sections {
            if let Section::Default(d) = section {
                walk(d, true, &ClassDefaults::default(), &mut classes);
            }
        }
        classes.entry("main".to_string()).or_default();
        Self { classes }
    }

    /// The class named `name`.
    pub fn class(&self, name: &str) -> Option<&ClassDefaults> {
        self.classes.get(name)
    }
}

/// A body with its effective attributes (world excluded).
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedBody {
    /// Body name.
    pub name: Option<String>,
    /// Element path, e.g. `worldbody/body[torso]`.
    pub path: String,
    /// Index of the parent body in [`ResolvedModel::bodies`], `None` for the world.
    pub parent: Option<usize>,
    /// Depth in the kinematic tree (a body attached to the world has depth 0).
    pub depth: usize,
    /// Position in the parent frame.
    pub pos: Vec3,
    /// Orientation in the parent frame.
    pub quat: Quat,
    /// Geoms of the body.
    pub geoms: Vec<ResolvedGeom>,
    /// Joints of the body (indices into [`ResolvedModel::joints`]).
    pub joints: Vec<usize>,
    /// Explicit inertial, if present.
    pub inertial: Option<ResolvedInertial>,
    /// The default class applying to the body's children without their own `class`
    /// (its `childclass` or the nearest ancestor's; `None` means `main`).
    pub childclass: Option<String>,
    /// Source position.
    pub span: Span,
}

/// A geom's effective attributes.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedGeom {
    /// Geom name.
    pub name: Option<String>,
    /// Element path.
    pub path: String,
    /// Shape.
    pub kind: GeomType,
    /// Size with `fromto` applied (capsule/cylinder: radius, half-length; box/ellipsoid:
    /// half-sizes; sphere: radius).
    pub size: [f64; 3],
    /// Position in the body frame (`fromto` midpoint if given).
    pub pos: Vec3,
    /// Orientation in the body frame.
    pub quat: Quat,
    /// Explicit mass, if given (it overrides the density).
    pub mass: Option<f64>,
    /// Density.
    pub density: f64,
    /// Friction (slide, spin, roll).
    pub friction: [f64; 3],
    /// Contact type bits.
    pub contype: i32,
    /// Contact affinity bits.
    pub conaffinity: i32,
    /// Contact dimensionality.
    pub condim: i32,
    /// Geom group.
    pub group: i32,
    /// Whether the geom was given by `fromto`.
    pub from_fromto: bool,
    /// Source position.
    pub span: Span,
}

/// A joint's effective attributes; angles in radians.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedJoint {
    /// Joint name.
    pub name: Option<String>,
    /// Element path.
    pub path: String,
    /// Index of the joint's body in [`ResolvedModel::bodies`].
    pub body: usize,
    /// Kind.
    pub kind: JointType,
    /// Unit axis in the body frame.
    pub axis: Vec3,
    /// Anchor in the body frame.
    pub pos: Vec3,
    /// Limits (radians for hinges).
    pub range: [f64; 2],
    /// Whether the limits are active.
    pub limited: bool,
    /// Damping.
    pub damping: f64,
    /// Stiffness.
    pub stiffness: f64,
    /// Armature.
    pub armature: f64,
    /// Reference position (radians for hinges), i.e. qpos0.
    pub reference: f64,
    /// Whether `ref` was set (explicitly or by a default class).
    pub has_reference: bool,
    /// Source position.
    pub span: Span,
}

/// An explicit `<inertial>` with angles converted.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedInertial {
    /// Center of mass in the body frame.
    pub pos: Vec3,
    /// Orientation of the inertia frame.
    pub quat: Quat,
    /// Mass.
    pub mass: f64,
    /// Diagonal inertia in the inertia frame, or the full inertia (xx, yy, zz, xy, xz, yz).
    pub inertia: InertiaSpec,
}

/// How an explicit inertial gives its inertia.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InertiaSpec {
    /// `diaginertia`.
    Diagonal([f64; 3]),
    /// `fullinertia`.
    Full([f64; 6]),
}

/// An actuator's effective attributes.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedActuator {
    /// Actuator name.
    pub name: Option<String>,
    /// Element path.
    pub path: String,
    /// Actuator kind.
    pub kind: ActuatorKind,
    /// Index of the driven joint in [`ResolvedModel::joints`] (`joint` or
    /// `jointinparent`), `None` for other transmissions.
    pub joint: Option<usize>,
    /// A transmission other than a joint: its attribute (`tendon`, `site`, `cranksite` or
    /// `body`) and the element it names.
    pub other_transmission: Option<(String, String)>,
    /// Gear.
    pub gear: [f64; 6],
    /// Control range.
    pub ctrlrange: [f64; 2],
    /// Whether controls are clamped.
    pub ctrllimited: bool,
    /// Source position.
    pub span: Span,
}

/// The model with every default applied: what the graph builder and the edits read.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedModel {
    /// Angle unit of the source file.
    pub angle: Angle,
    /// `compiler@inertiafromgeom`.
    pub inertia_from_geom: TriBool,
    /// `compiler@settotalmass`, if set.
    pub settotalmass: Option<f64>,
    /// Geom groups contributing to body inertia.
    pub inertia_group_range: [i32; 2],
    /// Bodies in MuJoCo order (world excluded).
    pub bodies: Vec<ResolvedBody>,
    /// Joints in MuJoCo order (by body, then element order).
    pub joints: Vec<ResolvedJoint>,
    /// Geoms attached to the world body (e.g. the floor).
    pub world_geoms: Vec<ResolvedGeom>,
    /// Typed actuators in MuJoCo order.
    pub actuators: Vec<ResolvedActuator>,
}

impl ResolvedModel {
    /// Index of the body called `name`.
    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies
            .iter()
            .position(|b| b.name.as_deref() == Some(name))
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints
            .iter()
            .position(|j| j.name.as_deref() == Some(name))
    }

    /// Children of body `index` in MuJoCo order.
    pub fn children(&self, index: usize) -> impl Iterator<Item = usize> + '_ {
        self.bodies
            .iter()
            .enumerate()
            .filter(move |(_, b)| b.parent == Some(index))
            .map(|(i, _)| i)
    }
}

struct Ctx<'a> {
    defaults: &'a Defaults,
    angle: Angle,
    eulerseq: String,
}

impl Ctx<'_> {
    fn to_radians(&self, v: f64) -> f64 {
        match self.angle {
            Angle::Degree => v.to_radians(),
            Angle::Radian => v,
        }
    }

    fn class<'c>(
        &'c self,
        own: Option<&Attr<String>>,
        childclass: Option<&str>,
        at: impl FnOnce() -> Location,
    ) -> Result<&'c ClassDefaults, MjcfError> {
        let name = own
            .map(|a| a.value().as_str())
            .or(childclass)
            .unwrap_or("main");
        self.defaults
            .class(name)
            .ok_or_else(|| MjcfError::UnknownClass {
                at: at(),
                class: name.to_string(),
            })
    }

    #[allow(clippy::too_many_arguments)]
    fn orientation(
        &self,
        quat: Option<&Attr<[f64; 4]>>,
        axisangle: Option<&Attr<[f64; 4]>>,
        euler: Option<&Attr<[f64; 3]>>,
        xyaxes: Option<&Attr<[f64; 6]>>,
        zaxis: Option<&Attr<[f64; 3]>>,
        at: &dyn Fn() -> Location,
    ) -> Result<Option<Quat>, MjcfError> {
        let mut specs = Vec::new();
        if let Some(q) = quat {
            specs.push(("quat", q.text(), Orientation::Quat(*q.value())));
        }
        if let Some(a) = axisangle {
            let v = a.value();
            specs.push((
                "axisangle",
                a.text(),
                Orientation::AxisAngle([v[0], v[1], v[2]], self.to_radians(v[3])),
            ));
        }
        if let Some(e) = euler {
            let v = e.value();
            specs.push((
                "euler",
                e.text(),
                Orientation::Euler(
                    [
                        self.to_radians(v[0]),
                        self.to_radians(v[1]),
                        self.to_radians(v[2]),
                    ],
                    self.eulerseq.clone(),
                ),
            ));
        }
        if let Some(x) = xyaxes {
            let v = x.value();
            specs.push((
                "xyaxes",
                x.text(),
                Orientation::XyAxes([v[0], v[1], v[2]], [v[3], v[4], v[5]]),
            ));
        }
        if let Some(z) = zaxis {
            specs.push(("zaxis", z.text(), Orientation::ZAxis(*z.value())));
        }
        match specs.len() {
            0 => Ok(None),
            1 => {
                let (name, text, spec) = &specs[0];
                let invalid = |message: String| MjcfError::InvalidValue {
                    at: at(),
                    attribute: (*name).to_string(),
                    value: (*text).to_string(),
                    expected: format!("a valid orientation ({message})"),
                };
                let q = spec.to_quat().map_err(invalid)?;
                // Entries near f64::MAX overflow the norm: the "unit" result is then zero
                // or NaN, not a rotation.
                let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                if (norm - 1.0).abs() > 1e-6 || !norm.is_finite() {
                    return Err(invalid("its norm overflows".to_string()));
                }
                Ok(Some(q))
            }
            _ => Err(MjcfError::Structure {
                at: at(),
                message: format!(
                    "conflicting orientation attributes: {}",
                    specs
                        .iter()
                        .map(|(n, _, _)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            }),
        }
    }
}

fn val<T: Clone + crate::value::AttrValue>(a: &Option<Attr<T>>) -> Option<T> {
    a.as_ref().map(|a| a.value().clone())
}

/// Effective attributes of a geom: its own over its class over MuJoCo's built-ins.
pub fn resolve_geom(attrs: &GeomAttrs, class: &ClassDefaults) -> GeomAttrs {
    attrs.inherit(&class.geom)
}

fn geom(
    ctx: &Ctx<'_>,
    own: &GeomAttrs,
    class: &ClassDefaults,
    span: &Span,
    path: &str,
) -> Result<ResolvedGeom, MjcfError> {
    let at = || Location::new(span, path);
    let eff = resolve_geom(own, class);
    let kind = val(&eff.kind).unwrap_or(GeomType::Sphere);
    let mut size = eff
        .size
        .as_ref()
        .map_or([0.0; 3], |s| s.value().overlay([0.0; 3]));
    let from_fromto = eff.fromto.is_some();
    let (pos, quat) = match &eff.fromto {
        Some(ft) => fromto_frame(ft, kind, &mut size, &at)?,
        None => {
            let q = geom_orientation(ctx, own, class, &at)?;
            (val(&eff.pos).unwrap_or([0.0; 3]), q)
        }
    };
    check_geom_physics(&eff, kind, size, &at)?;
    Ok(ResolvedGeom {
        name: val(&own.name),
        path: path.to_string(),
        kind,
        size,
        pos,
        quat,
        mass: val(&eff.mass),
        density: val(&eff.density).unwrap_or(DEFAULT_DENSITY),
        friction: eff
            .friction
            .as_ref()
            .map_or(DEFAULT_FRICTION, |f| f.value().overlay(DEFAULT_FRICTION)),
        contype: val(&eff.contype).unwrap_or(1),
        conaffinity: val(&eff.conaffinity).unwrap_or(1),
        condim: val(&eff.condim).unwrap_or(3),
        group: val(&eff.group).unwrap_or(0),
        from_fromto,
        span: span.clone(),
    })
}

/// The frame of a geom given by `fromto`: centred between the two points, its z axis along
/// them, and its half-length written into the size slot MuJoCo reads for `kind`.
fn fromto_frame(
    ft: &Attr<[f64; 6]>,
    kind: GeomType,
    size: &mut [f64; 3],
    at: &dyn Fn() -> Location,
) -> Result<(Vec3, Quat), MjcfError> {
    let v = ft.value();
    let a = [v[0], v[1], v[2]];
    let b = [v[3], v[4], v[5]];
    let d = frame::sub(b, a);
    let len = frame::norm(d);
    if len < 1e-10 {
        return Err(MjcfError::InvalidValue {
            at: at(),
            attribute: "fromto".to_string(),
            value: ft.text().to_string(),
            expected: "two distinct points".to_string(),
        });
    }
    match kind {
        GeomType::Capsule | GeomType::Cylinder => size[1] = len / 2.0,
        GeomType::Box | GeomType::Ellipsoid => size[2] = len / 2.0,
        other => {
            return Err(MjcfError::Structure {
                at: at(),
                message: format!("fromto is not allowed for {} geoms", other.keyword()),
            });
        }
    }
    Ok((
        frame::scale(frame::add(a, b), 0.5),
        frame::z_to_vec(frame::scale(d, 1.0 / len)),
    ))
}

/// A geom's orientation without `fromto`: its own specification, else its class's, else the
/// identity.
fn geom_orientation(
    ctx: &Ctx<'_>,
    own: &GeomAttrs,
    class: &ClassDefaults,
    at: &dyn Fn() -> Location,
) -> Result<Quat, MjcfError> {
    let own_q = ctx.orientation(
        own.quat.as_ref(),
        own.axisangle.as_ref(),
        own.euler.as_ref(),
        own.xyaxes.as_ref(),
        own.zaxis.as_ref(),
        at,
    )?;
    match own_q {
        Some(q) => Ok(q),
        None => Ok(ctx
            .orientation(
                class.geom.quat.as_ref(),
                class.geom.axisangle.as_ref(),
                class.geom.euler.as_ref(),
                class.geom.xyaxes.as_ref(),
                class.geom.zaxis.as_ref(),
                at,
            )?
            .unwrap_or(frame::IDENTITY)),
    }
}

/// An effective attribute that must not be negative (MuJoCo: "mass, inertia or density
/// are negative"; for damping, armature and stiffness a negative value feeds energy in and
/// the simulation explodes at its first step).
fn non_negative(
    attr: Option<&Attr<f64>>,
    name: &str,
    at: &dyn Fn() -> Location,
) -> Result<(), MjcfError> {
    match attr {
        Some(a) if *a.value() < 0.0 => Err(MjcfError::InvalidValue {
            at: at(),
            attribute: name.to_string(),
            value: a.text().to_string(),
            expected: format!("a {name} >= 0"),
        }),
        _ => Ok(()),
    }
}

/// MuJoCo's physical checks on a geom: mass and density not negative, and the sizes its
/// shape uses (after `fromto`) positive ("sizes must be positive").
fn check_geom_physics(
    eff: &GeomAttrs,
    kind: GeomType,
    size: [f64; 3],
    at: &dyn Fn() -> Location,
) -> Result<(), MjcfError> {
    non_negative(eff.mass.as_ref(), "mass", at)?;
    non_negative(eff.density.as_ref(), "density", at)?;
    let used = match kind {
        GeomType::Sphere => 1,
        GeomType::Capsule | GeomType::Cylinder => 2,
        GeomType::Ellipsoid | GeomType::Box => 3,
        GeomType::Plane | GeomType::Hfield | GeomType::Mesh | GeomType::Sdf => 0,
    };
    if size[..used].iter().all(|&s| s > 0.0 && s.is_finite()) {
        return Ok(());
    }
    let (attribute, value) = match (&eff.fromto, &eff.size) {
        (Some(_), s) if size[..used].iter().all(|s| s.is_finite()) => {
            ("size", s.as_ref().map_or("", |s| s.text()))
        }
        (Some(f), _) => ("fromto", f.text()),
        (None, s) => ("size", s.as_ref().map_or("", |s| s.text())),
    };
    Err(MjcfError::InvalidValue {
        at: at(),
        attribute: attribute.to_string(),
        value: value.to_string(),
        expected: format!(
            "{used} positive finite size{} for a {} geom",
            if used == 1 { "" } else { "s" },
            kind.keyword()
        ),
    })
}

fn joint(
    ctx: &Ctx<'_>,
    own: &JointAttrs,
    class: &ClassDefaults,
    body: usize,
    span: &Span,
    path: &str,
) -> Result<ResolvedJoint, MjcfError> {
    let eff = own.inherit(&class.joint);
    let at = || Location::new(span, path);
    non_negative(eff.damping.as_ref(), "damping", &at)?;
    non_negative(eff.armature.as_ref(), "armature", &at)?;
    non_negative(eff.stiffness.as_ref(), "stiffness", &at)?;
    let kind = val(&eff.kind).unwrap_or(JointType::Hinge);
    let axis = val(&eff.axis).unwrap_or([0.0, 0.0, 1.0]);
    let n = frame::norm(axis);
    if !n.is_finite() || (n < 1e-10 && matches!(kind, JointType::Hinge | JointType::Slide)) {
        return Err(MjcfError::InvalidValue {
            at: Location::new(span, path),
            attribute: "axis".to_string(),
            value: eff
                .axis
                .as_ref()
                .map_or_else(String::new, |a| a.text().to_string()),
            expected: "a non-zero axis whose norm is finite".to_string(),
        });
    }
    let angular = matches!(kind, JointType::Hinge | JointType::Ball);
    let conv = |v: f64| if angular { ctx.to_radians(v) } else { v };
    let range = val(&eff.range).map_or([0.0, 0.0], |r| [conv(r[0]), conv(r[1])]);
    let limited = match val(&eff.limited) {
        Some(TriBool::True) => true,
        Some(TriBool::False) => false,
        Some(TriBool::Auto) | None => eff.range.is_some(),
    };
    Ok(ResolvedJoint {
        name: val(&own.name),
        path: path.to_string(),
        body,
        kind,
        axis: if n < 1e-10 {
            axis
        } else {
            frame::scale(axis, 1.0 / n)
        },
        pos: val(&eff.pos).unwrap_or([0.0; 3]),
        range,
        limited,
        damping: val(&eff.damping).unwrap_or(0.0),
        stiffness: val(&eff.stiffness).unwrap_or(0.0),
        armature: val(&eff.armature).unwrap_or(0.0),
        reference: val(&eff.reference).map_or(0.0, conv),
        has_reference: eff.reference.is_some(),
        span: span.clone(),
    })
}

/// `<freejoint>`: a free joint that, as in MuJoCo, takes no default class (zero damping,
/// armature and stiffness, unlimited, anchored at the body frame origin).
fn free_joint(raw: &crate::tree::RawElement, body: usize, path: &str) -> ResolvedJoint {
    ResolvedJoint {
        name: raw
            .attrs
            .iter()
            .find(|(k, _)| k == "name")
            .map(|(_, v)| v.clone()),
        path: path.to_string(),
        body,
        kind: JointType::Free,
        axis: [0.0, 0.0, 1.0],
        pos: [0.0; 3],
        range: [0.0, 0.0],
        limited: false,
        damping: 0.0,
        stiffness: 0.0,
        armature: 0.0,
        reference: 0.0,
        has_reference: false,
        span: raw.span.clone(),
    }
}

fn inertial(
    ctx: &Ctx<'_>,
    own: &InertialAttrs,
    span: &Span,
    path: &str,
) -> Result<ResolvedInertial, MjcfError> {
    let at = || Location::new(span, path);
    let mass = val(&own.mass).ok_or_else(|| MjcfError::Structure {
        at: at(),
        message: "inertial without `mass`".to_string(),
    })?;
    non_negative(own.mass.as_ref(), "mass", &at)?;
    if let Some(d) = &own.diaginertia
        && d.value().iter().any(|&x| x < 0.0)
    {
        return Err(MjcfError::InvalidValue {
            at: at(),
            attribute: "diaginertia".to_string(),
            value: d.text().to_string(),
            expected: "moments of inertia >= 0".to_string(),
        });
    }
    let inertia = match (val(&own.diaginertia), val(&own.fullinertia)) {
        (Some(d), None) => InertiaSpec::Diagonal(d),
        (None, Some(f)) => InertiaSpec::Full(f),
        _ => {
            return Err(MjcfError::Structure {
                at: at(),
                message: "inertial needs exactly one of `diaginertia`, `fullinertia`".to_string(),
            });
        }
    };
    let quat = ctx
        .orientation(
            own.quat.as_ref(),
            own.axisangle.as_ref(),
            own.euler.as_ref(),
            own.xyaxes.as_ref(),
            own.zaxis.as_ref(),
            &at,
        )?
        .unwrap_or(frame::IDENTITY);
    Ok(ResolvedInertial {
        pos: val(&own.pos).unwrap_or([0.0; 3]),
        quat,
        mass,
        inertia,
    })
}

/// Labels (tag, name) of a body's children, for element paths.
pub(crate) fn body_labels(body: &Body) -> Vec<(String, Option<String>)> {
    body.children
        .iter()
        .map(|c| match c {
            BodyChild::Body(b) => ("body".to_string(), val(&b.attrs.name)),
            BodyChild::Geom(g) => ("geom".to_string(), val(&g.attrs.name)),
            BodyChild::Joint(j) => ("joint".to_string(), val(&j.attrs.name)),
            BodyChild::Inertial(_) => ("inertial".to_string(), None),
            BodyChild::Site(s) => ("site".to_string(), val(&s.attrs.name)),
            BodyChild::Camera(c) => ("camera".to_string(), val(&c.attrs.name)),
            BodyChild::Light(l) => ("light".to_string(), val(&l.attrs.name)),
            BodyChild::Raw(r) => (
                r.name.clone(),
                r.attrs
                    .iter()
                    .find(|(k, _)| k == "name")
                    .map(|(_, v)| v.clone()),
            ),
        })
        .collect()
}

/// Element paths of the sections of a model.
pub(crate) fn section_paths(model: &Mjcf) -> Vec<String> {
    let labels: Vec<(String, Option<String>)> = model
        .sections
        .iter()
        .map(|s| match s {
            Section::Compiler(_) => ("compiler".to_string(), None),
            Section::Option(_) => ("option".to_string(), None),
            Section::Default(d) => ("default".to_string(), val(&d.attrs.class)),
            Section::Worldbody(_) => ("worldbody".to_string(), None),
            Section::Actuator(_) => ("actuator".to_string(), None),
            Section::Raw(r) => (r.name.clone(), None),
        })
        .collect();
    label_paths("", &labels)
}

struct Walk<'a> {
    ctx: Ctx<'a>,
    bodies: Vec<ResolvedBody>,
    joints: Vec<ResolvedJoint>,
    world_geoms: Vec<ResolvedGeom>,
}

impl Walk<'_> {
    /// Resolves the children of `body` (index `me`, `None` for the world): first its own
    /// geoms, joints and inertial, then its child bodies depth first, in MuJoCo order.
    fn children(
        &mut self,
        body: &Body,
        path: &str,
        me: Option<usize>,
        depth: usize,
        childclass: Option<&str>,
    ) -> Result<(), MjcfError> {
        let paths = label_paths(path, &body_labels(body));
        for (child, p) in body.children.iter().zip(&paths) {
            self.element(child, p, me, childclass)?;
        }
        for (child, p) in body.children.iter().zip(&paths) {
            let BodyChild::Body(b) = child else { continue };
            self.body(b, p, me, depth, childclass)?;
        }
        Ok(())
    }

    /// One geom, joint, free joint or inertial of body `me` (the world keeps only geoms).
    fn element(
        &mut self,
        child: &BodyChild,
        p: &str,
        me: Option<usize>,
        childclass: Option<&str>,
    ) -> Result<(), MjcfError> {
        match child {
            BodyChild::Geom(g) => {
                let class = self.ctx.class(g.attrs.class.as_ref(), childclass, || {
                    Location::new(&g.span, p)
                })?;
                let rg = geom(&self.ctx, &g.attrs, class, &g.span, p)?;
                match me {
                    Some(i) => self.bodies[i].geoms.push(rg),
                    None => self.world_geoms.push(rg),
                }
            }
            BodyChild::Joint(j) => {
                let Some(i) = me else { return Ok(()) };
                let class = self.ctx.class(j.attrs.class.as_ref(), childclass, || {
                    Location::new(&j.span, p)
                })?;
                let rj = joint(&self.ctx, &j.attrs, class, i, &j.span, p)?;
                self.bodies[i].joints.push(self.joints.len());
                self.joints.push(rj);
            }
            BodyChild::Raw(r) if r.name == "freejoint" => {
                let Some(i) = me else { return Ok(()) };
                self.bodies[i].joints.push(self.joints.len());
                self.joints.push(free_joint(r, i, p));
            }
            BodyChild::Inertial(inr) => {
                if let Some(i) = me {
                    self.bodies[i].inertial = Some(inertial(&self.ctx, &inr.attrs, &inr.span, p)?);
                }
            }
            BodyChild::Body(_)
            | BodyChild::Site(_)
            | BodyChild::Camera(_)
            | BodyChild::Light(_)
            | BodyChild::Raw(_) => {}
        }
        Ok(())
    }

    /// A child body of `me`: its frame and child class, then its own children.
    fn body(
        &mut self,
        b: &Body,
        p: &str,
        me: Option<usize>,
        depth: usize,
        childclass: Option<&str>,
    ) -> Result<(), MjcfError> {
        let at = || Location::new(&b.span, p);
        let quat = self
            .ctx
            .orientation(
                b.attrs.quat.as_ref(),
                b.attrs.axisangle.as_ref(),
                b.attrs.euler.as_ref(),
                b.attrs.xyaxes.as_ref(),
                b.attrs.zaxis.as_ref(),
                &at,
            )?
            .unwrap_or(frame::IDENTITY);
        let index = self.bodies.len();
        self.bodies.push(ResolvedBody {
            name: val(&b.attrs.name),
            path: p.to_string(),
            parent: me,
            depth: me.map_or(0, |_| depth),
            pos: val(&b.attrs.pos).unwrap_or([0.0; 3]),
            quat,
            geoms: Vec::new(),
            joints: Vec::new(),
            inertial: None,
            childclass: None,
            span: b.span.clone(),
        });
        let cc = b
            .attrs
            .childclass
            .as_ref()
            .map(|a| a.value().as_str())
            .or(childclass);
        if let Some(c) = cc {
            self.ctx.class(Some(&Attr::new(c.to_string())), None, at)?;
            self.bodies[index].childclass = Some(c.to_string());
        }
        self.children(b, p, Some(index), me.map_or(1, |_| depth + 1), cc)
    }
}

/// Every actuator with its class defaults applied, its joint resolved to an index (by
/// `joint` or `jointinparent`), and any other transmission (tendon, site, crank, body)
/// named.
fn resolve_actuators(
    model: &Mjcf,
    paths: &[String],
    walk: &Walk<'_>,
) -> Result<Vec<ResolvedActuator>, MjcfError> {
    // Joint names to their first index: one lookup per actuator, not a scan.
    let mut joint_ids: HashMap<&str, usize> = HashMap::with_capacity(walk.joints.len());
    for (i, j) in walk.joints.iter().enumerate() {
        if let Some(name) = j.name.as_deref() {
            joint_ids.entry(name).or_insert(i);
        }
    }
    let mut actuators = Vec::new();
    for (section, path) in model.sections.iter().zip(paths) {
        let Section::Actuator(a) = section else {
            continue;
        };
        for (child, p) in a.children.iter().zip(crate::parse::actuator_paths(a, path)) {
            if let ActuatorChild::Actuator(act) = child {
                actuators.push(resolve_actuator(act, p, &walk.ctx, &joint_ids)?);
            }
        }
    }
    Ok(actuators)
}

/// One actuator at element path `p`.
fn resolve_actuator(
    act: &crate::tree::Actuator,
    p: String,
    ctx: &Ctx<'_>,
    joint_ids: &HashMap<&str, usize>,
) -> Result<ResolvedActuator, MjcfError> {
    let at = || Location::new(&act.span, &p);
    let class = ctx.class(act.attrs.class.as_ref(), None, at)?;
    let eff = act.attrs.inherit(&class.actuator);
    let extra = |key: &str| {
        eff.extra
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.clone())
    };
    let joint_name = eff
        .joint
        .as_ref()
        .map(|j| j.value().clone())
        .or_else(|| extra("jointinparent"));
    let joint =
        match joint_name {
            Some(j) => Some(joint_ids.get(j.as_str()).copied().ok_or_else(|| {
                MjcfError::MissingReference {
                    at: at(),
                    kind: "joint",
                    name: j,
                }
            })?),
            None => None,
        };
    let other_transmission = ["tendon", "site", "cranksite", "body"]
        .into_iter()
        .find_map(|key| extra(key).map(|v| (key.to_string(), v)));
    let ctrllimited = match val(&eff.ctrllimited) {
        Some(TriBool::True) => true,
        Some(TriBool::False) => false,
        Some(TriBool::Auto) | None => eff.ctrlrange.is_some(),
    };
    Ok(ResolvedActuator {
        name: val(&act.attrs.name),
        kind: act.kind,
        joint,
        other_transmission,
        gear: eff
            .gear
            .as_ref()
            .map_or(DEFAULT_GEAR, |g| g.value().overlay(DEFAULT_GEAR)),
        ctrlrange: val(&eff.ctrlrange).unwrap_or([0.0, 0.0]),
        ctrllimited,
        span: act.span.clone(),
        path: p,
    })
}

impl Mjcf {
    /// Applies MuJoCo's default classes and built-in defaults to every body, geom, joint and
    /// actuator. Bodies come in MuJoCo's order (depth-first, parents first), joints by body.
    pub fn resolve(&self) -> Result<ResolvedModel, MjcfError> {
        let defaults = Defaults::of(self);
        let compiler = self.compiler();
        let c = compiler.map(|c| &c.attrs);
        if let Some(cc) = compiler
            && val(&cc.attrs.coordinate) == Some(Coordinate::Global)
        {
            return Err(MjcfError::Unsupported {
                at: Location::new(&cc.span, "compiler"),
                message: "compiler coordinate=\"global\" (write the model in local coordinates)"
                    .to_string(),
            });
        }
        let angle = c.and_then(|c| val(&c.angle)).unwrap_or(Angle::Degree);
        let eulerseq = c
            .and_then(|c| val(&c.eulerseq))
            .unwrap_or_else(|| "xyz".to_string());
        let group_range = c
            .and_then(|c| val(&c.inertiagrouprange))
            .unwrap_or([0.0, 5.0]);
        let mut walk = Walk {
            ctx: Ctx {
                defaults: &defaults,
                angle,
                eulerseq,
            },
            bodies: Vec::new(),
            joints: Vec::new(),
            world_geoms: Vec::new(),
        };
        let paths = section_paths(self);
        for (section, path) in self.sections.iter().zip(&paths) {
            if let Section::Worldbody(w) = section {
                walk.children(w, path, None, 0, None)?;
            }
        }
        let actuators = resolve_actuators(self, &paths, &walk)?;
        // Truncation is intended: MuJoCo reads the group range as integers.
        #[allow(clippy::cast_possible_truncation)]
        let inertia_group_range = [group_range[0] as i32, group_range[1] as i32];
        Ok(ResolvedModel {
            angle,
            inertia_from_geom: c
                .and_then(|c| val(&c.inertiafromgeom))
                .unwrap_or(TriBool::Auto),
            settotalmass: c.and_then(|c| val(&c.settotalmass)),
            inertia_group_range,
            bodies: walk.bodies,
            joints: walk.joints,
            world_geoms: walk.world_geoms,
            actuators,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MODEL: &str = r#"<mujoco>
  <compiler angle="degree"/>
  <default>
    <joint damping="1" armature="0.5" limited="true"/>
    <geom friction="0.7 0.1 0.1" contype="1" conaffinity="0"/>
    <motor ctrlrange="-0.4 0.4" ctrllimited="true"/>
    <default class="leg">
      <joint damping="3"/>
      <geom friction="0.5"/>
      <default class="foot"><geom density="500"/></default>
    </default>
  </default>
  <worldbody>
    <body name="torso" pos="0 0 1.25" childclass="leg">
      <joint name="rootz" type="slide" axis="0 0 1" damping="0" limited="false" ref="1.25"/>
      <geom name="torso_geom" type="capsule" size="0.05 0.2" class="main"/>
      <body name="thigh" euler="0 90 0">
        <joint name="hip" axis="0 -1 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" fromto="0 0 0 0 0 -0.45" size="0.05" friction="0.9"/>
        <body name="foot">
          <joint name="ankle" class="main"/>
          <geom name="foot_geom" class="foot" type="sphere" size="0.1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hip" gear="200" ctrlrange="-1 1"/>
    <motor joint="ankle"/>
  </actuator>
</mujoco>"#;

    #[test]
    fn defaults_follow_mujoco_inheritance() {
        let m = Mjcf::parse_str(MODEL).unwrap().resolve().unwrap();
        let names: Vec<_> = m.bodies.iter().map(|b| b.name.clone().unwrap()).collect();
        assert_eq!(names, ["torso", "thigh", "foot"]);
        assert_eq!(m.bodies[2].parent, Some(1));
        assert_eq!(m.bodies[2].depth, 2);
        let rootz = &m.joints[0];
        assert_eq!(
            (rootz.damping, rootz.armature, rootz.limited),
            (0.0, 0.5, false)
        );
        assert!(rootz.has_reference);
        let hip = &m.joints[1];
        assert_eq!(hip.damping, 3.0, "childclass leg applies to descendants");
        assert!((hip.range[0] + 150f64.to_radians()).abs() < 1e-15);
        assert_eq!(
            m.joints[2].damping, 1.0,
            "element class main overrides childclass"
        );
        let torso = &m.bodies[0].geoms[0];
        assert_eq!(torso.friction, [0.7, 0.1, 0.1]);
        let thigh = &m.bodies[1].geoms[0];
        assert_eq!(
            thigh.friction,
            [0.9, 0.1, 0.1],
            "partial friction keeps the default tail"
        );
        assert_eq!(thigh.size[1], 0.225);
        assert_eq!(thigh.pos, [0.0, 0.0, -0.225]);
        let foot = &m.bodies[2].geoms[0];
        assert_eq!(
            (foot.density, foot.friction[0], foot.conaffinity),
            (500.0, 0.5, 0)
        );
        assert_eq!(m.actuators[0].gear, [200.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(m.actuators[0].ctrlrange, [-1.0, 1.0]);
        assert_eq!(m.actuators[1].ctrlrange, [-0.4, 0.4]);
        assert_eq!(m.actuators[1].joint, Some(2));
        let q = m.bodies[1].quat;
        assert!((q[0] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
        assert!((q[2] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-15);
    }

    #[test]
    fn unknown_childclass_and_global_coordinates_are_errors() {
        let bad = MODEL.replace("childclass=\"leg\"", "childclass=\"arm\"");
        assert!(matches!(
            Mjcf::parse_str(&bad),
            Err(MjcfError::UnknownClass { .. })
        ));
        let global = MODEL.replace("angle=\"degree\"", "angle=\"degree\" coordinate=\"global\"");
        let parsed = Mjcf::parse_str(&global).unwrap();
        assert!(matches!(
            parsed.resolve(),
            Err(MjcfError::Unsupported { .. })
        ));
        let two = MODEL.replace("euler=\"0 90 0\"", "euler=\"0 90 0\" quat=\"1 0 0 0\"");
        assert!(matches!(
            Mjcf::parse_str(&two).unwrap().resolve(),
            Err(MjcfError::Structure { .. })
        ));
    }

    /// A one-body model with `joint` and `geom` attributes spliced in.
    fn one_body(joint: &str, geom: &str) -> String {
        format!(
            "<mujoco><worldbody><body name=\"b\"><joint name=\"j\" {joint}/>\
             <geom name=\"g\" type=\"capsule\" {geom}/></body></worldbody></mujoco>"
        )
    }

    fn resolve_err(text: &str) -> MjcfError {
        let model = Mjcf::parse_str(text).unwrap();
        match model.resolve() {
            Err(e) => e,
            Ok(r) => match crate::inertia::body_mass_properties(&r) {
                Err(e) => e,
                Ok(p) => panic!("accepted: {p:?}"),
            },
        }
    }

    fn invalid(e: &MjcfError) -> (&str, &str) {
        match e {
            MjcfError::InvalidValue {
                attribute, value, ..
            } => (attribute, value),
            other => panic!("unexpected {other}"),
        }
    }

    #[test]
    fn regression_huge_size_is_an_error_not_an_infinite_mass() {
        // size="1e200 0.2" gave mass and inertia inf/NaN, printed as JSON null.
        let e = resolve_err(&one_body("", "size=\"1e200 0.2\""));
        match &e {
            MjcfError::Unphysical { at, field, .. } => {
                assert_eq!(
                    (field.as_str(), at.path.as_str()),
                    ("size", "worldbody/body[b]/geom[g]")
                );
            }
            other => panic!("unexpected {other}"),
        }
        let e = resolve_err(&one_body(
            "",
            "fromto=\"0 0 -1e308 0 0 1e308\" size=\"0.1\"",
        ));
        assert_eq!(invalid(&e).0, "fromto", "{e}");
        let e = resolve_err(&one_body(
            "",
            "size=\"0.05 0.2\" pos=\"1e200 0 0\"/><geom size=\"0.1\"",
        ));
        assert!(
            matches!(&e, MjcfError::Unphysical { field, .. } if field == "pos"),
            "{e}"
        );
    }

    #[test]
    fn regression_negative_mass_density_and_damping_are_refused_with_the_field() {
        for (joint, geom, field, value) in [
            ("", "size=\"0.05 0.2\" mass=\"-5.0\"", "mass", "-5.0"),
            ("", "size=\"0.05 0.2\" density=\"-1e3\"", "density", "-1e3"),
            ("", "size=\"-0.05 0.2\"", "size", "-0.05 0.2"),
            ("", "size=\"0.05 0\"", "size", "0.05 0"),
            ("damping=\"-2\"", "size=\"0.05 0.2\"", "damping", "-2"),
            ("armature=\"-0.1\"", "size=\"0.05 0.2\"", "armature", "-0.1"),
            ("stiffness=\"-3\"", "size=\"0.05 0.2\"", "stiffness", "-3"),
        ] {
            let e = resolve_err(&one_body(joint, geom));
            assert_eq!(invalid(&e), (field, value), "{e}");
        }
        // From a default class: the error is at the element that uses it.
        let text = one_body("", "size=\"0.05 0.2\"").replace(
            "<worldbody>",
            "<default><joint damping=\"-1\"/></default><worldbody>",
        );
        let e = resolve_err(&text);
        assert_eq!(invalid(&e), ("damping", "-1"));
        assert!(e.to_string().contains("joint[j]"), "{e}");
        let inertial = "<mujoco><worldbody><body><joint/><inertial pos=\"0 0 0\" mass=\"-1\" \
                        diaginertia=\"1 1 1\"/></body></worldbody></mujoco>";
        assert_eq!(invalid(&resolve_err(inertial)).0, "mass");
    }

    #[test]
    fn regression_zero_quaternion_is_reported_with_its_text() {
        // It was reported as attribute `quat` = "".
        let text = one_body("", "size=\"0.05 0.2\" quat=\"0 0 0 0\"");
        assert_eq!(invalid(&resolve_err(&text)), ("quat", "0 0 0 0"));
        let text = one_body("", "size=\"0.05 0.2\" zaxis=\"0 0 0\"");
        assert_eq!(invalid(&resolve_err(&text)), ("zaxis", "0 0 0"));
    }

    #[test]
    fn regression_overflowing_orientations_and_axes_are_refused() {
        // Their norms overflow, so "normalizing" gave a zero quaternion or axis.
        let text = one_body("", "size=\"0.05 0.2\" quat=\"1e200 0 0 0\"");
        assert_eq!(invalid(&resolve_err(&text)).0, "quat");
        let text = one_body("axis=\"1e200 0 0\"", "size=\"0.05 0.2\"");
        assert_eq!(invalid(&resolve_err(&text)).0, "axis");
    }
}
