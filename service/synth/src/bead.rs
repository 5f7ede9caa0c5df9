//! Synthetic weld-bead sequences with known truth per frame: a bead band on the work surface seen by the virtual torch camera.
//! Owns what a bead looks like (reflectance, glare, spatter), its exact truth (edges as functions along the bead)
//! and the easy and harder presets; the harder look's effects live in bead_look.rs. Never measures, never touches vision/.

use nalgebra::{Point2, Vector2, Vector3};
use opencv::core::{Mat, CV_32F, CV_8U};
use opencv::prelude::*;

pub use super::bead_look::HdrSensor;
use super::bead_look::{EdgeShape, Glow, HeatTint, Post};
use super::render::{RenderOptions, Renderer};
use super::target::Target;
use super::torch::TorchRig;
use weldvision_geometry::rng::Rng;
use weldvision_geometry::Rigid;

/// How a bead sequence looks and moves.
#[derive(Debug, Clone)]
pub struct BeadOptions {
    /// Smallest and largest bead width over the sequence, mm (varies smoothly frame to frame).
    pub width_mm: (f64, f64),
    /// Amplitude of the slow sideways drift of the bead's centre line, mm.
    pub drift_mm: f64,
    /// How far the work moves along the bead between frames, mm (texture and ripples travel).
    pub travel_mm_per_frame: f64,
    /// Reflectance of the base metal.
    pub base: f32,
    /// Reflectance of the bead at `contrast` 1.
    pub bead: f32,
    /// Width of the linear reflectance ramp at the bead's toe, mm (symmetric about the true edge).
    pub toe_mm: f64,
    /// Waviness of each edge about its true line (1.7 mm period, zero mean over the view), mm.
    pub edge_wave_mm: f64,
    /// A bright radial arc glare near one end of the bead.
    pub glare: bool,
    /// Spatter dots per frame.
    pub spatter: usize,
    /// Renderer options (blur, noise, background, exposure); their `seed` is replaced by one
    /// derived per frame from the scene's seed.
    pub render: RenderOptions,
    /// Renderer samples per pixel along each axis.
    pub supersample: usize,
    /// The torch camera's frame size, pixels (the PAW paper's 800×600 by default).
    pub size: (usize, usize),
    /// Peak of each edge's ripple about its straight line, mm (0 = straight; harder: 0.12). Each
    /// edge, with its own phases, is a sum of 2–3 sinusoids in the along-bead coordinate (travel
    /// included, so the ripple moves with the work): the width varies locally along the bead.
    pub ripple_mm: f64,
    /// Smallest and largest period of the ripple's sinusoids, mm.
    pub ripple_period_mm: (f64, f64),
    /// Peak of the diagonal heat-tint bands over plate and bead, fraction of reflectance (0 = none;
    /// harder: 0.25): smooth bands at 30–60° to the bead, period 1.5–4 mm, crossing both edges.
    pub heat_tint: f64,
    /// A broad arc glow near the pool (the +dir end, where the glare sits) whose radius covers
    /// both edges and which saturates the image near the pool.
    pub edge_glare: bool,
    /// Factor on the bead's reflectance above the base metal's (1 = `bead` as given).
    pub contrast: f64,
    /// Motion blur along the bead's image direction (at the image centre): length of the line
    /// kernel, pixels (below 1 = none).
    pub travel_blur_px: f64,
    /// Darkening at the image corners: they are at `1 − vignetting` of the centre, with a smooth
    /// quadratic radial falloff (0 = none).
    pub vignetting: f64,
    /// Factor on the torch camera's focal length (1 = ≈ 0.025 mm/px at the image centre; 2.5 =
    /// 0.01 mm/px, 0.25 = 0.1 mm/px).
    pub focal_scale: f64,
    /// Factor on the periods of the width's variation over frames (1 = the default's slow
    /// change; 0.2 changes it five times faster).
    pub width_tempo: f64,
    /// Where along the bead the pool (the arc glare and the glow) sits, mm from the image
    /// centre towards the bead's direction (negative: behind the centre).
    pub pool_mm: f64,
    /// The glow's radius over both edges, as a fraction of the bead's width in pixels at the pool.
    pub glow_radius: f64,
    /// An HDR sensor: frames come as its 16-bit counts (CV_16UC1) instead of 8-bit grey.
    pub sensor: Option<HdrSensor>,
}

impl Default for BeadOptions {
    fn default() -> Self {
        Self {
            width_mm: (5.5, 6.5),
            drift_mm: 0.5,
            travel_mm_per_frame: 0.04,
            base: 0.32,
            bead: 0.62,
            toe_mm: 0.03,
            edge_wave_mm: 0.004,
            glare: true,
            spatter: 6,
            render: RenderOptions::default(),
            supersample: 2,
            size: (800, 600),
            ripple_mm: 0.0,
            ripple_period_mm: (2.0, 4.0),
            heat_tint: 0.0,
            edge_glare: false,
            contrast: 1.0,
            travel_blur_px: 0.0,
            vignetting: 0.0,
            focal_scale: 1.0,
            width_tempo: 1.0,
            pool_mm: POOL_MM,
            glow_radius: 0.55,
            sensor: None,
        }
    }
}

