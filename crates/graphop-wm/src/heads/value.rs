//! The value head `V_ξ(𝒵_t, k) = V_ξ(g_t, e_k)` (Sec. 4.6); the target V̄ is a second
//! instance updated by Polyak averaging.

use crate::config::WmConfig;
use crate::error::Result;
use crate::nn::{Mlp, ParamMode};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// V (or V̄): MLP `2d → hidden → 1` on the readout.
#[derive(Clone, Debug)]
pub struct ValueHead {
    mlp: Mlp,
}

impl ValueHead {
    /// Registers `{name}.*`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        Ok(Self {
            mlp: Mlp::new_zero_out(
                store,
                name,
                2 * cfg.latent_dim,
                &[cfg.hidden_dim],
                1,
                cfg.init_std,
                rng,
            )?,
        })
    }

    /// V(g) (G × 1).
    pub fn forward(&self, tape: &mut Tape<'_>, g: Var, mode: ParamMode) -> Result<Var> {
        self.mlp.forward_mode(tape, g, mode)
    }
}

impl Module for ValueHead {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.mlp.collect_params(out);
    }
}
