//! Pixel rays and their intersection with planes (PAW paper eqs. 16–22), in any frame.
//! Owns ray maths only; the undistorted ray comes from the camera model.

use nalgebra::Vector3;

use super::Rigid;

/// A plane n · x = d with unit n.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// n: the unit normal; its sign decides which side [`Self::distance`] counts as positive.
    pub n: Vector3<f64>,
    /// d: the plane's signed distance from the frame's origin along n, in the frame's length
    /// unit (mm).
    pub d: f64,
}

impl Plane {
    /// Normalises n (and d with it); `None` for a zero or non-finite normal.
    pub fn new(n: Vector3<f64>, d: f64) -> Option<Self> {
        let len = n.norm();
        (len.is_finite() && len > 1e-12 && d.is_finite()).then(|| Self {
            n: n / len,
            d: d / len,
        })
    }

    /// Signed distance of a point from the plane (positive along n).
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.n.dot(p) - self.d
    }

    /// The same plane in another frame, `by` mapping this plane's frame into it
    /// (x' = R x + t gives n' = R n, d' = d + n' · t).
    pub fn moved(&self, by: &Rigid) -> Plane {
        let n = by.r * self.n;
        Plane {
            n,
            d: self.d + n.dot(&by.t),
        }
    }
}

/// Why a ray does not meet a plane.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RayError {
    /// m · n vanishes (below 1e-12 · |m|): the ray runs along the plane and never crosses it.
    #[error("the pixel's ray runs parallel to the plane and never meets it")]
    Parallel,
    /// The crossing is at λ ≤ 0: behind the ray's origin (the camera), not in front of it.
    #[error("the plane is behind the camera along the pixel's ray")]
    Behind,
}

/// r = r0 + λ m meets n · r = d at λ = (d − r0 · n) / (m · n) (eq. 22); only λ > 0 counts.
pub fn intersect(
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    plane: &Plane,
) -> Result<Vector3<f64>, RayError> {
    let denom = dir.dot(&plane.n);
    if denom.abs() < 1e-12 * dir.norm() {
        return Err(RayError::Parallel);
    }
    let lambda = (plane.d - origin.dot(&plane.n)) / denom;
    if lambda <= 0.0 {
        return Err(RayError::Behind);
    }
    Ok(origin + dir * lambda)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ray_down_meets_the_floor_and_not_the_ceiling_behind() {
        let floor = Plane::new(Vector3::new(0.0, 0.0, 2.0), 20.0).unwrap();
        let p = intersect(&Vector3::zeros(), &Vector3::new(1.0, 0.0, 1.0), &floor).unwrap();
        assert!((p - Vector3::new(10.0, 0.0, 10.0)).norm() < 1e-12);
        assert!((floor.distance(&p)).abs() < 1e-12);
        let behind = Plane::new(Vector3::z(), -5.0).unwrap();
        assert_eq!(
            intersect(&Vector3::zeros(), &Vector3::z(), &behind),
            Err(RayError::Behind)
        );
        assert_eq!(
            intersect(&Vector3::zeros(), &Vector3::x(), &floor),
            Err(RayError::Parallel)
        );
        assert!(Plane::new(Vector3::zeros(), 1.0).is_none());
    }
}
