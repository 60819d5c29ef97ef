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

/// Largest input at which Mish's exponential is evaluated: `28·ln2 ≈ 19.41`, exact in f32
/// (28 has three significant bits, ln2's f32 mantissa three trailing zeros). There the
/// reduction leaves `r = 0`, so `e = 2²⁸` exactly, `n = e(e + 2)` rounds to `2⁵⁶` and
/// `n/(n + 2)` to exactly 1: above it `mish(x) = x` and `mish'(x) = 1`, bit for bit.
const MISH_CLAMP: f32 = 28.0 * std::f32::consts::LN_2;

/// Smallest input of the Mish exponential: below it `mish(x) ≈ x·e⁻⁸⁵`, and `e⁻⁸⁵` stays a
/// normal f32 (the exponent is added to the bits, which would not scale a subnormal).
const MISH_LO: f32 = -85.0;

/// `c₂ … c₅` of `eʳ ≈ 1 + r + r²·(c₂ + c₃r + c₄r² + c₅r³)` on `|r| ≤ ln2/2`: the minimax
/// polynomial of degree 5 (relative error 1.05e-7, fitted by Lawson's algorithm; at most
/// 2.0 ulp when evaluated by Horner's scheme in f32). Two degrees below [`exp`]'s Cephes
/// polynomial.
const MISH_EXP_C: [f32; 4] = [0.499_992_3, 0.166_671_16, 0.041_890_334, 0.008_312_502];

/// The exponential inside Mish, for `x` clamped to `[MISH_LO, MISH_CLAMP]`: range reduction
/// `r = x − n·ln2` in one fused multiply-add (the error of ln2 in f32 times `|n|` stays
/// below 6e-8 relative for `|x| ≤ 20`, 3e-7 at the clamp; the portable path without fused
/// multiply-adds splits ln2 in two), the degree-5 polynomial [`MISH_EXP_C`] by Horner's
/// scheme (the vector kernels interleave independent vectors, so the longer chain costs
/// nothing), and `2ⁿ` applied by adding `n` to the exponent bits. [`MishLanes::exp`] is the
/// same sequence of roundings on vectors.
#[inline(always)]
fn mish_exp<S: pulp::Simd>(x: f32) -> f32 {
    let x = x.clamp(MISH_LO, MISH_CLAMP);
    let k = madd::<S>(x, std::f32::consts::LOG2_E, ROUND_MAGIC);
    let nf = k - ROUND_MAGIC;
    let r = if S::IS_SCALAR {
        // Without a fused multiply-add, `nf·ln2` is rounded: split ln2 as `exp` does.
        (x - nf * 0.693_359_4) + nf * 2.121_944_4e-4
    } else {
        madd::<S>(nf, -std::f32::consts::LN_2, x)
    };
    let [c2, c3, c4, c5] = MISH_EXP_C;
    let q = madd::<S>(madd::<S>(madd::<S>(c5, r, c4), r, c3), r, c2);
    let p = madd::<S>(madd::<S>(q, r, 1.0), r, 1.0);
    // `k`'s low mantissa bits hold `n` (two's complement); shifted by 23 they are `n` in the
    // exponent field (the rest of `k`'s bits shift out).
    f32::from_bits(p.to_bits().wrapping_add(k.to_bits() << 23))
}

/// [`mish`] with the multiply-adds fused or not (see [`madd`]).
#[inline(always)]
pub(crate) fn mish_k<S: pulp::Simd>(x: f32) -> f32 {
    let e = mish_exp::<S>(x);
    let n = e * (e + 2.0);
    // Same rounding as `mish_and_grad_k`, so grad and no-grad passes agree bit for bit.
    x * (n * (1.0 / (n + 2.0)))
}

/// [`mish_and_grad`] with the multiply-adds fused or not (see [`madd`]).
#[inline(always)]
pub(crate) fn mish_and_grad_k<S: pulp::Simd>(x: f32) -> (f32, f32) {
    let e = mish_exp::<S>(x);
    let n = e * (e + 2.0);
    let inv = 1.0 / (n + 2.0);
    let t = n * inv;
    (x * t, t + 4.0 * x * e * (e + 1.0) * inv * inv)
}

/// Mish `x·tanh(softplus(x))` with one exponential: with `e = eˣ` and `n = e(e + 2)`,
/// `mish(x) = x·n / (n + 2)`; for `x > 28·ln2 ≈ 19.41`, `mish(x) = x` (the clamp guards `e²`
/// against overflow).
#[cfg(test)]
#[inline(always)]
pub fn mish(x: f32) -> f32 {
    mish_k::<pulp::Scalar>(x)
}

/// Mish and its derivative from the same exponential:
/// `mish'(x) = n/(n+2) + 4x·e(e+1)/(n+2)²`.
#[cfg(test)]
#[inline(always)]
pub fn mish_and_grad(x: f32) -> (f32, f32) {
    mish_and_grad_k::<pulp::Scalar>(x)
}

