//! Frames with no bead in them give no confident width: real calibration photos (the udacity
//! chessboards, the hand-eye and laser-plane boards, the dot boards with and without their laser
//! line), real weld-pool frames with no bead, rendered circle grids, and black, burnt-out,
//! noise-only and unlit textured frames. Each is measured by a fresh automatic tracker and, in
//! its folder's order, by one carried from frame to frame. Owns only these tests.

use std::path::{Path, PathBuf};

use opencv::core::{Mat, Vector, CV_8UC1};
use opencv::prelude::*;
use weldvision_api::{Pattern, PatternKind};
use weldvision_geometry::rng::Rng;
use weldvision_synth::circle_look::{self, CircleLook};
use weldvision_vision::width::{WidthConfig, WidthTracker};

/// The images of a folder (JPEG and PNG), sorted by name.
fn images(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg" || e == "png"))
        .collect();
    files.sort();
    files
}

fn decode_grey(bytes: &[u8]) -> Mat {
    opencv::imgcodecs::imdecode(
        &Vector::<u8>::from_slice(bytes),
        opencv::imgcodecs::IMREAD_GRAYSCALE,
    )
    .unwrap()
}

/// A grey frame from a pixel function.
fn frame(w: usize, h: usize, f: impl Fn(usize, usize) -> f64) -> Mat {
    let buf: Vec<u8> = (0..w * h)
        .map(|i| f(i % w, i / w).round().clamp(0.0, 255.0) as u8)
        .collect();
    let m = Mat::from_slice(&buf)
        .unwrap()
        .reshape(1, h as i32)
        .unwrap()
        .try_clone()
        .unwrap();
    assert_eq!(m.typ(), CV_8UC1);
    m
}

/// Black, burnt-out, noise-only (σ 2 and 20) and unlit textured plates (slow waves of a few
/// grey levels, then noise), 800×600.
fn plain_frames() -> Vec<(String, Mat)> {
    let (w, h) = (800, 600);
    let mut out = vec![
        ("black".to_string(), frame(w, h, |_, _| 0.0)),
        ("burnt-out".to_string(), frame(w, h, |_, _| 255.0)),
    ];
    for (k, sigma) in [2.0, 20.0].into_iter().enumerate() {
        let mut rng = Rng::new(40 + k as u64);
        let noise: Vec<f64> = (0..w * h).map(|_| rng.normal()).collect();
        out.push((
            format!("noise σ {sigma}"),
            frame(w, h, |x, y| 128.0 + sigma * noise[y * w + x]),
        ));
    }
    for seed in 0..4u64 {
        let mut rng = Rng::new(90 + seed);
        let level = rng.range(15.0, 120.0);
        let waves: Vec<(f64, f64, f64, f64)> = (0..5)
            .map(|_| {
                let a = rng.range(0.0, std::f64::consts::TAU);
                (
                    a.cos(),
                    a.sin(),
                    rng.range(20.0, 200.0),
                    rng.range(1.0, 6.0),
                )
            })
            .collect();
        let sigma = rng.range(2.0, 12.0);
        let noise: Vec<f64> = (0..w * h).map(|_| rng.normal()).collect();
        out.push((
            format!("unlit plate {seed}"),
            frame(w, h, |x, y| {
                let (x, y) = (x as f64, y as f64);
                let texture: f64 = waves
                    .iter()
                    .map(|(c, s, period, amp)| {
                        amp * ((c * x + s * y) / period * std::f64::consts::TAU).sin()
                    })
                    .sum();
                level + texture + sigma * noise[y as usize * w + x as usize]
            }),
        ));
    }
    out
}

/// Rendered circle grids (the real-looking circle set), JPEG-decoded.
fn circle_frames() -> Vec<(String, Mat)> {
    let pattern = Pattern {
        kind: PatternKind::AsymmetricCircles,
        cols: 4,
        rows: 11,
        square_mm: 15.0,
        marker_mm: None,
        dictionary: None,
    };
    let set = circle_look::generate(&pattern, 6, &CircleLook::default(), 3).unwrap();
    set.jpeg
        .iter()
        .map(|(name, bytes)| (format!("circles {name}"), decode_grey(bytes)))
        .collect()
}

