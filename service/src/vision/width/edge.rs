//! One edge in one frame: the coarse line refined to sub-pixel points along the whole edge, the new landmark,
//! the plausibility gates and the frame's confidence. Owns no state between frames and never converts to mm.

use super::coarse::Segment;
use super::subpix::{self, clip_line, eval, Band, EdgeFit, GrayView, V2};

/// One tracked edge: its landmark, direction, the normal into the bead and what is known of it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Edge {
    pub p: V2,
    pub d: V2,
    pub inward: V2,
    pub polarity: Option<f64>,
    /// Running mean of the edge's gradient peak, grey levels per pixel.
    pub contrast: Option<f64>,
    pub lost: u32,
}

/// Half-length of the sub-pixel band along the edge, pixels.
const BAND_HALF: f64 = 360.0;
/// How far an edge may move across itself between two frames, pixels (times 1 + frames lost).
const JUMP_PX: f64 = 12.0;
/// How far an edge may turn between two frames, degrees (times 1 + frames lost).
const TURN_DEG: f64 = 3.0;
/// The least inlier share and the widest scatter of an edge fit that is taken.
const MIN_SHARE: f64 = 0.5;
const MAX_RMS_PX: f64 = 2.0;

pub(super) fn perp(v: V2) -> V2 {
    V2::new(-v.y, v.x)
}

/// Why a fitted edge cannot be the tracked one, if it cannot: it jumped or turned more than a
/// bead edge does between frames (the paper's second assumption), or the fit is poor (few
/// inliers, wide scatter, or much weaker than the edge has been).
pub(super) fn implausible(prev: &Edge, new: &Edge, fit: &EdgeFit, fresh: bool) -> Option<String> {
    let share = fit.inliers as f64 / fit.attempted.max(1) as f64;
    if share < MIN_SHARE || fit.rms > MAX_RMS_PX {
        return Some(format!(
            "the sub-pixel points do not agree on a line ({}/{} inliers, {:.1} px RMS)",
            fit.inliers, fit.attempted, fit.rms
        ));
    }
    if let Some(c) = prev.contrast {
        if fit.contrast < 0.5 * c {
            return Some(format!(
                "the line found is much weaker than the edge ({:.0} against {:.0} grey levels per pixel)",
                fit.contrast, c
            ));
        }
    }
    if fresh {
        return None;
    }
    let grace = 1.0 + prev.lost as f64;
    let jump = (new.p - prev.p).dot(&prev.inward);
    if jump.abs() > JUMP_PX * grace {
        return Some(format!(
            "the best line is {jump:.0} px from the edge's last position, more than the {:.0} px it may move",
            JUMP_PX * grace
        ));
    }
    let turn = prev.d.perp(&new.d).abs().min(1.0).asin().to_degrees();
    if turn > TURN_DEG * grace {
        return Some(format!(
            "the best line is turned {turn:.1}° from the edge's last direction, more than the {:.0}° it may turn",
            TURN_DEG * grace
        ));
    }
    None
}

/// The confidence of a frame from its two edge fits, 0..1: the product of
/// - the inlier share (1 at ≥ 80 % of the profiles, 0 at ≤ 20 %), the worse edge;
/// - the width's expected error in pixels from the fits' standard errors (RMS / √inliers of each
///   edge, in quadrature): 1 / (1 + (σ / 0.15 px)²), so a rough but long edge still scores well;
/// - the scatter itself (1 / (1 + (RMS / 2.5 px)²), the worse edge), against lines fitted
///   through texture;
/// - the edge contrast (1 at ≥ 12 grey levels per pixel of gradient, 0 at ≤ 2), the worse edge.
pub(super) fn fit_confidence(a: &EdgeFit, b: &EdgeFit) -> f64 {
    let share = |f: &EdgeFit| {
        let s = f.inliers as f64 / f.attempted.max(1) as f64;
        ((s - 0.2) / 0.6).clamp(0.0, 1.0)
    };
    let se2 = |f: &EdgeFit| f.rms * f.rms / f.inliers.max(1) as f64;
    let sigma = (se2(a) + se2(b)).sqrt();
    let scatter = |f: &EdgeFit| 1.0 / (1.0 + (f.rms / 2.5).powi(2));
    let contrast = |f: &EdgeFit| ((f.contrast - 2.0) / 10.0).clamp(0.0, 1.0);
    share(a).min(share(b))
        * (1.0 / (1.0 + (sigma / 0.15).powi(2)))
        * scatter(a).min(scatter(b))
        * contrast(a).min(contrast(b))
}

