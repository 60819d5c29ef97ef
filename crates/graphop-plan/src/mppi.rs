//! MPPI as TD-MPC2 runs it.

use crate::config::MppiConfig;
use crate::error::PlanError;
use crate::model::{KnownReward, PlanningModel, Rollout};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Whether the executed action gets TD-MPC2's exploration noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActMode {
    /// Evaluation: the elite's first action as is (elite choice and policy samples stay
    /// stochastic, as in TD-MPC2).
    Eval,
    /// Training: plus `N(0, std_0²)` per dimension, `std_0` the final std of the first step.
    Train,
}

/// How candidates are scored.
#[derive(Clone, Copy)]
pub enum Scoring<'a> {
    /// The model's reward head (the normal mode).
    Model,
    /// A known reward over decoded physical quantities (the diagnostic mode of paper Sec.
    /// "Reward, Value, and Variable-Action Heads"); the terminal value still comes from the
    /// model.
    Known(&'a dyn KnownReward),
}

impl std::fmt::Debug for Scoring<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scoring::Model => f.write_str("Model"),
            Scoring::Known(_) => f.write_str("Known(..)"),
        }
    }
}

/// Per-call options of [`Mppi::plan`].
#[derive(Clone, Copy, Debug)]
pub struct PlanOptions<'a> {
    /// Exploration noise on the executed action.
    pub mode: ActMode,
    /// Reward source.
    pub scoring: Scoring<'a>,
}

impl PlanOptions<'_> {
    /// Evaluation mode with the model's reward.
    pub fn eval() -> PlanOptions<'static> {
        PlanOptions {
            mode: ActMode::Eval,
            scoring: Scoring::Model,
        }
    }
    /// Training mode with the model's reward.
    pub fn train() -> PlanOptions<'static> {
        PlanOptions {
            mode: ActMode::Train,
            scoring: Scoring::Model,
        }
    }
}

/// The previous decision's mean, kept across the steps of one episode (one per running
/// episode: a single [`Mppi`] can serve episodes of different morphologies).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WarmStart {
    stored: Option<StoredMean>,
}

#[derive(Clone, Debug, PartialEq)]
struct StoredMean {
    horizon: usize,
    action_dim: usize,
    mean: Vec<f32>,
}

impl WarmStart {
    /// An empty warm start (the first step of an episode).
    pub fn new() -> WarmStart {
        WarmStart::default()
    }

    /// Forgets the stored mean (call at every episode start).
    pub fn reset(&mut self) {
        self.stored = None;
    }

    /// The stored mean (`horizon × action_dim`), if any.
    pub fn mean(&self) -> Option<&[f32]> {
        self.stored.as_ref().map(|s| s.mean.as_slice())
    }

    /// The initial mean of a decision: zeros without a stored plan, otherwise the stored
    /// mean shifted forward one step with a zero last step.
    pub fn initial_mean(&self, horizon: usize, action_dim: usize) -> Result<Vec<f32>, PlanError> {
        match &self.stored {
            None => Ok(vec![0.0; horizon * action_dim]),
            Some(s) if s.horizon == horizon && s.action_dim == action_dim => {
                Ok(shift_mean(&s.mean, horizon, action_dim))
            }
            Some(s) => Err(PlanError::WarmStartMismatch {
                stored_horizon: s.horizon,
                stored_action_dim: s.action_dim,
                horizon,
                action_dim,
            }),
        }
    }

    /// The stored plan as `(horizon, action_dim, mean)`, for checkpointing a running
    /// episode.
    pub fn parts(&self) -> Option<(usize, usize, &[f32])> {
        self.stored
            .as_ref()
            .map(|s| (s.horizon, s.action_dim, s.mean.as_slice()))
    }

    /// A warm start holding `mean` (`horizon × action_dim`), as [`WarmStart::parts`]
    /// returned it.
    pub fn from_parts(
        horizon: usize,
        action_dim: usize,
        mean: Vec<f32>,
    ) -> Result<WarmStart, PlanError> {
        if mean.len() != horizon * action_dim {
            return Err(PlanError::InvalidArgument {
                name: "warm start",
                reason: format!(
                    "{} values for a horizon of {horizon} and {action_dim} actuators",
                    mean.len()
                ),
            });
        }
        let mut warm = WarmStart::new();
        warm.store(horizon, action_dim, mean);
        Ok(warm)
    }

    fn store(&mut self, horizon: usize, action_dim: usize, mean: Vec<f32>) {
        self.stored = Some(StoredMean {
            horizon,
            action_dim,
            mean,
        });
    }
}

/// `mean[t] ← mean[t + 1]` for `t < H − 1`, `mean[H − 1] ← 0` (`mean` is `H × A`).
pub fn shift_mean(mean: &[f32], horizon: usize, action_dim: usize) -> Vec<f32> {
    let mut out = vec![0.0; horizon * action_dim];
    if horizon > 1 {
        out[..(horizon - 1) * action_dim].copy_from_slice(&mean[action_dim..horizon * action_dim]);
    }
    out
}

