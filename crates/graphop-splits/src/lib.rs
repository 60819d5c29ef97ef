//! The morphology-parameter splits of the GraphOp-WM benchmark (paper Section 6, Table
//! `tab:morphology_splits`), their generation and the evaluation metrics.
//!
//! - [`table`]: the table as data (`data/splits.toml`), validated.
//! - [`morphology`]: a variant's multipliers and overrides, its stable id, its MJCF edits.
//! - [`space`]: the normalized space (envelope onto `[0, 1]`) and distances in it.
//! - [`lhs`]: maximin Latin-hypercube sampling with constraints.
//! - [`mod@generate`]: the split set of a family (`train`, `interpolation`, `extrapolation`,
//!   `composition`, `corner_train`, `corner_test`) from the table, a [`SplitSpec`] and a seed.
//! - [`manifest`]: the JSON manifest of a split set.
//! - [`selection`]: the stratified choice of a profile's evaluated test variants.
//! - [`family_model`]: the canonical model of a family and the MJCF of each variant.
//! - [`mod@audit`]: an independent check of a split set against the table.
//! - [`dataset`]: collection per variant and per pair, safetensors storage, the content-hash
//!   cache.
//! - [`source`]: the `SegmentSource` over a training split's datasets, its normalizers.
//! - [`npz`]: D4RL-style `.npz` export for Python users.
//! - [`normalizer`]: per-feature normalizers fitted on training-split data only.
//! - [`metrics`]: open-loop H-step prediction error, IQM, stratified-bootstrap intervals.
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

pub mod audit;
pub mod dataset;
pub mod error;
pub mod family_model;
pub mod fsio;
pub mod generate;
pub mod groups;
pub mod lhs;
pub mod manifest;
pub mod metrics;
pub mod morphology;
pub mod normalizer;
pub mod npz;
pub mod quantity;
pub mod selection;
pub mod source;
pub mod space;
pub mod table;
pub mod variant;

pub use audit::audit;
pub use dataset::{
    CacheStatus, CollectionConfig, DatasetMeta, Datasets, ExplorationPolicy, PairDataset,
    PreparedVariant, SegmentArrays, VariantDataset, VariantInfo, paired_jobs, rollout_jobs,
};
pub use error::SplitsError;
pub use family_model::{FamilyModel, model_path, to_mjcf_edit};
pub use fsio::{write_atomic, write_atomic_with};
pub use generate::{SplitSet, SplitSpec, generate};
pub use groups::{BodyGroup, FamilyGroups};
pub use manifest::{Manifest, ManifestVariant, sha256_hex};
pub use metrics::{
    ConfidenceInterval, HORIZONS, HorizonError, Rollouts, gym_observation, h_step_errors, iqm,
    iqm_with_ci, stratified_bootstrap,
};
pub use morphology::{EditSource, Morphology, Override, PlannedEdit};
pub use normalizer::{Normalizer, Tagged, TrainingBlock, training_blocks};
pub use npz::{NpyArray, NpyType, d4rl_arrays, to_npz};
pub use quantity::{Multipliers, Quantity};
pub use selection::{Chosen, stratified, stratum};
pub use source::{DatasetNormalizers, DatasetSource};
pub use table::{Composition, Corner, Interval, QuantitySpec, Side, SplitTable};
pub use variant::{Split, Variant};
