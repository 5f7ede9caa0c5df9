//! The light plane from board photos (no pose): the real line-laser rig of `lightplane-dots`
//! against an OpenCV-Python reference, the green-line chessboard set against its source's plane,
//! and rendered rigs with known planes (red and green lines, dot grids and chessboards, room
//! light that changes between photos, a glint, the line on the floor too), at a good and at a
//! shallow geometry, with the stated uncertainty checked against the spread of repeated rigs.

use nalgebra::Vector3;
use opencv::prelude::*;
use weldvision_api::{ImageSize, ImportModel, LaserPlane, Model, Pattern};
use weldvision_measure::calibration::{imported_model, ModelStamp, Upload};
use weldvision_measure::laser_board::{plane_from_boards, BoardPhotos};
use weldvision_synth::laser_board::{light_plane, LaserBoardLook, LaserBoardScene, PoseDraw};

fn model_of(size: (u32, u32), k: [[f64; 3]; 3], dist: &[f64]) -> Model {
    imported_model(
        ImportModel {
            name: None,
            image_size: ImageSize {
                width: size.0,
                height: size.1,
            },
            k,
            dist: dist.to_vec(),
            rms_px: None,
            pose: None,
        },
        ModelStamp::fixed("board-test"),
    )
    .unwrap()
}

fn read(dir: &std::path::Path, file: &str) -> Mat {
    let bytes = std::fs::read(dir.join(file)).unwrap();
    opencv::imgcodecs::imdecode(
        &opencv::core::Vector::from_slice(&bytes),
        opencv::imgcodecs::IMREAD_COLOR,
    )
    .unwrap()
}

/// The plane's normal as a vector, the sign of `reference`.
fn normal(plane: &LaserPlane, reference: &Vector3<f64>) -> (Vector3<f64>, f64) {
    let n = Vector3::from(plane.n_c);
    if n.dot(reference) < 0.0 {
        (-n, -plane.d_c)
    } else {
        (n, plane.d_c)
    }
}

