//! The recorded operations: the [`Op`] enum and the backward dispatch. Forward methods live
//! on [`crate::Tape`] in the sub-modules, one family per file.

pub(crate) mod elementwise;
pub(crate) mod graph;
pub(crate) mod loss;
pub(crate) mod matmul;
pub(crate) mod norm;
pub(crate) mod reduce;
pub(crate) mod segment;

use crate::param::ParamId;
use crate::tape::{Ctx, Node};
pub use elementwise::{BinaryKind, UnaryKind};
pub use loss::TwoHot;

/// How a node was produced, with the node ids of its inputs.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Op {
    /// No gradient: a constant input, or any value on a no-grad tape.
    Constant,
    /// A leaf with gradient, kept after backward.
    Variable,
    /// A parameter of the store.
    Param(ParamId),
    /// A constant borrowed by the tape (`Tape::constant_ref`): entry `i` of its lent slices.
    Lent(usize),
    /// A parameter read from the store as a constant, without a gradient path
    /// (`Tape::param_detached`).
    DetachedParam(ParamId),
    MatMul {
        a: usize,
        b: usize,
        ta: bool,
        tb: bool,
    },
    Linear {
        x: usize,
        w: usize,
        b: Option<usize>,
    },
    LinearLnMish {
        x: usize,
        w: usize,
        b: Option<usize>,
        gamma: Option<usize>,
        beta: Option<usize>,
    },
    Unary {
        kind: UnaryKind,
        x: usize,
    },
    Binary {
        kind: BinaryKind,
        a: usize,
        b: usize,
    },
    Where {
        mask: usize,
        a: usize,
        b: usize,
    },
    Sum {
        x: usize,
        mean: bool,
    },
    RowSum {
        x: usize,
        mean: bool,
    },
    ColSum {
        x: usize,
        mean: bool,
    },
    LayerNorm {
        x: usize,
        gamma: Option<usize>,
        beta: Option<usize>,
    },
    Softmax {
        x: usize,
        group: usize,
    },
    LogSoftmax {
        x: usize,
    },
    ScatterAdd {
        x: usize,
        idx: u32,
        mean: bool,
    },
    Gather {
        x: usize,
        idx: u32,
    },
    SegmentSoftmax {
        x: usize,
        idx: u32,
    },
    ConcatCols {
        first: usize,
        count: usize,
    },
    /// `count` parts as `(value, index or usize::MAX)` pairs at `links[first..]`.
    GatherConcatCols {
        first: usize,
        count: usize,
    },
    ConcatRows {
        first: usize,
        count: usize,
    },
    SliceCols {
        x: usize,
        start: usize,
    },
    SliceRows {
        x: usize,
        start: usize,
    },
    Reshape {
        x: usize,
    },
    BatchedMatMul {
        a: usize,
        b: usize,
        ta: bool,
        tb: bool,
        groups: usize,
    },
    BlockDiag {
        x: usize,
    },
    ThinQr {
        x: usize,
        n: usize,
    },
    Mse {
        a: usize,
        b: usize,
    },
    Huber {
        a: usize,
        b: usize,
        delta: f32,
    },
    TwoHotCe {
        logits: usize,
        target: usize,
        cfg: TwoHot,
    },
    TwoHotDecode {
        logits: usize,
        cfg: TwoHot,
    },
}

impl Op {
    /// The kind of work this op is, as [`crate::profile`] reports it.
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Op::Constant | Op::Variable | Op::Param(_) | Op::Lent(_) | Op::DetachedParam(_) => {
                "inputs"
            }
            Op::MatMul { .. } => "matmul",
            Op::BatchedMatMul { .. } => "batched matmul (per graph)",
            Op::Linear { .. } => "linear",
            Op::LinearLnMish { .. } => "linear+layernorm+mish",
            Op::LayerNorm { .. } => "layernorm",
            Op::Softmax { .. } => "softmax (simnorm, readout)",
            Op::LogSoftmax { .. } => "log-softmax",
            Op::Unary { .. } | Op::Binary { .. } | Op::Where { .. } => "elementwise",
            Op::Sum { .. } | Op::RowSum { .. } | Op::ColSum { .. } => "reductions",
            Op::ScatterAdd { .. } | Op::Gather { .. } | Op::SegmentSoftmax { .. } => {
                "graph aggregation (scatter, gather, segment softmax)"
            }
            Op::ConcatCols { .. }
            | Op::GatherConcatCols { .. }
            | Op::ConcatRows { .. }
            | Op::SliceCols { .. }
            | Op::SliceRows { .. }
            | Op::Reshape { .. } => "concat, slice, reshape",
            Op::BlockDiag { .. } | Op::ThinQr { .. } => "per-graph QR, block-diagonal",
            Op::Mse { .. } | Op::Huber { .. } | Op::TwoHotCe { .. } | Op::TwoHotDecode { .. } => {
                "losses, two-hot"
            }
        }
    }
}

