//! The pose of a detected grid in the camera from one view (solvePnP), for a known camera.
//! Owns the PnP call and its conversions; frames beyond grid → camera belong to geometry.

use nalgebra::Vector3;
use opencv::core::{Mat, CV_64F};
use opencv::prelude::*;

use super::detection::Detection;
use super::error::VisionError;
use weldvision_geometry::{CameraModel, Rigid};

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

/// A grid pose with how well it fits, and how well the other planar solution fit.
#[derive(Debug, Clone, Copy)]
pub struct GridPose {
    /// Grid-to-camera pose (grid mm to camera mm) of the refined IPPE solution with the lower RMS.
    pub pose: Rigid,
    /// RMS reprojection error of `pose` over the detection, px.
    pub rms_px: f64,
    /// RMS of IPPE's second solution after refinement, when it gave one.
    pub alternative_rms_px: Option<f64>,
}

/// RMS reprojection error of `pose` over a detection, pixels.
pub fn reprojection_rms(det: &Detection, camera: &CameraModel, pose: &Rigid) -> f64 {
    let mut sum = 0.0;
    for (o, p) in det.object_points.iter().zip(&det.image_points) {
        let q = camera
            .project(&pose.apply(&Vector3::new(o[0], o[1], o[2])))
            .map_or(f64::INFINITY, |q| (q - p).norm_squared());
        sum += q;
    }
    (sum / det.image_points.len().max(1) as f64).sqrt()
}

/// Both planar poses of IPPE, each refined by Levenberg–Marquardt; the better one wins.
pub fn solve_grid_pose_both(
    det: &Detection,
    camera: &CameraModel,
) -> Result<GridPose, VisionError> {
    let (k, d) = camera_mats(camera)?;
    let obj = det.cv_object_points();
    let img = det.cv_image_points();
    let mut rvecs = opencv::core::Vector::<Mat>::new();
    let mut tvecs = opencv::core::Vector::<Mat>::new();
    let mut errors = Mat::default();
    let n = opencv::calib3d::solve_pnp_generic(
        &obj,
        &img,
        &k,
        &d,
        &mut rvecs,
        &mut tvecs,
        false,
        opencv::calib3d::SolvePnPMethod::SOLVEPNP_IPPE,
        &opencv::core::no_array(),
        &opencv::core::no_array(),
        &mut errors,
    )?;
    let mut solutions = Vec::new();
    for i in 0..n.max(0) as usize {
        let mut rvec = rvecs.get(i)?;
        let mut tvec = tvecs.get(i)?;
        opencv::calib3d::solve_pnp_refine_lm(
            &obj,
            &img,
            &k,
            &d,
            &mut rvec,
            &mut tvec,
            opencv::core::TermCriteria::new(3, 50, f64::EPSILON)?,
        )?;
        let pose = Rigid::from_rodrigues(vec3(&rvec)?, vec3(&tvec)?);
        if pose.t.z > 0.0 {
            solutions.push((reprojection_rms(det, camera, &pose), pose));
        }
    }
    solutions.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some(&(rms_px, pose)) = solutions.first() else {
        return Err(VisionError::SolveFailed(
            "solvePnP found no pose with the grid in front of the camera".into(),
        ));
    };
    Ok(GridPose {
        pose,
        rms_px,
        alternative_rms_px: solutions.get(1).map(|s| s.0),
    })
}

/// Decodes one grid image of the expected size and finds the grid in it.
pub fn find_grid(
    file: &str,
    bytes: &[u8],
    pattern: &weldvision_api::Pattern,
    size: weldvision_api::ImageSize,
    limits: &super::decode::DecodeLimits,
) -> Result<Detection, VisionError> {
    let grey = super::decode::decode_grey(file, bytes, limits)?;
    let got = weldvision_api::ImageSize {
        width: grey.cols() as u32,
        height: grey.rows() as u32,
    };
    if got != size {
        return Err(VisionError::ImageSizeMismatch {
            expected: size,
            odd: vec![(file.to_string(), got)],
        });
    }
    super::detect::detect(&grey, pattern)?.ok_or_else(|| {
        VisionError::PatternNotFound(format!(
            "the grid ({}×{} {:?}) was not found in {file:?}; the whole grid must be in view at the working position",
            pattern.cols, pattern.rows, pattern.kind
        ))
    })
}
