//! Synthetic bar end faces with known truth (laser-ranging paper): a bright round face with dark
//! marks and targets, seen through a camera like the paper's at a known range, roll and tilt.
//! Owns these scenes and their truth; never used by measuring.
//!
//! Face frame F (mm): the marks' x, y on the face, z along the camera's view through the face.
//! The camera looks square at the face when untilted, image u along x and v along y, so eq. 19's
//! robot frame (parallel to the face) has the image's axes.

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::Mat;

use super::render::{RenderOptions, Renderer};
use super::target::Target;
use weldvision_geometry::{CameraModel, Rigid};

/// Reflectance of the machined face and of its marks.
const FACE: f32 = 0.85;
const MARK: f32 = 0.12;

/// A round end face with dark round marks.
#[derive(Debug, Clone)]
pub struct EndFace {
    /// Centre of the face, face frame, mm.
    pub centre_mm: [f64; 2],
    /// Radius of the face, mm.
    pub radius_mm: f64,
    /// Dark dots: centre and radius, mm.
    pub dots: Vec<([f64; 2], f64)>,
}

impl Target for EndFace {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let r = (x - self.centre_mm[0]).hypot(y - self.centre_mm[1]);
        if r > self.radius_mm {
            return None;
        }
        let dark = self
            .dots
            .iter()
            .any(|(c, rad)| (x - c[0]).hypot(y - c[1]) <= *rad);
        Some(if dark { MARK } else { FACE })
    }

    fn extent(&self) -> (f64, f64, f64, f64) {
        let [cx, cy] = self.centre_mm;
        let r = self.radius_mm;
        (cx - r, cy - r, cx + r, cy + r)
    }
}

impl EndFace {
    /// The teaching layout: five marks of 1.5 mm radius over a 30 mm square and an odd one, so no
    /// rotation of the layout matches itself; mark 0 at the origin. The face is 50 mm across.
    pub fn teaching() -> (Self, Vec<[f64; 2]>) {
        let marks = vec![
            [0.0, 0.0],
            [30.0, 0.0],
            [0.0, 30.0],
            [30.0, 30.0],
            [10.0, 22.0],
        ];
        let face = Self {
            centre_mm: [15.0, 15.0],
            radius_mm: 25.0,
            dots: marks.iter().map(|m| (*m, 1.5)).collect(),
        };
        (face, marks)
    }

    /// The same face with one target dot of `radius` at `at` (a weld position) and nothing else.
    pub fn with_target(at: [f64; 2], radius: f64) -> Self {
        Self {
            centre_mm: [15.0, 15.0],
            radius_mm: 25.0,
            dots: vec![(at, radius)],
        }
    }
}

/// The laser-ranging paper's camera (its tables 2 and 3: 1280×1024, f ≈ 1347 px).
pub struct EndFaceRig {
    /// The paper's lens: intrinsics and distortion.
    pub camera: CameraModel,
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    renderer: Renderer,
}

impl EndFaceRig {
    /// The paper's calibrated camera at 1280×1024, rendering 2×2 samples per pixel.
    pub fn paper_like() -> Self {
        let k = Matrix3::new(
            1347.110635037403,
            0.0,
            631.3726105578838,
            0.0,
            1349.546118761063,
            543.024959532527,
            0.0,
            0.0,
            1.0,
        );
        let dist = [
            -0.1254066694630284,
            0.7985124029127819,
            0.0004373161610404791,
            0.002318151050675862,
            -2.018_501_820_080_523,
        ];
        let camera = CameraModel::new(k, &dist);
        let renderer = Renderer::new(camera.clone(), 1280, 1024, 2);
        Self {
            camera,
            width: 1280,
            height: 1024,
            renderer,
        }
    }

    /// Face → camera with the face point `look_at` on the optical axis at `range_mm`, the image
    /// rolled by `roll_deg` about the axis and the face tilted by `tilt_deg` about its x axis.
    pub fn pose(&self, look_at: [f64; 2], range_mm: f64, roll_deg: f64, tilt_deg: f64) -> Rigid {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians())
            * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt_deg.to_radians());
        let r = *r.matrix();
        let p = Vector3::new(look_at[0], look_at[1], 0.0);
        Rigid::new(r, Vector3::new(0.0, 0.0, range_mm) - r * p)
    }

    /// Renders `face` seen with `pose` (blur 0.7 px, noise 2 grey levels, dark beyond the face).
    pub fn render(&self, face: &EndFace, pose: &Rigid, seed: u64) -> opencv::Result<Mat> {
        let opts = RenderOptions {
            background: 20.0,
            seed,
            ..Default::default()
        };
        self.renderer.render(face, pose, &opts)
    }

    /// Pixel of a face point.
    pub fn pixel(&self, pose: &Rigid, p: [f64; 2]) -> Option<[f64; 2]> {
        let q = self
            .camera
            .project(&pose.apply(&Vector3::new(p[0], p[1], 0.0)))?;
        Some([q.x, q.y])
    }
}
