//! What a measuring stream logs to Rerun: the model's 3-D frames once at start, then on the `frame`
//! timeline every step of every frame. Owns a stream's entity paths; measures nothing.
//!
//! `world` is the nozzle frame (mm): `world/nozzle` axes, `world/grid` (the calibration grid
//! on the work surface, from the pose), `world/camera` (T_NC + the pinhole), its
//! `world/camera/image` (the raw frame) with the 2-D overlays under it (windows, candidate and
//! chosen lines, sub-pixel edge points coloured by edge, the edge curves through the measuring
//! sections, the sections, landmarks), `world/edge_points` (the edge points on the work
//! surface). `width/windows` is one mosaic of the step-3 filtered windows (top row) over their
//! step-5 edge maps (bottom row), edge 1 left; `width/profile` the local widths of the frame's
//! sections (a bar chart, mm or px); `width/mm`, `width/px` (mean, min, max, filtered),
//! `width/spread_mm` (min, max, filtered) and `width/confidence` the series, `depth/{max_depth_mm,max_height_mm}` and `position/robot_mm`
//! (x, y, z) too, the blobs and the target under `world/camera/image/{marks,target}`, `log` the
//! warnings and errors. (Each log call costs about
//! 20 µs of Rerun's time, so related things share an entity.)

use axum::body::Bytes;
use opencv::core::Mat;
use rerun::{Boxes2D, Scalars, TextLog, TransformAxes3D};
use weldvision_api::{Measurement, Model};

use super::draw::{self, FrameImage};
use super::Job;
use weldvision_measure::measurer::FrameTrace;
use weldvision_vision::detection::grid_object_points;

const CAMERA: &str = "world/camera";
const IMAGE: &str = "world/camera/image";

/// One measured frame, handed to the recording thread.
pub struct FrameRecord {
    pub seq: u64,
    /// The image as received (inside the envelope, if any).
    pub image: Bytes,
    /// The decoded frame, for formats Rerun does not decode itself (raw, BMP, TIFF).
    pub grey: Option<Mat>,
    pub trace: FrameTrace,
    pub measurement: Measurement,
}

/// The pinned model revision: camera, nozzle and grid frames in 3-D (static).
pub fn model_job(model: Model) -> Job {
    Box::new(move |rec| {
        rec.log_static("world/nozzle", &TransformAxes3D::new(5.0))?;
        let distance = model.pose.as_ref().map_or(50.0, |p| {
            (p.t_nc[0].powi(2) + p.t_nc[1].powi(2) + p.t_nc[2].powi(2)).sqrt()
        });
        rec.log_static(CAMERA, &draw::pinhole(&model, (distance * 0.25) as f32))?;
        if let Some(p) = &model.pose {
            let (r_nc, t_nc) = (draw::matrix(&p.R_nc), nalgebra::Vector3::from(p.t_nc));
            rec.log_static(CAMERA, &draw::transform(&r_nc, &t_nc))?;
            rec.log_static(CAMERA, &TransformAxes3D::new(5.0))?;
            // x_N = R_nc (R_cw x_W + t_cw) + t_nc.
            let r_cw = draw::matrix(&p.R_cw);
            let t_cw = nalgebra::Vector3::from(p.t_cw);
            rec.log_static(
                "world/grid",
                &draw::transform(&(r_nc * r_cw), &(r_nc * t_cw + t_nc)),
            )?;
            rec.log_static("world/grid", &TransformAxes3D::new(5.0))?;
            if let Some(pattern) = &model.pattern {
                rec.log_static(
                    "world/grid/corners",
                    &draw::points3(&grid_object_points(pattern))
                        .with_colors([draw::YELLOW])
                        .with_radii([0.05]),
                )?;
            }
        }
        if let Some((n, d)) = model
            .laser_plane
            .as_ref()
            .and_then(|lp| Some((lp.n?, lp.d?)))
        {
            rec.log_static(
                "world/light_plane",
                &rerun::LineStrips3D::new([draw::plane_outline(n, d, 15.0)])
                    .with_colors([draw::RED])
                    .with_radii([0.05]),
            )?;
        }
        rec.log_static(
            "log",
            &TextLog::new(format!(
                "model {} revision {} ({}×{}){}",
                model.id,
                model.revision,
                model.image_size.width,
                model.image_size.height,
                if model.pose.is_some() {
                    ""
                } else {
                    ", no pose: 2-D only"
                }
            ))
            .with_level(rerun::TextLogLevel::INFO),
        )?;
        Ok(())
    })
}

