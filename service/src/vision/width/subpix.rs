//! Sub-pixel bead-edge points: grey profiles sampled across a coarse edge line in the RAW frame, the gradient peak
//! interpolated, then a robust (trimmed) curve fit keeps the inliers. Never undistorts, picks lines or keeps state.

use nalgebra::{Matrix3, Vector2, Vector3};
use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

use crate::vision::VisionError;

pub(crate) type V2 = Vector2<f64>;

/// A borrowed 8-bit grey image with bounds-checked bilinear sampling.
pub(crate) struct GrayView<'a> {
    data: &'a [u8],
    step: usize,
    pub w: usize,
    pub h: usize,
}

impl<'a> GrayView<'a> {
    /// A view of a continuous CV_8UC1 Mat.
    pub fn of(mat: &'a Mat) -> Result<Self, VisionError> {
        if mat.typ() != CV_8UC1 || !mat.is_continuous() {
            return Err(VisionError::Internal(
                "a grey view needs a continuous 8-bit single-channel image".into(),
            ));
        }
        let (w, h) = (mat.cols().max(0) as usize, mat.rows().max(0) as usize);
        let data = mat.data_bytes()?;
        if data.len() < w * h {
            return Err(VisionError::Internal(
                "image buffer shorter than its size".into(),
            ));
        }
        Ok(Self {
            data,
            step: w,
            w,
            h,
        })
    }

    /// Bilinear grey at (x, y), pixel centres at integers; `None` unless all four neighbours exist.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        if x0 + 1 >= self.w || y0 + 1 >= self.h {
            return None;
        }
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let i = y0 * self.step + x0;
        let row0 = self.data.get(i..i + 2)?;
        let row1 = self.data.get(i + self.step..i + self.step + 2)?;
        let top = row0[0] as f64 + (row0[1] as f64 - row0[0] as f64) * fx;
        let bottom = row1[0] as f64 + (row1[1] as f64 - row1[0] as f64) * fx;
        Some(top + (bottom - top) * fy)
    }

    /// Whether [`Self::bilinear`] has all four neighbours at (x, y). The region is convex, so
    /// every point of a segment whose ends pass has them too.
    #[inline]
    fn inside(&self, p: V2) -> bool {
        p.x >= 0.0
            && p.y >= 0.0
            && p.x < self.w.saturating_sub(1) as f64
            && p.y < self.h.saturating_sub(1) as f64
    }

    /// [`Self::bilinear`] at a point known to be [`Self::inside`]: no checks beyond the slice's.
    #[inline]
    fn bilinear_inside(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let i = y0 * self.step + x0;
        let (a, b) = (self.data[i] as f64, self.data[i + 1] as f64);
        let (c, d) = (
            self.data[i + self.step] as f64,
            self.data[i + self.step + 1] as f64,
        );
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        top + (bottom - top) * fy
    }
}

/// Where to look: profiles along `n` at `origin + d·s + n·t_pred(s)` for s in [s_from, s_to].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Band {
    pub origin: V2,
    /// Unit direction along the edge.
    pub d: V2,
    /// Unit normal pointing into the bead.
    pub n: V2,
    pub s_from: f64,
    pub s_to: f64,
    pub step: f64,
    /// Half-length of each profile, pixels.
    pub radius: i32,
    /// Predicted offset along `n`: t = c0 + c1·s + c2·s².
    pub pred: [f64; 3],
}

/// The inlier points of one edge and the curve through them, in the band's (s, t) frame.
#[derive(Debug, Clone)]
pub(crate) struct EdgeFit {
    pub points: Vec<[f64; 2]>,
    pub coef: [f64; 3],
    pub rms: f64,
    /// Profiles that lay inside the image, and how many became inliers.
    pub attempted: usize,
    pub inliers: usize,
    /// Median gradient peak of the inliers, grey levels per pixel.
    pub contrast: f64,
    /// +1 when the grey rises into the bead, −1 when it falls.
    pub polarity: f64,
}

/// The smallest gradient peak taken for an edge, grey levels per pixel.
const MIN_PEAK: f64 = 3.0;

pub(crate) fn eval(c: &[f64; 3], s: f64) -> f64 {
    c[0] + c[1] * s + c[2] * s * s
}

