//! Scalar kernels written so that LLVM vectorizes them: a branch-free `exp`, the
//! single-exponential Mish and its derivative, symlog / symexp.

/// 1.5 · 2²³: adding it rounds an f32 of magnitude below 2²² to an integer in the low
/// mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// Domain of [`exp`]: inputs are clamped to it, so the result is a normal f32.
const EXP_MIN: f32 = -87.0;
const EXP_MAX: f32 = 88.3;

/// `a·b + c`: one fused multiply-add when running under a vector instruction set `S` (all
/// of those [`simd`] dispatches to have FMA), a separate multiply and add on the portable
/// path `pulp::Scalar` (a fused call without hardware FMA goes to a slow library routine).
#[inline(always)]
pub(crate) fn madd<S: pulp::Simd>(a: f32, b: f32, c: f32) -> f32 {
    if S::IS_SCALAR {
        a * b + c
    } else {
        a.mul_add(b, c)
    }
}

/// `eˣ` for `x` already in `[EXP_MIN, EXP_MAX]`: range reduction `x = n·ln2 + r`,
/// `|r| ≤ ln2/2` (ln2 split into a high and a low part), Cephes' degree-7 polynomial of `eʳ`
/// (`1 + r + r²·q(r)` with `q` of degree 5) evaluated by Estrin's scheme, whose dependency
/// chain is half as long as Horner's; then the exponent bits `n`.
#[inline(always)]
fn exp_in_range<S: pulp::Simd>(x: f32) -> f32 {
    let k = madd::<S>(x, std::f32::consts::LOG2_E, ROUND_MAGIC);
    let n = (k.to_bits() as i32).wrapping_sub(ROUND_MAGIC.to_bits() as i32);
    let nf = k - ROUND_MAGIC;
    let r = madd::<S>(nf, -0.693_359_4, x);
    let r = madd::<S>(nf, 2.121_944_4e-4, r);
    let r2 = r * r;
    let c01 = madd::<S>(1.666_666_5e-1, r, 0.5);
    let c23 = madd::<S>(8.333_452e-3, r, 4.166_579_6e-2);
    let c45 = madd::<S>(1.987_569_1e-4, r, 1.398_199_9e-3);
    let q = madd::<S>(madd::<S>(c45, r2, c23), r2, c01);
    let p = madd::<S>(q, r2, r + 1.0);
    let scale = f32::from_bits(((n + 127) as u32) << 23);
    p * scale
}

/// [`exp`] with the multiply-adds fused or not (see [`madd`]).
#[inline(always)]
pub(crate) fn exp_k<S: pulp::Simd>(x: f32) -> f32 {
    exp_in_range::<S>(x.clamp(EXP_MIN, EXP_MAX))
}

/// `eˣ` with a relative error of about 1.2e-7 (a few ulp) on the whole f32 range, without
/// branches or library calls (so loops over it vectorize). Inputs below −87 give ~1.6e-38,
/// above 88.3 give ~2e38 (no infinities, no NaN for finite inputs).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    exp_k::<pulp::Scalar>(x)
}

/// Largest input at which Mish is evaluated exactly; above it `mish(x) = x` to f32 precision.
const MISH_CLAMP: f32 = 20.0;

/// [`mish`] with the multiply-adds fused or not (see [`madd`]).
#[inline(always)]
pub(crate) fn mish_k<S: pulp::Simd>(x: f32) -> f32 {
    let e = exp_in_range::<S>(x.clamp(EXP_MIN, MISH_CLAMP));
    let n = e * (e + 2.0);
    // Same rounding as `mish_and_grad_k`, so grad and no-grad passes agree bit for bit.
    x * (n * (1.0 / (n + 2.0)))
}

