//! The oracle: MPPI through the true simulator.

use crate::error::PlanError;
use crate::eval::{Controller, write_action};
use crate::model::{Decoded, PlanningModel, Rollout, Transition};
use crate::mppi::{Mppi, PlanOptions, WarmStart};
use graphop_sim::{Env, EnvConfig, LocomotionEnv, Observation, SimError, Snapshot};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// The full simulator state of one environment.
#[derive(Clone, Debug, PartialEq)]
pub struct SimState {
    /// MuJoCo's exact state and the episode progress.
    pub snapshot: Snapshot,
}

impl SimState {
    /// The current state of `env`.
    pub fn of(env: &LocomotionEnv) -> SimState {
        SimState {
            snapshot: env.snapshot(),
        }
    }

    /// Generalized coordinates, root x included.
    pub fn qpos(&self) -> &[f64] {
        &self.snapshot.state.qpos
    }

    /// Generalized velocities (unclipped).
    pub fn qvel(&self) -> &[f64] {
        &self.snapshot.state.qvel
    }
}

/// A batch of simulator states, one exact snapshot per candidate, and whether each state is
/// terminal.
#[derive(Clone, Debug, PartialEq)]
pub struct SimStates {
    /// One snapshot per candidate.
    pub snapshots: Vec<Snapshot>,
    /// Terminal flags (terminal states are not stepped further).
    pub terminal: Vec<bool>,
}

/// The true simulator as a [`PlanningModel`], for one variant of a task family.
///
/// The oracle: MPPI that plans with the true simulator (copies of the real MuJoCo state),
/// with the same budget as the learned model, so planning returns can be normalized
/// between a random policy and this upper reference.
///
/// A candidate's state is an exact [`Snapshot`] of MuJoCo's state (qpos, qvel, activations,
/// controls, the solver's warm start, time). Each simulated step restores it into a scratch
/// [`LocomotionEnv`] of the same compiled model ([`LocomotionEnv::restore_for_step`], no
/// `mj_resetData`), steps it with the task's frame skip, reward and health rule, and takes the
/// snapshot again, so a candidate that repeats the real actions reproduces the real
/// trajectory bit for bit.
///
/// The true simulator has no value function: the terminal value is 0. A step whose
/// simulation diverges counts as terminal with reward 0.
pub struct SimModel {
    workers: Vec<LocomotionEnv>,
    nq: usize,
    nv: usize,
    nu: usize,
}

impl std::fmt::Debug for SimModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimModel")
            .field("workers", &self.workers.len())
            .field("nq", &self.nq)
            .field("nu", &self.nu)
            .finish()
    }
}

impl SimModel {
    /// The simulator of `env`'s task and compiled model, under `env`'s health-termination
    /// setting, with one scratch environment per rayon thread.
    pub fn for_env(env: &LocomotionEnv) -> Result<SimModel, SimError> {
        SimModel::with_workers(env, rayon::current_num_threads().max(1))
    }

    /// As [`SimModel::for_env`] with `workers` scratch environments (candidates are split
    /// into that many contiguous chunks, simulated in parallel; the result does not depend
    /// on the count).
    pub fn with_workers(env: &LocomotionEnv, workers: usize) -> Result<SimModel, SimError> {
        let config = EnvConfig {
            terminate_when_unhealthy: env.config().terminate_when_unhealthy,
            reset_noise: false,
            max_episode_steps: None,
            features: false,
            contact_forces_in_observation: env.config().contact_forces_in_observation,
        };
        let workers = (0..workers.max(1))
            .map(|_| LocomotionEnv::new(env.task(), env.model().clone(), config))
            .collect::<Result<Vec<_>, _>>()?;
        let m = env.model();
        Ok(SimModel {
            workers,
            nq: m.nq(),
            nv: m.nv(),
            nu: m.nu(),
        })
    }

    /// Width of a decoded state: `nq + nv` (`qpos ++ qvel`).
    pub fn decoded_dim(&self) -> usize {
        self.nq + self.nv
    }

    fn rows(&self, states: &SimStates) -> usize {
        states.terminal.len()
    }

    fn check_actions(&self, n: usize, len: usize, horizon: usize) -> Result<(), SimError> {
        if len != horizon * n * self.nu {
            return Err(SimError::ActionDim {
                expected: horizon * n * self.nu,
                got: len,
            });
        }
        Ok(())
    }
}

