//! The morphology-parameter splits of the GraphOp-WM benchmark (paper Section 6, Table
//! `tab:morphology_splits`), their generation and the evaluation metrics.
//!
//! - [`SplitTable`]: the table as data (`data/splits.toml`), validated; the normalized space
//!   (envelope onto `[0, 1]`) and distances in it.
//! - [`Morphology`]: a variant's multipliers and overrides, its stable id, its MJCF edits.
//! - [`generate()`]: the split set of a family (`train`, `interpolation`, `extrapolation`,
//!   `composition`, `corner_train`, `corner_test`) from the table, a [`SplitSpec`] and a seed,
//!   by maximin Latin-hypercube sampling with constraints; [`audit()`] checks a set against the
//!   table independently.
//! - [`Manifest`]: the JSON manifest of a split set; [`stratified`]: the stratified choice of
//!   a profile's evaluated test variants.
//! - [`FamilyModel`]: the canonical model of a family and the MJCF of each variant.
//! - [`Datasets`]: collection per variant and per pair ([`collect_variant`]), safetensors
//!   storage, the content-hash cache.
//! - [`DatasetSource`]: the `SegmentSource` over a training split's datasets
//!   ([`segment`] cuts one segment), with its [`DatasetNormalizers`].
//! - [`d4rl_arrays`] / [`to_npz`]: D4RL-style `.npz` export for Python users.
//! - [`Normalizer`]: per-feature normalizers fitted on training-split data only.
//! - [`h_step_errors`], [`iqm_with_ci`], [`stratified_bootstrap`]: open-loop H-step
//!   prediction error, IQM, stratified-bootstrap intervals.
//!
//! # Usage
//!
//! ```
//! use graphop_splits::{generate, audit, Split, SplitSpec, SplitTable};
//!
//! let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/splits.toml");
//! let table = SplitTable::from_path(path)?;
//! let spec = SplitSpec { lhs_restarts: 2, ..SplitSpec::new(16, 8, 3, 4, 16, 4) };
//! let set = generate(&table, "hopper", &spec, 0)?;
//! assert!(audit(&table, &set).is_ok());
//! let composition = set.split(Split::Composition).next().unwrap();
//! let edits = composition.edits(&set.groups); // distal link_length 1.25, gear 0.70 on all limbs
//! assert_eq!(edits.len(), 2);
//! let json = set.manifest_without_mjcf().to_json();
//! assert!(json.contains("\"exclusion_radius\": 0.1"));
//! # Ok::<(), graphop_splits::SplitsError>(())
//! ```

#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod audit;
mod dataset;
mod error;
mod family_model;
mod fsio;
mod generate;
mod groups;
mod lhs;
mod manifest;
mod metrics;
mod morphology;
mod normalizer;
mod npz;
mod quantity;
mod selection;
mod source;
mod space;
mod table;
mod variant;

pub use audit::audit;
pub use dataset::{
    CacheStatus, CollectionConfig, DatasetMeta, Datasets, ExplorationPolicy,
    FORMAT as DATASET_FORMAT, MAX_ATTEMPTS, PairDataset, PreparedVariant, SegmentArrays,
    VariantDataset, VariantInfo, collect_variant, paired_jobs, rollout_jobs,
};
pub use error::SplitsError;
pub use family_model::{FamilyModel, appended_link, model_path, to_mjcf_edit};
pub use fsio::{write_atomic, write_atomic_with};
pub use generate::{SplitSet, SplitSpec, generate, topology_parameters};
pub use groups::{BodyGroup, FamilyGroups};
pub use manifest::{Manifest, ManifestVariant, sha256_hex};
pub use metrics::{
    ConfidenceInterval, HORIZONS, HorizonError, Rollouts, gym_observation, h_step_errors, iqm,
    iqm_with_ci, stratified_bootstrap,
};
pub use morphology::{EditSource, MAX_EXTRA_LINKS, Morphology, Override, PlannedEdit};
pub use normalizer::{MIN_STD, Normalizer, Tagged, TrainingBlock, training_blocks};
pub use npz::{NpyArray, NpyType, d4rl_arrays, to_npz};
pub use quantity::{Multipliers, Quantity};
pub use selection::{Chosen, stratified, stratum};
pub use source::{DatasetNormalizers, DatasetSource, segment};
pub use table::{Composition, Corner, Interval, QuantitySpec, Side, SplitTable};
pub use variant::{Split, Variant};

/// Whether a count is zero: what the serialized types leave out (`skip_serializing_if`), so
/// that a field added with a zero default keeps older files byte-identical.
pub(crate) fn is_zero<T: Default + PartialEq>(n: &T) -> bool {
    *n == T::default()
}