/// Vectors of `S` processed together by the Mish rows: each step of the computation is
/// issued for all of them before the next, so that many independent dependency chains are
/// in flight (one vector's exponential and division form a chain of some 80 cycles, longer
/// than the CPU's scheduler can look ahead through on its own).
const LANES: usize = 4;

/// The `(x̂, mish)` vectors of a group in [`ln_mish_row_save`].
type SavedRows<'a, S> = (
    &'a mut [<S as pulp::Simd>::f32s],
    &'a mut [<S as pulp::Simd>::f32s],
);

/// One group's Mish intermediates: `u`, `n = e(e + 2)` with `e = exp(u)`, and
/// `inv = 1/(n + 2)`.
struct Stages<S: pulp::Simd, const L: usize> {
    u: [S::f32s; L],
    n: [S::f32s; L],
    inv: [S::f32s; L],
}

/// The constants of the vector Mish, splatted once per row, and its steps on [`LANES`]-wide
/// groups of vectors. Every lane computes exactly the roundings of [`mish_exp`] and
/// [`mish_k`] / [`mish_and_grad_k`], so vector and scalar entries agree bit for bit.
struct MishLanes<S: pulp::Simd> {
    simd: S,
    lo: S::f32s,
    hi: S::f32s,
    log2e: S::f32s,
    magic: S::f32s,
    neg_ln2: S::f32s,
    c: [S::f32s; 4],
    one: S::f32s,
    two: S::f32s,
    four: S::f32s,
    shift: S::u32s,
}

impl<S: pulp::Simd> MishLanes<S> {
    #[inline(always)]
    fn new(simd: S) -> Self {
        let sp = |v: f32| simd.splat_f32s(v);
        Self {
            simd,
            lo: sp(MISH_LO),
            hi: sp(MISH_CLAMP),
            log2e: sp(std::f32::consts::LOG2_E),
            magic: sp(ROUND_MAGIC),
            neg_ln2: sp(-std::f32::consts::LN_2),
            c: MISH_EXP_C.map(sp),
            one: sp(1.0),
            two: sp(2.0),
            four: sp(4.0),
            shift: simd.splat_u32s(23),
        }
    }

    /// `u ← x̂·g + b` with `x̂ = x·rstd + shift` for every lane (`shift = −mean·rstd`); `x`
    /// receives `x̂` when `keep`.
    #[inline(always)]
    fn affine<const L: usize>(
        &self,
        x: &mut [S::f32s],
        g: &[S::f32s],
        b: &[S::f32s],
        (rstd, shift): (S::f32s, S::f32s),
        keep: bool,
    ) -> [S::f32s; L] {
        let s = self.simd;
        let mut u = [self.one; L];
        for i in 0..L {
            let xh = s.mul_add_f32s(x[i], rstd, shift);
            if keep {
                x[i] = xh;
            }
            u[i] = s.mul_add_f32s(xh, g[i], b[i]);
        }
        u
    }

    /// [`mish_exp`] of every lane.
    #[inline(always)]
    fn exp<const L: usize>(&self, u: &[S::f32s; L]) -> [S::f32s; L] {
        let s = self.simd;
        let (mut x, mut k, mut r) = ([self.one; L], [self.one; L], [self.one; L]);
        for i in 0..L {
            x[i] = s.min_f32s(s.max_f32s(u[i], self.lo), self.hi);
        }
        for i in 0..L {
            k[i] = s.mul_add_f32s(x[i], self.log2e, self.magic);
        }
        for i in 0..L {
            r[i] = s.mul_add_f32s(s.sub_f32s(k[i], self.magic), self.neg_ln2, x[i]);
        }
        let [c2, c3, c4, c5] = self.c;
        for i in 0..L {
            x[i] = s.mul_add_f32s(c5, r[i], c4);
        }
        for c in [c3, c2, self.one, self.one] {
            for i in 0..L {
                x[i] = s.mul_add_f32s(x[i], r[i], c);
            }
        }
        for i in 0..L {
            let n = s.wrapping_dyn_shl_u32s(s.transmute_u32s_f32s(k[i]), self.shift);
            x[i] = s.transmute_f32s_u32s(s.add_u32s(s.transmute_u32s_f32s(x[i]), n));
        }
        x
    }

    /// `(n, 1/(n + 2))` with `n = e(e + 2)`, for every lane.
    #[inline(always)]
    fn ratio<const L: usize>(&self, e: &[S::f32s; L]) -> ([S::f32s; L], [S::f32s; L]) {
        let s = self.simd;
        let (mut n, mut inv) = ([self.one; L], [self.one; L]);
        for i in 0..L {
            n[i] = s.mul_f32s(e[i], s.add_f32s(e[i], self.two));
        }
        for i in 0..L {
            inv[i] = s.div_f32s(self.one, s.add_f32s(n[i], self.two));
        }
        (n, inv)
    }

