//! The `Env` trait and the locomotion environment with gymnasium v5 semantics.

use crate::data::{Data, State, WarningCounts};
use crate::error::SimError;
use crate::features::FeatureLayout;
use crate::model::{JointType, Model, Transmission};
use crate::task::{Progress, RootKind, Task, TaskSpec, VelocityNoise};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// What the agent sees after a reset or a step.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The gymnasium observation vector: `qpos[k..]` (k = 1 for the planar tasks, 2 for
    /// Swimmer and Ant) then `qvel` (clipped for Hopper and Walker2d), then for Ant the
    /// external forces `cfrc_ext` of bodies 1.. clipped to the contact force range, row by
    /// row.
    pub vector: Vec<f64>,
    /// Per-body dynamic features, `n_nodes × NODE_FEATURE_DIM` row-major (empty when the
    /// environment was configured without features).
    pub nodes: Vec<f64>,
    /// Per-joint-edge dynamic features, `n_edges × EDGE_FEATURE_DIM` row-major (empty when
    /// the environment was configured without features).
    pub edges: Vec<f64>,
}

/// gymnasium's `info` terms of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    /// Root x (`qpos[0]`) after the step.
    pub x_position: f64,
    /// `(x_after - x_before) / dt`.
    pub x_velocity: f64,
    /// `(y_after - y_before) / dt` (Swimmer, Ant; `None` for the planar xz tasks).
    pub y_velocity: Option<f64>,
    /// `qpos[1] - qpos0[1]` (Hopper, Walker2d; `None` for the others).
    pub z_distance_from_origin: Option<f64>,
    /// Forward reward term.
    pub reward_forward: f64,
    /// Negative control cost.
    pub reward_ctrl: f64,
    /// Negative contact cost (Ant; `None` for the others).
    pub reward_contact: Option<f64>,
    /// Healthy reward paid (Hopper, Walker2d, Ant; `None` for HalfCheetah and Swimmer).
    pub reward_survive: Option<f64>,
}

/// The result of one environment step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Observation of the new state.
    pub observation: Observation,
    /// The reward.
    pub reward: f64,
    /// The task's termination (unhealthy, when health termination is on).
    pub terminated: bool,
    /// The time limit was reached.
    pub truncated: bool,
    /// The new state is healthy (always recorded, also with health termination off).
    pub healthy: bool,
    /// MuJoCo reported a state-resetting warning, or the new state fails MuJoCo's own test
    /// (NaN, infinite or beyond `mjMAXVAL` = 1e10): the episode ends and the new state is not
    /// physical.
    pub diverged: bool,
    /// MuJoCo warnings raised during the step's physics substeps.
    pub warnings: WarningCounts,
    /// gymnasium's info terms.
    pub info: StepInfo,
}

impl Step {
    /// Whether the episode is over (terminated, truncated or diverged).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated || self.diverged
    }
}

/// A reinforcement-learning environment over continuous actions in `[-1, 1]`.
pub trait Env {
    /// Starts a new episode; all randomness of the reset comes from `seed`.
    fn reset(&mut self, seed: u64) -> Observation;
    /// Applies a normalized action for one environment step.
    fn step(&mut self, action: &[f64]) -> Result<Step, SimError>;
    /// Number of action components.
    fn action_dim(&self) -> usize;
    /// Length of [`Observation::vector`].
    fn observation_dim(&self) -> usize;
    /// Seconds of simulated time per environment step.
    fn dt(&self) -> f64;
}

/// Switches of a [`LocomotionEnv`]; the default is gymnasium's behaviour plus features.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EnvConfig {
    /// End the episode when the state becomes unhealthy (gymnasium: true). Off for the
    /// collection of fixed-length segments; [`Step::healthy`] is recorded either way.
    pub terminate_when_unhealthy: bool,
    /// Perturb the initial state (gymnasium: true). Off: exactly `qpos0`, zero velocity.
    pub reset_noise: bool,
    /// Time limit in steps (`None`: no truncation). Default: the task's 1000.
    pub max_episode_steps: Option<usize>,
    /// Compute per-body and per-edge features on every reset and step.
    pub features: bool,
    /// End Ant's observation with the clipped external contact forces `cfrc_ext[1..]`
    /// (gymnasium's `include_cfrc_ext_in_observation`, true by default). The benchmark
    /// turns it off: its models decode root and joint coordinates only. The contact cost of
    /// the reward is the same either way. No effect on tasks without a contact cost.
    pub contact_forces_in_observation: bool,
}

impl EnvConfig {
    /// gymnasium's configuration of `task` (with features on).
    pub fn gymnasium(task: Task) -> EnvConfig {
        EnvConfig {
            terminate_when_unhealthy: true,
            reset_noise: true,
            max_episode_steps: Some(task.spec().max_episode_steps),
            features: true,
            contact_forces_in_observation: true,
        }
    }
}

/// Normalized reset noise: `qpos` draws in `[-1, 1)`, `qvel` draws in `[-1, 1)` or standard
/// normal according to the task. The environment multiplies them by the task's noise scale,
/// so two variants reset with the same `ResetNoise` start from the same normalized pose.
#[derive(Clone, Debug, PartialEq)]
pub struct ResetNoise {
    /// One draw per generalized coordinate.
    pub qpos: Vec<f64>,
    /// One draw per degree of freedom.
    pub qvel: Vec<f64>,
}

impl ResetNoise {
    /// No noise.
    pub fn zeros(nq: usize, nv: usize) -> ResetNoise {
        ResetNoise {
            qpos: vec![0.0; nq],
            qvel: vec![0.0; nv],
        }
    }

    /// Draws the noise of `task` from `ChaCha8Rng::seed_from_u64(seed)`: first nq uniform
    /// draws for qpos, then nv draws (uniform or normal) for qvel.
    pub fn sample(task: Task, nq: usize, nv: usize, seed: u64) -> ResetNoise {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let uniform = rand::distr::Uniform::new(-1.0f64, 1.0).expect("valid bounds");
        let qpos = (0..nq).map(|_| rng.sample(uniform)).collect();
        let qvel = match task.spec().velocity_noise {
            VelocityNoise::Uniform => (0..nv).map(|_| rng.sample(uniform)).collect(),
            VelocityNoise::Gaussian => (0..nv)
                .map(|_| rng.sample::<f64, _>(rand_distr::StandardNormal))
                .collect(),
        };
        ResetNoise { qpos, qvel }
    }
}

/// What gymnasium reads from MuJoCo's derived arrays right after a step, before anything
/// recomputes them, and the state does not determine: the progress body's `xpos` (MuJoCo
/// leaves the kinematics of the last integrator stage there) and `cfrc_ext` from
/// `mj_rnePostConstraint`. Empty for the tasks that read neither.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepMemory {
    /// `xpos[body][0..2]` of [`Progress::BodyFrame`]'s body after the last step or reset.
    pub body_xy: [f64; 2],
    /// Every body's `cfrc_ext` after the last step (zeros after a reset), for a task with a
    /// contact cost.
    pub cfrc_ext: Vec<[f64; 6]>,
}

