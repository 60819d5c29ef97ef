//! `cargo xtask splits --family hopper [sizes | --spec FILE] [--seed S] [--json] [--write DIR]`:
//! the morphology split set of a family (paper Section 6, Table `tab:morphology_splits`) as a
//! table, as the JSON manifest, or written out as one MJCF file per variant plus
//! `manifest.json`.
//!
//! `--collect` also collects (or reuses from the cache under `--data DIR`) the datasets of
//! every variant and the paired datasets of the training splits, and writes the train-only
//! normalizers next to them. `--measure` (with `--family all` for the three families)
//! collects into a fresh directory and compares the pipeline's step rate with graphop-sim's
//! raw parallel collection of the same rollouts.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use graphop_splits::{
    CollectionConfig, DatasetNormalizers, Datasets, FamilyModel, PreparedVariant, Split, SplitSet,
    SplitSpec, SplitTable, audit, generate, paired_jobs, rollout_jobs,
};

/// Which split set to build: table, models, family, sizes and seed.
#[derive(clap::Args, Clone, Debug)]
pub struct SplitSetArgs {
    /// Family: hopper, walker2d, half_cheetah, swimmer or ant (or one of the table's).
    #[arg(long, default_value = "hopper")]
    pub family: String,
    /// Seed of the split generation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A `SplitSpec` TOML file (overrides the size flags below).
    #[arg(long, value_parser = crate::paths::from_caller)]
    pub spec: Option<PathBuf>,
    /// Training morphologies (maximin Latin hypercube).
    #[arg(long, default_value_t = 16)]
    pub train: usize,
    /// Random combinations of listed interpolation values.
    #[arg(long, default_value_t = 8)]
    pub interpolation_combinations: usize,
    /// One-factor values per extrapolation range.
    #[arg(long, default_value_t = 2)]
    pub extrapolation_per_side: usize,
    /// Random multi-factor extrapolations.
    #[arg(long, default_value_t = 4)]
    pub extrapolation_multi_factor: usize,
    /// Training morphologies of the compositional corner split.
    #[arg(long, default_value_t = 16)]
    pub corner_train: usize,
    /// Test morphologies inside the left-out corners.
    #[arg(long, default_value_t = 8)]
    pub corner_test: usize,
    /// Morphologies of the topology split (one link appended to each distal chain).
    #[arg(long, default_value_t = 0)]
    pub topology: usize,
    /// The split table.
    #[arg(long, value_parser = crate::paths::from_caller, default_value_os_t = crate::paths::in_root("data/splits.toml"))]
    pub table: PathBuf,
    /// Folder of the canonical models (`<family>.xml`).
    #[arg(long, value_parser = crate::paths::from_caller, default_value_os_t = crate::paths::in_root("data/models"))]
    pub models: PathBuf,
}

impl SplitSetArgs {
    /// The split spec: the TOML file if given, else the size flags.
    pub fn spec(&self) -> Result<SplitSpec> {
        match &self.spec {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read {}", path.display()))?;
                toml::from_str(&text).with_context(|| format!("{}", path.display()))
            }
            None => Ok(SplitSpec {
                topology: self.topology,
                ..SplitSpec::new(
                    self.train,
                    self.interpolation_combinations,
                    self.extrapolation_per_side,
                    self.extrapolation_multi_factor,
                    self.corner_train,
                    self.corner_test,
                )
            }),
        }
    }

    /// Reads the table and the family's canonical model, generates and audits the set.
    pub fn build(&self) -> Result<(SplitTable, FamilyModel, SplitSet)> {
        let table = SplitTable::from_path(&self.table)?;
        let model = FamilyModel::load(&table, &self.family, &self.models)?;
        let set = generate(&table, &self.family, &self.spec()?, self.seed)?;
        if let Err(problems) = audit(&table, &set) {
            bail!("the generated split set fails its audit: {problems:?}");
        }
        Ok((table, model, set))
    }
}

/// How datasets are collected and where they are cached.
#[derive(clap::Args, Clone, Debug)]
pub struct CollectArgs {
    /// Cache directory of the datasets (one subfolder per family).
    #[arg(long, value_parser = crate::paths::from_caller, value_name = "DIR", default_value_os_t = crate::paths::in_root("results/datasets"))]
    pub data: PathBuf,
    /// A `CollectionConfig` TOML file (overrides the size flags below).
    #[arg(long, value_parser = crate::paths::from_caller, value_name = "FILE")]
    pub collection: Option<PathBuf>,
    /// Segments per variant.
    #[arg(long, default_value_t = 32)]
    pub segments: usize,
    /// Steps per segment.
    #[arg(long, default_value_t = 26)]
    pub segment_length: usize,
    /// Random pairs of training variants with paired segments.
    #[arg(long, default_value_t = 8)]
    pub pairs: usize,
    /// Paired segments per pair.
    #[arg(long, default_value_t = 8)]
    pub pair_segments: usize,
    /// Seed of the collection.
    #[arg(long, default_value_t = 0)]
    pub collection_seed: u64,
}

