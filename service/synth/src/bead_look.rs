//! The harder bead look: rippled edges, heat-tint bands, travel blur, vignetting, an arc glow over both edges, and an HDR sensor's counts.
//! Owns those effects' shapes and the image post-processing; what a bead is, its truth and the sequence stay in bead.rs.

use opencv::core::{Mat, Point, BORDER_REFLECT, CV_16U, CV_32F, CV_8U};
use opencv::prelude::*;

use weldvision_geometry::rng::Rng;

const TAU: f64 = std::f64::consts::TAU;

/// Period of the default look's fine edge wave, mm.
const WAVE_PERIOD_MM: f64 = 1.7;

/// One sinusoid of a ripple: `amp · sin(τ · s / period + phase)`.
#[derive(Debug, Clone, Copy)]
struct Sine {
    period: f64,
    phase: f64,
    amp: f64,
}

/// The two edges' shapes about their straight lines as functions of the along-bead coordinate
/// s (travel included, so they move with the work): the default look's fine 1.7 mm wave and
/// the harder look's ripple. The renderer and the truth both call [`Self::outward`].
#[derive(Debug, Clone)]
pub struct EdgeShape {
    wave_mm: f64,
    wave_phase: [f64; 2],
    ripple: [Vec<Sine>; 2],
}

impl EdgeShape {
    /// Straight edges but for the fine wave of amplitude `wave_mm` (phases per side).
    pub fn wave(wave_mm: f64, wave_phase: [f64; 2]) -> Self {
        Self {
            wave_mm,
            wave_phase,
            ripple: [Vec::new(), Vec::new()],
        }
    }

    /// Adds to each edge (independent draws) a ripple of 2–3 sinusoids with periods in
    /// `period_mm`, their amplitudes summing to `amplitude_mm`: the ripple's peak approaches
    /// `amplitude_mm` and never exceeds it.
    pub fn with_ripple(mut self, amplitude_mm: f64, period_mm: (f64, f64), rng: &mut Rng) -> Self {
        let (lo, hi) = (
            period_mm.0.max(1e-3),
            period_mm.1.max(period_mm.0.max(1e-3)),
        );
        for side in &mut self.ripple {
            let n = 2 + usize::from(rng.uniform() < 0.5);
            let mut sines: Vec<Sine> = (0..n)
                .map(|_| Sine {
                    period: rng.range(lo, hi),
                    phase: rng.range(0.0, TAU),
                    amp: rng.range(0.5, 1.0),
                })
                .collect();
            let sum: f64 = sines.iter().map(|w| w.amp).sum();
            for w in &mut sines {
                w.amp *= amplitude_mm / sum;
            }
            *side = sines;
        }
        self
    }

    /// How far edge `side` (0: −normal, 1: +normal) lies out from the frame's centre line at
    /// along-bead `s`, mm, for a bead of half width `half_width_mm`.
    #[inline]
    pub fn outward(&self, side: usize, s: f64, half_width_mm: f64) -> f64 {
        let mut edge = half_width_mm;
        if self.wave_mm > 0.0 {
            edge += self.wave_mm * (TAU * s / WAVE_PERIOD_MM + self.wave_phase[side]).sin();
        }
        for w in &self.ripple[side] {
            edge += w.amp * (TAU * s / w.period + w.phase).sin();
        }
        edge
    }

    /// A bound on |outward − half width| for either edge, mm.
    pub fn reach(&self) -> f64 {
        let ripple = |side: &Vec<Sine>| side.iter().map(|w| w.amp.abs()).sum::<f64>();
        if self.ripple.iter().all(Vec::is_empty) {
            self.wave_mm
        } else {
            self.wave_mm + ripple(&self.ripple[0]).max(ripple(&self.ripple[1]))
        }
    }
}

/// Diagonal heat-tint bands over plate and bead alike: the reflectance factor
/// `1 + Σ a · sin(τ · k·(s, t) + φ)`, two smooth band sets (a dominant and a weaker one) at
/// 30–60° to the bead with periods 1.5–4 mm, their amplitudes summing to the tint's amplitude.
#[derive(Debug, Clone)]
pub struct HeatTint {
    /// (wave vector in cycles/mm along (s, t), phase, amplitude).
    bands: Vec<([f64; 2], f64, f64)>,
}

