//! Variant MJCF (paper Section 6, "deterministic MJCF edits"): the canonical model of a
//! family, checked against the split table's body groups, and each morphology's planned
//! edits applied to it through graphop-mjcf.

use std::path::{Path, PathBuf};

use graphop_mjcf::{Edit, Mjcf};

use crate::error::SplitsError;
use crate::fsio::write_atomic;
use crate::generate::SplitSet;
use crate::groups::FamilyGroups;
use crate::manifest::Manifest;
use crate::morphology::{Morphology, PlannedEdit};
use crate::quantity::Quantity;
use crate::table::SplitTable;

/// The canonical MJCF model of one family with the body groups the split table names.
#[derive(Debug, Clone)]
pub struct FamilyModel {
    family: String,
    task: graphop_sim::Task,
    origin: String,
    groups: FamilyGroups,
    canonical: Mjcf,
    /// Limb bodies with a hinge or slide joint (what `joint_damping` scales).
    jointed: Vec<String>,
    /// Limb bodies with an actuated joint (what `actuator_gear` scales).
    actuated: Vec<String>,
    /// Body types of the canonical model (its deepest body's depth + 1).
    body_types: usize,
}

/// The name of the `k`-th link appended to the chain that ends at `distal` (`distal` itself
/// for `k = 0`).
pub fn appended_link(distal: &str, k: u32) -> String {
    if k == 0 {
        distal.to_string()
    } else {
        format!("{distal}_link{k}")
    }
}

fn mjcf_quantity(q: Quantity) -> graphop_mjcf::Quantity {
    match q {
        Quantity::LinkLength => graphop_mjcf::Quantity::LinkLength,
        Quantity::LinkMass => graphop_mjcf::Quantity::LinkMass,
        Quantity::TorsoMass => graphop_mjcf::Quantity::TorsoMass,
        Quantity::JointDamping => graphop_mjcf::Quantity::JointDamping,
        Quantity::ActuatorGear => graphop_mjcf::Quantity::ActuatorGear,
    }
}

/// The graphop-mjcf edit of a planned edit.
pub fn to_mjcf_edit(edit: &PlannedEdit) -> Edit {
    Edit {
        quantity: mjcf_quantity(edit.quantity),
        bodies: edit.bodies.clone(),
        factor: edit.factor,
    }
}

/// The limb bodies that have a hinge or slide joint, and those with an actuated joint. A
/// link welded to its parent (the Ant's hip links) has neither, so the damping and gear
/// edits of a group pass over it; in the planar families every limb has both.
fn limbs_with_joints(
    groups: &FamilyGroups,
    resolved: &graphop_mjcf::ResolvedModel,
) -> (Vec<String>, Vec<String>) {
    let (mut jointed, mut actuated) = (Vec::new(), Vec::new());
    for (b, body) in resolved.bodies.iter().enumerate() {
        let name = body.name.clone().unwrap_or_else(|| body.path.clone());
        if !groups.limbs.contains(&name) {
            continue;
        }
        let hinge_or_slide = body.joints.iter().any(|&j| {
            matches!(
                resolved.joints[j].kind,
                graphop_mjcf::JointType::Hinge | graphop_mjcf::JointType::Slide
            )
        });
        let driven = resolved
            .actuators
            .iter()
            .any(|a| a.joint.is_some_and(|j| resolved.joints[j].body == b));
        if hinge_or_slide {
            jointed.push(name.clone());
        }
        if driven {
            actuated.push(name);
        }
    }
    (jointed, actuated)
}

/// The joints of the non-root bodies in MuJoCo order, each as (its body's name, its place
/// among that body's joints).
fn limb_joints(resolved: &graphop_mjcf::ResolvedModel) -> Vec<(String, usize)> {
    resolved
        .bodies
        .iter()
        .filter(|b| b.parent.is_some())
        .flat_map(|b| {
            let name = b.name.clone().unwrap_or_else(|| b.path.clone());
            (0..b.joints.len()).map(move |slot| (name.clone(), slot))
        })
        .collect()
}

/// The canonical model file of a family: `<models_dir>/<family>.xml`.
pub fn model_path(models_dir: &Path, family: &str) -> PathBuf {
    models_dir.join(format!("{family}.xml"))
}

