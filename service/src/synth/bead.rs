//! Synthetic weld-bead sequences with known truth per frame: a bead band on the work surface seen by the virtual torch camera.
//! Owns what a bead looks like (reflectance, glare, spatter) and its truth; never measures, never touches vision/.

use nalgebra::{Point2, Vector2, Vector3};
use opencv::core::{Mat, CV_32F, CV_8U};
use opencv::prelude::*;

use super::render::{RenderOptions, Renderer};
use super::rng::Rng;
use super::target::Target;
use super::torch::TorchRig;
use crate::geometry::Rigid;

/// How a bead sequence looks and moves.
#[derive(Debug, Clone)]
pub struct BeadOptions {
    /// Smallest and largest bead width over the sequence, mm (varies smoothly frame to frame).
    pub width_mm: (f64, f64),
    /// Amplitude of the slow sideways drift of the bead's centre line, mm.
    pub drift_mm: f64,
    /// How far the work moves along the bead between frames, mm (texture and ripples travel).
    pub travel_mm_per_frame: f64,
    /// Reflectance of the base metal and of the bead.
    pub base: f32,
    pub bead: f32,
    /// Width of the linear reflectance ramp at the bead's toe, mm (symmetric about the true edge).
    pub toe_mm: f64,
    /// Waviness of each edge about its true line (1.7 mm period, zero mean over the view), mm.
    pub edge_wave_mm: f64,
    /// A bright radial arc glare near one end of the bead.
    pub glare: bool,
    /// Spatter dots per frame.
    pub spatter: usize,
    pub render: RenderOptions,
    /// Renderer samples per pixel along each axis.
    pub supersample: usize,
    /// The torch camera's frame size, pixels (the PAW paper's 800×600 by default).
    pub size: (usize, usize),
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
        }
    }
}

/// One rendered frame and its truth.
pub struct BeadFrame {
    /// 8-bit grey, the rig's image size.
    pub image: Mat,
    /// Distance between the two edge lines on the work surface, mm.
    pub width_mm: f64,
    /// Two points on each true edge line in the grid frame (z = 0), mm: `[edge][point]`.
    /// Edge 0 is on the side of −normal, edge 1 on +normal (normal = bead direction turned +90°).
    pub edges_grid_mm: [[[f64; 2]; 2]; 2],
}

/// A sequence of bead frames seen through [`TorchRig::paw_like_sized`]`(18°, …)`.
pub struct BeadScene {
    pub rig: TorchRig,
    /// The bead's direction in the image at the image centre, degrees from +u towards +v.
    pub angle_deg: f64,
    /// The bead's direction on the work surface (grid frame), unit.
    pub dir_grid: [f64; 2],
    pub frames: Vec<BeadFrame>,
}

/// The bead as reflectance over the grid plane for one frame.
pub struct BeadTarget {
    /// A point of the sequence's reference centre line and the unit direction along the bead.
    pub centre: Vector2<f64>,
    pub dir: Vector2<f64>,
    /// Sideways offset of this frame's centre line along the normal, mm.
    pub offset_mm: f64,
    pub half_width_mm: f64,
    /// Along-bead shift of texture and ripples (the work travelling), mm.
    pub travel_mm: f64,
    pub base: f32,
    pub bead: f32,
    /// Texture waves: (wave vector in cycles/mm along (s, t), phase, amplitude).
    base_waves: Vec<([f64; 2], f64, f64)>,
    bead_waves: Vec<([f64; 2], f64, f64)>,
    ripple_phase: f64,
    edge_phase: [f64; 2],
    toe_mm: f64,
    edge_wave_mm: f64,
}

/// Ripple spacing along the bead and how much they bow towards the edges.
const RIPPLE_MM: f64 = 0.9;
const RIPPLE_BOW: f64 = 0.15;

impl BeadTarget {
    fn normal(&self) -> Vector2<f64> {
        Vector2::new(-self.dir.y, self.dir.x)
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
        let near = (t.abs() - edge).abs() < self.toe_mm + self.edge_wave_mm + 1e-3;
        if near && self.edge_wave_mm > 0.0 {
            let side = usize::from(t > 0.0);
            edge += self.edge_wave_mm * (tau * s / 1.7 + self.edge_phase[side]).sin();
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
        let rig = TorchRig::paw_like_sized(18.0, opts.size.0, opts.size.1);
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
            rng.range(70.0, 90.0),
            rng.range(20.0, 28.0),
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
                bead: opts.bead,
                base_waves: base_waves.clone(),
                bead_waves: bead_waves.clone(),
                ripple_phase,
                edge_phase,
                toe_mm: opts.toe_mm,
                edge_wave_mm: opts.edge_wave_mm,
            };
            let ro = RenderOptions {
                seed: seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
                ..opts.render.clone()
            };
            let mut image = renderer.render(&target, &cw, &ro)?;
            let mut fx = Rng::new(ro.seed ^ 0x5EED);
            if opts.glare || opts.spatter > 0 {
                let glare_at = opts
                    .glare
                    .then(|| plane_to_pixel(&rig, &cw, centre + dir * 7.0 + normal * offset))
                    .flatten();
                image = add_effects(&image, glare_at, opts.spatter, &mut fx)?;
            }
            let edge = |side: f64| -> [[f64; 2]; 2] {
                let c = centre + normal * (offset + side * width / 2.0);
                let (a, b) = (c - dir * 5.0, c + dir * 5.0);
                [[a.x, a.y], [b.x, b.y]]
            };
            frames.push(BeadFrame {
                image,
                width_mm: width,
                edges_grid_mm: [edge(-1.0), edge(1.0)],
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
}

/// Image-plane effects after rendering: a radial arc glare (saturating) and spatter dots.
fn add_effects(
    image: &Mat,
    glare_at: Option<[f64; 2]>,
    spatter: usize,
    rng: &mut Rng,
) -> opencv::Result<Mat> {
    let (w, h) = (image.cols() as usize, image.rows() as usize);
    let mut f = Mat::default();
    image.convert_to(&mut f, CV_32F, 1.0, 0.0)?;
    let data = f.data_typed_mut::<f32>()?;
    if let Some([gu, gv]) = glare_at {
        let amp = 140.0 * rng.range(0.8, 1.2);
        let (s1, s2) = (45.0f64, 150.0f64);
        for (i, p) in data.iter_mut().enumerate() {
            let (du, dv) = ((i % w) as f64 - gu, (i / w) as f64 - gv);
            let r2 = du * du + dv * dv;
            *p +=
                (amp * (-r2 / (2.0 * s1 * s1)).exp() + 30.0 * (-r2 / (2.0 * s2 * s2)).exp()) as f32;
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
    let mut out = Mat::default();
    f.convert_to(&mut out, CV_8U, 1.0, 0.0)?;
    Ok(out)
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
}