/// The top `k` candidates by value, best first (ties broken by the lower index).
pub fn select_elites(values: &[f32], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    let better = |a: &usize, b: &usize| values[*b].total_cmp(&values[*a]).then(a.cmp(b));
    let k = k.min(values.len());
    if k < order.len() && k > 0 {
        order.select_nth_unstable_by(k - 1, better);
    }
    order.truncate(k);
    order.sort_unstable_by(better);
    order
}

/// Elite weights `w_i = exp(temperature·(v_i − max v)) / Σ_j exp(temperature·(v_j − max v))`.
pub fn elite_weights(elite_values: &[f32], temperature: f32) -> Vec<f32> {
    let max = elite_values
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    let mut w: Vec<f32> = elite_values
        .iter()
        .map(|v| (temperature * (v - max)).exp())
        .collect();
    let sum: f32 = w.iter().sum();
    for x in &mut w {
        *x /= sum;
    }
    w
}

/// The weighted mean and standard deviation (clamped to `[min_std, max_std]`) of the elite
/// sequences, each `H × A`; `actions` is `H × n × A`.
pub fn elite_moments(
    actions: &[f32],
    n: usize,
    action_dim: usize,
    elites: &[usize],
    weights: &[f32],
    (min_std, max_std): (f32, f32),
) -> (Vec<f32>, Vec<f32>) {
    let horizon = actions.len() / (n * action_dim);
    let denom = weights.iter().sum::<f32>() + 1e-9;
    let mut mean = vec![0.0f32; horizon * action_dim];
    let mut std = vec![0.0f32; horizon * action_dim];
    for t in 0..horizon {
        let row = |i: usize| &actions[(t * n + i) * action_dim..(t * n + i + 1) * action_dim];
        let m = &mut mean[t * action_dim..(t + 1) * action_dim];
        for (&e, &w) in elites.iter().zip(weights) {
            for (mj, aj) in m.iter_mut().zip(row(e)) {
                *mj += w * aj;
            }
        }
        for mj in m.iter_mut() {
            *mj /= denom;
        }
        let s = &mut std[t * action_dim..(t + 1) * action_dim];
        for (&e, &w) in elites.iter().zip(weights) {
            for ((sj, aj), mj) in s.iter_mut().zip(row(e)).zip(m.iter()) {
                *sj += w * (aj - mj) * (aj - mj);
            }
        }
        for sj in s.iter_mut() {
            *sj = (*sj / denom).sqrt().clamp(min_std, max_std);
        }
    }
    (mean, std)
}

/// Discounted value of each candidate: `Σ_t γ^t (1 − d_t) r_t + γ^H (1 − d_H) V`, where
/// `d_t` becomes (and stays) 1 once a terminal state has been reached; NaN values become 0.
pub fn candidate_values(
    rollout: &Rollout,
    actions: &[f32],
    n: usize,
    action_dim: usize,
    discount: f32,
    scoring: Scoring<'_>,
) -> Result<Vec<f32>, PlanError> {
    let horizon = actions.len() / (n * action_dim);
    let check = |what, expected: usize, got: usize| {
        if expected == got {
            Ok(())
        } else {
            Err(PlanError::ModelOutput {
                what,
                expected,
                got,
            })
        }
    };
    check("rewards", horizon * n, rollout.rewards.len())?;
    check("terminated", horizon * n, rollout.terminated.len())?;
    check("terminal_values", n, rollout.terminal_values.len())?;
    let known = match scoring {
        Scoring::Model => None,
        Scoring::Known(f) => {
            let d = rollout.decoded.as_ref().ok_or(PlanError::NoDecoder)?;
            check("decoded", (horizon + 1) * n * d.dim, d.values.len())?;
            Some((f, d))
        }
    };
    let mut values = Vec::with_capacity(n);
    for i in 0..n {
        let (mut g, mut disc, mut done) = (0.0f32, 1.0f32, false);
        for t in 0..horizon {
            let at = t * n + i;
            let r = match known {
                None => rollout.rewards[at],
                Some((f, d)) => {
                    let before = &d.values[at * d.dim..(at + 1) * d.dim];
                    let after = &d.values[(at + n) * d.dim..(at + n + 1) * d.dim];
                    f.reward(
                        before,
                        after,
                        &actions[at * action_dim..(at + 1) * action_dim],
                    )
                }
            };
            if !done {
                g += disc * r;
            }
            let terminal = match known {
                Some((f, d)) => f
                    .terminated(&d.values[(at + n) * d.dim..(at + n + 1) * d.dim])
                    .unwrap_or(rollout.terminated[at]),
                None => rollout.terminated[at],
            };
            done |= terminal;
            disc *= discount;
        }
        if !done {
            g += disc * rollout.terminal_values[i];
        }
        values.push(if g.is_nan() { 0.0 } else { g });
    }
    Ok(values)
}

