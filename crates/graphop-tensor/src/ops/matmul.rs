//! Matrix products through faer: plain (with transposes), Linear with bias, and the fused
//! Linear → LayerNorm → Mish block of every hidden MLP layer.

use super::Op;
use crate::error::{Result, TensorError};
use crate::kernels;
use crate::tape::{Ctx, Node, Tape, Var};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// Epsilon of every layer norm (the PyTorch default).
pub const LAYER_NORM_EPS: f32 = 1e-5;

/// A row-major view, transposed on request (free).
fn view(data: &[f32], rows: usize, cols: usize, t: bool) -> MatRef<'_, f32> {
    let m = MatRef::from_row_major_slice(data, rows, cols);
    if t { m.transpose() } else { m }
}

fn view_mut(data: &mut [f32], rows: usize, cols: usize, t: bool) -> MatMut<'_, f32> {
    let m = MatMut::from_row_major_slice_mut(data, rows, cols);
    if t { m.transpose_mut() } else { m }
}

fn accum(fresh: bool) -> Accum {
    if fresh { Accum::Replace } else { Accum::Add }
}

/// `dst (+)= op(a)·op(b)` on row-major slices.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    dst: &mut [f32],
    dst_t: bool,
    replace: bool,
    a: &[f32],
    a_shape: (usize, usize),
    ta: bool,
    b: &[f32],
    b_shape: (usize, usize),
    tb: bool,
    par: Par,
) {
    let av = view(a, a_shape.0, a_shape.1, ta);
    let bv = view(b, b_shape.0, b_shape.1, tb);
    let (m, n) = (av.nrows(), bv.ncols());
    let (dr, dc) = if dst_t { (n, m) } else { (m, n) };
    let dv = view_mut(dst, dr, dc, dst_t);
    crate::profile::product(|| matmul(dv, accum(replace), av, bv, 1.0f32, par));
}

/// `out[row] += bias` for every row.
struct AddBiasRows<'a> {
    out: &'a mut [f32],
    bias: &'a [f32],
}

impl kernels::Kernel for AddBiasRows<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let cols = self.bias.len();
        if cols == 0 {
            return;
        }
        for row in self.out.chunks_exact_mut(cols) {
            for (o, &b) in row.iter_mut().zip(self.bias) {
                *o += b;
            }
        }
    }
}

/// `y ← x·w (+ b)`: the product, then the bias added to every row.
fn affine_product(
    y: &mut [f32],
    x: &[f32],
    x_shape: (usize, usize),
    w: &[f32],
    w_shape: (usize, usize),
    b: Option<&[f32]>,
    par: Par,
) {
    gemm(y, false, true, x, x_shape, false, w, w_shape, false, par);
    if let Some(bias) = b {
        kernels::simd(AddBiasRows { out: y, bias });
    }
}

/// `dst += Σ_rows g` (bias gradients).
struct ColSums<'a> {
    dst: &'a mut [f32],
    g: &'a [f32],
}

impl kernels::Kernel for ColSums<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let cols = self.dst.len();
        if cols == 0 {
            return;
        }
        for row in self.g.chunks_exact(cols) {
            for (d, &v) in self.dst.iter_mut().zip(row) {
                *d += v;
            }
        }
    }
}

fn col_sums_into(dst: &mut [f32], g: &[f32]) {
    kernels::simd(ColSums { dst, g });
}

/// Rows of one panel of the fused block's forward: its product, then its normalization
/// while the panel's `rows × out` result is still in L2.
const LN_PANEL_ROWS: usize = 128;

/// Rows whose layer-norm statistics are computed together: the reductions of different
/// rows are independent dependency chains that the CPU overlaps.
const LN_BLOCK_ROWS: usize = 8;

/// Adds the bias (if any) to each row of `y` (`cols` wide), layer-normalizes it and applies
/// the affine map and Mish, sweeping each block of [`LN_BLOCK_ROWS`] rows while it sits in
/// L1: (1) `y += b` and the row sums, (2) the squared deviations from the mean (two-pass
/// variance: no cancellation), (3) `x̂ = y·rstd − mean·rstd`, `u = x̂·γ + β`, `mish(u)`.
/// Without `save`, the result replaces `y`. With `save = (out, rstd)`, `y` keeps `x̂`, `out`
/// receives the activation and `rstd` the reciprocal standard deviation of each row (the
/// backward recomputes `mish'(u)` from `x̂`).
struct LnMishForward<'a> {
    y: &'a mut [f32],
    cols: usize,
    bias: Option<&'a [f32]>,
    gamma: &'a [f32],
    beta: &'a [f32],
    save: Option<(&'a mut [f32], &'a mut [f32])>,
}

