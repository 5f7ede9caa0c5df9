//! Whether a measuring run's band repeats beside itself: the grey profile across the band,
//! averaged along the run, and how strong its steepest step outside the band is against the
//! band's own edges. Owns that one figure; what confidence makes of it is `frame_confidence`'s.

use super::lines::V2;
use super::run::Run;
use crate::grey::{GreyView, Sample};

/// Sections of the run the profile is averaged over (evenly spaced; all when fewer).
const SECTIONS: usize = 24;
/// Profile samples per band width.
const PER_WIDTH: f64 = 24.0;
/// How far the profile reaches beyond each edge, band widths.
const REACH: f64 = 1.5;
/// Where the band's own edges are looked for, ± band widths about each.
const NEAR_EDGE: f64 = 0.15;
/// Where the outside begins, band widths beyond each edge (the edge's own blur ends before).
const OUTSIDE: f64 = 0.3;

/// How like its neighbours the run's band is: on each side, the steepest step of the run's
/// mean cross profile (from [`OUTSIDE`] to [`REACH`] widths beyond that edge, either sign) over
/// the weaker of the band's own two edges (its steepest rise and fall within [`NEAR_EDGE`] of
/// each, the band's polarity `pol` +1 for a bright band), and of the two sides the lesser.
/// About 1 for one stripe of a texture of parallel stripes (or one of a row of like passes),
/// well under for a bead, whatever lies on one side of it (a glow below the Xiris bead reads
/// 0.54 on that side, 0.36 at most for the lesser). `None` where the profile cannot be read
/// (too little of it in the image, or a band with no edges in it).
pub(crate) fn likeness_beside<P: Sample>(img: &GreyView<P>, r: &Run, pol: f64) -> Option<f64> {
    let n = r.curves[0].len().min(r.curves[1].len());
    if n == 0 {
        return None;
    }
    let lo = -(REACH * PER_WIDTH).round() as i64;
    let hi = ((1.0 + REACH) * PER_WIDTH).round() as i64;
    let bins = (hi - lo + 1) as usize;
    let (mut sum, mut count) = (vec![0.0f64; bins], vec![0usize; bins]);
    let step = (n as f64 / SECTIONS as f64).max(1.0);
    let mut k = 0.5 * step;
    while (k as usize) < n {
        let i = k as usize;
        k += step;
        let (a, b) = (r.curves[0][i], r.curves[1][i]);
        let (pa, v) = (V2::new(a[0], a[1]), V2::new(b[0] - a[0], b[1] - a[1]));
        for (j, t) in (lo..=hi).enumerate() {
            let p = pa + v * (t as f64 / PER_WIDTH);
            if let Some(g) = img.bilinear(p.x, p.y) {
                sum[j] += g;
                count[j] += 1;
            }
        }
    }
    let most = count.iter().copied().max()?;
    let prof: Vec<Option<f64>> = sum
        .iter()
        .zip(&count)
        .map(|(&s, &c)| (c * 2 >= most && c > 0).then(|| s / c as f64))
        .collect();
    // Central differences of the profile, at t = (j + lo) / PER_WIDTH band widths from edge 1.
    let d = |j: usize| -> Option<f64> {
        Some(pol * (prof.get(j + 1).copied()?? - prof.get(j.checked_sub(1)?).copied()??))
    };
    let at = |t: f64| ((t * PER_WIDTH).round() as i64 - lo) as usize;
    // The greatest of `step(derivative)` over t = from … to band widths.
    let steepest = |from: f64, to: f64, step: fn(f64) -> f64| -> Option<f64> {
        (at(from)..=at(to))
            .filter_map(|j| d(j).map(step))
            .reduce(f64::max)
    };
    // Into the band at edge 1 (rising for a bright band), out of it at edge 2.
    let rise = steepest(-NEAR_EDGE, NEAR_EDGE, |v| v)?;
    let fall = steepest(1.0 - NEAR_EDGE, 1.0 + NEAR_EDGE, |v| -v)?;
    let own = rise.min(fall);
    if own <= 0.0 {
        return None;
    }
    let left = steepest(-REACH + 1.0 / PER_WIDTH, -OUTSIDE, f64::abs)?;
    let right = steepest(1.0 + OUTSIDE, 1.0 + REACH - 1.0 / PER_WIDTH, f64::abs)?;
    Some(left.min(right) / own)
}

#[cfg(test)]
mod tests {
    use super::super::run::End;
    use super::*;

    /// A 400×300 frame whose grey depends on x only, and a run of horizontal sections across
    /// x = 150..200 (edge 1 at 150, edge 2 at 200), rows 50..250.
    fn likeness(grey: impl Fn(f64) -> f64) -> Option<f64> {
        let (w, h) = (400usize, 300usize);
        let px: Vec<u8> = (0..w * h)
            .map(|i| grey((i % w) as f64).round().clamp(0.0, 255.0) as u8)
            .collect();
        let view = GreyView::new(w, h, w, &px).unwrap();
        let ys: Vec<f64> = (50..250).step_by(4).map(f64::from).collect();
        let run = Run {
            curves: [
                ys.iter().map(|&y| [150.0, y]).collect(),
                ys.iter().map(|&y| [200.0, y]).collect(),
            ],
            mid_s: [0.0; 2],
            s_range: [(0.0, 200.0); 2],
            band_contrast: 60.0,
            pool_seen: false,
            ends: [End::Border; 2],
            lit_share: 0.0,
        };
        likeness_beside(&view, &run, 1.0)
    }

    /// A step of 60 grey levels blurred over about 3 px, rising at `x0`.
    fn step(x: f64, x0: f64) -> f64 {
        60.0 / (1.0 + (-(x - x0) / 1.2).exp())
    }

    #[test]
    fn a_stripe_among_like_stripes_reads_about_one_and_a_bead_far_under() {
        // A bright band on plain ground, and with ripples of a tenth of its contrast about it.
        let plain = likeness(|x| 90.0 + step(x, 150.0) - step(x, 200.0)).unwrap();
        assert!(plain < 0.05, "{plain}");
        let rippled =
            likeness(|x| 90.0 + step(x, 150.0) - step(x, 200.0) + 6.0 * (x / 9.0).sin()).unwrap();
        assert!(rippled < 0.3, "{rippled}");
        // A glow's step on one side only (as below the Xiris bead): the other side is plain.
        let one_side =
            likeness(|x| 90.0 + step(x, 150.0) - step(x, 200.0) + step(x, 230.0) * 0.9).unwrap();
        assert!(one_side < 0.05, "{one_side}");
        // One stripe of a texture of stripes 50 px wide, 50 px apart.
        let stripes = likeness(|x| {
            90.0 + (0..8)
                .map(|k| step(x, 50.0 + 100.0 * k as f64) - step(x, 100.0 + 100.0 * k as f64))
                .sum::<f64>()
        })
        .unwrap();
        assert!((stripes - 1.0).abs() < 0.1, "{stripes}");
        // A uniform frame has no band edges to hold the steps against.
        assert_eq!(likeness(|_| 90.0), None);
    }
}
