//! The feature schema: the name and meaning of every column of the static node and edge
//! attributes (p_v, p_e of Section 4.1) and of the dynamic node and edge features.

use serde::Serialize;

/// One named column of a feature vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Column {
    /// Short machine name.
    pub name: &'static str,
    /// What the column holds, with units.
    pub description: &'static str,
}

const fn col(name: &'static str, description: &'static str) -> Column {
    Column { name, description }
}

/// Static node attributes p_v = [m, I, geom, contact, frame] (Section 4.1,
/// `Eq. (node_attributes)`); the body type is carried separately as an index
/// ([`crate::Topology::node_type`]) because its one-hot width depends on the family.
pub const NODE_STATIC: [Column; 21] = [
    col("mass", "body mass (kg), as MuJoCo body_mass"),
    col(
        "inertia_0",
        "largest principal moment of inertia (kg m^2), as MuJoCo body_inertia[0]",
    ),
    col(
        "inertia_1",
        "second principal moment (kg m^2), body_inertia[1]",
    ),
    col(
        "inertia_2",
        "third principal moment (kg m^2), body_inertia[2]",
    ),
    col("geom_sphere", "primary geom is a sphere (one-hot)"),
    col("geom_capsule", "primary geom is a capsule (one-hot)"),
    col("geom_ellipsoid", "primary geom is an ellipsoid (one-hot)"),
    col("geom_cylinder", "primary geom is a cylinder (one-hot)"),
    col("geom_box", "primary geom is a box (one-hot)"),
    col(
        "geom_size_0",
        "primary geom size[0] (m): radius, or first half-size",
    ),
    col(
        "geom_size_1",
        "primary geom size[1] (m): half-length of capsule/cylinder, or second half-size",
    ),
    col(
        "geom_size_2",
        "primary geom size[2] (m): third half-size of box/ellipsoid, else 0",
    ),
    col("contype", "contact type bits of the primary geom"),
    col("conaffinity", "contact affinity bits of the primary geom"),
    col("frame_pos_x", "body position in the parent frame, x (m)"),
    col("frame_pos_y", "body position in the parent frame, y (m)"),
    col("frame_pos_z", "body position in the parent frame, z (m)"),
    col(
        "frame_quat_w",
        "body orientation in the parent frame, quaternion w",
    ),
    col(
        "frame_quat_x",
        "body orientation in the parent frame, quaternion x",
    ),
    col(
        "frame_quat_y",
        "body orientation in the parent frame, quaternion y",
    ),
    col(
        "frame_quat_z",
        "body orientation in the parent frame, quaternion z",
    ),
];

/// Static joint-edge attributes p_e = [jointtype, axis, origin, range, damping, gear]
/// (Section 4.1, `Eq. (edge_attributes)`), extended by armature, stiffness and ctrlrange.
pub const EDGE_STATIC: [Column; 16] = [
    col("joint_hinge", "joint is a hinge (one-hot)"),
    col("joint_slide", "joint is a slide (one-hot)"),
    col("axis_x", "joint axis in the child body frame, x (unit)"),
    col("axis_y", "joint axis in the child body frame, y (unit)"),
    col("axis_z", "joint axis in the child body frame, z (unit)"),
    col("origin_x", "joint anchor in the child body frame, x (m)"),
    col("origin_y", "joint anchor in the child body frame, y (m)"),
    col("origin_z", "joint anchor in the child body frame, z (m)"),
    col("range_lo", "lower joint limit (rad or m; 0 when unlimited)"),
    col("range_hi", "upper joint limit (rad or m; 0 when unlimited)"),
    col("damping", "joint damping (N m s/rad or N s/m)"),
    col("armature", "armature inertia added to the joint"),
    col("stiffness", "joint stiffness"),
    col(
        "gear",
        "gear of the actuator driving the joint (0 when unactuated)",
    ),
    col(
        "ctrl_lo",
        "lower control bound of that actuator (0 when unactuated)",
    ),
    col(
        "ctrl_hi",
        "upper control bound of that actuator (0 when unactuated)",
    ),
];

/// Dynamic node features x_v (filled per step by graphop-sim, in this order).
pub const NODE_DYNAMIC: [Column; 14] = [
    col(
        "pos_x_rel_root",
        "body position minus root body position, world x (m)",
    ),
    col("pos_y", "body position, world y (m)"),
    col(
        "pos_z",
        "body position, world z (m): height above the floor",
    ),
    col("quat_w", "body orientation in the world, quaternion w"),
    col("quat_x", "body orientation in the world, quaternion x"),
    col("quat_y", "body orientation in the world, quaternion y"),
    col("quat_z", "body orientation in the world, quaternion z"),
    col("linvel_x", "body linear velocity, world x (m/s)"),
    col("linvel_y", "body linear velocity, world y (m/s)"),
    col("linvel_z", "body linear velocity, world z (m/s)"),
    col("angvel_x", "body angular velocity, world x (rad/s)"),
    col("angvel_y", "body angular velocity, world y (rad/s)"),
    col("angvel_z", "body angular velocity, world z (rad/s)"),
    col("contact", "contact signal of the body's geoms"),
];

