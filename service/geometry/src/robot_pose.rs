//! Robot poses in the notations robot controllers give them, turned into one rigid transform
//! (flange in base, mm): a 4×4 matrix, ABB's quaternion, KUKA's A B C, Fanuc's W P R, Universal
//! Robots' rotation vector. Owns the conversions and their checks (pure); the vendors differ only
//! in how R is written, so this is the one place that knows.

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};

use super::Rigid;

/// How a pose's rotation is written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rotation {
    /// A 3 × 3 rotation matrix (from a 4 × 4 pose).
    Matrix(Matrix3<f64>),
    /// ABB: a unit quaternion w, x, y, z.
    QuatWxyz([f64; 4]),
    /// KUKA: A, B, C in degrees, R = Rz(A)·Ry(B)·Rx(C).
    AbcDeg([f64; 3]),
    /// Fanuc: W, P, R in degrees, R = Rz(R)·Ry(P)·Rx(W).
    WprDeg([f64; 3]),
    /// Universal Robots: a rotation vector (axis × angle), radians.
    RotVec([f64; 3]),
}

/// How far a given matrix may be from a rotation (‖RᵀR − I‖, |det − 1|), and a quaternion's
/// norm from 1: controllers print 6 to 9 digits.
const TOLERANCE: f64 = 1e-4;

/// The rotation matrix of `rotation`, or why it is not a rotation.
pub fn rotation_matrix(rotation: &Rotation) -> Result<Matrix3<f64>, String> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    match rotation {
        Rotation::Matrix(r) => {
            if !finite(r.as_slice()) {
                return Err("the matrix holds a number that is not finite".into());
            }
            let off = (r.transpose() * r - Matrix3::identity()).norm();
            let det = r.determinant();
            if off > TOLERANCE || (det - 1.0).abs() > TOLERANCE {
                return Err(format!(
                    "the matrix's 3 × 3 part is not a rotation (‖RᵀR − I‖ = {off:.2e}, det = {det:.6}); give the flange pose as the controller reports it"
                ));
            }
            Ok(orthonormal(r))
        }
        Rotation::QuatWxyz(q) => {
            if !finite(q) {
                return Err("the quaternion holds a number that is not finite".into());
            }
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            if (n - 1.0).abs() > TOLERANCE {
                return Err(format!(
                    "the quaternion [w, x, y, z] has norm {n:.6}, not 1; give it as the controller reports it (w first)"
                ));
            }
            let uq =
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]));
            Ok(*uq.to_rotation_matrix().matrix())
        }
        Rotation::AbcDeg([a, b, c]) => {
            if !finite(&[*a, *b, *c]) {
                return Err("A, B, C must be finite degrees".into());
            }
            Ok(rz_ry_rx(*a, *b, *c))
        }
        Rotation::WprDeg([w, p, r]) => {
            if !finite(&[*w, *p, *r]) {
                return Err("W, P, R must be finite degrees".into());
            }
            Ok(rz_ry_rx(*r, *p, *w))
        }
        Rotation::RotVec(v) => {
            if !finite(v) {
                return Err("the rotation vector must be finite radians".into());
            }
            let v = Vector3::from(*v);
            if v.norm() > 4.0 * std::f64::consts::PI {
                return Err(format!(
                    "the rotation vector is {:.3} rad long; Universal Robots give it in radians (at most π)",
                    v.norm()
                ));
            }
            Ok(*Rotation3::new(v).matrix())
        }
    }
}

/// The flange pose in the base frame, x_base = R·x_flange + t, with `t` already in mm.
pub fn flange_in_base(rotation: &Rotation, t_mm: [f64; 3]) -> Result<Rigid, String> {
    if t_mm.iter().any(|v| !v.is_finite()) {
        return Err("the position must be finite".into());
    }
    Ok(Rigid::new(rotation_matrix(rotation)?, Vector3::from(t_mm)))
}

/// R = Rz(z°)·Ry(y°)·Rx(x°).
fn rz_ry_rx(z: f64, y: f64, x: f64) -> Matrix3<f64> {
    let r = |axis: Vector3<f64>, deg: f64| {
        *Rotation3::from_axis_angle(&Unit::new_normalize(axis), deg.to_radians()).matrix()
    };
    r(Vector3::z(), z) * r(Vector3::y(), y) * r(Vector3::x(), x)
}

/// The nearest rotation to an almost-orthonormal matrix (SVD).
fn orthonormal(r: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = r.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => u * v_t,
        _ => *r,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One rotation written every way a controller writes it gives one matrix.
    #[test]
    fn every_notation_of_one_rotation_gives_the_same_matrix() {
        let truth: Matrix3<f64> = *Rotation3::from_euler_angles(0.3, -0.7, 1.9).matrix();
        let uq = UnitQuaternion::from_matrix(&truth);
        let q = [uq.w, uq.i, uq.j, uq.k];
        let rv = Rotation3::from_matrix(&truth).scaled_axis();
        // Z-Y-X angles of the truth: R = Rz(a)·Ry(b)·Rx(c).
        let b = (-truth[(2, 0)]).asin();
        let a = truth[(1, 0)].atan2(truth[(0, 0)]);
        let c = truth[(2, 1)].atan2(truth[(2, 2)]);
        let (a, b, c) = (a.to_degrees(), b.to_degrees(), c.to_degrees());
        for rotation in [
            Rotation::Matrix(truth),
            Rotation::QuatWxyz(q),
            Rotation::AbcDeg([a, b, c]),
            Rotation::WprDeg([c, b, a]),
            Rotation::RotVec([rv.x, rv.y, rv.z]),
        ] {
            let r = rotation_matrix(&rotation).unwrap();
            assert!((r - truth).norm() < 1e-9, "{rotation:?}");
        }
    }

    #[test]
    fn what_is_not_a_rotation_is_refused_with_what_is_wrong() {
        let mut skew = Matrix3::identity();
        skew[(0, 1)] = 0.1;
        assert!(rotation_matrix(&Rotation::Matrix(skew))
            .unwrap_err()
            .contains("not a rotation"));
        let mirror = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
        assert!(rotation_matrix(&Rotation::Matrix(mirror)).is_err());
        assert!(rotation_matrix(&Rotation::QuatWxyz([1.0, 0.2, 0.0, 0.0]))
            .unwrap_err()
            .contains("norm"));
        assert!(rotation_matrix(&Rotation::RotVec([90.0, 0.0, 0.0]))
            .unwrap_err()
            .contains("radians"));
        assert!(flange_in_base(&Rotation::AbcDeg([0.0; 3]), [f64::NAN, 0.0, 0.0]).is_err());
    }
}
