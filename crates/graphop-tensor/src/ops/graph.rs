//! Per-graph dense algebra on packed blocks: batched small matmul, block-diagonal
//! embedding, and the differentiable thin QR of `Eq. (structured_operator)`'s modes.
//!
//! A packed tensor of `G` graphs with `n` rows each stacks the per-graph blocks: block `g` is
//! rows `g·n .. (g+1)·n`. All graphs of one call have the same `n` (the main case: one robot
//! family per batch); mixed sizes are handled by separate calls.

use super::Op;
use crate::error::{Result, TensorError};
use crate::kernels;
use crate::tape::{Ctx, Node, Tape, Var};

/// Floor on the diagonal of R in the thin QR: a column with residual norm `ρ` is divided by
/// `sqrt(ρ² + QR_EPS²)`, which keeps the factorization differentiable when a mode degenerates.
pub const QR_EPS: f32 = 1e-6;

/// Columns of one output row kept in registers by [`BlockProducts`] (four AVX-512 or eight
/// AVX2 vectors).
const MM_CHUNK: usize = 64;

/// One operand of [`BlockProducts`]: `groups` row-major blocks of `cols` columns, `block`
/// entries apart, read transposed when `t`.
#[derive(Clone, Copy)]
struct BlockOperand<'a> {
    data: &'a [f32],
    block: usize,
    cols: usize,
    t: bool,
}

impl BlockOperand<'_> {
    /// Entry `(i, kk)` of `op(block g)`.
    #[inline(always)]
    fn at(&self, g: usize, i: usize, kk: usize) -> f32 {
        let base = g * self.block;
        if self.t {
            self.data[base + kk * self.cols + i]
        } else {
            self.data[base + i * self.cols + kk]
        }
    }
}

/// `out_g (m × n) += op(a_g) · op(b_g)` for every block `g`, run under the CPU's widest
/// vectors. Every output entry is accumulated as `o ← o + a·b` over `kk = 0..k` in order,
/// each product rounded before its sum: the same bits as the naive triple loop, whatever
/// the loop order or vector width.
struct BlockProducts<'a> {
    out: &'a mut [f32],
    a: BlockOperand<'a>,
    b: BlockOperand<'a>,
    m: usize,
    k: usize,
    n: usize,
}

impl kernels::Kernel for BlockProducts<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let BlockProducts { out, a, b, m, k, n } = self;
        if m * n == 0 {
            return;
        }
        let pair = BlockPair { a, b, k };
        if b.t && n <= NARROW {
            pair.narrow_dots(out, m, n);
            return;
        }
        for (g, og) in out.chunks_exact_mut(m * n).enumerate() {
            for (i, orow) in og.chunks_exact_mut(n).enumerate() {
                if b.t {
                    pair.row_dots(g, i, orow);
                } else {
                    pair.row_axpys(g, i, orow);
                }
            }
        }
    }
}

/// Output rows at most this wide, with `b` read transposed, go through
/// [`BlockPair::narrow_dots`] (one vector of accumulators per row).
const NARROW: usize = 16;

/// The two operands of [`BlockProducts`] and their inner dimension `k`.
struct BlockPair<'a> {
    a: BlockOperand<'a>,
    b: BlockOperand<'a>,
    k: usize,
}

