//! Elementwise ops: unary functions, scalar ops, broadcasting binary ops, where/mask and
//! stop-gradient.

use super::Op;
use crate::error::{Result, TensorError};
use crate::kernels;
use crate::tape::{Ctx, Node, Tape, Var};

/// Elementwise functions of one operand (scalar parameters included).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryKind {
    /// `−x`
    Neg,
    /// `eˣ`
    Exp,
    /// `ln x`
    Log,
    /// `√x`
    Sqrt,
    /// `1/√x`
    Rsqrt,
    /// `|x|` (gradient `sign(x)`, 0 at 0)
    Abs,
    /// `x²`
    Square,
    /// `tanh x`
    Tanh,
    /// `1/(1+e⁻ˣ)`
    Sigmoid,
    /// `max(x, 0)` (gradient 0 at 0)
    Relu,
    /// `x·tanh(softplus x)`, single-exponential form
    Mish,
    /// `x·sigmoid(x)`
    Silu,
    /// `ln(1+eˣ)`
    Softplus,
    /// `x + s`
    AddScalar(f32),
    /// `s·x`
    MulScalar(f32),
    /// `xᵖ` (for non-integer `p` only defined for `x > 0`)
    Pow(f32),
    /// `min(max(x, lo), hi)` (gradient passes where `lo ≤ x ≤ hi`)
    Clamp(f32, f32),
}

/// Binary elementwise operations with broadcasting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryKind {
    /// `a + b`
    Add,
    /// `a − b`
    Sub,
    /// `a ⊙ b`
    Mul,
    /// `a / b`
    Div,
}

#[inline(always)]
fn map(out: &mut [f32], x: &[f32], f: impl Fn(f32) -> f32) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = f(v);
    }
}

/// An elementwise function over a buffer, run under [`kernels::simd`].
struct UnaryForward<'a> {
    kind: UnaryKind,
    out: &'a mut [f32],
    x: &'a [f32],
}

impl kernels::Kernel for UnaryForward<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        forward_unary::<S>(self.kind, self.out, self.x);
    }
}

#[inline(always)]
fn forward_unary<S: pulp::Simd>(kind: UnaryKind, out: &mut [f32], x: &[f32]) {
    match kind {
        UnaryKind::Neg => map(out, x, |v| -v),
        UnaryKind::Exp => map(out, x, f32::exp),
        UnaryKind::Log => map(out, x, f32::ln),
        UnaryKind::Sqrt => map(out, x, f32::sqrt),
        UnaryKind::Rsqrt => map(out, x, |v| 1.0 / v.sqrt()),
        UnaryKind::Abs => map(out, x, f32::abs),
        UnaryKind::Square => map(out, x, |v| v * v),
        UnaryKind::Tanh => map(out, x, f32::tanh),
        UnaryKind::Sigmoid => map(out, x, kernels::sigmoid),
        UnaryKind::Relu => map(out, x, |v| v.max(0.0)),
        UnaryKind::Mish => map(out, x, kernels::mish_k::<S>),
        UnaryKind::Silu => map(out, x, |v| v * kernels::sigmoid(v)),
        UnaryKind::Softplus => map(out, x, kernels::softplus),
        UnaryKind::AddScalar(s) => map(out, x, |v| v + s),
        UnaryKind::MulScalar(s) => map(out, x, |v| v * s),
        UnaryKind::Pow(p) => map(out, x, |v| v.powf(p)),
        UnaryKind::Clamp(lo, hi) => map(out, x, |v| v.clamp(lo, hi)),
    }
}

#[inline(always)]
fn acc3(gx: &mut [f32], g: &[f32], x: &[f32], y: &[f32], f: impl Fn(f32, f32, f32) -> f32) {
    for ((o, &gv), (&xv, &yv)) in gx.iter_mut().zip(g).zip(x.iter().zip(y)) {
        *o += f(gv, xv, yv);
    }
}

