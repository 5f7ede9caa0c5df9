//! One edge in one frame: from the coarse line (or the last frame's curve) to sub-pixel points traced along the whole
//! visible edge and the robust curve through them ([`curve`]); the plausibility gates. Owns no state between frames.

use super::clip;
use super::coarse::Segment;
use super::curve::{self, Curve};
use super::lines::{median, V2};
use super::trace::{self, Frame, Reach};
use crate::grey::{GreyView, Sample};

/// One tracked edge: its landmark, direction, the normal into the bead, what is known of it and
/// the last curve found (which guides the next frame's profiles).
#[derive(Debug, Clone)]
pub(super) struct Edge {
    /// The landmark on the edge, raw px (the seed or the finder's point at first).
    pub p: V2,
    /// Unit direction along the edge.
    pub d: V2,
    /// Unit normal pointing into the bead.
    pub inward: V2,
    /// +1 when the grey rises into the bead, −1 when it falls; `None` until known.
    pub polarity: Option<f64>,
    /// Running mean of the edge's gradient peak, grey levels per pixel.
    pub contrast: Option<f64>,
    /// Frames in a row in which the edge was not found.
    pub lost: u32,
    /// The curve found in the last frame; `None` when the edge was lost there or not yet traced.
    pub curve: Option<EdgeCurve>,
}

impl Edge {
    /// A new edge at `p` running along `d`, with `inward` pointing into the bead.
    pub fn at(p: V2, d: V2, inward: V2, polarity: Option<f64>) -> Self {
        Self {
            p,
            d,
            inward,
            polarity,
            contrast: None,
            lost: 0,
            curve: None,
        }
    }
}

/// The curve of one edge in one frame, in the edge's own frame, and the points behind it.
#[derive(Debug, Clone)]
pub(crate) struct EdgeCurve {
    /// The edge's own (s along, t across) frame the curve is in, raw px.
    pub frame: Frame,
    /// The fitted curve t(s), px.
    pub curve: Curve,
    /// The inliers' s, sorted.
    pub s_in: Vec<f64>,
    /// The inlier points, raw pixels.
    pub points: Vec<[f64; 2]>,
    /// Profiles traced with an edge found, and how many the curve kept.
    pub attempted: usize,
    /// Traced points the curve kept as inliers.
    pub inliers: usize,
    /// RMS of the inliers about the curve, pixels.
    pub rms: f64,
    /// Median gradient peak of the inliers, grey levels per pixel.
    pub contrast: f64,
    /// +1 when the grey rises into the bead, −1 when it falls.
    pub polarity: f64,
    /// The knot spacing of the curve, pixels.
    pub knot: f64,
    /// The standard uncertainty of the edge's place from its bright side being clipped at the
    /// sensor's top, pixels ([`clip::clipped_ramp_u_px`]; 0 where it is not).
    pub clipped_px: f64,
}

/// Noise against contrast past which an edge traced with the 1-2-1 mean is traced again with
/// the wider along-edge mean ([`trace::ALONG_NOISY`]), and taken so where that fits tighter
/// and keeps no fewer points: the median RMS of the profiles' derivative away from the peak
/// over the median peak. A sensor's noise σ through the 1-2-1 mean and the central difference
/// is a derivative noise of about 0.43 σ. Seeded edges of the randomized looks read 0.02-0.32
/// where they are measured well (looks 201-220 and 301-320), and 0.35-0.39 on looks 404, 505,
/// 513, 604 and 619 (σ 12-20 grey against a contrast of 8-16 %), whose 1-2-1 traces strayed
/// or stopped; look 218's glare reads 0.47, and its wider traces keep fewer points.
pub(crate) const NOISY_RATIO: f64 = 0.35;

/// [`NOISY_RATIO`]'s measure of traced points: median off-peak noise over median peak.
fn noise_ratio(pts: &[trace::Point]) -> f64 {
    let median_of = |mut v: Vec<f64>| median(&mut v).unwrap_or(0.0);
    let noise = median_of(pts.iter().map(|p| p.noise).collect());
    let peak = median_of(pts.iter().map(|p| p.peak).collect());
    noise / peak.max(1e-9)
}

impl EdgeCurve {
    /// The curve's offset across the edge at s (t along the frame's normal), px.
    pub fn t(&self, s: f64) -> f64 {
        self.curve.eval(s)
    }

    /// The curve's point at s, raw px.
    pub fn point(&self, s: f64) -> V2 {
        self.frame.at(s, self.t(s))
    }

