//! Unit tests of the width tracker on drawn bands with exactly known edges (no camera model).
//! Owns only these tests; the rendered-truth accuracy tests live in service/measure/tests/accuracy/width.rs.

use super::confidence::polyline_length;
use super::*;
use opencv::core::{Scalar, Size, BORDER_REPLICATE};

/// A band between the lines n·x = c0 and n·x = c1 (n at `angle_deg` + 90°), brighter than the
/// ground, with a 1-px linear ramp at each edge and a little blur: edges exactly at c0, c1.
fn band(w: i32, h: i32, angle_deg: f64, c0: f64, c1: f64) -> Mat {
    band_of(w, h, angle_deg, (c0, c1), (70.0, 160.0))
}

/// [`band`] with its greys: the ground's and the band's.
fn band_of(
    w: i32,
    h: i32,
    angle_deg: f64,
    (c0, c1): (f64, f64),
    (ground, bead): (f64, f64),
) -> Mat {
    let a = angle_deg.to_radians();
    let n = V2::new(-a.sin(), a.cos());
    let buf: Vec<u8> = (0..w * h)
        .map(|i| {
            let p = V2::new((i % w) as f64, (i / w) as f64);
            let t = p.dot(&n);
            let m = ((t - c0 + 0.5).clamp(0.0, 1.0)).min((c1 - t + 0.5).clamp(0.0, 1.0));
            (ground + (bead - ground) * m).round() as u8
        })
        .collect();
    let img = Mat::from_slice(&buf)
        .unwrap()
        .reshape(1, h)
        .unwrap()
        .try_clone()
        .unwrap();
    let mut out = Mat::default();
    imgproc::gaussian_blur(&img, &mut out, Size::new(0, 0), 0.8, 0.8, BORDER_REPLICATE).unwrap();
    out
}

/// Signed distance of every point to the line n·x = c, worst absolute value.
fn worst_off(points: &[[f64; 2]], angle_deg: f64, c: f64) -> f64 {
    let a = angle_deg.to_radians();
    let n = V2::new(-a.sin(), a.cos());
    points
        .iter()
        .map(|p| (V2::new(p[0], p[1]).dot(&n) - c).abs())
        .fold(0.0, f64::max)
}

/// Seeds on the lines n·x = c0, c1 through the point `at`.
fn seeds(angle_deg: f64, c0: f64, c1: f64, at: V2) -> [[f64; 2]; 2] {
    let a = angle_deg.to_radians();
    let n = V2::new(-a.sin(), a.cos());
    let p0 = at + n * (c0 - at.dot(&n));
    let p1 = at + n * (c1 - at.dot(&n));
    [[p0.x, p0.y], [p1.x, p1.y]]
}

#[test]
fn bad_sizes_and_seeds_are_refused() {
    let ok = WidthConfig {
        seeds: Some([[10.0, 10.0], [10.0, 200.0]]),
    };
    assert!(WidthTracker::new(ok, 400, 300).is_ok());
    assert!(WidthTracker::new(WidthConfig::default(), 0, 300).is_err());
    for s in [
        [[-1.0, 10.0], [10.0, 200.0]],
        [[10.0, 10.0], [10.0, 300.0]],
        [[10.0, 10.0], [10.0, 10.0]],
        [[f64::NAN, 10.0], [10.0, 200.0]],
    ] {
        let e = WidthTracker::new(WidthConfig { seeds: Some(s) }, 400, 300).unwrap_err();
        assert!(matches!(e, VisionError::InvalidParameter(_)), "{e}");
    }
}

#[test]
fn frames_of_another_size_or_type_are_refused() {
    let mut t = WidthTracker::new(WidthConfig::default(), 400, 300).unwrap();
    let small = Mat::new_rows_cols_with_default(200, 400, CV_8UC1, Scalar::all(0.0)).unwrap();
    assert!(matches!(
        t.measure(&small),
        Err(VisionError::InvalidParameter(_))
    ));
    let float = Mat::new_rows_cols_with_default(300, 400, opencv::core::CV_32FC1, Scalar::all(0.0))
        .unwrap();
    assert!(matches!(
        t.measure(&float),
        Err(VisionError::InvalidParameter(_))
    ));
    assert!(matches!(
        t.measure(&Mat::default()),
        Err(VisionError::InvalidParameter(_))
    ));
}