/// Every step of one frame.
pub fn frame_job(f: FrameRecord) -> Job {
    Box::new(move |rec| {
        rec.set_time_sequence("frame", f.seq as i64);
        match draw::frame_image(&f.image, f.grey.as_ref()) {
            Some(FrameImage::Encoded(img)) => rec.log(IMAGE, &img)?,
            Some(FrameImage::Raw(img)) => rec.log(IMAGE, &img)?,
            None => {}
        }
        if let Some(w) = &f.trace.width {
            let d = &w.debug;
            let (mins, sizes): (Vec<[f32; 2]>, Vec<[f32; 2]>) = d
                .windows
                .iter()
                .map(|b| {
                    (
                        [b[0] as f32 - 0.5, b[1] as f32 - 0.5],
                        [b[2] as f32, b[3] as f32],
                    )
                })
                .unzip();
            rec.log(
                format!("{IMAGE}/windows"),
                &Boxes2D::from_mins_and_sizes(mins, sizes).with_colors([draw::CYAN]),
            )?;
            rec.log(
                format!("{IMAGE}/candidate_lines"),
                &draw::segments(&d.candidate_lines)
                    .with_colors([draw::GREY])
                    .with_radii([0.4]),
            )?;
            rec.log(
                format!("{IMAGE}/chosen_lines"),
                &draw::segments(&d.chosen_lines)
                    .with_colors([draw::GREEN])
                    .with_radii([0.8]),
            )?;
            let (points, colors) = two_edges(w.edges.as_ref().map(|[a, b]| [&a[..], &b[..]]));
            rec.log(
                format!("{IMAGE}/edge_points"),
                &draw::points2(&points).with_colors(colors).with_radii([0.6]),
            )?;
            if let Some(m) = draw::window_mosaic(&d.images) {
                rec.log("width/windows", &m)?;
            }
            rec.log("width/confidence", &Scalars::new([w.confidence]))?;
        }
        let width = f.measurement.width.as_ref().and_then(|w| w.as_ref());
        let landmarks: Vec<[f64; 2]> = width.map(|w| w.edges_px.to_vec()).unwrap_or_default();
        rec.log(
            format!("{IMAGE}/landmarks"),
            &draw::points2(&landmarks)
                .with_colors([draw::RED])
                .with_radii([2.0]),
        )?;
        if let Some(w) = width {
            // The two edge curves through the sections, each section across, the local widths.
            let curve = |i: usize| -> Vec<[f32; 2]> {
                w.profile
                    .iter()
                    .map(|s| [s.edges_px[i][0] as f32, s.edges_px[i][1] as f32])
                    .collect()
            };
            rec.log(
                format!("{IMAGE}/edge_curves"),
                &rerun::LineStrips2D::new([curve(0), curve(1)])
                    .with_colors([draw::EDGE[0], draw::EDGE[1]])
                    .with_radii([0.7]),
            )?;
            let sections: Vec<[[f64; 2]; 2]> = w.profile.iter().map(|s| s.edges_px).collect();
            rec.log(
                format!("{IMAGE}/sections"),
                &draw::segments(&sections)
                    .with_colors([draw::GREEN])
                    .with_radii([0.3]),
            )?;
            let local: Vec<f64> = w.profile.iter().map(|s| s.mm.unwrap_or(s.px)).collect();
            rec.log("width/profile", &rerun::BarChart::new(local))?;
            // One entity per unit, several series each (a log call costs ~20 µs).
            rec.log(
                "width/px",
                &Scalars::new([w.px, w.min_px, w.max_px, w.filtered_px.unwrap_or(w.px)]),
            )?;
            if let Some(mm) = w.mm {
                rec.log("width/mm", &Scalars::new([mm]))?;
            }
            if let (Some(a), Some(b)) = (w.min_mm, w.max_mm) {
                let f = w.filtered_mm.unwrap_or((a + b) / 2.0);
                rec.log("width/spread_mm", &Scalars::new([a, b, f]))?;
            }
        }
        let (points, colors) = two_edges(
            f.trace
                .edge_points_nozzle_mm
                .as_ref()
                .map(|[a, b]| [&a[..], &b[..]]),
        );
        rec.log(
            "world/edge_points",
            &draw::points3(&points)
                .with_colors(colors)
                .with_radii([0.01]),
        )?;
        if let Some(stripe) = &f.trace.stripe {
            rec.log(
                format!("{IMAGE}/stripe"),
                &draw::points2(&stripe.points)
                    .with_colors([draw::YELLOW])
                    .with_radii([0.7]),
            )?;
        }
        if let Some(depth) = &f.measurement.depth {
            let profile = depth.as_ref().map_or(&[][..], |d| &d.profile_nozzle_mm[..]);
            rec.log(
                "world/profile",
                &draw::points3(profile)
                    .with_colors([draw::YELLOW])
                    .with_radii([0.02]),
            )?;
            if let Some(d) = depth {
                rec.log("depth/max_depth_mm", &Scalars::new([d.max_depth_mm]))?;
                rec.log("depth/max_height_mm", &Scalars::new([d.max_height_mm]))?;
            }
        }
        if let Some(pos) = &f.trace.position {
            rec.log(
                format!("{IMAGE}/marks"),
                &draw::points2(&pos.blobs)
                    .with_colors([draw::CYAN])
                    .with_radii([1.5]),
            )?;
            let target: Vec<[f64; 2]> = pos.target.into_iter().collect();
            rec.log(
                format!("{IMAGE}/target"),
                &draw::points2(&target)
                    .with_colors([draw::RED])
                    .with_radii([4.0]),
            )?;
        }
        if let Some(Some(p)) = &f.measurement.position {
            rec.log("position/robot_mm", &Scalars::new(p.robot_mm))?;
        }
        for w in &f.measurement.warnings {
            rec.log(
                "log",
                &TextLog::new(format!("frame {}: {}: {}", f.seq, w.code, w.message))
                    .with_level(rerun::TextLogLevel::WARN),
            )?;
        }
        Ok(())
    })
}

