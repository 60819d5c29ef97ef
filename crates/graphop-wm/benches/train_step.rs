//! The reference workload training step of GraphOp-WM (Hopper and HalfCheetah shapes).

use criterion::{Criterion, criterion_group, criterion_main};
use graphop_wm::graph_input::FamilyTopology;
use graphop_wm::perf::TrainStepWorkload;

fn train_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("train_step_ref");
    group.sample_size(10);
    for (name, family) in [
        ("hopper", FamilyTopology::hopper()),
        ("half_cheetah", FamilyTopology::half_cheetah()),
    ] {
        let mut w = TrainStepWorkload::reference(&family).expect("reference workload");
        group.bench_function(name, |b| b.iter(|| w.step().expect("step")));
    }
    group.finish();
}

criterion_group!(benches, train_step);
criterion_main!(benches);
