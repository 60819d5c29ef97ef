//! `RustEnv`: one `graphop_sim::LocomotionEnv` behind a mutex, with the reset noise scale
//! as an argument (gymnasium's `reset_noise_scale`) and the step's reward terms in
//! gymnasium's `info` order. The gymnasium `Env` around it lives in `graphop/env.py`.

use std::sync::{Mutex, MutexGuard, PoisonError};

use graphop_sim::{Env, EnvConfig, LocomotionEnv, ResetNoise, Task, VelocityNoise};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::error::{BindingError, Result};

/// A locomotion environment of a task family on one MJCF model, with gymnasium v5 rules.
///
/// Actions are normalized to `[-1, 1]` per actuator; the time limit is left to gymnasium's
/// `TimeLimit` wrapper (this environment never truncates). After a terminating or diverged
/// step, `step` raises until the next reset.
#[pyclass(module = "graphop._graphop", frozen)]
pub struct RustEnv {
    env: Mutex<LocomotionEnv>,
    task: Task,
    qpos0: Vec<f64>,
}

impl RustEnv {
    fn lock(&self) -> MutexGuard<'_, LocomotionEnv> {
        // A poisoned lock only means an earlier call panicked; the state is still whole.
        self.env.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// The gymnasium `info` terms of a step, in gymnasium's key order.
fn info_terms(info: &graphop_sim::StepInfo) -> Vec<(&'static str, f64)> {
    let mut terms = vec![("x_position", info.x_position)];
    if let Some(z) = info.z_distance_from_origin {
        terms.push(("z_distance_from_origin", z));
    }
    terms.push(("x_velocity", info.x_velocity));
    terms.push(("reward_forward", info.reward_forward));
    terms.push(("reward_ctrl", info.reward_ctrl));
    if let Some(s) = info.reward_survive {
        terms.push(("reward_survive", s));
    }
    terms
}

/// What one step returns to Python: observation, reward, terminated, diverged, info terms,
/// qpos, qvel and the names of the MuJoCo warnings that fired.
type StepOut = (
    Vec<f64>,
    f64,
    bool,
    bool,
    Vec<(&'static str, f64)>,
    Vec<f64>,
    Vec<f64>,
    Vec<String>,
);

#[pymethods]
impl RustEnv {
    /// Compiles `mjcf` as a model of `family` (hopper, walker2d or half_cheetah).
    #[new]
    #[pyo3(signature = (family, mjcf, terminate_when_unhealthy = true))]
    fn new(family: &str, mjcf: &str, terminate_when_unhealthy: bool) -> PyResult<RustEnv> {
        let task: Task = family.parse().map_err(BindingError::from)?;
        let config = EnvConfig {
            terminate_when_unhealthy,
            reset_noise: true,
            max_episode_steps: None,
            features: false,
            // gymnasium's default observation.
            contact_forces_in_observation: true,
        };
        let env = LocomotionEnv::from_mjcf(task, mjcf, config).map_err(BindingError::from)?;
        let qpos0 = env.model().qpos0().to_vec();
        Ok(RustEnv {
            env: Mutex::new(env),
            task,
            qpos0,
        })
    }

    /// Starts an episode from `qpos0 + scale·u`, `scale·v` with the task's normalized noise
    /// draws `u`, `v` from `seed` (ChaCha8; `Env::reset(seed)` exactly when `scale` is the
    /// task's default). Returns the observation.
    fn reset(&self, seed: u64, reset_noise_scale: f64) -> PyResult<Vec<f64>> {
        if !(reset_noise_scale.is_finite() && reset_noise_scale >= 0.0) {
            return Err(BindingError::Request(format!(
                "reset_noise_scale must be finite and >= 0, got {reset_noise_scale}"
            ))
            .into());
        }
        let mut env = self.lock();
        let noise = ResetNoise::sample(self.task, self.qpos0.len(), env.model().nv(), seed);
        let qpos: Vec<f64> = self
            .qpos0
            .iter()
            .zip(&noise.qpos)
            .map(|(q0, n)| q0 + reset_noise_scale * n)
            .collect();
        let qvel: Vec<f64> = noise.qvel.iter().map(|n| reset_noise_scale * n).collect();
        let obs = env
            .reset_to_state(&qpos, &qvel)
            .map_err(BindingError::from)?;
        Ok(obs.vector)
    }

    /// Starts an episode from an explicit state (gymnasium's `set_state` after a reset).
    fn reset_to_state(&self, qpos: Vec<f64>, qvel: Vec<f64>) -> PyResult<Vec<f64>> {
        let obs = self
            .lock()
            .reset_to_state(&qpos, &qvel)
            .map_err(BindingError::from)?;
        Ok(obs.vector)
    }

    /// One environment step with a normalized action (the GIL is released meanwhile).
    fn step(&self, py: Python<'_>, action: Vec<f64>) -> PyResult<StepOut> {
        let out = py.detach(|| -> Result<StepOut> {
            let mut env = self.lock();
            let s = env.step(&action)?;
            let data = env.data();
            let warnings = s.warnings.fired().map(|(w, _)| format!("{w:?}")).collect();
            Ok((
                s.observation.vector,
                s.reward,
                s.terminated,
                s.diverged,
                info_terms(&s.info),
                data.qpos().to_vec(),
                data.qvel().to_vec(),
                warnings,
            ))
        })?;
        Ok(out)
    }

    /// The current generalized positions.
    fn qpos(&self) -> Vec<f64> {
        self.lock().data().qpos().to_vec()
    }

    /// The current generalized velocities.
    fn qvel(&self) -> Vec<f64> {
        self.lock().data().qvel().to_vec()
    }

    /// The family name (`hopper`, `walker2d`, `half_cheetah`).
    #[getter]
    fn family(&self) -> &'static str {
        self.task.name()
    }

    /// Number of actuators.
    #[getter]
    fn action_dim(&self) -> usize {
        self.lock().action_dim()
    }

    /// Length of the observation.
    #[getter]
    fn observation_dim(&self) -> usize {
        self.lock().observation_dim()
    }

    /// Seconds of simulated time per step (timestep × frame skip).
    #[getter]
    fn dt(&self) -> f64 {
        self.lock().dt()
    }

    /// The model's reference configuration (gymnasium's `init_qpos`).
    #[getter]
    fn qpos0(&self) -> Vec<f64> {
        self.qpos0.clone()
    }

    /// Each actuator's `[lo, hi]` control range (normalized actions map onto it affinely).
    #[getter]
    fn ctrlrange(&self) -> Vec<[f64; 2]> {
        self.lock().model().actuator_ctrlrange().to_vec()
    }

    /// The task's gymnasium v5 constants (weights, healthy ranges, clip, noise, limit).
    fn spec<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = *self.lock().spec();
        let d = PyDict::new(py);
        d.set_item("frame_skip", s.frame_skip)?;
        d.set_item("forward_reward_weight", s.forward_reward_weight)?;
        d.set_item("ctrl_cost_weight", s.ctrl_cost_weight)?;
        d.set_item("healthy_reward", s.healthy_reward)?;
        d.set_item("healthy_z_range", s.health.map(|h| h.z_range))?;
        d.set_item("healthy_angle_range", s.health.map(|h| h.angle_range))?;
        d.set_item("healthy_state_range", s.health.and_then(|h| h.state_range))?;
        d.set_item("obs_qvel_clip", s.obs_qvel_clip)?;
        d.set_item("reset_noise_scale", s.reset_noise_scale)?;
        let noise = match s.velocity_noise {
            VelocityNoise::Uniform => "uniform",
            VelocityNoise::Gaussian => "gaussian",
        };
        d.set_item("velocity_noise", noise)?;
        d.set_item("max_episode_steps", s.max_episode_steps)?;
        Ok(d)
    }
}
