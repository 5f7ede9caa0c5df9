//! Calibration accuracy against known truth: synthetic views from the renderer, and the real
//! udacity photos (in the repository) against OpenCV's own reference numbers
//! (`service/testkit/data/chessboard-udacity/README.md`).

use nalgebra::Vector3;
use weldvision_api::{CalibrationOptions, MixedSizes, Pattern, PatternKind, ViewStatus};
use weldvision_measure::calibration::Upload;
use weldvision_synth::{CalibScene, RenderOptions, Renderer};

#[test]
fn wide_angle_synthetic_views_recover_the_true_intrinsics() {
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let pattern = Pattern::chessboard(9, 6, 20.0);
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
    let opts = RenderOptions {
        blur_px: 0.7,
        noise: 2.0,
        ..Default::default()
    };
    let scene = CalibScene::generate(
        Renderer::new(camera.clone(), w, h, 3),
        pattern.clone(),
        target.as_ref(),
        16,
        45.0,
        &opts,
        42,
    )
    .unwrap();
    let model = crate::common::calibrate(
        &mut crate::common::uploads(&scene),
        &pattern,
        &CalibrationOptions::default(),
    )
    .unwrap();
    let k = model.k;
    let rel = |a: f64, b: f64| (a - b).abs() / b;
    eprintln!(
        "K = {k:?}, dist = {:?}, rms = {:?}",
        model.dist, model.rms_px
    );
    assert!(
        rel(k[0][0], camera.fx()) < 1e-3,
        "fx {} vs {}",
        k[0][0],
        camera.fx()
    );
    assert!(
        rel(k[1][1], camera.fy()) < 1e-3,
        "fy {} vs {}",
        k[1][1],
        camera.fy()
    );
    assert!(
        (k[0][2] - camera.cx()).abs() < 1.0,
        "cx {} vs {}",
        k[0][2],
        camera.cx()
    );
    assert!(
        (k[1][2] - camera.cy()).abs() < 1.0,
        "cy {} vs {}",
        k[1][2],
        camera.cy()
    );
    assert!(
        (model.dist[0] - camera.dist[0]).abs() < 0.01,
        "k1 {}",
        model.dist[0]
    );
    assert!(model.rms_px.unwrap() < 0.3);
    assert_eq!(
        model
            .per_view
            .iter()
            .filter(|v| v.status == ViewStatus::Used)
            .count(),
        16
    );
    assert!(!model.origin_ambiguous);
}

#[test]
fn udacity_photos_land_on_opencvs_reference_focal_length() {
    let dir = weldvision_testkit::udacity();
    let mut uploads: Vec<Upload> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .map(|p| Upload {
            file: p.file_name().unwrap().to_string_lossy().into(),
            bytes: std::fs::read(&p).unwrap(),
        })
        .collect();
    uploads.sort_by(|a, b| a.file.cmp(&b.file));
    let pattern = Pattern::chessboard(9, 6, 1.0);
    // Mixed sizes are refused by default, naming the two odd images.
    let err = crate::common::calibrate(&mut uploads, &pattern, &CalibrationOptions::default())
        .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("calibration7.jpg")
            && msg.contains("calibration15.jpg")
            && msg.contains("1281×721"),
        "{msg}"
    );
    let options = CalibrationOptions {
        mixed_sizes: MixedSizes::DropMinority,
        ..Default::default()
    };
    let model = crate::common::calibrate(&mut uploads, &pattern, &options).unwrap();
    let view = |f: &str| model.per_view.iter().find(|v| v.file == f).unwrap();
    for f in [
        "calibration1.jpg",
        "calibration5.jpg",
        "calibration7.jpg",
        "calibration15.jpg",
    ] {
        assert_eq!(view(f).status, ViewStatus::Rejected, "{f}");
        assert!(view(f).reason.is_some(), "{f}");
    }
    assert!(view("calibration7.jpg")
        .reason
        .as_deref()
        .unwrap()
        .contains("1281×721"));
    assert!(view("calibration1.jpg")
        .reason
        .as_deref()
        .unwrap()
        .contains("not found"));
    assert_eq!(view("calibration4.jpg").status, ViewStatus::Used);
    let (fx, fy) = (model.k[0][0], model.k[1][1]);
    eprintln!(
        "udacity K = {:?} dist = {:?} rms = {:?}",
        model.k, model.dist, model.rms_px
    );
    for v in &model.per_view {
        eprintln!("{} {:?} {:?} {:?}", v.file, v.status, v.error_px, v.reason);
    }
    assert!(((fx - 1163.3) / 1163.3).abs() < 0.01, "fx {fx}");
    assert!(((fy - 1158.4) / 1158.4).abs() < 0.01, "fy {fy}");
}

