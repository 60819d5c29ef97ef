//! Trajectories: single rollouts, paired rollouts of two morphology variants, and parallel
//! collection over many (variant, seed) jobs.

use crate::data::WarningCounts;
use crate::env::{Env, EnvConfig, LocomotionEnv, Observation, ResetNoise};
use crate::error::SimError;
use crate::features::{EDGE_FEATURE_DIM, NODE_FEATURE_DIM};
use crate::model::Model;
use crate::planner::{Planner, PlannerSpec};
use crate::policy::{NoisePolicy, NoiseSpec, Policy, ReplayPolicy};
use crate::task::Task;
use crate::transfer::Aligner;
use rayon::prelude::*;
use std::sync::Arc;

/// One episode (or fixed-length segment) of a task on one variant. Arrays are flat and
/// row-major; state-indexed arrays have `len() + 1` rows (the initial state first),
/// step-indexed arrays `len()` rows.
///
/// Paired rollouts are the paper's paired-morphology data: two variants start from one state
/// at the aligned pose (a state of the first variant and its counterpart on the second, see
/// [`Aligner`](crate::Aligner)) and are driven by the same normalized action sequence.
///
/// Parallel collection runs each job on its own [`LocomotionEnv`] (its own `mjData`, a shared
/// read-only `Model`) inside the caller's rayon pool. Every random number of a job comes from
/// the job's seed, and results are returned in job order, so the output does not depend on
/// the number of threads.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// The task.
    pub task: Task,
    /// The seed of the reset noise and of the policy's randomness.
    pub seed: u64,
    /// Length of an observation vector.
    pub obs_dim: usize,
    /// Number of actuators.
    pub action_dim: usize,
    /// Number of body nodes.
    pub n_nodes: usize,
    /// Number of joint edges.
    pub n_edges: usize,
    /// Generalized coordinates per state.
    pub nq: usize,
    /// Degrees of freedom per state.
    pub nv: usize,
    /// gymnasium observations, `(len + 1) × obs_dim`.
    pub observations: Vec<f64>,
    /// Node features, `(len + 1) × n_nodes × NODE_FEATURE_DIM` (empty if features are off).
    pub nodes: Vec<f64>,
    /// Edge features, `(len + 1) × n_edges × EDGE_FEATURE_DIM` (empty if features are off).
    pub edges: Vec<f64>,
    /// Normalized actions, `len × action_dim`.
    pub actions: Vec<f64>,
    /// Rewards, `len`.
    pub rewards: Vec<f64>,
    /// Healthy flag of every state, `len + 1`.
    pub healthy: Vec<bool>,
    /// Full qpos (including the root x), `(len + 1) × nq`.
    pub qpos: Vec<f64>,
    /// Full qvel, `(len + 1) × nv`.
    pub qvel: Vec<f64>,
    /// The episode ended by the task's termination.
    pub terminated: bool,
    /// The episode ended by the time limit.
    pub truncated: bool,
    /// The simulation diverged; the step that diverged is not recorded (its state is not
    /// physical), so the trajectory ends at the last good state.
    pub diverged: bool,
    /// MuJoCo warnings summed over the recorded steps and the diverged one.
    pub warnings: WarningCounts,
}

impl Trajectory {
    /// Number of recorded steps (transitions).
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    /// Whether no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
    /// Observation of state `t` (0..=len).
    pub fn observation(&self, t: usize) -> &[f64] {
        &self.observations[t * self.obs_dim..(t + 1) * self.obs_dim]
    }
    /// Node features of state `t`, `n_nodes × NODE_FEATURE_DIM`.
    pub fn node_features(&self, t: usize) -> &[f64] {
        let n = self.n_nodes * NODE_FEATURE_DIM;
        &self.nodes[t * n..(t + 1) * n]
    }
    /// Edge features of state `t`, `n_edges × EDGE_FEATURE_DIM`.
    pub fn edge_features(&self, t: usize) -> &[f64] {
        let n = self.n_edges * EDGE_FEATURE_DIM;
        &self.edges[t * n..(t + 1) * n]
    }
    /// Action of step `t` (0..len).
    pub fn action(&self, t: usize) -> &[f64] {
        &self.actions[t * self.action_dim..(t + 1) * self.action_dim]
    }
    /// qpos of state `t`.
    pub fn qpos_at(&self, t: usize) -> &[f64] {
        &self.qpos[t * self.nq..(t + 1) * self.nq]
    }
    /// qvel of state `t`.
    pub fn qvel_at(&self, t: usize) -> &[f64] {
        &self.qvel[t * self.nv..(t + 1) * self.nv]
    }