    /// The unit tangent at s.
    pub fn tangent(&self, s: f64) -> V2 {
        let v = self.frame.d + self.frame.n * self.curve.slope(s);
        v / v.norm().max(1e-12)
    }

    /// Whether an inlier lies within `reach` of s (the curve is data there, not a bridge).
    pub fn covered(&self, s: f64, reach: f64) -> bool {
        let i = self.s_in.partition_point(|&v| v < s);
        let near = |j: usize| self.s_in.get(j).is_some_and(|&v| (v - s).abs() <= reach);
        near(i) || (i > 0 && near(i - 1))
    }

    /// The range of s the inliers span.
    pub fn span(&self) -> (f64, f64) {
        (
            self.s_in.first().copied().unwrap_or(0.0),
            self.s_in.last().copied().unwrap_or(0.0),
        )
    }
}

/// How far an edge may move across itself between two frames, pixels (times 1 + frames lost).
const JUMP_PX: f64 = 12.0;
/// The least inlier share of the traced points, and the least inliers, that make an edge.
const MIN_SHARE: f64 = 0.5;
const MIN_INLIERS: usize = 12;

pub(super) fn perp(v: V2) -> V2 {
    V2::new(-v.y, v.x)
}

/// Why a fitted edge cannot be the tracked one, if it cannot: too few of the traced points on
/// one smooth curve, much weaker than the edge has been, or moved across itself more than a
/// bead edge does between frames (the paper's second assumption), measured between the curves.
pub(super) fn implausible(prev: &Edge, new: &EdgeCurve, fresh: bool) -> Option<String> {
    let share = new.inliers as f64 / new.attempted.max(1) as f64;
    if share < MIN_SHARE || new.inliers < MIN_INLIERS {
        return Some(format!(
            "the sub-pixel points do not follow one smooth edge ({}/{} on the curve, {:.1} px RMS)",
            new.inliers, new.attempted, new.rms
        ));
    }
    if let Some(c) = prev.contrast {
        if new.contrast < 0.4 * c {
            return Some(format!(
                "the edge found is much weaker than the edge has been ({:.0} against {:.0} grey levels per pixel)",
                new.contrast, c
            ));
        }
    }
    if fresh {
        return None;
    }
    let old = prev.curve.as_ref()?;
    // The median shift across the edge over the stretch both curves cover.
    let (lo, hi) = old.span();
    let (nlo, nhi) = new.span();
    let (a, b) = (lo.max(nlo), hi.min(nhi));
    if b <= a {
        return None;
    }
    let mut shifts: Vec<f64> = (0..=16)
        .map(|k| {
            let s = a + (b - a) * k as f64 / 16.0;
            (new.point(s) - old.point(s)).dot(&old.frame.n)
        })
        .collect();
    shifts.sort_by(|x, y| x.total_cmp(y));
    let jump = shifts[shifts.len() / 2];
    let grace = 1.0 + prev.lost as f64;
    if jump.abs() > JUMP_PX * grace {
        return Some(format!(
            "the edge found is {jump:.0} px from the edge's last position, more than the {:.0} px it may move",
            JUMP_PX * grace
        ));
    }
    None
}