/// The result of one decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Plan {
    /// The action to execute (length `A`, in `[-1, 1]`).
    pub action: Vec<f32>,
    /// The final weighted mean (`H × A`), stored as the next warm start.
    pub mean: Vec<f32>,
    /// The final standard deviation (`H × A`).
    pub std: Vec<f32>,
    /// Values of the final iteration's elites, best first.
    pub elite_values: Vec<f32>,
    /// Their weights.
    pub elite_weights: Vec<f32>,
    /// Which elite (index into `elite_values`) the action came from.
    pub chosen_elite: usize,
}

/// The MPPI planner: a validated configuration, a seeded random stream and scratch buffers.
///
/// MPPI as TD-MPC2 runs it, over any [`PlanningModel`] and with the current morphology's
/// action dimension (paper Sec. "Model-Based Control with Variable Graphs", Eq. (planning
/// objective): `A* = argmax_A Σ_{k<K} γ^k r̂_{t+k} + γ^K V(Ẑ_{t+K})`).
///
/// One decision:
/// 1. encode the observation once;
/// 2. roll `policy_samples` trajectories with the policy prior (sampled, not its mean);
///    they occupy candidate slots `0..policy_samples` and stay fixed across iterations;
/// 3. start the Gaussian at the previous decision's mean shifted by one step (last step 0;
///    zeros on the first step of an episode) with std `max_std` everywhere;
/// 4. per iteration: draw the other candidates `clamp(mean + std·ε, -1, 1)`, score all
///    candidates with ONE batched [`PlanningModel::rollout`], keep the top `elites`, weight
///    them `w ∝ exp(temperature·(v − max v))`, and set mean and std to the weighted moments
///    (std clamped to `[min_std, max_std]`, no momentum);
/// 5. draw one elite of the last iteration from Categorical(w), take its first action, add
///    `N(0, std_0²)` noise in training mode, clamp to `[-1, 1]`, and store the weighted mean
///    as the next warm start.
#[derive(Clone, Debug)]
pub struct Mppi {
    config: MppiConfig,
    rng: ChaCha8Rng,
    actions: Vec<f32>,
    /// Test-only sabotage: keep the worst candidates instead of the best, to prove that the
    /// goal-reaching test detects a broken elite update.
    #[cfg(test)]
    pub(crate) keep_worst_elites: bool,
}