    /// The stages shared by both row kernels ([`Self::affine`], [`Self::exp`],
    /// [`Self::ratio`]); `x` receives `x̂` when `keep`.
    #[inline(always)]
    fn stages<const L: usize>(
        &self,
        x: &mut [S::f32s],
        g: &[S::f32s],
        b: &[S::f32s],
        norm: (S::f32s, S::f32s),
        keep: bool,
    ) -> Stages<S, L> {
        let u = self.affine::<L>(x, g, b, norm, keep);
        let e = self.exp(&u);
        let (n, inv) = self.ratio(&e);
        Stages { u, n, inv }
    }

    /// `out ← mish(u)` for a group of `L` vectors of one row (see [`ln_mish_row`]).
    #[inline(always)]
    fn row_group<const L: usize>(
        &self,
        x: &mut [S::f32s],
        g: &[S::f32s],
        b: &[S::f32s],
        norm: (S::f32s, S::f32s),
    ) {
        let s = self.simd;
        let Stages { u, n, inv } = self.stages::<L>(x, g, b, norm, false);
        for i in 0..L {
            x[i] = s.mul_f32s(u[i], s.mul_f32s(n[i], inv[i]));
        }
    }

    /// The group step of [`ln_mish_row_save`]: `x ← x̂`, `o ← mish(u)`.
    #[inline(always)]
    fn row_group_save<const L: usize>(
        &self,
        (x, o): SavedRows<'_, S>,
        g: &[S::f32s],
        b: &[S::f32s],
        norm: (S::f32s, S::f32s),
    ) {
        let s = self.simd;
        let Stages { u, n, inv } = self.stages::<L>(x, g, b, norm, true);
        for i in 0..L {
            o[i] = s.mul_f32s(u[i], s.mul_f32s(n[i], inv[i]));
        }
    }

    /// The group step of [`mish_grad_row`]: `d ← mish'(u)` with `u = x̂·g + b`, the same
    /// roundings as the forward's `u` and [`mish_and_grad_k`]'s derivative.
    #[inline(always)]
    fn grad_group<const L: usize>(
        &self,
        xh: &[S::f32s],
        g: &[S::f32s],
        b: &[S::f32s],
        d: &mut [S::f32s],
    ) {
        let s = self.simd;
        let mut u = [self.one; L];
        for i in 0..L {
            u[i] = s.mul_add_f32s(xh[i], g[i], b[i]);
        }
        let e = self.exp(&u);
        let (n, inv) = self.ratio(&e);
        for i in 0..L {
            let t = s.mul_f32s(n[i], inv[i]);
            // t + 4·u·e·(e + 1)·inv·inv, multiplied left to right as in `mish_and_grad_k`.
            let w = s.mul_f32s(s.mul_f32s(self.four, u[i]), e[i]);
            let w = s.mul_f32s(s.mul_f32s(w, s.add_f32s(e[i], self.one)), inv[i]);
            d[i] = s.add_f32s(t, s.mul_f32s(w, inv[i]));
        }
    }
}

/// `d ← mish'(x̂·g + b)` for one normalized row `xh` (the backward of the fused block
/// recomputes the derivative instead of reading a saved copy: one array less to write and
/// read back). Bit for bit the derivative of [`mish_and_grad_k`] at the forward's `u`.
#[inline(always)]
pub(crate) fn mish_grad_row<S: pulp::Simd>(
    simd: S,
    xh: &[f32],
    g: &[f32],
    b: &[f32],
    d: &mut [f32],
) {
    let n = xh.len();
    let (g, b, d) = (&g[..n], &b[..n], &mut d[..n]);
    let scalar = |x: f32, g: f32, b: f32| mish_and_grad_k::<S>(madd::<S>(x, g, b)).1;
    if S::IS_SCALAR {
        for i in 0..n {
            d[i] = scalar(xh[i], g[i], b[i]);
        }
        return;
    }
    let m = MishLanes::new(simd);
    let (xv, xt) = S::as_simd_f32s(xh);
    let (gv, gt) = S::as_simd_f32s(g);
    let (bv, bt) = S::as_simd_f32s(b);
    let (dv, dt) = S::as_mut_simd_f32s(d);
    let whole = xv.len() - xv.len() % LANES;
    for j in (0..whole).step_by(LANES) {
        let span = j..j + LANES;
        m.grad_group::<LANES>(
            &xv[span.clone()],
            &gv[span.clone()],
            &bv[span.clone()],
            &mut dv[span],
        );
    }
    for j in whole..xv.len() {
        m.grad_group::<1>(&xv[j..=j], &gv[j..=j], &bv[j..=j], &mut dv[j..=j]);
    }
    for i in 0..xt.len() {
        dt[i] = scalar(xt[i], gt[i], bt[i]);
    }
}

