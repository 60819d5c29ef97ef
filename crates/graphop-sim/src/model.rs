//! The compiled MuJoCo model (`mjModel`), loaded from MJCF text through MuJoCo's virtual file
//! system, with read-only accessors.

use crate::error::SimError;
use mujoco_sys as sys;
use std::ffi::{CStr, c_char, c_int};
use std::mem::MaybeUninit;
use std::path::Path;
use std::ptr::NonNull;

/// Name of the single in-memory file the MJCF text is placed under; `mj_loadXML` is called
/// with the same name so that MuJoCo finds it in the VFS instead of on disk.
const VFS_NAME: &CStr = c"graphop_model.xml";

/// Size of the buffer MuJoCo writes compile errors (and warnings) into.
const ERROR_BUFFER: usize = 1024;

/// Joint kinds of MuJoCo (`mjtJoint`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum JointType {
    /// Free joint: 7 qpos, 6 dof.
    Free,
    /// Ball joint: 4 qpos, 3 dof.
    Ball,
    /// Prismatic joint: 1 qpos, 1 dof.
    Slide,
    /// Revolute joint: 1 qpos, 1 dof.
    Hinge,
}

/// How an actuator transmits force (`mjtTrn`), restricted to what the tasks need.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Transmission {
    /// Acts on the joint with this index.
    Joint(usize),
    /// Any other transmission (tendon, site, body, …), with MuJoCo's type code.
    Other(i32),
}

/// A compiled MuJoCo model. Read-only after loading, so it is shared freely between threads
/// (wrap it in an `Arc` and give each thread its own [`crate::Data`]).
pub struct Model {
    ptr: NonNull<sys::mjModel>,
    load_warning: Option<String>,
}

// SAFETY: an mjModel is a self-contained heap block owned by this wrapper. Nothing in this
// crate mutates it after mj_loadXML returns, and MuJoCo only reads the model while stepping
// (`const mjModel*` in every simulation function), so sharing references across threads and
// moving ownership between threads are both sound.
unsafe impl Send for Model {}
// SAFETY: see the Send impl: all access through &Model is read-only, in Rust and in C.
unsafe impl Sync for Model {}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_loadXML, is owned uniquely by self and freed only here.
        unsafe { sys::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .field("nbody", &self.nbody())
            .finish_non_exhaustive()
    }
}

/// A heap-allocated `mjVFS` (about 2 MB: never on the stack) holding the MJCF text.
struct Vfs(Box<sys::mjVFS>);

impl Vfs {
    /// An empty VFS containing `text` under [`VFS_NAME`].
    fn with_file(text: &[u8]) -> Result<Vfs, SimError> {
        let size = c_int::try_from(text.len()).map_err(|_| SimError::InvalidInput {
            reason: format!("MJCF text of {} bytes exceeds MuJoCo's limit", text.len()),
        })?;
        let mut raw: Box<MaybeUninit<sys::mjVFS>> = Box::new_uninit();
        // SAFETY: mj_defaultVFS initialises every field of the struct it is given (it zeroes
        // the whole mjVFS), so the box is initialised afterwards.
        let mut vfs = Vfs(unsafe {
            sys::mj_defaultVFS(raw.as_mut_ptr());
            raw.assume_init()
        });
        // SAFETY: vfs is an initialised, empty mjVFS; VFS_NAME is NUL-terminated and shorter
        // than mjMAXVFSNAME; size > 0 was checked by the caller. The call copies the name and
        // mallocs `size` bytes owned by the VFS.
        let status = unsafe { sys::mj_makeEmptyFileVFS(&mut *vfs.0, VFS_NAME.as_ptr(), size) };
        if status != 0 {
            return Err(SimError::InvalidInput {
                reason: format!("MuJoCo could not allocate its virtual file (status {status})"),
            });
        }
        // SAFETY: the VFS is initialised and the name NUL-terminated.
        let index = unsafe { sys::mj_findFileVFS(&*vfs.0, VFS_NAME.as_ptr()) };
        let slot = usize::try_from(index).map_err(|_| SimError::InvalidInput {
            reason: "MuJoCo's virtual file vanished after creation".to_owned(),
        })?;
        let data = vfs.0.filedata[slot].cast::<u8>();
        if data.is_null() || vfs.0.filesize[slot] != size {
            return Err(SimError::InvalidInput {
                reason: "MuJoCo's virtual file has no buffer of the requested size".to_owned(),
            });
        }
        // SAFETY: `data` points to a fresh allocation of exactly `size` = text.len() bytes
        // owned by the VFS, which cannot overlap the borrowed `text`.
        unsafe { std::ptr::copy_nonoverlapping(text.as_ptr(), data, text.len()) };
        Ok(vfs)
    }
}