/// [`mish_and_grad`] with the multiply-adds fused or not (see [`madd`]).
#[inline(always)]
pub(crate) fn mish_and_grad_k<S: pulp::Simd>(x: f32) -> (f32, f32) {
    let e = exp_in_range::<S>(x.clamp(EXP_MIN, MISH_CLAMP));
    let n = e * (e + 2.0);
    let inv = 1.0 / (n + 2.0);
    let t = n * inv;
    (x * t, t + 4.0 * x * e * (e + 1.0) * inv * inv)
}

/// Mish `x·tanh(softplus(x))` with one exponential: with `e = eˣ` and `n = e(e + 2)`,
/// `mish(x) = x·n / (n + 2)`; for `x > 20`, `mish(x) = x` (guards `e²` against overflow).
#[inline(always)]
pub fn mish(x: f32) -> f32 {
    mish_k::<pulp::Scalar>(x)
}

/// Mish and its derivative from the same exponential:
/// `mish'(x) = n/(n+2) + 4x·e(e+1)/(n+2)²`.
#[inline(always)]
pub fn mish_and_grad(x: f32) -> (f32, f32) {
    mish_and_grad_k::<pulp::Scalar>(x)
}

/// Entries per block of the staged elementwise loops: a block's exponentials are computed
/// into a stack array before their results are combined, so the CPU has many independent
/// dependency chains in flight (the polynomial is one long chain per vector).
pub(crate) const BLOCK: usize = 64;

/// Stage 1 of the Mish blocks: `u = x̂·g + b` and `e = exp(u)` (clamped as in [`mish_k`]).
#[inline(always)]
fn affine_exp<S: pulp::Simd>(u: &mut f32, e: &mut f32, xh: f32, g: f32, b: f32) {
    *u = madd::<S>(xh, g, b);
    *e = exp_in_range::<S>(u.clamp(EXP_MIN, MISH_CLAMP));
}

/// One row of the fused layer norm + Mish, in place:
/// `row ← mish(((row − mean)·rstd)·g + b)`. Runs in staged blocks of [`BLOCK`] entries.
#[inline(always)]
pub(crate) fn ln_mish_row<S: pulp::Simd>(
    row: &mut [f32],
    mean: f32,
    rstd: f32,
    g: &[f32],
    b: &[f32],
) {
    let n = row.len();
    let (g, b) = (&g[..n], &b[..n]);
    let mut rc = row.chunks_exact_mut(BLOCK);
    let (mut gc, mut bc) = (g.chunks_exact(BLOCK), b.chunks_exact(BLOCK));
    for ((r, g), b) in (&mut rc).zip(&mut gc).zip(&mut bc) {
        let mut u = [0.0f32; BLOCK];
        let mut e = [0.0f32; BLOCK];
        for i in 0..BLOCK {
            affine_exp::<S>(&mut u[i], &mut e[i], (r[i] - mean) * rstd, g[i], b[i]);
        }
        for i in 0..BLOCK {
            let m = e[i] * (e[i] + 2.0);
            r[i] = u[i] * (m * (1.0 / (m + 2.0)));
        }
    }
    let (r, g, b) = (rc.into_remainder(), gc.remainder(), bc.remainder());
    for i in 0..r.len() {
        r[i] = mish_k::<S>(madd::<S>((r[i] - mean) * rstd, g[i], b[i]));
    }
}

