//! Synthetic laser cross-hair images with known truth (structured-light paper, figure 3): four
//! arms from a centre, Gaussian across, an erf fall-off at each end. Owns these images only.
//!
//! Pixel coordinates follow OpenCV: pixel (u, v) covers [u − ½, u + ½] × [v − ½, v + ½]. The arm
//! ends are exact: the fall-off is at 50 % at the given end point, so a finder's result can be
//! compared with the truth to well under a pixel.

use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

use weldvision_geometry::rng::Rng;

type P2 = [f64; 2];

/// How the cross-hair looks: line sigma across (px), end fall-off sigma (px), background grey,
/// noise sigma (grey) and how many single bright speckles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrosshairLook {
    /// Sigma of each arm's Gaussian profile across it, px.
    pub sigma: f64,
    /// Sigma of the erf fall-off at each arm's end, px (50 % at the end point).
    pub fall: f64,
    /// Background grey level.
    pub bg: f64,
    /// Sensor-noise sigma, grey levels.
    pub noise: f64,
    /// How many single pixels are set to a random bright grey (100–255).
    pub speckle: usize,
}

impl Default for CrosshairLook {
    fn default() -> Self {
        Self {
            sigma: 1.2,
            fall: 0.6,
            bg: 15.0,
            noise: 3.0,
            speckle: 0,
        }
    }
}

/// Renders arms `(centre, end, peak grey)`: a stripe from the centre (hard cut there, so opposite
/// arms join seamlessly) to the end, 3×3 supersampled, on the background, plus noise and
/// speckle, quantised to u8, row-major `width × height`.
pub fn render_arms(
    width: usize,
    height: usize,
    arms: &[(P2, P2, f64)],
    look: &CrosshairLook,
    seed: u64,
) -> Vec<u8> {
    let mut acc = vec![look.bg; width * height];
    if width == 0 || height == 0 {
        return Vec::new();
    }
    for &(c, e, peak) in arms {
        let len = (e[0] - c[0]).hypot(e[1] - c[1]);
        if len <= 0.0 || !len.is_finite() {
            continue;
        }
        let d = [(e[0] - c[0]) / len, (e[1] - c[1]) / len];
        let lo = |a: f64, b: f64| (a.min(b) - 8.0).max(0.0) as usize;
        let hi = |a: f64, b: f64, n: usize| ((a.max(b) + 8.0).max(0.0) as usize).min(n - 1);
        for v in lo(c[1], e[1])..=hi(c[1], e[1], height) {
            for u in lo(c[0], e[0])..=hi(c[0], e[0], width) {
                let q = [u as f64 - c[0], v as f64 - c[1]];
                let (t, n) = (q[0] * d[0] + q[1] * d[1], d[0] * q[1] - d[1] * q[0]);
                if n.abs() > 6.0 * look.sigma || t < -2.0 || t > len + 5.0 {
                    continue;
                }
                let mut s = 0.0;
                for k in 0..9 {
                    let (du, dv) = (
                        (k % 3) as f64 / 3.0 - 1.0 / 3.0,
                        (k / 3) as f64 / 3.0 - 1.0 / 3.0,
                    );
                    let q = [q[0] + du, q[1] + dv];
                    let (t, n) = (q[0] * d[0] + q[1] * d[1], d[0] * q[1] - d[1] * q[0]);
                    if t >= 0.0 {
                        let fall =
                            0.5 * (1.0 - erf((t - len) / (std::f64::consts::SQRT_2 * look.fall)));
                        s += (-n * n / (2.0 * look.sigma * look.sigma)).exp() * fall;
                    }
                }
                acc[v * width + u] += peak * s / 9.0;
            }
        }
    }
    let mut rng = Rng::new(seed);
    acc.iter_mut().for_each(|a| *a += look.noise * rng.normal());
    for _ in 0..look.speckle {
        let i = ((rng.uniform() * acc.len() as f64) as usize).min(acc.len() - 1);
        acc[i] = 100.0 + 155.0 * rng.uniform();
    }
    acc.iter()
        .map(|&a| a.round().clamp(0.0, 255.0) as u8)
        .collect()
}

/// The cross-hair whose imaged points are `[centre, top, bottom, left, right]` (as
/// [`weldvision_geometry::crosshair::render_points`] gives them), every arm at `peak` grey, as an
/// 8-bit grey Mat.
pub fn render_image(
    width: usize,
    height: usize,
    points: [P2; 5],
    peak: f64,
    look: &CrosshairLook,
    seed: u64,
) -> opencv::Result<Mat> {
    let arms: Vec<(P2, P2, f64)> = points[1..].iter().map(|&e| (points[0], e, peak)).collect();
    let pixels = render_arms(width, height, &arms, look, seed);
    let mut img = Mat::zeros(height as i32, width as i32, CV_8UC1)?.to_mat()?;
    img.data_bytes_mut()?.copy_from_slice(&pixels);
    Ok(img)
}

/// Abramowitz–Stegun 7.1.26 (|error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let p = [
        0.254_829_592,
        -0.284_496_736,
        1.421_413_741,
        -1.453_152_027,
        1.061_405_429,
    ];
    let poly = p.iter().rev().fold(0.0, |acc, &c| (acc + c) * t);
    (1.0 - poly * (-x * x).exp()).copysign(x)
}
