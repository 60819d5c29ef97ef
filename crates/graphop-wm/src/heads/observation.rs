//! The observation anchor and the decoders to the gymnasium observation layout (Sec. 4.7).
//!
//! [`ObservationHead`] maps each body token to that body's dynamic features x^v (position,
//! orientation, velocities, contact). [`ObservationDecoder`] maps the latent to the
//! gymnasium vector of the planar robots, `[root qpos without x, q of each joint edge,
//! root qvel, q̇ of each joint edge]`: `(q, q̇)` of joint edge `(i, j)` from `[z_i, z_j]`, the
//! root coordinates from the root token. A weld (no degree of freedom) has no columns.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::PackedTopology;
use crate::nn::Mlp;
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// Per node MLP `d → small → node_dynamic`.
#[derive(Clone, Debug)]
pub struct ObservationHead {
    mlp: Mlp,
}

impl ObservationHead {
    /// Registers `{name}.*`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        Ok(Self {
            mlp: Mlp::new(
                store,
                name,
                cfg.latent_dim,
                &[cfg.small_hidden_dim],
                cfg.dims.node_dynamic,
                cfg.init_std,
                rng,
            )?,
        })
    }

    /// Predicted x^v (G·N × node_dynamic).
    pub fn forward(&self, tape: &mut Tape<'_>, z: Var) -> Result<Var> {
        self.mlp.forward(tape, z)
    }
}

impl Module for ObservationHead {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.mlp.collect_params(out);
    }
}

/// Joint decoder `[z_i, z_j] → (q, q̇)` and root decoder `z_root → (root qpos, root qvel)`.
#[derive(Clone, Debug)]
pub struct ObservationDecoder {
    joint: Mlp,
    root: Mlp,
    root_qpos: usize,
    root_qvel: usize,
}

impl ObservationDecoder {
    /// Registers `{name}.joint` (2d → small → 2) and `{name}.root` (d → small → root dims).
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let (d, h, std) = (cfg.latent_dim, cfg.small_hidden_dim, cfg.init_std);
        let (rp, rv) = (cfg.dims.root_qpos, cfg.dims.root_qvel);
        Ok(Self {
            joint: Mlp::new(store, &format!("{name}.joint"), 2 * d, &[h], 2, std, rng)?,
            root: Mlp::new(store, &format!("{name}.root"), d, &[h], rp + rv, std, rng)?,
            root_qpos: rp,
            root_qvel: rv,
        })
    }

    /// The joint columns `(q, q̇)` of every joint edge (G·E × 2), in standardized observation
    /// units.
    pub fn joints(&self, tape: &mut Tape<'_>, topo: &PackedTopology, z: Var) -> Result<Var> {
        let inp =
            tape.gather_concat_cols(&[(z, Some(topo.edge_parent)), (z, Some(topo.edge_child))])?;
        self.joint.forward(tape, inp)
    }

    /// The gymnasium observation (G × (root_qpos + root_qvel + 2E), E the edges with a
    /// degree of freedom).
    pub fn forward(&self, tape: &mut Tape<'_>, topo: &PackedTopology, z: Var) -> Result<Var> {
        let mut j = self.joints(tape, topo, z)?;
        if let Some((rows, _)) = topo.dof {
            j = tape.gather_rows(j, rows)?;
        }
        let q = tape.slice_cols(j, 0, 1)?;
        let q = tape.reshape(q, topo.graphs, topo.dof_joints)?;
        let qd = tape.slice_cols(j, 1, 1)?;
        let qd = tape.reshape(qd, topo.graphs, topo.dof_joints)?;
        let zr = tape.gather_rows(z, topo.root)?;
        let r = self.root.forward(tape, zr)?;
        let mut parts = Vec::with_capacity(4);
        if self.root_qpos > 0 {
            parts.push(tape.slice_cols(r, 0, self.root_qpos)?);
        }
        parts.push(q);
        if self.root_qvel > 0 {
            parts.push(tape.slice_cols(r, self.root_qpos, self.root_qvel)?);
        }
        parts.push(qd);
        Ok(tape.concat_cols(&parts)?)
    }
}

impl Module for ObservationDecoder {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.joint.collect_params(out);
        self.root.collect_params(out);
    }
}
