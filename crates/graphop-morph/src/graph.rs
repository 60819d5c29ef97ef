//! The morphology graph of Section 4.1, built from a parsed MJCF model.

use graphop_mjcf::{
    ActuatorChild, GeomType, JointType, Location, Mjcf, MjcfError, ResolvedGeom, ResolvedModel,
    Section,
};
use graphop_mjcf::{MassProperties, body_mass_properties, geom_mass};
use serde::Serialize;

use crate::error::MorphError;
use crate::schema::{EDGE_STATIC_DIM, NODE_STATIC_DIM};

/// Summary of a body's primary geom (the geom with the largest mass, first on ties).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GeomSummary {
    /// Shape keyword.
    #[serde(serialize_with = "ser_geom_type")]
    pub kind: GeomType,
    /// Size with `fromto` applied.
    pub size: [f64; 3],
    /// Contact type bits.
    pub contype: i32,
    /// Contact affinity bits.
    pub conaffinity: i32,
}

fn ser_geom_type<S: serde::Serializer>(t: &GeomType, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(t.keyword())
}

fn ser_joint_type<S: serde::Serializer>(t: &JointType, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(t.keyword())
}

/// What an edge between a parent body and a child body is: one of the child's joints, or
/// the weld of a child that has no joint (no degree of freedom).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EdgeKind {
    /// A MuJoCo joint of the child body (hinge, slide or ball; a free joint only as an
    /// actuated root joint, which is then refused).
    Joint(JointType),
    /// The child body has no joint: it is welded to its parent.
    Weld,
}

impl EdgeKind {
    /// The MJCF keyword of the joint type, `weld` for a weld.
    pub fn keyword(self) -> &'static str {
        match self {
            EdgeKind::Joint(t) => t.keyword(),
            EdgeKind::Weld => "weld",
        }
    }

    /// Whether the edge carries one joint coordinate (a hinge or a slide).
    pub fn is_axial(self) -> bool {
        matches!(self, EdgeKind::Joint(JointType::Hinge | JointType::Slide))
    }

    /// Whether the edge has a degree of freedom (every joint; not a weld).
    pub fn has_dof(self) -> bool {
        self != EdgeKind::Weld
    }
}

impl Serialize for EdgeKind {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.keyword())
    }
}

/// A body node with its static attributes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodyNode {
    /// Body name (the element path for an unnamed body).
    pub name: String,
    /// Parent node, `None` for the root.
    pub parent: Option<usize>,
    /// Body type: the depth in the kinematic tree (root 0).
    pub body_type: usize,
    /// Mass as MuJoCo compiles it (`body_mass`).
    pub mass: f64,
    /// Principal moments as MuJoCo compiles them (`body_inertia`).
    pub inertia: [f64; 3],
    /// Center of mass in the body frame (`body_ipos`).
    pub com: [f64; 3],
    /// Primary geom, `None` for a body without primitive geoms.
    pub geom: Option<GeomSummary>,
    /// Number of geoms in the body.
    pub geom_count: usize,
    /// Position in the parent frame.
    pub pos: [f64; 3],
    /// Orientation in the parent frame.
    pub quat: [f64; 4],
}

/// A joint edge (parent body → child body) with its static attributes; for a weld
/// ([`EdgeKind::Weld`]) every attribute but the kind is 0 and masked as absent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct JointEdge {
    /// Joint name (the element path for an unnamed joint); a weld's is its child body's.
    pub name: String,
    /// MuJoCo joint id, `None` for a weld.
    pub joint_id: Option<usize>,
    /// Parent node, `None` for an edge from the world (an actuated joint of a root body).
    pub parent: Option<usize>,
    /// Child node (the body that carries the joint).
    pub child: usize,
    /// Hinge, slide or ball joint, or a weld.
    pub kind: EdgeKind,
    /// Unit axis in the child frame (MuJoCo's value; a ball joint has no axis, see
    /// [`MorphologyGraph::edge_static_mask`]).
    pub axis: [f64; 3],
    /// Anchor in the child frame.
    pub origin: [f64; 3],
    /// Limits (radians or metres), `[0, 0]` when unlimited.
    pub range: [f64; 2],
    /// Whether the limits are active.
    pub limited: bool,
    /// Damping.
    pub damping: f64,
    /// Armature.
    pub armature: f64,
    /// Stiffness.
    pub stiffness: f64,
    /// The actuator edge driving this joint, if any.
    pub actuator: Option<usize>,
}

/// An actuator edge, mapped onto its joint edge.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActuatorEdge {
    /// Actuator name, if any.
    pub name: Option<String>,
    /// MuJoCo actuator id (the index of its control in `ctrl`).
    pub actuator_id: usize,
    /// The joint edge it drives.
    pub joint_edge: usize,
    /// First gear entry (joint force = gear × control).
    pub gear: f64,
    /// Control range.
    pub ctrlrange: [f64; 2],
    /// Whether controls are clamped.
    pub ctrllimited: bool,
}