    fn start(env: &LocomotionEnv, seed: u64, steps: usize) -> Trajectory {
        let m = env.model();
        let (nq, nv) = (m.nq(), m.nv());
        Trajectory {
            task: env.task(),
            seed,
            obs_dim: env.observation_dim(),
            action_dim: env.action_dim(),
            n_nodes: env.layout().n_nodes(),
            n_edges: env.layout().n_edges(),
            nq,
            nv,
            observations: Vec::with_capacity((steps + 1) * env.observation_dim()),
            nodes: Vec::new(),
            edges: Vec::new(),
            actions: Vec::with_capacity(steps * env.action_dim()),
            rewards: Vec::with_capacity(steps),
            healthy: Vec::with_capacity(steps + 1),
            qpos: Vec::with_capacity((steps + 1) * nq),
            qvel: Vec::with_capacity((steps + 1) * nv),
            terminated: false,
            truncated: false,
            diverged: false,
            warnings: WarningCounts::default(),
        }
    }

    fn push_state(&mut self, env: &LocomotionEnv, obs: &Observation, healthy: bool) {
        self.observations.extend_from_slice(&obs.vector);
        self.nodes.extend_from_slice(&obs.nodes);
        self.edges.extend_from_slice(&obs.edges);
        self.healthy.push(healthy);
        self.qpos.extend_from_slice(env.data().qpos());
        self.qvel.extend_from_slice(env.data().qvel());
    }
}

/// Runs one episode of at most `steps` steps from the given reset noise under `policy`,
/// stopping early at termination, truncation or divergence. `seed` is recorded in the
/// trajectory.
pub fn rollout_from(
    env: &mut LocomotionEnv,
    noise: &ResetNoise,
    seed: u64,
    policy: &mut dyn Policy,
    steps: usize,
) -> Result<Trajectory, SimError> {
    let mut traj = Trajectory::start(env, seed, steps);
    let obs = env.reset_with_noise(noise)?;
    continue_rollout(env, &mut traj, obs, policy, steps)?;
    Ok(traj)
}

/// Runs one episode of at most `steps` steps from the explicit state `(qpos, qvel)` under
/// `policy`, stopping as [`rollout_from`] does.
pub fn rollout_from_state(
    env: &mut LocomotionEnv,
    qpos: &[f64],
    qvel: &[f64],
    seed: u64,
    policy: &mut dyn Policy,
    steps: usize,
) -> Result<Trajectory, SimError> {
    let mut traj = Trajectory::start(env, seed, steps);
    let obs = env.reset_to_state(qpos, qvel)?;
    continue_rollout(env, &mut traj, obs, policy, steps)?;
    Ok(traj)
}

/// Records the current state of a freshly reset `env`, then steps `policy` until `steps`
/// steps, termination, truncation or divergence.
fn continue_rollout(
    env: &mut LocomotionEnv,
    traj: &mut Trajectory,
    mut obs: Observation,
    policy: &mut dyn Policy,
    steps: usize,
) -> Result<(), SimError> {
    traj.push_state(env, &obs, env.is_healthy());
    let mut action = vec![0.0; env.action_dim()];
    for t in 0..steps {
        policy.act(t, &obs, &mut action);
        let step = env.step(&action)?;
        traj.warnings.add(&step.warnings);
        if step.diverged {
            traj.diverged = true;
            break;
        }
        let done = step.done();
        traj.actions.extend_from_slice(&action);
        traj.rewards.push(step.reward);
        traj.terminated = step.terminated;
        traj.truncated = step.truncated;
        obs = step.observation;
        traj.push_state(env, &obs, step.healthy);
        if done {
            break;
        }
    }
    Ok(())
}

/// The reset noise of `seed` for `env`'s task and dimensions (zeros if the environment's
/// reset noise is off).
pub fn reset_noise_for(env: &LocomotionEnv, seed: u64) -> ResetNoise {
    let m = env.model();
    if env.config().reset_noise {
        ResetNoise::sample(env.task(), m.nq(), m.nv(), seed)
    } else {
        ResetNoise::zeros(m.nq(), m.nv())
    }
}

