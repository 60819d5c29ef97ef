//! The baselines of the benchmark, with the same heads, losses and training budget as
//! GraphOp-WM where they apply: `mlp` and `mlp-context` ([`mlp`]). The `gnn` baseline is
//! not implemented yet.

pub mod mlp;

pub use mlp::{MlpWm, MlpWmConfig};