pub(crate) fn backward_unary(ctx: &mut Ctx<'_>, i: usize, g: &[f32], kind: UnaryKind, x: usize) {
    if !ctx.needs(x) {
        return;
    }
    let xv = ctx.val(x);
    let y = ctx.val(i);
    let gx = ctx.grad(x);
    kernels::simd(UnaryBackward {
        kind,
        gx,
        g,
        x: xv,
        y,
    });
}

/// The gradient of an elementwise function, run under [`kernels::simd`].
struct UnaryBackward<'a> {
    kind: UnaryKind,
    gx: &'a mut [f32],
    g: &'a [f32],
    x: &'a [f32],
    y: &'a [f32],
}

impl kernels::Kernel for UnaryBackward<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let (kind, gx, g, xv, y) = (self.kind, self.gx, self.g, self.x, self.y);
        backward_unary_into::<S>(kind, gx, g, xv, y);
    }
}

#[inline(always)]
fn backward_unary_into<S: pulp::Simd>(
    kind: UnaryKind,
    gx: &mut [f32],
    g: &[f32],
    xv: &[f32],
    y: &[f32],
) {
    match kind {
        UnaryKind::Neg => acc3(gx, g, xv, y, |g, _, _| -g),
        UnaryKind::Exp => acc3(gx, g, xv, y, |g, _, y| g * y),
        UnaryKind::Log => acc3(gx, g, xv, y, |g, x, _| g / x),
        UnaryKind::Sqrt => acc3(gx, g, xv, y, |g, _, y| 0.5 * g / y),
        UnaryKind::Rsqrt => acc3(gx, g, xv, y, |g, _, y| -0.5 * g * y * y * y),
        UnaryKind::Abs => acc3(gx, g, xv, y, |g, x, _| {
            if x > 0.0 {
                g
            } else if x < 0.0 {
                -g
            } else {
                0.0
            }
        }),
        UnaryKind::Square => acc3(gx, g, xv, y, |g, x, _| 2.0 * g * x),
        UnaryKind::Tanh => acc3(gx, g, xv, y, |g, _, y| g * (1.0 - y * y)),
        UnaryKind::Sigmoid => acc3(gx, g, xv, y, |g, _, y| g * y * (1.0 - y)),
        UnaryKind::Relu => acc3(gx, g, xv, y, |g, x, _| if x > 0.0 { g } else { 0.0 }),
        UnaryKind::Mish => acc3(gx, g, xv, y, |g, x, _| {
            g * kernels::mish_and_grad_k::<S>(x).1
        }),
        UnaryKind::Silu => acc3(gx, g, xv, y, |g, x, _| {
            let s = kernels::sigmoid(x);
            g * (s + x * s * (1.0 - s))
        }),
        UnaryKind::Softplus => acc3(gx, g, xv, y, |g, x, _| g * kernels::sigmoid(x)),
        UnaryKind::AddScalar(_) => acc3(gx, g, xv, y, |g, _, _| g),
        UnaryKind::MulScalar(s) => acc3(gx, g, xv, y, |g, _, _| g * s),
        UnaryKind::Pow(p) => acc3(gx, g, xv, y, |g, x, _| g * p * x.powf(p - 1.0)),
        UnaryKind::Clamp(lo, hi) => acc3(
            gx,
            g,
            xv,
            y,
            |g, x, _| if x >= lo && x <= hi { g } else { 0.0 },
        ),
    }
}

/// How a possibly broadcast operand of a binary op maps onto the output's rows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    /// The output's shape: one row per output row.
    Full,
    /// `1 × cols`: the same row for every output row.
    RowVec,
    /// `rows × 1`: one value per output row.
    ColVec,
    /// `1 × 1`: one value for everything.
    Scalar,
}

impl Layout {
    fn of(shape: (usize, usize), rows: usize, cols: usize) -> Self {
        match (shape.0 == rows, shape.1 == cols) {
            (true, true) => Self::Full,
            (false, true) => Self::RowVec,
            (true, false) => Self::ColVec,
            (false, false) => Self::Scalar,
        }
    }