impl BeadOptions {
    /// A bead that looks like a real one and is hard to track: rippled soft edges (0.12 mm peak,
    /// 2–4 mm periods, 0.12 mm toe), heat-tint bands (25 %), a glow over both edges at the pool,
    /// bead − base contrast 0.35 of the default's, 5 px travel blur, corners at 65 %, ten spatter
    /// dots and the default sensor noise; 800×600, the default widths, drift and travel.
    pub fn harder() -> Self {
        Self {
            toe_mm: 0.12,
            spatter: 10,
            ripple_mm: 0.12,
            ripple_period_mm: (2.0, 4.0),
            heat_tint: 0.25,
            edge_glare: true,
            contrast: 0.35,
            travel_blur_px: 5.0,
            vignetting: 0.35,
            ..Self::default()
        }
    }

    /// The bead's reflectance after `contrast` (exactly `bead` at contrast 1).
    fn bead_reflectance(&self) -> f32 {
        if self.contrast == 1.0 {
            self.bead
        } else {
            (self.base as f64 + self.contrast * (self.bead as f64 - self.base as f64)) as f32
        }
    }
}

/// One rendered frame and its truth.
pub struct BeadFrame {
    /// 8-bit grey (16-bit counts with an HDR sensor), the rig's image size.
    pub image: Mat,
    /// Distance between the two edge lines on the work surface, mm.
    pub width_mm: f64,
    /// Two points on each true edge line in the grid frame (z = 0), mm: `[edge][point]`.
    /// Edge 0 is on the side of −normal, edge 1 on +normal (normal = bead direction turned +90°).
    /// Straight lines: the true edges ripple about them (see [`Self::truth`]).
    pub edges_grid_mm: [[[f64; 2]; 2]; 2],
    /// The exact edges along the bead, as the renderer drew them.
    pub truth: BeadTruth,
}

/// One frame's exact truth: the two edges as functions of the along-bead coordinate, evaluated
/// by the very functions the renderer draws with. Coordinates of a grid-plane point p (mm):
/// along s = (p − centre)·dir, across t = (p − centre)·normal, normal = dir turned +90°.
#[derive(Debug, Clone)]
pub struct BeadTruth {
    centre: Vector2<f64>,
    dir: Vector2<f64>,
    offset_mm: f64,
    half_width_mm: f64,
    travel_mm: f64,
    edges: EdgeShape,
    /// Where the arc glare is centred (pixels), when there is glare.
    pub glare_px: Option<[f64; 2]>,
    /// Sigma of the glow over both edges, pixels (0 without `edge_glare`).
    pub glow_sigma_px: f64,
}

impl BeadTruth {
    /// The along-bead coordinate of a grid-plane point, mm (without the frame's travel).
    pub fn along_of(&self, p_grid: [f64; 2]) -> f64 {
        (Vector2::new(p_grid[0], p_grid[1]) - self.centre).dot(&self.dir)
    }

    /// The across-bead coordinate of a grid-plane point, mm (along the normal).
    pub fn across_of(&self, p_grid: [f64; 2]) -> f64 {
        (Vector2::new(p_grid[0], p_grid[1]) - self.centre).dot(&self.normal())
    }

    /// The grid-plane point at (along, across), mm.
    pub fn point(&self, along_mm: f64, across_mm: f64) -> [f64; 2] {
        let p = self.centre + self.dir * along_mm + self.normal() * across_mm;
        [p.x, p.y]
    }

    /// The across coordinates t of edge 0 (−normal side) and edge 1 (+normal side) at
    /// `along_mm` (as from [`Self::along_of`]; the frame's travel is added here), mm.
    pub fn edges_at(&self, along_mm: f64) -> [f64; 2] {
        let s = along_mm + self.travel_mm;
        let hw = self.half_width_mm;
        [
            self.offset_mm - self.edges.outward(0, s, hw),
            self.offset_mm + self.edges.outward(1, s, hw),
        ]
    }

    /// The grid-plane points of both edges at `along_mm`.
    pub fn edge_points(&self, along_mm: f64) -> [[f64; 2]; 2] {
        self.edges_at(along_mm).map(|t| self.point(along_mm, t))
    }

    /// The bead's local width at `along_mm`, mm.
    pub fn local_width_mm(&self, along_mm: f64) -> f64 {
        let [t0, t1] = self.edges_at(along_mm);
        t1 - t0
    }

    /// Mean, least and greatest local width sampled every `step_mm` from `from_mm` to `to_mm`
    /// (just `from_mm` when the range or step is empty).
    pub fn stats(&self, from_mm: f64, to_mm: f64, step_mm: f64) -> (f64, f64, f64) {
        let n = if step_mm > 0.0 && to_mm > from_mm {
            ((to_mm - from_mm) / step_mm).floor() as usize
        } else {
            0
        };
        let widths = (0..=n).map(|i| self.local_width_mm(from_mm + i as f64 * step_mm));
        let (sum, lo, hi) = widths.fold((0.0, f64::INFINITY, f64::NEG_INFINITY), |a, w| {
            (a.0 + w, a.1.min(w), a.2.max(w))
        });
        (sum / (n + 1) as f64, lo, hi)
    }

