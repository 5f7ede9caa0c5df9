//! What the board method logs to Rerun, in the camera frame (mm): each pose's board outline and
//! the line points the fit kept, the fitted light plane, and each pose's verdict. Owns these
//! entity paths.
//!
//! `light_plane/camera` the camera's axes at the origin, `light_plane/boards/poseK` board K's
//! outline, `light_plane/points/poseK` its line points, `light_plane/plane` the fitted plane over
//! the points' extent, `light_plane/log` one line per pose and the plane's summary.

use nalgebra::Vector3;
use rerun::{LineStrips3D, TextLog, TransformAxes3D};
use weldvision_api::LaserPlane;
use weldvision_measure::laser_board::{BoardPhotos, BoardSolve};

use super::draw;
use super::Job;

/// The board method's result and what it saw, as one recording job.
pub fn light_plane_job(plane: &LaserPlane, solve: &BoardSolve, photos: &[BoardPhotos]) -> Job {
    let files: Vec<String> = photos.iter().map(|p| p.file.clone()).collect();
    let plane = plane.clone();
    let outline = solve.outline_mm;
    let boards: Vec<Option<Vec<[f32; 3]>>> = solve
        .boards
        .iter()
        .map(|b| {
            b.map(|b| {
                (0..5)
                    .map(|k| {
                        let c = outline[k % 4];
                        let p = b.apply(&Vector3::new(c[0], c[1], 0.0));
                        [p.x as f32, p.y as f32, p.z as f32]
                    })
                    .collect()
            })
        })
        .collect();
    let points: Vec<Vec<[f64; 3]>> = solve
        .points
        .iter()
        .map(|pts| pts.iter().map(|p| [p.x, p.y, p.z]).collect())
        .collect();
    let quad = plane_quad(&solve.plane, &solve.points.concat());
    Box::new(move |rec| {
        rec.log_static("light_plane/camera", &TransformAxes3D::new(20.0))?;
        for (k, file) in files.iter().enumerate() {
            let path = format!("pose{k}");
            if let Some(Some(b)) = boards.get(k) {
                rec.log_static(
                    format!("light_plane/boards/{path}"),
                    &LineStrips3D::new([b.clone()]).with_colors([draw::GREY]),
                )?;
            }
            if let Some(pts) = points.get(k).filter(|p| !p.is_empty()) {
                rec.log_static(
                    format!("light_plane/points/{path}"),
                    &draw::points3(pts)
                        .with_colors([draw::GREEN])
                        .with_radii([0.3]),
                )?;
            }
            let report = plane.per_image.get(k);
            let verdict = match report.and_then(|r| r.reason.as_ref()) {
                Some(why) => format!("{file}: left out: {why}"),
                None => format!(
                    "{file}: {} points, offset {:.3} mm, rms {:.3} mm",
                    report.map_or(0, |r| r.used),
                    report.and_then(|r| r.offset_mm).unwrap_or(f64::NAN),
                    report.and_then(|r| r.residual_mm).unwrap_or(f64::NAN)
                ),
            };
            rec.log_static(
                "light_plane/log",
                &TextLog::new(verdict).with_level(if report.is_some_and(|r| r.reason.is_none()) {
                    rerun::TextLogLevel::INFO
                } else {
                    rerun::TextLogLevel::WARN
                }),
            )?;
        }
        if let Some(q) = &quad {
            rec.log_static(
                "light_plane/plane",
                &LineStrips3D::new([q.clone()]).with_colors([draw::RED]),
            )?;
        }
        let u = plane.u.map_or(String::new(), |u| {
            format!(", u {:.3}° / {:.3} mm", u.angle_deg, u.d_mm)
        });
        rec.log_static(
            "light_plane/log",
            &TextLog::new(format!(
                "light plane n_c {:?}, d_c {:.3} mm, rms {:.3} mm over {} points{u}",
                plane.n_c, plane.d_c, plane.rms_mm, plane.points
            ))
            .with_level(rerun::TextLogLevel::INFO),
        )?;
        Ok(())
    })
}

/// A square on `plane` around the points (their centroid, half their largest distance from it
/// on each side), closed.
fn plane_quad(
    plane: &weldvision_geometry::Plane,
    points: &[Vector3<f64>],
) -> Option<Vec<[f32; 3]>> {
    if points.is_empty() {
        return None;
    }
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p) / points.len() as f64;
    let c = c - plane.n * plane.distance(&c);
    let half = points.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
    Some(draw::square(&c, &plane.n, half))
}