/// One row of the fused layer norm + Mish, in place: `row ← mish(x̂·g + b)` with
/// `x̂ = row·rstd − mean·rstd`. Explicit vectors of `S`, [`LANES`] at a time; the entries
/// past the last whole vector take the scalar path (same roundings).
#[inline(always)]
pub(crate) fn ln_mish_row<S: pulp::Simd>(
    simd: S,
    row: &mut [f32],
    mean: f32,
    rstd: f32,
    g: &[f32],
    b: &[f32],
) {
    let n = row.len();
    let (g, b) = (&g[..n], &b[..n]);
    let shift = -mean * rstd;
    let scalar = |r: &mut f32, g: f32, b: f32| {
        *r = mish_k::<S>(madd::<S>(madd::<S>(*r, rstd, shift), g, b));
    };
    if S::IS_SCALAR {
        for ((r, &g), &b) in row.iter_mut().zip(g).zip(b) {
            scalar(r, g, b);
        }
        return;
    }
    let m = MishLanes::new(simd);
    let norm = (simd.splat_f32s(rstd), simd.splat_f32s(shift));
    let (rh, rt) = S::as_mut_simd_f32s(row);
    let (gh, gt) = S::as_simd_f32s(g);
    let (bh, bt) = S::as_simd_f32s(b);
    let mut rc = rh.chunks_exact_mut(LANES);
    let (mut gc, mut bc) = (gh.chunks_exact(LANES), bh.chunks_exact(LANES));
    for ((r, g), b) in (&mut rc).zip(&mut gc).zip(&mut bc) {
        m.row_group::<LANES>(r, g, b, norm);
    }
    let (r, g, b) = (rc.into_remainder(), gc.remainder(), bc.remainder());
    for i in 0..r.len() {
        m.row_group::<1>(&mut r[i..=i], &g[i..=i], &b[i..=i], norm);
    }
    for ((r, &g), &b) in rt.iter_mut().zip(gt).zip(bt) {
        scalar(r, g, b);
    }
}

/// [`ln_mish_row`] for backward: `xh ← x̂` (the normalized row, kept) and `out ← mish(u)`
/// with `u = x̂·g + b`. Bit for bit the same `out` as [`ln_mish_row`].
#[inline(always)]
pub(crate) fn ln_mish_row_save<S: pulp::Simd>(
    simd: S,
    xh: &mut [f32],
    out: &mut [f32],
    mean: f32,
    rstd: f32,
    g: &[f32],
    b: &[f32],
) {
    let n = xh.len();
    let (out, g, b) = (&mut out[..n], &g[..n], &b[..n]);
    let shift = -mean * rstd;
    let scalar = |x: &mut f32, o: &mut f32, g: f32, b: f32| {
        *x = madd::<S>(*x, rstd, shift);
        *o = mish_k::<S>(madd::<S>(*x, g, b));
    };
    if S::IS_SCALAR {
        for i in 0..n {
            scalar(&mut xh[i], &mut out[i], g[i], b[i]);
        }
        return;
    }
    let m = MishLanes::new(simd);
    let norm = (simd.splat_f32s(rstd), simd.splat_f32s(shift));
    let (xv, xt) = S::as_mut_simd_f32s(xh);
    let (ov, ot) = S::as_mut_simd_f32s(out);
    let (gv, gt) = S::as_simd_f32s(g);
    let (bv, bt) = S::as_simd_f32s(b);
    let whole = xv.len() - xv.len() % LANES;
    for j in (0..whole).step_by(LANES) {
        let span = j..j + LANES;
        let rows = (&mut xv[span.clone()], &mut ov[span.clone()]);
        m.row_group_save::<LANES>(rows, &gv[span.clone()], &bv[span], norm);
    }
    for j in whole..xv.len() {
        let rows = (&mut xv[j..=j], &mut ov[j..=j]);
        m.row_group_save::<1>(rows, &gv[j..=j], &bv[j..=j], norm);
    }
    for i in 0..xt.len() {
        scalar(&mut xt[i], &mut ot[i], gt[i], bt[i]);
    }
}