/// Each pose's outline and line drawn over its laser photo, for checking by eye.
fn overlays(dir: &str, plane: &LaserPlane, photos: &[BoardPhotos]) {
    let out = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(dir);
    std::fs::create_dir_all(&out).unwrap();
    for (r, p) in plane.per_image.iter().zip(photos) {
        let mut img = p.laser.try_clone().unwrap();
        let pt = |q: &[f64; 2]| opencv::core::Point::new(q[0].round() as i32, q[1].round() as i32);
        if let Some(o) = &r.board_outline_px {
            let poly: opencv::core::Vector<opencv::core::Point> = o.iter().map(pt).collect();
            opencv::imgproc::polylines(
                &mut img,
                &opencv::core::Vector::<opencv::core::Vector<opencv::core::Point>>::from_iter([
                    poly,
                ]),
                true,
                opencv::core::Scalar::new(255.0, 0.0, 0.0, 0.0),
                2,
                opencv::imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        if let Some([a, b]) = &r.line_px {
            opencv::imgproc::line(
                &mut img,
                pt(a),
                pt(b),
                opencv::core::Scalar::new(0.0, 255.0, 0.0, 0.0),
                1,
                opencv::imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        let file = out.join(format!("{}.png", r.file.trim_end_matches(".jpg")));
        opencv::imgcodecs::imwrite(file.to_str().unwrap(), &img, &opencv::core::Vector::new())
            .unwrap();
    }
    eprintln!("overlays in {}", out.display());
}

/// The reference of `tests/reference/lightplane_reference.py` (OpenCV-Python: its own
/// calibration of the six laser-off photos, solvePnP, the grey difference's column peaks inside
/// the grid's outline grown by 0.75 spacing, fitLine, one SVD plane): camera frame.
const DOTS_REFERENCE_N: [f64; 3] = [0.024100, 0.987315, -0.156936];
const DOTS_REFERENCE_D_MM: f64 = -48.136;

#[test]
fn the_real_dot_board_rig_with_and_without_laser_off_photos_matches_the_reference() {
    use weldvision_testkit::lightplane_dots as set;
    let Some(dir) = weldvision_testkit::real_data(
        "the_real_dot_board_rig_with_and_without_laser_off_photos_matches_the_reference",
        set::NAME,
    ) else {
        return;
    };
    let pattern = Pattern {
        kind: weldvision_api::PatternKind::Circles,
        ..Pattern::chessboard(set::GRID.0, set::GRID.1, set::GRID.2)
    };
    // The camera calibrated on the six laser-off photos, as a user would.
    let mut uploads: Vec<Upload> = set::BOARDS
        .iter()
        .map(|f| Upload {
            file: f.to_string(),
            bytes: std::fs::read(dir.join(f)).unwrap(),
        })
        .collect();
    let model = crate::common::calibrate(&mut uploads, &pattern, &Default::default()).unwrap();
    eprintln!(
        "calibration on the laser-off photos: fx {:.2}, rms {:.3} px",
        model.k[0][0],
        model.rms_px.unwrap()
    );
    let reference = Vector3::from(DOTS_REFERENCE_N).normalize();
    for with_boards in [true, false] {
        let photos: Vec<BoardPhotos> = set::LASERS
            .iter()
            .zip(set::BOARDS)
            .map(|(l, b)| BoardPhotos {
                file: l.to_string(),
                sha256: String::new(),
                laser: read(&dir, l),
                board: with_boards.then(|| (b.to_string(), read(&dir, b))),
            })
            .collect();
        let (plane, _) = plane_from_boards(&model, &pattern, &photos).unwrap();
        let (n, d) = normal(&plane, &reference);
        let angle = n.angle(&reference).to_degrees();
        let u = plane.u.unwrap();
        eprintln!(
            "lightplane-dots, laser-off photos {with_boards}: {angle:.3}° from the reference, d {d:.2} mm (reference {DOTS_REFERENCE_D_MM:.2}), rms {:.3} mm over {} points, u {:.3}° / {:.3} mm, ray angle {:.2}°, warnings {:?}",
            plane.rms_mm,
            plane.points,
            u.angle_deg,
            u.d_mm,
            plane.ray_angle_deg.unwrap(),
            plane.warnings.iter().map(|w| &w.message).collect::<Vec<_>>()
        );
        for r in &plane.per_image {
            eprintln!(
                "  {}: {} points, {} used, offset {:?} mm, from {:?}, {:?}",
                r.file, r.points, r.used, r.offset_mm, r.line_source, r.reason
            );
        }
        overlays(
            if with_boards {
                "lightplane_dots_difference"
            } else {
                "lightplane_dots_laser_only"
            },
            &plane,
            &photos,
        );
        assert!(angle < 1.0, "{angle}° from the reference plane");
        assert!((d - DOTS_REFERENCE_D_MM).abs() < 3.0, "d {d}");
        assert!(
            plane
                .per_image
                .iter()
                .all(|r| r.reason.is_none() && r.used > 300),
            "every pose gives the line on the board"
        );
        assert!(plane
            .warnings
            .iter()
            .any(|w| w.code == "weak_triangulation"));
        assert!(u.angle_deg > 0.0 && u.angle_deg < 1.0 && u.d_mm > 0.0);
        assert!(plane.n.is_none(), "no pose, no nozzle frame");
    }
    // A seventh "pose" with no board in it (the board covered): left out with its reason, the
    // six others used as before.
    let mut photos: Vec<BoardPhotos> = set::LASERS
        .iter()
        .map(|l| BoardPhotos {
            file: l.to_string(),
            sha256: String::new(),
            laser: read(&dir, l),
            board: None,
        })
        .collect();
    let mut covered = read(&dir, set::LASERS[0]);
    opencv::imgproc::rectangle(
        &mut covered,
        opencv::core::Rect::new(250, 150, 1000, 850),
        opencv::core::Scalar::all(200.0),
        -1,
        opencv::imgproc::LINE_8,
        0,
    )
    .unwrap();
    photos.push(BoardPhotos {
        file: "covered.jpg".into(),
        sha256: String::new(),
        laser: covered,
        board: None,
    });
    let (plane, _) = plane_from_boards(&model, &pattern, &photos).unwrap();
    let last = plane.per_image.last().unwrap();
    assert!(
        last.reason
            .as_deref()
            .unwrap_or_default()
            .contains("grid was not found"),
        "{last:?}"
    );
    assert_eq!(last.used, 0);
    assert!(plane.per_image[..6].iter().all(|r| r.reason.is_none()));
}

#[test]
fn the_green_line_chessboard_photos_match_their_source_plane() {
    use weldvision_testkit::laser_plane_board as set;
    let Some(dir) = weldvision_testkit::real_data(
        "the_green_line_chessboard_photos_match_their_source_plane",
        set::NAME,
    ) else {
        return;
    };
    let model = model_of(set::SIZE, set::K, &set::DIST);
    let (cols, rows, square) = set::BOARD;
    let pattern = Pattern::chessboard(cols, rows, square);
    let photos: Vec<BoardPhotos> = set::FILES
        .iter()
        .map(|f| BoardPhotos {
            file: f.to_string(),
            sha256: String::new(),
            laser: read(&dir, f),
            board: None,
        })
        .collect();
    let (plane, _) = plane_from_boards(&model, &pattern, &photos).unwrap();
    let reference = Vector3::from(set::REFERENCE_N).normalize();
    let (n, d) = normal(&plane, &reference);
    let angle = n.angle(&reference).to_degrees();
    eprintln!(
        "laser-plane-board: {angle:.3}° from the reference, d {d:.2} mm, rms {:.3} mm over {} points, u {:?}; per image {:?}",
        plane.rms_mm,
        plane.points,
        plane.u,
        plane
            .per_image
            .iter()
            .map(|r| (r.used, r.line_source.clone(), r.reason.clone()))
            .collect::<Vec<_>>()
    );
    overlays("laser_plane_board", &plane, &photos);
    // The folder's README: n ≈ (−0.9999, −0.0151, −0.0052), d ≈ 39.4 mm, ≈ 0.29 mm RMS over
    // about 1200 points.
    assert!(angle < 0.3, "{angle}° from the reference normal");
    assert!((d.abs() - set::REFERENCE_D_MM).abs() < 0.5, "d {d}");
    assert!(
        plane.rms_mm < set::REFERENCE_RMS_MM + 0.05,
        "rms {}",
        plane.rms_mm
    );
    assert!(plane.points > 1000, "{} points", plane.points);
    assert!(
        plane.per_image.iter().all(|r| r.used > 100),
        "every pose gives the line on the grid"
    );
}

/// A rendered rig: the camera of the calibration tests, the board, the plane, `poses` poses.
fn rig(
    pattern: Pattern,
    angle_deg: f64,
    look: LaserBoardLook,
    poses: usize,
    seed: u64,
) -> LaserBoardScene {
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let plane = light_plane(Vector3::new(0.0, 0.0, 520.0), angle_deg, 8.0);
    let draw = PoseDraw {
        count: poses,
        max_tilt_deg: 35.0,
    };
    LaserBoardScene::new(camera, (w, h), pattern, plane, draw, look, seed)
        .expect("poses the line crosses")
}

fn fitted(scene: &LaserBoardScene, with_boards: bool) -> LaserPlane {
    let k = scene.camera.k;
    let model = model_of(
        (scene.size.0 as u32, scene.size.1 as u32),
        [
            [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
            [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
            [0.0, 0.0, 1.0],
        ],
        &scene.camera.dist[..5],
    );
    let photos: Vec<BoardPhotos> = (0..scene.poses.len())
        .map(|i| {
            let (off, on) = scene.photos(i).unwrap();
            BoardPhotos {
                file: format!("laser{i}.png"),
                sha256: String::new(),
                laser: on,
                board: with_boards.then(|| (format!("board{i}.png"), off)),
            }
        })
        .collect();
    plane_from_boards(&model, &scene.pattern, &photos)
        .unwrap()
        .0
}

/// Angle of the normal and error of d against the truth, degrees and mm.
fn errors(plane: &LaserPlane, truth: &weldvision_geometry::Plane) -> (f64, f64) {
    let (n, d) = normal(plane, &truth.n);
    (n.angle(&truth.n).to_degrees(), d - truth.d)
}

#[test]
fn rendered_rigs_at_a_good_geometry_give_the_plane_within_five_hundredths() {
    let cases = [
        (
            Pattern::chessboard(9, 6, 25.0),
            LaserBoardLook::red_daylight(),
            true,
        ),
        (
            Pattern::chessboard(9, 6, 25.0),
            LaserBoardLook::red_daylight(),
            false,
        ),
        (
            Pattern {
                kind: weldvision_api::PatternKind::Circles,
                ..Pattern::chessboard(7, 7, 30.0)
            },
            LaserBoardLook::green_dim(),
            true,
        ),
        (
            Pattern {
                kind: weldvision_api::PatternKind::Circles,
                ..Pattern::chessboard(7, 7, 30.0)
            },
            LaserBoardLook::green_dim(),
            false,
        ),
    ];
    for (i, (pattern, look, with_boards)) in cases.into_iter().enumerate() {
        let scene = rig(pattern, 30.0, look, 8, 40 + i as u64);
        let plane = fitted(&scene, with_boards);
        let (angle, dd) = errors(&plane, &scene.plane);
        let u = plane.u.unwrap();
        eprintln!(
            "good geometry case {i} (laser-off photos {with_boards}): {angle:.4}° and d {dd:+.4} mm off the truth; u {:.4}° / {:.4} mm; ray angle {:.1}°; rms {:.4} mm over {} points; per pose {:?}",
            u.angle_deg,
            u.d_mm,
            plane.ray_angle_deg.unwrap(),
            plane.rms_mm,
            plane.points,
            plane.per_image.iter().map(|r| (r.used, r.line_source.clone(), r.residual_mm)).collect::<Vec<_>>()
        );
        assert!(angle < 0.05, "case {i}: {angle}°");
        assert!(dd.abs() < 0.05, "case {i}: d {dd} mm");
        assert!(plane.per_image.iter().all(|r| r.reason.is_none()));
        assert!(!plane
            .warnings
            .iter()
            .any(|w| w.code == "weak_triangulation"));
    }
}

#[test]
fn at_a_shallow_geometry_the_truth_is_within_three_stated_sigma_and_the_warning_says_so() {
    let scene = rig(
        Pattern::chessboard(9, 6, 25.0),
        4.0,
        LaserBoardLook::red_daylight(),
        8,
        7,
    );
    let plane = fitted(&scene, true);
    let (angle, dd) = errors(&plane, &scene.plane);
    let u = plane.u.unwrap();
    eprintln!(
        "shallow geometry: {angle:.4}° and d {dd:+.4} mm off the truth; u {:.4}° / {:.4} mm; ray angle {:.1}°; warnings {:?}",
        u.angle_deg,
        u.d_mm,
        plane.ray_angle_deg.unwrap(),
        plane.warnings.iter().map(|w| &w.message).collect::<Vec<_>>()
    );
    assert!(
        angle < 3.0 * u.angle_deg,
        "{angle}° against u {}",
        u.angle_deg
    );
    assert!(dd.abs() < 3.0 * u.d_mm, "{dd} mm against u {}", u.d_mm);
    assert!(plane
        .warnings
        .iter()
        .any(|w| w.code == "weak_triangulation"));
}

#[test]
fn the_stated_uncertainty_matches_the_spread_of_planes_from_independent_rigs() {
    // Each trial: a new set of board poses and sensor noise, the same plane. z = error / u;
    // the RMS z of the normal's angle and of d within a factor 1.5 of 1.
    let (mut za, mut zd, mut n) = (0.0, 0.0, 0.0);
    for (geometry, trials) in [(30.0, 8u64), (6.0, 8)] {
        for t in 0..trials {
            let scene = rig(
                Pattern::chessboard(9, 6, 25.0),
                geometry,
                LaserBoardLook::red_daylight(),
                5,
                1000 + t + geometry as u64 * 100,
            );
            let plane = fitted(&scene, true);
            let (angle, dd) = errors(&plane, &scene.plane);
            let u = plane.u.unwrap();
            eprintln!(
                "geometry {geometry}°, trial {t}: {angle:.4}° (u {:.4}), d {dd:+.4} mm (u {:.4})",
                u.angle_deg, u.d_mm
            );
            za += (angle / u.angle_deg).powi(2);
            zd += (dd / u.d_mm).powi(2);
            n += 1.0;
        }
    }
    // The angle is a length of a 2-D error (two tilt directions) against the RMS of the two:
    // its RMS z is 1 when the stated σ is right.
    let (za, zd) = ((za / n).sqrt(), (zd / n).sqrt());
    eprintln!("RMS z: normal {za:.2}, d {zd:.2} over {n} rigs");
    assert!((1.0 / 1.5..=1.5).contains(&za), "normal: RMS z {za}");
    assert!((1.0 / 1.5..=1.5).contains(&zd), "d: RMS z {zd}");
}
