//! Circle grids on real-looking rendered sets (`synth::circle_look`: a 640×512 rig camera, dark
//! exposure, uneven light, clutter, noise, JPEG): found wherever OpenCV's default finds them,
//! calibrated to the truth, and refined centres closer to the true projections than blob
//! centres; the board-plane check on a wide-angle lens (k1 = −0.3).

use std::sync::OnceLock;
use std::time::Instant;

use nalgebra::{Point2, Vector3};
use opencv::core::{Mat, Point2f, Point3f, Ptr, Size, TermCriteria, Vector};
use opencv::features2d::{Feature2D, SimpleBlobDetector, SimpleBlobDetector_Params};
use opencv::prelude::*;
use weldvision_api::{CalibrationOptions, Pattern, PatternKind};
use weldvision_geometry::{CameraModel, Rigid};
use weldvision_measure::calibration::Upload;
use weldvision_synth::circle_look::{self, CircleLook};
use weldvision_synth::{CalibScene, RenderOptions, Renderer};
use weldvision_vision::board_plane::{fit_plane, fit_plane_radial};
use weldvision_vision::circles::{circles_with, Centres};
use weldvision_vision::detection::{grid_object_points, Detection};

/// Views in each real-looking set.
const VIEWS: usize = 25;

/// The real set's board (asymmetric 4×11) and a symmetric 7×6 one, with their spacings.
fn pattern(kind: PatternKind) -> Pattern {
    let (cols, rows, square_mm) = match kind {
        PatternKind::AsymmetricCircles => (4, 11, 15.0),
        _ => (7, 6, 20.0),
    };
    Pattern {
        kind,
        cols,
        rows,
        square_mm,
        marker_mm: None,
        dictionary: None,
    }
}

/// A rendered set as the tests share it: the JPEG files and the truth.
struct Set {
    pattern: Pattern,
    camera: CameraModel,
    size: (usize, usize),
    files: Vec<(String, Vec<u8>)>,
    poses: Vec<Rigid>,
}

impl Set {
    fn of(scene: &CalibScene, files: Vec<(String, Vec<u8>)>) -> Self {
        Self {
            pattern: scene.pattern.clone(),
            camera: scene.renderer.camera.clone(),
            size: (scene.renderer.width, scene.renderer.height),
            files,
            poses: scene.views.iter().map(|v| v.grid_to_camera).collect(),
        }
    }

    fn image(&self, i: usize) -> Mat {
        let bytes = Vector::from_slice(&self.files[i].1);
        opencv::imgcodecs::imdecode(&bytes, opencv::imgcodecs::IMREAD_GRAYSCALE).unwrap()
    }

    /// The true images of the circles' centres in view `i`.
    fn truth(&self, i: usize) -> Vec<Point2<f64>> {
        grid_object_points(&self.pattern)
            .iter()
            .map(|o| {
                let p = self.poses[i].apply(&Vector3::new(o[0], o[1], o[2]));
                self.camera.project(&p).unwrap()
            })
            .collect()
    }
}

/// The real-looking set of `kind`, rendered once for all tests.
fn real_set(kind: PatternKind) -> &'static Set {
    static ASYM: OnceLock<Set> = OnceLock::new();
    static SYM: OnceLock<Set> = OnceLock::new();
    let cell = if kind == PatternKind::AsymmetricCircles {
        &ASYM
    } else {
        &SYM
    };
    cell.get_or_init(|| {
        let t = Instant::now();
        let set = circle_look::generate(&pattern(kind), VIEWS, &CircleLook::default(), 7).unwrap();
        eprintln!("{kind:?}: rendered {VIEWS} views in {:?}", t.elapsed());
        Set::of(&set.scene, set.jpeg)
    })
}