/// `row += bias` (when given) and returns `Σ row`. Explicit vectors of `S` (LLVM's
/// vectorizers split the lane-array form of this reduction into 4-wide pieces with
/// shuffles).
#[inline(always)]
pub(crate) fn add_and_sum<S: pulp::Simd>(simd: S, row: &mut [f32], bias: Option<&[f32]>) -> f32 {
    let n = row.len();
    if S::IS_SCALAR {
        if let Some(bias) = bias {
            for (r, &b) in row.iter_mut().zip(&bias[..n]) {
                *r += b;
            }
        }
        return row.iter().sum();
    }
    let (rh, rt) = S::as_mut_simd_f32s(row);
    let mut acc = simd.splat_f32s(0.0);
    let Some(bias) = bias else {
        for &r in rh.iter() {
            acc = simd.add_f32s(acc, r);
        }
        return rt.iter().fold(simd.reduce_sum_f32s(acc), |s, &r| s + r);
    };
    // The bias added in the same pass as the sum.
    let (bh, bt) = S::as_simd_f32s(&bias[..n]);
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

/// Rows at most this wide are moved with explicit vectors by [`RowMoves`]; wider ones go to
/// the C library's `memcpy` (fewer calls per byte).
const SHORT_ROW: usize = 256;

/// `dst ← src` for a short row: whole vectors loaded by masked load (so LLVM does not turn
/// the loop back into a `memcpy` call per row) and stored, the tail by masked store.
#[inline(always)]
fn copy_row<S: pulp::Simd>(simd: S, dst: &mut [f32], src: &[f32]) {
    if S::IS_SCALAR || dst.len() > SHORT_ROW {
        dst.copy_from_slice(src);
        return;
    }
    let lanes = std::mem::size_of::<S::f32s>() / std::mem::size_of::<f32>();
    let (dh, dt) = S::as_mut_simd_f32s(dst);
    for (i, d) in dh.iter_mut().enumerate() {
        *d = simd.partial_load_f32s(&src[i * lanes..(i + 1) * lanes]);
    }
    if !dt.is_empty() {
        let tail = &src[dh.len() * lanes..];
        simd.partial_store_f32s(dt, simd.partial_load_f32s(tail));
    }
}

/// `dst += src` entry by entry (the same bits as the scalar loop); with `via_zero`,
/// `dst += 0 + src`: the bits of first accumulating `src` into a zeroed buffer (where −0
/// becomes +0) and adding that.
#[inline(always)]
fn add_row<S: pulp::Simd>(simd: S, dst: &mut [f32], src: &[f32], via_zero: bool) {
    let body = if S::IS_SCALAR {
        0
    } else {
        let (dh, _) = S::as_mut_simd_f32s(dst);
        let (sh, _) = S::as_simd_f32s(src);
        if via_zero {
            let zero = simd.splat_f32s(0.0);
            for (d, &s) in dh.iter_mut().zip(sh) {
                *d = simd.add_f32s(*d, simd.add_f32s(zero, s));
            }
        } else {
            for (d, &s) in dh.iter_mut().zip(sh) {
                *d = simd.add_f32s(*d, s);
            }
        }
        sh.len() * (std::mem::size_of::<S::f32s>() / std::mem::size_of::<f32>())
    };
    let zero = if via_zero { 0.0 } else { -0.0 };
    for (d, &s) in dst[body..].iter_mut().zip(&src[body..]) {
        *d += zero + s;
    }
}

/// Where the rows of one side of [`RowMoves`] lie: row `r` is
/// `data[r·stride + offset ..][..width]`.
#[derive(Clone, Copy)]
pub(crate) struct RowLayout {
    /// Entries from one row to the next.
    pub(crate) stride: usize,
    /// Entry of row 0's first column.
    pub(crate) offset: usize,
}

/// Row-wise moves between two row-major buffers, the kernel of concatenation, gathers,
/// scatters and their gradients: for every `(d, s)` of `pairs`, row `d` of `dst` receives
/// row `s` of `src` (`dst += src` when `add`, entry by entry: the same bits as the scalar
/// loop). Short rows are moved with explicit vectors instead of one library call each.
pub(crate) struct RowMoves<'a, I> {
    /// The destination buffer.
    pub(crate) dst: &'a mut [f32],
    /// Its rows.
    pub(crate) dst_rows: RowLayout,
    /// The source buffer.
    pub(crate) src: &'a [f32],
    /// Its rows.
    pub(crate) src_rows: RowLayout,
    /// Entries per row moved.
    pub(crate) width: usize,
    /// `(destination row, source row)` pairs.
    pub(crate) pairs: I,
    /// Accumulate instead of copy.
    pub(crate) add: bool,
    /// With `add`, accumulate `0 + src` (see [`add_row`]).
    pub(crate) via_zero: bool,
}

impl<I: Iterator<Item = (usize, usize)>> Kernel for RowMoves<'_, I> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, simd: S) {
        let (w, dl, sl) = (self.width, self.dst_rows, self.src_rows);
        if w == 0 {
            return;
        }
        for (d, s) in self.pairs {
            let dst = &mut self.dst[d * dl.stride + dl.offset..][..w];
            let src = &self.src[s * sl.stride + sl.offset..][..w];
            if self.add {
                add_row(simd, dst, src, self.via_zero);
            } else {
                copy_row(simd, dst, src);
            }
        }
    }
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

/// Rows summed together by [`row_sums`]: independent addition chains in flight.
const ROW_GROUP: usize = 8;

