//! The locomotion tasks and their gymnasium v5 constants: root joints, frame skip, reward
//! weights, contact cost, healthy ranges, observation layout, reset noise and episode length.

use std::fmt;
use std::str::FromStr;

use crate::error::SimError;

/// A locomotion task family (the paper's Hopper, Walker2d and HalfCheetah benchmarks, and
/// gymnasium's Swimmer and Ant).
///
/// The constants follow gymnasium 1.x (`Hopper-v5`, `Walker2d-v5`, `HalfCheetah-v5`,
/// `Swimmer-v5`, `Ant-v5`). The reward and health rules are pure functions of the state, so
/// they can be tested on hand-built states without a simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Task {
    /// One-legged hopper (`Hopper-v5`).
    Hopper,
    /// Planar biped (`Walker2d-v5`).
    Walker2d,
    /// Planar cheetah (`HalfCheetah-v5`).
    HalfCheetah,
    /// Three-link swimmer in a viscous fluid, moving in the horizontal plane (`Swimmer-v5`).
    Swimmer,
    /// Quadruped on a free root joint (`Ant-v5`).
    Ant,
}

/// How the root body moves: which joints the model must start with and where its position
/// sits in `qpos`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RootKind {
    /// A vertical plane: rootx (slide), rootz (slide), rooty (hinge) at `qpos[0..3]`; the
    /// observation drops `qpos[0]` (Hopper, Walker2d, HalfCheetah).
    PlanarXz,
    /// The horizontal plane: slide x, slide y, hinge z at `qpos[0..3]`; the observation drops
    /// `qpos[0..2]` (Swimmer).
    PlanarXy,
    /// One free joint: `qpos[0..7]` = position and unit quaternion (w x y z), `qvel[0..6]` =
    /// linear and angular velocity; the observation drops `qpos[0..2]` (Ant).
    Free,
}

impl RootKind {
    /// Number of leading `qpos` entries the observation leaves out (the root's horizontal
    /// position).
    pub fn excluded_qpos(self) -> usize {
        match self {
            RootKind::PlanarXz => 1,
            RootKind::PlanarXy | RootKind::Free => 2,
        }
    }

    /// The root's entries of the observation: `(qpos entries after the excluded ones, qvel
    /// entries)` — planar xz (z, pitch; 3), planar xy (yaw; 3), free (z, quaternion; 6).
    pub fn observed_root(self) -> (usize, usize) {
        match self {
            RootKind::PlanarXz | RootKind::PlanarXy => (3 - self.excluded_qpos(), 3),
            RootKind::Free => (7 - self.excluded_qpos(), 6),
        }
    }
}

/// Where the forward progress `x` of the reward is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// `qpos[0]`, the root's x coordinate (Hopper, Walker2d, HalfCheetah, Swimmer).
    RootCoordinate,
    /// `xpos[body]` of one body (gymnasium's `main_body`; Ant: body 1, the torso) as MuJoCo
    /// leaves it after the step's last `mj_step`, i.e. from the kinematics of that step's
    /// last integrator stage, exactly as gymnasium reads `data.body(main_body).xpos`.
    BodyFrame(usize),
}

/// The contact cost of Ant-v5: `weight · Σ clip(cfrc_ext, lo, hi)²` over every body's
/// external force (the world's row included), from `mj_rnePostConstraint` after the step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactCost {
    /// `contact_cost_weight`.
    pub weight: f64,
    /// `contact_force_range`, the clip of every `cfrc_ext` entry.
    pub force_range: (f64, f64),
    /// Whether the clipped `cfrc_ext` of every body but the world ends the observation
    /// (`include_cfrc_ext_in_observation`, on by default).
    pub in_observation: bool,
}

/// Distribution of the (normalized) velocity reset noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VelocityNoise {
    /// `qvel = scale · U[-1, 1)` (Hopper, Walker2d).
    Uniform,
    /// `qvel = scale · N(0, 1)` (HalfCheetah).
    Gaussian,
}

