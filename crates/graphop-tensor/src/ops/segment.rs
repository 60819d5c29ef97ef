//! Packed-graph ops: segment sum / mean / softmax over a membership index, gather and
//! scatter-add of rows, concatenation, slicing and reshaping.

use super::Op;
use crate::error::{Result, TensorError};
use crate::kernels::{self, RowLayout, RowMoves};
use crate::tape::{Ctx, Idx, Node, Tape, Var};

/// Row `d` of `dst` receives (`add`: accumulates) row `s` of `src` for every `(d, s)` of
/// `pairs`; both buffers are dense with `cols` columns.
fn move_rows(
    dst: &mut [f32],
    src: &[f32],
    cols: usize,
    pairs: impl Iterator<Item = (usize, usize)>,
    add: bool,
) {
    kernels::simd(RowMoves {
        dst,
        dst_rows: rows_of(cols, 0),
        src,
        src_rows: rows_of(cols, 0),
        width: cols,
        pairs,
        add,
    });
}

/// Rows `stride` entries apart starting at entry `offset`.
fn rows_of(stride: usize, offset: usize) -> RowLayout {
    RowLayout { stride, offset }
}

fn counts_into(counts: &mut [f32], idx: &[u32]) {
    counts.fill(0.0);
    for &s in idx {
        counts[s as usize] += 1.0;
    }
}

