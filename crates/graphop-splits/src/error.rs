//! The crate's one error type: the split table and generation, datasets, metrics.

use std::path::PathBuf;

use graphop_sim::SimError;

use crate::quantity::Quantity;
use crate::variant::Split;

/// Everything that can go wrong reading the split table, generating a split set,
/// collecting, storing or loading datasets, or computing metrics and normalizers.
#[derive(Debug, thiserror::Error)]
pub enum SplitsError {
    /// The split table file could not be read.
    #[error("cannot read split table {path}: {source}")]
    Io {
        /// The file that was read.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The split table is not valid TOML or does not match the schema (the message names the
    /// line, column and field).
    #[error("{origin}: {source}")]
    Parse {
        /// The file (or other origin) of the text.
        origin: String,
        /// The TOML error, with its span.
        source: Box<toml::de::Error>,
    },
    /// A field of the split table holds a value outside its allowed range.
    #[error("{origin}: field `{field}`: {message}")]
    Invalid {
        /// The file (or other origin) of the text.
        origin: String,
        /// The dotted path of the offending field, e.g. `quantities.link_mass.envelope`.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// A family the table does not define was asked for.
    #[error("unknown family `{family}` (the split table defines: {known})")]
    UnknownFamily {
        /// The family asked for.
        family: String,
        /// The families the table defines, comma separated.
        known: String,
    },
    /// A family names no task and is not named like one.
    #[error(
        "family `{family}` of the split table has no `task`, and its name is not a task \
         (hopper, walker2d, half_cheetah)"
    )]
    NoTask {
        /// The family.
        family: String,
    },
    /// A morphology (multipliers plus overrides) is malformed.
    #[error("invalid morphology: {0}")]
    Morphology(String),
    /// A generation size or setting in the split spec is out of range.
    #[error("split spec field `{field}`: {message}")]
    Spec {
        /// The offending field of `SplitSpec`.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// The Latin-hypercube optimizer found no design meeting the constraints.
    #[error(
        "no feasible {what} design of {points} points: {violations} points violate its constraints after {restarts} restarts"
    )]
    Infeasible {
        /// Which design (`train` or `corner_train`).
        what: &'static str,
        /// The number of points asked for.
        points: usize,
        /// Constraint violations left in the best design.
        violations: usize,
        /// Restarts tried.
        restarts: usize,
    },
    /// Rejection sampling gave up before reaching the requested number of morphologies.
    #[error(
        "rejection sampling of the {split} split gave up after {attempts} draws with {accepted} of {wanted} morphologies accepted"
    )]
    Exhausted {
        /// The split being sampled.
        split: &'static str,
        /// Draws made.
        attempts: usize,
        /// Morphologies accepted.
        accepted: usize,
        /// Morphologies asked for.
        wanted: usize,
    },
    /// A fixed (listed) interpolation morphology lies within the exclusion radius of a training
    /// morphology; the training design is constrained to prevent it, so this signals a bug.
    #[error(
        "interpolation morphology {quantity}={value} lies {distance:.4} from a training morphology, inside the exclusion radius {radius}"
    )]
    ExclusionViolated {
        /// The varied quantity of the one-factor variant.
        quantity: Quantity,
        /// Its value.
        value: f64,
        /// Its normalized distance to the nearest training morphology.
        distance: f64,
        /// The exclusion radius.
        radius: f64,
    },
    /// Two generated variants got the same id.
    #[error("variant id {id} occurs twice (splits {first} and {second})")]
    DuplicateId {
        /// The id.
        id: String,
        /// The split of its first occurrence.
        first: &'static str,
        /// The split of its second occurrence.
        second: &'static str,
    },
    /// A manifest is not valid JSON of the manifest schema.
    #[error("manifest JSON: {0}")]
    ManifestJson(#[from] serde_json::Error),
    /// The canonical MJCF model of a family could not be read, parsed or resolved.
    #[error("canonical model {origin}: {source}")]
    Mjcf {
        /// The model file.
        origin: String,
        /// The parser's error, with its position.
        source: Box<graphop_mjcf::MjcfError>,
    },
    /// The body groups of the split table do not match the bodies of the family's model.
    #[error("{origin}: body groups of family `{family}` (split table): {message}")]
    GroupMismatch {
        /// The model file.
        origin: String,
        /// The family.
        family: String,
        /// The first mismatch.
        message: String,
    },
    /// A variant's edits could not be applied to the canonical model.
    #[error("variant {id} of family `{family}`: {source}")]
    Edit {
        /// The family.
        family: String,
        /// The variant id.
        id: String,
        /// The edit error.
        source: Box<graphop_mjcf::MjcfError>,
    },
    /// Writing a file failed.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file being written.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },

    // Datasets: collection, storage, loading.
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    DatasetIo {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A dataset file is truncated, corrupted or not a dataset of this format.
    #[error("{path}: corrupt dataset: {reason}")]
    CorruptDataset {
        /// The file.
        path: PathBuf,
        /// What failed (parse, checksum, array shape).
        reason: String,
    },
    /// A collection config field is out of range.
    #[error("collection config field `{field}`: {message}")]
    CollectionConfig {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// The simulator refused a variant or a rollout.
    #[error("variant {id}: {source}")]
    Sim {
        /// The variant id.
        id: String,
        /// The simulator's error.
        source: SimError,
    },
    /// The morphology graph of a variant could not be built or does not match the simulator's
    /// feature layout.
    #[error("variant {id}: graph: {message}")]
    VariantGraph {
        /// The variant id.
        id: String,
        /// What failed.
        message: String,
    },
    /// Every seed tried for a segment diverged.
    #[error("variant {id}: segment {segment} diverged with {attempts} seeds")]
    Diverged {
        /// The variant (or pair) id.
        id: String,
        /// The segment index.
        segment: usize,
        /// Seeds tried.
        attempts: u64,
    },
    /// A request the loaded data cannot serve (empty source, horizon too long, wrong split).
    #[error("{0}")]
    Request(String),

    // Metrics and normalizers.
    /// Array lengths do not match the stated shape.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// An input that must not be empty is.
    #[error("empty {0}")]
    Empty(&'static str),
    /// A NaN or infinity where finite values are needed.
    #[error("non-finite value: {0}")]
    NonFinite(String),
    /// A normalizer was offered data of a split that is not a training split.
    #[error("split `{0}` is not a training split")]
    NotTraining(Split),
    /// A normalizer was offered blocks of two different training splits.
    #[error("normalizer input mixes training splits `{0}` and `{1}`")]
    MixedTraining(Split, Split),
    /// An argument is out of its range.
    #[error("argument `{name}`: {message}")]
    Argument {
        /// The argument.
        name: &'static str,
        /// What is wrong with it.
        message: String,
    },
}