/// Sub-pixel points along the whole visible edge and the robust curve through them. The trace
/// starts at the coarse segment's point next to the last landmark (or, tracking, at the last
/// curve, which then guides every profile); `knot` is the curve's knot spacing, pixels. `lit`:
/// the band is known to be at the sensor's top inside, so a saturated bright side is the band's
/// (not a glare's outline, see [`trace::Reach::lit`]). A noisy edge is traced again with the
/// wider along-edge mean ([`NOISY_RATIO`]), in the finder's probes too: there its smoothing let
/// texture stripes outscore the bead on the held-out looks 310 and 401 until a stripe with like
/// stripes beside it lost its confidence (`confidence::LIKE_NEIGHBOURS`); since, it finds look
/// 604's faint bead (0 → 54 of 60 frames).
pub(super) fn refine_edge<P: Sample>(
    img: &GreyView<P>,
    e: &Edge,
    seg: Option<&Segment>,
    knot: f64,
    guided: bool,
    lit: bool,
) -> Option<EdgeCurve> {
    let diagonal = ((img.width * img.width + img.height * img.height) as f64).sqrt();
    let (frame, start, slope0, guide_curve) = match (&e.curve, seg) {
        (Some(c), _) if guided => {
            let (s0, _) = c.frame.coords(e.p);
            (c.frame, (s0, c.t(s0)), c.curve.slope(s0), Some(c))
        }
        (_, Some(seg)) => {
            let (a, b) = (V2::new(seg[0][0], seg[0][1]), V2::new(seg[1][0], seg[1][1]));
            let mut d = (b - a).try_normalize(1e-9)?;
            if d.dot(&e.d) < 0.0 {
                d = -d;
            }
            let mut n = perp(d);
            if n.dot(&e.inward) < 0.0 {
                n = -n;
            }
            let centre = (a + b) / 2.0;
            let origin = centre + d * (e.p - centre).dot(&d);
            (Frame { origin, d, n }, (0.0, 0.0), 0.0, None)
        }
        _ => {
            let mut n = perp(e.d);
            if n.dot(&e.inward) < 0.0 {
                n = -n;
            }
            let frame = Frame {
                origin: e.p,
                d: e.d,
                n,
            };
            (frame, (0.0, 0.0), 0.0, None)
        }
    };
    let lost = e.lost.min(3) as i32;
    let reach = Reach {
        step: trace::STEP,
        radius: if guide_curve.is_some() { 5 } else { 7 } + 2 * lost,
        max_miss: if guide_curve.is_some() { 12 } else { 8 },
        max_s: diagonal,
        declip: None,
        lit,
        along: trace::ALONG_QUIET,
    };
    let polarity = match e.polarity {
        Some(p) => p,
        None => trace::polarity_at(img, &frame, start.0, start.1, reach.radius)?,
    };
    let guide = guide_curve.map(|c| {
        let (lo, hi) = c.span();
        move |s: f64| (s >= lo - 2.0 * c.knot && s <= hi + 2.0 * c.knot).then(|| c.t(s))
    });
    let guide_ref: Option<&dyn Fn(f64) -> Option<f64>> =
        guide.as_ref().map(|g| g as &dyn Fn(f64) -> Option<f64>);
    let traced = |reach: Reach| {
        let mut pts = trace::trace(img, &frame, start, slope0, polarity, guide_ref, &reach);
        // Where the dark side's noise is clipped at black, trace again with the clipping undone.
        let declip = clip::at_edge(img, &frame, &pts, polarity);
        if declip.is_some() {
            let reach = Reach { declip, ..reach };
            pts = trace::trace(img, &frame, start, slope0, polarity, guide_ref, &reach);
        }
        if pts.len() < MIN_INLIERS {
            return None;
        }
        let s: Vec<f64> = pts.iter().map(|p| p.s).collect();
        let t: Vec<f64> = pts.iter().map(|p| p.t).collect();
        let c = curve::fit(&s, &t, knot)?;
        Some((pts, c))
    };
    // An edge whose profiles' noise stands near its peaks with the 1-2-1 mean (a faint edge on
    // a noisy sensor, whose trace strays where noise hides it) is traced again with the wider
    // mean along it, in this frame only.
    let quiet = traced(reach)?;
    let kept = |c: &Curve| c.inliers.iter().filter(|&&k| k).count();
    let (pts, c) = if noise_ratio(&quiet.0) > NOISY_RATIO {
        match traced(Reach {
            along: trace::ALONG_NOISY,
            ..reach
        }) {
            Some(n) if n.1.rms < quiet.1.rms && kept(&n.1) >= kept(&quiet.1) => n,
            _ => quiet,
        }
    } else {
        quiet
    };
    let mut peaks = Vec::with_capacity(pts.len());
    let mut s_in = Vec::with_capacity(pts.len());
    let mut points = Vec::with_capacity(pts.len());
    for (p, &keep) in pts.iter().zip(&c.inliers) {
        if keep {
            peaks.push(p.peak);
            s_in.push(p.s);
            let q = frame.at(p.s, p.t);
            points.push([q.x, q.y]);
        }
    }
    peaks.sort_by(|a, b| a.total_cmp(b));
    let contrast = *peaks.get(peaks.len() / 2)?;
    let clipped_px = clip::bright_side(img, &frame, &pts, polarity).map_or(0.0, |(share, step)| {
        clip::clipped_ramp_u_px(share, step, contrast)
    });
    Some(EdgeCurve {
        frame,
        attempted: pts.len(),
        inliers: points.len(),
        rms: c.rms,
        curve: c,
        s_in,
        points,
        contrast,
        polarity,
        knot,
        clipped_px,
    })
}