/// Dynamic joint-edge features x_e (joint position, velocity, actuator command).
pub const EDGE_DYNAMIC: [Column; 3] = [
    col("q", "joint position (rad or m)"),
    col("qdot", "joint velocity (rad/s or m/s)"),
    col(
        "action",
        "command of the actuator on this joint (0 when unactuated)",
    ),
];

/// Width of the static node attributes.
pub const NODE_STATIC_DIM: usize = NODE_STATIC.len();
/// Width of the static joint-edge attributes.
pub const EDGE_STATIC_DIM: usize = EDGE_STATIC.len();
/// Width of the dynamic node features.
pub const NODE_DYNAMIC_DIM: usize = NODE_DYNAMIC.len();
/// Width of the dynamic joint-edge features.
pub const EDGE_DYNAMIC_DIM: usize = EDGE_DYNAMIC.len();
/// Column of `action` in the dynamic edge features.
pub const EDGE_ACTION_COLUMN: usize = 2;

/// Names of the static node columns.
pub const NODE_STATIC_NAMES: [&str; NODE_STATIC_DIM] = names(&NODE_STATIC);
/// Names of the static edge columns.
pub const EDGE_STATIC_NAMES: [&str; EDGE_STATIC_DIM] = names(&EDGE_STATIC);
/// Names of the dynamic node columns.
pub const NODE_DYNAMIC_NAMES: [&str; NODE_DYNAMIC_DIM] = names(&NODE_DYNAMIC);
/// Names of the dynamic edge columns.
pub const EDGE_DYNAMIC_NAMES: [&str; EDGE_DYNAMIC_DIM] = names(&EDGE_DYNAMIC);

const fn names<const N: usize>(columns: &[Column; N]) -> [&'static str; N] {
    let mut out = [""; N];
    let mut i = 0;
    while i < N {
        out[i] = columns[i].name;
        i += 1;
    }
    out
}

/// Which feature vector a column belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum FeatureKind {
    /// Static node attributes p_v.
    NodeStatic,
    /// Static joint-edge attributes p_e.
    EdgeStatic,
    /// Dynamic node features x_v.
    NodeDynamic,
    /// Dynamic joint-edge features x_e.
    EdgeDynamic,
}

/// Names every column of every feature vector, so a user can ask "what is column 7".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FeatureSchema;

impl FeatureSchema {
    /// All columns of one feature vector, in order.
    pub fn columns(self, kind: FeatureKind) -> &'static [Column] {
        match kind {
            FeatureKind::NodeStatic => &NODE_STATIC,
            FeatureKind::EdgeStatic => &EDGE_STATIC,
            FeatureKind::NodeDynamic => &NODE_DYNAMIC,
            FeatureKind::EdgeDynamic => &EDGE_DYNAMIC,
        }
    }

    /// Column `index` of a feature vector, `None` past its end.
    pub fn column(self, kind: FeatureKind, index: usize) -> Option<Column> {
        self.columns(kind).get(index).copied()
    }

    /// Index of the column called `name`.
    pub fn index_of(self, kind: FeatureKind, name: &str) -> Option<usize> {
        self.columns(kind).iter().position(|c| c.name == name)
    }

    /// Width of a feature vector.
    pub fn dim(self, kind: FeatureKind) -> usize {
        self.columns(kind).len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_named_uniquely_and_answer_lookups() {
        let s = FeatureSchema;
        for kind in [
            FeatureKind::NodeStatic,
            FeatureKind::EdgeStatic,
            FeatureKind::NodeDynamic,
            FeatureKind::EdgeDynamic,
        ] {
            let cols = s.columns(kind);
            for (i, c) in cols.iter().enumerate() {
                assert_eq!(s.index_of(kind, c.name), Some(i), "{kind:?} {}", c.name);
            }
            assert_eq!(s.column(kind, cols.len()), None);
        }
        assert_eq!(
            s.column(FeatureKind::NodeDynamic, 7).unwrap().name,
            "linvel_x"
        );
        assert_eq!(
            s.column(FeatureKind::EdgeDynamic, EDGE_ACTION_COLUMN)
                .unwrap()
                .name,
            "action"
        );
        assert_eq!((NODE_DYNAMIC_DIM, EDGE_DYNAMIC_DIM), (14, 3));
        assert_eq!(NODE_DYNAMIC_NAMES[13], "contact");
    }
}