    /// Row `r` of an operand with this layout in an output of `cols` columns.
    #[inline(always)]
    fn row(self, v: &[f32], r: usize, cols: usize) -> Src<'_> {
        match self {
            Self::Full => Src::Row(&v[r * cols..(r + 1) * cols]),
            Self::RowVec => Src::Row(&v[..cols]),
            Self::ColVec => Src::Value(v[r]),
            Self::Scalar => Src::Value(v[0]),
        }
    }
}

/// One output row's worth of an operand: a row slice or one broadcast value.
#[derive(Clone, Copy)]
enum Src<'a> {
    Row(&'a [f32]),
    Value(f32),
}

/// Both operands of a broadcasting binary op, as the kernels iterate them: `rows × cols` is
/// the output's shape, or one long row when neither operand broadcasts along only one axis
/// (same shapes, or a scalar operand).
#[derive(Clone, Copy)]
struct Operands<'a> {
    rows: usize,
    cols: usize,
    a: &'a [f32],
    la: Layout,
    b: &'a [f32],
    lb: Layout,
}

impl<'a> Operands<'a> {
    fn new(
        (rows, cols): (usize, usize),
        (a, sa): (&'a [f32], (usize, usize)),
        (b, sb): (&'a [f32], (usize, usize)),
    ) -> Self {
        let (la, lb) = (Layout::of(sa, rows, cols), Layout::of(sb, rows, cols));
        let flat = |l| matches!(l, Layout::Full | Layout::Scalar);
        let (rows, cols) = if flat(la) && flat(lb) {
            (1, rows * cols)
        } else {
            (rows, cols)
        };
        Self {
            rows,
            cols,
            a,
            la,
            b,
            lb,
        }
    }

    /// Row `r` of both operands.
    #[inline(always)]
    fn row(&self, r: usize) -> (Src<'a>, Src<'a>) {
        (
            self.la.row(self.a, r, self.cols),
            self.lb.row(self.b, r, self.cols),
        )
    }
}

/// `out = f(a, b)` row by row; each combination of row slices and broadcast values gets
/// its own (vectorizable) loop.
#[inline(always)]
fn forward_rows(f: impl Fn(f32, f32) -> f32 + Copy, out: &mut [f32], ops: Operands) {
    let cols = ops.cols;
    for r in 0..ops.rows {
        let o = &mut out[r * cols..(r + 1) * cols];
        match ops.row(r) {
            (Src::Row(x), Src::Row(y)) => {
                for ((o, &x), &y) in o.iter_mut().zip(x).zip(y) {
                    *o = f(x, y);
                }
            }
            (Src::Row(x), Src::Value(y)) => {
                for (o, &x) in o.iter_mut().zip(x) {
                    *o = f(x, y);
                }
            }
            (Src::Value(x), Src::Row(y)) => {
                for (o, &y) in o.iter_mut().zip(y) {
                    *o = f(x, y);
                }
            }
            (Src::Value(x), Src::Value(y)) => o.fill(f(x, y)),
        }
    }
}

/// `t[c] += f(g[c], x[c], y[c])` over one row.
#[inline(always)]
fn add_row(f: impl Fn(f32, f32, f32) -> f32 + Copy, t: &mut [f32], g: &[f32], x: Src, y: Src) {
    match (x, y) {
        (Src::Row(x), Src::Row(y)) => {
            for (((t, &g), &x), &y) in t.iter_mut().zip(g).zip(x).zip(y) {
                *t += f(g, x, y);
            }
        }
        (Src::Row(x), Src::Value(y)) => {
            for ((t, &g), &x) in t.iter_mut().zip(g).zip(x) {
                *t += f(g, x, y);
            }
        }
        (Src::Value(x), Src::Row(y)) => {
            for ((t, &g), &y) in t.iter_mut().zip(g).zip(y) {
                *t += f(g, x, y);
            }
        }
        (Src::Value(x), Src::Value(y)) => {
            for (t, &g) in t.iter_mut().zip(g) {
                *t += f(g, x, y);
            }
        }
    }
}

/// `Σ_c f(g[c], x[c], y[c])` over one row, in eight interleaved partial sums.
#[inline(always)]
fn sum_row(f: impl Fn(f32, f32, f32) -> f32 + Copy, g: &[f32], x: Src, y: Src) -> f32 {
    let term = |c: usize| {
        let xv = match x {
            Src::Row(x) => x[c],
            Src::Value(v) => v,
        };
        let yv = match y {
            Src::Row(y) => y[c],
            Src::Value(v) => v,
        };
        f(g[c], xv, yv)
    };
    let mut lanes = [0.0f32; 8];
    let whole = g.len() / 8 * 8;
    for base in (0..whole).step_by(8) {
        for (l, acc) in lanes.iter_mut().enumerate() {
            *acc += term(base + l);
        }
    }
    let tail: f32 = (whole..g.len()).map(term).sum();
    lanes.iter().sum::<f32>() + tail
}

/// Accumulates `f(g, a, b)` into the gradient `t` of an operand with layout `lt`: added
/// elementwise for full rows and row vectors, summed over the broadcast axis otherwise.
#[inline(always)]
fn backward_rows(
    f: impl Fn(f32, f32, f32) -> f32 + Copy,
    t: &mut [f32],
    lt: Layout,
    g: &[f32],
    ops: Operands,
) {
    let cols = ops.cols;
    for r in 0..ops.rows {
        let gr = &g[r * cols..(r + 1) * cols];
        let (x, y) = ops.row(r);
        match lt {
            Layout::Full => add_row(f, &mut t[r * cols..(r + 1) * cols], gr, x, y),
            Layout::RowVec => add_row(f, &mut t[..cols], gr, x, y),
            Layout::ColVec => t[r] += sum_row(f, gr, x, y),
            Layout::Scalar => t[0] += sum_row(f, gr, x, y),
        }
    }
}

fn broadcast_dim(a: usize, b: usize) -> Option<usize> {
    if a == b {
        Some(a)
    } else if a == 1 {
        Some(b)
    } else if b == 1 {
        Some(a)
    } else {
        None
    }
}

/// `out = a ∘ b` with broadcasting, run under [`kernels::simd`] (each entry one IEEE
/// operation: the same bits at every vector width).
struct BinaryForward<'a> {
    kind: BinaryKind,
    out: &'a mut [f32],
    ops: Operands<'a>,
}

impl kernels::Kernel for BinaryForward<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let (out, ops) = (self.out, self.ops);
        match self.kind {
            BinaryKind::Add => forward_rows(|x, y| x + y, out, ops),
            BinaryKind::Sub => forward_rows(|x, y| x - y, out, ops),
            BinaryKind::Mul => forward_rows(|x, y| x * y, out, ops),
            BinaryKind::Div => forward_rows(|x, y| x / y, out, ops),
        }
    }
}

