//! A benchmark profile's split set of one family, as `cargo xtask bench-splits` builds it:
//! generated from the profile's sizes and split seed, test splits reduced to the profile's
//! stratified choice of `max_test_variants_per_split` (graphop-splits' `selection`), every
//! variant's MJCF through graphop-mjcf's edits.

use graphop_mjcf::Mjcf;
use graphop_sim::Task;
use graphop_splits::{FamilyModel, SplitSet, generate, stratified};
use pyo3::prelude::*;

use crate::assets::{ProfileData, canonical, split_table};
use crate::error::{BindingError, Result};

/// The canonical model of a family with the split table's body groups.
pub fn family_model(family: &str) -> Result<(Task, FamilyModel)> {
    let task: Task = family.parse()?;
    let table = split_table()?;
    let mjcf = Mjcf::parse_str(canonical(task))?;
    let model = FamilyModel::new(
        &table,
        task.name(),
        mjcf,
        format!("data/models/{}.xml", task.name()),
    )?;
    Ok((task, model))
}

/// The profile's split set of a family (test splits chosen as the benchmark chooses them).
pub fn profile_set(family: &str, profile: &ProfileData) -> Result<(FamilyModel, SplitSet)> {
    let (task, model) = family_model(family)?;
    let table = split_table()?;
    let mut set = generate(&table, task.name(), &profile.splits, profile.split_seed)?;
    stratified(&table, &mut set, profile.max_test_variants_per_split);
    Ok((model, set))
}

/// The manifest of a profile's split set of `family` and every variant's MJCF text:
/// `(profile name, manifest JSON, [MJCF text per manifest variant])`. The manifest is the
/// `splits` entry of the benchmark's `manifest.json`; each `mjcf_sha256` is the hash of the
/// returned text. `profile` is an embedded profile's name or a profile TOML file.
#[pyfunction]
#[pyo3(signature = (family, profile = "quick"))]
pub fn split_manifest(
    py: Python<'_>,
    family: &str,
    profile: &str,
) -> PyResult<(String, String, Vec<String>)> {
    let run = || -> Result<(String, String, Vec<String>)> {
        let data = ProfileData::load(profile)?;
        let (model, set) = profile_set(family, &data)?;
        let mut texts = Vec::with_capacity(set.variants.len());
        let manifest = set.manifest(|v| {
            let text = model.variant_mjcf(&v.morphology)?;
            texts.push(text.clone());
            Ok::<_, BindingError>(text)
        })?;
        Ok((data.name, manifest.to_json(), texts))
    };
    Ok(py.detach(run)?)
}
