//! The laser line across a calibration board: what the laser adds to the board, looked for only
//! inside the board's outline, sub-pixel across the line. Owns the photos → line points step; the
//! straight-line fit and the 3-D are the caller's (they need the lens).
//!
//! The line may be any colour, or grey. With a laser-off photo of the same pose the line is their
//! difference (per channel and in grey), so the board's print, the room's light and reflections
//! that do not change cancel. Without one it is the laser photo's own excess: a channel or the
//! grey brighter than the board around it, or a colour above the mean of the other two channels
//! (a green line on a red-lit board). Each way gives one candidate set of points; which one is
//! the line is decided by the caller's straight-line fit (a real laser line is straight on a flat
//! board; the print, dots' edges and glints are not). A line whose core saturates to white
//! while its halo stays coloured (a red laser on white paper) is found in the channels that
//! still have a peak, not in the saturated one.

use opencv::core::{self, Mat, Point, Rect, Scalar, Vector, CV_8UC1, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;

use super::stripe::{Along, StripeOptions};
use crate::VisionError;

/// One way of seeing the line and the points it gave.
#[derive(Debug, Clone)]
pub struct LineCandidate {
    /// `difference` (laser photo minus laser-off photo), `ratio` (that difference over the
    /// board's own brightness) or `laser` (the laser photo alone).
    pub source: &'static str,
    /// `grey`, `red`, `green`, `blue`, or `red_excess` etc. (a channel above the mean of the
    /// other two).
    pub channel: &'static str,
    /// Line centres, raw image pixels (OpenCV's convention), in line order.
    pub points: Vec<[f64; 2]>,
}

const NAMES: [&str; 3] = ["blue", "green", "red"];
const EXCESS: [&str; 3] = ["blue_excess", "green_excess", "red_excess"];

/// The candidate line points of one board pose: `laser` the photo with the line (8-bit BGR or
/// grey), `board` the same pose with the laser off (same size and kind), `outline` the board's
/// region as a polygon in image pixels (the grid's outline grown by its margin). Nothing
/// outside `outline` is looked at.
pub fn board_line_candidates(
    laser: &Mat,
    board: Option<&Mat>,
    outline: &[[f64; 2]],
) -> Result<Vec<LineCandidate>, VisionError> {
    let kind = laser.typ();
    if laser.empty() || (kind != CV_8UC3 && kind != CV_8UC1) {
        return Err(VisionError::InvalidParameter(format!(
            "the laser photo must be 8-bit colour or grey (OpenCV type {kind} given)"
        )));
    }
    if let Some(b) = board {
        if b.size()? != laser.size()? || b.typ() != kind {
            return Err(VisionError::InvalidParameter(
                "the laser-off photo must have the laser photo's size and kind".into(),
            ));
        }
    }
    let Some(rect) = bounding(outline, laser.cols(), laser.rows()) else {
        return Ok(Vec::new());
    };
    let mut mask = Mat::new_rows_cols_with_default(rect.height, rect.width, CV_8UC1, 0.into())?;
    let poly: Vector<Point> = outline
        .iter()
        .map(|p| Point::new(p[0].round() as i32 - rect.x, p[1].round() as i32 - rect.y))
        .collect();
    let mut polys = Vector::<Vector<Point>>::new();
    polys.push(poly);
    imgproc::fill_poly(
        &mut mask,
        &polys,
        Scalar::all(255.0),
        imgproc::LINE_8,
        0,
        Point::new(0, 0),
    )?;
    let laser = Mat::roi(laser, rect)?.try_clone()?;
    let board = board
        .map(|b| Mat::roi(b, rect).and_then(|m| m.try_clone()))
        .transpose()?;
    let (laser_planes, grey) = planes(&laser)?;
    let mut images: Vec<(&'static str, &'static str, Mat)> = Vec::new();
    match board {
        Some(board) => {
            let (board_planes, board_grey) = planes(&board)?;
            for (k, (l, b)) in laser_planes.iter().zip(&board_planes).enumerate() {
                images.push(("difference", NAMES[k], difference(l, b)?));
                images.push(("ratio", NAMES[k], ratio(l, b)?));
            }
            if let (Some(lg), Some(bg)) = (&grey, &board_grey) {
                images.push(("difference", "grey", difference(lg, bg)?));
                images.push(("ratio", "grey", ratio(lg, bg)?));
            }
        }
        None => {
            if laser_planes.len() == 3 {
                for k in 0..3 {
                    let (a, b) = (&laser_planes[(k + 1) % 3], &laser_planes[(k + 2) % 3]);
                    let mut others = Mat::default();
                    core::add_weighted(a, 0.5, b, 0.5, 0.0, &mut others, -1)?;
                    images.push(("laser", EXCESS[k], difference(&laser_planes[k], &others)?));
                }
                for (k, l) in laser_planes.iter().enumerate() {
                    images.push(("laser", NAMES[k], l.try_clone()?));
                }
            }
            if let Some(g) = &grey {
                images.push(("laser", "grey", g.try_clone()?));
            }
        }
    }
    // On a board in room light the line adds to paper that is already bright, so its core may
    // clip in the laser photo: a clipped plateau as wide as a line can be is still a line (its
    // middle is the line's), not arc light.
    let defaults = StripeOptions::default();
    let options = StripeOptions {
        max_saturated_run: defaults.max_width_px,
        ..defaults
    };
    let mut out = Vec::with_capacity(images.len());
    for (source, channel, image) in images {
        let mut masked =
            Mat::new_rows_cols_with_default(rect.height, rect.width, CV_8UC1, 0.into())?;
        image.copy_to_masked(&mut masked, &mask)?;
        // Both ways: on a bright board every row and column is lit, so the frame-wide
        // orientation guess of the stripe finder cannot tell which way the line runs.
        for along in [Along::Columns, Along::Rows] {
            let found = super::stripe_pixels_with(&masked, Some(along), &options)?;
            out.push(LineCandidate {
                source,
                channel,
                points: found
                    .points
                    .iter()
                    .map(|p| [p[0] + rect.x as f64, p[1] + rect.y as f64])
                    .collect(),
            });
        }
    }
    Ok(out)
}

/// The whole-pixel rectangle around `outline`, clipped to the image; `None` when it is empty.
fn bounding(outline: &[[f64; 2]], width: i32, height: i32) -> Option<Rect> {
    if outline.len() < 3 || outline.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in outline {
        x0 = x0.min(p[0]);
        y0 = y0.min(p[1]);
        x1 = x1.max(p[0]);
        y1 = y1.max(p[1]);
    }
    let x0 = (x0.floor() as i64).clamp(0, width as i64) as i32;
    let y0 = (y0.floor() as i64).clamp(0, height as i64) as i32;
    let x1 = (x1.ceil() as i64 + 1).clamp(0, width as i64) as i32;
    let y1 = (y1.ceil() as i64 + 1).clamp(0, height as i64) as i32;
    (x1 - x0 >= 8 && y1 - y0 >= 8).then(|| Rect::new(x0, y0, x1 - x0, y1 - y0))
}

/// A photo's channels (one for grey) and, for colour, its grey image.
fn planes(image: &Mat) -> Result<(Vec<Mat>, Option<Mat>), VisionError> {
    if image.channels() == 1 {
        return Ok((Vec::new(), Some(image.try_clone()?)));
    }
    let mut split = Vector::<Mat>::new();
    core::split(image, &mut split)?;
    let mut grey = Mat::default();
    imgproc::cvt_color(image, &mut grey, imgproc::COLOR_BGR2GRAY, 0)?;
    Ok((split.to_vec(), Some(grey)))
}

/// What the laser added relative to what the board reflects, `255·(a − b)⁺ / (a + b + 16)`: the
/// line lights black print and white paper in proportion to their reflectance, as the room
/// does, so the ratio is the same across the print and a square's edge under the line does not
/// pull its centre.
fn ratio(a: &Mat, b: &Mat) -> Result<Mat, VisionError> {
    let (mut af, mut bf) = (Mat::default(), Mat::default());
    a.convert_to(&mut af, core::CV_32F, 1.0, 0.0)?;
    b.convert_to(&mut bf, core::CV_32F, 1.0, 0.0)?;
    let (mut num, mut den, mut q) = (Mat::default(), Mat::default(), Mat::default());
    core::subtract(&af, &bf, &mut num, &core::no_array(), -1)?;
    core::add(&af, &bf, &mut den, &core::no_array(), -1)?;
    let mut den16 = Mat::default();
    core::add(&den, &Scalar::all(16.0), &mut den16, &core::no_array(), -1)?;
    core::divide2(&num, &den16, &mut q, 255.0, -1)?;
    let mut out = Mat::default();
    // Negative ratios (the board brighter without the laser) saturate to 0.
    q.convert_to(&mut out, core::CV_8U, 1.0, 0.0)?;
    Ok(out)
}

/// `a − b`, saturating at 0 (what the laser added).
fn difference(a: &Mat, b: &Mat) -> Result<Mat, VisionError> {
    let mut out = Mat::default();
    core::subtract(a, b, &mut out, &core::no_array(), -1)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A white board with dark dots, a faint red line across it, and a brighter red line off the
    /// board (the floor): only the board's line is found, in every way of seeing it.
    fn scene(with_line: bool) -> Mat {
        let mut img =
            Mat::new_rows_cols_with_default(200, 300, CV_8UC3, Scalar::new(40.0, 40.0, 40.0, 0.0))
                .unwrap();
        imgproc::rectangle(
            &mut img,
            Rect::new(50, 30, 200, 140),
            Scalar::new(170.0, 172.0, 174.0, 0.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        for (x, y) in [
            (90, 70),
            (150, 70),
            (210, 70),
            (90, 130),
            (150, 130),
            (210, 130),
        ] {
            imgproc::circle(
                &mut img,
                Point::new(x, y),
                12,
                Scalar::new(20.0, 20.0, 20.0, 0.0),
                -1,
                imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        if with_line {
            for x in 0..300 {
                let on_board = (50..250).contains(&x);
                let yc = if on_board {
                    100.0 + 0.05 * x as f64
                } else {
                    185.0
                };
                for y in 0..200 {
                    let g = (-(y as f64 - yc).powi(2) / (2.0 * 1.5f64.powi(2))).exp();
                    let px = img.at_2d_mut::<core::Vec3b>(y, x).unwrap();
                    px[2] = (px[2] as f64 + 80.0 * g).min(255.0) as u8;
                    px[1] = (px[1] as f64 + 20.0 * g).min(255.0) as u8;
                }
            }
        }
        img
    }

    #[test]
    fn the_line_is_found_on_the_board_only_with_and_without_the_laser_off_photo() {
        let (laser, board) = (scene(true), scene(false));
        let outline = [[55.0, 35.0], [245.0, 35.0], [245.0, 165.0], [55.0, 165.0]];
        for off in [Some(&board), None] {
            let found = board_line_candidates(&laser, off, &outline).unwrap();
            let best = found
                .iter()
                .max_by_key(|c| c.points.len())
                .expect("a candidate");
            assert!(best.points.len() > 150, "{} points", best.points.len());
            for p in &best.points {
                assert!((55.0..=246.0).contains(&p[0]), "{p:?} off the board");
                let yc = 100.0 + 0.05 * p[0];
                assert!((p[1] - yc).abs() < 0.3, "{p:?}: line at {yc}");
            }
        }
    }

    #[test]
    fn photos_of_different_sizes_are_refused() {
        let laser = scene(true);
        let small = Mat::new_rows_cols_with_default(100, 100, CV_8UC3, 0.into()).unwrap();
        let err = board_line_candidates(&laser, Some(&small), &[[0.0, 0.0]; 4]).unwrap_err();
        assert!(err.to_string().contains("size"), "{err}");
    }
}
