//! The laser's light plane as a product operation (structured-light paper, with known tool raises
//! instead of a grid the band-pass camera cannot see): images of the line on the flat work surface
//! → stripe centres → undistorted rays → the surface shifted by each raise → a plane fitted in
//! the nozzle frame, with per-image residuals. Stores nothing.

use nalgebra::{Point2, Vector3};
use opencv::core::Mat;
use weldvision_api::{LaserImageReport, LaserPlane, LaserPlaneMethod, Model, Warning};

use crate::convert::{camera_of, tool_pose_of};
use crate::tool_pose::PoseError;
use weldvision_geometry::plane_fit::{fit_robust, PlaneFitError};
use weldvision_geometry::{intersect, Plane};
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
            offset_mm: Some(h),
            points,
            used: 0,
            residual_mm: None,
            reason,
        });
    }
    let heights: Vec<f64> = reports
        .iter()
        .filter(|r| r.reason.is_none())
        .filter_map(|r| r.offset_mm)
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
    let (plane, elevation_deg) = oriented(fit.plane, &n_s);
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
    Ok(LaserPlane {
        n: [plane.n.x, plane.n.y, plane.n.z],
        d: plane.d,
        rms_mm: fit.rms,
        points: used,
        outliers,
        elevation_deg,
        method: LaserPlaneMethod::Offsets,
        covariance: Some(plane_covariance_api(&fit.covariance)),
        per_image: reports,
        warnings,
    })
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
            .map(|((_, p), _)| plane.distance(p).powi(2))
            .collect();
        r.used = mine.len();
        if !mine.is_empty() {
            r.residual_mm = Some((mine.iter().sum::<f64>() / mine.len() as f64).sqrt());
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

/// One image of the laser line across the calibration grid (colour: the grid is found in the
/// red channel, where a green line nearly vanishes; the line is green minus red).
pub struct BoardImage {
    /// The image's file name.
    pub file: String,
    /// The SHA-256 of the image file's bytes, lower-case hex.
    pub sha256: String,
    /// BGR, 8-bit.
    pub color: Mat,
}

/// The light plane in the CAMERA frame from the classic board method: each image's grid pose
/// (solvePnP), its stripe centres inside the grid, their rays met with the board's plane; one
/// plane through all. With the model's pose the caller turns it into the nozzle frame.
pub fn plane_from_board(
    camera: &weldvision_geometry::CameraModel,
    pattern: &weldvision_api::Pattern,
    images: &[BoardImage],
) -> Result<
    (
        Plane,
        weldvision_geometry::plane_fit::PlaneFit,
        Vec<LaserImageReport>,
    ),
    LaserError,
> {
    use opencv::core::{self, Vector};
    use opencv::prelude::*;
    let mut all = Vec::new();
    let mut owner = Vec::new();
    let mut reports = Vec::new();
    for (i, img) in images.iter().enumerate() {
        let mut ch = Vector::<Mat>::new();
        core::split(&img.color, &mut ch).map_err(VisionError::from)?;
        if ch.len() < 3 {
            return Err(LaserError::Invalid(format!(
                "{} is not a colour image; the board method needs the grid in red and the line in green",
                img.file
            )));
        }
        let (green, red) = (
            ch.get(1).map_err(VisionError::from)?,
            ch.get(2).map_err(VisionError::from)?,
        );
        let mut report = LaserImageReport {
            file: img.file.clone(),
            sha256: img.sha256.clone(),
            offset_mm: None,
            points: 0,
            used: 0,
            residual_mm: None,
            reason: None,
        };
        let Some(det) = weldvision_vision::detect::detect(&red, pattern)? else {
            report.reason = Some("the grid was not found in the red channel".into());
            reports.push(report);
            continue;
        };
        let pose = weldvision_vision::pose::solve_grid_pose_both(&det, camera)?.pose;
        let mut line = Mat::default();
        core::subtract(&green, &red, &mut line, &core::no_array(), -1)
            .map_err(VisionError::from)?;
        let found = stripe_pixels(&line)?;
        // The board's plane in the camera frame, and the grid's outline in the image.
        let n = pose.r * Vector3::z();
        let board = Plane::new(n, n.dot(&pose.t))
            .ok_or_else(|| LaserError::Invalid("degenerate grid pose".into()))?;
        let (cols, rows) = (pattern.cols as usize, pattern.rows as usize);
        let at = |c: usize, r: usize| det.image_points.get(r * cols + c).copied();
        let quad: Vec<Point2<f64>> = [
            at(0, 0),
            at(cols - 1, 0),
            at(cols - 1, rows - 1),
            at(0, rows - 1),
        ]
        .into_iter()
        .flatten()
        .collect();
        for px in &found.points {
            let p = Point2::new(px[0], px[1]);
            if quad.len() != 4 || !inside(&quad, &p) {
                continue;
            }
            let Some(ray) = camera.undistort(p) else {
                continue;
            };
            if let Ok(x) = intersect(&Vector3::zeros(), &Vector3::new(ray.x, ray.y, 1.0), &board) {
                all.push(x);
                owner.push(i);
                report.points += 1;
            }
        }
        if report.points < MIN_POINTS {
            report.reason = Some(format!("only {} stripe points on the grid", report.points));
        }
        reports.push(report);
    }
    let poses = reports.iter().filter(|r| r.points >= MIN_POINTS).count();
    if poses < 2 {
        return Err(LaserError::Degenerate(format!(
            "{poses} image(s) show the line on the grid; the board method needs at least two board poses (better five or more)"
        )));
    }
    let fit =
        fit_robust(&all, 1.0, MIN_SPREAD_MM).map_err(|e| LaserError::Degenerate(e.to_string()))?;
    per_image_residuals(&mut reports, &owner, &all, &fit.inliers, &fit.plane);
    Ok((fit.plane, fit, reports))
}

/// Point in a convex quadrilateral (either winding).
fn inside(quad: &[Point2<f64>], p: &Point2<f64>) -> bool {
    let mut sign = 0.0;
    for i in 0..quad.len() {
        let (a, b) = (quad[i], quad[(i + 1) % quad.len()]);
        let cross = (b - a).perp(&(p - a));
        if cross.abs() < 1e-12 {
            continue;
        }
        if sign == 0.0 {
            sign = cross.signum();
        } else if cross.signum() != sign {
            return false;
        }
    }
    true
}

/// A plane's (n, d) covariance as the API shows it.
fn plane_covariance_api(c: &nalgebra::Matrix4<f64>) -> weldvision_api::Covariance {
    let m = nalgebra::DMatrix::from_fn(4, 4, |r, k| c[(r, k)]);
    let names: Vec<String> = ["nx", "ny", "nz", "d"].map(String::from).to_vec();
    crate::convert::covariance_to_api(&names, &m)
}

/// The (n, d) covariance of a plane moved by `by` (x' = R·x + t: n' = R·n, d' = d + n'·t).
fn moved_covariance(
    c: &nalgebra::Matrix4<f64>,
    by: &weldvision_geometry::Rigid,
) -> nalgebra::Matrix4<f64> {
    let mut j = nalgebra::Matrix4::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&by.r);
    let row = by.t.transpose() * by.r;
    for k in 0..3 {
        j[(3, k)] = row[k];
    }
    j[(3, 3)] = 1.0;
    j * c * j.transpose()
}

/// The board method as an API plane in the nozzle frame (the model needs its pose).
pub fn plane_from_board_images(
    model: &Model,
    pattern: &weldvision_api::Pattern,
    images: &[BoardImage],
) -> Result<LaserPlane, LaserError> {
    let tool = posed_tool(model)?;
    let camera = camera_of(model);
    let (plane_c, fit, per_image) = plane_from_board(&camera, pattern, images)?;
    let (n_s, _) = tool.work_plane_in_nozzle();
    let (plane, elevation_deg) = oriented(plane_c.moved(&tool.nc), &n_s);
    let used = fit.inliers.iter().filter(|&&f| f).count();
    Ok(LaserPlane {
        n: [plane.n.x, plane.n.y, plane.n.z],
        d: plane.d,
        rms_mm: fit.rms,
        points: used,
        outliers: fit.inliers.len() - used,
        elevation_deg,
        method: LaserPlaneMethod::Board,
        covariance: Some(plane_covariance_api(&moved_covariance(
            &fit.covariance,
            &tool.nc,
        ))),
        per_image,
        warnings: vec![],
    })
}