/// An exact copy of an environment's state in mid-episode ([`LocomotionEnv::snapshot`]):
/// MuJoCo's full [`State`] (including the solver warm start), the [`StepMemory`] and the
/// episode's step count and end flag. Restoring it ([`LocomotionEnv::restore`]) into an environment of the same
/// compiled model and configuration continues the episode bit for bit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    /// MuJoCo's state.
    pub state: State,
    /// The derived quantities of the last step that the next step and observation read.
    pub memory: StepMemory,
    /// Steps taken in the episode (for the time limit).
    pub elapsed: usize,
    /// Whether the episode had ended.
    pub done: bool,
}

/// Hopper, Walker2d, HalfCheetah, Swimmer or Ant on any MJCF variant of the family, with
/// gymnasium v5 semantics.
///
/// [`LocomotionEnv`] runs any MJCF variant of a task family under that task's rules: frame
/// skip, observation (`qpos` without the root's horizontal position, then `qvel`, clipped for
/// Hopper and Walker2d, then Ant's clipped external forces `cfrc_ext[1..]`), reward terms,
/// healthy ranges, termination, reset noise and the 1000-step time limit (see
/// [`Task`](crate::Task)). Actions are
/// normalized to `[-1, 1]` and mapped affinely onto each actuator's ctrlrange
/// (`ctrl = c + h·a` with centre `c` and half-width `h`, exact for the canonical ±1 ranges).
///
/// Reset noise: gymnasium draws it from numpy's PCG64; we draw it from
/// `ChaCha8Rng::seed_from_u64(seed)`, so the random stream differs from gymnasium while the
/// distribution is identical (first nq draws for qpos, then nv for qvel, as gymnasium). With
/// reset noise off, the environment starts exactly at `qpos0` with zero velocity and
/// reproduces gymnasium's trajectories bit for bit.
pub struct LocomotionEnv {
    task: Task,
    spec: TaskSpec,
    config: EnvConfig,
    data: Data,
    memory: StepMemory,
    layout: FeatureLayout,
    ctrl_centre: Vec<f64>,
    ctrl_half: Vec<f64>,
    dt: f64,
    elapsed: usize,
    done: bool,
}

impl std::fmt::Debug for LocomotionEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocomotionEnv")
            .field("task", &self.task)
            .field("config", &self.config)
            .field("elapsed", &self.elapsed)
            .finish_non_exhaustive()
    }
}

impl LocomotionEnv {
    /// Compiles `mjcf` and wraps it as `task`.
    pub fn from_mjcf(task: Task, mjcf: &str, config: EnvConfig) -> Result<LocomotionEnv, SimError> {
        LocomotionEnv::new(task, Arc::new(Model::from_xml_str(mjcf)?), config)
    }

