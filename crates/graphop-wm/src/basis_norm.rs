//! Per-graph RMS normalization of the basis, Eq. (basis_norm):
//! `B̄_t = B_t / sqrt(‖B_t‖_F² / (N_m d) + ε)`.
//!
//! It removes the reciprocal scale ambiguity between the basis and the operator.

use crate::error::Result;
use crate::graph_input::PackedTopology;
use graphop_tensor::{Tape, Var};

/// Eq. (basis_norm) over each graph's `N × d` block of `b` (G·N × d).
pub fn basis_norm(tape: &mut Tape<'_>, b: Var, topo: &PackedTopology, eps: f32) -> Result<Var> {
    let sq = tape.square(b)?;
    let per_node = tape.row_sum(sq)?;
    let per_graph = tape.segment_sum(per_node, topo.node_graph)?;
    let ms = tape.scale(per_graph, 1.0 / (topo.nodes * b.cols()) as f32)?;
    let ms = tape.add_scalar(ms, eps)?;
    let inv = tape.rsqrt(ms)?;
    let inv_nodes = tape.gather_rows(inv, topo.node_graph)?;
    Ok(tape.mul(b, inv_nodes)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::WmConfig;
    use crate::testutil::HostBatch;
    use graphop_tensor::{ParamStore, Tensor, Workspace};

    #[test]
    fn normalized_basis_has_rms_one_per_graph() {
        let cfg = WmConfig::tiny();
        let batch = HostBatch::hopper(&cfg, 3, 5);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut tape = Tape::no_grad(&store, &mut ws);
        let (topo, _, _) = batch.register(&mut tape, &cfg);
        // Graphs of very different scales.
        let mut raw = crate::testutil::uniform(12, 8, 9).into_vec();
        for (k, v) in raw.iter_mut().enumerate() {
            *v *= [0.1, 1.0, 300.0][k / 32];
        }
        let b = tape.constant(&Tensor::from_vec(12, 8, raw.clone()).unwrap());
        let bb = basis_norm(&mut tape, b, &topo, 1e-6).unwrap();
        for (block, before) in tape.value(bb).chunks_exact(32).zip(raw.chunks_exact(32)) {
            let rms = (block.iter().map(|x| x * x).sum::<f32>() / 32.0).sqrt();
            let ms = before.iter().map(|x| x * x).sum::<f32>() / 32.0;
            // Exactly sqrt(ms / (ms + ε)); 1 up to the ε floor.
            assert!((rms - (ms / (ms + 1e-6)).sqrt()).abs() < 1e-5, "rms {rms}");
            assert!((rms - 1.0).abs() < 1e-3, "rms {rms}");
        }
    }
}