impl Tape<'_> {
    /// Scatter-add of rows: output row `idx[i]` accumulates input row `i`; the output has
    /// `idx.bound()` rows. `idx.len()` must equal `x.rows()`.
    pub fn scatter_add_rows(&mut self, x: Var, idx: Idx) -> Result<Var> {
        self.scatter(x, idx, false, "scatter_add_rows")
    }

    /// Segment sum over a membership index (`seg[i]` = segment of row `i`, `seg.bound()`
    /// segments): the packed-graph sum of nodes per graph (or of edges per node).
    pub fn segment_sum(&mut self, x: Var, seg: Idx) -> Result<Var> {
        self.scatter(x, seg, false, "segment_sum")
    }

    /// Segment mean; an empty segment gives a zero row.
    pub fn segment_mean(&mut self, x: Var, seg: Idx) -> Result<Var> {
        self.scatter(x, seg, true, "segment_mean")
    }

    fn scatter(&mut self, x: Var, idx: Idx, mean: bool, op: &'static str) -> Result<Var> {
        self.check(op, x)?;
        self.check_idx(op, idx)?;
        if idx.len() != x.rows() {
            return Err(TensorError::Invalid {
                op,
                reason: format!(
                    "index of length {} for {} rows {}",
                    idx.len(),
                    x.rows(),
                    x.shp()
                ),
            });
        }
        let (cols, nseg) = (x.cols(), idx.bound());
        let mut out = self.take(nseg * cols);
        out.fill(0.0);
        let mut counts = if mean { self.take(nseg) } else { Vec::new() };
        {
            let (xv, ix) = (self.val(x.idx()), self.idx_entries(idx));
            move_rows(
                &mut out,
                xv,
                cols,
                ix.iter().enumerate().map(|(r, &s)| (s as usize, r)),
                true,
            );
            if mean {
                counts_into(&mut counts, ix);
                for (s, &n) in counts.iter().enumerate() {
                    if n > 0.0 {
                        out[s * cols..(s + 1) * cols]
                            .iter_mut()
                            .for_each(|o| *o /= n);
                    }
                }
            }
        }
        self.ws.pool.give(counts);
        let ng = self.needs(x);
        let op = Op::ScatterAdd {
            x: x.idx(),
            idx: idx.id,
            mean,
        };
        Ok(self.push(nseg, cols, out, Vec::new(), op, ng))
    }

    /// Gathers rows: output row `i` is `x[idx[i]]`. `idx.bound()` must equal `x.rows()`.
    pub fn gather_rows(&mut self, x: Var, idx: Idx) -> Result<Var> {
        self.check("gather_rows", x)?;
        self.check_idx("gather_rows", idx)?;
        if idx.bound() != x.rows() {
            return Err(TensorError::Invalid {
                op: "gather_rows",
                reason: format!(
                    "index bound {} for a source of {} rows {}",
                    idx.bound(),
                    x.rows(),
                    x.shp()
                ),
            });
        }
        let cols = x.cols();
        let mut out = self.take(idx.len() * cols);
        {
            let (xv, ix) = (self.val(x.idx()), self.idx_entries(idx));
            move_rows(
                &mut out,
                xv,
                cols,
                ix.iter().enumerate().map(|(r, &s)| (r, s as usize)),
                false,
            );
        }
        let ng = self.needs(x);
        Ok(self.push(
            idx.len(),
            cols,
            out,
            Vec::new(),
            Op::Gather {
                x: x.idx(),
                idx: idx.id,
            },
            ng,
        ))
    }

    /// Softmax over the rows of each segment, independently per column (the attention
    /// weights of the readout over a graph's nodes). Output has the shape of `x`.
    pub fn segment_softmax(&mut self, x: Var, seg: Idx) -> Result<Var> {
        self.check("segment_softmax", x)?;
        self.check_idx("segment_softmax", seg)?;
        if seg.len() != x.rows() {
            return Err(TensorError::Invalid {
                op: "segment_softmax",
                reason: format!(
                    "index of length {} for {} rows {}",
                    seg.len(),
                    x.rows(),
                    x.shp()
                ),
            });
        }
        let (cols, nseg) = (x.cols(), seg.bound());
        let mut out = self.take(x.len());
        let mut stat = self.take(nseg * cols);
        kernels::simd(kernels::SegmentSoftmax {
            x: self.val(x.idx()),
            seg: self.idx_entries(seg),
            cols,
            out: &mut out,
            stat: &mut stat,
        });
        self.ws.pool.give(stat);
        let ng = self.needs(x);
        let op = Op::SegmentSoftmax {
            x: x.idx(),
            idx: seg.id,
        };
        Ok(self.push(x.rows(), cols, out, Vec::new(), op, ng))
    }

    /// Concatenates along columns; all parts have the same number of rows.
    pub fn concat_cols(&mut self, parts: &[Var]) -> Result<Var> {
        let Some(&first) = parts.first() else {
            return Err(TensorError::Invalid {
                op: "concat_cols",
                reason: "no parts".into(),
            });
        };
        for &p in parts {
            self.check("concat_cols", p)?;
            if p.rows() != first.rows() {
                return Err(TensorError::ShapeMismatch {
                    op: "concat_cols",
                    lhs: first.shp(),
                    rhs: p.shp(),
                });
            }
        }
        let rows = first.rows();
        let cols: usize = parts.iter().map(|p| p.cols()).sum();
        let mut out = self.take(rows * cols);
        let mut off = 0;
        for &p in parts {
            let pc = p.cols();
            kernels::simd(RowMoves {
                dst: &mut out,
                dst_rows: rows_of(cols, off),
                src: self.val(p.idx()),
                src_rows: rows_of(pc, 0),
                width: pc,
                pairs: (0..rows).map(|r| (r, r)),
                add: false,
            });
            off += pc;
        }
        let ng = parts.iter().any(|&p| self.needs(p));
        let start = self.ws.links.len();
        if ng {
            self.ws.links.extend(parts.iter().map(|p| p.idx()));
        }
        let op = Op::ConcatCols {
            first: start,
            count: parts.len(),
        };
        Ok(self.push(rows, cols, out, Vec::new(), op, ng))
    }

    /// Concatenates along rows; all parts have the same number of columns.
    pub fn concat_rows(&mut self, parts: &[Var]) -> Result<Var> {
        let Some(&first) = parts.first() else {
            return Err(TensorError::Invalid {
                op: "concat_rows",
                reason: "no parts".into(),
            });
        };
        for &p in parts {
            self.check("concat_rows", p)?;
            if p.cols() != first.cols() {
                return Err(TensorError::ShapeMismatch {
                    op: "concat_rows",
                    lhs: first.shp(),
                    rhs: p.shp(),
                });
            }
        }
        let cols = first.cols();
        let rows: usize = parts.iter().map(|p| p.rows()).sum();
        let mut out = self.take(rows * cols);
        let mut off = 0;
        for &p in parts {
            let pv = self.val(p.idx());
            out[off..off + pv.len()].copy_from_slice(pv);
            off += pv.len();
        }
        let ng = parts.iter().any(|&p| self.needs(p));
        let start = self.ws.links.len();
        if ng {
            self.ws.links.extend(parts.iter().map(|p| p.idx()));
        }
        let op = Op::ConcatRows {
            first: start,
            count: parts.len(),
        };
        Ok(self.push(rows, cols, out, Vec::new(), op, ng))
    }

    /// Columns `start .. start + len`.
    pub fn slice_cols(&mut self, x: Var, start: usize, len: usize) -> Result<Var> {
        self.check("slice_cols", x)?;
        if start + len > x.cols() {
            return Err(TensorError::Invalid {
                op: "slice_cols",
                reason: format!("columns {start}..{} outside {}", start + len, x.shp()),
            });
        }
        let (rows, cols) = x.shape();
        let mut out = self.take(rows * len);
        {
            let xv = self.val(x.idx());
            for r in 0..rows {
                out[r * len..(r + 1) * len]
                    .copy_from_slice(&xv[r * cols + start..r * cols + start + len]);
            }
        }
        let ng = self.needs(x);
        Ok(self.push(
            rows,
            len,
            out,
            Vec::new(),
            Op::SliceCols { x: x.idx(), start },
            ng,
        ))
    }

    /// Rows `start .. start + len`.
    pub fn slice_rows(&mut self, x: Var, start: usize, len: usize) -> Result<Var> {
        self.check("slice_rows", x)?;
        if start + len > x.rows() {
            return Err(TensorError::Invalid {
                op: "slice_rows",
                reason: format!("rows {start}..{} outside {}", start + len, x.shp()),
            });
        }
        let cols = x.cols();
        let mut out = self.take(len * cols);
        out.copy_from_slice(&self.val(x.idx())[start * cols..(start + len) * cols]);
        let ng = self.needs(x);
        Ok(self.push(
            len,
            cols,
            out,
            Vec::new(),
            Op::SliceRows { x: x.idx(), start },
            ng,
        ))
    }

    /// The same entries in row-major order under a new shape (`rows · cols` unchanged): for
    /// instance a `(G·N) × d` node block as `G × (N·d)`.
    pub fn reshape(&mut self, x: Var, rows: usize, cols: usize) -> Result<Var> {
        self.check("reshape", x)?;
        if rows * cols != x.len() {
            return Err(TensorError::Invalid {
                op: "reshape",
                reason: format!("cannot view {} as [{rows} x {cols}]", x.shp()),
            });
        }
        let mut out = self.take(x.len());
        out.copy_from_slice(self.val(x.idx()));
        let ng = self.needs(x);
        Ok(self.push(rows, cols, out, Vec::new(), Op::Reshape { x: x.idx() }, ng))
    }
}