fn forward_binary(kind: BinaryKind, out: &mut [f32], ops: Operands) {
    if out.is_empty() {
        return;
    }
    kernels::simd(BinaryForward { kind, out, ops });
}

/// The gradient of one operand (`b` when `of_b`) of a binary op, accumulated into `t`,
/// run under [`kernels::simd`] (sums in the fixed order of [`sum_row`]).
struct BinaryBackward<'a> {
    kind: BinaryKind,
    of_b: bool,
    t: &'a mut [f32],
    lt: Layout,
    g: &'a [f32],
    ops: Operands<'a>,
}

impl kernels::Kernel for BinaryBackward<'_> {
    type Output = ();
    #[inline(always)]
    fn run<S: pulp::Simd>(self, _simd: S) {
        let (t, lt, g, ops) = (self.t, self.lt, self.g, self.ops);
        match (self.of_b, self.kind) {
            (false, BinaryKind::Add | BinaryKind::Sub) | (true, BinaryKind::Add) => {
                backward_rows(|g, _, _| g, t, lt, g, ops)
            }
            (false, BinaryKind::Mul) => backward_rows(|g, _, y| g * y, t, lt, g, ops),
            (false, BinaryKind::Div) => backward_rows(|g, _, y| g / y, t, lt, g, ops),
            (true, BinaryKind::Sub) => backward_rows(|g, _, _| -g, t, lt, g, ops),
            (true, BinaryKind::Mul) => backward_rows(|g, x, _| g * x, t, lt, g, ops),
            (true, BinaryKind::Div) => backward_rows(|g, x, y| -g * x / (y * y), t, lt, g, ops),
        }
    }
}

