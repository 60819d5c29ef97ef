//! Frames: MuJoCo's alternative orientation specifications (quat, axisangle, euler, xyaxes,
//! zaxis) on nalgebra's vectors, quaternions and rotation matrices.
//!
//! Values are stored as plain arrays, as MJCF writes them (quaternions in MuJoCo's
//! `w, x, y, z` order); the arithmetic is nalgebra's. Only MuJoCo's own conventions are
//! written here: `z2quat`'s half-turn for −z, the Euler sequences, and `w ≥ 0`.

use nalgebra::{Matrix3, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};

/// A 3-vector.
pub type Vec3 = [f64; 3];
/// A unit quaternion (w, x, y, z).
pub type Quat = [f64; 4];
/// A 3×3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// The identity rotation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// The array as a nalgebra vector.
pub(crate) fn vector(a: Vec3) -> Vector3<f64> {
    Vector3::from(a)
}

/// The row-major array as a nalgebra matrix.
pub(crate) fn matrix(m: Mat3) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| m[i][j])
}

/// The nalgebra matrix as a row-major array.
pub(crate) fn rows(m: &Matrix3<f64>) -> Mat3 {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// The `w, x, y, z` array as a unit quaternion (not renormalized).
fn unit(q: Quat) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// The quaternion as a `w, x, y, z` array.
fn wxyz(q: &Quaternion<f64>) -> Quat {
    [q.w, q.i, q.j, q.k]
}

/// Dot product `a · b`.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    vector(a).dot(&vector(b))
}

/// Cross product `a × b`.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    vector(a).cross(&vector(b)).into()
}

/// Euclidean norm `‖a‖`.
pub fn norm(a: Vec3) -> f64 {
    vector(a).norm()
}

/// `a + b`.
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    (vector(a) + vector(b)).into()
}

/// `a - b`.
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    (vector(a) - vector(b)).into()
}

/// `s · a`.
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    (vector(a) * s).into()
}

/// Hamilton product `a ⊗ b` (apply `b` first, then `a`).
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    wxyz(&(unit(a).into_inner() * unit(b).into_inner()))
}

/// The quaternion scaled to unit norm; `None` for a (near) zero quaternion.
pub fn quat_normalize(q: Quat) -> Option<Quat> {
    let q = Quaternion::new(q[0], q[1], q[2], q[3]);
    (q.norm() > 1e-10).then(|| wxyz(&q.normalize()))
}

/// Rotation matrix of a unit quaternion.
pub fn quat_to_mat(q: Quat) -> Mat3 {
    rows(unit(q).to_rotation_matrix().matrix())
}

/// Unit quaternion of a rotation matrix, with MuJoCo's sign convention `w ≥ 0`.
pub fn mat_to_quat(m: Mat3) -> Quat {
    let r = Rotation3::from_matrix_unchecked(matrix(m));
    let q = UnitQuaternion::from_rotation_matrix(&r).into_inner();
    let q = if q.w < 0.0 { -q } else { q };
    quat_normalize(wxyz(&q)).unwrap_or(IDENTITY)
}

/// Rotates `v` by the unit quaternion `q`.
pub fn rotate(q: Quat, v: Vec3) -> Vec3 {
    unit(q).transform_vector(&vector(v)).into()
}

/// Rotation by `angle` (radians) about the unit `axis`.
pub fn axis_angle(axis: Vec3, angle: f64) -> Quat {
    let axis = Unit::new_unchecked(vector(axis));
    wxyz(UnitQuaternion::from_axis_angle(&axis, angle).quaternion())
}

/// The minimal rotation taking +z onto the direction of `v` (MuJoCo's `z2quat`: a
/// half-turn about x for −z).
pub fn z_to_vec(v: Vec3) -> Quat {
    let axis = cross([0.0, 0.0, 1.0], v);
    let s = norm(axis);
    let axis = if s < 1e-10 {
        [1.0, 0.0, 0.0]
    } else {
        scale(axis, 1.0 / s)
    };
    let angle = s.atan2(v[2]);
    axis_angle(axis, angle)
}

