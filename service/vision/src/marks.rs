//! Marks on a bar's end face (laser-ranging paper eqs. 4–12): Otsu binarisation, contours, and the
//! centroid of each dark blob; the target blob by size, by nearness to the centre, or by template.
//! Owns these image steps only; matching marks to a layout and any millimetres belong to geometry.

use opencv::core::{Mat, Point, Rect, Vector, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;

use super::error::VisionError;

/// One dark blob: its centroid (eqs. 11–12, the mean of its pixels' coordinates), raw pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Blob {
    /// Mean (x, y) of the blob's pixels, raw image px.
    pub centroid: [f64; 2],
    /// Pixels in the blob.
    pub area: f64,
    /// Bounding box `[x, y, width, height]`.
    pub bbox: [i32; 4],
}

/// The blobs of a frame and the Otsu threshold that separated them.
#[derive(Debug, Clone)]
pub struct Blobs {
    /// Otsu's threshold, grey level 0–255.
    pub threshold: f64,
    /// The blobs kept as marks, in contour order (none when the contrast is under
    /// [`MIN_CONTRAST`]).
    pub blobs: Vec<Blob>,
    /// Blobs left out as too small (under [`MIN_AREA_PX`], noise).
    pub dropped_small: usize,
    /// Blobs left out because their bounding box touches the image border.
    pub dropped_border: usize,
}

/// Smallest blob taken as a mark, pixels.
pub const MIN_AREA_PX: f64 = 12.0;
/// Least Otsu contrast (grey levels between the classes' means) for marks to exist at all.
pub const MIN_CONTRAST: f64 = 25.0;

/// Dark blobs on a bright face: Otsu's threshold (eqs. 4–10) over the whole frame, the dark
/// class's contours, each region's pixel centroid (eqs. 11–12) inside its outline.
/// Blobs touching the image border (cut, so their centroid is wrong) and specks under
/// [`MIN_AREA_PX`] are dropped. The face's own outline (the bright class's complement reaching
/// the border) is thereby dropped too.
pub fn find_blobs(grey: &Mat) -> Result<Blobs, VisionError> {
    if grey.typ() != CV_8UC1 || grey.empty() {
        return Err(VisionError::InvalidParameter(format!(
            "the frame must be 8-bit grey (OpenCV type {} given)",
            grey.typ()
        )));
    }
    let mut binary = Mat::default();
    let threshold = imgproc::threshold(
        grey,
        &mut binary,
        0.0,
        255.0,
        imgproc::THRESH_BINARY_INV | imgproc::THRESH_OTSU,
    )?;
    let (dark, bright) = class_means(grey, threshold)?;
    if bright - dark < MIN_CONTRAST {
        return Ok(Blobs {
            threshold,
            blobs: Vec::new(),
            dropped_small: 0,
            dropped_border: 0,
        });
    }
    // The dark class's regions by their contours (two-level: outer boundaries and holes; a
    // mark inside the face, itself a hole of the dark background, is still an outer boundary).
    let mut contours = Vector::<Vector<Point>>::new();
    let mut hierarchy = Vector::<opencv::core::Vec4i>::new();
    imgproc::find_contours_with_hierarchy(
        &binary,
        &mut contours,
        &mut hierarchy,
        imgproc::RETR_CCOMP,
        imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(0, 0),
    )?;
    let (w, h) = (grey.cols(), grey.rows());
    let mut out = Blobs {
        threshold,
        blobs: Vec::new(),
        dropped_small: 0,
        dropped_border: 0,
    };
    for (i, contour) in contours.iter().enumerate() {
        let outer = hierarchy.get(i).map(|h| h[3] < 0).unwrap_or(false);
        if !outer {
            continue;
        }
        let r = imgproc::bounding_rect(&contour)?;
        if r.x <= 0 || r.y <= 0 || r.x + r.width >= w || r.y + r.height >= h {
            out.dropped_border += 1;
            continue;
        }
        // The blob's own pixels (eqs. 11–12): its filled outline, less its holes, in its box.
        let mut mask = Mat::zeros(r.height, r.width, CV_8UC1)?.to_mat()?;
        let mut one = Vector::<Vector<Point>>::new();
        one.push(contour);
        imgproc::draw_contours(
            &mut mask,
            &one,
            0,
            opencv::core::Scalar::all(255.0),
            imgproc::FILLED,
            imgproc::LINE_8,
            &opencv::core::no_array(),
            0,
            Point::new(-r.x, -r.y),
        )?;
        let roi = Mat::roi(&binary, Rect::new(r.x, r.y, r.width, r.height))?;
        let mut pixels = Mat::default();
        opencv::core::bitwise_and(&roi, &mask, &mut pixels, &opencv::core::no_array())?;
        let m = imgproc::moments(&pixels, true)?;
        if m.m00 < MIN_AREA_PX {
            out.dropped_small += 1;
            continue;
        }
        out.blobs.push(Blob {
            centroid: [r.x as f64 + m.m10 / m.m00, r.y as f64 + m.m01 / m.m00],
            area: m.m00,
            bbox: [r.x, r.y, r.width, r.height],
        });
    }
    Ok(out)
}

/// Mean grey of the pixels at or below and above the threshold.
fn class_means(grey: &Mat, threshold: f64) -> Result<(f64, f64), VisionError> {
    let mut hist = [0u64; 256];
    let owned;
    let m = if grey.is_continuous() {
        grey
    } else {
        owned = grey.try_clone()?;
        &owned
    };
    for &p in m.data_bytes()? {
        hist[p as usize] += 1;
    }
    let t = threshold.clamp(0.0, 255.0) as usize;
    let mean = |range: std::ops::RangeInclusive<usize>| {
        let (n, s) = range.fold((0u64, 0u64), |(n, s), g| {
            (n + hist[g], s + hist[g] * g as u64)
        });
        if n == 0 {
            None
        } else {
            Some(s as f64 / n as f64)
        }
    };
    let dark = mean(0..=t).unwrap_or(0.0);
    let bright = mean((t + 1).min(255)..=255).unwrap_or(dark);
    Ok((dark, bright))
}

