//! A behaviour policy that locomotes: random-shooting model-predictive control through the
//! variant's own simulator.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::env::{Env, EnvConfig, LocomotionEnv, Snapshot};
use crate::error::SimError;

/// The ChaCha stream the planner draws from (0: reset noise, 1: noise policies).
pub const PLANNER_STREAM: u64 = 2;

/// The planner's budget and noise.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerSpec {
    /// Candidate sequences per step (≥ 1).
    pub samples: usize,
    /// Steps each candidate is simulated (≥ 1).
    pub horizon: usize,
    /// Std of the candidates' perturbations of the plan.
    pub sigma: f64,
    /// Std of the exploration noise added to the executed action.
    pub action_sigma: f64,
}

impl PlannerSpec {
    /// Largest accepted candidate count and horizon (a step costs their product).
    pub const MAX_BUDGET: usize = 4096;

    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad =
            |field: &'static str, reason: String| Err(SimError::InvalidConfig { field, reason });
        if self.samples == 0 || self.horizon == 0 || self.samples * self.horizon > Self::MAX_BUDGET
        {
            return bad(
                "planner",
                format!(
                    "samples ({}) and horizon ({}) must be ≥ 1 with a product ≤ {}",
                    self.samples,
                    self.horizon,
                    Self::MAX_BUDGET
                ),
            );
        }
        for (field, v) in [("sigma", self.sigma), ("action_sigma", self.action_sigma)] {
            if !(v.is_finite() && (0.0..=2.0).contains(&v)) {
                return bad(field, format!("must lie in [0, 2], got {v}"));
            }
        }
        Ok(())
    }
}

/// The planner of one rollout.
///
/// Random exploration leaves Hopper and Walker2d on the floor within about 20 steps, so data
/// of it show mostly fallen robots. This policy keeps the robot moving instead, at a cost of
/// `samples × horizon` simulator steps per step and with no learning: at every step it
/// restores the current state into a planning copy of the environment, rolls `samples`
/// action sequences (the previous plan shifted by one step, plus Gaussian perturbations of
/// std `sigma`; one candidate is the plan itself) for `horizon` steps, keeps the one with
/// the largest sum of the task's rewards, and acts with its first action plus exploration
/// noise of std `action_sigma` (clipped to `[-1, 1]`). Every draw comes from the rollout's
/// seed (ChaCha8, stream [`PLANNER_STREAM`]), so a trajectory is a pure function of
/// (model, seed, spec).
pub struct Planner {
    spec: PlannerSpec,
    sim: LocomotionEnv,
    rng: ChaCha8Rng,
    plan: Vec<f64>,
    candidate: Vec<f64>,
    best: Vec<f64>,
    snapshot: Snapshot,
}

impl Planner {
    /// A planner for `env`'s model (a private copy without features, termination or time
    /// limit) drawing from `seed`.
    pub fn new(env: &LocomotionEnv, spec: PlannerSpec, seed: u64) -> Result<Planner, SimError> {
        spec.validate()?;
        let config = EnvConfig {
            terminate_when_unhealthy: false,
            reset_noise: false,
            max_episode_steps: None,
            features: false,
            contact_forces_in_observation: env.config().contact_forces_in_observation,
        };
        let sim = LocomotionEnv::new(env.task(), env.model().clone(), config)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(PLANNER_STREAM);
        let n = spec.horizon * env.action_dim();
        Ok(Planner {
            spec,
            sim,
            rng,
            plan: vec![0.0; n],
            candidate: vec![0.0; n],
            best: vec![0.0; n],
            snapshot: Snapshot::default(),
        })
    }

