//! The GraphOp-WM MuJoCo benchmark as a library: the paper's parameter splits end to end
//! (splits → MJCF variants → datasets → train-only normalizers → training of every
//! model × seed → open-loop evaluation and planning on every split → diagnostics → report).
//! `cargo xtask bench-splits`, `bench-cell` and `report` are thin command lines over it.
//!
//! - [`profile`]: a benchmark profile (`data/profiles/*.toml`): families, models, seeds,
//!   budgets; [`Profile::load`](profile::Profile::load) validates it field by field.
//! - [`run_profile`]: every stage of a profile into an output directory, resumable.
//! - [`slurm`]: the same work as independent units ([`slurm::run_unit`]), their merge
//!   ([`slurm::finish`]) and a Slurm job array ([`slurm::emit`]).
//! - [`pipeline`], [`evaluate`], [`planning`], [`diagnostics`]: the stages.
//! - [`progress`]: what a run says while it runs (bars on a terminal, log lines off one).
//! - [`external`]: a predictor outside the workspace (the Python package's
//!   `graphop.evaluate`) scored on a split by the same path as the Rust models.
//! - [`csv`], [`report`], [`figures`]: `metrics.csv`, `report.md` and the SVG figures;
//!   [`regenerate_report`] rebuilds the report from `metrics.csv` alone.
//! - [`BenchError`]: the one error type, keeping every lower crate's error as its source.
//!
//! Paths such as `data/splits.toml` and `data/models/` are relative to the working
//! directory, which must be the workspace root (`cargo xtask` moves there first).
//!
//! Every stage is resumable: datasets are reused by content hash (graphop-splits' cache),
//! training resumes from its last atomic checkpoint, evaluation and planning rows are cached
//! per run under a content key, and every output file is written atomically.
//!
//! # One family and one model from code
//!
//! ```no_run
//! use graphop_bench::profile::Profile;
//!
//! # fn main() -> graphop_bench::Result<()> {
//! let mut profile = Profile::load("data/profiles/smoke.toml".as_ref())?;
//! profile.families = vec!["hopper".into()];
//! profile.models.retain(|m| m.name == "graphop");
//! graphop_bench::run_profile(&profile, "results/hopper-graphop".as_ref())?;
//! // results/hopper-graphop/metrics.csv: one row per split × variant × seed × metric × H.
//! # Ok(())
//! # }
//! ```

#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod csv;
mod curve;
pub mod diagnostics;
mod error;
pub mod evaluate;
pub mod external;
pub mod figures;
mod headline;
mod lock;
pub mod pipeline;
pub mod planning;
pub mod profile;
pub mod progress;
pub mod references;
pub mod report;
pub mod slurm;
mod training_log;

use std::path::Path;
use std::time::Duration;

pub use error::{BenchError, Result, ResultExt};
use profile::Profile;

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

/// Runs every stage of `profile` into `out` and returns the stage wall times: each family's
/// data, then every cell and the family's references into their part files, then the merge.
pub fn run_profile(profile: &Profile, out: &Path) -> Result<Timings> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let _lock = lock::DirLock::acquire(&out.join(".lock"), &out.display().to_string())?;
    slurm::record_profile(profile, out, true)?;
    let mut timings = Timings::default();
    let _run = progress::begin_run(training_steps(
        profile,
        profile.families.len() * profile.models.len() * profile.seeds.len(),
    ));
    let table = profile.split_table()?;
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

/// The training steps of `cells` (family, model, seed) cells of `profile`: each trains on
/// `train`, and on `corner_train` when the profile has one.
pub(crate) fn training_steps(profile: &Profile, cells: usize) -> u64 {
    let splits = 1 + u64::from(profile.splits.corner_train > 0);
    profile.train.steps * splits * cells as u64
}

/// The commit this crate was built from (`-dirty` when tracked files differed from it), as
/// `build.rs` recorded it; a run's manifest names it as the code that computed the rows.
pub(crate) fn git_revision() -> &'static str {
    env!("GRAPHOP_BUILD_REVISION")
}

/// Regenerates the results of `dir`: a directory with `parts/` is merged into `metrics.csv`
/// (and its report) first; otherwise `report.md` and the figures are rebuilt from
/// `metrics.csv` alone. Returns whether parts were merged.
pub fn regenerate_report(dir: &Path) -> Result<bool> {
    if slurm::has_parts(dir) {
        slurm::finish(dir)?;
        return Ok(true);
    }
    let rows = csv::read(&dir.join("metrics.csv"))?;
    report::write(dir, &rows)?;
    Ok(false)
}

/// The workspace root, for tests (this crate's manifest lives in `crates/graphop-bench`).
#[cfg(test)]
pub(crate) fn test_root() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}
