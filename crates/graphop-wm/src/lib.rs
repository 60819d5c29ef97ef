//! GraphOp-WM: the graph-operator world model of the paper (Sec. 4), one module per
//! component, named as the paper names them.
//!
//! Data flow of one transition (Algorithm 1):
//! [`encoder`] `Z = E_φ(x)` → [`basis`] `B = b_θ(Z, Agg x^e, type)` → [`basis_norm`] `B̄` →
//! [`morphology_encoder`] `(d, w, Ũ, s) = G_ψ(𝒢)` → [`qr`] `U = qr(Ũ)` → [`gates`] →
//! [`operator`] `A = I + Diag(d) + E Diag(w) Eᵀ + U Diag(s) Uᵀ`, `Ẑ' = Z + A B̄`;
//! [`readout`] `g = [z_root; h_g]` feeds the [`heads`].
//!
//! Information separation is a property of types ([`graph_input`]): the encoder and the
//! basis take a [`graph_input::DynamicInput`], which has no field for static attributes;
//! only the morphology encoder takes a [`graph_input::StaticInput`].

pub mod baselines;
pub mod basis;
pub mod basis_norm;
pub mod config;
pub mod encoder;
pub mod error;
pub mod gates;
pub mod graph_input;
pub mod heads;
pub mod loss;
pub mod model;
pub mod morphology_encoder;
pub mod nn;
pub mod operator;
pub mod perf;
pub mod qr;
pub mod readout;
pub mod trainer;
pub mod world_model;

pub use config::{Ablation, FeatureDims, LossWeights, WmConfig};
pub use error::{Result, WmError};
pub use model::GraphOpWm;
pub use world_model::{
    Latent, MorphologyBatch, MorphologyContext, ObservationBatch, PolicyOutput, WorldModel,
};

#[cfg(test)]
pub(crate) mod testutil;