/// Steps (1) and (2) of [`LnMishForward`] on one block: the bias, then the mean and `rstd`
/// of each row. A whole block of rows a whole number of vectors wide runs its
/// [`LN_BLOCK_ROWS`] row sums side by side (independent dependency chains, each summed in
/// the same order as [`kernels::add_and_sum`] and [`kernels::sq_dev_sum`], so the
/// statistics are the same bits either way).
#[inline(always)]
fn ln_block_stats<S: pulp::Simd>(
    simd: S,
    yb: &mut [f32],
    cols: usize,
    bias: Option<&[f32]>,
    mean: &mut [f32; LN_BLOCK_ROWS],
    rstd: &mut [f32; LN_BLOCK_ROWS],
) {
    let inv_n = 1.0 / cols as f32;
    let lanes = std::mem::size_of::<S::f32s>() / std::mem::size_of::<f32>();
    if S::IS_SCALAR || yb.len() != LN_BLOCK_ROWS * cols || !cols.is_multiple_of(lanes) {
        for (row, m) in yb.chunks_exact_mut(cols).zip(mean.iter_mut()) {
            *m = kernels::add_and_sum(simd, row, bias) * inv_n;
        }
        for ((row, &m), r) in yb.chunks_exact(cols).zip(mean.iter()).zip(rstd.iter_mut()) {
            let var = kernels::sq_dev_sum(simd, row, m) * inv_n;
            *r = 1.0 / (var + LAYER_NORM_EPS).sqrt();
        }
        return;
    }
    let per_row = cols / lanes;
    let (v, _) = S::as_mut_simd_f32s(yb);
    let mut acc = [simd.splat_f32s(0.0); LN_BLOCK_ROWS];
    if let Some(bias) = bias {
        let (bv, _) = S::as_simd_f32s(&bias[..cols]);
        for (j, &b) in bv.iter().enumerate() {
            for (r, a) in acc.iter_mut().enumerate() {
                let x = simd.add_f32s(v[r * per_row + j], b);
                v[r * per_row + j] = x;
                *a = simd.add_f32s(*a, x);
            }
        }
    } else {
        for j in 0..per_row {
            for (r, a) in acc.iter_mut().enumerate() {
                *a = simd.add_f32s(*a, v[r * per_row + j]);
            }
        }
    }
    let mut mv = acc;
    for ((m, a), w) in mean.iter_mut().zip(&acc).zip(mv.iter_mut()) {
        *m = simd.reduce_sum_f32s(*a) * inv_n;
        *w = simd.splat_f32s(*m);
    }
    let mut acc = [simd.splat_f32s(0.0); LN_BLOCK_ROWS];
    for j in 0..per_row {
        for (r, a) in acc.iter_mut().enumerate() {
            let d = simd.sub_f32s(v[r * per_row + j], mv[r]);
            *a = simd.mul_add_f32s(d, d, *a);
        }
    }
    for (r, a) in rstd.iter_mut().zip(&acc) {
        let var = simd.reduce_sum_f32s(*a) * inv_n;
        *r = 1.0 / (var + LAYER_NORM_EPS).sqrt();
    }
}

impl kernels::Kernel for LnMishForward<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, simd: S) {
        let cols = self.cols;
        let (gamma, beta) = (&self.gamma[..cols], &self.beta[..cols]);
        let block = LN_BLOCK_ROWS * cols;
        let mut mean = [0.0f32; LN_BLOCK_ROWS];
        let mut rs = [0.0f32; LN_BLOCK_ROWS];
        match self.save {
            None => {
                for yb in self.y.chunks_mut(block) {
                    ln_block_stats(simd, yb, cols, self.bias, &mut mean, &mut rs);
                    for ((row, &m), &r) in yb.chunks_exact_mut(cols).zip(&mean).zip(&rs) {
                        kernels::ln_mish_row(simd, row, m, r, gamma, beta);
                    }
                }
            }
            Some((out, rstd)) => {
                for ((yb, ob), rb) in self
                    .y
                    .chunks_mut(block)
                    .zip(out.chunks_mut(block))
                    .zip(rstd.chunks_mut(LN_BLOCK_ROWS))
                {
                    ln_block_stats(simd, yb, cols, self.bias, &mut mean, &mut rs);
                    for ((((row, o), &m), &r), rsave) in yb
                        .chunks_exact_mut(cols)
                        .zip(ob.chunks_exact_mut(cols))
                        .zip(&mean)
                        .zip(&rs)
                        .zip(rb.iter_mut())
                    {
                        kernels::ln_mish_row_save(simd, row, o, m, r, gamma, beta);
                        *rsave = r;
                    }
                }
            }
        }
    }
}

/// Backward of the normalization and Mish: from the output gradient `g`, writes the gradient
/// of the pre-normalization activations into `gy` and accumulates dγ, dβ. `mish'(u)` is
/// recomputed row by row from `x̂`, `γ`, `β` into the one-row scratch `dm`.
struct LnMishBackward<'a> {
    g: &'a [f32],
    xh: &'a [f32],
    dm: &'a mut [f32],
    rstd: &'a [f32],
    gamma: &'a [f32],
    beta: &'a [f32],
    gy: &'a mut [f32],
    ggam: &'a mut [f32],
    gbet: &'a mut [f32],
    gbias: &'a mut [f32],
}