/// Both edges' points in one list, coloured by edge (one entity: one log call, not two).
fn two_edges<P: Copy>(edges: Option<[&[P]; 2]>) -> (Vec<P>, Vec<rerun::Color>) {
    let Some(edges) = edges else {
        return (vec![], vec![]);
    };
    let points = edges.iter().flat_map(|e| e.iter().copied()).collect();
    let colors = edges
        .iter()
        .enumerate()
        .flat_map(|(i, e)| std::iter::repeat_n(draw::EDGE[i], e.len()))
        .collect();
    (points, colors)
}

/// A weld record's out-of-tolerance event opening or closing at frame `seq`: a text entry on the
/// frame timeline (`weld/events`) and the quantity's band as scalars beside its value.
pub fn weld_event_job(
    seq: u64,
    weld_id: String,
    change: &weldvision_measure::judge::Change,
) -> Job {
    use weldvision_measure::judge::Change;
    let (state, e) = match change {
        Change::Opened(e) => ("opened", e.clone()),
        Change::Closed(e) => ("closed", e.clone()),
    };
    Box::new(move |rec| {
        rec.set_time_sequence("frame", seq as i64);
        let span = match e.to_seq {
            Some(to) => format!("frames {}–{to}", e.from_seq),
            None => format!("from frame {}", e.from_seq),
        };
        rec.log(
            "weld/events",
            &TextLog::new(format!(
                "weld {weld_id}: {} out of [{}, {}] {state} ({span}, worst {:.3})",
                e.quantity, e.band[0], e.band[1], e.worst
            ))
            .with_level(if state == "opened" {
                rerun::TextLogLevel::WARN
            } else {
                rerun::TextLogLevel::INFO
            }),
        )
    })
}

