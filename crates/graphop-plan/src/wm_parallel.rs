//! The world-model adapter with candidates split over model copies.

use crate::model::{Decoded, PlanningModel, Rollout, Transition};
use crate::wm_planner::{TerminalValue, WorldModelPlanner};
use graphop_wm::{
    Latent, MorphologyBatch, MorphologyContext, ObservationBatch, WmError, WorldModel,
};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// One worker: a model copy and the contexts prepared on it.
struct Worker<M> {
    model: M,
    contexts: Vec<MorphologyContext>,
}

/// A world model bound to one morphology whose [`PlanningModel::rollout`] runs on several
/// copies of the model in parallel; every other call runs on the first copy.
///
/// [`ParallelWorldModelPlanner`]: the world-model adapter of [`WorldModelPlanner`](crate::WorldModelPlanner) with the
/// candidates of an MPPI iteration split into contiguous chunks, one per worker, each chunk
/// one batched no-grad pass per rollout step on the worker's own copy of the model.
///
/// GraphOp-WM's no-grad passes run their matrix products sequentially, so on a multi-core
/// CPU the planner's parallelism lives here, above the kernels: the workers are rayon tasks
/// of the global pool. Every candidate row goes through the same kernels as in the
/// single-worker adapter; only the batch it shares a pass with changes.
pub struct ParallelWorldModelPlanner<M: WorldModel + Clone + Send> {
    workers: Vec<Worker<M>>,
    action_dim: usize,
    terminal: TerminalValue,
}

impl<M: WorldModel + Clone + Send> std::fmt::Debug for ParallelWorldModelPlanner<M> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ParallelWorldModelPlanner")
            .field("workers", &self.workers.len())
            .field("action_dim", &self.action_dim)
            .field("terminal", &self.terminal)
            .finish()
    }
}

/// Contiguous chunk `k` (`lo..hi`) of `n` candidates split over `parts` workers.
fn chunk(n: usize, parts: usize, k: usize) -> (usize, usize) {
    let (base, extra) = (n / parts, n % parts);
    let lo = k * base + k.min(extra);
    (lo, lo + base + usize::from(k < extra))
}

impl<M: WorldModel + Clone + Send> ParallelWorldModelPlanner<M> {
    /// Copies `model` once per worker (`workers` ≥ 1), prepares `morphology` (one graph) on
    /// each copy, and repeats its context for each worker's chunk of `samples` candidates
    /// (and for `policy_samples` on the first copy) — all outside the planning calls.
    pub fn new(
        model: &M,
        morphology: &MorphologyBatch,
        samples: usize,
        policy_samples: usize,
        workers: usize,
    ) -> Result<Self, WmError> {
        let parts = workers.clamp(1, samples.max(1));
        let mut out = Vec::with_capacity(parts);
        for k in 0..parts {
            let (lo, hi) = chunk(samples, parts, k);
            let mut sizes = vec![hi - lo];
            if k == 0 {
                sizes.push(policy_samples);
            }
            let mut copy = model.clone();
            let contexts = WorldModelPlanner::new(&mut copy, morphology, &sizes)?.into_contexts();
            out.push(Worker {
                model: copy,
                contexts,
            });
        }
        Ok(Self {
            workers: out,
            action_dim: morphology.family().n_actuators(),
            terminal: TerminalValue::default(),
        })
    }

    /// Uses `terminal` as the value at the end of the horizon (default [`TerminalValue::Value`]).
    pub fn with_terminal_value(mut self, terminal: TerminalValue) -> Self {
        self.terminal = terminal;
        self
    }

    /// Number of workers.
    pub fn workers(&self) -> usize {
        self.workers.len()
    }

