//! The one borrowed grey image view: pixel `(x, y)` is `pixels[y * stride + x]`, 8-bit, or 32-bit
//! float for a 16-bit frame read at its full depth; checked once when made; pixel reads, bilinear sampling (checked and unchecked), and, for a frame
//! decoded in part, the refusal of reads outside what was decoded, every read tallied for the
//! next frame's decode region. The stripe finder, the cross-hair finder and the width tracker all
//! read pixels through it.

use nalgebra::Vector2;
use opencv::core::{Mat, CV_32FC1, CV_8UC1};
use opencv::prelude::*;

use crate::region::{DecodedPart, Reads};
use crate::VisionError;

/// A pixel type a [`GreyView`] reads: 8-bit grey, or a 16-bit frame's grey as a float on the
/// same 0–255 scale (see `hdr`), where more than 255 is brighter than the scene (glare).
pub trait Sample: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// The grey level, 0–255 for an 8-bit pixel.
    fn grey(self) -> f64;
}

impl Sample for u8 {
    #[inline(always)]
    fn grey(self) -> f64 {
        self as f64
    }
}

impl Sample for f32 {
    #[inline(always)]
    fn grey(self) -> f64 {
        self as f64
    }
}

/// A borrowed grey image, row-major.
#[derive(Debug, Clone, Copy)]
pub struct GreyView<'a, P: Sample = u8> {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Bytes from the start of one row to the next (`>= width`).
    pub stride: usize,
    /// The pixel buffer; at least `(height - 1) * stride + width` pixels.
    pub pixels: &'a [P],
    /// What a partial decode holds (`None`: the whole frame).
    pub coverage: Option<&'a DecodedPart>,
    /// Where the reads are tallied (`None`: nowhere).
    pub reads: Option<&'a Reads>,
    /// The grey at which the sensor clips, over 255: 1 for 8-bit pixels, more for a 16-bit
    /// frame whose scene was put on the 0–255 scale below its full scale (`hdr`).
    pub headroom: f64,
}

impl<'a, P: Sample> GreyView<'a, P> {
    /// A checked view of a whole image: refuses zero sizes, a stride shorter than the width and
    /// a buffer too short for the geometry.
    pub fn new(
        width: usize,
        height: usize,
        stride: usize,
        pixels: &'a [P],
    ) -> Result<Self, VisionError> {
        let view = GreyView {
            width,
            height,
            stride,
            pixels,
            coverage: None,
            reads: None,
            headroom: 1.0,
        };
        view.check()?;
        Ok(view)
    }

    /// Checks the geometry (the size fields are public, so a view may have been changed since
    /// it was made).
    pub fn check(&self) -> Result<(), VisionError> {
        let refuse = |m: String| Err(VisionError::InvalidParameter(m));
        if self.width == 0 || self.height == 0 {
            return refuse(format!("empty grey view ({}x{})", self.width, self.height));
        }
        if self.stride < self.width {
            return refuse(format!(
                "stride {} is shorter than the width {}",
                self.stride, self.width
            ));
        }
        let Some(needed) = (self.height - 1)
            .checked_mul(self.stride)
            .and_then(|n| n.checked_add(self.width))
        else {
            return refuse("view geometry overflows".into());
        };
        if needed > self.pixels.len() {
            return refuse(format!(
                "pixel buffer holds {} bytes, the view needs {needed}",
                self.pixels.len()
            ));
        }
        Ok(())
    }

    /// Row `y` (empty when out of range).
    pub fn row(&self, y: usize) -> &'a [P] {
        let start = y.wrapping_mul(self.stride);
        self.pixels
            .get(start..start.wrapping_add(self.width))
            .unwrap_or(&[])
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
            r.note(x_lo, x_hi, y_lo, y_hi);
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
    pub fn readable(&self, corners: &[Vector2<f64>]) -> bool {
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
        if x0 + 1 >= self.width || y0 + 1 >= self.height || !self.note(x0, x0 + 1, y0, y0 + 1) {
            return None;
        }
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let i = y0 * self.stride + x0;
        let row0 = self.pixels.get(i..i + 2)?;
        let row1 = self.pixels.get(i + self.stride..i + self.stride + 2)?;
        let top = row0[0].grey() + (row0[1].grey() - row0[0].grey()) * fx;
        let bottom = row1[0].grey() + (row1[1].grey() - row1[0].grey()) * fx;
        Some(top + (bottom - top) * fy)
    }

    /// Whether [`Self::bilinear`] has all four neighbours at (x, y). The region is convex, so
    /// every point of a segment whose ends pass has them too.
    #[inline]
    pub fn inside(&self, p: Vector2<f64>) -> bool {
        p.x >= 0.0
            && p.y >= 0.0
            && p.x < self.width.saturating_sub(1) as f64
            && p.y < self.height.saturating_sub(1) as f64
    }

