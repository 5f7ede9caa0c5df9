//! Owns finding the laser cross-hair in a grey image: its centre and the four arm ends, sub-pixel.
//! Must not touch the calibration maths (geometry::crosshair) or any I/O.
//!
//! Method: histogram background (median) and peak → lit threshold → sub-pixel stripe centres
//! (weighted centroid of each short lit run, per row and per column) → RANSAC for two lines,
//! refined by total least squares away from the crossing → centre = intersection → each arm end
//! where the intensity averaged across the line falls half-way between the arm's local plateau
//! and the local background, interpolated between samples 0.5 px apart.

use std::fmt;

use crate::grey::GreyView;
use weldvision_geometry::rng::Rng;

type P2 = [f64; 2];

/// The cross-hair in pixel coordinates (u right, v down, pixel centres at integers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrosshairPixels {
    /// Crossing point of the two fitted lines, px.
    pub centre: [f64; 2],
    /// End of the top arm (towards −v along the line closer to vertical), px.
    pub top: [f64; 2],
    /// End of the bottom arm (towards +v along the line closer to vertical), px.
    pub bottom: [f64; 2],
    /// End of the left arm (towards −u along the other line), px.
    pub left: [f64; 2],
    /// End of the right arm (towards +u along the other line), px.
    pub right: [f64; 2],
    /// rms distance (px) of the lit pixels (stripe centres) from each fitted line, [top-bottom line, left-right line]
    pub line_rms_px: [f64; 2],
}

/// Why no cross-hair was found.
#[derive(Debug, Clone, PartialEq)]
pub enum CrosshairFindError {
    /// The image description is inconsistent (zero size, stride < width, short buffer, huge).
    BadImage(String),
    /// An option is out of range or not finite.
    BadOptions(&'static str),
    /// Brightest pixels are less than `min_contrast` above the background.
    TooDark {
        /// The grey level the brightest pixels reach.
        peak: u8,
    },
    /// So many stripe candidates that this is not a cross-hair on a dark plate.
    TooCluttered {
        /// How many stripe samples were found.
        samples: usize,
    },
    /// Fewer than two lines had enough support.
    NotTwoLines {
        /// How many lines had enough support.
        found: usize,
    },
    /// Two lines were found but they are closer to parallel than `min_line_angle_deg`.
    LinesTooParallel {
        /// The angle between the two lines, degrees.
        angle_deg: f64,
    },
    /// The lines intersect outside the image.
    CentreOutside {
        /// Where the lines meet, px (x, y).
        centre: [f64; 2],
    },
    /// No lit arm (or one shorter than `min_arm_px`) on that side of the centre.
    ArmMissing {
        /// Which arm: the side of the centre it should be on.
        arm: &'static str,
    },
    /// The arm runs into the image border, so its end is not seen.
    ArmClipped {
        /// Which arm: the side of the centre it is on.
        arm: &'static str,
    },
}

impl fmt::Display for CrosshairFindError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use CrosshairFindError::*;
        match self {
            BadImage(why) => write!(f, "bad image: {why}"),
            BadOptions(why) => write!(f, "bad cross-hair options: {why}"),
            TooDark { peak } => write!(f, "image too dark / low contrast (peak grey {peak})"),
            TooCluttered { samples } => {
                write!(f, "image too cluttered ({samples} stripe candidates)")
            }
            NotTwoLines { found } => write!(f, "expected two laser lines, found {found}"),
            LinesTooParallel { angle_deg } => {
                write!(
                    f,
                    "laser lines only {angle_deg:.1}° apart (nearly parallel)"
                )
            }
            CentreOutside { centre } => {
                write!(
                    f,
                    "lines cross outside the image at ({:.1}, {:.1})",
                    centre[0], centre[1]
                )
            }
            ArmMissing { arm } => write!(f, "cross-hair arm '{arm}' is missing or too short"),
            ArmClipped { arm } => write!(f, "cross-hair arm '{arm}' runs out of the image"),
        }
    }
}

impl std::error::Error for CrosshairFindError {}

/// Tuning knobs; the defaults suit a 1528×1200 band-pass image with lines ~3–8 px wide.
#[derive(Debug, Clone, PartialEq)]
pub struct FindOptions {
    /// Lit threshold, as the fraction of the way from background to peak grey.
    pub lit_fraction: f64,
    /// Minimum peak − background grey difference, else `TooDark`.
    pub min_contrast: u8,
    /// Longest lit run (px) along a row/column still taken as a stripe cross-section.
    pub max_stripe_px: usize,
    /// RANSAC / refit inlier distance (px).
    pub ransac_tol_px: f64,
    /// Line hypotheses (random pairs of stripe centres) drawn per RANSAC search.
    pub ransac_iterations: usize,
    /// Minimum stripe-centre samples supporting a line.
    pub min_line_samples: usize,
    /// Lines closer than this to parallel are refused.
    pub min_line_angle_deg: f64,
    /// Half width (px) of the band across the line that is averaged when walking an arm.
    pub band_half_px: f64,
    /// Arms shorter than this (px from the centre) count as missing.
    pub min_arm_px: f64,
    /// Dark gaps along an arm up to this long (px) are bridged.
    pub max_gap_px: f64,
}

