//! The locomotion tasks' known rewards over decoded physical quantities.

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
///
/// The locomotion tasks' known rewards over decoded physical quantities, for the
/// known-reward diagnostic (paper Sec. "Reward, Value, and Variable-Action Heads": "known
/// MuJoCo reward functions can be evaluated directly from predicted physical quantities,
/// isolating transition quality from reward-model error").
///
/// gymnasium's reward of a step is `w_f·(x' − x)/dt + healthy(s')·r_h − w_c·‖a‖²`
/// ([`graphop_sim::TaskSpec::reward`]). From a decoded full state (`qpos ++ qvel`, as the
/// oracle decodes) it is evaluated exactly. From a decoded gymnasium observation
/// (`qpos[1..] ++ qvel`, as a world model's observation head predicts it) the root x is not
/// observed, so the forward term uses the trapezoidal mean `(v + v')/2` of the root velocity
/// `qvel[0]` before and after the step instead of the exact mean velocity (within a few
/// hundredths for Hopper and Walker2d, but up to about 0.6 for HalfCheetah, whose root
/// velocity swings within a step), and the health rule is
/// applied to the decoded state with x = 0 (the rule does not read x).
///
/// The observation leaves out the root's horizontal position: `qpos[0]` for the planar xz
/// robots, `qpos[0..2]` for Swimmer and Ant (their excluded entries are 0 in the decoded
/// state; no rule reads them). Ant's contact cost `w·Σ clip(cfrc_ext)²` needs the external
/// contact forces: from the observation layout it is read from the observation's clipped
/// `cfrc_ext[1..]` tail (the world's row is zero; the sum is not in numpy's order, so equal
/// to gymnasium's within rounding); a full state `qpos ++ qvel` does not determine them, so
/// the known reward from a full state leaves the contact cost out (it is not estimated).
/// The benchmark's Ant observation has no contact forces (its models decode root and joint
/// coordinates, `qpos[2..] ++ qvel`, 27 values): from it the known reward also leaves the
/// contact cost out, a term of at most `5e-4 · 78 = 0.039` per step (each clipped force
/// squared is at most 1), so the known reward of such a state is an upper bound of
/// gymnasium's by at most that much, besides the trapezoidal forward term.
/// Ant's forward progress is the torso's `xpos`, which for its free root is `qpos[0..3]` at
/// the step's last integrator stage; the full-state layout reads `qpos[0]` after the step.
#[derive(Clone, Debug, PartialEq)]
pub struct TaskReward {
    spec: TaskSpec,
    dt: f64,
    nq: usize,
    nv: usize,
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
        let spec = task.spec();
        // A free root has 7 coordinates and 6 velocities; the tasks have no ball joints.
        let nv = match spec.root {
            graphop_sim::RootKind::Free => nq.saturating_sub(1),
            graphop_sim::RootKind::PlanarXz | graphop_sim::RootKind::PlanarXy => nq,
        };
        TaskReward {
            spec,
            dt,
            nq,
            nv,
            layout,
            terminate_when_unhealthy,
        }
    }

    /// Where the decoded state's `qpos` entries end: `nq`, or `nq` minus the horizontal
    /// position the observation leaves out.
    fn qpos_end(&self) -> usize {
        match self.layout {
            DecodedLayout::FullState => self.nq,
            DecodedLayout::GymObservation => self.nq - self.spec.root.excluded_qpos(),
        }
    }

    /// `(qpos, qvel)` of a decoded state (the excluded horizontal position 0 for the
    /// observation layout).
    fn state(&self, decoded: &[f32]) -> (Vec<f64>, Vec<f64>) {
        let wide = |s: &[f32]| s.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
        let end = self.qpos_end();
        let mut qpos = vec![0.0; self.nq - end];
        qpos.extend(wide(&decoded[..end]));
        let qvel = wide(&decoded[end..(end + self.nv).min(decoded.len())]);
        (qpos, qvel)
    }

    /// Ant's contact cost from the observation's clipped `cfrc_ext[1..]` tail (module docs);
    /// `None` for a task without one, a full state, or an observation without the tail,
    /// which do not determine it.
    fn contact_cost(&self, decoded: &[f32]) -> Option<f64> {
        let cost = self.spec.contact_cost.filter(|c| c.in_observation)?;
        if self.layout == DecodedLayout::FullState {
            return None;
        }
        let (lo, hi) = cost.force_range;
        let tail = decoded
            .get(self.qpos_end() + self.nv..)
            .filter(|t| !t.is_empty())?;
        let sum: f64 = tail
            .iter()
            .map(|&f| {
                let f = f64::from(f).clamp(lo, hi);
                f * f
            })
            .sum();
        Some(cost.weight * sum)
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
                let v_before = f64::from(before[self.qpos_end()]);
                (0.0, 0.5 * (v_before + qvel[0]) * self.dt)
            }
        };
        let contact = self.contact_cost(after);
        self.spec
            .reward_terms(x_before, x_after, self.dt, &action, healthy, contact)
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

    /// From Ant's observation without contact forces the known reward is the one with the
    /// forces minus their contact cost (left out, not read as 0 forces by accident).
    #[test]
    fn ant_without_contact_forces_leaves_the_contact_cost_out() {
        let mut e = env(Task::Ant);
        e.reset(3);
        let nq = e.model().nq();
        let gym = TaskReward::new(Task::Ant, nq, e.dt(), DecodedLayout::GymObservation, true);
        // Steps until the legs touch the floor (contact forces, so a contact cost).
        for _ in 0..30 {
            e.step(&[0.5; 8]).unwrap();
        }
        let before = narrow(&e.observation().vector);
        let step = e.step(&[0.5; 8]).unwrap();
        let after = narrow(&step.observation.vector);
        let a = [0.5f32; 8];
        let with = gym.reward(&before[..27], &after, &a);
        let without = gym.reward(&before[..27], &after[..27], &a);
        let cost = gym.contact_cost(&after).unwrap();
        assert_eq!(gym.contact_cost(&after[..27]), None);
        assert!(
            (f64::from(without - with) - cost).abs() < 1e-6,
            "{with} {without} {cost}"
        );
        assert!(cost > 0.0 && cost <= 5e-4 * 78.0, "{cost}");
    }

    #[test]
    fn both_layouts_reproduce_the_simulator_reward_and_termination() {
        for task in Task::ALL {
            let mut e = env(task);
            e.reset(3);
            let nq = e.model().nq();
            let full = TaskReward::new(task, nq, e.dt(), DecodedLayout::FullState, true);
            let gym = TaskReward::new(task, nq, e.dt(), DecodedLayout::GymObservation, true);
            let mut model = SimModel::with_workers(&e, 1).unwrap();
            let mut before_full = full_state(&mut model, &e);
            let mut before_obs = narrow(&e.observation().vector);
            let (mut worst_gym, mut worst_full) = (0.0f64, 0.0f64);
            for t in 0..15 {
                let a: Vec<f32> = (0..e.action_dim())
                    .map(|j| ((t * 7 + j * 3) % 11) as f32 / 5.0 - 1.0)
                    .collect();
                let step = e.step(&wide(&a)).unwrap();
                let after_full = full_state(&mut model, &e);
                let r = full.reward(&before_full, &after_full, &a);
                // f32 decoding of x limits the forward term's accuracy to about 1e-4 here.
                // Ant's full state leaves the contact cost out and reads x after the step
                // (measured 0.018 here).
                let full_bound = if task == Task::Ant { 0.05 } else { 1e-3 };
                worst_full = worst_full.max((f64::from(r) - step.reward).abs());
                assert!(
                    (f64::from(r) - step.reward).abs() < full_bound,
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
            eprintln!(
                "{task}: largest reward gap of the observation layout {worst_gym}, of the full \
                 state {worst_full}"
            );
            // HalfCheetah's root velocity swings most within a step (measured 0.60 here), then
            // Ant's (0.17); Swimmer 0.004.
            let bound = match task {
                Task::HalfCheetah => 1.0,
                Task::Ant => 0.5,
                _ => 0.05,
            };
            assert!(worst_gym < bound, "{task}: {worst_gym}");
        }
    }
}