    /// [`Self::bilinear`] at a point known to be [`Self::inside`]: no checks beyond the slice's.
    /// Inlined, and through i32 (inside an image a point is ≥ 0 and far below 2³¹), whose
    /// conversions to and from f64 are one instruction each: the same values as through usize.
    #[inline(always)]
    pub fn bilinear_inside(&self, x: f64, y: f64) -> f64 {
        let (xi, yi) = (x as i32, y as i32);
        let (fx, fy) = (x - xi as f64, y - yi as f64);
        let i = yi as usize * self.stride + xi as usize;
        // One bounds check for the four neighbours (the hot loop of tracing).
        let q = &self.pixels[i..i + self.stride + 2];
        let (a, b) = (q[0].grey(), q[1].grey());
        let (c, d) = (q[self.stride].grey(), q[self.stride + 1].grey());
        let top = a + (b - a) * fx;
        let bottom = c + (d - c) * fx;
        top + (bottom - top) * fy
    }
}

impl<'a> GreyView<'a, u8> {
    /// A view of a continuous CV_8UC1 Mat, decoded whole.
    pub fn of(mat: &'a Mat) -> Result<Self, VisionError> {
        Self::covered(mat, None, None)
    }

    /// A view of a continuous CV_8UC1 Mat of which `coverage` was decoded (`None`: all), its
    /// reads tallied in `reads`.
    pub fn covered(
        mat: &'a Mat,
        coverage: Option<&'a DecodedPart>,
        reads: Option<&'a Reads>,
    ) -> Result<Self, VisionError> {
        let (data, w, h) = pixels_of::<u8>(mat, CV_8UC1, "8-bit")?;
        Ok(Self {
            width: w,
            height: h,
            stride: w,
            pixels: data,
            coverage,
            reads,
            headroom: 1.0,
        })
    }
}

impl<'a> GreyView<'a, f32> {
    /// A view of a continuous CV_32FC1 Mat (a 16-bit frame at its full depth), decoded whole,
    /// whose sensor clips at grey `clip` (at least 255).
    pub fn of_float(
        mat: &'a Mat,
        clip: f64,
        reads: Option<&'a Reads>,
    ) -> Result<Self, VisionError> {
        let (data, w, h) = pixels_of::<f32>(mat, CV_32FC1, "32-bit float")?;
        Ok(Self {
            width: w,
            height: h,
            stride: w,
            pixels: data,
            coverage: None,
            reads,
            headroom: (clip / 255.0).max(1.0),
        })
    }
}

/// The pixels, width and height of a continuous single-channel Mat of type `typ` (`what` names
/// its depth in the refusal).
fn pixels_of<'a, P: opencv::core::DataType>(
    mat: &'a Mat,
    typ: i32,
    what: &str,
) -> Result<(&'a [P], usize, usize), VisionError> {
    if mat.typ() != typ || !mat.is_continuous() {
        return Err(VisionError::Internal(format!(
            "a grey view needs a continuous {what} single-channel image"
        )));
    }
    let (w, h) = (mat.cols().max(0) as usize, mat.rows().max(0) as usize);
    let data = mat.data_typed::<P>()?;
    if data.len() < w * h {
        return Err(VisionError::Internal(
            "image buffer shorter than its size".into(),
        ));
    }
    Ok((data, w, h))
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
        let view = GreyView {
            pixels: &data,
            stride: w,
            width: w,
            height: h,
            coverage: None,
            reads: None,
            headroom: 1.0,
        };
        let mut inside = 0;
        for k in 0..4000 {
            // Points over and just beyond the image, edges included.
            let x = -1.0 + (k % 80) as f64 * (w as f64 + 1.0) / 79.0;
            let y = -1.0 + (k / 80) as f64 * (h as f64 + 1.0) / 49.0;
            let p = Vector2::new(x, y);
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
        let coverage = DecodedPart::new(&rows, 0, w);
        let reads = Reads::new(h);
        let view = GreyView {
            pixels: &data,
            stride: w,
            width: w,
            height: h,
            coverage: Some(&coverage),
            reads: Some(&reads),
            headroom: 1.0,
        };
        assert!(view.partial());
        assert_eq!(view.bilinear(5.5, 10.5), Some(100.0));
        assert!(view.readable(&[Vector2::new(3.0, 9.0), Vector2::new(30.0, 22.5)]));
        assert!(!reads.missed());
        // Row 23.5 needs row 24, which was not decoded.
        assert_eq!(view.bilinear(5.5, 23.5), None);
        assert!(reads.missed());
        reads.clear();
        assert!(!view.readable(&[Vector2::new(3.0, 4.0), Vector2::new(3.0, 12.0)]));
        assert!(reads.missed());
        // Outside the image is no miss: the whole frame has nothing there either.
        reads.clear();
        assert!(!view.readable(&[Vector2::new(-1.0, 10.0), Vector2::new(3.0, 12.0)]));
        assert_eq!(view.bilinear(39.5, 10.0), None);
        assert!(!reads.missed());
        assert_eq!(reads.region(w, h, 0), None, "nothing inside was read");
        assert_eq!(view.bilinear(5.5, 10.5), Some(100.0));
        let region = reads.region(w, h, 0).expect("reads");
        assert!(!region.rows[0] && region.rows[8] && !region.rows[24]);
    }
}
