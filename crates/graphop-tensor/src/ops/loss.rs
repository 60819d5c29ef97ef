//! Losses: MSE, Huber, and TD-MPC2's two-hot cross-entropy over symlog bins with its
//! decoding (expected value under the softmax).

use super::Op;
use super::norm::log_softmax_rows;
use crate::error::{Result, TensorError};
use crate::kernels::{self, symexp, symlog};
use crate::tape::{Ctx, Node, Tape, Var};

/// Two-hot discretization: `bins` evenly spaced centres on `[vmin, vmax]` in symlog space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TwoHot {
    /// Number of bins (at least 2).
    pub bins: usize,
    /// Centre of the first bin, in symlog space.
    pub vmin: f32,
    /// Centre of the last bin, in symlog space.
    pub vmax: f32,
}

impl Default for TwoHot {
    /// TD-MPC2's setting: 101 bins on [−10, 10] (bin width 0.2).
    fn default() -> Self {
        Self {
            bins: 101,
            vmin: -10.0,
            vmax: 10.0,
        }
    }
}

impl TwoHot {
    /// Checks `bins ≥ 2` and `vmin < vmax`.
    pub fn validate(&self) -> Result<()> {
        if self.bins < 2 || self.vmin.partial_cmp(&self.vmax) != Some(std::cmp::Ordering::Less) {
            return Err(TensorError::Invalid {
                op: "two_hot",
                reason: format!(
                    "need at least 2 bins and vmin < vmax, got {} bins on [{}, {}]",
                    self.bins, self.vmin, self.vmax
                ),
            });
        }
        Ok(())
    }

    /// Spacing of the centres.
    pub fn width(&self) -> f32 {
        (self.vmax - self.vmin) / (self.bins - 1) as f32
    }

    /// Centre of bin `b` in symlog space.
    pub fn center(&self, b: usize) -> f32 {
        self.vmin + b as f32 * self.width()
    }

    /// The two-hot target of the raw value `y`: `(lower bin, weight of the upper bin)`;
    /// `symlog(y)` is clamped to `[vmin, vmax]` and its mass split linearly between the two
    /// neighbouring centres.
    pub fn encode(&self, y: f32) -> (usize, f32) {
        let s = symlog(y).clamp(self.vmin, self.vmax);
        let pos = (s - self.vmin) / self.width();
        let lo = (pos.floor() as usize).min(self.bins - 2);
        (lo, (pos - lo as f32).clamp(0.0, 1.0))
    }
}

