//! Finding a calibration pattern in one grey image, with its points in the canonical grid order.
//! Owns detection (chessboard classic + cornerSubPix then SB; circle grids in circles.rs, ChArUco in
//! charuco.rs); never solves cameras.

use nalgebra::Point2;
use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc};
use weldvision_api::{Pattern, PatternKind};

use super::charuco;
use super::circles;
use super::detection::{grid_object_points, Detection};
use super::error::VisionError;
use super::grid_order;

/// Finds `pattern` in `grey` (8-bit, one channel). `Ok(None)` when it is not in the image.
pub fn detect(grey: &Mat, pattern: &Pattern) -> Result<Option<Detection>, VisionError> {
    match pattern.kind {
        PatternKind::Chessboard => chessboard(grey, pattern),
        PatternKind::Circles | PatternKind::AsymmetricCircles => circles::circles(grey, pattern),
        PatternKind::Charuco => charuco::detect(grey, pattern),
    }
}

fn to_points(v: &Vector<Point2f>) -> Vec<Point2<f64>> {
    v.iter()
        .map(|p| Point2::new(p.x as f64, p.y as f64))
        .collect()
}

fn chessboard(grey: &Mat, pattern: &Pattern) -> Result<Option<Detection>, VisionError> {
    let (cols, rows) = (pattern.cols as usize, pattern.rows as usize);
    let size = Size::new(pattern.cols as i32, pattern.rows as i32);
    let mut corners = Vector::<Point2f>::new();
    let classic = |corners: &mut Vector<Point2f>| -> Result<bool, VisionError> {
        // No CALIB_CB_NORMALIZE_IMAGE: with it, a board of another size than asked for sends
        // the quad search into a combinatorial search of tens of seconds.
        if !calib3d::find_chessboard_corners(
            grey,
            size,
            corners,
            calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_FAST_CHECK,
        )? {
            return Ok(false);
        }
        let win = subpix_window(&to_points(corners), cols, rows);
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            60,
            1e-4,
        )?;
        imgproc::corner_sub_pix(
            grey,
            corners,
            Size::new(win, win),
            Size::new(-1, -1),
            criteria,
        )?;
        Ok(true)
    };
    // Without CALIB_CB_ACCURACY: its upsampling costs 3–4× (~465 ms a 1280×720 view) for
    // corners that are already sub-pixel.
    let sb_flags = calib3d::CALIB_CB_NORMALIZE_IMAGE;
    // Classic + cornerSubPix sized to the squares first: on sharp views it is as accurate as
    // the SB detector (0.04 px RMS on the synthetic set against 0.08) and 40–100× faster;
    // SB finds what the classic one misses (blur, boards near the frame edge).
    let detector = if classic(&mut corners)? {
        "chessboard_classic"
    } else if calib3d::find_chessboard_corners_sb(grey, size, &mut corners, sb_flags)? {
        "chessboard_sb"
    } else {
        return Ok(None);
    };
    let mut points = to_points(&corners);
    if points.len() != cols * rows {
        return Ok(None);
    }
    let decided = canonicalize_chessboard(grey, &mut points, cols, rows);
    Ok(Some(Detection {
        image_points: points,
        object_points: grid_object_points(pattern),
        detector,
        origin_ambiguous: !decided,
    }))
}

/// Typical distance between neighbouring corners, pixels.
fn points_spacing(points: &[Point2<f64>]) -> f64 {
    let mut d: Vec<f64> = points.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 4).copied().unwrap_or(4.0)
}

/// Puts chessboard corners found in `grey` in the canonical order of API.md, reading the
/// squares' colours from the image; returns whether the colouring fixed the origin.
pub fn canonicalize_chessboard(
    grey: &Mat,
    points: &mut grid_order::Grid,
    cols: usize,
    rows: usize,
) -> bool {
    let spacing = points_spacing(points);
    grid_order::canonical_chessboard(points, cols, rows, |p| mean_grey(grey, p, spacing))
}

/// Half-size of the cornerSubPix window: under half the corner spacing, 3–11 pixels.
fn subpix_window(points: &[Point2<f64>], cols: usize, rows: usize) -> i32 {
    let mut min = f64::INFINITY;
    for r in 0..rows {
        for c in 0..cols {
            let p = points[r * cols + c];
            if c + 1 < cols {
                min = min.min((points[r * cols + c + 1] - p).norm());
            }
            if r + 1 < rows {
                min = min.min((points[(r + 1) * cols + c] - p).norm());
            }
        }
    }
    ((min * 0.4) as i32).clamp(3, 11)
}

/// Mean grey level in a small square around `p`, sized to a fraction of the corner spacing.
fn mean_grey(grey: &Mat, p: Point2<f64>, spacing: f64) -> Option<f64> {
    let half = (spacing * 0.2).max(1.0) as i32;
    let (x, y) = (p.x.round() as i32, p.y.round() as i32);
    if x - half < 0 || y - half < 0 || x + half >= grey.cols() || y + half >= grey.rows() {
        return None;
    }
    let mut sum = 0.0;
    let mut n = 0.0;
    for yy in y - half..=y + half {
        for xx in x - half..=x + half {
            sum += *grey.at_2d::<u8>(yy, xx).ok()? as f64;
            n += 1.0;
        }
    }
    Some(sum / n)
}
