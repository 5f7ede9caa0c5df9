//! The pose of a detected grid in the camera from one view (solvePnP), for a known camera.
//! Owns the PnP call and its conversions; frames beyond grid → camera belong to geometry.

use nalgebra::Vector3;
use opencv::core::{Mat, CV_64F};
use opencv::prelude::*;

use super::detect::Detection;
use super::error::VisionError;
use crate::geometry::{CameraModel, Rigid};

/// OpenCV matrices of a camera model.
pub fn camera_mats(camera: &CameraModel) -> Result<(Mat, Mat), VisionError> {
    let k = &camera.k;
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|r| (0..3).map(|c| k[(r, c)]).collect())
        .collect();
    let km = Mat::from_slice_2d(&rows)?;
    let dm = Mat::from_slice(&camera.dist)?.try_clone()?;
    Ok((km, dm))
}

fn vec3(m: &Mat) -> Result<Vector3<f64>, VisionError> {
    let mut m64 = Mat::default();
    m.convert_to(&mut m64, CV_64F, 1.0, 0.0)?;
    let d = m64.data_typed::<f64>()?;
    Ok(Vector3::new(d[0], d[1], d[2]))
}

/// Grid-to-camera transform of a planar detection: IPPE, then Levenberg–Marquardt refinement.
pub fn solve_grid_pose(det: &Detection, camera: &CameraModel) -> Result<Rigid, VisionError> {
    let (k, d) = camera_mats(camera)?;
    let obj = det.cv_object_points();
    let img = det.cv_image_points();
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = opencv::calib3d::solve_pnp(
        &obj,
        &img,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        false,
        opencv::calib3d::SOLVEPNP_IPPE,
    )?;
    if !ok {
        return Err(VisionError::SolveFailed(
            "solvePnP found no pose for the grid".into(),
        ));
    }
    opencv::calib3d::solve_pnp_refine_lm(
        &obj,
        &img,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        opencv::core::TermCriteria::new(3, 50, f64::EPSILON)?,
    )?;
    Ok(Rigid::from_rodrigues(vec3(&rvec)?, vec3(&tvec)?))
}