/// A frame that could not be measured.
pub fn error_job(seq: u64, code: String, message: String) -> Job {
    Box::new(move |rec| {
        rec.set_time_sequence("frame", seq as i64);
        rec.log(
            "log",
            &TextLog::new(format!("frame {seq}: {code}: {message}"))
                .with_level(rerun::TextLogLevel::ERROR),
        )
    })
}

#[cfg(test)]
mod tests {
    //! The recording's own cost per frame, beside measuring: `cargo test -p weldvision --lib
    //! recording_cost -- --ignored --nocapture` (a printout for the closing note, no assertion
    //! on time; the stream benchmark gives the end-to-end figure).
    use super::*;
    use crate::debug::{Rerun, RerunConfig};
    use std::time::Instant;
    use weldvision_api::{MeasureRequest, Quantity, WidthRequest};
    use weldvision_measure::measurer::Measurer;
    use weldvision_synth::bead::{BeadOptions, BeadScene};

    fn cpu_seconds() -> f64 {
        let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
        let f: Vec<f64> = stat
            .rsplit(')')
            .next()
            .unwrap_or("")
            .split_whitespace()
            .filter_map(|s| s.parse().ok())
            .collect();
        // utime, stime are fields 14 and 15 of stat, 11 and 12 after the name.
        f.get(10)
            .zip(f.get(11))
            .map_or(0.0, |(u, s)| (u + s) / 100.0)
    }

    #[test]
    #[ignore]
    fn recording_cost() {
        let scene = BeadScene::generate(20, 5, 0.0, &BeadOptions::default()).unwrap();
        let truth = scene.rig.truth();
        let model = weldvision_measure::tool_pose::posed(truth.model, truth.pose).unwrap();
        let jpegs: Vec<Vec<u8>> = scene
            .frames
            .iter()
            .map(|f| {
                let mut buf = opencv::core::Vector::<u8>::new();
                use opencv::prelude::*;
                opencv::imgcodecs::imencode(
                    ".jpg",
                    &f.image,
                    &mut buf,
                    &opencv::core::Vector::new(),
                )
                .unwrap();
                buf.to_vec()
            })
            .collect();
        let request = MeasureRequest {
            depth: None,
            position: None,
            model_id: None,
            measure: vec![Quantity::Width],
            width: Some(WidthRequest {
                seeds: scene.edge_midpoints_px(0),
                ..Default::default()
            }),
            mode: Default::default(),
            rerun: true,
            record: None,
        };
        let dir = tempfile::tempdir().unwrap();
        let rerun = Rerun::new(RerunConfig {
            dir: dir.path().to_path_buf(),
            url: None,
            record_all: false,
            keep: 5,
        })
        .unwrap();
        let n = 600;
        for record in [false, true, false, true] {
            let mut m = Measurer::new(model.clone(), request.clone()).unwrap();
            m.trace_images(record);
            let rec = record.then(|| rerun.open("cost", true).unwrap().unwrap());
            if let Some(r) = &rec {
                r.send(model_job(model.clone()));
            }
            let (cpu0, t0) = (cpu_seconds(), Instant::now());
            for i in 0..n {
                let f = &scene.frames[i % scene.frames.len()];
                let (measurement, trace) =
                    m.measure(i as u64, &f.image, None, Instant::now()).unwrap();
                if let Some(r) = &rec {
                    r.send(frame_job(FrameRecord {
                        seq: i as u64,
                        image: Bytes::from(jpegs[i % jpegs.len()].clone()),
                        grey: None,
                        trace,
                        measurement,
                    }));
                }
            }
            if let Some(r) = rec {
                r.finish().unwrap();
            }
            eprintln!(
                "rerun {record}: {:.3} ms/frame wall, {:.3} ms/frame CPU (all threads)",
                t0.elapsed().as_secs_f64() * 1e3 / n as f64,
                (cpu_seconds() - cpu0) * 1e3 / n as f64
            );
        }
    }
}
