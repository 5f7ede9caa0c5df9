//! The camera's pose on the torch against rendered truth (PAW paper III-C/D): a narrow lens
//! (f = 8000 px) on a virtual torch, machine Z up (`x,-y`), intrinsics calibrated from views of
//! the same camera, then one grid image at the working position and two CNC readings.

use nalgebra::{Matrix3, Vector3};
use opencv::prelude::*;
use weldvision_api::{CalibrationOptions, ProjectRequest};
use weldvision_geometry::Rigid;
use weldvision_measure::tool_pose::{pose_from_image, project};
use weldvision_synth::torch::TorchRig;
use weldvision_synth::{CalibScene, RenderOptions, Renderer};
use weldvision_vision::decode::DecodeLimits;
use weldvision_vision::detect::{canonicalize_chessboard, detect};
use weldvision_vision::pose::solve_grid_pose_both;

const W: usize = 800;
const H: usize = 600;

fn png(img: &opencv::core::Mat) -> Vec<u8> {
    let mut buf = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", img, &mut buf, &opencv::core::Vector::new()).unwrap();
    buf.to_vec()
}

#[test]
fn the_camera_on_the_torch_is_found_to_a_millimetre_and_pixels_to_twenty_microns() {
    let rig = TorchRig::paw_like(18.0);
    let camera = rig.camera.clone();
    let pattern = rig.grid.clone();
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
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
    let mut uploads = crate::common::uploads(&scene);
    let options = CalibrationOptions {
        fix_aspect_ratio: true,
        fix_principal_point: true,
        zero_tangential: true,
        fix_k3: true,
        ..Default::default()
    };
    let model = crate::common::calibrate(&mut uploads, &pattern, &options).unwrap();
    eprintln!(
        "narrow lens: f = {} (truth 8000), k1 = {}, rms {:?}",
        model.k[0][0], model.dist[0], model.rms_px
    );

    // 2. One view of the grid at the working position, and the two readings.
    let cw = rig.cw();
    assert!(
        weldvision_synth::calib::fits(&camera, (W, H), target.as_ref(), &cw),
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
            robot: None,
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
    let rig = TorchRig::paw_like(18.0);
    let camera = rig.camera.clone();
    let pattern = rig.grid.clone();
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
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
    let tool = |cw: &Rigid| cw.compose(&rig.wn()).inverse().t;
    let moved = (tool(&wrong) - tool(&good)).norm();
    eprintln!("a half-turned grid frame moves the camera by {moved:.1} mm in the nozzle frame");
    assert!(moved > 5.0, "the flip matters: {moved} mm");

    // The canonical order reads the colouring and turns it back.
    let mut points = flipped.image_points.clone();
    assert!(canonicalize_chessboard(&view, &mut points, 9, 6));
    assert_eq!(points, det.image_points);
}

#[test]
fn the_width_profile_on_the_plane_is_exact_for_exact_pixels() {
    use weldvision_measure::width_profile::{profile, ProfileOptions};
    let rig = TorchRig::paw_like(18.0);
    let cw = rig.cw();
    let model = crate::common::posed(rig.truth()).unwrap();
    // A bead along a direction 20° off grid X whose width grows linearly, 5.8 → 6.2 mm over
    // 4 mm; the two edges are sampled over different stretches and unevenly.
    let dir = nalgebra::Vector2::new(20f64.to_radians().cos(), 20f64.to_radians().sin());
    let normal = nalgebra::Vector2::new(-dir.y, dir.x);
    let centre = nalgebra::Vector2::new(4.8, 3.0);
    let half = |s: f64| 3.0 + 0.05 * s;
    let edge = |side: f64, from: f64, to: f64, n: usize| -> Vec<[f64; 2]> {
        (0..n)
            .map(|i| {
                let s = from + (to - from) * (i as f64 / (n - 1) as f64).powf(1.2);
                let p = centre + normal * (side * half(s)) + dir * s;
                let q = rig
                    .camera
                    .project(&cw.apply(&Vector3::new(p.x, p.y, 0.0)))
                    .unwrap();
                [q.x, q.y]
            })
            .collect()
    };
    // From the pool end (s = −2) onwards.
    let curves = [edge(-1.0, -2.0, 2.0, 300), edge(1.0, -2.2, 2.5, 340)];
    let p = profile(&model, &curves, &ProfileOptions::default()).unwrap();
    let mm = p.mm.unwrap();
    assert_eq!(
        p.sections.len(),
        9,
        "every 0.5 mm over the 4 mm both edges cover"
    );
    for s in &p.sections {
        let along = s.along_mm.unwrap();
        let truth = 2.0 * half(-2.0 + along);
        assert!(
            (s.mm.unwrap() - truth).abs() < 1e-4,
            "at {along}: {:?} vs {truth}",
            s.mm
        );
        assert!(s.px > 100.0 && s.edges_px[0] != s.edges_px[1]);
    }
    assert!(
        (mm.mean - 6.0).abs() < 1e-4 && (mm.min - 5.8).abs() < 1e-4 && (mm.max - 6.2).abs() < 1e-4
    );
    let [a, b] = p.landmarks_nozzle_mm.unwrap();
    let gap = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
    assert!((gap - 6.0).abs() < 1e-3, "{gap}");
    // A measuring length cuts the sections from the pool end.
    let short = ProfileOptions {
        length_mm: Some(1.0),
        ..ProfileOptions::default()
    };
    assert_eq!(profile(&model, &curves, &short).unwrap().sections.len(), 3);
}