/// An unactuated joint of a root body: dynamic state of that root node, not an edge.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RootJoint {
    /// Joint name.
    pub name: String,
    /// MuJoCo joint id.
    pub joint_id: usize,
    /// The root node it belongs to (not printed by `graph --json` unless the graph has
    /// several roots).
    #[serde(skip)]
    pub node: usize,
    /// Joint kind.
    #[serde(serialize_with = "ser_joint_type")]
    pub kind: JointType,
    /// Unit axis.
    pub axis: [f64; 3],
}

/// The morphology graph of one model (Section 4.1).
///
/// The morphology graph G_m = (V_m, E_joint, E_act) of Section 4.1 built from a parsed MJCF
/// model: one node per body (world excluded, MuJoCo body order), one joint edge per
/// hinge, slide or ball joint of a non-root body (parent body → child body), one actuator
/// edge per actuator, mapped onto the joint edge it drives.
///
/// The world is not a node: every body attached to the world is the root of one tree of a
/// forest (one tree for Hopper, Walker2d and HalfCheetah; an arm and its target for
/// Reacher). A root body's joints are its free-floating state ([`RootJoint`]), except an
/// actuated one (the cart's slider of a cart-pole, a fixed-base arm's first joint): that is
/// a joint edge from the world, with no parent node (in the incidence matrix, a column with
/// only its child's −1 — the grounded incidence of a graph whose world row is dropped).
/// Several joints between one body pair are parallel edges. A non-root body without a joint
/// is welded to its parent: it gets one edge of kind [`EdgeKind::Weld`] from its parent, with
/// no degree of freedom (Ant's hip links), so the bodies of one tree still form a tree.
/// Edges are in MuJoCo body order of their child, a body's joints in MuJoCo joint order
/// (MuJoCo numbers joints body by body, so without welded bodies this is joint order).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MorphologyGraph {
    /// Model name.
    pub model: Option<String>,
    /// Body nodes in MuJoCo body order (world excluded; MuJoCo body id = index + 1).
    pub nodes: Vec<BodyNode>,
    /// Joint edges in MuJoCo joint order.
    pub joint_edges: Vec<JointEdge>,
    /// Actuator edges in MuJoCo actuator order.
    pub actuator_edges: Vec<ActuatorEdge>,
    /// Unactuated joints of the root bodies (dynamic state of the root nodes).
    pub root_joints: Vec<RootJoint>,
    /// The root node of the first tree (the first body attached to the world).
    pub root: usize,
    /// The root node of every tree, in MuJoCo order (`roots[0] == root`).
    pub roots: Vec<usize>,
    /// Number of body types (maximum depth + 1).
    pub num_body_types: usize,
}

fn primary_geom(geoms: &[ResolvedGeom]) -> Result<Option<&ResolvedGeom>, MjcfError> {
    let mut best: Option<(&ResolvedGeom, f64)> = None;
    for g in geoms {
        let m = geom_mass(g)?;
        if best.is_none_or(|(_, bm)| m > bm) {
            best = Some((g, m));
        }
    }
    Ok(best.map(|(g, _)| g))
}

fn label(name: Option<&String>, path: &str) -> String {
    name.cloned().unwrap_or_else(|| path.to_string())
}

/// One node per body, in MuJoCo order.
fn body_nodes(
    resolved: &ResolvedModel,
    props: &[MassProperties],
) -> Result<Vec<BodyNode>, MorphError> {
    let mut nodes = Vec::with_capacity(resolved.bodies.len());
    for (body, p) in resolved.bodies.iter().zip(props) {
        let geom = primary_geom(&body.geoms)?.map(|g| GeomSummary {
            kind: g.kind,
            size: g.size,
            contype: g.contype,
            conaffinity: g.conaffinity,
        });
        nodes.push(BodyNode {
            name: label(body.name.as_ref(), &body.path),
            parent: body.parent,
            body_type: body.depth,
            mass: p.mass,
            inertia: p.inertia,
            com: p.ipos,
            geom,
            geom_count: body.geoms.len(),
            pos: body.pos,
            quat: body.quat,
        });
    }
    Ok(nodes)
}

/// The joint edges (see the module docs for their order), the unactuated root joints, and
/// the edge of each joint (`None` for a root joint that stays root state).
type JointSplit = (Vec<JointEdge>, Vec<RootJoint>, Vec<Option<usize>>);

