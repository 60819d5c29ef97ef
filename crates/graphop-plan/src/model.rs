//! The model interface MPPI plans through.

use rand_chacha::ChaCha8Rng;

/// The outcome of one batched transition of `n` candidates.
#[derive(Clone, Debug)]
pub struct Transition<L> {
    /// The next states (`n` of them).
    pub next: L,
    /// `r̂(z_i, a_i)`, one per candidate.
    pub rewards: Vec<f32>,
    /// Whether the next state is terminal (a termination head or the task's rule); a model
    /// without terminations returns all `false`.
    pub terminated: Vec<bool>,
}

/// Physical quantities decoded from a batch of `n` states, `n × dim` row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Decoded {
    /// Quantities per state (e.g. `qpos ++ qvel`, or per-body features of an observation
    /// head, concatenated); the model documents its layout.
    pub dim: usize,
    /// The values.
    pub values: Vec<f32>,
}

/// Everything one MPPI iteration needs from the model, for `n` candidates over `H` steps.
#[derive(Clone, Debug)]
pub struct Rollout {
    /// `r̂_t` of candidate `i` at `rewards[t·n + i]` (`H × n`).
    pub rewards: Vec<f32>,
    /// Whether the state reached by step `t` is terminal, at `terminated[t·n + i]` (`H × n`).
    pub terminated: Vec<bool>,
    /// The terminal value `V(ẑ_{t+H})` per candidate (`n`).
    pub terminal_values: Vec<f32>,
    /// Decoded states `ẑ_t, …, ẑ_{t+H}` (`(H + 1) × n × dim`), when requested.
    pub decoded: Option<Decoded>,
}

/// A dynamics model bound to the current morphology, as MPPI uses it.
///
/// Implemented by the true simulator ([`SimModel`](crate::SimModel)), by the known-dynamics
/// test model ([`PointMassModel`](crate::PointMassModel)), and — through an adapter binding a
/// world model to one morphology graph — by every learned world model.
///
/// The model interface MPPI plans through: [`PlanningModel`].
///
/// The planner needs five batched operations of a model bound to one morphology (paper
/// Sec. "Model-Based Control with Variable Graphs"): encode the current observation once,
/// replicate that state across candidates, step a batch of candidates under per-actuator
/// actions (reward and next state), a terminal value, and a policy-prior sample. A decoder
/// of physical quantities is optional and serves the known-reward diagnostic (paper
/// Sec. "Reward, Value, and Variable-Action Heads").
///
/// Batches are plain row-major `f32` buffers: actions of `n` candidates are `n × A`, where
/// `A = action_dim()` is the current morphology's actuator count. All candidates of one
/// MPPI iteration go through a single [`PlanningModel::rollout`] call; its provided
/// implementation is built from [`PlanningModel::step`], and a model may override it (the
/// true-simulator oracle does, to run candidates in parallel).
///
/// # Adapting a world model
///
/// A learned `graphop_wm::WorldModel` becomes a `PlanningModel` through
/// [`WorldModelPlanner`](crate::WorldModelPlanner), bound to one morphology for an episode: it prepares the
/// morphology once (the morphology encoder runs outside the planning loop), caches its
/// context repeated for the `policy_samples` and the `samples` candidates, and maps
/// `encode` / `replicate` / `step` (reward `r̂(z, a)` then `z' = d(z, a)`, no termination
/// head: all `false`) / `terminal_value` (`V(z)` or `V̄(z)`) / `sample_policy`
/// (`tanh(μ + σ·ε)` from the edge policy's `(μ, log σ)`) / `decode` (the observation head)
/// onto the model's no-grad calls. [`ParallelWorldModelPlanner`](crate::ParallelWorldModelPlanner) splits the
/// candidates over model copies. Action rows are in actuator order, the order of
/// [`graphop_sim::Env::step`]'s action.
pub trait PlanningModel {
    /// What [`PlanningModel::encode`] reads: the current observation.
    type Observation: ?Sized;
    /// A batch of states (latent or physical) of the current morphology.
    type Latent;
    /// The model's error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The current morphology's actuator count `|E_m^act|`: the action dimension.
    fn action_dim(&self) -> usize;

    /// Encodes one observation into a batch of one state.
    fn encode(&mut self, observation: &Self::Observation) -> Result<Self::Latent, Self::Error>;

    /// Replicates a batch of one state `n` times ("replicates the current graph state
    /// across candidates").
    fn replicate(&mut self, state: &Self::Latent, n: usize) -> Result<Self::Latent, Self::Error>;

    /// One batched transition: for the `n` states of `states` and the actions `n × A`,
    /// the reward `r̂(z_i, a_i)`, the next state and its termination flag.
    fn step(
        &mut self,
        states: &Self::Latent,
        actions: &[f32],
    ) -> Result<Transition<Self::Latent>, Self::Error>;

