//! Automatic bead finding when no seeds are given: the dominant edge orientations and a sweep
//! between them, then grey profiles across each, over the whole frame and over halves and
//! quarters along it (a bead runs out of the pool, it need not cross the frame), whose
//! rising/falling pairs bound a band unlike both sides. Owns the ranked first guesses; never
//! tracks.

use opencv::core::{self, Mat, Size, CV_32F};
use opencv::imgproc;
use opencv::prelude::*;

use super::coarse::Segment;
use super::edge::perp;
use super::lines::{clip_line, V2};
use crate::grey::GreyView;
use crate::VisionError;

/// The two edges found: a point on each (on the section where the band stands out most), the
/// edge direction (turned so that its left normal points from the first edge to the second)
/// and the bead's polarity (+1 brighter than the base metal, −1 darker).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Found {
    /// A point on each edge, full-resolution raw px.
    pub seeds: [V2; 2],
    /// Unit direction along the edges.
    pub dir: V2,
    /// +1 when the bead is brighter than the base metal, −1 when darker.
    pub polarity: f64,
}

impl Found {
    /// Whether `other` is the same band: directions a sweep step apart at most and each seed
    /// within a tenth of the band's width (at least 4 px) of a seed of this one's line.
    fn same_band(&self, other: &Found) -> bool {
        let sep = (self.seeds[1] - self.seeds[0]).norm();
        let near = (0.1 * sep).max(4.0);
        let n = perp(self.dir);
        let across = |p: V2| {
            self.seeds
                .iter()
                .any(|s: &V2| (p - s).dot(&n).abs() <= near)
        };
        self.polarity == other.polarity
            && self.dir.dot(&other.dir).abs() >= (1.01 * SWEEP_DEG).to_radians().cos()
            && other.seeds.iter().all(|&p| across(p))
            && ((other.seeds[1] - other.seeds[0]).norm() - sep).abs() <= 2.0 * near
    }
}

/// The reduced image's longer side, pixels: bead edges are large, texture and spatter small.
const REDUCED: f64 = 160.0;
/// Smallest grey difference between the band and each side, grey levels.
const MIN_BAND_CONTRAST: f64 = 6.0;
/// Narrowest band taken, reduced pixels (a seam line is narrower).
const MIN_SEP: f64 = 3.0;
/// Median grey at or above which a band's inside is glare, not bead.
const SATURATED: f64 = 235.0;
/// Widest band taken, as a share of the reduced image's shorter side (wider is the frame itself).
const MAX_SEP: f64 = 0.75;
/// Orientations tried (the strongest peaks of the gradient-orientation histogram): a pool
/// and an arc column have strong edges at every angle, so the bead's need not be the first.
const ORIENTATIONS: usize = 6;

/// A band in the profile across orientation θ: edge offsets ρ (reduced pixels), the stretch
/// along the lines it was seen over (reduced pixels along `dir`), and its score.
#[derive(Debug, Clone, Copy)]
struct Band {
    theta: f64,
    rho: [f64; 2],
    along: (f64, f64),
    polarity: f64,
    score: f64,
}

/// Spacing of the orientation sweep, degrees: a band is seen over a quarter of the frame (about
/// 40 reduced pixels along it) at up to half this off its angle, its edges smeared by about
/// 2 px; the probe then traces the edges at full resolution from there. At 3° the looks fared no
/// better (look 216 was found at 6°, not at 3°) for twice the time.
const SWEEP_DEG: f64 = 6.0;

/// Candidates kept per orientation.
const PER_ORIENTATION: usize = 4;

/// Which orientations [`find_beads`] looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pass {
    /// The frame's dominant edge orientations.
    Dominant,
    /// The sweep between them (see [`orientations`]).
    Sweep,
}

/// A frame reduced for the search (its longer side [`REDUCED`] px, blurred) and its dominant
/// edge orientations: made once per search, looked at in one or both [`Pass`]es.
pub(crate) struct Finder {
    blur: Mat,
    dominant: Vec<f64>,
    /// The reduction factor, and the full frame's size.
    f: i32,
    size: (i32, i32),
}

