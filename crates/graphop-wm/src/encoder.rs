//! The body encoder `z_{t,i} = E_φ(x^v_{t,i}, x^e_{t,ij}, type_i)` (Sec. 4.2), SimNorm output
//! (unless the `encoder_no_simnorm` ablation is on).
//!
//! Per node: `[x^v_i, mean of incident joint-edge features [q, q̇, a], one-hot type]` →
//! MLP → d channels → SimNorm. It takes only a [`DynamicInput`]: masses, lengths, inertias
//! and morphology identifiers cannot reach it.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::DynamicInput;
use crate::nn::{Mlp, ParamMode};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// E_φ of Eq. (z = E_φ(x^v, x^e, type)).
#[derive(Clone, Debug)]
pub struct BodyEncoder {
    mlp: Mlp,
    group: usize,
    simnorm: bool,
}

impl BodyEncoder {
    /// Registers `{name}.*`: MLP `[node_dynamic + 3 + body_types] → hidden → latent_dim`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let din = cfg.dims.node_dynamic + cfg.dims.edge_dynamic + cfg.dims.body_types;
        Ok(Self {
            mlp: Mlp::new(
                store,
                name,
                din,
                &[cfg.hidden_dim],
                cfg.latent_dim,
                cfg.init_std,
                rng,
            )?,
            group: cfg.simnorm_group,
            simnorm: !cfg.ablation.encoder_no_simnorm,
        })
    }

    /// Body tokens Z (G·N × d), each node a product of simplices.
    pub fn forward(&self, tape: &mut Tape<'_>, x: &DynamicInput) -> Result<Var> {
        self.forward_mode(tape, x, ParamMode::Train)
    }

    /// Body tokens reading the parameters in `mode` (`Detached` encodes the no-gradient
    /// consistency targets without recording a backward path).
    pub fn forward_mode(
        &self,
        tape: &mut Tape<'_>,
        x: &DynamicInput,
        mode: ParamMode,
    ) -> Result<Var> {
        let topo = *x.topology();
        let ef = x.edge_features();
        let both = tape.concat_rows(&[ef, ef])?;
        let agg = tape.segment_mean(both, topo.incident)?;
        let inp = tape.concat_cols(&[x.node_features(), agg, topo.node_type])?;
        let h = self.mlp.forward_mode(tape, inp, mode)?;
        if self.simnorm {
            Ok(tape.simnorm(h, self.group)?)
        } else {
            Ok(h)
        }
    }
}

impl Module for BodyEncoder {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.mlp.collect_params(out);
    }
}