#[test]
fn the_canonical_origin_survives_any_roll_of_an_odd_board() {
    use weldvision_geometry::Rigid;
    use weldvision_vision::detect::detect;
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let renderer = Renderer::new(camera.clone(), w, h, 2);
    for (cols, rows, decidable) in [(9u32, 6u32, true), (8, 6, false)] {
        let pattern = Pattern::chessboard(cols, rows, 20.0);
        let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
        let centre = Vector3::new((cols - 1) as f64 * 10.0, (rows - 1) as f64 * 10.0, 0.0);
        for roll in [0.0f64, 90.0, 180.0, 270.0] {
            let r = nalgebra::Rotation3::from_axis_angle(&Vector3::x_axis(), 0.35)
                * nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), roll.to_radians());
            let pose = Rigid::new(*r.matrix(), Vector3::new(0.0, 0.0, 600.0) - r * centre);
            let img = renderer
                .render(target.as_ref(), &pose, &RenderOptions::default())
                .unwrap();
            let det = detect(&img, &pattern).unwrap().expect("board found");
            assert_eq!(det.origin_ambiguous, !decidable);
            if decidable {
                let found = weldvision_vision::pose::solve_grid_pose_both(&det, &camera)
                    .unwrap()
                    .pose;
                let dt = (found.t - pose.t).norm();
                let da = found.angle_to_deg(&pose);
                assert!(
                    dt < 1.0 && da < 0.2,
                    "{cols}×{rows} roll {roll}: moved {dt} mm, turned {da}°"
                );
            }
        }
    }
}

fn calibrate_synthetic(
    pattern: &Pattern,
    target: &dyn weldvision_synth::Target,
    views: usize,
    max_tilt: f64,
) -> (weldvision_api::Model, CalibScene) {
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let scene = CalibScene::generate(
        Renderer::new(camera, w, h, 3),
        pattern.clone(),
        target,
        views,
        max_tilt,
        &RenderOptions::default(),
        21,
    )
    .unwrap();
    let model = crate::common::calibrate(
        &mut crate::common::uploads(&scene),
        pattern,
        &CalibrationOptions::default(),
    )
    .unwrap();
    (model, scene)
}

fn assert_close_intrinsics(model: &weldvision_api::Model, rel_tol: f64, pp_tol: f64, what: &str) {
    let (camera, _, _) = weldvision_synth::calib::wide_angle_camera();
    let k = model.k;
    let used = model
        .per_view
        .iter()
        .filter(|v| v.status == ViewStatus::Used)
        .count();
    eprintln!(
        "{what}: K = {k:?} rms = {:?}, {used} views used",
        model.rms_px
    );
    assert!(used >= 10, "{what}: only {used} views used");
    assert!(
        ((k[0][0] - camera.fx()) / camera.fx()).abs() < rel_tol,
        "{what}: fx {}",
        k[0][0]
    );
    assert!(
        ((k[1][1] - camera.fy()) / camera.fy()).abs() < rel_tol,
        "{what}: fy {}",
        k[1][1]
    );
    assert!(
        (k[0][2] - camera.cx()).abs() < pp_tol,
        "{what}: cx {}",
        k[0][2]
    );
    assert!(
        (k[1][2] - camera.cy()).abs() < pp_tol,
        "{what}: cy {}",
        k[1][2]
    );
}

#[test]
fn circle_grids_calibrate_to_the_truth() {
    for (kind, cols, rows, spacing) in [
        (PatternKind::Circles, 7u32, 6u32, 25.0),
        (PatternKind::AsymmetricCircles, 4, 11, 12.0),
    ] {
        let pattern = Pattern {
            kind,
            cols,
            rows,
            square_mm: spacing,
            marker_mm: None,
            dictionary: None,
        };
        let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
        let (model, _) = calibrate_synthetic(&pattern, target.as_ref(), 12, 40.0);
        // A dot's image centroid is not the image of its centre under perspective and
        // distortion, so circle grids carry a small bias corners do not: 0.3 % and 4 px here.
        assert_close_intrinsics(&model, 3e-3, 4.0, &format!("{kind:?}"));
        assert!(
            model.origin_ambiguous,
            "identical dots cannot fix the origin"
        );
    }
}

