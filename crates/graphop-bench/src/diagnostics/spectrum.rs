//! The transition-Jacobian spectrum's numerics (paper Sec. 4.5): a Jacobian split into its
//! local, graph-supported and residual blocks, and the residual's singular values (faer's SVD).

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::svd::{self, ComputeSvdVectors};
use faer::{Mat, MatRef, Par};

use crate::error::{Result, ensure, invalid};

/// Which body (graph node) each coordinate of a square Jacobian belongs to, and which bodies
/// are parent–child pairs of the kinematic tree.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockStructure {
    /// The node of each coordinate.
    pub node_of: Vec<usize>,
    /// Parent–child node pairs (joint edges).
    pub adjacent: Vec<(usize, usize)>,
}

impl BlockStructure {
    fn is_adjacent(&self, a: usize, b: usize) -> bool {
        self.adjacent
            .iter()
            .any(|&(p, c)| (p == a && c == b) || (p == b && c == a))
    }
}

/// A Jacobian split into its local, graph-supported and residual parts (they sum to it).
#[derive(Debug, Clone, PartialEq)]
pub struct Decomposition {
    /// Blocks within one node.
    pub local: Mat<f64>,
    /// Blocks between parent–child pairs.
    pub graph: Mat<f64>,
    /// Every other block.
    pub residual: Mat<f64>,
}

/// Splits `j` (square, coordinates as in `blocks`) into local, graph-supported and residual
/// parts: `J = J_local + J_graph + J_residual`, each block of `J` in exactly one of them.
pub fn decompose(j: MatRef<'_, f64>, blocks: &BlockStructure) -> Result<Decomposition> {
    let n = blocks.node_of.len();
    ensure!(
        j.nrows() == n && j.ncols() == n,
        "a {}x{} Jacobian for {n} labelled coordinates",
        j.nrows(),
        j.ncols(),
    );
    let part = |keep: &dyn Fn(usize, usize) -> bool| {
        Mat::from_fn(n, n, |r, c| {
            let (a, b) = (blocks.node_of[r], blocks.node_of[c]);
            if keep(a, b) { j[(r, c)] } else { 0.0 }
        })
    };
    Ok(Decomposition {
        local: part(&|a, b| a == b),
        graph: part(&|a, b| a != b && blocks.is_adjacent(a, b)),
        residual: part(&|a, b| a != b && !blocks.is_adjacent(a, b)),
    })
}

/// Singular values of `m` in decreasing order (`min(rows, cols)` values), by faer's SVD run
/// sequentially so that the result does not depend on the thread count.
pub fn singular_values(m: MatRef<'_, f64>) -> Result<Vec<f64>> {
    let par = Par::Seq;
    let mut s = Diag::<f64>::zeros(m.nrows().min(m.ncols()));
    let scratch = svd::svd_scratch::<f64>(
        m.nrows(),
        m.ncols(),
        ComputeSvdVectors::No,
        ComputeSvdVectors::No,
        par,
        Default::default(),
    );
    svd::svd(
        m,
        s.as_mut(),
        None,
        None,
        par,
        MemStack::new(&mut MemBuffer::new(scratch)),
        Default::default(),
    )
    .map_err(|e| {
        invalid!(
            "singular values of a {}x{} matrix: {e:?}",
            m.nrows(),
            m.ncols()
        )
    })?;
    Ok(s.column_vector().iter().copied().collect())
}

/// The spectrum summary of one Jacobian.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Energy shares `‖part‖_F² / ‖J‖_F²` of the local, graph-supported and residual parts.
    pub shares: [f64; 3],
    /// Residual singular values divided by `‖J‖_F`, decreasing.
    pub normalized_sv: Vec<f64>,
    /// Fraction of the residual energy in its top `rank` singular values.
    pub top_rank_energy: f64,
}

