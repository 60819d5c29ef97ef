//! The simulation state of one model (`mjData`): stepping, warnings and state accessors.

use crate::model::Model;
use mujoco_sys as sys;
use std::ffi::c_int;
use std::ptr::NonNull;
use std::sync::Arc;

/// Number of MuJoCo warning kinds (`mjNWARNING`).
pub const N_WARNINGS: usize = sys::mjNWARNING as usize;

/// MuJoCo's warning kinds (`mjtWarning`), in MuJoCo's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SimWarning {
    /// Inertia matrix too close to singular.
    Inertia,
    /// Too many contacts (`nconmax` reached).
    ContactFull,
    /// Too many constraints (`njmax` reached).
    ConstraintFull,
    /// Too many visual geoms.
    VGeomFull,
    /// NaN, Inf or huge value in qpos: MuJoCo reset the state.
    BadQpos,
    /// NaN, Inf or huge value in qvel: MuJoCo reset the state.
    BadQvel,
    /// NaN, Inf or huge value in qacc (the simulation is unstable): MuJoCo reset the state.
    BadQacc,
    /// NaN, Inf or huge value in ctrl: MuJoCo zeroed the controls.
    BadCtrl,
}

impl SimWarning {
    /// All kinds, in MuJoCo's index order.
    pub const ALL: [SimWarning; N_WARNINGS] = [
        SimWarning::Inertia,
        SimWarning::ContactFull,
        SimWarning::ConstraintFull,
        SimWarning::VGeomFull,
        SimWarning::BadQpos,
        SimWarning::BadQvel,
        SimWarning::BadQacc,
        SimWarning::BadCtrl,
    ];

    /// Whether MuJoCo answers this warning by silently resetting the state (the simulation
    /// diverged and the trajectory is no longer physical).
    pub fn resets_state(self) -> bool {
        matches!(
            self,
            SimWarning::BadQpos | SimWarning::BadQvel | SimWarning::BadQacc
        )
    }
}

/// How often each MuJoCo warning fired during an interval (e.g. one environment step).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct WarningCounts(pub [u32; N_WARNINGS]);

impl WarningCounts {
    /// Count of one kind.
    pub fn count(&self, kind: SimWarning) -> u32 {
        self.0[kind as usize]
    }
    /// Whether any warning fired.
    pub fn any(&self) -> bool {
        self.0.iter().any(|&c| c > 0)
    }
    /// Whether a state-resetting warning (bad qpos, qvel or qacc) fired.
    pub fn diverged(&self) -> bool {
        SimWarning::ALL
            .iter()
            .any(|&w| w.resets_state() && self.count(w) > 0)
    }
    /// The kinds that fired, with their counts.
    pub fn fired(&self) -> impl Iterator<Item = (SimWarning, u32)> + '_ {
        SimWarning::ALL
            .iter()
            .map(|&w| (w, self.count(w)))
            .filter(|&(_, c)| c > 0)
    }
    /// Element-wise sum (saturating).
    pub fn add(&mut self, other: &WarningCounts) {
        for (a, b) in self.0.iter_mut().zip(other.0) {
            *a = a.saturating_add(b);
        }
    }
}

/// One contact of MuJoCo's current contact list.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// First geom.
    pub geom1: usize,
    /// Second geom.
    pub geom2: usize,
    /// Signed distance (negative: penetration).
    pub dist: f64,
    /// Contact point in world coordinates.
    pub pos: [f64; 3],
    /// Whether MuJoCo excluded it from the constraint set (`exclude != 0`).
    pub excluded: bool,
}

