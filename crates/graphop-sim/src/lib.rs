//! Safe MuJoCo 2.2.2 model/data wrappers and the gymnasium-v5 locomotion environments.
//!
//! The API, bottom up:
//! - MuJoCo itself: [`ensure_ready`] (the library version check and MuJoCo's error/warning
//!   handlers), [`bound_version`], [`take_warning_messages`]; [`Model`] (shared, read-only,
//!   `Send + Sync`) and [`Data`] (per thread, `Send`), the only place where `unsafe` meets
//!   MuJoCo, with [`State`], [`Contact`], [`SimWarning`] and [`WarningCounts`];
//! - the tasks: [`Task`] and its gymnasium v5 constants ([`TaskSpec`], [`RootKind`],
//!   [`HealthRule`], [`ContactCost`], [`RewardTerms`], …) as pure functions of the state;
//! - dynamic graph features: [`FeatureLayout`] and [`JointEdge`], with the column names
//!   [`NODE_FEATURE_NAMES`] and [`EDGE_FEATURE_NAMES`];
//! - environments: the [`Env`] trait and [`LocomotionEnv`] ([`EnvConfig`], [`Step`],
//!   [`Observation`], [`Snapshot`]);
//! - behaviour: [`Policy`] ([`NoisePolicy`], [`ReplayPolicy`]) and the simulator planner
//!   [`Planner`] that keeps robots moving for data collection;
//! - trajectories: [`rollout`], [`paired_rollout`], [`collect`] and [`collect_paired`] (rayon,
//!   results independent of the thread count), as [`Trajectory`]s;
//! - the aligned pose: [`Aligner`] carries a state of one variant onto another.
//!
//! Errors are [`SimError`]. No `unsafe` leaves this crate's wrappers.

#![warn(missing_docs)]

mod data;
mod env;
mod error;
mod features;
mod model;
mod planner;
mod policy;
mod rollout;
mod runtime;
mod task;
mod transfer;

pub use data::{Contact, Data, SimWarning, State, WarningCounts};
pub use env::{
    Env, EnvConfig, LocomotionEnv, Observation, ResetNoise, Snapshot, Step, StepInfo, StepMemory,
};
pub use error::SimError;
pub use features::{
    EDGE_FEATURE_DIM, EDGE_FEATURE_NAMES, FeatureLayout, JointEdge, NODE_FEATURE_DIM,
    NODE_FEATURE_NAMES,
};
pub use model::{JointType, Model, Transmission};
pub use planner::{PLANNER_STREAM, Planner, PlannerSpec};
pub use policy::{NoisePolicy, NoiseSpec, POLICY_STREAM, Policy, ReplayPolicy};
pub use rollout::{
    PairedJob, RolloutJob, Trajectory, collect, collect_paired, noise_rollout, paired_rollout,
    rollout, rollout_from, rollout_from_state, rollout_with_planner,
};
pub use runtime::{bound_version, ensure_ready, take_warning_messages};
pub use task::{
    ContactCost, HealthRule, Progress, RewardTerms, RootKind, Task, TaskSpec, VelocityNoise,
    numpy_sum,
};
pub use transfer::{AlignedState, Aligner};
