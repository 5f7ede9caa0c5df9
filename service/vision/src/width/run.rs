//! The measuring run of one frame: the stretch along the bead where both edge curves are data (not bridges) and bound
//! a band unlike both sides, the end nearest the pool, and the two edges sampled at matched sections (raw pixels).
//! Owns where a width may be measured; the sections on the work surface are `width_profile`'s.

use super::edge::EdgeCurve;
use super::lines::{clip_line, median, V2};
use crate::grey::{GreyView, Sample};

/// Both edges sampled at the same places along the bead, from the pool end.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Run {
    /// Points on edge 1 and edge 2 at matched sections, raw pixels, pool end first.
    pub curves: [Vec<[f64; 2]>; 2],
    /// Each edge's s (in its own frame) at the middle section: the landmarks.
    pub mid_s: [f64; 2],
    /// Each edge's s at the run's two ends (in its own frame, ascending).
    pub s_range: [(f64, f64); 2],
    /// The median of the band's weaker side contrast over the run, grey levels.
    pub band_contrast: f64,
    /// Whether the pool (a bright end) was seen at the run's first end.
    pub pool_seen: bool,
    /// What lies beyond each of the run's two ends (its first, its last).
    pub ends: [End; 2],
    /// The share of the run's sections whose inside is at the sensor's top (0 unless bright
    /// bands lit to the top were admitted, see [`Admit`]).
    pub lit_share: f64,
}

/// Which bands a run may be measured on, beyond those unlike both sides and not saturated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Admit {
    /// A run over a quarter of the width is a measurement (not half): the user gave the edges,
    /// or a tracker follows the bead it found in earlier frames (see [`measuring_run`]).
    pub short: bool,
    /// A bright band may be saturated inside: a bright bead near the pool is often lit to the
    /// sensor's top. Always with seeds; found without them only as the finder's last resort,
    /// whose frames then say they are not to be trusted (a white chessboard square or a lit
    /// column looks the same).
    pub lit: bool,
}

/// What lies beyond an end of the run (up to one and a half bead widths).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum End {
    /// The band stops inside the image: beyond it lies what lies at its sides (a chessboard
    /// square, a dot, a board's margin between a row of squares and its edge, a pen's tip).
    Closed,
    /// The image's border: the band runs out of view.
    Border,
    /// Brighter than both the band and its sides, or saturated: the pool or glare.
    Bright,
    /// More band whose edges faded (or too little image to tell).
    Open,
}

impl Run {
    /// The middle of the run's `k`-th section (between its two edge points), raw pixels.
    pub fn mid(&self, k: usize) -> V2 {
        let (p, q) = (self.curves[0][k], self.curves[1][k]);
        V2::new(0.5 * (p[0] + q[0]), 0.5 * (p[1] + q[1]))
    }

    /// How many of the run's ends are [`End::Closed`].
    pub fn closed_ends(&self) -> usize {
        self.ends.iter().filter(|e| **e == End::Closed).count()
    }
}

/// Spacing of the sections along the bead axis, pixels.
pub(crate) const STEP: f64 = 3.0;
/// Sections in a row that may fail inside a run (a spatter dot, a tint stripe).
const MAX_GAP: usize = 4;
/// The least grey difference between the band and each side at a section.
const MIN_SIDE_CONTRAST: f64 = 3.0;
/// Grey at or above which the band's inside is glare or pool, not bead (of an 8-bit view; times
/// a full-depth view's headroom).
const SATURATED: f64 = 245.0;

/// Most an edge's tangent may turn from the run's axis at a section, degrees: a section is
/// across the axis, and where an edge runs off it the two points no longer face each other
/// (the section is slanted, its length no width). A curving bead turns a few degrees over the
/// view; on a board photo the finder's oblique guess traced onto a bar's edge 45° off it.
const MAX_SLANT_DEG: f64 = 25.0;

/// Whether `c` runs along `axis` at `s` (within [`MAX_SLANT_DEG`]).
fn along_axis(c: &EdgeCurve, s: f64, axis: V2) -> bool {
    c.tangent(s).dot(&axis).abs() >= MAX_SLANT_DEG.to_radians().cos()
}

