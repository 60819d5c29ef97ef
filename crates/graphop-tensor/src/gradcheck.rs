//! Gradient checking by central finite differences.
//!
//! The function under test maps some input tensors to one output `y`. The check compares
//! the analytic vector–Jacobian product `wᵀ·∂y/∂x` (one backward pass seeded with a fixed
//! random `w`) with finite differences of the scalar `L(x) = Σ w ⊙ y(x)`, accumulated in
//! f64. The ops themselves run in f32, so the differences use a step `h` that is large
//! against f32 rounding (default 1e-2) and cancel the O(h²) truncation error by Richardson
//! extrapolation, `D = (4·D(h/2) − D(h)) / 3`, leaving O(h⁴). An entry passes when
//! `|analytic − numeric| ≤ atol + rtol·max(|analytic|, |numeric|)`; the defaults
//! (rtol 1e-2, atol 1e-3) sit well above the f32 noise of smooth ops on inputs of order 1
//! and far below the error of a wrong or missing backward term. Inputs must stay away from
//! kinks (|x| near 0 for abs/relu, clamp bounds, the Huber threshold, two-hot bin edges).

use crate::error::Result;
use crate::param::{Gradients, ParamStore};
use crate::tape::{Tape, Var, Workspace};
use crate::tensor::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Step and tolerances of [`check_gradients`].
#[derive(Clone, Copy, Debug)]
pub struct GradCheckConfig {
    /// Finite-difference step `h` (the extrapolation also uses `h/2`).
    pub step: f32,
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Seed of the random projection `w`.
    pub seed: u64,
}

impl Default for GradCheckConfig {
    fn default() -> Self {
        Self {
            step: 1e-2,
            rtol: 1e-2,
            atol: 1e-3,
            seed: 0x6772_6164,
        }
    }
}

/// The worst entry of a gradient check.
#[derive(Clone, Debug, PartialEq)]
pub struct GradMismatch {
    /// Which input.
    pub input: usize,
    /// Row-major position in that input.
    pub index: usize,
    /// Gradient from backward.
    pub analytic: f64,
    /// Gradient from finite differences.
    pub numeric: f64,
}

/// Outcome of [`check_gradients`].
#[derive(Clone, Debug)]
pub struct GradCheckReport {
    /// Number of input entries checked.
    pub checked: usize,
    /// Entries outside the tolerance.
    pub failures: usize,
    /// Largest `|analytic − numeric|`.
    pub max_abs_err: f64,
    /// The entry with the largest error relative to the tolerance.
    pub worst: Option<GradMismatch>,
}

impl GradCheckReport {
    /// Whether every entry is within tolerance.
    pub fn passed(&self) -> bool {
        self.failures == 0
    }
}

fn projected(
    inputs: &[Tensor],
    w: &[f32],
    f: &dyn Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
    ws: &mut Workspace,
    store: &ParamStore,
) -> Result<f64> {
    let mut t = Tape::no_grad(store, ws);
    let vars: Vec<Var> = inputs.iter().map(|x| t.variable(x)).collect();
    let y = f(&mut t, &vars)?;
    Ok(t.value(y)
        .iter()
        .zip(w)
        .map(|(&a, &b)| a as f64 * b as f64)
        .sum())
}

/// Checks the backward pass of `f` at `inputs` (every input is differentiated).
pub fn check_gradients<F>(inputs: &[Tensor], cfg: &GradCheckConfig, f: F) -> Result<GradCheckReport>
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    let store = ParamStore::new();
    let mut ws = Workspace::new();
    let mut grads = Gradients::new(&store);
    let (w, analytic): (Vec<f32>, Vec<Vec<f64>>) = {
        let mut t = Tape::new(&store, &mut ws);
        let vars: Vec<Var> = inputs.iter().map(|x| t.variable(x)).collect();
        let y = f(&mut t, &vars)?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let w: Vec<f32> = (0..y.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
        t.backward_seeded(y, &w, &mut grads)?;
        let analytic = vars
            .iter()
            .map(|&v| match t.grad(v) {
                Some(g) => g.iter().map(|&x| x as f64).collect(),
                None => vec![0.0; v.len()],
            })
            .collect();
        (w, analytic)
    };
    let mut report = GradCheckReport {
        checked: 0,
        failures: 0,
        max_abs_err: 0.0,
        worst: None,
    };
    let mut worst_ratio = -1.0f64;
    let mut xs: Vec<Tensor> = inputs.to_vec();
    for (k, (input, analytic_k)) in inputs.iter().zip(&analytic).enumerate() {
        for (e, (&x0, &a)) in input.data().iter().zip(analytic_k).enumerate() {
            let at = |delta: f32, xs: &mut Vec<Tensor>, ws: &mut Workspace| -> Result<f64> {
                xs[k].data_mut()[e] = x0 + delta;
                let v = projected(xs, &w, &f, ws, &store);
                xs[k].data_mut()[e] = x0;
                v
            };
            let h = cfg.step;
            let d_h = (at(h, &mut xs, &mut ws)? - at(-h, &mut xs, &mut ws)?) / (2.0 * h as f64);
            let h2 = h / 2.0;
            let d_h2 = (at(h2, &mut xs, &mut ws)? - at(-h2, &mut xs, &mut ws)?) / (2.0 * h2 as f64);
            let numeric = (4.0 * d_h2 - d_h) / 3.0;
            let err = (a - numeric).abs();
            let tol = cfg.atol + cfg.rtol * a.abs().max(numeric.abs());
            report.checked += 1;
            report.max_abs_err = report.max_abs_err.max(err);
            if err > tol {
                report.failures += 1;
            }
            if err / tol > worst_ratio {
                worst_ratio = err / tol;
                report.worst = Some(GradMismatch {
                    input: k,
                    index: e,
                    analytic: a,
                    numeric,
                });
            }
        }
    }
    Ok(report)
}
