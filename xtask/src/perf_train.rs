//! `cargo xtask perf train`: the training step of `REFERENCE_CONFIG.md` on GraphOp-WM
//! (`graphop_wm::perf::TrainStepWorkload`: 256 segments of 4 observations plus 64 paired
//! segments on synthetic data of the family's shapes; encode, 3-step rollout, every loss,
//! backward, Adam with clipping at 20, soft update of V̄), timed after warm-up.
//!
//! The workload's matrix products run on one thread (`Par::Seq`, parallelism belongs above
//! the kernels), so `threads` is 1.

use anyhow::{Context, Result, bail};
use graphop_wm::WmConfig;
use graphop_wm::graph_input::FamilyTopology;
use graphop_wm::perf::TrainStepWorkload;
use std::time::Instant;

use super::perf_plan::Family;

/// Arguments of `cargo xtask perf train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// GraphOp-WM configuration: `ref` (REFERENCE_CONFIG.md on graphop-morph's feature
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
    /// Print one JSON object {"train_steps_per_s","step_ms_median","threads"}.
    #[arg(long)]
    json: bool,
}

/// Runs `cargo xtask perf train`.
pub fn run(a: TrainArgs) -> Result<()> {
    if a.iters == 0 {
        bail!("--iters must be positive");
    }
    let family = match a.family {
        Family::Hopper => FamilyTopology::hopper(),
        Family::HalfCheetah => FamilyTopology::half_cheetah(),
    };
    let mut workload = if a.config == "ref" {
        TrainStepWorkload::reference(&family)?
    } else {
        let text = std::fs::read_to_string(&a.config)
            .with_context(|| format!("--config {}: neither `ref` nor a readable file", a.config))?;
        TrainStepWorkload::new(
            WmConfig::from_toml_str(&text, &a.config)?,
            &family,
            256,
            64,
            0,
        )?
    };
    for _ in 0..a.warmup {
        workload.step()?;
    }
    let mut ms = Vec::with_capacity(a.iters);
    for _ in 0..a.iters {
        let start = Instant::now();
        let loss = workload.step()?;
        ms.push(start.elapsed().as_secs_f64() * 1e3);
        if !loss.is_finite() {
            bail!("the training step produced a non-finite loss ({loss})");
        }
    }
    ms.sort_by(f64::total_cmp);
    let median = ms[ms.len() / 2];
    let steps_per_s = 1e3 / median;
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "train_steps_per_s": steps_per_s,
                "step_ms_median": median,
                "threads": 1,
            })
        );
    } else {
        println!(
            "training step ({:?}, config {}): median {median:.1} ms = {steps_per_s:.2} steps/s on 1 thread",
            a.family, a.config
        );
    }
    Ok(())
}
