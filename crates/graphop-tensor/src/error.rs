//! The error type of the crate: every failure names the operation and the shapes involved.

use std::path::PathBuf;

/// A `rows × cols` shape, printed as `[rows x cols]` in error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape(pub usize, pub usize);

impl std::fmt::Display for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{} x {}]", self.0, self.1)
    }
}

/// Errors of tensor construction, tape operations, optimizers and checkpoint IO.
#[derive(Debug, thiserror::Error)]
pub enum TensorError {
    /// Two operands whose shapes do not fit together.
    #[error("{op}: shape mismatch between {lhs} and {rhs}")]
    ShapeMismatch {
        /// The operation that was attempted.
        op: &'static str,
        /// Shape of the first operand.
        lhs: Shape,
        /// Shape of the second operand.
        rhs: Shape,
    },
    /// A single operand, argument or configuration value that is not valid for the operation.
    #[error("{op}: {reason}")]
    Invalid {
        /// The operation that was attempted.
        op: &'static str,
        /// What is wrong, with the offending values.
        reason: String,
    },
    /// A slice whose length does not match the requested shape.
    #[error("{op}: data of length {len} does not fill shape {shape}")]
    DataLength {
        /// The operation that was attempted.
        op: &'static str,
        /// Length of the data given.
        len: usize,
        /// Requested shape.
        shape: Shape,
    },
    /// An index array entry outside its bound.
    #[error("{op}: index {value} at position {position} is out of bound {bound}")]
    IndexOutOfBounds {
        /// The operation that was attempted.
        op: &'static str,
        /// Position of the offending entry in the index array.
        position: usize,
        /// The offending entry.
        value: usize,
        /// Exclusive upper bound of valid entries.
        bound: usize,
    },
    /// A `Var` or `Idx` handle that does not belong to the tape it was used with.
    #[error("{op}: handle belongs to another tape (tape generation {found}, expected {expected})")]
    ForeignHandle {
        /// The operation that was attempted.
        op: &'static str,
        /// Generation stored in the handle.
        found: u32,
        /// Generation of the tape.
        expected: u32,
    },
    /// `backward` on a tape recorded without gradients, or on a value that has no gradient path.
    #[error("backward: {reason}")]
    Backward {
        /// Why backward cannot run.
        reason: String,
    },
    /// A parameter name that is registered twice or not at all.
    #[error("parameter `{name}`: {reason}")]
    Param {
        /// Full path of the parameter, such as `basis.layer0.weight`.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint file that cannot be read, written or matched against the model.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the tensor, its shape and dtype where relevant.
        reason: String,
    },
    /// A checkpoint file that cannot be read or written.
    #[error("checkpoint {path}: cannot {action}: {source}")]
    CheckpointIo {
        /// The file.
        path: PathBuf,
        /// `read` or `write`.
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A checkpoint file that is not valid safetensors (or cannot be serialized as such).
    #[error("checkpoint {path}: {what}: {source}")]
    CheckpointFormat {
        /// The file.
        path: PathBuf,
        /// The step that failed: `serialize`, `header`, or the tensor being read.
        what: String,
        /// The safetensors error.
        source: safetensors::SafeTensorError,
    },
    /// The thread-count knob `GRAPHOP_THREADS` or the rayon pool.
    #[error("threads: {0}")]
    Threads(String),
}

/// Result alias of the crate.
pub type Result<T> = std::result::Result<T, TensorError>;
