//! `cargo xtask bench-splits [--profile NAME|FILE] [--out DIR]`: the benchmark of the paper
//! end to end (splits → MJCF variants → datasets → train-only normalizers → training of every
//! model × seed → evaluation on every split → report), and `cargo xtask report DIR`, which
//! regenerates `report.md` and the figures from `metrics.csv` alone.
//!
//! Every stage is resumable: datasets are reused by content hash (graphop-splits' cache),
//! training resumes from its last atomic checkpoint, evaluation and planning rows are cached
//! per run under a content key, and every output file is written atomically.
//!
//! The rows of each cell (family × model × seed) and of each family's references go to part
//! files under `<out>/parts/`, which [`slurm::finish`] merges into `metrics.csv`; `cargo
//! xtask bench-cell` computes one of them alone, and `--emit-slurm DIR` writes a Slurm job
//! array that runs them all on a cluster ([`slurm`]).

pub mod csv;
pub mod diagnostics;
pub mod evaluate;
pub mod figures;
pub mod pipeline;
pub mod planning;
pub mod profile;
pub mod report;
pub mod slurm;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use graphop_splits::SplitTable;

use profile::Profile;

/// Arguments of `bench-splits`.
#[derive(clap::Args, Clone, Debug)]
pub struct BenchArgs {
    /// Profile name (`smoke`, `quick`, `paper` in `data/profiles/`) or a path to a TOML file.
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// Output directory (default `results/<profile name>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Do not run: write a Slurm job array (one task per family × model × seed, see
    /// `docs/benchmark.md`) into this directory.
    #[arg(long, value_name = "DIR")]
    pub emit_slurm: Option<PathBuf>,
}

/// Arguments of `report`.
#[derive(clap::Args, Clone, Debug)]
pub struct ReportArgs {
    /// A results directory holding `metrics.csv`.
    pub dir: PathBuf,
}

/// Wall time per stage, in first-use order.
#[derive(Debug, Default)]
pub struct Timings(Vec<(&'static str, Duration)>);

impl Timings {
    /// Adds `d` to stage `name`.
    pub fn add(&mut self, name: &'static str, d: Duration) {
        match self.0.iter_mut().find(|(n, _)| *n == name) {
            Some((_, t)) => *t += d,
            None => self.0.push((name, d)),
        }
    }

    /// `stage=1.2s …` summary.
    pub fn summary(&self) -> String {
        self.0
            .iter()
            .map(|(n, d)| format!("{n}={:.1}s", d.as_secs_f64()))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// Logs through `tracing` to stderr (`RUST_LOG` filters; default `info`).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}

/// `cargo xtask bench-splits`.
pub fn run(args: BenchArgs) -> Result<()> {
    init_tracing();
    let path = profile::resolve(&args.profile);
    let profile = Profile::load(&path)?;
    let out = args
        .out
        .unwrap_or_else(|| Path::new("results").join(&profile.name));
    if let Some(dir) = &args.emit_slurm {
        let files = slurm::emit(&profile, &args.profile, &out, dir)?;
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
    let timings = run_profile(&profile, &out)?;
    println!(
        "bench-splits {}: {} in {:.1}s ({})",
        profile.name,
        out.join("metrics.csv").display(),
        start.elapsed().as_secs_f64(),
        timings.summary()
    );
    Ok(())
}

/// Runs every stage of `profile` into `out` and returns the stage wall times: each family's
/// data, then every cell and the family's references into their part files, then the merge.
pub fn run_profile(profile: &Profile, out: &Path) -> Result<Timings> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    slurm::record_profile(profile, out, true)?;
    let mut timings = Timings::default();
    let table = SplitTable::from_path("data/splits.toml")?;
    for family in &profile.families {
        let data = pipeline::prepare_family(profile, &table, family, out, &mut timings)?;
        pipeline::check_training(&data)?;
        slurm::write_family_part(&data, out)?;
        for spec in &profile.models {
            for &seed in &profile.seeds {
                let rows = slurm::cell_rows(profile, &data, spec, seed, out, &mut timings)?;
                slurm::write_part(
                    &slurm::cell_part(out, family, &spec.name, seed),
                    profile,
                    &rows,
                )?;
            }
        }
        let rows = slurm::reference_rows(profile, &data, out, &mut timings)?;
        slurm::write_part(&slurm::reference_part(out, family), profile, &rows)?;
    }
    let t0 = std::time::Instant::now();
    slurm::finish(out)?;
    timings.add("report", t0.elapsed());
    Ok(timings)
}

pub(crate) fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// `cargo xtask report DIR` (a directory with `parts/` is merged into `metrics.csv` first).
pub fn run_report(args: ReportArgs) -> Result<()> {
    init_tracing();
    if slurm::has_parts(&args.dir) {
        slurm::finish(&args.dir)?;
        println!(
            "report: merged parts into {}",
            args.dir.join("metrics.csv").display()
        );
        return Ok(());
    }
    let rows = csv::read(&args.dir.join("metrics.csv"))?;
    report::write(&args.dir, &rows)?;
    println!("report: {}", args.dir.join("report.md").display());
    Ok(())
}