impl BlockPair<'_> {
    /// Row `i` of block `g` when `b` is stored untransposed: `orow += Σ_kk a(i,kk)·b_row(kk)`,
    /// [`MM_CHUNK`] columns at a time held in registers across `kk`.
    #[inline(always)]
    fn row_axpys(&self, g: usize, i: usize, orow: &mut [f32]) {
        let (k, bc) = (self.k, self.b.cols);
        let bg = &self.b.data[g * self.b.block..];
        let c0 = orow.len() - orow.len() % MM_CHUNK;
        let mut chunks = orow.chunks_exact_mut(MM_CHUNK);
        for (c, chunk) in (&mut chunks).enumerate() {
            let c0 = c * MM_CHUNK;
            let mut acc = [0.0f32; MM_CHUNK];
            acc.copy_from_slice(chunk);
            for kk in 0..k {
                let av = self.a.at(g, i, kk);
                let brow = &bg[kk * bc + c0..kk * bc + c0 + MM_CHUNK];
                for (x, &bv) in acc.iter_mut().zip(brow) {
                    *x += av * bv;
                }
            }
            chunk.copy_from_slice(&acc);
        }
        let tail = chunks.into_remainder();
        for kk in 0..k {
            let av = self.a.at(g, i, kk);
            let brow = &bg[kk * bc + c0..kk * bc + c0 + tail.len()];
            for (x, &bv) in tail.iter_mut().zip(brow) {
                *x += av * bv;
            }
        }
    }

    /// All blocks when `b` is read transposed and the output is at most [`NARROW`] wide
    /// (`g·Bᵀ` with `B` of N ≤ 16 rows): each block of `b` is first laid out `k × NARROW`
    /// (zero-padded), so row `i` of the output is one vector of accumulators updated by
    /// `a(i,kk)·bᵀ[kk]` for `kk` in order — the same sums as [`Self::row_dots`].
    #[inline(always)]
    fn narrow_dots(&self, out: &mut [f32], m: usize, n: usize) {
        let (k, bc) = (self.k, self.b.cols);
        let mut bt = vec![0.0f32; k * NARROW];
        for (g, og) in out.chunks_exact_mut(m * n).enumerate() {
            let bg = &self.b.data[g * self.b.block..];
            for j in 0..n {
                for (kk, &v) in bg[j * bc..j * bc + k].iter().enumerate() {
                    bt[kk * NARROW + j] = v;
                }
            }
            for (i, orow) in og.chunks_exact_mut(n).enumerate() {
                let mut acc = [0.0f32; NARROW];
                acc[..n].copy_from_slice(orow);
                for (kk, col) in bt.chunks_exact(NARROW).enumerate() {
                    let av = self.a.at(g, i, kk);
                    for (x, &v) in acc.iter_mut().zip(col) {
                        *x += av * v;
                    }
                }
                orow.copy_from_slice(&acc[..n]);
            }
        }
    }

    /// Row `i` of block `g` when `b` is read transposed: entry `j` is a dot product of row
    /// `i` of `op(a)` with stored row `j` of `b`, all entries of a row (up to 16 at a time)
    /// accumulated side by side so their sums overlap.
    #[inline(always)]
    fn row_dots(&self, g: usize, i: usize, orow: &mut [f32]) {
        for (c, part) in orow.chunks_mut(16).enumerate() {
            self.dots_from::<16>(g, i, c * 16, part);
        }
    }

    /// Entries `j0 .. j0 + part.len()` (at most `W`) of row `i` of block `g`, into `part`:
    /// `W` accumulators, the lanes past the row reading row `j0` of `b` and dropped.
    #[inline(always)]
    fn dots_from<const W: usize>(&self, g: usize, i: usize, j0: usize, part: &mut [f32]) {
        let (k, bc, n) = (self.k, self.b.cols, part.len());
        let bg = &self.b.data[g * self.b.block..];
        let rows: [&[f32]; W] = std::array::from_fn(|q| {
            let j = j0 + if q < n { q } else { 0 };
            &bg[j * bc..j * bc + k]
        });
        let mut acc = [0.0f32; W];
        acc[..n].copy_from_slice(part);
        for kk in 0..k {
            let av = self.a.at(g, i, kk);
            for (x, r) in acc.iter_mut().zip(&rows) {
                *x += av * r[kk];
            }
        }
        part.copy_from_slice(&acc[..n]);
    }
}

