//! An analytic count of the floating-point operations of the dense layers, for reporting
//! the achieved GFLOP/s of a training step (`cargo xtask perf train`).
//!
//! Every matrix product of the models with trained weights goes through [`crate::nn`]'s
//! `Linear` and `Mlp`; each records `2·rows·in·out` forward FLOPs while a count is active
//! ([`count`]). The backward pass is counted per layer from how its weights are read:
//! trained weights cost `dX = dY·Wᵀ` and `dW = Xᵀ·dY` (2 × forward), detached weights only
//! `dX` (1 × forward), nothing on a no-gradient tape or inside [`no_backward`] (encodings of
//! constant targets, whose inputs and weights both carry no gradient). The per-graph
//! `N × N` operator products, the QR and the readout's query scores are not counted (each
//! below 0.1 % of a step at `ref`); elementwise work is not counted.

use std::cell::Cell;

/// FLOPs counted while [`count`] ran.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlopCount {
    /// Forward FLOPs of the dense layers.
    pub forward: f64,
    /// Backward FLOPs of the dense layers (see the module doc).
    pub backward: f64,
}

impl FlopCount {
    /// Forward plus backward.
    pub fn total(&self) -> f64 {
        self.forward + self.backward
    }
}

thread_local! {
    static ACTIVE: Cell<Option<FlopCount>> = const { Cell::new(None) };
    static NO_BACKWARD: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with counting enabled on this thread and returns its result with the count.
pub fn count<T>(f: impl FnOnce() -> T) -> (T, FlopCount) {
    let outer = ACTIVE.with(|a| a.replace(Some(FlopCount::default())));
    let out = f();
    let counted = ACTIVE.with(|a| a.replace(outer)).unwrap_or_default();
    if let Some(mut o) = outer {
        o.forward += counted.forward;
        o.backward += counted.backward;
        ACTIVE.with(|a| a.set(Some(o)));
    }
    (out, counted)
}

/// Adds `c` (counted on another thread, e.g. a data-parallel shard) to this thread's
/// running count, if any.
pub(crate) fn add(c: FlopCount) {
    ACTIVE.with(|a| {
        if let Some(mut o) = a.get() {
            o.forward += c.forward;
            o.backward += c.backward;
            a.set(Some(o));
        }
    });
}

/// Runs `f` with the layers it records marked as having no backward pass.
pub fn no_backward<T>(f: impl FnOnce() -> T) -> T {
    let outer = NO_BACKWARD.with(|n| n.replace(true));
    let out = f();
    NO_BACKWARD.with(|n| n.set(outer));
    out
}

/// Records one dense layer `rows × fan_in → fan_out`; `backward_factor` is 2 for trained
/// weights on a gradient tape, 1 for detached weights, 0 without a gradient.
pub(crate) fn record(rows: usize, fan_in: usize, fan_out: usize, backward_factor: f64) {
    ACTIVE.with(|a| {
        if let Some(mut c) = a.get() {
            let f = 2.0 * rows as f64 * fan_in as f64 * fan_out as f64;
            c.forward += f;
            if !NO_BACKWARD.with(Cell::get) {
                c.backward += backward_factor * f;
            }
            a.set(Some(c));
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_nest_and_respect_no_backward() {
        let ((), outer) = count(|| {
            record(10, 3, 4, 2.0);
            let ((), inner) = count(|| no_backward(|| record(1, 2, 5, 1.0)));
            assert_eq!(
                inner,
                FlopCount {
                    forward: 20.0,
                    backward: 0.0
                }
            );
        });
        assert_eq!(
            outer,
            FlopCount {
                forward: 260.0,
                backward: 480.0
            }
        );
        record(1, 1, 1, 2.0);
        let ((), none) = count(|| ());
        assert_eq!(none.total(), 0.0, "nothing is recorded outside a count");
    }
}
