//! Robot positioning against rendered truth (laser-ranging paper): a bar's end face with marks
//! seen through the paper's camera, the scale taught from it, then targets mapped to the robot
//! at the teaching range, at ±10 % range, and on a face tilted 5°.

use opencv::prelude::*;
use weldvision_api::{FrameHeader, Model, PositionPath, PositionRequest, TargetChoice};
use weldvision_measure::positioning::{teach, PositionGauge};
use weldvision_synth::endface::{EndFace, EndFaceRig};

const ORIGIN_ROBOT: [f64; 3] = [512.0, -140.0, 310.0];

fn model(rig: &EndFaceRig) -> Model {
    weldvision_synth::rig_truth(
        "end-face-camera",
        "laser-ranging camera",
        &rig.camera,
        (rig.width, rig.height),
        &weldvision_geometry::Rigid::new(
            nalgebra::Matrix3::identity(),
            nalgebra::Vector3::new(0.0, 0.0, 300.0),
        ),
        weldvision_api::MachineReadings {
            cnc_origin: [0.0; 3],
            cnc_capture: [0.0; 3],
            grid_to_machine: None,
        },
    )
    .model
}

/// The model with its scale taught from the marks at `range`, `tilt`.
fn taught(rig: &EndFaceRig, range: f64, tilt_deg: f64) -> Model {
    let mut m = model(rig);
    let (face, marks) = EndFace::teaching();
    let pose = rig.pose([15.0, 15.0], range, 2.0, tilt_deg);
    let image = rig.render(&face, &pose, 1).unwrap();
    m.scale = Some(teach(&m, &image, &marks, range, ORIGIN_ROBOT).unwrap());
    m
}

/// Targets over a 40 mm face: a 5 × 5 grid inside the face, 2 mm from its rim.
fn targets() -> Vec<[f64; 2]> {
    let mut t = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            let p = [-5.0 + 10.0 * i as f64, -5.0 + 10.0 * j as f64];
            if (p[0] - 15.0).hypot(p[1] - 15.0) < 23.0 {
                t.push(p);
            }
        }
    }
    t
}

/// Worst distance (mm) between mapped and true robot x, y over the targets, and the paths used.
fn worst(
    rig: &EndFaceRig,
    m: &Model,
    range: f64,
    tilt_deg: f64,
    send_range: bool,
) -> (f64, Vec<PositionPath>) {
    let gauge = PositionGauge::new(
        m,
        PositionRequest {
            target: TargetChoice::Largest,
            z_mm: 300.0,
            template: None,
        },
        None,
    )
    .unwrap();
    let pose = rig.pose([15.0, 15.0], range, 2.0, tilt_deg);
    let mut worst = 0f64;
    let mut paths = Vec::new();
    for (k, at) in targets().into_iter().enumerate() {
        let image = rig
            .render(&EndFace::with_target(at, 1.5), &pose, 10 + k as u64)
            .unwrap();
        let header = FrameHeader {
            range_mm: send_range.then_some(range),
            contact: Some(true),
            ..Default::default()
        };
        let mut warnings = Vec::new();
        let (p, _) = gauge.measure(&image, Some(&header), &mut warnings).unwrap();
        let p = p.unwrap_or_else(|| panic!("{at:?}: {warnings:?}"));
        assert_eq!(p.z_confirmed, Some(true));
        assert_eq!(p.robot_mm[2], 300.0);
        let truth = [ORIGIN_ROBOT[0] + at[0], ORIGIN_ROBOT[1] + at[1]];
        worst = worst.max((p.robot_mm[0] - truth[0]).hypot(p.robot_mm[1] - truth[1]));
        paths.push(p.path);
    }
    (worst, paths)
}

fn scale_only(m: &Model) -> Model {
    let mut m = m.clone();
    if let Some(s) = m.scale.as_mut() {
        s.face_pose = None;
    }
    m
}

#[test]
fn the_taught_scale_matches_the_lens() {
    let rig = EndFaceRig::paper_like();
    let m = taught(&rig, 200.0, 0.0);
    let s = m.scale.as_ref().unwrap();
    // Square at 200 mm, a face point moves fx / 200 px per mm (the lens is undistorted first).
    let truth = rig.camera.fx() / 200.0;
    eprintln!(
        "F: eq. 13 {:.4} (spread {:.4}), lsq {:.4}, truth {truth:.4} px/mm; rotation {:.3}°; rms {:.4} mm; face tilt {:?}",
        s.f_px_per_mm,
        s.f_spread.std,
        s.f_lsq_px_per_mm,
        s.rotation_deg,
        s.rms_mm,
        s.face_pose.map(|p| p.tilt_deg)
    );
    // fx and fy differ by 0.18 %: F is their blend, so within 0.2 %.
    assert!((s.f_lsq_px_per_mm / truth - 1.0).abs() < 0.002);
    // The image is rolled 2°: pixels turn back onto the face's axes by −2°.
    assert!((s.rotation_deg + 2.0).abs() < 0.05, "{}", s.rotation_deg);
    assert_eq!(s.marks.len(), 5);
    assert!(s.face_pose.unwrap().tilt_deg < 0.2);
}

