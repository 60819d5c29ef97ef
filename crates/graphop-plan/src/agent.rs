//! TD-MPC2's online loop, generic over the environment and the learner.

use crate::error::PlanError;
use crate::eval::Controller;
use graphop_sim::{Env, Observation};
use graphop_wm::trainer::step_seed;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};

/// One finished episode: `T + 1` stored observations, `T` actions and rewards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
/// (e.g. the morphology's dynamic features and health flag), acts (planning with its current
/// model), updates from segments it samples from the replay buffer, and checkpoints itself.
///
/// For a resumable loop the learner's random state must be a function of what it is told
/// and what it checkpoints: the loop calls [`Learner::begin_step`] with the step number
/// before every action, and a learner derives its segment draws from its update count.
pub trait Learner<E: Env>: Controller<E> {
    /// What the replay buffer stores per step.
    type Stored: Clone + PartialEq + Serialize + DeserializeOwned;

    /// The stored form of an observation of `env`.
    fn store(&self, env: &E, observation: &Observation) -> Self::Stored;

    /// Called with the (0-based) environment step before its action is chosen.
    fn begin_step(&mut self, _step: usize) {}

    /// One gradient update on segments the learner draws from `buffer`.
    fn update(&mut self, buffer: &ReplayBuffer<Self::Stored>) -> Result<(), PlanError>;

    /// Updates performed so far (after a resume: those of the restored checkpoint).
    fn updates(&self) -> u64;

    /// Writes the learner's checkpoint (parameters, optimizer, target networks) atomically;
    /// a learner without persistent state does nothing.
    fn save_checkpoint(&mut self) -> Result<(), PlanError> {
        Ok(())
    }

    /// State that lives within an episode (e.g. the planner's warm start), saved with the
    /// loop's checkpoint.
    fn episode_state(&self) -> serde_json::Value {
        serde_json::Value::Null
    }

    /// Restores [`Learner::episode_state`] on resume.
    fn restore_episode_state(&mut self, _state: &serde_json::Value) -> Result<(), PlanError> {
        Ok(())
    }
}

/// Where and how often the online loop checkpoints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Checkpointing {
    /// Directory of the loop's `online-<step>.json` files.
    pub dir: PathBuf,
    /// Checkpoint after every this many environment steps (and after the last one).
    pub every: usize,
}

/// Settings of the online loop (TD-MPC2's single-task defaults in parentheses). The batch
/// size and segment length of the updates belong to the learner.
#[derive(Clone, Debug, PartialEq)]
pub struct OnlineConfig {
    /// Environment steps in total.
    pub total_steps: usize,
    /// Steps of uniform random actions before planning starts (`max(1000, 5·T)`).
    pub seed_steps: usize,
    /// Updates per environment step after the seed phase (1).
    pub updates_per_step: usize,
    /// Replay capacity in transitions (`min(1e6, total_steps)`).
    pub buffer_capacity: usize,
    /// Root seed of every random choice.
    pub seed: u64,
    /// Periodic checkpoints and resume (`None`: neither).
    pub checkpoint: Option<Checkpointing>,
}

impl OnlineConfig {
    /// Checks the sizes the loop needs.
    pub fn validate(&self) -> Result<(), PlanError> {
        let bad =
            |name: &'static str, reason: String| Err(PlanError::InvalidArgument { name, reason });
        if self.buffer_capacity == 0 {
            return bad("buffer_capacity", "must be at least 1".into());
        }
        if let Some(c) = &self.checkpoint
            && c.every == 0
        {
            return bad("checkpoint.every", "must be at least 1".into());
        }
        Ok(())
    }

    /// The settings that must not change between a run and its resume, as text.
    fn fingerprint(&self) -> String {
        format!(
            "total_steps={} seed_steps={} updates_per_step={} buffer_capacity={} seed={}",
            self.total_steps,
            self.seed_steps,
            self.updates_per_step,
            self.buffer_capacity,
            self.seed
        )
    }
}

/// What the online loop did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OnlineReport {
    /// Finished episodes, in order: environment index, return and length.
    pub episodes: Vec<(usize, f64, usize)>,
    /// Updates performed.
    pub updates: usize,
    /// The environment step the run resumed at (0 for a fresh run).
    pub resumed_at: usize,
}

