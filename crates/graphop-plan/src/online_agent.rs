//! The TD-MPC2-style online agent over a graph world model.

use crate::agent::{Learner, ReplayBuffer};
use crate::config::MppiConfig;
use crate::error::PlanError;
use crate::eval::{Controller, EvaluationEnv, write_action};
use crate::known_reward::{DecodedLayout, TaskReward};
use crate::mppi::{ActMode, Mppi, PlanOptions, Scoring, WarmStart};
use crate::wm_planner::{TerminalValue, WorldModelPlanner};
use graphop_morph::{MorphologyGraph, Segment, SegmentBatch, SegmentSource, StaticGraph};
use graphop_sim::{
    EDGE_FEATURE_DIM, Env, EnvConfig, LocomotionEnv, NODE_FEATURE_DIM, Observation, SimError, Step,
    Task,
};
use graphop_tensor::Tensor;
use graphop_wm::trainer::{StepReport, TrainConfig, Trainable, Trainer, step_seed};
use graphop_wm::{GraphOpWm, MorphologyBatch, MorphologyContext, ObservationBatch, WorldModel};
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A locomotion environment together with the static graph of its morphology (what the
/// morphology encoder reads; the simulator does not carry it).
pub struct MorphologyEnv {
    env: LocomotionEnv,
    statics: StaticGraph,
}

impl std::fmt::Debug for MorphologyEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MorphologyEnv")
            .field("task", &self.env.task())
            .field("nodes", &self.statics.topology().num_nodes())
            .field("actuators", &self.env.action_dim())
            .finish()
    }
}

impl MorphologyEnv {
    /// Pairs `env` with its morphology's static graph, checking that the graph's nodes and
    /// joint edges are the simulator's feature rows.
    pub fn new(env: LocomotionEnv, statics: StaticGraph) -> Result<MorphologyEnv, PlanError> {
        let t = statics.topology();
        let layout = env.layout();
        if t.num_nodes() != layout.n_nodes()
            || t.edges().len() != layout.n_edges()
            || t.actuator_edges().len() != env.action_dim()
        {
            return Err(PlanError::InvalidArgument {
                name: "statics",
                reason: format!(
                    "graph of {} nodes, {} joints, {} actuators; simulator {}, {}, {}",
                    t.num_nodes(),
                    t.edges().len(),
                    t.actuator_edges().len(),
                    layout.n_nodes(),
                    layout.n_edges(),
                    env.action_dim()
                ),
            });
        }
        Ok(MorphologyEnv { env, statics })
    }

    /// Compiles `mjcf` as `task` and builds its graph from the same text.
    pub fn from_mjcf(
        task: Task,
        mjcf: &str,
        config: EnvConfig,
    ) -> Result<MorphologyEnv, PlanError> {
        let env = LocomotionEnv::from_mjcf(task, mjcf, config)?;
        let graph =
            MorphologyGraph::from_mjcf_str(mjcf).map_err(|e| PlanError::InvalidArgument {
                name: "mjcf",
                reason: format!("morphology graph: {e}"),
            })?;
        let statics = StaticGraph::of(&graph).map_err(|e| PlanError::InvalidArgument {
            name: "mjcf",
            reason: format!("morphology graph: {e}"),
        })?;
        MorphologyEnv::new(env, statics)
    }

    /// The simulator environment.
    pub fn env(&self) -> &LocomotionEnv {
        &self.env
    }

    /// The morphology's static graph.
    pub fn statics(&self) -> &StaticGraph {
        &self.statics
    }
}

impl Env for MorphologyEnv {
    fn reset(&mut self, seed: u64) -> Observation {
        self.env.reset(seed)
    }
    fn step(&mut self, action: &[f64]) -> Result<Step, SimError> {
        self.env.step(action)
    }
    fn action_dim(&self) -> usize {
        self.env.action_dim()
    }
    fn observation_dim(&self) -> usize {
        self.env.observation_dim()
    }
    fn dt(&self) -> f64 {
        self.env.dt()
    }
}

