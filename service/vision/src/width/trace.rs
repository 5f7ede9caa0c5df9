//! Sub-pixel points along one bead edge, traced outward from an anchor: each grey profile across the edge is centred
//! on a prediction (the last frame's curve, or a local line through the points just found), its gradient peak of the
//! edge's polarity interpolated to sub-pixel. Stops where the edge fades (pool, glare, image border). No fitting, no state.

use super::clip::Declip;
use super::lines::V2;
use crate::grey::{GreyView, Sample};

/// An edge's own frame: s along the edge from `origin` along `d`, t across it along `n` (into the bead).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Frame {
    /// Origin of the frame (s = 0, t = 0), raw px.
    pub origin: V2,
    /// Unit direction of s, along the edge.
    pub d: V2,
    /// Unit direction of t, across the edge into the bead.
    pub n: V2,
}

impl Frame {
    /// The raw pixel position of (s, t).
    pub fn at(&self, s: f64, t: f64) -> V2 {
        self.origin + self.d * s + self.n * t
    }

    /// (s, t) of a pixel.
    pub fn coords(&self, p: V2) -> (f64, f64) {
        let q = p - self.origin;
        (q.dot(&self.d), q.dot(&self.n))
    }
}

/// One sub-pixel edge point in the frame and its gradient peak (grey levels per pixel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Point {
    /// Position along the edge from the frame's origin, px.
    pub s: f64,
    /// Offset across the edge along the frame's normal, px.
    pub t: f64,
    /// Height of the gradient peak of the edge's polarity, grey levels per pixel.
    pub peak: f64,
    /// RMS of the profile's derivative away from the peak (beyond [`STEP_REACH`] + 1 px of
    /// it): the noise and texture the peak stands against, grey levels per pixel.
    pub noise: f64,
}

/// How to trace.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Reach {
    /// Spacing of the profiles along the edge, pixels.
    pub step: f64,
    /// Half-length of each profile, pixels.
    pub radius: i32,
    /// Profiles in a row without an edge after which the trace stops.
    pub max_miss: usize,
    /// Farthest the trace goes from the anchor on each side, pixels.
    pub max_s: f64,
    /// The undoing of noise clipped at black on the edge's dark side, where it shows.
    pub declip: Option<Declip>,
    /// The band is at the sensor's top inside (found so, see `run::Admit::lit`): walking out
    /// from the anchor, an edge with saturated grey beside it is the band's, not a glare's
    /// outline.
    pub lit: bool,
    /// Half-length of the mean along the edge each profile sample is, pixels:
    /// [`ALONG_QUIET`] or [`ALONG_NOISY`].
    pub along: i32,
}

/// The along-edge mean of a profile sample where the edge stands above the sensor's noise:
/// 1-2-1 over ±1 px.
pub(crate) const ALONG_QUIET: i32 = 1;
/// The along-edge mean where it does not (noise past [`super::edge::NOISY_RATIO`]): a
/// triangle over ±5 px, which divides the noise of each sample by about 2.3 more than the
/// 1-2-1 mean. On the held-out look 604 (σ 19 grey on a 13 % darker bead) the traces ran 170-300
/// px and strayed onto heat-tint stripes with it off; with it, they run across the frame.
pub(crate) const ALONG_NOISY: i32 = 5;

/// Spacing of the profiles along the edge, pixels.
pub(crate) const STEP: f64 = 3.0;

/// Grey at or above which a pixel is saturated: glare or the pool (of an 8-bit view; times a
/// full-depth view's headroom, where the sensor clips higher).
const SATURATED: f64 = 250.0;

/// The smallest gradient peak taken for an edge, grey levels per pixel.
pub(crate) const MIN_PEAK: f64 = 2.0;