/// The wide-angle test camera (1024×768, f = 1000, k1 = −0.3) over the boards the calibration
/// accuracy test uses, PNG; rendered once for all tests.
fn wide_set(kind: PatternKind) -> &'static Set {
    static ASYM: OnceLock<Set> = OnceLock::new();
    static SYM: OnceLock<Set> = OnceLock::new();
    let cell = if kind == PatternKind::AsymmetricCircles {
        &ASYM
    } else {
        &SYM
    };
    cell.get_or_init(|| render_wide(kind))
}

fn render_wide(kind: PatternKind) -> Set {
    let pattern = Pattern {
        square_mm: if kind == PatternKind::AsymmetricCircles {
            12.0
        } else {
            25.0
        },
        ..pattern(kind)
    };
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
    let scene = CalibScene::generate(
        Renderer::new(camera, w, h, 3),
        pattern,
        target.as_ref(),
        12,
        40.0,
        &RenderOptions::default(),
        21,
    )
    .unwrap();
    let files = scene.encode_png().unwrap();
    Set::of(&scene, files)
}

fn grid_flags(p: &Pattern) -> i32 {
    if p.kind == PatternKind::AsymmetricCircles {
        opencv::calib3d::CALIB_CB_ASYMMETRIC_GRID
    } else {
        opencv::calib3d::CALIB_CB_SYMMETRIC_GRID
    }
}

/// `cv2.findCirclesGrid(grey, size, flags)`: OpenCV's grid search over its default blobs.
fn opencv_default_finds(grey: &Mat, p: &Pattern) -> bool {
    let params = SimpleBlobDetector_Params::default().unwrap();
    opencv_finds(grey, p, params, grid_flags(p))
}

/// What the service did before: min area 9, no convexity filter, thresholds 20–235, the plain
/// grid search and then the clustering one.
fn old_parameters_find(grey: &Mat, p: &Pattern) -> bool {
    let mut params = SimpleBlobDetector_Params::default().unwrap();
    params.min_area = 9.0;
    params.max_area = (grey.cols() * grey.rows()) as f32 / (p.cols * p.rows) as f32;
    params.filter_by_convexity = false;
    params.min_threshold = 20.0;
    params.max_threshold = 235.0;
    params.threshold_step = 10.0;
    opencv_finds(grey, p, params, grid_flags(p))
        || opencv_finds(
            grey,
            p,
            params,
            grid_flags(p) | opencv::calib3d::CALIB_CB_CLUSTERING,
        )
}

fn opencv_finds(grey: &Mat, p: &Pattern, params: SimpleBlobDetector_Params, flags: i32) -> bool {
    let blob: Ptr<Feature2D> = SimpleBlobDetector::create(params).unwrap().into();
    let mut centres = Vector::<Point2f>::new();
    let size = Size::new(p.cols as i32, p.rows as i32);
    opencv::calib3d::find_circles_grid(grey, size, &mut centres, flags, Some(&blob)).unwrap()
}

fn uploads(set: &Set) -> Vec<Upload> {
    set.files
        .iter()
        .map(|(file, bytes)| Upload {
            file: file.clone(),
            bytes: bytes.clone(),
        })
        .collect()
}

#[test]
fn real_looking_sets_are_found_wherever_opencvs_default_finds_them() {
    for kind in [PatternKind::AsymmetricCircles, PatternKind::Circles] {
        let set = real_set(kind);
        let p = &set.pattern;
        let (mut by_default, mut by_old, mut by_us) = (0, 0, 0);
        let mut detectors = Vec::new();
        for (i, (file, _)) in set.files.iter().enumerate() {
            let grey = set.image(i);
            let mean = opencv::core::mean(&grey, &opencv::core::no_array()).unwrap()[0];
            assert!((48.0..=62.0).contains(&mean), "{file}: mean grey {mean}");
            let default = opencv_default_finds(&grey, p);
            let ours = weldvision_vision::detect::detect(&grey, p).unwrap();
            assert!(
                !default || ours.is_some(),
                "{kind:?} {file}: OpenCV's default finds the grid, ours does not"
            );
            by_default += usize::from(default);
            by_old += usize::from(old_parameters_find(&grey, p));
            if let Some(d) = ours {
                by_us += 1;
                assert_eq!(d.image_points.len(), p.point_count());
                assert!(d.origin_ambiguous);
                detectors.push(d.detector);
            }
        }
        detectors.sort();
        detectors.dedup();
        eprintln!(
            "{kind:?}: OpenCV default {by_default}/{VIEWS}, ours {by_us}/{VIEWS} ({detectors:?}), the old parameters {by_old}/{VIEWS}"
        );
        // The failure on the real asymmetric set (2 of 50 with the old parameters):
        // clutter and noise make them see two to three times as many blobs as dots (here 7 of
        // 25; 8–14 with other seeds).
        if kind == PatternKind::AsymmetricCircles {
            assert!(by_old < by_us, "{kind:?}: old {by_old}, ours {by_us}");
        }
        assert!(by_us >= by_default);
    }
}

