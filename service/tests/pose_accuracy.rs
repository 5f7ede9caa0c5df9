//! The camera's pose on the torch against rendered truth (PAW paper III-C/D): a narrow lens
//! (f = 8000 px) on a virtual torch, machine Z up (`x,-y`), intrinsics calibrated from views of
//! the same camera, then one grid image at the working position and two CNC readings.

use nalgebra::{Matrix3, Vector3};
use opencv::prelude::*;
use weldvision::calibration::{calibrate_model, Upload};
use weldvision::geometry::{AxisMap, CameraModel, Rigid};
use weldvision::synth::{self, CalibScene, RenderOptions, Renderer};
use weldvision::tool_pose::{pose_from_image, project};
use weldvision::vision::decode::DecodeLimits;
use weldvision::vision::detect::{canonicalize_chessboard, detect};
use weldvision::vision::pose::solve_grid_pose_both;
use weldvision_api::{CalibrationOptions, MachineReadings, Pattern, PatternKind, ProjectRequest};

const W: usize = 800;
const H: usize = 600;

fn narrow_camera() -> CameraModel {
    CameraModel::new(
        Matrix3::new(8000.0, 0.0, 399.5, 0.0, 8000.0, 299.5, 0.0, 0.0, 1.0),
        &[3.0, 0.0, 0.0, 0.0, 0.0],
    )
}

fn grid() -> Pattern {
    Pattern {
        kind: PatternKind::Chessboard,
        cols: 9,
        rows: 6,
        square_mm: 1.2,
        marker_mm: None,
        dictionary: None,
    }
}

/// The torch: where the camera sits on it, and the two readings of the calibration routine.
struct Rig {
    map: AxisMap,
    cnc_origin: Vector3<f64>,
    cnc_capture: Vector3<f64>,
    /// Camera → nozzle (nozzle axes = machine axes): the truth to recover.
    nc: Rigid,
}

impl Rig {
    /// A camera 200 mm from the grid centre, tilted 18° from the vertical, looking down.
    fn new() -> Self {
        let map = AxisMap::parse("x,-y").unwrap();
        let cnc_origin = Vector3::new(120.0, 80.0, 5.0);
        let cnc_capture = Vector3::new(128.0, 74.0, 20.0);
        let p = grid();
        let centre_w = Vector3::new(4.0 * p.square_mm, 2.5 * p.square_mm, 0.0);
        let centre_m = cnc_origin + map.grid_to_machine() * centre_w;
        let tilt = 18f64.to_radians();
        let horizontal = Vector3::new(-0.3, 0.954, 0.0).normalize();
        let camera_m = centre_m + 200.0 * (horizontal * tilt.sin() + Vector3::z() * tilt.cos());
        let z = (centre_m - camera_m).normalize();
        let x = (Vector3::x() - z * z.x).normalize();
        let y = z.cross(&x);
        let nc = Rigid::new(Matrix3::from_columns(&[x, y, z]), camera_m - cnc_capture);
        Self {
            map,
            cnc_origin,
            cnc_capture,
            nc,
        }
    }

    /// Grid → camera at the capture position.
    fn cw(&self) -> Rigid {
        let g = self.map.machine_to_grid();
        let wn = Rigid::new(g, g * (self.cnc_capture - self.cnc_origin));
        self.nc.inverse().compose(&wn.inverse())
    }

    fn machine(&self) -> MachineReadings {
        MachineReadings {
            cnc_origin: self.cnc_origin.into(),
            cnc_capture: self.cnc_capture.into(),
            grid_to_machine: Some("x,-y".into()),
        }
    }
}

fn png(img: &opencv::core::Mat) -> Vec<u8> {
    let mut buf = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", img, &mut buf, &opencv::core::Vector::new()).unwrap();
    buf.to_vec()
}

