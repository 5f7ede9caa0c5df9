//! Sensor noise clipped beside an edge: at black, whether an edge's dark side shows it (pixels at
//! 0 beside a traced edge) and the table from the mean grey seen to the mean grey the scene had
//! there; at the top, how much of the bright side is clipped and what that leaves uncertain.
//!
//! Where the dark side's level lies within the noise of black, the sensor (and the JPEG decoder
//! after it) clips the noise's low half at 0, so the mean grey seen is raised: by σ·φ(0) ≈ 0.4σ
//! at the level of black, by nothing well above it. Across a dark-to-bright edge this flattens
//! the dark half of the ramp, and the gradient peak moves towards the bright side: a dark bead
//! reads wider (0.3–0.8 px on the randomized looks with a bead at 2–6 % reflectance under noise
//! σ 7–19). For Gaussian noise of σ the mean seen is g(I) = I·Φ(I/σ) + σ·φ(I/σ); the profiles
//! are local means, so g⁻¹ applied to each profile sample gives back the scene's grey. σ comes
//! from the edge's bright side, which nothing clips. (The same at the sensor's top, a bright
//! bead lit near the clip, was tried: it moved a held-out look's bias by a fifth, and beside
//! glare, whose halo climbs to the clip, it derailed traces; not kept. There the share of the
//! bright side at the top is read instead and stated as an uncertainty of the edge's place.)

use super::lines::median;
use super::trace::{Frame, Point, STEP};
use crate::grey::{GreyView, Sample};

/// Entries of the inverse table over seen means 0 … [`REACH`]·σ.
const N: usize = 64;

/// Seen means above this many σ are the scene's own (g(I) − I < 10⁻⁴ σ there).
const REACH: f64 = 4.0;

/// The share of the dark side's pixels at 0 from which clipping is undone: below it the dark
/// level lies more than about 2σ above black and the peak moves by less than 0.02 px.
const MIN_ZEROS: f64 = 0.02;

/// Offsets from the edge point, pixels along the normal, at which its two sides are read:
/// past a blurred edge's ramp, inside a band 12 px or wider.
const SIDE_PX: [f64; 2] = [4.0, 5.0];

/// The inverse of noise clipping at black for one σ: the scene's mean grey from the mean seen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Declip {
    /// Seen grey per table step.
    step: f64,
    /// Scene grey at seen grey `k · step`, k = 0 … N.
    table: [f32; N + 1],
}

impl Declip {
    /// The table for Gaussian noise of `sigma` grey levels clipped at 0.
    pub fn for_noise(sigma: f64) -> Self {
        let step = REACH * sigma / N as f64;
        let mut table = [0f32; N + 1];
        for (k, e) in table.iter_mut().enumerate() {
            let seen = k as f64 * step;
            // g is increasing: bisect on the scene grey. No scene is darker than black: a mean
            // seen below g(0) = 0.4σ is noise's.
            let (mut lo, mut hi) = (0.0, REACH * sigma);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if clipped_mean(mid, sigma) < seen {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            *e = (0.5 * (lo + hi)) as f32;
        }
        Declip { step, table }
    }

    /// The scene's mean grey where `seen` is the mean grey read.
    #[inline(always)]
    pub fn apply(&self, seen: f64) -> f64 {
        let x = seen / self.step;
        if x >= N as f64 {
            return seen;
        }
        let x = x.max(0.0);
        let k = x as usize;
        let f = x - k as f64;
        let a = self.table[k] as f64;
        let b = self.table[(k + 1).min(N)] as f64;
        a + (b - a) * f
    }
}

/// E[max(0, I + n)] for n ~ N(0, σ²).
fn clipped_mean(i: f64, sigma: f64) -> f64 {
    let k = i / sigma;
    i * normal_cdf(k) + sigma * (-0.5 * k * k).exp() / (2.0 * std::f64::consts::PI).sqrt()
}

/// Φ(x), from erfc by Abramowitz and Stegun 7.1.26 (absolute error < 1.5·10⁻⁷).
fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erfc = poly * (-z * z).exp();
    if x >= 0.0 {
        1.0 - 0.5 * erfc
    } else {
        0.5 * erfc
    }
}

