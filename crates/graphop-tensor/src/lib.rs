//! Dense f32 tensors and reverse-mode autodiff on faer for small packed-graph workloads.
//!
//! - [`Tensor`]: a dense row-major `rows × cols` f32 matrix (a row is one packed item: a
//!   body, an edge, a graph or a sample) with seeded initializers.
//! - [`ParamStore`]: every trainable tensor under a dotted path (`basis.layer0.weight`);
//!   modules keep [`ParamId`]s and list them through [`Module`]. [`Gradients`] holds one
//!   gradient per parameter (global-norm clipping included).
//! - [`Tape`] over a [`Workspace`]: ops record themselves in a flat arena whose index order
//!   is a topological order; [`Tape::backward`] accumulates parameter gradients; dropping the
//!   tape recycles every buffer into the workspace pool, so a warmed-up step allocates
//!   nothing. [`Tape::no_grad`] records nothing for backward (planning rollouts).
//! - Ops (methods of [`Tape`]): matmul with transposes, Linear, the fused Linear → LayerNorm → Mish
//!   block, broadcasting arithmetic, unary functions, layer norm, softmax / log-softmax,
//!   SimNorm, reductions, segment sum / mean / softmax, gather / scatter-add of rows,
//!   concat / slice, per-graph batched matmul, block-diagonal embedding, per-graph thin QR,
//!   where / mask, stop-gradient, MSE, Huber, two-hot cross-entropy and decoding.
//! - [`Mlp`] (TD-MPC2 convention), [`Adam`] / AdamW with resumable state, safetensors
//!   checkpoints ([`io`]), finite-difference gradient checks ([`gradcheck`]), the
//!   `GRAPHOP_THREADS` knob ([`threads`]).
//!
//! Matrix products run through `faer::linalg::matmul::matmul` on row-major views with the
//! workspace's parallelism (`Par::Seq` by default: parallelism belongs above the kernels).
//!
//! ```
//! use graphop_tensor::{Adam, AdamConfig, Gradients, Mlp, MlpConfig, Module, ParamStore, Tape, Tensor, Workspace};
//! use rand::SeedableRng;
//!
//! # fn main() -> graphop_tensor::Result<()> {
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let mut store = ParamStore::new();
//! // 71 → 128 → 64: one Linear → LayerNorm → Mish hidden layer and a plain Linear output.
//! let basis = Mlp::new(&mut store, "basis", &MlpConfig::new(&[71, 128, 64]), &mut rng)?;
//! assert_eq!(store.name(basis.params()[0]), "basis.layer0.weight");
//! let mut opt = Adam::new(AdamConfig::adam(3e-4), &store, basis.params())?;
//! let mut grads = Gradients::new(&store);
//! let mut ws = Workspace::new();
//!
//! let x = Tensor::uniform(32, 71, -1.0, 1.0, &mut rng);
//! let target = Tensor::zeros(32, 64);
//! // One training step.
//! grads.zero();
//! {
//!     let mut t = Tape::new(&store, &mut ws);
//!     let xv = t.constant(&x);
//!     let y = basis.forward(&mut t, xv)?;
//!     let tv = t.constant(&target);
//!     let loss = t.mse(y, tv)?;
//!     t.backward(loss, &mut grads)?;
//! } // the tape gives its buffers back to `ws` here
//! grads.clip_global_norm(&basis.params(), 20.0);
//! opt.step(&mut store, &grads)?;
//!
//! // Inference: nothing is recorded for backward.
//! let mut t = Tape::no_grad(&store, &mut ws);
//! let xv = t.constant(&x);
//! let y = basis.forward(&mut t, xv)?;
//! assert_eq!(y.shape(), (32, 64));
//! # Ok(())
//! # }
//! ```

// Numeric kernels walk several parallel arrays with one counter; index loops read better.
#![allow(clippy::needless_range_loop)]
#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod error;
pub mod gradcheck;
pub mod io;
mod kernels;
mod mlp;
mod ops;
mod optim;
mod param;
pub mod perf;
pub mod profile;
mod tape;
mod tensor;
#[cfg(test)]
mod testutil;
pub mod threads;

pub use error::{Result, Shape, TensorError};
/// faer's parallelism setting, as taken by [`Workspace::set_parallelism`].
pub use faer::Par;
pub use mlp::{Init, Linear, Mlp, MlpConfig, NormedLinear};
pub use ops::{BinaryKind, TwoHot, UnaryKind};
pub use optim::{Adam, AdamConfig};
pub use param::{Gradients, Module, ParamId, ParamStore};
pub use tape::{Idx, Tape, Var, Workspace};
pub use tensor::Tensor;
