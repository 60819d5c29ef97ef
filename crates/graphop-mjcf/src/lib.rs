//! MJCF as a typed tree: parsing with quick-xml, MuJoCo default resolution, deterministic
//! morphology edits, writing back.
//!
//! * [`Mjcf::parse_file`] / [`Mjcf::parse_str`] read a model into the typed [`Mjcf`] tree;
//!   everything the tree does not model is kept verbatim, and includes are expanded
//!   (refused when they leave the model's folder).
//! * [`Mjcf::to_mjcf_string`] writes it back deterministically; numbers that were not
//!   edited keep their source text, edited ones use Rust's shortest round-trip format.
//! * [`Mjcf::resolve`] applies MuJoCo's default classes (inheritance, `childclass`,
//!   element-local overrides) and gives the effective values of every body, geom, joint and
//!   actuator, in MuJoCo's order.
//! * [`body_mass_properties`] and [`geom_mass`] compute body and geom masses and inertias
//!   exactly as MuJoCo compiles them.
//! * [`apply`] performs the deterministic morphology [`Edit`]s of the benchmark (paper
//!   Section 6): link length, link and torso mass, joint damping, actuator gear;
//!   [`append_link`] gives a chain one more link (the within-family topology extension).

#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod edit;
mod error;
mod frame;
mod inertia;
mod parse;
mod resolve;
mod topology;
mod tree;
mod value;
mod xml;

pub use edit::{Edit, Quantity, apply};
pub use error::{Location, MjcfError, Span};
pub use inertia::{MassProperties, body_mass_properties, geom_mass};
pub use resolve::{
    InertiaSpec, ResolvedActuator, ResolvedBody, ResolvedGeom, ResolvedInertial, ResolvedJoint,
    ResolvedModel,
};
pub use topology::append_link;
pub use tree::{
    Actuator, ActuatorAttrs, ActuatorChild, ActuatorSection, Body, BodyAttrs, BodyChild, Camera,
    CameraAttrs, Compiler, CompilerAttrs, DefaultAttrs, DefaultChild, DefaultClass, Element, Geom,
    GeomAttrs, Inertial, InertialAttrs, Joint, JointAttrs, Mjcf, MujocoAttrs, RawElement, Section,
    SimOption, SimOptionAttrs, Site, SiteAttrs,
};
pub use value::{
    ActuatorKind, Angle, Attr, AttrValue, Coordinate, GeomType, JointType, Reals, TriBool,
};
pub use xml::XmlElement;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The canonical models of the benchmark (`data/models/`).
    pub(crate) fn canonical(name: &str) -> String {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data/models")
            .join(format!("{name}.xml"));
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    pub(crate) const MODELS: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

    #[test]
    fn canonical_models_round_trip() {
        for name in MODELS {
            let model = Mjcf::parse_str(&canonical(name)).unwrap();
            let text = model.to_mjcf_string();
            let again = Mjcf::parse_str(&text).unwrap();
            assert_eq!(model, again, "{name}: write -> parse changed the tree");
            assert_eq!(
                text,
                again.to_mjcf_string(),
                "{name}: writing is not deterministic"
            );
            assert!(text.contains("0.19999999999999996") || name == "half_cheetah");
        }
    }

    #[derive(Debug, Clone)]
    enum Mutation {
        Delete(usize, usize),
        Insert(usize, String),
        Duplicate(usize, usize),
    }

    fn mutation() -> impl Strategy<Value = Mutation> {
        prop_oneof![
            (any::<usize>(), 1usize..40).prop_map(|(a, n)| Mutation::Delete(a, n)),
            (
                any::<usize>(),
                prop::sample::select(vec![
                    "<",
                    ">",
                    "/>",
                    "\"",
                    "=",
                    " x=\"1\"",
                    "</body>",
                    "<body>",
                    "<geom/>",
                    "<include file=\"../a.xml\"/>",
                    "-",
                    "e999",
                    "nan",
                    " 1 2 3 4",
                    "&",
                    "&#0;",
                    "class=\"nope\"",
                    "<default class=\"main\"/>",
                    "<joint/>",
                    "é",
                ])
                .prop_map(str::to_string)
            )
                .prop_map(|(a, s)| Mutation::Insert(a, s)),
            (any::<usize>(), 1usize..80).prop_map(|(a, n)| Mutation::Duplicate(a, n)),
        ]
    }

    fn apply_mutation(text: &str, m: &Mutation) -> String {
        let boundary = |i: usize| {
            let mut i = i % (text.len() + 1);
            while !text.is_char_boundary(i) {
                i -= 1;
            }
            i
        };
        match m {
            Mutation::Delete(a, n) => {
                let a = boundary(*a);
                let b = boundary((a + n).min(text.len()));
                format!("{}{}", &text[..a], &text[b.max(a)..])
            }
            Mutation::Insert(a, s) => {
                let a = boundary(*a);
                format!("{}{s}{}", &text[..a], &text[a..])
            }
            Mutation::Duplicate(a, n) => {
                let a = boundary(*a);
                let b = boundary((a + n).min(text.len())).max(a);
                format!("{}{}{}", &text[..b], &text[a..b], &text[b..])
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Mutated models give `Ok` or a typed `Err`, never a panic; whatever parses also
        /// resolves or errs, and writes back to a tree that parses to the same tree.
        #[test]
        fn mutated_models_never_panic(
            which in 0usize..3,
            mutations in prop::collection::vec(mutation(), 1..4),
        ) {
            let mut text = canonical(MODELS[which]);
            for m in &mutations {
                text = apply_mutation(&text, m);
            }
            if let Ok(model) = Mjcf::parse_str(&text) {
                if let Ok(resolved) = model.resolve() {
                    let _ = inertia::body_mass_properties(&resolved);
                    let limbs: Vec<String> = resolved
                        .bodies
                        .iter()
                        .filter(|b| b.parent.is_some())
                        .filter_map(|b| b.name.clone())
                        .collect();
                    for quantity in Quantity::ALL {
                        let bodies = if quantity == Quantity::TorsoMass { Vec::new() } else { limbs.clone() };
                        if let Ok(edited) = apply(&model, &[Edit { quantity, bodies, factor: 1.1 }]) {
                            prop_assert!(Mjcf::parse_str(&edited.to_mjcf_string()).is_ok());
                        }
                    }
                }
                let written = model.to_mjcf_string();
                let again = Mjcf::parse_str(&written);
                prop_assert!(again.is_ok(), "written model does not parse: {:?}", again.err());
                prop_assert_eq!(&model, &again.unwrap());
            }
        }
    }
}
