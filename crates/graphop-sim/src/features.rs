//! Dynamic features per body (graph node) and per joint edge, read from the simulation state.

use crate::data::Data;
use crate::error::SimError;
use crate::model::{JointType, Model, Transmission};

/// Number of dynamic features per body node.
pub const NODE_FEATURE_DIM: usize = 14;

/// Number of dynamic features per joint edge.
pub const EDGE_FEATURE_DIM: usize = 3;

/// Column names of the node features, in column order.
pub const NODE_FEATURE_NAMES: [&str; NODE_FEATURE_DIM] = [
    "pos_x_rel_root",
    "pos_y",
    "pos_z",
    "quat_w",
    "quat_x",
    "quat_y",
    "quat_z",
    "linvel_x",
    "linvel_y",
    "linvel_z",
    "angvel_x",
    "angvel_y",
    "angvel_z",
    "contact",
];

/// Column names of the joint-edge features, in column order: the joint coordinate, its
/// velocity, and the control of the actuator driving it (0 when unactuated).
pub const EDGE_FEATURE_NAMES: [&str; EDGE_FEATURE_DIM] = ["q", "qdot", "action"];

/// The MuJoCo joint of a joint edge.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EdgeJoint {
    /// MuJoCo joint index.
    pub id: usize,
    /// Hinge or slide.
    pub kind: JointType,
    /// Address of the joint coordinate in qpos.
    pub qpos_adr: usize,
    /// Address of the joint velocity in qvel.
    pub dof_adr: usize,
}

/// One joint edge of the morphology graph.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JointEdge {
    /// The joint, `None` for the weld of a body without joints.
    pub joint: Option<EdgeJoint>,
    /// Joint name (empty when unnamed); a weld's is its body's.
    pub name: String,
    /// Body the joint moves (the edge's child node is `child_body - 1`).
    pub child_body: usize,
    /// Parent of `child_body` (0, the world, for an actuated joint of a root body).
    pub parent_body: usize,
    /// The actuator driving this joint, if any.
    pub actuator: Option<usize>,
}

/// Where each feature comes from in a model: nodes, edges, actuators, floor geoms.
///
/// Nodes are the bodies of the model except the world, in MuJoCo body order. Edges are the
/// hinge and slide joints of non-root bodies, the actuated joints of root bodies (the
/// roots' unactuated joints — rootx, rootz, rooty — are the free-floating base, not
/// edges) and one weld per non-root body without a joint (Ant's hip links; its features are
/// 0: it has no coordinate, velocity or actuator), in MuJoCo body order of the body they
/// move, a body's joints in MuJoCo joint order; each connects that body to its parent body
/// (the world, body 0, for an actuated root joint). The column orders below are the contract
/// with graphop-morph's feature schema and its graph.
///
/// Frames and conventions:
/// - positions are the body frame origins (`xpos`); x is taken relative to the x of the
///   body's kinematic-tree root (the torso), y and z are absolute world coordinates;
/// - orientation is the world orientation of the body frame (`xquat`, w x y z);
/// - velocities are world-frame (world-aligned axes): the angular velocity of the body and the
///   linear velocity of its frame origin, obtained from MuJoCo's com-based `cvel` by moving
///   the reference point from the root subtree's centre of mass to `xpos`
///   (`v = v_com + ω × (xpos - subtree_com[root])`), which is what `mj_objectVelocity`
///   computes with `flg_local = 0`;
/// - `contact` is 1 when MuJoCo's contact list holds an active (not excluded) contact between
///   a geom of the body and a geom of the world body (the floor), else 0. MuJoCo lists a
///   contact once the geoms are closer than their margin.
///
/// All quantities must describe the current state: after `mj_step` MuJoCo's derived arrays
/// describe the state before the last integration, so the environment steps with
/// [`Data::step_refreshed`](crate::Data::step_refreshed) (free with the Euler integrator, one kinematics + collision
/// pass otherwise) before reading them.
#[derive(Clone, Debug)]
pub struct FeatureLayout {
    nbody: usize,
    body_root: Vec<usize>,
    geom_body: Vec<usize>,
    edges: Vec<JointEdge>,
}

