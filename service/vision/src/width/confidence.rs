//! How sure one frame's width is: its confidence (the edges, the run, what lies about and
//! beyond it), its score among the finder's candidates, the uncertainty its edges give, and
//! what a low-confidence warning adds. Owns the figures; the tracker decides with them.

use super::edge::EdgeCurve;
use super::lines::V2;
use super::{repeat, run, trace};
use crate::grey::{GreyView, Sample};

/// Bead widths of run past which a candidate's run counts no more (the finder's score): a bead
/// runs on for several of its widths, and past that a longer run is no more a bead. Capped at
/// 8, a tint stripe 34 px wide crossing the frame (19 of its widths, confidence 0.5) outscored
/// the 190 px bead it crossed (3.7, confidence 0.9) on look 302; at 3 a noisy look's narrow
/// bead (7 of its widths) lost to texture on some frames (look 112); at 5 both are found.
const RUN_WIDTHS: f64 = 5.0;

/// The most confidence a frame gets whose run, found without seeds, is lit to the sensor's top
/// inside: a bright bead near the pool is, but so is a white chessboard square, a lit column or
/// a glare between two edges, and one frame cannot tell them apart. The width is given, with
/// `low_confidence` and what to do (give seeds), never as a confident one.
pub(super) const LIT_CONFIDENCE: f64 = 0.4;

/// How a frame's (or a finder's candidate's) run stands: its confidence, its score among
/// candidates, and the figures they come from that a warning reports.
pub(super) struct Judged {
    /// See [`frame_confidence`], 0..1.
    pub confidence: f64,
    /// See [`score`].
    pub score: f64,
    /// The run's mean width, pixels ([`width_spread`]).
    pub width_px: f64,
    /// Its sections' standard deviation over that mean.
    pub spread: f64,
    /// The run's length along edge 1, pixels.
    pub run_px: f64,
    /// See [`InView::coverage`].
    pub coverage: f64,
    /// See [`beside`].
    pub beside: f64,
}

/// The run `r` between edges `a` and `b` judged in a `size` image (`seeded`: the user gave
/// the seeds).
pub(super) fn judge<P: Sample>(
    view: &GreyView<P>,
    (a, b): (&EdgeCurve, &EdgeCurve),
    r: &run::Run,
    size: (u32, u32),
    seeded: bool,
) -> Judged {
    let (width_px, spread) = width_spread(r);
    let run_px = polyline_length(&r.curves[0]);
    let in_view = run_in_view(r, size);
    let like = beside(view, r, a.polarity, seeded);
    let confidence = frame_confidence(a, b, r, in_view, (seeded, like)).clamp(0.0, 1.0);
    Judged {
        confidence,
        score: score(confidence, run_px, width_px),
        width_px,
        spread,
        run_px,
        coverage: in_view.coverage,
        beside: like,
    }
}