#[test]
fn seeded_edges_land_on_the_drawn_lines_at_any_angle() {
    for angle in [0.0f64, 30.0, 60.0, 90.0, 135.0] {
        let (c0, c1) = (-40.3, 75.6);
        let centre = V2::new(200.0, 150.0);
        let shift = centre.dot(&V2::new(
            -angle.to_radians().sin(),
            angle.to_radians().cos(),
        ));
        let img = band(400, 300, angle, shift + c0, shift + c1);
        let s = seeds(angle, shift + c0 + 1.5, shift + c1 - 1.0, centre);
        let mut t = WidthTracker::new(WidthConfig { seeds: Some(s) }, 400, 300).unwrap();
        let f = t.measure(&img).unwrap();
        let [a, b] = f
            .edges
            .as_ref()
            .unwrap_or_else(|| panic!("{angle}°: {:?}", f.warnings));
        assert!(
            a.len() > 30 && b.len() > 30,
            "{angle}°: {} and {} points",
            a.len(),
            b.len()
        );
        let (ea, eb) = (
            worst_off(a, angle, shift + c0),
            worst_off(b, angle, shift + c1),
        );
        assert!(
            ea < 0.1 && eb < 0.1,
            "{angle}°: edges off by {ea} and {eb} px"
        );
        // A band seen over fewer than 1.5 of its widths (at 60° the 116 px band crosses the
        // 300 px frame in 114 px) is less sure to be a bead: confidence falls in proportion.
        let run = f.curves.as_ref().map_or(0.0, |c| polyline_length(&c[0]));
        let least = if run >= 1.5 * 115.9 { 0.8 } else { 0.4 };
        assert!(
            f.confidence > least,
            "{angle}°: confidence {} over a {run:.0} px run",
            f.confidence
        );
        assert_eq!(f.debug.windows.len(), 2);
        assert_eq!(f.debug.chosen_lines.len(), 2);
    }
}

#[test]
fn a_drifting_band_is_followed_a_blank_frame_is_lost_and_recovered() {
    let centre = V2::new(200.0, 150.0);
    let frame = |k: usize| {
        let off = 3.0 * k as f64;
        (
            band(400, 300, 10.0, 100.0 + off, 190.0 + off * 1.2),
            100.0 + off,
            190.0 + off * 1.2,
        )
    };
    let (img0, c0, c1) = frame(0);
    let a = 10f64.to_radians();
    let n = V2::new(-a.sin(), a.cos());
    let at = centre + n * ((c0 + c1) / 2.0 - centre.dot(&n));
    let mut t = WidthTracker::new(
        WidthConfig {
            seeds: Some(seeds(10.0, c0, c1, at)),
        },
        400,
        300,
    )
    .unwrap();
    assert!(t.measure(&img0).unwrap().edges.is_some());
    for k in 1..8 {
        let (img, c0, c1) = frame(k);
        let f = t.measure(&img).unwrap();
        let [ea, eb] = f
            .edges
            .unwrap_or_else(|| panic!("frame {k}: {:?}", f.warnings));
        assert!(
            worst_off(&ea, 10.0, c0) < 0.1 && worst_off(&eb, 10.0, c1) < 0.1,
            "frame {k}"
        );
    }
    let blank = Mat::new_rows_cols_with_default(300, 400, CV_8UC1, Scalar::all(70.0)).unwrap();
    let f = t.measure(&blank).unwrap();
    assert!(f.edges.is_none() && f.confidence == 0.0);
    assert!(
        f.warnings.iter().any(|w| w.0 == "edge_lost"),
        "{:?}",
        f.warnings
    );
    let (img, c0, c1) = frame(8);
    let f = t.measure(&img).unwrap();
    let [ea, eb] = f
        .edges
        .unwrap_or_else(|| panic!("recovery: {:?}", f.warnings));
    assert!(worst_off(&ea, 10.0, c0) < 0.1 && worst_off(&eb, 10.0, c1) < 0.1);
}

#[test]
fn without_seeds_the_band_is_found_and_a_blank_frame_warns() {
    let mut t = WidthTracker::new(WidthConfig::default(), 400, 300).unwrap();
    let blank = Mat::new_rows_cols_with_default(300, 400, CV_8UC1, Scalar::all(70.0)).unwrap();
    let f = t.measure(&blank).unwrap();
    assert!(f.edges.is_none());
    assert_eq!(f.warnings[0].0, "bead_not_found");
    let img = band(400, 300, -20.0, 60.0, 170.0);
    let f = t.measure(&img).unwrap();
    let [a, b] = f.edges.unwrap_or_else(|| panic!("{:?}", f.warnings));
    let (ea, eb) = (worst_off(&a, -20.0, 60.0), worst_off(&b, -20.0, 170.0));
    assert!(ea < 0.1 && eb < 0.1, "auto edges off by {ea}, {eb}");
}

