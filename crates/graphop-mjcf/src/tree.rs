//! The typed MJCF tree: the elements this crate understands, with every attribute it does
//! not model (and every element it does not model) kept verbatim for writing back.

// A model holds a few dozen elements; inline variants keep the tree easy to match on.
#![allow(clippy::large_enum_variant)]

use crate::error::{Location, MjcfError, Span};
use crate::value::{
    ActuatorKind, Angle, Attr, AttrValue, Coordinate, GeomType, JointType, Reals, TriBool,
};
use crate::xml::XmlElement;

/// An element this crate keeps verbatim (tag, attributes, text, children).
pub type RawElement = XmlElement;

/// Declares the typed attribute set of one MJCF element.
macro_rules! attributes {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[$fmeta:meta])* $field:ident : $ty:ty = $xml:literal, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq, Default)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: Option<Attr<$ty>>, )*
            /// Attributes this crate does not model, verbatim and in source order.
            pub extra: Vec<(String, String)>,
        }

        impl $name {
            /// XML names of the modelled attributes, in the order they are written.
            pub const NAMES: &'static [&'static str] = &[$($xml),*];

            pub(crate) fn from_xml(attrs: &[(String, String)], at: &dyn Fn() -> Location) -> Result<Self, MjcfError> {
                let mut out = Self::default();
                for (key, value) in attrs {
                    match key.as_str() {
                        $( $xml => {
                            out.$field = Some(Attr::<$ty>::parse(value).map_err(|expected| {
                                MjcfError::InvalidValue {
                                    at: at(),
                                    attribute: key.clone(),
                                    value: value.clone(),
                                    expected,
                                }
                            })?);
                        } )*
                        _ => out.extra.push((key.clone(), value.clone())),
                    }
                }
                Ok(out)
            }

            pub(crate) fn to_xml(&self) -> Vec<(String, String)> {
                let mut out = Vec::new();
                $( if let Some(a) = &self.$field {
                    out.push(($xml.to_string(), a.text().to_string()));
                } )*
                out.extend(self.extra.iter().cloned());
                out
            }

            /// MuJoCo default inheritance: attributes set here win, unset ones come from
            /// `base` (variable-length real vectors overwrite only their leading entries).
            pub fn inherit(&self, base: &Self) -> Self {
                let mut extra = self.extra.clone();
                for (k, v) in &base.extra {
                    if !extra.iter().any(|(own, _)| own == k) {
                        extra.push((k.clone(), v.clone()));
                    }
                }
                Self {
                    $( $field: match (&self.$field, &base.$field) {
                        (Some(own), Some(b)) => Some(own.inherit(b)),
                        (Some(own), None) => Some(own.clone()),
                        (None, b) => b.clone(),
                    }, )*
                    extra,
                }
            }
        }
    };
}

attributes! {
    /// Attributes of the `<mujoco>` root.
    pub struct MujocoAttrs {
        /// Model name.
        model: String = "model",
    }
}

attributes! {
    /// Attributes of `<compiler>`.
    pub struct CompilerAttrs {
        /// Unit of angles in the file.
        angle: Angle = "angle",
        /// Local or global frames.
        coordinate: Coordinate = "coordinate",
        /// Whether body inertias come from the geoms.
        inertiafromgeom: TriBool = "inertiafromgeom",
        /// Rescale all masses to this total.
        settotalmass: f64 = "settotalmass",
        /// Euler angle sequence (default `xyz`).
        eulerseq: String = "eulerseq",
        /// Geom groups that contribute to body inertia (default 0 5).
        inertiagrouprange: [f64; 2] = "inertiagrouprange",
    }
}

attributes! {
    /// Attributes of `<option>`.
    pub struct SimOptionAttrs {
        /// Integration time step.
        timestep: f64 = "timestep",
        /// Integrator name (`Euler`, `RK4`, `implicit`, …).
        integrator: String = "integrator",
        /// Gravity vector.
        gravity: [f64; 3] = "gravity",
    }
}

