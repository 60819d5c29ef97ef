//! The paper's aligned pose: a state of one variant of a family carried onto another.

use std::sync::Arc;

use crate::data::Data;
use crate::error::SimError;
use crate::model::{JointType, Model};

/// Probe displacement used to find the vertical root coordinate.
const PROBE: f64 = 1e-3;

/// Carries states of one model onto another model of the same family.
///
/// Two variants of a family share their joints, so a state of one has a natural counterpart
/// on the other: every generalized coordinate keeps its displacement from its own model's
/// reference configuration (`qpos − qpos0`: the same joint angles, the root at the same
/// offset from each model's own reference height) and the velocities are copied. Variants
/// reset with the same normalized noise start exactly at counterparts of each other. The
/// orientation quaternion of a free or ball joint keeps its rotation from the reference one:
/// `q_to = q0_to ⊗ q0_from⁻¹ ⊗ q` (with equal reference orientations, as between variants of
/// a family, the source's quaternion itself).
///
/// A longer leg would then start deeper in the floor than the shorter one did, and MuJoCo's
/// contact solver would throw it out of the floor at the first step. So the root is raised
/// along its vertical coordinate until the target's deepest floor penetration is no deeper
/// than the source's (one shift suffices: raising the root moves every geom up by the same
/// amount). The vertical coordinate is the root slide joint that moves the root straight up
/// (`rootz` of the planar xz robots) or the height `qpos[2]` of a free root joint (Ant). A
/// root that moves only in the horizontal plane (Swimmer: slides along x and y, a hinge about
/// z) has none: its lift is 0, and a transfer that would need one is refused (Swimmer's
/// bodies do not collide with the floor, so it never does). Copying raw `qpos` instead is
/// not a fair transfer.
pub struct Aligner {
    from: Data,
    to: Data,
    /// The qpos index that raises the root; `None` for a root without one.
    height: Option<usize>,
}

/// A transferred state.
#[derive(Debug, Clone, PartialEq)]
pub struct AlignedState {
    /// Generalized coordinates on the target model.
    pub qpos: Vec<f64>,
    /// Generalized velocities on the target model (the source's).
    pub qvel: Vec<f64>,
    /// How far the root was raised to keep the target out of the floor (≥ 0).
    pub lift: f64,
}

impl Aligner {
    /// An aligner from `from` onto `to`; the models must have the same joints (types and
    /// coordinate layout).
    pub fn new(from: Arc<Model>, to: Arc<Model>) -> Result<Aligner, SimError> {
        check_same_joints(&from, &to)?;
        let mut to_data = Data::new(to)?;
        let height = vertical_root_coordinate(&mut to_data);
        Ok(Aligner {
            from: Data::new(from)?,
            to: to_data,
            height,
        })
    }

