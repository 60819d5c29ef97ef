//! `cargo xtask perf train`: the training step of `docs/reference-workload.md` on GraphOp-WM
//! (`graphop_wm::perf::TrainStepWorkload`: 256 segments of 4 observations plus 64 paired
//! segments on synthetic data of the family's shapes; encode, 3-step rollout, every loss,
//! backward, Adam with clipping at 20, soft update of V̄), timed after warm-up.
//!
//! `--threads N` (default: `GRAPHOP_THREADS`, else every core): the size of rayon's pool.
//! The step's batch is split into `graphop_wm::perf::REFERENCE_SHARDS` (2) data-parallel
//! shards (`graphop_wm::data_parallel`) that run on that pool, so the work done is the same
//! for every N and only its spread over the cores changes; matrix products inside a shard
//! run sequentially (`Par::Seq`).
//!
//! Achieved rate: `gflops` is the analytic FLOP count of the step's dense layers
//! (`graphop_wm::flops`: forward `2·rows·in·out` per layer, backward 2× for trained and 1×
//! for detached weights) over the median step time, `gflops_per_thread` that over N.
//! `faer_gemm_gflops` is faer's single-thread rate measured in the same run: the matrix
//! products of an MLP 64 → 128 → 128 → 64 training step on 1024 rows (forward, weight and
//! input gradients; the shapes of the model's layers at `ref`, 256 graphs × 4 bodies) called
//! directly through faer (`graphop_tensor::perf::MlpStepBench::raw_gemm_step`), so
//! `gflops_per_thread / faer_gemm_gflops` is the fraction of the GEMM rate a core achieves.
//! `cpu_ms_per_step` is the process CPU time per timed step and `gflops_cpu` the FLOP count
//! over it (wall-clock medians are inflated when the cores are shared with other work; CPU
//! time is not).
//!
//! Floor: `floor_ms` is the median wall time of the step's dense products alone — every
//! product the FLOP counter recorded in the counted step (forward, `dX`, `dW` in the tape's
//! layouts, `graphop_wm::flops::DenseLayer::products`), called directly through faer with
//! `graphop_tensor::perf::ProductFloor` on `threads` workers (the list split in order into
//! runs of equal FLOPs, each product sequential, as the shards run), timed alternately with
//! the step; `ratio_to_floor` is the step's median over it.

use anyhow::{Context, Result, bail};
use graphop_tensor::Par;
use graphop_tensor::perf::{MlpStepBench, ProductFloor};
use graphop_wm::WmConfig;
use graphop_wm::flops::FlopCount;
use graphop_wm::graph_input::FamilyTopology;
use graphop_wm::perf::TrainStepWorkload;
use std::time::Instant;

use super::perf_plan::Family;

/// Arguments of `cargo xtask perf train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// GraphOp-WM configuration: `ref` (docs/reference-workload.md on graphop-morph's feature
    /// widths) or a TOML file of a `WmConfig`.
    #[arg(long, default_value = "ref")]
    config: String,
    /// Family whose graph shapes the synthetic batch has.
    #[arg(long, value_enum, default_value_t = Family::Hopper)]
    family: Family,
    /// Untimed training steps before measuring.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Timed training steps (the median is reported).
    #[arg(long, default_value_t = 15)]
    iters: usize,
    /// Size of rayon's pool, on which the step's shards run (default: `GRAPHOP_THREADS`,
    /// else every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Print one JSON object {"train_steps_per_s", "step_ms_median", "threads", "gflops",
    /// "gflops_per_thread", "faer_gemm_gflops", "cpu_ms_per_step", "gflops_cpu",
    /// "flops_per_step", "shards", "floor_ms", "ratio_to_floor"}.
    #[arg(long)]
    json: bool,
    /// After timing, profile one more step per op kind (`graphop_tensor::profile`) and print
    /// the table (to stderr with `--json`).
    #[arg(long)]
    profile: bool,
}

/// Runs `cargo xtask perf train`.
pub fn run(a: TrainArgs) -> Result<()> {
    if a.iters == 0 {
        bail!("--iters must be positive");
    }
    let threads = match a.threads {
        Some(0) => bail!("--threads must be positive"),
        Some(n) => n,
        None => graphop_tensor::threads::threads_from_env()?,
    };
    graphop_tensor::threads::init_thread_pool(threads)?;
    let mut workload = workload(&a)?;
    let (_, flops) = workload.step_counted()?;
    let products: Vec<_> = flops.layers.iter().flat_map(|l| l.products()).collect();
    let mut floor = ProductFloor::new(&products, threads);
    floor.run();
    for _ in 1..a.warmup {
        workload.step()?;
        floor.run();
    }
    let timed = timed_rounds(&mut workload, &mut floor, a.iters)?;
    let faer = faer_gemm_gflops(a.iters.max(5))?;
    print_result(&a, threads, &flops, products.len(), &timed, faer);
    if a.profile {
        let start = Instant::now();
        let (_, p) = workload.step_profiled()?;
        let wall = start.elapsed().as_secs_f64();
        let title = format!(
            "training step per op kind ({:?}, {threads} thread(s), shards' time summed)",
            a.family
        );
        super::print_profile(&title, &p, wall, a.json);
    }
    Ok(())
}

