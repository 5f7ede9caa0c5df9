//! The laser's light plane as a product operation (structured-light paper, with known tool raises
//! instead of a grid the band-pass camera cannot see): images of the line on the flat work surface
//! → stripe centres → undistorted rays → the surface shifted by each raise → a plane fitted in
//! the nozzle frame, with per-image residuals. Stores nothing.

use nalgebra::{Matrix4, Point2, Vector3};
use opencv::core::Mat;
use weldvision_api::{
    LaserImageReport, LaserPlane, LaserPlaneMethod, Model, PlaneUncertainty, Warning,
};

use crate::convert::{camera_of, tool_pose_of};
use crate::tool_pose::PoseError;
use weldvision_geometry::plane_fit::{fit_robust, PlaneFitError};
use weldvision_geometry::{intersect, Plane, Rigid};
use weldvision_vision::laser::stripe_pixels;
use weldvision_vision::VisionError;

/// Points farther than this from the consensus plane are stray light, mm.
const INLIER_MM: f64 = 0.15;
/// Smallest spread of the points across the line direction accepted as a plane, mm.
const MIN_SPREAD_MM: f64 = 0.05;
/// Fewest stripe points an image must give to count.
const MIN_POINTS: usize = 20;

/// Why a light plane cannot be fitted.
#[derive(Debug, thiserror::Error)]
pub enum LaserError {
    /// The input cannot be used as given (offsets, image kind, a degenerate work surface or grid
    /// pose); the message says what to send.
    #[error("{0}")]
    Invalid(String),
    /// The images cannot fix a plane (too few points, one height only, a line).
    #[error("{0}")]
    Degenerate(String),
    /// The model has no pose, or its stored pose cannot be used.
    #[error(transparent)]
    Pose(#[from] PoseError),
    /// A vision step (OpenCV, the stripe or grid search) failed on an image.
    #[error(transparent)]
    Vision(#[from] VisionError),
}

/// One decoded calibration image.
pub struct LaserImage {
    /// The image's file name.
    pub file: String,
    /// The SHA-256 of the image file's bytes, lower-case hex.
    pub sha256: String,
    /// The decoded image, 8-bit grey.
    pub grey: Mat,
}

/// Fits the light plane from images of the line on the flat work surface, the tool raised by
/// `offsets_mm[i]` (away from the surface, along its normal) for image i.
pub fn plane_from_offsets(
    model: &Model,
    images: &[LaserImage],
    offsets_mm: &[f64],
) -> Result<LaserPlane, LaserError> {
    if images.len() != offsets_mm.len() {
        return Err(LaserError::Invalid(format!(
            "{} images but {} offsets; give one offset (mm the tool was raised) per image, in the same order",
            images.len(),
            offsets_mm.len()
        )));
    }
    if let Some(bad) = offsets_mm
        .iter()
        .find(|o| !o.is_finite() || o.abs() > 1000.0)
    {
        return Err(LaserError::Invalid(format!(
            "offset {bad} is not a tool raise in mm (finite, at most 1000)"
        )));
    }
    let tool = posed_tool(model)?;
    let camera = camera_of(model);
    let (n_s, d_s) = tool.work_plane_in_nozzle();
    let origin = tool.nc.t;
    let mut all: Vec<Vector3<f64>> = Vec::new();
    let mut owner: Vec<usize> = Vec::new();
    let mut reports = Vec::with_capacity(images.len());
    let mut warnings = Vec::new();
    for (i, (img, &h)) in images.iter().zip(offsets_mm).enumerate() {
        let found = stripe_pixels(&img.grey)?;
        let surface = Plane::new(n_s, d_s + h)
            .ok_or_else(|| LaserError::Invalid("the pose's work surface is degenerate".into()))?;
        let mut points = 0;
        for px in &found.points {
            let Some(ray) = camera.undistort(Point2::new(px[0], px[1])) else {
                continue;
            };
            let dir = tool.nc.r * Vector3::new(ray.x, ray.y, 1.0);
            if let Ok(p) = intersect(&origin, &dir, &surface) {
                all.push(p);
                owner.push(i);
                points += 1;
            }
        }
        let reason = (points < MIN_POINTS).then(|| {
            let why = found
                .warnings
                .first()
                .map_or_else(String::new, |w| format!(" ({}: {})", w.0, w.1));
            format!("only {points} stripe points{why}; the line must cross the image clearly")
        });
        if reason.is_some() {
            // Too little of a line to trust: its points stay out of the fit.
            while owner.last() == Some(&i) {
                owner.pop();
                all.pop();
            }
        }
        reports.push(LaserImageReport {
            file: img.file.clone(),
            sha256: img.sha256.clone(),
            board_file: None,
            raise_mm: Some(h),
            offset_mm: None,
            points,
            used: 0,
            residual_mm: None,
            reason,
            board_outline_px: None,
            line_px: None,
            line_source: None,
        });
    }
    let heights: Vec<f64> = reports
        .iter()
        .filter(|r| r.reason.is_none())
        .filter_map(|r| r.raise_mm)
        .collect();
    let distinct = distinct_heights(&heights);
    if distinct < 2 {
        return Err(LaserError::Degenerate(format!(
            "the usable images show the line at {distinct} tool height(s); a plane needs at least two different offsets (better three or more, a few mm apart)"
        )));
    }
    let fit = fit_robust(&all, INLIER_MM, MIN_SPREAD_MM).map_err(|e| match e {
        PlaneFitError::Collinear { .. } => LaserError::Degenerate(format!(
            "{e}: the offsets are too close together for this camera; raise the tool further between images"
        )),
        e => LaserError::Degenerate(e.to_string()),
    })?;
    let (plane, _) = oriented(fit.plane, &n_s);
    per_image_residuals(&mut reports, &owner, &all, &fit.inliers, &plane);
    let used = fit.inliers.iter().filter(|&&f| f).count();
    let outliers = all.len() - used;
    if outliers * 10 > all.len() {
        warnings.push(Warning::new(
            "stray_light",
            format!("{outliers} of {} stripe points were off the plane and left out; check for reflections or arc light", all.len()),
        ));
    }
    if distinct < 3 {
        warnings.push(Warning::new(
            "few_heights",
            "only two tool heights: the fit cannot show whether the points really lie on a plane; add a third",
        ));
    }
    // The same plane in the camera frame (it rides with the camera), then back into the nozzle
    // frame through the pose: one path for both methods.
    let to_camera = tool.nc.inverse();
    let kept_c: Vec<Vector3<f64>> = all
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, &k)| k)
        .map(|(p, _)| to_camera.apply(p))
        .collect();
    let mut result = camera_frame_plane(
        plane.moved(&to_camera),
        &moved_covariance(&fit.covariance, &to_camera),
        fit.rms,
        &kept_c,
        outliers,
        LaserPlaneMethod::Offsets,
        reports,
    );
    result.warnings = warnings;
    in_nozzle(model, result)
}

