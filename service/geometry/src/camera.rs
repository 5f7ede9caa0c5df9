//! OpenCV's pinhole camera with its distortion model (k1–k6, p1, p2), forward and inverse.
//! Owns the maths of pixels ↔ normalised rays; knows nothing of images or calibration solving.

use nalgebra::{Matrix2, Matrix3, Point2, Vector2, Vector3};

/// A camera: intrinsics `k` and OpenCV-ordered distortion `[k1, k2, p1, p2, k3, k4, k5, k6]`
/// (missing trailing terms are zero).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraModel {
    /// K: the 3 × 3 intrinsic matrix in px, `[fx s cx; 0 fy cy; 0 0 1]`; the skew s (K₀₁) is
    /// honoured by [`Self::project`] and [`Self::undistort`].
    pub k: Matrix3<f64>,
    /// Distortion coefficients in OpenCV order `[k1, k2, p1, p2, k3, k4, k5, k6]`, acting on
    /// normalised coordinates (dimensionless); terms the model does not use are zero.
    pub dist: [f64; 8],
}

impl CameraModel {
    /// Builds a camera from a matrix and any number (≤ 8) of distortion terms.
    pub fn new(k: Matrix3<f64>, dist: &[f64]) -> Self {
        let mut d = [0.0; 8];
        for (slot, v) in d.iter_mut().zip(dist) {
            *slot = *v;
        }
        Self { k, dist: d }
    }

    /// Focal length along image u (x), px: K₀₀.
    pub fn fx(&self) -> f64 {
        self.k[(0, 0)]
    }
    /// Focal length along image v (y), px: K₁₁.
    pub fn fy(&self) -> f64 {
        self.k[(1, 1)]
    }
    /// Principal point's u coordinate (where the optical axis images), px: K₀₂.
    pub fn cx(&self) -> f64 {
        self.k[(0, 2)]
    }
    /// Principal point's v coordinate, px: K₁₂.
    pub fn cy(&self) -> f64 {
        self.k[(1, 2)]
    }

    /// Applies the lens distortion to an ideal normalised image point (x/z, y/z).
    pub fn distort(&self, p: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3, k4, k5, k6] = self.dist;
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let r6 = r4 * r2;
        let radial = (1.0 + k1 * r2 + k2 * r4 + k3 * r6) / (1.0 + k4 * r2 + k5 * r4 + k6 * r6);
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Jacobian of [`Self::distort`] at `p`, by central differences (smooth, cheap enough).
    fn distort_jacobian(&self, p: Vector2<f64>) -> Matrix2<f64> {
        let h = 1e-7;
        let dx = (self.distort(p + Vector2::new(h, 0.0)) - self.distort(p - Vector2::new(h, 0.0)))
            / (2.0 * h);
        let dy = (self.distort(p + Vector2::new(0.0, h)) - self.distort(p - Vector2::new(0.0, h)))
            / (2.0 * h);
        Matrix2::from_columns(&[dx, dy])
    }

    /// Pixel of a point given in the camera frame (z forward); `None` behind the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Point2<f64>> {
        if p.z <= 0.0 {
            return None;
        }
        let d = self.distort(Vector2::new(p.x / p.z, p.y / p.z));
        Some(Point2::new(
            self.fx() * d.x + self.k[(0, 1)] * d.y + self.cx(),
            self.fy() * d.y + self.cy(),
        ))
    }

    /// Removes the distortion from a pixel: the ideal normalised point whose distorted
    /// image is that pixel, solved by Newton's method to 1e-12. `None` where the lens
    /// model does not invert (far outside the field the distortion was fitted over).
    pub fn undistort(&self, px: Point2<f64>) -> Option<Vector2<f64>> {
        let yd = (px.y - self.cy()) / self.fy();
        let xd = (px.x - self.cx() - self.k[(0, 1)] * yd) / self.fx();
        let target = Vector2::new(xd, yd);
        let mut p = target;
        for _ in 0..50 {
            let err = self.distort(p) - target;
            if err.norm() < 1e-12 {
                return Some(p);
            }
            let step = self.distort_jacobian(p).try_inverse()? * err;
            p -= step;
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
        }
        ((self.distort(p) - target).norm() < 1e-9).then_some(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wide() -> CameraModel {
        CameraModel::new(
            Matrix3::new(1000.0, 0.0, 511.5, 0.0, 1000.0, 383.5, 0.0, 0.0, 1.0),
            &[-0.3, 0.1, 0.001, -0.0005, -0.02],
        )
    }

    #[test]
    fn undistort_inverts_distort_over_the_whole_image() {
        let cam = wide();
        for &(u, v) in &[(0.0, 0.0), (1023.0, 767.0), (511.5, 383.5), (100.0, 700.0)] {
            let n = cam.undistort(Point2::new(u, v)).unwrap();
            let back = cam.project(&Vector3::new(n.x, n.y, 1.0)).unwrap();
            assert!(
                (back - Point2::new(u, v)).norm() < 1e-8,
                "{u},{v} -> {back}"
            );
        }
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        assert!(wide().project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn barrel_distortion_pulls_points_inwards() {
        let cam = wide();
        let d = cam.distort(Vector2::new(0.4, 0.3));
        assert!(d.norm() < Vector2::new(0.4, 0.3).norm());
    }
}
