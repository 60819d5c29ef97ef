//! The edge-wise policy prior, Eq. (edge_policy):
//! `(μ_{t,e}, σ_{t,e}) = π_ρ(z_{t,i}, z_{t,j}, p^e_{ij}, g_t, e_k)` for each actuated edge.
//!
//! TD-MPC2's squashing: `log σ = lo + ½(hi − lo)(tanh(raw) + 1)`, an action is
//! `tanh(μ + ε σ)`. The number of outputs equals the number of actuators.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::PackedTopology;
use crate::nn::Mlp;
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// Pre-tanh Gaussian parameters per actuator.
#[derive(Clone, Copy, Debug)]
pub struct PolicyParams {
    /// μ (G·A × 1), before tanh.
    pub mean: Var,
    /// log σ (G·A × 1), inside `[log_std_min, log_std_max]`.
    pub log_std: Var,
}

/// π_ρ: MLP `[z_i, z_j, p_e, g] → hidden → 2` per actuator.
#[derive(Clone, Debug)]
pub struct EdgePolicy {
    mlp: Mlp,
    log_std_min: f32,
    log_std_max: f32,
}

impl EdgePolicy {
    /// Registers `{name}.*`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let d = cfg.latent_dim;
        Ok(Self {
            mlp: Mlp::new(
                store,
                name,
                4 * d + cfg.dims.edge_static,
                &[cfg.hidden_dim],
                2,
                cfg.init_std,
                rng,
            )?,
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
        })
    }

    /// (μ, log σ) per actuator from tokens `z`, actuated edges' attributes `p_act`
    /// (G·A × edge_static) and the readout `g` (G × 2d).
    pub fn forward(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        z: Var,
        p_act: Var,
        g: Var,
    ) -> Result<PolicyParams> {
        let inp = tape.gather_concat_cols(&[
            (z, Some(topo.actuator_parent)),
            (z, Some(topo.actuator_child)),
            (p_act, None),
            (g, Some(topo.actuator_graph)),
        ])?;
        let out = self.mlp.forward(tape, inp)?;
        let mean = tape.slice_cols(out, 0, 1)?;
        let raw = tape.slice_cols(out, 1, 1)?;
        let t = tape.tanh(raw)?;
        let half = 0.5 * (self.log_std_max - self.log_std_min);
        let t = tape.add_scalar(t, 1.0)?;
        let t = tape.scale(t, half)?;
        let log_std = tape.add_scalar(t, self.log_std_min)?;
        Ok(PolicyParams { mean, log_std })
    }

    /// A reparameterized sample: returns `(a = tanh(u), u = μ + ε σ)` for standard-normal
    /// noise `eps` (G·A × 1, a constant).
    pub fn sample(tape: &mut Tape<'_>, p: &PolicyParams, eps: Var) -> Result<(Var, Var)> {
        let sigma = tape.exp(p.log_std)?;
        let noise = tape.mul(eps, sigma)?;
        let u = tape.add(p.mean, noise)?;
        Ok((tape.tanh(u)?, u))
    }

    /// Pre-tanh Gaussian log-density per actuator: `−½ε² − log σ − ½ log 2π` (G·A × 1).
    pub fn gaussian_log_density(tape: &mut Tape<'_>, p: &PolicyParams, eps: Var) -> Result<Var> {
        let e2 = tape.square(eps)?;
        let e2 = tape.scale(e2, -0.5)?;
        let lp = tape.sub(e2, p.log_std)?;
        Ok(tape.add_scalar(lp, -0.5 * (2.0 * std::f32::consts::PI).ln())?)
    }
}

impl Module for EdgePolicy {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.mlp.collect_params(out);
    }
}