    fn normal(&self) -> Vector2<f64> {
        Vector2::new(-self.dir.y, self.dir.x)
    }
}

/// A sequence of bead frames seen through [`TorchRig::paw_like_sized`]`(18°, …)`.
pub struct BeadScene {
    /// The virtual torch whose camera sees the frames.
    pub rig: TorchRig,
    /// The bead's direction in the image at the image centre, degrees from +u towards +v.
    pub angle_deg: f64,
    /// The bead's direction on the work surface (grid frame), unit.
    pub dir_grid: [f64; 2],
    /// The rendered frames in order, each with its truth.
    pub frames: Vec<BeadFrame>,
}

/// The bead as reflectance over the grid plane for one frame.
pub struct BeadTarget {
    /// A point of the sequence's reference centre line, grid frame, mm.
    pub centre: Vector2<f64>,
    /// Unit direction along the bead, grid frame.
    pub dir: Vector2<f64>,
    /// Sideways offset of this frame's centre line along the normal, mm.
    pub offset_mm: f64,
    /// Half the bead's width before edge wave and ripple, mm.
    pub half_width_mm: f64,
    /// Along-bead shift of texture and ripples (the work travelling), mm.
    pub travel_mm: f64,
    /// Reflectance of the base metal.
    pub base: f32,
    /// Reflectance of the bead.
    pub bead: f32,
    /// Texture waves: (wave vector in cycles/mm along (s, t), phase, amplitude).
    base_waves: Vec<([f64; 2], f64, f64)>,
    bead_waves: Vec<([f64; 2], f64, f64)>,
    ripple_phase: f64,
    toe_mm: f64,
    edges: EdgeShape,
    tint: Option<HeatTint>,
}

/// Ripple spacing along the bead and how much they bow towards the edges.
const RIPPLE_MM: f64 = 0.9;
const RIPPLE_BOW: f64 = 0.15;

/// How far ahead of the image centre, along the bead, the arc glare (the pool) sits, mm.
const POOL_MM: f64 = 7.0;

/// Mixed into the seed for the harder look's draws, which never touch the default look's.
const LOOK_SEED: u64 = 0x4841_5244_4552;
const GLOW_SEED: u64 = 0x0061_7263;

impl BeadTarget {
    fn normal(&self) -> Vector2<f64> {
        Vector2::new(-self.dir.y, self.dir.x)
    }

    /// This frame's truth (the glare fields are filled in by the scene).
    fn truth(&self) -> BeadTruth {
        BeadTruth {
            centre: self.centre,
            dir: self.dir,
            offset_mm: self.offset_mm,
            half_width_mm: self.half_width_mm,
            travel_mm: self.travel_mm,
            edges: self.edges.clone(),
            glare_px: None,
            glow_sigma_px: 0.0,
        }
    }
}

fn waves(w: &[([f64; 2], f64, f64)], s: f64, t: f64) -> f64 {
    w.iter()
        .map(|(k, ph, a)| a * (std::f64::consts::TAU * (k[0] * s + k[1] * t) + ph).cos())
        .sum()
}

impl Target for BeadTarget {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let p = Vector2::new(x, y) - self.centre;
        let s = p.dot(&self.dir) + self.travel_mm;
        let t = p.dot(&self.normal()) - self.offset_mm;
        let tau = std::f64::consts::TAU;
        let mut edge = self.half_width_mm;
        let near = (t.abs() - edge).abs() < self.toe_mm + self.edges.reach() + 1e-3;
        if near {
            edge = self.edges.outward(usize::from(t > 0.0), s, edge);
        }
        let outside = t.abs() - edge;
        let m = if self.toe_mm > 0.0 {
            (0.5 - outside / self.toe_mm).clamp(0.0, 1.0)
        } else if outside < 0.0 {
            1.0
        } else {
            0.0
        };
        let base = || self.base as f64 * (1.0 + waves(&self.base_waves, s, t));
        let bead = || {
            let ripple =
                0.05 * (tau * (s + RIPPLE_BOW * t * t) / RIPPLE_MM + self.ripple_phase).cos();
            self.bead as f64 * (1.0 + ripple + waves(&self.bead_waves, s, t))
        };
        let r = if m <= 0.0 {
            base()
        } else if m >= 1.0 {
            bead()
        } else {
            base() * (1.0 - m) + bead() * m
        };
        let r = match &self.tint {
            Some(tint) => r * tint.factor(s, t),
            None => r,
        };
        Some(r as f32)
    }

    fn extent(&self) -> (f64, f64, f64, f64) {
        let r = 40.0;
        (
            self.centre.x - r,
            self.centre.y - r,
            self.centre.x + r,
            self.centre.y + r,
        )
    }
}