impl FeatureLayout {
    /// Derives the layout of `model`. Errors when an edge is a ball or free joint (its
    /// position is not one coordinate), when two actuators drive the same joint, or when an
    /// actuator does not act on a joint.
    pub fn new(model: &Model) -> Result<FeatureLayout, SimError> {
        let incompatible = |reason: String| SimError::IncompatibleModel {
            task: "dynamic features",
            reason,
        };
        let parent = model.body_parentid();
        let mut actuated = vec![false; model.njnt()];
        for actuator in 0..model.nu() {
            if let Transmission::Joint(joint) = model.actuator_transmission(actuator) {
                actuated[joint] = true;
            }
        }
        let mut edges = Vec::new();
        for (joint, &driven) in actuated.iter().enumerate() {
            let body = model.jnt_bodyid()[joint] as usize;
            if parent[body] == 0 && !driven {
                continue; // an unactuated joint of a root body: the floating base
            }
            let kind = model.jnt_type(joint);
            if !matches!(kind, JointType::Hinge | JointType::Slide) {
                return Err(incompatible(format!(
                    "joint {joint} ({}) is a {kind:?} joint; edges must be hinge or slide",
                    model.joint_name(joint).unwrap_or("unnamed")
                )));
            }
            edges.push(JointEdge {
                joint: Some(EdgeJoint {
                    id: joint,
                    kind,
                    qpos_adr: model.jnt_qposadr()[joint] as usize,
                    dof_adr: model.jnt_dofadr()[joint] as usize,
                }),
                name: model.joint_name(joint).unwrap_or("").to_owned(),
                child_body: body,
                parent_body: parent[body] as usize,
                actuator: None,
            });
        }
        edges.extend(weld_edges(model));
        // Stable: MuJoCo numbers joints body by body, so without welds this is joint order.
        edges.sort_by_key(|e| e.child_body);
        for actuator in 0..model.nu() {
            let Transmission::Joint(joint) = model.actuator_transmission(actuator) else {
                return Err(incompatible(format!(
                    "actuator {actuator} does not act on a joint"
                )));
            };
            let of_joint = |e: &&mut JointEdge| e.joint.as_ref().is_some_and(|j| j.id == joint);
            let edge = edges.iter_mut().find(of_joint).ok_or_else(|| {
                incompatible(format!(
                    "actuator {actuator} drives joint {joint}, which is not a joint edge"
                ))
            })?;
            if let Some(other) = edge.actuator {
                return Err(incompatible(format!(
                    "actuators {other} and {actuator} both drive joint {joint}"
                )));
            }
            edge.actuator = Some(actuator);
        }
        Ok(FeatureLayout {
            nbody: model.nbody(),
            body_root: model.body_rootid().iter().map(|&r| r as usize).collect(),
            geom_body: model.geom_bodyid().iter().map(|&b| b as usize).collect(),
            edges,
        })
    }

    /// Number of body nodes (bodies except the world).
    pub fn n_nodes(&self) -> usize {
        self.nbody - 1
    }

    /// Number of joint edges.
    pub fn n_edges(&self) -> usize {
        self.edges.len()
    }

    /// The joint edges, in MuJoCo joint order.
    pub fn edges(&self) -> &[JointEdge] {
        &self.edges
    }

    /// Appends the node features of the current state (`n_nodes × NODE_FEATURE_DIM`,
    /// row-major) to `out`.
    pub fn write_node_features(&self, data: &Data, out: &mut Vec<f64>) {
        let mut contact = vec![false; self.nbody];
        for c in data.contacts().filter(|c| !c.excluded) {
            let (b1, b2) = (self.geom_body[c.geom1], self.geom_body[c.geom2]);
            if b1 == 0 && b2 != 0 {
                contact[b2] = true;
            } else if b2 == 0 && b1 != 0 {
                contact[b1] = true;
            }
        }
        let (xpos, xquat, cvel, com) = (data.xpos(), data.xquat(), data.cvel(), data.subtree_com());
        out.reserve(self.n_nodes() * NODE_FEATURE_DIM);
        for body in 1..self.nbody {
            let root = self.body_root[body];
            let p = xpos[body];
            let v = body_origin_velocity(&cvel[body], &p, &com[root]);
            out.extend_from_slice(&[p[0] - xpos[root][0], p[1], p[2]]);
            out.extend_from_slice(&xquat[body]);
            out.extend_from_slice(&v);
            out.extend_from_slice(&cvel[body][..3]);
            out.push(if contact[body] { 1.0 } else { 0.0 });
        }
    }

    /// Appends the joint-edge features of the current state (`n_edges × EDGE_FEATURE_DIM`,
    /// row-major) to `out`.
    pub fn write_edge_features(&self, data: &Data, out: &mut Vec<f64>) {
        let (qpos, qvel, ctrl) = (data.qpos(), data.qvel(), data.ctrl());
        out.reserve(self.n_edges() * EDGE_FEATURE_DIM);
        for e in &self.edges {
            let action = e.actuator.map_or(0.0, |a| ctrl[a]);
            match &e.joint {
                Some(j) => out.extend_from_slice(&[qpos[j.qpos_adr], qvel[j.dof_adr], action]),
                None => out.extend_from_slice(&[0.0; EDGE_FEATURE_DIM]),
            }
        }
    }
}