impl HeatTint {
    /// Draws the band sets for a tint of peak `amplitude` (fraction of reflectance).
    pub fn new(amplitude: f64, rng: &mut Rng) -> Self {
        // A dominant set and a weaker one, so they read as bands rather than a checker.
        let mut bands: Vec<([f64; 2], f64, f64)> = [(0.7, 1.0), (0.2, 0.4)]
            .into_iter()
            .map(|(lo, hi)| {
                let sign = if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
                let angle = sign * rng.range(30.0, 60.0).to_radians();
                let period = rng.range(1.5, 4.0);
                // Bands run at `angle` to the bead; the wave vector is across them.
                let k = [-angle.sin() / period, angle.cos() / period];
                (k, rng.range(0.0, TAU), rng.range(lo, hi))
            })
            .collect();
        let sum: f64 = bands.iter().map(|b| b.2).sum();
        for b in &mut bands {
            b.2 *= amplitude / sum;
        }
        Self { bands }
    }

    /// The reflectance factor at bead coordinates (s, t), mm.
    #[inline]
    pub fn factor(&self, s: f64, t: f64) -> f64 {
        1.0 + self
            .bands
            .iter()
            .map(|(k, ph, a)| a * (TAU * (k[0] * s + k[1] * t) + ph).sin())
            .sum::<f64>()
    }
}

/// A broad arc glow centred near the pool whose radius covers both edges: a flat-topped
/// (order-4) Gaussian, `amp · exp(−½ (r/σ)⁴)`, so it saturates both edges near the pool and
/// fades within ~1.7 σ instead of brightening the whole bead.
#[derive(Debug, Clone, Copy)]
pub struct Glow {
    /// Centre, pixels.
    pub at: [f64; 2],
    /// Radius σ, pixels: the glow is at 0.61 of its peak there.
    pub sigma_px: f64,
    /// Peak, grey levels (saturates with the bead under it).
    pub amp: f64,
}

/// Image-plane look applied to a noiseless render, in this order: travel blur, vignetting,
/// the arc glow, then the sensor noise the renderer would have added.
#[derive(Debug, Clone)]
pub struct Post {
    /// Length of the travel blur's line kernel, pixels (below 1 = none).
    pub travel_blur_px: f64,
    /// Direction of the travel blur in the image, degrees from +u towards +v.
    pub blur_angle_deg: f64,
    /// Corners at `1 − vignetting` of the centre, quadratic in the radius.
    pub vignetting: f64,
    /// The arc glow over both edges near the pool, if any.
    pub glow: Option<Glow>,
    /// Sensor-noise sigma, grey levels.
    pub noise: f64,
    /// Seed of the sensor noise: the one the renderer would have used.
    pub noise_seed: u64,
}

impl Post {
    /// Whether any image-plane effect of the harder look is on.
    pub fn any(&self) -> bool {
        self.travel_blur_px >= 1.0 || self.vignetting > 0.0 || self.glow.is_some()
    }

    /// Applies the look to an 8-bit noiseless render.
    pub fn apply(&self, image: &Mat) -> opencv::Result<Mat> {
        let mut f = Mat::default();
        image.convert_to(&mut f, CV_32F, 1.0, 0.0)?;
        let f = self.apply_float(f)?;
        let mut out = Mat::default();
        f.convert_to(&mut out, CV_8U, 1.0, 0.0)?;
        Ok(out)
    }

    /// Applies the look to a noiseless render's grey levels (CV_32FC1), neither rounded nor
    /// clipped after it.
    pub fn apply_float(&self, mut f: Mat) -> opencv::Result<Mat> {
        if self.travel_blur_px >= 1.0 {
            let kernel = line_kernel(self.travel_blur_px, self.blur_angle_deg)?;
            let mut blurred = Mat::default();
            opencv::imgproc::filter_2d(
                &f,
                &mut blurred,
                -1,
                &kernel,
                Point::new(-1, -1),
                0.0,
                BORDER_REFLECT,
            )?;
            f = blurred;
        }
        let (w, h) = (f.cols() as usize, f.rows() as usize);
        let data = f.data_typed_mut::<f32>()?;
        if self.vignetting > 0.0 {
            vignette(data, w, h, self.vignetting);
        }
        if let Some(g) = self.glow {
            glow(data, w, g);
        }
        let mut rng = Rng::new(self.noise_seed);
        for p in data.iter_mut() {
            *p += (self.noise * rng.normal()) as f32;
        }
        Ok(f)
    }
}

/// An HDR weld camera, exposed for the arc: linear counts of `bits` bits, the scene's white
/// (grey 255 of the 8-bit look) at `scene_share` of full scale, the arc's glare and glow
/// `glare_gain` times as bright as the 8-bit look draws them; what passes full scale clips.
/// The sensor noise is the look's, in the scene's grey levels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HdrSensor {
    /// Significant bits of a count (12–16).
    pub bits: u32,
    /// Where the scene's white falls, as a share of full scale.
    pub scene_share: f64,
    /// Factor on the glare's and the glow's brightness over the 8-bit look's.
    pub glare_gain: f64,
}

