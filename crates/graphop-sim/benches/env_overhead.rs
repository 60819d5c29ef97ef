//! Interleaved measurement of the environment's overhead over MuJoCo's own step, robust to
//! a shared machine.
//!
//! The criterion bench `env_step` measures each variant in its own time window, so on a
//! machine where other processes come and go the variants see different load. Here the
//! variants run in alternation — round after round, one episode of each — and each is
//! summarized by its fastest episode (the one least disturbed by other processes) and by its
//! median, both in wall time and in the thread's own on-CPU time (which excludes the time
//! other processes held the core). Every episode simulates the same states as in `env_step`: the canonical model from
//! `qpos0`, one recorded action sequence of [`EPISODE`] environment steps, no termination;
//! the set-up asserts bit-identical final states.
//!
//! The same for parallel collection: rounds alternate the batch of Hopper jobs on a pool of
//! 1 and of 2 threads.
//!
//! Run: `cargo bench -p graphop-sim --bench env_overhead` (optional arguments after `--`: the
//! number of rounds, default 15; `env` or `collect` for one part).

mod common;

use common::{EPISODE, RawSim, canonical_path, collection_jobs, env_config, env_episode};
use graphop_sim::{LocomotionEnv, Model, NoisePolicy, NoiseSpec, Task, collect};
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
    // Wall time and the thread's own on-CPU time of every episode, variants in alternation.
    let mut wall = [Vec::new(), Vec::new(), Vec::new()];
    let mut cpu = [Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..rounds {
        for (variant, (w, c)) in wall.iter_mut().zip(cpu.iter_mut()).enumerate() {
            let (t, c0) = (Instant::now(), thread_cpu_time());
            match variant {
                0 => raw.episode(black_box(&actions), nu, frame_skip),
                1 => {
                    black_box(env_episode(&mut obs_env, black_box(&actions)));
                }
                _ => {
                    black_box(env_episode(&mut feat_env, black_box(&actions)));
                }
            }
            c.push(thread_cpu_time() - c0);
            w.push(t.elapsed());
        }
    }
    let cpu = cpu.map(|mut t| min_median(&mut t));
    let wall = wall.map(|mut t| min_median(&mut t));
    let ratio = |env: Duration, raw: Duration| 100.0 * raw.as_secs_f64() / env.as_secs_f64();
    let summary = |(min, med): (Duration, Duration)| {
        format!("{:.1} | {:.1}", us_per_step(min), us_per_step(med))
    };
    println!(
        "{:<12} on-CPU µs/env step (min | median of {rounds}): raw {}; env obs {} ({:.1} % | \
         {:.1} % of the raw rate); env features {} ({:.1} % | {:.1} %); wall min: raw {:.1}, \
         obs {:.1} ({:.1} %), features {:.1} ({:.1} %)",
        task.name(),
        summary(cpu[0]),
        summary(cpu[1]),
        ratio(cpu[1].0, cpu[0].0),
        ratio(cpu[1].1, cpu[0].1),
        summary(cpu[2]),
        ratio(cpu[2].0, cpu[0].0),
        ratio(cpu[2].1, cpu[0].1),
        us_per_step(wall[0].0),
        us_per_step(wall[1].0),
        ratio(wall[1].0, wall[0].0),
        us_per_step(wall[2].0),
        ratio(wall[2].0, wall[0].0),
    );
}

/// `struct timespec` of 64-bit Linux.
#[repr(C)]
struct Timespec {
    tv_sec: i64,
    tv_nsec: i64,
}

/// `CLOCK_THREAD_CPUTIME_ID` on Linux.
const CLOCK_THREAD_CPUTIME_ID: i32 = 3;

unsafe extern "C" {
    fn clock_gettime(clock: i32, tp: *mut Timespec) -> i32;
}

/// On-CPU time of the calling thread so far (`CLOCK_THREAD_CPUTIME_ID`, nanosecond
/// resolution): unlike wall time, it does not grow while other processes hold the core.
fn thread_cpu_time() -> Duration {
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime (libc, linked by std) writes one timespec through the valid,
    // exclusively borrowed pointer; the clock id is Linux's thread CPU-time clock.
    let status = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(status, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

fn parallel(rounds: usize) {
    let (jobs, steps) = collection_jobs();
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
    // cargo bench passes `--bench`; the first number among the arguments is the round count,
    // `env` or `collect` runs only that part.
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rounds = args
        .iter()
        .find_map(|a| a.parse::<usize>().ok())
        .unwrap_or(15)
        .max(1);
    let only = |part: &str| {
        args.iter().all(|a| a != "env" && a != "collect") || args.iter().any(|a| a == part)
    };
    if only("env") {
        for task in Task::ALL {
            overhead(task, rounds);
        }
    }
    if only("collect") {
        parallel(rounds);
    }
}
