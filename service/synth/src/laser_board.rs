//! Board photos for the light plane's board method, with known truth: a calibration board at
//! random poses in a room, each photographed with the laser off and on; the line is the true
//! light plane met with the board (and with the floor behind it), of any colour, over room light
//! that changes a little between the two photos, a glint off the board, sensor noise and blur.
//! Owns these scenes; the board and the lens come from `target` and `render`.

use nalgebra::Vector3;
use opencv::core::{self, Mat, Vector, CV_8U};
use opencv::prelude::*;
use weldvision_api::Pattern;
use weldvision_geometry::rng::Rng;
use weldvision_geometry::{CameraModel, Plane, Rigid};

use super::calib::random_pose;
use super::render::{RenderOptions, Renderer};
use super::target::{for_pattern, Target};

/// How a rig and its room look.
#[derive(Debug, Clone)]
pub struct LaserBoardLook {
    /// The line's colour as gains per channel, BGR (red laser: `[0.15, 0.25, 1.0]`).
    pub colour: [f32; 3],
    /// The line's peak on white paper, grey levels above the paper (before clipping at 255).
    pub power: f32,
    /// The line's Gaussian σ across it on the board, mm.
    pub sigma_mm: f64,
    /// The room light on white paper per channel, BGR, grey levels.
    pub paper: [f32; 3],
    /// How much the room light changes between the two photos (a gain drawn in ±this).
    pub flicker: f32,
    /// Sensor noise σ, grey levels.
    pub noise: f64,
    /// Optics blur σ, px.
    pub blur_px: f64,
    /// A glint off the board: peak grey levels added (both photos), 0 for none.
    pub glint: f32,
    /// The floor behind the board, grey levels; the line falls on it too.
    pub floor: f32,
}

impl LaserBoardLook {
    /// A red line in daylight: the core saturates to white on the paper, the halo stays red.
    pub fn red_daylight() -> Self {
        LaserBoardLook {
            colour: [0.35, 0.45, 1.0],
            power: 160.0,
            sigma_mm: 0.6,
            paper: [168.0, 172.0, 175.0],
            flicker: 0.03,
            noise: 2.5,
            blur_px: 0.8,
            glint: 60.0,
            floor: 120.0,
        }
    }

    /// A faint green line on a dim board.
    pub fn green_dim() -> Self {
        LaserBoardLook {
            colour: [0.1, 1.0, 0.15],
            power: 70.0,
            sigma_mm: 0.8,
            paper: [120.0, 118.0, 125.0],
            flicker: 0.02,
            noise: 2.0,
            blur_px: 0.7,
            glint: 0.0,
            floor: 80.0,
        }
    }
}

/// A rig: the camera, the board, the true light plane and the poses the board was shot at.
pub struct LaserBoardScene {
    /// The camera (exact lens).
    pub camera: CameraModel,
    /// Image width and height, px.
    pub size: (usize, usize),
    /// The board.
    pub pattern: Pattern,
    /// The true light plane, camera frame (mm).
    pub plane: Plane,
    /// The board poses (grid → camera).
    pub poses: Vec<Rigid>,
    /// How it looks.
    pub look: LaserBoardLook,
    /// Seed of the noise and the room light.
    pub seed: u64,
}

/// The light plane through the point `at` (camera frame, mm) that the camera's optical axis
/// meets at `angle_deg` (the angle between the rays there and the plane), turned about the axis
/// by `roll_deg` (0: the line runs across the image).
pub fn light_plane(at: Vector3<f64>, angle_deg: f64, roll_deg: f64) -> Plane {
    let (a, r) = (angle_deg.to_radians(), roll_deg.to_radians());
    let n = Vector3::new(-r.sin() * a.cos(), r.cos() * a.cos(), a.sin());
    Plane { n, d: n.dot(&at) }
}