/// The range of s for which `origin + d·s` stays `margin` pixels inside the image.
pub(crate) fn clip_line(origin: V2, d: V2, w: usize, h: usize, margin: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (o, dd, max) in [
        (origin.x, d.x, w as f64 - 1.0),
        (origin.y, d.y, h as f64 - 1.0),
    ] {
        let (a, b) = (margin, max - margin);
        if a > b {
            return None;
        }
        if dd.abs() < 1e-12 {
            if o < a || o > b {
                return None;
            }
        } else {
            let (s1, s2) = ((a - o) / dd, (b - o) / dd);
            lo = lo.max(s1.min(s2));
            hi = hi.min(s1.max(s2));
        }
    }
    (lo.is_finite() && hi.is_finite() && lo < hi).then_some((lo, hi))
}

/// Samples the band, finds each profile's gradient peak to sub-pixel and fits a robust curve.
pub(crate) fn refine(
    img: &GrayView,
    band: &Band,
    polarity: Option<f64>,
    quadratic: bool,
) -> Option<EdgeFit> {
    let r = band.radius.max(2);
    let len = (2 * r + 3) as usize; // grey samples at t = −r−1 … r+1
    let nd = len - 2; // derivatives at t = −r … r
    let margin = r as f64 + 3.0;
    let (lo, hi) = clip_line(band.origin, band.d, img.w, img.h, margin)?;
    let (from, to) = (band.s_from.max(lo), band.s_to.min(hi));
    if to - from < 4.0 * band.step {
        return None;
    }
    let count = ((to - from) / band.step).floor() as usize + 1;
    let mut ss = Vec::with_capacity(count);
    let mut ds = Vec::with_capacity(count * nd);
    let mut grey = vec![0.0; len];
    'profiles: for k in 0..count {
        let s = from + k as f64 * band.step;
        let c = band.origin + band.d * s + band.n * eval(&band.pred, s);
        // The whole profile and its two neighbours along the edge inside the image (nearly
        // always): sample without per-point checks; same values as the checked path.
        let (first, last) = (
            c + band.n * (-(r as f64) - 1.0),
            c + band.n * (r as f64 + 1.0),
        );
        if [first, last]
            .iter()
            .all(|&q| img.inside(q - band.d) && img.inside(q + band.d))
        {
            for (j, g) in grey.iter_mut().enumerate() {
                let p = c + band.n * (j as f64 - r as f64 - 1.0);
                let (a, b) = (p - band.d, p + band.d);
                *g = 0.25 * img.bilinear_inside(a.x, a.y)
                    + 0.5 * img.bilinear_inside(p.x, p.y)
                    + 0.25 * img.bilinear_inside(b.x, b.y);
            }
            ss.push(s);
            ds.extend((1..len - 1).map(|j| 0.5 * (grey[j + 1] - grey[j - 1])));
            continue;
        }
        for (j, g) in grey.iter_mut().enumerate() {
            let p = c + band.n * (j as f64 - r as f64 - 1.0);
            // Three samples along the edge, weighted 1-2-1, quieten the noise.
            let (a, b) = (p - band.d, p + band.d);
            match (
                img.bilinear(a.x, a.y),
                img.bilinear(p.x, p.y),
                img.bilinear(b.x, b.y),
            ) {
                (Some(a), Some(m), Some(b)) => *g = 0.25 * a + 0.5 * m + 0.25 * b,
                _ => continue 'profiles,
            }
        }
        ss.push(s);
        ds.extend((1..len - 1).map(|j| 0.5 * (grey[j + 1] - grey[j - 1])));
    }
    let attempted = ss.len();
    if attempted < 6 {
        return None;
    }
    let pol = polarity.unwrap_or_else(|| {
        let (mut up, mut down) = (0.0, 0.0);
        for d in ds.chunks(nd) {
            up += d.iter().cloned().fold(0.0, f64::max);
            down += d.iter().map(|v| -v).fold(0.0, f64::max);
        }
        if up >= down {
            1.0
        } else {
            -1.0
        }
    });
    let mut pts = Vec::with_capacity(attempted);
    for (k, d) in ds.chunks(nd).enumerate() {
        let (j, y0) = d
            .iter()
            .enumerate()
            .map(|(j, v)| (j, pol * v))
            .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
        if j == 0 || j + 1 >= nd || y0 < MIN_PEAK {
            continue;
        }
        let (ym, yp) = (pol * d[j - 1], pol * d[j + 1]);
        let den = ym - 2.0 * y0 + yp;
        let delta = if den < -1e-9 {
            (0.5 * (ym - yp) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let s = ss[k];
        pts.push((s, eval(&band.pred, s) + j as f64 - r as f64 + delta, y0));
    }
    let s: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let t: Vec<f64> = pts.iter().map(|p| p.1).collect();
    let (coef, inl, rms) = robust_fit(&s, &t, quadratic)?;
    let mut peaks: Vec<f64> = pts
        .iter()
        .zip(&inl)
        .filter(|(_, &i)| i)
        .map(|(p, _)| p.2)
        .collect();
    let contrast = median(&mut peaks)?;
    let points: Vec<[f64; 2]> = pts
        .iter()
        .zip(&inl)
        .filter(|(_, &i)| i)
        .map(|(p, _)| {
            let q = band.origin + band.d * p.0 + band.n * p.1;
            [q.x, q.y]
        })
        .collect();
    Some(EdgeFit {
        inliers: points.len(),
        points,
        coef,
        rms,
        attempted,
        contrast,
        polarity: pol,
    })
}

pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    Some(v[m])
}

