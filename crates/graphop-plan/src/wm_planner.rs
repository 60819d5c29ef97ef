//! Any world model as a planning model.

use crate::config::MppiConfig;
use crate::model::{Decoded, PlanningModel, Transition};
use graphop_tensor::Tensor;
use graphop_wm::{
    Latent, MorphologyBatch, MorphologyContext, ObservationBatch, WmError, WorldModel,
};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Which value head scores the state at the end of a candidate's horizon (the `γ^K V(Ẑ_{t+K})`
/// term of Eq. (planning objective)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TerminalValue {
    /// The online value `V` (`docs/reference-workload.md`'s planning step: "terminal value V").
    #[default]
    Value,
    /// The slowly updated target `V̄`.
    TargetValue,
}

fn input_error(what: &str, reason: String) -> WmError {
    WmError::Input {
        what: what.to_owned(),
        reason,
    }
}

/// A world model bound to one morphology: a [`PlanningModel`] whose observation is an
/// [`ObservationBatch`] of one graph and whose latent batch is a [`Latent`].
///
/// Holds the model by mutable borrow, so that the same model serves episode after episode
/// (and morphology after morphology, whatever their actuator counts) and can be trained
/// between them.
///
/// Any [`graphop_wm::WorldModel`] as a [`PlanningModel`]: the adapter that binds a learned
/// world model to one morphology for an episode (paper Sec. "Model-Based Control with
/// Variable Graphs": "the planner replicates the current graph state across candidates").
///
/// Work placement follows `docs/reference-workload.md` ("Details fixed"): the morphology encoder
/// runs in [`WorldModelPlanner::new`] — once per episode, outside the timed planning step —
/// and its context is repeated there for every batch size MPPI uses (one graph, the policy
/// samples, the candidates), so a planning call only encodes the current observation once,
/// rolls the policy prior once, and runs one batched no-grad pass per rollout step over all
/// candidates of an iteration.
///
/// The mapping onto the model: `step` is `(r̂(z, a), d(z, a))` through
/// [`WorldModel::step`] (no termination head: all `false`), `terminal_value` is `V` or `V̄`
/// ([`TerminalValue`]), `sample_policy` is `tanh(μ + σ·ε)` from the edge policy's
/// `(μ, log σ)` per actuator, and `decode` is the observation head (gymnasium's observation
/// layout, for [`crate::DecodedLayout::GymObservation`] in the known-reward mode).
pub struct WorldModelPlanner<'m, M: WorldModel + ?Sized> {
    model: &'m mut M,
    /// The prepared context of one graph, then its repetitions, each with a distinct graph
    /// count.
    contexts: Vec<MorphologyContext>,
    action_dim: usize,
    terminal: TerminalValue,
}

impl<M: WorldModel + ?Sized> std::fmt::Debug for WorldModelPlanner<'_, M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WorldModelPlanner")
            .field("model", &self.model.name())
            .field(
                "batch_sizes",
                &self.contexts.iter().map(|c| c.graphs()).collect::<Vec<_>>(),
            )
            .field("action_dim", &self.action_dim)
            .field("terminal", &self.terminal)
            .finish()
    }
}

impl<'m, M: WorldModel + ?Sized> WorldModelPlanner<'m, M> {
    /// Prepares the morphology of one graph (the morphology encoder runs here, once) and
    /// repeats its context for every size of `batch_sizes`; other sizes are repeated on
    /// first use.
    pub fn new(
        model: &'m mut M,
        morphology: &MorphologyBatch,
        batch_sizes: &[usize],
    ) -> Result<Self, WmError> {
        if morphology.graphs() != 1 {
            return Err(input_error(
                "planner morphology",
                format!(
                    "binds one graph per episode, got {} graphs",
                    morphology.graphs()
                ),
            ));
        }
        let one = model.prepare(morphology)?;
        let mut planner = Self {
            model,
            contexts: vec![one],
            action_dim: morphology.family().n_actuators(),
            terminal: TerminalValue::default(),
        };
        for &n in batch_sizes {
            planner.context(n)?;
        }
        Ok(planner)
    }