impl Tape<'_> {
    /// Per-graph product `op(a_g) · op(b_g)` over `groups` graphs: `a` stacks `groups` blocks
    /// of `a.rows()/groups` rows, `b` likewise; the output stacks the `groups` products.
    /// The operator application `A_g · B̄_g` (`Eq. (graph_transition)`) is
    /// `batched_matmul(a, false, b_bar, false, G)` with `a: (G·N) × N`, `b_bar: (G·N) × d`;
    /// `U_g Diag(s) U_gᵀ` is `batched_matmul(u_scaled, false, u, true, G)`.
    pub fn batched_matmul(
        &mut self,
        a: Var,
        ta: bool,
        b: Var,
        tb: bool,
        groups: usize,
    ) -> Result<Var> {
        self.check("batched_matmul", a)?;
        self.check("batched_matmul", b)?;
        if groups == 0 || !a.rows().is_multiple_of(groups) || !b.rows().is_multiple_of(groups) {
            return Err(TensorError::Invalid {
                op: "batched_matmul",
                reason: format!(
                    "{} and {} do not split into {groups} equal blocks",
                    a.shp(),
                    b.shp()
                ),
            });
        }
        let (ar, ac) = (a.rows() / groups, a.cols());
        let (br, bc) = (b.rows() / groups, b.cols());
        let (m, k1) = if ta { (ac, ar) } else { (ar, ac) };
        let (k2, n) = if tb { (bc, br) } else { (br, bc) };
        if k1 != k2 {
            return Err(TensorError::ShapeMismatch {
                op: "batched_matmul (per-graph blocks)",
                lhs: crate::error::Shape(ar, ac),
                rhs: crate::error::Shape(br, bc),
            });
        }
        let mut out = self.take(groups * m * n);
        out.fill(0.0);
        kernels::simd(BlockProducts {
            out: &mut out,
            a: BlockOperand {
                data: self.val(a.idx()),
                block: ar * ac,
                cols: ac,
                t: ta,
            },
            b: BlockOperand {
                data: self.val(b.idx()),
                block: br * bc,
                cols: bc,
                t: tb,
            },
            m,
            k: k1,
            n,
        });
        let ng = self.needs(a) || self.needs(b);
        let op = Op::BatchedMatMul {
            a: a.idx(),
            b: b.idx(),
            ta,
            tb,
            groups,
        };
        Ok(self.push(groups * m, n, out, Vec::new(), op, ng))
    }

    /// Block-diagonal embedding: `x` is `(G·n) × 1`; the output is `(G·n) × n` whose block `g`
    /// is `Diag(x_g)` (the `Diag(d)` term of `Eq. (structured_operator)`).
    pub fn block_diag(&mut self, x: Var, n: usize) -> Result<Var> {
        self.check("block_diag", x)?;
        if x.cols() != 1 || n == 0 || !x.rows().is_multiple_of(n) {
            return Err(TensorError::Invalid {
                op: "block_diag",
                reason: format!("expected a [G*{n} x 1] column, got {}", x.shp()),
            });
        }
        let rows = x.rows();
        let mut out = self.take(rows * n);
        out.fill(0.0);
        {
            let xv = self.val(x.idx());
            for r in 0..rows {
                out[r * n + r % n] = xv[r];
            }
        }
        let ng = self.needs(x);
        Ok(self.push(rows, n, out, Vec::new(), Op::BlockDiag { x: x.idx() }, ng))
    }

    /// Thin QR of each graph's `n × r` block by modified Gram–Schmidt, returning `Q` with the
    /// same packed shape (`U_m = qr(Ũ_m)`): the first `min(r, n)` columns of each block are
    /// orthonormal, columns beyond the effective rank `min(r, n)` are zero. R's diagonal is
    /// kept away from zero by `QR_EPS` (1e-6). Differentiable.
    pub fn thin_qr(&mut self, x: Var, n: usize) -> Result<Var> {
        self.check("thin_qr", x)?;
        if n == 0 || !x.rows().is_multiple_of(n) {
            return Err(TensorError::Invalid {
                op: "thin_qr",
                reason: format!("{} does not split into blocks of {n} rows", x.shp()),
            });
        }
        let (rows, r) = x.shape();
        let groups = rows / n;
        let eff = r.min(n);
        let ng = self.needs(x);
        let mut out = self.take(rows * r);
        // aux per graph: projection coefficients c[j][k] (r × r) and residual norms (r).
        let mut aux = self.take(groups * (r * r + r));
        out.copy_from_slice(self.val(x.idx()));
        for gi in 0..groups {
            let q = &mut out[gi * n * r..(gi + 1) * n * r];
            let st = &mut aux[gi * (r * r + r)..(gi + 1) * (r * r + r)];
            let (cs, norms) = st.split_at_mut(r * r);
            for k in 0..r {
                if k >= eff {
                    for i in 0..n {
                        q[i * r + k] = 0.0;
                    }
                    norms[k] = 0.0;
                    continue;
                }
                for j in 0..k {
                    let c: f32 = (0..n).map(|i| q[i * r + j] * q[i * r + k]).sum();
                    cs[j * r + k] = c;
                    for i in 0..n {
                        q[i * r + k] -= c * q[i * r + j];
                    }
                }
                let sq: f32 = (0..n).map(|i| q[i * r + k] * q[i * r + k]).sum();
                let nk = (sq + QR_EPS * QR_EPS).sqrt();
                norms[k] = nk;
                for i in 0..n {
                    q[i * r + k] /= nk;
                }
            }
        }
        Ok(self.push(rows, r, out, aux, Op::ThinQr { x: x.idx(), n }, ng))
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn backward_batched_matmul(
    ctx: &mut Ctx<'_>,
    g: &[f32],
    a: usize,
    b: usize,
    ta: bool,
    tb: bool,
    groups: usize,
) {
    let (ar, ac) = (ctx.nodes[a].rows / groups, ctx.nodes[a].cols);
    let (br, bc) = (ctx.nodes[b].rows / groups, ctx.nodes[b].cols);
    let (m, k) = if ta { (ac, ar) } else { (ar, ac) };
    let n = if tb { br } else { bc };
    let op_a = BlockOperand {
        data: ctx.val(a),
        block: ar * ac,
        cols: ac,
        t: ta,
    };
    let op_b = BlockOperand {
        data: ctx.val(b),
        block: br * bc,
        cols: bc,
        t: tb,
    };
    let op_g = |t: bool| BlockOperand {
        data: g,
        block: m * n,
        cols: n,
        t,
    };
    if ctx.needs(a) {
        let out = ctx.grad(a);
        kernels::simd(if ta {
            // d a_g (k × m) = op(b_g) · g_gᵀ
            BlockProducts {
                out,
                a: op_b,
                b: op_g(true),
                m: k,
                k: n,
                n: m,
            }
        } else {
            // d a_g (m × k) = g_g · op(b_g)ᵀ
            let b = BlockOperand { t: !tb, ..op_b };
            BlockProducts {
                out,
                a: op_g(false),
                b,
                m,
                k: n,
                n: k,
            }
        });
    }
    if ctx.needs(b) {
        let out = ctx.grad(b);
        kernels::simd(if tb {
            // d b_g (n × k) = g_gᵀ · op(a_g)
            BlockProducts {
                out,
                a: op_g(true),
                b: op_a,
                m: n,
                k: m,
                n: k,
            }
        } else {
            // d b_g (k × n) = op(a_g)ᵀ · g_g
            let a = BlockOperand { t: !ta, ..op_a };
            BlockProducts {
                out,
                a,
                b: op_g(false),
                m: k,
                k: m,
                n,
            }
        });
    }
}

pub(crate) fn backward_block_diag(ctx: &mut Ctx<'_>, node: &Node, g: &[f32], x: usize) {
    if !ctx.needs(x) {
        return;
    }
    let n = node.cols;
    for (r, o) in ctx.grad(x).iter_mut().enumerate() {
        *o += g[r * n + r % n];
    }
}

pub(crate) fn backward_thin_qr(
    ctx: &mut Ctx<'_>,
    node: &Node,
    i: usize,
    g: &[f32],
    x: usize,
    n: usize,
) {
    if !ctx.needs(x) {
        return;
    }
    let (rows, r) = (node.rows, node.cols);
    let groups = rows / n;
    let eff = r.min(n);
    let q_all = ctx.val(i);
    let mut gq = ctx.scratch(n * r);
    let mut gv = ctx.scratch(n);
    let mut v = ctx.scratch(n);
    let gx = ctx.grad(x);
    for gi in 0..groups {
        let q = &q_all[gi * n * r..(gi + 1) * n * r];
        let st = &node.aux[gi * (r * r + r)..(gi + 1) * (r * r + r)];
        let (cs, norms) = st.split_at(r * r);
        gq.copy_from_slice(&g[gi * n * r..(gi + 1) * n * r]);
        let gxb = &mut gx[gi * n * r..(gi + 1) * n * r];
        for k in (0..eff).rev() {
            let nk = norms[k];
            // q_k = v/‖v‖ₑ: gv = (gq − q (q·gq)) / nk.
            let dot: f32 = (0..n).map(|t| q[t * r + k] * gq[t * r + k]).sum();
            for t in 0..n {
                gv[t] = (gq[t * r + k] - q[t * r + k] * dot) / nk;
                v[t] = q[t * r + k] * nk;
            }
            for j in (0..k).rev() {
                let c = cs[j * r + k];
                // v⁽ʲ⁾ = v⁽ʲ⁺¹⁾ + c q_j, then back through v⁽ʲ⁺¹⁾ = v⁽ʲ⁾ − (q_j·v⁽ʲ⁾) q_j.
                for t in 0..n {
                    v[t] += c * q[t * r + j];
                }
                let a: f32 = (0..n).map(|t| q[t * r + j] * gv[t]).sum();
                for t in 0..n {
                    gq[t * r + j] += -c * gv[t] - a * v[t];
                    gv[t] -= a * q[t * r + j];
                }
            }
            for t in 0..n {
                gxb[t * r + k] += gv[t];
            }
        }
    }
    ctx.give(gq);
    ctx.give(gv);
    ctx.give(v);
}

#[cfg(test)]
mod tests {
    use crate::testutil::{assert_grads, rand_t};
    use crate::{ParamStore, Tape, Tensor, Workspace};

    #[test]
    fn batched_matmul_gradients_and_values() {
        // 3 graphs of 4 nodes: A_g (4 × 4) times B_g (4 × 5).
        let a = rand_t(12, 4, -1.0, 1.0, 1);
        let b = rand_t(12, 5, -1.0, 1.0, 2);
        assert_grads(&[a.clone(), b.clone()], |t, v| {
            t.batched_matmul(v[0], false, v[1], false, 3)
        });
        // U_g Uᵀ_g with U_g 4 × 2; Uᵀ_g B_g (2 × 5); Aᵀ_g Bᵀ-style combinations.
        let u = rand_t(12, 2, -1.0, 1.0, 3);
        assert_grads(std::slice::from_ref(&u), |t, v| {
            t.batched_matmul(v[0], false, v[0], true, 3)
        });
        assert_grads(&[u.clone(), b.clone()], |t, v| {
            t.batched_matmul(v[0], true, v[1], false, 3)
        });
        let c = rand_t(15, 4, -1.0, 1.0, 4);
        assert_grads(&[a.clone(), c], |t, v| {
            t.batched_matmul(v[0], true, v[1], true, 3)
        });
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let (va, vb) = (t.constant(&a), t.constant(&b));
        let y = t.batched_matmul(va, false, vb, false, 3).unwrap();
        for g in 0..3 {
            for i in 0..4 {
                for j in 0..5 {
                    let want: f32 = (0..4)
                        .map(|k| a.get(g * 4 + i, k).unwrap() * b.get(g * 4 + k, j).unwrap())
                        .sum();
                    assert!((t.value(y)[(g * 4 + i) * 5 + j] - want).abs() < 1e-5);
                }
            }
        }
        assert!(t.batched_matmul(va, false, vb, false, 5).is_err());
    }

    /// The naive triple loop `o += a·b` over `kk` in order that [`super::BlockProducts`]
    /// must reproduce bit for bit.
    #[allow(clippy::too_many_arguments)]
    fn naive_block(
        out: &mut [f32],
        a: &[f32],
        ac: usize,
        ta: bool,
        b: &[f32],
        bc: usize,
        tb: bool,
        (m, k, n): (usize, usize, usize),
    ) {
        for i in 0..m {
            for j in 0..n {
                for kk in 0..k {
                    let av = if ta { a[kk * ac + i] } else { a[i * ac + kk] };
                    let bv = if tb { b[j * bc + kk] } else { b[kk * bc + j] };
                    out[i * n + j] += av * bv;
                }
            }
        }
    }

    #[test]
    fn block_products_match_the_naive_loop_bit_for_bit() {
        use super::{BlockOperand, BlockProducts};
        let groups = 3;
        for (m, k, n) in [
            (4, 4, 130),
            (6, 5, 3),
            (3, 70, 7),
            (5, 2, 64),
            (9, 9, 128),
            (7, 64, 7),
            (4, 9, 21),
        ] {
            for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
                let (ar, ac) = if ta { (k, m) } else { (m, k) };
                let (br, bc) = if tb { (n, k) } else { (k, n) };
                let a = rand_t(groups * ar, ac, -1.0, 1.0, 5);
                let b = rand_t(groups * br, bc, -1.0, 1.0, 6);
                let init = rand_t(groups * m, n, -1.0, 1.0, 7);
                let mut want = init.data().to_vec();
                for g in 0..groups {
                    naive_block(
                        &mut want[g * m * n..(g + 1) * m * n],
                        &a.data()[g * ar * ac..],
                        ac,
                        ta,
                        &b.data()[g * br * bc..],
                        bc,
                        tb,
                        (m, k, n),
                    );
                }
                let mut got = init.data().to_vec();
                let op = |data, block, cols, t| BlockOperand {
                    data,
                    block,
                    cols,
                    t,
                };
                crate::kernels::simd(BlockProducts {
                    out: &mut got,
                    a: op(a.data(), ar * ac, ac, ta),
                    b: op(b.data(), br * bc, bc, tb),
                    m,
                    k,
                    n,
                });
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "{m}x{k}x{n} ta {ta} tb {tb}");
            }
        }
    }

    #[test]
    fn block_diag_gradient_and_layout() {
        let d = rand_t(6, 1, -1.0, 1.0, 5);
        assert_grads(std::slice::from_ref(&d), |t, v| t.block_diag(v[0], 3));
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let v = t.constant(&Tensor::from_vec(4, 1, vec![1.0, 2.0, 3.0, 4.0]).unwrap());
        let y = t.block_diag(v, 2).unwrap();
        assert_eq!(t.value(y), &[1.0, 0.0, 0.0, 2.0, 3.0, 0.0, 0.0, 4.0]);
    }

    #[test]
    fn thin_qr_is_orthonormal_and_reconstructs() {
        let x = rand_t(3 * 4, 2, -1.0, 1.0, 6);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let v = t.constant(&x);
        let q = t.thin_qr(v, 4).unwrap();
        let qv = t.value(q);
        for g in 0..3 {
            for a in 0..2 {
                for b in 0..2 {
                    let dot: f32 = (0..4)
                        .map(|i| qv[(g * 4 + i) * 2 + a] * qv[(g * 4 + i) * 2 + b])
                        .sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-5, "QᵀQ[{a},{b}] = {dot}");
                }
            }
            // The first column of Q is the first input column normalized (positive R₀₀).
            let n0: f32 = (0..4)
                .map(|i| x.get(g * 4 + i, 0).unwrap().powi(2))
                .sum::<f32>()
                .sqrt();
            for i in 0..4 {
                assert!((qv[(g * 4 + i) * 2] - x.get(g * 4 + i, 0).unwrap() / n0).abs() < 1e-5);
            }
        }
        // Rank above the block height: the extra columns are zero.
        let wide = rand_t(2 * 2, 3, -1.0, 1.0, 7);
        let v = t.constant(&wide);
        let q = t.thin_qr(v, 2).unwrap();
        let qv = t.value(q);
        assert!((0..4).all(|r| qv[r * 3 + 2] == 0.0));
        assert!(t.thin_qr(v, 3).is_err());
    }

    #[test]
    fn thin_qr_gradients() {
        // 2 graphs, N = 4, r = 2 (the reference configuration) and r = 3; also r > N.
        let x = rand_t(8, 2, -1.0, 1.0, 8);
        assert_grads(std::slice::from_ref(&x), |t, v| t.thin_qr(v[0], 4));
        let x3 = rand_t(8, 3, -1.0, 1.0, 9);
        assert_grads(std::slice::from_ref(&x3), |t, v| t.thin_qr(v[0], 4));
        let wide = rand_t(4, 3, -1.0, 1.0, 10);
        assert_grads(std::slice::from_ref(&wide), |t, v| t.thin_qr(v[0], 2));
    }
}
