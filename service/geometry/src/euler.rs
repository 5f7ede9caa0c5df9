//! Euler angles of the PAW paper (eq. 8): R = Rz(φ) · Ry(θ) · Rx(ψ), both solutions (eq. 32).
//! Owns the decomposition, the gimbal-lock case included; angles in degrees, pure maths.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// (ψ, θ, φ) in degrees: rotation about x, then y, then z (R = Rz(φ) Ry(θ) Rx(ψ)).
pub type Euler = [f64; 3];

/// Both (ψ, θ, φ) solutions of R = Rz(φ) Ry(θ) Rx(ψ). At gimbal lock (θ = ±90°) only ψ ∓ φ
/// is defined: φ is set to 0 and both entries hold the same angles.
pub fn zyx_both(r: &Matrix3<f64>) -> [Euler; 2] {
    let s = (-r[(2, 0)]).clamp(-1.0, 1.0);
    if (1.0 - s.abs()) < 1e-12 {
        let theta = s.asin();
        // R = Rz(φ) Ry(±90°) Rx(ψ): only ψ − φ (θ = +90°) or ψ + φ (θ = −90°) shows.
        let psi = if s > 0.0 {
            r[(0, 1)].atan2(r[(0, 2)])
        } else {
            (-r[(0, 1)]).atan2(-r[(0, 2)])
        };
        let e = [psi.to_degrees(), theta.to_degrees(), 0.0];
        return [e, e];
    }
    let t1 = s.asin();
    let t2 = std::f64::consts::PI - t1;
    let solve = |theta: f64| {
        let c = theta.cos();
        let psi = (r[(2, 1)] / c).atan2(r[(2, 2)] / c);
        let phi = (r[(1, 0)] / c).atan2(r[(0, 0)] / c);
        [psi.to_degrees(), wrap(theta.to_degrees()), phi.to_degrees()]
    };
    [solve(t1), solve(t2)]
}

fn wrap(deg: f64) -> f64 {
    let mut d = deg % 360.0;
    if d > 180.0 {
        d -= 360.0;
    }
    if d <= -180.0 {
        d += 360.0;
    }
    d
}

/// The rotation of (ψ, θ, φ) degrees.
pub fn from_zyx(e: Euler) -> Matrix3<f64> {
    let [psi, theta, phi] = e.map(f64::to_radians);
    *(Rotation3::from_axis_angle(&Vector3::z_axis(), phi)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), theta)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), psi))
    .matrix()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paw_papers_angles_come_from_the_transpose_of_r_cw() {
        let r_cw = Matrix3::new(
            0.9989, 0.0135, -0.0446, 0.0018, 0.9450, 0.3270, 0.0466, -0.3268, 0.9440,
        );
        let [a, b] = zyx_both(&r_cw.transpose());
        let close = |x: Euler, y: Euler| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 0.01);
        assert!(close(a, [19.11, 2.56, 0.77]), "{a:?}");
        assert!(close(b, [-160.89, 177.44, -179.23]), "{b:?}");
    }

    #[test]
    fn both_solutions_rebuild_the_rotation() {
        for e in [
            [10.0, 20.0, 30.0],
            [-170.0, 5.0, 100.0],
            [45.0, -80.0, -120.0],
        ] {
            let r = from_zyx(e);
            for s in zyx_both(&r) {
                assert!((from_zyx(s) - r).norm() < 1e-9, "{e:?} -> {s:?}");
            }
        }
    }

    #[test]
    fn gimbal_lock_gives_a_valid_decomposition() {
        for e in [[30.0, 90.0, 0.0], [30.0, -90.0, 0.0], [10.0, 90.0, 25.0]] {
            let r = from_zyx(e);
            let [a, b] = zyx_both(&r);
            assert_eq!(a, b);
            assert!((from_zyx(a) - r).norm() < 1e-9, "{e:?} -> {a:?}");
        }
    }
}
