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

/// The state and all intermediate quantities of one simulation of a [`Model`].
///
/// Owns an `Arc` of its model, so the pairing cannot be broken. `Send` (move it to a worker)
/// but not `Sync`: one `Data` per thread.
pub struct Data {
    ptr: NonNull<sys::mjData>,
    model: Arc<Model>,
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
        Ok(Data { ptr, model })
    }

    /// An independent copy of this state (`mj_copyData`), sharing the model.
    pub fn try_clone(&self) -> Result<Data, crate::SimError> {
        let copy = Data::new(self.model.clone())?;
        // SAFETY: both are valid mjData of the same model (same allocation sizes);
        // mj_copyData copies every array and scalar field from self into copy.
        unsafe { sys::mj_copyData(copy.ptr.as_ptr(), self.model.raw(), self.ptr.as_ptr()) };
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
        let (p, n) = (self.d().qpos, self.model.nq());
        self.array_mut(p, n)
    }
    /// Generalized velocities (nv).
    pub fn qvel(&self) -> &[f64] {
        self.array(self.d().qvel, self.model.nv())
    }
    /// Generalized velocities, writable.
    pub fn qvel_mut(&mut self) -> &mut [f64] {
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
        for _ in 0..substeps {
            // SAFETY: model and data are valid and belong together (Data holds the Arc of
            // its Model); &mut self gives exclusive access to the data. mj_step handles
            // non-finite state by resetting with a warning instead of calling mju_error.
            unsafe { sys::mj_step(self.model.raw(), self.ptr.as_ptr()) };
        }
        self.warnings()
    }

    /// Recomputes every derived quantity from the current qpos/qvel/ctrl (`mj_forward`);
    /// the state itself is unchanged.
    pub fn forward(&mut self) {
        // SAFETY: as in `step`; mj_forward does not integrate.
        unsafe { sys::mj_forward(self.model.raw(), self.ptr.as_ptr()) }
    }

    /// Recomputes body poses, com-based quantities, velocities and the contact list for the
    /// current qpos/qvel (`mj_kinematics`, `mj_comPos`, `mj_comVel`, `mj_collision`),
    /// without the dynamics.
    ///
    /// After `mj_step` MuJoCo's derived arrays (xpos, cvel, contacts) describe the state
    /// *before* the final integration; this brings them up to the current state. It does not
    /// change the state, the warm start, or any later step.
    pub fn refresh_kinematics(&mut self) {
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

    #[test]
    fn data_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<Data>();
    }
}