/// Runs one episode reset with `seed` (as [`Env::reset`]) under `policy`.
pub fn rollout(
    env: &mut LocomotionEnv,
    seed: u64,
    policy: &mut dyn Policy,
    steps: usize,
) -> Result<Trajectory, SimError> {
    let noise = reset_noise_for(env, seed);
    rollout_from(env, &noise, seed, policy, steps)
}

/// Runs one episode under seeded exploration noise: reset noise and actions both from `seed`
/// (the planner of [`NoiseSpec::Planner`] draws from `seed` too).
pub fn noise_rollout(
    env: &mut LocomotionEnv,
    seed: u64,
    noise: NoiseSpec,
    steps: usize,
) -> Result<Trajectory, SimError> {
    if let NoiseSpec::Planner(spec) = noise {
        return rollout_with_planner(env, seed, spec, steps);
    }
    let mut policy = NoisePolicy::new(noise, env.action_dim(), seed)?;
    rollout(env, seed, &mut policy, steps)
}

/// Runs one episode reset with `seed` under the simulator planner of [`Planner`](crate::Planner),
/// stopping early as [`rollout_from`] does.
pub fn rollout_with_planner(
    env: &mut LocomotionEnv,
    seed: u64,
    spec: PlannerSpec,
    steps: usize,
) -> Result<Trajectory, SimError> {
    let noise = reset_noise_for(env, seed);
    let mut traj = Trajectory::start(env, seed, steps);
    let mut obs = env.reset_with_noise(&noise)?;
    traj.push_state(env, &obs, env.is_healthy());
    let mut planner = Planner::new(env, spec, seed)?;
    let mut action = vec![0.0; env.action_dim()];
    for _ in 0..steps {
        planner.act(env, &mut action)?;
        let step = env.step(&action)?;
        traj.warnings.add(&step.warnings);
        if step.diverged {
            traj.diverged = true;
            break;
        }
        traj.actions.extend_from_slice(&action);
        traj.rewards.push(step.reward);
        traj.terminated = step.terminated;
        traj.truncated = step.truncated;
        let done = step.done();
        obs = step.observation;
        traj.push_state(env, &obs, step.healthy);
        if done {
            break;
        }
    }
    Ok(traj)
}

/// Paired rollouts of two variants of one task from one state at the aligned pose: the first
/// variant starts at `(qpos, qvel)`, the second at its counterpart ([`Aligner::align`]), and
/// both replay the normalized action sequence `actions` (`steps × action_dim`). Each
/// trajectory stops on its own termination or divergence.
pub fn paired_rollout(
    a: &mut LocomotionEnv,
    b: &mut LocomotionEnv,
    start: (&[f64], &[f64]),
    seed: u64,
    actions: &[f64],
) -> Result<(Trajectory, Trajectory), SimError> {
    let (ma, mb) = (a.model().clone(), b.model().clone());
    for (what, x, y) in [
        ("nq", ma.nq(), mb.nq()),
        ("nv", ma.nv(), mb.nv()),
        ("action dimension", a.action_dim(), b.action_dim()),
    ] {
        if x != y {
            return Err(SimError::PairMismatch { what, a: x, b: y });
        }
    }
    if a.task() != b.task() {
        return Err(SimError::InvalidConfig {
            field: "task",
            reason: format!(
                "paired variants must share a task, got {} and {}",
                a.task(),
                b.task()
            ),
        });
    }
    let dim = a.action_dim();
    if !actions.len().is_multiple_of(dim) {
        return Err(SimError::InvalidConfig {
            field: "actions",
            reason: format!("{} values are not whole steps of {dim}", actions.len()),
        });
    }
    let (qpos, qvel) = start;
    let aligned = Aligner::new(ma, mb)?.align(qpos, qvel)?;
    let steps = actions.len() / dim;
    let mut replay = ReplayPolicy::new(actions.to_vec(), dim);
    let ta = rollout_from_state(a, qpos, qvel, seed, &mut replay.clone(), steps)?;
    let tb = rollout_from_state(b, &aligned.qpos, &aligned.qvel, seed, &mut replay, steps)?;
    Ok((ta, tb))
}

/// One unit of parallel collection: a compiled variant, a seed and an exploration policy.
#[derive(Clone, Debug)]
pub struct RolloutJob {
    /// The task whose rules apply.
    pub task: Task,
    /// The compiled variant (shared between jobs).
    pub model: Arc<Model>,
    /// Environment switches (e.g. health termination off for fixed-length segments).
    pub config: EnvConfig,
    /// Seed of the reset noise and the policy.
    pub seed: u64,
    /// Exploration policy.
    pub noise: NoiseSpec,
    /// Maximum number of steps.
    pub steps: usize,
}