#[test]
fn real_looking_sets_calibrate_to_the_truth() {
    for kind in [PatternKind::AsymmetricCircles, PatternKind::Circles] {
        let set = real_set(kind);
        let t = Instant::now();
        let model = crate::common::calibrate(
            &mut uploads(set),
            &set.pattern,
            &CalibrationOptions::default(),
        )
        .unwrap();
        let c = &set.camera;
        let k = model.k;
        let used = model
            .per_view
            .iter()
            .filter(|v| v.status == weldvision_api::ViewStatus::Used)
            .count();
        let (dfx, dfy) = (k[0][0] / c.fx() - 1.0, k[1][1] / c.fy() - 1.0);
        let (dcx, dcy) = (k[0][2] - c.cx(), k[1][2] - c.cy());
        eprintln!(
            "{kind:?}: fx {:+.4} % fy {:+.4} % cx {dcx:+.3} px cy {dcy:+.3} px, rms {:?}, {used} views used, {:?}",
            100.0 * dfx,
            100.0 * dfy,
            model.rms_px,
            t.elapsed()
        );
        assert!(used >= VIEWS - 2, "{kind:?}: {used} views used");
        assert!(
            dfx.abs() < 1e-3 && dfy.abs() < 1e-3,
            "{kind:?}: fx {dfx}, fy {dfy}"
        );
        assert!(
            dcx.abs() < 1.0 && dcy.abs() < 1.0,
            "{kind:?}: cx {dcx}, cy {dcy}"
        );
        for v in &model.per_view {
            let d = v.detector.as_deref().unwrap_or("none");
            assert!(d.starts_with("circles_"), "{}: {d}", v.file);
        }
    }
}

/// RMS distance of `found` from the nearest true centre, pixels.
fn rms_to_truth(found: &[Point2<f64>], truth: &[Point2<f64>]) -> (f64, usize) {
    let sum: f64 = found
        .iter()
        .map(|p| {
            truth
                .iter()
                .map(|t| (p - t).norm_squared())
                .fold(f64::INFINITY, f64::min)
        })
        .sum();
    (sum, found.len())
}

/// fx, fy, cx, cy errors (relative, relative, px, px) of OpenCV's solve over `dets`.
fn solve_errors(dets: &[Detection], set: &Set) -> [f64; 4] {
    let object: Vector<Vector<Point3f>> = dets.iter().map(|d| d.cv_object_points()).collect();
    let image: Vector<Vector<Point2f>> = dets.iter().map(|d| d.cv_image_points()).collect();
    let (mut k, mut dist) = (Mat::default(), Mat::default());
    let (mut r, mut t) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let criteria = TermCriteria::new(3, 100, 1e-9).unwrap();
    let size = Size::new(set.size.0 as i32, set.size.1 as i32);
    opencv::calib3d::calibrate_camera(
        &object, &image, size, &mut k, &mut dist, &mut r, &mut t, 0, criteria,
    )
    .unwrap();
    let at = |r, c| *k.at_2d::<f64>(r, c).unwrap();
    let c = &set.camera;
    [
        at(0, 0) / c.fx() - 1.0,
        at(1, 1) / c.fy() - 1.0,
        at(0, 2) - c.cx(),
        at(1, 2) - c.cy(),
    ]
}

