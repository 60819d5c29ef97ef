//! Masses and inertias exactly as MuJoCo compiles them (`inertiafromgeom`): geom volume and
//! mass (explicit `mass` or density × volume), geom inertia about its center (MuJoCo's
//! formulas, including its capsule formula), and body inertia combined over the body's geoms
//! with the parallel-axis theorem, rotated frames and principal axes by eigen-decomposition.
//! A body with a single geom takes the geom's frame and moments unchanged, as MuJoCo does.

use std::f64::consts::PI;

use crate::error::{Location, MjcfError};
use crate::frame::{self, Mat3, Quat, Vec3};
use crate::resolve::{InertiaSpec, ResolvedGeom, ResolvedModel};
use crate::value::{GeomType, TriBool};

/// Mass properties of a body in its own frame (MuJoCo's `body_mass`, `body_ipos`,
/// `body_iquat`, `body_inertia`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// Mass.
    pub mass: f64,
    /// Center of mass in the body frame.
    pub ipos: Vec3,
    /// Orientation of the principal-axes frame in the body frame.
    pub iquat: Quat,
    /// Principal moments of inertia about the center of mass.
    pub inertia: [f64; 3],
}

impl MassProperties {
    /// A massless body.
    pub const ZERO: Self = Self {
        mass: 0.0,
        ipos: [0.0; 3],
        iquat: frame::IDENTITY,
        inertia: [0.0; 3],
    };
}

fn unsupported(geom: &ResolvedGeom) -> MjcfError {
    MjcfError::Unsupported {
        at: Location::new(&geom.span, &geom.path),
        message: format!("mass of a {} geom", geom.kind.keyword()),
    }
}

/// Volume of a primitive geom (MuJoCo's formulas; capsule = cylinder + sphere).
pub fn geom_volume(geom: &ResolvedGeom) -> Result<f64, MjcfError> {
    let s = geom.size;
    Ok(match geom.kind {
        GeomType::Sphere => 4.0 * PI * s[0] * s[0] * s[0] / 3.0,
        GeomType::Capsule => PI * (s[0] * s[0] * 2.0 * s[1] + 4.0 * s[0] * s[0] * s[0] / 3.0),
        GeomType::Cylinder => PI * s[0] * s[0] * 2.0 * s[1],
        GeomType::Ellipsoid => 4.0 * PI * s[0] * s[1] * s[2] / 3.0,
        GeomType::Box => 8.0 * s[0] * s[1] * s[2],
        GeomType::Plane | GeomType::Hfield | GeomType::Mesh | GeomType::Sdf => {
            return Err(unsupported(geom));
        }
    })
}

/// The geom's mass: explicit `mass`, else density × volume.
pub fn geom_mass(geom: &ResolvedGeom) -> Result<f64, MjcfError> {
    let volume = geom_volume(geom)?;
    let mass = geom.mass.unwrap_or(geom.density * volume);
    check_geom(geom, mass, None)?;
    Ok(mass)
}

/// The geom's density as MuJoCo uses it for the inertia (mass / volume when the mass is
/// explicit).
fn effective_density(geom: &ResolvedGeom) -> Result<f64, MjcfError> {
    let volume = geom_volume(geom)?;
    Ok(match geom.mass {
        Some(m) if volume > 0.0 => m / volume,
        Some(_) => 0.0,
        None => geom.density,
    })
}

/// Mass and principal moments of a geom about its center, in the geom frame.
pub fn geom_inertia(geom: &ResolvedGeom) -> Result<(f64, [f64; 3]), MjcfError> {
    let d = effective_density(geom)?;
    let s = geom.size;
    let mass = geom_mass(geom)?;
    let i = match geom.kind {
        GeomType::Sphere => {
            let v = 2.0 * mass * s[0] * s[0] / 5.0;
            [v, v, v]
        }
        GeomType::Capsule => {
            let (r, h) = (s[0], 2.0 * s[1]);
            let ms = d * 4.0 * PI * r * r * r / 3.0;
            let mc = d * PI * r * r * h;
            let ixx = mc * (3.0 * r * r + h * h) / 12.0
                + ms * (2.0 * r * r / 5.0 + h * h / 4.0 + 3.0 * h * r / 8.0);
            let izz = mc * r * r / 2.0 + ms * 2.0 * r * r / 5.0;
            [ixx, ixx, izz]
        }
        GeomType::Cylinder => {
            let (r, h) = (s[0], 2.0 * s[1]);
            let ixx = mass * (3.0 * r * r + h * h) / 12.0;
            [ixx, ixx, mass * r * r / 2.0]
        }
        GeomType::Ellipsoid => [
            mass * (s[1] * s[1] + s[2] * s[2]) / 5.0,
            mass * (s[0] * s[0] + s[2] * s[2]) / 5.0,
            mass * (s[0] * s[0] + s[1] * s[1]) / 5.0,
        ],
        GeomType::Box => [
            mass * (s[1] * s[1] + s[2] * s[2]) / 3.0,
            mass * (s[0] * s[0] + s[2] * s[2]) / 3.0,
            mass * (s[0] * s[0] + s[1] * s[1]) / 3.0,
        ],
        GeomType::Plane | GeomType::Hfield | GeomType::Mesh | GeomType::Sdf => {
            return Err(unsupported(geom));
        }
    };
    check_geom(geom, mass, Some(i))?;
    Ok((mass, i))
}