/// Step (1) of [`LnMishBackward`] on one row: `out ← ĝ = (g ⊙ mish'(u)) ⊙ γ`,
/// `dγ += (g ⊙ mish'(u)) ⊙ x̂`, `dβ += g ⊙ mish'(u)`; returns `(Σ ĝ, Σ ĝ ⊙ x̂)`. Explicit
/// vectors of `S` (see [`kernels::add_and_sum`]).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn ln_mish_back_row<S: pulp::Simd>(
    simd: S,
    out: &mut [f32],
    g: &[f32],
    xh: &[f32],
    dm: &[f32],
    gamma: &[f32],
    ggam: &mut [f32],
    gbet: &mut [f32],
) -> (f32, f32) {
    let n = out.len();
    let (g, xh, dm, gamma) = (&g[..n], &xh[..n], &dm[..n], &gamma[..n]);
    let (ggam, gbet) = (&mut ggam[..n], &mut gbet[..n]);
    let (mut t1, mut t2) = (0.0f32, 0.0f32);
    if !S::IS_SCALAR {
        let (oh, _) = S::as_mut_simd_f32s(out);
        let (gh, _) = S::as_simd_f32s(g);
        let (xv, _) = S::as_simd_f32s(xh);
        let (dh, _) = S::as_simd_f32s(dm);
        let (gmh, _) = S::as_simd_f32s(gamma);
        let (ggh, _) = S::as_mut_simd_f32s(ggam);
        let (gbh, _) = S::as_mut_simd_f32s(gbet);
        let (mut s1, mut s2) = (simd.splat_f32s(0.0), simd.splat_f32s(0.0));
        for ((((((o, &gv), &x), &d), &gm), gg), gb) in oh
            .iter_mut()
            .zip(gh)
            .zip(xv)
            .zip(dh)
            .zip(gmh)
            .zip(ggh.iter_mut())
            .zip(gbh.iter_mut())
        {
            let gu = simd.mul_f32s(gv, d);
            *gg = simd.mul_add_f32s(gu, x, *gg);
            *gb = simd.add_f32s(*gb, gu);
            let ov = simd.mul_f32s(gu, gm);
            *o = ov;
            s1 = simd.add_f32s(s1, ov);
            s2 = simd.mul_add_f32s(ov, x, s2);
        }
        t1 = simd.reduce_sum_f32s(s1);
        t2 = simd.reduce_sum_f32s(s2);
    }
    // The entries not covered by whole vectors (all of them on the portable path).
    let body = if S::IS_SCALAR {
        0
    } else {
        n - S::as_simd_f32s(g).1.len()
    };
    for c in body..n {
        let gu = g[c] * dm[c];
        ggam[c] = kernels::madd::<S>(gu, xh[c], ggam[c]);
        gbet[c] += gu;
        let o = gu * gamma[c];
        out[c] = o;
        t1 += o;
        t2 = kernels::madd::<S>(o, xh[c], t2);
    }
    (t1, t2)
}

/// Step (2) of [`LnMishBackward`] on one row: `out ← rstd·(out − m1 − x̂·m2)`,
/// `gbias += out`. Explicit vectors of `S`: the scalar loop does not vectorize once inlined
/// (LLVM cannot prove `out` and `gbias` apart).
#[inline(always)]
fn ln_mish_back_finish<S: pulp::Simd>(
    simd: S,
    out: &mut [f32],
    xh: &[f32],
    gbias: &mut [f32],
    m1: f32,
    m2: f32,
    rs: f32,
) {
    let n = out.len();
    let (xh, gbias) = (&xh[..n], &mut gbias[..n]);
    let body = if S::IS_SCALAR {
        0
    } else {
        let (oh, _) = S::as_mut_simd_f32s(out);
        let (xv, _) = S::as_simd_f32s(xh);
        let (gh, _) = S::as_mut_simd_f32s(gbias);
        let (m1v, m2v, rsv) = (
            simd.splat_f32s(m1),
            simd.splat_f32s(m2),
            simd.splat_f32s(rs),
        );
        for ((o, &x), gb) in oh.iter_mut().zip(xv).zip(gh.iter_mut()) {
            let t = simd.sub_f32s(*o, m1v);
            let v = simd.mul_f32s(rsv, simd.mul_add_f32s(simd.neg_f32s(x), m2v, t));
            *o = v;
            *gb = simd.add_f32s(*gb, v);
        }
        n - S::as_simd_f32s(xh).1.len()
    };
    for c in body..n {
        let v = rs * kernels::madd::<S>(-xh[c], m2, out[c] - m1);
        out[c] = v;
        gbias[c] += v;
    }
}