/// Blob centres against refined ones over a set: the RMS to the truth before and after (the
/// calibrations from either are printed).
fn refinement_gain(set: &Set, what: &str) -> (f64, f64) {
    let p = &set.pattern;
    let (mut before, mut after) = ((0.0, 0), (0.0, 0));
    let (mut blobs, mut refined) = (Vec::new(), Vec::new());
    for i in 0..set.files.len() {
        let grey = set.image(i);
        let truth = set.truth(i);
        let b = circles_with(&grey, p, Centres::Blobs).unwrap();
        let r = circles_with(&grey, p, Centres::Refined).unwrap();
        let (Some(b), Some(r)) = (b, r) else {
            continue;
        };
        let (sb, nb) = rms_to_truth(&b.image_points, &truth);
        let (sr, nr) = rms_to_truth(&r.image_points, &truth);
        before = (before.0 + sb, before.1 + nb);
        after = (after.0 + sr, after.1 + nr);
        blobs.push(b);
        refined.push(r);
    }
    let rms = |(s, n): (f64, usize)| (s / n.max(1) as f64).sqrt();
    let (rb, rr) = (rms(before), rms(after));
    let show = |e: [f64; 4]| {
        format!(
            "fx {:+.4} % fy {:+.4} % cx {:+.3} cy {:+.3}",
            100.0 * e[0],
            100.0 * e[1],
            e[2],
            e[3]
        )
    };
    eprintln!(
        "{what}: {} views; centre RMS to the truth: blobs {rb:.4} px, refined {rr:.4} px; calibration from blobs {}, refined {}",
        blobs.len(),
        show(solve_errors(&blobs, set)),
        show(solve_errors(&refined, set)),
    );
    assert!(
        blobs.len() >= set.files.len() - 2,
        "{what}: {} views",
        blobs.len()
    );
    (rb, rr)
}

#[test]
fn refined_centres_sit_closer_to_the_true_projections() {
    for kind in [PatternKind::AsymmetricCircles, PatternKind::Circles] {
        // Measured: blobs 0.051 px, refined 0.024 px on both real-looking sets (uneven light
        // shifts thresholded blobs; the edge crossings are taken against each ray's own levels).
        let (before, after) = refinement_gain(real_set(kind), &format!("{kind:?} real look"));
        assert!(after < 0.7 * before, "{kind:?}: {before} → {after}");
        // Measured: blobs 0.12 px, refined 0.012 px on the wide lens (big dots, so the image
        // of a circle's centre is well off its ellipse's).
        let (before, after) = refinement_gain(wide_set(kind), &format!("{kind:?} wide angle"));
        assert!(after < 0.3 * before, "{kind:?} wide: {before} → {after}");
    }
}

#[test]
fn a_wide_lens_bends_the_board_past_a_homography_but_not_past_one_radial_term() {
    let set = wide_set(PatternKind::AsymmetricCircles);
    let object = grid_object_points(&set.pattern);
    let size = (set.size.0 as f64, set.size.1 as f64);
    let (mut plain, mut radial) = (Vec::new(), Vec::new());
    for i in 0..set.files.len() {
        let truth = set.truth(i);
        plain.push(fit_plane(&object, &truth, size).unwrap().unwrap().max_px);
        radial.push(
            fit_plane_radial(&object, &truth, size)
                .unwrap()
                .unwrap()
                .max_px,
        );
        let found = weldvision_vision::detect::detect(&set.image(i), &set.pattern).unwrap();
        assert!(found.is_some(), "view {i} not found");
    }
    let max = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    eprintln!(
        "true centres from the plain homography: {:.2}–{:.2} px; through one radial term: {:.3}–{:.3} px",
        min(&plain),
        max(&plain),
        min(&radial),
        max(&radial)
    );
    assert!(min(&plain) > 1.0, "{plain:?}");
    assert!(max(&radial) < 0.15, "{radial:?}");
}
