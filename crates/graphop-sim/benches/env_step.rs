//! Environment step throughput against MuJoCo's own step rate, and parallel collection.
//!
//! Per task (canonical model), three single-thread measurements on the same physics — the
//! same model, the same uniform-random action sequence, health termination off and a reset
//! to qpos0 every 1000 steps, so every variant simulates exactly the same states:
//! - `raw_mj_step`: `frame_skip` calls of `mj_step` per iteration, ctrl written directly
//!   (MuJoCo's C step rate divided by the frame skip);
//! - `env_obs_only`: `LocomotionEnv::step` with features off (observation, reward, health,
//!   warnings, divergence check);
//! - `env_with_features`: `LocomotionEnv::step` with the per-body/per-edge features (one extra
//!   kinematics + collision pass per environment step).
//!
//! Throughput is reported in environment steps per second. `collect/threads_{1,2}` runs the
//! same batch of Hopper rollout jobs on a rayon pool of 1 and of 2 threads.
//!
//! Run: `cargo bench -p graphop-sim --bench env_step`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use graphop_sim::{
    Data, Env, EnvConfig, LocomotionEnv, Model, NoisePolicy, NoiseSpec, RolloutJob, Task, collect,
};
use std::hint::black_box;
use std::sync::Arc;
use std::time::Duration;

const EPISODE: usize = 1000;

fn canonical(task: Task) -> Arc<Model> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/models")
        .join(format!("{}.xml", task.name()));
    Arc::new(Model::from_xml_file(&path).expect("canonical model"))
}

fn config(features: bool) -> EnvConfig {
    EnvConfig {
        terminate_when_unhealthy: false,
        reset_noise: false,
        max_episode_steps: Some(EPISODE),
        features,
    }
}

fn bench_task(c: &mut Criterion, task: Task) {
    let model = canonical(task);
    let nu = model.nu();
    let frame_skip = task.spec().frame_skip;
    let actions = NoisePolicy::new(NoiseSpec::Uniform, nu, 0)
        .expect("valid noise")
        .sequence(EPISODE);
    let mut group = c.benchmark_group(format!("env_step/{task}"));
    group.throughput(Throughput::Elements(1));
    group.measurement_time(Duration::from_secs(4));

    let mut data = Data::new(model.clone()).expect("mjData");
    let mut t = 0;
    group.bench_function("raw_mj_step", |b| {
        b.iter(|| {
            if t == EPISODE {
                data.reset();
                data.forward();
                t = 0;
            }
            data.ctrl_mut()
                .copy_from_slice(&actions[t * nu..(t + 1) * nu]);
            black_box(data.step(frame_skip));
            t += 1;
        })
    });

    // The extra work of the features, alone: the kinematics/collision refresh and the
    // feature extraction itself, at a mid-episode state.
    let mut env = LocomotionEnv::new(task, model.clone(), config(true)).expect("env");
    env.reset(0);
    for a in actions.chunks_exact(nu).take(100) {
        env.step(a).expect("valid action");
    }
    let mut data = env.data().try_clone().expect("mjData");
    group.bench_function("refresh_kinematics", |b| {
        b.iter(|| {
            data.refresh_kinematics();
            black_box(data.ncon())
        })
    });
    group.bench_function("observation_with_features", |b| {
        b.iter(|| black_box(env.observation()))
    });

    for (name, features) in [("env_obs_only", false), ("env_with_features", true)] {
        let mut env = LocomotionEnv::new(task, model.clone(), config(features)).expect("env");
        env.reset(0);
        let mut t = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                let step = env
                    .step(&actions[t * nu..(t + 1) * nu])
                    .expect("valid action");
                t += 1;
                if step.done() {
                    env.reset(0);
                    t = 0;
                }
                black_box(step.reward)
            })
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
    let model = canonical(Task::Hopper);
    let steps = 250;
    let jobs: Vec<RolloutJob> = (0..8)
        .map(|seed| RolloutJob {
            task: Task::Hopper,
            model: model.clone(),
            config: EnvConfig {
                terminate_when_unhealthy: false,
                ..EnvConfig::gymnasium(Task::Hopper)
            },
            seed,
            noise: NoiseSpec::Uniform,
            steps,
        })
        .collect();
    let mut group = c.benchmark_group("collect/hopper_8x250");
    group.throughput(Throughput::Elements((jobs.len() * steps) as u64));
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(6));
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