impl Tape<'_> {
    /// Mean squared error over all entries (`1 × 1`).
    pub fn mse(&mut self, a: Var, b: Var) -> Result<Var> {
        self.check_pair("mse", a, b)?;
        let n = a.len().max(1) as f64;
        let s = {
            let (a, b) = (self.val(a.idx()), self.val(b.idx()));
            kernels::simd(SqDiffSum { a, b })
        };
        let mut out = self.take(1);
        out[0] = (s / n) as f32;
        let ng = self.needs(a) || self.needs(b);
        Ok(self.push(
            1,
            1,
            out,
            Vec::new(),
            Op::Mse {
                a: a.idx(),
                b: b.idx(),
            },
            ng,
        ))
    }

    /// Mean Huber loss over all entries (`1 × 1`): `½d²` for `|d| ≤ δ`, else `δ(|d| − ½δ)`.
    pub fn huber(&mut self, a: Var, b: Var, delta: f32) -> Result<Var> {
        self.check_pair("huber", a, b)?;
        if delta.is_nan() || delta <= 0.0 {
            return Err(TensorError::Invalid {
                op: "huber",
                reason: format!("delta {delta} must be positive"),
            });
        }
        let n = a.len().max(1) as f64;
        let s: f64 = {
            let (av, bv) = (self.val(a.idx()), self.val(b.idx()));
            av.iter()
                .zip(bv)
                .map(|(&x, &y)| {
                    let d = (x - y).abs() as f64;
                    let dl = delta as f64;
                    if d <= dl {
                        0.5 * d * d
                    } else {
                        dl * (d - 0.5 * dl)
                    }
                })
                .sum()
        };
        let mut out = self.take(1);
        out[0] = (s / n) as f32;
        let ng = self.needs(a) || self.needs(b);
        Ok(self.push(
            1,
            1,
            out,
            Vec::new(),
            Op::Huber {
                a: a.idx(),
                b: b.idx(),
                delta,
            },
            ng,
        ))
    }

    /// Two-hot cross-entropy per row (`rows × 1`): `−Σ_b t_b·log_softmax(logits)_b` with `t`
    /// the two-hot encoding ([`TwoHot::encode`]) of the raw target (`rows × 1`, no gradient).
    pub fn two_hot_cross_entropy(&mut self, logits: Var, target: Var, cfg: TwoHot) -> Result<Var> {
        self.check("two_hot_cross_entropy", logits)?;
        self.check("two_hot_cross_entropy", target)?;
        cfg.validate()?;
        if logits.cols() != cfg.bins || target.shape() != (logits.rows(), 1) {
            return Err(TensorError::ShapeMismatch {
                op: "two_hot_cross_entropy (logits must be rows x bins, target rows x 1)",
                lhs: logits.shp(),
                rhs: target.shp(),
            });
        }
        let (rows, bins) = logits.shape();
        let ng = self.needs(logits);
        let mut out = self.take(rows);
        let mut ls = self.take(rows * bins);
        ls.copy_from_slice(self.val(logits.idx()));
        log_softmax_rows(&mut ls, bins);
        {
            let tv = self.val(target.idx());
            for r in 0..rows {
                let (lo, w) = cfg.encode(tv[r]);
                let row = &ls[r * bins..(r + 1) * bins];
                out[r] = -((1.0 - w) * row[lo] + w * row[lo + 1]);
            }
        }
        let op = Op::TwoHotCe {
            logits: logits.idx(),
            target: target.idx(),
            cfg,
        };
        Ok(self.push(rows, 1, out, ls, op, ng))
    }

    /// Decodes two-hot logits into values (`rows × 1`): softmax, expectation over the bin
    /// centres in symlog space, then symexp. Differentiable (the policy loss goes through it).
    pub fn two_hot_decode(&mut self, logits: Var, cfg: TwoHot) -> Result<Var> {
        self.check("two_hot_decode", logits)?;
        cfg.validate()?;
        if logits.cols() != cfg.bins {
            return Err(TensorError::Invalid {
                op: "two_hot_decode",
                reason: format!(
                    "logits {} do not have {} bin columns",
                    logits.shp(),
                    cfg.bins
                ),
            });
        }
        let (rows, bins) = logits.shape();
        let ng = self.needs(logits);
        let mut out = self.take(rows);
        // aux: probabilities (rows × bins) then the symlog-space expectation per row.
        let mut aux = self.take(rows * bins + rows);
        aux[..rows * bins].copy_from_slice(self.val(logits.idx()));
        for r in 0..rows {
            let p = &mut aux[r * bins..(r + 1) * bins];
            let m = p.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let mut z = 0.0;
            for v in p.iter_mut() {
                *v = kernels::exp(*v - m);
                z += *v;
            }
            let mut s = 0.0;
            for (b, v) in p.iter_mut().enumerate() {
                *v /= z;
                s += *v * cfg.center(b);
            }
            aux[rows * bins + r] = s;
            out[r] = symexp(s);
        }
        let op = Op::TwoHotDecode {
            logits: logits.idx(),
            cfg,
        };
        Ok(self.push(rows, 1, out, aux, op, ng))
    }

    fn check_pair(&self, op: &'static str, a: Var, b: Var) -> Result<()> {
        self.check(op, a)?;
        self.check(op, b)?;
        if a.shape() != b.shape() {
            return Err(TensorError::ShapeMismatch {
                op,
                lhs: a.shp(),
                rhs: b.shp(),
            });
        }
        Ok(())
    }
}