#[test]
fn positions_within_a_tenth_of_a_millimetre_at_the_teaching_range() {
    let rig = EndFaceRig::paper_like();
    let m = taught(&rig, 200.0, 0.0);
    let (ray, paths) = worst(&rig, &m, 200.0, 0.0, true);
    assert!(paths.iter().all(|p| *p == PositionPath::Ray));
    let (scale, paths) = worst(&rig, &scale_only(&m), 200.0, 0.0, true);
    assert!(paths.iter().all(|p| *p == PositionPath::Scale));
    eprintln!(
        "teaching range: worst {ray:.4} mm (ray path), {scale:.4} mm (eq. 19) over {} targets",
        targets().len()
    );
    assert!(ray < 0.1 && scale < 0.1, "{ray} {scale}");
}

#[test]
fn a_range_ten_percent_off_is_corrected_from_the_frames_range() {
    let rig = EndFaceRig::paper_like();
    let m = taught(&rig, 200.0, 0.0);
    for range in [180.0, 220.0] {
        let (ray, _) = worst(&rig, &m, range, 0.0, true);
        let (scale, _) = worst(&rig, &scale_only(&m), range, 0.0, true);
        let (blind, _) = worst(&rig, &scale_only(&m), range, 0.0, false);
        eprintln!("range {range} mm: worst {ray:.4} mm (ray), {scale:.4} mm (eq. 19, F corrected), {blind:.4} mm (uncorrected)");
        assert!(ray < 0.2 && scale < 0.2, "{ray} {scale}");
        assert!(
            blind > 1.0,
            "without the range the error is visible: {blind}"
        );
    }
}

#[test]
fn a_face_tilted_five_degrees_takes_the_ray_path() {
    let rig = EndFaceRig::paper_like();
    let m = taught(&rig, 200.0, 5.0);
    let s = m.scale.as_ref().unwrap();
    let tilt = s.face_pose.unwrap().tilt_deg;
    assert!((tilt - 5.0).abs() < 0.3, "{tilt}");
    assert!(s.warnings.iter().any(|w| w.code == "face_tilted"));
    let (ray, _) = worst(&rig, &m, 200.0, 5.0, true);
    let (scale, _) = worst(&rig, &scale_only(&m), 200.0, 5.0, true);
    eprintln!("face tilted {tilt:.2}°: worst {ray:.4} mm (ray path), {scale:.4} mm (eq. 19 alone)");
    assert!(ray < 0.2, "{ray}");
    assert!(
        scale > 2.0 * ray,
        "the scale-only path is visibly worse: {scale} vs {ray}"
    );
}

#[test]
fn marks_that_are_missing_or_do_not_match_are_refused() {
    use weldvision_measure::positioning::PositioningError;
    let rig = EndFaceRig::paper_like();
    let m = model(&rig);
    let (face, marks) = EndFace::teaching();
    let pose = rig.pose([15.0, 15.0], 200.0, 2.0, 0.0);
    let image = rig.render(&face, &pose, 1).unwrap();
    // A layout that is not the one imaged.
    let wrong = vec![[0.0, 0.0], [20.0, 0.0], [0.0, 45.0], [33.0, 12.0]];
    let err = teach(&m, &image, &wrong, 200.0, ORIGIN_ROBOT).unwrap_err();
    assert!(matches!(err, PositioningError::Unmatched(_)), "{err}");
    // No marks at all.
    let blank = rig
        .render(&EndFace::with_target([100.0, 100.0], 1.0), &pose, 2)
        .unwrap();
    let err = teach(&m, &blank, &marks, 200.0, ORIGIN_ROBOT).unwrap_err();
    assert!(matches!(err, PositioningError::MarksNotFound(_)), "{err}");
    // A zero or negative range.
    for r in [0.0, -5.0, f64::NAN] {
        let err = teach(&m, &image, &marks, r, ORIGIN_ROBOT).unwrap_err();
        assert!(err.to_string().contains("range_mm"), "{err}");
    }
    // Frames: a negative range and a frame without a target are warnings, not positions.
    let m = taught(&rig, 200.0, 0.0);
    let gauge = PositionGauge::new(
        &m,
        PositionRequest {
            target: TargetChoice::Largest,
            z_mm: 300.0,
            template: None,
        },
        None,
    )
    .unwrap();
    let header = FrameHeader {
        range_mm: Some(-1.0),
        ..Default::default()
    };
    let mut w = Vec::new();
    assert!(gauge
        .measure(&image, Some(&header), &mut w)
        .unwrap()
        .0
        .is_none());
    assert_eq!(w[0].code, "invalid_range");
    let mut w = Vec::new();
    assert!(gauge.measure(&blank, None, &mut w).unwrap().0.is_none());
    assert_eq!(w[0].code, "target_not_found", "{w:?}");
}

