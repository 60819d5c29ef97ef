//! The planner's inner loop on GraphOp-WM (`ref` sizes): one batched `step` (reward and next
//! latent) of 512 candidates on one prepared morphology, and the terminal value.

use criterion::{Criterion, criterion_group, criterion_main};
use graphop_tensor::Tensor;
use graphop_wm::graph_input::FamilyTopology;
use graphop_wm::{GraphOpWm, MorphologyBatch, ObservationBatch, WmConfig, WorldModel};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn plan_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("plan_step_ref_512");
    group.sample_size(20);
    for (name, family) in [
        ("hopper", FamilyTopology::hopper()),
        ("half_cheetah", FamilyTopology::half_cheetah()),
    ] {
        let cfg = WmConfig::reference_on_schema(4);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut u = |r: usize, c: usize| Tensor::uniform(r, c, -1.0, 1.0, &mut rng);
        let (n, e, a) = (family.n_nodes(), family.n_joints(), family.n_actuators());
        let morph = MorphologyBatch::new(
            family.clone(),
            1,
            u(n, cfg.dims.node_static),
            u(e, cfg.dims.edge_static),
        )
        .expect("batch");
        let obs = ObservationBatch {
            node_features: u(n, cfg.dims.node_dynamic),
            joint_state: u(e, 2),
            flat: None,
        };
        let actions = u(512, a);
        let mut model = GraphOpWm::new(cfg, 0).expect("model");
        let ctx = model.prepare(&morph).expect("prepare");
        let z = model.encode(&ctx, &obs).expect("encode").repeat(512);
        let ctx = ctx.repeat(512);
        group.bench_function(format!("{name}/step"), |b| {
            b.iter(|| model.step(&ctx, &z, &actions).expect("step"))
        });
        group.bench_function(format!("{name}/target_value"), |b| {
            b.iter(|| model.target_value(&ctx, &z).expect("value"))
        });
    }
    group.finish();
}

criterion_group!(benches, plan_step);
criterion_main!(benches);