impl Finder {
    /// The reduced frame; `None` when it would be too small to search (under 24 px a side).
    pub(crate) fn new(grey: &Mat) -> Result<Option<Self>, VisionError> {
        let (w, h) = (grey.cols(), grey.rows());
        let f = (w.max(h) as f64 / REDUCED).ceil().max(1.0) as i32;
        let (sw, sh) = (w / f, h / f);
        if sw < 24 || sh < 24 {
            return Ok(None);
        }
        let mut small = Mat::default();
        imgproc::resize(
            grey,
            &mut small,
            Size::new(sw, sh),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        let mut blur = Mat::default();
        imgproc::gaussian_blur(
            &small,
            &mut blur,
            Size::new(0, 0),
            1.5,
            1.5,
            core::BORDER_REPLICATE,
        )?;
        let (mut dx, mut dy) = (Mat::default(), Mat::default());
        for (d, (ox, oy)) in [(&mut dx, (1, 0)), (&mut dy, (0, 1))] {
            imgproc::sobel(
                &blur,
                d,
                CV_32F,
                ox,
                oy,
                3,
                1.0,
                0.0,
                core::BORDER_REPLICATE,
            )?;
        }
        let dominant = dominant_orientations(dx.data_typed::<f32>()?, dy.data_typed::<f32>()?);
        Ok(Some(Self {
            blur,
            dominant,
            f,
            size: (w, h),
        }))
    }

    /// Bead candidates at the orientations of `pass`, best first; empty when nothing looks
    /// like one. With `lit`, only bright bands saturated inside (the finder's last resort, see
    /// [`best_band`]), without it only bands that are not.
    pub(crate) fn find(
        &self,
        candidates: &mut Vec<Segment>,
        pass: Pass,
        lit: bool,
    ) -> Result<Vec<Found>, VisionError> {
        find_beads(
            &self.blur,
            &self.dominant,
            self.f,
            self.size,
            candidates,
            (pass, lit),
        )
    }
}

/// Finds bead candidates in the reduced, blurred frame `blur` (reduced `f` times from a `w`×`h`
/// frame) at the orientations of `pass`, best first (lit bands only with `lit`).
fn find_beads(
    blur: &Mat,
    dominant: &[f64],
    f: i32,
    (w, h): (i32, i32),
    candidates: &mut Vec<Segment>,
    (pass, lit): (Pass, bool),
) -> Result<Vec<Found>, VisionError> {
    let view = GreyView::of(blur)?;
    let grey = blur.data_bytes()?;
    let (sw, sh) = (blur.cols() as usize, blur.rows() as usize);
    let side = sw.min(sh) as f64;

    // The best four distinct bands of each orientation: a pool or an arc column scores high at
    // many angles and must not crowd out the bead's one (the caller probes each candidate).
    let mut kept: Vec<Band> = Vec::new();
    for theta in orientations(dominant, pass) {
        let mut bands = bands_across(grey, sw, sh, theta, side, lit);
        bands.sort_by(|x, y| y.score.total_cmp(&x.score));
        let mut here: Vec<Band> = Vec::new();
        for b in bands {
            // The same band seen in a larger window is not another.
            let same =
                |k: &Band| (k.rho[0] - b.rho[0]).abs() < 3.0 && (k.rho[1] - b.rho[1]).abs() < 3.0;
            if !here.iter().any(same) {
                here.push(b);
            }
            if here.len() == PER_ORIENTATION {
                break;
            }
        }
        kept.extend(here);
    }
    kept.sort_by(|x, y| y.score.total_cmp(&x.score));
    let mut out = Vec::with_capacity(kept.len());
    for b in kept {
        let (n, _) = full_line(b.theta, b.rho[0], f);
        for r in b.rho {
            if let Some(seg) = clip_segment(n, full_line(b.theta, r, f).1, w as usize, h as usize) {
                candidates.push(seg);
            }
        }
        if let Some(found) = seeds_on(&view, &b, (sw, sh), f, (w, h)) {
            // Neighbouring orientations and windows see one band: probe it once.
            if !out.iter().any(|o: &Found| o.same_band(&found)) {
                out.push(found);
            }
        }
    }
    Ok(out)
}

/// The seeds of a band: on the section, within the stretch it was seen over, where the band
/// differs most from both sides.
fn seeds_on(
    view: &GreyView,
    b: &Band,
    (sw, sh): (usize, usize),
    f: i32,
    (w, h): (i32, i32),
) -> Option<Found> {
    let n = V2::new(b.theta.cos(), b.theta.sin());
    let dir = V2::new(n.y, -n.x);
    let mid = 0.5 * (b.rho[0] + b.rho[1]);
    let sep = b.rho[1] - b.rho[0];
    let centre = V2::new((sw as f64 - 1.0) / 2.0, (sh as f64 - 1.0) / 2.0);
    let base = centre - n * (centre.dot(&n) - mid);
    let (s0, s1) = clip_line(base, dir, sw, sh, 2.0)?;
    // The stretch along the band, in the same coordinate as `base + dir·s`.
    let offset = base.dot(&dir);
    let (s0, s1) = (s0.max(b.along.0 - offset), s1.min(b.along.1 - offset));
    if s1 <= s0 {
        return None;
    }
    let strip = (sep / 4.0).clamp(2.0, 8.0);
    let mut at = base + dir * (0.5 * (s0 + s1));
    let mut strongest = f64::NEG_INFINITY;
    for k in 0..=16 {
        let p = base + dir * (s0 + (s1 - s0) * k as f64 / 16.0);
        let mean = |from: f64, to: f64| -> Option<f64> {
            let v: Vec<f64> = (0..5)
                .filter_map(|i| {
                    let q = p + n * (from + (to - from) * i as f64 / 4.0);
                    view.bilinear(q.x, q.y)
                })
                .collect();
            (v.len() >= 3).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        let inside = mean(-0.3 * sep, 0.3 * sep);
        let lo = mean(-0.5 * sep - 1.5 - strip, -0.5 * sep - 1.5);
        let hi = mean(0.5 * sep + 1.5, 0.5 * sep + 1.5 + strip);
        if let (Some(i), Some(a), Some(c)) = (inside, lo, hi) {
            let local = (b.polarity * (i - a)).min(b.polarity * (i - c));
            if local > strongest + 1e-9 {
                strongest = local;
                at = p;
            }
        }
    }
    // Back to full resolution: x_small = (x + ½)/f − ½.
    let ff = f as f64;
    let at = (at + V2::new(0.5, 0.5)) * ff - V2::new(0.5, 0.5);
    let seeds = b.rho.map(|r| {
        let (_, rho) = full_line(b.theta, r, f);
        at + n * (rho - at.dot(&n))
    });
    let inside =
        |p: &V2| p.x >= 0.0 && p.y >= 0.0 && p.x <= w as f64 - 1.0 && p.y <= h as f64 - 1.0;
    seeds.iter().all(inside).then_some(Found {
        seeds,
        dir,
        polarity: b.polarity,
    })
}

/// The line x·n = ρ of the reduced image at full resolution: x_full·n = f·ρ + ½(f − 1)(n_x + n_y).
fn full_line(theta: f64, rho: f64, f: i32) -> (V2, f64) {
    let n = V2::new(theta.cos(), theta.sin());
    let f = f as f64;
    (n, f * rho + 0.5 * (f - 1.0) * (n.x + n.y))
}

/// The orientations a band is looked for at: the [`dominant_orientations`] (exact where the
/// bead's edges are the frame's strongest), or a sweep every [`SWEEP_DEG`] between them. The
/// sweep is for a bead whose edges do not stand out in the frame's gradients: on look 208
/// (a bright bead under a glare, on a plate with vertical texture stripes) the texture held
/// the histogram's top, the glare's round outline spread over every angle, and the bead's own
/// orientation stood at 9 % of the top (the peaks are taken from 20 %), so it was never tried.
fn orientations(dominant: &[f64], pass: Pass) -> Vec<f64> {
    if pass == Pass::Dominant {
        return dominant.to_vec();
    }
    let step = SWEEP_DEG.to_radians();
    let pi = std::f64::consts::PI;
    (0..(180.0 / SWEEP_DEG).round() as usize)
        .map(|k| k as f64 * step)
        .filter(|t| {
            dominant.iter().all(|u| {
                let d = (u - t).rem_euclid(pi);
                d.min(pi - d) > 0.5 * step
            })
        })
        .collect()
}

/// The strongest peaks of the magnitude-weighted histogram of gradient orientation (mod π).
fn dominant_orientations(gx: &[f32], gy: &[f32]) -> Vec<f64> {
    const BINS: usize = 180;
    let mut hist = [0.0f64; BINS];
    for (&x, &y) in gx.iter().zip(gy) {
        let m = (x as f64).hypot(y as f64);
        if m > 0.0 {
            let a = (y as f64).atan2(x as f64).rem_euclid(std::f64::consts::PI);
            hist[((a / std::f64::consts::PI * BINS as f64) as usize).min(BINS - 1)] += m;
        }
    }
    let smooth: Vec<f64> = (0..BINS)
        .map(|i| {
            [(-2i64, 1.0), (-1, 2.0), (0, 3.0), (1, 2.0), (2, 1.0)]
                .iter()
                .map(|&(o, k)| k * hist[(i as i64 + o).rem_euclid(BINS as i64) as usize])
                .sum()
        })
        .collect();
    let top = smooth.iter().cloned().fold(0.0, f64::max);
    let mut peaks: Vec<(usize, f64)> = (0..BINS)
        .filter(|&i| {
            let (l, r) = (smooth[(i + BINS - 1) % BINS], smooth[(i + 1) % BINS]);
            smooth[i] > 0.0 && smooth[i] >= l && smooth[i] > r && smooth[i] >= 0.2 * top
        })
        .map(|i| (i, smooth[i]))
        .collect();
    peaks.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut out: Vec<usize> = Vec::new();
    for (i, _) in peaks {
        let far = out.iter().all(|&j| {
            let d = i.abs_diff(j);
            d.min(BINS - d) >= 10
        });
        if far {
            out.push(i);
        }
        if out.len() == ORIENTATIONS {
            break;
        }
    }
    out.into_iter()
        .map(|i| (i as f64 + 0.5) / BINS as f64 * std::f64::consts::PI)
        .collect()
}

/// The least and greatest of x·v over a w×h image (its corners').
fn extent(v: V2, w: usize, h: usize) -> (f64, f64) {
    let (x, y) = ((w - 1) as f64, (h - 1) as f64);
    [0.0, v.x * x, v.y * y, v.x * x + v.y * y]
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |m, &c| {
            (m.0.min(c), m.1.max(c))
        })
}

/// Parts of the frame along the lines a band is looked for in, as (k, parts): the whole frame,
/// its halves and its quarters (a bead runs out of the pool, it need not cross the frame).
const WINDOWS: [(usize, usize); 7] = [(0, 1), (0, 2), (1, 2), (0, 4), (1, 4), (2, 4), (3, 4)];

/// The reduced image's grey levels sorted by line of normal θ (ρ = x·n, one bin per pixel) and,
/// within a line, by quarter of the frame's extent along the lines: each window's part of a
/// line is then one slice. Built once per orientation for all [`WINDOWS`].
struct Lines {
    /// Grey levels grouped by bin (line × 4 + quarter).
    values: Vec<u8>,
    /// Start of each bin's group in `values` (one more than the bins).
    starts: Vec<usize>,
    /// Lowest ρ, reduced pixels.
    rmin: f64,
    /// Extent along the lines (lowest, highest), reduced pixels.
    along: (f64, f64),
}

impl Lines {
    fn new(grey: &[u8], w: usize, h: usize, n: V2, dir: V2) -> Self {
        let (amin, amax) = extent(dir, w, h);
        let (rmin, rmax) = extent(n, w, h);
        let nb = (rmax - rmin).floor() as usize + 1;
        let quarter = 4.0 / (amax - amin).max(1e-9);
        let bin = |x: usize, y: usize| {
            let (x, y) = (x as f64, y as f64);
            let b = ((x * n.x + y * n.y - rmin) as usize).min(nb - 1);
            let q = (((x * dir.x + y * dir.y - amin) * quarter) as usize).min(3);
            b * 4 + q
        };
        let mut starts = vec![0usize; nb * 4 + 1];
        for y in 0..h {
            for x in 0..w {
                starts[bin(x, y) + 1] += 1;
            }
        }
        for i in 1..starts.len() {
            starts[i] += starts[i - 1];
        }
        let mut fill = starts.clone();
        let mut values = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let k = bin(x, y);
                values[fill[k]] = grey[y * w + x];
                fill[k] += 1;
            }
        }
        Self {
            values,
            starts,
            rmin,
            along: (amin, amax),
        }
    }

    /// Number of lines (ρ bins).
    fn len(&self) -> usize {
        (self.starts.len() - 1) / 4
    }

    /// The grey levels of line `b` in quarters `q0..q1`.
    fn part(&self, b: usize, (q0, q1): (usize, usize)) -> &[u8] {
        &self.values[self.starts[b * 4 + q0]..self.starts[b * 4 + q1]]
    }
}