/// The confidence of a frame, 0..1: the product of
/// - the inlier share of the traced points (1 at ≥ 80 %, 0 at ≤ 40 %), the worse edge;
/// - how densely the edge was found along the run (1 when at least 85 % of the profiles there
///   have a point on the curve, 0 at ≤ 45 %), the worse edge: texture is found in patches;
/// - the scatter about the curves: 1 / (1 + (RMS / 1.5 px)²), the worse edge (a curve through
///   texture scatters; a real soft edge's points scatter by a few tenths);
/// - the edge contrast against the profiles' noise (1 at ≥ 4 grey levels per pixel of
///   gradient, 0 at ≤ 1), the worse edge;
/// - the band's contrast against both sides (1 at ≥ 10 grey levels, 0 at ≤ 3);
/// - the run's length in bead widths: a bead runs on for several of its widths, out of view,
///   into the pool or under glare; a chessboard square, a dot or a stripe ends where its sides
///   go on ([`run::End`]). 1 at ≥ 1.5 widths (0 at ≤ 0.5) with neither end closed, or when the
///   run covers ≥ 80 % of the bead's chord through the image (0 at ≤ 30 %); with one end
///   closed 1 at ≥ 3 (0 at ≤ 1); with both, 1 at ≥ 4 (0 at ≤ 2). Where the bead was found
///   automatically (no seeds to say it is one, as a tack weld seen whole) a closed end needs the
///   pool or glare at the other, else 0: a band lying in view (a board's printed bar, a pen, a
///   cabinet's shaded side running in from the border) stops inside the image, a weld bead
///   runs into the pool or under glare there. On the Xiris footage every confident frame has
///   the pool at one end; of the randomized looks' confident frames 3 of 2700 have a closed
///   end with the border at the other (look 112), none both closed. And at most what a quarter
///   of the chord gives (0 at ≤ 10 %): a weld bead crosses the view behind the pool (on the
///   Xiris footage the run covers 25–37 % of it), a pen or a cable end held in view does not.
///   Found automatically, also 0 with the pool or glare at both ends: a bead has one pool and
///   runs from it out of view; a band bright beyond both ends lies between two bright things (a
///   gap between a white board and a white cabinet, ending at a bright floor and a bright
///   desk); of the randomized looks' 2649 candidates 3 had both ends bright, all below 0.02.
///   And found automatically, at most what the chord's crossing of the view gives (0 at ≤ half
///   the image's smaller side, 1 at ≥ three quarters): a weld camera is aimed at the weld, so the
///   bead's line crosses its view (every confident candidate of the randomized looks crosses ≥ 1
///   smaller side, the Xiris bead 1.33), a bar cutting a corner of the view does not (0.40–0.42
///   on a robot cell's photo);
/// - the band's shape: 1 / (1 + (spread / 0.12)²) with spread the local widths' standard
///   deviation over their mean (a bead's ripple is a few per cent of its width; a pool's
///   outline or a column of arc light widens and narrows by tens of per cent);
/// - found without seeds, how unlike its neighbours the band is (`beside`, see
///   [`repeat::likeness_beside`]): 1 at ≤ 0.6, 0 at ≥ 0.85 ([`LIKE_NEIGHBOURS`]).
fn frame_confidence(
    a: &EdgeCurve,
    b: &EdgeCurve,
    r: &run::Run,
    InView { coverage, crossing }: InView,
    (seeded, beside): (bool, f64),
) -> f64 {
    let (width_px, spread) = width_spread(r);
    let run_px = polyline_length(&r.curves[0]);
    let band = r.band_contrast;
    let share = |c: &EdgeCurve| {
        let s = c.inliers as f64 / c.attempted.max(1) as f64;
        ((s - 0.4) / 0.4).clamp(0.0, 1.0)
    };
    let resid = |c: &EdgeCurve| 1.0 / (1.0 + (c.rms / 1.5).powi(2));
    let contrast = |c: &EdgeCurve| ((c.contrast - 1.0) / 3.0).clamp(0.0, 1.0);
    let band = ((band - 3.0) / 7.0).clamp(0.0, 1.0);
    let widths = run_px / width_px.max(1.0);
    let lying = !seeded && r.closed_ends() > 0 && !r.ends.contains(&run::End::Bright);
    let between_lights = !seeded && r.ends.iter().all(|e| *e == run::End::Bright);
    let length = match r.closed_ends() {
        _ if lying || between_lights => 0.0,
        0 => ((widths - 0.5) / 1.0).max((coverage - 0.3) / 0.5),
        1 => (widths - 1.0) / 2.0,
        _ => (widths - 2.0) / 2.0,
    }
    .min((coverage - 0.1) / 0.15)
    .min(if seeded { 1.0 } else { (crossing - 0.5) / 0.25 })
    .clamp(0.0, 1.0);
    let lit = if held_lit(r.lit_share, seeded) {
        LIT_CONFIDENCE
    } else {
        1.0
    };
    let shape = 1.0 / (1.0 + (spread / 0.12).powi(2));
    let density = |c: &EdgeCurve, (lo, hi): (f64, f64)| {
        let found = c.s_in.iter().filter(|&&s| s >= lo && s <= hi).count() as f64;
        let d = found * trace::STEP / (hi - lo + trace::STEP);
        ((d - 0.45) / 0.4).clamp(0.0, 1.0)
    };
    let (like, unlike) = LIKE_NEIGHBOURS;
    let alone = ((unlike - beside) / (unlike - like)).clamp(0.0, 1.0);
    let product = density(a, r.s_range[0]).min(density(b, r.s_range[1]))
        * share(a).min(share(b))
        * resid(a).min(resid(b))
        * contrast(a).min(contrast(b))
        * band
        * length
        * shape
        * alone;
    product.min(lit)
}

