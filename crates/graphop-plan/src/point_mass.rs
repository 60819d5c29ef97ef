//! A known-dynamics test environment and its exact model.

use crate::error::PlanError;
use crate::eval::EvaluationEnv;
use crate::model::{Decoded, PlanningModel, Transition};
use graphop_sim::{Env, Observation, SimError, Step, StepInfo, WarningCounts};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Parameters of a point-mass task.
#[derive(Clone, Debug, PartialEq)]
pub struct PointMassSpec {
    /// The goal position; its length is the dimension `D` and the actuator count.
    pub goal: Vec<f64>,
    /// Seconds per step.
    pub dt: f64,
    /// Acceleration per unit action.
    pub gain: f64,
    /// Velocity retained per step (in `[0, 1]`).
    pub damping: f64,
    /// Weight of `‖a‖²` in the reward.
    pub ctrl_cost: f64,
    /// Half-width of the uniform reset box around the origin (positions only).
    pub reset_spread: f64,
    /// Episode length.
    pub max_steps: usize,
}

impl PointMassSpec {
    /// A task in `goal.len()` dimensions with the default constants (dt 0.1, gain 4,
    /// damping 0.8, control cost 0.01, reset spread 0.1, 60 steps).
    pub fn new(goal: Vec<f64>) -> PointMassSpec {
        PointMassSpec {
            goal,
            dt: 0.1,
            gain: 4.0,
            damping: 0.8,
            ctrl_cost: 0.01,
            reset_spread: 0.1,
            max_steps: 60,
        }
    }

    /// The dimension `D`.
    pub fn dim(&self) -> usize {
        self.goal.len()
    }

    /// One step from `(p, v)` (each `D`) under `a`, in place; returns the reward. Actions are
    /// clamped to `[-1, 1]` as the actuators saturate.
    pub fn advance(&self, p: &mut [f64], v: &mut [f64], a: &[f32]) -> f64 {
        let mut dist2 = 0.0;
        let mut effort = 0.0;
        for j in 0..self.dim() {
            let aj = f64::from(a[j]).clamp(-1.0, 1.0);
            v[j] = self.damping * v[j] + self.dt * self.gain * aj;
            p[j] += self.dt * v[j];
            dist2 += (p[j] - self.goal[j]).powi(2);
            effort += aj * aj;
        }
        -dist2.sqrt() - self.ctrl_cost * effort
    }

