//! What a hand-eye calibration logs to Rerun, in the robot's base frame (mm): the flange at each
//! view, the camera there with its frustum (or the fixed camera), the grid where the solve puts
//! it, and each view's verdict. Owns these entity paths.
//!
//! `hand_eye/base` the base's axes, `hand_eye/flanges` every view's flange origin,
//! `hand_eye/grid` the grid's points (fixed in the base, or on the first view's flange),
//! on the `view` timeline `hand_eye/flange` (that view's flange axes) and `hand_eye/camera` (its
//! camera: transform and pinhole), `hand_eye/log` the verdicts and the summary.

use nalgebra::Vector3;
use rerun::{TextLog, TransformAxes3D};
use weldvision_api::{HandEye, HandEyeSetup, Model};
use weldvision_measure::hand_eye::HandEyeSolve;
use weldvision_vision::detection::grid_object_points;

use super::draw;
use super::Job;

/// The result and what the solve saw, as one recording job.
pub fn hand_eye_job(
    model: &Model,
    pattern: &weldvision_api::Pattern,
    he: &HandEye,
    solve: &HandEyeSolve,
) -> Job {
    let model = model.clone();
    let he = he.clone();
    let flanges = solve.flanges.clone();
    let (camera, object) = (solve.camera, solve.object);
    let grid: Vec<[f64; 3]> = grid_object_points(pattern);
    let square = pattern.square_mm;
    Box::new(move |rec| {
        rec.log_static(
            "hand_eye/base",
            &TransformAxes3D::new((square * 4.0) as f32),
        )?;
        let origins: Vec<[f64; 3]> = flanges.iter().map(|f| [f.t.x, f.t.y, f.t.z]).collect();
        rec.log_static(
            "hand_eye/flanges",
            &draw::points3(&origins).with_colors([draw::CYAN]),
        )?;
        // The grid: fixed in the base (eye-in-hand), or on the flange (shown on view 0's).
        let grid_in_base = match he.setup {
            HandEyeSetup::EyeInHand => object,
            HandEyeSetup::EyeToHand => flanges.first().map_or(object, |f| f.compose(&object)),
        };
        let points: Vec<[f64; 3]> = grid
            .iter()
            .map(|p| {
                let q = grid_in_base.apply(&Vector3::from(*p));
                [q.x, q.y, q.z]
            })
            .collect();
        rec.log_static(
            "hand_eye/grid",
            &draw::points3(&points)
                .with_colors([draw::YELLOW])
                .with_radii([(square * 0.08) as f32]),
        )?;
        for (i, (flange, view)) in flanges.iter().zip(&he.per_view).enumerate() {
            rec.set_time_sequence("view", i as i64);
            rec.log("hand_eye/flange", &draw::transform(&flange.r, &flange.t))?;
            let cam = match he.setup {
                HandEyeSetup::EyeInHand => flange.compose(&camera),
                HandEyeSetup::EyeToHand => camera,
            };
            rec.log("hand_eye/camera", &draw::transform(&cam.r, &cam.t))?;
            rec.log(
                "hand_eye/camera",
                &draw::pinhole(&model, (square * 3.0) as f32),
            )?;
            let verdict = match (&view.reason, view.used) {
                (_, true) => format!(
                    "{}: used, {:.3} px, {:.2} mm / {:.3}° from the others",
                    view.file,
                    view.rms_px.unwrap_or(f64::NAN),
                    view.t_mm.unwrap_or(f64::NAN),
                    view.r_deg.unwrap_or(f64::NAN)
                ),
                (Some(r), false) => format!("{}: left out: {r}", view.file),
                (None, false) => format!("{}: left out", view.file),
            };
            rec.log(
                "hand_eye/log",
                &TextLog::new(verdict).with_level(if view.used {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::WARN
                }),
            )?;
        }
        rec.log_static(
            "hand_eye/log",
            &TextLog::new(format!(
                "{:?}: rms {:.3} px, fixed object's scatter {:.2} mm / {:.3}°, u t {:?} mm, r {:?}°",
                he.setup, he.rms_px, he.consistency.t_rms_mm, he.consistency.r_rms_deg, he.u.t_mm, he.u.r_deg
            ))
            .with_level(rerun::TextLogLevel::INFO),
        )?;
        Ok(())
    })
}