fn joint_edges(resolved: &ResolvedModel) -> Result<JointSplit, MorphError> {
    let mut actuated = vec![false; resolved.joints.len()];
    for a in &resolved.actuators {
        if let Some(j) = a.joint {
            actuated[j] = true;
        }
    }
    let mut edges = Vec::new();
    let mut root_joints = Vec::new();
    for (id, j) in resolved.joints.iter().enumerate() {
        let name = label(j.name.as_ref(), &j.path);
        let parent = resolved.bodies[j.body].parent;
        if parent.is_none() && !actuated[id] {
            root_joints.push(RootJoint {
                name,
                joint_id: id,
                node: j.body,
                kind: j.kind,
                axis: j.axis,
            });
            continue;
        }
        if parent.is_some() && j.kind == JointType::Free {
            return Err(MorphError::UnsupportedJoint {
                at: Location::new(&j.span, &j.path),
                kind: j.kind.keyword(),
            });
        }
        edges.push(JointEdge {
            name,
            joint_id: Some(id),
            parent,
            child: j.body,
            kind: EdgeKind::Joint(j.kind),
            axis: j.axis,
            origin: j.pos,
            range: if j.limited { j.range } else { [0.0, 0.0] },
            limited: j.limited,
            damping: j.damping,
            armature: j.armature,
            stiffness: j.stiffness,
            actuator: None,
        });
    }
    edges.extend(weld_edges(resolved));
    // Stable: a body's joints keep MuJoCo joint order, and without welds (joints numbered
    // body by body) the order is joint order.
    edges.sort_by_key(|e| e.child);
    let mut edge_of_joint = vec![None; resolved.joints.len()];
    for (k, e) in edges.iter().enumerate() {
        if let Some(id) = e.joint_id {
            edge_of_joint[id] = Some(k);
        }
    }
    Ok((edges, root_joints, edge_of_joint))
}

/// One [`EdgeKind::Weld`] edge per non-root body without a joint, from its parent.
fn weld_edges(resolved: &ResolvedModel) -> Vec<JointEdge> {
    let mut jointed = vec![false; resolved.bodies.len()];
    for j in &resolved.joints {
        jointed[j.body] = true;
    }
    resolved
        .bodies
        .iter()
        .enumerate()
        .filter(|&(b, body)| body.parent.is_some() && !jointed[b])
        .map(|(b, body)| JointEdge {
            name: label(body.name.as_ref(), &body.path),
            joint_id: None,
            parent: body.parent,
            child: b,
            kind: EdgeKind::Weld,
            axis: [0.0; 3],
            origin: [0.0; 3],
            range: [0.0, 0.0],
            limited: false,
            damping: 0.0,
            armature: 0.0,
            stiffness: 0.0,
            actuator: None,
        })
        .collect()
}

/// The actuator edges in MuJoCo actuator order, each recorded on its joint edge.
fn actuator_edges(
    resolved: &ResolvedModel,
    edge_of_joint: &[Option<usize>],
    joint_edges: &mut [JointEdge],
) -> Result<Vec<ActuatorEdge>, MorphError> {
    let mut actuator_edges = Vec::with_capacity(resolved.actuators.len());
    for (id, a) in resolved.actuators.iter().enumerate() {
        let refuse = |reason: String| MorphError::UnsupportedActuator {
            at: Location::new(&a.span, &a.path),
            reason,
        };
        let Some(joint) = a.joint else {
            return Err(refuse(match &a.other_transmission {
                Some((attr, target)) => format!(
                    "{attr} transmission ({attr}=\"{target}\"): only joint actuators become \
                     edges (tendon, site and slider-crank actuators are not supported)"
                ),
                None => "actuator without a transmission (no joint, tendon or site)".to_string(),
            }));
        };
        // Every actuated joint is an edge (`joint_edges` makes actuated root joints edges).
        let Some(edge) = edge_of_joint[joint] else {
            return Err(refuse(format!("joint {joint} is not an edge")));
        };
        let kind = joint_edges[edge].kind;
        if !kind.is_axial() {
            return Err(refuse(format!(
                "actuator on a {} joint: its gear acts on {} degrees of freedom, an edge \
                 carries one",
                kind.keyword(),
                if kind == EdgeKind::Joint(JointType::Ball) {
                    3
                } else {
                    6
                }
            )));
        }
        if let Some(other) = joint_edges[edge].actuator {
            return Err(refuse(format!("joint already driven by actuator {other}")));
        }
        joint_edges[edge].actuator = Some(actuator_edges.len());
        actuator_edges.push(ActuatorEdge {
            name: a.name.clone(),
            actuator_id: id,
            joint_edge: edge,
            gear: a.gear[0],
            ctrlrange: a.ctrlrange,
            ctrllimited: a.ctrllimited,
        });
    }
    Ok(actuator_edges)
}

impl MorphologyGraph {
    /// Builds the graph of a parsed model.
    pub fn from_mjcf(model: &Mjcf) -> Result<Self, MorphError> {
        for section in &model.sections {
            if let Section::Actuator(a) = section
                && let Some(ActuatorChild::Raw(r)) = a
                    .children
                    .iter()
                    .find(|c| matches!(c, ActuatorChild::Raw(_)))
            {
                return Err(MorphError::UnsupportedActuator {
                    at: Location::new(&r.span, &format!("actuator/{}", r.name)),
                    reason: format!("actuator kind <{}> is not supported", r.name),
                });
            }
        }
        let resolved = model.resolve()?;
        let props = body_mass_properties(&resolved)?;
        Self::from_resolved(
            model.attrs.model.as_ref().map(|m| m.value().clone()),
            &resolved,
            &props,
        )
        .map_err(|e| match e {
            MorphError::RootCount { found: 0, .. } => MorphError::RootCount {
                found: 0,
                at: Location::new(&model.span, ""),
            },
            other => other,
        })
    }