/// How the board poses are drawn.
#[derive(Debug, Clone, Copy)]
pub struct PoseDraw {
    /// How many poses.
    pub count: usize,
    /// The largest tilt of the board from square to the camera, degrees.
    pub max_tilt_deg: f64,
}

impl LaserBoardScene {
    /// `draw.count` random board poses (tilted up to `draw.max_tilt_deg`) whose grid the line
    /// crosses over at least half its width; `None` when no such poses are found.
    pub fn new(
        camera: CameraModel,
        size: (usize, usize),
        pattern: Pattern,
        plane: Plane,
        draw: PoseDraw,
        look: LaserBoardLook,
        seed: u64,
    ) -> Option<Self> {
        let (count, max_tilt_deg) = (draw.count, draw.max_tilt_deg);
        let target = for_pattern(&pattern)?;
        let mut rng = Rng::new(seed);
        let mut poses = Vec::new();
        for _ in 0..count * 200 {
            if poses.len() == count {
                break;
            }
            let Some(pose) = random_pose(&camera, size, target.as_ref(), max_tilt_deg, &mut rng)
            else {
                continue;
            };
            if crosses(&pattern, &plane, &pose) {
                poses.push(pose);
            }
        }
        (poses.len() == count).then_some(LaserBoardScene {
            camera,
            size,
            pattern,
            plane,
            poses,
            look,
            seed,
        })
    }

    /// Pose `k`'s two photos, 8-bit BGR: (laser off, laser on).
    pub fn photos(&self, k: usize) -> opencv::Result<(Mat, Mat)> {
        let Some(pose) = self.poses.get(k) else {
            return Err(opencv::Error::new(
                core::StsOutOfRange,
                format!("pose {k} of {}", self.poses.len()),
            ));
        };
        let target = for_pattern(&self.pattern).ok_or_else(|| {
            opencv::Error::new(core::StsBadArg, "no synthetic board for this pattern")
        })?;
        let (w, h) = self.size;
        let renderer = Renderer::new(self.camera.clone(), w, h, 3);
        let clean = |background: f32| RenderOptions {
            blur_px: self.look.blur_px,
            noise: 0.0,
            background,
            exposure: 1.0 / 255.0,
            seed: 0,
        };
        // Reflectance of the board (0 off it), where the board is, and the line's profile on it.
        let reflect = renderer.render_float(target.as_ref(), pose, &clean(0.0))?;
        let cover = renderer.render_float(&Cover(target.as_ref()), pose, &clean(0.0))?;
        let grid_plane = self.plane.moved(&pose.inverse());
        let line = renderer.render_float(
            &Line {
                board: target.as_ref(),
                plane: grid_plane,
                sigma: self.look.sigma_mm,
                extent: None,
            },
            pose,
            &clean(0.0),
        )?;
        // The floor: a large plain plane 40 % farther than the board, square to the axis.
        let floor_pose = Rigid::new(
            nalgebra::Matrix3::identity(),
            Vector3::new(-5000.0, -5000.0, pose.t.z * 1.4),
        );
        let floor = Line {
            board: &Plain,
            plane: self.plane.moved(&floor_pose.inverse()),
            sigma: self.look.sigma_mm * 1.4,
            extent: Some(10000.0),
        };
        let floor_line = renderer.render_float(&floor, &floor_pose, &clean(0.0))?;
        let mut rng = Rng::new(self.seed.wrapping_mul(1000).wrapping_add(k as u64));
        let gain = 1.0 + rng.range(-1.0, 1.0) as f32 * self.look.flicker;
        let glint_at = (
            rng.range(0.3, 0.7) * w as f64,
            rng.range(0.3, 0.7) * h as f64,
        );
        let (refl, cov, ln, fl) = (
            reflect.data_typed::<f32>()?,
            cover.data_typed::<f32>()?,
            line.data_typed::<f32>()?,
            floor_line.data_typed::<f32>()?,
        );
        let look = &self.look;
        let mut off = vec![[0f32; 3]; w * h];
        let mut on = vec![[0f32; 3]; w * h];
        for i in 0..w * h {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let g2 = ((x - glint_at.0).powi(2) + (y - glint_at.1).powi(2)) / (2.0 * 40f64.powi(2));
            let glint = look.glint * (-g2).exp() as f32 * cov[i];
            for c in 0..3 {
                let room = look.paper[c] * refl[i] + look.floor * (1.0 - cov[i]) + glint;
                let laser = look.colour[c] * look.power * (ln[i] + 0.6 * fl[i] * (1.0 - cov[i]));
                off[i][c] = room + (look.noise * rng.normal()) as f32;
                on[i][c] = room * gain + laser + (look.noise * rng.normal()) as f32;
            }
        }
        Ok((to_bgr(&off, h)?, to_bgr(&on, h)?))
    }
}