/// Whether the dark side of an edge traced at `points` (in `frame`, polarity `pol`: +1 when the
/// grey rises along the normal) shows noise clipped at black, and if so the table that undoes
/// it, for the noise of the bright side (the robust spread of neighbouring points' differences,
/// which a plate's slow texture leaves alone). `None` where fewer than [`MIN_ZEROS`] of the
/// dark side's pixels are 0, or too few pixels could be read.
pub(crate) fn at_edge<P: Sample>(
    img: &GreyView<P>,
    frame: &Frame,
    points: &[Point],
    pol: f64,
) -> Option<Declip> {
    let pixel = |s: f64, t: f64| pixel_at(img, frame, s, t);
    let (mut zeros, mut dark) = (0usize, 0usize);
    for o in SIDE_PX {
        // Every other point: as many pixels as the clipping needs to show, half the reads.
        for v in points
            .iter()
            .step_by(2)
            .filter_map(|p| pixel(p.s, p.t - pol * o))
        {
            dark += 1;
            zeros += usize::from(v < 0.5);
        }
    }
    if dark < 10 || (zeros as f64) < MIN_ZEROS * dark as f64 {
        return None;
    }
    let mut diffs: Vec<f64> = Vec::with_capacity(2 * points.len());
    for o in SIDE_PX {
        let mut last: Option<(f64, f64)> = None;
        for p in points {
            match pixel(p.s, p.t + pol * o) {
                Some(v) => {
                    // Neighbours only: across a gap in the trace lies another stretch of plate.
                    if let Some((_, w)) = last.filter(|(s, _)| p.s - s <= 2.0 * STEP) {
                        diffs.push(v - w);
                    }
                    last = Some((p.s, v));
                }
                None => last = None,
            }
        }
    }
    if diffs.len() < 20 {
        return None;
    }
    let sigma = robust_sigma(&mut diffs) / std::f64::consts::SQRT_2;
    (sigma >= 1.0).then(|| Declip::for_noise(sigma))
}

/// The bright side of an edge traced at `points` (as [`at_edge`]): the share of its pixels at
/// the sensor's top, and the mean grey step from the dark side to the bright side, both read at
/// [`SIDE_PX`] (every other point), leaving out points whose bright side is saturated at both
/// (under glare: a patch of the edge, not its level). `None` where too few pixels could be read.
pub(crate) fn bright_side<P: Sample>(
    img: &GreyView<P>,
    frame: &Frame,
    points: &[Point],
    pol: f64,
) -> Option<(f64, f64)> {
    let pixel = |s: f64, t: f64| pixel_at(img, frame, s, t);
    let top = 255.0 * img.headroom - 0.5;
    let (mut n, mut at_top, mut bright, mut dark) = (0usize, 0usize, 0.0, 0.0);
    for p in points.iter().step_by(2) {
        let read = SIDE_PX.map(|o| (pixel(p.s, p.t + pol * o), pixel(p.s, p.t - pol * o)));
        let [(Some(b0), Some(d0)), (Some(b1), Some(d1))] = read else {
            continue;
        };
        // Saturated at both offsets, the bright side lies under glare (its level is the
        // glare's); one of the two is noise clipped at a level near the top.
        if b0 >= top && b1 >= top {
            continue;
        }
        n += 2;
        at_top += usize::from(b0 >= top) + usize::from(b1 >= top);
        bright += b0 + b1;
        dark += d0 + d1;
    }
    (n >= 10).then(|| (at_top as f64 / n as f64, (bright - dark) / n as f64))
}

/// The share of an edge's bright-side pixels at the sensor's top from which its place is
/// uncertain by a part of its ramp (as [`MIN_ZEROS`] at black), and the share at which by all of it.
const CLIPPED_SHARES: [f64; 2] = [0.02, 0.22];

/// The standard uncertainty of an edge's place, pixels, when its bright side is clipped at the
/// sensor's top on `share` of its pixels: noise clipped there lowers the bright side's mean as
/// it raises a dark side's at black, the ramp's top flattens and the gradient peak moves towards
/// the dark side, by up to the ramp's scale σ = step / (peak · √(2π)) (of a Gaussian-blurred
/// step). Undoing it as at black was tried and not kept (see the module's opening), so it is
/// stated instead: 0 below 2 % of the pixels, σ from 22 %, linear between.
pub(crate) fn clipped_ramp_u_px(share: f64, step: f64, peak: f64) -> f64 {
    if peak <= 0.0 || step <= 0.0 {
        return 0.0;
    }
    let sigma = step / (peak * (2.0 * std::f64::consts::PI).sqrt());
    let [lo, hi] = CLIPPED_SHARES;
    sigma * ((share - lo) / (hi - lo)).clamp(0.0, 1.0)
}

/// The grey of the pixel nearest (s, t) in `frame`; `None` outside the image.
fn pixel_at<P: Sample>(img: &GreyView<P>, frame: &Frame, s: f64, t: f64) -> Option<f64> {
    let q = frame.at(s, t);
    img.bilinear(q.x.round(), q.y.round())
}