pub(crate) fn backward_scatter_add(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    idx: u32,
    mean: bool,
) {
    if !ctx.needs(x) {
        return;
    }
    let cols = node.cols;
    let ix = ctx.index(idx);
    let mut counts = if mean {
        ctx.scratch(node.rows)
    } else {
        Vec::new()
    };
    if mean {
        counts_into(&mut counts, ix);
    }
    let gx = ctx.grad(x);
    if !mean {
        // Each input row receives its target's gradient row (`v · 1` is `v`).
        move_rows(
            gx,
            g,
            cols,
            ix.iter().enumerate().map(|(r, &s)| (r, s as usize)),
            true,
        );
        return;
    }
    for (r, &s) in ix.iter().enumerate() {
        let s = s as usize;
        let scale = 1.0 / counts[s];
        gx[r * cols..(r + 1) * cols]
            .iter_mut()
            .zip(&g[s * cols..(s + 1) * cols])
            .for_each(|(o, &v)| *o += v * scale);
    }
    ctx.give(counts);
}

pub(crate) fn backward_gather(ctx: &mut Ctx<'_>, node: &Node, g: &[f32], x: usize, idx: u32) {
    if !ctx.needs(x) {
        return;
    }
    let cols = node.cols;
    let ix = ctx.index(idx);
    move_rows(
        ctx.grad(x),
        g,
        cols,
        ix.iter().enumerate().map(|(r, &s)| (s as usize, r)),
        true,
    );
}

pub(crate) fn backward_segment_softmax(
    ctx: &mut Ctx<'_>,
    node: &Node,
    i: usize,
    g: &[f32],
    x: usize,
    idx: u32,
) {
    if !ctx.needs(x) {
        return;
    }
    let cols = node.cols;
    let ix = ctx.index(idx);
    let nseg = ix.iter().map(|&s| s as usize + 1).max().unwrap_or(0);
    let y = ctx.val(i);
    let mut dot = ctx.scratch(nseg * cols);
    dot.fill(0.0);
    for (r, &s) in ix.iter().enumerate() {
        let d = &mut dot[s as usize * cols..(s as usize + 1) * cols];
        for c in 0..cols {
            d[c] += g[r * cols + c] * y[r * cols + c];
        }
    }
    let gx = ctx.grad(x);
    for (r, &s) in ix.iter().enumerate() {
        let d = &dot[s as usize * cols..(s as usize + 1) * cols];
        for c in 0..cols {
            let k = r * cols + c;
            gx[k] += y[k] * (g[k] - d[c]);
        }
    }
    ctx.give(dot);
}

pub(crate) fn backward_concat_cols(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    first: usize,
    count: usize,
) {
    let (rows, cols) = (node.rows, node.cols);
    let links: &[usize] = &ctx.links[first..first + count];
    let mut off = 0;
    for &p in links {
        let pc = ctx.nodes[p].cols;
        if ctx.needs(p) {
            kernels::simd(RowMoves {
                dst: ctx.grad(p),
                dst_rows: rows_of(pc, 0),
                src: g,
                src_rows: rows_of(cols, off),
                width: pc,
                pairs: (0..rows).map(|r| (r, r)),
                add: true,
            });
        }
        off += pc;
    }
}