/// The best match of `template` in `grey` (normalised cross-correlation): the matched window's
/// centre, sub-pixel by a parabola through the score's neighbours, and the score (−1..1).
pub fn match_template(grey: &Mat, template: &Mat) -> Result<([f64; 2], f64), VisionError> {
    if template.cols() > grey.cols() || template.rows() > grey.rows() || template.empty() {
        return Err(VisionError::InvalidParameter(format!(
            "the template ({}×{}) must be smaller than the frame ({}×{})",
            template.cols(),
            template.rows(),
            grey.cols(),
            grey.rows()
        )));
    }
    let mut score = Mat::default();
    imgproc::match_template(
        grey,
        template,
        &mut score,
        imgproc::TM_CCOEFF_NORMED,
        &opencv::core::no_array(),
    )?;
    let (mut best, mut at) = (0.0, Point::new(0, 0));
    opencv::core::min_max_loc(
        &score,
        None,
        Some(&mut best),
        None,
        Some(&mut at),
        &opencv::core::no_array(),
    )?;
    let s = |x: i32, y: i32| -> f64 {
        score
            .at_2d::<f32>(y, x)
            .map(|v| *v as f64)
            .unwrap_or(f64::NAN)
    };
    let peak = |a: f64, b: f64, c: f64| {
        let den = a - 2.0 * b + c;
        if den.abs() > 1e-12 && a.is_finite() && c.is_finite() {
            (0.5 * (a - c) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let (x, y) = (at.x, at.y);
    let dx = peak(s(x - 1, y), s(x, y), s(x + 1, y));
    let dy = peak(s(x, y - 1), s(x, y), s(x, y + 1));
    Ok((
        [
            x as f64 + dx + (template.cols() as f64 - 1.0) / 2.0,
            y as f64 + dy + (template.rows() as f64 - 1.0) / 2.0,
        ],
        best,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Scalar;

    /// A bright face with dark discs, each pixel shaded by how much of it the disc covers
    /// (8 × 8 samples), so the discs' true centres are known to well under 0.1 px.
    fn face_with_dots(dots: &[([f64; 2], f64)]) -> Mat {
        let (w, h) = (300, 200);
        let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(200.0)).unwrap();
        let buf = img.data_bytes_mut().unwrap();
        for v in 0..h as usize {
            for u in 0..w as usize {
                let mut covered = 0.0;
                for k in 0..64 {
                    let x = u as f64 + ((k % 8) as f64 + 0.5) / 8.0 - 0.5;
                    let y = v as f64 + ((k / 8) as f64 + 0.5) / 8.0 - 0.5;
                    if dots.iter().any(|(c, r)| (x - c[0]).hypot(y - c[1]) <= *r) {
                        covered += 1.0 / 64.0;
                    }
                }
                buf[v * w as usize + u] = (200.0 - 170.0 * covered) as u8;
            }
        }
        img
    }

    #[test]
    fn dark_dots_give_their_centroids() {
        let dots = [
            ([60.25, 50.5], 8.0),
            ([150.75, 120.125], 12.0),
            ([240.5, 60.0], 5.0),
        ];
        let found = find_blobs(&face_with_dots(&dots)).unwrap();
        assert_eq!(found.blobs.len(), 3);
        for (c, _) in dots {
            let b = found
                .blobs
                .iter()
                .min_by(|a, b| {
                    let d = |x: &Blob| (x.centroid[0] - c[0]).hypot(x.centroid[1] - c[1]);
                    d(a).total_cmp(&d(b))
                })
                .unwrap();
            let err = (b.centroid[0] - c[0]).hypot(b.centroid[1] - c[1]);
            assert!(err < 0.1, "{c:?} → {:?} ({err})", b.centroid);
        }
    }

    #[test]
    fn border_blobs_specks_and_blank_frames_are_left_out() {
        let img = face_with_dots(&[
            ([2.0, 100.0], 10.0),
            ([100.0, 100.0], 1.0),
            ([200.0, 100.0], 9.0),
        ]);
        let found = find_blobs(&img).unwrap();
        assert_eq!(found.blobs.len(), 1, "{found:?}");
        assert_eq!(found.dropped_border, 1);
        assert_eq!(found.dropped_small, 1);
        let blank = Mat::new_rows_cols_with_default(50, 50, CV_8UC1, Scalar::all(128.0)).unwrap();
        assert!(find_blobs(&blank).unwrap().blobs.is_empty());
        let colour =
            Mat::new_rows_cols_with_default(5, 5, opencv::core::CV_8UC3, Scalar::all(0.0)).unwrap();
        assert!(find_blobs(&colour).is_err());
    }

    #[test]
    fn a_template_is_found_where_it_was_cut_from() {
        let img = face_with_dots(&[([80.0, 70.0], 6.0), ([200.0, 130.0], 10.0)]);
        let template = Mat::roi(&img, Rect::new(185, 115, 31, 31))
            .unwrap()
            .try_clone()
            .unwrap();
        let (at, score) = match_template(&img, &template).unwrap();
        assert!(score > 0.99, "{score}");
        assert!(
            (at[0] - 200.0).abs() < 0.3 && (at[1] - 130.0).abs() < 0.3,
            "{at:?}"
        );
        assert!(match_template(&template, &img).is_err());
    }
}
