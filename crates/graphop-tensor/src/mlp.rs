//! Ready-made modules: `Linear`, the normed hidden block, and TD-MPC2-style `Mlp`s.
//!
//! An [`Mlp`] with dims `[d0, d1, …, dL]` has `L − 1` hidden layers, each
//! Linear → LayerNorm → Mish (fused, [`Tape::linear_ln_mish`]), and a plain Linear output —
//! the convention of the reference configuration. Weights are `in × out` (`y = x·W + b`).
//! Parameter paths (those of GraphOp-WM's checkpoints): `{prefix}.layer{k}.weight`, `.bias`,
//! `.ln_gamma`, `.ln_beta` for the hidden layers and `{prefix}.out.weight`, `.bias` for the
//! output layer.

use crate::error::{Result, TensorError};
use crate::ops::Op;
use crate::ops::matmul::{FusedBlock, linear_into};
use crate::param::{Module, ParamId, ParamStore, join};
use crate::tape::{Tape, Var, Workspace};
use crate::tensor::Tensor;
use faer::Par;
use rand::Rng;

/// Rows of one panel of [`Mlp::forward_into`] under sequential products: 256 rows of
/// 128-wide activations are 128 KiB, so a panel's layers run out of L2.
const FORWARD_PANEL_ROWS: usize = 256;

/// Weight initializer of a layer (biases start at zero, layer-norm gains at one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// Normal with the given std, truncated at ±2 std (TD-MPC2: 0.02).
    TruncNormal(f32),
    /// Xavier (Glorot) uniform.
    XavierUniform,
    /// Kaiming (He) normal, ReLU gain.
    KaimingNormal,
    /// Kaiming (He) uniform, ReLU gain.
    KaimingUniform,
    /// All zeros (TD-MPC2's reward and Q output layers).
    Zeros,
}

impl Init {
    /// A `fan_in × fan_out` weight.
    pub fn weight<R: Rng + ?Sized>(self, fan_in: usize, fan_out: usize, rng: &mut R) -> Tensor {
        match self {
            Init::TruncNormal(std) => Tensor::trunc_normal(fan_in, fan_out, std, rng),
            Init::XavierUniform => Tensor::xavier_uniform(fan_in, fan_out, rng),
            Init::KaimingNormal => Tensor::kaiming_normal(fan_in, fan_out, rng),
            Init::KaimingUniform => Tensor::kaiming_uniform(fan_in, fan_out, rng),
            Init::Zeros => Tensor::zeros(fan_in, fan_out),
        }
    }
}

/// `y = x·W + b`.
#[derive(Clone, Debug)]
pub struct Linear {
    /// `in × out` weight.
    pub weight: ParamId,
    /// `1 × out` bias.
    pub bias: Option<ParamId>,
    in_dim: usize,
    out_dim: usize,
}

impl Linear {
    /// Registers `{prefix}.weight` (and `{prefix}.bias` when `bias`).
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        out_dim: usize,
        bias: bool,
        init: Init,
        rng: &mut R,
    ) -> Result<Self> {
        let weight = store.add(join(prefix, "weight"), init.weight(in_dim, out_dim, rng))?;
        let bias = if bias {
            Some(store.add(join(prefix, "bias"), Tensor::zeros(1, out_dim))?)
        } else {
            None
        };
        Ok(Self {
            weight,
            bias,
            in_dim,
            out_dim,
        })
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// Applies the layer to `x: n × in`.
    pub fn forward(&self, t: &mut Tape<'_>, x: Var) -> Result<Var> {
        self.forward_read(t, x, false)
    }

    /// [`Linear::forward`] with the parameters read as constants when `detached`.
    fn forward_read(&self, t: &mut Tape<'_>, x: Var, detached: bool) -> Result<Var> {
        let w = read(t, self.weight, detached);
        let b = self.bias.map(|b| read(t, b, detached));
        t.linear(x, w, b)
    }
}

/// A parameter on `t`: with gradient, or as a constant copy when `detached`.
fn read(t: &mut Tape<'_>, id: ParamId, detached: bool) -> Var {
    if detached {
        t.param_detached(id)
    } else {
        t.param(id)
    }
}

impl Module for Linear {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        out.push(self.weight);
        out.extend(self.bias);
    }
}