/// One worker's share of a rollout: candidates `start..start + len`.
struct Chunk {
    snapshots: Vec<Snapshot>,
    terminal: Vec<bool>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    decoded: Vec<f32>,
}

/// Simulates candidates `range` of a batch for every step of `actions` (`H × n × nu`).
fn simulate_chunk(
    env: &mut LocomotionEnv,
    init: (&[Snapshot], &[bool]),
    actions: &[f64],
    (n, nu): (usize, usize),
    range: std::ops::Range<usize>,
    decode: bool,
) -> Result<Chunk, SimError> {
    let len = range.len();
    let horizon = actions.len() / (n * nu).max(1);
    let mut c = Chunk {
        snapshots: init.0[range.clone()].to_vec(),
        terminal: init.1[range.clone()].to_vec(),
        rewards: vec![0.0; horizon * len],
        terminated: vec![false; horizon * len],
        decoded: Vec::new(),
    };
    let push_decoded = |c: &mut Chunk| {
        for snap in &c.snapshots {
            let s = &snap.state;
            c.decoded
                .extend(s.qpos.iter().chain(&s.qvel).map(|&x| x as f32));
        }
    };
    let mut decoded_steps = Vec::new();
    if decode {
        push_decoded(&mut c);
        decoded_steps.push(std::mem::take(&mut c.decoded));
    }
    for t in 0..horizon {
        for k in 0..len {
            let i = range.start + k;
            if !c.terminal[k] {
                env.restore_for_step(&c.snapshots[k])?;
                let step = env.step(&actions[(t * n + i) * nu..(t * n + i + 1) * nu])?;
                if step.diverged {
                    c.terminal[k] = true;
                } else {
                    c.rewards[t * len + k] = step.reward as f32;
                    c.terminal[k] = step.terminated;
                    env.snapshot_into(&mut c.snapshots[k]);
                }
            }
            c.terminated[t * len + k] = c.terminal[k];
        }
        if decode {
            push_decoded(&mut c);
            decoded_steps.push(std::mem::take(&mut c.decoded));
        }
    }
    c.decoded = decoded_steps.concat();
    Ok(c)
}

/// A merged rollout: final states, `H × n` rewards and terminal flags, and the decoded
/// states `(H + 1) × n × (nq + nv)` (empty unless requested).
struct Simulated {
    states: SimStates,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    decoded: Vec<f32>,
}

impl SimModel {
    /// Runs `actions` (`H × n × nu`) from `states` on all workers in parallel and merges
    /// the chunks back into candidate order.
    fn simulate(
        &mut self,
        states: &SimStates,
        actions: &[f32],
        n: usize,
        decode: bool,
    ) -> Result<Simulated, SimError> {
        let horizon = actions.len().checked_div(n * self.nu).unwrap_or(0);
        self.check_actions(n, actions.len(), horizon)?;
        let actions: Vec<f64> = actions.iter().map(|&a| f64::from(a)).collect();
        let per = n.div_ceil(self.workers.len()).max(1);
        let nu = self.nu;
        let init = (&states.snapshots[..], &states.terminal[..]);
        let chunks = self
            .workers
            .par_iter_mut()
            .enumerate()
            .filter_map(|(w, env)| {
                let start = (w * per).min(n);
                let end = ((w + 1) * per).min(n);
                (start < end)
                    .then(|| simulate_chunk(env, init, &actions, (n, nu), start..end, decode))
            })
            .collect::<Result<Vec<Chunk>, SimError>>()?;
        let dd = self.decoded_dim();
        let mut out = SimStates {
            snapshots: Vec::with_capacity(n),
            terminal: Vec::with_capacity(n),
        };
        let mut rewards = vec![0.0; horizon * n];
        let mut terminated = vec![false; horizon * n];
        let mut decoded = vec![0.0; if decode { (horizon + 1) * n * dd } else { 0 }];
        let mut start = 0;
        for c in &chunks {
            let len = c.terminal.len();
            out.snapshots.extend_from_slice(&c.snapshots);
            out.terminal.extend_from_slice(&c.terminal);
            for t in 0..horizon {
                rewards[t * n + start..t * n + start + len]
                    .copy_from_slice(&c.rewards[t * len..(t + 1) * len]);
                terminated[t * n + start..t * n + start + len]
                    .copy_from_slice(&c.terminated[t * len..(t + 1) * len]);
            }
            if decode {
                for t in 0..=horizon {
                    decoded[(t * n + start) * dd..(t * n + start + len) * dd]
                        .copy_from_slice(&c.decoded[t * len * dd..(t + 1) * len * dd]);
                }
            }
            start += len;
        }
        Ok(Simulated {
            states: out,
            rewards,
            terminated,
            decoded,
        })
    }
}

