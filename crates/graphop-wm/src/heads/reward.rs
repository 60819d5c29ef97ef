//! The decomposed reward, Eq. (reward):
//! `r̂_t = r^g(g_t) + Σ_i r^v(z_{t,i}) + Σ_{e∈E_act} r^a(z_{t,e}, a_{t,e})`.
//!
//! Single-task: the task embedding e_k has width 0. Output layers start at zero (TD-MPC2),
//! so an untrained model predicts r̂ = 0.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::PackedTopology;
use crate::nn::Mlp;
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// r^g, r^v, r^a of Eq. (reward).
#[derive(Clone, Debug)]
pub struct RewardHead {
    global: Mlp,
    node: Mlp,
    actuator: Mlp,
}

impl RewardHead {
    /// Registers `{name}.global` (2d → hidden → 1), `{name}.node` (d → small → 1),
    /// `{name}.actuator` (d + 1 → small → 1).
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let (d, std) = (cfg.latent_dim, cfg.init_std);
        Ok(Self {
            global: Mlp::new_zero_out(
                store,
                &format!("{name}.global"),
                2 * d,
                &[cfg.hidden_dim],
                1,
                std,
                rng,
            )?,
            node: Mlp::new_zero_out(
                store,
                &format!("{name}.node"),
                d,
                &[cfg.small_hidden_dim],
                1,
                std,
                rng,
            )?,
            actuator: Mlp::new_zero_out(
                store,
                &format!("{name}.actuator"),
                d + 1,
                &[cfg.small_hidden_dim],
                1,
                std,
                rng,
            )?,
        })
    }

    /// r̂ (G × 1) from the readout `g` (G × 2d), tokens `z` (G·N × d), actuator edges `z_e`
    /// (G·A × d) and their commands `a` (G·A × 1).
    pub fn forward(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        g: Var,
        z: Var,
        z_e: Var,
        a: Var,
    ) -> Result<Var> {
        let rg = self.global.forward(tape, g)?;
        let rv = self.node.forward(tape, z)?;
        let rv = tape.segment_sum(rv, topo.node_graph)?;
        let inp = tape.concat_cols(&[z_e, a])?;
        let ra = self.actuator.forward(tape, inp)?;
        let ra = tape.segment_sum(ra, topo.actuator_graph)?;
        let r = tape.add(rg, rv)?;
        Ok(tape.add(r, ra)?)
    }
}

impl Module for RewardHead {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.global.collect_params(out);
        self.node.collect_params(out);
        self.actuator.collect_params(out);
    }
}