impl FamilyModel {
    /// Reads the family's canonical model — its table entry's `model`, else
    /// `<models_dir>/<family>.xml` — and checks the table's body groups of the family
    /// against its bodies ([`FamilyGroups::check_bodies`]).
    pub fn load(
        table: &SplitTable,
        family: &str,
        models_dir: impl AsRef<Path>,
    ) -> Result<FamilyModel, SplitsError> {
        let path = match &table.family(family)?.model {
            Some(file) => PathBuf::from(file),
            None => model_path(models_dir.as_ref(), family),
        };
        let origin = path.display().to_string();
        let canonical = Mjcf::parse_file(&path).map_err(|e| SplitsError::Mjcf {
            origin: origin.clone(),
            source: Box::new(e),
        })?;
        FamilyModel::new(table, family, canonical, origin)
    }

    /// Wraps a parsed canonical model (`origin` names it in errors) and checks the groups.
    pub fn new(
        table: &SplitTable,
        family: &str,
        canonical: Mjcf,
        origin: String,
    ) -> Result<FamilyModel, SplitsError> {
        let groups = table.family(family)?.clone();
        let task = table.task(family)?;
        let resolved = canonical.resolve().map_err(|e| SplitsError::Mjcf {
            origin: origin.clone(),
            source: Box::new(e),
        })?;
        let bodies: Vec<String> = resolved
            .bodies
            .iter()
            .map(|b| b.name.clone().unwrap_or_else(|| b.path.clone()))
            .collect();
        groups
            .check_bodies(&bodies)
            .map_err(|message| SplitsError::GroupMismatch {
                origin: origin.clone(),
                family: family.to_string(),
                message,
            })?;
        let (jointed, actuated) = limbs_with_joints(&groups, &resolved);
        let body_types = resolved
            .bodies
            .iter()
            .map(|b| b.depth + 1)
            .max()
            .unwrap_or(0);
        Ok(FamilyModel {
            family: family.to_string(),
            task,
            origin,
            groups,
            canonical,
            jointed,
            actuated,
            body_types,
        })
    }

    /// The body types of the canonical model: its deepest body's depth + 1. A topology
    /// variant's graph keeps this width, each appended link typed as the link it copies.
    pub fn body_types(&self) -> usize {
        self.body_types
    }

    /// The family name.
    pub fn family(&self) -> &str {
        &self.family
    }

    /// The family's task (reward, termination, observation).
    pub fn task(&self) -> graphop_sim::Task {
        self.task
    }

    /// Where the canonical model came from.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// The family's body groups.
    pub fn groups(&self) -> &FamilyGroups {
        &self.groups
    }

    /// The canonical model.
    pub fn canonical(&self) -> &Mjcf {
        &self.canonical
    }

    /// The graphop-mjcf edits of a morphology ([`Morphology::edits`], in table order).
    pub fn edits(&self, morphology: &Morphology) -> Vec<Edit> {
        morphology
            .edits(&self.groups)
            .iter()
            .map(to_mjcf_edit)
            .filter_map(|mut edit| {
                let keep = match edit.quantity {
                    graphop_mjcf::Quantity::JointDamping => &self.jointed,
                    graphop_mjcf::Quantity::ActuatorGear => &self.actuated,
                    _ => return Some(edit),
                };
                edit.bodies.retain(|b| keep.contains(b));
                (!edit.bodies.is_empty()).then_some(edit)
            })
            .collect()
    }

    /// The edited model of a morphology: the parameter edits, then its extra links — the
    /// `k`-th a copy of each distal chain's last link ([`graphop_mjcf::append_link`]) named
    /// [`appended_link`]`(distal, k)`, so an appended link carries the edited parameters of
    /// the link it copies.
    pub fn variant(&self, morphology: &Morphology) -> Result<Mjcf, SplitsError> {
        let error = |e| SplitsError::Edit {
            family: self.family.clone(),
            id: morphology.id(&self.family),
            source: Box::new(e),
        };
        let mut model =
            graphop_mjcf::apply(&self.canonical, &self.edits(morphology)).map_err(error)?;
        for k in 1..=morphology.extra_links() {
            for d in &self.groups.distal {
                let (tip, name) = (appended_link(d, k - 1), appended_link(d, k));
                model = graphop_mjcf::append_link(&model, &tip, &name).map_err(error)?;
            }
        }
        Ok(model)
    }

