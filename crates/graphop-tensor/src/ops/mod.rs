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

/// Propagates the output gradient `g` of node `i` into the gradients of its inputs.
pub(crate) fn backward(ctx: &mut Ctx<'_>, node: &Node, i: usize, g: &[f32]) {
    match node.op {
        Op::Constant | Op::Variable | Op::Param(_) => {}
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
