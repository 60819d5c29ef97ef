//! The reward, value, action-value, policy and observation heads (Sec. 4.6 and 4.7).
//!
//! Every head has weight dimensions independent of the numbers of bodies and actuators: they
//! read the readout `g_t` (Eq. global_readout), per-node tokens, or per-actuator edge
//! representations `z_e` ([`ActuatorEdgeEmbedding`]).

pub mod edge_embedding;
pub mod observation;
pub mod policy;
pub mod q;
pub mod reward;
pub mod value;

pub use edge_embedding::ActuatorEdgeEmbedding;
pub use observation::{ObservationDecoder, ObservationHead};
pub use policy::{EdgePolicy, PolicyParams};
pub use q::QHead;
pub use reward::RewardHead;
pub use value::ValueHead;