impl EvaluationEnv for MorphologyEnv {
    fn health_termination_on(&self) -> bool {
        self.env.health_termination_on()
    }
}

/// What the replay buffer stores per step: the dynamic graph features, the gymnasium
/// observation and the health flag, in the model's `f32`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// `N × NODE_FEATURE_DIM` per-body features.
    pub node_features: Vec<f32>,
    /// `|E_joint| × 2`: joint position and velocity.
    pub edge_state: Vec<f32>,
    /// The gymnasium observation vector.
    pub observation: Vec<f32>,
    /// gymnasium's `is_healthy` of the state.
    pub healthy: bool,
}

impl StepRecord {
    /// The record of `observation` (which must carry features).
    #[allow(clippy::cast_possible_truncation)] // the model computes in f32
    pub fn of(observation: &Observation, healthy: bool) -> StepRecord {
        StepRecord {
            node_features: observation.nodes.iter().map(|&x| x as f32).collect(),
            edge_state: observation
                .edges
                .chunks_exact(EDGE_FEATURE_DIM)
                .flat_map(|e| [e[0] as f32, e[1] as f32])
                .collect(),
            observation: observation.vector.iter().map(|&x| x as f32).collect(),
            healthy,
        }
    }
}

/// The observation of one graph as the world model encodes it.
pub fn observation_batch(observation: &Observation) -> Result<ObservationBatch, PlanError> {
    let r = StepRecord::of(observation, true);
    let bad = |e: graphop_tensor::TensorError| PlanError::model("observation", e);
    if r.node_features.is_empty() || r.edge_state.is_empty() {
        return Err(PlanError::InvalidArgument {
            name: "observation",
            reason: "no dynamic features: build the environment with features on".into(),
        });
    }
    Ok(ObservationBatch {
        node_features: Tensor::from_slice(
            r.node_features.len() / NODE_FEATURE_DIM,
            NODE_FEATURE_DIM,
            &r.node_features,
        )
        .map_err(bad)?,
        joint_state: Tensor::from_slice(r.edge_state.len() / 2, 2, &r.edge_state).map_err(bad)?,
        flat: Some(Tensor::from_slice(1, r.observation.len(), &r.observation).map_err(bad)?),
    })
}

/// graphop-morph's [`SegmentSource`] over a replay buffer of [`StepRecord`]s: batch `k` is
/// drawn from its seed, uniformly over all segments of all stored episodes, and packed with
/// the static graphs of the morphologies it touches (`statics[i]` is environment `i` of the
/// mixture).
#[derive(Debug)]
pub struct ReplaySource<'a> {
    buffer: &'a ReplayBuffer<StepRecord>,
    statics: &'a [StaticGraph],
    obs_dim: usize,
}

impl<'a> ReplaySource<'a> {
    /// A source over `buffer`, whose episodes ran on the morphologies `statics`, with
    /// observation vectors of width `obs_dim`.
    pub fn new(
        buffer: &'a ReplayBuffer<StepRecord>,
        statics: &'a [StaticGraph],
        obs_dim: usize,
    ) -> ReplaySource<'a> {
        ReplaySource {
            buffer,
            statics,
            obs_dim,
        }
    }
}

