//! The three locomotion tasks and their gymnasium v5 constants: frame skip, reward weights,
//! healthy ranges, observation clipping, reset noise and episode length.
//!
//! The constants follow gymnasium 1.x (`Hopper-v5`, `Walker2d-v5`, `HalfCheetah-v5`). The
//! reward and health rules are pure functions of the state, so they can be tested on
//! hand-built states without a simulator.

use std::fmt;
use std::str::FromStr;

/// A locomotion task family (the paper's Hopper, Walker2d and HalfCheetah benchmarks).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Task {
    /// One-legged hopper (`Hopper-v5`).
    Hopper,
    /// Planar biped (`Walker2d-v5`).
    Walker2d,
    /// Planar cheetah (`HalfCheetah-v5`).
    HalfCheetah,
}

/// Distribution of the (normalized) velocity reset noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VelocityNoise {
    /// `qvel = scale · U[-1, 1)` (Hopper, Walker2d).
    Uniform,
    /// `qvel = scale · N(0, 1)` (HalfCheetah).
    Gaussian,
}

/// Healthy-state rule of the tasks that can fall (all comparisons strict: `lo < v < hi`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HealthRule {
    /// Range of the torso height `qpos[1]`.
    pub z_range: (f64, f64),
    /// Range of the torso pitch `qpos[2]`.
    pub angle_range: (f64, f64),
    /// Range of every entry of `qpos[2..]` and all of `qvel` (unclipped), when the task
    /// has one (Hopper).
    pub state_range: Option<(f64, f64)>,
}

/// The constants that define a task in gymnasium v5.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskSpec {
    /// Physics steps per environment step.
    pub frame_skip: usize,
    /// Weight of the forward velocity `dx/dt` of the root.
    pub forward_reward_weight: f64,
    /// Weight of the control cost `Σ a²` (on the unclamped normalized action).
    pub ctrl_cost_weight: f64,
    /// Reward per step while healthy (`None` for HalfCheetah, which has no such term).
    pub healthy_reward: Option<f64>,
    /// Healthy rule (`None`: always healthy, HalfCheetah).
    pub health: Option<HealthRule>,
    /// Symmetric clip of `qvel` in the observation (`None`: unclipped).
    pub obs_qvel_clip: Option<f64>,
    /// Scale of the reset noise.
    pub reset_noise_scale: f64,
    /// Distribution of the velocity reset noise.
    pub velocity_noise: VelocityNoise,
    /// Episode length of gymnasium's `TimeLimit`.
    pub max_episode_steps: usize,
}

/// The terms of one step's reward, as gymnasium reports them in `info`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardTerms {
    /// `(x_after - x_before) / dt`.
    pub x_velocity: f64,
    /// `forward_reward_weight · x_velocity`.
    pub forward: f64,
    /// `ctrl_cost_weight · Σ a²` (a positive cost).
    pub ctrl_cost: f64,
    /// The healthy reward paid this step (0 when unhealthy), `None` for HalfCheetah.
    pub survive: Option<f64>,
    /// The reward: `forward + survive - ctrl_cost`, evaluated in gymnasium's order.
    pub total: f64,
}

impl Task {
    /// All tasks.
    pub const ALL: [Task; 3] = [Task::Hopper, Task::Walker2d, Task::HalfCheetah];