impl Default for FindOptions {
    fn default() -> Self {
        FindOptions {
            lit_fraction: 0.3,
            min_contrast: 40,
            max_stripe_px: 20,
            ransac_tol_px: 1.5,
            ransac_iterations: 500,
            min_line_samples: 30,
            min_line_angle_deg: 20.0,
            band_half_px: 4.0,
            min_arm_px: 5.0,
            max_gap_px: 3.0,
        }
    }
}

/// Along-line sampling step (px) of the arm profiles.
const STEP: f64 = 0.5;
/// Length (px) of profile, just past the crossing, giving an arm's reference level.
const REF_PX: f64 = 10.0;
/// More stripe-centre samples than this means clutter, not a cross-hair.
const MAX_SAMPLES: usize = 100_000;
/// Largest accepted image side.
const MAX_SIDE: usize = 1 << 15;

/// Finds the cross-hair centre and its four arm ends, sub-pixel.
pub fn find_crosshair(
    img: &GreyView,
    opts: &FindOptions,
) -> Result<CrosshairPixels, CrosshairFindError> {
    use CrosshairFindError::*;
    check_options(opts)?;
    check_image(img)?;
    let (bg, peak) = background_and_peak(img);
    if peak.saturating_sub(bg) < opts.min_contrast {
        return Err(TooDark { peak });
    }
    let bgf = f64::from(bg);
    let thr = bgf + opts.lit_fraction * f64::from(peak.saturating_sub(bg));
    let (pts, stripe_px) = stripe_centres(img, thr, bgf, opts.max_stripe_px)?;
    let (la, lb) = find_two_lines(&pts, opts)?;

    // Refit each line away from the crossing, where the two stripes merge.
    let excl = stripe_px + 2.0;
    let tol = opts.ransac_tol_px;
    let (la, _) = refine(&pts, la, tol, Some(&lb), excl).ok_or(NotTwoLines { found: 0 })?;
    let (lb, rms_b) = refine(&pts, lb, tol, Some(&la), excl).ok_or(NotTwoLines { found: 1 })?;
    let (la, rms_a) = refine(&pts, la, tol, Some(&lb), excl).ok_or(NotTwoLines { found: 0 })?;
    let angle_deg = dot(la.d, lb.d).abs().min(1.0).acos().to_degrees();
    if angle_deg < opts.min_line_angle_deg {
        return Err(LinesTooParallel { angle_deg });
    }
    let centre = intersect(&la, &lb).ok_or(LinesTooParallel { angle_deg })?;
    let inside = |x: f64, n: usize| (-0.5..=n as f64 - 0.5).contains(&x);
    if !(inside(centre[0], img.width) && inside(centre[1], img.height)) {
        return Err(CentreOutside { centre });
    }

    // Label: top-bottom is the line closer to vertical; orient it downwards, the other rightwards.
    let (mut tb, mut lr, line_rms_px) = if la.d[1].abs() >= lb.d[1].abs() {
        (la, lb, [rms_a, rms_b])
    } else {
        (lb, la, [rms_b, rms_a])
    };
    if tb.d[1] < 0.0 {
        tb.d = neg(tb.d);
    }
    if lr.d[0] < 0.0 {
        lr.d = neg(lr.d);
    }

    // Walk the arms from just beyond the other line's stripe (band ± w must clear it).
    let w = opts.band_half_px;
    let (sin_a, cos_a) = (cross(tb.d, lr.d).abs(), dot(tb.d, lr.d).abs());
    let t0 = (stripe_px + w * cos_a) / sin_a + 2.0;
    let arms = [
        ("top", neg(tb.d)),
        ("bottom", tb.d),
        ("left", neg(lr.d)),
        ("right", lr.d),
    ];
    let profiles: Vec<Vec<f64>> = arms
        .iter()
        .map(|&(_, d)| profile(img, centre, d, t0, w))
        .collect();
    let n_ref = (REF_PX / STEP) as usize;
    let refs: Vec<f64> = profiles
        .iter()
        .map(|p| median(&p[..n_ref.min(p.len())]))
        .collect();
    let best = refs.iter().fold(0.0f64, |m, &r| m.max(r - bgf));
    let mut ends = [[0.0; 2]; 4];
    for (k, &(arm, d)) in arms.iter().enumerate() {
        if refs[k] - bgf < 0.3 * best {
            return Err(ArmMissing { arm });
        }
        let t =
            t0 + arm_end(&profiles[k], refs[k], bgf, opts.max_gap_px).ok_or(ArmClipped { arm })?;
        if t < opts.min_arm_px || !t.is_finite() {
            return Err(ArmMissing { arm });
        }
        ends[k] = along(centre, d, t);
    }
    Ok(CrosshairPixels {
        centre,
        top: ends[0],
        bottom: ends[1],
        left: ends[2],
        right: ends[3],
        line_rms_px,
    })
}