/// Steps 8 and beyond for one edge: profiles across the chosen segment near the window (a
/// straight fit), then along the whole visible edge around that line (a curve fit, which
/// absorbs the lens's bow in raw pixels). The new landmark is where the curve crosses the
/// measuring section through `mid` along `across`.
pub(super) fn refine_edge(
    img: &GrayView,
    e: &Edge,
    seg: &Segment,
    window: f64,
    mid: V2,
    across: V2,
    trust_direction: bool,
) -> Option<(Edge, EdgeFit)> {
    let (a, b) = (V2::new(seg[0][0], seg[0][1]), V2::new(seg[1][0], seg[1][1]));
    let mut d = (b - a).try_normalize(1e-9)?;
    if d.dot(&e.d) < 0.0 {
        d = -d;
    }
    // The Hough line gives the position; once tracking, the last long fit gives a better
    // direction than a line from one small window.
    if trust_direction {
        d = e.d;
    }
    let mut n = perp(d);
    if n.dot(&e.inward) < 0.0 {
        n = -n;
    }
    // The paper's landmark is the segment's midpoint; the band starts at the point of its line
    // next to the previous landmark so the section does not wander along the edge.
    let centre = (a + b) / 2.0;
    let origin = centre + d * (e.p - centre).dot(&d);
    let near = Band {
        origin,
        d,
        n,
        s_from: -window / 2.0,
        s_to: window / 2.0,
        step: 3.0,
        radius: 7,
        pred: [0.0; 3],
    };
    let f0 = subpix::refine(img, &near, e.polarity, false)?;
    // Once more around that line with a shorter reach, in case the Hough line was tilted.
    let again = Band {
        radius: 5,
        pred: f0.coef,
        ..near
    };
    let mut f2 = subpix::refine(img, &again, Some(f0.polarity), false).unwrap_or(f0);
    // Then outwards in two stages, each around the last fit, so a local tilt (a wavy edge)
    // cannot carry the far profiles off the edge; the long stage fits a curve.
    let (lo, hi) = clip_line(origin, d, img.w, img.h, 0.0)?;
    for (half, curve) in [(window, false), (BAND_HALF, true)] {
        let band = Band {
            s_from: (-half).max(lo),
            s_to: half.min(hi),
            step: 4.0,
            radius: 5,
            pred: f2.coef,
            ..near
        };
        match subpix::refine(img, &band, Some(f2.polarity), curve) {
            Some(f) => f2 = f,
            None => break,
        }
    }
    if f2.inliers < 12 || (f2.inliers as f64) < 0.25 * f2.attempted as f64 {
        return None;
    }
    // Where the curve meets the section: a few Newton steps on (point(s) − mid) · ⊥across = 0.
    let q = perp(across);
    let point = |s: f64| origin + d * s + n * eval(&f2.coef, s);
    let tangent = |s: f64| d + n * (f2.coef[1] + 2.0 * f2.coef[2] * s);
    let mut s = (mid - origin).dot(&d);
    for _ in 0..4 {
        let g = (point(s) - mid).dot(&q);
        let dg = tangent(s).dot(&q);
        if dg.abs() < 1e-9 {
            break;
        }
        s -= g / dg;
    }
    let p = point(s);
    if !(p.x.is_finite() && p.y.is_finite()) || (p - e.p).norm() > 2.0 * window {
        return None;
    }
    let nd = tangent(s).try_normalize(1e-9)?;
    let mut inward = perp(nd);
    if inward.dot(&n) < 0.0 {
        inward = -inward;
    }
    let edge = Edge {
        p,
        d: nd,
        inward,
        polarity: Some(f2.polarity),
        contrast: Some(
            e.contrast
                .map_or(f2.contrast, |c| 0.8 * c + 0.2 * f2.contrast),
        ),
        lost: 0,
    };
    Some((edge, f2))
}
