//! Morphology graphs of MJCF models (paper Section 4.1): body nodes, joint and actuator
//! edges, the oriented incidence matrix, static node/edge attributes with MuJoCo-exact
//! masses and inertias, the feature schema, and the packed batches through which graphs
//! and training segments reach a world model.
//!
//! - [`MorphologyGraph`] (with [`BodyNode`], [`JointEdge`] of an [`EdgeKind`],
//!   [`ActuatorEdge`], [`RootJoint`]): the graph of one model, its static attribute rows and
//!   their masks;
//! - the feature schema: [`FeatureSchema`] and the column lists [`NODE_STATIC`],
//!   [`EDGE_STATIC`], [`NODE_DYNAMIC`], [`EDGE_DYNAMIC`] (name and meaning of every column of
//!   p_v, p_e and of the dynamic features);
//! - packed graph processing: many graphs concatenated node-wise and edge-wise with
//!   graph-membership indices ([`GraphBatch`]), the information-separated views a world model
//!   consumes ([`StaticGraph`] / [`StaticBatch`] for the morphology encoder, [`DynamicBatch`]
//!   for the state pathway, which has no field for static attributes), training segments
//!   ([`SegmentBatch`], [`PairedSegmentBatch`]) and the [`SegmentSource`] trait through which
//!   they arrive. All arrays are row-major `f32` (what the model computes in); shapes are
//!   checked by the constructors, so a value of these types is always consistent.
//!
//! Errors are [`MorphError`].
//!
//! ```
//! use graphop_morph::MorphologyGraph;
//! let g = MorphologyGraph::from_mjcf_str(
//!     r#"<mujoco><worldbody><body name="a"><joint type="slide"/><geom size="0.1"/>
//!        <body name="b"><joint name="j"/><geom size="0.1"/></body></body></worldbody>
//!        <actuator><motor joint="j"/></actuator></mujoco>"#,
//! )
//! .unwrap();
//! assert_eq!((g.nodes.len(), g.joint_edges.len(), g.actuator_edges.len()), (2, 1, 1));
//! ```

#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod batch;
mod error;
mod graph;
mod mask;
mod schema;

pub use batch::{
    DynamicBatch, GraphBatch, PairedSegmentBatch, Segment, SegmentBatch, SegmentSource,
    StaticBatch, StaticGraph, Topology,
};
pub use error::MorphError;
pub use graph::{
    ActuatorEdge, BodyNode, EdgeKind, GeomSummary, JointEdge, MorphologyGraph, RootJoint,
};
pub use schema::{
    Column, EDGE_ACTION_COLUMN, EDGE_DYNAMIC, EDGE_DYNAMIC_DIM, EDGE_DYNAMIC_NAMES, EDGE_STATIC,
    EDGE_STATIC_DIM, EDGE_STATIC_NAMES, FeatureKind, FeatureSchema, NODE_DYNAMIC, NODE_DYNAMIC_DIM,
    NODE_DYNAMIC_NAMES, NODE_STATIC, NODE_STATIC_DIM, NODE_STATIC_NAMES,
};