/// Where the pixel's ray meets the grid plane z = 0 (grid frame, mm).
pub fn pixel_on_plane(rig: &TorchRig, cw: &Rigid, u: f64, v: f64) -> Option<Vector2<f64>> {
    let n = rig.camera.undistort(Point2::new(u, v))?;
    let inv = cw.inverse();
    let d = inv.r * Vector3::new(n.x, n.y, 1.0);
    if d.z.abs() < 1e-12 {
        return None;
    }
    let s = -inv.t.z / d.z;
    (s > 0.0).then(|| Vector2::new(inv.t.x + s * d.x, inv.t.y + s * d.y))
}

/// The pixel of a grid-plane point.
pub fn plane_to_pixel(rig: &TorchRig, cw: &Rigid, p: Vector2<f64>) -> Option<[f64; 2]> {
    rig.camera
        .project(&cw.apply(&Vector3::new(p.x, p.y, 0.0)))
        .map(|q| [q.x, q.y])
}

fn random_waves(rng: &mut Rng, n: usize, amp: f64) -> Vec<([f64; 2], f64, f64)> {
    (0..n)
        .map(|_| {
            let wl = rng.range(0.3, 3.0);
            let a = rng.range(0.0, std::f64::consts::TAU);
            (
                [a.cos() / wl, a.sin() / wl],
                rng.range(0.0, std::f64::consts::TAU),
                amp * rng.range(0.5, 1.0),
            )
        })
        .collect()
}

impl BeadScene {
    /// Renders `n_frames` of a bead running across the image at `angle_deg` (in the image, from
    /// +u towards +v) through the image centre, deterministic from `seed`.
    pub fn generate(
        n_frames: usize,
        seed: u64,
        angle_deg: f64,
        opts: &BeadOptions,
    ) -> opencv::Result<BeadScene> {
        let bad = |m: &str| opencv::Error::new(opencv::core::StsBadArg, m.to_string());
        let rig = TorchRig::paw_like_scaled(18.0, opts.size.0, opts.size.1, opts.focal_scale);
        let cw = rig.cw();
        let (w, h) = (rig.width, rig.height);
        let (cu, cv) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
        let a = angle_deg.to_radians();
        let centre =
            pixel_on_plane(&rig, &cw, cu, cv).ok_or_else(|| bad("image centre off the plane"))?;
        let ahead = pixel_on_plane(&rig, &cw, cu + 100.0 * a.cos(), cv + 100.0 * a.sin())
            .ok_or_else(|| bad("bead direction off the plane"))?;
        let dir = (ahead - centre).normalize();
        let normal = Vector2::new(-dir.y, dir.x);

        let mut rng = Rng::new(seed);
        let tau = std::f64::consts::TAU;
        let (p1, p2, p3) = (
            opts.width_tempo * rng.range(70.0, 90.0),
            opts.width_tempo * rng.range(20.0, 28.0),
            rng.range(100.0, 140.0),
        );
        let (f1, f2, f3) = (
            rng.range(0.0, tau),
            rng.range(0.0, tau),
            rng.range(0.0, tau),
        );
        let base_waves = random_waves(&mut rng, 4, 0.02);
        let bead_waves = random_waves(&mut rng, 3, 0.02);
        let ripple_phase = rng.range(0.0, tau);
        let edge_phase = [rng.range(0.0, tau), rng.range(0.0, tau)];
        let (wmin, wmax) = opts.width_mm;
        let (wmid, wamp) = ((wmin + wmax) / 2.0, (wmax - wmin) / 2.0);
        let (edges, tint) = harder_shapes(seed, edge_phase, opts);

        let renderer = Renderer::new(rig.camera.clone(), w, h, opts.supersample);
        let mut frames = Vec::with_capacity(n_frames);
        for k in 0..n_frames {
            let kf = k as f64;
            let width =
                wmid + wamp * (0.7 * (tau * kf / p1 + f1).sin() + 0.3 * (tau * kf / p2 + f2).sin());
            let offset = opts.drift_mm * (tau * kf / p3 + f3).sin();
            let target = BeadTarget {
                centre,
                dir,
                offset_mm: offset,
                half_width_mm: width / 2.0,
                travel_mm: kf * opts.travel_mm_per_frame,
                base: opts.base,
                bead: opts.bead_reflectance(),
                base_waves: base_waves.clone(),
                bead_waves: bead_waves.clone(),
                ripple_phase,
                toe_mm: opts.toe_mm,
                edges: edges.clone(),
                tint: tint.clone(),
            };
            let ro = RenderOptions {
                seed: seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
                ..opts.render.clone()
            };
            let pool_px = plane_to_pixel(&rig, &cw, centre + dir * opts.pool_mm + normal * offset);
            let mut truth = target.truth();
            let glare_gain = opts.sensor.map_or(1.0, |s| s.glare_gain);
            let glow = opts
                .edge_glare
                .then(|| edge_glow(&rig, &truth, pool_px, opts, ro.seed))
                .flatten()
                .map(|g| Glow {
                    amp: g.amp * glare_gain,
                    ..g
                });
            let post = Post {
                travel_blur_px: opts.travel_blur_px,
                blur_angle_deg: angle_deg,
                vignetting: opts.vignetting,
                glow,
                noise: ro.noise,
                noise_seed: ro.seed,
            };
            let quiet = RenderOptions {
                noise: 0.0,
                ..ro.clone()
            };
            let mut fx = Rng::new(ro.seed ^ 0x5EED);
            let glare_at = opts.glare.then_some(pool_px).flatten();
            let effects = opts.glare || opts.spatter > 0;
            let image = if let Some(sensor) = &opts.sensor {
                // The same scene before any 8-bit step, into the HDR sensor's counts.
                let mut f = post.apply_float(renderer.render_float(&target, &cw, &quiet)?)?;
                if effects {
                    add_effects_float(&mut f, glare_at, opts.spatter, &mut fx, glare_gain)?;
                }
                sensor.expose(&f)?
            } else {
                let mut image = if post.any() {
                    post.apply(&renderer.render(&target, &cw, &quiet)?)?
                } else {
                    renderer.render(&target, &cw, &ro)?
                };
                if effects {
                    let mut f = Mat::default();
                    image.convert_to(&mut f, CV_32F, 1.0, 0.0)?;
                    add_effects_float(&mut f, glare_at, opts.spatter, &mut fx, 1.0)?;
                    image = Mat::default();
                    f.convert_to(&mut image, CV_8U, 1.0, 0.0)?;
                }
                image
            };
            truth.glare_px = (opts.glare || opts.edge_glare).then_some(pool_px).flatten();
            truth.glow_sigma_px = glow.map_or(0.0, |g| g.sigma_px);
            let edge = |side: f64| -> [[f64; 2]; 2] {
                let c = centre + normal * (offset + side * width / 2.0);
                let (a, b) = (c - dir * 5.0, c + dir * 5.0);
                [[a.x, a.y], [b.x, b.y]]
            };
            frames.push(BeadFrame {
                image,
                width_mm: width,
                edges_grid_mm: [edge(-1.0), edge(1.0)],
                truth,
            });
        }
        Ok(BeadScene {
            rig,
            angle_deg,
            dir_grid: [dir.x, dir.y],
            frames,
        })
    }