    /// Distance of the position `p` to the goal.
    pub fn distance(&self, p: &[f64]) -> f64 {
        p.iter()
            .zip(&self.goal)
            .map(|(x, g)| (x - g).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// The point-mass task as a graphop-sim [`Env`].
///
/// A known-dynamics test environment: a point mass in `D` dimensions driven to a goal, with
/// one actuator per dimension, and its exact model.
///
/// Dynamics (semi-implicit Euler, per dimension `j`, action `a_j ∈ [-1, 1]`):
/// `v' = damping·v + dt·gain·a`, `p' = p + dt·v'`. Reward of a step: `−‖p' − goal‖ −
/// ctrl_cost·‖a‖²`. No terminal states; episodes are truncated after `max_steps`.
/// The observation vector is `p ++ v`; it is the full state, so the model is exact.
#[derive(Clone, Debug)]
pub struct PointMassEnv {
    spec: PointMassSpec,
    p: Vec<f64>,
    v: Vec<f64>,
    elapsed: usize,
    done: bool,
}

impl PointMassEnv {
    /// A new environment (call [`Env::reset`] before stepping).
    pub fn new(spec: PointMassSpec) -> PointMassEnv {
        let d = spec.dim();
        PointMassEnv {
            spec,
            p: vec![0.0; d],
            v: vec![0.0; d],
            elapsed: 0,
            done: true,
        }
    }

    /// The task.
    pub fn spec(&self) -> &PointMassSpec {
        &self.spec
    }

    /// The current position.
    pub fn position(&self) -> &[f64] {
        &self.p
    }

    /// Distance of the current position to the goal.
    pub fn distance_to_goal(&self) -> f64 {
        self.spec.distance(&self.p)
    }

    fn observation(&self) -> Observation {
        Observation {
            vector: self.p.iter().chain(&self.v).copied().collect(),
            nodes: Vec::new(),
            edges: Vec::new(),
        }
    }
}

impl Env for PointMassEnv {
    fn reset(&mut self, seed: u64) -> Observation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = self.spec.reset_spread;
        for x in &mut self.p {
            *x = if s > 0.0 {
                rng.random_range(-s..s)
            } else {
                0.0
            };
        }
        self.v.fill(0.0);
        self.elapsed = 0;
        self.done = false;
        self.observation()
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, SimError> {
        if self.done {
            return Err(SimError::EpisodeOver);
        }
        if action.len() != self.spec.dim() {
            return Err(SimError::ActionDim {
                expected: self.spec.dim(),
                got: action.len(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(SimError::NonFiniteAction { index, value });
        }
        let x_before = self.p[0];
        let a32: Vec<f32> = action.iter().map(|&x| x as f32).collect();
        let reward = self.spec.advance(&mut self.p, &mut self.v, &a32);
        self.elapsed += 1;
        let truncated = self.elapsed >= self.spec.max_steps;
        self.done = truncated;
        let effort: f64 = action.iter().map(|a| a.clamp(-1.0, 1.0).powi(2)).sum();
        Ok(Step {
            observation: self.observation(),
            reward,
            terminated: false,
            truncated,
            healthy: true,
            diverged: false,
            warnings: WarningCounts::default(),
            info: StepInfo {
                x_position: self.p[0],
                x_velocity: (self.p[0] - x_before) / self.spec.dt,
                y_velocity: None,
                z_distance_from_origin: None,
                reward_forward: reward + self.spec.ctrl_cost * effort,
                reward_ctrl: -self.spec.ctrl_cost * effort,
                reward_contact: None,
                reward_survive: None,
            },
        })
    }

    fn action_dim(&self) -> usize {
        self.spec.dim()
    }

    fn observation_dim(&self) -> usize {
        2 * self.spec.dim()
    }

    fn dt(&self) -> f64 {
        self.spec.dt
    }
}

impl EvaluationEnv for PointMassEnv {
    /// The point mass has no unhealthy states: there is nothing to switch off.
    fn health_termination_on(&self) -> bool {
        true
    }
}

/// A batch of point-mass states, `n × 2D` row-major (`p ++ v` per row), in `f64` like the
/// environment, so the model reproduces it exactly.
#[derive(Clone, Debug, PartialEq)]
pub struct PointMassStates(pub Vec<f64>);

/// The exact model of a [`PointMassEnv`]: true dynamics and reward, terminal value 0, and
/// optionally a noisy proportional-derivative controller as a policy prior.
#[derive(Clone, Debug)]
pub struct PointMassModel {
    spec: PointMassSpec,
    prior_noise: Option<f64>,
}

impl PointMassModel {
    /// The exact model of `spec`, without a policy prior.
    pub fn new(spec: PointMassSpec) -> PointMassModel {
        PointMassModel {
            spec,
            prior_noise: None,
        }
    }

    /// Adds a policy prior `a = clamp(2(goal − p) − 0.5 v + noise·ε)`, `ε ~ N(0, I)`.
    pub fn with_prior(mut self, noise: f64) -> PointMassModel {
        self.prior_noise = Some(noise);
        self
    }

    /// The task.
    pub fn spec(&self) -> &PointMassSpec {
        &self.spec
    }

    fn rows(&self, states: &PointMassStates) -> usize {
        states.0.len() / (2 * self.spec.dim())
    }
}

impl PlanningModel for PointMassModel {
    type Observation = Observation;
    type Latent = PointMassStates;
    /// An input of the wrong shape is a [`PlanError::ModelOutput`] naming the input.
    type Error = PlanError;

    fn action_dim(&self) -> usize {
        self.spec.dim()
    }

    fn encode(&mut self, observation: &Observation) -> Result<PointMassStates, Self::Error> {
        let expected = 2 * self.spec.dim();
        if observation.vector.len() != expected {
            return Err(PlanError::ModelOutput {
                what: "observation",
                expected,
                got: observation.vector.len(),
            });
        }
        Ok(PointMassStates(observation.vector.clone()))
    }

    fn replicate(
        &mut self,
        state: &PointMassStates,
        n: usize,
    ) -> Result<PointMassStates, Self::Error> {
        Ok(PointMassStates(state.0.repeat(n)))
    }

    fn step(
        &mut self,
        states: &PointMassStates,
        actions: &[f32],
    ) -> Result<Transition<PointMassStates>, Self::Error> {
        let d = self.spec.dim();
        let n = self.rows(states);
        if actions.len() != n * d {
            return Err(PlanError::ModelOutput {
                what: "actions",
                expected: n * d,
                got: actions.len(),
            });
        }
        let mut next = states.0.clone();
        let mut rewards = Vec::with_capacity(n);
        for (row, a) in next.chunks_exact_mut(2 * d).zip(actions.chunks_exact(d)) {
            let (p, v) = row.split_at_mut(d);
            rewards.push(self.spec.advance(p, v, a) as f32);
        }
        Ok(Transition {
            next: PointMassStates(next),
            rewards,
            terminated: vec![false; n],
        })
    }

    fn terminal_value(
        &mut self,
        states: &PointMassStates,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, Self::Error> {
        Ok(vec![0.0; self.rows(states)])
    }

    fn sample_policy(
        &mut self,
        states: &PointMassStates,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<f32>>, Self::Error> {
        let Some(noise) = self.prior_noise else {
            return Ok(None);
        };
        let d = self.spec.dim();
        let mut out = Vec::with_capacity(self.rows(states) * d);
        for row in states.0.chunks_exact(2 * d) {
            for j in 0..d {
                let eps: f64 = rng.sample(StandardNormal);
                let a = 2.0 * (self.spec.goal[j] - row[j]) - 0.5 * row[d + j] + noise * eps;
                out.push(a.clamp(-1.0, 1.0) as f32);
            }
        }
        Ok(Some(out))
    }

    /// Decodes `p ++ v` per state.
    fn decode(&mut self, states: &PointMassStates) -> Result<Option<Decoded>, Self::Error> {
        Ok(Some(Decoded {
            dim: 2 * self.spec.dim(),
            values: states.0.iter().map(|&x| x as f32).collect(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{UniformRandom, run_episodes};

    #[test]
    fn the_model_reproduces_the_environment_exactly() {
        let spec = PointMassSpec {
            max_steps: 20,
            ..PointMassSpec::new(vec![0.5, -0.2, 0.1])
        };
        let mut env = PointMassEnv::new(spec.clone());
        let mut model = PointMassModel::new(spec);
        let obs = env.reset(7);
        assert!(obs.vector[..3].iter().all(|p| p.abs() < 0.1 && *p != 0.0));
        let mut z = model.encode(&obs).unwrap();
        for t in 0..20 {
            let a = [0.9f32, -0.4, (t as f32 * 0.3).sin()];
            let pred = model.step(&z, &a).unwrap();
            let step = env.step(&a.map(f64::from)).unwrap();
            assert_eq!(pred.next.0, step.observation.vector);
            assert_eq!(pred.rewards[0], step.reward as f32);
            assert_eq!(step.truncated, t == 19);
            z = pred.next;
        }
        assert!(matches!(env.step(&[0.0; 3]), Err(SimError::EpisodeOver)));
    }

    #[test]
    fn bad_inputs_are_typed_errors() {
        let spec = PointMassSpec::new(vec![0.5, -0.2]);
        let mut env = PointMassEnv::new(spec.clone());
        env.reset(0);
        assert!(matches!(
            env.step(&[0.0]),
            Err(SimError::ActionDim {
                expected: 2,
                got: 1
            })
        ));
        assert!(matches!(
            env.step(&[0.0, f64::INFINITY]),
            Err(SimError::NonFiniteAction { index: 1, .. })
        ));
        let mut model = PointMassModel::new(spec);
        let z = model.encode(&env.reset(0)).unwrap();
        let err = model.step(&z, &[0.0; 3]).unwrap_err();
        assert!(matches!(
            err,
            PlanError::ModelOutput {
                what: "actions",
                expected: 2,
                got: 3
            }
        ));
    }

    #[test]
    fn random_episodes_are_seeded_and_far_from_the_goal() {
        let spec = PointMassSpec::new(vec![1.0, -0.6]);
        let mut env = PointMassEnv::new(spec);
        let a = run_episodes(&mut env, &mut UniformRandom::new(3), &[0, 1, 2], 1000).unwrap();
        let b = run_episodes(&mut env, &mut UniformRandom::new(3), &[0, 1, 2], 1000).unwrap();
        assert_eq!(a, b);
        assert!(
            a.iter()
                .all(|e| e.length == 60 && e.truncated && !e.terminated)
        );
        // Random actions earn much less than the -5.4 MPPI reaches from the same start.
        assert!(a.iter().all(|e| e.ret < -30.0), "{a:?}");
        let capped = run_episodes(&mut env, &mut UniformRandom::new(3), &[0], 10).unwrap();
        assert_eq!((capped[0].length, capped[0].truncated), (10, true));
        assert!(run_episodes(&mut env, &mut UniformRandom::new(3), &[], 10).is_err());
    }
}
