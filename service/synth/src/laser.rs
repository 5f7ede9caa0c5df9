//! Synthetic laser-line scenes with known truth (structured-light paper's geometry): a light
//! plane meeting a height field (flat, blocks, a pool dip or bulge), seen through an exact camera
//! model behind a band-pass filter. Owns these scenes and their truth; never used by measuring.
//!
//! Frame S (mm): origin at the cross-hair centre on the work surface, x along the laser line,
//! y across it towards the camera's side, z up out of the surface. The laser sits at distance
//! `laser_distance` on −y and height `laser_height`; its plane holds the x axis. The line is
//! drawn by sampling the surface curve it lights densely in 3-D, projecting every sample through
//! the lens (distortion included) and splatting a Gaussian spot, so each column's true centre is
//! the projected curve itself.

use nalgebra::{Matrix3, Point2, Vector3};
use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

use super::bead::{pixel_on_plane, BeadScene};
use super::torch::TorchRig;
use weldvision_geometry::rng::Rng;
use weldvision_geometry::{CameraModel, Plane, Rigid};

/// The surface under the line, heights in mm above the flat work surface.
#[derive(Debug, Clone, PartialEq)]
pub enum HeightField {
    /// The flat work surface: height 0 everywhere.
    Flat,
    /// The whole surface at this height (−h: the tool raised by h).
    Level(f64),
    /// Blocks spanning the whole width across the line: `(x0, x1, height)`.
    Blocks(Vec<(f64, f64, f64)>),
    /// A round pool at `(cx, cy)` of `radius`: a parabolic dip (`depth` > 0) or bulge (< 0).
    Pool {
        /// The pool centre's x in frame S, mm.
        cx: f64,
        /// The pool centre's y in frame S, mm.
        cy: f64,
        /// The pool's radius, mm.
        radius: f64,
        /// Depth at the pool's centre, mm (a negative depth is a bulge of that height).
        depth: f64,
    },
    /// Another field moved up by `.0` mm (a thicker or thinner plate than the pose says).
    Raised(f64, Box<HeightField>),
}

impl HeightField {
    /// Height of the surface at the point (x, y) of frame S, mm.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        match self {
            HeightField::Flat => 0.0,
            HeightField::Level(h) => *h,
            HeightField::Blocks(blocks) => blocks
                .iter()
                .filter(|(x0, x1, _)| x >= *x0 && x < *x1)
                .map(|b| b.2)
                .fold(0.0, f64::max),
            HeightField::Pool {
                cx,
                cy,
                radius,
                depth,
            } => {
                let r2 = (x - cx).powi(2) + (y - cy).powi(2);
                if r2 < radius * radius {
                    -depth * (1.0 - r2 / (radius * radius))
                } else {
                    0.0
                }
            }
            HeightField::Raised(h, inner) => h + inner.height(x, y),
        }
    }
}

/// What the camera is mounted on, for the stored model that goes with the rig.
#[derive(Debug, Clone)]
pub enum Mount {
    /// The structured-light paper's sensor, the nozzle tip [`LaserRig::TIP_MM`] above the
    /// cross-hair centre, nozzle axes = S.
    Paper,
    /// The virtual torch of the width scenes, the line crossing its bead.
    Torch(Box<TorchRig>),
}

/// A camera and a laser around a line on the work surface: the structured-light paper's sensor,
/// or the torch camera of the bead scenes with a line across the bead.
#[derive(Debug, Clone)]
pub struct LaserRig {
    /// The camera's lens: intrinsics and distortion.
    pub camera: CameraModel,
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Surface frame → camera frame.
    pub cs: Rigid,
    /// Laser's distance from the cross-hair centre along −y, mm.
    pub laser_distance: f64,
    /// Laser's height above the surface, mm.
    pub laser_height: f64,
    /// Length of the line on the surface, mm.
    pub line_mm: f64,
    /// Surface frame S → nozzle frame of [`Self::truth`].
    pub s_to_nozzle: Rigid,
    /// What the camera is mounted on, which decides [`Self::truth`].
    pub mount: Mount,
}