impl PlanningModel for SimModel {
    type Observation = SimState;
    type Latent = SimStates;
    type Error = SimError;

    fn action_dim(&self) -> usize {
        self.nu
    }

    fn encode(&mut self, observation: &SimState) -> Result<SimStates, SimError> {
        for (field, expected, got) in [
            ("qpos", self.nq, observation.qpos().len()),
            ("qvel", self.nv, observation.qvel().len()),
        ] {
            if expected != got {
                return Err(SimError::StateDim {
                    field,
                    expected,
                    got,
                });
            }
        }
        Ok(SimStates {
            snapshots: vec![observation.snapshot.clone()],
            terminal: vec![false],
        })
    }

    fn replicate(&mut self, state: &SimStates, n: usize) -> Result<SimStates, SimError> {
        Ok(SimStates {
            snapshots: (0..n)
                .flat_map(|_| state.snapshots.iter().cloned())
                .collect(),
            terminal: state.terminal.repeat(n),
        })
    }

    fn step(
        &mut self,
        states: &SimStates,
        actions: &[f32],
    ) -> Result<Transition<SimStates>, SimError> {
        let n = self.rows(states);
        let sim = self.simulate(states, actions, n, false)?;
        Ok(Transition {
            next: sim.states,
            rewards: sim.rewards,
            terminated: sim.terminated,
        })
    }

    fn terminal_value(
        &mut self,
        states: &SimStates,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, SimError> {
        Ok(vec![0.0; self.rows(states)])
    }

    /// Decodes `qpos ++ qvel` per state.
    fn decode(&mut self, states: &SimStates) -> Result<Option<Decoded>, SimError> {
        let mut values = Vec::with_capacity(self.rows(states) * self.decoded_dim());
        for snap in &states.snapshots {
            let s = &snap.state;
            values.extend(s.qpos.iter().chain(&s.qvel).map(|&x| x as f32));
        }
        Ok(Some(Decoded {
            dim: self.decoded_dim(),
            values,
        }))
    }

    /// All candidates over the whole horizon in one parallel pass (each worker simulates a
    /// contiguous chunk of candidates for all steps).
    fn rollout(
        &mut self,
        root: &SimStates,
        actions: &[f32],
        n: usize,
        decode: bool,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Rollout, SimError> {
        let start = self.replicate(root, n)?;
        let sim = self.simulate(&start, actions, n, decode)?;
        Ok(Rollout {
            rewards: sim.rewards,
            terminated: sim.terminated,
            terminal_values: vec![0.0; n],
            decoded: decode.then(|| Decoded {
                dim: self.decoded_dim(),
                values: sim.decoded,
            }),
        })
    }
}

/// Oracle MPPI as a [`Controller`] of a [`LocomotionEnv`]: plans from the environment's
/// true state with a [`SimModel`] of the same variant.
#[derive(Debug)]
pub struct OracleController<'a> {
    /// The planner.
    pub mppi: Mppi,
    /// The simulator of the evaluated variant.
    pub model: SimModel,
    /// Per-call options (evaluation mode by default).
    pub options: PlanOptions<'a>,
    warm: WarmStart,
}

impl<'a> OracleController<'a> {
    /// Oracle planning for `env`'s variant (the planner's `policy_samples` must be 0: the
    /// simulator has no policy prior).
    pub fn new(mppi: Mppi, env: &LocomotionEnv) -> Result<OracleController<'a>, PlanError> {
        if mppi.config().policy_samples > 0 {
            return Err(PlanError::NoPolicyPrior {
                policy_samples: mppi.config().policy_samples,
            });
        }
        Ok(OracleController {
            mppi,
            model: SimModel::for_env(env)?,
            options: PlanOptions::eval(),
            warm: WarmStart::new(),
        })
    }
}