impl Mppi {
    /// A planner with `config`, drawing every random number from
    /// `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn new(config: MppiConfig, seed: u64) -> Result<Mppi, PlanError> {
        config.validate()?;
        Ok(Mppi {
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            actions: Vec::new(),
            #[cfg(test)]
            keep_worst_elites: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MppiConfig {
        &self.config
    }

    /// Restarts the random stream at `ChaCha8Rng::seed_from_u64(seed)` (an agent reseeds
    /// per decision, so that its random state is a function of the step it is at).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Plans one action for the current observation of `model`'s morphology, updating
    /// `warm` (see the module documentation for the exact procedure).
    pub fn plan<M: PlanningModel>(
        &mut self,
        model: &mut M,
        observation: &M::Observation,
        warm: &mut WarmStart,
        options: &PlanOptions<'_>,
    ) -> Result<Plan, PlanError> {
        let c = self.config.clone();
        let a = model.action_dim();
        if a == 0 {
            return Err(PlanError::NoActuators);
        }
        let (h, n, p) = (c.horizon, c.samples, c.policy_samples);
        let mut mean = warm.initial_mean(h, a)?;
        let mut std = vec![c.max_std; h * a];
        let root = model
            .encode(observation)
            .map_err(|e| PlanError::model("encode", e))?;
        let policy = self.policy_trajectories(model, &root)?;
        let decode = matches!(options.scoring, Scoring::Known(_));

        self.actions.clear();
        self.actions.resize(h * n * a, 0.0);
        let mut elites = Vec::new();
        let mut weights = Vec::new();
        let mut elite_values = Vec::new();
        for _ in 0..c.iterations {
            for t in 0..h {
                let step = &mut self.actions[t * n * a..(t + 1) * n * a];
                step[..p * a].copy_from_slice(&policy[t * p * a..(t + 1) * p * a]);
                for row in step[p * a..].chunks_exact_mut(a) {
                    for (j, x) in row.iter_mut().enumerate() {
                        let eps: f32 = self.rng.sample(StandardNormal);
                        *x = (mean[t * a + j] + std[t * a + j] * eps).clamp(-1.0, 1.0);
                    }
                }
            }
            let rollout = model
                .rollout(&root, &self.actions, n, decode, &mut self.rng)
                .map_err(|e| PlanError::model("rollout", e))?;
            let values =
                candidate_values(&rollout, &self.actions, n, a, c.discount, options.scoring)?;
            elites = self.select(&values, c.elites);
            elite_values = elites.iter().map(|&i| values[i]).collect();
            weights = elite_weights(&elite_values, c.temperature);
            (mean, std) = elite_moments(
                &self.actions,
                n,
                a,
                &elites,
                &weights,
                (c.min_std, c.max_std),
            );
        }

        let chosen = sample_categorical(&weights, self.rng.random::<f64>());
        let e = elites[chosen];
        let mut action = self.actions[e * a..(e + 1) * a].to_vec();
        if options.mode == ActMode::Train {
            for (x, s) in action.iter_mut().zip(&std[..a]) {
                let eps: f32 = self.rng.sample(StandardNormal);
                *x += s * eps;
            }
        }
        for x in &mut action {
            *x = x.clamp(-1.0, 1.0);
        }
        warm.store(h, a, mean.clone());
        Ok(Plan {
            action,
            mean,
            std,
            elite_values,
            elite_weights: weights,
            chosen_elite: chosen,
        })
    }

    /// The `policy_samples` prior trajectories (`H × P × A`): `a_t ~ π(z_t)`,
    /// `z_{t+1} = d(z_t, a_t)`, rolled once per decision.
    fn policy_trajectories<M: PlanningModel>(
        &mut self,
        model: &mut M,
        root: &M::Latent,
    ) -> Result<Vec<f32>, PlanError> {
        let (h, p, a) = (
            self.config.horizon,
            self.config.policy_samples,
            model.action_dim(),
        );
        let mut out = Vec::with_capacity(h * p * a);
        if p == 0 {
            return Ok(out);
        }
        let mut z = model
            .replicate(root, p)
            .map_err(|e| PlanError::model("replicate", e))?;
        for t in 0..h {
            let sample = model
                .sample_policy(&z, &mut self.rng)
                .map_err(|e| PlanError::model("sample_policy", e))?
                .ok_or(PlanError::NoPolicyPrior { policy_samples: p })?;
            if sample.len() != p * a {
                return Err(PlanError::ModelOutput {
                    what: "policy sample",
                    expected: p * a,
                    got: sample.len(),
                });
            }
            out.extend(sample.iter().map(|x| x.clamp(-1.0, 1.0)));
            if t + 1 < h {
                z = model
                    .step(&z, &sample)
                    .map_err(|e| PlanError::model("step", e))?
                    .next;
            }
        }
        Ok(out)
    }

    fn select(&self, values: &[f32], k: usize) -> Vec<usize> {
        #[cfg(test)]
        if self.keep_worst_elites {
            let negated: Vec<f32> = values.iter().map(|v| -v).collect();
            return select_elites(&negated, k);
        }
        select_elites(values, k)
    }
}

/// Index `i` with probability `weights[i]` (normalized weights), from one uniform draw
/// `u ∈ [0, 1)` by inverting the cumulative distribution.
pub fn sample_categorical(weights: &[f32], u: f64) -> usize {
    let total: f64 = weights.iter().map(|&w| f64::from(w)).sum();
    let target = u * total;
    let mut acc = 0.0f64;
    for (i, &w) in weights.iter().enumerate() {
        acc += f64::from(w);
        if target < acc {
            return i;
        }
    }
    weights.iter().rposition(|&w| w > 0.0).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::{PlannerController, run_episode};
    use crate::point_mass::{PointMassEnv, PointMassModel, PointMassSpec};
    use graphop_sim::Env;
    use proptest::prelude::{prop_assert, prop_assert_eq, proptest};

    fn oracle_config() -> MppiConfig {
        MppiConfig {
            policy_samples: 0,
            ..MppiConfig::reference()
        }
    }

    /// Runs one 60-step episode of MPPI with the exact point-mass model; returns the final
    /// distance to the goal and the return.
    fn drive(goal: Vec<f64>, mppi: Mppi, seed: u64) -> (f64, f64) {
        let spec = PointMassSpec::new(goal);
        let mut env = PointMassEnv::new(spec.clone());
        let mut controller = PlannerController::new(mppi, PointMassModel::new(spec));
        let episode = run_episode(&mut env, &mut controller, seed, 1000).unwrap();
        assert_eq!(episode.length, 60);
        (env.distance_to_goal(), episode.ret)
    }

    #[test]
    fn mppi_with_the_true_model_reaches_the_goal() {
        let goal = vec![1.0, -0.6];
        let start = PointMassSpec::new(goal.clone()).distance(&[0.0, 0.0]);
        let (dist, ret) = drive(goal.clone(), Mppi::new(oracle_config(), 3).unwrap(), 11);
        eprintln!("mppi: final distance {dist}, return {ret}, start {start}");
        assert!(dist < 0.05, "final distance {dist}");
    }

    #[test]
    fn a_broken_elite_update_fails_to_reach_the_goal() {
        let goal = vec![1.0, -0.6];
        let mut broken = Mppi::new(oracle_config(), 3).unwrap();
        broken.keep_worst_elites = true;
        let (dist, ret) = drive(goal, broken, 11);
        eprintln!("worst elites: final distance {dist}, return {ret}");
        assert!(dist > 0.5, "final distance {dist}");
    }

    fn small(seed: u64) -> Mppi {
        let config = MppiConfig {
            samples: 128,
            elites: 16,
            iterations: 3,
            ..oracle_config()
        };
        Mppi::new(config, seed).unwrap()
    }

    /// A point-mass model that records the actions of every rollout and can hide its
    /// decoder.
    struct Recording {
        inner: PointMassModel,
        rollouts: Vec<Vec<f32>>,
        decoder: bool,
    }

    impl Recording {
        fn new(inner: PointMassModel) -> Recording {
            Recording {
                inner,
                rollouts: Vec::new(),
                decoder: true,
            }
        }
    }

    impl PlanningModel for Recording {
        type Observation = graphop_sim::Observation;
        type Latent = crate::point_mass::PointMassStates;
        type Error = crate::error::PlanError;
        fn action_dim(&self) -> usize {
            self.inner.action_dim()
        }
        fn encode(&mut self, o: &Self::Observation) -> Result<Self::Latent, Self::Error> {
            self.inner.encode(o)
        }
        fn replicate(&mut self, s: &Self::Latent, n: usize) -> Result<Self::Latent, Self::Error> {
            self.inner.replicate(s, n)
        }
        fn step(
            &mut self,
            s: &Self::Latent,
            a: &[f32],
        ) -> Result<crate::model::Transition<Self::Latent>, Self::Error> {
            self.inner.step(s, a)
        }
        fn terminal_value(
            &mut self,
            s: &Self::Latent,
            rng: &mut ChaCha8Rng,
        ) -> Result<Vec<f32>, Self::Error> {
            self.inner.terminal_value(s, rng)
        }
        fn sample_policy(
            &mut self,
            s: &Self::Latent,
            rng: &mut ChaCha8Rng,
        ) -> Result<Option<Vec<f32>>, Self::Error> {
            self.inner.sample_policy(s, rng)
        }
        fn decode(
            &mut self,
            s: &Self::Latent,
        ) -> Result<Option<crate::model::Decoded>, Self::Error> {
            if self.decoder {
                self.inner.decode(s)
            } else {
                Ok(None)
            }
        }
        fn rollout(
            &mut self,
            root: &Self::Latent,
            actions: &[f32],
            n: usize,
            decode: bool,
            rng: &mut ChaCha8Rng,
        ) -> Result<Rollout, Self::Error> {
            self.rollouts.push(actions.to_vec());
            let root = root.clone();
            // The provided implementation, on this wrapper (so a hidden decoder stays hidden).
            struct Plain<'a>(&'a mut Recording);
            impl PlanningModel for Plain<'_> {
                type Observation = graphop_sim::Observation;
                type Latent = crate::point_mass::PointMassStates;
                type Error = crate::error::PlanError;
                fn action_dim(&self) -> usize {
                    self.0.action_dim()
                }
                fn encode(&mut self, o: &Self::Observation) -> Result<Self::Latent, Self::Error> {
                    self.0.encode(o)
                }
                fn replicate(
                    &mut self,
                    s: &Self::Latent,
                    n: usize,
                ) -> Result<Self::Latent, Self::Error> {
                    self.0.replicate(s, n)
                }
                fn step(
                    &mut self,
                    s: &Self::Latent,
                    a: &[f32],
                ) -> Result<crate::model::Transition<Self::Latent>, Self::Error> {
                    self.0.step(s, a)
                }
                fn terminal_value(
                    &mut self,
                    s: &Self::Latent,
                    rng: &mut ChaCha8Rng,
                ) -> Result<Vec<f32>, Self::Error> {
                    self.0.terminal_value(s, rng)
                }
                fn decode(
                    &mut self,
                    s: &Self::Latent,
                ) -> Result<Option<crate::model::Decoded>, Self::Error> {
                    self.0.decode(s)
                }
            }
            Plain(self).rollout(&root, actions, n, decode, rng)
        }
    }