/// The band's likeness to its neighbours ([`repeat::likeness_beside`]) at which a band found
/// without seeds loses nothing of its confidence, and all of it. Found automatically on look
/// 702 (a bright bead under a large glare on a plate of diagonal stripes), one stripe 57 px
/// wide read 0.89-1.08 on the 41 frames it was taken at confidence ≥ 0.5, 12 mm off the bead;
/// of 5311 confident frames on the bead over 120 looks (the suite and five held-out sets),
/// 99.9 % read under 0.63, one 0.81, and the Xiris footage's under 0.36.
const LIKE_NEIGHBOURS: (f64, f64) = (0.6, 0.85);

/// The band's likeness to its neighbours ([`repeat::likeness_beside`]) where the bead was found
/// without seeds; 0 with seeds (they say which band is the bead) or where it cannot be read.
fn beside<P: Sample>(view: &GreyView<P>, r: &run::Run, polarity: f64, seeded: bool) -> f64 {
    if seeded {
        return 0.0;
    }
    repeat::likeness_beside(view, r, polarity).unwrap_or(0.0)
}

/// What a low-confidence frame adds when its band, found without seeds, is like its neighbours
/// (past the first of [`LIKE_NEIGHBOURS`]); empty otherwise.
pub(super) fn beside_note(beside: f64) -> String {
    if beside <= LIKE_NEIGHBOURS.0 {
        return String::new();
    }
    format!(
        "; steps {:.0} % as strong as the band's own edges lie on both sides of it: one stripe of a \
         texture of stripes or one of a row of passes looks the same, so found without seeds it is \
         not trusted; give two seeds, one on each bead edge",
        100.0 * beside
    )
}

/// Whether a frame's confidence is held at [`LIT_CONFIDENCE`]: found without seeds, its run is
/// lit to the sensor's top inside somewhere.
fn held_lit(lit_share: f64, seeded: bool) -> bool {
    !seeded && lit_share > 0.0
}

/// A frame's score among candidates: its confidence × its run in bead widths (up to
/// [`RUN_WIDTHS`]: a bead runs on for several of its widths, a pool or a light column does not).
fn score(confidence: f64, run_px: f64, width_px: f64) -> f64 {
    confidence * (run_px / width_px.max(1.0)).min(RUN_WIDTHS)
}

/// What a low-confidence frame adds when its run, found without seeds, is lit to the sensor's
/// top inside ([`LIT_CONFIDENCE`]); empty otherwise.
pub(super) fn lit_note(lit_share: f64, seeded: bool) -> String {
    if !held_lit(lit_share, seeded) {
        return String::new();
    }
    format!(
        "; the band is at the sensor's top inside over {:.0} % of the run: a bright bead near the pool \
         can be, but so can a white chessboard square or a lit surface, so found without seeds it is \
         not trusted; give two seeds, one on each bead edge",
        100.0 * lit_share
    )
}