/// The bands across orientation θ: for each of [`WINDOWS`], the median grey along each line
/// over that part of the frame as a profile over ρ = x·n, and the best band in it (lit bands
/// only with `lit`).
fn bands_across(grey: &[u8], w: usize, h: usize, theta: f64, side: f64, lit: bool) -> Vec<Band> {
    let n = V2::new(theta.cos(), theta.sin());
    let dir = V2::new(n.y, -n.x);
    let lines = Lines::new(grey, w, h, n, dir);
    let mut scratch: Vec<u8> = Vec::with_capacity(w.max(h) * 2);
    WINDOWS
        .iter()
        .filter_map(|&(k, parts)| {
            let quarters = (k * 4 / parts, (k + 1) * 4 / parts);
            let (amin, amax) = lines.along;
            let window = (k as f64 / parts as f64, (k + 1) as f64 / parts as f64);
            let along = (
                amin + (amax - amin) * window.0,
                amin + (amax - amin) * window.1,
            );
            // The median along each line: glare and spatter inside a bead cover little of any line.
            let (prof, counts): (Vec<f64>, Vec<usize>) = (0..lines.len())
                .map(|b| {
                    scratch.clear();
                    scratch.extend_from_slice(lines.part(b, quarters));
                    let m = scratch.len() / 2;
                    match scratch.is_empty() {
                        true => (0.0, 0),
                        false => (*scratch.select_nth_unstable(m).1 as f64, scratch.len()),
                    }
                })
                .unzip();
            best_band(
                &prof,
                &counts,
                lines.rmin,
                (theta, side, lit),
                window,
                along,
            )
        })
        .collect()
}

