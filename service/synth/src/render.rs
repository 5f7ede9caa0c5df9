//! Inverse-mapping renderer: every sub-pixel sample's ray through the exact lens model meets the board.
//! Owns image formation (supersampling, blur, noise, quantisation); the target and pose come from callers.

use nalgebra::{Point2, Vector3};
use opencv::core::{Mat, Size, BORDER_REFLECT, CV_8U};
use opencv::prelude::*;
use rayon::prelude::*;

use super::target::Target;
use weldvision_geometry::rng::Rng;
use weldvision_geometry::{CameraModel, Rigid};

/// How the sensor images the scene.
#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// Gaussian blur sigma in pixels (optics and focus), applied before noise.
    pub blur_px: f64,
    /// Sensor noise sigma in grey levels (0–255).
    pub noise: f64,
    /// Grey level of what lies beyond the board.
    pub background: f32,
    /// Light level: grey = 255 · exposure · reflectance.
    pub exposure: f32,
    /// Seed of the sensor noise.
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            blur_px: 0.7,
            noise: 2.0,
            background: 90.0,
            exposure: 1.0,
            seed: 1,
        }
    }
}

/// A camera ready to render: the undistorted ray of every sub-pixel sample, computed once.
pub struct Renderer {
    /// The lens model every sample's ray is undistorted through.
    pub camera: CameraModel,
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Samples per pixel along each axis.
    pub supersample: usize,
    rays: Vec<[f32; 2]>,
}

impl Renderer {
    /// Precomputes the rays for `camera` at `width` × `height` px with `supersample` samples per
    /// pixel along each axis (at least 1).
    pub fn new(camera: CameraModel, width: usize, height: usize, supersample: usize) -> Self {
        let n = supersample.max(1);
        let rays = (0..height * n)
            .into_par_iter()
            .flat_map_iter(|sy| {
                let camera = &camera;
                (0..width * n).map(move |sx| {
                    // Sample centres inside the pixel whose centre is at integer (u, v).
                    let u = (sx as f64 + 0.5) / n as f64 - 0.5;
                    let v = (sy as f64 + 0.5) / n as f64 - 0.5;
                    match camera.undistort(Point2::new(u, v)) {
                        Some(p) => [p.x as f32, p.y as f32],
                        None => [f32::NAN, f32::NAN],
                    }
                })
            })
            .collect();
        Self {
            camera,
            width,
            height,
            supersample: n,
            rays,
        }
    }

    /// Renders `target` seen with `grid_to_camera` (x_cam = R · x_grid + t) into an 8-bit grey Mat.
    pub fn render(
        &self,
        target: &dyn Target,
        grid_to_camera: &Rigid,
        opts: &RenderOptions,
    ) -> opencv::Result<Mat> {
        let img = self.render_float(target, grid_to_camera, opts)?;
        let mut out = Mat::default();
        img.convert_to(&mut out, CV_8U, 1.0, 0.0)?;
        Ok(out)
    }

    /// As [`Self::render`], before the 8-bit sensor: grey levels as CV_32FC1, neither rounded
    /// nor clipped (an HDR sensor takes them from here).
    pub fn render_float(
        &self,
        target: &dyn Target,
        grid_to_camera: &Rigid,
        opts: &RenderOptions,
    ) -> opencv::Result<Mat> {
        let n = self.supersample;
        let inv = grid_to_camera.inverse();
        let origin = inv.t; // the camera centre in the grid frame
        let scale = 255.0 * opts.exposure;
        let w = self.width;
        let mut radiance = vec![0f32; w * self.height];
        radiance.par_chunks_mut(w).enumerate().for_each(|(v, row)| {
            for (u, out) in row.iter_mut().enumerate() {
                let mut sum = 0.0f32;
                for sy in 0..n {
                    let line = (v * n + sy) * w * n;
                    for sx in 0..n {
                        let [x, y] = self.rays[line + u * n + sx];
                        sum += sample(target, &inv.r, &origin, x, y)
                            .map_or(opts.background, |r| r * scale);
                    }
                }
                *out = sum / (n * n) as f32;
            }
        });
        let mut img = Mat::from_slice(&radiance)?
            .reshape(1, self.height as i32)?
            .try_clone()?;
        if opts.blur_px > 0.0 {
            let mut blurred = Mat::default();
            opencv::imgproc::gaussian_blur(
                &img,
                &mut blurred,
                Size::new(0, 0),
                opts.blur_px,
                opts.blur_px,
                BORDER_REFLECT,
            )?;
            img = blurred;
        }
        let mut rng = Rng::new(opts.seed);
        let data = img.data_typed_mut::<f32>()?;
        for p in data.iter_mut() {
            *p += (opts.noise * rng.normal()) as f32;
        }
        Ok(img)
    }
}

/// Reflectance where the ray (x, y, 1) in the camera frame meets the grid plane z = 0.
#[inline]
fn sample(
    target: &dyn Target,
    cam_to_grid: &nalgebra::Matrix3<f64>,
    origin: &Vector3<f64>,
    x: f32,
    y: f32,
) -> Option<f32> {
    if !x.is_finite() {
        return None;
    }
    let d = cam_to_grid * Vector3::new(x as f64, y as f64, 1.0);
    if d.z.abs() < 1e-12 {
        return None;
    }
    let s = -origin.z / d.z;
    if s <= 0.0 {
        return None;
    }
    target.reflectance(origin.x + s * d.x, origin.y + s * d.y)
}