/// Propagates the output gradient `g` of node `i` into the gradients of its inputs.
pub(crate) fn backward(ctx: &mut Ctx<'_>, node: &Node, i: usize, g: &[f32]) {
    match node.op {
        Op::Constant | Op::Variable | Op::Param(_) | Op::Lent(_) | Op::DetachedParam(_) => {}
        Op::MatMul { a, b, ta, tb } => matmul::backward_matmul(ctx, node, g, a, b, ta, tb),
        Op::Linear { x, w, b } => matmul::backward_linear(ctx, node, g, x, w, b),
        Op::LinearLnMish {
            x,
            w,
            b,
            gamma,
            beta,
        } => matmul::backward_linear_ln_mish(ctx, node, g, x, w, b, gamma, beta),
        Op::Unary { kind, x } => elementwise::backward_unary(ctx, i, g, kind, x),
        Op::Binary { kind, a, b } => elementwise::backward_binary(ctx, node, i, g, kind, a, b),
        Op::Where { mask, a, b } => elementwise::backward_where(ctx, node, g, mask, a, b),
        Op::Sum { x, mean } => reduce::backward_sum(ctx, g, x, mean),
        Op::RowSum { x, mean } => reduce::backward_row_sum(ctx, g, x, mean),
        Op::ColSum { x, mean } => reduce::backward_col_sum(ctx, g, x, mean),
        Op::LayerNorm { x, gamma, beta } => norm::backward_layer_norm(ctx, node, g, x, gamma, beta),
        Op::Softmax { x, group } => norm::backward_softmax(ctx, i, g, x, group),
        Op::LogSoftmax { x } => norm::backward_log_softmax(ctx, i, g, x),
        Op::ScatterAdd { x, idx, mean } => {
            segment::backward_scatter_add(ctx, node, g, x, idx, mean)
        }
        Op::Gather { x, idx } => segment::backward_gather(ctx, node, g, x, idx),
        Op::SegmentSoftmax { x, idx } => segment::backward_segment_softmax(ctx, node, i, g, x, idx),
        Op::ConcatCols { first, count } => {
            segment::backward_concat_cols(ctx, node, g, first, count)
        }
        Op::GatherConcatCols { first, count } => {
            segment::backward_gather_concat_cols(ctx, node, g, first, count)
        }
        Op::ConcatRows { first, count } => segment::backward_concat_rows(ctx, g, first, count),
        Op::SliceCols { x, start } => segment::backward_slice_cols(ctx, node, g, x, start),
        Op::SliceRows { x, start } => segment::backward_slice_rows(ctx, node, g, x, start),
        Op::Reshape { x } => segment::backward_reshape(ctx, g, x),
        Op::BatchedMatMul {
            a,
            b,
            ta,
            tb,
            groups,
        } => graph::backward_batched_matmul(ctx, g, a, b, ta, tb, groups),
        Op::BlockDiag { x } => graph::backward_block_diag(ctx, node, g, x),
        Op::ThinQr { x, n } => graph::backward_thin_qr(ctx, node, i, g, x, n),
        Op::Mse { a, b } => loss::backward_mse(ctx, g, a, b),
        Op::Huber { a, b, delta } => loss::backward_huber(ctx, g, a, b, delta),
        Op::TwoHotCe {
            logits,
            target,
            cfg,
        } => loss::backward_two_hot_ce(ctx, node, g, logits, target, cfg),
        Op::TwoHotDecode { logits, cfg } => {
            loss::backward_two_hot_decode(ctx, node, g, logits, cfg)
        }
    }
}

