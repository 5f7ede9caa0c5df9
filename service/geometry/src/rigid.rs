//! Rigid transforms (rotation + translation) between frames, and Rodrigues vectors.
//! Owns the maths only; the names of frames (camera, grid, nozzle) belong to the callers.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// x_to = R · x_from + t: the transform from one frame into another.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rigid {
    /// R: rotation matrix turning a vector's from-frame coordinates into to-frame coordinates.
    pub r: Matrix3<f64>,
    /// t: the from-frame's origin in to-frame coordinates (mm for the camera, grid and nozzle
    /// frames).
    pub t: Vector3<f64>,
}

impl Rigid {
    /// From R and t as given; R is neither checked nor re-orthonormalised.
    pub fn new(r: Matrix3<f64>, t: Vector3<f64>) -> Self {
        Self { r, t }
    }

    /// From an OpenCV Rodrigues rotation vector and a translation.
    pub fn from_rodrigues(rvec: Vector3<f64>, t: Vector3<f64>) -> Self {
        Self {
            r: *Rotation3::new(rvec).matrix(),
            t,
        }
    }

    /// The Rodrigues vector of the rotation.
    pub fn rodrigues(&self) -> Vector3<f64> {
        Rotation3::from_matrix_unchecked(self.r).scaled_axis()
    }

    /// Maps a point from the from-frame into the to-frame: R · p + t.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }

    /// The reverse transform, to-frame → from-frame: (Rᵀ, −Rᵀ · t); assumes R is a rotation.
    pub fn inverse(&self) -> Self {
        let rt = self.r.transpose();
        Self {
            r: rt,
            t: -(rt * self.t),
        }
    }

    /// self ∘ other: first `other`, then `self`.
    pub fn compose(&self, other: &Rigid) -> Self {
        Self {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// Angle in degrees between the rotation of `self` and that of `other`.
    pub fn angle_to_deg(&self, other: &Rigid) -> f64 {
        let rel = self.r.transpose() * other.r;
        let c = ((rel.trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
        c.acos().to_degrees()
    }

    /// For a grid-to-camera transform: the angle in degrees between the grid's normal
    /// and the optical axis (0° = the grid faces the camera square on).
    pub fn tilt_deg(&self) -> f64 {
        let normal = self.r.column(2);
        normal.z.abs().clamp(-1.0, 1.0).acos().to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_composes_to_identity() {
        let a = Rigid::from_rodrigues(Vector3::new(0.1, -0.4, 0.7), Vector3::new(1.0, 2.0, 3.0));
        let id = a.compose(&a.inverse());
        assert!((id.r - Matrix3::identity()).norm() < 1e-12);
        assert!(id.t.norm() < 1e-12);
        assert!((a.rodrigues() - Vector3::new(0.1, -0.4, 0.7)).norm() < 1e-12);
    }

    #[test]
    fn tilt_of_a_board_turned_30_degrees_is_30() {
        let a = Rigid::from_rodrigues(Vector3::new(30f64.to_radians(), 0.0, 0.0), Vector3::zeros());
        assert!((a.tilt_deg() - 30.0).abs() < 1e-9);
    }
}