#[test]
fn the_camera_on_the_torch_is_found_to_a_millimetre_and_pixels_to_twenty_microns() {
    let camera = narrow_camera();
    let pattern = grid();
    let target = synth::target::for_pattern(&pattern).unwrap();
    let opts = RenderOptions::default();

    // 1. Intrinsics from views of the same camera, as the PAW paper does (square pixels,
    //    principal point at the centre: the sane choice for a narrow lens).
    let scene = CalibScene::generate(
        Renderer::new(camera.clone(), W, H, 3),
        pattern.clone(),
        target.as_ref(),
        15,
        45.0,
        &opts,
        5,
    )
    .unwrap();
    let uploads: Vec<Upload> = scene
        .encode_png()
        .unwrap()
        .into_iter()
        .map(|(file, bytes)| Upload { file, bytes })
        .collect();
    let options = CalibrationOptions {
        fix_aspect_ratio: true,
        fix_principal_point: true,
        zero_tangential: true,
        fix_k3: true,
        ..Default::default()
    };
    let model =
        calibrate_model(&uploads, &pattern, &options, &DecodeLimits::default(), None).unwrap();
    eprintln!(
        "narrow lens: f = {} (truth 8000), k1 = {}, rms {:?}",
        model.k[0][0], model.dist[0], model.rms_px
    );

    // 2. One view of the grid at the working position, and the two readings.
    let rig = Rig::new();
    let cw = rig.cw();
    assert!(
        synth::calib::fits(&camera, (W, H), target.as_ref(), &cw),
        "the grid is in view"
    );
    let view = scene
        .renderer
        .render(
            target.as_ref(),
            &cw,
            &RenderOptions {
                seed: 77,
                ..opts.clone()
            },
        )
        .unwrap();
    let bytes = png(&view);
    let pose = pose_from_image(
        &model,
        "working.png",
        &bytes,
        "sha".into(),
        rig.machine(),
        None,
        &DecodeLimits::default(),
    )
    .unwrap();
    let t_nc = Vector3::from(pose.t_nc);
    let r_nc = Matrix3::from_fn(|i, j| pose.R_nc[i][j]);
    let dt = (t_nc - rig.nc.t).norm();
    let da = Rigid::new(r_nc, t_nc).angle_to_deg(&rig.nc);
    eprintln!(
        "camera in the nozzle frame: {t_nc:?} vs truth {:?}: {dt:.3} mm, {da:.4}°; rms {:?}",
        rig.nc.t, pose.rms_px
    );
    assert!(dt < 1.0, "camera position off by {dt} mm");
    assert!(da < 0.2, "camera rotation off by {da}°");
    assert!(pose.warnings.iter().all(|w| w.code != "origin_ambiguous"));

    // 3. Pixels of known points on the work surface, back through the recovered model.
    let mut stored = model.clone();
    stored.pose = Some(pose);
    let truth: Vec<Vector3<f64>> = (0..6)
        .flat_map(|i| {
            (0..4).map(move |j| Vector3::new(1.5 * i as f64 + 0.3, 1.3 * j as f64 + 0.4, 0.0))
        })
        .collect();
    let pixels: Vec<[f64; 2]> = truth
        .iter()
        .map(|p| {
            let q = camera.project(&cw.apply(p)).unwrap();
            [q.x, q.y]
        })
        .collect();
    let res = project(
        &stored,
        &ProjectRequest {
            pixels,
            plane: None,
        },
    )
    .unwrap();
    let worst = res
        .points
        .iter()
        .zip(&truth)
        .map(|(p, t)| (Vector3::from(p.grid_mm) - t).norm())
        .fold(0.0, f64::max);
    eprintln!("projected pixels: worst {worst:.5} mm from the true plane points");
    assert!(worst < 0.02, "projection off by {worst} mm");
}

#[test]
fn a_half_turned_detector_order_is_put_right_and_would_move_the_camera_far() {
    let camera = narrow_camera();
    let pattern = grid();
    let target = synth::target::for_pattern(&pattern).unwrap();
    let rig = Rig::new();
    let cw = rig.cw();
    let view = Renderer::new(camera.clone(), W, H, 2)
        .render(target.as_ref(), &cw, &RenderOptions::default())
        .unwrap();
    let det = detect(&view, &pattern).unwrap().unwrap();
    let good = solve_grid_pose_both(&det, &camera).unwrap().pose;
    assert!((good.t - cw.t).norm() < 0.5);

    // The detector's order turned half a turn, as findChessboardCornersSB gives on such views.
    let mut flipped = det.clone();
    flipped.image_points.reverse();
    let wrong = solve_grid_pose_both(&flipped, &camera).unwrap().pose;
    let tool = |cw: &Rigid| {
        let g = rig.map.machine_to_grid();
        let wn = Rigid::new(g, g * (rig.cnc_capture - rig.cnc_origin));
        cw.compose(&wn).inverse().t
    };
    let moved = (tool(&wrong) - tool(&good)).norm();
    eprintln!("a half-turned grid frame moves the camera by {moved:.1} mm in the nozzle frame");
    assert!(moved > 5.0, "the flip matters: {moved} mm");

    // The canonical order reads the colouring and turns it back.
    let mut points = flipped.image_points.clone();
    assert!(canonicalize_chessboard(&view, &mut points, 9, 6));
    assert_eq!(points, det.image_points);
}
