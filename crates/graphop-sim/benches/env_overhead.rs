//! Interleaved measurement of the environment's overhead over MuJoCo's own step, robust to
//! a shared machine.
//!
//! The criterion bench `env_step` measures each variant in its own time window, so on a
//! machine where other processes come and go the variants see different load. Here the
//! variants run in alternation — round after round, one episode of each — and each is
//! summarized by its fastest episode (the one least disturbed by other processes) and by its
//! median. Every episode simulates the same states as in `env_step`: the canonical model from
//! `qpos0`, one recorded action sequence of [`EPISODE`] environment steps, no termination;
//! the set-up asserts bit-identical final states.
//!
//! The same for parallel collection: rounds alternate the batch of Hopper jobs on a pool of
//! 1 and of 2 threads.
//!
//! Run: `cargo bench -p graphop-sim --bench env_overhead` (optional argument after `--`: the
//! number of rounds, default 15).

mod common;

use common::{EPISODE, RawSim, canonical_path, env_config, env_episode};
use graphop_sim::{
    EnvConfig, LocomotionEnv, Model, NoisePolicy, NoiseSpec, RolloutJob, Task, collect,
};
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Fastest and median of a sample of durations.
fn min_median(times: &mut [Duration]) -> (Duration, Duration) {
    times.sort();
    (times[0], times[times.len() / 2])
}

fn us_per_step(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6 / EPISODE as f64
}

fn overhead(task: Task, rounds: usize) {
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
    let mut obs_env = LocomotionEnv::new(task, model.clone(), env_config(false)).expect("env");
    let mut feat_env = LocomotionEnv::new(task, model.clone(), env_config(true)).expect("env");
    raw.episode(&actions, nu, frame_skip);
    let want = raw.state();
    for env in [&mut obs_env, &mut feat_env] {
        env_episode(env, &actions);
        let got = (env.data().qpos().to_vec(), env.data().qvel().to_vec());
        assert_eq!(got, want, "{task}: final state differs from the raw loop");
    }
    let mut times = [Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..rounds {
        let t = Instant::now();
        raw.episode(black_box(&actions), nu, frame_skip);
        times[0].push(t.elapsed());
        let t = Instant::now();
        black_box(env_episode(&mut obs_env, black_box(&actions)));
        times[1].push(t.elapsed());
        let t = Instant::now();
        black_box(env_episode(&mut feat_env, black_box(&actions)));
        times[2].push(t.elapsed());
    }
    let [(raw_min, raw_med), (obs_min, obs_med), (feat_min, feat_med)] =
        times.map(|mut t| min_median(&mut t));
    let ratio = |env: Duration, raw: Duration| 100.0 * raw.as_secs_f64() / env.as_secs_f64();
    println!(
        "{:<12} µs/env step (min | median of {rounds}): raw {:.1} | {:.1}; env obs {:.1} | {:.1} \
         ({:.1} % | {:.1} % of raw rate); env features {:.1} | {:.1} ({:.1} % | {:.1} %)",
        task.name(),
        us_per_step(raw_min),
        us_per_step(raw_med),
        us_per_step(obs_min),
        us_per_step(obs_med),
        ratio(obs_min, raw_min),
        ratio(obs_med, raw_med),
        us_per_step(feat_min),
        us_per_step(feat_med),
        ratio(feat_min, raw_min),
        ratio(feat_med, raw_med),
    );
}

fn parallel(rounds: usize) {
    let model =
        Arc::new(Model::from_xml_file(&canonical_path(Task::Hopper)).expect("canonical model"));
    let steps = 250;
    let jobs: Vec<RolloutJob> = (0..16)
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
    let pools = [1usize, 2].map(|n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .expect("rayon pool")
    });
    let run = |pool: &rayon::ThreadPool| -> Vec<_> {
        pool.install(|| collect(&jobs))
            .into_iter()
            .map(|r| r.expect("rollout"))
            .collect()
    };
    assert_eq!(
        run(&pools[0]),
        run(&pools[1]),
        "thread count changed the data"
    );
    let mut times = [Vec::new(), Vec::new()];
    for _ in 0..rounds {
        for (pool, t) in pools.iter().zip(times.iter_mut()) {
            let start = Instant::now();
            black_box(pool.install(|| collect(&jobs)));
            t.push(start.elapsed());
        }
    }
    let [(one_min, one_med), (two_min, two_med)] = times.map(|mut t| min_median(&mut t));
    println!(
        "collect hopper {}x{steps} (min | median of {rounds}): 1 thread {:.1} | {:.1} ms; \
         2 threads {:.1} | {:.1} ms; speed-up {:.2}x | {:.2}x",
        jobs.len(),
        one_min.as_secs_f64() * 1e3,
        one_med.as_secs_f64() * 1e3,
        two_min.as_secs_f64() * 1e3,
        two_med.as_secs_f64() * 1e3,
        one_min.as_secs_f64() / two_min.as_secs_f64(),
        one_med.as_secs_f64() / two_med.as_secs_f64(),
    );
}

fn main() {
    // cargo bench passes `--bench`; the first number among the arguments is the round count.
    let rounds = std::env::args()
        .skip(1)
        .find_map(|a| a.parse::<usize>().ok())
        .unwrap_or(15)
        .max(1);
    for task in Task::ALL {
        overhead(task, rounds);
    }
    parallel(rounds);
}