    /// Runs `f` on worker `k`'s single-model adapter.
    fn on_worker<T>(
        worker: &mut Worker<M>,
        action_dim: usize,
        terminal: TerminalValue,
        f: impl FnOnce(&mut WorldModelPlanner<'_, M>) -> Result<T, WmError>,
    ) -> Result<T, WmError> {
        let contexts = std::mem::take(&mut worker.contexts);
        let mut adapter =
            WorldModelPlanner::from_parts(&mut worker.model, contexts, action_dim, terminal);
        let out = f(&mut adapter);
        worker.contexts = adapter.into_contexts();
        out
    }

    fn first<T>(
        &mut self,
        f: impl FnOnce(&mut WorldModelPlanner<'_, M>) -> Result<T, WmError>,
    ) -> Result<T, WmError> {
        let (a, t) = (self.action_dim, self.terminal);
        Self::on_worker(&mut self.workers[0], a, t, f)
    }
}

impl<M: WorldModel + Clone + Send> PlanningModel for ParallelWorldModelPlanner<M> {
    type Observation = ObservationBatch;
    type Latent = Latent;
    type Error = WmError;

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn encode(&mut self, observation: &ObservationBatch) -> Result<Latent, WmError> {
        self.first(|m| m.encode(observation))
    }

    fn replicate(&mut self, state: &Latent, n: usize) -> Result<Latent, WmError> {
        self.first(|m| m.replicate(state, n))
    }

    fn step(&mut self, states: &Latent, actions: &[f32]) -> Result<Transition<Latent>, WmError> {
        self.first(|m| m.step(states, actions))
    }

    fn terminal_value(
        &mut self,
        states: &Latent,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, WmError> {
        self.first(|m| m.terminal_value(states, rng))
    }

    fn sample_policy(
        &mut self,
        states: &Latent,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<f32>>, WmError> {
        self.first(|m| m.sample_policy(states, rng))
    }

    fn decode(&mut self, states: &Latent) -> Result<Option<Decoded>, WmError> {
        self.first(|m| m.decode(states))
    }

    /// The `n` candidates in contiguous chunks, one per worker, each rolled out by the
    /// single-model adapter's batched rollout; outputs merged back into the `H × n` layout.
    /// The terminal value is deterministic, so the shared `rng` is not consumed.
    fn rollout(
        &mut self,
        root: &Latent,
        actions: &[f32],
        n: usize,
        decode: bool,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Rollout, WmError> {
        let a = self.action_dim;
        let horizon = actions.len().checked_div(n * a).unwrap_or(0);
        let parts = self.workers.len().min(n.max(1));
        let terminal = self.terminal;
        let chunks: Vec<Result<Rollout, WmError>> = self.workers[..parts]
            .par_iter_mut()
            .enumerate()
            .map(|(k, worker)| {
                let (lo, hi) = chunk(n, parts, k);
                let mut mine = Vec::with_capacity(horizon * (hi - lo) * a);
                for t in 0..horizon {
                    mine.extend_from_slice(&actions[(t * n + lo) * a..(t * n + hi) * a]);
                }
                // V and V̄ are deterministic heads: a per-chunk stream is never read.
                let mut unused = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
                Self::on_worker(worker, a, terminal, |m| {
                    m.rollout(root, &mine, hi - lo, decode, &mut unused)
                })
            })
            .collect();
        let chunks = chunks.into_iter().collect::<Result<Vec<_>, _>>()?;
        let mut out = Rollout {
            rewards: Vec::with_capacity(horizon * n),
            terminated: Vec::with_capacity(horizon * n),
            terminal_values: Vec::with_capacity(n),
            decoded: None,
        };
        for t in 0..horizon {
            for (k, c) in chunks.iter().enumerate() {
                let (lo, hi) = chunk(n, parts, k);
                let w = hi - lo;
                out.rewards
                    .extend_from_slice(&c.rewards[t * w..(t + 1) * w]);
                out.terminated
                    .extend_from_slice(&c.terminated[t * w..(t + 1) * w]);
            }
        }
        for c in &chunks {
            out.terminal_values.extend_from_slice(&c.terminal_values);
        }
        if let Some(dim) = chunks
            .iter()
            .map(|c| c.decoded.as_ref().map(|d| d.dim))
            .collect::<Option<Vec<_>>>()
            .and_then(|dims| dims.first().copied())
        {
            let mut values = Vec::with_capacity((horizon + 1) * n * dim);
            for t in 0..=horizon {
                for (k, c) in chunks.iter().enumerate() {
                    let (lo, hi) = chunk(n, parts, k);
                    let w = (hi - lo) * dim;
                    let d = c.decoded.as_ref().expect("every chunk decoded");
                    values.extend_from_slice(&d.values[t * w..(t + 1) * w]);
                }
            }
            out.decoded = Some(Decoded { dim, values });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MppiConfig;
    use crate::mppi::{Mppi, PlanOptions, WarmStart};
    use graphop_tensor::Tensor;
    use graphop_wm::graph_input::FamilyTopology;
    use graphop_wm::{GraphOpWm, WmConfig};
    use rand::{Rng, SeedableRng};

    fn setup(seed: u64) -> (GraphOpWm, MorphologyBatch, ObservationBatch) {
        let cfg = WmConfig::tiny();
        let mut model = GraphOpWm::new(cfg.clone(), seed).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
        for id in model.params().ids() {
            for x in model.params_mut().get_mut(id).data_mut() {
                *x += rng.random_range(-0.2..0.2);
            }
        }
        let f = FamilyTopology::half_cheetah();
        let mut u = |r: usize, c: usize| Tensor::uniform(r, c, -1.0, 1.0, &mut rng);
        let morph = MorphologyBatch::new(f, 1, u(7, 12), u(6, 12)).unwrap();
        let obs = ObservationBatch {
            node_features: u(7, 14),
            joint_state: u(6, 2),
            flat: None,
        };
        (model, morph, obs)
    }

    #[test]
    fn chunks_cover_the_candidates_in_order() {
        for (n, parts) in [(512, 2), (7, 3), (3, 3), (10, 4)] {
            let mut next = 0;
            for k in 0..parts {
                let (lo, hi) = chunk(n, parts, k);
                assert_eq!(lo, next);
                assert!(hi > lo);
                next = hi;
            }
            assert_eq!(next, n);
        }
    }

    #[test]
    fn the_parallel_rollout_equals_the_single_model_rollout() {
        let (mut model, morph, obs) = setup(3);
        let (n, h, a) = (11, 3, 6);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let actions = Tensor::uniform(h * n, a, -1.0, 1.0, &mut rng).into_vec();
        let mut parallel = ParallelWorldModelPlanner::new(&model, &morph, n, 4, 3).unwrap();
        assert_eq!(parallel.workers(), 3);
        let root = parallel.encode(&obs).unwrap();
        let par = parallel
            .rollout(&root, &actions, n, true, &mut rng)
            .unwrap();
        let mut single = WorldModelPlanner::new(&mut model, &morph, &[n]).unwrap();
        let root = single.encode(&obs).unwrap();
        let one = single.rollout(&root, &actions, n, true, &mut rng).unwrap();
        let close = |x: &[f32], y: &[f32]| {
            assert_eq!(x.len(), y.len());
            for (p, q) in x.iter().zip(y) {
                assert!((p - q).abs() <= 1e-5, "{p} vs {q}");
            }
        };
        close(&par.rewards, &one.rewards);
        close(&par.terminal_values, &one.terminal_values);
        let (pd, od) = (par.decoded.unwrap(), one.decoded.unwrap());
        assert_eq!(pd.dim, od.dim);
        close(&pd.values, &od.values);
        assert_eq!(par.terminated, one.terminated);
    }

    #[test]
    fn parallel_planning_is_deterministic_and_matches_the_plan_shape() {
        let (model, morph, obs) = setup(4);
        let config = MppiConfig {
            iterations: 2,
            samples: 40,
            elites: 6,
            policy_samples: 4,
            ..MppiConfig::reference()
        };
        let run = || {
            let mut p = ParallelWorldModelPlanner::new(&model, &morph, 40, 4, 2).unwrap();
            let mut mppi = Mppi::new(config.clone(), 9).unwrap();
            let mut warm = WarmStart::new();
            (0..2)
                .map(|_| {
                    mppi.plan(&mut p, &obs, &mut warm, &PlanOptions::eval())
                        .unwrap()
                })
                .collect::<Vec<_>>()
        };
        let (a, b) = (run(), run());
        assert_eq!(a, b);
        assert_eq!(a[0].action.len(), 6);
    }
}