    /// The pixel of a grid-plane point in this scene's camera.
    pub fn pixel(&self, p: [f64; 2]) -> Option<[f64; 2]> {
        plane_to_pixel(&self.rig, &self.rig.cw(), Vector2::new(p[0], p[1]))
    }

    /// Pixels of the true edges' midpoints in frame `k` (the points a user would click).
    pub fn edge_midpoints_px(&self, k: usize) -> Option<[[f64; 2]; 2]> {
        let f = self.frames.get(k)?;
        let mid = |e: &[[f64; 2]; 2]| [(e[0][0] + e[1][0]) / 2.0, (e[0][1] + e[1][1]) / 2.0];
        Some([
            self.pixel(mid(&f.edges_grid_mm[0]))?,
            self.pixel(mid(&f.edges_grid_mm[1]))?,
        ])
    }

    /// Pixels of frame `k`'s two true edges at along-bead `along_mm` (see [`BeadTruth`]).
    pub fn edges_px(&self, k: usize, along_mm: f64) -> Option<[[f64; 2]; 2]> {
        let [a, b] = self.frames.get(k)?.truth.edge_points(along_mm);
        Some([self.pixel(a)?, self.pixel(b)?])
    }

    /// The along-bead range, mm, about the image centre over which both of frame `k`'s true
    /// edges lie inside the image by `margin_px` (10 px is the usual margin), sampled every
    /// 0.05 mm; `None` when they do not at the centre itself.
    pub fn visible_along_mm(&self, k: usize, margin_px: f64) -> Option<(f64, f64)> {
        const STEP_MM: f64 = 0.05;
        let (w, h) = (self.rig.width as f64, self.rig.height as f64);
        let fits = |p: &[f64; 2]| {
            (margin_px..=w - 1.0 - margin_px).contains(&p[0])
                && (margin_px..=h - 1.0 - margin_px).contains(&p[1])
        };
        let inside = |along: f64| self.edges_px(k, along).is_some_and(|e| e.iter().all(fits));
        if !inside(0.0) {
            return None;
        }
        let reach = |sign: f64| {
            let mut a = 0.0;
            while a < 200.0 && inside(sign * (a + STEP_MM)) {
                a += STEP_MM;
            }
            sign * a
        };
        Some((reach(-1.0), reach(1.0)))
    }
}

/// The harder look's edge shape and heat tint, drawn from their own generator so the default
/// look's draws (and frames) are untouched.
fn harder_shapes(
    seed: u64,
    edge_phase: [f64; 2],
    opts: &BeadOptions,
) -> (EdgeShape, Option<HeatTint>) {
    let mut look = Rng::new(seed ^ LOOK_SEED);
    let mut edges = EdgeShape::wave(opts.edge_wave_mm, edge_phase);
    if opts.ripple_mm > 0.0 {
        edges = edges.with_ripple(opts.ripple_mm, opts.ripple_period_mm, &mut look);
    }
    let tint = (opts.heat_tint > 0.0).then(|| HeatTint::new(opts.heat_tint, &mut look));
    (edges, tint)
}