impl kernels::Kernel for LnMishBackward<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, simd: S) {
        let cols = self.gamma.len();
        if cols == 0 {
            return;
        }
        let inv_n = 1.0 / cols as f32;
        let (gv, bv, drow) = (self.gamma, &self.beta[..cols], &mut self.dm[..cols]);
        let (ggam, gbet, gbias) = (
            &mut self.ggam[..cols],
            &mut self.gbet[..cols],
            &mut self.gbias[..cols],
        );
        let block = LN_BLOCK_ROWS * cols;
        let mut m = [(0.0f32, 0.0f32); LN_BLOCK_ROWS];
        for (((gb, xb), ob), rb) in self
            .g
            .chunks(block)
            .zip(self.xh.chunks(block))
            .zip(self.gy.chunks_mut(block))
            .zip(self.rstd.chunks(LN_BLOCK_ROWS))
        {
            // (1) mish'(u), ĝ and its two row reductions, for every row of the block.
            for (((grow, xrow), out), mk) in gb
                .chunks_exact(cols)
                .zip(xb.chunks_exact(cols))
                .zip(ob.chunks_exact_mut(cols))
                .zip(m.iter_mut())
            {
                kernels::mish_grad_row(simd, xrow, gv, bv, drow);
                let (s1, s2) = ln_mish_back_row(simd, out, grow, xrow, drow, gv, ggam, gbet);
                *mk = (s1 * inv_n, s2 * inv_n);
            }
            // (2) dy = rstd·(ĝ − mean(ĝ) − x̂·mean(ĝ ⊙ x̂)); the bias gradient sums dy.
            for (((out, xrow), &(m1, m2)), &rs) in ob
                .chunks_exact_mut(cols)
                .zip(xb.chunks_exact(cols))
                .zip(&m)
                .zip(rb)
            {
                ln_mish_back_finish(simd, out, xrow, gbias, m1, m2, rs);
            }
        }
    }
}

/// The parameters of one fused Linear → LayerNorm → Mish block, read as slices (`w` is
/// `in × cols` row-major, the others `cols` long).
pub(crate) struct FusedBlock<'a> {
    pub(crate) w: &'a [f32],
    pub(crate) cols: usize,
    pub(crate) bias: Option<&'a [f32]>,
    pub(crate) gamma: &'a [f32],
    pub(crate) beta: &'a [f32],
}

impl FusedBlock<'_> {
    /// `y ← x·w + b` for `rows` rows of `x`, then the fused normalization and Mish of
    /// [`LnMishForward`] (in place without `save`; see there for what `save` receives).
    /// Sequential products run panel by panel, each panel normalized right after its product
    /// while it is still in cache; a parallel product stays whole.
    pub(crate) fn forward(
        &self,
        y: &mut [f32],
        x: &[f32],
        rows: usize,
        par: Par,
        save: Option<(&mut [f32], &mut [f32])>,
    ) {
        let panel = if matches!(par, Par::Seq) {
            LN_PANEL_ROWS
        } else {
            rows
        };
        self.forward_panels(y, x, rows, panel, par, save);
    }

    /// [`FusedBlock::forward`] with one product for all `rows` (the caller's panel).
    pub(crate) fn forward_whole(&self, y: &mut [f32], x: &[f32], rows: usize, par: Par) {
        self.forward_panels(y, x, rows, rows, par, None);
    }

    /// [`FusedBlock::forward`] in panels of `panel` rows.
    fn forward_panels(
        &self,
        y: &mut [f32],
        x: &[f32],
        rows: usize,
        panel: usize,
        par: Par,
        mut save: Option<(&mut [f32], &mut [f32])>,
    ) {
        let cols = self.cols;
        if rows == 0 || cols == 0 {
            return;
        }
        let k = self.w.len() / cols;
        for r0 in (0..rows).step_by(panel) {
            let r1 = (r0 + panel).min(rows);
            let span = r0 * cols..r1 * cols;
            let yp = &mut y[span.clone()];
            gemm(
                yp,
                false,
                true,
                &x[r0 * k..r1 * k],
                (r1 - r0, k),
                false,
                self.w,
                (k, cols),
                false,
                par,
            );
            let save = save
                .as_mut()
                .map(|(out, rstd)| (&mut out[span.clone()], &mut rstd[r0..r1]));
            kernels::simd(LnMishForward {
                y: yp,
                cols,
                bias: self.bias,
                gamma: self.gamma,
                beta: self.beta,
                save,
            });
        }
    }
}

/// `y ← x·w + b` for `rows` rows of `x` (`w`: `k × cols`, row-major slices).
pub(crate) fn linear_into(
    y: &mut [f32],
    x: &[f32],
    rows: usize,
    w: &[f32],
    cols: usize,
    b: Option<&[f32]>,
    par: Par,
) {
    if rows == 0 || cols == 0 {
        return;
    }
    let k = w.len() / cols;
    affine_product(y, x, (rows, k), w, (k, cols), b, par);
}

