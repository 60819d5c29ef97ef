//! The error type of the simulator layer.

use std::path::PathBuf;

/// Everything that can go wrong between an MJCF string and a stepped environment.
///
/// MuJoCo's own fatal errors (`mju_error`) never reach this type: inputs are validated before
/// they are handed to C, and a fatal error inside MuJoCo aborts the process (see
/// [`ensure_ready`](crate::ensure_ready)).
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A task name that is not one of `hopper`, `walker2d`, `half_cheetah`, `swimmer`, `ant`.
    #[error("unknown task {0:?}: expected hopper, walker2d, half_cheetah, swimmer or ant")]
    UnknownTask(String),
    /// The linked `libmujoco` is not the version the bindings were generated from.
    #[error(
        "libmujoco reports version {library}, the bindings were generated for {bindings}: \
         install MuJoCo 2.2.2 (libmujoco-dev) or regenerate crates/mujoco-sys"
    )]
    VersionMismatch {
        /// `mj_version()` of the linked library.
        library: i32,
        /// `mjVERSION_HEADER` of the headers the bindings came from.
        bindings: i32,
    },
    /// The MJCF text cannot be handed to MuJoCo (empty, too large, or an interior NUL byte).
    #[error("invalid MJCF input: {reason}")]
    InvalidInput {
        /// What is wrong with the text.
        reason: String,
    },
    /// MuJoCo's XML parser or model compiler rejected the model; `message` is its error text.
    #[error("MuJoCo could not compile the model: {message}")]
    Compile {
        /// MuJoCo's error buffer, verbatim.
        message: String,
    },
    /// Reading an MJCF file from disk failed.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// MuJoCo could not allocate `mjData` for a model.
    #[error("MuJoCo could not allocate mjData for the model")]
    Allocation,
    /// The model does not have the structure a task needs.
    #[error("model does not fit task {task}: {reason}")]
    IncompatibleModel {
        /// The task's name.
        task: &'static str,
        /// What is missing or unexpected.
        reason: String,
    },
    /// A state cannot be carried from one model onto another ([`Aligner`](crate::Aligner)).
    #[error("cannot transfer the state: {reason}")]
    Transfer {
        /// Why.
        reason: String,
    },
    /// An action vector of the wrong length.
    #[error("action has {got} components, the environment has {expected} actuators")]
    ActionDim {
        /// Number of actuators.
        expected: usize,
        /// Length of the given action.
        got: usize,
    },
    /// An action component that is NaN or infinite.
    #[error("action component {index} is not finite ({value})")]
    NonFiniteAction {
        /// Index of the offending component.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A state vector of the wrong length (`field` is `qpos` or `qvel`).
    #[error("{field} has {got} entries, the model has {expected}")]
    StateDim {
        /// Which vector.
        field: &'static str,
        /// The model's dimension.
        expected: usize,
        /// The given length.
        got: usize,
    },
    /// `step` was called after the episode ended (terminated, truncated or diverged)
    /// without a `reset`.
    #[error("the episode has ended (terminated, truncated or diverged): call reset first")]
    EpisodeOver,
    /// Two variants of a paired rollout whose dimensions differ.
    #[error("paired variants differ in {what}: {a} vs {b}")]
    PairMismatch {
        /// Which dimension differs.
        what: &'static str,
        /// The first variant's value.
        a: usize,
        /// The second variant's value.
        b: usize,
    },
    /// A compiled model value that makes the physics unstable by construction: a negative
    /// damping or armature feeds energy in (at damping -1,000 on the hopper's limb joints a
    /// joint is at 109 rad/s after the first step, finite and far below MuJoCo's own 1e10
    /// divergence test, so no step could flag it).
    #[error("the model's {field}[{index}] (joint `{joint}`) is {value}: it must be >= 0")]
    Unphysical {
        /// The mjModel field (`dof_damping`, `dof_armature`).
        field: &'static str,
        /// Index of the degree of freedom.
        index: usize,
        /// Name of its joint (`unnamed` if it has none).
        joint: String,
        /// The offending value.
        value: f64,
    },
    /// A rollout configuration value out of range.
    #[error("invalid rollout configuration: {field} {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Why it is rejected.
        reason: String,
    },
}
