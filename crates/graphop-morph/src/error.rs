//! The crate's one error type.

use graphop_mjcf::{Location, MjcfError};

/// Why a model cannot be turned into a morphology graph, or packed data is inconsistent.
#[derive(Debug, thiserror::Error)]
pub enum MorphError {
    // Building the graph (`MorphologyGraph::from_mjcf`).
    /// The model itself is invalid or unsupported.
    #[error(transparent)]
    Mjcf(#[from] MjcfError),
    /// The graph needs at least one body attached to the world.
    #[error("{at}: expected at least one body attached to the world, found {found}")]
    RootCount {
        /// How many bodies hang from the world (0).
        found: usize,
        /// The `<mujoco>` root element.
        at: Location,
    },
    /// A static attribute that is not finite (a catch-all behind graphop-mjcf's own
    /// physical checks: the graph never carries inf or NaN, which JSON prints as `null`).
    #[error("{at}: `{field}` is not finite")]
    NonFinite {
        /// Where the body or joint is (file:line:column and element path).
        at: Location,
        /// The attribute.
        field: &'static str,
    },
    /// A non-root body has a free joint (MuJoCo allows free joints on root bodies only).
    #[error("{at}: {kind} joint on a non-root body (free joints belong to bodies on the world)")]
    UnsupportedJoint {
        /// Where the joint is (file:line:column and element path).
        at: Location,
        /// Joint kind.
        kind: &'static str,
    },
    /// An actuator the graph cannot place on a joint edge.
    #[error("{at}: {reason}")]
    UnsupportedActuator {
        /// Where the actuator is (file:line:column and element path).
        at: Location,
        /// Why it has no joint edge.
        reason: String,
    },

    // Packing (`GraphBatch`, `StaticBatch`, `DynamicBatch`, segment batches).
    /// An array has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Shape {
        /// Which array.
        what: String,
        /// Required length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// An index points outside its range.
    #[error("{what}: index {index} out of range 0..{bound}")]
    Index {
        /// Which index.
        what: String,
        /// The index.
        index: usize,
        /// Its exclusive bound.
        bound: usize,
    },
    /// Parts that must agree do not.
    #[error("{0}")]
    Mismatch(String),
    /// A morphology graph that packed batches cannot carry: they hold one tree per graph,
    /// rooted at a body on the world, with every joint edge between two bodies.
    #[error("the world models take one tree of bodies per morphology: {0}")]
    NotATree(String),
}