impl LaserRig {
    /// Camera 74.46 mm from the cross-hair centre at 26.7° elevation, f = 15 mm over 7 µm
    /// pixels (2143 px), 1528×1200; laser at 25° from 50 mm.
    pub fn paper_like() -> Self {
        let (w, h) = (1528usize, 1200usize);
        let f = 15.0 / 0.007;
        let k = Matrix3::new(
            f,
            0.0,
            w as f64 / 2.0 - 0.5,
            0.0,
            f,
            h as f64 / 2.0 - 0.5,
            0.0,
            0.0,
            1.0,
        );
        let camera = CameraModel::new(k, &[-0.08, 0.05, 0.0, 0.0, 0.0]);
        let (dist, elev) = (74.46, 26.7f64.to_radians());
        // The camera on +y, above the surface, looking at the origin; image x along +x.
        let centre = Vector3::new(0.0, dist * elev.cos(), dist * elev.sin());
        let forward = (-centre).normalize();
        let right = Vector3::x();
        let down = forward.cross(&right);
        let r_cs = Matrix3::from_rows(&[right.transpose(), down.transpose(), forward.transpose()]);
        let cs = Rigid::new(r_cs, -(r_cs * centre));
        let laser = 25f64.to_radians();
        Self {
            camera,
            width: w,
            height: h,
            cs,
            laser_distance: 50.0 * laser.cos(),
            laser_height: 50.0 * laser.sin(),
            line_mm: 25.4,
            s_to_nozzle: Rigid::new(Matrix3::identity(), Vector3::new(0.0, 0.0, -Self::TIP_MM)),
            mount: Mount::Paper,
        }
    }

    /// The torch camera of [`BeadScene`]s with a laser at 25° from 50 mm whose line crosses the
    /// bead square, `ahead_mm` along it from the image centre's point: frame S has x along the
    /// line (the bead's normal), y along the bead, z up.
    pub fn on_torch(scene: &BeadScene, ahead_mm: f64) -> Self {
        let rig = scene.rig.clone();
        let cw = rig.cw();
        let (cu, cv) = (
            (rig.width as f64 - 1.0) / 2.0,
            (rig.height as f64 - 1.0) / 2.0,
        );
        let centre = pixel_on_plane(&rig, &cw, cu, cv).unwrap_or_default();
        let dir = Vector3::new(scene.dir_grid[0], scene.dir_grid[1], 0.0);
        let normal = Vector3::new(-dir.y, dir.x, 0.0);
        // Grid Z points into the surface, so S's up is −Z; x × y = up.
        let s_to_grid = Rigid::new(
            Matrix3::from_columns(&[normal, dir, -Vector3::z()]),
            Vector3::new(centre.x, centre.y, 0.0) + dir * ahead_mm,
        );
        let laser = 25f64.to_radians();
        Self {
            camera: rig.camera.clone(),
            width: rig.width,
            height: rig.height,
            cs: cw.compose(&s_to_grid),
            laser_distance: 50.0 * laser.cos(),
            laser_height: 50.0 * laser.sin(),
            line_mm: 16.0,
            s_to_nozzle: rig.wn().inverse().compose(&s_to_grid),
            mount: Mount::Torch(Box::new(rig)),
        }
    }

    /// The light plane in frame S: it holds the x axis and the laser origin.
    pub fn light_plane(&self) -> Plane {
        // n · (0, −dl, hl) = 0 and n ⟂ x.
        Plane::new(
            Vector3::new(0.0, self.laser_height, self.laser_distance),
            0.0,
        )
        .unwrap_or(Plane {
            n: Vector3::z(),
            d: 0.0,
        })
    }

    /// The lit curve on `field`: for each x, the point of the surface on the light plane.
    pub fn lit_curve(&self, field: &HeightField, step_mm: f64) -> Vec<Vector3<f64>> {
        let plane = self.light_plane();
        let n = (self.line_mm / step_mm).ceil() as usize;
        (0..=n)
            .map(|i| {
                let x = -self.line_mm / 2.0 + i as f64 * step_mm;
                // n_y·y + n_z·h(x, y) = d, solved by fixed point (the fields' slopes are small).
                let mut y = 0.0;
                for _ in 0..50 {
                    y = (plane.d - plane.n.z * field.height(x, y)) / plane.n.y;
                }
                Vector3::new(x, y, field.height(x, y))
            })
            .collect()
    }

    /// The pixel of a frame-S point (mm) through the lens, distortion included; `None` behind the
    /// camera.
    pub fn pixel(&self, p: &Vector3<f64>) -> Option<Point2<f64>> {
        self.camera.project(&self.cs.apply(p))
    }

    /// Height of the nozzle tip above the cross-hair centre, mm.
    pub const TIP_MM: f64 = 10.0;