    /// The counterpart on the target model of the source state `(qpos, qvel)`.
    pub fn align(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<AlignedState, SimError> {
        let (nq, nv) = (self.from.model().nq(), self.from.model().nv());
        if qpos.len() != nq || qvel.len() != nv || !qpos.iter().chain(qvel).all(|x| x.is_finite()) {
            return Err(SimError::Transfer {
                reason: format!(
                    "state of {} / {} finite values expected, got {} / {}",
                    nq,
                    nv,
                    qpos.len(),
                    qvel.len()
                ),
            });
        }
        let source_depth = depth_at(&mut self.from, qpos, qvel);
        let (q0_from, q0_to) = (self.from.model().qpos0(), self.to.model().qpos0());
        let mut q: Vec<f64> = (0..nq).map(|i| q0_to[i] + (qpos[i] - q0_from[i])).collect();
        for adr in quaternion_coordinates(self.from.model()) {
            let r = adr..adr + 4;
            let turned = rotated(&q0_to[r.clone()], &q0_from[r.clone()], &qpos[r.clone()]);
            q[r].copy_from_slice(&turned);
        }
        let depth = depth_at(&mut self.to, &q, qvel);
        let lift = (depth - source_depth).max(0.0);
        match self.height {
            Some(height) => q[height] += lift,
            None if lift > 0.0 => {
                return Err(SimError::Transfer {
                    reason: format!(
                        "the target penetrates the floor {lift} deeper than the source, and its \
                         root has no vertical coordinate to lift"
                    ),
                });
            }
            None => {}
        }
        Ok(AlignedState {
            qpos: q,
            qvel: qvel.to_vec(),
            lift,
        })
    }

    /// The deepest penetration of the target model at a state (0 when nothing penetrates).
    pub fn target_depth(&mut self, qpos: &[f64], qvel: &[f64]) -> f64 {
        depth_at(&mut self.to, qpos, qvel)
    }

    /// The deepest penetration of the source model at a state.
    pub fn source_depth(&mut self, qpos: &[f64], qvel: &[f64]) -> f64 {
        depth_at(&mut self.from, qpos, qvel)
    }
}

/// Deepest penetration (`max(0, −dist)` over the active contacts) at a state.
fn depth_at(data: &mut Data, qpos: &[f64], qvel: &[f64]) -> f64 {
    data.reset();
    data.qpos_mut().copy_from_slice(qpos);
    data.qvel_mut().copy_from_slice(qvel);
    data.refresh_kinematics();
    deepest_penetration(data)
}

/// Deepest penetration of the current contact list (0 when nothing penetrates).
pub fn deepest_penetration(data: &Data) -> f64 {
    data.contacts()
        .filter(|c| !c.excluded)
        .map(|c| -c.dist)
        .fold(0.0, f64::max)
}

fn check_same_joints(a: &Model, b: &Model) -> Result<(), SimError> {
    let same = a.nq() == b.nq()
        && a.nv() == b.nv()
        && a.njnt() == b.njnt()
        && a.jnt_qposadr() == b.jnt_qposadr()
        && (0..a.njnt()).all(|j| a.jnt_type(j) == b.jnt_type(j));
    if !same {
        return Err(SimError::Transfer {
            reason: "the two models do not have the same joints".into(),
        });
    }
    Ok(())
}

/// The qpos index of the first of the four quaternion coordinates of every free and ball
/// joint.
fn quaternion_coordinates(model: &Model) -> Vec<usize> {
    (0..model.njnt())
        .filter_map(|j| {
            let adr = model.jnt_qposadr()[j] as usize;
            match model.jnt_type(j) {
                JointType::Free => Some(adr + 3),
                JointType::Ball => Some(adr),
                JointType::Slide | JointType::Hinge => None,
            }
        })
        .collect()
}

/// The Hamilton product `a ⊗ b` of quaternions `(w, x, y, z)`.
fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// `q0_to ⊗ q0_from⁻¹ ⊗ q`: the source orientation `q` with its rotation from the source's
/// reference `q0_from` applied to the target's reference `q0_to`; `q` itself when the two
/// references are equal (no rounding).
fn rotated(q0_to: &[f64], q0_from: &[f64], q: &[f64]) -> [f64; 4] {
    let q: [f64; 4] = [q[0], q[1], q[2], q[3]];
    if q0_to == q0_from {
        return q;
    }
    let n = q0_from.iter().map(|x| x * x).sum::<f64>();
    let inverse = [
        q0_from[0] / n,
        -q0_from[1] / n,
        -q0_from[2] / n,
        -q0_from[3] / n,
    ];
    let to = [q0_to[0], q0_to[1], q0_to[2], q0_to[3]];
    quat_mul(to, quat_mul(inverse, q))
}

/// The qpos index that moves the root body straight up, found by a probe displacement (so no
/// joint name or axis layout is assumed): a root slide joint, or the height `qpos[adr + 2]` of
/// a free root joint. `None` when no root coordinate does (a root in the horizontal plane).
fn vertical_root_coordinate(data: &mut Data) -> Option<usize> {
    let model = data.model().clone();
    for j in 0..model.njnt() {
        let body = model.jnt_bodyid()[j] as usize;
        if model.body_parentid()[body] != 0 {
            continue;
        }
        let adr = model.jnt_qposadr()[j] as usize;
        let adr = match model.jnt_type(j) {
            JointType::Slide => adr,
            JointType::Free => adr + 2,
            JointType::Ball | JointType::Hinge => continue,
        };
        data.reset();
        data.refresh_kinematics();
        let before = data.xpos()[body];
        data.qpos_mut()[adr] += PROBE;
        data.refresh_kinematics();
        let after = data.xpos()[body];
        let moved = [
            after[0] - before[0],
            after[1] - before[1],
            after[2] - before[2],
        ];
        if (moved[2] - PROBE).abs() < 1e-12 && moved[0].abs() < 1e-12 && moved[1].abs() < 1e-12 {
            return Some(adr);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Task;

    fn canonical(task: Task) -> String {
        let name = task.name();
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../../data/models/{name}.xml"));
        std::fs::read_to_string(path).unwrap()
    }

    fn model(xml: &str) -> Arc<Model> {
        Arc::new(Model::from_xml_str(xml).unwrap())
    }

    #[test]
    fn a_model_onto_itself_is_the_identity() {
        for task in Task::ALL {
            let m = model(&canonical(task));
            let mut a = Aligner::new(m.clone(), m.clone()).unwrap();
            let qpos: Vec<f64> = m
                .qpos0()
                .iter()
                .enumerate()
                .map(|(i, q)| q + 0.01 * i as f64)
                .collect();
            let qvel = vec![0.3; m.nv()];
            let s = a.align(&qpos, &qvel).unwrap();
            assert_eq!(s.qpos, qpos, "{task:?}");
            assert_eq!(s.qvel, qvel);
            assert_eq!(s.lift, 0.0);
        }
    }

    #[test]
    fn the_vertical_root_coordinate_is_found() {
        for task in Task::PLANAR {
            let mut d = Data::new(model(&canonical(task))).unwrap();
            assert_eq!(vertical_root_coordinate(&mut d), Some(1), "{task:?}: rootz");
        }
        let mut ant = Data::new(model(&canonical(Task::Ant))).unwrap();
        assert_eq!(
            vertical_root_coordinate(&mut ant),
            Some(2),
            "the free root's z"
        );
        let mut swimmer = Data::new(model(&canonical(Task::Swimmer))).unwrap();
        assert_eq!(
            vertical_root_coordinate(&mut swimmer),
            None,
            "x, y, hinge z"
        );
    }

    #[test]
    fn a_lowered_free_root_is_lifted_out_of_the_floor() {
        // The Ant's torso sphere (radius 0.25) placed at height 0.1: 0.15 into the floor.
        let xml = canonical(Task::Ant);
        let lowered = xml.replacen("pos=\"0 0 0.75\"", "pos=\"0 0 0.1\"", 1);
        assert_ne!(xml, lowered, "the torso position is in the file");
        let (from, to) = (model(&xml), model(&lowered));
        let mut a = Aligner::new(from.clone(), to.clone()).unwrap();
        let qpos = from.qpos0().to_vec();
        let qvel = vec![0.1; from.nv()];
        let s = a.align(&qpos, &qvel).unwrap();
        assert!((s.lift - 0.15).abs() < 1e-6, "lift {}", s.lift);
        assert_eq!(s.qpos[2], to.qpos0()[2] + s.lift);
        assert_eq!(s.qpos[..2], qpos[..2]);
        assert_eq!(s.qpos[3..], qpos[3..], "orientation and joint angles");
        assert_eq!(s.qvel, qvel);
        assert!(a.target_depth(&s.qpos, &s.qvel) <= 1e-9);
    }

    #[test]
    fn a_horizontal_root_is_not_lifted() {
        // A Swimmer with a longer middle segment: the state carries over, no lift.
        let xml = canonical(Task::Swimmer);
        let longer = xml.replacen("fromto=\"0 0 0 -1 0 0\"", "fromto=\"0 0 0 -1.3 0 0\"", 1);
        assert_ne!(xml, longer);
        let (from, to) = (model(&xml), model(&longer));
        let mut a = Aligner::new(from.clone(), to.clone()).unwrap();
        let qpos: Vec<f64> = (0..from.nq()).map(|i| 0.05 * i as f64).collect();
        let qvel = vec![0.2; from.nv()];
        let s = a.align(&qpos, &qvel).unwrap();
        assert_eq!(s.lift, 0.0);
        assert_eq!(s.qpos, qpos);
        // The same swimmer made to collide and sunk into the floor cannot be lifted.
        let colliding = xml.replace(
            "conaffinity=\"0\" condim=\"1\" contype=\"0\"",
            "condim=\"1\"",
        );
        let sunk = colliding.replacen(
            "<body name=\"torso\" pos=\"0 0 0\">",
            "<body name=\"torso\" pos=\"0 0 -0.05\">",
            1,
        );
        assert_ne!(colliding, sunk);
        let mut a = Aligner::new(model(&colliding), model(&sunk)).unwrap();
        let err = a.align(&vec![0.0; from.nq()], &qvel).unwrap_err();
        assert!(err.to_string().contains("no vertical coordinate"), "{err}");
    }

    #[test]
    fn orientations_keep_their_rotation_from_the_reference() {
        let h = 0.5f64.sqrt();
        let (identity, about_z, about_x) =
            ([1.0, 0.0, 0.0, 0.0], [h, 0.0, 0.0, h], [h, h, 0.0, 0.0]);
        assert_eq!(rotated(&about_z, &about_z, &about_x), about_x);
        assert_eq!(
            rotated(&about_z, &identity, &about_x),
            quat_mul(about_z, about_x)
        );
        let back = rotated(&identity, &about_z, &about_z);
        for (b, i) in back.iter().zip(identity) {
            assert!((b - i).abs() < 1e-15, "{back:?}");
        }
    }

    #[test]
    fn a_lowered_target_is_lifted_out_of_the_floor() {
        // The same hopper with its torso 0.2 lower in the file: the reference pose is 0.2
        // deeper, so the transferred start must be raised by the extra depth.
        let xml = canonical(Task::Hopper);
        let lowered = xml.replacen("pos=\"0 0 1.25\"", "pos=\"0 0 1.05\"", 1);
        assert_ne!(xml, lowered, "the torso position is in the file");
        let (from, to) = (model(&xml), model(&lowered));
        let mut a = Aligner::new(from.clone(), to).unwrap();
        let qpos = from.qpos0().to_vec();
        let qvel = vec![0.0; from.nv()];
        let s = a.align(&qpos, &qvel).unwrap();
        assert!(s.lift > 0.1, "lift {}", s.lift);
        let depth = a.target_depth(&s.qpos, &s.qvel);
        assert!(
            depth <= a.source_depth(&qpos, &qvel) + 1e-9,
            "depth {depth}"
        );
    }

    #[test]
    fn mismatched_models_are_refused() {
        let err = Aligner::new(
            model(&canonical(Task::Hopper)),
            model(&canonical(Task::Walker2d)),
        );
        assert!(matches!(err, Err(SimError::Transfer { .. })));
    }
}
