//! Safe MuJoCo 2.2.2 model/data wrappers and the gymnasium-v5 locomotion environments.
//!
//! Layers, bottom up:
//! - [`runtime`]: the library version check and MuJoCo's error/warning handlers;
//! - [`Model`] (shared, read-only, `Send + Sync`) and [`Data`] (per thread, `Send`): the only
//!   place where `unsafe` meets MuJoCo;
//! - [`task`]: the gymnasium v5 constants and the pure reward/health rules of Hopper,
//!   Walker2d, HalfCheetah, Swimmer and Ant;
//! - [`features`]: per-body and per-joint-edge dynamic features;
//! - [`env`]: the [`Env`] trait and [`LocomotionEnv`];
//! - [`policy`]: exploration policies (uniform, Ornstein–Uhlenbeck, closures);
//! - [`planner`]: a behaviour policy that locomotes (random shooting through the simulator);
//! - [`rollout`]: trajectories, paired rollouts and parallel collection;
//! - [`transfer`]: the aligned pose, a state of one variant carried onto another.
//!
//! No `unsafe` leaves this crate's wrappers.

#![warn(missing_docs)]

pub mod data;
pub mod env;
pub mod error;
pub mod features;
pub mod model;
pub mod planner;
pub mod policy;
pub mod rollout;
pub mod runtime;
pub mod task;
pub mod transfer;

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
pub use planner::{Planner, PlannerSpec};
pub use policy::{NoisePolicy, NoiseSpec, Policy, ReplayPolicy};
pub use rollout::{
    PairedJob, RolloutJob, Trajectory, collect, collect_paired, noise_rollout, paired_rollout,
    rollout, rollout_from, rollout_from_state, rollout_with_planner,
};
pub use task::{
    ContactCost, HealthRule, Progress, RewardTerms, RootKind, Task, TaskSpec, VelocityNoise,
    numpy_sum,
};
pub use transfer::{AlignedState, Aligner};
