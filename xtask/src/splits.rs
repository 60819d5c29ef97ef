//! `cargo xtask splits --family hopper [sizes | --spec FILE] [--seed S] [--json] [--write DIR]`:
//! the morphology split set of a family (paper Section 6, Table `tab:morphology_splits`) as a
//! table, as the JSON manifest, or written out as one MJCF file per variant plus
//! `manifest.json`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use graphop_splits::{FamilyModel, SplitSet, SplitSpec, SplitTable, audit, generate};

/// Which split set to build: table, models, family, sizes and seed.
#[derive(clap::Args, Clone, Debug)]
pub struct SplitSetArgs {
    /// Family: hopper, walker2d or half_cheetah.
    #[arg(long, default_value = "hopper")]
    pub family: String,
    /// Seed of the split generation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A `SplitSpec` TOML file (overrides the size flags below).
    #[arg(long)]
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
    /// The split table.
    #[arg(long, default_value = "data/splits.toml")]
    pub table: PathBuf,
    /// Folder of the canonical models (`<family>.xml`).
    #[arg(long, default_value = "data/models")]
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
            None => Ok(SplitSpec::new(
                self.train,
                self.interpolation_combinations,
                self.extrapolation_per_side,
                self.extrapolation_multi_factor,
                self.corner_train,
                self.corner_test,
            )),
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

/// Arguments of `cargo xtask splits`.
#[derive(clap::Args, Debug)]
pub struct SplitsArgs {
    /// The split set.
    #[command(flatten)]
    pub set: SplitSetArgs,
    /// Print the manifest JSON (with every variant's MJCF SHA-256) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write `DIR/<id>.xml` per variant and `DIR/manifest.json` (atomically).
    #[arg(long, value_name = "DIR")]
    pub write: Option<PathBuf>,
}

/// Builds the split set and prints or writes it.
pub fn run(args: SplitsArgs) -> Result<()> {
    let (_, model, set) = args.set.build()?;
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