/// TD-MPC2's `NormedLinear` with Mish: `mish(LayerNorm(x·W + b)·γ + β)`.
#[derive(Clone, Debug)]
pub struct NormedLinear {
    /// The affine part.
    pub linear: Linear,
    /// Layer-norm gain `γ` (`1 × out`, starts at 1).
    pub ln_weight: ParamId,
    /// Layer-norm shift `β` (`1 × out`, starts at 0).
    pub ln_bias: ParamId,
}

impl NormedLinear {
    /// Registers `{prefix}.weight`, `{prefix}.bias`, `{prefix}.ln_gamma`, `{prefix}.ln_beta`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        prefix: &str,
        in_dim: usize,
        out_dim: usize,
        init: Init,
        rng: &mut R,
    ) -> Result<Self> {
        let linear = Linear::new(store, prefix, in_dim, out_dim, true, init, rng)?;
        let ln_weight = store.add(join(prefix, "ln_gamma"), Tensor::full(1, out_dim, 1.0))?;
        let ln_bias = store.add(join(prefix, "ln_beta"), Tensor::zeros(1, out_dim))?;
        Ok(Self {
            linear,
            ln_weight,
            ln_bias,
        })
    }

    /// Applies the block (one fused op).
    pub fn forward(&self, t: &mut Tape<'_>, x: Var) -> Result<Var> {
        self.forward_read(t, x, false)
    }

    /// [`NormedLinear::forward`] with the parameters read as constants when `detached`.
    fn forward_read(&self, t: &mut Tape<'_>, x: Var, detached: bool) -> Result<Var> {
        let w = read(t, self.linear.weight, detached);
        let b = self.linear.bias.map(|b| read(t, b, detached));
        let g = read(t, self.ln_weight, detached);
        let be = read(t, self.ln_bias, detached);
        t.linear_ln_mish(x, w, b, Some(g), Some(be))
    }
}

impl Module for NormedLinear {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.linear.collect_params(out);
        out.push(self.ln_weight);
        out.push(self.ln_bias);
    }
}

/// Configuration of an [`Mlp`].
#[derive(Clone, Debug, PartialEq)]
pub struct MlpConfig {
    /// Widths `[input, hidden…, output]`, at least two entries, all positive.
    pub dims: Vec<usize>,
    /// Initializer of every weight.
    pub init: Init,
    /// Zero the output layer's weight (uniform two-hot logits, zero predictions at start).
    pub zero_output: bool,
}

impl MlpConfig {
    /// TD-MPC2 defaults: truncated normal std 0.02, output not zeroed.
    pub fn new(dims: &[usize]) -> Self {
        Self {
            dims: dims.to_vec(),
            init: Init::TruncNormal(0.02),
            zero_output: false,
        }
    }

    /// The same with a zeroed output layer.
    pub fn zero_output(mut self) -> Self {
        self.zero_output = true;
        self
    }
}

/// Hidden layers Linear → LayerNorm → Mish, then a plain Linear output.
#[derive(Clone, Debug)]
pub struct Mlp {
    /// The hidden blocks, in order.
    pub hidden: Vec<NormedLinear>,
    /// The output layer.
    pub output: Linear,
}