    /// The action for `env`'s current state, written into `action`.
    pub fn act(&mut self, env: &LocomotionEnv, action: &mut [f64]) -> Result<(), SimError> {
        let a = action.len();
        env.snapshot_into(&mut self.snapshot);
        let mut best_return = f64::NEG_INFINITY;
        for k in 0..self.spec.samples {
            for (c, p) in self.candidate.iter_mut().zip(&self.plan) {
                let e: f64 = if k == 0 {
                    0.0
                } else {
                    self.rng.sample(rand_distr::StandardNormal)
                };
                *c = (p + self.spec.sigma * e).clamp(-1.0, 1.0);
            }
            let total = self.simulate()?;
            if total > best_return {
                best_return = total;
                self.best.copy_from_slice(&self.candidate);
            }
        }
        for (x, b) in action.iter_mut().zip(&self.best[..a]) {
            let e: f64 = self.rng.sample(rand_distr::StandardNormal);
            *x = (b + self.spec.action_sigma * e).clamp(-1.0, 1.0);
        }
        // Warm start: the best plan shifted by one step, the last step repeated.
        let n = self.plan.len();
        self.plan[..n - a].copy_from_slice(&self.best[a..]);
        self.plan[n - a..].copy_from_slice(&self.best[n - a..]);
        Ok(())
    }

    /// The return of the current candidate from the snapshot (a diverged candidate scores
    /// −∞).
    fn simulate(&mut self) -> Result<f64, SimError> {
        self.sim.restore_for_step(&self.snapshot)?;
        let mut total = 0.0;
        for step in self.candidate.chunks_exact(self.sim.action_dim()) {
            let s = self.sim.step(step)?;
            if s.diverged || !s.reward.is_finite() {
                return Ok(f64::NEG_INFINITY);
            }
            total += s.reward;
        }
        Ok(total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Model;
    use crate::model::tests::canonical_xml;
    use crate::rollout::rollout_with_planner;
    use crate::task::Task;
    use std::sync::Arc;

    fn env(task: Task, file: &str) -> LocomotionEnv {
        let config = EnvConfig {
            terminate_when_unhealthy: false,
            ..EnvConfig::gymnasium(task)
        };
        LocomotionEnv::new(
            task,
            Arc::new(Model::from_xml_str(&canonical_xml(file)).unwrap()),
            config,
        )
        .unwrap()
    }

    const SPEC: PlannerSpec = PlannerSpec {
        samples: 16,
        horizon: 8,
        sigma: 0.5,
        action_sigma: 0.2,
    };

    #[test]
    fn the_planner_keeps_the_hopper_up_longer_than_random_actions() {
        let mut e = env(Task::Hopper, "hopper.xml");
        let planned = rollout_with_planner(&mut e, 3, SPEC, 60).unwrap();
        let random =
            crate::rollout::noise_rollout(&mut e, 3, crate::policy::NoiseSpec::Uniform, 60)
                .unwrap();
        let healthy = |t: &crate::rollout::Trajectory| t.healthy.iter().filter(|h| **h).count();
        assert!(
            healthy(&planned) > healthy(&random) + 10,
            "planned {} vs random {} healthy states",
            healthy(&planned),
            healthy(&random)
        );
        let x_moved = planned.qpos_at(planned.len()).first().unwrap() - planned.qpos_at(0)[0];
        assert!(x_moved > 0.0, "the planner moves forward ({x_moved})");
    }

    #[test]
    fn a_planned_rollout_is_a_function_of_its_seed() {
        let mut e = env(Task::HalfCheetah, "half_cheetah.xml");
        let a = rollout_with_planner(&mut e, 5, SPEC, 20).unwrap();
        let b = rollout_with_planner(&mut e, 5, SPEC, 20).unwrap();
        let c = rollout_with_planner(&mut e, 6, SPEC, 20).unwrap();
        assert_eq!(a.actions, b.actions);
        assert_ne!(a.actions, c.actions);
    }

    #[test]
    fn bad_specs_are_refused_with_the_field() {
        let e = env(Task::Hopper, "hopper.xml");
        for (spec, field) in [
            (PlannerSpec { samples: 0, ..SPEC }, "planner"),
            (
                PlannerSpec {
                    horizon: 10_000,
                    ..SPEC
                },
                "planner",
            ),
            (
                PlannerSpec {
                    sigma: f64::NAN,
                    ..SPEC
                },
                "sigma",
            ),
            (
                PlannerSpec {
                    action_sigma: -1.0,
                    ..SPEC
                },
                "action_sigma",
            ),
        ] {
            match Planner::new(&e, spec, 0) {
                Err(SimError::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{spec:?}: {:?}", other.err()),
            }
        }
    }
}
