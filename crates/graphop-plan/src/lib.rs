//! TD-MPC2-style MPPI planning over graph world models with a per-morphology action
//! dimension (paper Sec. "Model-Based Control with Variable Graphs").
//!
//! The API:
//! - the model interface: [`PlanningModel`] (encode once, replicate, batched step with
//!   reward, terminal value, policy prior, optional decoder) and [`KnownReward`];
//! - the planner: [`Mppi`] with [`MppiConfig`] (and its `reference()` preset), its
//!   [`WarmStart`] and [`Plan`];
//! - models to plan through: [`WorldModelPlanner`] (any `graphop_wm::WorldModel` bound to one
//!   morphology), [`ParallelWorldModelPlanner`] (the same with the candidates split over
//!   model copies on rayon workers), [`SimModel`] (the true simulator, for oracle MPPI) and
//!   [`PointMassModel`] (the exact model of the known-dynamics [`PointMassEnv`]);
//! - the known-reward diagnostic: [`TaskReward`] over a [`DecodedLayout`];
//! - evaluation: [`run_episode`] / [`run_episodes`] under a [`Controller`] with health
//!   termination on, and [`normalized_return`] between random and oracle;
//! - the online loop: [`run_online`] over a [`Learner`] (replay buffer of segments, seed
//!   steps, updates per step, checkpoints and bit-identical resume), and the TD-MPC2-style
//!   [`OnlineAgent`] trained with graphop-wm's trainer through [`ReplaySource`];
//! - [`perf`]: the reference planning step on GraphOp-WM as a timed workload, and its FLOP
//!   count.
//!
//! Errors are [`PlanError`]. The action dimension is read from the model at every call: one
//! planner serves morphologies with different actuator counts in the same process, without
//! padding.

#![warn(missing_docs)]
#![forbid(unsafe_code)]

mod agent;
mod config;
mod error;
mod eval;
mod known_reward;
mod model;
mod mppi;
mod online_agent;
mod oracle;
pub mod perf;
mod point_mass;
mod wm_parallel;
mod wm_planner;

pub use agent::{
    Checkpointing, Learner, OnlineConfig, OnlineReport, ReplayBuffer, Segment, StoredEpisode,
    run_online, run_online_with,
};
pub use config::MppiConfig;
pub use error::{ModelError, PlanError};
pub use eval::{
    Controller, Episode, EvaluationEnv, PlannerController, UniformRandom, mean_return,
    normalized_return, run_episode, run_episodes,
};
pub use known_reward::{DecodedLayout, TaskReward};
pub use model::{Decoded, KnownReward, PlanningModel, Rollout, Transition};
pub use mppi::{ActMode, Mppi, Plan, PlanOptions, Scoring, WarmStart};
pub use online_agent::{
    AgentConfig, MorphologyEnv, OnlineAgent, ReplaySource, StepRecord, observation_batch,
};
pub use oracle::{OracleController, SimModel, SimState, SimStates};
pub use point_mass::{PointMassEnv, PointMassModel, PointMassSpec};
pub use wm_parallel::ParallelWorldModelPlanner;
pub use wm_planner::{TerminalValue, WorldModelPlanner};
