//! The morphology encoder `(d_m, w_m, Ũ_m, s_m) = G_ψ(𝒢_m)` (Sec. 4.4).
//!
//! It reads only a [`StaticInput`]. Node and edge attributes are embedded by shared MLPs,
//! then `message_rounds` rounds of message passing update the nodes:
//! `m_e = h_e + ½(h_i + h_j)` on each joint edge `e = (i, j)`, and
//! `h_i ← h_i + MLP_k([h_i, mean of m_e over the edges incident to i])`.
//! Heads: `d_i = Linear(h_i)`, `w_e = Linear(m_e)` (final messages), `Ũ_i = Linear(h_i)` (r
//! modes), `s = Linear(mean of h over the graph's nodes)`. No parameter depends on N_m.

use crate::config::WmConfig;
use crate::error::Result;
use crate::graph_input::StaticInput;
use crate::nn::{Linear, Mlp};
use graphop_tensor::{Module, ParamId, ParamStore, Tape, Var};
use rand::Rng;

/// Raw output of G_ψ for a packed batch.
#[derive(Clone, Copy, Debug)]
pub struct MorphologyCoefficients {
    /// Node coefficients d_m (G·N × 1).
    pub d: Var,
    /// Joint-edge coefficients w_m (G·E × 1).
    pub w: Var,
    /// Unorthogonalized modes Ũ_m (G·N × r).
    pub u_tilde: Var,
    /// Mode scales s_m (G × r).
    pub s: Var,
}

/// G_ψ.
#[derive(Clone, Debug)]
pub struct MorphologyEncoder {
    node: Mlp,
    edge: Mlp,
    rounds: Vec<Mlp>,
    head_d: Linear,
    head_w: Linear,
    head_u: Linear,
    head_s: Linear,
}

impl MorphologyEncoder {
    /// Registers `{name}.*` with width `morph_dim`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        cfg: &WmConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let (m, std) = (cfg.morph_dim, cfg.init_std);
        let node = Mlp::new(
            store,
            &format!("{name}.node"),
            cfg.dims.node_static,
            &[m],
            m,
            std,
            rng,
        )?;
        let edge = Mlp::new(
            store,
            &format!("{name}.edge"),
            cfg.dims.edge_static,
            &[m],
            m,
            std,
            rng,
        )?;
        let rounds = (0..cfg.message_rounds)
            .map(|k| {
                Mlp::new(
                    store,
                    &format!("{name}.round{k}"),
                    2 * m,
                    &[cfg.hidden_dim],
                    m,
                    std,
                    rng,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            node,
            edge,
            rounds,
            head_d: Linear::new(store, &format!("{name}.head_d"), m, 1, std, rng)?,
            head_w: Linear::new(store, &format!("{name}.head_w"), m, 1, std, rng)?,
            head_u: Linear::new(store, &format!("{name}.head_u"), m, cfg.rank, std, rng)?,
            head_s: Linear::new(store, &format!("{name}.head_s"), m, cfg.rank, std, rng)?,
        })
    }

    fn messages(tape: &mut Tape<'_>, x: &StaticInput, h: Var, he: Var) -> Result<Var> {
        let topo = x.topology();
        let hp = tape.gather_rows(h, topo.edge_parent)?;
        let hc = tape.gather_rows(h, topo.edge_child)?;
        let ends = tape.add(hp, hc)?;
        let ends = tape.scale(ends, 0.5)?;
        Ok(tape.add(he, ends)?)
    }

    /// `(d_m, w_m, Ũ_m, s_m)` for every graph of the batch.
    pub fn forward(&self, tape: &mut Tape<'_>, x: &StaticInput) -> Result<MorphologyCoefficients> {
        let topo = *x.topology();
        let mut h = self.node.forward(tape, x.node_attributes())?;
        let he = self.edge.forward(tape, x.edge_attributes())?;
        for round in &self.rounds {
            let msg = Self::messages(tape, x, h, he)?;
            let both = tape.concat_rows(&[msg, msg])?;
            let agg = tape.segment_mean(both, topo.incident)?;
            let inp = tape.concat_cols(&[h, agg])?;
            let dh = round.forward(tape, inp)?;
            h = tape.add(h, dh)?;
        }
        let msg = Self::messages(tape, x, h, he)?;
        let pooled = tape.segment_mean(h, topo.node_graph)?;
        Ok(MorphologyCoefficients {
            d: self.head_d.forward(tape, h)?,
            w: self.head_w.forward(tape, msg)?,
            u_tilde: self.head_u.forward(tape, h)?,
            s: self.head_s.forward(tape, pooled)?,
        })
    }
}

impl Module for MorphologyEncoder {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.node.collect_params(out);
        self.edge.collect_params(out);
        for r in &self.rounds {
            r.collect_params(out);
        }
        for l in [&self.head_d, &self.head_w, &self.head_u, &self.head_s] {
            l.collect_params(out);
        }
    }
}