/// Refuses a geom whose mass or moments are not finite or negative (e.g. `size="1e200
/// 0.2"`, whose volume overflows), naming the attribute responsible.
fn check_geom(geom: &ResolvedGeom, mass: f64, moments: Option<[f64; 3]>) -> Result<(), MjcfError> {
    let fine = |x: f64| x.is_finite() && x >= 0.0;
    if fine(mass) && moments.is_none_or(|m| m.into_iter().all(fine)) {
        return Ok(());
    }
    let volume = geom_volume(geom)?;
    let field = if !volume.is_finite() {
        "size"
    } else if geom.mass.is_some() {
        "mass"
    } else {
        "density"
    };
    Err(MjcfError::Unphysical {
        at: Location::new(&geom.span, &geom.path),
        field: field.to_string(),
        message: format!(
            "geom mass {mass:e}{} must be finite and >= 0 (size {:?}, volume {volume:e})",
            moments.map_or_else(String::new, |m| format!(" and moments of inertia {m:?}")),
            geom.size
        ),
    })
}

/// Refuses compiled body mass properties that are not finite (sums and parallel-axis
/// shifts of finite geoms can still overflow) or have a negative mass or moment.
fn check_body(body: &crate::resolve::ResolvedBody, p: &MassProperties) -> Result<(), MjcfError> {
    let finite = p.mass.is_finite()
        && p.ipos.iter().all(|x| x.is_finite())
        && p.iquat.iter().all(|x| x.is_finite())
        && p.inertia.iter().all(|x| x.is_finite());
    if finite && p.mass >= 0.0 && p.inertia.iter().all(|&x| x >= 0.0) {
        return Ok(());
    }
    let field = if body.inertial.is_some() {
        "inertial"
    } else {
        "pos"
    };
    Err(MjcfError::Unphysical {
        at: Location::new(&body.span, &body.path),
        field: field.to_string(),
        message: format!(
            "body mass {:e}, center of mass {:?} and principal moments {:?} must be finite \
             and >= 0",
            p.mass, p.ipos, p.inertia
        ),
    })
}

/// Eigen-decomposition of a symmetric 3×3 matrix (nalgebra's `SymmetricEigen`) in MuJoCo's
/// convention: eigenvalues in decreasing order and the eigenvectors as the columns of a
/// proper rotation (`det = +1`), so that `a = V · diag(λ) · Vᵀ`.
pub fn symmetric_eigen(a: Mat3) -> ([f64; 3], Mat3) {
    let eigen = nalgebra::SymmetricEigen::new(frame::matrix(a));
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| eigen.eigenvalues[j].total_cmp(&eigen.eigenvalues[i]));
    let values = order.map(|k| eigen.eigenvalues[k]);
    let mut vectors = nalgebra::Matrix3::from_fn(|row, col| eigen.eigenvectors[(row, order[col])]);
    if vectors.determinant() < 0.0 {
        vectors.column_mut(2).neg_mut();
    }
    (values, frame::rows(&vectors))
}

fn combine(parts: &[(f64, Vec3, Quat, [f64; 3])]) -> MassProperties {
    match parts {
        [] => MassProperties::ZERO,
        [(mass, pos, quat, inertia)] => MassProperties {
            mass: *mass,
            ipos: *pos,
            iquat: *quat,
            inertia: *inertia,
        },
        _ => {
            let mass: f64 = parts.iter().map(|p| p.0).sum();
            if mass <= 0.0 {
                return MassProperties::ZERO;
            }
            let mut com = [0.0; 3];
            for (m, p, _, _) in parts {
                com = frame::add(com, frame::scale(*p, *m));
            }
            let com = frame::scale(com, 1.0 / mass);
            let mut full = [[0.0; 3]; 3];
            for (m, p, q, i) in parts {
                let r = frame::quat_to_mat(*q);
                let d = frame::sub(*p, com);
                let dd = frame::dot(d, d);
                for (a, row) in full.iter_mut().enumerate() {
                    for (b, cell) in row.iter_mut().enumerate() {
                        let rot: f64 = (0..3).map(|k| r[a][k] * i[k] * r[b][k]).sum();
                        let shift = m * (if a == b { dd } else { 0.0 } - d[a] * d[b]);
                        *cell += rot + shift;
                    }
                }
            }
            let (values, vectors) = symmetric_eigen(full);
            MassProperties {
                mass,
                ipos: com,
                iquat: frame::mat_to_quat(vectors),
                inertia: values,
            }
        }
    }
}

