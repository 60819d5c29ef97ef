//! The workspace's data files the package needs, embedded at build time so that an installed
//! wheel works from any directory: the canonical models (`data/models/`), the split table
//! (`data/splits.toml`) and the benchmark profiles (`data/profiles/`).

use std::path::Path;

use graphop_sim::Task;
use graphop_splits::{CollectionConfig, SplitSpec, SplitTable};
use pyo3::prelude::*;
use serde::Deserialize;

use crate::error::{BindingError, Result};

/// `data/splits.toml`.
pub const SPLIT_TABLE: &str = include_str!("../../../data/splits.toml");

/// The embedded profiles, by name.
pub const PROFILES: [(&str, &str); 4] = [
    ("smoke", include_str!("../../../data/profiles/smoke.toml")),
    ("quick", include_str!("../../../data/profiles/quick.toml")),
    (
        "standard",
        include_str!("../../../data/profiles/standard.toml"),
    ),
    ("paper", include_str!("../../../data/profiles/paper.toml")),
];

/// The canonical MJCF text of a task (`data/models/<family>.xml`).
pub fn canonical(task: Task) -> &'static str {
    match task {
        Task::Hopper => include_str!("../../../data/models/hopper.xml"),
        Task::Walker2d => include_str!("../../../data/models/walker2d.xml"),
        Task::HalfCheetah => include_str!("../../../data/models/half_cheetah.xml"),
        Task::Swimmer => include_str!("../../../data/models/swimmer.xml"),
        Task::Ant => include_str!("../../../data/models/ant.xml"),
    }
}

/// The split table, parsed and validated.
pub fn split_table() -> Result<SplitTable> {
    Ok(SplitTable::parse(SPLIT_TABLE, "data/splits.toml")?)
}

/// The canonical MJCF text of a family (`hopper`, `walker2d`, `half_cheetah`).
#[pyfunction]
pub fn canonical_mjcf(family: &str) -> PyResult<&'static str> {
    let task: Task = family.parse().map_err(BindingError::from)?;
    Ok(canonical(task))
}

/// The names of the embedded benchmark profiles.
#[pyfunction]
pub fn profile_names() -> Vec<&'static str> {
    PROFILES.iter().map(|(name, _)| *name).collect()
}

/// The part of a benchmark profile that fixes its split set and datasets. Every other key
/// of the profile (models, training, planning) is ignored here; `cargo xtask bench-splits`
/// validates the whole file.
#[derive(Debug, Clone, Deserialize)]
pub struct ProfileData {
    /// The profile's name.
    pub name: String,
    /// Seed of the split generation.
    pub split_seed: u64,
    /// Split sizes.
    pub splits: SplitSpec,
    /// At most this many variants of each test split (0: all).
    pub max_test_variants_per_split: usize,
    /// Dataset collection.
    pub collection: CollectionConfig,
}

/// The TOML text of an embedded profile by name, or of a profile file by path, and the
/// name errors give it.
pub fn profile_text(profile: &str) -> Result<(String, String)> {
    Ok(match PROFILES.iter().find(|(name, _)| *name == profile) {
        Some((_, text)) => ((*text).to_string(), format!("`{profile}`")),
        None if profile.ends_with(".toml") || Path::new(profile).is_file() => {
            let text = std::fs::read_to_string(profile).map_err(|source| BindingError::Io {
                path: profile.into(),
                source,
            })?;
            (text, profile.to_string())
        }
        None => {
            return Err(BindingError::Profile {
                origin: format!("`{profile}`"),
                message: format!(
                    "not an embedded profile ({}) nor a .toml file",
                    profile_names().join(", ")
                ),
            });
        }
    })
}

impl ProfileData {
    /// An embedded profile by name, or a profile TOML file by path.
    pub fn load(profile: &str) -> Result<ProfileData> {
        let (text, origin) = profile_text(profile)?;
        let data: ProfileData = toml::from_str(&text).map_err(|e| BindingError::Profile {
            origin: origin.clone(),
            message: e.to_string(),
        })?;
        data.collection
            .validate()
            .map_err(|e| BindingError::Profile {
                origin,
                message: e.to_string(),
            })?;
        Ok(data)
    }
}