/// One of MuJoCo's orientation specifications, angles already in radians.
#[derive(Debug, Clone, PartialEq)]
pub enum Orientation {
    /// A quaternion (normalized on use).
    Quat(Quat),
    /// Axis (normalized on use) and angle.
    AxisAngle(Vec3, f64),
    /// Euler angles with the sequence, e.g. `xyz` (lowercase: rotating axes, uppercase:
    /// fixed axes).
    Euler(Vec3, String),
    /// The frame's x and y axes (y is orthogonalized against x).
    XyAxes(Vec3, Vec3),
    /// The frame's z axis (minimal rotation from +z).
    ZAxis(Vec3),
}

impl Orientation {
    /// The unit quaternion of this orientation; `Err` names the degenerate input.
    pub fn to_quat(&self) -> Result<Quat, String> {
        match self {
            Self::Quat(q) => quat_normalize(*q).ok_or_else(|| "zero quaternion".to_string()),
            Self::AxisAngle(axis, angle) => {
                let n = norm(*axis);
                if n < 1e-10 {
                    return Err("zero rotation axis".to_string());
                }
                Ok(axis_angle(scale(*axis, 1.0 / n), *angle))
            }
            Self::Euler(angles, seq) => {
                let chars: Vec<char> = seq.chars().collect();
                if chars.len() != 3 {
                    return Err(format!("euler sequence `{seq}` must have 3 axes"));
                }
                let mut q = IDENTITY;
                for (ch, angle) in chars.iter().zip(angles) {
                    let axis = match ch.to_ascii_lowercase() {
                        'x' => [1.0, 0.0, 0.0],
                        'y' => [0.0, 1.0, 0.0],
                        'z' => [0.0, 0.0, 1.0],
                        _ => {
                            return Err(format!(
                                "euler sequence `{seq}` has an axis other than x, y, z"
                            ));
                        }
                    };
                    let r = axis_angle(axis, *angle);
                    q = if ch.is_ascii_lowercase() {
                        quat_mul(q, r)
                    } else {
                        quat_mul(r, q)
                    };
                }
                quat_normalize(q).ok_or_else(|| "degenerate euler rotation".to_string())
            }
            Self::XyAxes(x, y) => {
                let nx = norm(*x);
                if nx < 1e-10 {
                    return Err("zero x axis".to_string());
                }
                let x = scale(*x, 1.0 / nx);
                let y = sub(*y, scale(x, dot(x, *y)));
                let ny = norm(y);
                if ny < 1e-10 {
                    return Err("y axis parallel to x axis".to_string());
                }
                let y = scale(y, 1.0 / ny);
                let z = cross(x, y);
                Ok(mat_to_quat([
                    [x[0], y[0], z[0]],
                    [x[1], y[1], z[1]],
                    [x[2], y[2], z[2]],
                ]))
            }
            Self::ZAxis(z) => {
                let n = norm(*z);
                if n < 1e-10 {
                    return Err("zero z axis".to_string());
                }
                Ok(z_to_vec(scale(*z, 1.0 / n)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    #[test]
    fn rotations_agree_across_specifications() {
        let half = std::f64::consts::FRAC_PI_2;
        let a = Orientation::AxisAngle([0.0, 1.0, 0.0], -half)
            .to_quat()
            .unwrap();
        let e = Orientation::Euler([0.0, -half, 0.0], "xyz".to_string())
            .to_quat()
            .unwrap();
        let z = Orientation::ZAxis([-1.0, 0.0, 0.0]).to_quat().unwrap();
        assert!(close(&a, &e));
        assert!(close(&a, &z));
        assert!(close(&rotate(a, [0.0, 0.0, 1.0]), &[-1.0, 0.0, 0.0]));
        let xy = Orientation::XyAxes([0.0, 0.0, 1.0], [0.0, 1.0, 0.0])
            .to_quat()
            .unwrap();
        assert!(close(&xy, &a));
        assert!(close(&mat_to_quat(quat_to_mat(a)), &a));
        let flip = z_to_vec([0.0, 0.0, -1.0]);
        assert!(close(&rotate(flip, [0.0, 0.0, 1.0]), &[0.0, 0.0, -1.0]));
        assert!(Orientation::Quat([0.0; 4]).to_quat().is_err());
    }
}
