//! Synthetic calibration sets: a target seen from many poses by one camera, with the truth kept.
//! Owns the choice of poses and the truth file; the pixels come from the renderer.

use nalgebra::{Matrix3, Point2, Rotation3, Unit, Vector3};
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use serde::Serialize;
use weldvision_api::Pattern;

use super::render::{RenderOptions, Renderer};
use super::target::Target;
use weldvision_geometry::rng::Rng;
use weldvision_geometry::{CameraModel, Rigid};

/// One rendered view with the pose it was rendered at.
pub struct SynthView {
    /// The view's file name (`view00.png`, …; `.jpg` in circle-look sets).
    pub name: String,
    /// The true grid → camera pose it was rendered at (x_cam = R · x_grid + t, mm).
    pub grid_to_camera: Rigid,
    /// The rendered image, 8-bit grey.
    pub image: Mat,
}

/// A camera, a pattern, and views of it with known truth.
pub struct CalibScene {
    /// The renderer: the camera and the image size.
    pub renderer: Renderer,
    /// The calibration pattern the target shows.
    pub pattern: Pattern,
    /// The rendered views with their true poses.
    pub views: Vec<SynthView>,
}

/// What a scene's truth file holds.
#[derive(Serialize)]
pub struct Truth {
    /// Image width and height, px.
    pub image_size: [usize; 2],
    /// The intrinsic matrix K, row-major, px (written as `K`).
    #[serde(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// The first five distortion coefficients in OpenCV order `[k1, k2, p1, p2, k3]`.
    pub dist: Vec<f64>,
    /// The calibration pattern the views show.
    pub pattern: Pattern,
    /// Every view's file and true pose, in view order.
    pub views: Vec<TruthView>,
}

/// One view in the truth file: its image file and its true grid → camera pose.
#[derive(Serialize)]
pub struct TruthView {
    /// The view's image file name.
    pub file: String,
    /// Rodrigues vector of the grid → camera rotation, radians.
    pub rvec: [f64; 3],
    /// Grid → camera translation: the grid origin in the camera frame, mm.
    pub tvec: [f64; 3],
}

/// The wide-angle camera of the calibration acceptance test: 1024×768, f = 1000 px, k1 = −0.3.
pub fn wide_angle_camera() -> (CameraModel, usize, usize) {
    let k = Matrix3::new(1000.0, 0.0, 515.3, 0.0, 998.0, 380.2, 0.0, 0.0, 1.0);
    (
        CameraModel::new(k, &[-0.3, 0.12, 0.0004, -0.0003, -0.025]),
        1024,
        768,
    )
}

/// A pose that shows the whole target inside the image, tilted by up to `max_tilt_deg`.
pub fn random_pose(
    camera: &CameraModel,
    size: (usize, usize),
    target: &dyn Target,
    max_tilt_deg: f64,
    rng: &mut Rng,
) -> Option<Rigid> {
    let (w, h) = (size.0 as f64, size.1 as f64);
    let (x0, y0, x1, y1) = target.extent();
    let centre = Vector3::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0);
    let board_w = (x1 - x0).max(y1 - y0);
    for attempt in 0..400 {
        let frac = rng.range(0.45, 0.8) * (1.0 - attempt as f64 / 500.0);
        let z = camera.fx() * board_w / (frac * w);
        let tilt = rng.range(0.25, 1.0) * max_tilt_deg.to_radians();
        let dir = rng.range(0.0, std::f64::consts::TAU);
        let axis = Unit::new_normalize(Vector3::new(dir.cos(), dir.sin(), 0.0));
        let roll = rng.range(-0.5, 0.5);
        let r = Rotation3::from_axis_angle(&axis, tilt)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        let px = Point2::new(rng.range(0.3 * w, 0.7 * w), rng.range(0.3 * h, 0.7 * h));
        let ray = camera.undistort(px)?;
        let c = Vector3::new(ray.x * z, ray.y * z, z);
        let pose = Rigid::new(*r.matrix(), c - r * centre);
        if fits(camera, size, target, &pose) {
            return Some(pose);
        }
    }
    None
}

/// True when the target's whole outline projects inside the image with a margin.
pub fn fits(camera: &CameraModel, size: (usize, usize), target: &dyn Target, pose: &Rigid) -> bool {
    let (x0, y0, x1, y1) = target.extent();
    let margin = 6.0;
    (0..=40).all(|i| {
        let t = i as f64 / 40.0;
        let edge = [
            (x0 + t * (x1 - x0), y0),
            (x0 + t * (x1 - x0), y1),
            (x0, y0 + t * (y1 - y0)),
            (x1, y0 + t * (y1 - y0)),
        ];
        edge.iter().all(|&(x, y)| {
            let p = pose.apply(&Vector3::new(x, y, 0.0));
            camera.project(&p).is_some_and(|q| {
                q.x > margin
                    && q.y > margin
                    && q.x < size.0 as f64 - margin
                    && q.y < size.1 as f64 - margin
            })
        })
    })
}

impl CalibScene {
    /// Renders `n` views of `target` (described by `pattern`) with poses drawn from `seed`.
    pub fn generate(
        renderer: Renderer,
        pattern: Pattern,
        target: &dyn Target,
        n: usize,
        max_tilt_deg: f64,
        opts: &RenderOptions,
        seed: u64,
    ) -> opencv::Result<Self> {
        let mut rng = Rng::new(seed);
        let size = (renderer.width, renderer.height);
        let mut views = Vec::with_capacity(n);
        while views.len() < n {
            let Some(pose) = random_pose(&renderer.camera, size, target, max_tilt_deg, &mut rng)
            else {
                return Err(opencv::Error::new(
                    opencv::core::StsBadArg,
                    "the target does not fit in the image at any pose tried",
                ));
            };
            let view_opts = RenderOptions {
                seed: seed.wrapping_mul(1000).wrapping_add(views.len() as u64),
                ..opts.clone()
            };
            let image = renderer.render(target, &pose, &view_opts)?;
            views.push(SynthView {
                name: format!("view{:02}.png", views.len()),
                grid_to_camera: pose,
                image,
            });
        }
        Ok(Self {
            renderer,
            pattern,
            views,
        })
    }

    /// The scene's truth file: image size, K, distortion, pattern and every view's true pose.
    pub fn truth(&self) -> Truth {
        let k = self.renderer.camera.k;
        Truth {
            image_size: [self.renderer.width, self.renderer.height],
            k: [
                [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
                [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
                [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
            ],
            dist: self.renderer.camera.dist[..5].to_vec(),
            pattern: self.pattern.clone(),
            views: self
                .views
                .iter()
                .map(|v| {
                    let r = v.grid_to_camera.rodrigues();
                    let t = v.grid_to_camera.t;
                    TruthView {
                        file: v.name.clone(),
                        rvec: [r.x, r.y, r.z],
                        tvec: [t.x, t.y, t.z],
                    }
                })
                .collect(),
        }
    }

    /// Every view encoded as PNG, with its file name.
    pub fn encode_png(&self) -> opencv::Result<Vec<(String, Vec<u8>)>> {
        self.views
            .iter()
            .map(|v| {
                let mut buf = Vector::<u8>::new();
                opencv::imgcodecs::imencode(".png", &v.image, &mut buf, &Vector::new())?;
                Ok((v.name.clone(), buf.to_vec()))
            })
            .collect()
    }
}
