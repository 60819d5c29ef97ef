//! Per-graph orthonormalization of the global modes: `U_m = qr(Ũ_m)`, `U_mᵀU_m = I_{r_m}`
//! with effective rank `r_m = min(r, N_m)` (Sec. 4.4).

use crate::error::Result;
use crate::graph_input::PackedTopology;
use graphop_tensor::{Tape, Var};

/// Thin QR of each graph's `N × r` block of `u_tilde` (G·N × r): the first `min(r, N)`
/// columns of each block are orthonormal, the rest zero. Differentiable.
pub fn orthonormal_modes(tape: &mut Tape<'_>, u_tilde: Var, topo: &PackedTopology) -> Result<Var> {
    Ok(tape.thin_qr(u_tilde, topo.nodes)?)
}

/// Effective rank `r_m = min(r, N_m)`.
pub fn effective_rank(rank: usize, nodes: usize) -> usize {
    rank.min(nodes)
}

#[cfg(test)]
mod tests {
    use crate::config::WmConfig;
    use crate::model::GraphOpWm;
    use crate::testutil::HostBatch;
    use graphop_tensor::{Tape, Workspace};

    fn gram_error(rank: usize) -> (f32, usize) {
        let mut cfg = WmConfig::tiny();
        cfg.rank = rank;
        let model = GraphOpWm::new(cfg.clone(), 3).unwrap();
        let batch = HostBatch::hopper(&cfg, 4, 21);
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(model.params(), &mut ws);
        let (topo, _, statics) = batch.register(&mut tape, &cfg);
        let f = model.operator_factors(&mut tape, &statics).unwrap();
        let u = tape.value(f.u).to_vec();
        let (n, eff) = (topo.nodes, super::effective_rank(rank, topo.nodes));
        let mut worst = 0.0f32;
        for g in u.chunks_exact(n * rank) {
            for a in 0..rank {
                for b in 0..rank {
                    let dot: f32 = (0..n).map(|i| g[i * rank + a] * g[i * rank + b]).sum();
                    let want = if a == b && a < eff { 1.0 } else { 0.0 };
                    worst = worst.max((dot - want).abs());
                }
            }
        }
        (worst, eff)
    }

    #[test]
    fn modes_are_orthonormal_per_graph() {
        let (err, eff) = gram_error(2);
        assert_eq!(eff, 2);
        assert!(err < 1e-5, "UᵀU − I = {err}");
    }

    #[test]
    fn rank_above_node_count_uses_the_effective_rank() {
        let (err, eff) = gram_error(6);
        assert_eq!(eff, 4, "Hopper has 4 bodies");
        assert!(err < 1e-5, "UᵀU − diag(I_4, 0) = {err}");
    }
}
