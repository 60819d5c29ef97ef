//! Dense f32 tensors and reverse-mode autodiff on faer for small packed-graph workloads.
//!
//! TODO: crate docs with a usage example.

// Numeric kernels walk several parallel arrays with one counter; index loops read better.
#![allow(clippy::needless_range_loop)]

pub mod error;
pub mod gradcheck;
pub mod io;
pub mod kernels;
pub mod mlp;
pub mod ops;
pub mod optim;
pub mod param;
pub mod tape;
pub mod tensor;
#[cfg(test)]
mod testutil;
pub mod threads;

pub use error::{Result, Shape, TensorError};
pub use mlp::{Init, Linear, Mlp, MlpConfig, NormedLinear};
pub use ops::{BinaryKind, TwoHot, UnaryKind};
pub use optim::{Adam, AdamConfig};
pub use param::{Gradients, Module, ParamId, ParamStore};
pub use tape::{Idx, Tape, Var, Workspace};
pub use tensor::Tensor;
