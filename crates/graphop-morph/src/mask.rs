//! Which static attributes exist: the masks beside the attribute rows.

use graphop_mjcf::GeomType;

use crate::graph::{BodyNode, EdgeKind, JointEdge, MorphologyGraph};
use crate::schema::{EDGE_STATIC_DIM, NODE_STATIC_DIM};

/// Columns of the node attributes (see [`crate::schema::NODE_STATIC`]).
const GEOM_ONE_HOT: std::ops::Range<usize> = 4..9;
const GEOM_SIZE: usize = 9;
const CONTACT: std::ops::Range<usize> = 12..14;

/// Columns of the edge attributes (see [`crate::schema::EDGE_STATIC`]).
const JOINT_ONE_HOT: std::ops::Range<usize> = 0..2;
const AXIS: std::ops::Range<usize> = 2..5;
const RANGE_LO: usize = 8;
const RANGE_HI: usize = 9;
const ACTUATOR: std::ops::Range<usize> = 13..16;

/// How many size entries a primitive uses (MuJoCo's `size` meaning per shape); planes,
/// height fields and meshes have no size the graph reads.
fn sizes_used(kind: GeomType) -> usize {
    match kind {
        GeomType::Sphere => 1,
        GeomType::Capsule | GeomType::Cylinder => 2,
        GeomType::Ellipsoid | GeomType::Box => 3,
        GeomType::Plane | GeomType::Hfield | GeomType::Mesh | GeomType::Sdf => 0,
    }
}

/// The mask of one node's attributes: mass, inertia and frame always exist; the primary
/// geom's shape, contact bits and the sizes its shape uses exist when the body has a geom.
fn node_mask(node: &BodyNode) -> [bool; NODE_STATIC_DIM] {
    let mut mask = [true; NODE_STATIC_DIM];
    match &node.geom {
        Some(g) => {
            for k in sizes_used(g.kind)..3 {
                mask[GEOM_SIZE + k] = false;
            }
        }
        None => {
            mask[GEOM_ONE_HOT].fill(false);
            mask[GEOM_SIZE..GEOM_SIZE + 3].fill(false);
            mask[CONTACT].fill(false);
        }
    }
    mask
}

/// The mask of one joint edge's attributes: the joint-type one-hot, origin, damping,
/// armature and stiffness always exist; the axis for hinges and slides; the range when the
/// joint is limited (a ball joint's range is its cone angle, `range_hi` only); gear and
/// control bounds when an actuator drives the joint (the bounds when it clamps controls).
/// A weld has no degree of freedom: only its joint-type one-hot exists (both 0).
fn edge_mask(edge: &JointEdge, ctrllimited: Option<bool>) -> [bool; EDGE_STATIC_DIM] {
    let mut mask = [true; EDGE_STATIC_DIM];
    if edge.kind == EdgeKind::Weld {
        mask.fill(false);
        mask[JOINT_ONE_HOT].fill(true);
        return mask;
    }
    let axial = edge.kind.is_axial();
    mask[AXIS].fill(axial);
    mask[RANGE_LO] = edge.limited && axial;
    mask[RANGE_HI] = edge.limited;
    match ctrllimited {
        None => mask[ACTUATOR].fill(false),
        Some(clamped) => {
            mask[ACTUATOR.start + 1] = clamped;
            mask[ACTUATOR.start + 2] = clamped;
        }
    }
    mask
}

impl MorphologyGraph {
    /// Which entries of [`MorphologyGraph::node_static`] exist (`true`) and which are a 0
    /// standing for an attribute the body does not have (`false`), row by row.
    ///
    /// Which static attributes exist: a mask beside each row of [`MorphologyGraph::node_static`]
    /// and [`MorphologyGraph::edge_static`], so that an attribute a body or joint does not have
    /// (the third size of a capsule, the axis of a ball joint, the gear of an unactuated joint)
    /// is explicit rather than a silent 0. The attribute rows keep 0 in those places.
    pub fn node_static_mask(&self) -> Vec<[bool; NODE_STATIC_DIM]> {
        self.nodes.iter().map(node_mask).collect()
    }

