//! Calibration as a product operation: the vision solve turned into an API model, once, for both
//! the HTTP route and the offline CLI. Owns that conversion; stores nothing itself.

use weldvision_api::{
    CalibrationOptions, Coverage, ImageSize, ImportModel, IntrinsicsStd, Model, ModelSource,
    Pattern, ViewReport, ViewStatus, Warning,
};

use crate::tool_pose::{pose_from_external, PoseError};
use crate::uncertainty;
use weldvision_vision::calibrate::{calibrate, CalibInput, Calibration};
use weldvision_vision::decode::DecodeLimits;
use weldvision_vision::VisionError;

/// One image as received: its file name and bytes.
pub struct Upload {
    /// The file name as sent.
    pub file: String,
    /// The image file's bytes as sent (still encoded).
    pub bytes: Vec<u8>,
}

/// Who a new model is and when it was made. The caller gives them: ids and clocks belong to the
/// binary, not to the measuring library.
#[derive(Debug, Clone)]
pub struct ModelStamp {
    /// The new model's id.
    pub id: String,
    /// The model's name; `None` names it after its image size.
    pub name: Option<String>,
    /// RFC 3339, UTC.
    pub created_at: String,
}

impl ModelStamp {
    /// A stamp with a fixed id and time, for callers that compare models by content (tests,
    /// benchmarks), never for a model that is stored.
    pub fn fixed(id: &str) -> Self {
        Self {
            id: id.into(),
            name: None,
            created_at: "2026-01-01T00:00:00Z".into(),
        }
    }
}

/// A calibration's two faces: the API model (revision 1) and the solve it came from (views,
/// poses, detections), which a debug recording draws.
pub struct Calibrated {
    /// The API model, revision 1.
    pub model: Model,
    /// The vision solve the model was made from.
    pub solve: Calibration,
}

/// A calibration made elsewhere (the body of `POST /v1/models`: `K`, `dist`, `image_size`, and a
/// pose on the tool if known) as revision 1 of a new model stamped with `stamp`, named
/// `stamp.name` (trimmed) or after its image size. The numbers are checked first; the message
/// says what to change.
pub fn imported_model(body: ImportModel, stamp: ModelStamp) -> Result<Model, PoseError> {
    body.validate().map_err(PoseError::Invalid)?;
    let pose = body.pose.map(pose_from_external).transpose()?;
    let size = body.image_size;
    let name = stamp
        .name
        .map(|n| n.trim().to_string())
        .filter(|n| !n.is_empty())
        .unwrap_or_else(|| format!("imported camera {size}"));
    Ok(Model {
        rms_px: body.rms_px,
        pose,
        ..Model::new(
            stamp.id,
            name,
            stamp.created_at,
            ModelSource::Imported,
            size,
            body.k,
            body.dist,
        )
    })
}

/// Runs the calibration and returns revision 1 of a new model stamped with `stamp`. Puts
/// `uploads` in the natural order of their file names first (`2.jpg` before `10.jpg`, equal
/// names as sent): the model's views are listed in that order, each with its file name.
pub fn calibrate_model(
    uploads: &mut [Upload],
    pattern: &Pattern,
    options: &CalibrationOptions,
    limits: &DecodeLimits,
    stamp: ModelStamp,
) -> Result<Calibrated, VisionError> {
    crate::natural_order::sort_by_name(uploads, |u| &u.file);
    let uploads = &*uploads;
    let inputs: Vec<CalibInput> = uploads
        .iter()
        .map(|u| CalibInput {
            file: &u.file,
            bytes: &u.bytes,
        })
        .collect();
    let solve = calibrate(&inputs, pattern, options, limits)?;
    let model = to_model(&solve, uploads, pattern, options, stamp);
    Ok(Calibrated { model, solve })
}

/// The median distance (camera z, mm) of the used views' pattern centres.
fn median_view_distance(cal: &Calibration) -> f64 {
    let mut z: Vec<f64> = cal
        .views
        .iter()
        .filter(|v| v.used)
        .filter_map(|v| {
            let pose = v.pose?;
            let n = v.object_points.len().max(1) as f64;
            let c = v
                .object_points
                .iter()
                .fold(nalgebra::Vector3::zeros(), |acc, o| {
                    acc + nalgebra::Vector3::from(*o)
                })
                / n;
            Some(pose.apply(&c).z)
        })
        .collect();
    z.sort_by(f64::total_cmp);
    z.get(z.len() / 2).copied().unwrap_or(1.0)
}

fn matrix_rows(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ]
}

fn to_model(
    cal: &Calibration,
    uploads: &[Upload],
    pattern: &Pattern,
    options: &CalibrationOptions,
    stamp: ModelStamp,
) -> Model {
    let camera = weldvision_geometry::CameraModel::new(cal.k, &cal.dist);
    let per_view = cal
        .views
        .iter()
        .zip(uploads)
        .map(|(v, u)| ViewReport {
            file: v.file.clone(),
            sha256: weldvision_api::sha256_hex(&u.bytes),
            status: if v.used {
                ViewStatus::Used
            } else {
                ViewStatus::Rejected
            },
            reason: v.reason.clone(),
            error_px: v.error_px,
            points: v.points,
            detector: v.detector.map(str::to_string),
            tilt_deg: v.pose.map(|p| p.tilt_deg()),
            corners_px: v.image_points.iter().map(|p| [p.x, p.y]).collect(),
            reprojected_px: v
                .pose
                .map(|pose| {
                    v.object_points
                        .iter()
                        .filter_map(|o| {
                            camera
                                .project(&pose.apply(&nalgebra::Vector3::new(o[0], o[1], o[2])))
                                .map(|q| [q.x, q.y])
                        })
                        .collect()
                })
                .unwrap_or_default(),
        })
        .collect();
    let std = (cal.std.len() >= 4).then(|| IntrinsicsStd {
        fx: cal.std[0],
        fy: cal.std[1],
        cx: cal.std[2],
        cy: cal.std[3],
        dist: cal.std[4..].to_vec(),
    });
    let ImageSize { width, height } = cal.image_size;
    let mut warnings: Vec<Warning> = cal
        .warnings
        .iter()
        .map(|n| Warning::new(n.code, n.message.clone()))
        .collect();
    let projection_u_px = cal.covariance.as_ref().map(|c| {
        let map = uncertainty::calibration_map(c, cal.image_size, median_view_distance(cal));
        warnings.extend(uncertainty::poorly_constrained(&map));
        map
    });
    let name = stamp
        .name
        .unwrap_or_else(|| format!("camera {width}×{height}"));
    Model {
        rms_px: Some(cal.rms_px),
        per_view,
        std,
        covariance: cal.covariance.as_ref().map(|c| {
            crate::convert::covariance_to_api(
                &uncertainty::intrinsic_names(cal.dist.len()),
                &c.intrinsics,
            )
        }),
        projection_u_px,
        coverage: Some(Coverage {
            fraction: cal.coverage.fraction(),
            cols: cal.coverage.cols,
            rows: cal.coverage.rows,
            counts: cal.coverage.counts.clone(),
        }),
        warnings,
        origin_ambiguous: cal.origin_ambiguous,
        pattern: Some(pattern.clone()),
        options: Some(options.clone()),
        ..Model::new(
            stamp.id,
            name,
            stamp.created_at,
            ModelSource::Calibrated,
            cal.image_size,
            matrix_rows(&cal.k),
            cal.dist.clone(),
        )
    }
}