pub(crate) fn backward_binary(
    ctx: &mut Ctx<'_>,
    node: &Node,
    _i: usize,
    g: &[f32],
    kind: BinaryKind,
    a: usize,
    b: usize,
) {
    if g.is_empty() {
        return;
    }
    let (na, nb) = (&ctx.nodes[a], &ctx.nodes[b]);
    let (sa, sb) = ((na.rows, na.cols), (nb.rows, nb.cols));
    let ops = Operands::new((node.rows, node.cols), (ctx.val(a), sa), (ctx.val(b), sb));
    for (of_b, input, lt) in [(false, a, ops.la), (true, b, ops.lb)] {
        if ctx.needs(input) {
            let t = ctx.grad(input);
            kernels::simd(BinaryBackward {
                kind,
                of_b,
                t,
                lt,
                g,
                ops,
            });
        }
    }
}

pub(crate) fn backward_where(
    ctx: &mut Ctx<'_>,
    node: &Node,
    g: &[f32],
    mask: usize,
    a: usize,
    b: usize,
) {
    let m = ctx.val(mask);
    let mcols = ctx.nodes[mask].cols;
    let cols = node.cols;
    let pick = |k: usize| -> bool {
        let (r, c) = (k / cols, k % cols);
        m[if mcols == 1 { r } else { r * cols + c }] != 0.0
    };
    if ctx.needs(a) {
        let ga = ctx.grad(a);
        for (k, (o, &gv)) in ga.iter_mut().zip(g).enumerate() {
            if pick(k) {
                *o += gv;
            }
        }
    }
    if ctx.needs(b) {
        let gb = ctx.grad(b);
        for (k, (o, &gv)) in gb.iter_mut().zip(g).enumerate() {
            if !pick(k) {
                *o += gv;
            }
        }
    }
}

