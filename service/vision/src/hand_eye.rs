//! The closed-form hand-eye start (OpenCV's `calibrateHandEye`: Tsai, Park, Horaud, Andreff,
//! Daniilidis) from robot poses and grid poses. Owns the OpenCV call and its conversions; the
//! joint refinement is geometry's.

use opencv::calib3d::{self, HandEyeCalibrationMethod};
use opencv::core::{Mat, Vector, CV_64F};
use opencv::prelude::*;

use super::error::VisionError;
use weldvision_geometry::Rigid;

/// The closed-form methods by name, in the order tried when none is asked for.
pub const METHODS: [&str; 5] = ["park", "tsai", "horaud", "andreff", "daniilidis"];

fn method_of(name: &str) -> Option<HandEyeCalibrationMethod> {
    Some(match name {
        "tsai" => HandEyeCalibrationMethod::CALIB_HAND_EYE_TSAI,
        "park" => HandEyeCalibrationMethod::CALIB_HAND_EYE_PARK,
        "horaud" => HandEyeCalibrationMethod::CALIB_HAND_EYE_HORAUD,
        "andreff" => HandEyeCalibrationMethod::CALIB_HAND_EYE_ANDREFF,
        "daniilidis" => HandEyeCalibrationMethod::CALIB_HAND_EYE_DANIILIDIS,
        _ => return None,
    })
}

fn mat3(r: &nalgebra::Matrix3<f64>) -> Result<Mat, VisionError> {
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| r[(i, j)]).collect())
        .collect();
    Ok(Mat::from_slice_2d(&rows)?)
}

fn col3(t: &nalgebra::Vector3<f64>) -> Result<Mat, VisionError> {
    Ok(Mat::from_slice_2d(&[[t.x], [t.y], [t.z]])?)
}

/// OpenCV's AX = XB with `gripper_in_base[i]` (x_base = R·x_gripper + t) and
/// `target_in_camera[i]` (the grid's pose in the camera): the camera in the gripper. For a fixed
/// camera (eye-to-hand) pass the base in the flange as `gripper_in_base` and get the camera in
/// the base. `method` is one of [`METHODS`].
pub fn closed_form(
    gripper_in_base: &[Rigid],
    target_in_camera: &[Rigid],
    method: &str,
) -> Result<Rigid, VisionError> {
    let m = method_of(method).ok_or_else(|| {
        VisionError::InvalidParameter(format!(
            "hand-eye method {method:?} is not known; use one of {}",
            METHODS.join(", ")
        ))
    })?;
    if gripper_in_base.len() != target_in_camera.len() || gripper_in_base.len() < 3 {
        return Err(VisionError::InvalidParameter(format!(
            "the closed form needs at least 3 views with both poses ({} robot, {} grid)",
            gripper_in_base.len(),
            target_in_camera.len()
        )));
    }
    let (mut rg, mut tg, mut rt, mut tt) = (
        Vector::<Mat>::new(),
        Vector::<Mat>::new(),
        Vector::<Mat>::new(),
        Vector::<Mat>::new(),
    );
    for (g, c) in gripper_in_base.iter().zip(target_in_camera) {
        rg.push(mat3(&g.r)?);
        tg.push(col3(&g.t)?);
        rt.push(mat3(&c.r)?);
        tt.push(col3(&c.t)?);
    }
    let (mut r, mut t) = (Mat::default(), Mat::default());
    calib3d::calibrate_hand_eye(&rg, &tg, &rt, &tt, &mut r, &mut t, m)?;
    let (mut r64, mut t64) = (Mat::default(), Mat::default());
    r.convert_to(&mut r64, CV_64F, 1.0, 0.0)?;
    t.convert_to(&mut t64, CV_64F, 1.0, 0.0)?;
    let rd = r64.data_typed::<f64>()?;
    let td = t64.data_typed::<f64>()?;
    if rd.len() != 9 || td.len() != 3 || rd.iter().chain(td).any(|v| !v.is_finite()) {
        return Err(VisionError::SolveFailed(format!(
            "calibrateHandEye ({method}) gave no transform; the robot must turn about at least two different axes between views"
        )));
    }
    Ok(Rigid::new(
        nalgebra::Matrix3::from_row_slice(rd),
        nalgebra::Vector3::new(td[0], td[1], td[2]),
    ))
}
