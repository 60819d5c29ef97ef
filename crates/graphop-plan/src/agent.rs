//! The skeleton of TD-MPC2's online loop, generic over the environment and the learner:
//! a replay buffer of finished episodes sampled as fixed-length segments, seed steps of
//! uniform random actions, one burst of pretraining updates when the seed steps end, then
//! `updates_per_step` updates per environment step. One morphology per episode, drawn from
//! a mixture of environments.
//!
//! Every random choice (environment of an episode, reset seeds, seed-step actions, segment
//! sampling) descends from [`OnlineConfig::seed`].

use crate::error::PlanError;
use crate::eval::Controller;
use graphop_sim::{Env, Observation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::VecDeque;

/// One finished episode: `T + 1` stored observations, `T` actions and rewards.
#[derive(Clone, Debug, PartialEq)]
pub struct StoredEpisode<O> {
    /// Index of the environment (morphology) of the mixture it ran in.
    pub env_index: usize,
    /// Actuator count of that morphology.
    pub action_dim: usize,
    /// Observations `o_0 … o_T`.
    pub observations: Vec<O>,
    /// Actions `T × action_dim`, row-major.
    pub actions: Vec<f32>,
    /// Rewards `r_0 … r_{T-1}`.
    pub rewards: Vec<f32>,
    /// Whether `o_T` is terminal (not merely truncated).
    pub terminated: bool,
}

impl<O> StoredEpisode<O> {
    /// Number of transitions `T`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    /// Whether the episode has no transition.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
}

/// A segment of one episode: `H + 1` consecutive observations with the `H` actions and
/// rewards between them (TD-MPC2's training unit).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment<'a, O> {
    /// Index of the episode's environment in the mixture.
    pub env_index: usize,
    /// Actuator count of that morphology.
    pub action_dim: usize,
    /// `o_t … o_{t+H}`.
    pub observations: &'a [O],
    /// `a_t … a_{t+H-1}`, `H × action_dim`.
    pub actions: &'a [f32],
    /// `r_t … r_{t+H-1}`.
    pub rewards: &'a [f32],
    /// Whether `o_{t+H}` is the episode's terminal state.
    pub terminal: bool,
}

/// Finished episodes, oldest evicted first once more than `capacity` transitions are held.
#[derive(Clone, Debug)]
pub struct ReplayBuffer<O> {
    episodes: VecDeque<StoredEpisode<O>>,
    capacity: usize,
    transitions: usize,
}

impl<O> ReplayBuffer<O> {
    /// An empty buffer holding up to `capacity` transitions (at least the newest episode is
    /// always kept).
    pub fn new(capacity: usize) -> ReplayBuffer<O> {
        ReplayBuffer {
            episodes: VecDeque::new(),
            capacity,
            transitions: 0,
        }
    }

    /// Adds a finished episode, evicting the oldest ones beyond the capacity.
    pub fn push(&mut self, episode: StoredEpisode<O>) -> Result<(), PlanError> {
        let t = episode.len();
        if episode.observations.len() != t + 1 || episode.actions.len() != t * episode.action_dim {
            return Err(PlanError::InvalidArgument {
                name: "episode",
                reason: format!(
                    "{} observations and {} actions for {t} rewards of {} actuators",
                    episode.observations.len(),
                    episode.actions.len(),
                    episode.action_dim
                ),
            });
        }
        self.transitions += t;
        self.episodes.push_back(episode);
        while self.transitions > self.capacity && self.episodes.len() > 1 {
            let old = self.episodes.pop_front().expect("more than one episode");
            self.transitions -= old.len();
        }
        Ok(())
    }

    /// Stored episodes, oldest first.
    pub fn episodes(&self) -> impl ExactSizeIterator<Item = &StoredEpisode<O>> {
        self.episodes.iter()
    }

    /// Stored transitions.
    pub fn transitions(&self) -> usize {
        self.transitions
    }

    /// Number of distinct segments with `horizon` transitions.
    pub fn segment_count(&self, horizon: usize) -> usize {
        self.episodes
            .iter()
            .map(|e| (e.len() + 1).saturating_sub(horizon))
            .sum()
    }

