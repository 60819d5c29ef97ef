//! The actuator-edge representation `z_{t,e} = Linear[z_i, z_j, p_e]` of Eq. (reward),
//! shared by the reward and Q heads.

use crate::error::Result;
use crate::graph_input::PackedTopology;
use crate::nn::{Linear, ParamMode};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// `z_e` for each actuator `e = (i, j)` from its incident body tokens and static joint
/// attributes.
#[derive(Clone, Debug)]
pub struct ActuatorEdgeEmbedding {
    lin: Linear,
}

impl ActuatorEdgeEmbedding {
    /// Registers `{name}.weight`, `{name}.bias`: `2d + edge_static → d`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        d: usize,
        edge_static: usize,
        std: f32,
        rng: &mut R,
    ) -> Result<Self> {
        Ok(Self {
            lin: Linear::new(store, name, 2 * d + edge_static, d, std, rng)?,
        })
    }

    /// `z_e` (G·A × d) from tokens `z` (G·N × d) and the actuated edges' static attributes
    /// `p_act` (G·A × edge_static).
    pub fn forward(
        &self,
        tape: &mut Tape<'_>,
        topo: &PackedTopology,
        z: Var,
        p_act: Var,
        mode: ParamMode,
    ) -> Result<Var> {
        let inp = tape.gather_concat_cols(&[
            (z, Some(topo.actuator_parent)),
            (z, Some(topo.actuator_child)),
            (p_act, None),
        ])?;
        self.lin.forward_mode(tape, inp, mode)
    }
}

impl Module for ActuatorEdgeEmbedding {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.lin.collect_params(out);
    }
}