/// [`ln_mish_row`] for backward: `xh ← (xh − mean)·rstd` (the normalized row, kept),
/// `out ← mish(u)` and `d ← mish'(u)` with `u = xh·g + b`. Bit for bit the same `out` as
/// [`ln_mish_row`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn ln_mish_row_save<S: pulp::Simd>(
    xh: &mut [f32],
    out: &mut [f32],
    d: &mut [f32],
    mean: f32,
    rstd: f32,
    g: &[f32],
    b: &[f32],
) {
    let n = xh.len();
    let (out, d, g, b) = (&mut out[..n], &mut d[..n], &g[..n], &b[..n]);
    let mut xc = xh.chunks_exact_mut(BLOCK);
    let (mut oc, mut dc) = (out.chunks_exact_mut(BLOCK), d.chunks_exact_mut(BLOCK));
    let (mut gc, mut bc) = (g.chunks_exact(BLOCK), b.chunks_exact(BLOCK));
    for ((((x, o), dv), g), b) in (&mut xc)
        .zip(&mut oc)
        .zip(&mut dc)
        .zip(&mut gc)
        .zip(&mut bc)
    {
        let mut u = [0.0f32; BLOCK];
        let mut e = [0.0f32; BLOCK];
        for i in 0..BLOCK {
            x[i] = (x[i] - mean) * rstd;
            affine_exp::<S>(&mut u[i], &mut e[i], x[i], g[i], b[i]);
        }
        for i in 0..BLOCK {
            let (e, u) = (e[i], u[i]);
            let m = e * (e + 2.0);
            let inv = 1.0 / (m + 2.0);
            let t = m * inv;
            o[i] = u * t;
            dv[i] = t + 4.0 * u * e * (e + 1.0) * inv * inv;
        }
    }
    let (x, o, dv) = (
        xc.into_remainder(),
        oc.into_remainder(),
        dc.into_remainder(),
    );
    let (g, b) = (gc.remainder(), bc.remainder());
    for i in 0..x.len() {
        x[i] = (x[i] - mean) * rstd;
        (o[i], dv[i]) = mish_and_grad_k::<S>(madd::<S>(x[i], g[i], b[i]));
    }
}

/// `row += bias` and returns `Σ row`. Explicit vectors of `S` (LLVM's vectorizers
/// split the lane-array form of this reduction into 4-wide pieces with shuffles).
#[inline(always)]
pub(crate) fn add_and_sum<S: pulp::Simd>(simd: S, row: &mut [f32], bias: &[f32]) -> f32 {
    let n = row.len();
    let bias = &bias[..n];
    if S::IS_SCALAR {
        let mut s = 0.0;
        for (r, &b) in row.iter_mut().zip(bias) {
            *r += b;
            s += *r;
        }
        return s;
    }
    let (rh, rt) = S::as_mut_simd_f32s(row);
    let (bh, bt) = S::as_simd_f32s(bias);
    let mut acc = simd.splat_f32s(0.0);
    for (r, &b) in rh.iter_mut().zip(bh) {
        *r = simd.add_f32s(*r, b);
        acc = simd.add_f32s(acc, *r);
    }
    let mut s = simd.reduce_sum_f32s(acc);
    for (r, &b) in rt.iter_mut().zip(bt) {
        *r += b;
        s += *r;
    }
    s
}

/// `Σ (x − m)²`, in explicit vectors of `S` (see [`add_and_sum`]).
#[inline(always)]
pub(crate) fn sq_dev_sum<S: pulp::Simd>(simd: S, x: &[f32], m: f32) -> f32 {
    if S::IS_SCALAR {
        return x.iter().map(|&v| (v - m) * (v - m)).sum();
    }
    let (xh, xt) = S::as_simd_f32s(x);
    let mv = simd.splat_f32s(m);
    let mut acc = simd.splat_f32s(0.0);
    for &v in xh {
        let d = simd.sub_f32s(v, mv);
        acc = simd.mul_add_f32s(d, d, acc);
    }
    let mut s = simd.reduce_sum_f32s(acc);
    for &v in xt {
        let d = v - m;
        s = d.mul_add(d, s);
    }
    s
}

/// Sum with eight interleaved accumulators (vectorizes; the order is fixed, so the result
/// does not depend on the SIMD width of the machine).
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for &v in rest {
        s += v;
    }
    s
}

