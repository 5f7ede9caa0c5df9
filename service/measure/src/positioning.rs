//! Robot positioning as a product operation (laser-ranging paper): teaching the scale from an
//! image of marks, and each frame's target turned into robot coordinates (eq. 19 or ray ∩ face).
//! Owns the steps between images, geometry and the API types; stores nothing, knows no HTTP.

use nalgebra::{Isometry3, Matrix3, Point2, Translation3, UnitQuaternion, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use weldvision_api::{
    FacePose, FrameHeader, MarkReport, Model, PositionMeasurement, PositionPath, PositionRequest,
    Scale, ScaleSpread, TargetChoice, Warning,
};

use crate::convert::camera_of;
use weldvision_geometry::position::{self, AxisSign, FaceOrigin, ScaleModel};
use weldvision_geometry::scale::{self, Handedness};
use weldvision_geometry::{CameraModel, Rigid};
use weldvision_vision::detection::Detection;
use weldvision_vision::marks::{self, Blob};
use weldvision_vision::VisionError;

/// Why a scale cannot be taught or a position not set up.
#[derive(Debug, thiserror::Error)]
pub enum PositioningError {
    /// The request's numbers cannot be used (range, origin, marks, distances); the message says
    /// what to send.
    #[error("{0}")]
    Invalid(String),
    /// The image shows no marks at all.
    #[error("{0}")]
    MarksNotFound(String),
    /// Blobs were found but they do not make the given layout.
    #[error("{0}")]
    Unmatched(String),
    /// A vision step (OpenCV, the blob search) failed on the image.
    #[error(transparent)]
    Vision(#[from] VisionError),
}

/// Matching radius, as a fraction of the smallest spacing between two marks.
const MATCH_TOLERANCE: f64 = 0.25;
/// Above this tilt of the face the scale path is warned about (eq. 19 assumes a square view).
const SQUARE_TILT_DEG: f64 = 1.0;

/// The ideal (undistorted) pixel of a raw one.
fn ideal(camera: &CameraModel, px: [f64; 2]) -> Option<[f64; 2]> {
    let n = camera.undistort(Point2::new(px[0], px[1]))?;
    Some([
        camera.fx() * n.x + camera.cx(),
        camera.fy() * n.y + camera.cy(),
    ])
}

/// Teaches the scale from one image of the marks at the working distance (paper section 3,
/// steps [1]–[4]): blobs → centroids → which blob is which mark → F over pairs (eq. 13) and by
/// a similarity fit; with four or more marks not on one line, the face's pose as well.
pub fn teach(
    model: &Model,
    grey: &Mat,
    marks_mm: &[[f64; 2]],
    range_mm: f64,
    origin_robot_mm: [f64; 3],
) -> Result<Scale, PositioningError> {
    check_teaching(range_mm, &origin_robot_mm)?;
    if marks_mm.len() < 2 {
        return Err(PositioningError::Invalid(format!(
            "marks holds {} mark(s); give the world [x, y] in mm of at least 2 (better 4 or more, not on one line)",
            marks_mm.len()
        )));
    }
    if marks_mm
        .iter()
        .flatten()
        .chain(&origin_robot_mm)
        .any(|v| !v.is_finite())
    {
        return Err(PositioningError::Invalid(
            "marks and origin must be finite numbers (mm)".into(),
        ));
    }
    let camera = camera_of(model);
    let blobs = mark_blobs(&camera, grey)?;
    let ideal_px: Vec<[f64; 2]> = blobs.iter().map(|b| b.1).collect();
    let assignment = scale::match_marks(&ideal_px, marks_mm, MATCH_TOLERANCE).map_err(|e| {
        PositioningError::Unmatched(format!(
            "the {} blobs found do not make the given marks: {e}; check the marks' order and units (mark 0 is the origin, mm, y along the image's down direction)",
            ideal_px.len()
        ))
    })?;
    let px: Vec<[f64; 2]> = assignment.iter().map(|&i| ideal_px[i]).collect();
    let fit = scale::fit_scale(&px, marks_mm)
        .map_err(|e| PositioningError::Unmatched(format!("the marks cannot fix a scale: {e}")))?;
    let mut warnings = Vec::new();
    let face_pose = face_pose(&camera, &assignment, &blobs, marks_mm);
    if let Some(p) = &face_pose {
        if p.tilt_deg > SQUARE_TILT_DEG {
            warnings.push(Warning::new(
                "face_tilted",
                format!(
                    "the face is tilted {:.1}° from square; positions take the ray ∩ face-plane path, eq. 19 alone would be off",
                    p.tilt_deg
                ),
            ));
        }
    } else {
        warnings.push(Warning::new(
            "no_face_pose",
            "fewer than 4 marks, or all on one line: positions use eq. 19 only, which assumes the face is square to the camera",
        ));
    }
    Ok(Scale {
        f_px_per_mm: fit.f_px_per_mm_pairs,
        f_spread: ScaleSpread {
            std: fit.f_spread.std,
            min: fit.f_spread.min,
            max: fit.f_spread.max,
        },
        f_lsq_px_per_mm: fit.f_lsq,
        rotation_deg: fit.rotation_deg,
        range_mm,
        origin_px: fit.mark0_px,
        origin_robot_mm,
        principal_px: [camera.cx(), camera.cy()],
        marks: assignment
            .iter()
            .enumerate()
            .map(|(m, &i)| MarkReport {
                index: m,
                world_mm: Some(marks_mm[m]),
                pixel: blobs[i].0.centroid,
                residual_mm: fit.residuals_mm.get(m).copied().unwrap_or(f64::NAN),
            })
            .collect(),
        rms_mm: fit.rms_mm,
        face_pose,
        warnings,
    })
}

/// The dark blobs of a teaching image with their ideal pixels; none at all is an error.
fn mark_blobs(camera: &CameraModel, grey: &Mat) -> Result<Vec<(Blob, [f64; 2])>, PositioningError> {
    let found = marks::find_blobs(grey)?;
    if found.blobs.is_empty() {
        return Err(PositioningError::MarksNotFound(format!(
            "no dark marks were found on a bright face (Otsu threshold {:.0}); image the marks square to the camera, in focus and inside the frame",
            found.threshold
        )));
    }
    Ok(found
        .blobs
        .iter()
        .filter_map(|b| ideal(camera, b.centroid).map(|p| (*b, p)))
        .collect())
}

fn check_teaching(range_mm: f64, origin_robot_mm: &[f64; 3]) -> Result<(), PositioningError> {
    if !(range_mm.is_finite() && range_mm > 0.0) {
        return Err(PositioningError::Invalid(format!(
            "range_mm must be the laser's distance to the face, a positive number of mm (got {range_mm})"
        )));
    }
    if origin_robot_mm.iter().any(|v| !v.is_finite()) {
        return Err(PositioningError::Invalid(
            "origin must be three finite numbers (robot x, y, z of mark 0, mm)".into(),
        ));
    }
    Ok(())
}

/// Teaches the scale from marks known only by their pair distances (the paper's D_mn, eq. 13):
/// the blobs are ordered so their pixel distances agree with the given ones, F is the mean
/// ratio; no rotation (the paper's square camera) and no face pose.
pub fn teach_from_distances(
    model: &Model,
    grey: &Mat,
    pairs: &[(usize, usize, f64)],
    range_mm: f64,
    origin_robot_mm: [f64; 3],
) -> Result<Scale, PositioningError> {
    check_teaching(range_mm, &origin_robot_mm)?;
    if let Some((a, b, d)) = pairs
        .iter()
        .find(|(a, b, d)| a == b || !(d.is_finite() && *d > 0.0))
    {
        return Err(PositioningError::Invalid(format!(
            "distance [{a}, {b}, {d}] is not a distance between two different marks (mm > 0)"
        )));
    }
    let camera = camera_of(model);
    let blobs = mark_blobs(&camera, grey)?;
    let ideal_px: Vec<[f64; 2]> = blobs.iter().map(|b| b.1).collect();
    let order = scale::match_by_distances(&ideal_px, pairs).map_err(|e| {
        PositioningError::Unmatched(format!(
            "the {} blobs found do not fit the given distances: {e}; the image must show exactly the marks named in distances, and the layout must tell mark 0 apart",
            ideal_px.len()
        ))
    })?;
    let px: Vec<[f64; 2]> = order.iter().map(|&i| ideal_px[i]).collect();
    let fit = scale::fit_scale_from_distances(&px, pairs)
        .map_err(|e| PositioningError::Unmatched(format!("the marks cannot fix a scale: {e}")))?;
    let f = fit.f_px_per_mm;
    let residual = |m: usize| {
        let errs: Vec<f64> = pairs
            .iter()
            .filter(|p| p.0 == m || p.1 == m)
            .map(|&(a, b, d)| ((px[a][0] - px[b][0]).hypot(px[a][1] - px[b][1]) / f - d).abs())
            .collect();
        errs.iter().sum::<f64>() / errs.len().max(1) as f64
    };
    let marks: Vec<MarkReport> = order
        .iter()
        .enumerate()
        .map(|(m, &i)| MarkReport {
            index: m,
            world_mm: None,
            pixel: blobs[i].0.centroid,
            residual_mm: residual(m),
        })
        .collect();
    let rms_mm = (marks.iter().map(|m| m.residual_mm.powi(2)).sum::<f64>()
        / marks.len().max(1) as f64)
        .sqrt();
    Ok(Scale {
        f_px_per_mm: f,
        f_spread: ScaleSpread {
            std: fit.spread.std,
            min: fit.spread.min,
            max: fit.spread.max,
        },
        f_lsq_px_per_mm: f,
        rotation_deg: 0.0,
        range_mm,
        origin_px: px[0],
        origin_robot_mm,
        principal_px: [camera.cx(), camera.cy()],
        marks,
        rms_mm,
        face_pose: None,
        warnings: vec![Warning::new(
            "distances_only",
            "marks known by their distances only: the image axes are taken as the robot's (rotation 0) and the face as square to the camera, as in the paper's eq. 19",
        )],
    })
}

/// The face's pose from the matched marks (planar PnP through the real lens), when there are
/// four or more not on one line.
fn face_pose(
    camera: &CameraModel,
    assignment: &[usize],
    blobs: &[(Blob, [f64; 2])],
    marks_mm: &[[f64; 2]],
) -> Option<FacePose> {
    if marks_mm.len() < 4 || collinear(marks_mm) {
        return None;
    }
    let det = Detection {
        image_points: assignment
            .iter()
            .map(|&i| Point2::new(blobs[i].0.centroid[0], blobs[i].0.centroid[1]))
            .collect(),
        object_points: marks_mm.iter().map(|m| [m[0], m[1], 0.0]).collect(),
        detector: "marks",
        origin_ambiguous: false,
    };
    let pose = weldvision_vision::pose::solve_grid_pose_both(&det, camera).ok()?;
    let normal = pose.pose.r * Vector3::z();
    let rows = |m: &Matrix3<f64>| [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    Some(FacePose {
        R_fc: rows(&pose.pose.r),
        t_fc: [pose.pose.t.x, pose.pose.t.y, pose.pose.t.z],
        tilt_deg: normal.z.abs().min(1.0).acos().to_degrees(),
        rms_px: pose.rms_px,
    })
}

/// True when every mark lies within 1 % of the layout's size of the line through the two
/// furthest apart.
fn collinear(marks: &[[f64; 2]]) -> bool {
    let mut best = (0.0, 0, 0);
    for i in 0..marks.len() {
        for j in i + 1..marks.len() {
            let d = (marks[i][0] - marks[j][0]).hypot(marks[i][1] - marks[j][1]);
            if d > best.0 {
                best = (d, i, j);
            }
        }
    }
    let (len, a, b) = best;
    if len <= 0.0 {
        return true;
    }
    let (ax, ay) = (marks[a][0], marks[a][1]);
    let (dx, dy) = ((marks[b][0] - ax) / len, (marks[b][1] - ay) / len);
    marks
        .iter()
        .all(|m| ((m[0] - ax) * dy - (m[1] - ay) * dx).abs() < 0.01 * len)
}

/// What a debug view draws of one frame's positioning.
#[derive(Debug, Clone, Default)]
pub struct PositionTrace {
    /// Every blob's centroid, raw pixels.
    pub blobs: Vec<[f64; 2]>,
    /// The chosen target, raw pixels.
    pub target: Option<[f64; 2]>,
}

/// A model's scale (and face pose) ready for frames.
pub struct PositionGauge {
    camera: CameraModel,
    scale: ScaleModel,
    face: Option<(Isometry3<f64>, FaceOrigin)>,
    request: PositionRequest,
    template: Option<Mat>,
}

impl PositionGauge {
    /// Needs the model's scale; `template` is the decoded template image for `target: template`.
    pub fn new(
        model: &Model,
        request: PositionRequest,
        template: Option<Mat>,
    ) -> Result<Self, String> {
        let s = model.scale.as_ref().ok_or_else(|| {
            format!(
                "position needs a taught scale (this revision of model {} has none)",
                model.id
            )
        })?;
        if !request.z_mm.is_finite() {
            return Err("position.z_mm must be a finite number of mm".into());
        }
        if request.target == TargetChoice::Template && template.is_none() {
            return Err(
                "position.target is \"template\" but no position.template (base64 image) was sent"
                    .into(),
            );
        }
        let camera = camera_of(model);
        let scale = ScaleModel {
            f_px_per_mm: s.f_lsq_px_per_mm,
            range_mm: s.range_mm,
            laser_to_camera_mm: 0.0,
            principal_px: s.principal_px,
            origin_px: s.origin_px,
            origin_robot_mm: s.origin_robot_mm,
            rotation_deg: s.rotation_deg,
            handedness: Handedness::ImageLike,
            axis_signs: [AxisSign::Plus; 2],
        };
        let face = s.face_pose.as_ref().and_then(|p| {
            let r = Matrix3::from_fn(|i, j| p.R_fc[i][j]);
            let rot = UnitQuaternion::from_matrix(&r);
            let mark0 = s.marks.first()?.world_mm?;
            Some((
                Isometry3::from_parts(Translation3::new(p.t_fc[0], p.t_fc[1], p.t_fc[2]), rot),
                FaceOrigin {
                    mark0_face_mm: mark0,
                    origin_robot_mm: s.origin_robot_mm,
                    axis_signs: [AxisSign::Plus; 2],
                },
            ))
        });
        Ok(Self {
            camera,
            scale,
            face,
            request,
            template,
        })
    }

    /// The robot position of one frame's target; `None` with a warning when there is none.
    pub fn measure(
        &self,
        grey: &Mat,
        header: Option<&FrameHeader>,
        warnings: &mut Vec<Warning>,
    ) -> Result<(Option<PositionMeasurement>, PositionTrace), VisionError> {
        let mut trace = PositionTrace::default();
        let range = header.and_then(|h| h.range_mm);
        if let Some(r) = range {
            if !(r.is_finite() && r > 0.0) {
                warnings.push(Warning::new(
                    "invalid_range",
                    format!("range_mm {r} is not a distance; send the laser reading in mm (> 0) or leave it out"),
                ));
                return Ok((None, trace));
            }
        }
        let target = match self.request.target {
            TargetChoice::Template => {
                let Some(t) = &self.template else {
                    return Ok((None, trace));
                };
                let (at, score) = marks::match_template(grey, t)?;
                if score < 0.5 {
                    warnings.push(Warning::new(
                        "target_not_found",
                        format!("the template's best match scores {score:.2} (< 0.5): the target is not in view"),
                    ));
                    return Ok((None, trace));
                }
                at
            }
            choice => {
                let found = marks::find_blobs(grey)?;
                trace.blobs = found.blobs.iter().map(|b| b.centroid).collect();
                let centre = [
                    (grey.cols() as f64 - 1.0) / 2.0,
                    (grey.rows() as f64 - 1.0) / 2.0,
                ];
                let dist = |b: &Blob| (b.centroid[0] - centre[0]).hypot(b.centroid[1] - centre[1]);
                let chosen = match choice {
                    TargetChoice::NearestCentre => found
                        .blobs
                        .iter()
                        .min_by(|a, b| dist(a).total_cmp(&dist(b))),
                    _ => found.blobs.iter().max_by(|a, b| a.area.total_cmp(&b.area)),
                };
                let Some(b) = chosen else {
                    warnings.push(Warning::new(
                        "target_not_found",
                        "no dark target mark on a bright face in this frame",
                    ));
                    return Ok((None, trace));
                };
                b.centroid
            }
        };
        trace.target = Some(target);
        let Some(px) = ideal(&self.camera, target) else {
            warnings.push(Warning::new(
                "target_not_found",
                "the target's pixel cannot be undistorted through the model's lens",
            ));
            return Ok((None, trace));
        };
        let z = self.request.z_mm;
        let l0 = self.scale.range_mm;
        let mut camera_mm = None;
        let mapped = match &self.face {
            Some((pose, origin)) => {
                // The face plane moved along the camera's axis by the change in range.
                let shift = range.map_or(0.0, |r| r - l0);
                let moved = Translation3::new(0.0, 0.0, shift) * pose;
                let k = Matrix3::from_fn(|r, c| self.camera.k[(r, c)]);
                if let Ok([x, y]) = position::ray_to_face(&k, &moved, px) {
                    let p = moved.transform_point(&nalgebra::Point3::new(x, y, 0.0));
                    camera_mm = Some([p.x, p.y, p.z]);
                }
                position::ray_to_robot(&k, &moved, origin, px, z).map(|p| (p, PositionPath::Ray))
            }
            None => position::to_robot(&self.scale, px, range, z).map(|p| (p, PositionPath::Scale)),
        };
        match mapped {
            Ok((robot_mm, path)) => Ok((
                Some(PositionMeasurement {
                    robot_mm,
                    pixel: target,
                    path,
                    f_px_per_mm: self.scale.f_px_per_mm * l0 / range.unwrap_or(l0),
                    range_mm: range,
                    z_confirmed: header.and_then(|h| h.contact),
                    camera_mm,
                    base_mm: None,
                }),
                trace,
            )),
            Err(e) => {
                warnings.push(Warning::new(
                    "target_not_found",
                    format!("the target cannot be mapped to the robot: {e}"),
                ));
                Ok((None, trace))
            }
        }
    }
}

/// Face → camera of a stored face pose (for drawing).
pub fn face_rigid(p: &FacePose) -> Rigid {
    Rigid::new(
        Matrix3::from_fn(|i, j| p.R_fc[i][j]),
        Vector3::new(p.t_fc[0], p.t_fc[1], p.t_fc[2]),
    )
}