impl Mlp {
    /// Registers the parameters under `prefix` (`{prefix}.layer0.weight`, …, `{prefix}.out.bias`).
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        prefix: &str,
        cfg: &MlpConfig,
        rng: &mut R,
    ) -> Result<Self> {
        let d = &cfg.dims;
        if d.len() < 2 || d.contains(&0) {
            return Err(TensorError::Invalid {
                op: "Mlp::new",
                reason: format!("`{prefix}`: dims {d:?} need at least two positive widths"),
            });
        }
        let l = d.len() - 1;
        let hidden = (0..l - 1)
            .map(|i| {
                NormedLinear::new(
                    store,
                    &join(prefix, &format!("layer{i}")),
                    d[i],
                    d[i + 1],
                    cfg.init,
                    rng,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let out_init = if cfg.zero_output {
            Init::Zeros
        } else {
            cfg.init
        };
        let output = Linear::new(
            store,
            &join(prefix, "out"),
            d[l - 1],
            d[l],
            true,
            out_init,
            rng,
        )?;
        Ok(Self { hidden, output })
    }

    /// Input width.
    pub fn in_dim(&self) -> usize {
        self.hidden
            .first()
            .map_or(self.output.in_dim(), |h| h.linear.in_dim())
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.output.out_dim()
    }

    /// Applies the MLP to `x: n × in`. On a no-grad tape the whole MLP runs as one call of
    /// [`Mlp::forward_into`] (panel by panel through all layers, the same bits as layer by
    /// layer) and records only its output.
    pub fn forward(&self, t: &mut Tape<'_>, x: Var) -> Result<Var> {
        self.forward_read(t, x, false)
    }

    /// [`Mlp::forward`] with the parameters read as constants (gradients reach `x` only; the
    /// detached Q and latent of TD-MPC2's policy loss). On a no-grad tape the same as
    /// [`Mlp::forward`].
    pub fn forward_detached(&self, t: &mut Tape<'_>, x: Var) -> Result<Var> {
        self.forward_read(t, x, true)
    }

    /// Layer by layer on a recording tape (parameters detached or not), else
    /// [`Mlp::forward_untaped`].
    fn forward_read(&self, t: &mut Tape<'_>, x: Var, detached: bool) -> Result<Var> {
        if !t.grad_enabled() {
            return self.forward_untaped(t, x);
        }
        let mut h = x;
        for layer in &self.hidden {
            h = layer.forward_read(t, h, detached)?;
        }
        self.output.forward_read(t, h, detached)
    }

    /// [`Mlp::forward`] on a no-grad tape: `x`'s value goes to [`Mlp::forward_into`] without
    /// a copy and the output is recorded as a constant.
    fn forward_untaped(&self, t: &mut Tape<'_>, x: Var) -> Result<Var> {
        t.check("Mlp::forward", x)?;
        let din = self.in_dim();
        if x.cols() != din {
            let first = self.hidden.first().map_or(&self.output, |h| &h.linear);
            return Err(TensorError::ShapeMismatch {
                op: "Mlp::forward",
                lhs: x.shp(),
                rhs: crate::error::Shape(first.in_dim(), first.out_dim()),
            });
        }
        let (rows, dout) = (x.rows(), self.out_dim());
        let mut out = t.take(rows * dout);
        let params = t.params();
        t.with_value_and_ws(x, |xs, ws| {
            self.forward_into(params, ws, xs, rows, &mut out)
        })?;
        crate::profile::forward("mlp, no grad (paneled forward_into)");
        Ok(t.push(rows, dout, out, Vec::new(), Op::Constant, false))
    }

    /// Inference without a tape: the MLP on `rows` rows of the row-major slice `x`
    /// (`rows × in`), written into `out` (`rows × out`). Sequential products take
    /// `FORWARD_PANEL_ROWS` (256) rows at a time through every layer (the per-row kernels are
    /// those of the layer-by-layer [`Mlp::forward`] on a recording tape, and so is the
    /// result, bit for bit), without copying the input or the output: the hidden activations
    /// live in two buffers of `ws`'s pool, so a warmed-up call allocates nothing. Products
    /// use `ws`'s parallelism.
    pub fn forward_into(
        &self,
        params: &ParamStore,
        ws: &mut Workspace,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
    ) -> Result<()> {
        let (din, dout) = (self.in_dim(), self.out_dim());
        for (what, len, cols) in [("input", x.len(), din), ("output", out.len(), dout)] {
            if len != rows * cols {
                return Err(TensorError::Invalid {
                    op: "Mlp::forward_into",
                    reason: format!("{what} of length {len} for {rows} rows of width {cols}"),
                });
            }
        }
        // Every weight `in × out` and every vector `1 × out` (a store edited by hand could
        // break this; the tape path checks the same).
        let check = |id: Option<ParamId>, want: (usize, usize)| -> Result<()> {
            let Some(id) = id else { return Ok(()) };
            let got = params.get(id).shape();
            if got != want {
                return Err(TensorError::ShapeMismatch {
                    op: "Mlp::forward_into (parameter)",
                    lhs: crate::error::Shape(got.0, got.1),
                    rhs: crate::error::Shape(want.0, want.1),
                });
            }
            Ok(())
        };
        let mut k = din;
        let layers = self.hidden.iter().map(|h| (&h.linear, Some(h)));
        for (lin, normed) in layers.chain([(&self.output, None)]) {
            let cols = lin.out_dim();
            check(Some(lin.weight), (k, cols))?;
            check(lin.bias, (1, cols))?;
            check(normed.map(|h| h.ln_weight), (1, cols))?;
            check(normed.map(|h| h.ln_bias), (1, cols))?;
            k = cols;
        }
        let widest = self.hidden.iter().map(|h| h.linear.out_dim()).max();
        let widest = widest.unwrap_or(0);
        let par = ws.par;
        // Sequential products run the whole MLP on one panel of rows at a time, so every
        // layer's input and output stay in cache; a parallel product keeps all rows at once.
        let panel = if matches!(par, Par::Seq) {
            FORWARD_PANEL_ROWS.min(rows)
        } else {
            rows
        };
        let out_w = params.get(self.output.weight).data();
        let out_b = self.output.bias.map(|b| params.get(b).data());
        // Layer i writes buffer i % 2 and reads the other one (the input for i = 0).
        let mut bufs = [ws.pool.take(panel * widest), ws.pool.take(panel * widest)];
        for r0 in (0..rows).step_by(panel.max(1)) {
            let n = panel.min(rows - r0);
            let xp = &x[r0 * din..(r0 + n) * din];
            let mut width = din;
            for (i, layer) in self.hidden.iter().enumerate() {
                let cols = layer.linear.out_dim();
                let block = FusedBlock {
                    w: params.get(layer.linear.weight).data(),
                    cols,
                    bias: layer.linear.bias.map(|b| params.get(b).data()),
                    gamma: params.get(layer.ln_weight).data(),
                    beta: params.get(layer.ln_bias).data(),
                };
                let [b0, b1] = &mut bufs;
                let (dst, prev) = if i % 2 == 0 { (b0, b1) } else { (b1, b0) };
                let src: &[f32] = if i == 0 { xp } else { &prev[..n * width] };
                block.forward_whole(&mut dst[..n * cols], src, n, par);
                width = cols;
            }
            let src: &[f32] = match self.hidden.len() {
                0 => xp,
                l => &bufs[(l - 1) % 2][..n * width],
            };
            let dst = &mut out[r0 * dout..(r0 + n) * dout];
            linear_into(dst, src, n, out_w, dout, out_b, par);
        }
        let [b0, b1] = bufs;
        ws.pool.give(b0);
        ws.pool.give(b1);
        Ok(())
    }
}

impl Module for Mlp {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        for h in &self.hidden {
            h.collect_params(out);
        }
        self.output.collect_params(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gradcheck::{GradCheckConfig, check_gradients};
    use crate::param::Gradients;
    use crate::tape::Workspace;
    use crate::testutil::rand_t;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn names_follow_the_module_convention() {
        let mut store = ParamStore::new();
        let mlp = Mlp::new(
            &mut store,
            "basis",
            &MlpConfig::new(&[71, 128, 64]),
            &mut ChaCha8Rng::seed_from_u64(0),
        )
        .unwrap();
        let names: Vec<&str> = mlp.params().iter().map(|&id| store.name(id)).collect();
        assert_eq!(
            names,
            [
                "basis.layer0.weight",
                "basis.layer0.bias",
                "basis.layer0.ln_gamma",
                "basis.layer0.ln_beta",
                "basis.out.weight",
                "basis.out.bias"
            ]
        );
        assert_eq!(store.get(mlp.output.weight).shape(), (128, 64));
        assert_eq!(store.ids_with_prefix("basis"), mlp.params());
        assert!(
            Mlp::new(
                &mut store,
                "bad",
                &MlpConfig::new(&[3]),
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
        );
        assert!(
            Mlp::new(
                &mut store,
                "basis",
                &MlpConfig::new(&[3, 4]),
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
        );
    }

    #[test]
    fn parameter_gradients_match_finite_differences() {
        // The same MLP written with variables (checked by finite differences) and with
        // parameters (the store path): parameter gradients must equal the variable ones.
        let mut store = ParamStore::new();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cfg = MlpConfig {
            dims: vec![3, 5, 4, 2],
            init: Init::XavierUniform,
            zero_output: false,
        };
        let mlp = Mlp::new(&mut store, "m", &cfg, &mut rng).unwrap();
        for id in store.ids() {
            let (r, c) = store.get(id).shape();
            *store.get_mut(id) = rand_t(r, c, -1.0, 1.0, 100 + id.index() as u64);
        }
        let x = rand_t(6, 3, -1.0, 1.0, 7);
        let ids = mlp.params();
        let mut inputs = vec![x.clone()];
        inputs.extend(ids.iter().map(|&id| store.get(id).clone()));
        let forward = |t: &mut Tape<'_>, v: &[Var]| -> Result<Var> {
            let mut h = v[0];
            let mut k = 1;
            for _ in 0..2 {
                h = t.linear_ln_mish(h, v[k], Some(v[k + 1]), Some(v[k + 2]), Some(v[k + 3]))?;
                k += 4;
            }
            let y = t.linear(h, v[k], Some(v[k + 1]))?;
            let y = t.square(y)?;
            t.sum(y)
        };
        let report = check_gradients(&inputs, &GradCheckConfig::default(), forward).unwrap();
        assert!(report.passed(), "{report:?}");
        let mut ws = Workspace::new();
        let mut grads = Gradients::new(&store);
        let mut t = Tape::new(&store, &mut ws);
        let xv = t.variable(&x);
        let vars: Vec<Var> = ids.iter().map(|&id| t.param(id)).collect();
        let y = mlp.forward(&mut t, xv).unwrap();
        let y = t.square(y).unwrap();
        let loss = t.sum(y).unwrap();
        t.backward(loss, &mut grads).unwrap();
        drop(t);
        let mut t = Tape::new(&store, &mut ws);
        let mut all = vec![t.variable(&x)];
        all.extend(inputs[1..].iter().map(|p| t.variable(p)));
        let l2 = forward(&mut t, &all).unwrap();
        let mut g2 = Gradients::new(&store);
        t.backward(l2, &mut g2).unwrap();
        for (k, &id) in ids.iter().enumerate() {
            let want = t.grad(all[k + 1]).unwrap();
            for (a, b) in grads.get(id).data().iter().zip(want) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                    "{}: {a} vs {b}",
                    store.name(id)
                );
            }
        }
        assert_eq!(vars.len(), ids.len());
    }

    #[test]
    fn forward_into_and_the_no_grad_tape_equal_the_layer_by_layer_forward() {
        let mut store = ParamStore::new();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        // 600 rows: two whole panels of FORWARD_PANEL_ROWS and a partial one.
        for (dims, rows) in [
            (vec![5, 40, 70, 3], 600),
            (vec![6, 2], 9),
            (vec![3, 17, 4], 1),
        ] {
            let cfg = MlpConfig {
                dims: dims.clone(),
                init: Init::XavierUniform,
                zero_output: false,
            };
            let mlp = Mlp::new(&mut store, &format!("m{}", dims.len()), &cfg, &mut rng).unwrap();
            for &id in &mlp.params() {
                let (r, c) = store.get(id).shape();
                *store.get_mut(id) = rand_t(r, c, -1.0, 1.0, 50 + id.index() as u64);
            }
            let x = rand_t(rows, dims[0], -1.0, 1.0, 9);
            let mut ws = Workspace::new();
            // The recording tape runs layer by layer (one fused op per hidden layer).
            let want = {
                let mut t = Tape::new(&store, &mut ws);
                let xv = t.constant(&x);
                let y = mlp.forward(&mut t, xv).unwrap();
                // The input, 4 parameters and the op per hidden layer, 2 and the output's op.
                assert_eq!(t.len(), 1 + 5 * (dims.len() - 2) + 3);
                t.to_tensor(y)
            };
            let untaped = {
                let mut t = Tape::no_grad(&store, &mut ws);
                let xv = t.constant(&x);
                let y = mlp.forward(&mut t, xv).unwrap();
                assert_eq!(t.len(), 2, "the input and the output only");
                t.to_tensor(y)
            };
            assert_eq!(untaped.data(), want.data(), "dims {dims:?}");
            let mut t = Tape::no_grad(&store, &mut ws);
            let xv = t.constant_ref(&x);
            let y = mlp.forward(&mut t, xv).unwrap();
            assert_eq!(t.value(y), want.data(), "dims {dims:?}, borrowed input");
            drop(t);
            let mut out = vec![f32::NAN; rows * mlp.out_dim()];
            mlp.forward_into(&store, &mut ws, x.data(), rows, &mut out)
                .unwrap();
            assert_eq!(out, want.data(), "dims {dims:?}");
            // Warmed up, the scratch buffers come from the pool and go back.
            let pooled = ws.pooled();
            out.fill(f32::NAN);
            mlp.forward_into(&store, &mut ws, x.data(), rows, &mut out)
                .unwrap();
            assert_eq!(out, want.data(), "dims {dims:?}");
            assert_eq!(ws.pooled(), pooled, "dims {dims:?}");
            let err = mlp
                .forward_into(&store, &mut ws, &x.data()[1..], rows, &mut out)
                .unwrap_err();
            assert!(err.to_string().contains("input of length"), "{err}");
        }
        // A parameter replaced with a wrong shape is an error, not a panic.
        let mlp = Mlp::new(&mut store, "bad", &MlpConfig::new(&[2, 4, 1]), &mut rng).unwrap();
        *store.get_mut(mlp.hidden[0].ln_weight) = Tensor::zeros(1, 3);
        let mut ws = Workspace::new();
        let mut out = [0.0f32; 2];
        let err = mlp
            .forward_into(&store, &mut ws, &[0.0; 4], 2, &mut out)
            .unwrap_err();
        assert!(err.to_string().contains("Mlp::forward_into"), "{err}");
        // On a no-grad tape: the same error, and an input of the wrong width names both
        // shapes; a parameter as the input is read from the store.
        let mut t = Tape::no_grad(&store, &mut ws);
        let x = t.constant(&Tensor::zeros(2, 2));
        let err = mlp.forward(&mut t, x).unwrap_err();
        assert!(err.to_string().contains("Mlp::forward_into"), "{err}");
        let x = t.constant(&Tensor::zeros(2, 3));
        let err = mlp.forward(&mut t, x).unwrap_err();
        assert!(err.to_string().contains("Mlp::forward"), "{err}");
        assert!(err.to_string().contains("[2 x 3] and [2 x 4]"), "{err}");
        drop(t);
        let sq = Mlp::new(&mut store, "sq", &MlpConfig::new(&[4, 4, 3]), &mut rng).unwrap();
        let w = sq.hidden[0].linear.weight;
        let want = {
            let mut t = Tape::new(&store, &mut ws);
            let xv = t.param_detached(w);
            let y = sq.forward(&mut t, xv).unwrap();
            t.to_tensor(y)
        };
        let mut t = Tape::no_grad(&store, &mut ws);
        let xv = t.param(w);
        let y = sq.forward(&mut t, xv).unwrap();
        assert_eq!(t.value(y), want.data());
        assert_eq!(
            t.value(xv),
            store.get(w).data(),
            "the input is left as it was"
        );
    }

    #[test]
    fn forward_detached_sends_gradient_to_the_input_only() {
        let mut store = ParamStore::new();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mlp = Mlp::new(&mut store, "d", &MlpConfig::new(&[3, 6, 2]), &mut rng).unwrap();
        let x = rand_t(4, 3, -1.0, 1.0, 8);
        let mut ws = Workspace::new();
        let mut run = |detached: bool| {
            let mut grads = Gradients::new(&store);
            let mut t = Tape::new(&store, &mut ws);
            let xv = t.variable(&x);
            let y = if detached {
                mlp.forward_detached(&mut t, xv).unwrap()
            } else {
                mlp.forward(&mut t, xv).unwrap()
            };
            let y2 = t.square(y).unwrap();
            let loss = t.sum(y2).unwrap();
            t.backward(loss, &mut grads).unwrap();
            let out = (t.value(y).to_vec(), t.grad(xv).unwrap().to_vec());
            (out, grads)
        };
        let ((y_d, gx_d), grads_d) = run(true);
        let ((y, gx), grads) = run(false);
        assert_eq!(y_d, y, "the same forward");
        assert_eq!(gx_d, gx, "the same input gradient");
        for id in mlp.params() {
            assert!(grads_d.get(id).data().iter().all(|&g| g == 0.0));
            assert!(grads.get(id).data().iter().any(|&g| g != 0.0));
        }
    }

    #[test]
    fn zero_output_gives_zero_predictions() {
        let mut store = ParamStore::new();
        let mlp = Mlp::new(
            &mut store,
            "q",
            &MlpConfig::new(&[4, 8, 3]).zero_output(),
            &mut ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
        let mut ws = Workspace::new();
        let mut t = Tape::no_grad(&store, &mut ws);
        let x = t.constant(&rand_t(2, 4, -1.0, 1.0, 2));
        let y = mlp.forward(&mut t, x).unwrap();
        assert!(t.value(y).iter().all(|&v| v == 0.0));
    }
}