attributes! {
    /// Attributes of `<body>` (and of `<worldbody>`, which has none).
    pub struct BodyAttrs {
        /// Body name.
        name: String = "name",
        /// Default class for all elements inside this body.
        childclass: String = "childclass",
        /// Position in the parent frame.
        pos: [f64; 3] = "pos",
        /// Orientation quaternion (w, x, y, z).
        quat: [f64; 4] = "quat",
        /// Orientation as axis and angle.
        axisangle: [f64; 4] = "axisangle",
        /// Orientation as Euler angles (compiler `eulerseq`).
        euler: [f64; 3] = "euler",
        /// Orientation from the frame's x and y axes.
        xyaxes: [f64; 6] = "xyaxes",
        /// Orientation from the frame's z axis.
        zaxis: [f64; 3] = "zaxis",
    }
}

attributes! {
    /// Attributes of `<geom>`.
    pub struct GeomAttrs {
        /// Geom name.
        name: String = "name",
        /// Default class.
        class: String = "class",
        /// Shape.
        kind: GeomType = "type",
        /// Shape size (meaning depends on the type).
        size: Reals<3> = "size",
        /// Segment end points (capsule, cylinder, box, ellipsoid).
        fromto: [f64; 6] = "fromto",
        /// Position in the body frame.
        pos: [f64; 3] = "pos",
        /// Orientation quaternion.
        quat: [f64; 4] = "quat",
        /// Orientation as axis and angle.
        axisangle: [f64; 4] = "axisangle",
        /// Orientation as Euler angles.
        euler: [f64; 3] = "euler",
        /// Orientation from x and y axes.
        xyaxes: [f64; 6] = "xyaxes",
        /// Orientation from the z axis.
        zaxis: [f64; 3] = "zaxis",
        /// Density (kg/m^3) used when no mass is given.
        density: f64 = "density",
        /// Explicit mass.
        mass: f64 = "mass",
        /// Sliding, torsional, rolling friction.
        friction: Reals<3> = "friction",
        /// Contact type bits.
        contype: i32 = "contype",
        /// Contact affinity bits.
        conaffinity: i32 = "conaffinity",
        /// Contact dimensionality.
        condim: i32 = "condim",
        /// Geom group.
        group: i32 = "group",
        /// Contact margin.
        margin: f64 = "margin",
    }
}

attributes! {
    /// Attributes of `<joint>`.
    pub struct JointAttrs {
        /// Joint name.
        name: String = "name",
        /// Default class.
        class: String = "class",
        /// Joint kind.
        kind: JointType = "type",
        /// Joint axis in the body frame.
        axis: [f64; 3] = "axis",
        /// Joint anchor in the body frame.
        pos: [f64; 3] = "pos",
        /// Joint limits (compiler angle units for hinges).
        range: [f64; 2] = "range",
        /// Whether the limits are active.
        limited: TriBool = "limited",
        /// Viscous damping.
        damping: f64 = "damping",
        /// Spring stiffness.
        stiffness: f64 = "stiffness",
        /// Rotor inertia added to the joint's DOF.
        armature: f64 = "armature",
        /// Reference position (qpos0).
        reference: f64 = "ref",
        /// Spring rest position.
        springref: f64 = "springref",
    }
}

attributes! {
    /// Attributes of `<inertial>`.
    pub struct InertialAttrs {
        /// Center of mass in the body frame.
        pos: [f64; 3] = "pos",
        /// Inertia frame orientation.
        quat: [f64; 4] = "quat",
        /// Inertia frame as axis and angle.
        axisangle: [f64; 4] = "axisangle",
        /// Inertia frame as Euler angles.
        euler: [f64; 3] = "euler",
        /// Inertia frame from x and y axes.
        xyaxes: [f64; 6] = "xyaxes",
        /// Inertia frame from the z axis.
        zaxis: [f64; 3] = "zaxis",
        /// Body mass.
        mass: f64 = "mass",
        /// Principal moments.
        diaginertia: [f64; 3] = "diaginertia",
        /// Full inertia (xx, yy, zz, xy, xz, yz).
        fullinertia: [f64; 6] = "fullinertia",
    }
}