/// `Σ (a − b)²` in f64.
struct SqDiffSum<'a> {
    a: &'a [f32],
    b: &'a [f32],
}

impl kernels::Kernel for SqDiffSum<'_> {
    type Output = f64;
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) -> f64 {
        kernels::sq_diff_sum_f64(self.a, self.b)
    }
}

/// `dst (+)= s·(a − b)`: written when `fresh` (a new accumulator), added otherwise.
struct ScaledDiff<'a> {
    dst: &'a mut [f32],
    a: &'a [f32],
    b: &'a [f32],
    s: f32,
    fresh: bool,
}

impl kernels::Kernel for ScaledDiff<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let s = self.s;
        let it = self.dst.iter_mut().zip(self.a.iter().zip(self.b));
        if self.fresh {
            it.for_each(|(o, (&x, &y))| *o = s * (x - y));
        } else {
            it.for_each(|(o, (&x, &y))| *o += s * (x - y));
        }
    }
}

pub(crate) fn backward_mse(ctx: &mut Ctx<'_>, g: &[f32], a: usize, b: usize) {
    let n = (ctx.nodes[a].rows * ctx.nodes[a].cols).max(1) as f32;
    let (av, bv) = (ctx.val(a), ctx.val(b));
    let s = 2.0 * g[0] / n;
    for (j, s) in [(a, s), (b, -s)] {
        if ctx.needs(j) {
            let (dst, fresh) = ctx.grad_fresh(j, false);
            kernels::simd(ScaledDiff {
                dst,
                a: av,
                b: bv,
                s,
                fresh,
            });
        }
    }
}

pub(crate) fn backward_huber(ctx: &mut Ctx<'_>, g: &[f32], a: usize, b: usize, delta: f32) {
    let n = (ctx.nodes[a].rows * ctx.nodes[a].cols).max(1) as f32;
    let (av, bv) = (ctx.val(a), ctx.val(b));
    let s = g[0] / n;
    if ctx.needs(a) {
        ctx.grad(a)
            .iter_mut()
            .zip(av.iter().zip(bv))
            .for_each(|(o, (&x, &y))| *o += s * (x - y).clamp(-delta, delta));
    }
    if ctx.needs(b) {
        ctx.grad(b)
            .iter_mut()
            .zip(av.iter().zip(bv))
            .for_each(|(o, (&x, &y))| *o -= s * (x - y).clamp(-delta, delta));
    }
}

pub(crate) fn backward_two_hot_ce(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    logits: usize,
    target: usize,
    cfg: TwoHot,
) {
    if !ctx.needs(logits) {
        return;
    }
    let bins = cfg.bins;
    let ls = &node.aux;
    let tv = ctx.val(target);
    let gl = ctx.grad(logits);
    for (r, &gr) in g.iter().enumerate() {
        let (lo, w) = cfg.encode(tv[r]);
        let row = &mut gl[r * bins..(r + 1) * bins];
        for (b, o) in row.iter_mut().enumerate() {
            *o += gr * kernels::exp(ls[r * bins + b]);
        }
        row[lo] -= gr * (1.0 - w);
        row[lo + 1] -= gr * w;
    }
}

