//! An analytic count of the floating-point operations of the dense layers, for reporting
//! the achieved GFLOP/s of a training step (`cargo xtask perf train`).
//!
//! Every matrix product of the models with trained weights goes through
//! [`Linear`](crate::Linear) and [`Mlp`](crate::Mlp); each records `2·rows·in·out` forward FLOPs while a count is active
//! ([`count`]). The backward pass is counted per layer from how its weights are read:
//! trained weights cost `dX = dY·Wᵀ` and `dW = Xᵀ·dY` (2 × forward), detached weights only
//! `dX` (1 × forward), nothing on a no-gradient tape or inside [`no_backward`] (encodings of
//! constant targets, whose inputs and weights both carry no gradient). The per-graph
//! `N × N` operator products, the QR and the readout's query scores are not counted (each
//! below 0.1 % of a step at `ref`); elementwise work is not counted.

use graphop_tensor::perf::Product;
use std::cell::{Cell, RefCell};

/// One dense layer `rows × fan_in → fan_out` as [`count`] saw it: the shapes of the matrix
/// products it costs, for timing those products alone (`cargo xtask perf … floor_ms`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DenseLayer {
    /// Rows of the input.
    pub rows: usize,
    /// Input width.
    pub fan_in: usize,
    /// Output width.
    pub fan_out: usize,
    /// Backward products: 2 for trained weights (`dX`, `dW`), 1 for detached weights (`dX`),
    /// 0 without a gradient or inside [`no_backward`].
    pub backward: u8,
}

impl DenseLayer {
    /// The layer's matrix products, in the tape's layouts: the forward `Y = X·W`
    /// (`rows × fan_in` by `fan_in × fan_out`), then `dX = dY·Wᵀ` and `dW = Xᵀ·dY` as far as
    /// [`DenseLayer::backward`] goes. Their FLOPs sum to what [`count`] records.
    pub fn products(&self) -> impl Iterator<Item = Product> + use<> {
        let (r, i, o) = (self.rows, self.fan_in, self.fan_out);
        let p = |m, k, n, a_t, b_t| Product { m, k, n, a_t, b_t };
        [
            p(r, i, o, false, false),
            p(r, o, i, false, true),
            p(i, r, o, true, false),
        ]
        .into_iter()
        .take(1 + usize::from(self.backward.min(2)))
    }
}

/// FLOPs (and the dense layers behind them) counted while [`count`] ran.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FlopCount {
    /// Forward FLOPs of the dense layers.
    pub forward: f64,
    /// Backward FLOPs of the dense layers (see the module doc).
    pub backward: f64,
    /// Every recorded layer, in the order recorded (a worker's layers after the caller's
    /// layers up to the point `add` merged them).
    pub layers: Vec<DenseLayer>,
}

impl FlopCount {
    /// Forward plus backward.
    pub fn total(&self) -> f64 {
        self.forward + self.backward
    }

    fn merge(&mut self, other: FlopCount) {
        self.forward += other.forward;
        self.backward += other.backward;
        self.layers.extend(other.layers);
    }
}

thread_local! {
    static ACTIVE: RefCell<Option<FlopCount>> = const { RefCell::new(None) };
    static NO_BACKWARD: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with counting enabled on this thread and returns its result with the count.
pub fn count<T>(f: impl FnOnce() -> T) -> (T, FlopCount) {
    let outer = ACTIVE.with(|a| a.replace(Some(FlopCount::default())));
    let out = f();
    let counted = ACTIVE.with(|a| a.replace(outer)).unwrap_or_default();
    add(counted.clone());
    (out, counted)
}

/// Adds `c` (counted on another thread, e.g. a data-parallel shard) to this thread's
/// running count, if any.
pub(crate) fn add(c: FlopCount) {
    ACTIVE.with(|a| {
        if let Some(o) = a.borrow_mut().as_mut() {
            o.merge(c);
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
pub(crate) fn record(rows: usize, fan_in: usize, fan_out: usize, backward_factor: u8) {
    ACTIVE.with(|a| {
        if let Some(c) = a.borrow_mut().as_mut() {
            let f = 2.0 * rows as f64 * fan_in as f64 * fan_out as f64;
            let backward = if NO_BACKWARD.with(Cell::get) {
                0
            } else {
                backward_factor
            };
            c.forward += f;
            c.backward += f64::from(backward) * f;
            c.layers.push(DenseLayer {
                rows,
                fan_in,
                fan_out,
                backward,
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_nest_and_respect_no_backward() {
        let ((), outer) = count(|| {
            record(10, 3, 4, 2);
            let ((), inner) = count(|| no_backward(|| record(1, 2, 5, 1)));
            assert_eq!((inner.forward, inner.backward), (20.0, 0.0));
            assert_eq!(inner.layers.len(), 1);
        });
        assert_eq!((outer.forward, outer.backward), (260.0, 480.0));
        let shapes: Vec<_> = outer.layers.iter().flat_map(DenseLayer::products).collect();
        // The trained layer's forward, dX and dW; the inner layer's forward only.
        let mkn: Vec<_> = shapes
            .iter()
            .map(|p| (p.m, p.k, p.n, p.a_t, p.b_t))
            .collect();
        assert_eq!(
            mkn,
            [
                (10, 3, 4, false, false),
                (10, 4, 3, false, true),
                (3, 10, 4, true, false),
                (1, 2, 5, false, false)
            ]
        );
        let flops: f64 = shapes.iter().map(Product::flops).sum();
        assert_eq!(flops, outer.total(), "the products are the counted FLOPs");
        record(1, 1, 1, 2);
        let ((), none) = count(|| ());
        assert_eq!(none.total(), 0.0, "nothing is recorded outside a count");
    }
}