    fn observe(env: &mut PointMassEnv, seed: u64) -> graphop_sim::Observation {
        env.reset(seed)
    }

    #[test]
    fn elite_selection_weights_and_moments_match_hand_computed_values() {
        assert_eq!(select_elites(&[0.5, 2.0, -1.0, 2.0, 1.0], 3), vec![1, 3, 4]);
        assert_eq!(select_elites(&[0.5, 2.0], 5), vec![1, 0]);
        let w = elite_weights(&[2.0, 1.0], 0.5);
        let e = (-0.5f32).exp();
        assert!((w[0] - 1.0 / (1.0 + e)).abs() < 1e-7 && (w[1] - e / (1.0 + e)).abs() < 1e-7);
        // Temperature multiplies the value: a larger one sharpens the weights.
        assert!(elite_weights(&[2.0, 1.0], 5.0)[0] > w[0]);

        // H = 1, n = 3, A = 1: elites 1 and 2 with weights 3/4, 1/4.
        let (m, s) = elite_moments(&[0.0, 1.0, -1.0], 3, 1, &[1, 2], &[0.75, 0.25], (0.05, 2.0));
        assert!((m[0] - 0.5).abs() < 1e-6, "{m:?}");
        assert!((s[0] - 0.75f32.sqrt()).abs() < 1e-6, "{s:?}");
        let (_, s) = elite_moments(&[0.0, 1.0, -1.0], 3, 1, &[1, 2], &[0.75, 0.25], (0.05, 0.5));
        assert_eq!(s[0], 0.5, "clamped to max_std");
        let (_, s) = elite_moments(&[0.0, 1.0, 1.0], 3, 1, &[1, 2], &[0.5, 0.5], (0.05, 2.0));
        assert_eq!(s[0], 0.05, "clamped to min_std");

        // H = 2, n = 2, A = 2, layout [t][i][j]: only candidate 1 is an elite.
        let actions = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8];
        let (m, _) = elite_moments(&actions, 2, 2, &[1], &[1.0], (0.05, 2.0));
        for (got, want) in m.iter().zip([0.3, 0.4, 0.7, 0.8]) {
            assert!((got - want).abs() < 1e-6, "{m:?}");
        }
    }

    #[test]
    fn candidate_values_discount_mask_terminals_and_zero_nans() {
        // H = 2, n = 3; candidate 1 terminates after step 0, candidate 2 is NaN.
        let rollout = Rollout {
            rewards: vec![1.0, 1.0, f32::NAN, 2.0, 2.0, 0.0],
            terminated: vec![false, true, false, false, false, false],
            terminal_values: vec![10.0, 10.0, 0.0],
            decoded: None,
        };
        let actions = vec![0.0; 2 * 3];
        let v = candidate_values(&rollout, &actions, 3, 1, 0.5, Scoring::Model).unwrap();
        assert_eq!(v, vec![1.0 + 0.5 * 2.0 + 0.25 * 10.0, 1.0, 0.0]);
        let short = Rollout {
            terminal_values: vec![0.0],
            ..rollout
        };
        assert!(matches!(
            candidate_values(&short, &actions, 3, 1, 0.5, Scoring::Model),
            Err(PlanError::ModelOutput {
                what: "terminal_values",
                ..
            })
        ));
    }

    #[test]
    fn shift_moves_every_step_forward_and_zeroes_the_last() {
        let mean = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_eq!(shift_mean(&mean, 3, 2), vec![3.0, 4.0, 5.0, 6.0, 0.0, 0.0]);
        assert_eq!(shift_mean(&[7.0], 1, 1), vec![0.0]);
        let mut w = WarmStart::new();
        assert_eq!(w.initial_mean(3, 2).unwrap(), vec![0.0; 6]);
        w.store(3, 2, mean.to_vec());
        assert_eq!(
            w.initial_mean(3, 2).unwrap(),
            vec![3.0, 4.0, 5.0, 6.0, 0.0, 0.0]
        );
        assert!(matches!(
            w.initial_mean(3, 6),
            Err(PlanError::WarmStartMismatch {
                stored_action_dim: 2,
                action_dim: 6,
                ..
            })
        ));
        w.reset();
        assert_eq!(w.initial_mean(3, 6).unwrap(), vec![0.0; 18]);
    }

    #[test]
    fn the_next_decision_starts_from_the_shifted_mean() {
        // With std pinned to 1e-4 every Gaussian candidate sits on the initial mean.
        let config = MppiConfig {
            samples: 32,
            elites: 4,
            iterations: 1,
            min_std: 1e-4,
            max_std: 1e-4,
            ..oracle_config()
        };
        let spec = PointMassSpec::new(vec![0.8, -0.4, 0.3]);
        let mut env = PointMassEnv::new(spec.clone());
        let mut model = Recording::new(PointMassModel::new(spec));
        let mut pinned = Mppi::new(config, 5).unwrap();
        let mut warm = WarmStart::new();
        let obs = observe(&mut env, 0);
        // Pinned std on the first decision: every candidate sits at zero.
        pinned
            .plan(&mut model, &obs, &mut warm, &PlanOptions::eval())
            .unwrap();
        assert!(model.rollouts[0].iter().all(|a| a.abs() < 1e-3));
        // A normal decision leaves a non-zero mean in the same warm start.
        let first = small(5)
            .plan(&mut model, &obs, &mut warm, &PlanOptions::eval())
            .unwrap();
        assert_eq!(warm.mean(), Some(first.mean.as_slice()));
        model.rollouts.clear();
        let second = pinned
            .plan(&mut model, &obs, &mut warm, &PlanOptions::eval())
            .unwrap();
        let (h, n, a) = (3, 32, 3);
        let expected = shift_mean(&first.mean, h, a);
        let recorded = &model.rollouts[0];
        for t in 0..h {
            for i in 0..n {
                for j in 0..a {
                    let got = recorded[(t * n + i) * a + j];
                    assert!(
                        (got - expected[t * a + j]).abs() < 1e-3,
                        "t {t} i {i} j {j}: {got} vs {}",
                        expected[t * a + j]
                    );
                }
            }
        }
        // A non-zero first mean makes the check meaningful.
        assert!(
            first.mean[a..].iter().any(|x| x.abs() > 0.01),
            "{:?}",
            first.mean
        );
        assert_eq!(warm.mean(), Some(second.mean.as_slice()));
    }

    #[test]
    fn one_planner_serves_three_and_six_actuators_in_one_process() {
        let mut mppi = small(8);
        let specs = [
            PointMassSpec::new(vec![0.6, -0.5, 0.4]),
            PointMassSpec::new(vec![0.5, -0.4, 0.3, -0.6, 0.2, 0.5]),
        ];
        let mut envs: Vec<PointMassEnv> = specs.iter().cloned().map(PointMassEnv::new).collect();
        let mut models: Vec<PointMassModel> =
            specs.iter().cloned().map(PointMassModel::new).collect();
        let mut warms = [WarmStart::new(), WarmStart::new()];
        let mut obs: Vec<_> = envs.iter_mut().map(|e| e.reset(1)).collect();
        for _ in 0..40 {
            for k in 0..2 {
                let plan = mppi
                    .plan(&mut models[k], &obs[k], &mut warms[k], &PlanOptions::eval())
                    .unwrap();
                assert_eq!(plan.action.len(), [3, 6][k]);
                assert_eq!(plan.mean.len(), 3 * [3, 6][k]);
                let a: Vec<f64> = plan.action.iter().map(|&x| f64::from(x)).collect();
                obs[k] = envs[k].step(&a).unwrap().observation;
            }
        }
        for env in &envs {
            assert!(env.distance_to_goal() < 0.1, "{}", env.distance_to_goal());
        }
        // A warm start of the 3-actuator episode cannot silently feed the 6-actuator one.
        let err = mppi
            .plan(&mut models[1], &obs[1], &mut warms[0], &PlanOptions::eval())
            .unwrap_err();
        assert!(matches!(err, PlanError::WarmStartMismatch { .. }), "{err}");
    }

    fn plans(seed: u64, steps: usize) -> Vec<Plan> {
        let spec = PointMassSpec::new(vec![0.7, 0.2]);
        let mut env = PointMassEnv::new(spec.clone());
        let mut model = PointMassModel::new(spec).with_prior(0.3);
        let config = MppiConfig {
            samples: 64,
            elites: 8,
            policy_samples: 6,
            ..oracle_config()
        };
        let mut mppi = Mppi::new(config, seed).unwrap();
        let mut warm = WarmStart::new();
        let mut obs = env.reset(0);
        (0..steps)
            .map(|_| {
                let plan = mppi
                    .plan(&mut model, &obs, &mut warm, &PlanOptions::train())
                    .unwrap();
                let a: Vec<f64> = plan.action.iter().map(|&x| f64::from(x)).collect();
                obs = env.step(&a).unwrap().observation;
                plan
            })
            .collect()
    }

    #[test]
    fn planning_is_deterministic_per_seed() {
        let a = plans(21, 5);
        assert_eq!(a, plans(21, 5));
        let b = plans(22, 5);
        assert_ne!(a[0].action, b[0].action);
    }

    #[test]
    fn policy_trajectories_fill_the_first_slots_and_stay_fixed() {
        let spec = PointMassSpec::new(vec![0.7, 0.2]);
        let mut env = PointMassEnv::new(spec.clone());
        let mut model = Recording::new(PointMassModel::new(spec.clone()).with_prior(0.3));
        let config = MppiConfig {
            samples: 64,
            elites: 8,
            policy_samples: 6,
            ..oracle_config()
        };
        let (h, n, p, a) = (3, 64, 6, 2);
        let mut mppi = Mppi::new(config.clone(), 1).unwrap();
        let obs = env.reset(0);
        mppi.plan(
            &mut model,
            &obs,
            &mut WarmStart::new(),
            &PlanOptions::eval(),
        )
        .unwrap();
        assert_eq!(model.rollouts.len(), 6);
        let slots = |r: &Vec<f32>, t: usize| r[t * n * a..(t * n + p) * a].to_vec();
        for r in &model.rollouts[1..] {
            for t in 0..h {
                assert_eq!(slots(r, t), slots(&model.rollouts[0], t));
            }
        }
        // The first policy action follows the prior's proportional term towards the goal.
        let first = slots(&model.rollouts[0], 0);
        let mean_x = first.chunks(2).map(|c| c[0]).sum::<f32>() / p as f32;
        assert!(mean_x > 0.5, "{first:?}");
        // The Gaussian slots do vary between iterations.
        let gauss = |r: &Vec<f32>| r[p * a..n * a].to_vec();
        assert_ne!(gauss(&model.rollouts[0]), gauss(&model.rollouts[1]));
        // Without a prior, policy samples are an error, not a silent fallback.
        let mut no_prior = PointMassModel::new(spec);
        let err = Mppi::new(config, 1)
            .unwrap()
            .plan(
                &mut no_prior,
                &obs,
                &mut WarmStart::new(),
                &PlanOptions::eval(),
            )
            .unwrap_err();
        assert!(
            matches!(err, PlanError::NoPolicyPrior { policy_samples: 6 }),
            "{err}"
        );
    }

    #[test]
    fn training_mode_adds_noise_of_the_final_first_step_std() {
        // One elite: the final std is min_std everywhere, so the noise scale is 0.3.
        let config = MppiConfig {
            samples: 16,
            elites: 1,
            iterations: 1,
            min_std: 0.3,
            ..oracle_config()
        };
        let spec = PointMassSpec::new(vec![0.0; 4]);
        let mut env = PointMassEnv::new(spec.clone());
        let obs = env.reset(2);
        let run = |options: PlanOptions<'_>| {
            Mppi::new(config.clone(), 4)
                .unwrap()
                .plan(
                    &mut PointMassModel::new(spec.clone()),
                    &obs,
                    &mut WarmStart::new(),
                    &options,
                )
                .unwrap()
        };
        let eval = run(PlanOptions::eval());
        let train = run(PlanOptions::train());
        assert_eq!(eval.mean, train.mean);
        assert!(eval.std.iter().all(|&s| s == 0.3));
        assert_ne!(eval.action, train.action);
        for (e, t) in eval.action.iter().zip(&train.action) {
            assert!((e - t).abs() <= 0.3 * 5.0 && (-1.0..=1.0).contains(t));
        }
        // The executed elite action equals the weighted mean's first step (one elite).
        assert_eq!(eval.action, eval.mean[..4].to_vec());
    }

    #[test]
    fn known_reward_scoring_replaces_the_reward_head() {
        // The model's reward pulls towards (1, 0); the known reward towards (-0.5, 0.5).
        let spec = PointMassSpec::new(vec![1.0, 0.0]);
        let target = [-0.5f32, 0.5];
        let known = move |_before: &[f32], after: &[f32], _a: &[f32]| {
            -((after[0] - target[0]).powi(2) + (after[1] - target[1]).powi(2)).sqrt()
        };
        let mut env = PointMassEnv::new(spec.clone());
        let mut controller = PlannerController::new(small(2), PointMassModel::new(spec));
        controller.options.scoring = Scoring::Known(&known);
        run_episode(&mut env, &mut controller, 0, 1000).unwrap();
        let p = env.position();
        let to_target = ((p[0] + 0.5).powi(2) + (p[1] - 0.5).powi(2)).sqrt();
        assert!(to_target < 0.1, "{p:?}");
        assert!(env.distance_to_goal() > 1.0);

        // A model without a decoder cannot be scored with a known reward.
        let mut hidden = Recording::new(PointMassModel::new(PointMassSpec::new(vec![1.0, 0.0])));
        hidden.decoder = false;
        let options = PlanOptions {
            mode: ActMode::Eval,
            scoring: Scoring::Known(&known),
        };
        let obs = env.reset(0);
        let err = small(2)
            .plan(&mut hidden, &obs, &mut WarmStart::new(), &options)
            .unwrap_err();
        assert!(matches!(err, PlanError::NoDecoder), "{err}");
    }

    #[test]
    fn known_reward_equal_to_the_true_reward_gives_the_same_values() {
        let spec = PointMassSpec::new(vec![0.4, -0.3]);
        let s = spec.clone();
        let known = move |_b: &[f32], after: &[f32], a: &[f32]| {
            let d = ((f64::from(after[0]) - s.goal[0]).powi(2)
                + (f64::from(after[1]) - s.goal[1]).powi(2))
            .sqrt();
            let effort: f64 = a.iter().map(|&x| f64::from(x).powi(2)).sum();
            (-d - s.ctrl_cost * effort) as f32
        };
        let mut env = PointMassEnv::new(spec.clone());
        let obs = env.reset(3);
        let mut a = small(9);
        let mut b = small(9);
        let pa = a
            .plan(
                &mut PointMassModel::new(spec.clone()),
                &obs,
                &mut WarmStart::new(),
                &PlanOptions::eval(),
            )
            .unwrap();
        let options = PlanOptions {
            mode: ActMode::Eval,
            scoring: Scoring::Known(&known),
        };
        let pb = b
            .plan(
                &mut PointMassModel::new(spec),
                &obs,
                &mut WarmStart::new(),
                &options,
            )
            .unwrap();
        for (x, y) in pa.elite_values.iter().zip(&pb.elite_values) {
            assert!((x - y).abs() < 1e-4, "{x} vs {y}");
        }
    }

    proptest! {
        #[test]
        fn elite_update_invariants(
            values in proptest::collection::vec(-50.0f32..50.0, 8..40),
            k in 1usize..8,
            temperature in 0.01f32..5.0,
            seed in 0u64..1000,
        ) {
            let n = values.len();
            let elites = select_elites(&values, k);
            prop_assert_eq!(elites.len(), k);
            let worst_elite = values[*elites.last().unwrap()];
            for (i, v) in values.iter().enumerate() {
                if !elites.contains(&i) {
                    prop_assert!(*v <= worst_elite);
                }
            }
            let ev: Vec<f32> = elites.iter().map(|&i| values[i]).collect();
            let w = elite_weights(&ev, temperature);
            prop_assert!((w.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            prop_assert!(w.windows(2).all(|p| p[0] >= p[1]), "best first, largest weight");
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let actions: Vec<f32> = (0..2 * n * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
            let (m, s) = elite_moments(&actions, n, 3, &elites, &w, (0.05, 2.0));
            prop_assert!(m.iter().all(|x| (-1.0..=1.0).contains(x)));
            prop_assert!(s.iter().all(|x| (0.05..=2.0).contains(x)));
            let u: f64 = rng.random();
            prop_assert!(sample_categorical(&w, u) < k);
        }
    }
}
