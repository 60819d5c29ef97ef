//! The baselines of the benchmark, with the same heads, losses and training budget as
//! GraphOp-WM where they apply: `mlp` and `mlp-context` ([`mlp`]) and `gnn` ([`gnn`]).

pub mod gnn;
pub mod mlp;

pub use gnn::GnnWm;
pub use mlp::{MlpWm, MlpWmConfig};