impl SegmentSource for ReplaySource<'_> {
    type Error = PlanError;

    fn next_batch(
        &mut self,
        seed: u64,
        batch_size: usize,
        horizon: usize,
    ) -> Result<SegmentBatch, PlanError> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let drawn = self.buffer.sample(batch_size, horizon, &mut rng)?;
        let mut used: Vec<usize> = Vec::new();
        let mut graphs: Vec<StaticGraph> = Vec::new();
        let mut segments = Vec::with_capacity(drawn.len());
        for s in &drawn {
            let statics =
                self.statics
                    .get(s.env_index)
                    .ok_or_else(|| PlanError::InvalidArgument {
                        name: "segment",
                        reason: format!(
                            "environment {} of a mixture of {} morphologies",
                            s.env_index,
                            self.statics.len()
                        ),
                    })?;
            let graph = match used.iter().position(|&u| u == s.env_index) {
                Some(g) => g,
                None => {
                    used.push(s.env_index);
                    graphs.push(statics.clone());
                    used.len() - 1
                }
            };
            let cat = |f: fn(&StepRecord) -> &[f32]| -> Vec<f32> {
                s.observations
                    .iter()
                    .flat_map(|o| f(o).iter().copied())
                    .collect()
            };
            segments.push(Segment {
                graph,
                node_features: cat(|o| &o.node_features),
                edge_state: cat(|o| &o.edge_state),
                actions: s.actions.to_vec(),
                rewards: s.rewards.to_vec(),
                terminated: (0..horizon)
                    .map(|t| s.terminal && t + 1 == horizon)
                    .collect(),
                healthy: s.observations.iter().map(|o| o.healthy).collect(),
                observations: cat(|o| &o.observation),
            });
        }
        SegmentBatch::from_segments(graphs, &segments, horizon, self.obs_dim).map_err(|e| {
            PlanError::InvalidArgument {
                name: "segment batch",
                reason: e.to_string(),
            }
        })
    }
}

/// Settings of an [`OnlineAgent`].
#[derive(Clone, Debug, PartialEq)]
pub struct AgentConfig {
    /// The planner.
    pub mppi: MppiConfig,
    /// The trainer: batch size, segment length, learning rate, clipping, Polyak rates and
    /// seed. Its `steps` and `checkpoint_every` are overridden (the online loop decides how
    /// many updates run and when checkpoints are written).
    pub train: TrainConfig,
}

/// Random stream id of the planner's per-step seeds.
const STREAM_PLAN: u64 = 21;

/// The online agent: MPPI through the current world model, trained from its replay buffer.
///
/// The TD-MPC2-style online agent over a graph world model: [`OnlineAgent`] is a
/// [`Learner`] that plans with MPPI through its current model (policy prior and terminal
/// value included) and trains that model with graphop-wm's [`Trainer`] on segments of its
/// replay buffer, served through graphop-morph's [`SegmentSource`] ([`ReplaySource`]).
///
/// Episodes of one run may come from morphologies with different actuator counts: the
/// buffer stores each step's dynamic graph features ([`StepRecord`]), and a batch packs
/// segments of several morphologies with their static graphs, as the offline datasets do.
/// The termination flag of a segment's last transition is the episode's own (health
/// termination is on online, as in gymnasium), and the TD target `r + γ(1 − d)V̄` reads it.
///
/// Random state: the planner is reseeded at every environment step from `(seed, step)`, and
/// the trainer draws batch `k` from `(seed, k)`; with the trainer's checkpoints (parameters,
/// Adam moments, target value, Q scale) and the warm start saved by the loop, a resumed run
/// is bit-identical to an uninterrupted one.
pub struct OnlineAgent<M: WorldModel + Trainable + Clone = GraphOpWm> {
    trainer: Trainer<M>,
    /// The planner's copy of the model (the trainer owns the trained one), synced after
    /// every update.
    planning: M,
    synced_at: Option<u64>,
    statics: Vec<StaticGraph>,
    obs_dim: usize,
    mppi: Mppi,
    seed: u64,
    warm: WarmStart,
    mode: ActMode,
    known_reward: bool,
    morphology: Option<MorphologyBatch>,
    contexts: Option<Vec<MorphologyContext>>,
    step: Option<usize>,
    last_update: Option<StepReport>,
}

impl<M: WorldModel + Trainable + Clone> std::fmt::Debug for OnlineAgent<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OnlineAgent")
            .field("model", &self.planning.name())
            .field("updates", &self.trainer.step_count())
            .field("morphologies", &self.statics.len())
            .field("mode", &self.mode)
            .finish()
    }
}

/// The in-episode state an agent checkpoints: its warm start.
#[derive(Serialize, Deserialize)]
struct EpisodeState {
    warm: Option<(usize, usize, Vec<f32>)>,
}