/// A paired job: two compiled variants of one task, a start state of the first and the
/// action sequence both replay ([`paired_rollout`]).
#[derive(Clone, Debug)]
pub struct PairedJob {
    /// The task whose rules apply.
    pub task: Task,
    /// First variant.
    pub a: Arc<Model>,
    /// Second variant.
    pub b: Arc<Model>,
    /// Environment switches.
    pub config: EnvConfig,
    /// The seed recorded in both trajectories.
    pub seed: u64,
    /// The first variant's start state: qpos.
    pub qpos: Vec<f64>,
    /// The first variant's start state: qvel.
    pub qvel: Vec<f64>,
    /// Normalized actions, `steps × action_dim`.
    pub actions: Vec<f64>,
}

impl RolloutJob {
    /// Runs the job on a fresh environment.
    pub fn run(&self) -> Result<Trajectory, SimError> {
        let mut env = LocomotionEnv::new(self.task, self.model.clone(), self.config)?;
        noise_rollout(&mut env, self.seed, self.noise, self.steps)
    }
}

impl PairedJob {
    /// Runs the job on two fresh environments.
    pub fn run(&self) -> Result<(Trajectory, Trajectory), SimError> {
        let mut a = LocomotionEnv::new(self.task, self.a.clone(), self.config)?;
        let mut b = LocomotionEnv::new(self.task, self.b.clone(), self.config)?;
        let start = (self.qpos.as_slice(), self.qvel.as_slice());
        paired_rollout(&mut a, &mut b, start, self.seed, &self.actions)
    }
}

/// Runs `jobs` in parallel on the current rayon pool; results in job order, identical for
/// any number of threads.
pub fn collect(jobs: &[RolloutJob]) -> Vec<Result<Trajectory, SimError>> {
    jobs.par_iter().map(RolloutJob::run).collect()
}