/// Healthy-state rule of the tasks that can fall. Hopper and Walker2d compare strictly
/// (`lo < v < hi`); Ant compares inclusively (`lo ≤ z ≤ hi`) and also requires the whole
/// state to be finite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HealthRule {
    /// Index of the torso height in `qpos` (1 for the planar tasks, 2 for Ant).
    pub z_index: usize,
    /// Range of the torso height `qpos[z_index]`.
    pub z_range: (f64, f64),
    /// Range of the torso pitch `qpos[2]` (Hopper, Walker2d; `None`: not tested).
    pub angle_range: Option<(f64, f64)>,
    /// Range of every entry of `qpos[2..]` and all of `qvel` (unclipped), when the task
    /// has one (Hopper).
    pub state_range: Option<(f64, f64)>,
    /// `lo ≤ v ≤ hi` instead of `lo < v < hi` (Ant).
    pub inclusive: bool,
    /// Every entry of `qpos` and `qvel` must be finite (Ant's `np.isfinite(state).all()`).
    pub finite_state: bool,
}

/// The constants that define a task in gymnasium v5.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskSpec {
    /// The root joints.
    pub root: RootKind,
    /// Where the forward progress is read.
    pub progress: Progress,
    /// Physics steps per environment step.
    pub frame_skip: usize,
    /// Weight of the forward velocity `dx/dt` of the root.
    pub forward_reward_weight: f64,
    /// Weight of the control cost `Σ a²` (on the unclamped normalized action).
    pub ctrl_cost_weight: f64,
    /// The contact cost (`None`: no such term; Ant only).
    pub contact_cost: Option<ContactCost>,
    /// Reward per step while healthy (`None` for HalfCheetah and Swimmer, which have no such
    /// term).
    pub healthy_reward: Option<f64>,
    /// Healthy rule (`None`: always healthy, HalfCheetah and Swimmer).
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
    /// `ctrl_cost_weight · Σ a²` (a positive cost), summed in numpy's order.
    pub ctrl_cost: f64,
    /// The contact cost (a positive cost), `None` for the tasks without one.
    pub contact_cost: Option<f64>,
    /// The healthy reward paid this step (0 when unhealthy), `None` for HalfCheetah and
    /// Swimmer.
    pub survive: Option<f64>,
    /// The reward: `(forward + survive) - (ctrl_cost + contact_cost)` with the absent terms
    /// left out, evaluated in gymnasium's order.
    pub total: f64,
}

impl Task {
    /// All tasks.
    pub const ALL: [Task; 5] = [
        Task::Hopper,
        Task::Walker2d,
        Task::HalfCheetah,
        Task::Swimmer,
        Task::Ant,
    ];

    /// The planar tasks (rootx, rootz, rooty): the paper's three benchmark families.
    pub const PLANAR: [Task; 3] = [Task::Hopper, Task::Walker2d, Task::HalfCheetah];

