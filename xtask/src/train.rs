//! `cargo xtask train --family hopper --model graphop --profile quick [--seed S] [--out DIR]`:
//! one training run of the benchmark, alone. The profile's splits and datasets are prepared
//! (cached by content hash, as in `bench-splits`), the named model is trained on the `train`
//! split with its progress shown (see `--progress-every`), checkpointed atomically and resumed when interrupted, its loss
//! log written as CSV next to the checkpoints, and evaluated on every split trained on
//! `train`. The held-out error at every evaluation horizon is printed beside that of
//! predicting no change.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use graphop_splits::{Split, SplitTable};

use graphop_bench::csv::Row;
use graphop_bench::profile::Profile;
use graphop_bench::{Timings, pipeline};

/// Arguments of `cargo xtask train`.
#[derive(clap::Args, Debug)]
pub struct TrainArgs {
    /// Family to train on (one of the profile's families).
    #[arg(long)]
    family: String,
    /// Model name as the profile's `[[models]]` entry names it (`graphop`, `mlp`, …).
    #[arg(long)]
    model: String,
    /// Profile name (`smoke`, `quick`, `paper`) or a path to a TOML file.
    #[arg(long, default_value = "quick")]
    profile: String,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output directory (default `results/<profile name>`, shared with `bench-splits`).
    #[arg(long, value_parser = crate::paths::from_caller)]
    out: Option<PathBuf>,
}

/// Runs `cargo xtask train`.
pub fn run(args: TrainArgs) -> Result<()> {
    let profile = Profile::load(&crate::paths::profile(&args.profile))?;
    if !profile.families.contains(&args.family) {
        bail!(
            "--family {}: the profile `{}` has families {:?}",
            args.family,
            profile.name,
            profile.families
        );
    }
    let Some(spec) = profile.models.iter().find(|m| m.name == args.model) else {
        let names: Vec<&str> = profile.models.iter().map(|m| m.name.as_str()).collect();
        bail!(
            "--model {}: the profile `{}` has models {names:?}",
            args.model,
            profile.name
        );
    };
    let out = args
        .out
        .unwrap_or_else(|| Path::new("results").join(&profile.name));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let table = SplitTable::from_path("data/splits.toml")?;
    let mut timings = Timings::default();
    let data = pipeline::prepare_family(&profile, &table, &args.family, &out, &mut timings)?;
    pipeline::check_training(&data)?;
    let cell = pipeline::Cell {
        data: &data,
        training: Split::Train,
        spec,
        seed: args.seed,
    };
    let run = graphop_bench::progress::begin_run(profile.train.steps);
    let rows = pipeline::run_cell(&profile, &cell, &out, &mut timings)?;
    drop(run);
    let reference = pipeline::no_change_rows(&profile, &data)?;
    println!(
        "{} on {} (seed {}): checkpoints and losses.csv under {}",
        spec.name,
        args.family,
        args.seed,
        out.join("runs").display()
    );
    println!("held-out H-step nmse (mean over variants): model vs no change (ratio)");
    for split in [
        Split::Interpolation,
        Split::Extrapolation,
        Split::Composition,
    ] {
        for &h in &profile.eval.horizons {
            let model = mean_at(&rows, split, h);
            let none = mean_at(&reference, split, h);
            if let (Some(m), Some(n)) = (model, none) {
                println!("  {split:<14} H={h:<3} {m:.5} vs {n:.5} ({:.3}x)", m / n);
            }
        }
    }
    println!("{}", timings.summary());
    Ok(())
}

/// Mean `nmse` at horizon `h` over the rows of `split`, if there are any.
fn mean_at(rows: &[Row], split: Split, h: usize) -> Option<f64> {
    let name = split.to_string();
    let values: Vec<f64> = rows
        .iter()
        .filter(|r| r.split == name && r.metric == "nmse" && r.horizon == h)
        .map(|r| r.value)
        .collect();
    #[allow(clippy::cast_precision_loss)] // a handful of variants
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}