pub(crate) fn backward_concat_rows(ctx: &mut Ctx<'_>, g: &[f32], first: usize, count: usize) {
    let links: &[usize] = &ctx.links[first..first + count];
    let mut off = 0;
    for &p in links {
        let n = ctx.nodes[p].rows * ctx.nodes[p].cols;
        if ctx.needs(p) {
            ctx.grad(p)
                .iter_mut()
                .zip(&g[off..off + n])
                .for_each(|(o, &v)| *o += v);
        }
        off += n;
    }
}

pub(crate) fn backward_slice_cols(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    start: usize,
) {
    if !ctx.needs(x) {
        return;
    }
    let (rows, len) = (node.rows, node.cols);
    let cols = ctx.nodes[x].cols;
    let gx = ctx.grad(x);
    for r in 0..rows {
        gx[r * cols + start..r * cols + start + len]
            .iter_mut()
            .zip(&g[r * len..(r + 1) * len])
            .for_each(|(o, &v)| *o += v);
    }
}

pub(crate) fn backward_slice_rows(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    start: usize,
) {
    if !ctx.needs(x) {
        return;
    }
    let cols = node.cols;
    let gx = ctx.grad(x);
    gx[start * cols..start * cols + g.len()]
        .iter_mut()
        .zip(g)
        .for_each(|(o, &v)| *o += v);
}

pub(crate) fn backward_reshape(ctx: &mut Ctx<'_>, g: &[f32], x: usize) {
    if !ctx.needs(x) {
        return;
    }
    ctx.grad(x).iter_mut().zip(g).for_each(|(o, &v)| *o += v);
}

#[cfg(test)]
mod tests {
    use crate::testutil::{assert_grads, rand_t};
    use crate::{ParamStore, Tape, Tensor, Workspace};

    const SEG: [usize; 7] = [0, 0, 1, 1, 1, 3, 3];

    #[test]
    fn segment_gradients() {
        let x = rand_t(7, 3, -1.0, 1.0, 1);
        assert_grads(std::slice::from_ref(&x), |t, v| {
            let s = t.index(&SEG, 4)?;
            t.segment_sum(v[0], s)
        });
        assert_grads(std::slice::from_ref(&x), |t, v| {
            let s = t.index(&SEG, 4)?;
            t.segment_mean(v[0], s)
        });
        assert_grads(std::slice::from_ref(&x), |t, v| {
            let s = t.index(&SEG, 4)?;
            t.segment_softmax(v[0], s)
        });
        assert_grads(std::slice::from_ref(&x), |t, v| {
            let s = t.index(&[6, 0, 0, 3, 2], 7)?;
            t.gather_rows(v[0], s)
        });
        assert_grads(std::slice::from_ref(&x), |t, v| {
            let s = t.index(&[2, 0, 2, 1, 0, 0, 2], 3)?;
            t.scatter_add_rows(v[0], s)
        });
    }

    #[test]
    fn concat_slice_reshape_gradients() {
        let a = rand_t(3, 2, -1.0, 1.0, 2);
        let b = rand_t(3, 4, -1.0, 1.0, 3);
        let c = rand_t(2, 4, -1.0, 1.0, 4);
        assert_grads(&[a.clone(), b.clone()], |t, v| {
            t.concat_cols(&[v[0], v[1], v[0]])
        });
        assert_grads(&[b.clone(), c], |t, v| t.concat_rows(&[v[0], v[1]]));
        assert_grads(std::slice::from_ref(&b), |t, v| t.slice_cols(v[0], 1, 2));
        assert_grads(std::slice::from_ref(&b), |t, v| t.slice_rows(v[0], 1, 2));
        assert_grads(std::slice::from_ref(&b), |t, v| t.reshape(v[0], 2, 6));
    }

    #[test]
    fn segment_values_and_errors() {
        let x = Tensor::from_vec(4, 1, vec![1.0, 2.0, 3.0, 10.0]).unwrap();
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let v = t.constant(&x);
        let s = t.index(&[0, 0, 0, 2], 3).unwrap();
        let sum = t.segment_sum(v, s).unwrap();
        assert_eq!(t.value(sum), &[6.0, 0.0, 10.0]);
        let mean = t.segment_mean(v, s).unwrap();
        assert_eq!(t.value(mean), &[2.0, 0.0, 10.0]);
        let sm = t.segment_softmax(v, s).unwrap();
        let p = t.value(sm);
        assert!((p[0] + p[1] + p[2] - 1.0).abs() < 1e-6 && (p[3] - 1.0).abs() < 1e-6);
        let err = t.index(&[0, 5], 3).unwrap_err();
        assert_eq!(
            err.to_string(),
            "index: index 5 at position 1 is out of bound 3"
        );
        let short = t.index(&[0, 1], 3).unwrap();
        assert!(t.segment_sum(v, short).is_err());
    }
}