impl Tape<'_> {
    /// `a · b`.
    pub fn matmul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_ex(a, false, b, false)
    }

    /// `a · bᵀ`.
    pub fn matmul_nt(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_ex(a, false, b, true)
    }

    /// `aᵀ · b`.
    pub fn matmul_tn(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_ex(a, true, b, false)
    }

    /// `op(a) · op(b)` where `op` transposes when the flag is set.
    pub fn matmul_ex(&mut self, a: Var, ta: bool, b: Var, tb: bool) -> Result<Var> {
        self.check("matmul", a)?;
        self.check("matmul", b)?;
        let (m, k1) = if ta { (a.cols(), a.rows()) } else { a.shape() };
        let (k2, n) = if tb { (b.cols(), b.rows()) } else { b.shape() };
        if k1 != k2 {
            return Err(TensorError::ShapeMismatch {
                op: "matmul",
                lhs: a.shp(),
                rhs: b.shp(),
            });
        }
        let mut out = self.take(m * n);
        let par = self.ws.par;
        gemm(
            &mut out,
            false,
            true,
            self.val(a.idx()),
            a.shape(),
            ta,
            self.val(b.idx()),
            b.shape(),
            tb,
            par,
        );
        let ng = self.needs(a) || self.needs(b);
        let op = Op::MatMul {
            a: a.idx(),
            b: b.idx(),
            ta,
            tb,
        };
        Ok(self.push(m, n, out, Vec::new(), op, ng))
    }

    /// `x · w + b` with `x: n × in`, `w: in × out`, `b: 1 × out` (optional).
    pub fn linear(&mut self, x: Var, w: Var, b: Option<Var>) -> Result<Var> {
        self.check_linear("linear", x, w, b)?;
        let (rows, cols) = (x.rows(), w.cols());
        let mut out = self.take(rows * cols);
        let par = self.ws.par;
        let (xv, wv) = (self.val(x.idx()), self.val(w.idx()));
        let bv = b.map(|b| self.val(b.idx()));
        affine_product(&mut out, xv, x.shape(), wv, w.shape(), bv, par);
        let ng = self.needs(x) || self.needs(w) || b.is_some_and(|b| self.needs(b));
        let op = Op::Linear {
            x: x.idx(),
            w: w.idx(),
            b: b.map(Var::idx),
        };
        Ok(self.push(rows, cols, out, Vec::new(), op, ng))
    }

    /// The fused hidden block `mish(LayerNorm(x·w + b)·γ + β)` (TD-MPC2's `NormedLinear`);
    /// `γ`, `β` are `1 × out` and optional (identity affine when absent).
    pub fn linear_ln_mish(
        &mut self,
        x: Var,
        w: Var,
        b: Option<Var>,
        gamma: Option<Var>,
        beta: Option<Var>,
    ) -> Result<Var> {
        self.check_linear("linear_ln_mish", x, w, b)?;
        for v in [gamma, beta].into_iter().flatten() {
            self.check("linear_ln_mish", v)?;
            if v.shape() != (1, w.cols()) {
                return Err(TensorError::ShapeMismatch {
                    op: "linear_ln_mish (affine)",
                    lhs: v.shp(),
                    rhs: w.shp(),
                });
            }
        }
        let (rows, cols) = (x.rows(), w.cols());
        let rc = rows * cols;
        let par = self.ws.par;
        let ng = [Some(x), Some(w), b, gamma, beta]
            .into_iter()
            .flatten()
            .any(|v| self.needs(v));
        // Absent affine parameters act as ones / zeros (an absent bias is no bias).
        let mut defaults = self.take(2 * cols);
        defaults[..cols].fill(0.0);
        defaults[cols..].fill(1.0);
        let mut out = self.take(rc);
        let mut aux = if ng { self.take(rc + rows) } else { Vec::new() };
        if cols > 0 && rows > 0 {
            let (zeros, ones) = defaults.split_at(cols);
            let bv = b.map(|b| self.val(b.idx()));
            let gv = gamma.map_or(ones, |g| self.val(g.idx()));
            let be = beta.map_or(zeros, |g| self.val(g.idx()));
            let (xv, wv) = (self.val(x.idx()), self.val(w.idx()));
            let save = if ng {
                let (xh, rstd) = aux.split_at_mut(rc);
                Some((xh, &mut out[..], rstd))
            } else {
                None
            };
            let block = FusedBlock {
                w: wv,
                cols,
                bias: bv,
                gamma: gv,
                beta: be,
            };
            match save {
                Some((xh, out, rstd)) => {
                    block.forward(xh, xv, rows, par, Some((out, rstd)));
                }
                None => block.forward(&mut out, xv, rows, par, None),
            }
        }
        self.ws.pool.give(defaults);
        if !ng {
            return Ok(self.push(rows, cols, out, Vec::new(), Op::Constant, false));
        }
        let op = Op::LinearLnMish {
            x: x.idx(),
            w: w.idx(),
            b: b.map(Var::idx),
            gamma: gamma.map(Var::idx),
            beta: beta.map(Var::idx),
        };
        Ok(self.push(rows, cols, out, aux, op, true))
    }

    fn check_linear(&self, op: &'static str, x: Var, w: Var, b: Option<Var>) -> Result<()> {
        self.check(op, x)?;
        self.check(op, w)?;
        if x.cols() != w.rows() {
            return Err(TensorError::ShapeMismatch {
                op,
                lhs: x.shp(),
                rhs: w.shp(),
            });
        }
        if let Some(b) = b {
            self.check(op, b)?;
            if b.shape() != (1, w.cols()) {
                return Err(TensorError::ShapeMismatch {
                    op,
                    lhs: b.shp(),
                    rhs: w.shp(),
                });
            }
        }
        Ok(())
    }
}

