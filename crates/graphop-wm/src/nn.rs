//! Building blocks: `Linear` and the TD-MPC2 MLP (Linear → LayerNorm → Mish hidden layers, a
//! plain Linear output), registered by path in a [`ParamStore`].

use crate::error::Result;
use graphop_tensor::{Init, MlpConfig, Module, ParamId, ParamStore, Tape, Tensor, Var};
use rand::Rng;

/// How a module reads its parameters on a tape.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamMode {
    /// Parameters with gradient.
    Train,
    /// Parameters as constants (the detached Q and z_e of the TD-MPC2 policy loss).
    Detached,
}

/// Records a dense layer on `tape` read in `mode` with the FLOP counter.
fn count(tape: &Tape<'_>, rows: usize, fan_in: usize, fan_out: usize, mode: ParamMode) {
    let backward = match (tape.grad_enabled(), mode) {
        (false, _) => 0,
        (true, ParamMode::Train) => 2,
        (true, ParamMode::Detached) => 1,
    };
    crate::flops::record(rows, fan_in, fan_out, backward);
}

fn read(tape: &mut Tape<'_>, id: ParamId, mode: ParamMode) -> Var {
    match mode {
        ParamMode::Train => tape.param(id),
        ParamMode::Detached => tape.param_detached(id),
    }
}

/// Affine map `x·W + b`, `W: in × out`, truncated-normal init, zero bias.
#[derive(Clone, Debug)]
pub struct Linear {
    w: ParamId,
    b: ParamId,
    in_dim: usize,
    out_dim: usize,
}

impl Linear {
    /// Registers `{name}.weight` and `{name}.bias`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        in_dim: usize,
        out_dim: usize,
        std: f32,
        rng: &mut R,
    ) -> Result<Self> {
        let w = store.add(
            format!("{name}.weight"),
            Tensor::trunc_normal(in_dim, out_dim, std, rng),
        )?;
        let b = store.add(format!("{name}.bias"), Tensor::zeros(1, out_dim))?;
        Ok(Self {
            w,
            b,
            in_dim,
            out_dim,
        })
    }

    /// Registers a Linear whose weight is zero (TD-MPC2 zeroes the last layer of reward and Q).
    pub fn new_zero(
        store: &mut ParamStore,
        name: &str,
        in_dim: usize,
        out_dim: usize,
    ) -> Result<Self> {
        let w = store.add(format!("{name}.weight"), Tensor::zeros(in_dim, out_dim))?;
        let b = store.add(format!("{name}.bias"), Tensor::zeros(1, out_dim))?;
        Ok(Self {
            w,
            b,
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

    /// `x·W + b`.
    pub fn forward(&self, tape: &mut Tape<'_>, x: Var) -> Result<Var> {
        self.forward_mode(tape, x, ParamMode::Train)
    }

    /// `x·W + b` reading the parameters in `mode`.
    pub fn forward_mode(&self, tape: &mut Tape<'_>, x: Var, mode: ParamMode) -> Result<Var> {
        let w = read(tape, self.w, mode);
        let b = read(tape, self.b, mode);
        count(tape, x.rows(), w.rows(), w.cols(), mode);
        Ok(tape.linear(x, w, Some(b))?)
    }
}

impl Module for Linear {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        out.extend([self.w, self.b]);
    }
}

/// TD-MPC2's `mlp(in, hidden, out)`: the tensor core's [`graphop_tensor::Mlp`] (each hidden
/// layer the fused Linear → LayerNorm (affine) → Mish block, the output a plain Linear) with
/// the parameter modes and the FLOP counter on top. On a no-grad tape the whole MLP is one
/// paneled call of [`graphop_tensor::Mlp::forward_into`] (the same bits as layer by layer).
#[derive(Clone, Debug)]
pub struct Mlp {
    inner: graphop_tensor::Mlp,
}

impl Mlp {
    /// Registers `{name}.layer{k}.{weight,bias,ln_gamma,ln_beta}` for every hidden width and
    /// `{name}.out.{weight,bias}`.
    pub fn new<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        in_dim: usize,
        hidden: &[usize],
        out_dim: usize,
        std: f32,
        rng: &mut R,
    ) -> Result<Self> {
        Self::build(store, name, in_dim, hidden, out_dim, std, rng, false)
    }

    /// As [`Mlp::new`] with a zero output weight (reward and Q heads, as in TD-MPC2).
    pub fn new_zero_out<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        in_dim: usize,
        hidden: &[usize],
        out_dim: usize,
        std: f32,
        rng: &mut R,
    ) -> Result<Self> {
        Self::build(store, name, in_dim, hidden, out_dim, std, rng, true)
    }

    #[allow(clippy::too_many_arguments)]
    fn build<R: Rng + ?Sized>(
        store: &mut ParamStore,
        name: &str,
        in_dim: usize,
        hidden: &[usize],
        out_dim: usize,
        std: f32,
        rng: &mut R,
        zero_out: bool,
    ) -> Result<Self> {
        let mut dims = Vec::with_capacity(hidden.len() + 2);
        dims.push(in_dim);
        dims.extend_from_slice(hidden);
        dims.push(out_dim);
        let cfg = MlpConfig {
            dims,
            init: Init::TruncNormal(std),
            zero_output: zero_out,
        };
        Ok(Self {
            inner: graphop_tensor::Mlp::new(store, name, &cfg, rng)?,
        })
    }

    /// Output width.
    pub fn out_dim(&self) -> usize {
        self.inner.out_dim()
    }

    /// Applies the MLP to each row of `x`.
    pub fn forward(&self, tape: &mut Tape<'_>, x: Var) -> Result<Var> {
        self.forward_mode(tape, x, ParamMode::Train)
    }

    /// Applies the MLP reading the parameters in `mode`.
    pub fn forward_mode(&self, tape: &mut Tape<'_>, x: Var, mode: ParamMode) -> Result<Var> {
        let mut fan_in = x.cols();
        let hidden = self.inner.hidden.iter().map(|h| h.linear.out_dim());
        for fan_out in hidden.chain([self.inner.out_dim()]) {
            count(tape, x.rows(), fan_in, fan_out, mode);
            fan_in = fan_out;
        }
        Ok(match mode {
            ParamMode::Train => self.inner.forward(tape, x)?,
            ParamMode::Detached => self.inner.forward_detached(tape, x)?,
        })
    }
}

impl Module for Mlp {
    fn collect_params(&self, out: &mut Vec<ParamId>) {
        self.inner.collect_params(out);
    }
}