    /// `batch` segments of `horizon` transitions, each drawn uniformly from all segments of
    /// all stored episodes (with replacement), using `rng`.
    pub fn sample(
        &self,
        batch: usize,
        horizon: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Segment<'_, O>>, PlanError> {
        let total = self.segment_count(horizon);
        if horizon == 0 || total == 0 {
            return Err(PlanError::InvalidArgument {
                name: "horizon",
                reason: format!(
                    "no segment of {horizon} transitions among {} stored episodes",
                    self.episodes.len()
                ),
            });
        }
        let mut out = Vec::with_capacity(batch);
        for _ in 0..batch {
            let mut k = rng.random_range(0..total);
            for e in &self.episodes {
                let starts = (e.len() + 1).saturating_sub(horizon);
                if k < starts {
                    let a = e.action_dim;
                    out.push(Segment {
                        env_index: e.env_index,
                        action_dim: a,
                        observations: &e.observations[k..k + horizon + 1],
                        actions: &e.actions[k * a..(k + horizon) * a],
                        rewards: &e.rewards[k..k + horizon],
                        terminal: e.terminated && k + horizon == e.len(),
                    });
                    break;
                }
                k -= starts;
            }
        }
        Ok(out)
    }
}

/// A learning agent as the online loop sees it: it stores observations in its own form
/// (e.g. the observation plus the morphology's identity), acts (planning with its current
/// model), and updates from sampled segments.
pub trait Learner<E: Env>: Controller<E> {
    /// What the replay buffer stores per step.
    type Stored;

    /// The stored form of an observation of `env`.
    fn store(&self, env: &E, observation: &Observation) -> Self::Stored;