impl<M: WorldModel + Trainable + Clone> OnlineAgent<M> {
    /// An agent training `model` on the morphologies `statics` (environment `i` of the
    /// mixture has graph `statics[i]`) with observation vectors of width `obs_dim`, writing
    /// the trainer's checkpoints and `losses.csv` to `dir` and resuming from its latest
    /// checkpoint there. It acts in training mode (TD-MPC2's exploration noise).
    pub fn new(
        model: M,
        statics: Vec<StaticGraph>,
        obs_dim: usize,
        config: AgentConfig,
        dir: &Path,
    ) -> Result<OnlineAgent<M>, PlanError> {
        if statics.is_empty() {
            return Err(PlanError::InvalidArgument {
                name: "statics",
                reason: "the mixture needs at least one morphology".into(),
            });
        }
        let seed = config.train.seed;
        let train = TrainConfig {
            steps: u64::MAX,
            checkpoint_every: u64::MAX,
            ..config.train
        };
        let planning = model.clone();
        let trainer = Trainer::new(model, train, dir).map_err(PlanError::Train)?;
        Ok(OnlineAgent {
            trainer,
            planning,
            synced_at: None,
            statics,
            obs_dim,
            mppi: Mppi::new(config.mppi, step_seed(seed, 0, STREAM_PLAN))?,
            seed,
            warm: WarmStart::new(),
            mode: ActMode::Train,
            known_reward: false,
            morphology: None,
            contexts: None,
            step: None,
            last_update: None,
        })
    }

    /// Acts in `mode` from now on (evaluation: no exploration noise).
    pub fn set_mode(&mut self, mode: ActMode) {
        self.mode = mode;
    }

    /// Scores candidates with the task's true reward on the decoded observation instead of
    /// the reward head (the known-reward diagnostic, paper Sec. "Reward, Value, and
    /// Variable-Action Heads"), or not.
    pub fn set_known_reward(&mut self, on: bool) {
        self.known_reward = on;
    }

    /// Restarts the planner's random stream at `seed`. Evaluation calls it before its
    /// episodes, so that they act the same whether the agent was just trained (its stream
    /// where training left it) or restored from a checkpoint.
    pub fn reseed_planner(&mut self, seed: u64) {
        self.step = None;
        self.mppi.reseed(seed);
    }

    /// The trained model.
    pub fn model(&self) -> &M {
        self.trainer.model()
    }

    /// The report of the latest update, if any ran in this process.
    pub fn last_update(&self) -> Option<&StepReport> {
        self.last_update.as_ref()
    }

    /// Copies the trained parameters into the planner's model when they changed.
    fn sync(&mut self) {
        let at = self.trainer.step_count();
        if self.synced_at == Some(at) {
            return;
        }
        let src = Trainable::params(self.trainer.model());
        let dst = Trainable::params_mut(&mut self.planning);
        for (id, _, value) in src.iter() {
            dst.get_mut(id).data_mut().copy_from_slice(value.data());
        }
        self.synced_at = Some(at);
        self.contexts = None;
    }
}

impl<M: WorldModel + Trainable + Clone> Controller<MorphologyEnv> for OnlineAgent<M> {
    fn begin_episode(&mut self, env: &MorphologyEnv, _obs: &Observation) -> Result<(), PlanError> {
        self.morphology = Some(
            MorphologyBatch::from_static_graphs(&[env.statics()])
                .map_err(|e| PlanError::model("morphology", e))?,
        );
        self.contexts = None;
        self.warm.reset();
        Ok(())
    }

