//! The PAW paper's steps 2–8 in one window of the raw frame: edge-preserving smoothing, Canny, Otsu, Hough,
//! the three line-selection rules and the midpoint landmark. Owns the coarse line per edge; no sub-pixel, no state.

use opencv::core::{self, Mat, Rect, Size, TermCriteria, Vec3f, Vector, CV_16S, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;

use super::lines::{median, V2};
use crate::VisionError;

/// A line segment in raw pixels.
pub type Segment = [[f64; 2]; 2];

/// The edge-preserving filter of step 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Smoothing {
    /// The paper's mean-shift filter (`pyrMeanShiftFiltering`, on a BGR copy): 4–70 ms a window
    /// on this machine, far over the budget of a frame.
    MeanShift,
    /// A 3×3 median then a 5-tap bilateral filter: edge-preserving like mean shift at ~1 % of its cost.
    Bilateral,
}

/// Step 3 on one grey window.
pub fn smooth(src: &Mat, how: Smoothing) -> Result<Mat, VisionError> {
    let mut out = Mat::default();
    match how {
        Smoothing::MeanShift => {
            let mut bgr = Mat::default();
            imgproc::cvt_color(src, &mut bgr, imgproc::COLOR_GRAY2BGR, 0)?;
            let mut ms = Mat::default();
            let term =
                TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 5, 1.0)?;
            imgproc::pyr_mean_shift_filtering(&bgr, &mut ms, 4.0, 16.0, 0, term)?;
            imgproc::cvt_color(&ms, &mut out, imgproc::COLOR_BGR2GRAY, 0)?;
        }
        Smoothing::Bilateral => {
            // A 3×3 median first takes out speckle and spatter dots, which a bilateral filter keeps.
            let mut med = Mat::default();
            imgproc::median_blur(src, &mut med, 3)?;
            imgproc::bilateral_filter(&med, &mut out, 5, 25.0, 2.0, core::BORDER_REPLICATE)?;
        }
    }
    Ok(out)
}

/// What the tracker expects of one edge in this frame.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Prior {
    /// The previous landmark (or the seed), raw pixels.
    pub p: V2,
    /// Unit normal into the bead (the edge runs perpendicular to it).
    pub inward: V2,
    /// +1 when the grey rises into the bead, −1 when it falls, `None` not known yet.
    pub polarity: Option<f64>,
    /// Largest angle between a candidate and `d`, degrees.
    pub tol_deg: f64,
    /// Rule b's threshold: largest offset of a candidate from `p` along the normal, pixels.
    pub gate_px: f64,
}

#[derive(Debug, Clone, Default)]
pub(crate) struct Coarse {
    /// The coarse window `[x, y, width, height]`, raw px, clipped to the frame.
    pub window: [i32; 4],
    /// Hough segments of the expected orientation, raw px, most votes first.
    pub candidates: Vec<Segment>,
    /// Hough votes of each candidate (step 7a's reliability).
    pub votes: Vec<f64>,
    /// The segment step 7's rules chose; `None` when there was none.
    pub chosen: Option<Segment>,
    /// The smoothed window and its oriented edge map, when asked for (Rerun).
    pub images: Option<WindowImages>,
}

/// A small 8-bit grey image, row-major, for a debug view.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GreyPatch {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Grey values, row-major, `width × height` bytes.
    pub pixels: Vec<u8>,
}

impl GreyPatch {
    fn of(mat: &Mat) -> Result<Self, VisionError> {
        let owned;
        let m = if mat.is_continuous() {
            mat
        } else {
            owned = mat.try_clone()?;
            &owned
        };
        Ok(Self {
            width: m.cols().max(0) as u32,
            height: m.rows().max(0) as u32,
            pixels: m.data_bytes()?.to_vec(),
        })
    }
}

/// What steps 3–5 made of one window: the window in raw pixels, the factor it was shrunk by,
/// the edge-preserving filter's output and the edge map Hough voted on (both shrunk).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WindowImages {
    /// The window `[x, y, width, height]`, raw px.
    pub window: [i32; 4],
    /// Factor the window was shrunk by before filtering (1 or 2).
    pub scale: i32,
    /// The edge-preserving filter's output over the shrunk window.
    pub filtered: GreyPatch,
    /// The oriented edge map Hough voted on, shrunk: 255 on strong edge pixels, 0 elsewhere.
    pub edges: GreyPatch,
}