#[cfg(test)]
mod proptests {
    use crate::gradcheck::{GradCheckConfig, check_gradients};
    use crate::testutil::rand_t;
    use crate::{BinaryKind, ParamStore, Tape, Workspace};
    use proptest::prelude::*;

    fn passes<F>(inputs: &[crate::Tensor], f: F) -> Result<(), TestCaseError>
    where
        F: Fn(&mut Tape<'_>, &[crate::Var]) -> crate::Result<crate::Var>,
    {
        let r = check_gradients(inputs, &GradCheckConfig::default(), f)
            .map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert!(r.passed(), "{r:?}");
        Ok(())
    }

    proptest! {
        // A fixed seed: every run checks the same shapes, so a failure reproduces.
        #![proptest_config(ProptestConfig {
            cases: 24,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x7e45_0e5a),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        #[test]
        fn matmul_and_linear_over_shapes(m in 1usize..6, k in 1usize..6, n in 1usize..6, seed in 0u64..1000) {
            let a = rand_t(m, k, -1.0, 1.0, seed);
            let b = rand_t(k, n, -1.0, 1.0, seed + 1);
            passes(&[a.clone(), b.clone()], |t, v| t.matmul(v[0], v[1]))?;
            // Layer norm over n ≥ 4 outputs: with 2 or 3 the normalized values are nearly
            // constant and jump when two pre-activations come within the finite-difference step.
            let w = rand_t(k, n + 3, -1.0, 1.0, seed + 3);
            let bias = rand_t(1, n + 3, -1.0, 1.0, seed + 2);
            passes(&[a, w, bias], |t, v| t.linear_ln_mish(v[0], v[1], Some(v[2]), None, None))?;
        }

        /// Every binary op over every broadcast layout of either operand (row vectors,
        /// column vectors, scalars, both broadcasting), with widths that cross the
        /// backward reductions' eight-lane blocks.
        #[test]
        fn broadcast_binary_over_shapes(kind in 0usize..4, r in 1usize..5, c in 1usize..20, la in 0usize..4, lb in 0usize..4, seed in 0u64..1000) {
            let kind = [BinaryKind::Add, BinaryKind::Sub, BinaryKind::Mul, BinaryKind::Div][kind];
            let shape = |l: usize| (if l & 1 == 0 { r } else { 1 }, if l & 2 == 0 { c } else { 1 });
            let (sa, sb) = (shape(la), shape(lb));
            let a = rand_t(sa.0, sa.1, -1.0, 1.0, seed);
            let b = if kind == BinaryKind::Div {
                rand_t(sb.0, sb.1, 0.5, 1.5, seed + 1)
            } else {
                rand_t(sb.0, sb.1, -1.0, 1.0, seed + 1)
            };
            // Values against the textbook broadcast of `(i, j)` onto each operand.
            let store = ParamStore::new();
            let mut ws = Workspace::new();
            let mut t = Tape::no_grad(&store, &mut ws);
            let (av, bv) = (t.constant(&a), t.constant(&b));
            let out = t.binary(kind, av, bv).unwrap();
            let (rows, cols) = (sa.0.max(sb.0), sa.1.max(sb.1));
            prop_assert_eq!(out.shape(), (rows, cols));
            let at = |x: &crate::Tensor, i: usize, j: usize| {
                x.data()[(if x.rows() == 1 { 0 } else { i }) * x.cols() + if x.cols() == 1 { 0 } else { j }]
            };
            for i in 0..rows {
                for j in 0..cols {
                    let (x, y) = (at(&a, i, j), at(&b, i, j));
                    let want = match kind {
                        BinaryKind::Add => x + y,
                        BinaryKind::Sub => x - y,
                        BinaryKind::Mul => x * y,
                        BinaryKind::Div => x / y,
                    };
                    prop_assert_eq!(t.value(out)[i * cols + j], want);
                }
            }
            drop(t);
            passes(&[a, b], move |t, v| t.binary(kind, v[0], v[1]))?;
        }

        #[test]
        fn segment_ops_over_random_memberships(seg in proptest::collection::vec(0usize..4, 1..9), c in 1usize..4, seed in 0u64..1000) {
            let x = rand_t(seg.len(), c, -1.0, 1.0, seed);
            let s1 = seg.clone();
            passes(std::slice::from_ref(&x), move |t, v| { let i = t.index(&s1, 4)?; t.segment_mean(v[0], i) })?;
            let s2 = seg.clone();
            passes(std::slice::from_ref(&x), move |t, v| { let i = t.index(&s2, 4)?; t.segment_softmax(v[0], i) })?;
            // Segment sums add up to the total.
            let store = ParamStore::new();
            let mut ws = Workspace::new();
            let mut t = Tape::no_grad(&store, &mut ws);
            let xv = t.constant(&x);
            let i = t.index(&seg, 4).unwrap();
            let s = t.segment_sum(xv, i).unwrap();
            let (a, b) = (t.sum(s).unwrap(), t.sum(xv).unwrap());
            prop_assert!((t.scalar(a).unwrap() - t.scalar(b).unwrap()).abs() < 1e-4);
        }

        #[test]
        fn thin_qr_over_shapes(groups in 1usize..3, n in 2usize..6, r in 1usize..4, seed in 0u64..1000) {
            let x = rand_t(groups * n, r, -1.0, 1.0, seed);
            passes(std::slice::from_ref(&x), move |t, v| t.thin_qr(v[0], n))?;
        }

        /// The fused Linear → LayerNorm → Mish block equals the composition of the separate
        /// ops (values and all five gradients, 1e-5 relative for values), over shapes that
        /// cross the fused kernel's row blocks (8), row panels (128) and column groups of
        /// four SIMD vectors (64 on AVX-512, 32 on AVX2) with their single vectors and scalar
        /// tails; the grad and no-grad forwards agree bit for bit.
        #[test]
        fn fused_block_equals_composition_over_shapes(rows in 1usize..300, k in 1usize..9, cols in 4usize..150, seed in 0u64..1000) {
            let x = rand_t(rows, k, -1.0, 1.0, seed);
            let w = rand_t(k, cols, -1.0, 1.0, seed + 1);
            let b = rand_t(1, cols, -0.5, 0.5, seed + 2);
            let g = rand_t(1, cols, 0.5, 1.5, seed + 3);
            let be = rand_t(1, cols, -0.5, 0.5, seed + 4);
            let seed_grad = rand_t(rows, cols, -1.0, 1.0, seed + 5);
            let store = ParamStore::new();
            let mut ws = Workspace::new();
            let inputs = [&x, &w, &b, &g, &be];
            let run = |ws: &mut Workspace, fused: bool| {
                let mut grads = crate::Gradients::new(&store);
                let mut t = Tape::new(&store, ws);
                let v: Vec<_> = inputs.iter().map(|m| t.variable(m)).collect();
                let y = if fused {
                    t.linear_ln_mish(v[0], v[1], Some(v[2]), Some(v[3]), Some(v[4])).unwrap()
                } else {
                    let y = t.linear(v[0], v[1], Some(v[2])).unwrap();
                    let y = t.layer_norm(y, Some(v[3]), Some(v[4])).unwrap();
                    t.mish(y).unwrap()
                };
                t.backward_seeded(y, seed_grad.data(), &mut grads).unwrap();
                let gs: Vec<Vec<f32>> = v.iter().map(|&vi| t.grad(vi).unwrap().to_vec()).collect();
                (t.to_tensor(y), gs)
            };
            let (yf, gf) = run(&mut ws, true);
            let (yc, gc) = run(&mut ws, false);
            for (p, q) in yf.data().iter().zip(yc.data()) {
                prop_assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "value {} vs {}", p, q);
            }
            for (name, (a, c)) in ["x", "w", "b", "gamma", "beta"].iter().zip(gf.iter().zip(&gc)) {
                let scale = c.iter().fold(1.0f32, |m, v| m.max(v.abs()));
                for (p, q) in a.iter().zip(c) {
                    prop_assert!((p - q).abs() <= 1e-4 * scale, "d{}: {} vs {}", name, p, q);
                }
            }
            let mut t = Tape::no_grad(&store, &mut ws);
            let v: Vec<_> = inputs.iter().map(|m| t.constant(m)).collect();
            let y = t.linear_ln_mish(v[0], v[1], Some(v[2]), Some(v[3]), Some(v[4])).unwrap();
            prop_assert_eq!(t.value(y), yf.data());
        }
    }
}