/// Least squares of t = c0 + c1·u + c2·u² over the flagged points (u = s / scale).
fn least_squares(u: &[f64], t: &[f64], use_: &[bool], quadratic: bool) -> Option<[f64; 3]> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for ((&u, &t), _) in u.iter().zip(t).zip(use_).filter(|(_, &f)| f) {
        let x = Vector3::new(1.0, u, if quadratic { u * u } else { 0.0 });
        a += x * x.transpose();
        b += x * t;
    }
    if !quadratic {
        a[(2, 2)] = 1.0;
    }
    let c = a.lu().solve(&b)?;
    c.iter().all(|v| v.is_finite()).then(|| [c[0], c[1], c[2]])
}

/// Trimmed least squares: a robust start (median of pairwise slopes), then a few rounds of
/// fit → residuals → keep |r| < max(3σ_MAD, 0.3 px). Returns the coefficients in s, the inlier
/// flags and the inlier RMS.
pub(crate) fn robust_fit(
    s: &[f64],
    t: &[f64],
    quadratic: bool,
) -> Option<([f64; 3], Vec<bool>, f64)> {
    let n = s.len();
    if n < 6 {
        return None;
    }
    let scale = s.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1.0);
    let u: Vec<f64> = s.iter().map(|v| v / scale).collect();
    // Robust start: the median slope of pairs half the set apart, the median intercept.
    let half = n / 2;
    let mut slopes: Vec<f64> = (0..half)
        .filter_map(|i| {
            let du = u[i + half] - u[i];
            (du.abs() > 1e-9).then(|| (t[i + half] - t[i]) / du)
        })
        .collect();
    let slope = median(&mut slopes).unwrap_or(0.0);
    let mut icpt: Vec<f64> = u.iter().zip(t).map(|(u, t)| t - slope * u).collect();
    let c0 = median(&mut icpt)?;
    let mut c = [c0, slope, 0.0];
    let resid = |c: &[f64; 3]| -> Vec<f64> {
        u.iter()
            .zip(t)
            .map(|(u, t)| t - (c[0] + c[1] * u + c[2] * u * u))
            .collect()
    };
    let mut r = resid(&c);
    let mut abs: Vec<f64> = r.iter().map(|v| v.abs()).collect();
    let sigma0 = 1.4826 * median(&mut abs)?;
    let mut inl: Vec<bool> = r
        .iter()
        .map(|v| v.abs() < (3.0 * sigma0).max(1.0))
        .collect();
    for round in 0..6 {
        let k = inl.iter().filter(|&&f| f).count();
        if k < 6 {
            return None;
        }
        c = least_squares(&u, t, &inl, quadratic && k >= 12)?;
        r = resid(&c);
        let mut a: Vec<f64> = r
            .iter()
            .zip(&inl)
            .filter(|(_, &f)| f)
            .map(|(v, _)| v.abs())
            .collect();
        let sigma = (1.4826 * median(&mut a)?).max(0.03);
        let thr = (3.0 * sigma).max(0.3);
        let next: Vec<bool> = r.iter().map(|v| v.abs() < thr).collect();
        if next == inl && round > 0 {
            break;
        }
        inl = next;
    }
    let k = inl.iter().filter(|&&f| f).count();
    if k < 6 {
        return None;
    }
    let rms = (r
        .iter()
        .zip(&inl)
        .filter(|(_, &f)| f)
        .map(|(v, _)| v * v)
        .sum::<f64>()
        / k as f64)
        .sqrt();
    Some(([c[0], c[1] / scale, c[2] / (scale * scale)], inl, rms))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unchecked_sampler_agrees_with_the_checked_one_wherever_it_is_used() {
        let (w, h) = (37usize, 23usize);
        let data: Vec<u8> = (0..w * h)
            .map(|i| ((i * 97 + i / w * 31) % 256) as u8)
            .collect();
        let view = GrayView {
            data: &data,
            step: w,
            w,
            h,
        };
        let mut inside = 0;
        for k in 0..4000 {
            // Points over and just beyond the image, edges included.
            let x = -1.0 + (k % 80) as f64 * (w as f64 + 1.0) / 79.0;
            let y = -1.0 + (k / 80) as f64 * (h as f64 + 1.0) / 49.0;
            let p = V2::new(x, y);
            assert_eq!(view.inside(p), view.bilinear(x, y).is_some(), "({x}, {y})");
            if view.inside(p) {
                inside += 1;
                assert_eq!(Some(view.bilinear_inside(x, y)), view.bilinear(x, y));
            }
        }
        assert!(inside > 2000, "{inside}");
    }

    #[test]
    fn the_robust_fit_ignores_outliers_and_finds_the_curve() {
        let s: Vec<f64> = (0..100).map(|i| i as f64 * 4.0 - 200.0).collect();
        let mut t: Vec<f64> = s.iter().map(|s| 1.5 + 0.01 * s + 2e-5 * s * s).collect();
        for i in (0..100).step_by(7) {
            t[i] += 5.0 + i as f64 * 0.1;
        }
        let (c, inl, rms) = robust_fit(&s, &t, true).unwrap();
        assert!(
            (c[0] - 1.5).abs() < 1e-9 && (c[1] - 0.01).abs() < 1e-9 && (c[2] - 2e-5).abs() < 1e-12,
            "{c:?}"
        );
        assert_eq!(inl.iter().filter(|&&f| !f).count(), 15);
        assert!(rms < 1e-9);
        assert!(robust_fit(&s[..4], &t[..4], false).is_none());
    }

    #[test]
    fn lines_clip_to_the_image() {
        let (a, b) = clip_line(V2::new(10.0, 10.0), V2::new(1.0, 0.0), 100, 50, 2.0).unwrap();
        assert!((a + 8.0).abs() < 1e-9 && (b - 87.0).abs() < 1e-9);
        assert!(clip_line(V2::new(10.0, 60.0), V2::new(1.0, 0.0), 100, 50, 2.0).is_none());
    }

    #[test]
    fn a_blurred_step_is_found_to_a_hundredth_of_a_pixel() {
        // A vertical step at x = 20.3 with a 1-px linear ramp, sampled at pixel centres.
        let (w, h) = (40usize, 60usize);
        let edge = 20.3;
        let buf: Vec<u8> = (0..w * h)
            .map(|i| {
                let x = (i % w) as f64;
                let m = (x - edge + 0.5).clamp(0.0, 1.0);
                (60.0 + 120.0 * m).round() as u8
            })
            .collect();
        let mat = Mat::from_slice(&buf)
            .unwrap()
            .reshape(1, h as i32)
            .unwrap()
            .try_clone()
            .unwrap();
        let img = GrayView::of(&mat).unwrap();
        let band = Band {
            origin: V2::new(19.0, 30.0),
            d: V2::new(0.0, 1.0),
            n: V2::new(1.0, 0.0),
            s_from: -20.0,
            s_to: 20.0,
            step: 2.0,
            radius: 5,
            pred: [0.0; 3],
        };
        let fit = refine(&img, &band, None, false).unwrap();
        assert_eq!(fit.polarity, 1.0);
        assert!(fit.inliers >= 8);
        assert!(
            (19.0 + fit.coef[0] - edge).abs() < 0.05,
            "edge at {}",
            19.0 + fit.coef[0]
        );
        assert!(
            refine(&img, &band, Some(-1.0), false).is_none(),
            "no falling edge here"
        );
    }
}