attributes! {
    /// Attributes of `<site>`.
    pub struct SiteAttrs {
        /// Site name.
        name: String = "name",
        /// Default class.
        class: String = "class",
        /// Site shape.
        kind: GeomType = "type",
        /// Position in the body frame.
        pos: [f64; 3] = "pos",
        /// Size.
        size: Reals<3> = "size",
        /// Segment end points.
        fromto: [f64; 6] = "fromto",
        /// Orientation quaternion.
        quat: [f64; 4] = "quat",
    }
}

attributes! {
    /// Attributes of `<camera>` and `<light>` that this crate reads.
    pub struct CameraAttrs {
        /// Name.
        name: String = "name",
        /// Default class.
        class: String = "class",
        /// Position in the body frame.
        pos: [f64; 3] = "pos",
    }
}

attributes! {
    /// Attributes of actuators (`<motor>`, `<position>`, `<velocity>`, `<general>`).
    pub struct ActuatorAttrs {
        /// Actuator name.
        name: String = "name",
        /// Default class.
        class: String = "class",
        /// The joint this actuator drives.
        joint: String = "joint",
        /// Transmission gear (first entry scales the joint force).
        gear: Reals<6> = "gear",
        /// Control range.
        ctrlrange: [f64; 2] = "ctrlrange",
        /// Whether controls are clamped to `ctrlrange`.
        ctrllimited: TriBool = "ctrllimited",
    }
}

attributes! {
    /// Attributes of `<default>`.
    pub struct DefaultAttrs {
        /// Class name (`main` for the top-level default when omitted).
        class: String = "class",
    }
}

/// A leaf element: typed attributes, verbatim children, source position.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Element<A> {
    /// The element's attributes.
    pub attrs: A,
    /// Child elements this crate does not model, verbatim.
    pub children: Vec<RawElement>,
    /// Source position.
    pub span: Span,
}

/// `<compiler>`.
pub type Compiler = Element<CompilerAttrs>;
/// `<option>`.
pub type SimOption = Element<SimOptionAttrs>;
/// `<geom>`.
pub type Geom = Element<GeomAttrs>;
/// `<joint>`.
pub type Joint = Element<JointAttrs>;
/// `<inertial>`.
pub type Inertial = Element<InertialAttrs>;
/// `<site>`.
pub type Site = Element<SiteAttrs>;
/// `<camera>` or `<light>` (same typed attributes).
pub type Camera = Element<CameraAttrs>;

/// An actuator of one of the typed kinds.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    /// Which actuator element.
    pub kind: ActuatorKind,
    /// Typed attributes.
    pub attrs: ActuatorAttrs,
    /// Verbatim children.
    pub children: Vec<RawElement>,
    /// Source position.
    pub span: Span,
}

/// A child of a `<body>` or `<worldbody>`.
#[derive(Debug, Clone, PartialEq)]
pub enum BodyChild {
    /// Nested body.
    Body(Body),
    /// Geom.
    Geom(Geom),
    /// Joint.
    Joint(Joint),
    /// Explicit inertial.
    Inertial(Inertial),
    /// Site.
    Site(Site),
    /// Camera.
    Camera(Camera),
    /// Light.
    Light(Camera),
    /// Anything else, verbatim (e.g. `freejoint`).
    Raw(RawElement),
}

/// A `<body>` (or the `<worldbody>`, whose attributes are empty).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Body {
    /// Typed attributes.
    pub attrs: BodyAttrs,
    /// Children in source order.
    pub children: Vec<BodyChild>,
    /// Source position.
    pub span: Span,
}

