//! Bead width against rendered truth and on real footage: the tracker's edge curves through the true posed model onto
//! the work surface (mean, local, min and max widths against the renderer's truth), real Xiris weld-camera frames
//! against a reference marked from intensity profiles (`tests/reference/`), frames with no bead. Owns only these tests.

use std::time::Instant;

use nalgebra::Vector3;
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use weldvision_measure::width_profile::{profile, ProfileOptions};
use weldvision_synth::bead::{BeadOptions, BeadScene};
use weldvision_vision::width::{WidthConfig, WidthTracker};

/// One frame's width against truth, mm.
#[derive(Debug, Default)]
struct Errors {
    mean: Vec<f64>,
    local: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    /// (confidence, |error of the mean|) of every measured frame.
    confidence: Vec<(f64, f64)>,
    lost: Vec<usize>,
    ms_per_frame: f64,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

impl Errors {
    fn report(&self, name: &str) {
        let worst = self.mean.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "{name}: {} measured, {} lost; mean width MAE {:.4} mm (worst {worst:.4}); local widths MAE {:.4} mm; \
             min MAE {:.4}, max MAE {:.4} mm; tracker {:.2} ms/frame (this build)",
            self.mean.len(),
            self.lost.len(),
            mean(&self.mean),
            mean(&self.local),
            mean(&self.min),
            mean(&self.max),
            self.ms_per_frame
        );
        // Confidence against error, in bands: a low confidence should mean a doubtful width.
        for (lo, hi) in [(0.0, 0.5), (0.5, 0.8), (0.8, 1.01)] {
            let e: Vec<f64> = self
                .confidence
                .iter()
                .filter(|c| c.0 >= lo && c.0 < hi)
                .map(|c| c.1)
                .collect();
            if !e.is_empty() {
                eprintln!(
                    "  confidence {lo:.1}–{hi:.1}: {} frames, mean |error| {:.4} mm",
                    e.len(),
                    mean(&e)
                );
            }
        }
    }
}

/// Runs a tracker over the scene and compares every section with the renderer's truth there.
fn run(scene: &BeadScene, config: WidthConfig, tamper: impl Fn(usize, &mut Mat)) -> Errors {
    let model = crate::common::posed(scene.rig.truth()).expect("the rig's pose is a rotation");
    let mut tracker =
        WidthTracker::new(config, scene.rig.width as u32, scene.rig.height as u32).unwrap();
    let mut out = Errors::default();
    let mut spent = 0.0;
    for (k, frame) in scene.frames.iter().enumerate() {
        let mut img = frame.image.clone();
        tamper(k, &mut img);
        let t = Instant::now();
        let f = tracker.measure(&img).unwrap();
        spent += t.elapsed().as_secs_f64();
        let Some(curves) = &f.curves else {
            assert!(!f.warnings.is_empty(), "frame {k}: no edges and no warning");
            eprintln!("frame {k}: {:?}", f.warnings);
            out.lost.push(k);
            continue;
        };
        let p = match profile(&model, curves, &ProfileOptions::default()) {
            Ok(p) => p,
            Err(e) => {
                eprintln!(
                    "frame {k}: {e} ({} and {} points: {:?} … {:?})",
                    curves[0].len(),
                    curves[1].len(),
                    curves[0].first(),
                    curves[0].last()
                );
                out.lost.push(k);
                continue;
            }
        };
        let mm = p.mm.expect("a posed model gives mm");
        // The truth at each section: its middle on the work surface, along the bead.
        let mut truths = Vec::new();
        for s in &p.sections {
            let truth =
                crate::common::truth_at_section(scene, frame, &s.edges_px).expect("on the plane");
            out.local.push((s.mm.unwrap() - truth).abs());
            truths.push(truth);
        }
        let tmean = mean(&truths);
        let tmin = truths.iter().cloned().fold(f64::INFINITY, f64::min);
        let tmax = truths.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e = (mm.mean - tmean).abs();
        if e > 0.02 {
            eprintln!(
                "frame {k}: mean {:.4} mm against {tmean:.4} mm over {} sections, confidence {:.2}, {:?}",
                mm.mean,
                p.sections.len(),
                f.confidence,
                f.warnings
            );
        }
        out.mean.push(e);
        out.min.push((mm.min - tmin).abs());
        out.max.push((mm.max - tmax).abs());
        out.confidence.push((f.confidence, e));
    }
    out.ms_per_frame = 1000.0 * spent / scene.frames.len() as f64;
    out
}