    /// Parses MJCF text and builds its graph.
    pub fn from_mjcf_str(text: &str) -> Result<Self, MorphError> {
        Self::from_mjcf(&Mjcf::parse_str(text)?)
    }

    /// Builds the graph from a resolved model and its compiled mass properties.
    pub fn from_resolved(
        model: Option<String>,
        resolved: &ResolvedModel,
        props: &[MassProperties],
    ) -> Result<Self, MorphError> {
        let roots: Vec<usize> = (0..resolved.bodies.len())
            .filter(|&i| resolved.bodies[i].parent.is_none())
            .collect();
        let Some(&root) = roots.first() else {
            // Without a body there is no element to point at here: `from_mjcf` puts the
            // model's root element in.
            return Err(MorphError::RootCount {
                found: 0,
                at: Location::new(&Default::default(), "worldbody"),
            });
        };
        let nodes = body_nodes(resolved, props)?;
        let (mut joint_edges, root_joints, edge_of_joint) = joint_edges(resolved)?;
        let actuator_edges = actuator_edges(resolved, &edge_of_joint, &mut joint_edges)?;
        let num_body_types = nodes.iter().map(|n| n.body_type + 1).max().unwrap_or(0);
        let graph = Self {
            model,
            nodes,
            joint_edges,
            actuator_edges,
            root_joints,
            root,
            roots,
            num_body_types,
        };
        graph.check_finite(resolved)?;
        Ok(graph)
    }

