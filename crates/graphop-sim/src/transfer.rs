//! The paper's aligned pose: a state of one variant of a family carried onto another.
//!
//! Two variants of a family share their joints, so a state of one has a natural counterpart
//! on the other: every generalized coordinate keeps its displacement from its own model's
//! reference configuration (`qpos − qpos0`: the same joint angles, the root at the same
//! offset from each model's own reference height) and the velocities are copied. Variants
//! reset with the same normalized noise start exactly at counterparts of each other.
//!
//! A longer leg would then start deeper in the floor than the shorter one did, and MuJoCo's
//! contact solver would throw it out of the floor at the first step. So the root is raised
//! along its vertical slide joint until the target's deepest floor penetration is no deeper
//! than the source's (one shift suffices: raising the root moves every geom up by the same
//! amount). Copying raw `qpos` instead is not a fair transfer.

use std::sync::Arc;

use crate::data::Data;
use crate::error::SimError;
use crate::model::{JointType, Model};

/// Probe displacement used to find the vertical root coordinate.
const PROBE: f64 = 1e-3;

/// Carries states of one model onto another model of the same family ([module docs](self)).
pub struct Aligner {
    from: Data,
    to: Data,
    height: usize,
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
    /// coordinate layout), no free or ball joints (whose coordinates are not additive), and a
    /// vertical root slide joint.
    pub fn new(from: Arc<Model>, to: Arc<Model>) -> Result<Aligner, SimError> {
        check_same_joints(&from, &to)?;
        let mut to_data = Data::new(to)?;
        let height = vertical_root_coordinate(&mut to_data)?;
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
        let depth = depth_at(&mut self.to, &q, qvel);
        let lift = (depth - source_depth).max(0.0);
        q[self.height] += lift;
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
    if let Some(j) =
        (0..a.njnt()).find(|&j| matches!(a.jnt_type(j), JointType::Free | JointType::Ball))
    {
        return Err(SimError::Transfer {
            reason: format!(
                "joint {j} is a free or ball joint, whose coordinates cannot be displaced additively"
            ),
        });
    }
    Ok(())
}

/// The qpos index of the root slide joint that moves its body straight up (found by a probe
/// displacement, so no joint name or axis layout is assumed).
fn vertical_root_coordinate(data: &mut Data) -> Result<usize, SimError> {
    let model = data.model().clone();
    for j in 0..model.njnt() {
        let body = model.jnt_bodyid()[j] as usize;
        if model.jnt_type(j) != JointType::Slide || model.body_parentid()[body] != 0 {
            continue;
        }
        let adr = model.jnt_qposadr()[j] as usize;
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
            return Ok(adr);
        }
    }
    Err(SimError::Transfer {
        reason: "the model has no vertical root slide joint to lift".into(),
    })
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
        for task in Task::PLANAR {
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
            assert_eq!(
                vertical_root_coordinate(&mut d).unwrap(),
                1,
                "{task:?}: rootz"
            );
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