/// The composed transforms of the model's pose (a light plane lives in the nozzle frame).
fn posed_tool(model: &Model) -> Result<weldvision_geometry::ToolPose, LaserError> {
    let pose = model
        .pose
        .as_ref()
        .ok_or_else(|| PoseError::NoPose(model.id.clone()))?;
    Ok(tool_pose_of(pose).map_err(PoseError::Invalid)?)
}

/// The plane with its normal oriented like the work surface's `n_s` (so n and d read the same
/// every time), and its elevation: the acute angle between the two planes, degrees.
fn oriented(plane: Plane, n_s: &Vector3<f64>) -> (Plane, f64) {
    let plane = if plane.n.dot(n_s) < 0.0 {
        Plane {
            n: -plane.n,
            d: -plane.d,
        }
    } else {
        plane
    };
    let between = plane.n.angle(n_s).to_degrees();
    (plane, between.min(180.0 - between))
}

/// Each image's points kept by the fit and their RMS distance to `plane`.
fn per_image_residuals(
    reports: &mut [LaserImageReport],
    owner: &[usize],
    points: &[Vector3<f64>],
    inliers: &[bool],
    plane: &Plane,
) {
    for (i, r) in reports.iter_mut().enumerate() {
        let mine: Vec<f64> = owner
            .iter()
            .zip(points)
            .zip(inliers)
            .filter(|((&o, _), &inl)| o == i && inl)
            .map(|((_, p), _)| plane.distance(p))
            .collect();
        r.used = mine.len();
        if !mine.is_empty() {
            let n = mine.len() as f64;
            r.offset_mm = Some(mine.iter().sum::<f64>() / n);
            r.residual_mm = Some((mine.iter().map(|d| d * d).sum::<f64>() / n).sqrt());
        }
    }
}