fn check_options(o: &FindOptions) -> Result<(), CrosshairFindError> {
    let within = |x: f64, lo: f64, hi: f64| x.is_finite() && (lo..=hi).contains(&x);
    #[rustfmt::skip]
    let checks = [
        (within(o.lit_fraction, 0.05, 0.95), "lit_fraction must be in [0.05, 0.95]"),
        (within(o.ransac_tol_px, 0.2, 20.0), "ransac_tol_px must be in [0.2, 20]"),
        (within(o.band_half_px, 1.0, 30.0), "band_half_px must be in [1, 30]"),
        (within(o.min_line_angle_deg, 5.0, 89.0), "min_line_angle_deg must be in [5, 89]"),
        (within(o.min_arm_px, 0.0, 1e5), "min_arm_px must be in [0, 1e5]"),
        (within(o.max_gap_px, 0.0, 50.0), "max_gap_px must be in [0, 50]"),
        ((2..=500).contains(&o.max_stripe_px), "max_stripe_px must be in [2, 500]"),
        ((1..=100_000).contains(&o.ransac_iterations), "ransac_iterations must be in [1, 1e5]"),
        (o.min_line_samples >= 5, "min_line_samples must be at least 5"),
    ];
    match checks.iter().find(|(ok, _)| !ok) {
        Some(&(_, why)) => Err(CrosshairFindError::BadOptions(why)),
        None => Ok(()),
    }
}

fn check_image(img: &GreyView) -> Result<(), CrosshairFindError> {
    let bad = |s: String| Err(CrosshairFindError::BadImage(s));
    if let Err(e) = img.check() {
        return bad(e.to_string());
    }
    let (w, h) = (img.width, img.height);
    if w > MAX_SIDE || h > MAX_SIDE {
        return bad(format!("image {w}x{h} larger than {MAX_SIDE} px a side"));
    }
    Ok(())
}

/// Background = median grey; peak = grey level reached by the brightest ~0.01 % (≥ 10) pixels.
fn background_and_peak(img: &GreyView) -> (u8, u8) {
    let mut hist = [0usize; 256];
    for v in 0..img.height {
        for &p in &img.pixels[v * img.stride..v * img.stride + img.width] {
            hist[usize::from(p)] += 1;
        }
    }
    let total = img.width * img.height;
    // First grey level (in the given order) at which the running count reaches `need`.
    let level = |order: &mut dyn Iterator<Item = usize>, need: usize| {
        let mut acc = 0;
        for i in order {
            acc += hist[i];
            if acc >= need {
                return i as u8;
            }
        }
        0
    };
    let bg = level(&mut (0..256), total.div_ceil(2));
    let peak = level(
        &mut (0..256).rev(),
        (total / 10_000).clamp(10, 200).min(total),
    );
    (bg, peak)
}

/// Sub-pixel stripe centres: the background-subtracted centroid of each lit run no longer than
/// `max_run`, along every row and every column, kept only if chained to a run in a neighbouring
/// row/column (drops isolated speckle). Also returns the median run length (px) of those kept.
fn stripe_centres(
    img: &GreyView,
    thr: f64,
    bg: f64,
    max_run: usize,
) -> Result<(Vec<P2>, f64), CrosshairFindError> {
    let mut count = 0;
    let mut scan = |n_lines: usize, line: &dyn Fn(usize) -> Vec<u8>| {
        let mut lines = Vec::with_capacity(n_lines);
        for k in 0..n_lines {
            let runs = scan_runs(&line(k), thr, bg, max_run);
            count += runs.len();
            if count > MAX_SAMPLES {
                return Err(CrosshairFindError::TooCluttered { samples: count });
            }
            lines.push(runs);
        }
        Ok(lines)
    };
    let (w, h, s) = (img.width, img.height, img.stride);
    let rows = scan(h, &|v| img.pixels[v * s..v * s + w].to_vec())?;
    let cols = scan(w, &|u| (0..h).map(|v| img.pixels[v * s + u]).collect())?;
    let (mut pts, mut lens) = (Vec::new(), Vec::new());
    for (lines, is_row) in [(&rows, true), (&cols, false)] {
        for (k, runs) in lines.iter().enumerate() {
            let near = |j: usize, c: f64, len: usize| {
                let close = |&(c2, _): &(f64, usize)| (c2 - c).abs() <= len.max(2) as f64;
                lines.get(j).is_some_and(|r| r.iter().any(close))
            };
            for &(c, len) in runs {
                if near(k.wrapping_sub(1), c, len) || near(k + 1, c, len) {
                    pts.push(if is_row { [c, k as f64] } else { [k as f64, c] });
                    lens.push(len as f64);
                }
            }
        }
    }
    if pts.is_empty() {
        return Err(CrosshairFindError::NotTwoLines { found: 0 });
    }
    Ok((pts, median(&lens)))
}