/// `out[r] = (Σ_c x[r·cols + c]) · scale` for `out.len()` rows of `cols` entries: every row
/// summed left to right from −0, the bits of `iter().sum::<f32>()`, but [`ROW_GROUP`] rows at
/// a time so that their chains of dependent additions overlap instead of running one after
/// another.
pub(crate) fn row_sums(x: &[f32], cols: usize, scale: f32, out: &mut [f32]) {
    let full = out.len() / ROW_GROUP * ROW_GROUP;
    let (head, tail) = out.split_at_mut(full);
    for (g, o) in head.chunks_exact_mut(ROW_GROUP).enumerate() {
        let block = &x[g * ROW_GROUP * cols..(g + 1) * ROW_GROUP * cols];
        let rows: [&[f32]; ROW_GROUP] = std::array::from_fn(|i| &block[i * cols..(i + 1) * cols]);
        let mut acc = [-0.0f32; ROW_GROUP];
        for c in 0..cols {
            for (a, row) in acc.iter_mut().zip(&rows) {
                *a += row[c];
            }
        }
        for (o, a) in o.iter_mut().zip(acc) {
            *o = a * scale;
        }
    }
    for (r, o) in tail.iter_mut().enumerate() {
        let row = &x[(full + r) * cols..(full + r + 1) * cols];
        *o = row.iter().sum::<f32>() * scale;
    }
}

/// The forward pass of a segment softmax (per column over the rows of each segment):
/// `out = exp(x − max) / Σ exp(x − max)`, in the portable [`exp`]'s roundings (no fused
/// multiply-add), so the result has the bits of the scalar loops whatever the instruction set;
/// run under [`simd`] only so that those loops vectorize wider.
pub(crate) struct SegmentSoftmax<'a> {
    /// The input rows.
    pub(crate) x: &'a [f32],
    /// Segment of each row.
    pub(crate) seg: &'a [u32],
    /// Entries per row.
    pub(crate) cols: usize,
    /// The output, shaped as `x`.
    pub(crate) out: &'a mut [f32],
    /// Scratch of `segments · cols` entries (per-segment maxima, then sums).
    pub(crate) stat: &'a mut [f32],
}

