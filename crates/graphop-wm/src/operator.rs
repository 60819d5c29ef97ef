//! The structured morphology operator, Eq. (structured_operator):
//! `A_{m,t} = I + Diag(d_{m,t}) + E_m Diag(w_{m,t}) E_mᵀ + U_m Diag(s_{m,t}) U_mᵀ`,
//! and the transition, Eq. (graph_transition): `Ẑ_{t+1} = Z_t + A_{m,t} B̄_t`.
//!
//! [`StructuredOperator::apply`] multiplies by A in factored form (O(N·d) per graph, never
//! forming the N × N matrix); [`StructuredOperator::dense`] forms the packed `N × N` blocks
//! for diagnostics, operator-swap analysis and tests. Both agree to rounding.

use crate::error::Result;
use crate::gates::GatedCoefficients;
use crate::graph_input::PackedTopology;
use graphop_tensor::{Tape, Tensor, Var};

/// The factors of A for a packed batch.
#[derive(Clone, Copy, Debug)]
pub struct StructuredOperator {
    /// d_{m,t} (G·N × 1).
    pub d: Var,
    /// w_{m,t} (G·E × 1).
    pub w: Var,
    /// Orthonormal modes U_m (G·N × r).
    pub u: Var,
    /// s_{m,t} (G × r).
    pub s: Var,
    /// Whether the local term `Diag(d)` is present (off only under `no_operator`).
    pub local_term: bool,
    /// Whether the graph term `E Diag(w) Eᵀ` is present (ablation `no_graph_term`).
    pub graph_term: bool,
    /// Whether the low-rank term `U Diag(s) Uᵀ` is present (ablation `no_low_rank`).
    pub low_rank_term: bool,
}

impl StructuredOperator {
    /// The operator of gated coefficients and orthonormal modes `u`, with every term.
    pub fn new(gated: GatedCoefficients, u: Var) -> Self {
        Self {
            d: gated.d,
            w: gated.w,
            u,
            s: gated.s,
            local_term: true,
            graph_term: true,
            low_rank_term: true,
        }
    }

    /// This operator with the ablated terms dropped.
    pub fn with_terms(self, local: bool, graph: bool, low_rank: bool) -> Self {
        Self {
            local_term: local,
            graph_term: graph,
            low_rank_term: low_rank,
            ..self
        }
    }

    /// Whether A is the identity (every term dropped).
    pub fn is_identity(&self) -> bool {
        !(self.local_term || self.graph_term || self.low_rank_term)
    }

    /// `A · B̄` per graph (G·N × d): the dense `N × N` blocks of [`Self::dense`] times B̄ in
    /// one batched product. At N ≤ 9 this reads B̄ once, where the factored form
    /// (`(I + Diag(d)) B̄ + E (w ⊙ Eᵀ B̄) + U (s ⊙ Uᵀ B̄)`) makes a dozen passes over
    /// G·N × d intermediates.
    pub fn apply(&self, tape: &mut Tape<'_>, topo: &PackedTopology, b_bar: Var) -> Result<Var> {
        if self.is_identity() {
            return Ok(b_bar);
        }
        let a = self.dense(tape, topo)?;
        Ok(tape.batched_matmul(a, false, b_bar, false, topo.graphs)?)
    }

    /// Eq. (structured_operator) as packed dense blocks (G·N × N; block g is A of graph g):
    /// `I + Diag(d)` block-diagonally, `E Diag(w) Eᵀ` scattered from each edge's `±w_e`
    /// onto its four entries (`topo.operator_slots`), `U Diag(s) Uᵀ` per graph.
    pub fn dense(&self, tape: &mut Tape<'_>, topo: &PackedTopology) -> Result<Var> {
        let (g, n) = (topo.graphs, topo.nodes);
        let one_plus_d = if self.local_term {
            tape.add_scalar(self.d, 1.0)?
        } else {
            tape.full(g * n, 1, 1.0)
        };
        let mut a = tape.block_diag(one_plus_d, n)?;
        if self.graph_term && topo.joints > 0 {
            let neg_w = tape.neg(self.w)?;
            let entries = tape.concat_rows(&[self.w, self.w, neg_w, neg_w])?;
            let flat = tape.scatter_add_rows(entries, topo.operator_slots)?;
            let term = tape.reshape(flat, g * n, n)?;
            a = tape.add(a, term)?;
        }
        if self.low_rank_term {
            let s_nodes = tape.gather_rows(self.s, topo.node_graph)?;
            let us = tape.mul(self.u, s_nodes)?;
            let term = tape.batched_matmul(us, false, self.u, true, g)?;
            a = tape.add(a, term)?;
        }
        Ok(a)
    }
}

/// Eq. (graph_transition): `Ẑ_{t+1} = Z_t + A_{m,t} B̄_t`.
pub fn graph_transition(
    tape: &mut Tape<'_>,
    topo: &PackedTopology,
    z: Var,
    op: &StructuredOperator,
    b_bar: Var,
) -> Result<Var> {
    let ab = op.apply(tape, topo, b_bar)?;
    Ok(tape.add(z, ab)?)
}