/// The derivative of the grey along `n` at t = −r … r around (s, tc), each sample a
/// triangle-weighted mean of the points along the edge within ±`along` px (the 1-2-1 mean of
/// three at [`ALONG_QUIET`]), clipping at black undone where `declip` says; `None` when the
/// profile leaves the image.
fn derivative<P: Sample>(
    img: &GreyView<P>,
    f: &Frame,
    (s, tc): (f64, f64),
    r: i32,
    along: i32,
    declip: Option<&Declip>,
    out: &mut Vec<f64>,
) -> bool {
    out.clear();
    let c = f.at(s, tc);
    let (first, last) = (c + f.n * (-(r as f64) - 1.0), c + f.n * (r as f64 + 1.0));
    let a = f.d * along.max(1) as f64;
    if !img.readable(&[first - a, first + a, last - a, last + a]) {
        return false;
    }
    let grey = |j: i32| {
        let p = c + f.n * j as f64;
        // The 1-2-1 mean written out: it is every quiet profile's (this is the tracker's hot
        // loop; the triangle loop gives the same value at ALONG_QUIET for 2.6 % more
        // instructions a frame at 0°: 4460.7 against 4317.0 M over 300 frames).
        let seen = if along <= ALONG_QUIET {
            let (a, b) = (p - f.d, p + f.d);
            0.25 * img.bilinear_inside(a.x, a.y)
                + 0.5 * img.bilinear_inside(p.x, p.y)
                + 0.25 * img.bilinear_inside(b.x, b.y)
        } else {
            let (mut sum, mut weights) = (0.0, 0.0);
            for k in -along..=along {
                let w = (along + 1 - k.abs()) as f64;
                let q = p + f.d * k as f64;
                sum += w * img.bilinear_inside(q.x, q.y);
                weights += w;
            }
            sum / weights
        };
        match declip {
            Some(d) => d.apply(seen),
            None => seen,
        }
    };
    let mut prev = grey(-r - 1);
    let mut here = grey(-r);
    for j in -r..=r {
        let next = grey(j + 1);
        out.push(0.5 * (next - prev));
        prev = here;
        here = next;
    }
    true
}

/// Half-width of the stretch across a peak over which its grey step is summed, pixels: wider
/// than a blurred edge, narrower than the band.
const STEP_REACH: usize = 3;

