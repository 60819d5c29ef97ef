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

use crate::config::WmConfig;
use crate::error::Result;
use crate::readout::GlobalReadout;
use graphop_tensor::{Module, ParamId, ParamStore};
use rand::Rng;

/// The readout and every head of a graph world model, shared by GraphOp-WM and the `gnn`
/// baseline. Registered as `readout.*`, `edge_embedding.*`, `reward.*`, `value.*`,
/// `value_target.*`, `q{k}.*`, `policy.*`, `observation.*`, `decoder.*`.
#[derive(Clone, Debug)]
pub struct Heads {
    /// Eq. (global_readout).
    pub readout: GlobalReadout,
    /// z_e, shared by reward and Q.
    pub edge_embedding: ActuatorEdgeEmbedding,
    /// Eq. (reward).
    pub reward: RewardHead,
    /// V.
    pub value: ValueHead,
    /// The target V̄ (Polyak copy of V).
    pub value_target: ValueHead,
    /// The Q ensemble.
    pub q: Vec<QHead>,
    /// Eq. (edge_policy).
    pub policy: EdgePolicy,
    /// The observation anchor.
    pub observation: ObservationHead,
    /// Decoders to the gymnasium observation layout.
    pub decoder: ObservationDecoder,
}

impl Heads {
    /// Registers every head; V̄ starts as a copy of V.
    pub fn new<R: Rng + ?Sized>(p: &mut ParamStore, cfg: &WmConfig, rng: &mut R) -> Result<Self> {
        let readout = GlobalReadout::new(p, "readout", cfg, rng)?;
        let edge_embedding = ActuatorEdgeEmbedding::new(
            p,
            "edge_embedding",
            cfg.latent_dim,
            cfg.dims.edge_static,
            cfg.init_std,
            rng,
        )?;
        let reward = RewardHead::new(p, "reward", cfg, rng)?;
        let value = ValueHead::new(p, "value", cfg, rng)?;
        let value_target = ValueHead::new(p, "value_target", cfg, rng)?;
        let q = (0..cfg.q_ensemble)
            .map(|k| QHead::new(p, &format!("q{k}"), cfg, rng))
            .collect::<Result<Vec<_>>>()?;
        let policy = EdgePolicy::new(p, "policy", cfg, rng)?;
        let observation = ObservationHead::new(p, "observation", cfg, rng)?;
        let decoder = ObservationDecoder::new(p, "decoder", cfg, rng)?;
        p.copy_values(&value_target.params(), &value.params())?;
        Ok(Self {
            readout,
            edge_embedding,
            reward,
            value,
            value_target,
            q,
            policy,
            observation,
            decoder,
        })
    }
}

impl Module for Heads {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.readout.collect_params(out);
        self.edge_embedding.collect_params(out);
        self.reward.collect_params(out);
        self.value.collect_params(out);
        self.value_target.collect_params(out);
        for q in &self.q {
            q.collect_params(out);
        }
        self.policy.collect_params(out);
        self.observation.collect_params(out);
        self.decoder.collect_params(out);
    }
}
