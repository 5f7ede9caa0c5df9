//! Bead width against rendered truth (PAW paper IV-C): the tracker's raw-pixel edges through the true posed model
//! onto the work surface, over long synthetic sequences, plus robustness on real weld frames. Owns only these tests.

use std::time::Instant;

use nalgebra::Vector3;
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use weldvision::synth::bead::{BeadOptions, BeadScene};
use weldvision::synth::RenderOptions;
use weldvision::tool_pose::width_on_plane;
use weldvision::vision::width::{WidthConfig, WidthTracker};

struct Run {
    /// (frame, |measured − true| mm) of every measured frame.
    errors: Vec<(usize, f64)>,
    lost: Vec<usize>,
    confidence: Vec<f64>,
    /// |error| of the width between the two Hough segments alone (the paper's coarse lines).
    hough_only: Vec<f64>,
    ms_per_frame: f64,
}

impl Run {
    fn report(&self, name: &str) -> (f64, f64, f64) {
        let mut e: Vec<f64> = self.errors.iter().map(|x| x.1).collect();
        e.sort_by(|a, b| a.total_cmp(b));
        let mae = e.iter().sum::<f64>() / e.len().max(1) as f64;
        let p95 = e
            .get((e.len() * 95).div_ceil(100).saturating_sub(1))
            .copied()
            .unwrap_or(f64::NAN);
        let worst = self
            .errors
            .iter()
            .cloned()
            .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        let conf = self.confidence.iter().sum::<f64>() / self.confidence.len().max(1) as f64;
        let hough = self.hough_only.iter().sum::<f64>() / self.hough_only.len().max(1) as f64;
        eprintln!(
            "{name}: {} frames measured, {} lost; MAE {:.4} mm, p95 {:.4} mm, worst {:.4} mm (frame {}); \
             mean confidence {conf:.2}; Hough segments alone: MAE {hough:.4} mm; tracker {:.2} ms/frame (this build)",
            self.errors.len(),
            self.lost.len(),
            mae,
            p95,
            worst.1,
            worst.0,
            self.ms_per_frame
        );
        (mae, p95, worst.1)
    }
}

/// Runs a tracker over the scene; `tamper` may change a frame before it is measured.
fn run(scene: &BeadScene, config: WidthConfig, tamper: impl Fn(usize, &mut Mat)) -> Run {
    let model = scene
        .rig
        .posed_model()
        .expect("the rig's pose is a rotation");
    let mut tracker =
        WidthTracker::new(config, scene.rig.width as u32, scene.rig.height as u32).unwrap();
    let mut out = Run {
        errors: vec![],
        lost: vec![],
        confidence: vec![],
        hough_only: vec![],
        ms_per_frame: 0.0,
    };
    let mut spent = 0.0;
    for (k, frame) in scene.frames.iter().enumerate() {
        let mut img = frame.image.clone();
        tamper(k, &mut img);
        let t = Instant::now();
        let f = tracker.measure(&img).unwrap();
        spent += t.elapsed().as_secs_f64();
        match &f.edges {
            Some([a, b]) => {
                let w = width_on_plane(&model, a, b).unwrap();
                out.errors.push((k, (w.mm - frame.width_mm).abs()));
                if (w.mm - frame.width_mm).abs() > 0.01 {
                    eprintln!(
                        "frame {k}: width {:.4} mm against {:.4} mm, confidence {:.2}, {:?}",
                        w.mm, frame.width_mm, f.confidence, f.warnings
                    );
                }
                out.confidence.push(f.confidence);
                if let [s0, s1] = f.debug.chosen_lines[..] {
                    if let Ok(h) = width_on_plane(&model, &s0, &s1) {
                        out.hough_only.push((h.mm - frame.width_mm).abs());
                    }
                }
            }
            None => {
                assert!(!f.warnings.is_empty(), "frame {k}: no edges and no warning");
                eprintln!("frame {k}: {:?}", f.warnings);
                out.lost.push(k);
            }
        }
    }
    out.ms_per_frame = 1000.0 * spent / scene.frames.len() as f64;
    out
}