    /// The light plane in the nozzle frame of [`Self::truth`]: the truth a light-plane
    /// calibration must find.
    pub fn light_plane_nozzle(&self) -> Plane {
        self.light_plane().moved(&self.s_to_nozzle)
    }

    /// The rig's camera as a stored model with its pose. Paper mount: grid = the surface frame
    /// turned so that grid Z points into the surface (X = x, Y = −y), machine axes = S (`x,-y`),
    /// the tip [`Self::TIP_MM`] above the grid origin. Torch mount: the torch's own model.
    pub fn truth(&self) -> super::RigTruth {
        if let Mount::Torch(rig) = &self.mount {
            return rig.truth();
        }
        let sw = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        let cw = Rigid::new(self.cs.r * sw, self.cs.t);
        let machine = weldvision_api::MachineReadings {
            cnc_origin: [100.0, 50.0, 20.0],
            cnc_capture: [100.0, 50.0, 20.0 + Self::TIP_MM],
            grid_to_machine: Some("x,-y".into()),
        };
        super::rig_truth(
            "virtual-laser-sensor",
            "virtual laser sensor",
            &self.camera,
            (self.width, self.height),
            &cw,
            machine,
        )
    }
}

/// How a laser frame looks.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserLook {
    /// Peak grey of the line over the background.
    pub amplitude: f64,
    /// Line thickness, sigma in pixels.
    pub sigma_px: f64,
    /// Background grey level without a base image (not added by [`overlay`]).
    pub background: f64,
    /// Sensor-noise sigma, grey levels.
    pub noise: f64,
    /// A saturated arc blob at this pixel with this radius.
    pub arc: Option<([f64; 2], f64)>,
}

impl Default for LaserLook {
    fn default() -> Self {
        Self {
            amplitude: 160.0,
            sigma_px: 1.6,
            background: 18.0,
            noise: 2.0,
            arc: None,
        }
    }
}

/// One rendered frame and its truth.
pub struct LaserFrame {
    /// The rendered frame, 8-bit grey, the rig's size.
    pub image: Mat,
    /// The lit surface points, frame S, mm, in x order.
    pub curve: Vec<Vector3<f64>>,
    /// Their pixels (same order).
    pub pixels: Vec<[f64; 2]>,
}

/// Renders the line over `field` on a dark band-pass background.
pub fn render(
    rig: &LaserRig,
    field: &HeightField,
    look: &LaserLook,
    seed: u64,
) -> opencv::Result<LaserFrame> {
    compose(rig, field, look, None, seed)
}

/// Adds the line over `field` to `base` (8-bit grey, the rig's size): a camera without a
/// band-pass filter that sees the bead and the line together. The height field bends only the
/// line; the base image stays as it was drawn.
pub fn overlay(
    rig: &LaserRig,
    field: &HeightField,
    look: &LaserLook,
    base: &Mat,
    seed: u64,
) -> opencv::Result<LaserFrame> {
    let (w, h) = (rig.width as i32, rig.height as i32);
    if base.typ() != CV_8UC1 || base.cols() != w || base.rows() != h {
        return Err(opencv::Error::new(
            opencv::core::StsBadArg,
            format!("the base image must be {w}×{h} 8-bit grey"),
        ));
    }
    compose(rig, field, look, Some(base), seed)
}

fn compose(
    rig: &LaserRig,
    field: &HeightField,
    look: &LaserLook,
    base: Option<&Mat>,
    seed: u64,
) -> opencv::Result<LaserFrame> {
    let (w, h) = (rig.width, rig.height);
    let (acc, curve, pixels) = line_light(rig, field, look.sigma_px);
    let mut rng = Rng::new(seed);
    let mut img = match base {
        Some(b) => b.try_clone()?,
        None => Mat::zeros(h as i32, w as i32, CV_8UC1)?.to_mat()?,
    };
    let background = if base.is_some() { 0.0 } else { look.background };
    let buf = img.data_bytes_mut()?;
    for (i, px) in buf.iter_mut().enumerate() {
        let mut g =
            *px as f64 + background + look.amplitude * acc[i] as f64 + look.noise * rng.normal();
        if let Some((c, r)) = look.arc {
            let (u, v) = ((i % w) as f64, (i / w) as f64);
            let d = ((u - c[0]).powi(2) + (v - c[1]).powi(2)).sqrt();
            if d < r {
                g = 255.0;
            } else if d < 2.0 * r {
                g += 200.0 * (1.0 - (d - r) / r);
            }
        }
        *px = g.round().clamp(0.0, 255.0) as u8;
    }
    Ok(LaserFrame {
        image: img,
        curve,
        pixels,
    })
}