    fn act(
        &mut self,
        env: &MorphologyEnv,
        observation: &Observation,
        action: &mut [f64],
    ) -> Result<(), PlanError> {
        self.sync();
        let morphology = self.morphology.as_ref().ok_or(PlanError::InvalidArgument {
            name: "episode",
            reason: "act before begin_episode".into(),
        })?;
        let config = self.mppi.config().clone();
        let contexts = match self.contexts.take() {
            Some(c) => c,
            None => WorldModelPlanner::for_config(&mut self.planning, morphology, &config)
                .map_err(|e| PlanError::model("prepare", e))?
                .into_contexts(),
        };
        let mut planner = WorldModelPlanner::from_parts(
            &mut self.planning,
            contexts,
            env.action_dim(),
            TerminalValue::Value,
        );
        if let Some(step) = self.step.take() {
            self.mppi
                .reseed(step_seed(self.seed, step as u64, STREAM_PLAN));
        }
        let known = self.known_reward.then(|| {
            let e = env.env();
            TaskReward::new(
                e.task(),
                e.model().nq(),
                e.dt(),
                DecodedLayout::GymObservation,
                e.config().terminate_when_unhealthy,
            )
        });
        let options = PlanOptions {
            mode: self.mode,
            scoring: match &known {
                Some(k) => Scoring::Known(k),
                None => Scoring::Model,
            },
        };
        let obs = observation_batch(observation)?;
        let plan = self.mppi.plan(&mut planner, &obs, &mut self.warm, &options);
        self.contexts = Some(planner.into_contexts());
        write_action(&plan?.action, action)
    }
}

impl<M: WorldModel + Trainable + Clone> Learner<MorphologyEnv> for OnlineAgent<M> {
    type Stored = StepRecord;

    fn store(&self, env: &MorphologyEnv, observation: &Observation) -> StepRecord {
        StepRecord::of(observation, env.env().is_healthy())
    }

    fn begin_step(&mut self, step: usize) {
        self.step = Some(step);
    }

    fn update(&mut self, buffer: &ReplayBuffer<StepRecord>) -> Result<(), PlanError> {
        let mut source = ReplaySource::new(buffer, &self.statics, self.obs_dim);
        let report = self.trainer.step(&mut source).map_err(PlanError::Train)?;
        self.last_update = Some(report);
        Ok(())
    }

    fn updates(&self) -> u64 {
        self.trainer.step_count()
    }

    fn save_checkpoint(&mut self) -> Result<(), PlanError> {
        self.trainer.save_checkpoint().map_err(PlanError::Train)
    }

    fn episode_state(&self) -> serde_json::Value {
        let state = EpisodeState {
            warm: self.warm.parts().map(|(h, a, m)| (h, a, m.to_vec())),
        };
        serde_json::to_value(state).expect("plain data serializes")
    }