/// Rule a keeps this many of the lines with the most votes.
const RELIABLE: usize = 5;

/// Steps 2–8 for one edge: the window of side `size` around `prior.p`, and the chosen segment;
/// `capture` keeps copies of the filtered window and the edge map.
pub(crate) fn locate(
    grey: &Mat,
    prior: &Prior,
    size: i32,
    capture: bool,
) -> Result<Coarse, VisionError> {
    let (w, h) = (grey.cols(), grey.rows());
    let half = size / 2;
    let (cx, cy) = (prior.p.x.round() as i32, prior.p.y.round() as i32);
    let (x0, y0) = ((cx - half).clamp(0, w), (cy - half).clamp(0, h));
    let (x1, y1) = ((cx + half).clamp(0, w), (cy + half).clamp(0, h));
    let rect = Rect::new(x0, y0, x1 - x0, y1 - y0);
    let mut out = Coarse {
        window: [rect.x, rect.y, rect.width, rect.height],
        ..Default::default()
    };
    if rect.width < 24 || rect.height < 24 {
        return Ok(out);
    }
    let roi = Mat::roi(grey, rect)?;
    // Half resolution is plenty for a line the sub-pixel stage refines anyway.
    let scale = if rect.width.min(rect.height) >= 64 {
        2
    } else {
        1
    };
    let mut small = Mat::default();
    if scale == 2 {
        imgproc::resize(
            &roi,
            &mut small,
            Size::new(rect.width / 2, rect.height / 2),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
    } else {
        small = roi.try_clone()?;
    }
    let sm = smooth(&small, Smoothing::Bilateral)?;
    let edges = strong_oriented_edges(&sm, prior)?;
    if capture {
        out.images = Some(WindowImages {
            window: out.window,
            scale,
            filtered: GreyPatch::of(&sm)?,
            edges: GreyPatch::of(&edges)?,
        });
    }
    let side = sm.cols().min(sm.rows());
    let full = |p: V2| -> [f64; 2] {
        let k = scale as f64;
        [
            rect.x as f64 + (p.x + 0.5) * k - 0.5,
            rect.y as f64 + (p.y + 0.5) * k - 0.5,
        ]
    };
    for (seg, votes) in hough_segments(&edges, prior, (side / 5).max(8))? {
        out.candidates.push([full(seg[0]), full(seg[1])]);
        out.votes.push(votes);
    }
    out.chosen = select(&out.candidates, &out.votes, prior);
    Ok(out)
}

/// Step 6: the standard Hough transform over the normals within the tolerance of the expected
/// one (a narrow θ range is cheap and ignores other structure), strongest first, neighbours of
/// a stronger line suppressed; each line's segment spans the edge pixels within 1.5 px of it.
fn hough_segments(
    edges: &Mat,
    prior: &Prior,
    threshold: i32,
) -> Result<Vec<([V2; 2], f64)>, VisionError> {
    let pi = std::f64::consts::PI;
    let tol = prior.tol_deg.to_radians();
    let centre = prior.inward.y.atan2(prior.inward.x).rem_euclid(pi);
    // OpenCV's θ lives in [0, π); a range across 0 or π is split in two.
    let (lo, hi) = (centre - tol, centre + tol);
    let mut ranges = vec![(lo.max(0.0), hi.min(pi))];
    if lo < 0.0 {
        ranges.push((lo + pi, pi));
    }
    if hi > pi {
        ranges.push((0.0, hi - pi));
    }
    let mut lines: Vec<(f64, f64, f64)> = Vec::new();
    for (a, b) in ranges {
        if b - a < 1e-6 {
            continue;
        }
        let mut raw = Vector::<Vec3f>::new();
        imgproc::hough_lines(
            edges,
            &mut raw,
            1.0,
            0.5f64.to_radians(),
            threshold,
            0.0,
            0.0,
            a,
            b,
        )?;
        lines.extend(raw.iter().map(|l| (l[0] as f64, l[1] as f64, l[2] as f64)));
    }
    lines.sort_by(|x, y| y.2.total_cmp(&x.2));
    let pts: Vec<V2> = {
        let (w, e) = (edges.cols().max(0) as usize, edges.data_bytes()?);
        (0..e.len())
            .filter(|&i| e[i] != 0)
            .map(|i| V2::new((i % w) as f64, (i / w) as f64))
            .collect()
    };
    let mut kept: Vec<(f64, f64)> = Vec::new();
    let mut out = Vec::new();
    for (rho, theta, votes) in lines {
        let n = V2::new(theta.cos(), theta.sin());
        let near = |k: &(f64, f64)| {
            let dt = (k.1 - theta).abs();
            let (dt, dr) = if dt > pi / 2.0 {
                (pi - dt, (k.0 + rho).abs())
            } else {
                (dt, (k.0 - rho).abs())
            };
            dt < 3f64.to_radians() && dr < 3.0
        };
        if kept.iter().any(near) {
            continue;
        }
        kept.push((rho, theta));
        let d = V2::new(-n.y, n.x);
        let along: Vec<f64> = pts
            .iter()
            .filter(|p| (p.dot(&n) - rho).abs() <= 1.5)
            .map(|p| p.dot(&d))
            .collect();
        let (a, b) = along
            .iter()
            .fold((f64::MAX, f64::MIN), |m, &s| (m.0.min(s), m.1.max(s)));
        if along.len() >= 2 && b > a {
            out.push(([n * rho + d * a, n * rho + d * b], votes));
        }
        if out.len() >= 2 * RELIABLE {
            break;
        }
    }
    Ok(out)
}

/// Step 7's rules: (a) only the few with the most Hough votes; (b) of those, the one whose
/// midpoint lies nearest the previous landmark along the normal, if within the gate; (c)
/// otherwise the one furthest into the bead.
pub(crate) fn select(candidates: &[Segment], votes: &[f64], prior: &Prior) -> Option<Segment> {
    let mut order: Vec<usize> = (0..candidates.len().min(votes.len())).collect();
    order.sort_by(|&a, &b| votes[b].total_cmp(&votes[a]));
    order.truncate(RELIABLE);
    let offset = |s: &Segment| {
        let mid = V2::new((s[0][0] + s[1][0]) / 2.0, (s[0][1] + s[1][1]) / 2.0);
        (mid - prior.p).dot(&prior.inward)
    };
    let reliable: Vec<&Segment> = order.iter().map(|&i| &candidates[i]).collect();
    let nearest = reliable
        .iter()
        .map(|s| (*s, offset(s).abs()))
        .min_by(|a, b| a.1.total_cmp(&b.1));
    match nearest {
        Some((s, d)) if d <= prior.gate_px => Some(*s),
        _ => reliable
            .iter()
            .map(|s| (*s, offset(s)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(s, _)| *s),
    }
}

/// Steps 4–5: Canny on the smoothed window; pixels whose gradient is not across the expected
/// edge (and, once known, of the bead's polarity) go; then Otsu over the magnitudes of those
/// left drops the weak ones. (Gating first keeps spatter rims and texture out of Otsu's split.)
fn strong_oriented_edges(sm: &Mat, prior: &Prior) -> Result<Mat, VisionError> {
    let (mut dx, mut dy) = (Mat::default(), Mat::default());
    imgproc::sobel(
        sm,
        &mut dx,
        CV_16S,
        1,
        0,
        3,
        1.0,
        0.0,
        core::BORDER_REPLICATE,
    )?;
    imgproc::sobel(
        sm,
        &mut dy,
        CV_16S,
        0,
        1,
        3,
        1.0,
        0.0,
        core::BORDER_REPLICATE,
    )?;
    let mut canny = Mat::default();
    imgproc::canny_derivative(&dx, &dy, &mut canny, 20.0, 45.0, true)?;
    let (gx, gy, e) = (
        dx.data_typed::<i16>()?,
        dy.data_typed::<i16>()?,
        canny.data_bytes()?,
    );
    // Gradient directions are noisy: pixels get 10° more than the lines (step 6) do.
    let cos_tol = (prior.tol_deg + 10.0).min(60.0).to_radians().cos();
    let (idx, mag): (Vec<usize>, Vec<f64>) = (0..e.len())
        .filter(|&i| e[i] != 0)
        .filter_map(|i| {
            let m = (gx[i] as f64).hypot(gy[i] as f64);
            if m <= 0.0 {
                return None;
            }
            let c = (gx[i] as f64 * prior.inward.x + gy[i] as f64 * prior.inward.y) / m;
            let across = match prior.polarity {
                Some(p) => p * c >= cos_tol,
                None => c.abs() >= cos_tol,
            };
            across.then_some((i, m))
        })
        .unzip();
    let mut out = Mat::zeros(sm.rows(), sm.cols(), CV_8UC1)?.to_mat()?;
    let strong = otsu_cut(&mag)?;
    let dst = out.data_bytes_mut()?;
    for (&i, &m) in idx.iter().zip(&mag) {
        if m >= strong {
            dst[i] = 255;
        }
    }
    Ok(out)
}

/// Otsu's threshold over edge magnitudes, never above half their median (the bead edge is most
/// of what is left after gating, so a window holding only the edge keeps all of it).
pub(crate) fn otsu_cut(mag: &[f64]) -> Result<f64, VisionError> {
    if mag.len() < 16 {
        return Ok(0.0);
    }
    let max = mag.iter().cloned().fold(0.0, f64::max);
    if max <= 0.0 {
        return Ok(0.0);
    }
    let bytes: Vec<u8> = mag
        .iter()
        .map(|m| (m / max * 255.0).round() as u8)
        .collect();
    let src = Mat::from_slice(&bytes)?;
    let mut dst = Mat::default();
    let t = imgproc::threshold(
        &src,
        &mut dst,
        0.0,
        255.0,
        imgproc::THRESH_BINARY | imgproc::THRESH_OTSU,
    )?;
    let mut sorted = mag.to_vec();
    let med = median(&mut sorted).unwrap_or(0.0);
    Ok((t / 255.0 * max).min(0.5 * med))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prior() -> Prior {
        Prior {
            p: V2::new(100.0, 50.0),
            inward: V2::new(0.0, 1.0),
            polarity: None,
            tol_deg: 10.0,
            gate_px: 6.0,
        }
    }

    #[test]
    fn rule_b_takes_the_nearest_and_rule_c_the_innermost() {
        let seg = |y: f64, len: f64| [[100.0 - len / 2.0, y], [100.0 + len / 2.0, y]];
        let cands = vec![seg(40.0, 80.0), seg(53.0, 60.0), seg(70.0, 50.0)];
        let votes = |c: &[Segment]| c.iter().map(|s| s[1][0] - s[0][0]).collect::<Vec<f64>>();
        assert_eq!(
            select(&cands, &votes(&cands), &prior()),
            Some(seg(53.0, 60.0))
        );
        let far = vec![seg(30.0, 80.0), seg(70.0, 50.0)];
        assert_eq!(select(&far, &votes(&far), &prior()), Some(seg(70.0, 50.0)));
        // Rule a: a weak line near the landmark loses to the five stronger ones.
        let mut many: Vec<Segment> = (0..5).map(|i| seg(80.0 + i as f64, 90.0)).collect();
        many.push(seg(50.0, 10.0));
        assert_eq!(
            select(&many, &votes(&many), &prior()),
            Some(seg(84.0, 90.0))
        );
        assert_eq!(select(&[], &[], &prior()), None);
    }

    #[test]
    fn a_step_in_a_window_gives_a_line_along_it() {
        let mut img =
            Mat::new_rows_cols_with_default(120, 200, CV_8UC1, core::Scalar::all(60.0)).unwrap();
        imgproc::rectangle(
            &mut img,
            Rect::new(0, 52, 200, 68),
            core::Scalar::all(170.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        let c = locate(&img, &prior(), 96, false).unwrap();
        let s = c.chosen.expect("a line");
        for p in s {
            // Half resolution and 0.5° steps: within a couple of pixels (the sub-pixel stage's job).
            assert!((p[1] - 51.5).abs() < 2.5, "{s:?}");
        }
        // Only a rising edge into the bead is wanted: a falling one is not a candidate.
        let wrong = Prior {
            polarity: Some(-1.0),
            ..prior()
        };
        assert!(locate(&img, &wrong, 96, false).unwrap().chosen.is_none());
    }
}
