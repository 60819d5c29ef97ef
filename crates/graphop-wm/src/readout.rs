//! The global readout, Eq. (global_readout):
//! `α_{t,i} = softmax_i(q_gᵀ W_k z_{t,i} / √d)`, `h^g_t = Σ_i α_{t,i} W_v z_{t,i}`,
//! `g_t = [z_{t,root}; h^g_t] ∈ ℝ^{2d}`.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::PackedTopology;
use crate::nn::{Linear, ParamMode};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Tensor, Var};
use rand::Rng;

/// The readout's output for a packed batch.
#[derive(Clone, Copy, Debug)]
pub struct Readout {
    /// g_t = [z_root; h_g] (G × 2d).
    pub g: Var,
    /// h^g_t (G × d), the input of the low-rank gate g_s.
    pub h_g: Var,
}

/// One learned query with key and value maps.
#[derive(Clone, Debug)]
pub struct GlobalReadout {
    query: ParamId,
    key: Linear,
    value: Linear,
    scale: f32,
}

impl GlobalReadout {
    /// Registers `{name}.query` (1 × d), `{name}.key`, `{name}.value` (d × d).
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let d = cfg.latent_dim;
        Ok(Self {
            query: store.add(
                format!("{name}.query"),
                Tensor::trunc_normal(1, d, cfg.init_std, rng),
            )?,
            key: Linear::new(store, &format!("{name}.key"), d, d, cfg.init_std, rng)?,
            value: Linear::new(store, &format!("{name}.value"), d, d, cfg.init_std, rng)?,
            scale: 1.0 / (d as f32).sqrt(),
        })
    }

    /// Eq. (global_readout) over each graph's nodes of `z` (G·N × d).
    pub fn forward(&self, tape: &mut Tape<'_>, topo: &PackedTopology, z: Var) -> Result<Readout> {
        self.forward_mode(tape, topo, z, ParamMode::Train)
    }

    /// Eq. (global_readout) reading the parameters in `mode`.
    pub fn forward_mode(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        z: Var,
        mode: ParamMode,
    ) -> Result<Readout> {
        let k = self.key.forward_mode(tape, z, mode)?;
        let q = match mode {
            ParamMode::Train => tape.param(self.query),
            ParamMode::Detached => tape.param_detached(self.query),
        };
        let score = tape.matmul_nt(k, q)?;
        let score = tape.scale(score, self.scale)?;
        let alpha = tape.segment_softmax(score, topo.node_graph)?;
        let v = self.value.forward_mode(tape, z, mode)?;
        let weighted = tape.mul(v, alpha)?;
        let h_g = tape.segment_sum(weighted, topo.node_graph)?;
        let g = tape.gather_concat_cols(&[(z, Some(topo.root)), (h_g, None)])?;
        Ok(Readout { g, h_g })
    }
}

impl Module for GlobalReadout {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        out.push(self.query);
        self.key.collect_params(out);
        self.value.collect_params(out);
    }
}