    /// The terminal value of each of `n` states (TD-MPC2 samples `a ~ π(z)` and averages two
    /// Q heads; GraphOp-WM's reference planner uses `V̄(g)`). A model without a value
    /// function returns zeros.
    fn terminal_value(
        &mut self,
        states: &Self::Latent,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, Self::Error>;

    /// A sample `a ~ π(·|z)` in `[-1, 1]` for each of `n` states (`n × A`), or `None` when
    /// the model has no policy prior.
    fn sample_policy(
        &mut self,
        _states: &Self::Latent,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Option<Vec<f32>>, Self::Error> {
        Ok(None)
    }

    /// Physical quantities of `n` states, or `None` when the model has no decoder.
    fn decode(&mut self, _states: &Self::Latent) -> Result<Option<Decoded>, Self::Error> {
        Ok(None)
    }

    /// Rolls `n` candidates out from the batch-of-one `root` under `actions`, laid out
    /// `H × n × A` (step `t` of candidate `i` at `(t·n + i)·A`), and evaluates the terminal
    /// value; with `decode` the states `ẑ_t … ẑ_{t+H}` are decoded too (`None` if the
    /// model has no decoder).
    ///
    /// Steps after a terminal state are still evaluated by this provided implementation;
    /// the planner masks them.
    fn rollout(
        &mut self,
        root: &Self::Latent,
        actions: &[f32],
        n: usize,
        decode: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<Rollout, Self::Error> {
        let step_len = n * self.action_dim();
        let horizon = actions.len().checked_div(step_len).unwrap_or(0);
        let mut states = self.replicate(root, n)?;
        let mut rewards = Vec::with_capacity(horizon * n);
        let mut terminated = Vec::with_capacity(horizon * n);
        let mut decoded: Option<Decoded> = None;
        let mut can_decode = decode;
        append_decoded(self, &states, &mut decoded, &mut can_decode)?;
        for t in 0..horizon {
            let step = self.step(&states, &actions[t * step_len..(t + 1) * step_len])?;
            rewards.extend_from_slice(&step.rewards);
            terminated.extend_from_slice(&step.terminated);
            states = step.next;
            append_decoded(self, &states, &mut decoded, &mut can_decode)?;
        }
        let terminal_values = self.terminal_value(&states, rng)?;
        Ok(Rollout {
            rewards,
            terminated,
            terminal_values,
            decoded,
        })
    }
}

/// Decodes `states` and appends them to `acc` while decoding is enabled; a model without a
/// decoder switches decoding off.
fn append_decoded<M: PlanningModel + ?Sized>(
    model: &mut M,
    states: &M::Latent,
    acc: &mut Option<Decoded>,
    enabled: &mut bool,
) -> Result<(), M::Error> {
    if !*enabled {
        return Ok(());
    }
    match model.decode(states)? {
        Some(d) => match acc.as_mut() {
            Some(all) => all.values.extend_from_slice(&d.values),
            None => *acc = Some(d),
        },
        None => {
            *enabled = false;
            *acc = None;
        }
    }
    Ok(())
}

/// A known task reward evaluated on decoded physical quantities, replacing the model's
/// reward head in the known-reward diagnostic mode (paper Sec. "Reward, Value, and
/// Variable-Action Heads": "known MuJoCo reward functions can be evaluated directly from
/// predicted physical quantities").
///
/// Every closure `Fn(before, after, action) -> f32` is a `KnownReward`.
pub trait KnownReward {
    /// The reward of the step from the decoded state `before` to the decoded state `after`
    /// under the normalized `action` (length `A`).
    fn reward(&self, before: &[f32], after: &[f32], action: &[f32]) -> f32;

    /// Whether the decoded state `after` is terminal; `None` (the default) leaves the
    /// decision to the model's termination output.
    fn terminated(&self, _after: &[f32]) -> Option<bool> {
        None
    }
}

impl<F: Fn(&[f32], &[f32], &[f32]) -> f32> KnownReward for F {
    fn reward(&self, before: &[f32], after: &[f32], action: &[f32]) -> f32 {
        self(before, after, action)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::point_mass::{PointMassModel, PointMassSpec, PointMassStates};
    use rand::SeedableRng;

    #[test]
    fn the_provided_rollout_lays_out_steps_then_candidates() {
        let spec = PointMassSpec::new(vec![1.0]);
        let mut model = PointMassModel::new(spec.clone());
        let root = PointMassStates(vec![0.0, 0.0]);
        // H = 2, n = 2: candidate 0 pushes +1 then 0, candidate 1 pushes -1 then -1.
        let actions = [1.0, -1.0, 0.0, -1.0];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let r = model.rollout(&root, &actions, 2, true, &mut rng).unwrap();
        let (mut p0, mut v0) = ([0.0], [0.0]);
        let (mut p1, mut v1) = ([0.0], [0.0]);
        let r00 = spec.advance(&mut p0, &mut v0, &[1.0]) as f32;
        let r10 = spec.advance(&mut p1, &mut v1, &[-1.0]) as f32;
        let d1 = [p0[0] as f32, v0[0] as f32, p1[0] as f32, v1[0] as f32];
        let r01 = spec.advance(&mut p0, &mut v0, &[0.0]) as f32;
        let r11 = spec.advance(&mut p1, &mut v1, &[-1.0]) as f32;
        assert_eq!(r.rewards, vec![r00, r10, r01, r11]);
        assert_eq!(r.terminated, vec![false; 4]);
        assert_eq!(r.terminal_values, vec![0.0; 2]);
        let d = r.decoded.unwrap();
        assert_eq!(d.dim, 2);
        assert_eq!(d.values.len(), 3 * 2 * 2);
        assert_eq!(&d.values[..4], &[0.0; 4]);
        assert_eq!(&d.values[4..8], &d1);
        assert_eq!(
            &d.values[8..],
            &[p0[0] as f32, v0[0] as f32, p1[0] as f32, v1[0] as f32]
        );
        let plain = model.rollout(&root, &actions, 2, false, &mut rng).unwrap();
        assert!(plain.decoded.is_none());
        assert_eq!(plain.rewards, r.rewards);
    }
}
