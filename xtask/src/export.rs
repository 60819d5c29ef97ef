//! `cargo xtask export --family hopper --split train --format npz [--data DIR] [--out FILE]`:
//! the datasets of one split as a D4RL-style `.npz` for Python users (`numpy.load` opens it
//! as is). Missing or stale datasets are collected first through the cache.

use std::path::PathBuf;

use anyhow::{Result, bail};
use graphop_splits::{Split, VariantDataset, d4rl_arrays, to_npz, write_atomic};

use crate::splits::{CollectArgs, SplitSetArgs, ensure_datasets};

/// Export formats.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum Format {
    /// A zip of `.npy` arrays with D4RL's keys.
    Npz,
}

/// Arguments of `cargo xtask export`.
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// The split set.
    #[command(flatten)]
    pub set: SplitSetArgs,
    /// Where and how the datasets are collected.
    #[command(flatten)]
    pub collect_args: CollectArgs,
    /// The split to export: train, interpolation, extrapolation, composition, corner_train or
    /// corner_test.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Output format.
    #[arg(long, value_enum, default_value = "npz")]
    pub format: Format,
    /// Output file (default `<data>/<family>/<family>_<split>.npz`).
    #[arg(long, value_parser = crate::paths::from_caller, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

fn parse_split(name: &str) -> Result<Split> {
    match Split::ALL.iter().find(|s| s.name() == name) {
        Some(&s) => Ok(s),
        None => bail!(
            "unknown split `{name}` (expected one of: {})",
            Split::ALL.map(Split::name).join(", ")
        ),
    }
}

/// Collects (or reuses) the split's datasets and writes the archive.
pub fn run(args: ExportArgs) -> Result<()> {
    let split = parse_split(&args.split)?;
    let (_, model, set) = args.set.build()?;
    let config = args.collect_args.config()?;
    let dir = args.collect_args.dir(&args.set.family);
    let data = ensure_datasets(&dir, &model, &set, &[split], &config)?;
    let chosen: Vec<&VariantDataset> = data.split(split).collect();
    let task: graphop_sim::Task = args.set.family.parse()?;
    let bytes = match args.format {
        Format::Npz => to_npz(&d4rl_arrays(&task.spec(), &chosen)?)?,
    };
    let out = args
        .out
        .unwrap_or_else(|| dir.join(format!("{}_{}.npz", args.set.family, split)));
    write_atomic(&out, &bytes)?;
    eprintln!(
        "wrote {} ({} variants of split {split}, {} reused, {} collected)",
        out.display(),
        chosen.len(),
        data.reused,
        data.collected + data.regenerated.len()
    );
    Ok(())
}