/// Everything of an `mjData` that MuJoCo 2.2.2 reads when it continues a simulation: with
/// this restored into a `Data` of the same model, the following steps are bit-identical to
/// those of the original.
///
/// MuJoCo 2.2 has no `mj_getState`; this is the list of its state and input fields: time,
/// `qpos`, `qvel`, `act`, the constraint solver's warm start `qacc_warmstart` (without it
/// the next constraint solution differs in the last bits), the inputs `ctrl`,
/// `qfrc_applied`, `xfrc_applied`, `mocap_pos`, `mocap_quat` and the user array `userdata`.
/// Everything else in `mjData` is recomputed from these by every step.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct State {
    /// Simulation time.
    pub time: f64,
    /// Generalized coordinates (nq).
    pub qpos: Vec<f64>,
    /// Generalized velocities (nv).
    pub qvel: Vec<f64>,
    /// Actuator activations (na).
    pub act: Vec<f64>,
    /// The constraint solver's warm start: the accelerations of the last solve (nv).
    pub qacc_warmstart: Vec<f64>,
    /// Controls (nu).
    pub ctrl: Vec<f64>,
    /// Applied generalized forces (nv).
    pub qfrc_applied: Vec<f64>,
    /// Applied Cartesian body forces (nbody × 6).
    pub xfrc_applied: Vec<f64>,
    /// Mocap body positions (nmocap × 3).
    pub mocap_pos: Vec<f64>,
    /// Mocap body orientations (nmocap × 4).
    pub mocap_quat: Vec<f64>,
    /// User data (nuserdata).
    pub userdata: Vec<f64>,
}

impl State {
    /// The arrays in the order of `Data::state_sizes`.
    fn fields(&self) -> [&Vec<f64>; 10] {
        [
            &self.qpos,
            &self.qvel,
            &self.act,
            &self.qacc_warmstart,
            &self.ctrl,
            &self.qfrc_applied,
            &self.xfrc_applied,
            &self.mocap_pos,
            &self.mocap_quat,
            &self.userdata,
        ]
    }

    fn fields_mut(&mut self) -> [&mut Vec<f64>; 10] {
        [
            &mut self.qpos,
            &mut self.qvel,
            &mut self.act,
            &mut self.qacc_warmstart,
            &mut self.ctrl,
            &mut self.qfrc_applied,
            &mut self.xfrc_applied,
            &mut self.mocap_pos,
            &mut self.mocap_quat,
            &mut self.userdata,
        ]
    }
}

/// The state and all intermediate quantities of one simulation of a [`Model`].
///
/// Owns an `Arc` of its model, so the pairing cannot be broken. `Send` (move it to a worker)
/// but not `Sync`: one `Data` per thread.
pub struct Data {
    ptr: NonNull<sys::mjData>,
    model: Arc<Model>,
    /// `mj_step1` has run on the current state and nothing changed it since, so the next
    /// physics step may start with `mj_step2` (see [`Data::step_refreshed`]).
    step1_done: bool,
    /// Scratch copy of qpos for [`Data::refresh_kinematics`] on models with quaternion
    /// coordinates.
    qpos_keep: Vec<f64>,
}