/// The best band in a median profile over ρ (from `rmin`, one bin per reduced pixel) whose bins
/// hold `counts` grey levels, seen over `window` of the frame (`along`, reduced pixels).
fn best_band(
    prof: &[f64],
    counts: &[usize],
    rmin: f64,
    (theta, side, lit): (f64, f64, bool),
    window: (f64, f64),
    (a0, a1): (f64, f64),
) -> Option<Band> {
    let nb = prof.len();
    let full = counts.iter().copied().max()?;
    let valid: Vec<bool> = counts.iter().map(|&c| c * 10 >= full * 3).collect();
    let ok = |i: usize| valid.get(i).copied().unwrap_or(false);
    // Derivative (central difference of a [1 2 1]-smoothed profile) where both sides are valid.
    let sm: Vec<f64> = (0..nb)
        .map(|i| {
            if i == 0 || i + 1 >= nb {
                prof[i]
            } else {
                0.25 * prof[i - 1] + 0.5 * prof[i] + 0.25 * prof[i + 1]
            }
        })
        .collect();
    let d: Vec<f64> = (0..nb)
        .map(|i| {
            if i >= 2 && i + 2 < nb && (i - 2..=i + 2).all(ok) {
                0.5 * (sm[i + 1] - sm[i - 1])
            } else {
                0.0
            }
        })
        .collect();
    let mut ext: Vec<usize> = (1..nb.saturating_sub(1))
        .filter(|&i| {
            d[i] != 0.0
                && d[i].abs() >= d[i - 1].abs()
                && d[i].abs() > d[i + 1].abs()
                && d[i].abs() >= 1.0
        })
        .collect();
    ext.sort_by(|&a, &b| d[b].abs().total_cmp(&d[a].abs()));
    ext.truncate(12);
    let mean = |from: f64, to: f64| -> Option<f64> {
        let (a, b) = (from.max(0.0).round() as usize, to.max(0.0).round() as usize);
        let v: Vec<f64> = (a..=b.min(nb - 1))
            .filter(|&i| ok(i))
            .map(|i| prof[i])
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let sub = |i: usize| -> f64 {
        let (a, b, c) = (d[i - 1].abs(), d[i].abs(), d[i + 1].abs());
        let den = a - 2.0 * b + c;
        i as f64
            + if den < -1e-9 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            }
    };
    let mut best: Option<Band> = None;
    for &i in &ext {
        for &j in &ext {
            if j <= i || d[i].signum() == d[j].signum() {
                continue;
            }
            let sep = (j - i) as f64;
            if sep < MIN_SEP.max(0.025 * side) || sep > MAX_SEP * side {
                continue;
            }
            let pol = d[i].signum();
            let strip = (sep / 3.0).clamp(2.0, 10.0);
            let (fi, fj) = (i as f64, j as f64);
            let (Some(inside), Some(lo), Some(hi)) = (
                mean(fi + 0.2 * sep, fj - 0.2 * sep),
                mean(fi - 2.0 - strip, fi - 2.0),
                mean(fj + 2.0, fj + 2.0 + strip),
            ) else {
                continue;
            };
            if fi - 2.0 - strip < 0.0 {
                continue;
            }
            let contrast = (pol * (inside - lo)).min(pol * (inside - hi));
            // A saturated inside is the pool or the arc, most often, not a bead; but a bright
            // bead near the pool may be lit to the sensor's top too, so a `lit` search (the
            // last resort) takes bright bands saturated inside, and only those.
            let saturated = inside >= SATURATED;
            let admitted = if lit {
                saturated && pol > 0.0
            } else {
                !saturated
            };
            if contrast < MIN_BAND_CONTRAST || !admitted {
                continue;
            }
            // Sharp edges and a strong band; a band seen over more of the frame a little more.
            let score = d[i].abs().min(d[j].abs()) * contrast * (window.1 - window.0).sqrt();
            if best.is_none_or(|b| score > b.score) {
                best = Some(Band {
                    theta,
                    rho: [rmin + sub(i) + 0.5, rmin + sub(j) + 0.5],
                    along: (a0, a1),
                    polarity: pol,
                    score,
                });
            }
        }
    }
    best
}

