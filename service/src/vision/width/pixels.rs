//! Pixel access for the width tracker: a borrowed grey image with bilinear sampling (checked and unchecked), line
//! clipping to the image, a median. A view of a partly decoded frame refuses reads outside what was decoded (and
//! says so); every read is tallied for the next frame's decode region. Never undistorts, picks lines or keeps state.

use nalgebra::Vector2;
use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

use crate::vision::region::{Coverage, Reads};
use crate::vision::VisionError;

pub(crate) type V2 = Vector2<f64>;

/// A borrowed 8-bit grey image with bounds-checked bilinear sampling.
pub(crate) struct GrayView<'a> {
    data: &'a [u8],
    step: usize,
    pub w: usize,
    pub h: usize,
    /// What a partial decode holds (`None`: the whole frame).
    coverage: Option<&'a Coverage>,
    /// Where the reads are tallied.
    reads: Option<&'a Reads>,
}

impl<'a> GrayView<'a> {
    /// A view of a continuous CV_8UC1 Mat, decoded whole.
    pub fn of(mat: &'a Mat) -> Result<Self, VisionError> {
        Self::covered(mat, None, None)
    }

    /// A view of a frame of which `coverage` was decoded (`None`: all), its reads tallied in
    /// `reads`.
    pub fn covered(
        mat: &'a Mat,
        coverage: Option<&'a Coverage>,
        reads: Option<&'a Reads>,
    ) -> Result<Self, VisionError> {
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
            coverage,
            reads,
        })
    }

    /// Whether only part of the frame was decoded.
    pub fn partial(&self) -> bool {
        self.coverage.is_some()
    }

    /// Tallies a read of columns x_lo..=x_hi, rows y_lo..=y_hi (inside the image); false, and
    /// the miss noted, when the partial decode does not hold them all.
    #[inline]
    fn note(&self, x_lo: usize, x_hi: usize, y_lo: usize, y_hi: usize) -> bool {
        if let Some(r) = self.reads {
            r.note(y_lo, y_hi);
        }
        match self.coverage {
            Some(c) if !c.holds(x_lo, x_hi, y_lo, y_hi) => {
                if let Some(r) = self.reads {
                    r.miss();
                }
                false
            }
            _ => true,
        }
    }

    /// Whether [`Self::bilinear_inside`] may read at every point of the parallelogram (or any
    /// convex set) with these corners: all inside the image (as [`Self::inside`]) and, of a
    /// partial frame, decoded. Tallies the read.
    #[inline]
    pub(crate) fn readable(&self, corners: &[V2]) -> bool {
        if !corners.iter().all(|&q| self.inside(q)) {
            return false;
        }
        let (mut lo, mut hi) = (corners[0], corners[0]);
        for q in corners {
            lo = lo.inf(q);
            hi = hi.sup(q);
        }
        // Inside: 0 <= lo and hi < size - 1, so the casts floor and +1 stays in the image.
        self.note(
            lo.x as usize,
            hi.x as usize + 1,
            lo.y as usize,
            hi.y as usize + 1,
        )
    }

    /// Bilinear grey at (x, y), pixel centres at integers; `None` unless all four neighbours exist.
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        if x0 + 1 >= self.w || y0 + 1 >= self.h || !self.note(x0, x0 + 1, y0, y0 + 1) {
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
    pub(crate) fn inside(&self, p: V2) -> bool {
        p.x >= 0.0
            && p.y >= 0.0
            && p.x < self.w.saturating_sub(1) as f64
            && p.y < self.h.saturating_sub(1) as f64
    }

    /// [`Self::bilinear`] at a point known to be [`Self::inside`]: no checks beyond the slice's.
    /// Inlined, and through i32 (inside an image a point is ≥ 0 and far below 2³¹), whose
    /// conversions to and from f64 are one instruction each: the same values as through usize.
    #[inline(always)]
    pub(crate) fn bilinear_inside(&self, x: f64, y: f64) -> f64 {
        let (xi, yi) = (x as i32, y as i32);
        let (fx, fy) = (x - xi as f64, y - yi as f64);
        let i = yi as usize * self.step + xi as usize;
        // One bounds check for the four neighbours (the hot loop of tracing).
        let q = &self.data[i..i + self.step + 2];
        let (a, b) = (q[0] as f64, q[1] as f64);
        let (c, d) = (q[self.step] as f64, q[self.step + 1] as f64);
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        top + (bottom - top) * fy
    }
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

pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    Some(v[m])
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
            coverage: None,
            reads: None,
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
    fn a_partly_decoded_view_refuses_and_tallies_reads_outside_its_rows() {
        let (w, h) = (40usize, 40usize);
        let data = vec![100u8; w * h];
        let mut rows = vec![0u8; h];
        rows[8..24].iter_mut().for_each(|r| *r = 1);
        let coverage = Coverage::new(&rows, 0, w);
        let reads = Reads::new(h);
        let view = GrayView {
            data: &data,
            step: w,
            w,
            h,
            coverage: Some(&coverage),
            reads: Some(&reads),
        };
        assert!(view.partial());
        assert_eq!(view.bilinear(5.5, 10.5), Some(100.0));
        assert!(view.readable(&[V2::new(3.0, 9.0), V2::new(30.0, 22.5)]));
        assert!(!reads.missed());
        // Row 23.5 needs row 24, which was not decoded.
        assert_eq!(view.bilinear(5.5, 23.5), None);
        assert!(reads.missed());
        reads.clear();
        assert!(!view.readable(&[V2::new(3.0, 4.0), V2::new(3.0, 12.0)]));
        assert!(reads.missed());
        // Outside the image is no miss: the whole frame has nothing there either.
        reads.clear();
        assert!(!view.readable(&[V2::new(-1.0, 10.0), V2::new(3.0, 12.0)]));
        assert_eq!(view.bilinear(39.5, 10.0), None);
        assert!(!reads.missed());
        assert_eq!(reads.region(w, h, 0), None, "nothing inside was read");
        assert_eq!(view.bilinear(5.5, 10.5), Some(100.0));
        let region = reads.region(w, h, 0).expect("reads");
        assert!(!region.rows[0] && region.rows[8] && !region.rows[24]);
    }

    #[test]
    fn lines_clip_to_the_image() {
        let (a, b) = clip_line(V2::new(10.0, 10.0), V2::new(1.0, 0.0), 100, 50, 2.0).unwrap();
        assert!((a + 8.0).abs() < 1e-9 && (b - 87.0).abs() < 1e-9);
        assert!(clip_line(V2::new(10.0, 60.0), V2::new(1.0, 0.0), 100, 50, 2.0).is_none());
    }
}
