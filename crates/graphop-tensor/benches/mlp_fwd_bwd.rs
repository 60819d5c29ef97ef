//! `mlp_fwd_bwd`: one training step (forward + backward + Adam) of the 64 → 128 → 128 → 64
//! LayerNorm + Mish MLP on 1024 and 4096 rows, next to `raw_gemm` (the same matrix products
//! called directly through faer), and the no-grad forward (on a tape, and tape-free into a
//! caller buffer) next to its 3 raw products.
//! Throughput is reported in FLOP of the matrix products (criterion prints GFLOP/s as
//! "elements/s" with 1 element = 1 FLOP).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use faer::Par;
use graphop_tensor::perf::MlpStepBench;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    for rows in [1024usize, 4096] {
        let mut b = MlpStepBench::new(rows, Par::Seq).expect("bench setup");
        let mut g = c.benchmark_group(format!("mlp_fwd_bwd/{rows}"));
        g.throughput(Throughput::Elements(b.step_flops() as u64));
        g.bench_function("step", |bch| {
            bch.iter(|| black_box(b.step().expect("step")))
        });
        g.bench_function("raw_gemm", |bch| bch.iter(|| b.raw_gemm_step()));
        g.finish();
        let mut g = c.benchmark_group(format!("mlp_forward/{rows}"));
        g.throughput(Throughput::Elements(b.forward_flops() as u64));
        g.bench_function("no_grad", |bch| {
            bch.iter(|| black_box(b.forward().expect("forward")))
        });
        g.bench_function("no_grad_into", |bch| {
            bch.iter(|| black_box(b.forward_into().expect("forward_into")))
        });
        g.bench_function("raw_gemm", |bch| bch.iter(|| b.raw_forward()));
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
