//! graphop: GraphOp-WM, a graph-structured world model that generalizes to unseen robot
//! morphology parameters, the MuJoCo benchmark of parameter splits that measures it, and a
//! TD-MPC2-style planner that uses it.
//!
//! This facade re-exports the workspace crates so that end-to-end tests in `tests/` can drive
//! the whole stack; each crate is documented on its own.

pub use graphop_bench as bench;
pub use graphop_mjcf as mjcf;
pub use graphop_morph as morph;
pub use graphop_plan as plan;
pub use graphop_sim as sim;
pub use graphop_splits as splits;
pub use graphop_tensor as tensor;
pub use graphop_wm as wm;