pub(crate) fn backward_matmul(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    a: usize,
    b: usize,
    ta: bool,
    tb: bool,
) {
    let par = ctx.par;
    let sa = (ctx.nodes[a].rows, ctx.nodes[a].cols);
    let sb = (ctx.nodes[b].rows, ctx.nodes[b].cols);
    let sg = (node.rows, node.cols);
    let (av, bv) = (ctx.val(a), ctx.val(b));
    if ctx.needs(a) {
        // d op(a) = g · op(b)ᵀ, written through a transposed view when `ta`.
        let (ga, fresh) = ctx.grad_fresh(a, false);
        gemm(ga, ta, fresh, g, sg, false, bv, sb, !tb, par);
    }
    if ctx.needs(b) {
        // d op(b) = op(a)ᵀ · g.
        let (gb, fresh) = ctx.grad_fresh(b, false);
        gemm(gb, tb, fresh, av, sa, !ta, g, sg, false, par);
    }
}

pub(crate) fn backward_linear(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    w: usize,
    b: Option<usize>,
) {
    linear_backward_from(ctx, node, g, x, w, b);
}

/// Shared tail of Linear backward: `dx += g·wᵀ`, `dw += xᵀ·g`, `db += Σ_rows g`.
fn linear_backward_from(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    w: usize,
    b: Option<usize>,
) {
    let par = ctx.par;
    let sx = (ctx.nodes[x].rows, ctx.nodes[x].cols);
    let sw = (ctx.nodes[w].rows, ctx.nodes[w].cols);
    let sg = (node.rows, node.cols);
    let (xv, wv) = (ctx.val(x), ctx.val(w));
    if let Some(b) = b
        && ctx.needs(b)
    {
        col_sums_into(ctx.grad(b), g);
    }
    if ctx.needs(w) {
        let (gw, fresh) = ctx.grad_fresh(w, false);
        gemm(gw, false, fresh, xv, sx, true, g, sg, false, par);
    }
    if ctx.needs(x) {
        let (gx, fresh) = ctx.grad_fresh(x, false);
        gemm(gx, false, fresh, g, sg, false, wv, sw, true, par);
    }
}

