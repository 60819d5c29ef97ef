//! `cargo xtask bench-splits [--profile NAME|FILE] [--out DIR]`: the benchmark of the paper
//! end to end (splits → MJCF variants → datasets → train-only normalizers → training of every
//! model × seed → evaluation on every split → report), and `cargo xtask report DIR`, which
//! regenerates `report.md` and the figures from `metrics.csv` alone.
//!
//! Every stage is resumable: datasets are reused by content hash (graphop-splits' cache),
//! training resumes from its last atomic checkpoint, evaluation rows are cached per run under
//! a content key, and every output file is written atomically.

pub mod csv;
pub mod evaluate;
pub mod figures;
pub mod pipeline;
pub mod profile;
pub mod report;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use graphop_splits::{SplitTable, write_atomic};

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

/// Runs every stage of `profile` into `out` and returns the stage wall times.
pub fn run_profile(profile: &Profile, out: &Path) -> Result<Timings> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let mut timings = Timings::default();
    let table = SplitTable::from_path("data/splits.toml")?;
    let mut rows = Vec::new();
    let mut families = serde_json::Map::new();
    let mut mujoco_version = None;
    for family in &profile.families {
        let data = pipeline::prepare_family(profile, &table, family, out, &mut timings)?;
        pipeline::check_training(&data)?;
        mujoco_version = data
            .datasets
            .variants
            .first()
            .map(|d| d.meta.mujoco_version);
        for training in pipeline::training_splits(&data.set) {
            for spec in &profile.models {
                for &seed in &profile.seeds {
                    let cell = pipeline::Cell {
                        data: &data,
                        training,
                        spec,
                        seed,
                    };
                    rows.extend(pipeline::run_cell(profile, &cell, out, &mut timings)?);
                }
            }
        }
        let t0 = std::time::Instant::now();
        rows.extend(pipeline::no_change_rows(profile, &data)?);
        timings.add("eval", t0.elapsed());
        families.insert(family.clone(), family_manifest(&data)?);
    }
    let t0 = std::time::Instant::now();
    let manifest = serde_json::json!({
        "profile": profile,
        "git_revision": git_revision(),
        "mujoco_version": mujoco_version,
        "seeds": profile.seeds,
        "families": families,
    });
    let mut text = serde_json::to_string_pretty(&manifest)?;
    text.push('\n');
    write_atomic(&out.join("manifest.json"), text.as_bytes())?;
    write_atomic(&out.join("metrics.csv"), csv::render(&rows).as_bytes())?;
    report::write(out, &rows)?;
    timings.add("report", t0.elapsed());
    Ok(timings)
}

fn family_manifest(data: &pipeline::FamilyData) -> Result<serde_json::Value> {
    let splits: serde_json::Value = serde_json::from_str(&data.manifest.to_json())?;
    let datasets: Vec<serde_json::Value> = data
        .datasets
        .variants
        .iter()
        .map(|d| serde_json::json!({"id": d.info().id, "split": d.info().split.to_string(), "cache_key": d.meta.cache_key}))
        .chain(data.datasets.pairs.iter().map(|p| {
            serde_json::json!({
                "pair": [p.meta.variants[0].id, p.meta.variants[1].id],
                "cache_key": p.meta.cache_key,
            })
        }))
        .collect();
    Ok(serde_json::json!({"splits": splits, "datasets": datasets}))
}

fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

/// `cargo xtask report DIR`.
pub fn run_report(args: ReportArgs) -> Result<()> {
    init_tracing();
    let rows = csv::read(&args.dir.join("metrics.csv"))?;
    report::write(&args.dir, &rows)?;
    println!("report: {}", args.dir.join("report.md").display());
    Ok(())
}