impl CollectArgs {
    /// The collection config: the TOML file if given, else the flags (default policy mix).
    pub fn config(&self) -> Result<CollectionConfig> {
        let config = match &self.collection {
            Some(path) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read {}", path.display()))?;
                CollectionConfig::from_toml(&text, &path.display().to_string())?
            }
            None => CollectionConfig::new(
                self.segments,
                self.segment_length,
                self.pairs,
                self.pair_segments,
                self.collection_seed,
            ),
        };
        config.validate()?;
        Ok(config)
    }

    /// The cache folder of one family.
    pub fn dir(&self, family: &str) -> PathBuf {
        self.data.join(family)
    }
}

/// Collects (or reuses) the datasets of `splits` and writes the normalizers of the training
/// splits among them.
pub fn ensure_datasets(
    dir: &Path,
    model: &FamilyModel,
    set: &SplitSet,
    splits: &[Split],
    config: &CollectionConfig,
) -> Result<Datasets> {
    let data = Datasets::ensure(dir, model, set, splits, config)?;
    for (path, reason) in &data.regenerated {
        eprintln!("regenerated {}: {reason}", path.display());
    }
    for &split in splits.iter().filter(|s| s.is_training()) {
        DatasetNormalizers::fit(data.split(split), split)?.save(dir)?;
    }
    Ok(data)
}

/// Arguments of `cargo xtask splits`.
#[derive(clap::Args, Debug)]
pub struct SplitsArgs {
    /// The split set (`--family all` with `--measure` runs the three families).
    #[command(flatten)]
    pub set: SplitSetArgs,
    /// Where and how datasets are collected (with `--collect` / `--measure`).
    #[command(flatten)]
    pub collect_args: CollectArgs,
    /// Collect (or reuse) the datasets of every variant under `--data DIR/<family>`.
    #[arg(long)]
    pub collect: bool,
    /// Collect into a fresh directory and compare with graphop-sim's raw parallel rate.
    #[arg(long)]
    pub measure: bool,
    /// Print the manifest JSON (with every variant's MJCF SHA-256) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write `DIR/<id>.xml` per variant and `DIR/manifest.json` (atomically).
    #[arg(long, value_parser = crate::paths::from_caller, value_name = "DIR")]
    pub write: Option<PathBuf>,
}

/// Builds the split set and prints, writes, collects or measures it.
pub fn run(args: SplitsArgs) -> Result<()> {
    if args.measure {
        return measure(&args);
    }
    let (_, model, set) = args.set.build()?;
    if args.collect {
        let config = args.collect_args.config()?;
        let dir = args.collect_args.dir(&args.set.family);
        let start = Instant::now();
        let data = ensure_datasets(&dir, &model, &set, &Split::ALL, &config)?;
        eprintln!(
            "{}: {} variant and {} pair datasets in {} ({} reused, {} collected, {} regenerated, {} steps simulated) in {:.2} s",
            args.set.family,
            data.variants.len(),
            data.pairs.len(),
            dir.display(),
            data.reused,
            data.collected,
            data.regenerated.len(),
            data.simulated_steps,
            start.elapsed().as_secs_f64()
        );
    }
    if let Some(dir) = &args.write {
        let manifest = model.write_variants(&set, dir)?;
        eprintln!(
            "wrote {} variant models and manifest.json to {}",
            manifest.variants.len(),
            dir.display()
        );
    }
    if args.json {
        println!("{}", model.manifest(&set)?.to_json());
    } else if args.write.is_none() {
        print!("{}", set.render_table());
    }
    Ok(())
}

const FAMILIES: [&str; 3] = ["hopper", "walker2d", "half_cheetah"];

