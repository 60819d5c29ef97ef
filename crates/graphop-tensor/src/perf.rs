//! The MLP step measured by the `mlp_fwd_bwd` bench and `cargo xtask perf mlp`: a 3-layer
//! MLP 64 → 128 → 128 → 64 (Linear → LayerNorm → Mish hidden layers) trained with MSE and
//! Adam, next to the same matrix products called directly through faer.

use crate::error::Result;
use crate::mlp::{Init, Mlp, MlpConfig};
use crate::ops::matmul::gemm;
use crate::optim::{Adam, AdamConfig};
use crate::param::{Gradients, Module, ParamStore};
use crate::tape::{Tape, Workspace};
use crate::tensor::Tensor;
use faer::Par;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Layer widths of the benchmark MLP.
pub const MLP_DIMS: [usize; 4] = [64, 128, 128, 64];

/// Everything one benchmark step needs, allocated once.
pub struct MlpStepBench {
    /// Number of input rows.
    pub rows: usize,
    store: ParamStore,
    mlp: Mlp,
    opt: Adam,
    ws: Workspace,
    grads: Gradients,
    x: Tensor,
    target: Tensor,
    par: Par,
    // Buffers of the raw-GEMM reference: activations, their gradients, weight gradients.
    raw: Vec<Vec<f32>>,
    // Output of the tape-free forward.
    out: Vec<f32>,
}

impl MlpStepBench {
    /// A seeded MLP, inputs and targets for `rows` rows; matrix products use `par`.
    pub fn new(rows: usize, par: Par) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut store = ParamStore::new();
        let cfg = MlpConfig {
            dims: MLP_DIMS.to_vec(),
            init: Init::XavierUniform,
            zero_output: false,
        };
        let mlp = Mlp::new(&mut store, "mlp", &cfg, &mut rng)?;
        let opt = Adam::new(AdamConfig::adam(3e-4), &store, mlp.params())?;
        let grads = Gradients::new(&store);
        let x = Tensor::uniform(rows, MLP_DIMS[0], -1.0, 1.0, &mut rng);
        let target = Tensor::uniform(rows, MLP_DIMS[3], -1.0, 1.0, &mut rng);
        let mut ws = Workspace::new();
        ws.set_parallelism(par);
        let mut raw: Vec<Vec<f32>> = [64, 128, 128, 64, 128, 128, 64]
            .iter()
            .map(|&c| vec![0.5f32; rows * c])
            .collect();
        raw.extend(
            [64 * 128, 128 * 128, 128 * 64]
                .iter()
                .map(|&n| vec![0f32; n]),
        );
        Ok(Self {
            rows,
            store,
            mlp,
            opt,
            ws,
            grads,
            x,
            target,
            par,
            raw,
            out: vec![0.0; rows * MLP_DIMS[3]],
        })
    }

    /// One training step: forward, MSE loss, backward, Adam. Returns the loss.
    pub fn step(&mut self) -> Result<f32> {
        self.grads.zero();
        let loss = {
            let mut t = Tape::new(&self.store, &mut self.ws);
            let x = t.constant_ref(&self.x);
            let y = self.mlp.forward(&mut t, x)?;
            let target = t.constant_ref(&self.target);
            let loss = t.mse(y, target)?;
            t.backward(loss, &mut self.grads)?;
            t.scalar(loss)?
        };
        self.opt.step(&mut self.store, &self.grads)?;
        Ok(loss)
    }

    /// The no-grad forward; returns the first output entry.
    pub fn forward(&mut self) -> Result<f32> {
        let mut t = Tape::no_grad(&self.store, &mut self.ws);
        let x = t.constant_ref(&self.x);
        let y = self.mlp.forward(&mut t, x)?;
        Ok(t.value(y)[0])
    }

    /// The no-grad forward without a tape ([`Mlp::forward_into`]: no input or output copy);
    /// returns the first output entry.
    pub fn forward_into(&mut self) -> Result<f32> {
        self.mlp.forward_into(
            &self.store,
            &mut self.ws,
            self.x.data(),
            self.rows,
            &mut self.out,
        )?;
        Ok(self.out[0])
    }

    /// The matrix products of one step called directly (3 forward, 3 weight gradients, 2
    /// input gradients — the first layer's input needs none).
    pub fn raw_gemm_step(&mut self) {
        self.raw_forward();
        let n = self.rows;
        let ids = self.mlp.params();
        let (w1, w2) = (self.store.get(ids[4]).data(), self.store.get(ids[8]).data());
        let [_, h1, h2, _, g2, g1, gy, dw0, dw1, dw2] = &mut self.raw[..] else {
            unreachable!("ten raw buffers")
        };
        let par = self.par;
        gemm(
            dw2,
            false,
            true,
            h2,
            (n, 128),
            true,
            gy,
            (n, 64),
            false,
            par,
        );
        gemm(
            g2,
            false,
            true,
            gy,
            (n, 64),
            false,
            w2,
            (128, 64),
            true,
            par,
        );
        gemm(
            dw1,
            false,
            true,
            h1,
            (n, 128),
            true,
            g2,
            (n, 128),
            false,
            par,
        );
        gemm(
            g1,
            false,
            true,
            g2,
            (n, 128),
            false,
            w1,
            (128, 128),
            true,
            par,
        );
        gemm(
            dw0,
            false,
            true,
            self.x.data(),
            (n, 64),
            true,
            g1,
            (n, 128),
            false,
            par,
        );
        std::hint::black_box(&self.raw);
    }

    /// The 3 forward matrix products called directly.
    pub fn raw_forward(&mut self) {
        let n = self.rows;
        let ids = self.mlp.params();
        let (w0, w1, w2) = (
            self.store.get(ids[0]).data(),
            self.store.get(ids[4]).data(),
            self.store.get(ids[8]).data(),
        );
        let [_, h1, h2, y, ..] = &mut self.raw[..] else {
            unreachable!("ten raw buffers")
        };
        gemm(
            h1,
            false,
            true,
            self.x.data(),
            (n, 64),
            false,
            w0,
            (64, 128),
            false,
            self.par,
        );
        gemm(
            h2,
            false,
            true,
            h1,
            (n, 128),
            false,
            w1,
            (128, 128),
            false,
            self.par,
        );
        gemm(
            y,
            false,
            true,
            h2,
            (n, 128),
            false,
            w2,
            (128, 64),
            false,
            self.par,
        );
        std::hint::black_box(&y);
    }

    /// Floating-point operations of the forward matrix products.
    pub fn forward_flops(&self) -> f64 {
        2.0 * self.rows as f64 * (64.0 * 128.0 + 128.0 * 128.0 + 128.0 * 64.0)
    }

    /// Floating-point operations of all matrix products of a step.
    pub fn step_flops(&self) -> f64 {
        let n = self.rows as f64;
        self.forward_flops() * 2.0 + 2.0 * n * (128.0 * 128.0 + 128.0 * 64.0)
    }
}