/// A child of a `<default>` class.
#[derive(Debug, Clone, PartialEq)]
pub enum DefaultChild {
    /// Nested class (inherits from this one).
    Class(DefaultClass),
    /// Geom defaults.
    Geom(Geom),
    /// Joint defaults.
    Joint(Joint),
    /// Site defaults.
    Site(Site),
    /// Actuator defaults (any actuator kind sets the class's one actuator default).
    Actuator(Actuator),
    /// Anything else, verbatim.
    Raw(RawElement),
}

/// A `<default>` class.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DefaultClass {
    /// Typed attributes.
    pub attrs: DefaultAttrs,
    /// Children in source order.
    pub children: Vec<DefaultChild>,
    /// Source position.
    pub span: Span,
}

/// A child of the `<actuator>` section.
#[derive(Debug, Clone, PartialEq)]
pub enum ActuatorChild {
    /// A typed actuator.
    Actuator(Actuator),
    /// Another actuator kind, verbatim.
    Raw(RawElement),
}

/// The `<actuator>` section.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ActuatorSection {
    /// Attributes, verbatim.
    pub extra: Vec<(String, String)>,
    /// Actuators in source order.
    pub children: Vec<ActuatorChild>,
    /// Source position.
    pub span: Span,
}

/// A top-level section of the model.
#[derive(Debug, Clone, PartialEq)]
pub enum Section {
    /// `<compiler>`.
    Compiler(Compiler),
    /// `<option>`.
    Option(SimOption),
    /// The top-level `<default>`.
    Default(DefaultClass),
    /// `<worldbody>`.
    Worldbody(Body),
    /// `<actuator>`.
    Actuator(ActuatorSection),
    /// Anything else (`size`, `visual`, `asset`, `contact`, `sensor`, …), verbatim.
    Raw(RawElement),
}

/// A parsed MJCF model: the `<mujoco>` root and its sections in source order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mjcf {
    /// Root attributes.
    pub attrs: MujocoAttrs,
    /// Sections in source order (includes already expanded).
    pub sections: Vec<Section>,
    /// Source position of the root.
    pub span: Span,
}

impl Mjcf {
    /// The first `<compiler>` section, if any.
    pub fn compiler(&self) -> Option<&Compiler> {
        self.sections.iter().find_map(|s| match s {
            Section::Compiler(c) => Some(c),
            _ => None,
        })
    }

    /// The first `<option>` section, if any.
    pub fn option(&self) -> Option<&SimOption> {
        self.sections.iter().find_map(|s| match s {
            Section::Option(o) => Some(o),
            _ => None,
        })
    }

    /// The top-level default class, if any.
    pub fn default_class(&self) -> Option<&DefaultClass> {
        self.sections.iter().find_map(|s| match s {
            Section::Default(d) => Some(d),
            _ => None,
        })
    }

    /// All `<worldbody>` sections (MuJoCo merges them in order).
    pub fn worldbodies(&self) -> impl Iterator<Item = &Body> {
        self.sections.iter().filter_map(|s| match s {
            Section::Worldbody(b) => Some(b),
            _ => None,
        })
    }

    /// All typed actuators in MuJoCo order.
    pub fn actuators(&self) -> impl Iterator<Item = &Actuator> {
        self.sections
            .iter()
            .filter_map(|s| match s {
                Section::Actuator(a) => Some(a),
                _ => None,
            })
            .flat_map(|a| a.children.iter())
            .filter_map(|c| match c {
                ActuatorChild::Actuator(a) => Some(a),
                ActuatorChild::Raw(_) => None,
            })
    }