/// The line's light per pixel (unit peak for a straight line), the lit curve in S and its pixels.
fn line_light(
    rig: &LaserRig,
    field: &HeightField,
    sigma_px: f64,
) -> (Vec<f32>, Vec<Vector3<f64>>, Vec<[f64; 2]>) {
    let (w, h) = (rig.width, rig.height);
    let mut acc = vec![0f32; w * h];
    let curve = rig.lit_curve(field, 0.002);
    let mut pixels = Vec::with_capacity(curve.len());
    let mut kept = Vec::with_capacity(curve.len());
    for p in &curve {
        let Some(q) = rig.pixel(p) else { continue };
        pixels.push([q.x, q.y]);
        kept.push(*p);
    }
    // Weight each sample by its spacing in the image, so brightness does not depend on how
    // fast the curve runs across the sensor.
    let s = sigma_px;
    let reach = (3.5 * s).ceil() as i64;
    for (i, q) in pixels.iter().enumerate() {
        let next = pixels.get(i + 1).or(pixels.get(i.wrapping_sub(1)));
        let spacing = next.map_or(0.0, |n| {
            ((n[0] - q[0]).powi(2) + (n[1] - q[1]).powi(2)).sqrt()
        });
        if spacing > 2.0 {
            continue; // a jump at a block edge: no line across the gap
        }
        let weight = spacing / (s * (2.0 * std::f64::consts::PI).sqrt());
        let (cu, cv) = (q[0].round() as i64, q[1].round() as i64);
        for v in (cv - reach).max(0)..=(cv + reach).min(h as i64 - 1) {
            for u in (cu - reach).max(0)..=(cu + reach).min(w as i64 - 1) {
                let d2 = (u as f64 - q[0]).powi(2) + (v as f64 - q[1]).powi(2);
                acc[v as usize * w + u as usize] += (weight * (-d2 / (2.0 * s * s)).exp()) as f32;
            }
        }
    }
    (acc, kept, pixels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_rig_sees_the_line_across_the_middle() {
        let rig = LaserRig::paper_like();
        let p = rig.pixel(&Vector3::zeros()).unwrap();
        assert!(
            (p.x - 763.5).abs() < 1e-6 && (p.y - 599.5).abs() < 1e-6,
            "{p:?}"
        );
        // The line's ends are in view, and it runs across the image.
        let a = rig.pixel(&Vector3::new(-12.7, 0.0, 0.0)).unwrap();
        let b = rig.pixel(&Vector3::new(12.7, 0.0, 0.0)).unwrap();
        assert!(
            a.x > 0.0 && b.x < 1528.0 && (b.x - a.x) > 600.0,
            "{a:?} {b:?}"
        );
        // The light plane makes 25° with the surface (so does its normal with z).
        let n = rig.light_plane().n;
        assert!((n.angle(&Vector3::z()).to_degrees() - 25.0).abs() < 1e-9);
    }

    #[test]
    fn a_block_moves_the_lit_curve_along_the_light_plane() {
        let rig = LaserRig::paper_like();
        let field = HeightField::Blocks(vec![(-2.0, 2.0, 1.23)]);
        let curve = rig.lit_curve(&field, 0.01);
        let plane = rig.light_plane();
        for p in &curve {
            assert!(plane.distance(p).abs() < 1e-9);
            assert!((p.z - field.height(p.x, p.y)).abs() < 1e-12);
        }
        let on = curve.iter().find(|p| p.x.abs() < 0.5).unwrap();
        // Raised by h, the lit point moves towards the laser by h / tan 25°.
        assert!(
            (on.y + 1.23 / 25f64.to_radians().tan()).abs() < 1e-9,
            "{on:?}"
        );
    }

    #[test]
    fn the_rendered_line_peaks_where_the_curve_projects() {
        let rig = LaserRig::paper_like();
        let look = LaserLook {
            noise: 0.0,
            ..Default::default()
        };
        let frame = render(&rig, &HeightField::Flat, &look, 1).unwrap();
        let buf = frame.image.data_bytes().unwrap();
        let q = frame.pixels[frame.pixels.len() / 2];
        let (u, v) = (q[0].round() as usize, q[1].round() as usize);
        let peak = buf[v * rig.width + u];
        assert!(peak > 150, "{peak}");
        assert!(buf[(v + 8) * rig.width + u] < 25);
    }
}