    /// [`WorldModelPlanner::new`] with the batch sizes of `config` (`policy_samples` and
    /// `samples`).
    pub fn for_config(
        model: &'m mut M,
        morphology: &MorphologyBatch,
        config: &MppiConfig,
    ) -> Result<Self, WmError> {
        Self::new(model, morphology, &[config.policy_samples, config.samples])
    }

    /// Uses `terminal` as the value at the end of the horizon (default [`TerminalValue::Value`]).
    pub fn with_terminal_value(mut self, terminal: TerminalValue) -> Self {
        self.terminal = terminal;
        self
    }

    /// An adapter over `model` with contexts prepared earlier (the first one of one graph),
    /// for planners that move the contexts between model copies.
    pub(crate) fn from_parts(
        model: &'m mut M,
        contexts: Vec<MorphologyContext>,
        action_dim: usize,
        terminal: TerminalValue,
    ) -> Self {
        Self {
            model,
            contexts,
            action_dim,
            terminal,
        }
    }

    /// The cached contexts, giving the model borrow back.
    pub(crate) fn into_contexts(self) -> Vec<MorphologyContext> {
        self.contexts
    }

    /// The terminal value in use.
    pub fn terminal_value_head(&self) -> TerminalValue {
        self.terminal
    }

    /// The bound model.
    pub fn model(&mut self) -> &mut M {
        self.model
    }

    /// The context of the bound graph repeated `n` times (`n ≥ 1`), from the cache.
    fn context(&mut self, n: usize) -> Result<&MorphologyContext, WmError> {
        if n == 0 {
            return Err(input_error(
                "planner batch",
                "needs at least one state".to_owned(),
            ));
        }
        let at = match self.contexts.iter().position(|c| c.graphs() == n) {
            Some(at) => at,
            None => {
                let repeated = self.contexts[0].repeat(n);
                self.contexts.push(repeated);
                self.contexts.len() - 1
            }
        };
        Ok(&self.contexts[at])
    }

    /// Runs `f` with the model and the context matching `states`.
    fn with_context<T>(
        &mut self,
        states: &Latent,
        f: impl FnOnce(&mut M, &MorphologyContext) -> Result<T, WmError>,
    ) -> Result<T, WmError> {
        self.context(states.graphs)?;
        let ctx = self
            .contexts
            .iter()
            .find(|c| c.graphs() == states.graphs)
            .expect("context() just cached this size");
        f(self.model, ctx)
    }
}