#[test]
fn seeded_width_over_120_frames_is_within_twenty_microns() {
    let scene = BeadScene::generate(120, 11, 0.0, &BeadOptions::default()).unwrap();
    let widths: Vec<f64> = scene.frames.iter().map(|f| f.width_mm).collect();
    let (lo, hi) = widths
        .iter()
        .fold((f64::MAX, f64::MIN), |a, &w| (a.0.min(w), a.1.max(w)));
    eprintln!("true widths {lo:.3}–{hi:.3} mm");
    let r = run(
        &scene,
        WidthConfig {
            seeds: Some(scene.edge_midpoints_px(0).expect("the edges are in view")),
        },
        |_, _| {},
    );
    let (mae, _, _) = r.report("seeded, 0°, 120 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mae <= 0.02, "MAE {mae} mm");
    assert!(r.confidence.iter().all(|&c| c > 0.5));
}

#[test]
fn seeded_width_at_sixty_degrees() {
    let scene = BeadScene::generate(60, 23, 60.0, &BeadOptions::default()).unwrap();
    let r = run(
        &scene,
        WidthConfig {
            seeds: Some(scene.edge_midpoints_px(0).expect("the edges are in view")),
        },
        |_, _| {},
    );
    let (mae, _, _) = r.report("seeded, 60°, 60 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mae <= 0.02, "MAE {mae} mm");
}

#[test]
fn a_harsher_scene_still_measures_within_twenty_microns() {
    // Three times the noise, more blur, half the contrast, a wider toe, wavier edges, spatter.
    let opts = BeadOptions {
        base: 0.40,
        bead: 0.56,
        toe_mm: 0.08,
        edge_wave_mm: 0.02,
        spatter: 25,
        render: RenderOptions {
            noise: 6.0,
            blur_px: 1.2,
            ..RenderOptions::default()
        },
        ..BeadOptions::default()
    };
    let scene = BeadScene::generate(60, 41, 30.0, &opts).unwrap();
    let r = run(
        &scene,
        WidthConfig {
            seeds: Some(scene.edge_midpoints_px(0).expect("the edges are in view")),
        },
        |_, _| {},
    );
    let (mae, _, _) = r.report("seeded, 30°, harsh, 60 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mae <= 0.02, "MAE {mae} mm");
}

#[test]
fn without_seeds_the_bead_is_found_and_measured() {
    let scene = BeadScene::generate(60, 5, -25.0, &BeadOptions::default()).unwrap();
    let r = run(&scene, WidthConfig { seeds: None }, |_, _| {});
    let (mae, _, _) = r.report("automatic, −25°, 60 frames");
    assert!(r.lost.is_empty(), "frames lost: {:?}", r.lost);
    assert!(mae <= 0.02, "MAE {mae} mm");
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
    let r = run(
        &scene,
        WidthConfig {
            seeds: Some(scene.edge_midpoints_px(0).expect("the edges are in view")),
        },
        |k, img| {
            if k == blank_at {
                imgproc::fill_convex_poly(img, &strip(k), Scalar::all(82.0), imgproc::LINE_8, 0)
                    .unwrap();
            }
        },
    );
    r.report("seeded, 20°, edge 2 blanked in frame 12");
    assert_eq!(r.lost, vec![blank_at]);
    let after = r
        .errors
        .iter()
        .find(|e| e.0 == blank_at + 1)
        .expect("the next frame is measured");
    assert!(
        after.1 < 0.02,
        "first frame after the loss off by {} mm",
        after.1
    );

    // And the warning says which edge.
    let mut tracker = WidthTracker::new(
        WidthConfig {
            seeds: Some(scene.edge_midpoints_px(0).expect("the edges are in view")),
        },
        800,
        600,
    )
    .unwrap();
    for k in 0..=blank_at {
        let mut img = scene.frames[k].image.clone();
        if k == blank_at {
            imgproc::fill_convex_poly(&mut img, &strip(k), Scalar::all(82.0), imgproc::LINE_8, 0)
                .unwrap();
        }
        let f = tracker.measure(&img).unwrap();
        if k == blank_at {
            assert!(f.edges.is_none() && f.confidence == 0.0);
            let lost: Vec<_> = f.warnings.iter().filter(|w| w.0 == "edge_lost").collect();
            assert_eq!(lost.len(), 1, "{:?}", f.warnings);
            assert!(lost[0].1.contains("edge 2"), "{}", lost[0].1);
        }
    }
}

#[test]
fn real_weld_frames_give_edges_or_a_warning_never_an_error() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/weld-pool-highspeed");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    files.sort();
    assert_eq!(files.len(), 10);
    let mut sequence = WidthTracker::new(WidthConfig::default(), 512, 512).unwrap();
    for p in &files {
        let bytes = std::fs::read(p).unwrap();
        let img = opencv::imgcodecs::imdecode(
            &Vector::<u8>::from_slice(&bytes),
            opencv::imgcodecs::IMREAD_GRAYSCALE,
        )
        .unwrap();
        assert_eq!((img.cols(), img.rows()), (512, 512));
        let mut fresh = WidthTracker::new(WidthConfig::default(), 512, 512).unwrap();
        for t in [&mut fresh, &mut sequence] {
            let f = t.measure(&img).unwrap();
            let name = p.file_name().unwrap().to_string_lossy();
            match &f.edges {
                Some([a, b]) => {
                    assert!(a.len() >= 12 && b.len() >= 12);
                    assert!(a
                        .iter()
                        .chain(b)
                        .all(|q| q[0] >= 0.0 && q[1] >= 0.0 && q[0] < 512.0 && q[1] < 512.0));
                    eprintln!(
                        "{name}: edges of {} and {} points, confidence {:.2}",
                        a.len(),
                        b.len(),
                        f.confidence
                    );
                }
                None => {
                    assert!(!f.warnings.is_empty());
                    eprintln!(
                        "{name}: {:?}",
                        f.warnings.iter().map(|w| w.0).collect::<Vec<_>>()
                    );
                }
            }
            assert!((0.0..=1.0).contains(&f.confidence));
        }
    }
}