/// Backward of the fused block, panel by panel as in its forward (whole when the products
/// are parallel): each panel's pre-normalization gradient `gy` is computed into a panel-sized
/// scratch buffer and consumed by its two products (`dw += x_pᵀ·gy`, `dx_p = gy·wᵀ`) while
/// it is still in cache.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward_linear_ln_mish(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    w: usize,
    b: Option<usize>,
    gamma: Option<usize>,
    beta: Option<usize>,
) {
    let (rows, cols) = (node.rows, node.cols);
    let rc = rows * cols;
    if rc == 0 {
        return;
    }
    let (xh, rstd) = node.aux.split_at(rc);
    let par = ctx.par;
    let k = ctx.nodes[x].cols;
    let (xv, wv) = (ctx.val(x), ctx.val(w));
    let panel = if matches!(par, Par::Seq) {
        LN_PANEL_ROWS.min(rows)
    } else {
        rows
    };
    let mut gy = ctx.scratch(panel * cols);
    // Scratch: γ, β and bias gradients, ones for an absent γ, zeros for an absent β, then
    // one row of mish'(u).
    let mut gaff = ctx.scratch(6 * cols);
    gaff[..3 * cols].fill(0.0);
    gaff[3 * cols..4 * cols].fill(1.0);
    gaff[4 * cols..5 * cols].fill(0.0);
    // Whether the input / weight accumulators are new (then the first write replaces).
    let x_fresh = ctx.needs(x) && ctx.grad_fresh(x, false).1;
    let w_fresh = ctx.needs(w) && ctx.grad_fresh(w, false).1;
    for r0 in (0..rows).step_by(panel) {
        let r1 = (r0 + panel).min(rows);
        let (span, np) = (r0 * cols..r1 * cols, r1 - r0);
        let gyp = &mut gy[..np * cols];
        {
            let (acc, rest) = gaff.split_at_mut(3 * cols);
            let (ones, rest) = rest.split_at_mut(cols);
            let (zeros, dm) = rest.split_at_mut(cols);
            let gv: &[f32] = gamma.map_or(&*ones, |j| ctx.val(j));
            let bv: &[f32] = beta.map_or(&*zeros, |j| ctx.val(j));
            let (ggam, rest) = acc.split_at_mut(cols);
            let (gbet, gbias) = rest.split_at_mut(cols);
            kernels::simd(LnMishBackward {
                g: &g[span.clone()],
                xh: &xh[span.clone()],
                dm,
                rstd: &rstd[r0..r1],
                gamma: &gv[..cols],
                beta: &bv[..cols],
                gy: gyp,
                ggam,
                gbet,
                gbias,
            });
        }
        let xp = &xv[r0 * k..r1 * k];
        if ctx.needs(w) {
            let (gw, _) = ctx.grad_fresh(w, false);
            gemm(
                gw,
                false,
                w_fresh && r0 == 0,
                xp,
                (np, k),
                true,
                gyp,
                (np, cols),
                false,
                par,
            );
        }
        if ctx.needs(x) {
            let (gx, _) = ctx.grad_fresh(x, false);
            gemm(
                &mut gx[r0 * k..r1 * k],
                false,
                x_fresh,
                gyp,
                (np, cols),
                false,
                wv,
                (k, cols),
                true,
                par,
            );
        }
    }
    for (k, j) in [gamma, beta, b].into_iter().enumerate() {
        if let Some(j) = j
            && ctx.needs(j)
        {
            for (o, &v) in ctx.grad(j).iter_mut().zip(&gaff[k * cols..(k + 1) * cols]) {
                *o += v;
            }
        }
    }
    ctx.give(gy);
    ctx.give(gaff);
}

#[cfg(test)]
mod tests {
    use crate::testutil::{assert_grads, rand_t};
    use crate::{Gradients, ParamStore, Tape, Tensor, Workspace};

