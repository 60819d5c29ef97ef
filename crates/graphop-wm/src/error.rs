//! The error type of the crate.

use graphop_tensor::TensorError;

/// Errors of model construction, configuration and inputs.
#[derive(Debug, thiserror::Error)]
pub enum WmError {
    /// A tensor operation failed (shape mismatch, foreign handle, backward on a no-grad tape).
    #[error(transparent)]
    Tensor(#[from] TensorError),
    /// A configuration value out of its range, naming the field.
    #[error("config field `{field}`: {reason}")]
    Config {
        /// Dotted path of the field, such as `ablation.leak_static_into_basis`.
        field: String,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// A configuration file that does not parse (the message carries line and column).
    #[error("config {origin}: {source}")]
    ConfigParse {
        /// The file or string the config came from.
        origin: String,
        /// The parser's error, with line and column.
        source: Box<toml::de::Error>,
    },
    /// The training-data source failed.
    #[error("segment source: {0}")]
    Source(#[source] Box<dyn std::error::Error + Send + Sync>),
    /// A file of a training run that cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A checkpoint whose metadata lacks an entry the trainer needs, or holds a non-integer.
    #[error("{path}: metadata `{key}` is missing or not an integer")]
    CheckpointMetadata {
        /// The parameter file.
        path: std::path::PathBuf,
        /// The metadata key.
        key: String,
    },
    /// Training aborted after too many non-finite losses in a row.
    #[error("training diverged: {in_row} non-finite losses in a row at step {step}")]
    Diverged {
        /// Step at which the run stopped.
        step: u64,
        /// Consecutive non-finite steps.
        in_row: u32,
    },
    /// An input batch inconsistent with the topology or the configuration.
    #[error("{what}: {reason}")]
    Input {
        /// The input that is wrong, such as `topology.joint_edges[2]`.
        what: String,
        /// What is wrong.
        reason: String,
    },
}

impl WmError {
    /// Whether this error is a diverged run (too many non-finite losses in a row).
    pub fn is_diverged(&self) -> bool {
        matches!(self, Self::Diverged { .. })
    }
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, WmError>;

/// Shorthand for an [`WmError::Input`].
pub(crate) fn input_err(what: impl Into<String>, reason: impl Into<String>) -> WmError {
    WmError::Input {
        what: what.into(),
        reason: reason.into(),
    }
}