impl Drop for Vfs {
    fn drop(&mut self) {
        // SAFETY: the VFS was initialised by mj_defaultVFS; mj_deleteVFS frees the file
        // buffers it allocated and leaves the struct itself (freed by Box) alone.
        unsafe { sys::mj_deleteVFS(&mut *self.0) }
    }
}

impl Model {
    /// Compiles a model from MJCF text, without touching the file system (the text is
    /// handed to MuJoCo through its virtual file system).
    ///
    /// Errors: [`SimError::VersionMismatch`] when the linked library is not 2.2.2,
    /// [`SimError::InvalidInput`] for empty text or an interior NUL byte, and
    /// [`SimError::Compile`] with MuJoCo's message when the parser or compiler rejects it.
    /// The text may not reference other files (meshes, includes): there is only one
    /// in-memory file.
    pub fn from_xml_str(xml: &str) -> Result<Model, SimError> {
        crate::runtime::ensure_ready()?;
        if xml.trim().is_empty() {
            return Err(SimError::InvalidInput {
                reason: "MJCF text is empty".to_owned(),
            });
        }
        if let Some(pos) = xml.bytes().position(|b| b == 0) {
            return Err(SimError::InvalidInput {
                reason: format!("MJCF text contains a NUL byte at offset {pos}"),
            });
        }
        let vfs = Vfs::with_file(xml.as_bytes())?;
        let mut error = vec![0 as c_char; ERROR_BUFFER];
        // SAFETY: VFS_NAME is NUL-terminated and names the file in the initialised `vfs`;
        // `error` is a writable buffer of ERROR_BUFFER bytes whose length is passed along.
        // mj_loadXML copies everything it needs; `vfs` outlives the call.
        let ptr = unsafe {
            sys::mj_loadXML(
                VFS_NAME.as_ptr(),
                &*vfs.0,
                error.as_mut_ptr(),
                ERROR_BUFFER as c_int,
            )
        };
        drop(vfs);
        let message = buffer_text(&error);
        match NonNull::new(ptr) {
            Some(ptr) => Ok(Model {
                ptr,
                load_warning: (!message.is_empty()).then_some(message),
            }),
            None => Err(SimError::Compile {
                message: if message.is_empty() {
                    "no error text".to_owned()
                } else {
                    message
                },
            }),
        }
    }

