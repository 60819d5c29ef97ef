//! Frames: a small quaternion toolkit (w, x, y, z order, as MuJoCo) and MuJoCo's
//! alternative orientation specifications (quat, axisangle, euler, xyaxes, zaxis).

/// A 3-vector.
pub type Vec3 = [f64; 3];
/// A unit quaternion (w, x, y, z).
pub type Quat = [f64; 4];
/// A 3×3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];

/// The identity rotation.
pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// Dot product.
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Cross product.
pub fn cross(a: Vec3, b: Vec3) -> Vec3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Euclidean norm.
pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// `a + b`.
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `a - b`.
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// `s · a`.
pub fn scale(a: Vec3, s: f64) -> Vec3 {
    [a[0] * s, a[1] * s, a[2] * s]
}

/// Hamilton product `a ⊗ b` (apply `b` first, then `a`).
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The quaternion scaled to unit norm; `None` for a (near) zero quaternion.
pub fn quat_normalize(q: Quat) -> Option<Quat> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    (n > 1e-10).then(|| [q[0] / n, q[1] / n, q[2] / n, q[3] / n])
}

/// Rotation matrix of a unit quaternion.
pub fn quat_to_mat(q: Quat) -> Mat3 {
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Unit quaternion of a rotation matrix (Shepperd's method, w ≥ 0).
pub fn mat_to_quat(m: Mat3) -> Quat {
    let tr = m[0][0] + m[1][1] + m[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let q = if q[0] < 0.0 {
        [-q[0], -q[1], -q[2], -q[3]]
    } else {
        q
    };
    quat_normalize(q).unwrap_or(IDENTITY)
}

/// Rotates `v` by the unit quaternion `q`.
pub fn rotate(q: Quat, v: Vec3) -> Vec3 {
    let m = quat_to_mat(q);
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}

/// Rotation by `angle` (radians) about the unit `axis`.
pub fn axis_angle(axis: Vec3, angle: f64) -> Quat {
    let (s, c) = (angle / 2.0).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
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