/// Heights more than 0.1 mm apart.
fn distinct_heights(h: &[f64]) -> usize {
    let mut v = h.to_vec();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() < 0.1);
    v.len()
}

/// A plane's (n, d) covariance as the API shows it.
fn plane_covariance_api(c: &Matrix4<f64>) -> weldvision_api::Covariance {
    let m = nalgebra::DMatrix::from_fn(4, 4, |r, k| c[(r, k)]);
    let names: Vec<String> = ["nx", "ny", "nz", "d"].map(String::from).to_vec();
    crate::convert::covariance_to_api(&names, &m)
}

/// The (n, d) covariance of a plane moved by `by` (x' = R·x + t: n' = R·n, d' = d + n'·t).
fn moved_covariance(c: &Matrix4<f64>, by: &Rigid) -> Matrix4<f64> {
    let mut j = Matrix4::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&by.r);
    let row = by.t.transpose() * by.r;
    for k in 0..3 {
        j[(3, k)] = row[k];
    }
    j[(3, 3)] = 1.0;
    j * c * j.transpose()
}

/// The standard uncertainty of a plane's normal direction (RMS angle, degrees) and offset (mm)
/// from its (n, d) covariance.
fn uncertainty(c: &Matrix4<f64>) -> PlaneUncertainty {
    let nn = c.fixed_view::<3, 3>(0, 0);
    PlaneUncertainty {
        angle_deg: nn.trace().max(0.0).sqrt().to_degrees(),
        d_mm: c[(3, 3)].max(0.0).sqrt(),
    }
}

/// A light plane found in the camera frame, as the API shows it before the model has a pose:
/// `n_c`, `d_c`, their covariance and `u`, the median angle between the rays to the used
/// `points_c` (camera frame) and the plane; `n`, `d`, `elevation_deg` `null` until
/// [`in_nozzle`].
pub(crate) fn camera_frame_plane(
    plane: Plane,
    covariance: &Matrix4<f64>,
    rms: f64,
    points_c: &[Vector3<f64>],
    outliers: usize,
    method: LaserPlaneMethod,
    per_image: Vec<LaserImageReport>,
) -> LaserPlane {
    let plane = away_from_camera(plane);
    LaserPlane {
        n: None,
        d: None,
        n_c: [plane.n.x, plane.n.y, plane.n.z],
        d_c: plane.d,
        u: Some(uncertainty(covariance)),
        rms_mm: rms,
        points: points_c.len(),
        outliers,
        elevation_deg: None,
        ray_angle_deg: median_ray_angle(&plane, points_c),
        method,
        covariance: None,
        covariance_c: Some(plane_covariance_api(covariance)),
        per_image,
        warnings: Vec::new(),
    }
}

/// A camera-frame plane turned so its normal points away from the camera (d ≥ 0): the one
/// orientation both methods answer in.
pub(crate) fn away_from_camera(plane: Plane) -> Plane {
    if plane.d < 0.0 {
        Plane {
            n: -plane.n,
            d: -plane.d,
        }
    } else {
        plane
    }
}