/// Random stream ids of the loop's seeds.
const STREAM_EPISODE: u64 = 11;
const STREAM_SEED_ACTION: u64 = 12;

/// The episode running at a checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Running<S> {
    reset_seed: u64,
    episode: StoredEpisode<S>,
    ret: f64,
}

/// Everything of the loop a checkpoint holds (as read back).
#[derive(Clone, Debug, Deserialize)]
struct LoopState<S> {
    config: String,
    step: usize,
    episodes_started: u64,
    learner_updates: u64,
    report: OnlineReport,
    buffer: ReplayBuffer<S>,
    running: Option<Running<S>>,
    learner: serde_json::Value,
}

/// [`LoopState`] as written, borrowing the loop's state.
#[derive(Serialize)]
struct LoopStateRef<'a, S> {
    config: &'a str,
    step: usize,
    episodes_started: u64,
    learner_updates: u64,
    report: &'a OnlineReport,
    buffer: &'a ReplayBuffer<S>,
    running: Option<Running<&'a S>>,
    learner: serde_json::Value,
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> PlanError {
    PlanError::Checkpoint {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// The loop checkpoints in `dir`, newest first.
fn loop_files(dir: &Path) -> Result<Vec<(usize, PathBuf)>, PlanError> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| io_error(dir, e))? {
        let path = entry.map_err(|e| io_error(dir, e))?.path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if let Some(step) = name
            .strip_prefix("online-")
            .and_then(|n| n.strip_suffix(".json"))
            .and_then(|n| n.parse::<usize>().ok())
        {
            files.push((step, path));
        }
    }
    files.sort_by_key(|f| std::cmp::Reverse(f.0));
    Ok(files)
}