impl<M: WorldModel + ?Sized> PlanningModel for WorldModelPlanner<'_, M> {
    type Observation = ObservationBatch;
    type Latent = Latent;
    type Error = WmError;

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn encode(&mut self, observation: &ObservationBatch) -> Result<Latent, WmError> {
        let z = self.model.encode(&self.contexts[0], observation)?;
        if z.graphs != 1 {
            return Err(input_error(
                "planner observation",
                format!("expected one graph, got {}", z.graphs),
            ));
        }
        Ok(z)
    }

    fn replicate(&mut self, state: &Latent, n: usize) -> Result<Latent, WmError> {
        if state.graphs != 1 {
            return Err(input_error(
                "planner replicate",
                format!("replicates a batch of one state, got {}", state.graphs),
            ));
        }
        Ok(state.repeat(n))
    }

    fn step(&mut self, states: &Latent, actions: &[f32]) -> Result<Transition<Latent>, WmError> {
        let (n, a) = (states.graphs, self.action_dim);
        let actions = Tensor::from_slice(n, a, actions)?;
        let (next, rewards) = self.with_context(states, |m, ctx| m.step(ctx, states, &actions))?;
        Ok(Transition {
            next,
            rewards: rewards.into_vec(),
            terminated: vec![false; n],
        })
    }

    fn terminal_value(
        &mut self,
        states: &Latent,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, WmError> {
        let terminal = self.terminal;
        let v = self.with_context(states, |m, ctx| match terminal {
            TerminalValue::Value => m.value(ctx, states),
            TerminalValue::TargetValue => m.target_value(ctx, states),
        })?;
        Ok(v.into_vec())
    }

    fn sample_policy(
        &mut self,
        states: &Latent,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<f32>>, WmError> {
        let pi = self.with_context(states, |m, ctx| m.policy(ctx, states))?;
        let actions = pi
            .mean
            .data()
            .iter()
            .zip(pi.log_std.data())
            .map(|(&mu, &log_std)| {
                let eps: f32 = rng.sample(StandardNormal);
                (mu + log_std.exp() * eps).tanh()
            })
            .collect();
        Ok(Some(actions))
    }

    fn decode(&mut self, states: &Latent) -> Result<Option<Decoded>, WmError> {
        let obs = self.with_context(states, |m, ctx| m.decode(ctx, states))?;
        Ok(Some(Decoded {
            dim: obs.cols(),
            values: obs.into_vec(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::known_reward::{DecodedLayout, TaskReward};
    use crate::mppi::{Mppi, PlanOptions, Scoring, WarmStart};
    use graphop_sim::Task;
    use graphop_tensor::Module;
    use graphop_wm::graph_input::FamilyTopology;
    use graphop_wm::{GraphOpWm, WmConfig};
    use rand::SeedableRng;

    fn walker2d() -> FamilyTopology {
        FamilyTopology::new(
            7,
            0,
            vec![0, 1, 2, 3, 1, 2, 3],
            vec![(0, 1), (1, 2), (2, 3), (0, 4), (4, 5), (5, 6)],
            (0..6).collect(),
        )
        .unwrap()
    }

    fn uniform(rows: usize, cols: usize, rng: &mut ChaCha8Rng) -> Tensor {
        Tensor::uniform(rows, cols, -1.0, 1.0, rng)
    }

    /// One graph of `family` with random static attributes and a random observation.
    fn episode(
        cfg: &WmConfig,
        family: FamilyTopology,
        seed: u64,
    ) -> (MorphologyBatch, ObservationBatch) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (n, e) = (family.n_nodes(), family.n_joints());
        let morph = MorphologyBatch::new(
            family,
            1,
            uniform(n, cfg.dims.node_static, &mut rng),
            uniform(e, cfg.dims.edge_static, &mut rng),
        )
        .unwrap();
        let obs = ObservationBatch {
            node_features: uniform(n, cfg.dims.node_dynamic, &mut rng),
            joint_state: uniform(e, 2, &mut rng),
            flat: None,
        };
        (morph, obs)
    }

    /// A tiny GraphOp-WM whose every parameter is jittered: TD-MPC2's initializer zeroes the
    /// reward output layer, and the comparisons below need nonzero rewards.
    fn jittered_model(cfg: &WmConfig, seed: u64) -> GraphOpWm {
        let mut model = GraphOpWm::new(cfg.clone(), seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
        for id in model.params().ids() {
            for x in model.params_mut().get_mut(id).data_mut() {
                *x += rng.random_range(-0.2..0.2);
            }
        }
        model
    }

    fn small_config() -> MppiConfig {
        MppiConfig {
            iterations: 3,
            samples: 48,
            elites: 8,
            policy_samples: 6,
            ..MppiConfig::reference()
        }
    }

    #[test]
    fn one_model_plans_for_hopper_and_walker2d_in_one_process() {
        let cfg = WmConfig::tiny();
        let mut model = jittered_model(&cfg, 1);
        let config = small_config();
        let mut mppi = Mppi::new(config.clone(), 3).unwrap();
        for (family, actuators) in [(FamilyTopology::hopper(), 3), (walker2d(), 6)] {
            let (morph, obs) = episode(&cfg, family, 10 + actuators as u64);
            let mut planner = WorldModelPlanner::for_config(&mut model, &morph, &config).unwrap();
            assert_eq!(planner.action_dim(), actuators);
            let mut warm = WarmStart::new();
            for _ in 0..2 {
                let plan = mppi
                    .plan(&mut planner, &obs, &mut warm, &PlanOptions::eval())
                    .unwrap();
                assert_eq!(plan.action.len(), actuators);
                assert!(plan.action.iter().all(|a| (-1.0..=1.0).contains(a)));
                assert_eq!(plan.mean.len(), config.horizon * actuators);
                assert_eq!(plan.elite_values.len(), config.elites);
                assert!(plan.elite_values.iter().all(|v| v.is_finite()));
                assert!(plan.elite_values.windows(2).all(|w| w[0] >= w[1]));
            }
            assert_eq!(warm.mean().unwrap().len(), config.horizon * actuators);
        }
    }

    #[test]
    fn planning_is_deterministic_per_seed() {
        let cfg = WmConfig::tiny();
        let (morph, obs) = episode(&cfg, FamilyTopology::hopper(), 4);
        let config = small_config();
        let run = |seed: u64| {
            let mut model = jittered_model(&cfg, 1);
            let mut planner = WorldModelPlanner::for_config(&mut model, &morph, &config).unwrap();
            let mut mppi = Mppi::new(config.clone(), seed).unwrap();
            let mut warm = WarmStart::new();
            (0..2)
                .map(|_| {
                    mppi.plan(&mut planner, &obs, &mut warm, &PlanOptions::train())
                        .unwrap()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5)[0].action, run(6)[0].action);
    }

    fn assert_close(a: &[f32], b: &[f32], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}");
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            assert!((x - y).abs() <= 1e-5, "{what}[{k}]: {x} vs {y}");
        }
    }

    #[test]
    fn the_batched_rollout_equals_stepping_candidates_one_by_one() {
        let cfg = WmConfig::tiny();
        let mut model = jittered_model(&cfg, 2);
        let (morph, obs) = episode(&cfg, walker2d(), 7);
        let mut planner = WorldModelPlanner::new(&mut model, &morph, &[5]).unwrap();
        let (n, h, a) = (5, 2, 6);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let actions = uniform(h * n, a, &mut rng).into_vec();
        let root = planner.encode(&obs).unwrap();
        let batched = planner.rollout(&root, &actions, n, true, &mut rng).unwrap();
        let mut states = planner.replicate(&root, n).unwrap();
        for t in 0..h {
            states = planner
                .step(&states, &actions[t * n * a..(t + 1) * n * a])
                .unwrap()
                .next;
        }
        let d = cfg.latent_dim * 7;
        for i in 0..n {
            let mut z = planner.replicate(&root, 1).unwrap();
            for t in 0..h {
                let at = (t * n + i) * a;
                let step = planner.step(&z, &actions[at..at + a]).unwrap();
                assert_close(
                    &step.rewards,
                    &batched.rewards[t * n + i..t * n + i + 1],
                    "reward",
                );
                assert_eq!(step.terminated, vec![false]);
                z = step.next;
            }
            assert_close(
                z.tokens.data(),
                &states.tokens.data()[i * d..(i + 1) * d],
                "latent",
            );
            let v = planner.terminal_value(&z, &mut rng).unwrap();
            assert_close(&v, &batched.terminal_values[i..i + 1], "terminal value");
            let decoded = planner.decode(&z).unwrap().unwrap();
            let all = batched.decoded.as_ref().unwrap();
            assert_eq!((decoded.dim, all.dim), (17, 17), "Walker2d's observation");
            let at = (h * n + i) * all.dim;
            assert_close(&decoded.values, &all.values[at..at + all.dim], "decoded");
        }
        // The candidates differ, so the comparison above is not between copies.
        assert_ne!(batched.rewards[0], batched.rewards[1]);
    }

    #[test]
    fn policy_samples_are_the_squashed_gaussian_of_the_edge_policy() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 3).unwrap();
        let (morph, obs) = episode(&cfg, FamilyTopology::hopper(), 9);
        let mut planner = WorldModelPlanner::new(&mut model, &morph, &[4]).unwrap();
        let root = planner.encode(&obs).unwrap();
        let z = planner.replicate(&root, 4).unwrap();
        let sample = planner
            .sample_policy(&z, &mut ChaCha8Rng::seed_from_u64(1))
            .unwrap()
            .unwrap();
        let ctx = planner.model().prepare(&morph).unwrap().repeat(4);
        let pi = planner.model().policy(&ctx, &z).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let expected: Vec<f32> = pi
            .mean
            .data()
            .iter()
            .zip(pi.log_std.data())
            .map(|(m, s)| {
                let eps: f32 = rng.sample(StandardNormal);
                (m + s.exp() * eps).tanh()
            })
            .collect();
        assert_eq!(sample.len(), 4 * 3);
        assert_close(&sample, &expected, "policy sample");
        // Equal states, independent noise: the four samples differ.
        assert_ne!(sample[..3], sample[3..6]);
    }

    #[test]
    fn the_terminal_value_head_is_selectable() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 4).unwrap();
        let (morph, obs) = episode(&cfg, FamilyTopology::hopper(), 2);
        let ctx = model.prepare(&morph).unwrap();
        let z = model.encode(&ctx, &obs).unwrap();
        let v = model.value(&ctx, &z).unwrap().into_vec();
        // Move V̄ away from V: soft-updating towards V keeps them equal, so perturb V instead.
        let ids = model.heads.value.params();
        for id in ids {
            for x in model.params_mut().get_mut(id).data_mut() {
                *x += 0.1;
            }
        }
        let v_bar = model.target_value(&ctx, &z).unwrap().into_vec();
        let v_new = model.value(&ctx, &z).unwrap().into_vec();
        assert_eq!(v_bar, v, "V̄ is untouched");
        assert_ne!(v_new, v_bar);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut planner = WorldModelPlanner::new(&mut model, &morph, &[]).unwrap();
        let root = planner.encode(&obs).unwrap();
        assert_eq!(planner.terminal_value(&root, &mut rng).unwrap(), v_new);
        let mut planner = planner.with_terminal_value(TerminalValue::TargetValue);
        assert_eq!(planner.terminal_value(&root, &mut rng).unwrap(), v_bar);
    }

    #[test]
    fn known_reward_planning_scores_decoded_observations() {
        let cfg = WmConfig::tiny();
        let mut model = jittered_model(&cfg, 5);
        let (morph, obs) = episode(&cfg, FamilyTopology::hopper(), 6);
        let config = small_config();
        let mut planner = WorldModelPlanner::for_config(&mut model, &morph, &config).unwrap();
        let reward = TaskReward::new(Task::Hopper, 6, 0.008, DecodedLayout::GymObservation, false);
        let options = PlanOptions {
            mode: crate::mppi::ActMode::Eval,
            scoring: Scoring::Known(&reward),
        };
        let mut mppi = Mppi::new(config.clone(), 1).unwrap();
        let known = mppi
            .plan(&mut planner, &obs, &mut WarmStart::new(), &options)
            .unwrap();
        let mut mppi = Mppi::new(config, 1).unwrap();
        let learned = mppi
            .plan(
                &mut planner,
                &obs,
                &mut WarmStart::new(),
                &PlanOptions::eval(),
            )
            .unwrap();
        assert!(known.elite_values.iter().all(|v| v.is_finite()));
        assert_ne!(known.elite_values, learned.elite_values);
    }

    #[test]
    fn a_morphology_of_several_graphs_is_refused() {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), 5).unwrap();
        let (morph, _) = episode(&cfg, FamilyTopology::hopper(), 6);
        let err = WorldModelPlanner::new(&mut model, &morph.repeat(2), &[]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "planner morphology: binds one graph per episode, got 2 graphs"
        );
    }
}