    fn restore_episode_state(&mut self, state: &serde_json::Value) -> Result<(), PlanError> {
        let state: EpisodeState =
            serde_json::from_value(state.clone()).map_err(|e| PlanError::InvalidArgument {
                name: "agent episode state",
                reason: e.to_string(),
            })?;
        self.warm = match state.warm {
            None => WarmStart::new(),
            Some((h, a, mean)) => WarmStart::from_parts(h, a, mean)?,
        };
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::{Checkpointing, OnlineConfig, OnlineReport, run_online};
    use graphop_wm::{FeatureDims, WmConfig};
    use std::path::PathBuf;

    fn hopper_xml() -> String {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/models/hopper.xml");
        std::fs::read_to_string(path).unwrap()
    }

    /// The canonical hopper and one with a thicker (heavier) torso.
    fn mixture() -> Vec<MorphologyEnv> {
        let xml = hopper_xml();
        let thick = xml.replace(
            r#"size="0.05 0.19999999999999996""#,
            r#"size="0.08 0.19999999999999996""#,
        );
        assert_ne!(xml, thick, "the torso edit applies");
        [xml, thick]
            .iter()
            .map(|x| MorphologyEnv::from_mjcf(Task::Hopper, x, EnvConfig::gymnasium(Task::Hopper)))
            .collect::<Result<_, _>>()
            .unwrap()
    }

    fn tmpdir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("graphop-plan-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    fn agent(envs: &[MorphologyEnv], dir: &Path) -> OnlineAgent {
        let statics: Vec<StaticGraph> = envs.iter().map(|e| e.statics().clone()).collect();
        let cfg = WmConfig {
            dims: FeatureDims::morph_schema(statics[0].topology().num_types()),
            ..WmConfig::tiny()
        };
        let config = AgentConfig {
            mppi: MppiConfig {
                horizon: 2,
                iterations: 2,
                samples: 12,
                elites: 4,
                policy_samples: 3,
                ..MppiConfig::reference()
            },
            train: TrainConfig {
                batch_size: 4,
                paired_batch_size: 0,
                horizon: 2,
                lr: 1e-3,
                seed: 5,
                ..TrainConfig::default()
            },
        };
        let obs = envs[0].observation_dim();
        OnlineAgent::new(GraphOpWm::new(cfg, 2).unwrap(), statics, obs, config, dir).unwrap()
    }

    fn online(dir: &Path) -> OnlineConfig {
        OnlineConfig {
            total_steps: 80,
            seed_steps: 40,
            updates_per_step: 1,
            buffer_capacity: 1000,
            seed: 9,
            checkpoint: Some(Checkpointing {
                dir: dir.join("loop"),
                every: 10,
            }),
        }
    }

    fn bits(agent: &OnlineAgent) -> Vec<u32> {
        Trainable::params(agent.model())
            .iter()
            .flat_map(|(_, _, v)| v.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>())
            .collect()
    }

    /// Fails at the `fail_at`-th planned action, as a killed process would stop.
    struct Killed {
        inner: OnlineAgent,
        acts_left: usize,
    }

    impl Controller<MorphologyEnv> for Killed {
        fn begin_episode(
            &mut self,
            env: &MorphologyEnv,
            obs: &Observation,
        ) -> Result<(), PlanError> {
            self.inner.begin_episode(env, obs)
        }
        fn act(
            &mut self,
            env: &MorphologyEnv,
            obs: &Observation,
            action: &mut [f64],
        ) -> Result<(), PlanError> {
            if self.acts_left == 0 {
                return Err(PlanError::InvalidArgument {
                    name: "test",
                    reason: "killed".into(),
                });
            }
            self.acts_left -= 1;
            self.inner.act(env, obs, action)
        }
    }

    impl Learner<MorphologyEnv> for Killed {
        type Stored = StepRecord;
        fn store(&self, env: &MorphologyEnv, obs: &Observation) -> StepRecord {
            self.inner.store(env, obs)
        }
        fn begin_step(&mut self, step: usize) {
            self.inner.begin_step(step);
        }
        fn update(&mut self, buffer: &ReplayBuffer<StepRecord>) -> Result<(), PlanError> {
            self.inner.update(buffer)
        }
        fn updates(&self) -> u64 {
            self.inner.updates()
        }
        fn save_checkpoint(&mut self) -> Result<(), PlanError> {
            self.inner.save_checkpoint()
        }
        fn episode_state(&self) -> serde_json::Value {
            self.inner.episode_state()
        }
        fn restore_episode_state(&mut self, s: &serde_json::Value) -> Result<(), PlanError> {
            self.inner.restore_episode_state(s)
        }
    }

    #[test]
    fn replay_batches_mix_morphologies_and_flag_only_true_terminations() {
        let mut envs = mixture();
        let mut buffer = ReplayBuffer::new(10_000);
        for (k, env) in envs.iter_mut().enumerate() {
            let obs = env.reset(k as u64);
            let mut observations = vec![StepRecord::of(&obs, env.env().is_healthy())];
            let (mut actions, mut rewards) = (Vec::new(), Vec::new());
            let terminated = loop {
                let step = env.step(&[1.0, -1.0, 1.0]).unwrap();
                actions.extend([1.0f32, -1.0, 1.0]);
                rewards.push(step.reward as f32);
                observations.push(StepRecord::of(&step.observation, step.healthy));
                if step.done() {
                    break step.terminated;
                }
            };
            assert!(terminated, "a hopper under a constant push falls");
            buffer
                .push(crate::agent::StoredEpisode {
                    env_index: k,
                    action_dim: 3,
                    observations,
                    actions,
                    rewards,
                    terminated,
                })
                .unwrap();
        }
        let statics: Vec<StaticGraph> = envs.iter().map(|e| e.statics().clone()).collect();
        let obs_dim = envs[0].observation_dim();
        let mut source = ReplaySource::new(&buffer, &statics, obs_dim);
        let batch = source.next_batch(3, 64, 3).unwrap();
        assert_eq!(batch.batch_size(), 64);
        assert_eq!(batch.statics().len(), 2, "both morphologies drawn");
        assert_eq!(batch, source.next_batch(3, 64, 3).unwrap(), "seeded");
        // Terminal flags only on the last transition of segments that end their episode.
        let flags = batch.terminated();
        assert!(flags[..2 * 64].iter().all(|&d| !d));
        let ends = flags[2 * 64..].iter().filter(|&&d| d).count();
        assert!(
            ends > 0 && ends < 64,
            "{ends} of 64 segments end an episode"
        );
        // Segments whose last observation is unhealthy are exactly the terminal ones.
        for b in 0..64 {
            assert_eq!(batch.healthy()[3 * 64 + b], !flags[2 * 64 + b]);
        }
        assert!(matches!(
            ReplaySource::new(&buffer, &statics[..1], obs_dim).next_batch(1, 64, 3),
            Err(PlanError::InvalidArgument {
                name: "segment",
                ..
            })
        ));
    }

    #[test]
    fn a_killed_online_run_resumes_to_bit_identical_parameters() {
        let (a, b) = (tmpdir("online-a"), tmpdir("online-b"));
        let mut envs = mixture();
        let mut straight = agent(&envs, &a.join("model"));
        let (report, buffer) = run_online(&mut envs, &mut straight, &online(&a)).unwrap();
        assert_eq!(report.updates, 40 + 39);
        assert_eq!(straight.updates(), 79);
        assert!(
            report.episodes.iter().any(|e| e.0 == 0) && report.episodes.iter().any(|e| e.0 == 1)
        );

        // Killed at step 54 (the last checkpoint was after step 50),
        // then restarted with the same command: fresh environments, agent and loop.
        let mut envs = mixture();
        let mut killed = Killed {
            inner: agent(&envs, &b.join("model")),
            acts_left: 54 - 40,
        };
        assert!(run_online(&mut envs, &mut killed, &online(&b)).is_err());
        drop(killed);
        // The checkpoint caught an episode mid-way: the resume replays it.
        let saved: serde_json::Value =
            serde_json::from_slice(&std::fs::read(b.join("loop/online-000000050.json")).unwrap())
                .unwrap();
        assert!(!saved["running"].is_null() && !saved["learner"]["warm"].is_null());
        let mut envs = mixture();
        let mut resumed = agent(&envs, &b.join("model"));
        assert_eq!(
            resumed.updates(),
            40 + 9,
            "the trainer resumed at step 50's updates"
        );
        let (again, again_buffer) = run_online(&mut envs, &mut resumed, &online(&b)).unwrap();
        assert_eq!(again.resumed_at, 50);
        assert_eq!(bits(&resumed), bits(&straight), "bit-identical parameters");
        assert_eq!(
            OnlineReport {
                resumed_at: 0,
                ..again
            },
            report
        );
        assert_eq!(again_buffer, buffer);
        // Evaluation acts the same from the agent that just trained (its planner stream where
        // training left it) and from one restored from the finished run's checkpoint.
        let mut restored = agent(&mixture(), &b.join("model"));
        let mut env = mixture().remove(0);
        let mut evaluate = |a: &mut OnlineAgent| {
            a.set_mode(ActMode::Eval);
            a.reseed_planner(7);
            crate::eval::run_episodes(&mut env, a, &[3, 4], 15).unwrap()
        };
        assert_eq!(evaluate(&mut straight), evaluate(&mut restored));
        // A changed configuration does not silently resume.
        let other = OnlineConfig {
            seed: 10,
            ..online(&b)
        };
        let mut envs = mixture();
        let mut agent_b = agent(&envs, &b.join("model"));
        assert!(matches!(
            run_online(&mut envs, &mut agent_b, &other),
            Err(PlanError::Checkpoint { .. })
        ));
        let _ = std::fs::remove_dir_all(&a);
        let _ = std::fs::remove_dir_all(&b);
    }
}