    /// Reads an MJCF file and compiles it with [`Model::from_xml_str`]. Only a regular file
    /// is read (following symlinks): a FIFO or device is refused at once, not waited on.
    pub fn from_xml_file(path: &Path) -> Result<Model, SimError> {
        let io = |source| SimError::Io {
            path: path.to_path_buf(),
            source,
        };
        if !std::fs::metadata(path).map_err(io)?.is_file() {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a regular file (a directory, FIFO, socket or device)",
            )));
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Model::from_xml_str(&text)
    }

    /// The warning text MuJoCo's compiler left in its error buffer on success, if any.
    pub fn load_warning(&self) -> Option<&str> {
        self.load_warning.as_deref()
    }

    /// The raw pointer, for the sibling [`crate::Data`] wrapper.
    pub(crate) fn raw(&self) -> *const sys::mjModel {
        self.ptr.as_ptr()
    }

    fn m(&self) -> &sys::mjModel {
        // SAFETY: ptr is a valid mjModel for the lifetime of self and never mutated.
        unsafe { self.ptr.as_ref() }
    }

    /// `n` elements of a model array, empty when `n` is zero.
    fn array<T>(&self, ptr: *const T, n: c_int) -> &[T] {
        let n = usize::try_from(n).unwrap_or(0);
        if n == 0 || ptr.is_null() {
            return &[];
        }
        // SAFETY: MuJoCo allocates each model array with exactly the element count given by
        // the matching size field (nbody, njnt, …); the caller passes that field. The buffer
        // lives as long as the model and is never written after compilation.
        unsafe { std::slice::from_raw_parts(ptr, n) }
    }

    /// `n` rows of `K` numbers of a model array.
    fn rows<const K: usize>(&self, ptr: *const f64, n: c_int) -> &[[f64; K]] {
        self.array(ptr.cast::<[f64; K]>(), n)
    }

    /// Number of generalized coordinates.
    pub fn nq(&self) -> usize {
        self.m().nq as usize
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.m().nv as usize
    }
    /// Number of actuators (= control inputs).
    pub fn nu(&self) -> usize {
        self.m().nu as usize
    }
    /// Number of activation states.
    pub fn na(&self) -> usize {
        self.m().na as usize
    }
    /// Number of mocap bodies.
    pub fn nmocap(&self) -> usize {
        self.m().nmocap as usize
    }
    /// Length of the user data array of `mjData`.
    pub fn nuserdata(&self) -> usize {
        self.m().nuserdata as usize
    }
    /// Number of bodies, including the world body 0.
    pub fn nbody(&self) -> usize {
        self.m().nbody as usize
    }
    /// Number of joints.
    pub fn njnt(&self) -> usize {
        self.m().njnt as usize
    }
    /// Number of geoms.
    pub fn ngeom(&self) -> usize {
        self.m().ngeom as usize
    }
    /// Simulation timestep in seconds (`opt.timestep`).
    pub fn timestep(&self) -> f64 {
        self.m().opt.timestep
    }
    /// Integrator code (`opt.integrator`: 0 Euler, 1 RK4, 2 implicit).
    pub fn integrator(&self) -> i32 {
        self.m().opt.integrator
    }
    /// Gravity vector (`opt.gravity`).
    pub fn gravity(&self) -> [f64; 3] {
        self.m().opt.gravity
    }

    /// Reference configuration `qpos0` (nq).
    pub fn qpos0(&self) -> &[f64] {
        self.array(self.m().qpos0, self.m().nq)
    }
    /// Parent body of each body (nbody; the world is its own parent).
    pub fn body_parentid(&self) -> &[i32] {
        self.array(self.m().body_parentid, self.m().nbody)
    }
    /// Root body (direct child of the world) of each body's kinematic tree (nbody).
    pub fn body_rootid(&self) -> &[i32] {
        self.array(self.m().body_rootid, self.m().nbody)
    }
    /// Compiled mass of each body in kg (nbody).
    pub fn body_mass(&self) -> &[f64] {
        self.array(self.m().body_mass, self.m().nbody)
    }
    /// Principal moments of inertia of each body, in its inertial frame (nbody × 3).
    pub fn body_inertia(&self) -> &[[f64; 3]] {
        self.rows(self.m().body_inertia, self.m().nbody)
    }
    /// Position of each body's centre of mass in the body frame (nbody × 3).
    pub fn body_ipos(&self) -> &[[f64; 3]] {
        self.rows(self.m().body_ipos, self.m().nbody)
    }
    /// Orientation of each body's inertial frame in the body frame (nbody × 4, w x y z).
    pub fn body_iquat(&self) -> &[[f64; 4]] {
        self.rows(self.m().body_iquat, self.m().nbody)
    }
    /// Position of each body frame in its parent's frame (nbody × 3).
    pub fn body_pos(&self) -> &[[f64; 3]] {
        self.rows(self.m().body_pos, self.m().nbody)
    }
    /// Orientation of each body frame in its parent's frame (nbody × 4, w x y z).
    pub fn body_quat(&self) -> &[[f64; 4]] {
        self.rows(self.m().body_quat, self.m().nbody)
    }
    /// Type of each joint (njnt).
    pub fn jnt_type(&self, joint: usize) -> JointType {
        match self.array(self.m().jnt_type, self.m().njnt)[joint] as u32 {
            sys::mjJNT_FREE => JointType::Free,
            sys::mjJNT_BALL => JointType::Ball,
            sys::mjJNT_SLIDE => JointType::Slide,
            _ => JointType::Hinge,
        }
    }
    /// Address of each joint's first coordinate in qpos (njnt).
    pub fn jnt_qposadr(&self) -> &[i32] {
        self.array(self.m().jnt_qposadr, self.m().njnt)
    }
    /// Address of each joint's first degree of freedom in qvel (njnt).
    pub fn jnt_dofadr(&self) -> &[i32] {
        self.array(self.m().jnt_dofadr, self.m().njnt)
    }
    /// Body each joint belongs to (njnt).
    pub fn jnt_bodyid(&self) -> &[i32] {
        self.array(self.m().jnt_bodyid, self.m().njnt)
    }
    /// Whether each joint is limited (njnt).
    pub fn jnt_limited(&self) -> &[u8] {
        self.array(self.m().jnt_limited, self.m().njnt)
    }
    /// Range of each joint (njnt × 2; meaningful when limited).
    pub fn jnt_range(&self) -> &[[f64; 2]] {
        self.rows(self.m().jnt_range, self.m().njnt)
    }
    /// Damping of each degree of freedom (nv).
    pub fn dof_damping(&self) -> &[f64] {
        self.array(self.m().dof_damping, self.m().nv)
    }
    /// Armature of each degree of freedom (nv).
    pub fn dof_armature(&self) -> &[f64] {
        self.array(self.m().dof_armature, self.m().nv)
    }
    /// Body each geom belongs to (ngeom).
    pub fn geom_bodyid(&self) -> &[i32] {
        self.array(self.m().geom_bodyid, self.m().ngeom)
    }
    /// Size parameters of each geom (ngeom × 3; capsule: radius, half-length, unused).
    pub fn geom_size(&self) -> &[[f64; 3]] {
        self.rows(self.m().geom_size, self.m().ngeom)
    }
    /// Gear (transmission scaling) of each actuator (nu × 6).
    pub fn actuator_gear(&self) -> &[[f64; 6]] {
        self.rows(self.m().actuator_gear, self.m().nu)
    }
    /// Control range of each actuator (nu × 2; meaningful when control-limited).
    pub fn actuator_ctrlrange(&self) -> &[[f64; 2]] {
        self.rows(self.m().actuator_ctrlrange, self.m().nu)
    }
    /// Whether each actuator's control is clamped to its range (nu).
    pub fn actuator_ctrllimited(&self) -> &[u8] {
        self.array(self.m().actuator_ctrllimited, self.m().nu)
    }
    /// Transmission of actuator `actuator`.
    pub fn actuator_transmission(&self, actuator: usize) -> Transmission {
        let kind = self.array(self.m().actuator_trntype, self.m().nu)[actuator];
        // actuator_trnid holds two ids per actuator; the first is the joint for mjTRN_JOINT.
        let id = self.array(self.m().actuator_trnid, 2 * self.m().nu)[2 * actuator];
        // `jointinparent` differs from `joint` only for ball and free joints.
        if kind as u32 == sys::mjTRN_JOINT || kind as u32 == sys::mjTRN_JOINTINPARENT {
            Transmission::Joint(id as usize)
        } else {
            Transmission::Other(kind)
        }
    }

    /// The name at `adr` in MuJoCo's concatenated, NUL-separated name buffer.
    fn name_at(&self, adr: i32) -> Option<&str> {
        let names: &[u8] = self.array(self.m().names.cast::<u8>(), self.m().nnames);
        let tail = names.get(usize::try_from(adr).ok()?..)?;
        let name = CStr::from_bytes_until_nul(tail).ok()?.to_str().ok()?;
        (!name.is_empty()).then_some(name)
    }
    /// Name of body `body`, `None` when unnamed.
    pub fn body_name(&self, body: usize) -> Option<&str> {
        let adr = *self
            .array(self.m().name_bodyadr, self.m().nbody)
            .get(body)?;
        self.name_at(adr)
    }
    /// Name of joint `joint`, `None` when unnamed.
    pub fn joint_name(&self, joint: usize) -> Option<&str> {
        let adr = *self.array(self.m().name_jntadr, self.m().njnt).get(joint)?;
        self.name_at(adr)
    }
    /// Name of geom `geom`, `None` when unnamed.
    pub fn geom_name(&self, geom: usize) -> Option<&str> {
        let adr = *self
            .array(self.m().name_geomadr, self.m().ngeom)
            .get(geom)?;
        self.name_at(adr)
    }
}