/// The mean distance between the run's matched edge points (pixels), and their standard
/// deviation over the mean.
fn width_spread(r: &run::Run) -> (f64, f64) {
    let w: Vec<f64> = r.curves[0]
        .iter()
        .zip(&r.curves[1])
        .map(|(p, q)| ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt())
        .collect();
    let n = w.len().max(1) as f64;
    let mean = w.iter().sum::<f64>() / n;
    let var = w.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt() / mean.max(1e-9))
}

/// Each edge's systematic localisation error, pixels: what the sub-pixel gradient peak misses
/// beyond what the fit's scatter says (JPEG blocks, blur, the edge's own profile). Measured on
/// the randomized looks (`benches/random_looks.sh`), the fits' scatter already accounts for the
/// errors (RMS z 0.8–1.1 with no floor; 1.3–1.9 on the dark-plain family, since the clipping
/// at black beside a dark bead is undone, [`super::clip`]); on
/// clean easy frames (errors ≈ 0.015 px) a floor of 0.05 px made u 4× the error, so it is small.
const EDGE_FLOOR_PX: f64 = 0.01;

/// The standard uncertainty of the mean width from the edges, pixels, of three parts: the
/// edge fits' statistical part (each curve's residual over the square root of its points,
/// neighbouring profiles counted as one: they share blur and the 1-2-1 mean), each edge's
/// systematic floor, [`EDGE_FLOOR_PX`], and where an edge's bright side is clipped at the
/// sensor's top, the part of its ramp the peak may have moved by ([`super::clip::clipped_ramp_u_px`]).
/// What the run leaves unseen is the caller's ([`super::WidthFrame::coverage`]): only on the work
/// surface is a trend along the bead a width's.
pub(super) fn width_u_px(a: &EdgeCurve, b: &EdgeCurve) -> f64 {
    let se2 = |c: &EdgeCurve| 2.0 * c.rms * c.rms / c.inliers.max(1) as f64;
    (se2(a) + se2(b) + 2.0 * EDGE_FLOOR_PX.powi(2) + a.clipped_px.powi(2) + b.clipped_px.powi(2))
        .sqrt()
}

/// Where a run lies in the image: the share of the bead's chord through the image (the line
/// through the run's ends) that the run covers, 0..1, and that chord's length over the image's
/// smaller side (a line through the middle crosses ≥ 1, one cutting a corner less).
fn run_in_view(r: &run::Run, size: (u32, u32)) -> InView {
    let run_px = polyline_length(&r.curves[0]);
    let n = r.curves[0].len();
    let none = InView {
        coverage: 0.0,
        crossing: 0.0,
    };
    if n < 2 {
        return none;
    }
    match (r.mid(n - 1) - r.mid(0)).try_normalize(1e-9) {
        Some(d) => {
            let chord = chord_px(r.mid(0), d, size).max(1.0);
            InView {
                coverage: (run_px / chord).min(1.0),
                crossing: chord / size.0.min(size.1).max(1) as f64,
            }
        }
        None => none,
    }
}

/// See [`run_in_view`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct InView {
    /// The share of the bead's chord through the image the run covers, 0..1.
    pub coverage: f64,
    /// The chord's length over the image's smaller side.
    pub crossing: f64,
}

/// The length of the line through `p` along unit `d` inside a `size` image, pixels.
fn chord_px(p: V2, d: V2, (w, h): (u32, u32)) -> f64 {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (o, v, max) in [(p.x, d.x, w as f64), (p.y, d.y, h as f64)] {
        if v.abs() < 1e-12 {
            if o < 0.0 || o > max {
                return 0.0;
            }
            continue;
        }
        let (t0, t1) = ((0.0 - o) / v, (max - o) / v);
        lo = lo.max(t0.min(t1));
        hi = hi.min(t0.max(t1));
    }
    (hi - lo).max(0.0)
}

/// The length of a polyline, pixels.
pub(super) fn polyline_length(p: &[[f64; 2]]) -> f64 {
    p.windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum()
}
