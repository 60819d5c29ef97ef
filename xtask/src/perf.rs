//! `cargo xtask perf …`: speed measurements of the project's hot paths, printed for
//! side-by-side comparison with other implementations. `perf mlp` times the tensor core on
//! the MLP of `graphop_tensor::perf` (64 → 128 → 128 → 64, LayerNorm + Mish hidden layers).

use anyhow::{Context, Result, bail};
use graphop_tensor::Par;
use graphop_tensor::perf::MlpStepBench;
use std::time::Instant;

#[path = "perf_plan.rs"]
mod perf_plan;
#[path = "perf_train.rs"]
mod perf_train;

/// Arguments of `cargo xtask perf`.
#[derive(clap::Args, Debug)]
pub struct PerfArgs {
    #[command(subcommand)]
    command: PerfCommand,
}

#[derive(clap::Subcommand, Debug)]
enum PerfCommand {
    /// One MLP training step (forward + backward + Adam), the no-grad forward, and the same
    /// matrix products called directly through faer; medians after warm-up, the
    /// measurements interleaved within every repetition.
    Mlp(MlpArgs),
    /// The planning step of docs/reference-workload.md on GraphOp-WM (median ms, threads, GFLOP/s).
    Plan(perf_plan::PlanArgs),
    /// The training step of docs/reference-workload.md on GraphOp-WM (steps/s, median ms, threads).
    Train(perf_train::TrainArgs),
}

/// Arguments of `cargo xtask perf mlp`.
#[derive(clap::Args, Debug)]
struct MlpArgs {
    /// Rows of the input batch.
    #[arg(long, default_value_t = 4096)]
    rows: usize,
    /// Threads (rayon pool and faer's matrix products); default: GRAPHOP_THREADS or all cores.
    #[arg(long)]
    threads: Option<usize>,
    /// Untimed repetitions before measuring.
    #[arg(long, default_value_t = 20)]
    warmup: usize,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 100)]
    iters: usize,
    /// Print one JSON object {"rows","threads","step_ms","forward_ms","raw_gemm_ms"}, followed
    /// by "raw_forward_ms" (the 3 forward products alone) and "forward_into_ms" (the tape-free
    /// forward).
    #[arg(long)]
    json: bool,
}

/// Runs a `perf` subcommand.
pub fn run(args: PerfArgs) -> Result<()> {
    match args.command {
        PerfCommand::Mlp(a) => mlp(a),
        PerfCommand::Plan(a) => perf_plan::run(a),
        PerfCommand::Train(a) => perf_train::run(a),
    }
}

