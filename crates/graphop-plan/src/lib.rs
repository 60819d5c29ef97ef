//! TD-MPC2-style MPPI planning over graph world models with a per-morphology action
//! dimension (paper Sec. "Model-Based Control with Variable Graphs").
//!
//! - [`model`]: the [`PlanningModel`] trait (encode once, replicate, batched step with
//!   reward, terminal value, policy prior, optional decoder) and [`KnownReward`];
//! - [`config`]: [`MppiConfig`] and its `reference()` preset;
//! - [`mppi`]: the planner [`Mppi`], its warm start and the elite update;
//! - [`known_reward`]: the locomotion rewards on decoded states, for the known-reward
//!   diagnostic;
//! - [`oracle`]: the true simulator as a planning model, for oracle MPPI;
//! - [`point_mass`]: a known-dynamics test environment and its exact model;
//! - [`wm_planner`]: any `graphop_wm::WorldModel` bound to one morphology as a
//!   [`PlanningModel`] ([`WorldModelPlanner`]);
//! - [`wm_parallel`]: the same with the candidates split over model copies on rayon
//!   workers ([`ParallelWorldModelPlanner`]);
//! - [`agent`]: the online loop (replay buffer of segments, seed steps, updates per step,
//!   checkpoints and bit-identical resume) over a [`agent::Learner`];
//! - [`online_agent`]: the TD-MPC2-style [`OnlineAgent`] over a graph world model, trained
//!   with graphop-wm's trainer through [`ReplaySource`];
//! - [`perf`]: the reference planning step on GraphOp-WM as a timed workload, and its
//!   FLOP count;
//! - [`eval`]: episodes under a controller with health termination on, and the return
//!   normalization between random and oracle.
//!
//! The action dimension is read from the model at every call: one planner serves
//! morphologies with different actuator counts in the same process, without padding.

#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod agent;
pub mod config;
pub mod error;
pub mod eval;
pub mod known_reward;
pub mod model;
pub mod mppi;
pub mod online_agent;
pub mod oracle;
pub mod perf;
pub mod point_mass;
pub mod wm_parallel;
pub mod wm_planner;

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
