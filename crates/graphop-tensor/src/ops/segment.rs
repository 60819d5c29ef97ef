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
        via_zero: false,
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
                via_zero: false,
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

    /// Concatenates along columns parts that are values or rows gathered from values: part
    /// `(x, Some(idx))` gives output row `r` the row `x[idx[r]]` (as [`Tape::gather_rows`]),
    /// `(x, None)` the row `x[r]`. The bits of gathering and then [`Tape::concat_cols`],
    /// without writing the gathered rows out first (the inputs of the edge MLPs).
    pub fn gather_concat_cols(&mut self, parts: &[(Var, Option<Idx>)]) -> Result<Var> {
        let rows = self.check_gather_concat(parts)?;
        let cols: usize = parts.iter().map(|(p, _)| p.cols()).sum();
        let mut out = self.take(rows * cols);
        let mut off = 0;
        for &(p, idx) in parts {
            let (pc, src) = (p.cols(), self.val(p.idx()));
            let (dst_rows, src_rows) = (rows_of(cols, off), rows_of(pc, 0));
            let dst = &mut out;
            match idx {
                Some(ix) => kernels::simd(RowMoves {
                    dst,
                    dst_rows,
                    src,
                    src_rows,
                    width: pc,
                    pairs: self
                        .idx_entries(ix)
                        .iter()
                        .enumerate()
                        .map(|(r, &s)| (r, s as usize)),
                    add: false,
                    via_zero: false,
                }),
                None => kernels::simd(RowMoves {
                    dst,
                    dst_rows,
                    src,
                    src_rows,
                    width: pc,
                    pairs: (0..rows).map(|r| (r, r)),
                    add: false,
                    via_zero: false,
                }),
            }
            off += pc;
        }
        let ng = parts.iter().any(|&(p, _)| self.needs(p));
        let start = self.ws.links.len();
        if ng {
            for &(p, idx) in parts {
                let ix = idx.map_or(usize::MAX, |i| i.id as usize);
                self.ws.links.extend([p.idx(), ix]);
            }
        }
        let op = Op::GatherConcatCols {
            first: start,
            count: parts.len(),
        };
        Ok(self.push(rows, cols, out, Vec::new(), op, ng))
    }

    /// The common number of output rows of [`Tape::gather_concat_cols`]'s parts.
    fn check_gather_concat(&self, parts: &[(Var, Option<Idx>)]) -> Result<usize> {
        const OP: &str = "gather_concat_cols";
        let mut rows = None;
        for &(p, idx) in parts {
            self.check(OP, p)?;
            let n = match idx {
                Some(ix) => {
                    self.check_idx(OP, ix)?;
                    if ix.bound() != p.rows() {
                        return Err(TensorError::Invalid {
                            op: OP,
                            reason: format!(
                                "index bound {} for a source of {} rows {}",
                                ix.bound(),
                                p.rows(),
                                p.shp()
                            ),
                        });
                    }
                    ix.len()
                }
                None => p.rows(),
            };
            if *rows.get_or_insert(n) != n {
                return Err(TensorError::Invalid {
                    op: OP,
                    reason: format!("a part of {n} rows among parts of {}", rows.unwrap_or(0)),
                });
            }
        }
        rows.ok_or_else(|| TensorError::Invalid {
            op: OP,
            reason: "no parts".into(),
        })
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

/// `dst[d] += g[s][off .. off + width]` for every `(d, s)` of `pairs`, with `g` `cols` wide
/// and `dst` `width` wide (`block = (cols, off, width)`): one part's share of a
/// column-concatenation's gradient. With `via_zero` each entry is added as `0 + g`, the
/// bits of passing through a zeroed intermediate gradient (a gather's output).
fn add_column_block(
    dst: &mut [f32],
    g: &[f32],
    (cols, off, width): (usize, usize, usize),
    pairs: impl Iterator<Item = (usize, usize)>,
    via_zero: bool,
) {
    kernels::simd(RowMoves {
        dst,
        dst_rows: rows_of(width, 0),
        src: g,
        src_rows: rows_of(cols, off),
        width,
        pairs,
        add: true,
        via_zero,
    });
}

pub(crate) fn backward_concat_cols(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    first: usize,
    count: usize,
) {
    let links: &[usize] = &ctx.links[first..first + count];
    add_plain_parts(ctx, node, g, links.iter().map(|&p| (p, true)));
}

/// The column blocks of `g` (the gradient of `node`, a column concatenation) added to the
/// gradients of its parts `(part, plain)`, in order; parts not `plain` only take their width.
fn add_plain_parts(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    parts: impl Iterator<Item = (usize, bool)>,
) {
    let (rows, cols) = (node.rows, node.cols);
    let mut off = 0;
    for (p, plain) in parts {
        let pc = ctx.nodes[p].cols;
        if plain && ctx.needs(p) {
            let pairs = (0..rows).map(|r| (r, r));
            add_column_block(ctx.grad(p), g, (cols, off, pc), pairs, false);
        }
        off += pc;
    }
}

/// Backward of [`Tape::gather_concat_cols`] in the order of the separate ops it replaces:
/// the concatenation's gradients of the plain parts (in part order), then the gathered
/// parts' scatter-adds into their sources, last part first (a gather recorded later runs
/// its backward earlier).
pub(crate) fn backward_gather_concat_cols(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    first: usize,
    count: usize,
) {
    let cols = node.cols;
    let links: &[usize] = &ctx.links[first..first + 2 * count];
    add_plain_parts(
        ctx,
        node,
        g,
        links.chunks_exact(2).map(|p| (p[0], p[1] == usize::MAX)),
    );
    let mut off = cols;
    for part in links.chunks_exact(2).rev() {
        let (p, ix) = (part[0], part[1]);
        let pc = ctx.nodes[p].cols;
        off -= pc;
        if ix != usize::MAX && ctx.needs(p) {
            let pairs = ctx.index(ix as u32).iter().enumerate();
            add_column_block(
                ctx.grad(p),
                g,
                (cols, off, pc),
                pairs.map(|(r, &s)| (s as usize, r)),
                true,
            );
        }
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
    fn gathered_concatenation_has_the_bits_of_gathers_then_concat() {
        let mut store = ParamStore::new();
        let z = store.add("z", rand_t(4, 3, -1.0, 1.0, 1)).unwrap();
        let e = store.add("e", rand_t(5, 2, -1.0, 1.0, 2)).unwrap();
        let w = store.add("w", rand_t(8, 3, -1.0, 1.0, 3)).unwrap();
        let (parent, child) = ([0, 1, 1, 2, 0], [1, 2, 3, 3, 2]);
        let mut ws = Workspace::new();
        let mut run = |fused: bool| {
            let mut grads = crate::Gradients::new(&store);
            let mut t = Tape::new(&store, &mut ws);
            let (zv, ev, wv) = (t.param(z), t.param(e), t.param(w));
            let (pi, ci) = (t.index(&parent, 4).unwrap(), t.index(&child, 4).unwrap());
            let inp = if fused {
                t.gather_concat_cols(&[(zv, Some(pi)), (ev, None), (zv, Some(ci))])
                    .unwrap()
            } else {
                let zi = t.gather_rows(zv, pi).unwrap();
                let zj = t.gather_rows(zv, ci).unwrap();
                t.concat_cols(&[zi, ev, zj]).unwrap()
            };
            let y = t.matmul(inp, wv).unwrap();
            let y = t.tanh(y).unwrap();
            let loss = t.sum(y).unwrap();
            t.backward(loss, &mut grads).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let g = [z, e, w].map(|p| bits(grads.get(p).data()));
            (bits(t.value(inp)), g)
        };
        assert_eq!(run(true), run(false));
        let mut t = Tape::no_grad(&store, &mut ws);
        let (zv, ev) = (t.param(z), t.param(e));
        let pi = t.index(&parent, 4).unwrap();
        assert!(t.gather_concat_cols(&[(zv, None), (ev, None)]).is_err());
        assert!(t.gather_concat_cols(&[(ev, Some(pi))]).is_err());
        assert!(t.gather_concat_cols(&[]).is_err());
    }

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