    /// For each joint of a non-root body of the morphology's model, in MuJoCo order (the
    /// order of the joint columns of its observation), the index among the canonical model's
    /// such joints of the joint it is — or, on an appended link, of the joint it copies.
    pub fn joint_sources(&self, morphology: &Morphology) -> Result<Vec<usize>, SplitsError> {
        let resolve = |m: &Mjcf, origin: &str| {
            m.resolve().map_err(|e| SplitsError::Mjcf {
                origin: origin.to_string(),
                source: Box::new(e),
            })
        };
        let canonical = limb_joints(&resolve(&self.canonical, &self.origin)?);
        let id = morphology.id(&self.family);
        let variant = limb_joints(&resolve(&self.variant(morphology)?, &id)?);
        variant
            .iter()
            .map(|(body, slot)| {
                let source = self.copied_body(body, morphology.extra_links());
                canonical
                    .iter()
                    .position(|(b, s)| *b == source && s == slot)
                    .ok_or_else(|| {
                        SplitsError::Morphology(format!(
                            "variant {id}: joint {slot} of body `{body}` has no canonical counterpart"
                        ))
                    })
            })
            .collect()
    }

    /// The canonical body an appended link copies (the body itself when it is not one).
    fn copied_body<'a>(&'a self, body: &'a str, extra_links: u32) -> &'a str {
        for d in &self.groups.distal {
            if (1..=extra_links).any(|k| appended_link(d, k) == body) {
                return d;
            }
        }
        body
    }

    /// The MJCF text of a morphology (graphop-mjcf's deterministic writer).
    pub fn variant_mjcf(&self, morphology: &Morphology) -> Result<String, SplitsError> {
        Ok(self.variant(morphology)?.to_mjcf_string())
    }

    /// The manifest of a split set with every variant's MJCF hashed.
    pub fn manifest(&self, set: &SplitSet) -> Result<Manifest, SplitsError> {
        self.check_set(set)?;
        set.manifest(|v| self.variant_mjcf(&v.morphology))
    }

    /// Writes `dir/<id>.xml` for every variant and `dir/manifest.json` (the manifest with
    /// the hashes of exactly the texts written), each atomically. Returns the manifest.
    pub fn write_variants(&self, set: &SplitSet, dir: &Path) -> Result<Manifest, SplitsError> {
        self.check_set(set)?;
        let mut texts = Vec::with_capacity(set.variants.len());
        let manifest = set.manifest(|v| {
            let text = self.variant_mjcf(&v.morphology)?;
            texts.push((v.id.clone(), text.clone()));
            Ok::<_, SplitsError>(text)
        })?;
        for (id, text) in &texts {
            let path = dir.join(format!("{id}.xml"));
            write_atomic(&path, text.as_bytes())
                .map_err(|source| SplitsError::Write { path, source })?;
        }
        let path = dir.join("manifest.json");
        let mut json = manifest.to_json();
        json.push('\n');
        write_atomic(&path, json.as_bytes())
            .map_err(|source| SplitsError::Write { path, source })?;
        Ok(manifest)
    }