/// 1.4826 × the median absolute deviation from the median (0 for no values).
fn robust_sigma(v: &mut [f64]) -> f64 {
    let Some(med) = median(v) else {
        return 0.0;
    };
    let mut dev: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    1.4826 * median(&mut dev).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::super::lines::V2;
    use super::*;

    /// A vertical edge at x = 100 of a 200 × 100 image: `dark` grey left of it, 60 right,
    /// under Gaussian noise σ 12 clipped at 0 and 255; the points traced along it.
    fn clipped_edge(dark: f64) -> (Vec<u8>, Frame, Vec<Point>) {
        let mut rng = weldvision_geometry::rng::Rng::new(7);
        let pixels = (0..200 * 100)
            .map(|i| {
                let level = if i % 200 < 100 { dark } else { 60.0 };
                (level + 12.0 * rng.normal()).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        let frame = Frame {
            origin: V2::new(99.5, 0.0),
            d: V2::new(0.0, 1.0),
            n: V2::new(1.0, 0.0),
        };
        let points = (0..30)
            .map(|k| Point {
                s: 5.0 + 3.0 * k as f64,
                t: 0.0,
                peak: 20.0,
                noise: 1.0,
            })
            .collect();
        (pixels, frame, points)
    }

    #[test]
    fn a_dark_side_at_black_is_seen_and_its_noise_read_from_the_bright_side() {
        let (pixels, frame, points) = clipped_edge(4.0);
        let img = GreyView::new(200, 100, 200, &pixels).unwrap();
        let d = at_edge(&img, &frame, &points, 1.0).expect("clipping at black is seen");
        // The table's step is 4σ / 64: σ from the bright side's neighbouring differences.
        let sigma = d.step * N as f64 / REACH;
        assert!((sigma - 12.0).abs() < 2.5, "σ {sigma}");
        // The other polarity puts the dark side on the right, where nothing is clipped.
        assert!(at_edge(&img, &frame, &points, -1.0).is_none());
        // A dark side well above black shows no clipping.
        let (pixels, frame, points) = clipped_edge(40.0);
        let img = GreyView::new(200, 100, 200, &pixels).unwrap();
        assert!(at_edge(&img, &frame, &points, 1.0).is_none());
    }

    #[test]
    fn a_bright_side_at_the_top_is_counted_and_makes_the_edge_uncertain_by_its_ramp() {
        // Bright side at 250 under σ 12: about a third of its pixels clip at 255.
        let (pixels, frame, points) = clipped_edge(4.0);
        let bright: Vec<u8> = pixels
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                if i % 200 < 100 {
                    v
                } else {
                    v.saturating_add(190)
                }
            })
            .collect();
        let img = GreyView::new(200, 100, 200, &bright).unwrap();
        let (share, step) = bright_side(&img, &frame, &points, 1.0).unwrap();
        assert!((0.2..0.5).contains(&share), "share {share}");
        assert!((step - 240.0).abs() < 10.0, "step {step}");
        // The plain image's bright side (60) never reaches the top.
        let img = GreyView::new(200, 100, 200, &pixels).unwrap();
        assert_eq!(bright_side(&img, &frame, &points, 1.0).unwrap().0, 0.0);
        // A step of 100 grey with a peak of 20 grey/px is a ramp of σ 2 px: all of it from 22 %
        // of the pixels clipped, none below 2 %, half between.
        let sigma = 100.0 / (20.0 * (2.0 * std::f64::consts::PI).sqrt());
        assert!((clipped_ramp_u_px(0.3, 100.0, 20.0) - sigma).abs() < 1e-12);
        assert!((clipped_ramp_u_px(0.12, 100.0, 20.0) - 0.5 * sigma).abs() < 1e-12);
        assert_eq!(clipped_ramp_u_px(0.01, 100.0, 20.0), 0.0);
        assert_eq!(clipped_ramp_u_px(0.3, 100.0, 0.0), 0.0);
    }

    #[test]
    fn the_table_inverts_the_clipped_mean() {
        let d = Declip::for_noise(12.0);
        for i in [3.0, 10.0, 25.0, 60.0] {
            let seen = clipped_mean(i, 12.0);
            assert!((d.apply(seen) - i).abs() < 0.05, "{i}: {}", d.apply(seen));
        }
        // At black itself the table's kink (0 below g(0), slope 2 above) is interpolated
        // across one step.
        let at_black = d.apply(clipped_mean(0.0, 12.0));
        assert!(at_black.abs() < d.step, "{at_black}");
        // Below the mean of black's noise, black.
        assert!(d.apply(1.0).abs() < 1e-6);
        // Well above black the grey is the scene's.
        assert_eq!(d.apply(80.0), 80.0);
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7);
        assert!((normal_cdf(1.0) - 0.841_344_7).abs() < 1e-6);
    }
}