/// Median of a sample (sorted in place).
fn median(t: &mut [f64]) -> f64 {
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// Prints `p` as a table, largest share first: phase, kind, milliseconds, share of the
/// profiled total, calls, the milliseconds inside matrix products and the rest; `wall_s` is the profiled unit's wall time. To stderr when `json`
/// (stdout then holds the JSON object alone).
fn print_profile(title: &str, p: &graphop_tensor::profile::OpProfile, wall_s: f64, json: bool) {
    let total = p.total();
    let mut rows: Vec<_> = p.entries.iter().collect();
    rows.sort_by(|a, b| b.1.seconds.total_cmp(&a.1.seconds));
    let mut out = format!(
        "{title}: profiled {:.1} ms of thread time (wall {:.1} ms), {:.1} ms of it in matrix \
         products\n{:<9} {:<54} {:>9} {:>6} {:>7} {:>11} {:>9}\n",
        total * 1e3,
        wall_s * 1e3,
        p.product_total() * 1e3,
        "phase",
        "kind",
        "ms",
        "share",
        "calls",
        "products ms",
        "other ms"
    );
    for ((phase, kind), e) in rows {
        out.push_str(&format!(
            "{phase:<9} {kind:<54} {:>9.2} {:>5.1}% {:>7} {:>11.2} {:>9.2}\n",
            e.seconds * 1e3,
            100.0 * e.seconds / total.max(f64::MIN_POSITIVE),
            e.calls,
            e.product_seconds * 1e3,
            (e.seconds - e.product_seconds) * 1e3
        ));
    }
    if json {
        eprint!("{out}");
    } else {
        print!("{out}");
    }
}

/// Wall time of one call in milliseconds.
fn time_ms(f: impl FnOnce() -> Result<()>) -> Result<f64> {
    let s = Instant::now();
    f()?;
    Ok(s.elapsed().as_secs_f64() * 1e3)
}

fn mlp(a: MlpArgs) -> Result<()> {
    if a.rows == 0 || a.iters == 0 {
        bail!("--rows and --iters must be positive");
    }
    let threads = match a.threads {
        Some(n) => n,
        None => graphop_tensor::threads::threads_from_env()?,
    };
    graphop_tensor::threads::init_thread_pool(threads)?;
    let par = if threads == 1 {
        Par::Seq
    } else {
        Par::rayon(threads)
    };
    let mut b = MlpStepBench::new(a.rows, par).context("setting up the MLP bench")?;
    // The five measurements take turns within every repetition, so that a change of load on a
    // shared machine affects all of them alike and their ratios stay meaningful.
    let mut t: [Vec<f64>; 5] = Default::default();
    for rep in 0..a.warmup + a.iters {
        let reps = [
            time_ms(|| b.step().map(drop).map_err(Into::into))?,
            time_ms(|| {
                b.raw_gemm_step();
                Ok(())
            })?,
            time_ms(|| b.forward().map(drop).map_err(Into::into))?,
            time_ms(|| b.forward_into().map(drop).map_err(Into::into))?,
            time_ms(|| {
                b.raw_forward();
                Ok(())
            })?,
        ];
        if rep >= a.warmup {
            for (v, r) in t.iter_mut().zip(reps) {
                v.push(r);
            }
        }
    }
    let [
        step_ms,
        raw_gemm_ms,
        forward_ms,
        forward_into_ms,
        raw_forward_ms,
    ] = t.map(|mut v| median(&mut v));
    if a.json {
        // Keys in the documented order (serde_json's map would sort them).
        let num = |v: f64| serde_json::Value::from(v).to_string();
        println!(
            "{{\"rows\":{},\"threads\":{threads},\"step_ms\":{},\"forward_ms\":{},\"raw_gemm_ms\":{},\"raw_forward_ms\":{},\"forward_into_ms\":{}}}",
            a.rows,
            num(step_ms),
            num(forward_ms),
            num(raw_gemm_ms),
            num(raw_forward_ms),
            num(forward_into_ms)
        );
    } else {
        let gf = |flops: f64, ms: f64| flops / (ms * 1e6);
        println!(
            "MLP 64-128-128-64 (LayerNorm + Mish), {} rows, {threads} thread(s)",
            a.rows
        );
        println!(
            "  step (fwd+bwd+Adam) {step_ms:8.3} ms  {:6.1} GFLOP/s   raw GEMM {raw_gemm_ms:8.3} ms  {:6.1} GFLOP/s   ratio {:.2}",
            gf(b.step_flops(), step_ms),
            gf(b.step_flops(), raw_gemm_ms),
            step_ms / raw_gemm_ms
        );
        println!(
            "  no-grad forward     {forward_ms:8.3} ms  {:6.1} GFLOP/s   raw GEMM {raw_forward_ms:8.3} ms  {:6.1} GFLOP/s   ratio {:.2}",
            gf(b.forward_flops(), forward_ms),
            gf(b.forward_flops(), raw_forward_ms),
            forward_ms / raw_forward_ms
        );
        println!(
            "  forward_into        {forward_into_ms:8.3} ms  {:6.1} GFLOP/s   (tape-free, no input/output copy)   ratio {:.2}",
            gf(b.forward_flops(), forward_into_ms),
            forward_into_ms / raw_forward_ms
        );
    }
    Ok(())
}