/// The part of the line x·n = ρ inside a w×h image.
fn clip_segment(n: V2, rho: f64, w: usize, h: usize) -> Option<Segment> {
    let p = n * rho;
    let d = V2::new(-n.y, n.x);
    let (s0, s1) = clip_line(p, d, w, h, 0.0)?;
    let (a, b) = (p + d * s0, p + d * s1);
    Some([[a.x, a.y], [b.x, b.y]])
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Point, Scalar, Vector, CV_8UC1};

    fn find(img: &Mat, c: &mut Vec<Segment>, pass: Pass, lit: bool) -> Vec<Found> {
        let finder = Finder::new(img)
            .unwrap()
            .expect("a frame large enough to search");
        finder.find(c, pass, lit).unwrap()
    }

    #[test]
    fn a_bright_band_is_found_and_a_single_step_is_not() {
        let mut img =
            Mat::new_rows_cols_with_default(300, 400, CV_8UC1, Scalar::all(70.0)).unwrap();
        let pts = Vector::<Point>::from_iter([
            Point::new(0, 100),
            Point::new(400, 60),
            Point::new(400, 180),
            Point::new(0, 220),
        ]);
        imgproc::fill_convex_poly(&mut img, &pts, Scalar::all(160.0), imgproc::LINE_8, 0).unwrap();
        let mut c = Vec::new();
        let mut found = find(&img, &mut c, Pass::Dominant, false);
        found.extend(find(&img, &mut c, Pass::Sweep, false));
        // The bead's band is among the candidates (the caller probes each; the sweep's
        // orientations also give bands where the bead's ends cross their lines).
        let f = found
            .iter()
            .find(|f| f.dir.x.abs() > 0.98)
            .expect("a band along the bead");
        assert_eq!(f.polarity, 1.0);
        let sep = (f.seeds[1] - f.seeds[0]).norm();
        assert!((sep - 119.0).abs() < 6.0, "seeds {:?}", f.seeds);
        assert!(c.len() >= 2);

        let mut step =
            Mat::new_rows_cols_with_default(300, 400, CV_8UC1, Scalar::all(70.0)).unwrap();
        imgproc::rectangle(
            &mut step,
            core::Rect::new(0, 150, 400, 150),
            Scalar::all(160.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        // Across the step the sweep's oblique lines give short bands where their quarter of
        // the frame meets the border; the tracker's probes refuse them: no width from the step.
        let windowed = find(&step, &mut Vec::new(), Pass::Sweep, false);
        let mut t = super::super::WidthTracker::new(Default::default(), 400, 300).unwrap();
        let r = t.measure(&step).unwrap();
        assert!(
            r.curves.is_none() || r.confidence < 0.5,
            "{} candidates, confidence {}",
            windowed.len(),
            r.confidence
        );
        let blank = Mat::new_rows_cols_with_default(300, 400, CV_8UC1, Scalar::all(70.0)).unwrap();
        for pass in [Pass::Dominant, Pass::Sweep] {
            assert!(find(&blank, &mut Vec::new(), pass, false).is_empty());
        }
    }
}