    /// Which entries of [`MorphologyGraph::edge_static`] exist, row by row (see
    /// [`MorphologyGraph::node_static_mask`]).
    pub fn edge_static_mask(&self) -> Vec<[bool; EDGE_STATIC_DIM]> {
        self.joint_edges
            .iter()
            .map(|e| {
                let clamped = e.actuator.map(|a| self.actuator_edges[a].ctrllimited);
                edge_mask(e, clamped)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use crate::graph::MorphologyGraph;
    use crate::graph::tests::{MODELS, canonical};
    use crate::schema::{EDGE_STATIC_NAMES, NODE_STATIC_NAMES};

    fn absent(names: &[&str], mask: &[bool]) -> Vec<String> {
        names
            .iter()
            .zip(mask)
            .filter(|(_, m)| !**m)
            .map(|(n, _)| n.to_string())
            .collect()
    }

    /// A masked entry is always 0 in the attribute rows, and the canonical models' edges
    /// (actuated, limited hinges) have every attribute.
    #[test]
    fn masked_entries_are_zero_and_canonical_edges_are_complete() {
        for name in MODELS {
            let g = MorphologyGraph::from_mjcf(&canonical(name)).unwrap();
            for (row, mask) in g.node_static().iter().zip(g.node_static_mask()) {
                assert!(row.iter().zip(mask).all(|(v, m)| m || *v == 0.0), "{name}");
                // Capsules: radius and half-length, no third size.
                assert_eq!(absent(&NODE_STATIC_NAMES, &mask), ["geom_size_2"], "{name}");
            }
            assert!(g.edge_static_mask().iter().flatten().all(|&m| m), "{name}");
        }
    }

    /// A weld (Ant's hip links) has no degree of freedom: only its joint-type one-hot
    /// exists (both 0), every other attribute is masked.
    #[test]
    fn a_weld_has_only_its_joint_type() {
        let g = MorphologyGraph::from_mjcf(&canonical("ant")).unwrap();
        let masks = g.edge_static_mask();
        for (e, mask) in g.joint_edges.iter().zip(&masks) {
            let present: Vec<String> = EDGE_STATIC_NAMES
                .iter()
                .zip(mask)
                .filter(|(_, m)| **m)
                .map(|(n, _)| n.to_string())
                .collect();
            if e.kind.has_dof() {
                assert_eq!(present.len(), EDGE_STATIC_NAMES.len(), "{}", e.name);
            } else {
                assert_eq!(present, ["joint_hinge", "joint_slide"], "{}", e.name);
            }
        }
        assert_eq!(masks.iter().filter(|m| !m[2]).count(), 4);
    }

    #[test]
    fn absent_attributes_are_masked_by_body_and_joint_type() {
        let text = r#"<mujoco><worldbody>
            <body name="base"><joint name="slider" type="slide"/><geom type="sphere" size="0.1"/>
              <body name="ball"><joint name="b" type="ball" range="0 45"/><geom size="0.1"/>
                <body name="hinge"><joint name="h"/><geom type="box" size="0.1 0.1 0.1"/>
                  <body name="bare"><joint name="u" range="-1 1"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body>
                </body>
              </body>
            </body>
            <body name="floating"><freejoint/><geom size="0.1"/></body>
          </worldbody>
          <actuator><motor joint="slider"/><motor joint="h" ctrlrange="-1 1"/></actuator></mujoco>"#;
        let g = MorphologyGraph::from_mjcf_str(text).unwrap();
        let nodes = g.node_static_mask();
        assert_eq!(
            absent(&NODE_STATIC_NAMES, &nodes[0]),
            ["geom_size_1", "geom_size_2"]
        );
        assert!(absent(&NODE_STATIC_NAMES, &nodes[2]).is_empty());
        assert_eq!(absent(&NODE_STATIC_NAMES, &nodes[3]).len(), 10, "no geom");
        let edges = g.edge_static_mask();
        let names: Vec<&str> = g.joint_edges.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, ["slider", "b", "h", "u"]);
        // The actuated slider of a root body: unlimited, controls not clamped.
        assert_eq!(
            absent(&EDGE_STATIC_NAMES, &edges[0]),
            ["range_lo", "range_hi", "ctrl_lo", "ctrl_hi"]
        );
        assert_eq!(
            absent(&EDGE_STATIC_NAMES, &edges[1]),
            [
                "axis_x", "axis_y", "axis_z", "range_lo", "gear", "ctrl_lo", "ctrl_hi"
            ]
        );
        assert_eq!(
            absent(&EDGE_STATIC_NAMES, &edges[2]),
            ["range_lo", "range_hi"]
        );
        assert_eq!(
            absent(&EDGE_STATIC_NAMES, &edges[3]),
            ["gear", "ctrl_lo", "ctrl_hi"]
        );
        let ball = g.edge_static()[1];
        assert_eq!(
            &ball[..5],
            &[0.0; 5],
            "a ball joint: neither one-hot, no axis"
        );
        assert_eq!(ball[9], 45f64.to_radians());
    }
}
