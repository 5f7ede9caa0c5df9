//! ChArUco boards (OpenCV 4.6 contrib aruco): detection with ids, and the board drawn as a texture.
//! Owns the mapping of OpenCV's board coordinates to the canonical grid frame; nothing else.

use nalgebra::Point2;
use opencv::aruco::{self, CharucoBoard, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{Mat, Point2f, Ptr, Size, Vector};
use opencv::prelude::*;
use weldvision_api::Pattern;

use super::detection::Detection;
use super::error::VisionError;

fn dictionary_id(name: &str) -> Option<PREDEFINED_DICTIONARY_NAME> {
    use PREDEFINED_DICTIONARY_NAME::*;
    Some(match name {
        "DICT_4X4_50" => DICT_4X4_50,
        "DICT_4X4_100" => DICT_4X4_100,
        "DICT_4X4_250" => DICT_4X4_250,
        "DICT_4X4_1000" => DICT_4X4_1000,
        "DICT_5X5_50" => DICT_5X5_50,
        "DICT_5X5_100" => DICT_5X5_100,
        "DICT_5X5_250" => DICT_5X5_250,
        "DICT_5X5_1000" => DICT_5X5_1000,
        "DICT_6X6_50" => DICT_6X6_50,
        "DICT_6X6_100" => DICT_6X6_100,
        "DICT_6X6_250" => DICT_6X6_250,
        "DICT_6X6_1000" => DICT_6X6_1000,
        "DICT_7X7_50" => DICT_7X7_50,
        "DICT_7X7_100" => DICT_7X7_100,
        "DICT_7X7_250" => DICT_7X7_250,
        "DICT_7X7_1000" => DICT_7X7_1000,
        "DICT_ARUCO_ORIGINAL" => DICT_ARUCO_ORIGINAL,
        _ => return None,
    })
}

fn board(pattern: &Pattern) -> Result<(Ptr<CharucoBoard>, Ptr<aruco::Dictionary>), VisionError> {
    let name = pattern.dictionary.as_deref().unwrap_or("");
    let id = dictionary_id(name).ok_or_else(|| {
        VisionError::InvalidParameter(format!("unknown charuco dictionary {name:?}"))
    })?;
    let dict = aruco::get_predefined_dictionary(id)?;
    let marker = pattern.marker_mm.unwrap_or(pattern.square_mm * 0.7);
    let b = CharucoBoard::create(
        pattern.cols as i32,
        pattern.rows as i32,
        pattern.square_mm as f32,
        marker as f32,
        &dict,
    )?;
    if (dict.bytes_list().rows() as u32) < (pattern.cols * pattern.rows) / 2 {
        return Err(VisionError::InvalidParameter(format!(
            "dictionary {name} has too few markers for a {}×{} board; choose a larger one",
            pattern.cols, pattern.rows
        )));
    }
    Ok((b, dict))
}

/// Canonical grid-frame point (mm) of an OpenCV ChArUco corner. OpenCV 4.6 measures the
/// board from its outer top-left corner, x along the top edge, y down the side, so only the
/// origin moves: to inner corner 0, one square in each way (checked against rendered truth).
fn canonical(pattern: &Pattern, x: f64, y: f64) -> [f64; 3] {
    let s = pattern.square_mm;
    [x - s, y - s, 0.0]
}

/// Finds the board's corners by their markers; needs at least 6 corners for a usable view.
pub fn detect(grey: &Mat, pattern: &Pattern) -> Result<Option<Detection>, VisionError> {
    let (b, dict) = board(pattern)?;
    let mut corners = Vector::<Vector<Point2f>>::new();
    let mut ids = Vector::<i32>::new();
    let mut rejected = Vector::<Vector<Point2f>>::new();
    let params = aruco::DetectorParameters::create()?;
    aruco::detect_markers(grey, &dict, &mut corners, &mut ids, &params, &mut rejected)?;
    if ids.is_empty() {
        return Ok(None);
    }
    let mut ch_corners = Vector::<Point2f>::new();
    let mut ch_ids = Vector::<i32>::new();
    let n = aruco::interpolate_corners_charuco(
        &corners,
        &ids,
        grey,
        &b,
        &mut ch_corners,
        &mut ch_ids,
        &opencv::core::no_array(),
        &opencv::core::no_array(),
        2,
    )?;
    if n < 6 {
        return Ok(None);
    }
    let all = b.chessboard_corners();
    let mut object_points = Vec::with_capacity(n as usize);
    let mut image_points = Vec::with_capacity(n as usize);
    for (id, p) in ch_ids.iter().zip(ch_corners.iter()) {
        let o = all.get(id as usize)?;
        object_points.push(canonical(pattern, o.x as f64, o.y as f64));
        image_points.push(Point2::new(p.x as f64, p.y as f64));
    }
    Ok(Some(Detection {
        image_points,
        object_points,
        detector: "charuco",
        origin_ambiguous: false,
    }))
}

/// The board as OpenCV draws it, `px_per_mm` pixels per millimetre, with no margin:
/// its top-left pixel is the outer corner at grid (−square, −square).
pub fn draw(pattern: &Pattern, px_per_mm: f64) -> Result<Mat, VisionError> {
    let (mut b, _) = board(pattern)?;
    let w = (pattern.cols as f64 * pattern.square_mm * px_per_mm).round() as i32;
    let h = (pattern.rows as f64 * pattern.square_mm * px_per_mm).round() as i32;
    let mut img = Mat::default();
    b.draw(Size::new(w, h), &mut img, 0, 1)?;
    Ok(img)
}