/// The point of `c` whose projection on the axis (through `o` along `a`) is `x`: Newton on s.
fn at_axis(c: &EdgeCurve, o: V2, a: V2, x: f64) -> Option<(f64, V2)> {
    let mut s = x - (c.frame.origin - o).dot(&a);
    s /= c.frame.d.dot(&a).max(0.2);
    for _ in 0..4 {
        let p = c.point(s);
        let g = (p - o).dot(&a) - x;
        let dg = c.tangent(s).dot(&a);
        if dg.abs() < 0.2 {
            return None;
        }
        s -= g / dg;
        if g.abs() < 1e-3 {
            break;
        }
    }
    let p = c.point(s);
    (p.x.is_finite() && p.y.is_finite()).then_some((s, p))
}

/// The mean grey over `n` points from `a` to `b`, those inside the image.
fn mean_along<P: Sample>(img: &GreyView<P>, a: V2, b: V2, n: usize) -> Option<f64> {
    if img.readable(&[a, b]) {
        // The whole segment is readable (one check for all its points; the same values).
        let sum: f64 = (0..n)
            .map(|i| {
                let p = a + (b - a) * (i as f64 / (n - 1).max(1) as f64);
                img.bilinear_inside(p.x, p.y)
            })
            .sum();
        return Some(sum / n as f64);
    }
    let (mut sum, mut k) = (0.0, 0usize);
    for i in 0..n {
        let p = a + (b - a) * (i as f64 / (n - 1).max(1) as f64);
        if let Some(g) = img.bilinear(p.x, p.y) {
            sum += g;
            k += 1;
        }
    }
    (k * 2 >= n).then(|| sum / k as f64)
}

/// One section's band test: (weaker edge's step, inside grey), with `pol` +1 for a bead
/// brighter than the base metal. Each edge's step is the grey just inside it against just
/// outside it, so that light varying smoothly over the bead (a glare halo, vignetting) does not
/// hide a band whose edges are plain; the inside grey is the band's middle.
fn band_at<P: Sample>(img: &GreyView<P>, pa: V2, pb: V2, pol: f64) -> Option<(f64, f64)> {
    let g = section_greys(img, pa, pb)?;
    let weaker = (pol * (g.in_a - g.out_a)).min(pol * (g.in_b - g.out_b));
    Some((weaker, g.inside))
}

/// The mean greys of one section: the band's middle, just inside and just outside each edge.
struct SectionGreys {
    inside: f64,
    in_a: f64,
    in_b: f64,
    out_a: f64,
    out_b: f64,
}

/// [`SectionGreys`] of the section from edge point `pa` to `pb`; `None` under 4 px or where
/// too little of it is in the image.
fn section_greys<P: Sample>(img: &GreyView<P>, pa: V2, pb: V2) -> Option<SectionGreys> {
    let v = pb - pa;
    let w = v.norm();
    if w < 4.0 {
        return None;
    }
    let u = v / w;
    let reach = (0.3 * w).clamp(3.0, 20.0);
    let near = (0.5 * w - 2.0).min(2.0 + reach).max(2.5);
    Some(SectionGreys {
        inside: mean_along(img, pa + v * 0.2, pa + v * 0.8, 7)?,
        in_a: mean_along(img, pa + u * 2.0, pa + u * near, 5)?,
        in_b: mean_along(img, pb - u * 2.0, pb - u * near, 5)?,
        out_a: mean_along(img, pa - u * 2.0, pa - u * (2.0 + reach), 5)?,
        out_b: mean_along(img, pb + u * 2.0, pb + u * (2.0 + reach), 5)?,
    })
}

/// One section's row: (s on edge 1, its point, s on edge 2, its point, band contrast, width,
/// inside grey).
type Row = (f64, V2, f64, V2, f64, f64, f64);

