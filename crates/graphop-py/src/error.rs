//! The one error type of the bindings; every variant becomes a `graphop.GraphopError`.

use std::error::Error as _;
use std::path::PathBuf;

use pyo3::PyErr;

use crate::GraphopError;

/// Everything a call into the bindings can fail with.
#[derive(Debug, thiserror::Error)]
pub enum BindingError {
    /// The simulator refused a model, an action or a state.
    #[error(transparent)]
    Sim(#[from] graphop_sim::SimError),
    /// The split table, the split generation, a variant's MJCF edit, or a dataset failed.
    #[error(transparent)]
    Splits(#[from] graphop_splits::SplitsError),
    /// The morphology graph of a model could not be built.
    #[error(transparent)]
    Graph(#[from] graphop_morph::MorphError),
    /// An MJCF text could not be parsed.
    #[error(transparent)]
    Mjcf(#[from] graphop_mjcf::MjcfError),
    /// The benchmark refused a profile, could not prepare a family's data or could not score
    /// a prediction.
    #[error(transparent)]
    Bench(#[from] graphop_bench::BenchError),
    /// A benchmark profile could not be read or lacks a field.
    #[error("profile {origin}: {message}")]
    Profile {
        /// The profile's name or file.
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A request the bindings cannot serve (an unknown split, a bad argument value).
    #[error("{0}")]
    Request(String),
}

impl BindingError {
    /// The error's message followed by each cause that it does not already spell out.
    pub fn message(&self) -> String {
        let mut message = self.to_string();
        let mut cause = self.source();
        while let Some(c) = cause {
            let text = c.to_string();
            if !message.contains(&text) {
                message.push_str(": ");
                message.push_str(&text);
            }
            cause = c.source();
        }
        message
    }
}

impl From<BindingError> for PyErr {
    fn from(e: BindingError) -> PyErr {
        GraphopError::new_err(e.message())
    }
}

/// A `Result` of the bindings.
pub type Result<T> = std::result::Result<T, BindingError>;