/// The paper's own teaching data: marks known only by their distances (eq. 13), the camera
/// square and unrolled. Eq. 19 as printed then maps targets within a tenth of a millimetre.
#[test]
fn marks_known_by_distances_alone_teach_eq_19() {
    use weldvision_measure::positioning::teach_from_distances;
    let rig = EndFaceRig::paper_like();
    let mut m = model(&rig);
    let (face, marks) = EndFace::teaching();
    let pose = rig.pose([15.0, 15.0], 200.0, 0.0, 0.0);
    let image = rig.render(&face, &pose, 3).unwrap();
    let pairs: Vec<(usize, usize, f64)> = (0..marks.len())
        .flat_map(|a| (a + 1..marks.len()).map(move |b| (a, b)))
        .map(|(a, b)| {
            let d = (marks[a][0] - marks[b][0]).hypot(marks[a][1] - marks[b][1]);
            (a, b, d)
        })
        .collect();
    let s = teach_from_distances(&m, &image, &pairs, 200.0, ORIGIN_ROBOT).unwrap();
    assert!(s.face_pose.is_none() && s.rotation_deg == 0.0);
    assert!(s.warnings.iter().any(|w| w.code == "distances_only"));
    // Mark 0 is where the layout puts it.
    let mark0 = rig.pixel(&pose, [0.0, 0.0]).unwrap();
    let got = s.marks[0].pixel;
    assert!(
        (got[0] - mark0[0]).hypot(got[1] - mark0[1]) < 0.3,
        "{got:?} vs {mark0:?}"
    );
    m.scale = Some(s);
    let gauge = PositionGauge::new(
        &m,
        PositionRequest {
            target: TargetChoice::Largest,
            z_mm: 300.0,
            template: None,
        },
        None,
    )
    .unwrap();
    let mut worst = 0f64;
    for (k, at) in targets().into_iter().enumerate() {
        let frame = rig
            .render(&EndFace::with_target(at, 1.5), &pose, 40 + k as u64)
            .unwrap();
        let mut w = Vec::new();
        let p = gauge.measure(&frame, None, &mut w).unwrap().0.unwrap();
        assert_eq!(p.path, PositionPath::Scale);
        let truth = [ORIGIN_ROBOT[0] + at[0], ORIGIN_ROBOT[1] + at[1]];
        worst = worst.max((p.robot_mm[0] - truth[0]).hypot(p.robot_mm[1] - truth[1]));
    }
    eprintln!("distances only (eq. 13 + eq. 19 as printed): worst {worst:.4} mm");
    assert!(worst < 0.1, "{worst}");
}

/// The target picked by template, and by nearness to the image centre, among distractors.
#[test]
fn the_target_by_template_or_nearest_the_centre() {
    let rig = EndFaceRig::paper_like();
    let m = taught(&rig, 200.0, 0.0);
    let pose = rig.pose([15.0, 15.0], 200.0, 2.0, 0.0);
    // A small dot near the centre, a big one off it, and a ring-less square-ish target: dots only
    // differ in size, so "largest" and "nearest_centre" pick different ones.
    let face = EndFace {
        centre_mm: [15.0, 15.0],
        radius_mm: 25.0,
        dots: vec![([16.0, 14.0], 1.0), ([3.0, 27.0], 2.5)],
    };
    let frame = rig.render(&face, &pose, 50).unwrap();
    let pick = |target: TargetChoice, template: Option<opencv::core::Mat>| {
        let gauge = PositionGauge::new(
            &m,
            PositionRequest {
                target,
                z_mm: 300.0,
                template: None,
            },
            template,
        )
        .unwrap();
        let mut w = Vec::new();
        let p = gauge.measure(&frame, None, &mut w).unwrap().0.unwrap();
        [
            p.robot_mm[0] - ORIGIN_ROBOT[0],
            p.robot_mm[1] - ORIGIN_ROBOT[1],
        ]
    };
    let near = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) < 0.1;
    assert!(near(pick(TargetChoice::Largest, None), [3.0, 27.0]));
    assert!(near(pick(TargetChoice::NearestCentre, None), [16.0, 14.0]));
    // The template: the big dot cut from another rendering of it elsewhere on the face.
    let elsewhere = rig
        .render(&EndFace::with_target([15.0, 15.0], 2.5), &pose, 51)
        .unwrap();
    let c = rig.pixel(&pose, [15.0, 15.0]).unwrap();
    let (x, y) = (c[0].round() as i32 - 15, c[1].round() as i32 - 15);
    let template = opencv::core::Mat::roi(&elsewhere, opencv::core::Rect::new(x, y, 31, 31))
        .unwrap()
        .try_clone()
        .unwrap();
    let got = pick(TargetChoice::Template, Some(template));
    eprintln!("template target at {got:?} (truth [3, 27])");
    assert!(
        near(got, [3.0, 27.0]) || (got[0] - 3.0).hypot(got[1] - 27.0) < 0.3,
        "{got:?}"
    );
}
