//! The planner's own cost per decision at the reference planning step (horizon 3,
//! 6 iterations, 512 samples, 64 elites, 24 policy samples), with the exact point-mass model
//! standing in for the world model: its dynamics cost a few flops per candidate step, so the
//! time is the MPPI machinery (sampling, scoring, elite selection and moments, warm start)
//! that every world model pays on top of its own forward passes.
//!
//! Throughput is in candidate steps (6 × 512 × 3 = 9216 per decision); 3 and 6 actuators.
//! The oracle group plans Hopper with the true simulator at a reduced budget.
//!
//! Run: `cargo bench -p graphop-plan --bench plan`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use graphop_plan::{
    Mppi, MppiConfig, PlanOptions, PointMassEnv, PointMassModel, PointMassSpec, SimModel, SimState,
    WarmStart,
};
use graphop_sim::{Env, EnvConfig, LocomotionEnv, Task};
use std::hint::black_box;
use std::time::Duration;

fn bench_reference(c: &mut Criterion) {
    let config = MppiConfig::reference();
    let per_decision = (config.iterations * config.samples * config.horizon) as u64;
    let mut group = c.benchmark_group("plan/reference_point_mass");
    group.throughput(Throughput::Elements(per_decision));
    group.measurement_time(Duration::from_secs(4));
    for dim in [3usize, 6] {
        let spec = PointMassSpec::new(vec![0.5; dim]);
        let mut env = PointMassEnv::new(spec.clone());
        let obs = env.reset(0);
        let mut model = PointMassModel::new(spec).with_prior(0.3);
        let mut mppi = Mppi::new(config.clone(), 0).expect("reference config");
        let mut warm = WarmStart::new();
        group.bench_with_input(BenchmarkId::new("actuators", dim), &dim, |b, _| {
            b.iter(|| {
                let plan = mppi
                    .plan(&mut model, &obs, &mut warm, &PlanOptions::eval())
                    .expect("plan");
                black_box(plan.action)
            })
        });
    }
    group.finish();
}

fn bench_oracle(c: &mut Criterion) {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/models/hopper.xml");
    let xml = std::fs::read_to_string(path).expect("canonical hopper");
    let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, EnvConfig::gymnasium(Task::Hopper))
        .expect("hopper");
    env.reset(0);
    let config = MppiConfig {
        samples: 128,
        elites: 16,
        policy_samples: 0,
        ..MppiConfig::reference()
    };
    let per_decision = (config.iterations * config.samples * config.horizon) as u64;
    let mut model = SimModel::for_env(&env).expect("oracle");
    let mut mppi = Mppi::new(config, 0).expect("config");
    let state = SimState::of(&env);
    let mut group = c.benchmark_group("plan/oracle_hopper");
    group.throughput(Throughput::Elements(per_decision));
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(6));
    group.bench_function("samples_128", |b| {
        b.iter(|| {
            let plan = mppi
                .plan(
                    &mut model,
                    &state,
                    &mut WarmStart::new(),
                    &PlanOptions::eval(),
                )
                .expect("plan");
            black_box(plan.action)
        })
    });
    group.finish();
}

criterion_group!(benches, bench_reference, bench_oracle);
criterion_main!(benches);