fn write_loop_state<S: Serialize>(
    dir: &Path,
    state: &LoopStateRef<'_, S>,
) -> Result<(), PlanError> {
    std::fs::create_dir_all(dir).map_err(|e| io_error(dir, e))?;
    let path = dir.join(format!("online-{:09}.json", state.step));
    let tmp = dir.join(format!("online-{:09}.json.tmp", state.step));
    let text = serde_json::to_vec(state).map_err(|e| io_error(&path, e))?;
    std::fs::write(&tmp, text).map_err(|e| io_error(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| io_error(&path, e))
}

/// Removes all but the two newest loop checkpoints.
fn prune_loop_files(dir: &Path) -> Result<(), PlanError> {
    for (_, path) in loop_files(dir)?.into_iter().skip(2) {
        std::fs::remove_file(&path).map_err(|e| io_error(&path, e))?;
    }
    Ok(())
}

/// The newest loop checkpoint whose update count equals `updates`, if any; an error if
/// checkpoints exist but none matches (or the configuration changed).
fn find_loop_state<S: DeserializeOwned>(
    dir: &Path,
    updates: u64,
    config: &str,
) -> Result<Option<LoopState<S>>, PlanError> {
    let files = loop_files(dir)?;
    for (_, path) in &files {
        let text = std::fs::read(path).map_err(|e| io_error(path, e))?;
        let state: LoopState<S> = serde_json::from_slice(&text).map_err(|e| io_error(path, e))?;
        if state.config != config {
            return Err(io_error(
                path,
                format!(
                    "written by a run with `{}`, this run has `{config}`",
                    state.config
                ),
            ));
        }
        if state.learner_updates == updates {
            return Ok(Some(state));
        }
    }
    if files.is_empty() && updates == 0 {
        return Ok(None);
    }
    Err(io_error(
        dir,
        format!(
            "no loop checkpoint matches the learner's {updates} updates ({} loop files)",
            files.len()
        ),
    ))
}

/// Replays a running episode's actions from its reset seed and returns the observation it
/// reached, checking it against the stored one.
fn replay<E: Env, L: Learner<E>>(
    env: &mut E,
    learner: &mut L,
    running: &Running<L::Stored>,
) -> Result<Observation, PlanError> {
    let mut obs = env.reset(running.reset_seed);
    learner.begin_episode(env, &obs)?;
    let ep = &running.episode;
    let mut action = vec![0.0; ep.action_dim];
    for (t, row) in ep.actions.chunks_exact(ep.action_dim.max(1)).enumerate() {
        for (a, &x) in action.iter_mut().zip(row) {
            *a = f64::from(x);
        }
        let step = env.step(&action)?;
        if step.done() {
            return Err(PlanError::InvalidArgument {
                name: "checkpoint",
                reason: format!("the replayed running episode ended early, at step {t}"),
            });
        }
        obs = step.observation;
    }
    if ep.observations.last() != Some(&learner.store(env, &obs)) {
        return Err(PlanError::InvalidArgument {
            name: "checkpoint",
            reason: "replaying the running episode does not reproduce its stored observation"
                .into(),
        });
    }
    Ok(obs)
}

/// Runs TD-MPC2's online loop for `config.total_steps` environment steps over the
/// environment mixture `envs` (one uniformly drawn environment per episode), resuming from
/// the newest matching checkpoint when [`OnlineConfig::checkpoint`] is set.
///
/// At step `seed_steps` it performs `seed_steps` updates in a row, then `updates_per_step`
/// after every later step; the learner fails (an error, not a skip) while the buffer holds
/// no segment, so the seed steps must let at least one long enough episode finish. Episodes
/// enter the buffer when they finish; an unfinished last episode is dropped.
///
/// The skeleton of TD-MPC2's online loop, generic over the environment and the learner:
/// a replay buffer of finished episodes sampled as fixed-length segments, seed steps of
/// uniform random actions, one burst of pretraining updates when the seed steps end, then
/// `updates_per_step` updates per environment step. One morphology per episode, drawn from
/// a mixture of environments.
///
/// Every random choice of the loop (environment and reset seed of an episode, seed-step
/// actions) is a pure function of [`OnlineConfig::seed`] and a counter (the episode number,
/// the step number), so the loop's random state is its counters; the learner draws its
/// segments and planner noise the same way (see [`Learner`]).
///
/// # Checkpoints
///
/// With [`OnlineConfig::checkpoint`] set, the loop writes its state every `every`
/// environment steps (and after the last one): `online-<step>.json` (written under a
/// temporary name and renamed) holds the step and episode counters, the finished episodes'
/// statistics, the replay buffer, the running episode (its reset seed, the actions taken so
/// far and what was stored) and the learner's in-episode state; then the learner writes its
/// own checkpoint ([`Learner::save_checkpoint`]: model, optimizer, target networks). The two
/// newest loop files are kept, so a kill between the two writes leaves a loop state that
/// matches the learner's last checkpoint by its update count. Restarted with the same
/// configuration, [`run_online`] resumes from the newest matching state: it replays the
/// running episode's actions from its reset seed (the simulator is deterministic), checks
/// that the replay reproduces the stored observation, and continues, ending bit-identical
/// to a run that was never interrupted.
pub fn run_online<E: Env, L: Learner<E>>(
    envs: &mut [E],
    learner: &mut L,
    config: &OnlineConfig,
) -> Result<(OnlineReport, ReplayBuffer<L::Stored>), PlanError> {
    run_online_with(envs, learner, config, |_, _| {})
}

/// [`run_online`], calling `on_step(steps_done, report)` after every environment step (for
/// progress display; also once at the start with the resumed step count).
pub fn run_online_with<E: Env, L: Learner<E>>(
    envs: &mut [E],
    learner: &mut L,
    config: &OnlineConfig,
    mut on_step: impl FnMut(usize, &OnlineReport),
) -> Result<(OnlineReport, ReplayBuffer<L::Stored>), PlanError> {
    config.validate()?;
    if envs.is_empty() {
        return Err(PlanError::InvalidArgument {
            name: "envs",
            reason: "the mixture needs at least one environment".into(),
        });
    }
    let fingerprint = config.fingerprint();
    let mut lp = start_or_resume(envs, learner, config, &fingerprint)?;
    let mut action = Vec::new();
    on_step(lp.step, &lp.report);
    while lp.step < config.total_steps {
        let step = lp.step;
        let current = match lp.current.take() {
            Some(c) => c,
            None => begin_episode(envs, learner, config, &mut lp.episodes_started)?,
        };
        let env = &mut envs[current.env];
        action.resize(env.action_dim(), 0.0);
        learner.begin_step(step);
        choose_action(env, learner, config, step, &current.obs, &mut action)?;
        let result = env.step(&action)?;
        let stored = learner.store(env, &result.observation);
        lp.record(current, &action, stored, result)?;
        update(learner, config, step, &lp.buffer, &mut lp.report)?;
        lp.step += 1;
        on_step(lp.step, &lp.report);
        if let Some(c) = &config.checkpoint
            && (lp.step.is_multiple_of(c.every) || lp.step == config.total_steps)
        {
            lp.checkpoint(&c.dir, &fingerprint, learner)?;
        }
    }
    Ok((lp.report, lp.buffer))
}

/// The episode in progress: its environment, last observation, what is stored of it so
/// far, its return and its reset seed.
struct Current<S> {
    env: usize,
    obs: Observation,
    episode: StoredEpisode<S>,
    ret: f64,
    reset_seed: u64,
}

/// The loop's state between two environment steps.
struct Loop<S> {
    step: usize,
    episodes_started: u64,
    report: OnlineReport,
    buffer: ReplayBuffer<S>,
    current: Option<Current<S>>,
}

/// A fresh loop, or the newest matching checkpoint's with its running episode replayed.
fn start_or_resume<E: Env, L: Learner<E>>(
    envs: &mut [E],
    learner: &mut L,
    config: &OnlineConfig,
    fingerprint: &str,
) -> Result<Loop<L::Stored>, PlanError> {
    let resumed = match &config.checkpoint {
        Some(c) => find_loop_state::<L::Stored>(&c.dir, learner.updates(), fingerprint)?,
        None => None,
    };
    let Some(state) = resumed else {
        return Ok(Loop {
            step: 0,
            episodes_started: 0,
            report: OnlineReport {
                episodes: Vec::new(),
                updates: 0,
                resumed_at: 0,
            },
            buffer: ReplayBuffer::new(config.buffer_capacity),
            current: None,
        });
    };
    let current = match state.running {
        None => None,
        Some(r) => {
            let k = r.episode.env_index;
            if k >= envs.len() {
                return Err(PlanError::InvalidArgument {
                    name: "checkpoint",
                    reason: format!("environment {k} of a mixture of {}", envs.len()),
                });
            }
            let obs = replay(&mut envs[k], learner, &r)?;
            learner.restore_episode_state(&state.learner)?;
            Some(Current {
                env: k,
                obs,
                episode: r.episode,
                ret: r.ret,
                reset_seed: r.reset_seed,
            })
        }
    };
    let mut report = state.report;
    report.resumed_at = state.step;
    Ok(Loop {
        step: state.step,
        episodes_started: state.episodes_started,
        report,
        buffer: state.buffer,
        current,
    })
}

/// Starts episode number `episodes_started` (then counts it): its environment and reset
/// seed are drawn from the loop's seed and that number.
fn begin_episode<E: Env, L: Learner<E>>(
    envs: &mut [E],
    learner: &mut L,
    config: &OnlineConfig,
    episodes_started: &mut u64,
) -> Result<Current<L::Stored>, PlanError> {
    let mut rng =
        ChaCha8Rng::seed_from_u64(step_seed(config.seed, *episodes_started, STREAM_EPISODE));
    *episodes_started += 1;
    let k = rng.random_range(0..envs.len());
    let reset_seed: u64 = rng.random();
    let obs = envs[k].reset(reset_seed);
    learner.begin_episode(&envs[k], &obs)?;
    let episode = StoredEpisode {
        env_index: k,
        action_dim: envs[k].action_dim(),
        observations: vec![learner.store(&envs[k], &obs)],
        actions: Vec::new(),
        rewards: Vec::new(),
        terminated: false,
    };
    Ok(Current {
        env: k,
        obs,
        episode,
        ret: 0.0,
        reset_seed,
    })
}

/// The action of environment step `step`: uniform in `[-1, 1)` during the seed steps, the
/// learner's afterwards, rounded to the f32 the buffer stores so that a replay is exact.
fn choose_action<E: Env, L: Learner<E>>(
    env: &mut E,
    learner: &mut L,
    config: &OnlineConfig,
    step: usize,
    obs: &Observation,
    action: &mut [f64],
) -> Result<(), PlanError> {
    if step < config.seed_steps {
        let mut rng =
            ChaCha8Rng::seed_from_u64(step_seed(config.seed, step as u64, STREAM_SEED_ACTION));
        for a in action.iter_mut() {
            *a = f64::from(rng.random_range(-1.0f32..1.0));
        }
    } else {
        learner.act(env, obs, action)?;
        for a in action.iter_mut() {
            *a = f64::from(*a as f32);
        }
    }
    Ok(())
}

/// The learner's updates after environment step `step`: none during the seed steps,
/// `seed_steps` at once when they end, `updates_per_step` after every later step.
fn update<E: Env, L: Learner<E>>(
    learner: &mut L,
    config: &OnlineConfig,
    step: usize,
    buffer: &ReplayBuffer<L::Stored>,
    report: &mut OnlineReport,
) -> Result<(), PlanError> {
    if step < config.seed_steps {
        return Ok(());
    }
    let n = if step == config.seed_steps {
        config.seed_steps
    } else {
        config.updates_per_step
    };
    for _ in 0..n {
        learner.update(buffer)?;
        report.updates += 1;
    }
    Ok(())
}

impl<S: Clone + Serialize> Loop<S> {
    /// Appends one step to the running episode; a finished episode enters the buffer and
    /// the report.
    fn record(
        &mut self,
        mut current: Current<S>,
        action: &[f64],
        stored: S,
        result: graphop_sim::Step,
    ) -> Result<(), PlanError> {
        let episode = &mut current.episode;
        episode.actions.extend(action.iter().map(|&a| a as f32));
        episode.rewards.push(result.reward as f32);
        episode.observations.push(stored);
        current.ret += result.reward;
        if result.done() {
            current.episode.terminated = result.terminated || result.diverged;
            let len = current.episode.len();
            self.report.episodes.push((current.env, current.ret, len));
            self.buffer.push(current.episode)?;
        } else {
            current.obs = result.observation;
            self.current = Some(current);
        }
        Ok(())
    }

    /// Writes the loop's state, then the learner's checkpoint, then prunes old loop files
    /// (see the module's "Checkpoints").
    fn checkpoint<E: Env, L: Learner<E, Stored = S>>(
        &self,
        dir: &Path,
        fingerprint: &str,
        learner: &mut L,
    ) -> Result<(), PlanError> {
        let state = LoopStateRef {
            config: fingerprint,
            step: self.step,
            episodes_started: self.episodes_started,
            learner_updates: learner.updates(),
            report: &self.report,
            buffer: &self.buffer,
            running: self.current.as_ref().map(|c| Running {
                reset_seed: c.reset_seed,
                episode: StoredEpisode {
                    env_index: c.episode.env_index,
                    action_dim: c.episode.action_dim,
                    observations: c.episode.observations.iter().collect(),
                    actions: c.episode.actions.clone(),
                    rewards: c.episode.rewards.clone(),
                    terminated: c.episode.terminated,
                },
                ret: c.ret,
            }),
            learner: learner.episode_state(),
        };
        write_loop_state(dir, &state)?;
        learner.save_checkpoint()?;
        prune_loop_files(dir)
    }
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
        fn update(&mut self, buffer: &ReplayBuffer<Vec<f64>>) -> Result<(), PlanError> {
            let mut rng = ChaCha8Rng::seed_from_u64(self.updates as u64);
            let batch = buffer.sample(8, 3, &mut rng)?;
            self.updates += 1;
            self.batch_dims.extend(batch.iter().map(|s| s.action_dim));
            Ok(())
        }
        fn updates(&self) -> u64 {
            self.updates as u64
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
            buffer_capacity: 1000,
            seed: 4,
            checkpoint: None,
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
            buffer_capacity: 0,
            ..config.clone()
        };
        assert!(matches!(
            run_online(&mut envs, &mut Counting::default(), &bad),
            Err(PlanError::InvalidArgument {
                name: "buffer_capacity",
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