/// One weld edge per non-root body without a joint, from its parent.
fn weld_edges(model: &Model) -> Vec<JointEdge> {
    let parent = model.body_parentid();
    let mut jointed = vec![false; model.nbody()];
    for &b in model.jnt_bodyid() {
        jointed[b as usize] = true;
    }
    (1..model.nbody())
        .filter(|&b| parent[b] != 0 && !jointed[b])
        .map(|b| JointEdge {
            joint: None,
            name: model.body_name(b).unwrap_or("").to_owned(),
            child_body: b,
            parent_body: parent[b] as usize,
            actuator: None,
        })
        .collect()
}

/// World-frame linear velocity of the point `p` of a body, from its com-based velocity
/// `cvel = (ω, v at c)` with `c` the subtree centre of mass of the body's root.
fn body_origin_velocity(cvel: &[f64; 6], p: &[f64; 3], c: &[f64; 3]) -> [f64; 3] {
    let w = [cvel[0], cvel[1], cvel[2]];
    let r = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    [
        cvel[3] + (w[1] * r[2] - w[2] * r[1]),
        cvel[4] + (w[2] * r[0] - w[0] * r[2]),
        cvel[5] + (w[0] * r[1] - w[1] * r[0]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::{PENDULUM, canonical_xml};
    use std::sync::Arc;

    fn data_of(xml: &str) -> Data {
        Data::new(Arc::new(Model::from_xml_str(xml).unwrap())).unwrap()
    }

    #[test]
    fn hopper_layout_has_four_nodes_and_three_actuated_edges() {
        let d = data_of(&canonical_xml("hopper.xml"));
        let layout = FeatureLayout::new(d.model()).unwrap();
        assert_eq!(layout.n_nodes(), 4);
        let names: Vec<&str> = layout.edges().iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["thigh_joint", "leg_joint", "foot_joint"]);
        let acts: Vec<Option<usize>> = layout.edges().iter().map(|e| e.actuator).collect();
        assert_eq!(acts, [Some(0), Some(1), Some(2)]);
        assert_eq!(
            layout
                .edges()
                .iter()
                .map(|e| (e.parent_body, e.child_body))
                .collect::<Vec<_>>(),
            [(1, 2), (2, 3), (3, 4)]
        );
    }

    #[test]
    fn cheetah_layout_has_seven_nodes_and_six_edges() {
        let d = data_of(&canonical_xml("half_cheetah.xml"));
        let layout = FeatureLayout::new(d.model()).unwrap();
        assert_eq!((layout.n_nodes(), layout.n_edges()), (7, 6));
        // bthigh and fthigh both hang from the torso.
        assert_eq!(layout.edges()[0].parent_body, 1);
        assert_eq!(layout.edges()[3].parent_body, 1);
    }

    /// Ant's hip links have no joint: a weld edge each, in body order, with 0 features.
    #[test]
    fn ant_layout_welds_its_hip_links_with_zero_features() {
        let mut d = data_of(&canonical_xml("ant.xml"));
        let layout = FeatureLayout::new(d.model()).unwrap();
        assert_eq!((layout.n_nodes(), layout.n_edges()), (13, 12));
        let welds: Vec<&str> = (layout.edges().iter())
            .filter(|e| e.joint.is_none())
            .map(|e| e.name.as_str())
            .collect();
        assert_eq!(
            welds,
            [
                "front_left_leg",
                "front_right_leg",
                "back_leg",
                "right_back_leg"
            ]
        );
        let bodies: Vec<usize> = layout.edges().iter().map(|e| e.child_body).collect();
        assert_eq!(bodies, (2..14).collect::<Vec<_>>());
        d.ctrl_mut().fill(0.5);
        d.qvel_mut().fill(0.3);
        d.forward();
        let mut e = Vec::new();
        layout.write_edge_features(&d, &mut e);
        assert_eq!(&e[..3], &[0.0; 3], "a weld has no coordinate");
        assert_eq!(e[3 + 1], 0.3, "hip_1's velocity");
    }

    #[test]
    fn unactuated_edges_report_zero_action_and_world_contact_is_flagged() {
        let mut d = data_of(PENDULUM);
        let layout = FeatureLayout::new(d.model()).unwrap();
        // Pendulum: the slider is the root's joint, the hinge is the only edge.
        assert_eq!(layout.n_edges(), 1);
        d.ctrl_mut()[0] = 0.7;
        d.qpos_mut()[1] = 0.25;
        d.forward();
        let mut e = Vec::new();
        layout.write_edge_features(&d, &mut e);
        assert_eq!(e, [0.25, 0.0, 0.7]);
        let mut n = Vec::new();
        layout.write_node_features(&d, &mut n);
        assert_eq!(n.len(), 2 * NODE_FEATURE_DIM);
        assert_eq!(n[NODE_FEATURE_DIM - 1], 0.0, "cart is in the air");
        // A floating base resting on the floor: both bodies touch it.
        let free = r#"<mujoco><worldbody><geom type="plane" size="5 5 .1"/>
          <body name="a" pos="0 0 0.05"><freejoint/><geom type="sphere" size="0.1"/>
          <body name="b" pos="0.5 0 0"><joint type="hinge" axis="0 1 0"/>
          <geom type="sphere" size="0.1"/></body></body></worldbody></mujoco>"#;
        let mut f = data_of(free);
        f.forward();
        let layout = FeatureLayout::new(f.model()).unwrap();
        let mut n = Vec::new();
        layout.write_node_features(&f, &mut n);
        assert_eq!(n[NODE_FEATURE_DIM - 1], 1.0);
        assert_eq!(n[2 * NODE_FEATURE_DIM - 1], 1.0);
        assert_eq!(n[NODE_FEATURE_DIM], 0.5, "x relative to the root");
    }

    #[test]
    fn velocities_match_mujoco_object_velocity_in_world_frame() {
        let mut d = data_of(&canonical_xml("half_cheetah.xml"));
        let nv = d.model().nv();
        for (i, v) in d.qvel_mut().iter_mut().enumerate() {
            *v = 0.3 * (i as f64 + 1.0) * if i % 2 == 0 { 1.0 } else { -1.0 };
        }
        d.qpos_mut()[2] = 0.4;
        d.qpos_mut()[4] = -0.3;
        d.forward();
        assert_eq!(nv, 9);
        let layout = FeatureLayout::new(d.model()).unwrap();
        let mut n = Vec::new();
        layout.write_node_features(&d, &mut n);
        for body in 1..d.model().nbody() {
            // mj_objectVelocity reports a body's velocity at its centre of mass (xipos);
            // move it to the frame origin (xpos) like the features do.
            let reference = d.body_velocity_world(body).unwrap();
            let w = [reference[0], reference[1], reference[2]];
            let (p, c) = (d.xpos()[body], d.xipos()[body]);
            let r = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            let lin = [
                reference[3] + w[1] * r[2] - w[2] * r[1],
                reference[4] + w[2] * r[0] - w[0] * r[2],
                reference[5] + w[0] * r[1] - w[1] * r[0],
            ];
            let row = &n[(body - 1) * NODE_FEATURE_DIM..body * NODE_FEATURE_DIM];
            for k in 0..3 {
                assert!((row[7 + k] - lin[k]).abs() < 1e-12, "body {body} lin {k}");
                assert!(
                    (row[10 + k] - reference[k]).abs() < 1e-12,
                    "body {body} ang {k}"
                );
            }
        }
    }

    #[test]
    fn body_linear_velocity_matches_finite_differences_of_xpos() {
        let mut d = data_of(&canonical_xml("hopper.xml"));
        d.qvel_mut()
            .copy_from_slice(&[0.4, -0.2, 0.9, -1.1, 0.7, 0.5]);
        d.forward();
        let layout = FeatureLayout::new(d.model()).unwrap();
        let mut n = Vec::new();
        layout.write_node_features(&d, &mut n);
        let h = 1e-7;
        let mut plus = d.try_clone().unwrap();
        let qvel = d.qvel().to_vec();
        for (q, v) in plus.qpos_mut().iter_mut().zip(&qvel) {
            *q += h * v;
        }
        plus.forward();
        for body in 1..5 {
            for k in 0..3 {
                let fd = (plus.xpos()[body][k] - d.xpos()[body][k]) / h;
                let ours = n[(body - 1) * NODE_FEATURE_DIM + 7 + k];
                assert!(
                    (fd - ours).abs() < 1e-5,
                    "body {body} axis {k}: fd {fd} ours {ours}"
                );
            }
        }
    }

    #[test]
    fn column_order_matches_the_graphop_morph_schema() {
        use graphop_morph::{
            EDGE_DYNAMIC_DIM, EDGE_DYNAMIC_NAMES, NODE_DYNAMIC_DIM, NODE_DYNAMIC_NAMES,
        };
        assert_eq!(NODE_FEATURE_DIM, NODE_DYNAMIC_DIM);
        assert_eq!(EDGE_FEATURE_DIM, EDGE_DYNAMIC_DIM);
        assert_eq!(EDGE_FEATURE_NAMES, EDGE_DYNAMIC_NAMES);
        assert_eq!(NODE_FEATURE_NAMES, NODE_DYNAMIC_NAMES);
    }

    #[test]
    fn ball_joint_edges_are_rejected() {
        let xml = r#"<mujoco><worldbody><body><freejoint/><geom size="0.1"/>
          <body pos="0 0 -0.3"><joint type="ball"/><geom size="0.1"/></body></body>
          </worldbody></mujoco>"#;
        let d = data_of(xml);
        assert!(matches!(
            FeatureLayout::new(d.model()),
            Err(SimError::IncompatibleModel { .. })
        ));
    }
}
