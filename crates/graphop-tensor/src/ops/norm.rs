//! Normalizations: layer norm, softmax and log-softmax over each row, SimNorm (softmax
//! over groups of consecutive columns).

use super::Op;
use super::matmul::LAYER_NORM_EPS;
use crate::error::{Result, TensorError};
use crate::kernels;
use crate::tape::{Ctx, Node, Tape, Var};

/// Softmax of each chunk of `group` consecutive entries, in place, under the best
/// instruction set of the CPU ([`kernels::simd`]): the group maxima are subtracted first, so
/// that the exponentials run as one flat loop over the buffer (vector-wide across groups),
/// then each group is scaled by its sum.
struct SoftmaxGroups<'a> {
    v: &'a mut [f32],
    group: usize,
}

impl kernels::Kernel for SoftmaxGroups<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let Self { v, group } = self;
        for chunk in v.chunks_exact_mut(group) {
            let m = chunk.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            chunk.iter_mut().for_each(|x| *x -= m);
        }
        v.iter_mut().for_each(|x| *x = kernels::exp_k::<S>(*x));
        for chunk in v.chunks_exact_mut(group) {
            let inv = 1.0 / chunk.iter().sum::<f32>();
            chunk.iter_mut().for_each(|x| *x *= inv);
        }
    }
}

fn softmax_groups(v: &mut [f32], group: usize) {
    kernels::simd(SoftmaxGroups { v, group });
}

impl Tape<'_> {
    /// Layer norm over each row, `(x − mean)/sqrt(var + 1e-5)·γ + β`, with optional `1 × cols`
    /// affine parameters.
    pub fn layer_norm(&mut self, x: Var, gamma: Option<Var>, beta: Option<Var>) -> Result<Var> {
        self.check("layer_norm", x)?;
        for v in [gamma, beta].into_iter().flatten() {
            self.check("layer_norm", v)?;
            if v.shape() != (1, x.cols()) {
                return Err(TensorError::ShapeMismatch {
                    op: "layer_norm (affine)",
                    lhs: v.shp(),
                    rhs: x.shp(),
                });
            }
        }
        let (rows, cols) = x.shape();
        let ng = [Some(x), gamma, beta]
            .into_iter()
            .flatten()
            .any(|v| self.needs(v));
        let mut out = self.take(rows * cols);
        let mut aux = if ng {
            self.take(rows * cols + rows)
        } else {
            Vec::new()
        };
        if cols > 0 {
            let xv = self.val(x.idx());
            let gv = gamma.map(|g| self.val(g.idx()));
            let bv = beta.map(|g| self.val(g.idx()));
            let n = cols as f32;
            for r in 0..rows {
                let row = &xv[r * cols..(r + 1) * cols];
                let mean = row.iter().sum::<f32>() / n;
                let var = row.iter().map(|&v| (v - mean) * (v - mean)).sum::<f32>() / n;
                let rstd = 1.0 / (var + LAYER_NORM_EPS).sqrt();
                let o = &mut out[r * cols..(r + 1) * cols];
                for c in 0..cols {
                    let xh = (row[c] - mean) * rstd;
                    o[c] = xh * gv.map_or(1.0, |g| g[c]) + bv.map_or(0.0, |b| b[c]);
                    if ng {
                        aux[r * cols + c] = xh;
                    }
                }
                if ng {
                    aux[rows * cols + r] = rstd;
                }
            }
        }
        let op = Op::LayerNorm {
            x: x.idx(),
            gamma: gamma.map(Var::idx),
            beta: beta.map(Var::idx),
        };
        Ok(self.push(rows, cols, out, aux, op, ng))
    }

    /// Softmax over each row.
    pub fn softmax(&mut self, x: Var) -> Result<Var> {
        self.check("softmax", x)?;
        self.grouped_softmax(x, x.cols().max(1))
    }

    /// SimNorm: softmax over each group of `group` consecutive columns (TD-MPC2 uses 8; a
    /// 64-dim latent is 8 simplices). `cols` must be a multiple of `group`.
    pub fn simnorm(&mut self, x: Var, group: usize) -> Result<Var> {
        self.check("simnorm", x)?;
        if group == 0 || !x.cols().is_multiple_of(group) {
            return Err(TensorError::Invalid {
                op: "simnorm",
                reason: format!(
                    "{} columns are not a multiple of group size {group}",
                    x.cols()
                ),
            });
        }
        self.grouped_softmax(x, group)
    }

    fn grouped_softmax(&mut self, x: Var, group: usize) -> Result<Var> {
        let mut out = self.take(x.len());
        out.copy_from_slice(self.val(x.idx()));
        softmax_groups(&mut out, group);
        let ng = self.needs(x);
        Ok(self.push(
            x.rows(),
            x.cols(),
            out,
            Vec::new(),
            Op::Softmax { x: x.idx(), group },
            ng,
        ))
    }

    /// Log-softmax over each row (stable).
    pub fn log_softmax(&mut self, x: Var) -> Result<Var> {
        self.check("log_softmax", x)?;
        let cols = x.cols();
        let mut out = self.take(x.len());
        out.copy_from_slice(self.val(x.idx()));
        if cols > 0 {
            log_softmax_rows(&mut out, cols);
        }
        let ng = self.needs(x);
        Ok(self.push(
            x.rows(),
            cols,
            out,
            Vec::new(),
            Op::LogSoftmax { x: x.idx() },
            ng,
        ))
    }
}