/// True when the light plane crosses the grid over at least half its width.
fn crosses(pattern: &Pattern, plane: &Plane, pose: &Rigid) -> bool {
    let g = plane.moved(&pose.inverse());
    let s = pattern.square_mm;
    let (w, h) = (
        (pattern.cols as f64 - 1.0) * s,
        (pattern.rows as f64 - 1.0) * s,
    );
    // Points of the grid rectangle on the line (n·(x, y, 0) = d), sampled along its edges.
    let inside = (0..=200)
        .filter(|&i| {
            let t = i as f64 / 200.0;
            let (x, y) = if g.n.x.abs() < g.n.y.abs() {
                let x = t * w;
                (x, (g.d - g.n.x * x) / g.n.y)
            } else {
                let y = t * h;
                ((g.d - g.n.y * y) / g.n.x, y)
            };
            (0.1 * w..=0.9 * w).contains(&x) && (0.1 * h..=0.9 * h).contains(&y)
        })
        .count();
    inside > 100
}

fn to_bgr(v: &[[f32; 3]], h: usize) -> opencv::Result<Mat> {
    let mut planes = Vector::<Mat>::new();
    for c in 0..3 {
        let data: Vec<f32> = v.iter().map(|p| p[c]).collect();
        let m = Mat::from_slice(&data)?.reshape(1, h as i32)?.try_clone()?;
        let mut out = Mat::default();
        m.convert_to(&mut out, CV_8U, 1.0, 0.0)?;
        planes.push(out);
    }
    let mut bgr = Mat::default();
    core::merge(&planes, &mut bgr)?;
    Ok(bgr)
}

/// 1 on the board, nothing off it.
struct Cover<'a>(&'a dyn Target);

impl Target for Cover<'_> {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        self.0.reflectance(x, y).map(|_| 1.0)
    }
    fn extent(&self) -> (f64, f64, f64, f64) {
        self.0.extent()
    }
}

/// White everywhere (the floor).
struct Plain;

impl Target for Plain {
    fn reflectance(&self, _: f64, _: f64) -> Option<f32> {
        Some(1.0)
    }
    fn extent(&self) -> (f64, f64, f64, f64) {
        (0.0, 0.0, 10000.0, 10000.0)
    }
}

/// The laser line on a board: the board's reflectance times a Gaussian of the in-plane distance
/// from where the light plane (grid frame) meets the board.
struct Line<'a> {
    board: &'a dyn Target,
    plane: Plane,
    sigma: f64,
    extent: Option<f64>,
}

impl Target for Line<'_> {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let r = self.board.reflectance(x, y)?;
        let m = (self.plane.n.x.powi(2) + self.plane.n.y.powi(2)).sqrt();
        if m < 1e-9 {
            return Some(0.0);
        }
        let d = (self.plane.n.x * x + self.plane.n.y * y - self.plane.d) / m;
        Some(r * (-(d * d) / (2.0 * self.sigma * self.sigma)).exp() as f32)
    }
    fn extent(&self) -> (f64, f64, f64, f64) {
        match self.extent {
            Some(e) => (0.0, 0.0, e, e),
            None => self.board.extent(),
        }
    }
}