pub(crate) fn backward_two_hot_decode(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    logits: usize,
    cfg: TwoHot,
) {
    if !ctx.needs(logits) {
        return;
    }
    let (rows, bins) = (node.rows, cfg.bins);
    let (p, s) = node.aux.split_at(rows * bins);
    let gl = ctx.grad(logits);
    for r in 0..rows {
        // y = symexp(s): dy/ds = e^|s|; ds/dlogit_b = p_b (c_b − s).
        let gs = g[r] * s[r].abs().exp();
        for b in 0..bins {
            gl[r * bins + b] += gs * p[r * bins + b] * (cfg.center(b) - s[r]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::TwoHot;
    use crate::kernels::{symexp, symlog};
    use crate::testutil::{assert_grads, rand_t};
    use crate::{ParamStore, Tape, Tensor, Workspace};

    #[test]
    fn regression_loss_gradients() {
        let a = rand_t(4, 3, -1.0, 1.0, 1);
        let b = rand_t(4, 3, -1.0, 1.0, 2);
        assert_grads(&[a.clone(), b.clone()], |t, v| t.mse(v[0], v[1]));
        // δ = 0.35 with |a − b| values that avoid the threshold by more than the FD step.
        let keep: Vec<f32> = a
            .data()
            .iter()
            .zip(b.data())
            .map(|(&x, &y)| {
                if ((x - y).abs() - 0.35).abs() < 0.05 {
                    y + 0.6
                } else {
                    x
                }
            })
            .collect();
        let a2 = Tensor::from_vec(4, 3, keep).unwrap();
        assert_grads(&[a2, b], |t, v| t.huber(v[0], v[1], 0.35));
    }

    #[test]
    fn two_hot_encoding_matches_tdmpc2() {
        let cfg = TwoHot::default();
        assert!((cfg.width() - 0.2).abs() < 1e-6);
        let (lo, w) = cfg.encode(0.0);
        assert_eq!(lo, 50);
        assert!(w.abs() < 1e-5);
        // symlog(y) = 1.1 sits halfway between centres 1.0 (bin 55) and 1.2 (bin 56).
        let (lo, w) = cfg.encode(symexp(1.1));
        assert_eq!(lo, 55);
        assert!((w - 0.5).abs() < 1e-3);
        assert_eq!(cfg.encode(1e9), (99, 1.0));
        assert_eq!(cfg.encode(-1e9), (0, 0.0));
        assert!((symlog(symexp(3.0)) - 3.0).abs() < 1e-5);
        assert!(
            TwoHot {
                bins: 1,
                vmin: 0.0,
                vmax: 1.0
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn two_hot_gradients_and_decode_inverts_encode() {
        let cfg = TwoHot {
            bins: 9,
            vmin: -2.0,
            vmax: 2.0,
        };
        let logits = rand_t(5, 9, -1.0, 1.0, 3);
        // Targets away from bin centres (symlog values on a 0.5 grid offset by 0.13).
        let targets = Tensor::from_vec(
            5,
            1,
            [-1.37, -0.37, 0.13, 0.63, 1.63]
                .iter()
                .map(|&s| symexp(s))
                .collect(),
        )
        .unwrap();
        let tg = targets.clone();
        assert_grads(std::slice::from_ref(&logits), move |t, v| {
            let y = t.constant(&tg);
            t.two_hot_cross_entropy(v[0], y, cfg)
        });
        assert_grads(std::slice::from_ref(&logits), move |t, v| {
            t.two_hot_decode(v[0], cfg)
        });
        // Decoding very peaked logits at the two-hot target returns the value.
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let cfg = TwoHot::default();
        let mut l = vec![-1e4f32; 2 * cfg.bins];
        for (r, y) in [3.7f32, -250.0].iter().enumerate() {
            let (lo, w) = cfg.encode(*y);
            l[r * cfg.bins + lo] = (1.0 - w).ln();
            l[r * cfg.bins + lo + 1] = w.ln();
        }
        let v = t.constant_from(2, cfg.bins, &l).unwrap();
        let d = t.two_hot_decode(v, cfg).unwrap();
        assert!((t.value(d)[0] - 3.7).abs() < 1e-3, "{}", t.value(d)[0]);
        assert!((t.value(d)[1] + 250.0).abs() < 0.1, "{}", t.value(d)[1]);
        // Cross-entropy is minimal (equal to the target entropy) at those logits.
        let y = t.constant_from(2, 1, &[3.7, -250.0]).unwrap();
        let ce = t.two_hot_cross_entropy(v, y, cfg).unwrap();
        let uniform = t.full(2, cfg.bins, 0.0);
        let ce_u = t.two_hot_cross_entropy(uniform, y, cfg).unwrap();
        assert!(t.value(ce)[0] < t.value(ce_u)[0]);
    }
}
