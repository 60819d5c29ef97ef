//! A split's datasets as the D4RL arrays of `cargo xtask export --format npz`: collected (or
//! reused) through graphop-splits' content-hash cache with the profile's collection config,
//! then laid out by `graphop_splits::d4rl_arrays`.

use std::path::PathBuf;

use graphop_splits::{Datasets, NpyArray, NpyType, Split, VariantDataset, d4rl_arrays};
use pyo3::prelude::*;
use pyo3::types::PyByteArray;

use crate::assets::ProfileData;
use crate::error::{BindingError, Result};
use crate::splits::profile_set;

/// A split by its manifest name.
pub fn parse_split(name: &str) -> Result<Split> {
    Split::ALL
        .into_iter()
        .find(|s| s.name() == name)
        .ok_or_else(|| {
            BindingError::Request(format!(
                "unknown split `{name}` (expected one of: {})",
                Split::ALL.map(Split::name).join(", ")
            ))
        })
}

/// numpy's type string of an element type.
fn descr(dtype: NpyType) -> String {
    match dtype {
        NpyType::F32 => "<f4".into(),
        NpyType::F64 => "<f8".into(),
        NpyType::I32 => "<i4".into(),
        NpyType::Bool => "|b1".into(),
        NpyType::Unicode(n) => format!("<U{n}"),
    }
}

/// The arrays of one split of a profile's split set, its datasets cached under
/// `data_dir/<family>/`.
fn arrays(family: &str, split: &str, profile: &str, data_dir: PathBuf) -> Result<Vec<NpyArray>> {
    let split = parse_split(split)?;
    let data = ProfileData::load(profile)?;
    let (model, set) = profile_set(family, &data)?;
    if set.count(split) == 0 {
        return Err(BindingError::Request(format!(
            "profile {} has no {split} variants for {family}",
            data.name
        )));
    }
    let dir = data_dir.join(model.family());
    let datasets = Datasets::ensure(&dir, &model, &set, &[split], &data.collection)?;
    let chosen: Vec<&VariantDataset> = datasets.split(split).collect();
    let task: graphop_sim::Task = family.parse()?;
    Ok(d4rl_arrays(&task.spec(), &chosen)?)
}

/// One array handed to Python: key, numpy dtype string, shape, raw bytes.
type RawArray<'py> = (String, String, Vec<usize>, Bound<'py, PyByteArray>);

/// `[(key, numpy dtype string, shape, little-endian C-order bytes)]` of the D4RL arrays of
/// one split (keys as in the `.npz` export: `observations`, …, `infos/qpos`, `variant_ids`).
#[pyfunction]
#[pyo3(signature = (family, split, profile, data_dir))]
pub fn d4rl_dataset<'py>(
    py: Python<'py>,
    family: &str,
    split: &str,
    profile: &str,
    data_dir: PathBuf,
) -> PyResult<Vec<RawArray<'py>>> {
    let arrays = py.detach(|| arrays(family, split, profile, data_dir))?;
    Ok(arrays
        .into_iter()
        .map(|a| {
            let bytes = PyByteArray::new(py, &a.data);
            (a.name, descr(a.dtype), a.shape, bytes)
        })
        .collect())
}
