//! Sums and means: over everything, over each row, over each column.

use super::Op;
use crate::error::Result;
use crate::tape::{Ctx, Tape, Var};

impl Tape<'_> {
    /// Sum of all entries (`1 × 1`).
    pub fn sum(&mut self, x: Var) -> Result<Var> {
        self.sum_all(x, false)
    }

    /// Mean of all entries (`1 × 1`; 0 for an empty value).
    pub fn mean(&mut self, x: Var) -> Result<Var> {
        self.sum_all(x, true)
    }

    fn sum_all(&mut self, x: Var, mean: bool) -> Result<Var> {
        self.check("sum", x)?;
        let s: f64 = self.val(x.idx()).iter().map(|&v| v as f64).sum();
        let n = x.len().max(1) as f64;
        let mut out = self.take(1);
        out[0] = if mean { (s / n) as f32 } else { s as f32 };
        let ng = self.needs(x);
        Ok(self.push(1, 1, out, Vec::new(), Op::Sum { x: x.idx(), mean }, ng))
    }

    /// Sum of each row (`rows × 1`).
    pub fn row_sum(&mut self, x: Var) -> Result<Var> {
        self.row_reduce(x, false)
    }

    /// Mean of each row (`rows × 1`).
    pub fn row_mean(&mut self, x: Var) -> Result<Var> {
        self.row_reduce(x, true)
    }

    fn row_reduce(&mut self, x: Var, mean: bool) -> Result<Var> {
        self.check("row_sum", x)?;
        let (rows, cols) = x.shape();
        let mut out = self.take(rows);
        {
            let xv = self.val(x.idx());
            let scale = if mean { 1.0 / cols.max(1) as f32 } else { 1.0 };
            crate::kernels::row_sums(xv, cols, scale, &mut out);
        }
        let ng = self.needs(x);
        Ok(self.push(
            rows,
            1,
            out,
            Vec::new(),
            Op::RowSum { x: x.idx(), mean },
            ng,
        ))
    }

    /// Sum of each column (`1 × cols`).
    pub fn col_sum(&mut self, x: Var) -> Result<Var> {
        self.col_reduce(x, false)
    }

    /// Mean of each column (`1 × cols`).
    pub fn col_mean(&mut self, x: Var) -> Result<Var> {
        self.col_reduce(x, true)
    }

    fn col_reduce(&mut self, x: Var, mean: bool) -> Result<Var> {
        self.check("col_sum", x)?;
        let (rows, cols) = x.shape();
        let mut out = self.take(cols);
        out.fill(0.0);
        if cols > 0 {
            let xv = self.val(x.idx());
            for row in xv.chunks_exact(cols) {
                for (o, &v) in out.iter_mut().zip(row) {
                    *o += v;
                }
            }
        }
        if mean {
            let s = 1.0 / rows.max(1) as f32;
            out.iter_mut().for_each(|o| *o *= s);
        }
        let ng = self.needs(x);
        Ok(self.push(
            1,
            cols,
            out,
            Vec::new(),
            Op::ColSum { x: x.idx(), mean },
            ng,
        ))
    }
}

pub(crate) fn backward_sum(ctx: &mut Ctx<'_>, g: &[f32], x: usize, mean: bool) {
    if !ctx.needs(x) {
        return;
    }
    let n = (ctx.nodes[x].rows * ctx.nodes[x].cols).max(1);
    let gv = if mean { g[0] / n as f32 } else { g[0] };
    ctx.grad(x).iter_mut().for_each(|o| *o += gv);
}

pub(crate) fn backward_row_sum(ctx: &mut Ctx<'_>, g: &[f32], x: usize, mean: bool) {
    if !ctx.needs(x) {
        return;
    }
    let cols = ctx.nodes[x].cols;
    if cols == 0 {
        return;
    }
    let scale = if mean { 1.0 / cols as f32 } else { 1.0 };
    for (row, &gv) in ctx.grad(x).chunks_exact_mut(cols).zip(g) {
        row.iter_mut().for_each(|o| *o += gv * scale);
    }
}

pub(crate) fn backward_col_sum(ctx: &mut Ctx<'_>, g: &[f32], x: usize, mean: bool) {
    if !ctx.needs(x) {
        return;
    }
    let (rows, cols) = (ctx.nodes[x].rows, ctx.nodes[x].cols);
    if cols == 0 {
        return;
    }
    let scale = if mean { 1.0 / rows.max(1) as f32 } else { 1.0 };
    for row in ctx.grad(x).chunks_exact_mut(cols) {
        for (o, &gv) in row.iter_mut().zip(g) {
            *o += gv * scale;
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::testutil::{assert_grads, rand_t};

    #[test]
    fn reduction_gradients() {
        let x = rand_t(4, 3, -1.0, 1.0, 1);
        assert_grads(std::slice::from_ref(&x), |t, v| t.sum(v[0]));
        assert_grads(std::slice::from_ref(&x), |t, v| t.mean(v[0]));
        assert_grads(std::slice::from_ref(&x), |t, v| t.row_sum(v[0]));
        assert_grads(std::slice::from_ref(&x), |t, v| t.row_mean(v[0]));
        assert_grads(std::slice::from_ref(&x), |t, v| t.col_sum(v[0]));
        assert_grads(&[x], |t, v| t.col_mean(v[0]));
    }
}
