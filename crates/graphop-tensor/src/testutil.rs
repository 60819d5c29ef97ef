//! Helpers shared by the unit tests.

use crate::error::Result;
use crate::gradcheck::{GradCheckConfig, check_gradients};
use crate::tape::{Tape, Var};
use crate::tensor::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Uniform entries on `[lo, hi)` from a seed.
pub(crate) fn rand_t(rows: usize, cols: usize, lo: f32, hi: f32, seed: u64) -> Tensor {
    Tensor::uniform(rows, cols, lo, hi, &mut ChaCha8Rng::seed_from_u64(seed))
}

/// Uniform magnitudes on `[0.2, 1.5)` with random signs: away from the kink at 0.
pub(crate) fn rand_signed_away(rows: usize, cols: usize, seed: u64) -> Tensor {
    let m = rand_t(rows, cols, 0.2, 1.5, seed);
    let s = rand_t(rows, cols, -1.0, 1.0, seed ^ 0x5eed);
    let data = m
        .data()
        .iter()
        .zip(s.data())
        .map(|(&a, &b)| if b < 0.0 { -a } else { a })
        .collect();
    Tensor::from_vec(rows, cols, data).unwrap()
}

/// Asserts that the backward of `f` matches finite differences at `inputs`.
pub(crate) fn assert_grads<F>(inputs: &[Tensor], f: F)
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    assert_grads_with(inputs, &GradCheckConfig::default(), f);
}

/// [`assert_grads`] with explicit tolerances.
pub(crate) fn assert_grads_with<F>(inputs: &[Tensor], cfg: &GradCheckConfig, f: F)
where
    F: Fn(&mut Tape<'_>, &[Var]) -> Result<Var>,
{
    let report = check_gradients(inputs, cfg, f).expect("function under test failed");
    assert!(report.passed(), "gradient check failed: {report:?}");
    assert!(report.checked > 0);
}