/// The NUL-terminated text at the start of a C buffer, trimmed.
fn buffer_text(buffer: &[c_char]) -> String {
    let bytes: Vec<u8> = buffer
        .iter()
        .take_while(|&&c| c != 0)
        .map(|&c| c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).trim().to_owned()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A two-link pendulum on a slider: small enough to reason about by hand.
    pub(crate) const PENDULUM: &str = r#"
<mujoco model="pendulum">
  <option timestep="0.01"/>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="cart" pos="0 0 1">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <geom name="cart_geom" type="box" size="0.1 0.1 0.1" mass="2"/>
      <body name="link" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 1 0" damping="0.5"/>
        <geom name="link_geom" type="capsule" fromto="0 0 0 0 0 -0.5" size="0.05" mass="1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="hinge" gear="3" ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>"#;

    #[test]
    fn loads_from_string_with_counts_and_names() {
        let m = Model::from_xml_str(PENDULUM).unwrap();
        assert_eq!(
            (m.nq(), m.nv(), m.nu(), m.nbody(), m.njnt(), m.ngeom()),
            (2, 2, 1, 3, 2, 3)
        );
        assert_eq!(m.timestep(), 0.01);
        assert_eq!(m.body_name(1), Some("cart"));
        assert_eq!(m.body_name(2), Some("link"));
        assert_eq!(m.joint_name(1), Some("hinge"));
        assert_eq!(m.geom_name(0), Some("floor"));
        assert_eq!(m.body_name(9), None);
        assert_eq!(m.body_mass(), &[0.0, 2.0, 1.0]);
        assert_eq!(m.body_parentid(), &[0, 0, 1]);
        assert_eq!(m.body_rootid(), &[0, 1, 1]);
        assert_eq!(m.dof_damping(), &[0.0, 0.5]);
        assert_eq!(m.actuator_gear()[0][0], 3.0);
        assert_eq!(m.actuator_ctrlrange(), &[[-2.0, 2.0]]);
        assert_eq!(m.actuator_transmission(0), Transmission::Joint(1));
        assert_eq!(m.jnt_type(0), JointType::Slide);
        assert_eq!(m.jnt_type(1), JointType::Hinge);
        assert_eq!(m.geom_bodyid(), &[0, 1, 2]);
    }

    #[test]
    fn compile_errors_come_back_typed_with_mujoco_text() {
        let err =
            Model::from_xml_str("<mujoco><worldbody><body><geom type=\"sphere\"/>").unwrap_err();
        assert!(matches!(err, SimError::Compile { .. }), "{err}");
        let bad_attr = r#"<mujoco><worldbody><geom type="sphere" size="-1"/></worldbody></mujoco>"#;
        let err = Model::from_xml_str(bad_attr).unwrap_err();
        match err {
            SimError::Compile { message } => assert!(!message.is_empty()),
            other => panic!("expected a compile error, got {other}"),
        }
        let unknown = r#"<mujoco><worldbody><nonsense/></worldbody></mujoco>"#;
        match Model::from_xml_str(unknown).unwrap_err() {
            SimError::Compile { message } => assert!(message.contains("nonsense"), "{message}"),
            other => panic!("expected a compile error, got {other}"),
        }
    }

    #[test]
    fn invalid_text_is_rejected_before_reaching_mujoco() {
        assert!(matches!(
            Model::from_xml_str("  \n"),
            Err(SimError::InvalidInput { .. })
        ));
        assert!(matches!(
            Model::from_xml_str("<mujoco>\0</mujoco>"),
            Err(SimError::InvalidInput { .. })
        ));
    }

    #[test]
    fn loading_works_on_a_thread_with_a_small_stack() {
        // The 2 MB mjVFS lives on the heap; a 256 KiB stack would overflow otherwise.
        let handle = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn(|| Model::from_xml_str(PENDULUM).map(|m| m.nq()))
            .unwrap();
        assert_eq!(handle.join().unwrap().unwrap(), 2);
    }

    #[test]
    fn missing_file_is_an_io_error_naming_the_path() {
        let err = Model::from_xml_file(Path::new("/nonexistent/model.xml")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/model.xml"), "{err}");
    }

    #[test]
    fn regression_a_fifo_is_refused_at_once() {
        use std::io::{Read as _, Write as _};
        use std::sync::atomic::{AtomicBool, Ordering};
        let dir = std::env::temp_dir().join(format!("graphop-sim-fifo-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("model.xml");
        let status = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(status.success());
        // A writer feeds the FIFO a valid model once a reader opens it: without the check
        // the load succeeds (and the assertion fails) instead of hanging.
        let opened = std::sync::Arc::new(AtomicBool::new(false));
        let (flag, path) = (std::sync::Arc::clone(&opened), fifo.clone());
        let writer = std::thread::spawn(move || {
            let mut w = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
            flag.store(true, Ordering::SeqCst);
            let _ = w.write_all(PENDULUM.as_bytes());
        });
        let result = Model::from_xml_file(&fifo);
        if !opened.load(Ordering::SeqCst) {
            let mut drain = Vec::new();
            std::fs::File::open(&fifo)
                .unwrap()
                .read_to_end(&mut drain)
                .unwrap();
        }
        writer.join().unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        match result {
            Err(SimError::Io { source, .. }) => {
                assert!(
                    source.to_string().contains("not a regular file"),
                    "{source}"
                );
            }
            Err(other) => panic!("unexpected {other}"),
            Ok(_) => panic!("the FIFO was read"),
        }
    }

    #[test]
    fn model_is_send_and_sync() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<Model>();
    }

    /// Parses a fixture of compiled arrays: `name v1 v2 …` per line, `#` comments.
    fn fixture(text: &str) -> std::collections::HashMap<&str, Vec<f64>> {
        text.lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(|l| {
                let mut it = l.split_whitespace();
                let key = it.next().unwrap();
                (key, it.map(|v| v.parse::<f64>().unwrap()).collect())
            })
            .collect()
    }

    pub(crate) fn canonical_xml(file: &str) -> String {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../data/models")
            .join(file);
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    fn flat<const K: usize>(rows: &[[f64; K]]) -> Vec<f64> {
        rows.iter().flatten().copied().collect()
    }

    fn assert_bits(name: &str, key: &str, got: &[f64], want: &[f64]) {
        assert_eq!(got.len(), want.len(), "{name}.{key}: length");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            // The fixture does not keep the sign of zero; every other value must match in bits.
            let same = g.to_bits() == w.to_bits() || (*g == 0.0 && *w == 0.0);
            assert!(same, "{name}.{key}[{i}]: {g:e} vs {w:e}");
        }
    }

    /// The canonical HalfCheetah rewritten in gymnasium's form: no explicit geom masses, and
    /// `settotalmass="14"` (see the comment at the top of `data/models/half_cheetah.xml`).
    pub(crate) fn gymnasium_half_cheetah_xml() -> String {
        let canonical = canonical_xml("half_cheetah.xml");
        let mut out = String::with_capacity(canonical.len());
        let mut rest = canonical.as_str();
        while let Some(at) = rest.find(" mass=\"") {
            out.push_str(&rest[..at]);
            let after = &rest[at + 7..];
            rest = &after[after.find('"').expect("unterminated mass attribute") + 1..];
        }
        out.push_str(rest);
        let patched = out.replace(
            "inertiafromgeom=\"true\"/>",
            "inertiafromgeom=\"true\" settotalmass=\"14\"/>",
        );
        assert_ne!(patched, out, "compiler element of half_cheetah.xml changed");
        patched
    }

    /// Compiled arrays of `m` under the fixture's keys.
    fn compiled_arrays(m: &Model) -> Vec<(&'static str, Vec<f64>)> {
        vec![
            ("timestep", vec![m.timestep()]),
            ("integrator", vec![f64::from(m.integrator())]),
            ("qpos0", m.qpos0().to_vec()),
            ("body_mass", m.body_mass().to_vec()),
            ("body_inertia", flat(m.body_inertia())),
            ("body_ipos", flat(m.body_ipos())),
            ("body_iquat", flat(m.body_iquat())),
            ("body_pos", flat(m.body_pos())),
            ("body_quat", flat(m.body_quat())),
            ("geom_size", flat(m.geom_size())),
            (
                "geom_bodyid",
                m.geom_bodyid().iter().map(|&b| f64::from(b)).collect(),
            ),
            ("jnt_range", flat(m.jnt_range())),
            ("dof_damping", m.dof_damping().to_vec()),
            ("dof_armature", m.dof_armature().to_vec()),
            ("actuator_gear", flat(m.actuator_gear())),
            ("actuator_ctrlrange", flat(m.actuator_ctrlrange())),
        ]
    }

    const HOPPER_FIXTURE: &str = include_str!("../tests/fixtures/compiled_hopper.txt");
    const WALKER_FIXTURE: &str = include_str!("../tests/fixtures/compiled_walker2d.txt");
    const CHEETAH_FIXTURE: &str = include_str!("../tests/fixtures/compiled_half_cheetah.txt");

    #[test]
    fn canonical_hopper_and_walker_compile_to_the_gymnasium_arrays_bit_for_bit() {
        for (file, fixture_text) in [
            ("hopper.xml", HOPPER_FIXTURE),
            ("walker2d.xml", WALKER_FIXTURE),
        ] {
            let want = fixture(fixture_text);
            let m = Model::from_xml_str(&canonical_xml(file)).unwrap();
            let arrays = compiled_arrays(&m);
            assert_eq!(arrays.len(), want.len(), "{file}: fixture keys");
            for (key, got) in &arrays {
                assert_bits(file, key, got, &want[key]);
            }
        }
    }

    #[test]
    fn gymnasium_form_cheetah_compiles_bit_for_bit_and_canonical_within_an_ulp_or_two() {
        let want = fixture(CHEETAH_FIXTURE);
        let gym = Model::from_xml_str(&gymnasium_half_cheetah_xml()).unwrap();
        for (key, got) in &compiled_arrays(&gym) {
            assert_bits("gymnasium half_cheetah", key, got, &want[key]);
        }
        // The canonical file trades settotalmass for explicit geom masses: masses stay
        // bit-identical, the inertial frames differ in the last bits.
        let canonical = Model::from_xml_str(&canonical_xml("half_cheetah.xml")).unwrap();
        for (key, got) in &compiled_arrays(&canonical) {
            let w = &want[key];
            if matches!(*key, "body_inertia" | "body_ipos" | "body_iquat") {
                for (i, (g, w)) in got.iter().zip(w).enumerate() {
                    assert!(
                        (g - w).abs() <= 1e-15 * w.abs().max(1e-3),
                        "{key}[{i}]: {g:e} vs {w:e}"
                    );
                }
            } else {
                assert_bits("half_cheetah.xml", key, got, w);
            }
        }
    }
}