    /// Wraps a compiled model as `task`, in its reset state (call [`Env::reset`] before
    /// stepping to apply the configured reset).
    ///
    /// The model must have the task's root joints ([`RootKind`]): for the planar tasks the
    /// root body's first three joints rootx (slide), rootz (slide), rooty (hinge) at qpos 0,
    /// 1, 2 (Swimmer: slide x, slide y, hinge z), for Ant one free joint at qpos 0; all other
    /// joints hinge or slide, and control-limited actuators on joints.
    pub fn new(
        task: Task,
        model: Arc<Model>,
        config: EnvConfig,
    ) -> Result<LocomotionEnv, SimError> {
        check_structure(task, &model)?;
        let layout = FeatureLayout::new(&model)?;
        let mut spec = task.spec();
        if let Some(cost) = spec.contact_cost.as_mut() {
            cost.in_observation &= config.contact_forces_in_observation;
        }
        let (ctrl_centre, ctrl_half) = model
            .actuator_ctrlrange()
            .iter()
            .map(|&[lo, hi]| (0.5 * (lo + hi), 0.5 * (hi - lo)))
            .unzip();
        let dt = model.timestep() * spec.frame_skip as f64;
        let mut data = Data::new(model)?;
        data.forward();
        Ok(LocomotionEnv {
            task,
            spec,
            config,
            data,
            memory: StepMemory::default(),
            layout,
            ctrl_centre,
            ctrl_half,
            dt,
            elapsed: 0,
            done: false,
        })
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.task
    }
    /// The task's constants.
    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }
    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.config
    }
    /// The compiled model.
    pub fn model(&self) -> &Arc<Model> {
        self.data.model()
    }
    /// The simulation state (read-only).
    pub fn data(&self) -> &Data {
        &self.data
    }
    /// Where the node and edge features come from.
    pub fn layout(&self) -> &FeatureLayout {
        &self.layout
    }
    /// Steps taken in the current episode.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    /// Starts an episode from `qpos0 + scale·noise.qpos`, `scale·noise.qvel` (gymnasium's
    /// `reset_model` with given draws).
    pub fn reset_with_noise(&mut self, noise: &ResetNoise) -> Result<Observation, SimError> {
        let scale = self.spec.reset_noise_scale;
        let model = self.data.model().clone();
        check_len("qpos", model.nq(), noise.qpos.len())?;
        check_len("qvel", model.nv(), noise.qvel.len())?;
        let qpos: Vec<f64> = model
            .qpos0()
            .iter()
            .zip(&noise.qpos)
            .map(|(q0, n)| q0 + scale * n)
            .collect();
        let qvel: Vec<f64> = noise.qvel.iter().map(|n| scale * n).collect();
        self.reset_to_state(&qpos, &qvel)
    }

    /// Starts an episode from an explicit state (gymnasium's `mj_resetData` + `set_state`:
    /// zero controls and time, then `mj_forward`).
    pub fn reset_to_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Observation, SimError> {
        let model = self.data.model().clone();
        check_len("qpos", model.nq(), qpos.len())?;
        check_len("qvel", model.nv(), qvel.len())?;
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.remember(false);
        self.elapsed = 0;
        self.done = false;
        Ok(self.observation())
    }

    /// Records the [`StepMemory`] of the current data: the progress body's `xpos` and, after
    /// a step (`after_step`), `mj_rnePostConstraint`'s `cfrc_ext` (after a reset MuJoCo's
    /// zeros, as gymnasium's reset observation reads them).
    fn remember(&mut self, after_step: bool) {
        if let Progress::BodyFrame(body) = self.spec.progress {
            let p = self.data.xpos()[body];
            self.memory.body_xy = [p[0], p[1]];
        }
        if self.spec.contact_cost.is_some() {
            if after_step {
                self.data.rne_post_constraint();
            }
            self.memory.cfrc_ext.clear();
            self.memory.cfrc_ext.extend_from_slice(self.data.cfrc_ext());
        }
    }

    /// The horizontal position the reward's progress is measured on: `qpos[0..2]` (the
    /// second entry only for the horizontal-plane roots) or the progress body's remembered
    /// `xpos`.
    fn progress_xy(&self) -> [f64; 2] {
        match self.spec.progress {
            Progress::RootCoordinate => {
                let q = self.data.qpos();
                [q[0], q[1]]
            }
            Progress::BodyFrame(_) => self.memory.body_xy,
        }
    }

    /// Runs the frame-skip substeps and records what gymnasium reads after them; with
    /// features on, the derived arrays then describe the new state.
    fn advance(&mut self) -> WarningCounts {
        let substeps = self.spec.frame_skip;
        let reads_after_step = self.spec.contact_cost.is_some()
            || matches!(self.spec.progress, Progress::BodyFrame(_));
        if !reads_after_step {
            return if self.config.features {
                // The features read poses, velocities and contacts of the new state.
                self.data.step_refreshed(substeps)
            } else {
                self.data.step(substeps)
            };
        }
        self.data.step(substeps);
        self.remember(true);
        if self.config.features {
            self.data.refresh_kinematics();
        }
        self.data.warnings()
    }

    /// An exact copy of the current state and episode progress.
    pub fn snapshot(&self) -> Snapshot {
        let mut snapshot = Snapshot::default();
        self.snapshot_into(&mut snapshot);
        snapshot
    }

    /// [`LocomotionEnv::snapshot`] into an existing snapshot, reusing its allocations.
    pub fn snapshot_into(&self, snapshot: &mut Snapshot) {
        self.data.state_into(&mut snapshot.state);
        snapshot.memory.clone_from(&self.memory);
        snapshot.elapsed = self.elapsed;
        snapshot.done = self.done;
    }

    /// Continues from a snapshot of an environment with the same compiled model (or of this
    /// one): writes MuJoCo's full state — no `mj_resetData`, the warm start kept — and the
    /// episode progress, and returns the observation of the restored state. Stepping from
    /// here reproduces the original continuation bit for bit (qpos, qvel, reward, features).
    ///
    /// Errors: [`SimError::StateDim`] when the snapshot's arrays do not fit this model.
    pub fn restore(&mut self, snapshot: &Snapshot) -> Result<Observation, SimError> {
        self.data.restore(&snapshot.state)?;
        self.memory.clone_from(&snapshot.memory);
        self.elapsed = snapshot.elapsed;
        self.done = snapshot.done;
        Ok(self.observation())
    }

    /// [`LocomotionEnv::restore`] without the observation: writes the snapshot and skips the
    /// `mj_forward` that only the observation's features need (the next `mj_step` recomputes
    /// everything from the state anyway). Until the next step, [`LocomotionEnv::data`]'s
    /// derived arrays (poses, contacts) are stale; the next step and everything after it are
    /// bit-identical to [`LocomotionEnv::restore`]'s. For planners that restore a candidate,
    /// step it and snapshot it again.
    pub fn restore_for_step(&mut self, snapshot: &Snapshot) -> Result<(), SimError> {
        self.data.set_state(&snapshot.state)?;
        self.memory.clone_from(&snapshot.memory);
        self.elapsed = snapshot.elapsed;
        self.done = snapshot.done;
        Ok(())
    }

    /// Whether the current state is healthy under the task's rule.
    pub fn is_healthy(&self) -> bool {
        self.spec.is_healthy(self.data.qpos(), self.data.qvel())
    }

    /// The observation of the current state.
    pub fn observation(&self) -> Observation {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let mut vector = Vec::with_capacity(self.observation_dim());
        vector.extend_from_slice(&qpos[self.spec.root.excluded_qpos()..]);
        match self.spec.obs_qvel_clip {
            Some(c) => vector.extend(qvel.iter().map(|v| v.clamp(-c, c))),
            None => vector.extend_from_slice(qvel),
        }
        if let Some(cost) = self.spec.contact_cost.filter(|c| c.in_observation) {
            let (lo, hi) = cost.force_range;
            let rows = self.memory.cfrc_ext.iter().skip(1);
            vector.extend(rows.flatten().map(|f| f.clamp(lo, hi)));
        }
        let (mut nodes, mut edges) = (Vec::new(), Vec::new());
        if self.config.features {
            self.layout.write_node_features(&self.data, &mut nodes);
            self.layout.write_edge_features(&self.data, &mut edges);
        }
        Observation {
            vector,
            nodes,
            edges,
        }
    }

    /// Maps a normalized action onto the actuators' control ranges, after validation.
    fn apply_action(&mut self, action: &[f64]) -> Result<(), SimError> {
        let nu = self.ctrl_centre.len();
        if action.len() != nu {
            return Err(SimError::ActionDim {
                expected: nu,
                got: action.len(),
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(SimError::NonFiniteAction { index, value });
        }
        let ctrl = self.data.ctrl_mut();
        for (i, &a) in action.iter().enumerate() {
            ctrl[i] = self.ctrl_centre[i] + self.ctrl_half[i] * a;
        }
        Ok(())
    }
}

impl Env for LocomotionEnv {
    fn reset(&mut self, seed: u64) -> Observation {
        let model = self.data.model().clone();
        let noise = if self.config.reset_noise {
            ResetNoise::sample(self.task, model.nq(), model.nv(), seed)
        } else {
            ResetNoise::zeros(model.nq(), model.nv())
        };
        self.reset_with_noise(&noise)
            .expect("noise dimensions come from the model")
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, SimError> {
        if self.done {
            return Err(SimError::EpisodeOver);
        }
        self.apply_action(action)?;
        let xy_before = self.progress_xy();
        let warnings = self.advance();
        let xy_after = self.progress_xy();
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        // MuJoCo's own test of a bad state (`mj_checkPos`/`mj_checkVel`: NaN, infinite or
        // beyond mjMAXVAL), applied right away rather than at the next physics step.
        let state_bad = warnings.diverged()
            || !qpos
                .iter()
                .chain(qvel)
                .all(|v| v.abs() <= mujoco_sys::mjMAXVAL);
        let healthy = self.spec.is_healthy(qpos, qvel);
        let contact_cost = self.spec.contact_cost(&self.memory.cfrc_ext);
        let terms = self.spec.reward_terms(
            xy_before[0],
            xy_after[0],
            self.dt,
            action,
            healthy,
            contact_cost,
        );
        // A finite action can still overflow a reward term (the control cost of 1e300 is
        // inf): that ends the episode as a divergence too, never a silent inf or NaN.
        let diverged = state_bad
            || ![
                terms.total,
                terms.x_velocity,
                terms.forward,
                terms.ctrl_cost,
                terms.contact_cost.unwrap_or(0.0),
            ]
            .iter()
            .all(|v| v.is_finite());
        let planar_xz = self.spec.root == RootKind::PlanarXz;
        let info = StepInfo {
            x_position: qpos[0],
            x_velocity: terms.x_velocity,
            y_velocity: (!planar_xz).then(|| (xy_after[1] - xy_before[1]) / self.dt),
            z_distance_from_origin: (planar_xz && self.spec.health.is_some())
                .then(|| qpos[1] - self.data.model().qpos0()[1]),
            reward_forward: terms.forward,
            reward_ctrl: -terms.ctrl_cost,
            reward_contact: terms.contact_cost.map(|c| -c),
            reward_survive: terms.survive,
        };
        let terminated = self
            .spec
            .terminated(healthy, self.config.terminate_when_unhealthy);
        self.elapsed += 1;
        let truncated = self
            .config
            .max_episode_steps
            .is_some_and(|limit| self.elapsed >= limit);
        self.done = terminated || truncated || diverged;
        Ok(Step {
            observation: self.observation(),
            reward: terms.total,
            terminated,
            truncated,
            healthy,
            diverged,
            warnings,
            info,
        })
    }

    fn action_dim(&self) -> usize {
        self.ctrl_centre.len()
    }

    fn observation_dim(&self) -> usize {
        let m = self.data.model();
        let forces = match self.spec.contact_cost {
            Some(c) if c.in_observation => 6 * (m.nbody() - 1),
            _ => 0,
        };
        m.nq() - self.spec.root.excluded_qpos() + m.nv() + forces
    }

    fn dt(&self) -> f64 {
        self.dt
    }
}

fn check_len(field: &'static str, expected: usize, got: usize) -> Result<(), SimError> {
    if expected == got {
        Ok(())
    } else {
        Err(SimError::StateDim {
            field,
            expected,
            got,
        })
    }
}

/// Checks that `model` has the task's root joints and actuators the task's rules can be
/// applied to.
fn check_structure(task: Task, model: &Model) -> Result<(), SimError> {
    let fail = |reason: String| SimError::IncompatibleModel {
        task: task.name(),
        reason,
    };
    let spec = task.spec();
    let root_joints: &[JointType] = match spec.root {
        RootKind::PlanarXz | RootKind::PlanarXy => {
            &[JointType::Slide, JointType::Slide, JointType::Hinge]
        }
        RootKind::Free => &[JointType::Free],
    };
    let names = match spec.root {
        RootKind::PlanarXz => "rootx, rootz, rooty",
        RootKind::PlanarXy => "slide x, slide y, hinge z",
        RootKind::Free => "one free joint",
    };
    if model.njnt() < root_joints.len() || model.nq() < 3 {
        return Err(fail(format!(
            "needs the root joints {names}; the model has {} joints",
            model.njnt()
        )));
    }
    let free_coordinates = if spec.root == RootKind::Free { 1 } else { 0 };
    if model.nq() != model.nv() + free_coordinates {
        return Err(fail(format!(
            "nq = {} and nv = {}: besides the root only hinge and slide joints are supported",
            model.nq(),
            model.nv()
        )));
    }
    let root_body = model.jnt_bodyid()[0];
    let mut qpos = 0;
    for (j, &kind) in root_joints.iter().enumerate() {
        if model.jnt_type(j) != kind
            || model.jnt_qposadr()[j] as usize != qpos
            || model.jnt_bodyid()[j] != root_body
        {
            return Err(fail(format!(
                "joint {j} ({}) must be a {kind:?} joint of the root body at qpos {qpos}",
                model.joint_name(j).unwrap_or("unnamed")
            )));
        }
        qpos += if kind == JointType::Free { 7 } else { 1 };
    }
    if let Some(j) = (root_joints.len()..model.njnt())
        .find(|&j| !matches!(model.jnt_type(j), JointType::Hinge | JointType::Slide))
    {
        return Err(fail(format!(
            "joint {j} ({}) is a {:?} joint; only the root may be free",
            model.joint_name(j).unwrap_or("unnamed"),
            model.jnt_type(j)
        )));
    }
    if model.body_parentid()[root_body as usize] != 0 {
        return Err(fail(
            "the root joints are not on a child of the world".to_owned(),
        ));
    }
    if let Progress::BodyFrame(body) = spec.progress
        && body >= model.nbody()
    {
        return Err(fail(format!(
            "the progress body {body} does not exist ({} bodies)",
            model.nbody()
        )));
    }
    check_actuators(model).map_err(fail)?;
    check_dof_physics(model)
}

/// Every actuator drives a joint within a finite, enforced control range; at least one.
fn check_actuators(model: &Model) -> Result<(), String> {
    if model.nu() == 0 {
        return Err("the model has no actuators".to_owned());
    }
    for a in 0..model.nu() {
        let [lo, hi] = model.actuator_ctrlrange()[a];
        if model.actuator_ctrllimited()[a] == 0 || lo >= hi || !lo.is_finite() || !hi.is_finite() {
            return Err(format!(
                "actuator {a} needs a finite ctrlrange with ctrllimited (has {lo}..{hi})"
            ));
        }
        if !matches!(model.actuator_transmission(a), Transmission::Joint(_)) {
            return Err(format!("actuator {a} does not drive a joint"));
        }
    }
    Ok(())
}

/// Refuses negative damping or armature of any degree of freedom (see
/// [`SimError::Unphysical`]), naming the joint the degree of freedom belongs to.
fn check_dof_physics(model: &Model) -> Result<(), SimError> {
    let fields = [
        ("dof_damping", model.dof_damping()),
        ("dof_armature", model.dof_armature()),
    ];
    for (field, values) in fields {
        if let Some((index, &value)) = values
            .iter()
            .enumerate()
            .find(|(_, v)| v.is_nan() || **v < 0.0)
        {
            // The joint whose first DOF is the last one at or before `index`.
            let joint = (0..model.njnt())
                .rev()
                .find(|&j| model.jnt_dofadr()[j] as usize <= index)
                .unwrap_or(0);
            return Err(SimError::Unphysical {
                field,
                index,
                joint: model.joint_name(joint).unwrap_or("unnamed").to_string(),
                value,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::{PENDULUM, canonical_xml, gymnasium_half_cheetah_xml};

    /// The splitmix64 stream of the design facts: seeded with 0, one draw per actuator per
    /// step, `a = 2u - 1` with `u = (z >> 11) · 2⁻⁵³`.
    struct SplitMix64(u64);

    impl SplitMix64 {
        fn next_action(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            let u = (z >> 11) as f64 * (1.0 / (1u64 << 53) as f64);
            2.0 * u - 1.0
        }
    }

    fn no_noise(task: Task) -> EnvConfig {
        EnvConfig {
            reset_noise: false,
            ..EnvConfig::gymnasium(task)
        }
    }

    /// Rewards of 10 steps and the final qpos, from qpos0 under the splitmix64 actions.
    fn replay(task: Task, xml: &str) -> (Vec<f64>, Vec<f64>) {
        let mut env = LocomotionEnv::from_mjcf(task, xml, no_noise(task)).unwrap();
        env.reset(0);
        let mut actions = SplitMix64(0);
        let mut rewards = Vec::new();
        for _ in 0..10 {
            let a: Vec<f64> = (0..env.action_dim())
                .map(|_| actions.next_action())
                .collect();
            let step = env.step(&a).unwrap();
            assert!(!step.diverged && !step.warnings.any());
            rewards.push(step.reward);
        }
        (rewards, env.data().qpos().to_vec())
    }

    fn sequential_sum(v: &[f64]) -> f64 {
        v.iter().fold(0.0, |acc, r| acc + r)
    }

    #[test]
    fn splitmix_stream_matches_the_facts() {
        let mut s = SplitMix64(0);
        assert_eq!(s.next_action(), 0.7666216164272852);
        assert_eq!(s.next_action(), -0.13694400590298006);
        assert_eq!(s.next_action(), -0.9471324568148045);
    }

    /// gymnasium's printed qpos has 15 significant digits.
    fn assert_qpos(task: Task, got: &[f64], want: [f64; 3]) {
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() <= 1e-14 * want[k].abs().max(1e-3),
                "{task} qpos[{k}] = {} vs {}",
                got[k],
                want[k]
            );
        }
    }

    #[test]
    fn hopper_reproduces_gymnasium_known_values() {
        let (r, q) = replay(Task::Hopper, &canonical_xml("hopper.xml"));
        assert_eq!(r[0], 0.984767787287989);
        assert_eq!(sequential_sum(&r), 9.840383055335122);
        assert_qpos(
            Task::Hopper,
            &q,
            [-0.00119977752268207, 1.22106433065724, 0.000443940896987434],
        );
    }

    #[test]
    fn walker2d_reproduces_gymnasium_known_values() {
        let (r, q) = replay(Task::Walker2d, &canonical_xml("walker2d.xml"));
        assert_eq!(r[0], 0.9213171423020444);
        assert_eq!(sequential_sum(&r), 5.001283312408694);
        assert_qpos(
            Task::Walker2d,
            &q,
            [-0.0398078879875904, 1.22167102948658, -0.265089122995774],
        );
    }

    #[test]
    fn half_cheetah_reproduces_gymnasium_known_values() {
        // gymnasium's own form of the model (settotalmass) reproduces it bit for bit.
        let (r, q) = replay(Task::HalfCheetah, &gymnasium_half_cheetah_xml());
        assert_eq!(r[0], 0.4093655999060681);
        assert_eq!(sequential_sum(&r), -1.3443113884436106);
        let want = [0.0464378762903473, -0.103885571530433, 0.22361301707799];
        assert_qpos(Task::HalfCheetah, &q, want);
        // The canonical file (explicit masses, last-bit inertia differences) agrees closely.
        let (r, q) = replay(Task::HalfCheetah, &canonical_xml("half_cheetah.xml"));
        assert_eq!(r[0], 0.4093655999060681);
        assert!((sequential_sum(&r) - -1.3443113884436106).abs() < 1e-12);
        for k in 0..3 {
            assert!((q[k] - want[k]).abs() < 1e-12);
        }
    }

    /// A 1000-step rollout of gymnasium's known values (tools/gym_reference/record.py).
    struct Rollout {
        reward0: f64,
        reward_last: f64,
        sum: f64,
        healthy: usize,
        truncated: bool,
        qpos: Vec<f64>,
        qvel: Vec<f64>,
        observation: Vec<f64>,
    }

    /// 1000 steps of the splitmix64 actions from `(qpos, qvel)` (`None`: qpos0, at rest),
    /// health termination off.
    fn rollout_1000(task: Task, xml: &str, start: Option<(&[f64], &[f64])>) -> Rollout {
        let cfg = EnvConfig {
            terminate_when_unhealthy: false,
            ..no_noise(task)
        };
        let mut env = LocomotionEnv::from_mjcf(task, xml, cfg).unwrap();
        match start {
            Some((q, v)) => env.reset_to_state(q, v).unwrap(),
            None => env.reset(0),
        };
        let mut actions = SplitMix64(0);
        let (mut rewards, mut healthy, mut last) = (Vec::new(), 0, None);
        for _ in 0..1000 {
            let a: Vec<f64> = (0..env.action_dim())
                .map(|_| actions.next_action())
                .collect();
            let step = env.step(&a).unwrap();
            assert!(!step.diverged && !step.terminated);
            rewards.push(step.reward);
            healthy += usize::from(step.healthy);
            last = Some(step);
        }
        let last = last.unwrap();
        Rollout {
            reward0: rewards[0],
            reward_last: rewards[999],
            sum: sequential_sum(&rewards),
            healthy,
            truncated: last.truncated,
            qpos: env.data().qpos().to_vec(),
            qvel: env.data().qvel().to_vec(),
            observation: last.observation.vector,
        }
    }

    /// The canonical file, and gymnasium's own asset too when `GRAPHOP_GYMNASIUM_ASSETS`
    /// names its folder (as in tests/gymnasium_assets.rs).
    fn canonical_and_gymnasium(file: &str) -> Vec<String> {
        let mut files = vec![canonical_xml(file)];
        if let Some(dir) = std::env::var_os("GRAPHOP_GYMNASIUM_ASSETS") {
            let path = std::path::Path::new(&dir).join(file);
            files.push(std::fs::read_to_string(path).unwrap());
        }
        files
    }

    #[test]
    fn swimmer_reproduces_gymnasium_over_1000_steps() {
        // gymnasium 1.4.0's Swimmer-v5 on MuJoCo 2.2.2 (tools/gym_reference), at qpos0.
        for xml in canonical_and_gymnasium("swimmer.xml") {
            let r = rollout_1000(Task::Swimmer, &xml, None);
            assert_eq!(r.reward0, 0.0014013524514366908);
            assert_eq!(r.reward_last, 0.18267822597423541);
            assert_eq!(r.sum, -7.158774247336349);
            assert!(r.truncated && r.healthy == 1000);
            let qpos = [
                -0.2837471262925703,
                0.4714486402372981,
                -0.8069599151255613,
                0.7133551299926985,
                -0.1818090614967319,
            ];
            let qvel = [
                0.1426631591423369,
                0.17234405815142015,
                -0.27935451987184345,
                0.30471813789687235,
                0.1958787323500421,
            ];
            assert_eq!(
                (r.qpos.as_slice(), r.qvel.as_slice()),
                (&qpos[..], &qvel[..])
            );
            assert_eq!(r.observation.len(), 8);
            assert_eq!(sequential_sum(&r.observation), 0.26083572103923325);
            // From gymnasium's own noisy reset (seed 0).
            let q = [
                0.027392337464290872,
                -0.04604265724722594,
                -0.09180529521276107,
                -0.09669447289429418,
                0.06265404784005449,
            ];
            let v = [
                0.08255111545554436,
                0.021327155153435973,
                0.045899312196799685,
                0.008724998293084568,
                0.08701448475755366,
            ];
            let r = rollout_1000(Task::Swimmer, &xml, Some((&q, &v)));
            assert_eq!(r.reward0, 0.14973499881077398);
            assert_eq!(r.reward_last, 0.2078609536736181);
            assert_eq!(r.sum, -2.8054375457123966);
            assert_eq!(sequential_sum(&r.observation), 0.11690721734935039);
            assert_eq!(r.qpos[0], -0.08222132076331981);
            assert_eq!(r.qvel[4], 0.19801651060778735);
        }
    }

    #[test]
    fn ant_reproduces_gymnasium_over_1000_steps() {
        // gymnasium 1.4.0's Ant-v5 (terminate_when_unhealthy=False) on MuJoCo 2.2.2, at
        // qpos0: the contact cost and the 78 clipped cfrc_ext entries of the observation
        // are read after mj_rnePostConstraint, the progress from the torso's xpos.
        for xml in canonical_and_gymnasium("ant.xml") {
            let r = rollout_1000(Task::Ant, &xml, None);
            assert_eq!(r.reward0, -1.1239550927841517);
            assert_eq!(r.reward_last, 0.45029354528494503);
            assert_eq!(r.sum, -332.53713284920394);
            assert_eq!((r.healthy, r.truncated), (993, true));
            let qpos = [
                0.6342879220700084,
                1.6717676399809316,
                0.28912186820508945,
                0.17775226189739768,
                0.0789285127692994,
                0.9806607594704797,
                0.0218837404747849,
                -0.5147035259511414,
                0.5144806187444222,
                0.00744157709149109,
                -1.2057749122135868,
                -0.22587345025871178,
                -0.5495904500617967,
                -0.24841796430034407,
                1.2223970356238858,
            ];
            assert_eq!(r.qpos, qpos);
            assert_eq!(r.qvel[0], 0.1774547106764245);
            assert_eq!(r.qvel[13], -0.017976455717010797);
            assert_eq!(r.observation.len(), 105);
            assert_eq!(sequential_sum(&r.observation), -11.73088347340973);
            // From gymnasium's own noisy reset (seed 0): an unnormalized quaternion.
            let q = [
                0.027392337464290872,
                -0.04604265724722594,
                0.658194704787239,
                0.9932097434413132,
                0.06888988156661442,
                0.09076726505272541,
                0.023449804814266836,
                0.045899312196799685,
                0.008724998293084568,
                0.08701448475755366,
                0.06317071082430645,
                -0.09945229996597038,
                0.07148085531751389,
                -0.09328288493890713,
                0.045931089285988824,
            ];
            let v = [
                -0.07322673547034517,
                -0.054425898285730995,
                -0.031630015636915455,
                0.04116305363741329,
                0.10425133694426776,
                -0.012853466294403426,
                0.1366463470549686,
                -0.06651946734866136,
                0.035151007009301974,
                0.09034701816518087,
                0.009401229776087457,
                -0.07434992493538084,
                -0.09217253762584195,
                -0.045772582566733916,
            ];
            let r = rollout_1000(Task::Ant, &xml, Some((&q, &v)));
            assert_eq!(r.reward0, -1.0529518970434641);
            assert_eq!(r.reward_last, 0.41414711010140526);
            assert_eq!(r.sum, -399.74747437602224);
            assert_eq!(r.healthy, 981);
            assert_eq!(sequential_sum(&r.observation), -11.571393153889952);
            assert_eq!(r.qpos[0], -2.104909335087294);
            assert_eq!(r.qvel[13], -0.017820798394430924);
        }
    }

    #[test]
    fn features_do_not_change_the_trajectory() {
        let xml = canonical_xml("hopper.xml");
        let mut with =
            LocomotionEnv::from_mjcf(Task::Hopper, &xml, no_noise(Task::Hopper)).unwrap();
        let cfg = EnvConfig {
            features: false,
            ..no_noise(Task::Hopper)
        };
        let mut without = LocomotionEnv::from_mjcf(Task::Hopper, &xml, cfg).unwrap();
        with.reset(0);
        without.reset(0);
        let mut s = SplitMix64(7);
        for _ in 0..40 {
            let a: Vec<f64> = (0..3).map(|_| s.next_action()).collect();
            let x = with.step(&a).unwrap();
            let y = without.step(&a).unwrap();
            assert_eq!(x.observation.vector, y.observation.vector);
            assert_eq!(x.reward, y.reward);
            assert!(y.observation.nodes.is_empty() && y.observation.edges.is_empty());
            assert_eq!(x.observation.nodes.len(), 4 * crate::NODE_FEATURE_DIM);
            if x.done() {
                break;
            }
        }
    }

    #[test]
    fn features_do_not_change_long_trajectories_of_any_task() {
        for task in Task::ALL {
            let xml = canonical_xml(&format!("{}.xml", task.name()));
            let cfg = |features| EnvConfig {
                terminate_when_unhealthy: false,
                features,
                ..EnvConfig::gymnasium(task)
            };
            let mut with = LocomotionEnv::from_mjcf(task, &xml, cfg(true)).unwrap();
            let mut without = LocomotionEnv::from_mjcf(task, &xml, cfg(false)).unwrap();
            with.reset(1);
            without.reset(1);
            let mut s = SplitMix64(3);
            for t in 0..1000 {
                let a: Vec<f64> = (0..with.action_dim()).map(|_| s.next_action()).collect();
                let x = with.step(&a).unwrap();
                let y = without.step(&a).unwrap();
                assert_eq!(
                    x.observation.vector, y.observation.vector,
                    "{task} step {t}"
                );
            }
        }
    }

    #[test]
    fn features_describe_the_state_after_the_step() {
        let xml = canonical_xml("walker2d.xml");
        let mut env =
            LocomotionEnv::from_mjcf(Task::Walker2d, &xml, EnvConfig::gymnasium(Task::Walker2d))
                .unwrap();
        env.reset(3);
        let step = env.step(&[0.5, -0.5, 0.2, 0.1, -0.3, 0.9]).unwrap();
        // Recompute everything from scratch at the new state and compare.
        let mut fresh = env.data().try_clone().unwrap();
        fresh.forward();
        let mut nodes = Vec::new();
        env.layout().write_node_features(&fresh, &mut nodes);
        assert_eq!(step.observation.nodes, nodes);
        let mut edges = Vec::new();
        env.layout().write_edge_features(&fresh, &mut edges);
        assert_eq!(step.observation.edges, edges);
        // Edge features: q and qdot of the joint, then the applied control.
        assert_eq!(edges[0], env.data().qpos()[3]);
        assert_eq!(edges[1], env.data().qvel()[3]);
        assert_eq!(edges[2], 0.5);
    }

    #[test]
    fn observation_layout_and_clipping() {
        let xml = canonical_xml("hopper.xml");
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, no_noise(Task::Hopper)).unwrap();
        let qpos = [0.5, 1.2, 0.1, -0.2, -0.3, 0.4];
        let qvel = [20.0, -30.0, 1.0, 2.0, 3.0, 4.0];
        let obs = env.reset_to_state(&qpos, &qvel).unwrap();
        assert_eq!(env.observation_dim(), 11);
        assert_eq!(&obs.vector[..5], &qpos[1..]);
        assert_eq!(&obs.vector[5..], &[10.0, -10.0, 1.0, 2.0, 3.0, 4.0]);
        let xml = canonical_xml("half_cheetah.xml");
        let mut env =
            LocomotionEnv::from_mjcf(Task::HalfCheetah, &xml, no_noise(Task::HalfCheetah)).unwrap();
        let mut v = vec![0.0; 9];
        v[0] = 25.0;
        let obs = env.reset_to_state(&[0.0; 9], &v).unwrap();
        assert_eq!(obs.vector[8], 25.0, "HalfCheetah does not clip qvel");
    }

    /// Without its contact forces Ant's observation is gymnasium's first 27 entries
    /// (`qpos[2..]`, `qvel`), and the reward (its contact cost included) is unchanged.
    #[test]
    fn ant_observation_without_contact_forces_keeps_the_reward() {
        let xml = canonical_xml("ant.xml");
        let mut full = LocomotionEnv::from_mjcf(Task::Ant, &xml, no_noise(Task::Ant)).unwrap();
        let config = EnvConfig {
            contact_forces_in_observation: false,
            ..no_noise(Task::Ant)
        };
        let mut short = LocomotionEnv::from_mjcf(Task::Ant, &xml, config).unwrap();
        assert_eq!((full.observation_dim(), short.observation_dim()), (105, 27));
        full.reset(0);
        short.reset(0);
        let action = [0.3, -0.5, 0.8, -0.1, 0.2, -0.9, 0.4, 0.6];
        for _ in 0..20 {
            let (a, b) = (full.step(&action).unwrap(), short.step(&action).unwrap());
            assert_eq!(a.reward, b.reward);
            assert_eq!(a.info, b.info);
            assert_eq!(&a.observation.vector[..27], &b.observation.vector[..]);
        }
        assert!(short.spec().contact_cost.is_some_and(|c| !c.in_observation));
    }

    #[test]
    fn unhealthy_state_terminates_unless_switched_off() {
        let xml = canonical_xml("hopper.xml");
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, no_noise(Task::Hopper)).unwrap();
        // Torso pitched beyond 0.2 rad: unhealthy after the step.
        let mut q = env.model().qpos0().to_vec();
        q[2] = 0.5;
        env.reset_to_state(&q, &[0.0; 6]).unwrap();
        let s = env.step(&[0.0; 3]).unwrap();
        assert!(!s.healthy && s.terminated && s.done());
        assert_eq!(s.info.reward_survive, Some(0.0));
        assert!(matches!(env.step(&[0.0; 3]), Err(SimError::EpisodeOver)));

        let cfg = EnvConfig {
            terminate_when_unhealthy: false,
            ..no_noise(Task::Hopper)
        };
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, cfg).unwrap();
        env.reset_to_state(&q, &[0.0; 6]).unwrap();
        for _ in 0..5 {
            let s = env.step(&[0.0; 3]).unwrap();
            assert!(!s.healthy && !s.terminated && !s.done());
        }
    }

    #[test]
    fn time_limit_truncates() {
        let xml = canonical_xml("half_cheetah.xml");
        let cfg = EnvConfig {
            max_episode_steps: Some(3),
            ..no_noise(Task::HalfCheetah)
        };
        let mut env = LocomotionEnv::from_mjcf(Task::HalfCheetah, &xml, cfg).unwrap();
        env.reset(0);
        let flags: Vec<bool> = (0..3)
            .map(|_| env.step(&[0.0; 6]).unwrap().truncated)
            .collect();
        assert_eq!(flags, [false, false, true]);
        env.reset(0);
        assert!(env.step(&[0.0; 6]).is_ok());
    }

    #[test]
    fn reward_and_info_are_consistent_with_the_state() {
        let xml = canonical_xml("hopper.xml");
        let mut env =
            LocomotionEnv::from_mjcf(Task::Hopper, &xml, EnvConfig::gymnasium(Task::Hopper))
                .unwrap();
        env.reset(11);
        let x0 = env.data().qpos()[0];
        let a = [0.3, -0.7, 0.9];
        let s = env.step(&a).unwrap();
        let x1 = env.data().qpos()[0];
        assert_eq!(s.info.x_position, x1);
        assert_eq!(s.info.x_velocity, (x1 - x0) / 0.008);
        assert_eq!(s.info.reward_ctrl, -(1e-3 * (0.09 + 0.49 + 0.81)));
        assert_eq!(
            s.info.z_distance_from_origin,
            Some(env.data().qpos()[1] - 1.25)
        );
        assert_eq!(s.reward, (s.info.reward_forward + 1.0) + s.info.reward_ctrl);
        assert!((env.dt() - 0.008).abs() < 1e-18);
    }

    #[test]
    fn reset_noise_has_the_task_distribution_and_is_seeded() {
        let xml = canonical_xml("hopper.xml");
        let mut env =
            LocomotionEnv::from_mjcf(Task::Hopper, &xml, EnvConfig::gymnasium(Task::Hopper))
                .unwrap();
        let a = env.reset(5);
        let b = env.reset(5);
        let c = env.reset(6);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let q0 = env.model().qpos0().to_vec();
        env.reset(5);
        for (q, q0) in env.data().qpos().iter().zip(&q0) {
            assert!((q - q0).abs() <= 5e-3);
        }
        assert!(env.data().qvel().iter().all(|v| v.abs() <= 5e-3));
        let n = ResetNoise::sample(Task::HalfCheetah, 9, 9, 1);
        assert!(n.qpos.iter().all(|u| (-1.0..1.0).contains(u)));
        // Normal draws: over many seeds, mean near 0 and variance near 1.
        let draws: Vec<f64> = (0..400)
            .flat_map(|s| ResetNoise::sample(Task::HalfCheetah, 9, 9, s).qvel)
            .collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let var = draws.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / draws.len() as f64;
        assert!(
            mean.abs() < 0.06 && (var - 1.0).abs() < 0.1,
            "mean {mean} var {var}"
        );
    }

    #[test]
    fn bad_actions_are_typed_errors() {
        let xml = canonical_xml("hopper.xml");
        let mut env =
            LocomotionEnv::from_mjcf(Task::Hopper, &xml, EnvConfig::gymnasium(Task::Hopper))
                .unwrap();
        env.reset(0);
        assert!(matches!(
            env.step(&[0.0; 2]),
            Err(SimError::ActionDim {
                expected: 3,
                got: 2
            })
        ));
        assert!(matches!(
            env.step(&[0.0, f64::NAN, 0.0]),
            Err(SimError::NonFiniteAction { index: 1, .. })
        ));
        assert!(env.step(&[0.0; 3]).is_ok());
    }

    #[test]
    fn actions_map_onto_the_ctrlrange() {
        let xml = PENDULUM
            .replace("<joint name=\"slider\" type=\"slide\" axis=\"1 0 0\"/>", "<joint name=\"rootx\" type=\"slide\" axis=\"1 0 0\"/><joint name=\"rootz\" type=\"slide\" axis=\"0 0 1\"/><joint name=\"rooty\" type=\"hinge\" axis=\"0 1 0\"/>")
            .replace("ctrlrange=\"-2 2\"", "ctrlrange=\"0 4\"");
        let mut env =
            LocomotionEnv::from_mjcf(Task::HalfCheetah, &xml, no_noise(Task::HalfCheetah)).unwrap();
        env.reset(0);
        env.step(&[-1.0]).unwrap();
        assert_eq!(env.data().ctrl(), &[0.0]);
        env.step(&[0.5]).unwrap();
        assert_eq!(env.data().ctrl(), &[3.0]);
    }

    #[test]
    fn models_without_the_planar_root_are_rejected() {
        let err =
            LocomotionEnv::from_mjcf(Task::Hopper, PENDULUM, EnvConfig::gymnasium(Task::Hopper))
                .unwrap_err();
        assert!(
            matches!(err, SimError::IncompatibleModel { task: "hopper", .. }),
            "{err}"
        );
    }

    /// qpos, qvel, reward and observation (features included) of `steps` steps.
    type Record = Vec<(Vec<f64>, Vec<f64>, f64, Observation)>;

    fn record(env: &mut LocomotionEnv, actions: &mut SplitMix64, steps: usize) -> Record {
        (0..steps)
            .map(|_| {
                let a: Vec<f64> = (0..env.action_dim())
                    .map(|_| actions.next_action())
                    .collect();
                let s = env.step(&a).unwrap();
                assert!(!s.diverged);
                let d = env.data();
                (
                    d.qpos().to_vec(),
                    d.qvel().to_vec(),
                    s.reward,
                    s.observation,
                )
            })
            .collect()
    }

    #[test]
    fn snapshot_restore_continues_bit_for_bit() {
        for task in Task::ALL {
            let xml = canonical_xml(&format!("{}.xml", task.name()));
            let cfg = EnvConfig {
                terminate_when_unhealthy: false,
                ..EnvConfig::gymnasium(task)
            };
            let mut env = LocomotionEnv::from_mjcf(task, &xml, cfg).unwrap();
            env.reset(4);
            let mut actions = SplitMix64(9);
            record(&mut env, &mut actions, 60);
            let snap = env.snapshot();
            assert_eq!(snap.elapsed, 60);
            let continuation = actions.0;
            let want = record(&mut env, &mut actions, 50);
            // Back into the same environment, after it has moved on.
            let obs = env.restore(&snap).unwrap();
            assert_eq!(obs.vector.len(), env.observation_dim());
            assert_eq!(env.elapsed_steps(), 60);
            assert_eq!(
                record(&mut env, &mut SplitMix64(continuation), 50),
                want,
                "{task}"
            );
            // Into a second environment of the same model.
            let mut other = LocomotionEnv::new(task, env.model().clone(), cfg).unwrap();
            other.reset(77);
            other.restore(&snap).unwrap();
            assert_eq!(
                record(&mut other, &mut SplitMix64(continuation), 50),
                want,
                "{task}"
            );
            // Without the forward pass, one step at a time through snapshots (the planner's
            // pattern), with the environment clobbered in between.
            let mut s = snap.clone();
            let mut actions = SplitMix64(continuation);
            for (t, expected) in want.iter().enumerate() {
                other.restore_for_step(&s).unwrap();
                assert_eq!(
                    &record(&mut other, &mut actions, 1)[0],
                    expected,
                    "{task} {t}"
                );
                other.snapshot_into(&mut s);
                other.reset(t as u64);
            }
            // Control: restoring only qpos and qvel (gymnasium's set_state) loses the solver
            // warm start, which changes this Walker2d continuation (for these Hopper and
            // HalfCheetah states the solver happens to land on the same bits).
            if task == Task::Walker2d {
                let (q, v) = (snap.state.qpos.clone(), snap.state.qvel.clone());
                other.reset_to_state(&q, &v).unwrap();
                let got = record(&mut other, &mut SplitMix64(continuation), 50);
                assert_ne!(got, want, "the warm start is part of the state");
            }
        }
    }

    #[test]
    fn snapshot_keeps_the_episode_end_and_time_limit() {
        let xml = canonical_xml("hopper.xml");
        let cfg = EnvConfig {
            max_episode_steps: Some(5),
            ..no_noise(Task::Hopper)
        };
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, cfg).unwrap();
        env.reset(0);
        for _ in 0..4 {
            env.step(&[0.1; 3]).unwrap();
        }
        let before_limit = env.snapshot();
        assert!(env.step(&[0.1; 3]).unwrap().truncated);
        let over = env.snapshot();
        assert!(over.done);
        env.restore(&before_limit).unwrap();
        assert!(env.step(&[0.1; 3]).unwrap().truncated);
        env.reset(0);
        env.restore(&over).unwrap();
        assert!(matches!(env.step(&[0.1; 3]), Err(SimError::EpisodeOver)));
        let walker = LocomotionEnv::from_mjcf(
            Task::Walker2d,
            &canonical_xml("walker2d.xml"),
            no_noise(Task::Walker2d),
        )
        .unwrap();
        assert!(matches!(
            env.restore(&walker.snapshot()),
            Err(SimError::StateDim { field: "qpos", .. })
        ));
    }

    #[test]
    fn nan_state_ends_the_episode_with_a_flag() {
        for (field, index) in [("qpos", 3), ("qvel", 1)] {
            let xml = canonical_xml("walker2d.xml");
            let mut env =
                LocomotionEnv::from_mjcf(Task::Walker2d, &xml, no_noise(Task::Walker2d)).unwrap();
            let mut q = env.model().qpos0().to_vec();
            let mut v = vec![0.0; 9];
            match field {
                "qpos" => q[index] = f64::NAN,
                _ => v[index] = f64::NAN,
            }
            env.reset_to_state(&q, &v).unwrap();
            let s = env.step(&[0.0; 6]).unwrap();
            assert!(s.diverged && s.done(), "{field}: {:?}", s.warnings);
            assert!(s.warnings.diverged());
            assert!(
                s.reward.is_finite(),
                "MuJoCo reset the state; no NaN leaks out"
            );
            assert!(matches!(env.step(&[0.0; 6]), Err(SimError::EpisodeOver)));
        }
    }

    #[test]
    fn regression_overflowing_reward_ends_the_episode_with_the_flag() {
        // An action of 1e300 gave "reward": null with exit code 0 in `xtask rollout`.
        let xml = canonical_xml("hopper.xml");
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, no_noise(Task::Hopper)).unwrap();
        env.reset(0);
        let s = env.step(&[1e300, 0.0, 0.0]).unwrap();
        assert!(!s.reward.is_finite());
        assert!(s.diverged && s.done(), "{:?}", s.warnings);
        assert!(matches!(env.step(&[0.0; 3]), Err(SimError::EpisodeOver)));
    }

    #[test]
    fn regression_negative_damping_and_armature_are_refused_at_load() {
        // damping -1000 on the limb joints exploded from step 0 without the flag.
        let xml = canonical_xml("hopper.xml");
        assert!(xml.contains("armature=\"1\" damping=\"1\""));
        let bad = xml.replace(
            "armature=\"1\" damping=\"1\"",
            "armature=\"1\" damping=\"-1000\"",
        );
        match LocomotionEnv::from_mjcf(Task::Hopper, &bad, no_noise(Task::Hopper)) {
            Err(SimError::Unphysical {
                field,
                index,
                joint,
                value,
            }) => {
                assert_eq!(
                    (field, index, joint.as_str(), value),
                    ("dof_damping", 3, "thigh_joint", -1000.0)
                );
            }
            Err(other) => panic!("unexpected {other}"),
            Ok(_) => panic!("accepted"),
        }
        let bad = xml.replace(
            "armature=\"1\" damping=\"1\"",
            "armature=\"-1\" damping=\"1\"",
        );
        assert!(matches!(
            LocomotionEnv::from_mjcf(Task::Hopper, &bad, no_noise(Task::Hopper)),
            Err(SimError::Unphysical {
                field: "dof_armature",
                ..
            })
        ));
    }

    #[test]
    fn divergence_ends_the_episode_with_a_flag() {
        let xml = canonical_xml("hopper.xml");
        let mut env = LocomotionEnv::from_mjcf(Task::Hopper, &xml, no_noise(Task::Hopper)).unwrap();
        let mut qvel = vec![0.0; 6];
        qvel[3] = 1e12; // a velocity MuJoCo flags as bad: it resets the state
        let q0 = env.model().qpos0().to_vec();
        env.reset_to_state(&q0, &qvel).unwrap();
        let s = env.step(&[0.0; 3]).unwrap();
        assert!(s.diverged && s.done(), "{:?}", s.warnings);
        assert!(s.warnings.diverged());
        assert!(matches!(env.step(&[0.0; 3]), Err(SimError::EpisodeOver)));
    }
}