/// Mass properties of every body (MuJoCo order), as MuJoCo compiles them, including
/// `inertiafromgeom`, explicit `<inertial>` elements and `settotalmass`.
pub fn body_mass_properties(model: &ResolvedModel) -> Result<Vec<MassProperties>, MjcfError> {
    let [lo, hi] = model.inertia_group_range;
    let mut out = Vec::with_capacity(model.bodies.len());
    for body in &model.bodies {
        let use_geoms = match model.inertia_from_geom {
            TriBool::True => true,
            TriBool::False => false,
            TriBool::Auto => body.inertial.is_none(),
        };
        let props = if use_geoms {
            let mut parts = Vec::with_capacity(body.geoms.len());
            for g in body.geoms.iter().filter(|g| g.group >= lo && g.group <= hi) {
                let (m, i) = geom_inertia(g)?;
                parts.push((m, g.pos, g.quat, i));
            }
            combine(&parts)
        } else {
            match &body.inertial {
                None => MassProperties::ZERO,
                Some(inr) => match inr.inertia {
                    InertiaSpec::Diagonal(d) => MassProperties {
                        mass: inr.mass,
                        ipos: inr.pos,
                        iquat: inr.quat,
                        inertia: d,
                    },
                    InertiaSpec::Full(f) => {
                        let m = [[f[0], f[3], f[4]], [f[3], f[1], f[5]], [f[4], f[5], f[2]]];
                        let (values, vectors) = symmetric_eigen(m);
                        MassProperties {
                            mass: inr.mass,
                            ipos: inr.pos,
                            iquat: frame::quat_mul(inr.quat, frame::mat_to_quat(vectors)),
                            inertia: values,
                        }
                    }
                },
            }
        };
        out.push(props);
    }
    if let Some(total) = model.settotalmass {
        let current: f64 = out.iter().map(|p| p.mass).sum();
        if total > 0.0 && current > 0.0 {
            let s = total / current;
            for p in &mut out {
                p.mass *= s;
                p.inertia = frame::scale(p.inertia, s);
            }
        }
    }
    for (body, p) in model.bodies.iter().zip(&out) {
        check_body(body, p)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tree::Mjcf;

    fn props(body: &str) -> MassProperties {
        let text = format!("<mujoco><worldbody><body>{body}</body></worldbody></mujoco>");
        let model = Mjcf::parse_str(&text).unwrap().resolve().unwrap();
        body_mass_properties(&model).unwrap()[0]
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    // Reference numbers: MuJoCo (python 2.3.7, same compiled arrays as 2.2.2).
    #[test]
    fn primitives_match_mujoco() {
        let c = props(r#"<geom type="capsule" size="0.05 0.2"/>"#);
        assert!(rel(c.mass, 3.665191429188093) < 1e-14);
        assert!(rel(c.inertia[0], 0.06924593807287505) < 1e-14);
        assert!(rel(c.inertia[2], 0.004450589592585542) < 1e-14);
        let y = props(r#"<geom type="cylinder" size="0.05 0.2"/>"#);
        assert!(rel(y.mass, 3.1415926535897936) < 1e-14);
        assert!(rel(y.inertia[0], 0.04385139745635755) < 1e-14);
        let e = props(r#"<geom type="ellipsoid" size="0.05 0.1 0.3"/>"#);
        assert!(rel(e.inertia[1], 0.11623892818282236) < 1e-14);
        let b = props(r#"<geom type="box" size="0.3 0.1 0.05"/>"#);
        assert_eq!(b.mass, 12.0);
        assert!(
            rel(b.inertia[1], 0.36999999999999994) < 1e-14,
            "single geom keeps geom order"
        );
        let s = props(r#"<geom type="sphere" size="0.07"/>"#);
        assert!(rel(s.inertia[0], 0.002816039878873797) < 1e-14);
    }

    #[test]
    fn several_geoms_combine_with_parallel_axes_and_sorted_principal_moments() {
        let two = props(
            r#"<geom type="box" size="0.3 0.1 0.05"/><geom type="box" size="0.3 0.1 0.05" pos="0 0 0.01"/>"#,
        );
        assert_eq!(two.mass, 24.0);
        for (got, want) in two.inertia.iter().zip([0.8, 0.7406, 0.1006]) {
            assert!(rel(*got, want) < 1e-12, "{got} vs {want}");
        }
        assert!((two.ipos[2] - 0.005).abs() < 1e-15);
        let explicit = props(
            r#"<geom type="sphere" size="0.1" mass="2"/><geom type="box" size="0.3 0.1 0.05" mass="0"/>"#,
        );
        assert_eq!(explicit.mass, 2.0);
        assert!(rel(explicit.inertia[0], 0.008) < 1e-12);
    }

    #[test]
    fn eigen_decomposition_reconstructs_the_matrix() {
        let a = [[2.0, 0.3, -0.1], [0.3, 1.5, 0.2], [-0.1, 0.2, 0.7]];
        let (w, v) = symmetric_eigen(a);
        assert!(w[0] >= w[1] && w[1] >= w[2]);
        for r in 0..3 {
            for c in 0..3 {
                let back: f64 = (0..3).map(|k| v[r][k] * w[k] * v[c][k]).sum();
                assert!((back - a[r][c]).abs() < 1e-13);
            }
        }
    }
}