impl Tape<'_> {
    /// Applies an elementwise function.
    pub fn unary(&mut self, kind: UnaryKind, x: Var) -> Result<Var> {
        self.check("unary", x)?;
        let mut out = self.take(x.len());
        kernels::simd(UnaryForward {
            kind,
            out: &mut out,
            x: self.val(x.idx()),
        });
        let ng = self.needs(x);
        Ok(self.push(
            x.rows(),
            x.cols(),
            out,
            Vec::new(),
            Op::Unary { kind, x: x.idx() },
            ng,
        ))
    }

    /// `−x`.
    pub fn neg(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Neg, x)
    }
    /// `eˣ`.
    pub fn exp(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Exp, x)
    }
    /// `ln x`.
    pub fn log(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Log, x)
    }
    /// `√x`.
    pub fn sqrt(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Sqrt, x)
    }
    /// `1/√x`.
    pub fn rsqrt(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Rsqrt, x)
    }
    /// `|x|`.
    pub fn abs(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Abs, x)
    }
    /// `x²`.
    pub fn square(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Square, x)
    }
    /// `tanh x`.
    pub fn tanh(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Tanh, x)
    }
    /// Logistic sigmoid.
    pub fn sigmoid(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Sigmoid, x)
    }
    /// `max(x, 0)`.
    pub fn relu(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Relu, x)
    }
    /// Mish `x·tanh(softplus x)` (TD-MPC2's activation).
    pub fn mish(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Mish, x)
    }
    /// SiLU `x·sigmoid(x)`.
    pub fn silu(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Silu, x)
    }
    /// `ln(1 + eˣ)`.
    pub fn softplus(&mut self, x: Var) -> Result<Var> {
        self.unary(UnaryKind::Softplus, x)
    }
    /// `x + s`.
    pub fn add_scalar(&mut self, x: Var, s: f32) -> Result<Var> {
        self.unary(UnaryKind::AddScalar(s), x)
    }
    /// `s·x`.
    pub fn scale(&mut self, x: Var, s: f32) -> Result<Var> {
        self.unary(UnaryKind::MulScalar(s), x)
    }
    /// `xᵖ`.
    pub fn pow(&mut self, x: Var, p: f32) -> Result<Var> {
        self.unary(UnaryKind::Pow(p), x)
    }
    /// `min(max(x, lo), hi)`.
    pub fn clamp(&mut self, x: Var, lo: f32, hi: f32) -> Result<Var> {
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return Err(TensorError::Invalid {
                op: "clamp",
                reason: format!("bounds [{lo}, {hi}] are not an interval"),
            });
        }
        self.unary(UnaryKind::Clamp(lo, hi), x)
    }

    /// A broadcasting binary op: each dimension of `a` and `b` must be equal or 1
    /// (row vectors `1 × c`, column vectors `r × 1` and scalars `1 × 1` broadcast).
    pub fn binary(&mut self, kind: BinaryKind, a: Var, b: Var) -> Result<Var> {
        let op = match kind {
            BinaryKind::Add => "add",
            BinaryKind::Sub => "sub",
            BinaryKind::Mul => "mul",
            BinaryKind::Div => "div",
        };
        self.check(op, a)?;
        self.check(op, b)?;
        let (Some(rows), Some(cols)) = (
            broadcast_dim(a.rows(), b.rows()),
            broadcast_dim(a.cols(), b.cols()),
        ) else {
            return Err(TensorError::ShapeMismatch {
                op,
                lhs: a.shp(),
                rhs: b.shp(),
            });
        };
        let mut out = self.take(rows * cols);
        let ops = Operands::new(
            (rows, cols),
            (self.val(a.idx()), a.shape()),
            (self.val(b.idx()), b.shape()),
        );
        forward_binary(kind, &mut out, ops);
        let ng = self.needs(a) || self.needs(b);
        Ok(self.push(
            rows,
            cols,
            out,
            Vec::new(),
            Op::Binary {
                kind,
                a: a.idx(),
                b: b.idx(),
            },
            ng,
        ))
    }

    /// `a + b` with broadcasting.
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Add, a, b)
    }
    /// `a − b` with broadcasting.
    pub fn sub(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Sub, a, b)
    }
    /// `a ⊙ b` with broadcasting.
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Mul, a, b)
    }
    /// `a / b` with broadcasting.
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(BinaryKind::Div, a, b)
    }

    /// `mask ≠ 0 ? a : b` elementwise. `a` and `b` have the same shape; `mask` has that shape
    /// or one column (a per-row mask). The mask takes no gradient.
    pub fn where_mask(&mut self, mask: Var, a: Var, b: Var) -> Result<Var> {
        self.check("where_mask", mask)?;
        self.check("where_mask", a)?;
        self.check("where_mask", b)?;
        if a.shape() != b.shape() {
            return Err(TensorError::ShapeMismatch {
                op: "where_mask",
                lhs: a.shp(),
                rhs: b.shp(),
            });
        }
        if mask.rows() != a.rows() || (mask.cols() != a.cols() && mask.cols() != 1) {
            return Err(TensorError::ShapeMismatch {
                op: "where_mask (mask)",
                lhs: mask.shp(),
                rhs: a.shp(),
            });
        }
        let cols = a.cols();
        let mut out = self.take(a.len());
        {
            let (m, av, bv) = (self.val(mask.idx()), self.val(a.idx()), self.val(b.idx()));
            for (k, o) in out.iter_mut().enumerate() {
                let mi = if mask.cols() == 1 { k / cols.max(1) } else { k };
                *o = if m[mi] != 0.0 { av[k] } else { bv[k] };
            }
        }
        let ng = self.needs(a) || self.needs(b);
        let op = Op::Where {
            mask: mask.idx(),
            a: a.idx(),
            b: b.idx(),
        };
        Ok(self.push(a.rows(), a.cols(), out, Vec::new(), op, ng))
    }

    /// The value of `x` with no gradient path (`sg(x)` in the paper's TD target). On a
    /// no-grad tape returns `x` itself.
    pub fn stop_gradient(&mut self, x: Var) -> Result<Var> {
        self.check("stop_gradient", x)?;
        if !self.needs(x) {
            return Ok(x);
        }
        let mut out = self.take(x.len());
        out.copy_from_slice(self.val(x.idx()));
        Ok(self.push(x.rows(), x.cols(), out, Vec::new(), Op::Constant, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{assert_grads, rand_signed_away, rand_t};
    use crate::{ParamStore, Workspace};

    #[test]
    fn binary_values_and_gradients_are_the_scalar_formulas_bit_for_bit() {
        // 5 × 37 against a full operand and a 1 × 37 row vector (37: vector tails).
        let a = rand_t(5, 37, -2.0, 2.0, 11);
        let seed = rand_t(5, 37, -1.0, 1.0, 13);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for b in [rand_signed_away(5, 37, 12), rand_signed_away(1, 37, 14)] {
            let bcol = |i: usize| b.data()[i % b.len()];
            let store = ParamStore::new();
            let mut ws = Workspace::new();
            let mut t = Tape::new(&store, &mut ws);
            let (va, vb) = (t.variable(&a), t.variable(&b));
            let y = t.div(va, vb).unwrap();
            let want: Vec<f32> = (0..a.len()).map(|i| a.data()[i] / bcol(i)).collect();
            assert_eq!(bits(t.value(y)), bits(&want));
            let mut grads = crate::Gradients::new(&store);
            t.backward_seeded(y, seed.data(), &mut grads).unwrap();
            let g = seed.data();
            let ga: Vec<f32> = (0..a.len()).map(|i| g[i] / bcol(i)).collect();
            assert_eq!(bits(t.grad(va).unwrap()), bits(&ga));
            let mut gb = vec![0.0f32; b.len()];
            if b.len() == a.len() {
                for (i, o) in gb.iter_mut().enumerate() {
                    let y = bcol(i);
                    *o += -g[i] * a.data()[i] / (y * y);
                }
                assert_eq!(bits(t.grad(vb).unwrap()), bits(&gb));
            }
        }
    }

    fn check_unary(kind: UnaryKind, x: crate::Tensor) {
        assert_grads(&[x], move |t, v| t.unary(kind, v[0]));
    }

    #[test]
    fn unary_gradients() {
        let any = || rand_t(3, 4, -2.0, 2.0, 1);
        let pos = || rand_t(3, 4, 0.3, 2.0, 2);
        check_unary(UnaryKind::Neg, any());
        check_unary(UnaryKind::Exp, any());
        check_unary(UnaryKind::Log, pos());
        check_unary(UnaryKind::Sqrt, pos());
        check_unary(UnaryKind::Rsqrt, pos());
        check_unary(UnaryKind::Abs, rand_signed_away(3, 4, 3));
        check_unary(UnaryKind::Square, any());
        check_unary(UnaryKind::Tanh, any());
        check_unary(UnaryKind::Sigmoid, any());
        check_unary(UnaryKind::Relu, rand_signed_away(3, 4, 4));
        check_unary(UnaryKind::Mish, rand_t(3, 4, -4.0, 4.0, 5));
        check_unary(UnaryKind::Silu, any());
        check_unary(UnaryKind::Softplus, any());
        check_unary(UnaryKind::AddScalar(0.7), any());
        check_unary(UnaryKind::MulScalar(-1.3), any());
        check_unary(UnaryKind::Pow(1.7), pos());
        check_unary(UnaryKind::Pow(3.0), any());
        // Entries drawn away from the clamp bounds ±0.5.
        let x = rand_signed_away(3, 4, 6);
        let x = crate::Tensor::from_vec(
            3,
            4,
            x.data()
                .iter()
                .map(|v| if v.abs() < 0.6 { v * 0.6 } else { v * 1.2 })
                .collect(),
        )
        .unwrap();
        check_unary(UnaryKind::Clamp(-0.5, 0.5), x);
    }

    #[test]
    fn binary_gradients_with_broadcasting() {
        let shapes = [
            ((3, 4), (3, 4)),
            ((3, 4), (1, 4)),
            ((3, 4), (3, 1)),
            ((3, 4), (1, 1)),
            ((1, 4), (3, 4)),
            ((3, 1), (1, 4)),
        ];
        for kind in [
            BinaryKind::Add,
            BinaryKind::Sub,
            BinaryKind::Mul,
            BinaryKind::Div,
        ] {
            for (k, &((ar, ac), (br, bc))) in shapes.iter().enumerate() {
                let a = rand_t(ar, ac, -1.0, 1.0, 10 + k as u64);
                let b = if kind == BinaryKind::Div {
                    rand_t(br, bc, 0.5, 1.5, 20 + k as u64)
                } else {
                    rand_t(br, bc, -1.0, 1.0, 20 + k as u64)
                };
                assert_grads(&[a, b], move |t, v| t.binary(kind, v[0], v[1]));
            }
        }
    }

    #[test]
    fn binary_rejects_incompatible_shapes() {
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut t = crate::Tape::new(&store, &mut ws);
        let a = t.constant(&crate::Tensor::zeros(3, 4));
        let b = t.constant(&crate::Tensor::zeros(2, 4));
        let err = t.add(a, b).unwrap_err();
        assert_eq!(
            err.to_string(),
            "add: shape mismatch between [3 x 4] and [2 x 4]"
        );
    }

    #[test]
    fn where_mask_and_stop_gradient() {
        let mask = crate::Tensor::from_vec(3, 1, vec![1.0, 0.0, 1.0]).unwrap();
        let a = rand_t(3, 2, -1.0, 1.0, 30);
        let b = rand_t(3, 2, -1.0, 1.0, 31);
        let m2 = mask.clone();
        assert_grads(&[a.clone(), b.clone()], move |t, v| {
            let m = t.constant(&m2);
            t.where_mask(m, v[0], v[1])
        });
        let full_mask = rand_t(3, 2, -1.0, 1.0, 32);
        let fm = crate::Tensor::from_vec(
            3,
            2,
            full_mask
                .data()
                .iter()
                .map(|&x| if x > 0.0 { 1.0 } else { 0.0 })
                .collect(),
        )
        .unwrap();
        assert_grads(&[a.clone(), b.clone()], move |t, v| {
            let m = t.constant(&fm);
            let w = t.where_mask(m, v[0], v[1])?;
            t.mul(w, v[1])
        });
        // x·sg(x) has gradient sg(x), not 2x (finite differences would see x², so this
        // is checked directly).
        let store = ParamStore::new();
        let mut ws = Workspace::new();
        let mut g = crate::Gradients::new(&store);
        let mut t = crate::Tape::new(&store, &mut ws);
        let x = t.variable(&a);
        let s = t.stop_gradient(x).unwrap();
        let y = t.mul(x, s).unwrap();
        let l = t.sum(y).unwrap();
        t.backward(l, &mut g).unwrap();
        assert_eq!(t.grad(x).unwrap(), a.data());
    }
}