/// The training step of `--config` (`ref`, or a GraphOp-WM TOML file at 256 segments and 64
/// pairs) on the family's topology.
fn workload(a: &TrainArgs) -> Result<TrainStepWorkload> {
    let family = match a.family {
        Family::Hopper => FamilyTopology::hopper(),
        Family::HalfCheetah => FamilyTopology::half_cheetah(),
    };
    if a.config == "ref" {
        return Ok(TrainStepWorkload::reference(&family)?);
    }
    let text = std::fs::read_to_string(&a.config)
        .with_context(|| format!("--config {}: neither `ref` nor a readable file", a.config))?;
    Ok(TrainStepWorkload::new(
        WmConfig::from_toml_str(&text, &a.config)?,
        &family,
        256,
        64,
        0,
    )?)
}

/// The medians of the timed rounds: the step's wall time, its process CPU time (when the
/// platform reports it) and the floor's wall time.
struct Timed {
    median: f64,
    cpu_ms: Option<f64>,
    floor_ms: f64,
}

/// `iters` rounds of one step then the floor: they take turns, so that a change of load
/// affects both alike. A non-finite loss is an error.
fn timed_rounds(
    workload: &mut TrainStepWorkload,
    floor: &mut ProductFloor,
    iters: usize,
) -> Result<Timed> {
    let (mut ms, mut floor_ms) = (Vec::with_capacity(iters), Vec::with_capacity(iters));
    let mut cpu_s = 0.0;
    let mut cpu_known = true;
    for _ in 0..iters {
        let cpu0 = process_cpu_seconds();
        let start = Instant::now();
        let loss = workload.step()?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
        match (cpu0, process_cpu_seconds()) {
            (Some(c0), Some(c1)) => cpu_s += c1 - c0,
            _ => cpu_known = false,
        }
        if !loss.is_finite() {
            bail!("the training step produced a non-finite loss ({loss})");
        }
        let start = Instant::now();
        floor.run();
        floor_ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    Ok(Timed {
        median: super::median(&mut ms),
        cpu_ms: cpu_known.then(|| cpu_s * 1e3 / iters as f64),
        floor_ms: super::median(&mut floor_ms),
    })
}

/// Prints the result as one JSON line (`--json`) or one sentence.
fn print_result(
    a: &TrainArgs,
    threads: usize,
    flops: &FlopCount,
    n_products: usize,
    t: &Timed,
    faer: f64,
) {
    let (median, floor_ms, cpu_ms) = (t.median, t.floor_ms, t.cpu_ms);
    let ratio_to_floor = median / floor_ms;
    let steps_per_s = 1e3 / median;
    let gflops = flops.total() / (median * 1e6);
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "train_steps_per_s": steps_per_s,
                "step_ms_median": median,
                "threads": threads,
                "shards": graphop_wm::perf::REFERENCE_SHARDS,
                "gflops": gflops,
                "gflops_per_thread": gflops / threads as f64,
                "faer_gemm_gflops": faer,
                "flops_per_step": flops.total(),
                "cpu_ms_per_step": cpu_ms,
                "gflops_cpu": cpu_ms.map(|c| flops.total() / (c * 1e6)),
                "floor_ms": floor_ms,
                "ratio_to_floor": ratio_to_floor,
            })
        );
    } else {
        println!(
            "training step ({:?}, config {}): median {median:.1} ms = {steps_per_s:.2} steps/s on {} thread(s); \
             {:.2} GFLOP/step ({:.2} forward) = {gflops:.1} GFLOP/s ({:.1} per thread) beside \
             faer's single-thread GEMM {faer:.1} GFLOP/s{}; floor (its {} products alone) \
             {floor_ms:.1} ms, ratio to floor {ratio_to_floor:.2}",
            a.family,
            a.config,
            threads,
            flops.total() / 1e9,
            flops.forward / 1e9,
            gflops / threads as f64,
            cpu_ms.map_or(String::new(), |c| format!("; {c:.1} ms CPU per step")),
            n_products,
        );
    }
}

/// faer's single-thread (`Par::Seq`) GEMM rate on the matrix products of an MLP 64 → 128 → 128 → 64
/// training step over 1024 rows (the median of `iters` timed calls after one warm-up).
fn faer_gemm_gflops(iters: usize) -> Result<f64> {
    let mut bench = MlpStepBench::new(1024, Par::Seq)?;
    bench.raw_gemm_step();
    let mut ms = Vec::with_capacity(iters);
    for _ in 0..iters {
        let start = Instant::now();
        bench.raw_gemm_step();
        ms.push(start.elapsed().as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    Ok(bench.step_flops() / (ms[ms.len() / 2] * 1e6))
}

/// User + system CPU seconds of this process (Linux `/proc/self/stat`), if readable.
fn process_cpu_seconds() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesized command name; utime and stime are fields 14 and 15.
    let rest = text.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    // The kernel reports clock ticks of USER_HZ, 100 on Linux.
    Some((utime + stime) / 100.0)
}
