//! Planning evaluation over any environment.

use crate::error::PlanError;
use crate::model::PlanningModel;
use crate::mppi::{Mppi, PlanOptions, WarmStart};
use graphop_sim::{Env, LocomotionEnv, Observation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// An environment that can say whether its episodes end on unhealthy states.
///
/// Planning returns are reported with health termination on (a fallen robot stops
/// collecting reward); [`run_episodes`] refuses an environment that has it off.
pub trait EvaluationEnv: Env {
    /// Whether unhealthy states terminate the episode (true for an environment without
    /// unhealthy states).
    fn health_termination_on(&self) -> bool;
}

impl EvaluationEnv for LocomotionEnv {
    fn health_termination_on(&self) -> bool {
        self.config().terminate_when_unhealthy
    }
}

/// Chooses actions in an environment of type `E`; it may read the environment (the oracle
/// reads the simulator state).
pub trait Controller<E: ?Sized> {
    /// Called after every reset, before the first action (planners clear their warm start).
    fn begin_episode(&mut self, _env: &E, _observation: &Observation) -> Result<(), PlanError> {
        Ok(())
    }

    /// Writes the normalized action (length `env.action_dim()`) for `observation`.
    fn act(
        &mut self,
        env: &E,
        observation: &Observation,
        action: &mut [f64],
    ) -> Result<(), PlanError>;
}

/// The outcome of one episode.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Episode {
    /// The seed of the reset.
    pub seed: u64,
    /// Undiscounted sum of rewards.
    pub ret: f64,
    /// Steps taken.
    pub length: usize,
    /// Ended by the task's termination (unhealthy state).
    pub terminated: bool,
    /// Ended by the time limit (of the environment or of `max_steps`).
    pub truncated: bool,
    /// Ended because the simulation diverged.
    pub diverged: bool,
}

/// Runs one episode from `env.reset(seed)` until it ends, or for at most `max_steps` steps.
///
/// Planning evaluation over any environment: episodes under a controller (a planner, a
/// uniform-random policy, the oracle) with health termination on, and the return
/// normalization between random and oracle.
pub fn run_episode<E: EvaluationEnv, C: Controller<E>>(
    env: &mut E,
    controller: &mut C,
    seed: u64,
    max_steps: usize,
) -> Result<Episode, PlanError> {
    if !env.health_termination_on() {
        return Err(PlanError::HealthTerminationOff);
    }
    let mut observation = env.reset(seed);
    controller.begin_episode(env, &observation)?;
    let mut action = vec![0.0; env.action_dim()];
    let mut episode = Episode {
        seed,
        ret: 0.0,
        length: 0,
        terminated: false,
        truncated: false,
        diverged: false,
    };
    while episode.length < max_steps {
        controller.act(env, &observation, &mut action)?;
        let step = env.step(&action)?;
        episode.ret += step.reward;
        episode.length += 1;
        episode.terminated = step.terminated;
        episode.truncated = step.truncated;
        episode.diverged = step.diverged;
        if step.done() {
            return Ok(episode);
        }
        observation = step.observation;
    }
    episode.truncated = true;
    Ok(episode)
}

/// Runs one episode per seed (see [`run_episode`]).
pub fn run_episodes<E: EvaluationEnv, C: Controller<E>>(
    env: &mut E,
    controller: &mut C,
    seeds: &[u64],
    max_steps: usize,
) -> Result<Vec<Episode>, PlanError> {
    if seeds.is_empty() {
        return Err(PlanError::InvalidArgument {
            name: "seeds",
            reason: "at least one episode is needed".into(),
        });
    }
    seeds
        .iter()
        .map(|&s| run_episode(env, controller, s, max_steps))
        .collect()
}

/// Mean return of a non-empty set of episodes.
pub fn mean_return(episodes: &[Episode]) -> Option<f64> {
    (!episodes.is_empty())
        .then(|| episodes.iter().map(|e| e.ret).sum::<f64>() / episodes.len() as f64)
}