    /// The task's name as used on the command line and in file names.
    pub fn name(self) -> &'static str {
        match self {
            Task::Hopper => "hopper",
            Task::Walker2d => "walker2d",
            Task::HalfCheetah => "half_cheetah",
            Task::Swimmer => "swimmer",
            Task::Ant => "ant",
        }
    }

    /// The gymnasium v5 constants of the task.
    pub fn spec(self) -> TaskSpec {
        match self {
            Task::Hopper => TaskSpec {
                root: RootKind::PlanarXz,
                progress: Progress::RootCoordinate,
                frame_skip: 4,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-3,
                contact_cost: None,
                healthy_reward: Some(1.0),
                health: Some(HealthRule {
                    z_index: 1,
                    z_range: (0.7, f64::INFINITY),
                    angle_range: Some((-0.2, 0.2)),
                    state_range: Some((-100.0, 100.0)),
                    inclusive: false,
                    finite_state: false,
                }),
                obs_qvel_clip: Some(10.0),
                reset_noise_scale: 5e-3,
                velocity_noise: VelocityNoise::Uniform,
                max_episode_steps: 1000,
            },
            Task::Walker2d => TaskSpec {
                root: RootKind::PlanarXz,
                progress: Progress::RootCoordinate,
                frame_skip: 4,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-3,
                contact_cost: None,
                healthy_reward: Some(1.0),
                health: Some(HealthRule {
                    z_index: 1,
                    z_range: (0.8, 2.0),
                    angle_range: Some((-1.0, 1.0)),
                    state_range: None,
                    inclusive: false,
                    finite_state: false,
                }),
                obs_qvel_clip: Some(10.0),
                reset_noise_scale: 5e-3,
                velocity_noise: VelocityNoise::Uniform,
                max_episode_steps: 1000,
            },
            Task::HalfCheetah => TaskSpec {
                root: RootKind::PlanarXz,
                progress: Progress::RootCoordinate,
                frame_skip: 5,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 0.1,
                contact_cost: None,
                healthy_reward: None,
                health: None,
                obs_qvel_clip: None,
                reset_noise_scale: 0.1,
                velocity_noise: VelocityNoise::Gaussian,
                max_episode_steps: 1000,
            },
            Task::Swimmer => TaskSpec {
                root: RootKind::PlanarXy,
                progress: Progress::RootCoordinate,
                frame_skip: 4,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-4,
                contact_cost: None,
                healthy_reward: None,
                health: None,
                obs_qvel_clip: None,
                reset_noise_scale: 0.1,
                velocity_noise: VelocityNoise::Uniform,
                max_episode_steps: 1000,
            },
            Task::Ant => TaskSpec {
                root: RootKind::Free,
                progress: Progress::BodyFrame(1),
                frame_skip: 5,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 0.5,
                contact_cost: Some(ContactCost {
                    weight: 5e-4,
                    force_range: (-1.0, 1.0),
                    in_observation: true,
                }),
                healthy_reward: Some(1.0),
                health: Some(HealthRule {
                    z_index: 2,
                    z_range: (0.2, 1.0),
                    angle_range: None,
                    state_range: None,
                    inclusive: true,
                    finite_state: true,
                }),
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

impl FromStr for Task {
    type Err = SimError;
    /// The task of a name (`half_cheetah` also as `halfcheetah` or `cheetah`);
    /// [`SimError::UnknownTask`] for any other name.
    fn from_str(s: &str) -> Result<Task, SimError> {
        match s {
            "hopper" => Ok(Task::Hopper),
            "walker2d" => Ok(Task::Walker2d),
            "half_cheetah" | "halfcheetah" | "cheetah" => Ok(Task::HalfCheetah),
            "swimmer" => Ok(Task::Swimmer),
            "ant" => Ok(Task::Ant),
            other => Err(SimError::UnknownTask(other.to_owned())),
        }
    }
}

/// `lo < v < hi`.
fn strictly_inside(v: f64, (lo, hi): (f64, f64)) -> bool {
    lo < v && v < hi
}

/// `lo ≤ v ≤ hi`.
fn inside(v: f64, (lo, hi): (f64, f64)) -> bool {
    lo <= v && v <= hi
}

/// numpy's `np.sum` of `n` float64 values `term(0), …, term(n - 1)` in numpy's own order
/// (`pairwise_sum` of its reduction loop): sequential below 8 values; up to 128 values eight
/// running sums over the blocks of eight, combined as `((r0 + r1) + (r2 + r3)) + ((r4 + r5) +
/// (r6 + r7))`, then the rest added one by one; above 128 the two halves (the first a
/// multiple of 8 long) summed recursively. Below 8 values this is the sequential sum.
pub fn numpy_sum(n: usize, term: &impl Fn(usize) -> f64) -> f64 {
    pairwise(0, n, term)
}

fn pairwise(start: usize, n: usize, term: &impl Fn(usize) -> f64) -> f64 {
    if n < 8 {
        (start..start + n).fold(0.0, |acc, i| acc + term(i))
    } else if n <= 128 {
        let mut r = [0.0; 8];
        for (j, r) in r.iter_mut().enumerate() {
            *r = term(start + j);
        }
        let blocks_end = n - n % 8;
        for i in (8..blocks_end).step_by(8) {
            for (j, r) in r.iter_mut().enumerate() {
                *r += term(start + i + j);
            }
        }
        let head = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        (blocks_end..n).fold(head, |acc, i| acc + term(start + i))
    } else {
        let half = n / 2;
        let half = half - half % 8;
        pairwise(start, half, term) + pairwise(start + half, n - half, term)
    }
}

impl HealthRule {
    fn within(&self, v: f64, range: (f64, f64)) -> bool {
        if self.inclusive {
            inside(v, range)
        } else {
            strictly_inside(v, range)
        }
    }
}

impl TaskSpec {
    /// gymnasium's `is_healthy` on a full state (`qpos` including the root position).
    /// Always true for a task without a health rule. NaN anywhere in the tested entries is
    /// unhealthy.
    pub fn is_healthy(&self, qpos: &[f64], qvel: &[f64]) -> bool {
        let Some(rule) = self.health else {
            return true;
        };
        let Some(&z) = qpos.get(rule.z_index) else {
            return false;
        };
        let angle_ok = match rule.angle_range {
            Some(range) => qpos.get(2).is_some_and(|&a| rule.within(a, range)),
            None => true,
        };
        let state_ok = rule.state_range.is_none_or(|range| {
            qpos.iter()
                .skip(2)
                .chain(qvel)
                .all(|&v| strictly_inside(v, range))
        });
        let finite_ok = !rule.finite_state || qpos.iter().chain(qvel).all(|v| v.is_finite());
        finite_ok && state_ok && rule.within(z, rule.z_range) && angle_ok
    }

    /// The reward of one environment step from the root x before and after it, the
    /// environment time step, the (unclamped) normalized action and the healthy flag of the
    /// new state, without a contact cost ([`TaskSpec::reward_terms`] with `None`).
    pub fn reward(
        &self,
        x_before: f64,
        x_after: f64,
        dt: f64,
        action: &[f64],
        healthy: bool,
    ) -> RewardTerms {
        self.reward_terms(x_before, x_after, dt, action, healthy, None)
    }

    /// The reward of one environment step: `forward = w_f · (x_after − x_before) / dt`,
    /// `ctrl = w_c · Σ a²`, and `(forward + survive) − (ctrl + contact)` with the absent
    /// terms left out. Sums and products are evaluated in gymnasium's order (numpy's sum
    /// order, [`numpy_sum`]), so the result is bit-identical to it.
    pub fn reward_terms(
        &self,
        x_before: f64,
        x_after: f64,
        dt: f64,
        action: &[f64],
        healthy: bool,
        contact_cost: Option<f64>,
    ) -> RewardTerms {
        let x_velocity = (x_after - x_before) / dt;
        let forward = self.forward_reward_weight * x_velocity;
        let sum_sq = numpy_sum(action.len(), &|i| action[i] * action[i]);
        let ctrl_cost = self.ctrl_cost_weight * sum_sq;
        let survive = self.healthy_reward.map(|r| if healthy { r } else { 0.0 });
        let gain = match survive {
            Some(s) => forward + s,
            None => forward,
        };
        let total = match contact_cost {
            Some(c) => gain - (ctrl_cost + c),
            None => gain - ctrl_cost,
        };
        RewardTerms {
            x_velocity,
            forward,
            ctrl_cost,
            contact_cost,
            survive,
            total,
        }
    }

    /// Ant's contact cost `w · Σ clip(cfrc_ext, lo, hi)²` over every body's row (the world
    /// included), summed in numpy's order; `None` for a task without one.
    pub fn contact_cost(&self, cfrc_ext: &[[f64; 6]]) -> Option<f64> {
        let cost = self.contact_cost?;
        let (lo, hi) = cost.force_range;
        let sum = numpy_sum(cfrc_ext.len() * 6, &|i| {
            let f = cfrc_ext[i / 6][i % 6].clamp(lo, hi);
            f * f
        });
        Some(cost.weight * sum)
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
    fn observed_root_columns_per_root_kind() {
        assert_eq!(RootKind::PlanarXz.observed_root(), (2, 3));
        assert_eq!(RootKind::PlanarXy.observed_root(), (1, 3));
        assert_eq!(RootKind::Free.observed_root(), (5, 6));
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
    fn numpy_sum_is_numpy_pairwise_order() {
        // 1e16 + 1 + 1 + ...: the order of the additions decides what survives rounding.
        let v = [1e16, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let sequential = v.iter().fold(0.0, |acc, x| acc + x);
        assert_eq!(sequential, 1e16);
        // numpy: ((1e16 + 1) + (1 + 1)) + ((1 + 1) + (1 + 1)) = 1e16 + 6, then + 1 (ties to
        // even); `np.sum` of these 9 values prints 1.0000000000000008e+16.
        assert_eq!(numpy_sum(9, &|i| v[i]), 1.0000000000000008e16);
        // Below 8 values it is the sequential sum.
        assert_eq!(numpy_sum(7, &|i| v[i]), sequential);
        // Above 128 values: two halves; 130 ones sum exactly either way.
        assert_eq!(numpy_sum(130, &|_| 1.0), 130.0);
        assert_eq!(numpy_sum(0, &|_| 1.0), 0.0);
    }

    #[test]
    fn ant_health_is_inclusive_on_qpos2_and_needs_a_finite_state() {
        let spec = Task::Ant.spec();
        let mut q = vec![0.0; 15];
        q[3] = 1.0;
        let mut v = vec![0.0; 14];
        for (z, want) in [
            (0.2, true),
            (1.0, true),
            (0.55, true),
            (0.19, false),
            (1.01, false),
        ] {
            q[2] = z;
            assert_eq!(spec.is_healthy(&q, &v), want, "z = {z}");
        }
        q[2] = 0.5;
        q[1] = 1e9; // no state range: large coordinates are healthy
        assert!(spec.is_healthy(&q, &v));
        v[13] = f64::INFINITY;
        assert!(!spec.is_healthy(&q, &v));
        v[13] = 0.0;
        q[7] = f64::NAN;
        assert!(!spec.is_healthy(&q, &v));
    }

    #[test]
    fn ant_reward_has_the_contact_cost_in_gymnasiums_order() {
        let spec = Task::Ant.spec();
        let mut f = vec![[0.0; 6]; 14];
        f[0] = [5.0, 0.0, 0.0, 0.0, 0.0, 0.0]; // the world row counts too, clipped to 1
        f[3] = [-0.5, 0.25, 0.0, 0.0, 0.0, -3.0];
        let c = spec.contact_cost(&f).unwrap();
        assert_eq!(c, 5e-4 * (1.0 + 0.25 + 0.0625 + 1.0));
        let r = spec.reward_terms(0.0, 0.05, 0.05, &[0.5; 8], true, Some(c));
        assert_eq!(r.ctrl_cost, 0.5 * 2.0);
        assert_eq!(r.survive, Some(1.0));
        assert_eq!(r.total, (r.forward + 1.0) - (r.ctrl_cost + c));
        assert_eq!(Task::Swimmer.spec().contact_cost(&f), None);
    }

    #[test]
    fn swimmer_is_always_healthy_with_a_light_ctrl_cost() {
        let spec = Task::Swimmer.spec();
        assert!(spec.is_healthy(&[0.0, 0.0, 9.0, 1e3, -1e3], &[1e9; 5]));
        assert!(!spec.terminated(false, true));
        let r = spec.reward(0.0, 0.04, 0.04, &[1.0, -1.0], true);
        assert_eq!(r.ctrl_cost, 2e-4);
        assert_eq!(r.total, r.forward - 2e-4);
        assert_eq!(spec.root.excluded_qpos(), 2);
    }

    #[test]
    fn task_names_round_trip() {
        for t in Task::ALL {
            assert_eq!(t.name().parse::<Task>().ok(), Some(t));
        }
        assert!("humanoid".parse::<Task>().is_err());
    }
}