/// Log-softmax of each row of `cols` entries, in place.
pub(crate) fn log_softmax_rows(v: &mut [f32], cols: usize) {
    for row in v.chunks_exact_mut(cols) {
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let s: f32 = row.iter().map(|&x| kernels::exp(x - m)).sum();
        let lse = m + s.ln();
        row.iter_mut().for_each(|x| *x -= lse);
    }
}

pub(crate) fn backward_layer_norm(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    x: usize,
    gamma: Option<usize>,
    beta: Option<usize>,
) {
    let (rows, cols) = (node.rows, node.cols);
    if cols == 0 {
        return;
    }
    let (xh, rstd) = node.aux.split_at(rows * cols);
    if let Some(j) = beta
        && ctx.needs(j)
    {
        let gb = ctx.grad(j);
        for row in g.chunks_exact(cols) {
            gb.iter_mut().zip(row).for_each(|(o, &v)| *o += v);
        }
    }
    if let Some(j) = gamma
        && ctx.needs(j)
    {
        let gg = ctx.grad(j);
        for (row, xrow) in g.chunks_exact(cols).zip(xh.chunks_exact(cols)) {
            for c in 0..cols {
                gg[c] += row[c] * xrow[c];
            }
        }
    }
    if !ctx.needs(x) {
        return;
    }
    let gv = gamma.map(|j| ctx.val(j));
    let gx = ctx.grad(x);
    let inv_n = 1.0 / cols as f32;
    for r in 0..rows {
        let sl = r * cols..(r + 1) * cols;
        let (grow, xrow) = (&g[sl.clone()], &xh[sl.clone()]);
        let mut s1 = 0.0;
        let mut s2 = 0.0;
        for c in 0..cols {
            let gxh = grow[c] * gv.map_or(1.0, |gm| gm[c]);
            s1 += gxh;
            s2 += gxh * xrow[c];
        }
        let (m1, m2, rs) = (s1 * inv_n, s2 * inv_n, rstd[r]);
        let out = &mut gx[sl];
        for c in 0..cols {
            let gxh = grow[c] * gv.map_or(1.0, |gm| gm[c]);
            out[c] += rs * (gxh - m1 - xrow[c] * m2);
        }
    }
}

pub(crate) fn backward_softmax(ctx: &mut Ctx<'_>, i: usize, g: &[f32], x: usize, group: usize) {
    if !ctx.needs(x) {
        return;
    }
    let y = ctx.val(i);
    let gx = ctx.grad(x);
    for ((o, yc), gc) in gx
        .chunks_exact_mut(group)
        .zip(y.chunks_exact(group))
        .zip(g.chunks_exact(group))
    {
        let dot: f32 = yc.iter().zip(gc).map(|(&a, &b)| a * b).sum();
        for k in 0..group {
            o[k] += yc[k] * (gc[k] - dot);
        }
    }
}

pub(crate) fn backward_log_softmax(ctx: &mut Ctx<'_>, i: usize, g: &[f32], x: usize) {
    if !ctx.needs(x) {
        return;
    }
    let cols = ctx.nodes[x].cols;
    if cols == 0 {
        return;
    }
    let y = ctx.val(i);
    let gx = ctx.grad(x);
    for ((o, yr), gr) in gx
        .chunks_exact_mut(cols)
        .zip(y.chunks_exact(cols))
        .zip(g.chunks_exact(cols))
    {
        let s: f32 = gr.iter().sum();
        for k in 0..cols {
            o[k] += gr[k] - kernels::exp(yr[k]) * s;
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::testutil::{assert_grads, rand_t};
    use crate::{ParamStore, Tape, Workspace};

    #[test]
    fn normalization_gradients() {
        let x = rand_t(4, 6, -2.0, 2.0, 1);
        let g = rand_t(1, 6, 0.5, 1.5, 2);
        let b = rand_t(1, 6, -0.5, 0.5, 3);
        assert_grads(&[x.clone(), g, b], |t, v| {
            t.layer_norm(v[0], Some(v[1]), Some(v[2]))
        });
        assert_grads(std::slice::from_ref(&x), |t, v| {
            t.layer_norm(v[0], None, None)
        });
        assert_grads(std::slice::from_ref(&x), |t, v| t.softmax(v[0]));
        assert_grads(std::slice::from_ref(&x), |t, v| t.log_softmax(v[0]));
        assert_grads(std::slice::from_ref(&x), |t, v| t.simnorm(v[0], 3));
        assert_grads(&[x], |t, v| t.simnorm(v[0], 2));
    }

    #[test]
    fn simnorm_makes_simplices_and_checks_groups() {
        let x = rand_t(3, 16, -5.0, 5.0, 4);
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let v = t.constant(&x);
        let y = t.simnorm(v, 8).unwrap();
        for chunk in t.value(y).chunks(8) {
            assert!(chunk.iter().all(|&p| p >= 0.0));
            assert!((chunk.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
        assert!(t.simnorm(v, 5).is_err());
        let ls = t.log_softmax(v).unwrap();
        let sm = t.softmax(v).unwrap();
        for (a, b) in t.value(ls).iter().zip(t.value(sm)) {
            assert!((a.exp() - b).abs() < 1e-5);
        }
    }
}