    fn check_set(&self, set: &SplitSet) -> Result<(), SplitsError> {
        if set.family != self.family || set.groups != self.groups {
            return Err(SplitsError::Morphology(format!(
                "split set of family `{}` used with the model of family `{}`",
                set.family, self.family
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::generate::{SplitSpec, generate};
    use crate::manifest::sha256_hex;
    use crate::quantity::Multipliers;
    use crate::table::tests::shipped;
    use graphop_sim::Model;

    pub(crate) fn models_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/models")
    }

    pub(crate) const FAMILIES: [&str; 5] = ["hopper", "walker2d", "half_cheetah", "swimmer", "ant"];

    fn small_spec() -> SplitSpec {
        SplitSpec {
            lhs_restarts: 1,
            lhs_iterations_per_point: 50,
            ..SplitSpec::new(6, 3, 1, 3, 6, 3)
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * b.abs().max(1e-12)
    }

    /// Every generated MJCF compiles in MuJoCo, and its compiled arrays show the variant's
    /// factors relative to the compiled canonical model.
    #[test]
    fn compiled_variants_show_their_multipliers() {
        let table = shipped();
        for family in FAMILIES {
            let fm = FamilyModel::load(&table, family, models_dir()).unwrap();
            let canon = Model::from_xml_str(&fm.canonical().to_mjcf_string()).unwrap();
            let set = generate(&table, family, &small_spec(), 7).unwrap();
            let g = fm.groups();
            let body_of = |m: &Model, name: &str| {
                (1..m.nbody())
                    .find(|&b| m.body_name(b) == Some(name))
                    .unwrap()
            };
            for v in &set.variants {
                let text = fm.variant_mjcf(&v.morphology).unwrap();
                let m =
                    Model::from_xml_str(&text).unwrap_or_else(|e| panic!("{family} {}: {e}", v.id));
                assert_eq!(m.nbody(), canon.nbody());
                let factor = |q: Quantity, body: &str| v.morphology.factor(g, q, body).unwrap();
                // Masses: torso and every limb (lengths pin the mass).
                let torso = body_of(&m, &g.torso);
                assert!(close(
                    m.body_mass()[torso],
                    canon.body_mass()[torso] * factor(Quantity::TorsoMass, &g.torso)
                ));
                for limb in &g.limbs {
                    let b = body_of(&m, limb);
                    let k = factor(Quantity::LinkMass, limb);
                    assert!(
                        close(m.body_mass()[b], canon.body_mass()[b] * k),
                        "{family} {} {limb}: mass {} vs {} x {k}",
                        v.id,
                        m.body_mass()[b],
                        canon.body_mass()[b]
                    );
                }
                // Damping: limb hinges scaled, the root dofs unchanged.
                for j in 0..m.njnt() {
                    let body = m.jnt_bodyid()[j] as usize;
                    let dof = m.jnt_dofadr()[j] as usize;
                    let name = m.body_name(body).unwrap();
                    let k = if body == torso {
                        1.0
                    } else {
                        factor(Quantity::JointDamping, name)
                    };
                    assert!(close(m.dof_damping()[dof], canon.dof_damping()[dof] * k));
                }
                // Gear of each actuator, by the body of the joint it drives.
                for a in 0..m.nu() {
                    let graphop_sim::Transmission::Joint(j) = m.actuator_transmission(a) else {
                        panic!("actuator {a} is not a joint actuator");
                    };
                    let name = m.body_name(m.jnt_bodyid()[j] as usize).unwrap();
                    let k = factor(Quantity::ActuatorGear, name);
                    assert!(close(
                        m.actuator_gear()[a][0],
                        canon.actuator_gear()[a][0] * k
                    ));
                }
                // Geom half-lengths scale with the link length, radii stay; torso geoms stay.
                for geom in 0..m.ngeom() {
                    let body = m.geom_bodyid()[geom] as usize;
                    if body == 0 {
                        continue;
                    }
                    let name = m.body_name(body).unwrap();
                    let k = if body == torso {
                        1.0
                    } else {
                        factor(Quantity::LinkLength, name)
                    };
                    let (s, c) = (m.geom_size()[geom], canon.geom_size()[geom]);
                    assert!(close(s[0], c[0]), "{family} {}: radius changed", v.id);
                    assert!(
                        close(s[1], c[1] * k),
                        "{family} {} {name}: half-length {} vs {} x {k}",
                        v.id,
                        s[1],
                        c[1]
                    );
                }
            }
        }
    }

    /// Every variant of every family writes a different MJCF: no variant changes a quantity
    /// the family's model does not have (Swimmer's joints have no damping to scale).
    #[test]
    fn variants_of_a_family_write_distinct_models() {
        let table = shipped();
        for family in FAMILIES {
            let fm = FamilyModel::load(&table, family, models_dir()).unwrap();
            let set = generate(&table, family, &small_spec(), 2).unwrap();
            let mut seen = std::collections::HashMap::new();
            for v in &set.variants {
                let sha = sha256_hex(&fm.variant_mjcf(&v.morphology).unwrap());
                if let Some(first) = seen.insert(sha, &v.id) {
                    panic!(
                        "{family}: variants {first} and {} write the same MJCF",
                        v.id
                    );
                }
            }
        }
    }

    #[test]
    fn composition_overrides_reach_only_the_distal_links() {
        let table = shipped();
        let fm = FamilyModel::load(&table, "walker2d", models_dir()).unwrap();
        let set = generate(&table, "walker2d", &small_spec(), 3).unwrap();
        let first = set
            .split(crate::variant::Split::Composition)
            .find(|v| !v.morphology.overrides().is_empty())
            .unwrap();
        let m = Model::from_xml_str(&fm.variant_mjcf(&first.morphology).unwrap()).unwrap();
        let canon = Model::from_xml_str(&fm.canonical().to_mjcf_string()).unwrap();
        let o = first.morphology.overrides()[0];
        let mut scaled = Vec::new();
        for geom in 0..m.ngeom() {
            let (s, c) = (m.geom_size()[geom][1], canon.geom_size()[geom][1]);
            let s_mass = m.body_mass()[m.geom_bodyid()[geom] as usize];
            let c_mass = canon.body_mass()[canon.geom_bodyid()[geom] as usize];
            if !close(s, c) || !close(s_mass, c_mass) {
                scaled.push(
                    m.body_name(m.geom_bodyid()[geom] as usize)
                        .unwrap()
                        .to_string(),
                );
            }
        }
        scaled.sort();
        let mut distal = fm.groups().distal.clone();
        distal.sort();
        assert_eq!(scaled, distal, "override {o:?}");
    }

    #[test]
    fn written_variants_match_the_manifest() {
        let table = shipped();
        let fm = FamilyModel::load(&table, "hopper", models_dir()).unwrap();
        let set = generate(&table, "hopper", &small_spec(), 1).unwrap();
        let dir = std::env::temp_dir().join(format!("graphop-variants-{}", std::process::id()));
        let manifest = fm.write_variants(&set, &dir).unwrap();
        assert_eq!(manifest, fm.manifest(&set).unwrap());
        let read =
            Manifest::from_json(&std::fs::read_to_string(dir.join("manifest.json")).unwrap())
                .unwrap();
        assert_eq!(read, manifest);
        for v in &read.variants {
            let text = std::fs::read_to_string(dir.join(format!("{}.xml", v.id))).unwrap();
            assert_eq!(Some(sha256_hex(&text)), v.mjcf_sha256);
        }
        std::fs::remove_dir_all(&dir).unwrap();
        let other = generate(&table, "walker2d", &small_spec(), 1).unwrap();
        assert!(fm.manifest(&other).is_err());
    }

    /// A topology variant is the edited model with a copy of the edited distal link appended:
    /// one more body, joint and actuator in MuJoCo, the copy as heavy as the scaled link it
    /// copies, and its joint columns mapped onto the copied joint.
    #[test]
    fn topology_variants_append_a_copy_of_the_edited_distal_link() {
        let table = shipped();
        let fm = FamilyModel::load(&table, "swimmer", models_dir()).unwrap();
        assert_eq!(fm.body_types(), 3);
        let mass = Multipliers::one_factor(Quantity::LinkMass, 0.85);
        let plain = Morphology::from_multipliers(mass).unwrap();
        let grown = plain.clone().with_extra_links(1).unwrap();
        let m = Model::from_xml_str(&fm.variant_mjcf(&plain).unwrap()).unwrap();
        let g = Model::from_xml_str(&fm.variant_mjcf(&grown).unwrap()).unwrap();
        assert_eq!(
            (g.nbody(), g.njnt(), g.nu()),
            (m.nbody() + 1, m.njnt() + 1, m.nu() + 1)
        );
        let back = (1..m.nbody())
            .find(|&b| m.body_name(b) == Some("back"))
            .unwrap();
        let tip = (1..g.nbody())
            .find(|&b| g.body_name(b) == Some("back_link1"))
            .unwrap();
        assert!(close(g.body_mass()[tip], m.body_mass()[back]));
        assert_eq!(fm.joint_sources(&plain).unwrap(), [0, 1]);
        assert_eq!(fm.joint_sources(&grown).unwrap(), [0, 1, 1]);
        let twice = plain.with_extra_links(2).unwrap();
        assert_eq!(fm.joint_sources(&twice).unwrap(), [0, 1, 1, 1]);
        // Its graph keeps the family's three body types, the new link typed as `back`.
        let variant = crate::variant::Variant {
            id: grown.id("swimmer"),
            split: crate::variant::Split::Topology,
            morphology: grown,
            nearest_train_distance: 0.0,
        };
        let prepared = crate::dataset::PreparedVariant::new(&fm, &variant).unwrap();
        let t = prepared.statics.topology();
        assert_eq!((t.num_nodes(), t.num_types()), (4, 3));
        assert_eq!(t.node_type(), &[0, 1, 2, 2]);
        assert_eq!(prepared.info.extra_links, 1);
    }

    #[test]
    fn group_mismatch_is_a_typed_error() {
        let table = shipped();
        let hopper = Mjcf::parse_file(&model_path(&models_dir(), "hopper")).unwrap();
        let err = FamilyModel::new(&table, "walker2d", hopper, "hopper.xml".into()).unwrap_err();
        assert!(matches!(err, SplitsError::GroupMismatch { .. }), "{err}");
        assert!(err.to_string().contains("hopper.xml"));
        let err = FamilyModel::load(&table, "hopper", "/nonexistent").unwrap_err();
        assert!(matches!(err, SplitsError::Mjcf { .. }), "{err}");
    }
}