    /// All bodies (world excluded) in MuJoCo order: depth-first, parents before children.
    pub fn bodies(&self) -> Vec<&Body> {
        fn walk<'a>(body: &'a Body, out: &mut Vec<&'a Body>) {
            for child in &body.children {
                if let BodyChild::Body(b) = child {
                    out.push(b);
                    walk(b, out);
                }
            }
        }
        let mut out = Vec::new();
        for world in self.worldbodies() {
            walk(world, &mut out);
        }
        out
    }

    /// Mutable bodies in the same order as [`Mjcf::bodies`], visited by `f(index, body)`.
    /// `f` must not restructure the children of the body it is given.
    pub fn for_each_body_mut(&mut self, mut f: impl FnMut(usize, &mut Body)) {
        fn walk(body: &mut Body, next: &mut usize, f: &mut dyn FnMut(usize, &mut Body)) {
            for child in &mut body.children {
                if let BodyChild::Body(b) = child {
                    f(*next, b);
                    *next += 1;
                    walk(b, next, f);
                }
            }
        }
        let mut next = 0;
        for section in &mut self.sections {
            if let Section::Worldbody(world) = section {
                walk(world, &mut next, &mut f);
            }
        }
    }
}

impl Body {
    /// The body's name, if any.
    pub fn name(&self) -> Option<&str> {
        self.attrs.name.as_ref().map(|a| a.value().as_str())
    }

    /// Geoms directly in this body.
    pub fn geoms(&self) -> impl Iterator<Item = &Geom> {
        self.children.iter().filter_map(|c| match c {
            BodyChild::Geom(g) => Some(g),
            _ => None,
        })
    }

    /// Joints directly in this body.
    pub fn joints(&self) -> impl Iterator<Item = &Joint> {
        self.children.iter().filter_map(|c| match c {
            BodyChild::Joint(j) => Some(j),
            _ => None,
        })
    }
}

// ---------------------------------------------------------------------------------------
// XML element tree -> typed tree

/// The path segment of each child: `tag[name]` when named, `tag[i]` (1-based among the
/// same-tag siblings) when several share the tag, plain `tag` when it is the only one.
pub(crate) fn child_paths(parent: &str, children: &[XmlElement]) -> Vec<String> {
    let labels: Vec<(String, Option<String>)> = children
        .iter()
        .map(|c| {
            let key = if c.name == "default" { "class" } else { "name" };
            let name = c
                .attrs
                .iter()
                .find(|(k, _)| k == key)
                .map(|(_, v)| v.clone());
            (c.name.clone(), name)
        })
        .collect();
    crate::parse::label_paths(parent, &labels)
}

fn no_text(x: &XmlElement, path: &str) -> Result<(), MjcfError> {
    if x.text.is_empty() {
        Ok(())
    } else {
        Err(MjcfError::Structure {
            at: Location::new(&x.span, path),
            message: format!("unexpected text `{}` inside <{}>", x.text, x.name),
        })
    }
}

fn leaf<A>(
    x: &XmlElement,
    path: &str,
    parse: impl Fn(&[(String, String)], &dyn Fn() -> Location) -> Result<A, MjcfError>,
) -> Result<Element<A>, MjcfError> {
    no_text(x, path)?;
    let at = || Location::new(&x.span, path);
    Ok(Element {
        attrs: parse(&x.attrs, &at)?,
        children: x.children.clone(),
        span: x.span.clone(),
    })
}

fn actuator(x: &XmlElement, kind: ActuatorKind, path: &str) -> Result<Actuator, MjcfError> {
    let e = leaf(x, path, ActuatorAttrs::from_xml)?;
    Ok(Actuator {
        kind,
        attrs: e.attrs,
        children: e.children,
        span: e.span,
    })
}

fn actuator_kind(tag: &str) -> Option<ActuatorKind> {
    ActuatorKind::parse_text(tag).ok()
}