/// Runs paired `jobs` in parallel on the current rayon pool; results in job order, identical
/// for any number of threads.
pub fn collect_paired(jobs: &[PairedJob]) -> Vec<Result<(Trajectory, Trajectory), SimError>> {
    jobs.par_iter().map(PairedJob::run).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::canonical_xml;

    fn model(file: &str) -> Arc<Model> {
        Arc::new(Model::from_xml_str(&canonical_xml(file)).unwrap())
    }

    fn segments(task: Task) -> EnvConfig {
        EnvConfig {
            terminate_when_unhealthy: false,
            ..EnvConfig::gymnasium(task)
        }
    }

    /// The hopper with a heavier torso, as a morphology variant.
    fn heavy_hopper() -> Arc<Model> {
        let xml = canonical_xml("hopper.xml").replace(
            "name=\"torso_geom\"",
            "name=\"torso_geom\" mass=\"7.330382858376185\"",
        );
        Arc::new(Model::from_xml_str(&xml).unwrap())
    }

    #[test]
    fn trajectory_shapes_and_consistency() {
        let mut env = LocomotionEnv::new(
            Task::Walker2d,
            model("walker2d.xml"),
            segments(Task::Walker2d),
        )
        .unwrap();
        let spec = NoiseSpec::OrnsteinUhlenbeck {
            rho: 0.8,
            sigma: 0.5,
        };
        let t = noise_rollout(&mut env, 17, spec, 50).unwrap();
        assert_eq!(t.len(), 50, "no termination with health termination off");
        assert!(!t.terminated && !t.truncated && !t.diverged);
        assert_eq!(t.observations.len(), 51 * 17);
        assert_eq!(t.nodes.len(), 51 * 7 * NODE_FEATURE_DIM);
        assert_eq!(t.edges.len(), 51 * 6 * EDGE_FEATURE_DIM);
        assert_eq!(t.actions.len(), 50 * 6);
        assert_eq!(t.healthy.len(), 51);
        assert_eq!((t.qpos.len(), t.qvel.len()), (51 * 9, 51 * 9));
        for s in 0..=50 {
            assert_eq!(t.observation(s)[..8], t.qpos_at(s)[1..]);
        }
        // Edge "action" column at state t+1 is the action applied in step t.
        for s in 0..50 {
            let e = t.edge_features(s + 1);
            for (k, a) in t.action(s).iter().enumerate() {
                assert_eq!(e[k * EDGE_FEATURE_DIM + 2], *a);
            }
        }
        // The healthy flags are the task's rule on the recorded states.
        let spec = Task::Walker2d.spec();
        for s in 0..=50 {
            assert_eq!(t.healthy[s], spec.is_healthy(t.qpos_at(s), t.qvel_at(s)));
        }
    }

    #[test]
    fn episodes_stop_at_termination_with_gymnasium_rules() {
        let mut env = LocomotionEnv::new(
            Task::Hopper,
            model("hopper.xml"),
            EnvConfig::gymnasium(Task::Hopper),
        )
        .unwrap();
        let t = noise_rollout(&mut env, 3, NoiseSpec::Uniform, 1000).unwrap();
        assert!(
            t.terminated && t.len() < 1000,
            "random hoppers fall within 1000 steps"
        );
        assert!(!t.healthy[t.len()]);
        assert!(t.healthy[..t.len()].iter().all(|&h| h));
    }

    #[test]
    fn closure_policies_see_the_observation() {
        let mut env = LocomotionEnv::new(
            Task::HalfCheetah,
            model("half_cheetah.xml"),
            segments(Task::HalfCheetah),
        )
        .unwrap();
        let mut seen = 0;
        let mut policy = |t: usize, obs: &Observation, a: &mut [f64]| {
            assert_eq!(obs.vector.len(), 17);
            seen = t + 1;
            a.fill(if obs.vector[1] > 0.0 { -0.5 } else { 0.5 });
        };
        let t = rollout(&mut env, 0, &mut policy, 20).unwrap();
        assert_eq!(seen, 20);
        assert_eq!(t.len(), 20);
    }

    #[test]
    fn same_seed_same_trajectory_different_seed_different() {
        let m = model("hopper.xml");
        let run = |seed| {
            let mut env =
                LocomotionEnv::new(Task::Hopper, m.clone(), segments(Task::Hopper)).unwrap();
            noise_rollout(&mut env, seed, NoiseSpec::Uniform, 30).unwrap()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5).qpos, run(6).qpos);
    }

    /// A state in the middle of a Hopper episode (mid-motion, not a reset state) and the next
    /// `steps` actions of that episode.
    fn mid_episode_start(steps: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let mut env =
            LocomotionEnv::new(Task::Hopper, model("hopper.xml"), segments(Task::Hopper)).unwrap();
        let spec = NoiseSpec::OrnsteinUhlenbeck {
            rho: 0.9,
            sigma: 0.4,
        };
        let t = noise_rollout(&mut env, 21, spec, 20 + steps).unwrap();
        let actions = t.actions[20 * 3..(20 + steps) * 3].to_vec();
        (t.qpos_at(20).to_vec(), t.qvel_at(20).to_vec(), actions)
    }

    #[test]
    fn paired_rollouts_start_at_the_aligned_pose_with_shared_actions() {
        let mut a =
            LocomotionEnv::new(Task::Hopper, model("hopper.xml"), segments(Task::Hopper)).unwrap();
        let mut b =
            LocomotionEnv::new(Task::Hopper, heavy_hopper(), segments(Task::Hopper)).unwrap();
        let (qpos, qvel, actions) = mid_episode_start(15);
        let (ta, tb) = paired_rollout(&mut a, &mut b, (&qpos, &qvel), 21, &actions).unwrap();
        assert_eq!(ta.qpos_at(0), qpos.as_slice());
        assert_eq!(ta.qvel_at(0), qvel.as_slice());
        // Joint angles and all velocities are shared; the root keeps its offset from qpos0.
        assert_eq!(ta.qpos_at(0)[2..], tb.qpos_at(0)[2..]);
        assert_eq!(ta.qvel_at(0), tb.qvel_at(0));
        assert_eq!(ta.edge_features(0), tb.edge_features(0));
        assert_eq!((ta.actions.clone(), ta.len()), (actions.clone(), 15));
        assert_eq!(ta.actions, tb.actions);
        assert_ne!(
            ta.qpos_at(15),
            tb.qpos_at(15),
            "a heavier torso moves differently"
        );
    }

    #[test]
    fn paired_variants_must_match_in_dimensions() {
        let mut a =
            LocomotionEnv::new(Task::Hopper, model("hopper.xml"), segments(Task::Hopper)).unwrap();
        let mut b = LocomotionEnv::new(
            Task::Walker2d,
            model("walker2d.xml"),
            segments(Task::Walker2d),
        )
        .unwrap();
        let (qpos, qvel, actions) = mid_episode_start(5);
        assert!(matches!(
            paired_rollout(&mut a, &mut b, (&qpos, &qvel), 0, &actions),
            Err(SimError::PairMismatch {
                what: "nq",
                a: 6,
                b: 9
            })
        ));
    }

    fn jobs() -> (Vec<RolloutJob>, Vec<PairedJob>) {
        let variants = [model("hopper.xml"), heavy_hopper()];
        let mut jobs = Vec::new();
        for (i, m) in variants.iter().enumerate() {
            for seed in 0..4 {
                jobs.push(RolloutJob {
                    task: Task::Hopper,
                    model: m.clone(),
                    config: if seed % 2 == 0 {
                        segments(Task::Hopper)
                    } else {
                        EnvConfig::gymnasium(Task::Hopper)
                    },
                    seed: 100 * i as u64 + seed,
                    noise: if seed < 2 {
                        NoiseSpec::Uniform
                    } else {
                        NoiseSpec::OrnsteinUhlenbeck {
                            rho: 0.7,
                            sigma: 0.6,
                        }
                    },
                    steps: 60,
                });
            }
        }
        let (qpos, qvel, actions) = mid_episode_start(40);
        let paired = (0..3)
            .map(|seed| PairedJob {
                task: Task::Hopper,
                a: variants[0].clone(),
                b: variants[1].clone(),
                config: segments(Task::Hopper),
                seed,
                qpos: qpos.clone(),
                qvel: qvel.clone(),
                actions: actions[..(10 + 10 * seed as usize) * 3].to_vec(),
            })
            .collect();
        (jobs, paired)
    }

    #[test]
    fn divergence_ends_the_trajectory_at_the_last_good_state() {
        // Absurd motor gears: the accelerations exceed MuJoCo's limit and it resets the
        // state (a bad-qacc warning) — the trajectory must stop with the flag, not record
        // the reset state as if it were physics.
        let xml = canonical_xml("hopper.xml").replace("gear=\"200.0\"", "gear=\"1e14\"");
        let model = Arc::new(Model::from_xml_str(&xml).unwrap());
        let mut env = LocomotionEnv::new(Task::Hopper, model, segments(Task::Hopper)).unwrap();
        let mut policy = ReplayPolicy::new(vec![1.0, -1.0, 1.0], 3);
        let t = rollout(&mut env, 0, &mut policy, 10).unwrap();
        assert!(t.diverged && !t.terminated && !t.truncated);
        assert!(t.warnings.diverged(), "{:?}", t.warnings);
        assert!(t.len() < 10);
        assert_eq!(t.qpos.len(), (t.len() + 1) * t.nq);
        assert!(t.qpos.iter().chain(&t.qvel).all(|v| v.is_finite()));
    }

    #[test]
    fn parallel_collection_is_independent_of_the_thread_count() {
        let (jobs, paired) = jobs();
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let single: Vec<Trajectory> =
                    collect(&jobs).into_iter().map(Result::unwrap).collect();
                let pairs: Vec<(Trajectory, Trajectory)> = collect_paired(&paired)
                    .into_iter()
                    .map(Result::unwrap)
                    .collect();
                (single, pairs)
            })
        };
        let one = run(1);
        let two = run(2);
        // Bit-identical: compare the raw bits of every float array.
        let bits = |t: &Trajectory| -> Vec<u64> {
            [
                &t.observations,
                &t.nodes,
                &t.edges,
                &t.actions,
                &t.rewards,
                &t.qpos,
                &t.qvel,
            ]
            .iter()
            .flat_map(|v| v.iter().map(|x| x.to_bits()))
            .collect()
        };
        assert_eq!(one.0.len(), 8);
        for (x, y) in one.0.iter().zip(&two.0) {
            assert_eq!(bits(x), bits(y));
            assert_eq!(x.healthy, y.healthy);
            assert_eq!(
                (x.terminated, x.truncated, x.diverged),
                (y.terminated, y.truncated, y.diverged)
            );
        }
        for ((xa, xb), (ya, yb)) in one.1.iter().zip(&two.1) {
            assert_eq!(bits(xa), bits(ya));
            assert_eq!(bits(xb), bits(yb));
        }
        // And the same as running each job alone, sequentially.
        for (job, t) in jobs.iter().zip(&one.0) {
            assert_eq!(bits(&job.run().unwrap()), bits(t));
        }
    }
}