/// Frames where a real band the tracker cannot tell from a bead is found (by a fresh tracker,
/// or one carried over the folder), with why: each is checked to be still found, so that this
/// list shrinks when the tracker learns to tell.
/// Empty since a band found without seeds needs its line to cross the view (the handeye
/// photo's shadow cutting a corner, 0.40 of the smaller side, is refused) and one bright end at
/// most (the dot board's gap between the board and a cabinet, bright desk above and bright floor
/// below, is refused).
const KNOWN: [(&str, &[&str], &str); 0] = [];

/// Measures each group's frames fresh and in sequence; every frame's answer must be no width
/// or one below confidence 0.5, with a warning; the [`KNOWN`] bands are pushed to `known`, any
/// other confident width to `invented`. Returns how many frames were measured.
fn check(
    group: &str,
    frames: &[(String, Mat)],
    known: &mut Vec<String>,
    invented: &mut Vec<String>,
) -> usize {
    let Some((_, first)) = frames.first() else {
        return 0;
    };
    let size = |m: &Mat| (m.cols() as u32, m.rows() as u32);
    let mut sequence = WidthTracker::new(WidthConfig::default(), size(first).0, size(first).1)
        .expect("a tracker for the group's size");
    for (name, img) in frames {
        let (w, h) = size(img);
        let mut fresh = WidthTracker::new(WidthConfig::default(), w, h).unwrap();
        let mut trackers = vec![&mut fresh];
        if size(img) == size(first) {
            trackers.push(&mut sequence);
        }
        for t in trackers {
            let f = t.measure(img).unwrap();
            eprintln!(
                "{group}/{name}: {:?}, confidence {:.2}",
                f.warnings.iter().map(|w| w.0).collect::<Vec<_>>(),
                f.confidence
            );
            let confident = f.curves.is_some() && f.confidence >= 0.5;
            if confident
                && KNOWN
                    .iter()
                    .any(|k| k.0 == group && k.1.contains(&name.as_str()))
            {
                known.push(format!("{group}/{name}"));
                continue;
            }
            if confident {
                invented.push(format!("{group}/{name} ({:.2})", f.confidence));
                continue;
            }
            assert!(!f.warnings.is_empty(), "{group}/{name}: no warning");
            assert!((0.0..=1.0).contains(&f.confidence));
        }
    }
    frames.len()
}

fn folder(test: &str, name: &str) -> Vec<(String, Mat)> {
    let dir = if name == "chessboard-udacity" {
        Some(weldvision_testkit::udacity())
    } else {
        weldvision_testkit::real_data(test, name)
    };
    dir.map(|d| {
        images(&d)
            .iter()
            .map(|p| {
                let bytes = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                let n = p.file_name().unwrap().to_string_lossy().into_owned();
                (n, decode_grey(&bytes))
            })
            .collect()
    })
    .unwrap_or_default()
}

#[test]
fn frames_without_a_bead_get_no_confident_width() {
    let test = "frames_without_a_bead_get_no_confident_width";
    let mut measured = 0;
    let mut known = Vec::new();
    let mut invented = Vec::new();
    let mut looked = Vec::new();
    for name in [
        "chessboard-udacity",
        "handeye-webcam",
        "laser-plane-board",
        "lightplane-dots",
        "weld-pool-highspeed",
    ] {
        let frames = folder(test, name);
        if !frames.is_empty() {
            looked.push(name);
        }
        measured += check(name, &frames, &mut known, &mut invented);
    }
    let rendered = check("rendered", &circle_frames(), &mut known, &mut invented)
        + check("plain", &plain_frames(), &mut known, &mut invented);
    assert!(
        invented.is_empty(),
        "confident widths on frames with no bead: {invented:?}"
    );
    for (group, names, why) in KNOWN {
        for name in names.iter().filter(|_| looked.contains(&group)) {
            assert!(
                known.iter().any(|k| *k == format!("{group}/{name}")),
                "{group}/{name} ({why}) is no longer taken for a bead: take it off KNOWN"
            );
        }
    }
    let real = measured;
    known.sort();
    known.dedup();
    let known_count = known.len();
    eprintln!(
        "{} of {real} real frames and all {rendered} rendered ones without a bead answered \
         without a confident width; {known_count} known bands",
        real - known_count
    );
    // The udacity photos and the rendered frames are always here: 20 + 6 + 8.
    assert!(real + rendered >= 34, "{} frames", real + rendered);
}