fn seeded(scene: &BeadScene) -> WidthConfig {
    WidthConfig {
        seeds: Some(scene.edge_midpoints_px(0).expect("the edges are in view")),
    }
}

#[test]
fn seeded_width_over_120_frames_is_within_five_microns() {
    let scene = BeadScene::generate(120, 11, 0.0, &BeadOptions::default()).unwrap();
    let r = run(&scene, seeded(&scene), |_, _| {});
    r.report("easy, seeded, 0°, 120 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mean(&r.mean) <= 0.005, "MAE {} mm", mean(&r.mean));
    assert!(r.confidence.iter().all(|c| c.0 > 0.5));
}

#[test]
fn seeded_width_at_sixty_degrees() {
    let scene = BeadScene::generate(60, 23, 60.0, &BeadOptions::default()).unwrap();
    let r = run(&scene, seeded(&scene), |_, _| {});
    r.report("easy, seeded, 60°, 60 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mean(&r.mean) <= 0.005, "MAE {} mm", mean(&r.mean));
}

#[test]
fn without_seeds_the_bead_is_found_and_measured() {
    let scene = BeadScene::generate(60, 5, -25.0, &BeadOptions::default()).unwrap();
    let r = run(&scene, WidthConfig { seeds: None }, |_, _| {});
    r.report("easy, automatic, −25°, 60 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mean(&r.mean) <= 0.005, "MAE {} mm", mean(&r.mean));
}

/// The harder set: rippled edges (±0.12 mm), heat tint, glare over both edges, half
/// the contrast, soft toes, travel blur, vignetting.
#[test]
fn rippled_low_contrast_beads_are_measured_section_by_section() {
    for (seed, angle, config) in [(31u64, 0.0, true), (47, 35.0, true), (53, -20.0, false)] {
        let scene = BeadScene::generate(120, seed, angle, &BeadOptions::harder()).unwrap();
        let config = if config {
            seeded(&scene)
        } else {
            WidthConfig { seeds: None }
        };
        let r = run(&scene, config, |_, _| {});
        let name = format!(
            "harder, {}, {angle}°, 120 frames",
            if config.seeds.is_some() {
                "seeded"
            } else {
                "automatic"
            }
        );
        r.report(&name);
        let measured = r.mean.len() as f64 / 120.0;
        assert!(
            measured >= 0.98,
            "{name}: a width on {:.1} % of frames",
            100.0 * measured
        );
        assert!(
            mean(&r.mean) <= 0.02,
            "{name}: mean width MAE {}",
            mean(&r.mean)
        );
        assert!(
            mean(&r.local) <= 0.05,
            "{name}: local MAE {}",
            mean(&r.local)
        );
        assert!(
            mean(&r.min) <= 0.05 && mean(&r.max) <= 0.05,
            "{name}: min/max"
        );
    }
}

#[test]
fn an_edge_blanked_in_one_frame_is_reported_lost_and_found_again() {
    let scene = BeadScene::generate(24, 3, 20.0, &BeadOptions::default()).unwrap();
    let rig = &scene.rig;
    let cw = rig.cw();
    let blank_at = 12;
    // Paint over the second edge (a 2 mm strip along it) with the base metal's grey.
    let strip = |k: usize| -> Vector<Point> {
        let [a, b] = scene.frames[k].edges_grid_mm[1];
        let d = nalgebra::Vector2::new(b[0] - a[0], b[1] - a[1]).normalize();
        let n = nalgebra::Vector2::new(-d.y, d.x);
        let c = nalgebra::Vector2::new((a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0);
        let corner = |s: f64, t: f64| {
            let p = c + d * s + n * t;
            let q = rig
                .camera
                .project(&cw.apply(&Vector3::new(p.x, p.y, 0.0)))
                .unwrap();
            Point::new(q.x.round() as i32, q.y.round() as i32)
        };
        Vector::from_iter([
            corner(-30.0, -1.0),
            corner(30.0, -1.0),
            corner(30.0, 1.0),
            corner(-30.0, 1.0),
        ])
    };
    let paint = |k: usize, img: &mut Mat| {
        if k == blank_at {
            imgproc::fill_convex_poly(img, &strip(k), Scalar::all(82.0), imgproc::LINE_8, 0)
                .unwrap();
        }
    };
    let r = run(&scene, seeded(&scene), paint);
    r.report("easy, seeded, 20°, edge 2 blanked in frame 12");
    assert_eq!(r.lost, vec![blank_at]);
    assert!(mean(&r.mean) <= 0.005, "MAE {} mm", mean(&r.mean));

    // And the warning says which edge.
    let mut tracker = WidthTracker::new(seeded(&scene), 800, 600).unwrap();
    for k in 0..=blank_at {
        let mut img = scene.frames[k].image.clone();
        paint(k, &mut img);
        let f = tracker.measure(&img).unwrap();
        if k == blank_at {
            assert!(f.edges.is_none() && f.curves.is_none() && f.confidence == 0.0);
            let lost: Vec<_> = f.warnings.iter().filter(|w| w.0 == "edge_lost").collect();
            assert_eq!(lost.len(), 1, "{:?}", f.warnings);
            assert!(lost[0].1.contains("edge 2"), "{}", lost[0].1);
        }
    }
}

fn read_grey(path: &std::path::Path) -> Mat {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    opencv::imgcodecs::imdecode(
        &Vector::<u8>::from_slice(&bytes),
        opencv::imgcodecs::IMREAD_GRAYSCALE,
    )
    .unwrap()
}

#[test]
fn frames_with_no_bead_answer_no_width_with_a_warning() {
    let Some(dir) = weldvision_testkit::real_data(
        "frames_with_no_bead_answer_no_width_with_a_warning",
        "weld-pool-highspeed",
    ) else {
        return;
    };
    let files = weldvision_testkit::jpgs(&dir);
    assert_eq!(files.len(), 10);
    let mut sequence = WidthTracker::new(WidthConfig::default(), 512, 512).unwrap();
    for p in &files {
        let img = read_grey(p);
        assert_eq!((img.cols(), img.rows()), (512, 512));
        let mut fresh = WidthTracker::new(WidthConfig::default(), 512, 512).unwrap();
        for t in [&mut fresh, &mut sequence] {
            let f = t.measure(&img).unwrap();
            let name = p.file_name().unwrap().to_string_lossy();
            eprintln!(
                "{name}: {:?}, confidence {:.2}",
                f.warnings.iter().map(|w| w.0).collect::<Vec<_>>(),
                f.confidence
            );
            assert!(
                f.curves.is_none() || f.confidence < 0.5,
                "{name}: a confident width on a frame with no bead ({:.2})",
                f.confidence
            );
            assert!(!f.warnings.is_empty(), "{name}: no warning");
            assert!((0.0..=1.0).contains(&f.confidence));
        }
    }
}

/// One reference column: x, and the band's top edge y and width (px) by each of the reference's
/// two edge definitions (`xiris_reference.py`).
struct Column {
    x: f64,
    /// The steepest fall and rise of grey.
    steepest: (f64, f64),
    /// The half-level crossings.
    half: (f64, f64),
}

/// What a reference column's width is taken to be.
#[derive(Clone, Copy, Debug)]
enum Definition {
    Steepest,
    HalfLevel,
    /// The two definitions' mean: what the tracker is held to, since where they differ (an edge
    /// that falls as a ramp several px long) either is as good a reading of the edge.
    Mean,
}

impl Column {
    /// (top y, width) by `d`.
    fn by(&self, d: Definition) -> (f64, f64) {
        match d {
            Definition::Steepest => self.steepest,
            Definition::HalfLevel => self.half,
            Definition::Mean => (
                0.5 * (self.steepest.0 + self.half.0),
                0.5 * (self.steepest.1 + self.half.1),
            ),
        }
    }
}

/// The reference widths of the Xiris frames (`tests/reference/xiris_reference.json`).
struct Reference {
    /// (frame, its columns).
    frames: Vec<(usize, Vec<Column>)>,
}

fn xiris_reference() -> Reference {
    let v: serde_json::Value =
        serde_json::from_str(include_str!("../reference/xiris_reference.json")).unwrap();
    let frames = v["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let cols = f["columns"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| Column {
                    x: c["x"].as_f64().unwrap(),
                    steepest: (c["top"].as_f64().unwrap(), c["width_px"].as_f64().unwrap()),
                    half: (
                        c["half_top"].as_f64().unwrap(),
                        c["half_width_px"].as_f64().unwrap(),
                    ),
                })
                .collect();
            (f["frame"].as_u64().unwrap() as usize, cols)
        })
        .collect();
    Reference { frames }
}

/// Per reference frame, the mean |tracker − reference| over the reference columns the run
/// covers (None when it covers none), by each definition.
struct XirisErrors {
    steepest: Vec<Option<f64>>,
    half: Vec<Option<f64>>,
    mean: Vec<Option<f64>>,
}

/// Tracks the whole clip (turned a quarter when `turned`); returns the share of frames with a
/// width and the errors against the reference frames.
fn xiris_run(
    dir: &std::path::Path,
    seeds: Option<[[f64; 2]; 2]>,
    turned: bool,
) -> (f64, XirisErrors) {
    let files = weldvision_testkit::jpgs(dir);
    assert_eq!(files.len(), 150);
    let reference = xiris_reference();
    let (w, h) = (640u32, 480u32);
    // Turned a quarter clockwise: (x, y) → (h − 1 − y, x).
    let turn = |p: [f64; 2]| {
        if turned {
            [h as f64 - 1.0 - p[1], p[0]]
        } else {
            p
        }
    };
    let size = if turned { (h, w) } else { (w, h) };
    let seeds = seeds.map(|[a, b]| [turn(a), turn(b)]);
    let mut tracker = WidthTracker::new(WidthConfig { seeds }, size.0, size.1).unwrap();
    let model = nominal_model(size.0, size.1);
    let mut measured = 0usize;
    let mut errors = XirisErrors {
        steepest: Vec::new(),
        half: Vec::new(),
        mean: Vec::new(),
    };
    for (k, path) in files.iter().enumerate() {
        let mut img = read_grey(path);
        if turned {
            let mut t = Mat::default();
            opencv::core::rotate(&img, &mut t, opencv::core::ROTATE_90_CLOCKWISE).unwrap();
            img = t;
        }
        let f = tracker.measure(&img).unwrap();
        let p = f
            .curves
            .as_ref()
            .and_then(|c| profile(&model, c, &ProfileOptions::default()).ok());
        if p.is_some() {
            measured += 1;
        }
        let Some((_, cols)) = reference.frames.iter().find(|r| r.0 == k) else {
            continue;
        };
        let Some(p) = p else {
            eprintln!("reference frame {k}: no width ({:?})", f.warnings);
            errors.steepest.push(None);
            errors.half.push(None);
            errors.mean.push(None);
            continue;
        };
        // Each reference column against the section whose middle is nearest it.
        let error = |d: Definition| {
            let mut diffs = Vec::new();
            for c in cols {
                let (top, width) = c.by(d);
                let at = turn([c.x, top + width / 2.0]);
                let nearest = p
                    .sections
                    .iter()
                    .map(|s| {
                        let m = crate::common::section_mid(&s.edges_px);
                        (
                            ((m[0] - at[0]).powi(2) + (m[1] - at[1]).powi(2)).sqrt(),
                            s.px,
                        )
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((_, px)) = nearest.filter(|n| n.0 < 8.0) {
                    diffs.push(px - width);
                }
            }
            let e = (!diffs.is_empty()).then(|| (mean(&diffs)).abs());
            if e.is_none_or(|e| e > 2.0) {
                eprintln!(
                    "reference frame {k}, {d:?}: off by {e:?} px ({diffs:?}), confidence {:.2}",
                    f.confidence
                );
            }
            e
        };
        errors.steepest.push(error(Definition::Steepest));
        errors.half.push(error(Definition::HalfLevel));
        errors.mean.push(error(Definition::Mean));
    }
    (measured as f64 / files.len() as f64, errors)
}

/// The README's nominal pinhole for footage with no calibration: f 800 px, centred, no pose.
fn nominal_model(w: u32, h: u32) -> weldvision_api::Model {
    let mut m = weldvision_synth::torch::TorchRig::paw_like(18.0)
        .truth()
        .model;
    m.image_size = weldvision_api::ImageSize {
        width: w,
        height: h,
    };
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    m.k = [[800.0, 0.0, cx], [0.0, 800.0, cy], [0.0, 0.0, 1.0]];
    m.dist = vec![0.0; 5];
    m
}

fn xiris_check(name: &str, seeds: Option<[[f64; 2]; 2]>, turned: bool) {
    let Some(dir) =
        weldvision_testkit::real_data(&format!("real_weld_footage ({name})"), "weld-bead-xiris")
    else {
        return;
    };
    let (share, errors) = xiris_run(&dir, seeds, turned);
    let within = |e: &[Option<f64>]| {
        e.iter().filter(|e| e.is_some_and(|e| e <= 2.0)).count() as f64 / e.len() as f64
    };
    let found: Vec<f64> = errors.mean.iter().flatten().cloned().collect();
    eprintln!(
        "Xiris {name}: a width on {:.1} % of 150 frames; within 2 px of the reference on {:.1} % of {} reference frames \
         (mean |error| {:.2} px where compared; by the steepest edges alone {:.1} %, by the half-level ones {:.1} %)",
        100.0 * share,
        100.0 * within(&errors.mean),
        errors.mean.len(),
        mean(&found),
        100.0 * within(&errors.steepest),
        100.0 * within(&errors.half),
    );
    let need = if seeds.is_some() { 0.97 } else { 0.90 };
    assert!(
        share >= need,
        "{name}: a width on {:.1} % of frames",
        100.0 * share
    );
    assert!(
        within(&errors.mean) >= 0.97,
        "{name}: within 2 px on {:.1} %",
        100.0 * within(&errors.mean)
    );
}

/// Seeds one on each edge of the band in frame 0 at x = 500 (from the reference).
const XIRIS_SEEDS: [[f64; 2]; 2] = [[500.0, 120.0], [500.0, 150.7]];

#[test]
fn real_weld_footage_with_seeds() {
    xiris_check("seeded", Some(XIRIS_SEEDS), false);
}

#[test]
fn real_weld_footage_without_seeds() {
    xiris_check("automatic", None, false);
}

#[test]
fn real_weld_footage_turned_a_quarter() {
    xiris_check("seeded, turned 90°", Some(XIRIS_SEEDS), true);
    xiris_check("automatic, turned 90°", None, true);
}

/// Confidence means doubt: the harder set under more and more sensor noise; the confidence
/// falls as the width's error grows, and frames below 0.5 are the doubtful ones.
#[test]
fn confidence_falls_as_the_error_grows() {
    use weldvision_synth::RenderOptions;
    let mut rows = Vec::new();
    let mut all: Vec<(f64, f64)> = Vec::new();
    for noise in [2.0, 12.0, 24.0, 40.0] {
        let opts = BeadOptions {
            render: RenderOptions {
                noise,
                ..BeadOptions::harder().render
            },
            ..BeadOptions::harder()
        };
        let scene = BeadScene::generate(30, 61, 10.0, &opts).unwrap();
        let r = run(&scene, seeded(&scene), |_, _| {});
        r.report(&format!("harder, noise σ {noise} grey"));
        let conf = mean(&r.confidence.iter().map(|c| c.0).collect::<Vec<_>>());
        rows.push((noise, conf, mean(&r.mean), r.lost.len()));
        all.extend(&r.confidence);
    }
    for (noise, conf, mae, lost) in &rows {
        eprintln!("noise σ {noise:>4}: mean confidence {conf:.2}, mean width MAE {mae:.4} mm, {lost} lost");
    }
    // More noise, less confidence, at every step until there is none left (under 0.05: both
    // steps are doubtful frames; noisy edges traced with the wider along-edge mean are measured
    // at σ 40 where they were lost, at 0.01-0.03); the error grows overall.
    for w in rows.windows(2) {
        assert!(
            w[1].1 < w[0].1 || w[0].1.max(w[1].1) < 0.05,
            "confidence {:.2} → {:.2}",
            w[0].1,
            w[1].1
        );
    }
    assert!(
        rows[3].2 > rows[0].2,
        "error {:.4} → {:.4}",
        rows[0].2,
        rows[3].2
    );
    let band = |lo: f64, hi: f64| {
        let e: Vec<f64> = all
            .iter()
            .filter(|c| c.0 >= lo && c.0 < hi)
            .map(|c| c.1)
            .collect();
        (e.len(), mean(&e))
    };
    let (low, high) = (band(0.0, 0.5), band(0.8, 1.01));
    eprintln!(
        "confidence < 0.5: {} frames, MAE {:.4} mm; ≥ 0.8: {} frames, MAE {:.4} mm",
        low.0, low.1, high.0, high.1
    );
    if low.0 > 0 && high.0 > 0 {
        assert!(low.1 > high.1, "doubtful frames are not worse");
    }
}