/// `(R − R_random) / (R_oracle − R_random)`: 0 at the random policy, 1 at the oracle.
/// Fails unless the oracle beats the random policy.
pub fn normalized_return(ret: f64, random: f64, oracle: f64) -> Result<f64, PlanError> {
    if !(ret.is_finite() && random.is_finite() && oracle.is_finite()) {
        return Err(PlanError::InvalidArgument {
            name: "returns",
            reason: format!("must be finite (R {ret}, random {random}, oracle {oracle})"),
        });
    }
    if oracle <= random {
        return Err(PlanError::InvalidArgument {
            name: "oracle",
            reason: format!(
                "the oracle return {oracle} does not exceed the random return {random}: \
                 the normalization is undefined"
            ),
        });
    }
    Ok((ret - random) / (oracle - random))
}

/// Uniform random actions in `[-1, 1)` from `ChaCha8Rng::seed_from_u64(seed)`.
#[derive(Clone, Debug)]
pub struct UniformRandom {
    rng: ChaCha8Rng,
}

impl UniformRandom {
    /// A seeded random policy.
    pub fn new(seed: u64) -> UniformRandom {
        UniformRandom {
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }
}

impl<E: ?Sized> Controller<E> for UniformRandom {
    fn act(&mut self, _env: &E, _obs: &Observation, action: &mut [f64]) -> Result<(), PlanError> {
        for a in action.iter_mut() {
            *a = self.rng.random_range(-1.0..1.0);
        }
        Ok(())
    }
}

/// MPPI through a model that encodes the environment's [`Observation`] (a learned world
/// model bound to the episode's morphology, or an exact test model).
#[derive(Debug)]
pub struct PlannerController<'a, M> {
    /// The planner.
    pub mppi: Mppi,
    /// The model.
    pub model: M,
    /// Per-call options (evaluation mode by default).
    pub options: PlanOptions<'a>,
    warm: WarmStart,
}

impl<'a, M> PlannerController<'a, M> {
    /// Plans with `mppi` through `model` in evaluation mode.
    pub fn new(mppi: Mppi, model: M) -> PlannerController<'a, M> {
        PlannerController {
            mppi,
            model,
            options: PlanOptions::eval(),
            warm: WarmStart::new(),
        }
    }

    /// The warm start of the running episode.
    pub fn warm_start(&self) -> &WarmStart {
        &self.warm
    }
}

impl<E: Env + ?Sized, M: PlanningModel<Observation = Observation>> Controller<E>
    for PlannerController<'_, M>
{
    fn begin_episode(&mut self, _env: &E, _obs: &Observation) -> Result<(), PlanError> {
        self.warm.reset();
        Ok(())
    }

    fn act(&mut self, _env: &E, obs: &Observation, action: &mut [f64]) -> Result<(), PlanError> {
        let plan = self
            .mppi
            .plan(&mut self.model, obs, &mut self.warm, &self.options)?;
        write_action(&plan.action, action)
    }
}

/// Copies a planned `f32` action into the environment's `f64` buffer, checking the length.
pub(crate) fn write_action(planned: &[f32], action: &mut [f64]) -> Result<(), PlanError> {
    if planned.len() != action.len() {
        return Err(PlanError::ModelOutput {
            what: "planned action",
            expected: action.len(),
            got: planned.len(),
        });
    }
    for (a, &p) in action.iter_mut().zip(planned) {
        *a = f64::from(p);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalization_maps_random_to_zero_and_oracle_to_one() {
        assert_eq!(normalized_return(10.0, 10.0, 30.0).unwrap(), 0.0);
        assert_eq!(normalized_return(30.0, 10.0, 30.0).unwrap(), 1.0);
        assert_eq!(normalized_return(20.0, 10.0, 30.0).unwrap(), 0.5);
        assert_eq!(normalized_return(0.0, 10.0, 30.0).unwrap(), -0.5);
        assert!(matches!(
            normalized_return(1.0, 5.0, 5.0),
            Err(PlanError::InvalidArgument { name: "oracle", .. })
        ));
        assert!(normalized_return(f64::NAN, 0.0, 1.0).is_err());
        assert_eq!(mean_return(&[]), None);
    }
}
