//! The planning layer's one error type.

use graphop_sim::SimError;

/// A boxed error raised by a [`crate::PlanningModel`] implementation.
pub type ModelError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Everything that can go wrong while planning or evaluating.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    /// A planner configuration field out of its valid range.
    #[error("invalid planner configuration: {field} {reason}")]
    InvalidConfig {
        /// The offending field, as named in the TOML file.
        field: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// The TOML text does not parse into an `MppiConfig` (the message names line and column).
    #[error("{origin}: {source}")]
    ConfigToml {
        /// Where the text came from (a file path or a description).
        origin: String,
        /// The parser's error, with the position of the problem.
        source: Box<toml::de::Error>,
    },
    /// The model raised an error.
    #[error("world model failed during {during}: {source}")]
    Model {
        /// The model operation that failed (`encode`, `rollout`, …).
        during: &'static str,
        /// The model's error.
        source: ModelError,
    },
    /// A model input or output buffer of the wrong length.
    #[error("model buffer {what} has {got} entries, expected {expected}")]
    ModelOutput {
        /// Which input or output.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// The configuration asks for policy-prior trajectories but the model has no prior.
    #[error(
        "policy_samples = {policy_samples} but the model has no policy prior: set policy_samples = 0"
    )]
    NoPolicyPrior {
        /// The configured number of policy trajectories.
        policy_samples: usize,
    },
    /// Known-reward scoring was requested but the model cannot decode physical quantities.
    #[error("known-reward scoring needs decoded physical quantities, the model has no decoder")]
    NoDecoder,
    /// The model reports a zero action dimension.
    #[error("the model reports 0 actuators: nothing to plan")]
    NoActuators,
    /// The warm start was stored for another morphology or horizon.
    #[error(
        "warm start holds a plan of horizon {stored_horizon} × {stored_action_dim} actions, \
         this call plans {horizon} × {action_dim}: reset the warm start between episodes"
    )]
    WarmStartMismatch {
        /// Horizon of the stored plan.
        stored_horizon: usize,
        /// Action dimension of the stored plan.
        stored_action_dim: usize,
        /// Horizon of this call.
        horizon: usize,
        /// Action dimension of this call.
        action_dim: usize,
    },
    /// The environment failed.
    #[error("environment: {0}")]
    Sim(#[from] SimError),
    /// An evaluation was asked to run with health termination switched off.
    #[error("evaluation requires health termination on (EnvConfig::terminate_when_unhealthy)")]
    HealthTerminationOff,
    /// A checkpoint could not be written or read, or does not fit this run.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file or directory.
        path: std::path::PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The world model's training failed.
    #[error("training: {0}")]
    Train(#[source] graphop_wm::WmError),
    /// An argument out of range (e.g. an empty list of seeds).
    #[error("invalid argument {name}: {reason}")]
    InvalidArgument {
        /// The argument.
        name: &'static str,
        /// Why it is rejected.
        reason: String,
    },
}

impl PlanError {
    /// Wraps a model error with the operation it came from.
    pub fn model(during: &'static str, source: impl Into<ModelError>) -> PlanError {
        PlanError::Model {
            during,
            source: source.into(),
        }
    }
}