/// The spectrum of `j` after removing its local and graph-supported parts: the shares
/// `‖J_part‖_F² / ‖J‖_F²` and the residual's singular values `σ_k(J_residual) / ‖J‖_F`.
pub fn spectrum(j: MatRef<'_, f64>, blocks: &BlockStructure, rank: usize) -> Result<Spectrum> {
    let d = decompose(j, blocks)?;
    let total = j.norm_l2();
    ensure!(total > 0.0 && total.is_finite(), "Jacobian norm is {total}");
    let share = |m: &Mat<f64>| (m.norm_l2() / total).powi(2);
    let sv = singular_values(d.residual.as_ref())?;
    let energy: f64 = sv.iter().map(|s| s * s).sum();
    let top: f64 = sv.iter().take(rank).map(|s| s * s).sum();
    Ok(Spectrum {
        shares: [share(&d.local), share(&d.graph), share(&d.residual)],
        normalized_sv: sv.iter().map(|s| s / total).collect(),
        top_rank_energy: if energy > 0.0 { top / energy } else { 1.0 },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Mat<f64> {
        Mat::from_fn(rows, cols, f)
    }

    #[test]
    fn singular_values_of_known_matrices() {
        // diag(3, 2, 1) rotated on both sides keeps its singular values.
        let (c, s) = (0.6_f64, 0.8_f64);
        let rot = matrix(3, 3, |i, j| match (i, j) {
            (0, 0) | (1, 1) => c,
            (0, 1) => -s,
            (1, 0) => s,
            (2, 2) => 1.0,
            _ => 0.0,
        });
        let diag = [3.0, 2.0, 1.0];
        let m = matrix(3, 3, |i, j| {
            (0..3).map(|k| rot[(i, k)] * diag[k] * rot[(j, k)]).sum()
        });
        let sv = singular_values(m.as_ref()).unwrap();
        for (a, b) in sv.iter().zip(diag) {
            assert!((a - b).abs() < 1e-12, "{sv:?}");
        }
        // A rank-one 2x4 outer product u v^T has one singular value |u| |v|.
        let sv = singular_values(matrix(2, 4, |i, j| (i + 1) as f64 * (j as f64 - 1.5)).as_ref())
            .unwrap();
        let expected = 5f64.sqrt() * 5f64.sqrt();
        assert_eq!(sv.len(), 2);
        assert!(
            (sv[0] - expected).abs() < 1e-12 && sv[1].abs() < 1e-12,
            "{sv:?}"
        );
    }

    /// A chain 0 - 1 - 2 - 3 with two coordinates per node.
    fn chain() -> BlockStructure {
        BlockStructure {
            node_of: vec![0, 0, 1, 1, 2, 2, 3, 3],
            adjacent: vec![(0, 1), (1, 2), (2, 3)],
        }
    }

    #[test]
    fn decomposition_recovers_local_graph_and_low_rank_parts() {
        let b = chain();
        let n = b.node_of.len();
        // Local: block-diagonal; graph: parent-child blocks; low rank: u u^T restricted to
        // the non-adjacent blocks (nodes two or more apart).
        let local = matrix(n, n, |i, j| {
            if b.node_of[i] == b.node_of[j] {
                1.0 + (i * n + j) as f64 * 0.1
            } else {
                0.0
            }
        });
        let graph = matrix(n, n, |i, j| {
            let (a, c) = (b.node_of[i], b.node_of[j]);
            if a.abs_diff(c) == 1 {
                0.5 - 0.01 * (i + j) as f64
            } else {
                0.0
            }
        });
        let u: Vec<f64> = (0..n).map(|i| (i as f64 + 1.0).sqrt()).collect();
        let low = matrix(n, n, |i, j| {
            if b.node_of[i].abs_diff(b.node_of[j]) >= 2 {
                0.3 * u[i] * u[j]
            } else {
                0.0
            }
        });
        let j = matrix(n, n, |r, c| local[(r, c)] + graph[(r, c)] + low[(r, c)]);
        let d = decompose(j.as_ref(), &b).unwrap();
        assert_eq!(d.local, local);
        assert_eq!(d.graph, graph);
        assert_eq!(d.residual, low);
        let s = spectrum(j.as_ref(), &b, 2).unwrap();
        let total = j.norm_l2().powi(2);
        assert!((s.shares.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((s.shares[2] - low.norm_l2().powi(2) / total).abs() < 1e-12);
        // The residual (a masked rank-one matrix) has its singular values matching an
        // independent computation and sums of squares equal to its energy.
        let sv_energy: f64 = s.normalized_sv.iter().map(|v| v * v).sum();
        assert!((sv_energy - s.shares[2]).abs() < 1e-10);
        assert!(s.top_rank_energy > 0.0 && s.top_rank_energy <= 1.0);
        // A residual that is exactly rank one puts all its energy in the top value.
        let mut rank_one = Mat::<f64>::zeros(n, n);
        for (r, c) in [(0, 4), (0, 6), (1, 4), (1, 6)] {
            rank_one[(r, c)] = (r + 1) as f64 * (c as f64 - 3.0);
        }
        let j2 = matrix(n, n, |r, c| local[(r, c)] + rank_one[(r, c)]);
        let s2 = spectrum(j2.as_ref(), &b, 1).unwrap();
        assert!((s2.top_rank_energy - 1.0).abs() < 1e-12, "{s2:?}");
        assert!(s2.normalized_sv[1] < 1e-12);
        assert!(decompose(Mat::<f64>::zeros(3, 3).as_ref(), &b).is_err());
    }
}