/// The pipeline (variant MJCF, compile, collect, store) against graphop-sim's raw parallel
/// collection of the same rollouts on the already compiled models.
fn measure(args: &SplitsArgs) -> Result<()> {
    let families: Vec<&str> = match args.set.family.as_str() {
        "all" => FAMILIES.to_vec(),
        one => vec![one],
    };
    let config = args.collect_args.config()?;
    let scratch = args
        .collect_args
        .data
        .join(format!("measure-{}", std::process::id()));
    let threads = std::thread::available_parallelism().map_or(1, usize::from);
    let (mut pipeline_steps, mut pipeline_secs) = (0usize, 0.0f64);
    let mut raw_jobs: Vec<graphop_sim::RolloutJob> = Vec::new();
    let mut raw_paired: Vec<graphop_sim::PairedJob> = Vec::new();
    let mut sets = Vec::new();
    for family in &families {
        let mut set_args = args.set.clone();
        set_args.family = (*family).to_string();
        sets.push(set_args.build()?);
    }
    for (family, (_, model, set)) in families.iter().zip(&sets) {
        let dir = scratch.join(family);
        let start = Instant::now();
        let data = ensure_datasets(&dir, model, set, &Split::ALL, &config)?;
        let secs = start.elapsed().as_secs_f64();
        if data.reused > 0 {
            bail!("the measurement directory {} was not empty", dir.display());
        }
        pipeline_steps += data.simulated_steps;
        pipeline_secs += secs;
        println!(
            "{family}: {} variants, {} pairs, {} steps in {secs:.2} s ({:.0} steps/s)",
            data.variants.len(),
            data.pairs.len(),
            data.simulated_steps,
            data.simulated_steps as f64 / secs
        );
        // The same rollouts for the raw rate: compiled models, same seeds and policies.
        let (jobs, paired) = raw_jobs_of(family, model, set, &data)?;
        raw_jobs.extend(jobs);
        raw_paired.extend(paired);
    }
    let (raw_steps, raw_secs) = run_raw(&raw_jobs, &raw_paired)?;
    std::fs::remove_dir_all(&scratch)
        .with_context(|| format!("cannot remove {}", scratch.display()))?;
    let pipeline_rate = pipeline_steps as f64 / pipeline_secs;
    let raw_rate = raw_steps as f64 / raw_secs;
    println!(
        "pipeline: {pipeline_steps} steps in {pipeline_secs:.2} s = {pipeline_rate:.0} steps/s \
         (MJCF edits, compile, graph, collection, safetensors, normalizers)"
    );
    println!(
        "graphop-sim collect (raw, same rollouts, rayon pool on {threads} cores): {raw_steps} steps in {raw_secs:.2} s = {raw_rate:.0} steps/s"
    );
    println!("ratio: {:.1} %", 100.0 * pipeline_rate / raw_rate);
    Ok(())
}

/// graphop-sim jobs for the rollouts behind `data`: the variants' compiled models with the
/// datasets' seeds and policies, single and paired.
fn raw_jobs_of(
    family: &str,
    model: &FamilyModel,
    set: &SplitSet,
    data: &Datasets,
) -> Result<(Vec<graphop_sim::RolloutJob>, Vec<graphop_sim::PairedJob>)> {
    let task: graphop_sim::Task = family.parse()?;
    let prepared: Vec<PreparedVariant> = set
        .variants
        .iter()
        .map(|v| PreparedVariant::new(model, v))
        .collect::<Result<_, _>>()?;
    let by_id = |id: &str| prepared.iter().find(|p| p.info.id == id);
    let mut raw_jobs = Vec::new();
    for d in &data.variants {
        let p = by_id(&d.info().id).context("a dataset of an unknown variant")?;
        raw_jobs.extend(rollout_jobs(task, p, d));
    }
    let mut raw_paired = Vec::new();
    for d in &data.pairs {
        let a = by_id(&d.meta.variants[0].id).context("a pair of an unknown variant")?;
        let b = by_id(&d.meta.variants[1].id).context("a pair of an unknown variant")?;
        let a_data = data
            .variants
            .iter()
            .find(|v| v.info().id == a.info.id)
            .context("a pair whose first variant has no dataset")?;
        raw_paired.extend(paired_jobs(task, (a, a_data), b, d));
    }
    Ok((raw_jobs, raw_paired))
}

/// Runs the jobs on the rayon pool: total simulated steps and seconds.
fn run_raw(
    jobs: &[graphop_sim::RolloutJob],
    paired: &[graphop_sim::PairedJob],
) -> Result<(usize, f64)> {
    let start = Instant::now();
    let single = graphop_sim::collect(jobs);
    let pairs = graphop_sim::collect_paired(paired);
    let secs = start.elapsed().as_secs_f64();
    let mut steps = 0;
    for t in single {
        steps += t?.len();
    }
    for r in pairs {
        let (a, b) = r?;
        steps += a.len() + b.len();
    }
    Ok((steps, secs))
}