/// Dot product with eight interleaved accumulators (see [`sum`]).
#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (&x, &y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// A loop nest to run under [`simd`]. Implement `run` with `#[inline(always)]` (and call
/// only `#[inline(always)]` helpers) so that it is compiled inside the feature-enabled
/// function. `S` is the instruction set (pass it on to [`madd`] and the `_k` functions).
pub(crate) trait Kernel {
    /// The result.
    type Output;
    /// The loops.
    fn run<S: pulp::Simd>(self, simd: S) -> Self::Output;
}

struct Dispatch<K>(K);

impl<K: Kernel> pulp::WithSimd for Dispatch<K> {
    type Output = K::Output;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> K::Output {
        self.0.run(simd)
    }
}

/// `Σ (a − b)²` accumulated in f64 over eight interleaved lanes (fixed order).
#[inline(always)]
pub fn sq_diff_sum_f64(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            let d = (x[i] - y[i]) as f64;
            acc[i] += d * d;
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (&x, &y) in ra.iter().zip(rb) {
        let d = (x - y) as f64;
        s += d * d;
    }
    s
}

/// Runs `k` compiled for the best instruction set of this CPU (AVX2+FMA or AVX-512 when
/// present, detected at run time), so its loops vectorize wider than the x86-64 baseline
/// the crate is compiled for, and with fused multiply-adds. The reductions use a fixed
/// order, so results do not depend on the vector width; they differ in the last bits
/// between CPUs with and without FMA (as faer's matrix products differ between kernels).
#[inline(always)]
pub(crate) fn simd<K: Kernel>(k: K) -> K::Output {
    // Detected once: small ops (planner rollouts) call this for every kernel.
    static ARCH: std::sync::OnceLock<pulp::Arch> = std::sync::OnceLock::new();
    ARCH.get_or_init(pulp::Arch::new).dispatch(Dispatch(k))
}

/// `sign(x)·ln(1 + |x|)`, the TD-MPC2 squashing of regression targets.
pub fn symlog(x: f32) -> f32 {
    x.signum() * x.abs().ln_1p()
}

/// Inverse of [`symlog`]: `sign(x)·(e^|x| − 1)`.
pub fn symexp(x: f32) -> f32 {
    x.signum() * x.abs().exp_m1()
}