// SAFETY: an mjData is a heap block owned by this wrapper and only accessed through &self /
// &mut self; MuJoCo keeps no thread-local or global references to it. Moving it to another
// thread is sound; concurrent access is prevented because Data is not Sync.
unsafe impl Send for Data {}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_makeData, is owned uniquely by self and freed only here.
        unsafe { sys::mj_deleteData(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Data {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Data")
            .field("time", &self.time())
            .field("qpos", &self.qpos())
            .field("qvel", &self.qvel())
            .finish_non_exhaustive()
    }
}

impl Data {
    /// Allocates the simulation state of `model`, at the reference configuration.
    pub fn new(model: Arc<Model>) -> Result<Data, crate::SimError> {
        // SAFETY: model.raw() is a valid compiled model that outlives the data (the Arc is
        // stored next to it). mj_makeData returns null on allocation failure.
        let ptr = unsafe { sys::mj_makeData(model.raw()) };
        let ptr = NonNull::new(ptr).ok_or(crate::SimError::Allocation)?;
        Ok(Data {
            ptr,
            model,
            step1_done: false,
            qpos_keep: Vec::new(),
        })
    }

    /// An independent copy of this state (`mj_copyData`), sharing the model.
    pub fn try_clone(&self) -> Result<Data, crate::SimError> {
        let mut copy = Data::new(self.model.clone())?;
        // SAFETY: both are valid mjData of the same model (same allocation sizes);
        // mj_copyData copies every array and scalar field from self into copy.
        unsafe { sys::mj_copyData(copy.ptr.as_ptr(), self.model.raw(), self.ptr.as_ptr()) };
        copy.step1_done = self.step1_done;
        Ok(copy)
    }

    /// The model this state belongs to.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    fn d(&self) -> &sys::mjData {
        // SAFETY: ptr is a valid mjData for the lifetime of self.
        unsafe { self.ptr.as_ref() }
    }

    fn d_mut(&mut self) -> &mut sys::mjData {
        // SAFETY: ptr is a valid mjData, uniquely borrowed through &mut self.
        unsafe { self.ptr.as_mut() }
    }

    /// `n` elements of an mjData array.
    fn array<T>(&self, ptr: *const T, n: usize) -> &[T] {
        if n == 0 || ptr.is_null() {
            return &[];
        }
        // SAFETY: mj_makeData allocates each array with the element count given by the
        // model's size field that the caller passes; the buffer lives as long as self.
        unsafe { std::slice::from_raw_parts(ptr, n) }
    }

    /// `n` elements of an mjData array, mutably.
    fn array_mut<T>(&mut self, ptr: *mut T, n: usize) -> &mut [T] {
        if n == 0 || ptr.is_null() {
            return &mut [];
        }
        // SAFETY: as in `array`; &mut self guarantees no other borrow of the buffer exists.
        unsafe { std::slice::from_raw_parts_mut(ptr, n) }
    }

    fn rows<const K: usize>(&self, ptr: *const f64, n: usize) -> &[[f64; K]] {
        self.array(ptr.cast::<[f64; K]>(), n)
    }

    /// The lengths of [`State`]'s arrays for this model, in field order after `time`.
    fn state_sizes(&self) -> [(&'static str, *mut f64, usize); 10] {
        let (d, m) = (self.d(), &self.model);
        [
            ("qpos", d.qpos, m.nq()),
            ("qvel", d.qvel, m.nv()),
            ("act", d.act, m.na()),
            ("qacc_warmstart", d.qacc_warmstart, m.nv()),
            ("ctrl", d.ctrl, m.nu()),
            ("qfrc_applied", d.qfrc_applied, m.nv()),
            ("xfrc_applied", d.xfrc_applied, 6 * m.nbody()),
            ("mocap_pos", d.mocap_pos, 3 * m.nmocap()),
            ("mocap_quat", d.mocap_quat, 4 * m.nmocap()),
            ("userdata", d.userdata, m.nuserdata()),
        ]
    }

    /// A copy of the simulation state ([`State`]).
    pub fn state(&self) -> State {
        let mut state = State::default();
        self.state_into(&mut state);
        state
    }

    /// Copies the simulation state into `state`, reusing its allocations.
    pub fn state_into(&self, state: &mut State) {
        state.time = self.time();
        for ((_, ptr, n), dst) in self.state_sizes().into_iter().zip(state.fields_mut()) {
            dst.clear();
            dst.extend_from_slice(self.array(ptr.cast_const(), n));
        }
    }

    /// Writes a [`State`] taken from a `Data` of the same model (no `mj_resetData`: every
    /// state field is overwritten, everything else is derived by the next step). Call
    /// [`Data::forward`] or [`Data::refresh_kinematics`] afterwards if the derived
    /// quantities (poses, contacts) are read before stepping; `forward` overwrites the warm
    /// start, so restore `qacc_warmstart` after it (as [`Data::restore`] does).
    ///
    /// Errors: [`SimError::StateDim`](crate::SimError::StateDim) naming the first field
    /// whose length differs from this model's; nothing is written then.
    pub fn set_state(&mut self, state: &State) -> Result<(), crate::SimError> {
        let sizes = self.state_sizes();
        for ((field, _, n), src) in sizes.iter().zip(state.fields()) {
            if src.len() != *n {
                return Err(crate::SimError::StateDim {
                    field,
                    expected: *n,
                    got: src.len(),
                });
            }
        }
        self.step1_done = false;
        self.d_mut().time = state.time;
        for ((_, ptr, n), src) in sizes.into_iter().zip(state.fields()) {
            self.array_mut(ptr, n).copy_from_slice(src);
        }
        Ok(())
    }

    /// Restores a [`State`] and recomputes every derived quantity for it (`mj_forward`),
    /// keeping the restored warm start: the next steps continue the original trajectory bit
    /// for bit, and poses, velocities and contacts describe the restored state.
    pub fn restore(&mut self, state: &State) -> Result<(), crate::SimError> {
        self.set_state(state)?;
        self.forward();
        let (ptr, n) = (self.d().qacc_warmstart, self.model.nv());
        self.array_mut(ptr, n)
            .copy_from_slice(&state.qacc_warmstart);
        Ok(())
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.d().time
    }
    /// Generalized coordinates (nq).
    pub fn qpos(&self) -> &[f64] {
        self.array(self.d().qpos, self.model.nq())
    }
    /// Generalized coordinates, writable (call [`Data::forward`] afterwards to update the
    /// derived quantities).
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.step1_done = false;
        let (p, n) = (self.d().qpos, self.model.nq());
        self.array_mut(p, n)
    }
    /// Generalized velocities (nv).
    pub fn qvel(&self) -> &[f64] {
        self.array(self.d().qvel, self.model.nv())
    }
    /// Generalized velocities, writable.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.step1_done = false;
        let (p, n) = (self.d().qvel, self.model.nv());
        self.array_mut(p, n)
    }
    /// Generalized accelerations of the last forward pass (nv).
    pub fn qacc(&self) -> &[f64] {
        self.array(self.d().qacc, self.model.nv())
    }
    /// Actuator activations (na).
    pub fn act(&self) -> &[f64] {
        self.array(self.d().act, self.model.na())
    }
    /// Controls (nu), as written (MuJoCo clamps to ctrlrange internally).
    pub fn ctrl(&self) -> &[f64] {
        self.array(self.d().ctrl, self.model.nu())
    }
    /// Controls, writable. Non-finite values make MuJoCo zero all controls with a
    /// [`SimWarning::BadCtrl`].
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        let (p, n) = (self.d().ctrl, self.model.nu());
        self.array_mut(p, n)
    }
    /// World position of each body frame (nbody × 3).
    pub fn xpos(&self) -> &[[f64; 3]] {
        self.rows(self.d().xpos, self.model.nbody())
    }
    /// World orientation of each body frame (nbody × 4, w x y z).
    pub fn xquat(&self) -> &[[f64; 4]] {
        self.rows(self.d().xquat, self.model.nbody())
    }
    /// World position of each body's centre of mass (nbody × 3).
    pub fn xipos(&self) -> &[[f64; 3]] {
        self.rows(self.d().xipos, self.model.nbody())
    }
    /// Centre of mass of each body's subtree (nbody × 3).
    pub fn subtree_com(&self) -> &[[f64; 3]] {
        self.rows(self.d().subtree_com, self.model.nbody())
    }
    /// World position of each geom (ngeom × 3).
    pub fn geom_xpos(&self) -> &[[f64; 3]] {
        self.rows(self.d().geom_xpos, self.model.ngeom())
    }
    /// Com-based velocity of each body (nbody × 6: angular, then linear), MuJoCo's `cvel`:
    /// world-aligned axes, linear part at the subtree centre of mass of the body's root.
    pub fn cvel(&self) -> &[[f64; 6]] {
        self.rows(self.d().cvel, self.model.nbody())
    }
    /// Com-based external (contact) force on each body (nbody × 6: torque, then force),
    /// MuJoCo's `cfrc_ext`; filled by `mj_rnePostConstraint`.
    pub fn cfrc_ext(&self) -> &[[f64; 6]] {
        self.rows(self.d().cfrc_ext, self.model.nbody())
    }
    /// Number of contacts in the current contact list.
    pub fn ncon(&self) -> usize {
        usize::try_from(self.d().ncon).unwrap_or(0)
    }
    /// The current contact list (from the last collision pass).
    pub fn contacts(&self) -> impl ExactSizeIterator<Item = Contact> + '_ {
        self.array(self.d().contact, self.ncon())
            .iter()
            .map(|c| Contact {
                geom1: c.geom1 as usize,
                geom2: c.geom2 as usize,
                dist: c.dist,
                pos: c.pos,
                excluded: c.exclude != 0,
            })
    }
    /// MuJoCo's cumulative warning counters since the last reset.
    pub fn warnings(&self) -> WarningCounts {
        let mut counts = [0u32; N_WARNINGS];
        for (c, w) in counts.iter_mut().zip(self.d().warning.iter()) {
            *c = u32::try_from(w.number).unwrap_or(0);
        }
        WarningCounts(counts)
    }

    fn clear_warnings(&mut self) {
        for w in self.d_mut().warning.iter_mut() {
            w.number = 0;
        }
    }

    /// Advances the simulation by `substeps` calls of `mj_step` and returns the warnings
    /// raised meanwhile. A state-resetting warning ([`WarningCounts::diverged`]) means MuJoCo
    /// silently reset the state: the caller must treat the trajectory as ended.
    pub fn step(&mut self, substeps: usize) -> WarningCounts {
        self.clear_warnings();
        self.mj_steps(substeps);
        self.warnings()
    }

    /// `substeps` plain calls of `mj_step`.
    fn mj_steps(&mut self, substeps: usize) {
        if substeps > 0 {
            self.step1_done = false;
        }
        for _ in 0..substeps {
            // SAFETY: model and data are valid and belong together (Data holds the Arc of
            // its Model); &mut self gives exclusive access to the data. mj_step handles
            // non-finite state by resetting with a warning instead of calling mju_error.
            unsafe { sys::mj_step(self.model.raw(), self.ptr.as_ptr()) };
        }
    }

    /// [`Data::step`] followed by [`Data::refresh_kinematics`]: the same trajectory, and
    /// afterwards body poses, com quantities, velocities and contacts describe the new state.
    ///
    /// With the Euler integrator the refresh costs nothing: the step ends with `mj_step1`
    /// (position and velocity stages of the new state, MuJoCo's state checks) and the next
    /// call starts with the matching `mj_step2`, a split that MuJoCo documents as equivalent
    /// to `mj_step` for Euler (bit-identical here, see the tests). Other integrators (RK4)
    /// pay one kinematics + collision pass. Warnings of the closing `mj_step1` (a bad new
    /// state) are reported by this call.
    pub fn step_refreshed(&mut self, substeps: usize) -> WarningCounts {
        self.clear_warnings();
        if substeps == 0 {
            self.refresh_kinematics();
            return self.warnings();
        }
        if self.model.integrator() != sys::mjINT_EULER as i32 {
            self.mj_steps(substeps);
            self.refresh_kinematics();
            return self.warnings();
        }
        let (m, d) = (self.model.raw(), self.ptr.as_ptr());
        let mut remaining = substeps;
        if self.step1_done {
            // SAFETY: as in `mj_steps`; mj_step1 ran on this very state (the flag is
            // cleared by every writer of qpos/qvel/state), so mj_step2 completes that step.
            unsafe { sys::mj_step2(m, d) };
            remaining -= 1;
        }
        self.mj_steps(remaining);
        // SAFETY: as in `mj_steps`; mj_step1 only computes the position- and
        // velocity-dependent quantities (and checks qpos/qvel) of the current state.
        unsafe { sys::mj_step1(m, d) };
        self.step1_done = true;
        self.warnings()
    }

    /// Recomputes every derived quantity from the current qpos/qvel/ctrl (`mj_forward`);
    /// the state itself is unchanged.
    pub fn forward(&mut self) {
        self.step1_done = false;
        // SAFETY: as in `step`; mj_forward does not integrate.
        unsafe { sys::mj_forward(self.model.raw(), self.ptr.as_ptr()) }
    }

    /// Recomputes body poses, com-based quantities, velocities and the contact list for the
    /// current qpos/qvel (`mj_kinematics`, `mj_comPos`, `mj_comVel`, `mj_collision`),
    /// without the dynamics.
    ///
    /// After `mj_step` MuJoCo's derived arrays (xpos, cvel, contacts) describe the state
    /// *before* the final integration; this brings them up to the current state. It does not
    /// change the state, the warm start, or any later step: `mj_kinematics` normalizes the
    /// quaternions of free and ball joints in `qpos` in place (MuJoCo 2.2.2), which moves
    /// their last bits and with them the trajectory, so `qpos` is restored afterwards.
    pub fn refresh_kinematics(&mut self) {
        let quaternions = self.model.nq() != self.model.nv();
        if quaternions {
            let mut keep = std::mem::take(&mut self.qpos_keep);
            keep.clear();
            keep.extend_from_slice(self.qpos());
            self.qpos_keep = keep;
        }
        self.kinematics_stages();
        if quaternions {
            let keep = std::mem::take(&mut self.qpos_keep);
            self.array_mut(self.d().qpos, self.model.nq())
                .copy_from_slice(&keep);
            self.qpos_keep = keep;
        }
    }

    /// `mj_kinematics`, `mj_comPos`, `mj_comVel`, `mj_collision` on the current state.
    fn kinematics_stages(&mut self) {
        let (m, d) = (self.model.raw(), self.ptr.as_ptr());
        // SAFETY: as in `step`; these stages only write derived arrays of d, in MuJoCo's
        // own forward order (kinematics before com quantities before velocities/collision).
        unsafe {
            sys::mj_kinematics(m, d);
            sys::mj_comPos(m, d);
            sys::mj_comVel(m, d);
            sys::mj_collision(m, d);
        }
    }

    /// Fills `cacc`, `cfrc_int` and `cfrc_ext` (`mj_rnePostConstraint`), as gymnasium does
    /// after each environment step. No effect on the state.
    pub fn rne_post_constraint(&mut self) {
        // SAFETY: as in `step`.
        unsafe { sys::mj_rnePostConstraint(self.model.raw(), self.ptr.as_ptr()) }
    }

    /// Resets to the model's reference state (`mj_resetData`: qpos0, zero velocity,
    /// controls, time and warning counters).
    pub fn reset(&mut self) {
        self.step1_done = false;
        // SAFETY: as in `step`.
        unsafe { sys::mj_resetData(self.model.raw(), self.ptr.as_ptr()) }
    }

    /// Velocity of body `body` at its centre of mass `xipos` (6: angular then linear),
    /// world-aligned, computed by MuJoCo's `mj_objectVelocity`; `None` for an out-of-range
    /// body. Used to check our own feature computation.
    pub fn body_velocity_world(&self, body: usize) -> Option<[f64; 6]> {
        if body >= self.model.nbody() {
            return None;
        }
        let mut out = [0.0f64; 6];
        // SAFETY: model and data are valid; body < nbody was checked; out has 6 slots.
        unsafe {
            sys::mj_objectVelocity(
                self.model.raw(),
                self.ptr.as_ptr(),
                sys::mjOBJ_BODY as c_int,
                body as c_int,
                out.as_mut_ptr(),
                0,
            );
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::PENDULUM;

    fn pendulum() -> Data {
        Data::new(Arc::new(Model::from_xml_str(PENDULUM).unwrap())).unwrap()
    }

    #[test]
    fn starts_at_qpos0_and_steps_deterministically() {
        let mut a = pendulum();
        assert_eq!(a.qpos(), &[0.0, 0.0]);
        a.qvel_mut()[1] = 1.0;
        a.ctrl_mut()[0] = 0.5;
        let mut b = a.try_clone().unwrap();
        let wa = a.step(10);
        let wb = b.step(10);
        assert!(!wa.any() && !wb.any());
        assert_eq!(a.qpos(), b.qpos());
        assert_eq!(a.qvel(), b.qvel());
        assert!((a.time() - 0.1).abs() < 1e-12);
        assert!(
            a.qpos()[1] > 0.0,
            "positive hinge velocity must rotate the link"
        );
    }

    #[test]
    fn nan_state_is_reported_as_divergence() {
        let mut d = pendulum();
        d.qvel_mut()[1] = f64::NAN;
        let w = d.step(1);
        assert!(w.diverged(), "{w:?}");
        assert!(w.count(SimWarning::BadQvel) > 0);
        // MuJoCo reset the state silently: this is why the counters must be read.
        assert!(d.qvel().iter().all(|v| v.is_finite()));
    }

    #[test]
    fn nan_control_is_reported_not_divergence() {
        let mut d = pendulum();
        d.ctrl_mut()[0] = f64::NAN;
        let w = d.step(1);
        assert_eq!(w.count(SimWarning::BadCtrl), 1);
        assert!(!w.diverged());
    }

    #[test]
    fn warning_counters_are_per_call() {
        let mut d = pendulum();
        d.ctrl_mut()[0] = f64::NAN;
        assert!(d.step(1).any());
        d.ctrl_mut()[0] = 0.0;
        assert!(!d.step(1).any());
    }

    #[test]
    fn refresh_kinematics_matches_forward_and_keeps_the_trajectory() {
        let mut a = pendulum();
        a.qvel_mut().copy_from_slice(&[0.3, 2.0]);
        let mut b = a.try_clone().unwrap();
        a.step(3);
        b.step(3);
        b.refresh_kinematics();
        let mut c = b.try_clone().unwrap();
        c.forward();
        assert_eq!(b.xpos(), c.xpos());
        assert_eq!(b.xquat(), c.xquat());
        assert_eq!(b.cvel(), c.cvel());
        a.step(5);
        b.step(5);
        assert_eq!(a.qpos(), b.qpos());
        assert_eq!(a.qvel(), b.qvel());
    }

    #[test]
    fn accessor_lengths_follow_the_model() {
        let d = pendulum();
        assert_eq!(d.xpos().len(), 3);
        assert_eq!(d.xquat().len(), 3);
        assert_eq!(d.cvel().len(), 3);
        assert_eq!(d.cfrc_ext().len(), 3);
        assert_eq!(d.ctrl().len(), 1);
        assert_eq!(d.act().len(), 0);
        assert!(d.body_velocity_world(3).is_none());
    }

    fn cheetah() -> Data {
        let xml = crate::model::tests::canonical_xml("half_cheetah.xml");
        Data::new(Arc::new(Model::from_xml_str(&xml).unwrap())).unwrap()
    }

    #[test]
    fn regression_refresh_keeps_free_joint_quaternion_bits() {
        // mj_kinematics normalizes a free joint's quaternion in qpos in place; without the
        // restore the Ant's trajectory with features on left gymnasium's at its 18th step.
        let xml = crate::model::tests::canonical_xml("ant.xml");
        let mut a = Data::new(Arc::new(Model::from_xml_str(&xml).unwrap())).unwrap();
        let mut b = a.try_clone().unwrap();
        let nu = a.model().nu();
        for t in 0..200 {
            let u = controls(t, nu);
            a.ctrl_mut().copy_from_slice(&u);
            b.ctrl_mut().copy_from_slice(&u);
            a.step(5);
            b.step(5);
            let before = b.qpos().to_vec();
            b.refresh_kinematics();
            assert_eq!(b.qpos(), before.as_slice(), "step {t}");
            assert_eq!(a.state(), b.state(), "step {t}");
        }
    }

    /// Deterministic pseudo-random controls in [-1, 1].
    fn controls(step: usize, nu: usize) -> Vec<f64> {
        (0..nu)
            .map(|i| ((step * 7 + i * 13) as f64 * 0.618).sin())
            .collect()
    }

    #[test]
    fn step_refreshed_is_step_then_refresh_bit_for_bit() {
        // Euler (HalfCheetah: the deferred mj_step1/mj_step2 split) and RK4 (Hopper).
        let hopper = crate::model::tests::canonical_xml("hopper.xml");
        let hopper = Data::new(Arc::new(Model::from_xml_str(&hopper).unwrap())).unwrap();
        for (mut a, substeps) in [(cheetah(), 5), (hopper, 4)] {
            let euler = a.model().integrator() == sys::mjINT_EULER as i32;
            let mut b = a.try_clone().unwrap();
            let nu = a.model().nu();
            let mut contacts_seen = false;
            for t in 0..300 {
                let u = controls(t, nu);
                a.ctrl_mut().copy_from_slice(&u);
                b.ctrl_mut().copy_from_slice(&u);
                let wa = a.step(substeps);
                a.refresh_kinematics();
                let wb = b.step_refreshed(substeps);
                assert_eq!(wa, wb);
                assert_eq!(b.step1_done, euler);
                assert_eq!(a.state(), b.state(), "step {t}");
                assert_eq!(a.xpos(), b.xpos());
                assert_eq!(a.xquat(), b.xquat());
                assert_eq!(a.cvel(), b.cvel());
                assert_eq!(a.subtree_com(), b.subtree_com());
                let (ca, cb): (Vec<_>, Vec<_>) = (a.contacts().collect(), b.contacts().collect());
                assert_eq!(ca, cb);
                contacts_seen |= !ca.is_empty();
            }
            assert!(contacts_seen, "the comparison must cover contact states");
        }
    }

    #[test]
    fn writing_the_state_cancels_the_deferred_step() {
        let mut a = cheetah();
        let mut b = a.try_clone().unwrap();
        a.step_refreshed(5);
        b.step(5);
        a.qvel_mut()[3] = 0.5;
        b.qvel_mut()[3] = 0.5;
        assert!(!a.step1_done);
        a.step_refreshed(5);
        b.step(5);
        assert_eq!(a.state(), b.state());
    }

    #[test]
    fn restored_state_continues_bit_for_bit() {
        let mut a = cheetah();
        let nu = a.model().nu();
        for t in 0..50 {
            a.ctrl_mut().copy_from_slice(&controls(t, nu));
            a.step(5);
        }
        let saved = a.state();
        assert_eq!(saved.qacc_warmstart.len(), 9);
        assert!(saved.qacc_warmstart.iter().any(|&v| v != 0.0));
        // Into a fresh Data of the same model, and back into the original after moving on.
        let mut b = Data::new(a.model().clone()).unwrap();
        b.restore(&saved).unwrap();
        let run = |d: &mut Data| -> Vec<State> {
            (50..90)
                .map(|t| {
                    d.ctrl_mut().copy_from_slice(&controls(t, nu));
                    d.step(5);
                    d.state()
                })
                .collect()
        };
        let want = run(&mut a);
        assert_eq!(run(&mut b), want);
        a.restore(&saved).unwrap();
        assert_eq!(a.time(), saved.time);
        assert_eq!(run(&mut a), want);
    }

    #[test]
    fn state_of_the_wrong_model_is_a_typed_error() {
        let mut d = pendulum();
        let before = d.state();
        let mut other = cheetah().state();
        other.time = 3.0;
        assert!(matches!(
            d.set_state(&other),
            Err(crate::SimError::StateDim {
                field: "qpos",
                expected: 2,
                got: 9
            })
        ));
        assert_eq!(d.state(), before, "nothing is written on error");
        let mut short = before.clone();
        short.xfrc_applied.pop();
        assert!(matches!(
            d.restore(&short),
            Err(crate::SimError::StateDim {
                field: "xfrc_applied",
                expected: 18,
                got: 17
            })
        ));
    }

    #[test]
    fn data_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<Data>();
    }
}