    /// One gradient update on a batch of segments.
    fn update(&mut self, batch: &[Segment<'_, Self::Stored>]) -> Result<(), PlanError>;
}

/// Settings of the online loop (TD-MPC2's single-task defaults in parentheses).
#[derive(Clone, Debug, PartialEq)]
pub struct OnlineConfig {
    /// Environment steps in total.
    pub total_steps: usize,
    /// Steps of uniform random actions before planning starts (`max(1000, 5·T)`).
    pub seed_steps: usize,
    /// Updates per environment step after the seed phase (1).
    pub updates_per_step: usize,
    /// Segments per update (256).
    pub batch_size: usize,
    /// Transitions per segment (3).
    pub horizon: usize,
    /// Replay capacity in transitions (`min(1e6, total_steps)`).
    pub buffer_capacity: usize,
    /// Root seed of every random choice.
    pub seed: u64,
}

impl OnlineConfig {
    /// Checks the sizes the loop needs (a batch, a segment length, room for a segment).
    pub fn validate(&self) -> Result<(), PlanError> {
        let bad =
            |name: &'static str, reason: String| Err(PlanError::InvalidArgument { name, reason });
        if self.batch_size == 0 {
            return bad("batch_size", "must be at least 1".into());
        }
        if self.horizon == 0 {
            return bad("horizon", "must be at least 1".into());
        }
        if self.buffer_capacity < self.horizon {
            return bad(
                "buffer_capacity",
                format!(
                    "{} transitions cannot hold a segment of {}",
                    self.buffer_capacity, self.horizon
                ),
            );
        }
        Ok(())
    }
}

/// What the online loop did.
#[derive(Clone, Debug, PartialEq)]
pub struct OnlineReport {
    /// Finished episodes, in order: environment index, return and length.
    pub episodes: Vec<(usize, f64, usize)>,
    /// Updates performed.
    pub updates: usize,
}

/// Runs TD-MPC2's online loop for `config.total_steps` environment steps over the
/// environment mixture `envs` (one uniformly drawn environment per episode).
///
/// At step `seed_steps` it performs `seed_steps` updates in a row, then `updates_per_step`
/// after every later step; sampling fails (an error, not a skip) while the buffer holds no
/// segment, so the seed steps must let at least one long enough episode finish. Episodes enter the
/// buffer when they finish; an unfinished last episode is dropped.
pub fn run_online<E: Env, L: Learner<E>>(
    envs: &mut [E],
    learner: &mut L,
    config: &OnlineConfig,
) -> Result<(OnlineReport, ReplayBuffer<L::Stored>), PlanError> {
    config.validate()?;
    if envs.is_empty() {
        return Err(PlanError::InvalidArgument {
            name: "envs",
            reason: "the mixture needs at least one environment".into(),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut sample_rng = ChaCha8Rng::seed_from_u64(config.seed);
    sample_rng.set_stream(1);
    let mut buffer = ReplayBuffer::new(config.buffer_capacity);
    let mut report = OnlineReport {
        episodes: Vec::new(),
        updates: 0,
    };
    let mut current: Option<(usize, Observation, StoredEpisode<L::Stored>, f64)> = None;
    let mut action = Vec::new();
    for step in 0..config.total_steps {
        let (k, obs, episode, ret) = match current.take() {
            Some(c) => c,
            None => {
                let k = rng.random_range(0..envs.len());
                let obs = envs[k].reset(rng.random());
                learner.begin_episode(&envs[k], &obs)?;
                let episode = StoredEpisode {
                    env_index: k,
                    action_dim: envs[k].action_dim(),
                    observations: vec![learner.store(&envs[k], &obs)],
                    actions: Vec::new(),
                    rewards: Vec::new(),
                    terminated: false,
                };
                (k, obs, episode, 0.0)
            }
        };
        let mut episode = episode;
        let env = &mut envs[k];
        action.resize(env.action_dim(), 0.0);
        if step < config.seed_steps {
            for a in action.iter_mut() {
                *a = rng.random_range(-1.0..1.0);
            }
        } else {
            learner.act(env, &obs, &mut action)?;
        }
        let result = env.step(&action)?;
        episode.actions.extend(action.iter().map(|&a| a as f32));
        episode.rewards.push(result.reward as f32);
        episode
            .observations
            .push(learner.store(env, &result.observation));
        let ret = ret + result.reward;
        if result.done() {
            episode.terminated = result.terminated || result.diverged;
            report.episodes.push((k, ret, episode.len()));
            buffer.push(episode)?;
        } else {
            current = Some((k, result.observation, episode, ret));
        }
        if step >= config.seed_steps {
            let n = if step == config.seed_steps {
                config.seed_steps
            } else {
                config.updates_per_step
            };
            for _ in 0..n {
                let batch = buffer.sample(config.batch_size, config.horizon, &mut sample_rng)?;
                learner.update(&batch)?;
                report.updates += 1;
            }
        }
    }
    Ok((report, buffer))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::point_mass::{PointMassEnv, PointMassSpec};

    fn episode(
        env_index: usize,
        len: usize,
        base: usize,
        terminated: bool,
    ) -> StoredEpisode<usize> {
        StoredEpisode {
            env_index,
            action_dim: 2,
            observations: (base..=base + len).collect(),
            actions: (0..2 * len).map(|i| i as f32).collect(),
            rewards: (0..len).map(|i| (base + i) as f32).collect(),
            terminated,
        }
    }

    #[test]
    fn segments_stay_inside_one_episode_and_cover_all_starts() {
        let mut buffer = ReplayBuffer::new(1000);
        buffer.push(episode(0, 5, 0, true)).unwrap();
        buffer.push(episode(1, 2, 100, false)).unwrap(); // too short for H = 3
        buffer.push(episode(2, 3, 200, false)).unwrap();
        // Starts: 3 in episode 0, none in episode 1, 1 in episode 2.
        assert_eq!(buffer.segment_count(3), 4);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let batch = buffer.sample(400, 3, &mut rng).unwrap();
        let mut seen = std::collections::BTreeMap::new();
        for s in &batch {
            let first = s.observations[0];
            // Consecutive observations of one episode, rewards aligned with them.
            assert_eq!(s.observations.len(), 4);
            assert!(s.observations.windows(2).all(|w| w[1] == w[0] + 1));
            assert_eq!(s.rewards[0], first as f32);
            assert_eq!(s.actions.len(), 6);
            assert_eq!(s.env_index, first / 100);
            assert_eq!(s.terminal, first == 2, "only the segment ending episode 0");
            *seen.entry(first).or_insert(0) += 1;
        }
        assert_eq!(seen.keys().copied().collect::<Vec<_>>(), vec![0, 1, 2, 200]);
        // Uniform over the 4 starts: each near 100 of 400.
        assert!(seen.values().all(|&c| (60..140).contains(&c)), "{seen:?}");
        let again = buffer
            .sample(400, 3, &mut ChaCha8Rng::seed_from_u64(0))
            .unwrap();
        assert_eq!(batch, again);
        assert!(buffer.sample(1, 9, &mut rng).is_err());
    }

    #[test]
    fn the_oldest_episodes_are_evicted_beyond_capacity() {
        let mut buffer = ReplayBuffer::new(6);
        buffer.push(episode(0, 4, 0, false)).unwrap();
        buffer.push(episode(1, 4, 100, false)).unwrap();
        assert_eq!(buffer.episodes().len(), 1);
        assert_eq!(buffer.transitions(), 4);
        assert_eq!(buffer.episodes().next().unwrap().env_index, 1);
        let mut bad = episode(0, 3, 0, false);
        bad.actions.pop();
        assert!(buffer.push(bad).is_err());
    }

    /// Records the updates and acts with zero actions.
    #[derive(Default)]
    struct Counting {
        updates: usize,
        acted: usize,
        batch_dims: Vec<usize>,
    }

    impl Controller<PointMassEnv> for Counting {
        fn act(
            &mut self,
            _env: &PointMassEnv,
            _obs: &Observation,
            action: &mut [f64],
        ) -> Result<(), PlanError> {
            self.acted += 1;
            action.fill(0.0);
            Ok(())
        }
    }

    impl Learner<PointMassEnv> for Counting {
        type Stored = Vec<f64>;
        fn store(&self, _env: &PointMassEnv, observation: &Observation) -> Vec<f64> {
            observation.vector.clone()
        }
        fn update(&mut self, batch: &[Segment<'_, Vec<f64>>]) -> Result<(), PlanError> {
            self.updates += 1;
            self.batch_dims.extend(batch.iter().map(|s| s.action_dim));
            Ok(())
        }
    }

    #[test]
    fn the_loop_seeds_pretrains_and_then_updates_per_step() {
        let mk = |goal: Vec<f64>| {
            PointMassEnv::new(PointMassSpec {
                max_steps: 10,
                ..PointMassSpec::new(goal)
            })
        };
        let mut envs = vec![mk(vec![1.0; 3]), mk(vec![0.5; 6])];
        let config = OnlineConfig {
            total_steps: 100,
            seed_steps: 30,
            updates_per_step: 2,
            batch_size: 8,
            horizon: 3,
            buffer_capacity: 1000,
            seed: 4,
        };
        let mut learner = Counting::default();
        let (report, buffer) = run_online(&mut envs, &mut learner, &config).unwrap();
        assert_eq!(report.updates, 30 + 69 * 2);
        assert_eq!(learner.updates, report.updates);
        assert_eq!(learner.acted, 70);
        assert_eq!(report.episodes.len(), 10);
        assert_eq!(buffer.transitions(), 100);
        // Both morphologies of the mixture ran and were sampled with their own dimension.
        assert!(learner.batch_dims.contains(&3) && learner.batch_dims.contains(&6));
        let first = run_online(&mut envs, &mut Counting::default(), &config)
            .unwrap()
            .0;
        assert_eq!(first, report, "seeded");
        let bad = OnlineConfig {
            batch_size: 0,
            ..config.clone()
        };
        assert!(matches!(
            run_online(&mut envs, &mut Counting::default(), &bad),
            Err(PlanError::InvalidArgument {
                name: "batch_size",
                ..
            })
        ));
        // Seed steps that end before any episode finished: sampling fails loudly.
        let early = OnlineConfig {
            seed_steps: 5,
            ..config
        };
        assert!(run_online(&mut envs, &mut Counting::default(), &early).is_err());
    }
}