fn body_from_xml(x: &XmlElement, path: &str, is_world: bool) -> Result<Body, MjcfError> {
    no_text(x, path)?;
    let at = || Location::new(&x.span, path);
    let attrs = if is_world {
        BodyAttrs {
            extra: x.attrs.clone(),
            ..BodyAttrs::default()
        }
    } else {
        BodyAttrs::from_xml(&x.attrs, &at)?
    };
    let mut children = Vec::with_capacity(x.children.len());
    for (c, p) in x.children.iter().zip(child_paths(path, &x.children)) {
        let child = match c.name.as_str() {
            "body" => BodyChild::Body(body_from_xml(c, &p, false)?),
            "geom" => BodyChild::Geom(leaf(c, &p, GeomAttrs::from_xml)?),
            "joint" => {
                if is_world {
                    return Err(MjcfError::Structure {
                        at: Location::new(&c.span, &p),
                        message: "a joint cannot be attached to the world body".to_string(),
                    });
                }
                BodyChild::Joint(leaf(c, &p, JointAttrs::from_xml)?)
            }
            "inertial" => {
                if is_world {
                    return Err(MjcfError::Structure {
                        at: Location::new(&c.span, &p),
                        message: "the world body cannot have an inertial".to_string(),
                    });
                }
                BodyChild::Inertial(leaf(c, &p, InertialAttrs::from_xml)?)
            }
            "site" => BodyChild::Site(leaf(c, &p, SiteAttrs::from_xml)?),
            "camera" => BodyChild::Camera(leaf(c, &p, CameraAttrs::from_xml)?),
            "light" => BodyChild::Light(leaf(c, &p, CameraAttrs::from_xml)?),
            _ => BodyChild::Raw(c.clone()),
        };
        children.push(child);
    }
    Ok(Body {
        attrs,
        children,
        span: x.span.clone(),
    })
}

fn default_from_xml(x: &XmlElement, path: &str) -> Result<DefaultClass, MjcfError> {
    no_text(x, path)?;
    let at = || Location::new(&x.span, path);
    let attrs = DefaultAttrs::from_xml(&x.attrs, &at)?;
    let mut children = Vec::with_capacity(x.children.len());
    for (c, p) in x.children.iter().zip(child_paths(path, &x.children)) {
        let child = match c.name.as_str() {
            "default" => DefaultChild::Class(default_from_xml(c, &p)?),
            "geom" => DefaultChild::Geom(leaf(c, &p, GeomAttrs::from_xml)?),
            "joint" => DefaultChild::Joint(leaf(c, &p, JointAttrs::from_xml)?),
            "site" => DefaultChild::Site(leaf(c, &p, SiteAttrs::from_xml)?),
            tag => match actuator_kind(tag) {
                Some(kind) => DefaultChild::Actuator(actuator(c, kind, &p)?),
                None => DefaultChild::Raw(c.clone()),
            },
        };
        children.push(child);
    }
    Ok(DefaultClass {
        attrs,
        children,
        span: x.span.clone(),
    })
}

fn actuator_section_from_xml(x: &XmlElement, path: &str) -> Result<ActuatorSection, MjcfError> {
    no_text(x, path)?;
    let mut children = Vec::with_capacity(x.children.len());
    for (c, p) in x.children.iter().zip(child_paths(path, &x.children)) {
        children.push(match actuator_kind(&c.name) {
            Some(kind) => ActuatorChild::Actuator(actuator(c, kind, &p)?),
            None => ActuatorChild::Raw(c.clone()),
        });
    }
    Ok(ActuatorSection {
        extra: x.attrs.clone(),
        children,
        span: x.span.clone(),
    })
}

/// Converts an include-free `<mujoco>` element tree into the typed tree.
pub(crate) fn mjcf_from_xml(x: &XmlElement) -> Result<Mjcf, MjcfError> {
    if x.name != "mujoco" {
        return Err(MjcfError::Structure {
            at: Location::new(&x.span, ""),
            message: format!("root element is <{}>, expected <mujoco>", x.name),
        });
    }
    no_text(x, "")?;
    let at = || Location::new(&x.span, "");
    let attrs = MujocoAttrs::from_xml(&x.attrs, &at)?;
    let mut sections = Vec::with_capacity(x.children.len());
    for (c, p) in x.children.iter().zip(child_paths("", &x.children)) {
        let section = match c.name.as_str() {
            "compiler" => Section::Compiler(leaf(c, &p, CompilerAttrs::from_xml)?),
            "option" => Section::Option(leaf(c, &p, SimOptionAttrs::from_xml)?),
            "default" => Section::Default(default_from_xml(c, &p)?),
            "worldbody" => Section::Worldbody(body_from_xml(c, &p, true)?),
            "actuator" => Section::Actuator(actuator_section_from_xml(c, &p)?),
            _ => Section::Raw(c.clone()),
        };
        sections.push(section);
    }
    Ok(Mjcf {
        attrs,
        sections,
        span: x.span.clone(),
    })
}