impl Kernel for SegmentSoftmax<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let Self {
            x,
            seg,
            cols,
            out,
            stat,
        } = self;
        let seg_row = |s: u32| s as usize * cols..(s as usize + 1) * cols;
        stat.fill(f32::NEG_INFINITY);
        for (r, &s) in seg.iter().enumerate() {
            let m = &mut stat[seg_row(s)];
            let xr = &x[r * cols..(r + 1) * cols];
            m.iter_mut().zip(xr).for_each(|(m, &v)| *m = m.max(v));
        }
        for (r, &s) in seg.iter().enumerate() {
            let m = &stat[seg_row(s)];
            let (xr, or) = (
                &x[r * cols..(r + 1) * cols],
                &mut out[r * cols..(r + 1) * cols],
            );
            for ((o, &v), &m) in or.iter_mut().zip(xr).zip(m) {
                *o = exp_k::<pulp::Scalar>(v - m);
            }
        }
        stat.fill(0.0);
        for (r, &s) in seg.iter().enumerate() {
            let z = &mut stat[seg_row(s)];
            let or = &out[r * cols..(r + 1) * cols];
            z.iter_mut().zip(or).for_each(|(z, &e)| *z += e);
        }
        for (r, &s) in seg.iter().enumerate() {
            let z = &stat[seg_row(s)];
            let or = &mut out[r * cols..(r + 1) * cols];
            or.iter_mut().zip(z).for_each(|(o, &z)| *o /= z);
        }
    }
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
    fn adds_via_zero_have_the_bits_of_a_zeroed_intermediate() {
        // Long enough for vectors and a tail; −0 + −0 is where the two modes differ.
        let src: Vec<f32> = (0..37)
            .map(|i| if i % 3 == 0 { -0.0 } else { i as f32 })
            .collect();
        for via_zero in [false, true] {
            let mut got = vec![-0.0f32; src.len()];
            simd(RowMoves {
                dst: &mut got,
                dst_rows: RowLayout {
                    stride: 37,
                    offset: 0,
                },
                src: &src,
                src_rows: RowLayout {
                    stride: 37,
                    offset: 0,
                },
                width: 37,
                pairs: std::iter::once((0, 0)),
                add: true,
                via_zero,
            });
            let want: Vec<u32> = src
                .iter()
                .map(|&s| {
                    let passed = if via_zero { 0.0 + s } else { s };
                    (-0.0f32 + passed).to_bits()
                })
                .collect();
            assert_eq!(got.iter().map(|x| x.to_bits()).collect::<Vec<_>>(), want);
        }
    }

    #[test]
    fn grouped_row_sums_have_the_bits_of_the_sequential_sum() {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (rows, cols) in [(0, 3), (1, 0), (7, 5), (8, 1), (9, 13), (17, 64), (24, 3)] {
            // Mixed magnitudes (so the order matters) and a row of negative zeros.
            let x: Vec<f32> = (0..rows * cols)
                .map(|i| match (i / cols.max(1), i % 7) {
                    (2, _) => -0.0,
                    (_, 0) => 1.0e7,
                    (_, k) => (i as f32 * 0.71).sin() * k as f32,
                })
                .collect();
            for scale in [1.0, 1.0 / cols.max(1) as f32] {
                let want: Vec<f32> = (0..rows)
                    .map(|r| x[r * cols..(r + 1) * cols].iter().sum::<f32>() * scale)
                    .collect();
                let mut got = vec![f32::NAN; rows];
                row_sums(&x, cols, scale, &mut got);
                assert_eq!(bits(&got), bits(&want), "{rows} x {cols}");
            }
        }
    }

    #[test]
    fn the_vector_segment_softmax_has_the_bits_of_the_scalar_loops() {
        let (cols, seg) = (19, [0u32, 0, 2, 1, 2, 2, 0, 1, 3]);
        let x: Vec<f32> = (0..seg.len() * cols)
            .map(|i| (i as f32 * 1.37).sin() * 30.0)
            .collect();
        let nseg = 4;
        let mut want = vec![0.0f32; x.len()];
        let mut m = vec![f32::NEG_INFINITY; nseg * cols];
        for (r, &s) in seg.iter().enumerate() {
            for c in 0..cols {
                let k = s as usize * cols + c;
                m[k] = m[k].max(x[r * cols + c]);
            }
        }
        let mut z = vec![0.0f32; nseg * cols];
        for (r, &s) in seg.iter().enumerate() {
            for c in 0..cols {
                want[r * cols + c] = exp(x[r * cols + c] - m[s as usize * cols + c]);
                z[s as usize * cols + c] += want[r * cols + c];
            }
        }
        for (r, &s) in seg.iter().enumerate() {
            for c in 0..cols {
                want[r * cols + c] /= z[s as usize * cols + c];
            }
        }
        let (mut out, mut stat) = (vec![f32::NAN; x.len()], vec![f32::NAN; nseg * cols]);
        simd(SegmentSoftmax {
            x: &x,
            seg: &seg,
            cols,
            out: &mut out,
            stat: &mut stat,
        });
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&out), bits(&want));
    }

    #[test]
    fn row_moves_match_the_scalar_copy_and_sum() {
        // Widths around the vector lengths, a row past `SHORT_ROW`, signed zeros.
        for width in [0, 1, 3, 7, 8, 15, 16, 17, 33, 64, 67, SHORT_ROW + 5] {
            let (rows, dst_stride, src_stride) = (5, width + 3, width + 1);
            let val = |i: usize| match i % 5 {
                0 => -0.0,
                k => (i as f32 * 0.37).sin() * k as f32,
            };
            let src: Vec<f32> = (0..rows * src_stride).map(val).collect();
            let init: Vec<f32> = (0..rows * dst_stride).map(|i| val(i + 2)).collect();
            let pairs = [(4, 0), (0, 2), (2, 2), (1, 4), (3, 1)];
            for add in [false, true] {
                let mut want = init.clone();
                for &(d, s) in &pairs {
                    for c in 0..width {
                        let (o, v) = (&mut want[d * dst_stride + 2 + c], src[s * src_stride + c]);
                        *o = if add { *o + v } else { v };
                    }
                }
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let layouts = (
                    RowLayout {
                        stride: dst_stride,
                        offset: 2,
                    },
                    RowLayout {
                        stride: src_stride,
                        offset: 0,
                    },
                );
                fn moves<'a>(
                    dst: &'a mut [f32],
                    src: &'a [f32],
                    (dst_rows, src_rows): (RowLayout, RowLayout),
                    width: usize,
                    pairs: &'a [(usize, usize)],
                    add: bool,
                ) -> RowMoves<'a, std::iter::Copied<std::slice::Iter<'a, (usize, usize)>>>
                {
                    RowMoves {
                        dst,
                        dst_rows,
                        src,
                        src_rows,
                        width,
                        pairs: pairs.iter().copied(),
                        add,
                        via_zero: false,
                    }
                }
                let mut got = init.clone();
                simd(moves(&mut got, &src, layouts, width, &pairs, add));
                assert_eq!(bits(&got), bits(&want), "width {width}, add {add}");
                // The AVX2 path (8-wide masks) too, on machines that have it.
                #[cfg(target_arch = "x86_64")]
                if let Some(v3) = pulp::x86::V3::try_new() {
                    let mut got = init.clone();
                    v3.vectorize(|| moves(&mut got, &src, layouts, width, &pairs, add).run(v3));
                    assert_eq!(bits(&got), bits(&want), "AVX2, width {width}, add {add}");
                }
            }
        }
    }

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

    /// The Mish exponential of every entry under `S`: the scalar formula, vectorized by LLVM
    /// (`ulp` test) or as [`MishLanes::exp`] (bit-equality test).
    struct MishExpAll<'a>(&'a mut [f32], bool);

    impl Kernel for MishExpAll<'_> {
        type Output = ();
        #[inline(always)]
        fn run<S: pulp::Simd>(self, simd: S) {
            if !self.1 || S::IS_SCALAR {
                self.0.iter_mut().for_each(|v| *v = mish_exp::<S>(*v));
                return;
            }
            let m = MishLanes::new(simd);
            let (head, tail) = S::as_mut_simd_f32s(self.0);
            for v in head.iter_mut() {
                *v = m.exp(&[*v])[0];
            }
            tail.iter_mut().for_each(|v| *v = mish_exp::<S>(*v));
        }
    }

    /// Mish and its derivative of every entry under `S`.
    struct MishGradAll<'a>(&'a mut [(f32, f32)]);

    impl Kernel for MishGradAll<'_> {
        type Output = ();
        #[inline(always)]
        fn run<S: pulp::Simd>(self, _simd: S) {
            self.0
                .iter_mut()
                .for_each(|v| *v = mish_and_grad_k::<S>(v.0));
        }
    }

    #[test]
    fn mish_exponential_is_within_a_few_ulp_and_its_lanes_match_the_scalar_form() {
        // [−85, 20] finely sampled (the top past the clamp at 28·ln2 ≈ 19.41), plus values
        // far past both clamps.
        let mut xs: Vec<f32> = (0..)
            .map(|i| -85.0 + i as f32 * 0.000_731)
            .take_while(|&x| x <= 20.0)
            .collect();
        xs.extend([-1e6, -90.0, 25.0, 1e6]);
        let mut scalar = xs.clone();
        simd(MishExpAll(&mut scalar, false));
        let mut lanes = xs.clone();
        simd(MishExpAll(&mut lanes, true));
        assert_eq!(scalar, lanes, "vector lanes and scalar entries differ");
        assert_eq!(
            *scalar.last().unwrap(),
            2f32.powi(28),
            "e at and above the clamp"
        );
        // Above the clamp the dispatched Mish is the identity, with derivative 1.
        let mut big: Vec<(f32, f32)> = [MISH_CLAMP, 19.5, 20.0, 1e6].map(|x| (x, 0.0)).to_vec();
        simd(MishGradAll(&mut big));
        for (&(m, d), x) in big.iter().zip([MISH_CLAMP, 19.5, 20.0, 1e6]) {
            assert_eq!((m, d), (x, 1.0), "x {x}");
        }
        // Within |x| ≤ 20 (|n| ≤ 29) the polynomial dominates; towards −85 the one-step
        // reduction adds up to 3e-7 relative (values below 1e-35, where Mish is ~0).
        let (mut near, mut far) = (0.0f64, 0.0f64);
        for (&x, &y) in xs.iter().zip(&scalar) {
            let want = (x.clamp(MISH_LO, MISH_CLAMP) as f64).exp();
            let e = ulps(y, want);
            if x.abs() <= 20.0 {
                near = near.max(e);
            }
            far = far.max(e);
            assert!(y.is_normal(), "x {x}: {y}");
        }
        assert!(near <= 3.0, "{near} ulp for |x| <= 20");
        assert!(far <= 6.0, "{far} ulp overall");
        // The portable path (separate multiply and add) stays close too.
        for &x in xs.iter().step_by(97) {
            let y = mish_exp::<pulp::Scalar>(x);
            let want = (x.clamp(MISH_LO, MISH_CLAMP) as f64).exp();
            assert!(
                ulps(y, want) <= 4.0,
                "portable path at {x}: {} ulp",
                ulps(y, want)
            );
        }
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
        fn run<S: pulp::Simd>(self, simd: S) {
            let (xh, out, d) = self.saved;
            ln_mish_row(simd, self.row, 0.25, 1.5, self.g, self.b);
            ln_mish_row_save(simd, xh, out, 0.25, 1.5, self.g, self.b);
            mish_grad_row(simd, xh, self.g, self.b, d);
        }
    }

    #[test]
    fn staged_mish_rows_match_the_scalar_definition() {
        // 150 entries: on AVX-512 two groups of four vectors, one single vector and a
        // six-entry scalar tail; inputs span the clamp at 28·ln2.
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
        for x in [MISH_CLAMP, 19.5, 20.0, 1e6] {
            assert_eq!(mish(x), x, "x {x}");
            assert_eq!(mish_and_grad(x), (x, 1.0), "x {x}");
        }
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
