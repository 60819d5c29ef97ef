//! `cargo xtask perf plan`: the planning step of `docs/reference-workload.md` on GraphOp-WM
//! (`graphop_plan::perf::PlanStepWorkload`): median wall time of one MPPI decision after
//! warm-up, the thread count (GraphOp-WM's matrix products run sequentially, so threads are
//! model copies planning contiguous chunks of the candidates), and GFLOP/s from the
//! matrix-product FLOPs of one call as the model's dense layers record them
//! (`PlanStepWorkload::flops`; `graphop_plan::perf::plan_call_flops` writes the same count
//! out analytically and documents what is counted).
//!
//! Floor: `floor_ms` is the median wall time of the call's dense products alone (those the
//! FLOP counter recorded on the replay, all candidates at once), called directly through
//! faer with `graphop_tensor::perf::ProductFloor` on `threads` workers (the list split in
//! order into runs of equal FLOPs, each product sequential, as the model copies run), timed
//! alternately with the call; `ratio_to_floor` is the call's median over it.

use anyhow::{Context, Result, bail};
use graphop_plan::MppiConfig;
use graphop_plan::perf::PlanStepWorkload;
use graphop_tensor::perf::ProductFloor;
use graphop_wm::WmConfig;
use graphop_wm::graph_input::FamilyTopology;
use std::time::Instant;

/// The robot family of the timed graph.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Family {
    /// 4 bodies, 3 actuated hinges.
    Hopper,
    /// 7 bodies, 6 actuated hinges.
    #[value(name = "half_cheetah")]
    HalfCheetah,
}

/// Arguments of `cargo xtask perf plan`.
#[derive(clap::Args, Debug)]
pub struct PlanArgs {
    /// GraphOp-WM configuration: `ref` (docs/reference-workload.md) or a TOML file of a `WmConfig`.
    #[arg(long, default_value = "ref")]
    config: String,
    /// Family of the planned-for graph.
    #[arg(long, value_enum, default_value_t = Family::Hopper)]
    family: Family,
    /// Untimed planning calls before measuring.
    #[arg(long, default_value_t = 5)]
    warmup: usize,
    /// Timed planning calls (the median is reported).
    #[arg(long, default_value_t = 30)]
    iters: usize,
    /// Threads: rayon's global pool, and as many model copies splitting the candidates;
    /// default GRAPHOP_THREADS or all cores (1: one batch on one model, no copies).
    #[arg(long)]
    threads: Option<usize>,
    /// Seed of the model's initialization, the random graph and observation, and the planner.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object {"plan_ms_median","threads","gflops","floor_ms","ratio_to_floor"}.
    #[arg(long)]
    json: bool,
    /// After timing, profile one call per op kind on a single-worker planner
    /// (`graphop_tensor::profile`) and print the table (to stderr with `--json`).
    #[arg(long)]
    profile: bool,
}

fn load_config(name: &str) -> Result<WmConfig> {
    if name == "ref" {
        return Ok(WmConfig::reference());
    }
    let text = std::fs::read_to_string(name)
        .with_context(|| format!("--config {name}: neither `ref` nor a readable file"))?;
    Ok(WmConfig::from_toml_str(&text, name)?)
}

/// Runs `cargo xtask perf plan`.
pub fn run(args: PlanArgs) -> Result<()> {
    if args.iters == 0 {
        bail!("--iters must be positive");
    }
    let threads = match args.threads {
        Some(n) => n,
        None => graphop_tensor::threads::threads_from_env()?,
    };
    graphop_tensor::threads::init_thread_pool(threads)?;
    let cfg = load_config(&args.config)?;
    let family = match args.family {
        Family::Hopper => FamilyTopology::hopper(),
        Family::HalfCheetah => FamilyTopology::half_cheetah(),
    };
    let mppi = MppiConfig::reference();
    let mut workload = PlanStepWorkload::new(cfg, &family, mppi.clone(), args.seed)?;
    let flops = workload.flops();
    let products: Vec<_> = workload
        .dense_layers()
        .iter()
        .flat_map(|l| l.products())
        .collect();
    let mut floor = ProductFloor::new(&products, threads);
    let mut bound = workload.bind(threads)?;
    for _ in 0..args.warmup {
        bound.plan()?;
        floor.run();
    }
    // Call and floor take turns, so that a change of load affects both alike.
    let (mut times, mut floor_times) = (Vec::new(), Vec::new());
    for _ in 0..args.iters {
        let start = Instant::now();
        bound.plan()?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
        let start = Instant::now();
        floor.run();
        floor_times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let timing = Timing {
        times,
        floor_ms: super::median(&mut floor_times),
        flops,
        threads,
        products: products.len(),
    };
    report(&args, &family, &mppi, &timing);
    drop(bound);
    if args.profile {
        let (p, wall) = workload.profile_call()?;
        let title = format!("planning call per op kind ({:?}, one worker)", args.family);
        super::print_profile(&title, &p, wall, args.json);
    }
    Ok(())
}

/// What one `perf plan` measured.
struct Timing {
    /// Per-call milliseconds, sorted.
    times: Vec<f64>,
    /// Median milliseconds of the dense products alone.
    floor_ms: f64,
    /// Matrix-product FLOPs of one call.
    flops: f64,
    threads: usize,
    /// Number of dense products in one call.
    products: usize,
}

/// Prints the measurement as one JSON line or as text: the median call, its GFLOP/s and its
/// ratio to the floor.
fn report(args: &PlanArgs, family: &FamilyTopology, mppi: &MppiConfig, t: &Timing) {
    let (times, floor_ms, flops, threads) = (&t.times, t.floor_ms, t.flops, t.threads);
    let median = times[times.len() / 2];
    let ratio_to_floor = median / floor_ms;
    let gflops = flops / (median * 1e6);
    if args.json {
        // Keys in the documented order (serde_json's map would sort them).
        let num = |v: f64| serde_json::Value::from(v).to_string();
        println!(
            "{{\"plan_ms_median\":{},\"threads\":{threads},\"gflops\":{},\"floor_ms\":{},\"ratio_to_floor\":{}}}",
            num(median),
            num(gflops),
            num(floor_ms),
            num(ratio_to_floor)
        );
    } else {
        println!(
            "GraphOp-WM `{}` planning step, {:?} ({} actuators): H {}, {} iterations, {} samples, {} elites, {} policy samples",
            args.config,
            args.family,
            family.n_actuators(),
            mppi.horizon,
            mppi.iterations,
            mppi.samples,
            mppi.elites,
            mppi.policy_samples
        );
        println!(
            "  median {median:.3} ms over {} calls (min {:.3}, max {:.3}), {threads} thread(s), {:.3} GFLOP per call, {gflops:.2} GFLOP/s",
            args.iters,
            times[0],
            times[times.len() - 1],
            flops / 1e9
        );
        println!(
            "  floor (its {} dense products alone through faer) {floor_ms:.3} ms, ratio to floor {ratio_to_floor:.2}",
            t.products
        );
    }
}