/// Splits a packed `G·N × N` operator into its `G` blocks (for diagnostics).
pub fn blocks(a: &Tensor, n: usize) -> Vec<Tensor> {
    a.data()
        .chunks_exact(n * n)
        .map(|c| Tensor::from_slice(n, n, c).expect("an N x N block"))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WmConfig;
    use crate::gates::GatedCoefficients;
    use crate::graph_input::FamilyTopology;
    use crate::testutil::{HostBatch, uniform};
    use graphop_tensor::{ParamStore, Workspace};

    struct Case {
        a: Tensor,
        ab: Tensor,
        a_times_b: Vec<f32>,
        /// The orthonormalized U (G·N × r).
        u: Tensor,
    }

    /// Builds A from host coefficients on `graphs` Hopper graphs and applies it to a random B̄.
    fn build(
        d: &Tensor,
        w: &Tensor,
        u: &Tensor,
        s: &Tensor,
        graph_term: bool,
        low_rank: bool,
    ) -> Case {
        let cfg = WmConfig::tiny();
        let graphs = s.rows();
        let batch = HostBatch::hopper(&cfg, graphs, 1);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(&store, &mut ws);
        let (topo, _, _) = batch.register(&mut tape, &cfg);
        let gated = GatedCoefficients {
            d: tape.constant(d),
            w: tape.constant(w),
            s: tape.constant(s),
        };
        let uv = tape.constant(u);
        let uq = tape.thin_qr(uv, topo.nodes).unwrap();
        let op = StructuredOperator::new(gated, uq).with_terms(true, graph_term, low_rank);
        let b = tape.constant(&uniform(graphs * 4, 5, 77));
        let a = op.dense(&mut tape, &topo).unwrap();
        let ab = op.apply(&mut tape, &topo, b).unwrap();
        let dense_ab = tape.batched_matmul(a, false, b, false, graphs).unwrap();
        Case {
            a: tape.to_tensor(a),
            ab: tape.to_tensor(ab),
            a_times_b: tape.value(dense_ab).to_vec(),
            u: tape.to_tensor(uq),
        }
    }

    #[test]
    fn zero_coefficients_give_the_identity() {
        let g = 2;
        let c = build(
            &Tensor::zeros(g * 4, 1),
            &Tensor::zeros(g * 3, 1),
            &uniform(g * 4, 2, 3),
            &Tensor::zeros(g, 2),
            true,
            true,
        );
        for block in blocks(&c.a, 4) {
            assert_eq!(block, Tensor::eye(4));
        }
        assert_eq!(c.ab.data(), c.a_times_b.as_slice());
    }

    /// The packed blocks equal Eq. (structured_operator) written out with the family's
    /// incidence matrix: `I + Diag(d) + E Diag(w) Eᵀ + U Diag(s) Uᵀ`, entry by entry.
    #[test]
    fn dense_blocks_equal_the_structured_operator_formula() {
        let g = 3;
        let (d, w, s) = (uniform(g * 4, 1, 4), uniform(g * 3, 1, 5), uniform(g, 2, 7));
        let c = build(&d, &w, &uniform(g * 4, 2, 6), &s, true, true);
        let inc = FamilyTopology::hopper().incidence();
        let (n, e, r) = (4, 3, 2);
        for (k, block) in blocks(&c.a, n).iter().enumerate() {
            for i in 0..n {
                for j in 0..n {
                    let mut want = if i == j {
                        1.0 + d.data()[k * n + i]
                    } else {
                        0.0
                    };
                    for m in 0..e {
                        want += inc.data()[i * e + m] * w.data()[k * e + m] * inc.data()[j * e + m];
                    }
                    for q in 0..r {
                        let u = |row: usize| c.u.data()[(k * n + row) * r + q];
                        want += u(i) * s.data()[k * r + q] * u(j);
                    }
                    let got = block.get(i, j).unwrap();
                    assert!(
                        (got - want).abs() < 1e-5,
                        "graph {k} ({i}, {j}): {got} vs {want}"
                    );
                }
            }
        }
        for (x, y) in c.ab.data().iter().zip(&c.a_times_b) {
            assert!((x - y).abs() < 1e-5, "{x} vs {y}");
        }
    }

    #[test]
    fn graph_term_is_zero_outside_the_kinematic_tree() {
        let g = 2;
        let c = build(
            &Tensor::zeros(g * 4, 1),
            &uniform(g * 3, 1, 8),
            &uniform(g * 4, 2, 3),
            &Tensor::zeros(g, 2),
            true,
            false,
        );
        let edges = FamilyTopology::hopper().joint_edges().to_vec();
        for block in blocks(&c.a, 4) {
            for i in 0..4 {
                for j in 0..4 {
                    let v = block.get(i, j).unwrap() - if i == j { 1.0 } else { 0.0 };
                    let on_tree = i == j || edges.contains(&(i, j)) || edges.contains(&(j, i));
                    if on_tree && i != j {
                        assert!(v != 0.0, "parent-child entry ({i}, {j}) must carry -w");
                    }
                    if !on_tree {
                        assert_eq!(v, 0.0, "entry ({i}, {j}) is off the tree's support");
                    }
                }
            }
        }
    }

    #[test]
    fn low_rank_term_is_symmetric_with_rank_r() {
        let c = build(
            &Tensor::zeros(4, 1),
            &Tensor::zeros(3, 1),
            &uniform(4, 2, 3),
            &Tensor::from_slice(1, 2, &[0.5, -0.25]).unwrap(),
            false,
            true,
        );
        let a = &c.a;
        let mut trace = 0.0;
        for i in 0..4 {
            trace += a.get(i, i).unwrap() - 1.0;
            for j in 0..4 {
                assert!((a.get(i, j).unwrap() - a.get(j, i).unwrap()).abs() < 1e-6);
            }
        }
        // trace(U Diag(s) Uᵀ) = Σ s for orthonormal U.
        assert!((trace - 0.25).abs() < 1e-5, "trace {trace}");
    }
}