/// The stretches of measured sections as index ranges: a gap of more than [`MAX_GAP`] sections,
/// or a jump of the width between neighbours by more than a fifth (at least 4 px), ends one.
fn stretches(rows: &[Option<Row>]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut start: Option<usize> = None;
    let mut last: Option<(usize, f64)> = None;
    for (i, r) in rows.iter().enumerate() {
        let Some(r) = r else {
            continue;
        };
        let w = r.5;
        let joins = last
            .is_some_and(|(j, lw)| i - j <= MAX_GAP + 1 && (w - lw).abs() <= (0.2 * lw).max(4.0));
        if !joins {
            if let (Some(s), Some((j, _))) = (start, last) {
                out.push((s, j));
            }
            start = Some(i);
        }
        last = Some((i, w));
    }
    if let (Some(s), Some((j, _))) = (start, last) {
        out.push((s, j));
    }
    out
}

/// Finds the run; `Err` says why there is none. A section is measured where both curves are
/// data and bound a band brighter (or darker, as the edges say) than both sides by at least
/// [`MIN_SIDE_CONTRAST`], or a weak one inside a run that is mostly such, and not saturated
/// inside, unless `admit.lit` and the band is bright (see [`Admit`]).
pub(crate) fn measuring_run<P: Sample>(
    img: &GreyView<P>,
    a: &EdgeCurve,
    b: &EdgeCurve,
    admit: Admit,
) -> Result<Run, String> {
    if a.polarity != b.polarity {
        return Err(
            "the two edges are not the two sides of one band (one rises into it, the other falls)"
                .into(),
        );
    }
    let mut db = b.frame.d;
    if db.dot(&a.frame.d) < 0.0 {
        db = -db;
    }
    let axis = (a.frame.d + db)
        .try_normalize(1e-9)
        .ok_or("edges opposed")?;
    let o = (a.frame.origin + b.frame.origin) / 2.0;
    let proj = |c: &EdgeCurve| {
        let (lo, hi) = c.span();
        let (x0, x1) = ((c.point(lo) - o).dot(&axis), (c.point(hi) - o).dot(&axis));
        (x0.min(x1), x0.max(x1))
    };
    let (pa, pb) = (proj(a), proj(b));
    let (x0, x1) = (pa.0.max(pb.0), pa.1.min(pb.1));
    if x1 - x0 < 4.0 * STEP {
        return Err(format!(
            "the two edges were seen side by side over {:.0} px only",
            (x1 - x0).max(0.0)
        ));
    }
    let n = ((x1 - x0) / STEP).floor() as usize + 1;
    let bright_lit = admit.lit && a.polarity > 0.0;
    let saturated = SATURATED * img.headroom;
    // Per section: the two points, their s, the band test and the local width.
    let mut rows: Vec<Option<Row>> = Vec::with_capacity(n);
    for k in 0..n {
        let x = x0 + STEP * k as f64;
        let row = match (at_axis(a, o, axis, x), at_axis(b, o, axis, x)) {
            (Some((sa, qa)), Some((sb, qb)))
                if a.covered(sa, 2.0 * a.knot)
                    && b.covered(sb, 2.0 * b.knot)
                    && along_axis(a, sa, axis)
                    && along_axis(b, sb, axis) =>
            {
                // A band the wrong way round (the pool's light inside a dark bead) or saturated
                // (but an admitted bright one's) is no bead; a weak one (a tint stripe across
                // it) may be, if its stretch is mostly clear (see `stretches`).
                band_at(img, qa, qb, a.polarity)
                    .filter(|&(c, inside)| {
                        c > -MIN_SIDE_CONTRAST && (bright_lit || inside < saturated)
                    })
                    .map(|(c, inside)| (sa, qa, sb, qb, c, (qb - qa).norm(), inside))
            }
            _ => None,
        };
        rows.push(row);
    }
    // Stretches of sections, split at gaps and where the width jumps (the bead running into a
    // narrower seam ahead of the pool); within each, sections far from its median width are an
    // edge off the bead. The bead is the stretch with the most band: length × width.
    let stretches = stretches(&rows);
    let best = stretches
        .iter()
        .filter_map(|&(i0, i1)| {
            let mut w: Vec<f64> = rows[i0..=i1].iter().flatten().map(|r| r.5).collect();
            if w.len() < 4 {
                return None;
            }
            w.sort_by(|x, y| x.total_cmp(y));
            let med = w[w.len() / 2];
            let mut keep: Vec<usize> = (i0..=i1)
                .filter(|&i| rows[i].is_some_and(|r| (r.5 - med).abs() <= (0.25 * med).max(4.0)))
                .collect();
            // The run ends on clear sections, and most of it is clear.
            let clear = |i: &usize| rows[*i].is_some_and(|r| r.4 >= MIN_SIDE_CONTRAST);
            let first = keep.iter().position(clear)?;
            let last = keep.iter().rposition(clear)?;
            keep = keep[first..=last].to_vec();
            let clear_share = keep.iter().filter(|i| clear(i)).count() as f64 / keep.len() as f64;
            (keep.len() >= 4 && clear_share >= 0.5).then_some((
                keep.len() as f64 * STEP * med,
                med,
                keep,
            ))
        })
        .max_by(|x, y| x.0.total_cmp(&y.0));
    let Some((_, med, keep)) = best else {
        return Err("no stretch of bead where both edges bound a band unlike both sides".into());
    };
    let kept: Vec<&Row> = keep.iter().filter_map(|&i| rows[i].as_ref()).collect();
    // A band seen over less than half its width is a guess, not a bead found; a bead already
    // known (given by seeds, or followed from earlier frames) a quarter: a wide bead near the
    // pool, its middle under glare, shows both edges over a short stretch only, and the
    // frame's confidence then says how little of it was seen.
    let seen = kept.len() as f64 * STEP;
    let (least, share) = if admit.short {
        (0.25, "a quarter")
    } else {
        (0.5, "half")
    };
    if seen < least * med {
        return Err(format!(
            "the two edges bound a band over {seen:.0} px only, less than {share} its width ({med:.0} px)"
        ));
    }
    let lit_share = kept.iter().filter(|r| r.6 >= saturated).count() as f64 / kept.len() as f64;
    let band_contrast = median(&mut kept.iter().map(|r| r.4).collect::<Vec<_>>()).unwrap_or(0.0);
    // The same against the brighter of band and sides (Weber's contrast): vignetting or a glow
    // dims a band's steps with its light, so an end is read against this (see `end`). Held to
    // the grey step, look 604's bead (σ 19 grey, 16 grey deep, vignetting 0.26), whose run
    // ends where its faint edges are lost in the noise, read "closed" a width or so on, its
    // step there under half the run's in the darkened side of the view, and was taken for a
    // band lying in view on 6 of 60 frames found automatically (none now).
    let relative = |c: f64, inside: f64| {
        let light = if a.polarity > 0.0 { inside } else { inside + c };
        c / light.max(1.0)
    };
    // Read only where an end lies inside the image.
    let band_relative = std::cell::OnceCell::new();
    let band_relative = || {
        *band_relative.get_or_init(|| {
            median(&mut kept.iter().map(|r| relative(r.4, r.6)).collect::<Vec<_>>()).unwrap_or(0.0)
        })
    };
    // The pool: the end beyond which the band's middle is brighter (an end at the image's
    // border is the bead running out of view, not the pool).
    let brightness_beyond = |r: &Row, out: f64| -> Option<f64> {
        let mid = (r.1 + r.3) / 2.0;
        let (from, to) = (
            mid + axis * (out * 6.0),
            mid + axis * (out * (6.0 + 0.5 * med)),
        );
        if !(img.inside(from) && img.inside(to)) {
            return None;
        }
        mean_along(img, from, to, 6)
    };
    let (first, last) = (kept[0], kept[kept.len() - 1]);
    let before = brightness_beyond(first, -1.0);
    let after = brightness_beyond(last, 1.0);
    let inside_mean = {
        let mid = |r: &Row| (r.1 + r.3) / 2.0;
        mean_along(img, mid(first), mid(last), 16).unwrap_or(0.0)
    };
    let pool_first = match (before, after) {
        (Some(x), Some(y)) => x >= y,
        (Some(_), None) => true,
        (None, Some(_)) => false,
        (None, None) => true,
    };
    let pool_seen = if pool_first { before } else { after }.is_some_and(|g| g > inside_mean + 10.0);
    // What lies beyond each end (the end section carried along the axis, half a width, one and
    // one and a half widths out; the first that is not more band tells): the band stopping
    // inside the image (no band against both sides any more), the border, the pool or glare,
    // or more band. A run can stop short of where its band does (a printed bar's corner, where
    // the next bar begins, is a width long). The pool or glare is brighter than the band and
    // than the brighter of its sides along the run (a floor beyond a dark gap between two
    // white objects is not); that side is read only for an end inside the image.
    let brightest = std::cell::OnceCell::new();
    let brightest = || {
        *brightest.get_or_init(|| {
            let mut brighter_side: Vec<f64> = kept
                .iter()
                .step_by((kept.len() / 8).max(1))
                .filter_map(|r| section_greys(img, r.1, r.3).map(|g| g.out_a.max(g.out_b)))
                .collect();
            brighter_side.sort_by(|x, y| x.total_cmp(y));
            brighter_side
                .get(brighter_side.len() / 2)
                .map_or(inside_mean, |&g| g.max(inside_mean))
        })
    };
    // A probe that would leave the image looks instead at four sections evenly spaced up to
    // the farthest still in it (a band wider than its distance to the border can end short of
    // it: a board's white inside, 680 px wide, ends at its frame's bar 30 px beyond the run,
    // 220 px from the border); only a band that goes on to the border, or ends within a
    // quarter of its width of it, runs out of view.
    let end = |r: &Row, out: f64| {
        // The farthest the end section can be carried out and stay in the image.
        let reach = [r.1, r.3]
            .iter()
            .map(|&p| clip_line(p, axis * out, img.width, img.height, 1e-6).map_or(0.0, |c| c.1))
            .fold(f64::INFINITY, f64::min)
            .max(0.0);
        let beyond = |len: f64| {
            let go = axis * (out * len);
            match band_at(img, r.1 + go, r.3 + go, a.polarity) {
                Some((_, inside)) if inside >= saturated || inside > brightest() + 10.0 => {
                    Some(End::Bright)
                }
                Some((c, inside)) if relative(c, inside) < 0.5 * band_relative() => {
                    Some(End::Closed)
                }
                _ => None,
            }
        };
        let mut last = 0.0;
        for k in 1..=3 {
            let len = (0.5 * k as f64 * med).max(6.0 * k as f64);
            if len < reach {
                if let Some(e) = beyond(len) {
                    return e;
                }
                last = len;
                continue;
            }
            // Within a quarter width of the border the band reaches it (and a section there
            // reads the border's vignetting and JPEG blocks as often as the band's end).
            if reach >= last + (0.25 * med).max(6.0) {
                for j in 1..=4 {
                    if let Some(e) = beyond(last + (reach - last) * j as f64 / 4.0) {
                        return e;
                    }
                }
            }
            return End::Border;
        }
        End::Open
    };
    let mut ends = [end(first, -1.0), end(last, 1.0)];
    let mut ea: Vec<[f64; 2]> = kept.iter().map(|r| [r.1.x, r.1.y]).collect();
    let mut eb: Vec<[f64; 2]> = kept.iter().map(|r| [r.3.x, r.3.y]).collect();
    if !pool_first {
        ea.reverse();
        eb.reverse();
        ends.reverse();
    }
    let m = kept[kept.len() / 2];
    let range = |a: f64, b: f64| (a.min(b), a.max(b));
    Ok(Run {
        curves: [ea, eb],
        mid_s: [m.0, m.2],
        s_range: [range(first.0, last.0), range(first.2, last.2)],
        band_contrast,
        pool_seen,
        ends,
        lit_share,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stretches_bridge_short_gaps_and_split_at_width_jumps() {
        let row = |w: f64| Some((0.0, V2::zeros(), 0.0, V2::zeros(), 10.0, w, 100.0));
        let rows = |s: &str| -> Vec<Option<Row>> {
            s.chars()
                .map(|c| match c {
                    '#' => row(30.0),
                    's' => row(10.0),
                    _ => None,
                })
                .collect()
        };
        assert_eq!(stretches(&rows("##..###.####")), vec![(0, 11)]);
        assert_eq!(stretches(&rows("##......####")), vec![(0, 1), (8, 11)]);
        // A seam (narrow) straight into the bead (wide): two stretches, no gap needed.
        assert_eq!(stretches(&rows("ssss####")), vec![(0, 3), (4, 7)]);
        assert!(stretches(&rows("....")).is_empty());
    }
}