    #[test]
    fn matmul_gradients_all_transposes() {
        for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
            let a = if ta {
                rand_t(4, 3, -1.0, 1.0, 1)
            } else {
                rand_t(3, 4, -1.0, 1.0, 1)
            };
            let b = if tb {
                rand_t(5, 4, -1.0, 1.0, 2)
            } else {
                rand_t(4, 5, -1.0, 1.0, 2)
            };
            assert_grads(&[a, b], move |t, v| t.matmul_ex(v[0], ta, v[1], tb));
        }
    }

    #[test]
    fn matmul_matches_naive_product() {
        let a = rand_t(3, 4, -1.0, 1.0, 3);
        let b = rand_t(4, 2, -1.0, 1.0, 4);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let (va, vb) = (t.constant(&a), t.constant(&b));
        let c = t.matmul(va, vb).unwrap();
        for i in 0..3 {
            for j in 0..2 {
                let want: f32 = (0..4)
                    .map(|k| a.get(i, k).unwrap() * b.get(k, j).unwrap())
                    .sum();
                assert!((t.value(c)[i * 2 + j] - want).abs() < 1e-5);
            }
        }
        let err = t.matmul(vb, vb).unwrap_err();
        assert_eq!(
            err.to_string(),
            "matmul: shape mismatch between [4 x 2] and [4 x 2]"
        );
    }

    #[test]
    fn linear_and_fused_block_gradients() {
        let x = rand_t(5, 3, -1.0, 1.0, 5);
        let w = rand_t(3, 6, -1.0, 1.0, 6);
        let b = rand_t(1, 6, -0.5, 0.5, 7);
        let g = rand_t(1, 6, 0.5, 1.5, 8);
        let be = rand_t(1, 6, -0.5, 0.5, 9);
        assert_grads(&[x.clone(), w.clone(), b.clone()], |t, v| {
            t.linear(v[0], v[1], Some(v[2]))
        });
        assert_grads(&[x.clone(), w.clone()], |t, v| t.linear(v[0], v[1], None));
        assert_grads(
            &[x.clone(), w.clone(), b.clone(), g.clone(), be.clone()],
            |t, v| t.linear_ln_mish(v[0], v[1], Some(v[2]), Some(v[3]), Some(v[4])),
        );
        assert_grads(&[x.clone(), w], |t, v| {
            t.linear_ln_mish(v[0], v[1], None, None, None)
        });
        // 21 outputs: whole SIMD vectors of the fused kernels plus a remainder; 10 rows span
        // more than one row block.
        let x = rand_t(10, 3, -1.0, 1.0, 15);
        let w = rand_t(3, 21, -1.0, 1.0, 16);
        let b = rand_t(1, 21, -0.5, 0.5, 17);
        let g = rand_t(1, 21, 0.5, 1.5, 18);
        let be = rand_t(1, 21, -0.5, 0.5, 19);
        assert_grads(&[x, w, b, g, be], |t, v| {
            t.linear_ln_mish(v[0], v[1], Some(v[2]), Some(v[3]), Some(v[4]))
        });
    }

    #[test]
    fn fused_block_backward_over_several_panels() {
        // Two whole panels of LN_PANEL_ROWS and a partial one; 70 columns: on AVX-512 a
        // group of four vectors and a scalar tail. Input and weight gradients accumulate
        // across panels.
        let rows = 2 * super::LN_PANEL_ROWS + super::LN_PANEL_ROWS / 2 + 1;
        let x = rand_t(rows, 5, -1.0, 1.0, 20);
        let w = rand_t(5, 70, -1.0, 1.0, 21);
        let b = rand_t(1, 70, -0.5, 0.5, 22);
        let g = rand_t(1, 70, 0.5, 1.5, 23);
        let be = rand_t(1, 70, -0.5, 0.5, 24);
        let seed = rand_t(rows, 70, -1.0, 1.0, 25);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut grads = Gradients::new(&store);
        let run = |ws: &mut Workspace, grads: &mut Gradients, fused: bool| {
            let mut t = Tape::new(&store, ws);
            let v: Vec<_> = [&x, &w, &b, &g, &be]
                .iter()
                .map(|m| t.variable(m))
                .collect();
            // The input is used twice, so its gradient accumulator exists before the block's
            // backward runs (the panels must add, not replace).
            let x2 = t.scale(v[0], 1.0).unwrap();
            let y = if fused {
                t.linear_ln_mish(x2, v[1], Some(v[2]), Some(v[3]), Some(v[4]))
                    .unwrap()
            } else {
                let y = t.linear(x2, v[1], Some(v[2])).unwrap();
                let y = t.layer_norm(y, Some(v[3]), Some(v[4])).unwrap();
                t.mish(y).unwrap()
            };
            let z = t.sum(x2).unwrap();
            let y = t.add(y, z).unwrap();
            t.backward_seeded(y, seed.data(), grads).unwrap();
            v.iter()
                .map(|&vi| t.grad(vi).unwrap().to_vec())
                .collect::<Vec<_>>()
        };
        let gf = run(&mut ws, &mut grads, true);
        let gc = run(&mut ws, &mut grads, false);
        for (name, (a, c)) in ["x", "w", "b", "gamma", "beta"]
            .iter()
            .zip(gf.iter().zip(&gc))
        {
            let scale = c.iter().fold(1.0f32, |m, v| m.max(v.abs()));
            for (p, q) in a.iter().zip(c) {
                assert!((p - q).abs() <= 1e-4 * scale, "d{name}: {p} vs {q}");
            }
        }
    }

    #[test]
    fn fused_block_equals_composition_and_no_grad_path() {
        let x = rand_t(7, 4, -1.0, 1.0, 10);
        let w = rand_t(4, 8, -1.0, 1.0, 11);
        let b = rand_t(1, 8, -0.5, 0.5, 12);
        let g = rand_t(1, 8, 0.5, 1.5, 13);
        let be = rand_t(1, 8, -0.5, 0.5, 14);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut grads = Gradients::new(&store);
        let fused = {
            let mut t = Tape::new(&store, &mut ws);
            let v: Vec<_> = [&x, &w, &b, &g, &be]
                .iter()
                .map(|m| t.variable(m))
                .collect();
            let y = t
                .linear_ln_mish(v[0], v[1], Some(v[2]), Some(v[3]), Some(v[4]))
                .unwrap();
            let y2 = t.linear(v[0], v[1], Some(v[2])).unwrap();
            let y2 = t.layer_norm(y2, Some(v[3]), Some(v[4])).unwrap();
            let y2 = t.mish(y2).unwrap();
            for (p, q) in t.value(y).iter().zip(t.value(y2)) {
                assert!((p - q).abs() < 1e-5, "{p} vs {q}");
            }
            let s = t.sum(y).unwrap();
            t.backward(s, &mut grads).unwrap();
            t.to_tensor(y)
        };
        let mut t = Tape::no_grad(&store, &mut ws);
        let v: Vec<_> = [&x, &w, &b, &g, &be]
            .iter()
            .map(|m| t.constant(m))
            .collect();
        let y = t
            .linear_ln_mish(v[0], v[1], Some(v[2]), Some(v[3]), Some(v[4]))
            .unwrap();
        assert_eq!(t.value(y), fused.data(), "grad and no-grad forward differ");
        let _ = Tensor::zeros(1, 1);
    }
}