#[test]
fn charuco_calibrates_and_its_ids_give_the_canonical_frame() {
    use weldvision_vision::{charuco, detect::detect, pose::solve_grid_pose_both};
    let pattern = Pattern {
        kind: PatternKind::Charuco,
        cols: 7,
        rows: 5,
        square_mm: 30.0,
        marker_mm: Some(22.0),
        dictionary: Some("DICT_5X5_100".into()),
    };
    let px_per_mm = 8.0;
    let img = charuco::draw(&pattern, px_per_mm).unwrap();
    use opencv::prelude::*;
    let s = pattern.square_mm;
    let texture = weldvision_synth::target::Texture {
        pixels: img.data_bytes().unwrap().to_vec(),
        width: img.cols() as usize,
        height: img.rows() as usize,
        origin_mm: (-s, -s),
        size_mm: (7.0 * s, 5.0 * s),
        margin_mm: s / 2.0,
    };
    let (model, scene) = calibrate_synthetic(&pattern, &texture, 12, 40.0);
    assert_close_intrinsics(&model, 3e-3, 1.5, "charuco");
    assert!(!model.origin_ambiguous);
    // The pose from the ids is the pose the board was rendered at: same origin, same axes.
    let (camera, _, _) = weldvision_synth::calib::wide_angle_camera();
    for view in &scene.views[..3] {
        let det = detect(&view.image, &pattern).unwrap().unwrap();
        let pose = solve_grid_pose_both(&det, &camera).unwrap().pose;
        let dt = (pose.t - view.grid_to_camera.t).norm();
        let da = pose.angle_to_deg(&view.grid_to_camera);
        assert!(dt < 1.0 && da < 0.2, "charuco frame off by {dt} mm, {da}°");
    }
}

#[test]
fn a_view_from_another_lens_is_dropped_as_an_outlier_and_the_solve_repeated() {
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let pattern = Pattern::chessboard(9, 6, 20.0);
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
    let scene = CalibScene::generate(
        Renderer::new(camera.clone(), w, h, 2),
        pattern.clone(),
        target.as_ref(),
        10,
        40.0,
        &RenderOptions::default(),
        8,
    )
    .unwrap();
    let mut other_lens = camera.clone();
    other_lens.dist = [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let odd = CalibScene::generate(
        Renderer::new(other_lens, w, h, 2),
        pattern.clone(),
        target.as_ref(),
        1,
        40.0,
        &RenderOptions::default(),
        99,
    )
    .unwrap();
    let mut files = crate::common::uploads(&scene);
    files.push(Upload {
        file: "other_lens.png".into(),
        bytes: crate::common::uploads(&odd).remove(0).bytes,
    });
    let model =
        crate::common::calibrate(&mut files, &pattern, &CalibrationOptions::default()).unwrap();
    let odd_view = model
        .per_view
        .iter()
        .find(|v| v.file == "other_lens.png")
        .unwrap();
    assert_eq!(odd_view.status, ViewStatus::Rejected);
    assert!(
        odd_view.reason.as_deref().unwrap().contains("outlier"),
        "{:?}",
        odd_view.reason
    );
    assert!(model
        .warnings
        .iter()
        .any(|w| w.code == "views_rejected" && w.message.contains("other_lens.png")));
    assert!(
        ((model.k[0][0] - camera.fx()) / camera.fx()).abs() < 1e-3,
        "re-solved without it: fx {}",
        model.k[0][0]
    );
    // Without rejection the odd view stays in and drags the solution.
    let keep = CalibrationOptions {
        reject_outliers: false,
        ..Default::default()
    };
    let kept = crate::common::calibrate(&mut files, &pattern, &keep).unwrap();
    assert!(kept.per_view.iter().all(|v| v.status == ViewStatus::Used));
    assert!(kept.rms_px.unwrap() > 2.0 * model.rms_px.unwrap());
}
