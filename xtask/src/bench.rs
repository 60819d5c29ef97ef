//! The command line of the benchmark: `bench-splits`, `bench-cell` and `report` parse their
//! arguments here and call [`graphop_bench`].

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use graphop_bench::profile::Profile;
use graphop_bench::slurm::{self, Unit};

/// Arguments of `bench-splits`.
#[derive(clap::Args, Clone, Debug)]
pub struct BenchArgs {
    /// Profile name (`smoke`, `quick`, `paper` in `data/profiles/`) or a path to a TOML file.
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// Output directory (default `results/<profile name>`).
    #[arg(long, value_parser = crate::paths::from_caller)]
    pub out: Option<PathBuf>,
    /// Do not run: write a Slurm job array (one task per family × model × seed, see
    /// `docs/benchmark.md`) into this directory.
    #[arg(long, value_parser = crate::paths::from_caller, value_name = "DIR")]
    pub emit_slurm: Option<PathBuf>,
    /// With `--emit-slurm`: CPUs per preparation and cell task.
    #[arg(long, default_value_t = 2, requires = "emit_slurm")]
    pub cpus_per_task: usize,
    /// With `--emit-slurm`: the partition of every job.
    #[arg(long, requires = "emit_slurm")]
    pub partition: Option<String>,
    /// With `--emit-slurm`: the account of every job.
    #[arg(long, requires = "emit_slurm")]
    pub account: Option<String>,
    /// With `--emit-slurm`: the time limit of every job (Slurm's format, e.g. `04:00:00`).
    #[arg(long, requires = "emit_slurm")]
    pub time: Option<String>,
    /// With `--emit-slurm`: an extra `#SBATCH` option for every job (repeatable), e.g.
    /// `--sbatch=--mem=8G`.
    #[arg(long = "sbatch", value_name = "OPTION", requires = "emit_slurm")]
    pub sbatch: Vec<String>,
}

/// Arguments of `report`.
#[derive(clap::Args, Clone, Debug)]
pub struct ReportArgs {
    /// A results directory holding `metrics.csv`.
    #[arg(value_parser = crate::paths::from_caller)]
    pub dir: PathBuf,
}

/// Arguments of `bench-cell`.
#[derive(clap::Args, Clone, Debug)]
pub struct CellArgs {
    /// Profile name (`smoke`, `quick`, `paper` in `data/profiles/`) or a path to a TOML file.
    #[arg(long)]
    pub profile: String,
    /// The family.
    #[arg(long)]
    pub family: String,
    /// The model (a `[[models]]` name of the profile); with `--seed`.
    #[arg(long, requires = "seed", conflicts_with_all = ["reference", "prepare"])]
    pub model: Option<String>,
    /// The training seed (one of the profile's seeds); with `--model`.
    #[arg(long, requires = "model")]
    pub seed: Option<u64>,
    /// Compute the family's reference rows (no-change, random policy, oracle) instead of a
    /// model's cell.
    #[arg(long, conflicts_with = "prepare")]
    pub reference: bool,
    /// Only prepare the family's data (splits, MJCF, datasets, normalizers).
    #[arg(long)]
    pub prepare: bool,
    /// Output directory shared by all cells (default `results/<profile name>`).
    #[arg(long, value_parser = crate::paths::from_caller)]
    pub out: Option<PathBuf>,
}

/// `cargo xtask bench-splits`.
pub fn run(args: BenchArgs) -> Result<()> {
    let path = crate::paths::profile(&args.profile);
    let profile = Profile::load(&path)?;
    let out = args
        .out
        .unwrap_or_else(|| Path::new("results").join(&profile.name));
    if let Some(dir) = &args.emit_slurm {
        // The jobs run in this checkout (xtask has moved to its root) unless GRAPHOP_ROOT is set.
        let opts = slurm::SlurmOptions {
            cpus_per_task: args.cpus_per_task,
            partition: args.partition.clone(),
            account: args.account.clone(),
            time: args.time.clone(),
            extra: args.sbatch.clone(),
            root: std::env::current_dir()?,
        };
        let files = slurm::emit(&profile, &args.profile, &out, dir, &opts)?;
        println!(
            "bench-splits {}: Slurm job array in {} ({} files); submit with {}",
            profile.name,
            dir.display(),
            files.len(),
            dir.join("submit.sh").display()
        );
        return Ok(());
    }
    let start = std::time::Instant::now();
    let timings = graphop_bench::run_profile(&profile, &out)?;
    println!(
        "bench-splits {}: {} in {:.1}s ({})",
        profile.name,
        out.join("metrics.csv").display(),
        start.elapsed().as_secs_f64(),
        timings.summary()
    );
    Ok(())
}

/// `cargo xtask bench-cell`.
pub fn run_cell(args: CellArgs) -> Result<()> {
    let profile = Profile::load(&crate::paths::profile(&args.profile))?;
    let out = args
        .out
        .unwrap_or_else(|| Path::new("results").join(&profile.name));
    let unit = match (args.model, args.seed) {
        (Some(model), Some(seed)) => Unit::Cell { model, seed },
        _ if args.reference => Unit::Reference,
        _ if args.prepare => Unit::Prepare,
        _ => bail!("bench-cell needs --model M --seed S, --reference or --prepare"),
    };
    let start = std::time::Instant::now();
    let timings = slurm::run_unit(&profile, &args.family, &unit, &out)?;
    println!(
        "bench-cell {} {} {unit:?}: {:.1}s ({})",
        profile.name,
        args.family,
        start.elapsed().as_secs_f64(),
        timings.summary()
    );
    Ok(())
}

/// `cargo xtask report DIR` (a directory with `parts/` is merged into `metrics.csv` first).
pub fn run_report(args: ReportArgs) -> Result<()> {
    if graphop_bench::regenerate_report(&args.dir)? {
        println!(
            "report: merged parts into {}",
            args.dir.join("metrics.csv").display()
        );
    } else {
        println!("report: {}", args.dir.join("report.md").display());
    }
    Ok(())
}