/// A bright band lit to the sensor's top inside, found without seeds: measured (its edges where
/// they are drawn) but never confident, with what to do; with seeds, the user's word, it is.
#[test]
fn a_band_saturated_inside_found_without_seeds_is_measured_but_not_trusted() {
    let img = band_of(400, 300, 15.0, (90.0, 200.0), (80.0, 255.0));
    let mut t = WidthTracker::new(WidthConfig::default(), 400, 300).unwrap();
    for _ in 0..3 {
        let f = t.measure(&img).unwrap();
        let [a, b] = f.edges.unwrap_or_else(|| panic!("{:?}", f.warnings));
        let (ea, eb) = (worst_off(&a, 15.0, 90.0), worst_off(&b, 15.0, 200.0));
        assert!(ea < 0.2 && eb < 0.2, "edges off by {ea}, {eb}");
        assert!(
            f.confidence <= LIT_CONFIDENCE,
            "confidence {}",
            f.confidence
        );
        let (code, why) = &f.warnings[0];
        assert_eq!(*code, "low_confidence");
        assert!(why.contains("give two seeds"), "{why}");
    }
    let at = V2::new(200.0, 150.0);
    let config = WidthConfig {
        seeds: Some(seeds(15.0, 90.0, 200.0, at)),
    };
    let mut t = WidthTracker::new(config, 400, 300).unwrap();
    let f = t.measure(&img).unwrap();
    assert!(
        f.confidence >= 0.5,
        "seeded: {} {:?}",
        f.confidence,
        f.warnings
    );
}

/// Stage costs on a rendered 800×600 bead frame; a printout, not an assertion. Run with
/// `cargo test --release -p weldvision --lib stage_costs -- --ignored --nocapture`.
#[test]
#[ignore]
fn stage_costs() {
    use std::time::Instant;
    use weldvision_synth::bead::{BeadOptions, BeadScene};
    let scene = BeadScene::generate(1, 11, 0.0, &BeadOptions::default()).unwrap();
    let img = &scene.frames[0].image;
    let seeds = scene.edge_midpoints_px(0).unwrap();
    let mut t = WidthTracker::new(WidthConfig { seeds: Some(seeds) }, 800, 600).unwrap();
    t.measure(img).unwrap();
    let Some(prev) = t.edges.clone() else {
        panic!("no state")
    };
    let view = GreyView::of(img).unwrap();
    let n = 300;
    let time = |f: &mut dyn FnMut()| {
        let s = Instant::now();
        for _ in 0..n {
            f();
        }
        s.elapsed().as_secs_f64() * 1e6 / n as f64
    };
    let prior = |e: &Edge| Prior {
        p: e.p,
        inward: e.inward,
        polarity: e.polarity,
        tol_deg: 10.0,
        gate_px: 6.0,
    };
    let knot = knot_for(&prev);
    let coarse_us = time(&mut || {
        for e in &prev {
            std::hint::black_box(coarse::locate(img, &prior(e), WINDOW, false).unwrap());
        }
    });
    // Tracking: each edge traced along its last curve, then the curve fitted.
    let fine_us = time(&mut || {
        for e in &prev {
            std::hint::black_box(refine_edge(&view, e, None, knot, true, false));
        }
    });
    let all_us = time(&mut || {
        std::hint::black_box(t.measure(img).unwrap());
    });
    let mut small = Mat::default();
    let roi = Mat::roi(img, opencv::core::Rect::new(300, 200, 128, 128)).unwrap();
    imgproc::resize(
        &roi,
        &mut small,
        Size::new(64, 64),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )
    .unwrap();
    let smooth_us = time(&mut || {
        std::hint::black_box(coarse::smooth(&small, coarse::Smoothing::Bilateral).unwrap());
    });
    let ms_us = time(&mut || {
        std::hint::black_box(coarse::smooth(&small, coarse::Smoothing::MeanShift).unwrap());
    });
    eprintln!(
        "per frame: coarse (2 windows) {coarse_us:.0} µs [smoothing {:.0} µs of it; mean shift would be {:.0} µs], \
         traced curves (2 edges) {fine_us:.0} µs, whole measure {all_us:.0} µs",
        2.0 * smooth_us,
        2.0 * ms_us
    );
}

#[test]
fn captured_window_images_are_the_shrunk_windows_and_show_the_edge() {
    let img = band(400, 300, 0.0, 100.0, 180.0);
    let cfg = WidthConfig {
        seeds: Some(seeds(0.0, 100.0, 180.0, V2::new(200.0, 0.0))),
    };
    let mut t = WidthTracker::new(cfg, 400, 300).unwrap();
    assert!(
        t.measure(&img).unwrap().debug.images.is_empty(),
        "off by default"
    );
    // Once tracking, the edges follow their last curves: no coarse windows.
    t.capture_images(true);
    let f = t.measure(&img).unwrap();
    assert!(f.edges.is_some());
    assert!(f.debug.windows.is_empty() && f.debug.images.is_empty());
    // A fresh start (the seeds) runs the paper's coarse steps in two windows.
    let mut t = WidthTracker::new(cfg, 400, 300).unwrap();
    t.capture_images(true);
    let f = t.measure(&img).unwrap();
    assert!(f.edges.is_some());
    assert_eq!(f.debug.images.len(), 2);
    for w in &f.debug.images {
        let (cols, rows) = (w.window[2] / w.scale, w.window[3] / w.scale);
        for p in [&w.filtered, &w.edges] {
            assert_eq!((p.width as i32, p.height as i32), (cols, rows));
            assert_eq!(p.pixels.len(), (cols * rows) as usize);
        }
        assert!(w.edges.pixels.contains(&255), "the edge is in the map");
    }
}