/// (centroid, run length) of each run of values > `thr` not touching the ends, using weights
/// max(value − bg, 0) over the run widened by two pixels each side.
fn scan_runs(line: &[u8], thr: f64, bg: f64, max_run: usize) -> Vec<(f64, usize)> {
    let (n, mut i, mut out) = (line.len(), 0, Vec::new());
    let lit = |i: usize| f64::from(line[i]) > thr;
    while i < n {
        if !lit(i) {
            i += 1;
            continue;
        }
        let a = i;
        while i < n && lit(i) {
            i += 1;
        }
        if i - a > max_run || a < 2 || i + 2 > n {
            continue;
        }
        let (mut s, mut sw) = (0.0, 0.0);
        for (j, &x) in line.iter().enumerate().take(i + 2).skip(a - 2) {
            let w = (f64::from(x) - bg).max(0.0);
            s += w * j as f64;
            sw += w;
        }
        if sw > 0.0 {
            out.push((s / sw, i - a));
        }
    }
    out
}

#[derive(Debug, Clone, Copy)]
struct Line {
    p: P2,
    /// Unit direction.
    d: P2,
}

impl Line {
    /// Signed perpendicular distance of `q`.
    fn dist(&self, q: P2) -> f64 {
        cross(self.d, sub(q, self.p))
    }
}

/// Dominant line, then the best line at least `min_line_angle_deg` from it among the rest.
fn find_two_lines(pts: &[P2], opts: &FindOptions) -> Result<(Line, Line), CrosshairFindError> {
    use CrosshairFindError::*;
    let mut rng = Rng::new(0x9E37_79B9_7F4A_7C15);
    let tol = opts.ransac_tol_px;
    let first = ransac(pts, opts, None, &mut rng).ok_or(NotTwoLines { found: 0 })?;
    let (first, _) = refine(pts, first, tol, None, 0.0).ok_or(NotTwoLines { found: 0 })?;
    let rest: Vec<P2> = pts
        .iter()
        .copied()
        .filter(|&q| first.dist(q).abs() >= 2.0 * tol)
        .collect();
    let cos_max = opts.min_line_angle_deg.to_radians().cos();
    if let Some(second) = ransac(&rest, opts, Some((first.d, cos_max)), &mut rng) {
        return Ok((first, second));
    }
    match ransac(&rest, opts, None, &mut rng) {
        Some(l) => Err(LinesTooParallel {
            angle_deg: dot(first.d, l.d).abs().min(1.0).acos().to_degrees(),
        }),
        None => Err(NotTwoLines { found: 1 }),
    }
}

/// RANSAC line with the most samples within `ransac_tol_px`, optionally only directions whose
/// |cos| to `avoid.0` is at most `avoid.1`. `None` if fewer than `min_line_samples` support it.
fn ransac(pts: &[P2], opts: &FindOptions, avoid: Option<(P2, f64)>, rng: &mut Rng) -> Option<Line> {
    if pts.len() < opts.min_line_samples {
        return None;
    }
    let (mut best, mut best_n) = (None, 0);
    for _ in 0..opts.ransac_iterations {
        let (a, b) = (pts[rng.below(pts.len())], pts[rng.below(pts.len())]);
        let ab = sub(b, a);
        let len = ab[0].hypot(ab[1]);
        if len < 8.0 {
            continue;
        }
        let line = Line {
            p: a,
            d: [ab[0] / len, ab[1] / len],
        };
        if avoid.is_some_and(|(d, c)| dot(d, line.d).abs() > c) {
            continue;
        }
        let n = pts
            .iter()
            .filter(|&&q| line.dist(q).abs() < opts.ransac_tol_px)
            .count();
        if n > best_n {
            (best, best_n) = (Some(line), n);
        }
    }
    best.filter(|_| best_n >= opts.min_line_samples)
}