// ---------------------------------------------------------------------------------------
// typed tree -> XML element tree

fn element(
    name: &str,
    attrs: Vec<(String, String)>,
    children: Vec<XmlElement>,
    span: &Span,
) -> XmlElement {
    XmlElement {
        name: name.to_string(),
        attrs,
        text: String::new(),
        children,
        span: span.clone(),
    }
}

fn actuator_to_xml(a: &Actuator) -> XmlElement {
    element(
        a.kind.keyword(),
        a.attrs.to_xml(),
        a.children.clone(),
        &a.span,
    )
}

fn body_to_xml(b: &Body, tag: &str) -> XmlElement {
    let children = b
        .children
        .iter()
        .map(|c| match c {
            BodyChild::Body(b) => body_to_xml(b, "body"),
            BodyChild::Geom(g) => element("geom", g.attrs.to_xml(), g.children.clone(), &g.span),
            BodyChild::Joint(j) => element("joint", j.attrs.to_xml(), j.children.clone(), &j.span),
            BodyChild::Inertial(i) => {
                element("inertial", i.attrs.to_xml(), i.children.clone(), &i.span)
            }
            BodyChild::Site(s) => element("site", s.attrs.to_xml(), s.children.clone(), &s.span),
            BodyChild::Camera(c) => {
                element("camera", c.attrs.to_xml(), c.children.clone(), &c.span)
            }
            BodyChild::Light(l) => element("light", l.attrs.to_xml(), l.children.clone(), &l.span),
            BodyChild::Raw(r) => r.clone(),
        })
        .collect();
    element(tag, b.attrs.to_xml(), children, &b.span)
}

fn default_to_xml(d: &DefaultClass) -> XmlElement {
    let children = d
        .children
        .iter()
        .map(|c| match c {
            DefaultChild::Class(d) => default_to_xml(d),
            DefaultChild::Geom(g) => element("geom", g.attrs.to_xml(), g.children.clone(), &g.span),
            DefaultChild::Joint(j) => {
                element("joint", j.attrs.to_xml(), j.children.clone(), &j.span)
            }
            DefaultChild::Site(s) => element("site", s.attrs.to_xml(), s.children.clone(), &s.span),
            DefaultChild::Actuator(a) => actuator_to_xml(a),
            DefaultChild::Raw(r) => r.clone(),
        })
        .collect();
    element("default", d.attrs.to_xml(), children, &d.span)
}

/// Converts the typed tree back into an XML element tree.
pub(crate) fn mjcf_to_xml(m: &Mjcf) -> XmlElement {
    let children = m
        .sections
        .iter()
        .map(|s| match s {
            Section::Compiler(c) => {
                element("compiler", c.attrs.to_xml(), c.children.clone(), &c.span)
            }
            Section::Option(o) => element("option", o.attrs.to_xml(), o.children.clone(), &o.span),
            Section::Default(d) => default_to_xml(d),
            Section::Worldbody(w) => body_to_xml(w, "worldbody"),
            Section::Actuator(a) => element(
                "actuator",
                a.extra.clone(),
                a.children
                    .iter()
                    .map(|c| match c {
                        ActuatorChild::Actuator(a) => actuator_to_xml(a),
                        ActuatorChild::Raw(r) => r.clone(),
                    })
                    .collect(),
                &a.span,
            ),
            Section::Raw(r) => r.clone(),
        })
        .collect();
    element("mujoco", m.attrs.to_xml(), children, &m.span)
}