    /// Every number of the graph is finite (see [`MorphError::NonFinite`]).
    fn check_finite(&self, resolved: &ResolvedModel) -> Result<(), MorphError> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        for (i, (n, row)) in self.nodes.iter().zip(self.node_static()).enumerate() {
            let bad = if !finite(&row) {
                Some("static attributes")
            } else if !finite(&n.com) {
                Some("center of mass")
            } else {
                None
            };
            if let Some(field) = bad {
                let body = &resolved.bodies[i];
                return Err(MorphError::NonFinite {
                    at: Location::new(&body.span, &body.path),
                    field,
                });
            }
        }
        for (e, row) in self.joint_edges.iter().zip(self.edge_static()) {
            if !finite(&row) {
                // A weld's row is all 0; only a joint's can be non-finite.
                let (span, path) = match e.joint_id {
                    Some(id) => (&resolved.joints[id].span, &resolved.joints[id].path),
                    None => (
                        &resolved.bodies[e.child].span,
                        &resolved.bodies[e.child].path,
                    ),
                };
                return Err(MorphError::NonFinite {
                    at: Location::new(span, path),
                    field: "static attributes",
                });
            }
        }
        Ok(())
    }

    /// Number of body nodes N.
    pub fn num_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Oriented incidence matrix E (N × |E_joint|, row-major): column e has +1 at the
    /// parent node and −1 at the child node of joint edge e (only the −1 for an edge from
    /// the world, which is not a node).
    pub fn incidence(&self) -> Vec<f64> {
        let (n, m) = (self.nodes.len(), self.joint_edges.len());
        let mut e = vec![0.0; n * m];
        for (row, col, v) in self.incidence_entries() {
            e[row * m + col] = v;
        }
        e
    }

    /// The nonzero entries of [`MorphologyGraph::incidence`] as (node, joint edge, value)
    /// triplets, edge by edge: (parent, e, +1) then (child, e, −1). Size at most
    /// 2·|E_joint|, where the dense matrix is N·|E_joint| (182 MB of JSON for 4,000 sibling
    /// bodies).
    pub fn incidence_entries(&self) -> Vec<(usize, usize, f64)> {
        let mut out = Vec::with_capacity(2 * self.joint_edges.len());
        for (k, edge) in self.joint_edges.iter().enumerate() {
            if let Some(p) = edge.parent {
                out.push((p, k, 1.0));
            }
            out.push((edge.child, k, -1.0));
        }
        out
    }

    /// Static node attributes p_v, one row of [`NODE_STATIC_DIM`] per node (see
    /// [`crate::schema::NODE_STATIC`] for the columns).
    pub fn node_static(&self) -> Vec<[f64; NODE_STATIC_DIM]> {
        self.nodes
            .iter()
            .map(|n| {
                let mut row = [0.0; NODE_STATIC_DIM];
                row[0] = n.mass;
                row[1..4].copy_from_slice(&n.inertia);
                if let Some(g) = &n.geom {
                    let one_hot = match g.kind {
                        GeomType::Sphere => Some(4),
                        GeomType::Capsule => Some(5),
                        GeomType::Ellipsoid => Some(6),
                        GeomType::Cylinder => Some(7),
                        GeomType::Box => Some(8),
                        _ => None,
                    };
                    if let Some(c) = one_hot {
                        row[c] = 1.0;
                    }
                    row[9..12].copy_from_slice(&g.size);
                    row[12] = f64::from(g.contype);
                    row[13] = f64::from(g.conaffinity);
                }
                row[14..17].copy_from_slice(&n.pos);
                row[17..21].copy_from_slice(&n.quat);
                row
            })
            .collect()
    }

    /// Static joint-edge attributes p_e, one row of [`EDGE_STATIC_DIM`] per joint edge (see
    /// [`crate::schema::EDGE_STATIC`] for the columns).
    pub fn edge_static(&self) -> Vec<[f64; EDGE_STATIC_DIM]> {
        self.joint_edges
            .iter()
            .map(|e| {
                let mut row = [0.0; EDGE_STATIC_DIM];
                match e.kind {
                    EdgeKind::Joint(JointType::Hinge) => row[0] = 1.0,
                    EdgeKind::Joint(JointType::Slide) => row[1] = 1.0,
                    // Neither one-hot; the axis does not exist (see the mask), nor does
                    // anything but the one-hot for a weld (its other entries are 0).
                    EdgeKind::Joint(JointType::Ball | JointType::Free) | EdgeKind::Weld => {}
                }
                if e.kind.is_axial() {
                    row[2..5].copy_from_slice(&e.axis);
                }
                row[5..8].copy_from_slice(&e.origin);
                row[8..10].copy_from_slice(&e.range);
                row[10] = e.damping;
                row[11] = e.armature;
                row[12] = e.stiffness;
                if let Some(a) = e.actuator.map(|a| &self.actuator_edges[a]) {
                    row[13] = a.gear;
                    row[14..16].copy_from_slice(&a.ctrlrange);
                }
                row
            })
            .collect()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use serde_json::Value;

    pub(crate) const MODELS: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

    pub(crate) fn canonical(name: &str) -> Mjcf {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data/models")
            .join(format!("{name}.xml"));
        Mjcf::parse_file(&path).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Compiled arrays of the gymnasium models (MuJoCo 2.2.2), copied from the design facts.
    fn compiled(name: &str) -> Value {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("testdata/compiled")
            .join(format!("{name}.json"));
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    fn floats(v: &Value, key: &str) -> Vec<f64> {
        v[key]
            .as_array()
            .unwrap_or_else(|| panic!("{key}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    }

    fn close(got: f64, want: f64, tol: f64) -> bool {
        (got - want).abs() <= tol * want.abs().max(1e-300) || (got == 0.0 && want == 0.0)
    }

    #[test]
    fn canonical_graphs_have_the_expected_shape() {
        for (name, (n, e, a)) in MODELS.iter().zip([(4, 3, 3), (7, 6, 6), (7, 6, 6)]) {
            let g = MorphologyGraph::from_mjcf(&canonical(name)).unwrap();
            assert_eq!(
                (g.nodes.len(), g.joint_edges.len(), g.actuator_edges.len()),
                (n, e, a),
                "{name}"
            );
            assert_eq!((g.root, g.roots.as_slice()), (0, &[0][..]));
            assert_eq!(
                g.root_joints.len(),
                3,
                "{name}: rootx, rootz, rooty are root state"
            );
            assert_eq!(g.num_body_types, 4, "{name}");
        }
    }

    #[test]
    fn masses_and_inertias_match_mujoco_compiled_values() {
        for name in MODELS {
            let g = MorphologyGraph::from_mjcf(&canonical(name)).unwrap();
            let c = compiled(name);
            let mass = floats(&c, "body_mass");
            let inertia = floats(&c, "body_inertia");
            let ipos = floats(&c, "body_ipos");
            let parent: Vec<f64> = floats(&c, "body_parentid");
            for (i, node) in g.nodes.iter().enumerate() {
                let b = i + 1;
                assert!(
                    close(node.mass, mass[b], 1e-9),
                    "{name} {} mass {} vs {}",
                    node.name,
                    node.mass,
                    mass[b]
                );
                for k in 0..3 {
                    let want = inertia[3 * b + k];
                    assert!(
                        close(node.inertia[k], want, 1e-9),
                        "{name} {} inertia[{k}] {} vs {want}",
                        node.name,
                        node.inertia[k]
                    );
                    assert!(
                        (node.com[k] - ipos[3 * b + k]).abs() < 1e-12,
                        "{name} {} com",
                        node.name
                    );
                }
                let p = node.parent.map_or(0.0, |p| (p + 1) as f64);
                assert_eq!(p, parent[b], "{name} {} parent", node.name);
            }
        }
    }

    #[test]
    fn edge_attributes_match_mujoco_compiled_values() {
        for name in MODELS {
            let g = MorphologyGraph::from_mjcf(&canonical(name)).unwrap();
            let c = compiled(name);
            let (range, damping, armature, stiffness) = (
                floats(&c, "jnt_range"),
                floats(&c, "dof_damping"),
                floats(&c, "dof_armature"),
                floats(&c, "jnt_stiffness"),
            );
            let (axis, pos) = (floats(&c, "jnt_axis"), floats(&c, "jnt_pos"));
            let (gear, ctrl) = (
                floats(&c, "actuator_gear"),
                floats(&c, "actuator_ctrlrange"),
            );
            for e in &g.joint_edges {
                let j = e.joint_id.unwrap();
                assert!(
                    close(e.range[0], range[2 * j], 1e-12)
                        && close(e.range[1], range[2 * j + 1], 1e-12),
                    "{name} {} range",
                    e.name
                );
                assert_eq!(
                    (e.damping, e.armature, e.stiffness),
                    (damping[j], armature[j], stiffness[j]),
                    "{name} {}",
                    e.name
                );
                for k in 0..3 {
                    assert!(
                        (e.axis[k] - axis[3 * j + k]).abs() < 1e-12
                            && (e.origin[k] - pos[3 * j + k]).abs() < 1e-12,
                        "{name} {}",
                        e.name
                    );
                }
            }
            for a in &g.actuator_edges {
                assert_eq!(a.gear, gear[6 * a.actuator_id]);
                assert_eq!(
                    a.ctrlrange,
                    [ctrl[2 * a.actuator_id], ctrl[2 * a.actuator_id + 1]]
                );
                assert_eq!(
                    g.joint_edges[a.joint_edge].actuator,
                    Some(a.actuator_edges_index(&g))
                );
            }
        }
    }

    impl ActuatorEdge {
        fn actuator_edges_index(&self, g: &MorphologyGraph) -> usize {
            g.actuator_edges.iter().position(|a| a == self).unwrap()
        }
    }

    fn parse_edit(spec: &str) -> graphop_mjcf::Edit {
        use graphop_mjcf::Quantity;
        let (head, factor) = spec.rsplit_once(':').unwrap();
        let (quantity, bodies) = head.split_once('=').unwrap_or((head, ""));
        let quantity = match quantity {
            "link_length" => Quantity::LinkLength,
            "link_mass" => Quantity::LinkMass,
            "torso_mass" => Quantity::TorsoMass,
            "joint_damping" => Quantity::JointDamping,
            "actuator_gear" => Quantity::ActuatorGear,
            other => panic!("unknown quantity {other}"),
        };
        graphop_mjcf::Edit {
            quantity,
            bodies: bodies
                .split(',')
                .filter(|b| !b.is_empty())
                .map(str::to_string)
                .collect(),
            factor: factor.parse().unwrap(),
        }
    }

    /// Edited models, compiled by MuJoCo (testdata/make_edited.py): the graph's recomputed
    /// masses, inertias, frames, damping and gear agree with the compiler.
    #[test]
    fn edited_models_match_mujoco_compiled_values() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("testdata/edited");
        let mut cases = 0;
        for entry in std::fs::read_dir(dir).unwrap() {
            let c: Value =
                serde_json::from_str(&std::fs::read_to_string(entry.unwrap().path()).unwrap())
                    .unwrap();
            let edits: Vec<_> = c["edits"]
                .as_array()
                .unwrap()
                .iter()
                .map(|e| parse_edit(e.as_str().unwrap()))
                .collect();
            let name = c["model"].as_str().unwrap();
            let edited = graphop_mjcf::apply(&canonical(name), &edits).unwrap();
            let g = MorphologyGraph::from_mjcf(&edited).unwrap();
            let (mass, inertia, pos) = (
                floats(&c, "body_mass"),
                floats(&c, "body_inertia"),
                floats(&c, "body_pos"),
            );
            for (i, node) in g.nodes.iter().enumerate() {
                let b = i + 1;
                assert!(
                    close(node.mass, mass[b], 1e-12),
                    "{name} {} mass",
                    node.name
                );
                for k in 0..3 {
                    assert!(
                        close(node.inertia[k], inertia[3 * b + k], 1e-12),
                        "{name} {} inertia",
                        node.name
                    );
                    assert!(
                        (node.pos[k] - pos[3 * b + k]).abs() < 1e-12,
                        "{name} {} pos",
                        node.name
                    );
                }
            }
            let damping = floats(&c, "dof_damping");
            for e in &g.joint_edges {
                assert!(
                    close(e.damping, damping[e.joint_id.unwrap()], 1e-15),
                    "{name} {} damping",
                    e.name
                );
            }
            let gear = floats(&c, "actuator_gear");
            for a in &g.actuator_edges {
                assert!(close(a.gear, gear[a.actuator_id], 1e-15), "{name} gear");
            }
            cases += 1;
        }
        assert!(cases >= 4);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(32))]

        /// A link-mass multiplier k scales the graph's node mass by k (relative 1e-12) and
        /// leaves every other node's mass bit-identical.
        #[test]
        fn mass_multiplier_scales_node_mass(which in 0usize..3, pick in 1usize..7, k in 0.5f64..1.5) {
            let name = MODELS[which];
            let model = canonical(name);
            let g0 = MorphologyGraph::from_mjcf(&model).unwrap();
            let i = pick % g0.nodes.len();
            let edit = graphop_mjcf::Edit::new(graphop_mjcf::Quantity::LinkMass, &[g0.nodes[i].name.as_str()], k);
            let g1 = MorphologyGraph::from_mjcf(&graphop_mjcf::apply(&model, &[edit]).unwrap()).unwrap();
            for (j, (a, b)) in g0.nodes.iter().zip(&g1.nodes).enumerate() {
                if j == i {
                    proptest::prop_assert!((b.mass - k * a.mass).abs() <= 1e-12 * k * a.mass);
                } else {
                    proptest::prop_assert_eq!(a.mass, b.mass);
                }
            }
        }
    }

    #[test]
    fn incidence_has_one_parent_and_one_child_per_edge() {
        let g = MorphologyGraph::from_mjcf(&canonical("walker2d")).unwrap();
        let (n, m) = (g.nodes.len(), g.joint_edges.len());
        let e = g.incidence();
        for (k, edge) in g.joint_edges.iter().enumerate() {
            let col: Vec<f64> = (0..n).map(|i| e[i * m + k]).collect();
            assert_eq!(col.iter().sum::<f64>(), 0.0);
            assert_eq!(col[edge.parent.unwrap()], 1.0);
            assert_eq!(col[edge.child], -1.0);
            assert_eq!(col.iter().filter(|&&v| v != 0.0).count(), 2);
        }
        assert_eq!(g.nodes[g.joint_edges[3].child].name, "thigh_left");
        assert_eq!(g.joint_edges[3].parent, Some(0));
    }

    #[test]
    fn static_rows_follow_the_schema() {
        use crate::schema::{FeatureKind, FeatureSchema};
        let g = MorphologyGraph::from_mjcf(&canonical("hopper")).unwrap();
        let s = FeatureSchema;
        let rows = g.node_static();
        let foot = &rows[3];
        assert_eq!(
            foot[s.index_of(FeatureKind::NodeStatic, "mass").unwrap()],
            g.nodes[3].mass
        );
        assert_eq!(
            foot[s.index_of(FeatureKind::NodeStatic, "geom_capsule").unwrap()],
            1.0
        );
        assert_eq!(
            foot[s.index_of(FeatureKind::NodeStatic, "geom_size_1").unwrap()],
            0.195
        );
        assert_eq!(
            foot[s.index_of(FeatureKind::NodeStatic, "frame_pos_x").unwrap()],
            0.13
        );
        let edges = g.edge_static();
        let knee = &edges[1];
        assert_eq!(
            knee[s.index_of(FeatureKind::EdgeStatic, "gear").unwrap()],
            200.0
        );
        assert_eq!(
            knee[s.index_of(FeatureKind::EdgeStatic, "origin_z").unwrap()],
            0.25
        );
        assert_eq!(
            knee[s.index_of(FeatureKind::EdgeStatic, "joint_hinge").unwrap()],
            1.0
        );
    }

    #[test]
    fn incidence_entries_are_the_nonzeros_of_the_dense_matrix() {
        for name in MODELS {
            let g = MorphologyGraph::from_mjcf(&canonical(name)).unwrap();
            let m = g.joint_edges.len();
            let mut dense = vec![0.0; g.nodes.len() * m];
            for (row, col, v) in g.incidence_entries() {
                dense[row * m + col] = v;
            }
            assert_eq!(dense, g.incidence(), "{name}");
            assert_eq!(g.incidence_entries().len(), 2 * m);
        }
    }

    #[test]
    fn unsupported_structures_are_typed_errors() {
        match MorphologyGraph::from_mjcf_str("<mujoco>\n<worldbody/></mujoco>") {
            Err(MorphError::RootCount { found: 0, at }) => assert_eq!(at.line, 1),
            other => panic!("unexpected {other:?}"),
        }
        let free = "<mujoco><worldbody><body><geom size=\"1\"/><body><freejoint/><geom size=\"1\"/></body></body></worldbody></mujoco>";
        match MorphologyGraph::from_mjcf_str(free) {
            Err(MorphError::UnsupportedJoint { at, kind: "free" }) => {
                assert_eq!(at.path, "worldbody/body/body/freejoint");
            }
            other => panic!("unexpected {other:?}"),
        }
        let raw = "<mujoco><worldbody><body><geom size=\"1\"/></body></worldbody><actuator><muscle/></actuator></mujoco>";
        assert!(matches!(
            MorphologyGraph::from_mjcf_str(raw),
            Err(MorphError::UnsupportedActuator { .. })
        ));
        for (target, actuated) in [
            ("tendon=\"t\"", "tendon transmission (tendon=\"t\")"),
            ("site=\"s\"", "site transmission (site=\"s\")"),
            ("", "without a transmission"),
        ] {
            let text = format!(
                "<mujoco><worldbody><body><geom size=\"1\"/><site name=\"s\"/></body></worldbody>\
                 <actuator><motor name=\"m\" {target}/></actuator></mujoco>"
            );
            match MorphologyGraph::from_mjcf_str(&text) {
                Err(e @ MorphError::UnsupportedActuator { .. }) => {
                    let message = e.to_string();
                    assert!(message.contains("actuator/motor[m]"), "{message}");
                    assert!(message.contains(actuated), "{message}");
                }
                other => panic!("unexpected {other:?}"),
            }
        }
        let ball = "<mujoco><worldbody><body><geom size=\"1\"/><body><joint name=\"b\" type=\"ball\"/><geom size=\"1\"/></body></body></worldbody><actuator><motor joint=\"b\"/></actuator></mujoco>";
        match MorphologyGraph::from_mjcf_str(ball) {
            Err(e @ MorphError::UnsupportedActuator { .. }) => {
                assert!(e.to_string().contains("ball joint"), "{e}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }

    /// Ant's hip links have no joint: each is welded to the torso by an edge of kind
    /// `weld`, so its 13 bodies are joined by 12 edges (8 hinges, 4 welds), in body order.
    #[test]
    fn welded_bodies_get_a_weld_edge_from_their_parent() {
        let g = MorphologyGraph::from_mjcf(&canonical("ant")).unwrap();
        assert_eq!(
            (g.nodes.len(), g.joint_edges.len(), g.actuator_edges.len()),
            (13, 12, 8)
        );
        let kinds: Vec<&str> = g.joint_edges.iter().map(|e| e.kind.keyword()).collect();
        assert_eq!(kinds, ["weld", "hinge", "hinge"].repeat(4));
        let children: Vec<usize> = g.joint_edges.iter().map(|e| e.child).collect();
        assert_eq!(children, (1..13).collect::<Vec<_>>());
        let hip = &g.joint_edges[0];
        assert_eq!(
            (hip.name.as_str(), hip.parent, hip.joint_id, hip.actuator),
            ("front_left_leg", Some(0), None, None)
        );
        assert_eq!(g.edge_static()[0], [0.0; EDGE_STATIC_DIM]);
        // Joint ids and actuators still name MuJoCo's: hip_1 is joint 1 and actuator 2
        // (Ant's motors start with hip_4's, which drives edge 10).
        assert_eq!(
            (g.joint_edges[1].joint_id, g.joint_edges[1].actuator),
            (Some(1), Some(2))
        );
        assert_eq!(g.actuator_edges[0].joint_edge, 10);
        assert_eq!(g.root_joints.len(), 1, "the free joint is root state");
        let t = crate::Topology::of(&g).unwrap();
        assert_eq!(t.welds(), [0, 3, 6, 9]);
        assert_eq!(g.incidence_entries()[..2], [(0, 0, 1.0), (1, 0, -1.0)]);
    }

    /// Several bodies on the world make a forest; an actuated root joint is an edge from
    /// the world, an unactuated one the root's state; parallel joints are parallel edges.
    #[test]
    fn forests_world_edges_and_parallel_joints() {
        let text = "<mujoco><worldbody>\
            <body name=\"arm\"><joint name=\"shoulder\"/><geom size=\"0.1\"/>\
              <body name=\"hand\"><joint name=\"wx\" axis=\"1 0 0\"/><joint name=\"wy\" axis=\"0 1 0\"/>\
                <joint name=\"ball\" type=\"ball\"/><geom size=\"0.1\"/></body></body>\
            <body name=\"target\"><joint name=\"tx\" type=\"slide\"/><geom size=\"0.1\"/></body>\
          </worldbody><actuator><motor joint=\"shoulder\"/><motor joint=\"wy\"/></actuator></mujoco>";
        let g = MorphologyGraph::from_mjcf_str(text).unwrap();
        assert_eq!((g.root, g.roots.clone()), (0, vec![0, 2]));
        let edges: Vec<(Option<usize>, usize, &str)> = g
            .joint_edges
            .iter()
            .map(|e| (e.parent, e.child, e.name.as_str()))
            .collect();
        assert_eq!(
            edges,
            [
                (None, 0, "shoulder"),
                (Some(0), 1, "wx"),
                (Some(0), 1, "wy"),
                (Some(0), 1, "ball")
            ]
        );
        assert_eq!(g.root_joints.len(), 1);
        assert_eq!(
            (g.root_joints[0].name.as_str(), g.root_joints[0].node),
            ("tx", 2)
        );
        assert_eq!(g.actuator_edges[1].joint_edge, 2);
        assert_eq!(
            g.incidence_entries(),
            [
                (0, 0, -1.0),
                (0, 1, 1.0),
                (1, 1, -1.0),
                (0, 2, 1.0),
                (1, 2, -1.0),
                (0, 3, 1.0),
                (1, 3, -1.0)
            ]
        );
        assert_eq!(g.num_body_types, 2);
        assert!(matches!(
            crate::Topology::of(&g),
            Err(crate::MorphError::NotATree(_))
        ));
    }
}
