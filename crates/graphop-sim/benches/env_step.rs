//! Environment step throughput against MuJoCo's own step rate, and parallel collection.
//!
//! `env_step/<task>`: one iteration is one episode of [`EPISODE`] environment steps of the
//! canonical model, from `qpos0` with zero velocity, under one fixed recorded action sequence
//! (uniform noise, seed 0), health termination off. Every variant therefore simulates exactly
//! the same states; the set-up asserts that all of them end in a bit-identical state. The
//! variants:
//! - `raw_mj_step`: a bare `mujoco-sys` loop on its own `mjModel`/`mjData` —
//!   `mj_resetData` + `mj_forward`, then per environment step the actions copied into `ctrl`
//!   and `frame_skip` calls of `mj_step` (MuJoCo's C step rate divided by the frame skip);
//! - `env_obs_only`: `LocomotionEnv::reset` + `LocomotionEnv::step` with features off
//!   (action mapping, warnings, divergence check, reward, health, gymnasium observation);
//! - `env_with_features`: the same with the per-body/per-edge dynamic features.
//!
//! Throughput is in environment steps per second; time per iteration / `EPISODE` is the time
//! per environment step.
//!
//! `collect/hopper_16x250`: the same batch of Hopper rollout jobs on a rayon pool of 1 and of
//! 2 threads.
//!
//! Run: `cargo bench -p graphop-sim --bench env_step` (`-- env_step` or `-- collect` for one
//! group).

use criterion::{
    BenchmarkId, Criterion, SamplingMode, Throughput, criterion_group, criterion_main,
};
mod common;

use common::{EPISODE, RawSim, canonical_path, collection_jobs, env_config, env_episode};
use graphop_sim::{LocomotionEnv, Model, NoisePolicy, NoiseSpec, Task, collect};
use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

fn bench_task(c: &mut Criterion, task: Task) {
    let model = Arc::new(Model::from_xml_file(&canonical_path(task)).expect("canonical model"));
    let nu = model.nu();
    assert!(
        model.actuator_ctrlrange().iter().all(|&r| r == [-1.0, 1.0]),
        "ctrl = action needs the canonical ±1 ranges"
    );
    let frame_skip = task.spec().frame_skip;
    let actions = NoisePolicy::new(NoiseSpec::Uniform, nu, 0)
        .expect("valid noise")
        .sequence(EPISODE);

    let mut raw = RawSim::load(task);
    let mut envs: Vec<(&str, LocomotionEnv)> =
        [("env_obs_only", false), ("env_with_features", true)]
            .into_iter()
            .map(|(name, f)| {
                let env = LocomotionEnv::new(task, model.clone(), env_config(f)).expect("env");
                (name, env)
            })
            .collect();
    // The comparison is only clean if every variant simulates the same states.
    raw.episode(&actions, nu, frame_skip);
    let want = raw.state();
    for (name, env) in &mut envs {
        env_episode(env, &actions);
        let got = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
        assert_eq!(
            got, want,
            "{task} {name}: final state differs from the raw loop"
        );
    }

    let mut group = c.benchmark_group(format!("env_step/{task}"));
    group.throughput(Throughput::Elements(EPISODE as u64));
    group.sampling_mode(SamplingMode::Flat);
    group.sample_size(10);
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(6));
    group.bench_function("raw_mj_step", |b| {
        b.iter(|| raw.episode(black_box(&actions), nu, frame_skip))
    });
    for (name, env) in &mut envs {
        group.bench_function(*name, |b| {
            b.iter(|| black_box(env_episode(env, black_box(&actions))))
        });
    }
    group.finish();
}

fn env_step(c: &mut Criterion) {
    for task in Task::ALL {
        bench_task(c, task);
    }
}

fn parallel_collection(c: &mut Criterion) {
    let (jobs, steps) = collection_jobs();
    let mut group = c.benchmark_group(format!("collect/hopper_{}x{steps}", jobs.len()));
    group.throughput(Throughput::Elements((jobs.len() * steps) as u64));
    group.sampling_mode(SamplingMode::Flat);
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(8));
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("rayon pool");
        group.bench_with_input(BenchmarkId::new("threads", threads), &threads, |b, _| {
            b.iter(|| pool.install(|| black_box(collect(&jobs))))
        });
    }
    group.finish();
}

criterion_group!(benches, env_step, parallel_collection);
criterion_main!(benches);
