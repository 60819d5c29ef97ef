//! Scalar kernels written so that LLVM vectorizes them: a branch-free `exp`, the
//! single-exponential Mish and its derivative, symlog / symexp.

/// 1.5 · 2²³: adding it rounds an f32 of magnitude below 2²² to an integer in the low
/// mantissa bits.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// `eˣ` with a relative error of about 2e-7 on the whole f32 range, without branches or
/// library calls (so loops over it vectorize). Inputs below −87 give ~1e-38, above 88.3 give
/// ~2e38 (no infinities, no NaN for finite inputs).
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.3);
    // Range reduction x = n·ln2 + r, |r| ≤ ln2/2; ln2 split into a high and a low part.
    let k = x * std::f32::consts::LOG2_E + ROUND_MAGIC;
    let n = (k.to_bits() as i32).wrapping_sub(ROUND_MAGIC.to_bits() as i32);
    let nf = k - ROUND_MAGIC;
    let r = x - nf * 0.693_359_4 + nf * 2.121_944_4e-4;
    // Cephes' degree-7 polynomial of eʳ on [−ln2/2, ln2/2].
    let q = 1.987_569_1e-4;
    let q = q * r + 1.398_199_9e-3;
    let q = q * r + 8.333_452e-3;
    let q = q * r + 4.166_579_6e-2;
    let q = q * r + 1.666_666_5e-1;
    let q = q * r + 0.5;
    let p = q * r * r + r + 1.0;
    let scale = f32::from_bits(((n + 127) as u32) << 23);
    p * scale
}

/// Largest input at which Mish is evaluated exactly; above it `mish(x) = x` to f32 precision.
const MISH_CLAMP: f32 = 20.0;

/// Mish `x·tanh(softplus(x))` with one exponential: with `e = eˣ` and `n = e(e + 2)`,
/// `mish(x) = x·n / (n + 2)`.
#[inline(always)]
pub fn mish(x: f32) -> f32 {
    let e = exp(x.min(MISH_CLAMP));
    let n = e * (e + 2.0);
    // Same rounding as `mish_and_grad`, so grad and no-grad passes agree bit for bit.
    x * (n * (1.0 / (n + 2.0)))
}

/// Mish and its derivative from the same exponential:
/// `mish'(x) = n/(n+2) + 4x·e(e+1)/(n+2)²`.
#[inline(always)]
pub fn mish_and_grad(x: f32) -> (f32, f32) {
    let e = exp(x.min(MISH_CLAMP));
    let n = e * (e + 2.0);
    let inv = 1.0 / (n + 2.0);
    let t = n * inv;
    (x * t, t + 4.0 * x * e * (e + 1.0) * inv * inv)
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
/// function.
pub(crate) trait Kernel {
    /// The result.
    type Output;
    /// The loops.
    fn run(self) -> Self::Output;
}

struct Dispatch<K>(K);

impl<K: Kernel> pulp::WithSimd for Dispatch<K> {
    type Output = K::Output;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> K::Output {
        self.0.run()
    }
}

/// `Σ (a − b)²` accumulated in f64 over four interleaved lanes.
#[inline(always)]
pub fn sq_diff_sum_f64(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..4 {
            let d = (x[i] - y[i]) as f64;
            acc[i] += d * d;
        }
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (&x, &y) in ra.iter().zip(rb) {
        let d = (x - y) as f64;
        s += d * d;
    }
    s
}

/// Runs `k` compiled for the best instruction set of this CPU (AVX2+FMA or AVX-512 when
/// present), so its loops vectorize wider than the x86-64 baseline. Results do not change
/// with the instruction set: Rust never contracts `a*b + c` into an FMA on its own, and the
/// reductions use a fixed order.
#[inline(always)]
pub(crate) fn simd<K: Kernel>(k: K) -> K::Output {
    pulp::Arch::new().dispatch(Dispatch(k))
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

    #[test]
    fn exp_matches_std_to_a_few_ulp() {
        let mut worst = 0.0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let rel = ((exp(x) as f64) - (x as f64).exp()).abs() / (x as f64).exp();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
        assert!(exp(-200.0) >= 0.0 && exp(-200.0) < 1e-37);
        assert!(exp(200.0).is_finite());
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