/// One matrix product `C = op(A)·op(B)` with `C: m × n` and inner size `k`, as a step's dense
/// layer makes it (`a_t`: `A` is stored `k × m` and read transposed, as `Xᵀ` in `dW = Xᵀ·dY`;
/// `b_t`: `B` is stored `n × k` and read transposed, as `Wᵀ` in `dX = dY·Wᵀ`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Product {
    /// Rows of `C`.
    pub m: usize,
    /// The inner size.
    pub k: usize,
    /// Columns of `C`.
    pub n: usize,
    /// `A` read transposed.
    pub a_t: bool,
    /// `B` read transposed.
    pub b_t: bool,
}

impl Product {
    /// `2·m·k·n`.
    pub fn flops(&self) -> f64 {
        2.0 * self.m as f64 * self.k as f64 * self.n as f64
    }
}

/// The products one worker runs, in order, with buffers for the largest of them.
struct FloorWorker {
    products: Vec<Product>,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

impl FloorWorker {
    fn new(products: Vec<Product>) -> Self {
        let max = |f: fn(&Product) -> usize| products.iter().map(f).max().unwrap_or(0);
        // Inputs of moderate size (no denormals, no overflow over any inner size).
        Self {
            a: vec![0.25; max(|p| p.m * p.k)],
            b: vec![0.5; max(|p| p.k * p.n)],
            c: vec![0.0; max(|p| p.m * p.n)],
            products,
        }
    }

    fn run(&mut self) {
        for p in &self.products {
            gemm(
                &mut self.c[..p.m * p.n],
                false,
                true,
                &self.a[..p.m * p.k],
                if p.a_t { (p.k, p.m) } else { (p.m, p.k) },
                p.a_t,
                &self.b[..p.k * p.n],
                if p.b_t { (p.n, p.k) } else { (p.k, p.n) },
                p.b_t,
                Par::Seq,
            );
        }
        std::hint::black_box(&self.c);
    }
}

/// The floor of a workload: its dense products alone, called directly through faer.
///
/// The products are split, in their order, into `workers` contiguous runs of about equal
/// FLOPs; [`ProductFloor::run`] runs the runs at once on rayon's pool, each product
/// sequential (`Par::Seq`) — the way GraphOp-WM's data-parallel shards and planner model
/// copies run their layers. Its wall time is what the workload would take if everything but
/// its matrix products were free.
pub struct ProductFloor {
    workers: Vec<FloorWorker>,
    flops: f64,
}

impl ProductFloor {
    /// Buffers for `products` split over `workers` (at least one).
    pub fn new(products: &[Product], workers: usize) -> Self {
        let workers = workers.max(1);
        let flops: f64 = products.iter().map(Product::flops).sum();
        let mut runs: Vec<Vec<Product>> = vec![Vec::new(); workers];
        let mut done = 0.0;
        for p in products {
            // The run whose share of the FLOPs this product starts in.
            let w = ((done / flops.max(f64::MIN_POSITIVE)) * workers as f64) as usize;
            runs[w.min(workers - 1)].push(*p);
            done += p.flops();
        }
        Self {
            workers: runs.into_iter().map(FloorWorker::new).collect(),
            flops,
        }
    }

    /// Runs every product once (the runs in parallel).
    pub fn run(&mut self) {
        use rayon::prelude::*;
        match &mut self.workers[..] {
            [one] => one.run(),
            many => many.par_iter_mut().for_each(FloorWorker::run),
        }
    }

    /// The FLOPs of one [`ProductFloor::run`].
    pub fn flops(&self) -> f64 {
        self.flops
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_splits_the_products_by_flops_in_order() {
        let p = |m, a_t| Product {
            m,
            k: 4,
            n: 3,
            a_t,
            b_t: !a_t,
        };
        let products = [p(10, false), p(10, true), p(5, false), p(15, true)];
        let mut floor = ProductFloor::new(&products, 2);
        assert_eq!(floor.flops(), 2.0 * 40.0 * 12.0);
        let runs: Vec<Vec<Product>> = floor.workers.iter().map(|w| w.products.clone()).collect();
        assert_eq!(runs, [products[..2].to_vec(), products[2..].to_vec()]);
        assert_eq!(floor.workers[1].c.len(), 45);
        floor.run();
        // Every entry of the last product on worker 1 is k · 0.25 · 0.5.
        assert!(floor.workers[1].c.iter().all(|&v| v == 0.5));
        let mut empty = ProductFloor::new(&[], 3);
        empty.run();
        assert_eq!(empty.flops(), 0.0);
    }
}