impl Controller<LocomotionEnv> for OracleController<'_> {
    fn begin_episode(&mut self, _env: &LocomotionEnv, _obs: &Observation) -> Result<(), PlanError> {
        self.warm.reset();
        Ok(())
    }

    fn act(
        &mut self,
        env: &LocomotionEnv,
        _obs: &Observation,
        action: &mut [f64],
    ) -> Result<(), PlanError> {
        if env.action_dim() != self.model.action_dim() {
            return Err(PlanError::ModelOutput {
                what: "oracle action dimension",
                expected: env.action_dim(),
                got: self.model.action_dim(),
            });
        }
        let state = SimState::of(env);
        let plan = self
            .mppi
            .plan(&mut self.model, &state, &mut self.warm, &self.options)?;
        write_action(&plan.action, action)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MppiConfig;
    use crate::eval::{UniformRandom, mean_return, run_episodes};
    use crate::mppi::{ActMode, Scoring};
    use graphop_sim::Task;
    use std::path::Path;

    fn canonical(task: Task) -> LocomotionEnv {
        let file = match task {
            Task::Hopper => "hopper.xml",
            Task::Walker2d => "walker2d.xml",
            Task::HalfCheetah => "half_cheetah.xml",
            Task::Swimmer => "swimmer.xml",
            Task::Ant => "ant.xml",
        };
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data/models")
            .join(file);
        let xml = std::fs::read_to_string(&path).unwrap();
        LocomotionEnv::from_mjcf(task, &xml, EnvConfig::gymnasium(task)).unwrap()
    }

    fn budget() -> MppiConfig {
        MppiConfig {
            horizon: 3,
            iterations: 2,
            samples: 48,
            elites: 8,
            policy_samples: 0,
            ..MppiConfig::reference()
        }
    }

    #[test]
    fn the_oracle_reproduces_the_real_step() {
        let mut env = canonical(Task::Hopper);
        env.reset(4);
        let mut model = SimModel::with_workers(&env, 2).unwrap();
        let actions = [[0.4f32, -0.8, 0.2], [-0.3, 0.9, 0.5], [0.1, 0.1, -1.0]];
        let mut z = model.encode(&SimState::of(&env)).unwrap();
        for (t, a) in actions.iter().enumerate() {
            let pred = model.step(&z, a).unwrap();
            let real = env.step(&a.map(f64::from)).unwrap();
            // Exact snapshots carry the warm start: the prediction is the real step, bit
            // for bit (the reward only through its f32 rounding).
            assert_eq!(pred.rewards[0], real.reward as f32, "step {t}");
            let next = &pred.next.snapshots[0].state;
            assert_eq!(&next.qpos[..], env.data().qpos(), "step {t}");
            assert_eq!(&next.qvel[..], env.data().qvel(), "step {t}");
            assert_eq!(pred.terminated[0], real.terminated);
            z = pred.next;
        }
    }

    #[test]
    fn rollouts_do_not_depend_on_the_worker_count() {
        let mut env = canonical(Task::Walker2d);
        env.reset(1);
        let state = SimState::of(&env);
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        let n = 7;
        let actions: Vec<f32> = (0..3 * n * 6)
            .map(|k| ((k * 37 % 17) as f32 / 8.0) - 1.0)
            .collect();
        let mut results = Vec::new();
        for workers in [1, 3] {
            let mut model = SimModel::with_workers(&env, workers).unwrap();
            let root = model.encode(&state).unwrap();
            let r = model.rollout(&root, &actions, n, true, &mut rng).unwrap();
            results.push((r.rewards, r.terminated, r.decoded.unwrap().values));
        }
        assert_eq!(results[0], results[1]);
        // The parallel rollout equals the provided step-by-step one.
        let mut model = SimModel::with_workers(&env, 2).unwrap();
        let root = model.encode(&state).unwrap();
        let mut z = model.replicate(&root, n).unwrap();
        let mut rewards = Vec::new();
        for t in 0..3 {
            let s = model
                .step(&z, &actions[t * n * 6..(t + 1) * n * 6])
                .unwrap();
            rewards.extend(s.rewards);
            z = s.next;
        }
        assert_eq!(rewards, results[0].0);
    }

    #[test]
    fn oracle_planning_for_hopper_and_walker2d_in_one_process() {
        let mut mppi = Mppi::new(budget(), 3).unwrap();
        let mut envs = [canonical(Task::Hopper), canonical(Task::Walker2d)];
        let mut models: Vec<SimModel> =
            envs.iter().map(|e| SimModel::for_env(e).unwrap()).collect();
        let mut warms = [WarmStart::new(), WarmStart::new()];
        for e in envs.iter_mut() {
            e.reset(0);
        }
        for _ in 0..5 {
            for k in 0..2 {
                let state = SimState::of(&envs[k]);
                let plan = mppi
                    .plan(&mut models[k], &state, &mut warms[k], &PlanOptions::eval())
                    .unwrap();
                assert_eq!(plan.action.len(), [3, 6][k]);
                let a: Vec<f64> = plan.action.iter().map(|&x| f64::from(x)).collect();
                assert!(!envs[k].step(&a).unwrap().done());
            }
        }
    }

    #[test]
    fn oracle_mppi_beats_the_random_policy_on_hopper() {
        let mut env = canonical(Task::Hopper);
        let seeds = [0, 1];
        let mut random = UniformRandom::new(5);
        let random_eps = run_episodes(&mut env, &mut random, &seeds, 60).unwrap();
        let mut oracle = OracleController::new(Mppi::new(budget(), 1).unwrap(), &env).unwrap();
        let oracle_eps = run_episodes(&mut env, &mut oracle, &seeds, 60).unwrap();
        let (r, o) = (
            mean_return(&random_eps).unwrap(),
            mean_return(&oracle_eps).unwrap(),
        );
        eprintln!("hopper 60 steps: random {r:.2} {random_eps:?}, oracle {o:.2} {oracle_eps:?}");
        assert!(o > r + 10.0, "oracle {o} vs random {r}");
    }

    #[test]
    fn known_hopper_reward_from_decoded_qpos_matches_the_simulator_reward() {
        let env = {
            let mut e = canonical(Task::Hopper);
            e.reset(2);
            e
        };
        let spec = Task::Hopper.spec();
        let dt = env.dt();
        let nq = env.model().nq();
        let known = move |before: &[f32], after: &[f32], a: &[f32]| {
            let q: Vec<f64> = after[..nq].iter().map(|&x| f64::from(x)).collect();
            let v: Vec<f64> = after[nq..].iter().map(|&x| f64::from(x)).collect();
            let a: Vec<f64> = a.iter().map(|&x| f64::from(x)).collect();
            let healthy = spec.is_healthy(&q, &v);
            spec.reward(f64::from(before[0]), q[0], dt, &a, healthy)
                .total as f32
        };
        let state = SimState::of(&env);
        let mut model = SimModel::for_env(&env).unwrap();
        let run = |scoring: Scoring<'_>, model: &mut SimModel| {
            let options = PlanOptions {
                mode: ActMode::Eval,
                scoring,
            };
            Mppi::new(budget(), 6)
                .unwrap()
                .plan(model, &state, &mut WarmStart::new(), &options)
                .unwrap()
        };
        let by_model = run(Scoring::Model, &mut model);
        let by_known = run(Scoring::Known(&known), &mut model);
        // x is decoded in f32, so the forward velocity differs in the 1e-3 range at most.
        for (x, y) in by_model.elite_values.iter().zip(&by_known.elite_values) {
            assert!((x - y).abs() < 2e-2, "{x} vs {y}");
        }
    }

    #[test]
    fn evaluation_requires_health_termination_and_a_prior_free_oracle() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/models/hopper.xml");
        let xml = std::fs::read_to_string(path).unwrap();
        let config = EnvConfig {
            terminate_when_unhealthy: false,
            ..EnvConfig::gymnasium(Task::Hopper)
        };
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, config).unwrap();
        let err = run_episodes(&mut env, &mut UniformRandom::new(0), &[0], 10).unwrap_err();
        assert!(matches!(err, PlanError::HealthTerminationOff), "{err}");
        let mppi = Mppi::new(MppiConfig::reference(), 0).unwrap();
        assert!(matches!(
            OracleController::new(mppi, &env),
            Err(PlanError::NoPolicyPrior { policy_samples: 24 })
        ));
    }
}
