//! Calibration as a product operation: the vision solve turned into an API model, once, for both
//! the HTTP route and the offline CLI. Owns that conversion; stores nothing itself.

use weldvision_api::{
    CalibrationOptions, Coverage, ImageSize, IntrinsicsStd, Model, ModelSource, Pattern,
    ViewReport, ViewStatus, Warning,
};

use crate::debug::calibration::calibration_job;
use crate::debug::Recording;
use crate::store::images::digest;
use crate::uncertainty;
use crate::vision::calibrate::{calibrate, CalibInput, Calibration};
use crate::vision::decode::DecodeLimits;
use crate::vision::VisionError;

/// One image as received: its file name and bytes.
pub struct Upload {
    pub file: String,
    pub bytes: Vec<u8>,
}

/// Now, as RFC 3339 UTC with millisecond precision.
pub fn now_rfc3339() -> String {
    let now = time::OffsetDateTime::now_utc();
    let now = now
        .replace_nanosecond(now.millisecond() as u32 * 1_000_000)
        .unwrap_or(now);
    now.format(&time::format_description::well_known::Rfc3339)
        .unwrap_or_else(|_| "1970-01-01T00:00:00Z".into())
}

/// A fresh opaque model id.
pub fn new_id() -> String {
    uuid::Uuid::new_v4().simple().to_string()
}

/// Runs the calibration and returns revision 1 of a new model named `name`. Puts `uploads` in
/// the natural order of their file names first (`2.jpg` before `10.jpg`, equal names as sent):
/// the model's views are listed in that order, each with its file name.
pub fn calibrate_model(
    uploads: &mut [Upload],
    pattern: &Pattern,
    options: &CalibrationOptions,
    limits: &DecodeLimits,
    name: Option<String>,
) -> Result<Model, VisionError> {
    calibrate_model_with(uploads, pattern, options, limits, name, None)
}

/// [`calibrate_model`], logging every view to `recording` when there is one.
pub fn calibrate_model_with(
    uploads: &mut [Upload],
    pattern: &Pattern,
    options: &CalibrationOptions,
    limits: &DecodeLimits,
    name: Option<String>,
    recording: Option<&Recording>,
) -> Result<Model, VisionError> {
    crate::natural_order::sort_by_name(uploads, |u| &u.file);
    let uploads = &*uploads;
    let inputs: Vec<CalibInput> = uploads
        .iter()
        .map(|u| CalibInput {
            file: &u.file,
            bytes: &u.bytes,
        })
        .collect();
    let cal = calibrate(&inputs, pattern, options, limits)?;
    let model = to_model(&cal, uploads, pattern, options, name);
    if let Some(rec) = recording {
        let images = uploads
            .iter()
            .map(|u| (u.file.clone(), u.bytes.clone()))
            .collect();
        rec.send(calibration_job(&model, &cal, images));
    }
    Ok(model)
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
    name: Option<String>,
) -> Model {
    let camera = crate::geometry::CameraModel::new(cal.k, &cal.dist);
    let per_view = cal
        .views
        .iter()
        .zip(uploads)
        .map(|(v, u)| ViewReport {
            file: v.file.clone(),
            sha256: digest(&u.bytes),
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
    Model {
        id: new_id(),
        name: name.unwrap_or_else(|| format!("camera {width}×{height}")),
        revision: 1,
        created_at: now_rfc3339(),
        source: ModelSource::Calibrated,
        image_size: cal.image_size,
        k: matrix_rows(&cal.k),
        dist: cal.dist.clone(),
        rms_px: Some(cal.rms_px),
        per_view,
        std,
        covariance: cal.covariance.as_ref().map(|c| {
            uncertainty::to_api(&uncertainty::intrinsic_names(cal.dist.len()), &c.intrinsics)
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
        pose: None,
        laser_plane: None,
        scale: None,
    }
}