/// The arc glow over both edges at the pool: radius `glow_radius` (0.55 by default) of the bead's
/// width in pixels there, so at the default the edges get ~0.7 of its peak and saturate near the
/// pool, while the image centre (some 2.3 radii away) gets next to nothing.
fn edge_glow(
    rig: &TorchRig,
    truth: &BeadTruth,
    at: Option<[f64; 2]>,
    opts: &BeadOptions,
    seed: u64,
) -> Option<Glow> {
    let at = at?;
    let cw = rig.cw();
    let px = |p: [f64; 2]| plane_to_pixel(rig, &cw, Vector2::new(p[0], p[1]));
    let [a, b] = truth.edge_points(opts.pool_mm);
    let (a, b) = (px(a)?, px(b)?);
    let width_px = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    let mut rng = Rng::new(seed ^ GLOW_SEED);
    Some(Glow {
        at,
        sigma_px: opts.glow_radius * width_px,
        amp: 220.0 * rng.range(0.9, 1.1),
    })
}

/// Image-plane effects after rendering, added to grey levels `f` (CV_32FC1): a radial arc
/// glare (saturating an 8-bit sensor; `glare_gain` times brighter for an HDR one) and spatter.
fn add_effects_float(
    f: &mut Mat,
    glare_at: Option<[f64; 2]>,
    spatter: usize,
    rng: &mut Rng,
    glare_gain: f64,
) -> opencv::Result<()> {
    let (w, h) = (f.cols() as usize, f.rows() as usize);
    let data = f.data_typed_mut::<f32>()?;
    if let Some([gu, gv]) = glare_at {
        let amp = 140.0 * rng.range(0.8, 1.2);
        let (amp, halo) = (amp * glare_gain, 30.0 * glare_gain);
        let (s1, s2) = (45.0f64, 150.0f64);
        for (i, p) in data.iter_mut().enumerate() {
            let (du, dv) = ((i % w) as f64 - gu, (i / w) as f64 - gv);
            let r2 = du * du + dv * dv;
            *p +=
                (amp * (-r2 / (2.0 * s1 * s1)).exp() + halo * (-r2 / (2.0 * s2 * s2)).exp()) as f32;
        }
    }
    for _ in 0..spatter {
        let (cu, cv) = (rng.range(0.0, w as f64), rng.range(0.0, h as f64));
        let r = rng.range(1.0, 2.5);
        let amp = rng.range(80.0, 170.0);
        let reach = (3.0 * r).ceil() as i64;
        for v in (cv as i64 - reach).max(0)..(cv as i64 + reach + 1).min(h as i64) {
            for u in (cu as i64 - reach).max(0)..(cu as i64 + reach + 1).min(w as i64) {
                let r2 = (u as f64 - cu).powi(2) + (v as f64 - cv).powi(2);
                data[v as usize * w + u as usize] += (amp * (-r2 / (2.0 * r * r)).exp()) as f32;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quick() -> BeadOptions {
        BeadOptions {
            supersample: 1,
            ..Default::default()
        }
    }

    #[test]
    fn the_bead_crosses_the_image_and_is_big() {
        for angle in [0.0, 60.0, -35.0, 90.0] {
            let scene = BeadScene::generate(2, 3, angle, &quick()).unwrap();
            let f = &scene.frames[0];
            assert!((5.5..=6.5).contains(&f.width_mm));
            let [a, b] = scene.edge_midpoints_px(0).unwrap();
            let sep = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            assert!(sep > 180.0 && sep < 300.0, "edges {sep} px apart");
            // Each edge line runs across the image: both ends ±5 mm away are far apart in pixels.
            for e in &f.edges_grid_mm {
                let (p, q) = (scene.pixel(e[0]).unwrap(), scene.pixel(e[1]).unwrap());
                let len = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt();
                assert!(len > 300.0, "edge spans {len} px");
                let dir = (q[1] - p[1]).atan2(q[0] - p[0]).to_degrees();
                let d = (dir - angle).rem_euclid(180.0);
                assert!(
                    d.min(180.0 - d) < 3.0,
                    "edge at {dir}° for a bead at {angle}°"
                );
            }
            // The bead is brighter than the base metal at its middle, darker outside.
            let px = |p: [f64; 2]| *f.image.at_2d::<u8>(p[1] as i32, p[0] as i32).unwrap() as f64;
            let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let out = [2.0 * a[0] - mid[0], 2.0 * a[1] - mid[1]];
            assert!(px(mid) > px(out) + 40.0, "{} vs {}", px(mid), px(out));
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_frames_and_widths_vary_smoothly() {
        let a = BeadScene::generate(3, 9, 10.0, &quick()).unwrap();
        let b = BeadScene::generate(3, 9, 10.0, &quick()).unwrap();
        for (x, y) in a.frames.iter().zip(&b.frames) {
            assert_eq!(x.width_mm, y.width_mm);
            assert_eq!(x.image.data_bytes().unwrap(), y.image.data_bytes().unwrap());
        }
        let dw = (a.frames[1].width_mm - a.frames[0].width_mm).abs();
        assert!(dw < 0.1, "width jumps {dw} mm between frames");
    }

    /// FNV-1a of a frame's bytes: a stable fingerprint of what the renderer drew.
    fn fnv1a(bytes: &[u8]) -> u64 {
        bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
        })
    }

    fn hash(f: &BeadFrame) -> u64 {
        fnv1a(f.image.data_bytes().unwrap())
    }

    /// Fingerprints of the default look recorded with the renderer as it was before the harder
    /// look existed: seed 9 at 10° (supersample 1) frames 0 and 1, seed 11 at 0° (default) frame 0.
    const DEFAULT_LOOK: [u64; 3] = [
        0xda9a_c4bd_2d2f_5ef8,
        0x5e51_f4a2_2b0f_0f62,
        0xb669_5ff8_3484_1639,
    ];

    #[test]
    fn the_default_look_is_unchanged_and_its_truth_is_the_straight_lines() {
        let q = BeadScene::generate(2, 9, 10.0, &quick()).unwrap();
        let d = BeadScene::generate(1, 11, 0.0, &BeadOptions::default()).unwrap();
        let got = [hash(&q.frames[0]), hash(&q.frames[1]), hash(&d.frames[0])];
        assert_eq!(got, DEFAULT_LOOK, "{got:016x?}");
        for f in &q.frames {
            let tr = &f.truth;
            let (mean, lo, hi) = tr.stats(-8.0, 8.0, 0.05);
            assert!(
                (mean - f.width_mm).abs() < 0.004,
                "{mean} vs {}",
                f.width_mm
            );
            assert!(hi - lo <= 0.016 + 1e-9, "{lo}..{hi}");
            for (side, e) in f.edges_grid_mm.iter().enumerate() {
                for p in e {
                    let t = tr.edges_at(tr.along_of(*p))[side];
                    assert!((t - tr.across_of(*p)).abs() <= 0.004 + 1e-9);
                }
            }
        }
    }

    /// Bilinear grey at a pixel position.
    fn grey(img: &Mat, p: [f64; 2]) -> f64 {
        let (u0, v0) = (p[0].floor(), p[1].floor());
        let (fu, fv) = (p[0] - u0, p[1] - v0);
        let at =
            |du: i32, dv: i32| *img.at_2d::<u8>(v0 as i32 + dv, u0 as i32 + du).unwrap() as f64;
        (at(0, 0) * (1.0 - fu) + at(1, 0) * fu) * (1.0 - fv)
            + (at(0, 1) * (1.0 - fu) + at(1, 1) * fu) * fv
    }

    /// Where the grey profile from `a` to `b` (pixels) rises most, px from `a`: the median of
    /// five parallel lines 2 px apart (against spatter), the gradient over ±1 px, and the
    /// centroid of the steepest stretch's gradient above half its peak (a linear toe's middle).
    fn steepest_rise(img: &Mat, a: [f64; 2], b: [f64; 2]) -> f64 {
        let len = dist(a, b);
        let d = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let n = (len / 0.25) as usize;
        let g: Vec<f64> = (0..=n)
            .map(|i| {
                let x = i as f64 * 0.25;
                let mut lines = [-4.0, -2.0, 0.0, 2.0, 4.0].map(|o| {
                    grey(
                        img,
                        [a[0] + d[0] * x - d[1] * o, a[1] + d[1] * x + d[0] * o],
                    )
                });
                lines.sort_by(f64::total_cmp);
                lines[2]
            })
            .collect();
        let grad = |i: usize| g[i + 4] - g[i - 4];
        let c = (4..n - 4)
            .max_by(|&i, &j| grad(i).total_cmp(&grad(j)))
            .unwrap();
        let half = grad(c) / 2.0;
        let (sw, swx) =
            (c.saturating_sub(24).max(4)..(c + 25).min(n - 4)).fold((0.0, 0.0), |(sw, swx), i| {
                let wgt = (grad(i) - half).max(0.0);
                (sw + wgt, swx + wgt * i as f64)
            });
        swx / sw * 0.25
    }

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    fn quick_harder() -> BeadOptions {
        BeadOptions {
            supersample: 1,
            ..BeadOptions::harder()
        }
    }

    #[test]
    fn the_harder_truth_agrees_with_the_rendered_edges_and_the_width_varies() {
        let scene = BeadScene::generate(2, 5, 10.0, &quick_harder()).unwrap();
        for (k, f) in scene.frames.iter().enumerate() {
            let tr = &f.truth;
            let (from, to) = scene.visible_along_mm(k, 10.0).unwrap();
            assert!(to - from > 12.0, "visible {from}..{to} mm");
            let (_, lo, hi) = tr.stats(from, to, 0.02);
            assert!(hi - lo >= 0.15, "frame {k}: local width {lo}..{hi} mm");
            let glare = tr.glare_px.unwrap();
            assert!(tr.glow_sigma_px > 50.0);
            let (mut away, mut good, mut worst) = (0, 0, 0.0f64);
            for i in 0..24 {
                let along = from + 0.5 + (to - from - 1.0) * i as f64 / 23.0;
                let [e0, e1] = scene.edges_px(k, along).unwrap();
                if dist(e0, glare).min(dist(e1, glare)) < 1.7 * tr.glow_sigma_px {
                    continue;
                }
                away += 1;
                // Each edge's profile runs from 1 mm outside it to 1 mm inside (bead brighter).
                let [t0, t1] = tr.edges_at(along);
                let px = |t: f64| scene.pixel(tr.point(along, t)).unwrap();
                let err = |(out, inn): (f64, f64), e: [f64; 2]| {
                    (steepest_rise(&f.image, px(out), px(inn)) - dist(px(out), e)).abs()
                };
                let err0 = err((t0 - 1.0, t0 + 1.0), e0);
                let err1 = err((t1 + 1.0, t1 - 1.0), e1);
                worst = worst.max(err0.max(err1));
                if err0 <= 1.5 && err1 <= 1.5 {
                    good += 1;
                } else {
                    eprintln!(
                        "frame {k} along {along:.2} mm: edges off by {err0:.2}, {err1:.2} px"
                    );
                }
            }
            assert!(
                away >= 10,
                "frame {k}: only {away} sections away from the glare"
            );
            assert!(
                good * 5 >= away * 4,
                "frame {k}: {good} of {away} sections agree"
            );
            eprintln!("frame {k}: {good} of {away} sections within 1.5 px, worst {worst:.2} px");
        }
    }

    /// Mean grey of the bead's middle minus the base metal's beside it, along ±2 mm of the centre.
    fn centre_contrast(scene: &BeadScene) -> f64 {
        let (f, tr) = (&scene.frames[0], &scene.frames[0].truth);
        let at = |along: f64, t: f64| grey(&f.image, scene.pixel(tr.point(along, t)).unwrap());
        let (mut bead, mut base, mut n) = (0.0, 0.0, 0.0);
        for i in 0..=40 {
            let along = -2.0 + 0.1 * i as f64;
            let [t0, t1] = tr.edges_at(along);
            for j in 0..=4 {
                let x = j as f64 / 4.0;
                bead += at(along, t0 + (0.3 + 0.4 * x) * (t1 - t0));
                base += (at(along, t0 - 0.5 - 0.5 * x) + at(along, t1 + 0.5 + 0.5 * x)) / 2.0;
                n += 1.0;
            }
        }
        (bead - base) / n
    }

    #[test]
    fn the_harder_look_has_at_most_half_the_contrast_and_glare_over_both_edges() {
        let easy = BeadScene::generate(1, 5, 10.0, &quick()).unwrap();
        let hard = BeadScene::generate(1, 5, 10.0, &quick_harder()).unwrap();
        let (ce, ch) = (centre_contrast(&easy), centre_contrast(&hard));
        assert!(
            ce > 50.0 && ch > 0.0 && ch <= 0.5 * ce,
            "contrast {ch} vs {ce}"
        );
        // At the pool the glow saturates the bead and spills over both edges onto the plate.
        let (f, tr) = (&hard.frames[0], &hard.frames[0].truth);
        let at = |along: f64, t: f64| grey(&f.image, hard.pixel(tr.point(along, t)).unwrap());
        let [t0, t1] = tr.edges_at(POOL_MM);
        for (inside, outside) in [(t0 + 0.3, t0 - 0.3), (t1 - 0.3, t1 + 0.3)] {
            let (g_in, g_out) = (at(POOL_MM, inside), at(POOL_MM, outside));
            assert!(
                g_in >= 245.0 && g_out >= 150.0,
                "{g_in}, {g_out} at an edge by the pool"
            );
        }
        let [u0, _] = tr.edges_at(-5.0);
        assert!(
            at(-5.0, u0 - 0.3) < 120.0,
            "the plate far from the pool is bright"
        );
    }

    #[test]
    fn the_same_seed_gives_the_same_harder_frames_and_truth() {
        let a = BeadScene::generate(2, 7, -20.0, &quick_harder()).unwrap();
        let b = BeadScene::generate(2, 7, -20.0, &quick_harder()).unwrap();
        let easy = BeadScene::generate(1, 7, -20.0, &quick()).unwrap();
        assert_ne!(hash(&a.frames[0]), hash(&easy.frames[0]));
        for (x, y) in a.frames.iter().zip(&b.frames) {
            assert_eq!(hash(x), hash(y));
            for along in [-6.0, -1.3, 0.0, 2.7, 5.0] {
                assert_eq!(x.truth.edges_at(along), y.truth.edges_at(along));
            }
        }
        // The ripple travels with the work: the next frame's edges are this one's shifted.
        let (t0, t1) = (&a.frames[0].truth, &a.frames[1].truth);
        let travel = quick_harder().travel_mm_per_frame;
        let w0 = t0.local_width_mm(1.0 + travel) - t0.local_width_mm(-3.0 + travel);
        let w1 = t1.local_width_mm(1.0) - t1.local_width_mm(-3.0);
        assert!((w0 - w1).abs() < 1e-9, "{w0} vs {w1}");
    }
}
