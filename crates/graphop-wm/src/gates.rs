//! State gates of the static coefficients (Sec. 4.4):
//! `d_{m,t,i} = d_{m,i} tanh(g_d(z_{t,i}))`,
//! `w_{m,t,ij} = w_{m,ij} tanh(g_e(z_{t,i}, z_{t,j}, x^e_{t,ij}))`,
//! `s_{m,t} = s_m ⊙ tanh(g_s(h^g_t))`.
//!
//! The gates read only dynamic state; they contain no morphology identifier.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::DynamicEdges;
use crate::nn::Mlp;
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// The coefficients `(d, w, s)` of Eq. (structured_operator): static `(d_m, w_m, s_m)` before
/// the gates, state-modulated `(d_{m,t}, w_{m,t}, s_{m,t})` after.
#[derive(Clone, Copy, Debug)]
pub struct GatedCoefficients {
    /// Node coefficients (G·N × 1).
    pub d: Var,
    /// Joint-edge coefficients (G·E × 1).
    pub w: Var,
    /// Mode scales (G × r).
    pub s: Var,
}

/// g_d, g_e, g_s.
#[derive(Clone, Debug)]
pub struct StateGates {
    g_d: Mlp,
    g_e: Mlp,
    g_s: Mlp,
}

impl StateGates {
    /// Registers `{name}.g_d`, `{name}.g_e`, `{name}.g_s`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let (d, h, std) = (cfg.latent_dim, cfg.small_hidden_dim, cfg.init_std);
        Ok(Self {
            g_d: Mlp::new(store, &format!("{name}.g_d"), d, &[h], 1, std, rng)?,
            g_e: Mlp::new(
                store,
                &format!("{name}.g_e"),
                2 * d + cfg.dims.edge_dynamic,
                &[h],
                1,
                std,
                rng,
            )?,
            g_s: Mlp::new(store, &format!("{name}.g_s"), d, &[h], cfg.rank, std, rng)?,
        })
    }

    /// Gates the static coefficients `c` with the tokens `z` (G·N × d), the edge features of
    /// `x` and the readout `h_g` (G × d).
    pub fn forward(
        &self,
        tape: &mut Tape<'_>,
        z: Var,
        x: &DynamicEdges,
        h_g: Var,
        c: &GatedCoefficients,
    ) -> Result<GatedCoefficients> {
        let topo = *x.topology();
        let gd = self.g_d.forward(tape, z)?;
        let gd = tape.tanh(gd)?;
        let e_in = tape.gather_concat_cols(&[
            (z, Some(topo.edge_parent)),
            (z, Some(topo.edge_child)),
            (x.edge_features(), None),
        ])?;
        let ge = self.g_e.forward(tape, e_in)?;
        let ge = tape.tanh(ge)?;
        let gs = self.g_s.forward(tape, h_g)?;
        let gs = tape.tanh(gs)?;
        Ok(GatedCoefficients {
            d: tape.mul(c.d, gd)?,
            w: tape.mul(c.w, ge)?,
            s: tape.mul(c.s, gs)?,
        })
    }
}

impl Module for StateGates {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.g_d.collect_params(out);
        self.g_e.collect_params(out);
        self.g_s.collect_params(out);
    }
}
