//! One member of the action-value ensemble (Sec. 4.6):
//! `Q_ω(𝒵_t, A_t, k) = Q_ω(Readout_Q(Z_t, 𝒢_m, A_t), e_k)`.
//!
//! Actions are embedded on actuator edges, `u_e = Linear[z_e, a_e]`, and the
//! action-conditioned readout is `[g_t; mean_e u_e]`, followed by an MLP.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::PackedTopology;
use crate::nn::{Linear, Mlp, ParamMode};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// A Q member: its own action embedding and MLP `3d → hidden → 1`.
#[derive(Clone, Debug)]
pub struct QHead {
    act: Linear,
    mlp: Mlp,
}

impl QHead {
    /// Registers `{name}.action` (d + 1 → d) and `{name}.mlp`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let d = cfg.latent_dim;
        Ok(Self {
            act: Linear::new(
                store,
                &format!("{name}.action"),
                d + 1,
                d,
                cfg.init_std,
                rng,
            )?,
            mlp: Mlp::new_zero_out(
                store,
                &format!("{name}.mlp"),
                3 * d,
                &[cfg.hidden_dim],
                1,
                cfg.init_std,
                rng,
            )?,
        })
    }

    /// Q (G × 1) from the readout `g` (G × 2d), actuator edges `z_e` (G·A × d) and commands
    /// `a` (G·A × 1).
    pub fn forward(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        g: Var,
        z_e: Var,
        a: Var,
        mode: ParamMode,
    ) -> Result<Var> {
        let inp = tape.concat_cols(&[z_e, a])?;
        let u = self.act.forward_mode(tape, inp, mode)?;
        let pooled = tape.segment_mean(u, topo.actuator_graph)?;
        let x = tape.concat_cols(&[g, pooled])?;
        self.mlp.forward_mode(tape, x, mode)
    }
}

impl Module for QHead {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.act.collect_params(out);
        self.mlp.collect_params(out);
    }
}
