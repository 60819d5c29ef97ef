//! GraphOp-WM: the graph-operator world model of the paper (Sec. 4), one module per
//! component, named as the paper names them, with its baselines and trainer.
//!
//! Data flow of one transition (Algorithm 1):
//! [`encoder`] `Z = E_φ(x)` → [`basis`] `B = b_θ(Z, Agg x^e, type)` → [`basis_norm`] `B̄` →
//! [`morphology_encoder`] `(d, w, Ũ, s) = G_ψ(𝒢)` → [`qr`] `U = qr(Ũ)` → [`gates`] →
//! [`operator`] `A = I + Diag(d) + E Diag(w) Eᵀ + U Diag(s) Uᵀ`, `Ẑ' = Z + A B̄`;
//! [`readout`] `g = [z_root; h_g]` feeds the [`heads`]; [`loss`] is Eq. (total_loss);
//! [`trainer`] trains any [`trainer::Trainable`] over a `graphop_morph::SegmentSource`;
//! [`WorldModel`] is the interface of the benchmark and the planner.
//!
//! Information separation is a property of types ([`graph_input`]): the encoder takes a
//! [`graph_input::DynamicInput`], the basis and the gates [`graph_input::DynamicEdges`] —
//! neither has a field for static attributes; only the morphology encoder (and the heads'
//! `p_e`) take a [`graph_input::StaticInput`]. The `leak_static_into_basis` ablation is the
//! one explicit exception ([`basis::LocalBasis::forward_leaky`]).
//!
//! At the crate root: the model [`GraphOpWm`] and its [`WmConfig`] ([`Ablation`],
//! [`FeatureDims`], [`LossWeights`]); the [`WorldModel`] interface with its batches
//! ([`MorphologyBatch`], [`ObservationBatch`], [`Latent`], [`MorphologyContext`]); the dense
//! blocks [`Linear`] and [`Mlp`]; the train-only feature statistics [`Normalization`]; the
//! error [`WmError`]. The paper's components stay modules (table below), as do
//! [`baselines`] (the flat MLP and the message-passing GNN), [`trainer`], [`graph_input`]
//! (the information-separated inputs), [`flops`] and [`perf`] (the timed reference step).
//!
//! | paper | module | test |
//! |---|---|---|
//! | z = E_φ(x^v, x^e, type), SimNorm | [`encoder`] | `basis::tests` (separation) |
//! | Eq. (local_basis) | [`basis`] | `basis_is_bit_identical_when_static_attributes_change_while_the_operator_changes`, `leak_ablation_really_reaches_the_basis` |
//! | Eq. (basis_norm) | [`basis_norm`] | `normalized_basis_has_rms_one_per_graph` |
//! | (d, w, Ũ, s) = G_ψ(𝒢) | [`morphology_encoder`] | operator changes with p (above) |
//! | U = qr(Ũ), r_m = min(r, N) | [`qr`] | `modes_are_orthonormal_per_graph`, `rank_above_node_count_uses_the_effective_rank` |
//! | gates g_d, g_e, g_s | [`gates`] | gradient test |
//! | Eq. (structured_operator) | [`operator`] | `zero_coefficients_give_the_identity`, `graph_term_is_zero_outside_the_kinematic_tree`, `factored_application_equals_the_dense_operator`, `low_rank_term_is_symmetric_with_rank_r` |
//! | Eq. (graph_transition) | [`operator::graph_transition`] | `world_model::tests` |
//! | Eq. (global_readout) | [`readout`] | gradient test |
//! | Eq. (reward), V, V̄, Q, Eq. (edge_policy), observation head, decoders | [`heads`] | `planner_sized_batches_run_on_every_head`, `untrained_heads_predict_zero_…` |
//! | Eq. (pair_loss) | [`loss::paired_deltas`] | `pair_loss_uses_one_basis_for_both_operators` |
//! | Eq. (total_loss), L_dyn, L_V, L_op | [`loss::total_loss`] | `one_backward_of_the_total_loss_reaches_every_parameter`, `adam_steps_on_a_fixed_batch_lower_the_loss` |

#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod baselines;
pub mod basis;
pub mod basis_norm;
mod config;
mod data_parallel;
pub mod encoder;
mod error;
pub mod flops;
pub mod gates;
pub mod graph_input;
pub mod heads;
pub mod loss;
mod model;
pub mod morphology_encoder;
mod nn;
mod normalization;
pub mod operator;
pub mod perf;
pub mod qr;
pub mod readout;
pub mod trainer;
mod world_model;

pub use config::{Ablation, FeatureDims, LossWeights, RolloutEdgeFeatures, WmConfig};
pub use error::{Result, WmError};
pub use model::{GraphOpWm, OperatorFactors, Transition};
pub use nn::{Linear, Mlp, ParamMode};
pub use normalization::Normalization;
pub use world_model::{
    Latent, MorphologyBatch, MorphologyContext, ObservationBatch, PolicyOutput, WorldModel,
};

#[cfg(test)]
pub(crate) mod testutil;
