//! The locomotion tasks' known rewards over decoded physical quantities, for the
//! known-reward diagnostic (paper Sec. "Reward, Value, and Variable-Action Heads": "known
//! MuJoCo reward functions can be evaluated directly from predicted physical quantities,
//! isolating transition quality from reward-model error").
//!
//! gymnasium's reward of a step is `w_f·(x' − x)/dt + healthy(s')·r_h − w_c·‖a‖²`
//! ([`graphop_sim::TaskSpec::reward`]). From a decoded full state (`qpos ++ qvel`, as the
//! oracle decodes) it is evaluated exactly. From a decoded gymnasium observation
//! (`qpos[1..] ++ qvel`, as a world model's observation head predicts it) the root x is not
//! observed, so the forward term uses the trapezoidal mean `(v + v')/2` of the root velocity
//! `qvel[0]` before and after the step instead of the exact mean velocity (within a few
//! hundredths for Hopper and Walker2d, but up to about 0.6 for HalfCheetah, whose root
//! velocity swings within a step), and the health rule is
//! applied to the decoded state with x = 0 (the rule does not read x).

use crate::model::KnownReward;
use graphop_sim::{Task, TaskSpec};

/// The layout of a decoded state.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodedLayout {
    /// `qpos ++ qvel` (nq + nv values, root x first).
    FullState,
    /// gymnasium's observation `qpos[1..] ++ qvel` (nq − 1 + nv values).
    GymObservation,
}

/// A task's reward and termination rule on decoded states.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskReward {
    spec: TaskSpec,
    dt: f64,
    nq: usize,
    layout: DecodedLayout,
    terminate_when_unhealthy: bool,
}

impl TaskReward {
    /// The reward of `task` for a model with `nq` generalized coordinates, an environment
    /// step of `dt` seconds, and decoded states laid out as `layout`; with
    /// `terminate_when_unhealthy` the health rule also decides termination.
    pub fn new(
        task: Task,
        nq: usize,
        dt: f64,
        layout: DecodedLayout,
        terminate_when_unhealthy: bool,
    ) -> TaskReward {
        TaskReward {
            spec: task.spec(),
            dt,
            nq,
            layout,
            terminate_when_unhealthy,
        }
    }

    /// `(qpos, qvel)` of a decoded state (x = 0 for the observation layout).
    fn state(&self, decoded: &[f32]) -> (Vec<f64>, Vec<f64>) {
        let wide = |s: &[f32]| s.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        match self.layout {
            DecodedLayout::FullState => (wide(&decoded[..self.nq]), wide(&decoded[self.nq..])),
            DecodedLayout::GymObservation => {
                let mut qpos = vec![0.0];
                qpos.extend(wide(&decoded[..self.nq - 1]));
                (qpos, wide(&decoded[self.nq - 1..]))
            }
        }
    }
}

impl KnownReward for TaskReward {
    fn reward(&self, before: &[f32], after: &[f32], action: &[f32]) -> f32 {
        let (qpos, qvel) = self.state(after);
        let action: Vec<f64> = action.iter().map(|&a| f64::from(a)).collect();
        let healthy = self.spec.is_healthy(&qpos, &qvel);
        let (x_before, x_after) = match self.layout {
            DecodedLayout::FullState => (f64::from(before[0]), qpos[0]),
            DecodedLayout::GymObservation => {
                let v_before = f64::from(before[self.nq - 1]);
                (0.0, 0.5 * (v_before + qvel[0]) * self.dt)
            }
        };
        self.spec
            .reward(x_before, x_after, self.dt, &action, healthy)
            .total as f32
    }

    fn terminated(&self, after: &[f32]) -> Option<bool> {
        let (qpos, qvel) = self.state(after);
        let healthy = self.spec.is_healthy(&qpos, &qvel);
        Some(self.spec.terminated(healthy, self.terminate_when_unhealthy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::PlanningModel;
    use crate::oracle::{SimModel, SimState};
    use graphop_sim::{Env, EnvConfig, LocomotionEnv};

    fn env(task: Task) -> LocomotionEnv {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data/models")
            .join(format!("{}.xml", task.name()));
        let xml = std::fs::read_to_string(path).unwrap();
        LocomotionEnv::from_mjcf(task, &xml, EnvConfig::gymnasium(task)).unwrap()
    }

    fn full_state(model: &mut SimModel, e: &LocomotionEnv) -> Vec<f32> {
        let z = model.encode(&SimState::of(e)).unwrap();
        model.decode(&z).unwrap().unwrap().values
    }

    fn wide(a: &[f32]) -> Vec<f64> {
        a.iter().map(|&x| f64::from(x)).collect()
    }

    fn narrow(a: &[f64]) -> Vec<f32> {
        a.iter().map(|&x| x as f32).collect()
    }

    #[test]
    fn both_layouts_reproduce_the_simulator_reward_and_termination() {
        for task in Task::PLANAR {
            let mut e = env(task);
            e.reset(3);
            let nq = e.model().nq();
            let full = TaskReward::new(task, nq, e.dt(), DecodedLayout::FullState, true);
            let gym = TaskReward::new(task, nq, e.dt(), DecodedLayout::GymObservation, true);
            let mut model = SimModel::with_workers(&e, 1).unwrap();
            let mut before_full = full_state(&mut model, &e);
            let mut before_obs = narrow(&e.observation().vector);
            let mut worst_gym = 0.0f64;
            for t in 0..15 {
                let a: Vec<f32> = (0..e.action_dim())
                    .map(|j| ((t * 7 + j * 3) % 11) as f32 / 5.0 - 1.0)
                    .collect();
                let step = e.step(&wide(&a)).unwrap();
                let after_full = full_state(&mut model, &e);
                let r = full.reward(&before_full, &after_full, &a);
                // f32 decoding of x limits the forward term's accuracy to about 1e-4 here.
                assert!(
                    (f64::from(r) - step.reward).abs() < 1e-3,
                    "{task} t {t}: {r} vs {}",
                    step.reward
                );
                assert_eq!(full.terminated(&after_full), Some(step.terminated));
                let after_obs = narrow(&step.observation.vector);
                let rg = gym.reward(&before_obs, &after_obs, &a);
                worst_gym = worst_gym.max((f64::from(rg) - step.reward).abs());
                assert_eq!(gym.terminated(&after_obs), Some(step.terminated));
                before_full = after_full;
                before_obs = after_obs;
                if step.done() {
                    break;
                }
            }
            // The trapezoidal velocity instead of the exact mean over the step: close, not exact.
            eprintln!("{task}: largest reward gap of the observation layout {worst_gym}");
            // HalfCheetah's root velocity swings most within a step (measured 0.60 here).
            let bound = if task == Task::HalfCheetah { 1.0 } else { 0.05 };
            assert!(worst_gym < bound, "{task}: {worst_gym}");
        }
    }
}
