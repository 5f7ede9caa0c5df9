//! What a calibration logs to Rerun: on the `view` timeline each view's image, detected corners
//! (green used, red rejected), camera pose around the grid and error. Owns these entity paths.
//!
//! `calibration` is the grid frame (mm): `calibration/grid` the pattern's points,
//! `calibration/cameras` every used view's camera centre, `calibration/camera` (pose + pinhole
//! of the view on the timeline) with its `image` and `image/corners`, `calibration/error_px`
//! the per-view error series and `calibration/log` each view's verdict.

use rerun::{Scalars, TextLog};
use weldvision_api::Model;

use super::draw::{self, FrameImage};
use super::Job;
use weldvision_geometry::Rigid;
use weldvision_vision::calibrate::Calibration;
use weldvision_vision::detection::grid_object_points;

/// One view as the recording thread needs it.
struct View {
    file: String,
    bytes: Vec<u8>,
    used: bool,
    reason: Option<String>,
    error_px: Option<f64>,
    camera_in_grid: Option<Rigid>,
    corners: Vec<[f64; 2]>,
}

/// The whole calibration: the solved model and every view sent.
pub fn calibration_job(model: &Model, cal: &Calibration, images: Vec<(String, Vec<u8>)>) -> Job {
    let model = model.clone();
    let views: Vec<View> = cal
        .views
        .iter()
        .zip(images)
        .map(|(v, (file, bytes))| View {
            file,
            bytes,
            used: v.used,
            reason: v.reason.clone(),
            error_px: v.error_px,
            camera_in_grid: v.pose.map(|p| p.inverse()),
            corners: v.image_points.iter().map(|p| [p.x, p.y]).collect(),
        })
        .collect();
    Box::new(move |rec| {
        if let Some(pattern) = &model.pattern {
            rec.log_static(
                "calibration/grid",
                &draw::points3(&grid_object_points(pattern))
                    .with_colors([draw::YELLOW])
                    .with_radii([pattern.square_mm as f32 * 0.08]),
            )?;
        }
        let centres: Vec<[f64; 3]> = views
            .iter()
            .filter_map(|v| v.camera_in_grid.map(|c| [c.t.x, c.t.y, c.t.z]))
            .collect();
        rec.log_static(
            "calibration/cameras",
            &draw::points3(&centres).with_colors([draw::CYAN]),
        )?;
        rec.log_static(
            "calibration/log",
            &TextLog::new(format!(
                "model {}: rms {:.3} px over {} of {} views",
                model.id,
                model.rms_px.unwrap_or(f64::NAN),
                views.iter().filter(|v| v.used).count(),
                views.len()
            ))
            .with_level(rerun::TextLogLevel::INFO),
        )?;
        let plane = model
            .pattern
            .as_ref()
            .map_or(20.0, |p| p.square_mm * p.cols.max(p.rows) as f64);
        rec.log_static(
            "calibration/camera",
            &draw::pinhole(&model, (plane * 0.5) as f32),
        )?;
        for (i, v) in views.iter().enumerate() {
            rec.set_time_sequence("view", i as i64);
            match draw::frame_image(&v.bytes, None) {
                Some(FrameImage::Encoded(img)) => rec.log("calibration/camera/image", &img)?,
                Some(FrameImage::Raw(img)) => rec.log("calibration/camera/image", &img)?,
                None => {}
            }
            if let Some(c) = &v.camera_in_grid {
                rec.log("calibration/camera", &draw::transform(&c.r, &c.t))?;
            }
            rec.log(
                "calibration/camera/image/corners",
                &draw::points2(&v.corners)
                    .with_colors([if v.used { draw::GREEN } else { draw::RED }])
                    .with_radii([1.5]),
            )?;
            if let Some(e) = v.error_px {
                rec.log("calibration/error_px", &Scalars::new([e]))?;
            }
            let verdict = match (&v.reason, v.used) {
                (_, true) => format!(
                    "{}: used, error {:.3} px",
                    v.file,
                    v.error_px.unwrap_or(f64::NAN)
                ),
                (Some(r), false) => format!("{}: rejected: {r}", v.file),
                (None, false) => format!("{}: rejected", v.file),
            };
            rec.log(
                "calibration/log",
                &TextLog::new(verdict).with_level(if v.used {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::WARN
                }),
            )?;
        }
        Ok(())
    })
}