/// Numerically stable `ln(1 + eˣ)`.
#[inline]
pub fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// Logistic sigmoid `1 / (1 + e⁻ˣ)`, stable for large |x|.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `eˣ` over a buffer under [`simd`] (the fused multiply-add path on this machine).
    struct ExpAll<'a>(&'a mut [f32]);

    impl Kernel for ExpAll<'_> {
        type Output = ();
        #[inline(always)]
        fn run<S: pulp::Simd>(self, _simd: S) {
            for v in self.0.iter_mut() {
                *v = exp_k::<S>(*v);
            }
        }
    }

    /// Distance of `y` from `want` in units in the last place of `want` rounded to f32.
    fn ulps(y: f32, want: f64) -> f64 {
        let w = want as f32;
        let ulp = (f32::from_bits(w.to_bits() + 1) - w) as f64;
        (y as f64 - want).abs() / ulp
    }

    #[test]
    fn exp_matches_std_to_a_few_ulp() {
        let xs: Vec<f32> = (0..)
            .map(|i| -87.0 + i as f32 * 0.00731)
            .take_while(|&x| x < 88.0)
            .collect();
        let mut vec_path = xs.clone();
        simd(ExpAll(&mut vec_path));
        let (mut worst_portable, mut worst_vector) = (0.0f64, 0.0f64);
        for (&x, &yv) in xs.iter().zip(&vec_path) {
            let want = (x as f64).exp();
            worst_portable = worst_portable.max(ulps(exp(x), want));
            worst_vector = worst_vector.max(ulps(yv, want));
        }
        assert!(worst_portable <= 3.0, "portable path: {worst_portable} ulp");
        assert!(worst_vector <= 3.0, "dispatched path: {worst_vector} ulp");
        assert_eq!(exp(0.0), 1.0);
        assert!(exp(-200.0) >= 0.0 && exp(-200.0) < 1e-37);
        assert!(exp(200.0).is_finite());
    }

    /// Both rows of the fused layer norm + Mish, run under `S` on a row of `n` entries.
    struct LnRows<'a> {
        row: &'a mut [f32],
        saved: (&'a mut [f32], &'a mut [f32], &'a mut [f32]),
        g: &'a [f32],
        b: &'a [f32],
    }

    impl Kernel for LnRows<'_> {
        type Output = ();
        #[inline(always)]
        fn run<S: pulp::Simd>(self, _simd: S) {
            let (xh, out, d) = self.saved;
            ln_mish_row::<S>(self.row, 0.25, 1.5, self.g, self.b);
            ln_mish_row_save::<S>(xh, out, d, 0.25, 1.5, self.g, self.b);
        }
    }

    #[test]
    fn staged_mish_rows_match_the_scalar_definition() {
        // 150 entries: two whole blocks and a remainder; inputs span the clamp at 20.
        let n = 150;
        let x: Vec<f32> = (0..n).map(|i| (i as f32 - 75.0) * 0.31).collect();
        let g: Vec<f32> = (0..n).map(|i| 0.5 + (i % 7) as f32 * 0.25).collect();
        let b: Vec<f32> = (0..n).map(|i| (i % 5) as f32 * 0.1 - 0.2).collect();
        for dispatched in [false, true] {
            let (mut row, mut xh) = (x.clone(), x.clone());
            let (mut out, mut d) = (vec![0.0; n], vec![0.0; n]);
            let k = LnRows {
                row: &mut row,
                saved: (&mut xh, &mut out, &mut d),
                g: &g,
                b: &b,
            };
            if dispatched {
                simd(k);
            } else {
                k.run(pulp::Scalar);
            }
            assert_eq!(
                row, out,
                "saved and unsaved rows differ (dispatched {dispatched})"
            );
            for i in 0..n {
                let xh64 = (x[i] as f64 - 0.25) * 1.5;
                assert!((xh[i] as f64 - xh64).abs() < 1e-5 * (1.0 + xh64.abs()));
                let u = xh64 * g[i] as f64 + b[i] as f64;
                let want = u * u.exp().ln_1p().tanh();
                assert!(
                    (out[i] as f64 - want).abs() < 2e-5 * (1.0 + want.abs()),
                    "entry {i} (dispatched {dispatched}): {} vs {want}",
                    out[i]
                );
                let (_, dg) = mish_and_grad(u as f32);
                assert!((d[i] - dg).abs() < 1e-4 * (1.0 + dg.abs()), "entry {i}");
            }
        }
    }

    #[test]
    fn mish_matches_definition() {
        for i in -400..400 {
            let x = i as f32 * 0.1;
            let reference = (x as f64) * (((x as f64).exp()).ln_1p()).tanh();
            let (y, g) = mish_and_grad(x);
            assert!(
                (y as f64 - reference).abs() < 1e-5 * (1.0 + reference.abs()),
                "x {x}"
            );
            assert_eq!(y, mish(x));
            let h = 1e-3f64;
            let m = |v: f64| v * (v.exp().ln_1p()).tanh();
            let fd = (m(x as f64 + h) - m(x as f64 - h)) / (2.0 * h);
            assert!((g as f64 - fd).abs() < 1e-4, "x {x}: {g} vs {fd}");
        }
        assert_eq!(mish(1e6), 1e6);
        assert_eq!(mish_and_grad(1e6).1, 1.0);
        assert!(mish(-1e6).abs() < 1e-30);
    }

    #[test]
    fn symlog_symexp_are_inverse() {
        for x in [-1e4f32, -3.5, -1e-3, 0.0, 2e-3, 7.0, 2e4] {
            let y = symexp(symlog(x));
            assert!((y - x).abs() <= 1e-5 * (1.0 + x.abs()), "{x} -> {y}");
        }
    }
}