    /// The task's name as used on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::Walker2d => "walker2d",
            Task::HalfCheetah => "half_cheetah",
        }
    }

    /// The gymnasium v5 constants of the task.
    pub fn spec(self) -> TaskSpec {
        match self {
            Task::Hopper => TaskSpec {
                frame_skip: 4,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-3,
                healthy_reward: Some(1.0),
                health: Some(HealthRule {
                    z_range: (0.7, f64::INFINITY),
                    angle_range: (-0.2, 0.2),
                    state_range: Some((-100.0, 100.0)),
                }),
                obs_qvel_clip: Some(10.0),
                reset_noise_scale: 5e-3,
                velocity_noise: VelocityNoise::Uniform,
                max_episode_steps: 1000,
            },
            Task::Walker2d => TaskSpec {
                frame_skip: 4,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-3,
                healthy_reward: Some(1.0),
                health: Some(HealthRule {
                    z_range: (0.8, 2.0),
                    angle_range: (-1.0, 1.0),
                    state_range: None,
                }),
                obs_qvel_clip: Some(10.0),
                reset_noise_scale: 5e-3,
                velocity_noise: VelocityNoise::Uniform,
                max_episode_steps: 1000,
            },
            Task::HalfCheetah => TaskSpec {
                frame_skip: 5,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 0.1,
                healthy_reward: None,
                health: None,
                obs_qvel_clip: None,
                reset_noise_scale: 0.1,
                velocity_noise: VelocityNoise::Gaussian,
                max_episode_steps: 1000,
            },
        }
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A task name that is not one of `hopper`, `walker2d`, `half_cheetah`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown task {0:?}: expected hopper, walker2d or half_cheetah")]
pub struct UnknownTask(pub String);

impl FromStr for Task {
    type Err = UnknownTask;
    fn from_str(s: &str) -> Result<Task, UnknownTask> {
        match s {
            "hopper" => Ok(Task::Hopper),
            "walker2d" => Ok(Task::Walker2d),
            "half_cheetah" | "halfcheetah" | "cheetah" => Ok(Task::HalfCheetah),
            other => Err(UnknownTask(other.to_owned())),
        }
    }
}

/// `lo < v < hi`.
fn strictly_inside(v: f64, (lo, hi): (f64, f64)) -> bool {
    lo < v && v < hi
}

impl TaskSpec {
    /// gymnasium's `is_healthy` on a full state (`qpos` including the root x). Always true
    /// for a task without a health rule. NaN anywhere in the tested entries is unhealthy.
    pub fn is_healthy(&self, qpos: &[f64], qvel: &[f64]) -> bool {
        let Some(rule) = self.health else {
            return true;
        };
        let (Some(&z), Some(&angle)) = (qpos.get(1), qpos.get(2)) else {
            return false;
        };
        let state_ok = rule.state_range.is_none_or(|range| {
            qpos[2..]
                .iter()
                .chain(qvel)
                .all(|&v| strictly_inside(v, range))
        });
        state_ok && strictly_inside(z, rule.z_range) && strictly_inside(angle, rule.angle_range)
    }

    /// The reward of one environment step from the root x before and after it, the
    /// environment time step, the (unclamped) normalized action and the healthy flag of the
    /// new state. Sums and products are evaluated in gymnasium's order, so the result is
    /// bit-identical to it.
    pub fn reward(
        &self,
        x_before: f64,
        x_after: f64,
        dt: f64,
        action: &[f64],
        healthy: bool,
    ) -> RewardTerms {
        let x_velocity = (x_after - x_before) / dt;
        let forward = self.forward_reward_weight * x_velocity;
        let sum_sq = action.iter().fold(0.0, |acc, a| acc + a * a);
        let ctrl_cost = self.ctrl_cost_weight * sum_sq;
        let survive = self.healthy_reward.map(|r| if healthy { r } else { 0.0 });
        let total = match survive {
            Some(s) => (forward + s) - ctrl_cost,
            None => forward - ctrl_cost,
        };
        RewardTerms {
            x_velocity,
            forward,
            ctrl_cost,
            survive,
            total,
        }
    }

    /// Whether the episode terminates in this state (never for a task without a health
    /// rule, or when health termination is switched off).
    pub fn terminated(&self, healthy: bool, terminate_when_unhealthy: bool) -> bool {
        self.health.is_some() && terminate_when_unhealthy && !healthy
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hopper_state() -> (Vec<f64>, Vec<f64>) {
        (vec![0.3, 1.25, 0.0, -0.1, -0.2, 0.1], vec![0.5; 6])
    }

    #[test]
    fn hopper_health_is_strict_on_every_bound() {
        let spec = Task::Hopper.spec();
        let (mut q, mut v) = hopper_state();
        assert!(spec.is_healthy(&q, &v));
        q[1] = 0.7; // z exactly at the bound: unhealthy
        assert!(!spec.is_healthy(&q, &v));
        q[1] = 0.7000001;
        assert!(spec.is_healthy(&q, &v));
        q[2] = 0.2; // angle at the bound
        assert!(!spec.is_healthy(&q, &v));
        q[2] = -0.19999;
        assert!(spec.is_healthy(&q, &v));
        v[4] = 100.0; // state range applies to unclipped qvel
        assert!(!spec.is_healthy(&q, &v));
        v[4] = 99.9;
        q[5] = -100.0; // and to qpos[2..]
        assert!(!spec.is_healthy(&q, &v));
        q[5] = 0.0;
        q[0] = 1e6; // the root x is not part of the state range
        assert!(spec.is_healthy(&q, &v));
        q[1] = f64::INFINITY; // z < inf is strict
        assert!(!spec.is_healthy(&q, &v));
        q[1] = f64::NAN;
        assert!(!spec.is_healthy(&q, &v));
    }

    #[test]
    fn walker_health_has_an_upper_height_and_no_state_range() {
        let spec = Task::Walker2d.spec();
        let q = |z: f64, a: f64| vec![0.0, z, a, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let v = vec![500.0; 9];
        assert!(spec.is_healthy(&q(1.25, 0.0), &v));
        assert!(!spec.is_healthy(&q(0.8, 0.0), &v));
        assert!(!spec.is_healthy(&q(2.0, 0.0), &v));
        assert!(spec.is_healthy(&q(1.999, 0.999), &v));
        assert!(!spec.is_healthy(&q(1.5, -1.0), &v));
    }

    #[test]
    fn cheetah_is_always_healthy_and_never_terminates() {
        let spec = Task::HalfCheetah.spec();
        assert!(spec.is_healthy(&[0.0, -5.0, 9.0], &[1e9]));
        assert!(!spec.terminated(false, true));
    }

    #[test]
    fn termination_follows_health_and_the_switch() {
        let spec = Task::Hopper.spec();
        assert!(spec.terminated(false, true));
        assert!(!spec.terminated(true, true));
        assert!(!spec.terminated(false, false));
    }

    #[test]
    fn hopper_reward_terms_by_hand() {
        let spec = Task::Hopper.spec();
        let r = spec.reward(0.1, 0.108, 0.008, &[1.0, -0.5, 0.5], true);
        assert!((r.x_velocity - 1.0).abs() < 1e-12);
        assert_eq!(r.ctrl_cost, 1e-3 * 1.5);
        assert_eq!(r.survive, Some(1.0));
        assert_eq!(r.total, (r.forward + 1.0) - 1.5e-3);
        // v5: no healthy reward on an unhealthy step.
        let u = spec.reward(0.1, 0.108, 0.008, &[1.0, -0.5, 0.5], false);
        assert_eq!(u.survive, Some(0.0));
        assert_eq!(u.total, u.forward - 1.5e-3);
    }

    #[test]
    fn cheetah_reward_has_no_survive_term_and_a_heavier_ctrl_cost() {
        let spec = Task::HalfCheetah.spec();
        let r = spec.reward(0.0, 0.1, 0.05, &[1.0; 6], true);
        assert_eq!(r.survive, None);
        assert!((r.forward - 2.0).abs() < 1e-12);
        assert!((r.ctrl_cost - 0.6).abs() < 1e-15);
        assert_eq!(r.total, r.forward - r.ctrl_cost);
    }

    #[test]
    fn task_names_round_trip() {
        for t in Task::ALL {
            assert_eq!(t.name().parse::<Task>(), Ok(t));
        }
        assert!("ant".parse::<Task>().is_err());
    }
}
