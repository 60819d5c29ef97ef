//! Shared by the `env_step` and `env_overhead` benches: the bare MuJoCo loop and one
//! environment episode over the same recorded actions, and the parallel-collection jobs.

use graphop_sim::{Env, EnvConfig, LocomotionEnv, Model, NoiseSpec, RolloutJob, Task};
use mujoco_sys as sys;
use std::ffi::CString;
use std::path::PathBuf;
use std::sync::Arc;

/// Environment steps per episode (gymnasium's episode length).
pub const EPISODE: usize = 1000;

pub fn canonical_path(task: Task) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/models")
        .join(format!("{}.xml", task.name()))
}

/// The bare MuJoCo loop: its own model and data straight from `mujoco-sys`, no wrapper.
pub struct RawSim {
    m: *mut sys::mjModel,
    d: *mut sys::mjData,
}

impl RawSim {
    pub fn load(task: Task) -> RawSim {
        // The version check and error handlers of graphop-sim, installed once per process.
        graphop_sim::ensure_ready().expect("MuJoCo 2.2.2");
        let path = CString::new(canonical_path(task).to_str().expect("UTF-8 path")).unwrap();
        let mut error = [0 as std::ffi::c_char; 1000];
        // SAFETY: path is NUL-terminated, the VFS is null (load from disk), the error
        // buffer's length is passed along.
        let m = unsafe {
            sys::mj_loadXML(
                path.as_ptr(),
                std::ptr::null(),
                error.as_mut_ptr(),
                error.len() as i32,
            )
        };
        assert!(!m.is_null(), "mj_loadXML failed on {path:?}");
        // SAFETY: m is a valid compiled model.
        let d = unsafe { sys::mj_makeData(m) };
        assert!(!d.is_null(), "mj_makeData failed");
        RawSim { m, d }
    }

    /// One episode: reset, then per environment step `ctrl = action` and `frame_skip` calls
    /// of `mj_step`.
    pub fn episode(&mut self, actions: &[f64], nu: usize, frame_skip: usize) {
        // SAFETY: m and d are valid and belong together; d.ctrl has nu = m.nu elements; each
        // action row has nu elements (chunks_exact).
        unsafe {
            sys::mj_resetData(self.m, self.d);
            sys::mj_forward(self.m, self.d);
            for a in actions.chunks_exact(nu) {
                std::ptr::copy_nonoverlapping(a.as_ptr(), (*self.d).ctrl, nu);
                for _ in 0..frame_skip {
                    sys::mj_step(self.m, self.d);
                }
            }
        }
    }

    /// The current (qpos, qvel).
    pub fn state(&self) -> (Vec<f64>, Vec<f64>) {
        // SAFETY: qpos has nq and qvel nv elements, allocated by mj_makeData.
        unsafe {
            let (nq, nv) = ((*self.m).nq as usize, (*self.m).nv as usize);
            (
                std::slice::from_raw_parts((*self.d).qpos, nq).to_vec(),
                std::slice::from_raw_parts((*self.d).qvel, nv).to_vec(),
            )
        }
    }
}

impl Drop for RawSim {
    fn drop(&mut self) {
        // SAFETY: both were allocated by MuJoCo in `load` and are freed only here.
        unsafe {
            sys::mj_deleteData(self.d);
            sys::mj_deleteModel(self.m);
        }
    }
}

/// One episode of the environment under the recorded actions; returns the summed reward.
pub fn env_episode(env: &mut LocomotionEnv, actions: &[f64]) -> f64 {
    env.reset(0);
    let mut total = 0.0;
    for a in actions.chunks_exact(env.action_dim()) {
        let step = env.step(a).expect("valid action");
        assert!(!step.done(), "no termination, no time limit");
        total += step.reward;
    }
    total
}

pub fn env_config(features: bool) -> EnvConfig {
    EnvConfig {
        terminate_when_unhealthy: false,
        reset_noise: false,
        max_episode_steps: None,
        features,
        contact_forces_in_observation: true,
    }
}

/// The parallel-collection workload of both benches: 16 Hopper jobs (seeds 0..16) of
/// uniform-noise rollouts without health termination, and their length in steps.
pub fn collection_jobs() -> (Vec<RolloutJob>, usize) {
    let model =
        Arc::new(Model::from_xml_file(&canonical_path(Task::Hopper)).expect("canonical model"));
    let steps = 250;
    let jobs = (0..16)
        .map(|seed| RolloutJob {
            task: Task::Hopper,
            model: model.clone(),
            config: EnvConfig {
                terminate_when_unhealthy: false,
                ..EnvConfig::gymnasium(Task::Hopper)
            },
            seed,
            noise: NoiseSpec::Uniform,
            steps,
        })
        .collect();
    (jobs, steps)
}