/// The peak of `pol`·derivative strictly inside the profile that stands out most once its
/// distance from the prediction is weighed (a peak at the profile's end counts 0.6 of one at
/// its centre: the edge moves little between profiles, noise is anywhere), sub-pixel: (t offset
/// from the profile's centre, peak, grey step across it over ±[`STEP_REACH`] px).
fn peak(d: &[f64], pol: f64, r: i32) -> Option<(f64, f64, f64)> {
    let near = |j: usize| {
        let x = (j as f64 - r as f64) / (r as f64 + 1.0);
        1.0 - 0.4 * x * x
    };
    let (j, _) = d
        .iter()
        .enumerate()
        .map(|(j, v)| (j, pol * v * near(j)))
        .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
    // The weighing chose the peak; its top is the derivative's own local maximum.
    let mut j = j;
    while j + 1 < d.len() && pol * d[j + 1] > pol * d[j] {
        j += 1;
    }
    while j > 0 && pol * d[j - 1] > pol * d[j] {
        j -= 1;
    }
    if j == 0 || j + 1 >= d.len() {
        return None;
    }
    let y0 = pol * d[j];
    let lo = j.saturating_sub(STEP_REACH);
    let hi = (j + STEP_REACH).min(d.len() - 1);
    let step = pol * d[lo..=hi].iter().sum::<f64>();
    let (ym, yp) = (pol * d[j - 1], pol * d[j + 1]);
    let den = ym - 2.0 * y0 + yp;
    let delta = if den < -1e-9 {
        (0.5 * (ym - yp) / den).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    Some((j as f64 - r as f64 + delta, y0, step))
}

/// The edge's polarity near (s0, t0): +1 when the grey rises into the bead, −1 when it falls;
/// from the summed peaks of a few profiles either side of the anchor. Where the anchor is
/// under glare (most profiles flat: saturated), the nearest stretch along the edge that shows
/// an edge decides, up to [`POLARITY_REACH`] px away.
pub(crate) fn polarity_at<P: Sample>(
    img: &GreyView<P>,
    f: &Frame,
    s0: f64,
    t0: f64,
    r: i32,
) -> Option<f64> {
    let mut d = Vec::new();
    let mut offsets = vec![0.0];
    let mut k = 1.0;
    while k * 24.0 <= POLARITY_REACH {
        offsets.extend([k * 24.0, -k * 24.0]);
        k += 1.0;
    }
    for o in offsets {
        let (mut up, mut down, mut seen) = (0.0, 0.0, 0usize);
        for k in -6..=6 {
            if derivative(
                img,
                f,
                (s0 + o + 3.0 * k as f64, t0),
                r,
                ALONG_QUIET,
                None,
                &mut d,
            ) {
                let (u, w) = (
                    d.iter().cloned().fold(0.0, f64::max),
                    d.iter().map(|v| -v).fold(0.0, f64::max),
                );
                up += u;
                down += w;
                seen += usize::from(u.max(w) >= 2.0 * MIN_PEAK);
            }
        }
        if seen >= 7 {
            return Some(if up >= down { 1.0 } else { -1.0 });
        }
    }
    None
}

/// How far along the edge from its anchor the polarity, and the first points, are looked for
/// when the anchor is under glare, pixels.
pub(crate) const POLARITY_REACH: f64 = 240.0;

/// Least-squares line t = a + b·s through the last points, predicted at s.
fn extrapolate(recent: &[(f64, f64)], s: f64, slope0: f64) -> f64 {
    let n = recent.len() as f64;
    let (ms, mt) = recent
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
    if recent.len() < 3 {
        return mt + slope0 * (s - ms);
    }
    let (mut sst, mut sss) = (0.0, 0.0);
    for p in recent {
        sst += (p.0 - ms) * (p.1 - mt);
        sss += (p.0 - ms) * (p.0 - ms);
    }
    let b = if sss > 1e-9 { sst / sss } else { slope0 };
    mt + b * (s - ms)
}

/// Traces the edge both ways from (s0, t0). `guide` (the last frame's curve, where it reaches)
/// predicts t up to the offset the edge has moved by since; elsewhere a line through the last
/// few points does. Points come back sorted by s.
pub(crate) fn trace<P: Sample>(
    img: &GreyView<P>,
    f: &Frame,
    (s0, t0): (f64, f64),
    slope0: f64,
    pol: f64,
    guide: Option<&dyn Fn(f64) -> Option<f64>>,
    reach: &Reach,
) -> Vec<Point> {
    const RECENT: usize = 6;
    let r = reach.radius.max(2);
    let mut d = Vec::with_capacity(2 * r as usize + 1);
    let mut out: Vec<Point> = Vec::new();
    let mut strength_sum = 0.0;
    let mut shape_sum = 0.0;
    let mut strength_n = 0usize;
    for dir in [1.0, -1.0] {
        // The anchor may be a click a pixel or two off: it predicts only until points are found,
        // and the way back starts from the points found next to it on the way out.
        let mut recent: Vec<(f64, f64)> = if dir < 0.0 && !out.is_empty() {
            out.iter().take(RECENT).rev().map(|p| (p.s, p.t)).collect()
        } else {
            vec![(s0, t0)]
        };
        let mut anchor_only = recent.len() == 1 && out.is_empty();
        let mut offsets: Vec<f64> = Vec::new();
        if let Some(g) = guide.and_then(|g| g(s0)) {
            offsets.push(t0 - g);
        }
        let mut miss = 0usize;
        let mut k = if dir > 0.0 { 0 } else { 1 };
        loop {
            let s = s0 + dir * reach.step * k as f64;
            k += 1;
            if (s - s0).abs() > reach.max_s {
                break;
            }
            let guided = guide.and_then(|g| g(s)).filter(|_| !offsets.is_empty());
            let pred = match guided {
                Some(g) => {
                    let mut o: Vec<f64> = offsets.iter().rev().take(5).cloned().collect();
                    o.sort_by(|a, b| a.total_cmp(b));
                    g + o[o.len() / 2]
                }
                None => extrapolate(&recent, s, slope0),
            };
            if !derivative(
                img,
                f,
                (s, pred),
                r,
                reach.along,
                reach.declip.as_ref(),
                &mut d,
            ) {
                break;
            }
            // Once the edge's strength is known, a much weaker peak is texture and a much
            // stronger one is glare or spatter (whose outline the trace must not follow). And
            // once its shape is known (the grey step across a peak over its height, which
            // glare dimming both leaves alone), a peak with too little step under it is a
            // noise spike on a flat plate or band.
            let (floor, ceiling, shape_floor) = if strength_n >= 6 {
                let m = strength_sum / strength_n as f64;
                let shape = shape_sum / strength_n as f64;
                ((0.3 * m).max(MIN_PEAK), 3.0 * m, 0.5 * shape)
            } else {
                (MIN_PEAK, f64::INFINITY, 0.0)
            };
            // Walking out from under glare, the first edge met may be the glare's own outline:
            // an edge with saturated grey beside it is that, not the bead's.
            let walking = anchor_only && guide.is_none();
            let glare_outline = |dt: f64| {
                let reach = STEP_REACH as f64 + 1.0;
                [-reach, reach].iter().any(|o| {
                    let q = f.at(s, pred + dt + o);
                    img.bilinear(q.x, q.y)
                        .is_some_and(|g| g >= SATURATED * img.headroom)
                })
            };
            match peak(&d, pol, r).filter(|p| {
                p.1 >= floor
                    && p.1 <= ceiling
                    && p.2 > 0.0
                    && p.2 >= shape_floor * p.1
                    && !(walking && !reach.lit && glare_outline(p.0))
            }) {
                Some((dt, y, st)) => {
                    let t = pred + dt;
                    let at = dt + r as f64;
                    let (sq, n) = d
                        .iter()
                        .enumerate()
                        .filter(|(j, _)| (*j as f64 - at).abs() > STEP_REACH as f64 + 1.0)
                        .fold((0.0, 0usize), |(sq, n), (_, v)| (sq + v * v, n + 1));
                    let noise = if n > 0 { (sq / n as f64).sqrt() } else { 0.0 };
                    out.push(Point {
                        s,
                        t,
                        peak: y,
                        noise,
                    });
                    strength_sum += y;
                    shape_sum += st / y;
                    strength_n += 1;
                    miss = 0;
                    if anchor_only {
                        recent.clear();
                        anchor_only = false;
                    }
                    recent.push((s, t));
                    if recent.len() > RECENT {
                        recent.remove(0);
                    }
                    if let Some(g) = guide.and_then(|g| g(s)) {
                        offsets.push(t - g);
                    }
                }
                None => {
                    // From an anchor under glare an unguided trace walks on until the edge
                    // shows (a guided one knows where the edge was: it reads only near it).
                    miss += usize::from(!(walking && (s - s0).abs() <= POLARITY_REACH));
                    if miss >= reach.max_miss {
                        break;
                    }
                }
            }
        }
    }
    out.sort_by(|a, b| a.s.total_cmp(&b.s));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Mat;
    use opencv::prelude::*;

    /// A bright band between two rippled edges, 200 × 120 pixels.
    fn rippled() -> (Mat, impl Fn(f64) -> f64) {
        let upper = |x: f64| 40.0 + 4.0 * (x / 50.0 * std::f64::consts::TAU).sin();
        let (w, h) = (200usize, 120usize);
        let buf: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let m = (y - upper(x) + 0.5).clamp(0.0, 1.0) * (90.0 - y + 0.5).clamp(0.0, 1.0);
                (50.0 + 100.0 * m).round() as u8
            })
            .collect();
        let mat = Mat::from_slice(&buf)
            .unwrap()
            .reshape(1, h as i32)
            .unwrap()
            .try_clone()
            .unwrap();
        (mat, upper)
    }

    #[test]
    fn a_rippled_edge_is_traced_across_the_image() {
        let (mat, upper) = rippled();
        let img = GreyView::of(&mat).unwrap();
        let f = Frame {
            origin: V2::new(100.0, 40.0),
            d: V2::new(1.0, 0.0),
            n: V2::new(0.0, 1.0),
        };
        assert_eq!(
            polarity_at(&img, &f, 0.0, upper(100.0) - 40.0, 6),
            Some(1.0)
        );
        let reach = Reach {
            step: 3.0,
            radius: 6,
            max_miss: 6,
            max_s: 400.0,
            declip: None,
            lit: false,
            along: ALONG_QUIET,
        };
        let pts = trace(&img, &f, (0.0, upper(100.0) - 40.0), 0.0, 1.0, None, &reach);
        assert!(pts.len() > 55, "{} points", pts.len());
        let span = pts.last().unwrap().s - pts[0].s;
        assert!(span > 180.0, "traced {span} px");
        for p in &pts {
            let truth = upper(100.0 + p.s) - 40.0;
            assert!(
                (p.t - truth).abs() < 0.6,
                "at s {}: {} vs {truth}",
                p.s,
                p.t
            );
        }
        // The other polarity finds nothing here.
        assert!(trace(&img, &f, (0.0, 0.0), 0.0, -1.0, None, &reach).len() < 5);
    }

    /// A faint straight edge (a 16 grey step at y = 60) under uniform noise of σ ≈ 11.5 grey
    /// (the project's seeded draw `seed`), 400 × 120.
    fn faint_noisy(seed: u64) -> Mat {
        let (w, h) = (400usize, 120usize);
        let mut rng = weldvision_geometry::rng::Rng::new(seed);
        let buf: Vec<u8> = (0..w * h)
            .map(|i| {
                let y = (i / w) as f64;
                let m = (y - 60.0 + 0.5).clamp(0.0, 1.0);
                // Uniform on ±20: σ 11.5.
                (100.0 + 16.0 * m + 40.0 * (rng.uniform() - 0.5)).round() as u8
            })
            .collect();
        Mat::from_slice(&buf)
            .unwrap()
            .reshape(1, h as i32)
            .unwrap()
            .try_clone()
            .unwrap()
    }

    #[test]
    fn a_faint_edge_under_noise_is_traced_tighter_with_the_wider_mean_along_it() {
        let f = Frame {
            origin: V2::new(200.0, 60.0),
            d: V2::new(1.0, 0.0),
            n: V2::new(0.0, 1.0),
        };
        // (points, RMS about the true edge) with the 1-2-1 mean and with the wider one, over
        // eight noise draws.
        let mut quiet = Vec::new();
        let mut noisy = Vec::new();
        for seed in 1..=8 {
            let mat = faint_noisy(seed);
            let img = GreyView::of(&mat).unwrap();
            let traced = |along: i32| {
                let reach = Reach {
                    step: 3.0,
                    radius: 6,
                    max_miss: 8,
                    max_s: 400.0,
                    declip: None,
                    lit: false,
                    along,
                };
                let pts = trace(&img, &f, (0.0, -0.5), 0.0, 1.0, None, &reach);
                let rms = (pts.iter().map(|p| (p.t + 0.5).powi(2)).sum::<f64>()
                    / pts.len().max(1) as f64)
                    .sqrt();
                (pts.len(), rms)
            };
            let (q, n) = (traced(ALONG_QUIET), traced(ALONG_NOISY));
            // Every draw: at least as long a trace, and a tighter one.
            assert!(
                n.0 >= q.0 && n.1 < q.1,
                "draw {seed}: {} points at {:.2} px with the wider mean, {} at {:.2} with 1-2-1",
                n.0,
                n.1,
                q.0,
                q.1
            );
            quiet.push(q);
            noisy.push(n);
        }
        let median = |v: &[(usize, f64)], k: fn(&(usize, f64)) -> f64| {
            super::super::lines::median(&mut v.iter().map(k).collect::<Vec<_>>()).unwrap()
        };
        let (rms_quiet, rms_noisy) = (median(&quiet, |p| p.1), median(&noisy, |p| p.1));
        let n_noisy = median(&noisy, |p| p.0 as f64);
        assert!(
            n_noisy >= 100.0,
            "{n_noisy} points with the wider mean (median)"
        );
        assert!(
            rms_noisy < 0.6 * rms_quiet,
            "median scatter about the edge {rms_noisy:.2} px with the wider mean, {rms_quiet:.2} with 1-2-1"
        );
    }
}