impl Default for HdrSensor {
    /// 12 bits, the scene in the lowest eighth, the glare four times the 8-bit look's: the glare
    /// outshines the scene without clipping the edges under it.
    fn default() -> Self {
        Self {
            bits: 12,
            scene_share: 0.125,
            glare_gain: 4.0,
        }
    }
}

impl HdrSensor {
    /// Counts (CV_16UC1) of grey levels `f` (CV_32FC1): rounded and clipped at full scale.
    pub fn expose(&self, f: &Mat) -> opencv::Result<Mat> {
        let full = ((1u32 << self.bits.clamp(1, 16)) - 1) as f64;
        let k = full * self.scene_share / 255.0;
        let mut scaled = Mat::default();
        f.convert_to(&mut scaled, CV_32F, k, 0.0)?;
        let mut capped = Mat::default();
        opencv::imgproc::threshold(
            &scaled,
            &mut capped,
            full,
            full,
            opencv::imgproc::THRESH_TRUNC,
        )?;
        let mut out = Mat::default();
        capped.convert_to(&mut out, CV_16U, 1.0, 0.0)?;
        Ok(out)
    }
}

/// A normalised line kernel of `length` pixels at `angle_deg`, anti-aliased by bilinear splats.
fn line_kernel(length: f64, angle_deg: f64) -> opencv::Result<Mat> {
    let half = (length / 2.0).ceil() as i32 + 1;
    let n = 2 * half + 1;
    let mut k = Mat::zeros(n, n, CV_32F)?.to_mat()?;
    let (c, s) = (angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
    let steps = (length * 8.0).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let d = length * (i as f64 / steps as f64 - 0.5);
        let (x, y) = (half as f64 + d * c, half as f64 + d * s);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        for (dx, dy, wgt) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            *k.at_2d_mut::<f32>(y0 as i32 + dy, x0 as i32 + dx)? += wgt as f32;
        }
    }
    let total = opencv::core::sum_elems(&k)?[0];
    let mut out = Mat::default();
    k.convert_to(&mut out, CV_32F, 1.0 / total, 0.0)?;
    Ok(out)
}

/// Darkens towards the corners: gain `1 − amount · ρ²`, ρ the radius over the corner's.
fn vignette(data: &mut [f32], w: usize, h: usize, amount: f64) {
    let (cu, cv) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let corner2 = cu * cu + cv * cv;
    for (i, p) in data.iter_mut().enumerate() {
        let (du, dv) = ((i % w) as f64 - cu, (i / w) as f64 - cv);
        *p *= (1.0 - amount * (du * du + dv * dv) / corner2) as f32;
    }
}

/// Adds the arc glow.
fn glow(data: &mut [f32], w: usize, g: Glow) {
    let s2 = g.sigma_px * g.sigma_px;
    for (i, p) in data.iter_mut().enumerate() {
        let (du, dv) = ((i % w) as f64 - g.at[0], (i / w) as f64 - g.at[1]);
        let q = (du * du + dv * dv) / s2;
        *p += (g.amp * (-0.5 * q * q).exp()) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ripple_peaks_near_its_amplitude_and_the_tint_stays_in_bounds() {
        let mut rng = Rng::new(4);
        let e = EdgeShape::wave(0.0, [0.0, 0.0]).with_ripple(0.12, (2.0, 4.0), &mut rng);
        let dev = |side| {
            (0..4000)
                .map(|i| (e.outward(side, i as f64 * 0.05, 3.0) - 3.0).abs())
                .fold(0.0, f64::max)
        };
        for side in [0, 1] {
            let d = dev(side);
            assert!(d > 0.08 && d <= 0.12 + 1e-12, "side {side} peaks at {d}");
        }
        assert!((e.reach() - 0.12).abs() < 1e-12);
        let tint = HeatTint::new(0.25, &mut rng);
        for i in 0..2000 {
            let f = tint.factor(i as f64 * 0.037, (i % 97) as f64 * 0.1 - 5.0);
            assert!((0.75 - 1e-12..=1.25 + 1e-12).contains(&f), "{f}");
        }
    }

    #[test]
    fn the_line_kernel_sums_to_one_and_runs_along_its_angle() {
        let k = line_kernel(5.0, 0.0).unwrap();
        let total = opencv::core::sum_elems(&k).unwrap()[0];
        assert!((total - 1.0).abs() < 1e-5);
        let c = k.rows() / 2;
        let row: f32 = (0..k.cols()).map(|x| *k.at_2d::<f32>(c, x).unwrap()).sum();
        assert!(row > 0.99, "the centre row holds {row}");
    }
}