/// The median angle between the camera's rays to `points` (camera frame) and `plane`, degrees.
fn median_ray_angle(plane: &Plane, points: &[Vector3<f64>]) -> Option<f64> {
    let mut a: Vec<f64> = points
        .iter()
        .filter(|p| p.norm() > 0.0)
        .map(|p| {
            plane
                .n
                .dot(&p.normalize())
                .abs()
                .min(1.0)
                .asin()
                .to_degrees()
        })
        .collect();
    a.sort_by(f64::total_cmp);
    a.get(a.len() / 2).copied()
}

/// The plane in the nozzle frame through the model's pose: `n`, `d`, `elevation_deg` and the
/// nozzle-frame covariance from `n_c`, `d_c` (a plane stored before the pose is carried into
/// the nozzle frame when the pose is set). A model without a pose gives the plane unchanged
/// with `n`, `d` `null`.
pub fn in_nozzle(model: &Model, mut plane: LaserPlane) -> Result<LaserPlane, LaserError> {
    let Some(pose) = model.pose.as_ref() else {
        plane.n = None;
        plane.d = None;
        plane.elevation_deg = None;
        plane.covariance = None;
        return Ok(plane);
    };
    let tool = tool_pose_of(pose).map_err(PoseError::Invalid)?;
    let camera_plane = Plane::new(Vector3::from(plane.n_c), plane.d_c).ok_or_else(|| {
        LaserError::Invalid(
            "the stored light plane has no camera-frame normal; calibrate it again".into(),
        )
    })?;
    let (n_s, _) = tool.work_plane_in_nozzle();
    let (moved, elevation_deg) = oriented(camera_plane.moved(&tool.nc), &n_s);
    plane.n = Some([moved.n.x, moved.n.y, moved.n.z]);
    plane.d = Some(moved.d);
    plane.elevation_deg = Some(elevation_deg);
    plane.covariance = plane
        .covariance_c
        .as_ref()
        .and_then(crate::convert::covariance_from_api)
        .filter(|c| c.nrows() == 4)
        .map(|c| {
            let c4 = Matrix4::from_fn(|r, k| c[(r, k)]);
            // The orientation flip (n, d) → (−n, −d) leaves the covariance as it is.
            plane_covariance_api(&moved_covariance(&c4, &tool.nc))
        });
    Ok(plane)
}

/// The light plane in the camera frame, whichever way it was stored: `n_c`, `d_c`, or (a plane
/// stored before they existed) `n`, `d` carried back through the model's pose.
pub fn camera_plane(model: &Model, plane: &LaserPlane) -> Option<Plane> {
    if plane.n_c.iter().any(|v| *v != 0.0) {
        return Plane::new(Vector3::from(plane.n_c), plane.d_c);
    }
    let tool = tool_pose_of(model.pose.as_ref()?).ok()?;
    Plane::new(Vector3::from(plane.n?), plane.d?).map(|p| p.moved(&tool.nc.inverse()))
}

/// Sets the model's pose and carries its light plane (if any) into the new nozzle frame: the
/// plane rides with the camera, so its camera-frame `n_c`, `d_c` stay and `n`, `d` follow the
/// pose. A plane stored before `n_c` existed is first taken back into the camera frame through
/// the old pose.
pub fn set_pose(model: &mut Model, pose: weldvision_api::Pose) {
    let plane = model.laser_plane.take().map(|mut lp| {
        if lp.n_c.iter().all(|v| *v == 0.0) {
            if let Some(c) = camera_plane(model, &lp) {
                lp.n_c = [c.n.x, c.n.y, c.n.z];
                lp.d_c = c.d;
            }
        }
        lp
    });
    model.pose = Some(pose);
    model.laser_plane = plane.map(|lp| in_nozzle(model, lp.clone()).unwrap_or(lp));
}