/// Total-least-squares refit on samples near `line`, skipping those within `excl` px of `other`
/// (the crossing); the last passes also drop samples beyond 3 rms. Returns the line and its rms.
fn refine(
    pts: &[P2],
    mut line: Line,
    tol: f64,
    other: Option<&Line>,
    excl: f64,
) -> Option<(Line, f64)> {
    let mut rms = tol;
    for pass in 0..4 {
        let band = if pass < 2 {
            tol
        } else {
            (3.0 * rms).clamp(0.3, tol)
        };
        let sel: Vec<P2> = pts
            .iter()
            .copied()
            .filter(|&q| line.dist(q).abs() < band && other.is_none_or(|o| o.dist(q).abs() > excl))
            .collect();
        (line, rms) = fit_line(&sel)?;
    }
    Some((line, rms))
}

/// Total least squares: centroid and principal axis; also the rms perpendicular residual.
fn fit_line(pts: &[P2]) -> Option<(Line, f64)> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let s = pts
        .iter()
        .fold([0.0, 0.0], |a, q| [a[0] + q[0], a[1] + q[1]]);
    let m = [s[0] / n, s[1] / n];
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for &q in pts {
        let d = sub(q, m);
        sxx += d[0] * d[0];
        syy += d[1] * d[1];
        sxy += d[0] * d[1];
    }
    let th = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let line = Line {
        p: m,
        d: [th.cos(), th.sin()],
    };
    let rms = (pts.iter().map(|&q| line.dist(q).powi(2)).sum::<f64>() / n).sqrt();
    rms.is_finite().then_some((line, rms))
}

fn intersect(a: &Line, b: &Line) -> Option<P2> {
    let den = cross(a.d, b.d);
    if den.abs() < 1e-9 {
        return None;
    }
    Some(along(a.p, a.d, cross(sub(b.p, a.p), b.d) / den))
}

/// Mean intensity across the line (± `w`, bilinear, 0.5 px apart) at t = t0, t0 + STEP, …
/// from `c` along `d`, until the line leaves the image.
fn profile(img: &GreyView, c: P2, d: P2, t0: f64, w: f64) -> Vec<f64> {
    let n = [-d[1], d[0]];
    let m = (2.0 * w / STEP).round() as usize;
    let (wf, hf) = (img.width as f64 - 0.5, img.height as f64 - 0.5);
    let mut out = Vec::new();
    let mut t = t0;
    while t < (img.width + img.height) as f64 {
        let p = along(c, d, t);
        if !(p[0] >= -0.5 && p[0] <= wf && p[1] >= -0.5 && p[1] <= hf) {
            break;
        }
        let sum: f64 = (0..=m)
            .map(|j| bilinear(img, along(p, n, j as f64 * STEP - w)))
            .sum();
        out.push(sum / (m + 1) as f64);
        t += STEP;
    }
    out
}

/// Bilinear grey value, coordinates clamped to the image.
fn bilinear(img: &GreyView, q: P2) -> f64 {
    let u = q[0].clamp(0.0, (img.width - 1) as f64);
    let v = q[1].clamp(0.0, (img.height - 1) as f64);
    let (u0, v0) = (u.floor() as usize, v.floor() as usize);
    let (u1, v1) = ((u0 + 1).min(img.width - 1), (v0 + 1).min(img.height - 1));
    let (fu, fv) = (u - u0 as f64, v - v0 as f64);
    let px = |x: usize, y: usize| f64::from(img.pixels[y * img.stride + x]);
    (px(u0, v0) * (1.0 - fu) + px(u1, v0) * fu) * (1.0 - fv)
        + (px(u0, v1) * (1.0 - fu) + px(u1, v1) * fu) * fv
}

/// Distance along profile `p` (from its start) where it falls to half-way between the arm's
/// local plateau and the local background. Rough end = first point where `p` stays below 35 %
/// of the reference contrast for `gap_px`; `None` if that never happens (arm clipped).
fn arm_end(p: &[f64], reference: f64, bg: f64, gap_px: f64) -> Option<f64> {
    let gap = (gap_px / STEP).ceil() as usize + 1;
    let rough = bg + 0.35 * (reference - bg);
    let ie =
        (0..p.len()).find(|&i| i + gap <= p.len() && p[i..i + gap].iter().all(|&x| x < rough))?;
    let px = |d: f64| (d / STEP) as usize;
    let (pl_hi, bg_lo) = (ie.saturating_sub(px(4.0)), ie + px(3.0));
    let pl_lo = pl_hi.saturating_sub(px(15.0));
    let plateau = if pl_hi > pl_lo {
        median(&p[pl_lo..pl_hi])
    } else {
        reference
    };
    let bg_hi = (ie + px(20.0)).min(p.len());
    let local_bg = if bg_hi >= bg_lo + 8 {
        median(&p[bg_lo..bg_hi])
    } else {
        bg
    };
    let level = 0.5 * (plateau + local_bg);
    // Outermost sample at or above the level before the rough end; interpolate to the next.
    match (pl_hi..ie).rev().find(|&i| p[i] >= level) {
        Some(i) if p[i] > p[i + 1] => {
            Some(STEP * (i as f64 + ((p[i] - level) / (p[i] - p[i + 1])).min(1.0)))
        }
        _ => Some(STEP * ie as f64),
    }
}

fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}
fn neg(a: P2) -> P2 {
    [-a[0], -a[1]]
}
fn dot(a: P2, b: P2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
fn along(p: P2, d: P2, t: f64) -> P2 {
    [p[0] + d[0] * t, p[1] + d[1] * t]
}

#[cfg(test)]
mod tests {
    use super::*;
    use CrosshairFindError as E;

    const W: usize = 1528;
    const H: usize = 1200;

    use weldvision_synth::crosshair::{render_arms, CrosshairLook as Look};

    /// Test cases' random numbers: uniform in [0, 1) and an index below n.
    struct Lcg(Rng);
    impl Lcg {
        fn unit(&mut self) -> f64 {
            self.0.uniform()
        }
        fn below(&mut self, n: usize) -> usize {
            ((self.0.uniform() * n as f64) as usize).min(n.saturating_sub(1))
        }
    }

    const LOOK: Look = Look {
        sigma: 1.2,
        fall: 0.6,
        bg: 15.0,
        noise: 3.0,
        speckle: 0,
    };

    fn render(arms: &[(P2, P2, f64)], look: &Look, seed: u64) -> Vec<u8> {
        render_arms(W, H, arms, look, seed)
    }

    /// A cross-hair: centre, line directions (deg from +u), arm lengths [a+, a−, b+, b−] (0 =
    /// no arm), peak grey of lines a and b.
    struct Cross {
        c: P2,
        ang: [f64; 2],
        len: [f64; 4],
        peak: [f64; 2],
    }

    impl Cross {
        fn ends(&self) -> [P2; 4] {
            let dir = |a: f64| [a.to_radians().cos(), a.to_radians().sin()];
            let (da, db, l) = (dir(self.ang[0]), dir(self.ang[1]), self.len);
            [
                along(self.c, da, l[0]),
                along(self.c, da, -l[1]),
                along(self.c, db, l[2]),
                along(self.c, db, -l[3]),
            ]
        }
        fn arms(&self) -> Vec<(P2, P2, f64)> {
            let e = self.ends();
            (0..4)
                .filter(|&k| self.len[k] > 0.0)
                .map(|k| (self.c, e[k], self.peak[k / 2]))
                .collect()
        }
        /// [centre, top, bottom, left, right] by the labelling convention.
        fn truth(&self) -> [P2; 5] {
            let e = self.ends();
            let vert = |a: f64| a.to_radians().sin().abs();
            let a_is_tb = vert(self.ang[0]) > vert(self.ang[1]);
            let (tb, lr) = if a_is_tb {
                ((e[0], e[1]), (e[2], e[3]))
            } else {
                ((e[2], e[3]), (e[0], e[1]))
            };
            let (top, bottom) = if tb.0[1] < tb.1[1] { tb } else { (tb.1, tb.0) };
            let (left, right) = if lr.0[0] < lr.1[0] { lr } else { (lr.1, lr.0) };
            [self.c, top, bottom, left, right]
        }
    }

    fn grey(width: usize, height: usize, stride: usize, pixels: &[u8]) -> GreyView<'_> {
        GreyView {
            width,
            height,
            stride,
            pixels,
            coverage: None,
            reads: None,
            headroom: 1.0,
        }
    }

    fn find(px: &[u8]) -> Result<CrosshairPixels, CrosshairFindError> {
        find_crosshair(&grey(W, H, W, px), &FindOptions::default())
    }

    fn dist(a: P2, b: P2) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// Renders, finds, prints and checks (centre < 0.1 px, ends < 0.5 px); returns the errors.
    fn check(name: &str, cross: &Cross, look: &Look, seed: u64) -> (f64, f64) {
        let r = find(&render(&cross.arms(), look, seed)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (t, got) = (cross.truth(), [r.centre, r.top, r.bottom, r.left, r.right]);
        let err: Vec<f64> = (0..5).map(|k| dist(got[k], t[k])).collect();
        let end = err[1..].iter().fold(0.0f64, |m, &e| m.max(e));
        eprintln!(
            "{name:22} centre {:.3} | top {:.3} bottom {:.3} left {:.3} right {:.3} px | rms {:.3} {:.3}",
            err[0], err[1], err[2], err[3], err[4], r.line_rms_px[0], r.line_rms_px[1]
        );
        assert!(err[0] < 0.1 && end < 0.5, "{name}: errors {err:?}");
        (err[0], end)
    }

    #[test]
    fn accuracy_on_rendered_crosshairs() {
        let l = |bg, noise, speckle| Look {
            bg,
            noise,
            speckle,
            ..LOOK
        };
        #[rustfmt::skip]
        let cases = [
            ("axis-aligned", [764.3, 600.7], [0.0, 90.0], [450.0, 500.0, 400.0, 300.0], [220.0, 200.0], l(15.0, 2.5, 0)),
            ("rolled 20°", [764.6, 600.2], [20.0, 110.0], [400.0, 350.0, 300.0, 450.0], [210.0, 230.0], l(12.0, 2.5, 0)),
            ("rolled 88°", [762.8, 598.4], [88.0, 178.0], [350.0, 420.0, 500.0, 380.0], [200.0, 180.0], l(20.0, 3.0, 0)),
            ("perspective, 70°", [700.2, 650.9], [8.0, 78.0], [600.0, 120.0, 350.0, 80.0], [230.0, 170.0], l(10.0, 2.0, 0)),
            ("perspective, 70° b", [640.7, 500.1], [-15.0, 55.0], [200.0, 550.0, 90.0, 400.0], [190.0, 240.0], l(25.0, 3.0, 0)),
            ("acute 60°", [800.5, 610.5], [5.0, 65.0], [500.0, 400.0, 420.0, 380.0], [200.0, 200.0], l(18.0, 2.5, 0)),
            ("arms 60 px", [300.4, 900.6], [30.0, 120.0], [60.0; 4], [200.0, 220.0], l(15.0, 3.0, 0)),
            ("noise σ4, 400 speckles", [820.1, 560.8], [12.0, 97.0], [300.0, 250.0, 200.0, 350.0], [150.0, 160.0], l(30.0, 4.0, 400)),
            ("3000 speckles", [760.9, 610.2], [-40.0, 52.0], [250.0, 330.0, 280.0, 200.0], [180.0, 200.0], l(8.0, 3.0, 3000)),
        ];
        let (mut worst_c, mut worst_e) = (0.0f64, 0.0f64);
        for (i, (name, c, ang, len, peak, look)) in cases.into_iter().enumerate() {
            let (ec, ee) = check(name, &Cross { c, ang, len, peak }, &look, 1000 + i as u64);
            (worst_c, worst_e) = (worst_c.max(ec), worst_e.max(ee));
        }
        eprintln!(
            "fixed cases: worst centre error {worst_c:.3} px, worst end error {worst_e:.3} px"
        );
    }

    /// Random roll, 60–120° between lines, arms 50–380 px, peaks 150–250, background 5–30, noise
    /// σ 2–4, stripe σ 0.9–2.5 px, end fall-off 10–90 % over 0.8–3 px, 100 speckles.
    #[test]
    fn accuracy_on_random_crosshairs() {
        let mut r = Lcg(Rng::new(7));
        let (mut worst_c, mut worst_e) = (0.0f64, 0.0f64);
        for i in 0..16 {
            let (roll, between) = (360.0 * r.unit(), 60.0 + 60.0 * r.unit());
            let c = [500.0 + 528.0 * r.unit(), 400.0 + 400.0 * r.unit()];
            let len = [0; 4].map(|_| 50.0 + 330.0 * r.unit());
            let peak = [150.0 + 100.0 * r.unit(), 150.0 + 100.0 * r.unit()];
            let (bg, noise) = (5.0 + 25.0 * r.unit(), 2.0 + 2.0 * r.unit());
            let (sigma, fall) = (0.9 + 1.6 * r.unit(), 0.3 + 0.9 * r.unit());
            let look = Look {
                sigma,
                fall,
                bg,
                noise,
                speckle: 100,
            };
            let name = format!("#{i} roll {roll:.0}° ∠{between:.0}° σ{sigma:.1}");
            let (ec, ee) = check(
                &name,
                &Cross {
                    c,
                    ang: [roll, roll + between],
                    len,
                    peak,
                },
                &look,
                77 + i,
            );
            (worst_c, worst_e) = (worst_c.max(ec), worst_e.max(ee));
        }
        eprintln!(
            "random cases: worst centre error {worst_c:.3} px, worst end error {worst_e:.3} px"
        );
    }

    #[test]
    fn refuses_bad_images_and_options() {
        let buf = vec![0u8; 100];
        let opts = FindOptions::default();
        for (w, h, s) in [
            (0, 10, 10),
            (10, 0, 10),
            (10, 10, 9),
            (10, 11, 10),
            (usize::MAX, 2, usize::MAX),
        ] {
            let e = find_crosshair(&grey(w, h, s, &buf), &opts).err();
            assert!(
                matches!(e, Some(E::BadImage(_))),
                "{w}x{h} stride {s}: {e:?}"
            );
        }
        let bad = FindOptions {
            lit_fraction: f64::NAN,
            ..FindOptions::default()
        };
        assert!(matches!(
            find_crosshair(&grey(10, 10, 10, &buf), &bad),
            Err(E::BadOptions(_))
        ));
    }

    #[test]
    fn refuses_dark_white_and_noise() {
        let noise = render(
            &[],
            &Look {
                bg: 20.0,
                noise: 4.0,
                ..LOOK
            },
            7,
        );
        for (name, px) in [
            ("black", vec![10u8; W * H]),
            ("white", vec![255u8; W * H]),
            ("noise", noise),
        ] {
            let e = find(&px).err();
            eprintln!("{name}: {e:?}");
            assert!(
                matches!(e, Some(E::TooDark { .. } | E::NotTwoLines { .. })),
                "{name}"
            );
        }
    }

    #[test]
    fn refuses_one_line_and_parallel_lines() {
        let one = Cross {
            c: [700.0, 600.0],
            ang: [10.0, 100.0],
            len: [400.0, 400.0, 0.0, 0.0],
            peak: [200.0; 2],
        };
        let e = find(&render(
            &one.arms(),
            &Look {
                speckle: 50,
                ..LOOK
            },
            3,
        ))
        .err();
        eprintln!("one line: {e:?}");
        assert_eq!(e, Some(E::NotTwoLines { found: 1 }));

        let mut arms = Cross {
            c: [700.0, 400.0],
            ang: [3.0, 0.0],
            len: [400.0, 400.0, 0.0, 0.0],
            peak: [200.0; 2],
        }
        .arms();
        arms.extend(
            Cross {
                c: [760.0, 800.0],
                ang: [-8.0, 0.0],
                len: [500.0, 300.0, 0.0, 0.0],
                peak: [180.0; 2],
            }
            .arms(),
        );
        let e = find(&render(&arms, &LOOK, 4)).err();
        eprintln!("parallel lines (11° apart): {e:?}");
        assert!(matches!(e, Some(E::LinesTooParallel { angle_deg }) if angle_deg < 20.0));
    }

    #[test]
    fn refuses_missing_and_clipped_arm() {
        let three = Cross {
            c: [700.0, 600.0],
            ang: [2.0, 93.0],
            len: [400.0, 0.0, 300.0, 350.0],
            peak: [200.0; 2],
        };
        let e = find(&render(&three.arms(), &LOOK, 5)).err();
        eprintln!("three arms: {e:?}");
        assert_eq!(e, Some(E::ArmMissing { arm: "left" }));

        let clipped = Cross {
            len: [1000.0, 300.0, 300.0, 350.0],
            ..three
        };
        let e = find(&render(&clipped.arms(), &LOOK, 6)).err();
        eprintln!("clipped arm: {e:?}");
        assert_eq!(e, Some(E::ArmClipped { arm: "right" }));
    }

    #[test]
    fn fuzz_never_panics() {
        let mut r = Lcg(Rng::new(42));
        let mut oks = 0;
        for _ in 0..400 {
            let (w, h) = (r.below(100), r.below(100));
            let stride = if r.below(6) == 0 {
                w.saturating_sub(r.below(3))
            } else {
                w + r.below(4)
            };
            let len = if r.below(6) == 0 {
                r.below(stride * h + 2)
            } else {
                stride * h + r.below(3)
            };
            let mut px = vec![r.below(40) as u8; len];
            match r.below(4) {
                0 => px.iter_mut().for_each(|p| *p = r.below(256) as u8),
                1 => (0..r.below(len / 10 + 1)).for_each(|_| px[r.below(len)] = 255),
                2 => px.iter_mut().for_each(|p| *p = r.below(256).max(200) as u8),
                _ => {
                    // Random thick strokes.
                    for _ in 0..1 + r.below(4) {
                        let a = [r.unit() * w as f64, r.unit() * h as f64];
                        let (ab, half) = (
                            sub([r.unit() * w as f64, r.unit() * h as f64], a),
                            0.5 + 3.0 * r.unit(),
                        );
                        for (i, p) in px.iter_mut().enumerate().filter(|_| stride > 0) {
                            let q = [(i % stride) as f64, (i / stride) as f64];
                            let s = (dot(sub(q, a), ab) / dot(ab, ab).max(1e-9)).clamp(0.0, 1.0);
                            if dist(q, along(a, ab, s)) < half {
                                *p = 220;
                            }
                        }
                    }
                }
            }
            if let Ok(c) = find_crosshair(&grey(w, h, stride, &px), &FindOptions::default()) {
                oks += 1;
                assert!([c.centre, c.top, c.bottom, c.left, c.right, c.line_rms_px]
                    .iter()
                    .flatten()
                    .all(|x| x.is_finite()));
            }
        }
        eprintln!("fuzz: 400 random inputs, {oks} returned Ok, none panicked");
    }
}
