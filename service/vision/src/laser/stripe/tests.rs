//! The stripe finder against rendered profiles with known centres, and its refusals.

use super::background::{batcher_pairs, sort_rows_elementwise};
use super::*;
use crate::VisionError;

use weldvision_geometry::rng::Rng;

/// Approximately N(0, 1) as these tests always drew it: Irwin–Hall with 12 terms.
fn gauss(rng: &mut Rng) -> f64 {
    (0..12).map(|_| rng.uniform()).sum::<f64>() - 6.0
}

#[derive(Clone, Copy)]
struct Profile {
    sigma: f64,
    amp: f64,
    bg: f64,
    noise: f64,
}

/// Pixel-integrated Gaussian profile (4 sub-samples per pixel).
fn profile_value(x: f64, mu: f64, p: &Profile) -> f64 {
    let mut s = 0.0;
    for k in 0..4 {
        let xs = x - 0.375 + 0.25 * k as f64;
        let d = (xs - mu) / p.sigma;
        s += (-0.5 * d * d).exp();
    }
    p.bg + p.amp * s / 4.0
}

fn quantise(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// A stripe across the image: the centre of column `c` is `centre(c)`.
fn render_across(
    w: usize,
    h: usize,
    centre: &dyn Fn(f64) -> f64,
    p: Profile,
    seed: u64,
) -> (Vec<u8>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let truth: Vec<f64> = (0..w).map(|c| centre(c as f64)).collect();
    let mut px = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let v = profile_value(y as f64, truth[x], &p) + p.noise * gauss(&mut rng);
            px[y * w + x] = quantise(v);
        }
    }
    (px, truth)
}

/// A stripe down the image: the centre of row `r` is `centre(r)`.
fn render_down(
    w: usize,
    h: usize,
    centre: &dyn Fn(f64) -> f64,
    p: Profile,
    seed: u64,
) -> (Vec<u8>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let truth: Vec<f64> = (0..h).map(|r| centre(r as f64)).collect();
    let mut px = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let v = profile_value(x as f64, truth[y], &p) + p.noise * gauss(&mut rng);
            px[y * w + x] = quantise(v);
        }
    }
    (px, truth)
}

fn opts(method: Method, threshold: u8) -> StripeOptions {
    StripeOptions {
        method,
        threshold,
        ..StripeOptions::default()
    }
}

/// (RMS error, points) against the truth, in the line direction.
fn rms(res: &StripeResult, truth: &[f64]) -> (f64, usize) {
    let mut s = 0.0;
    for p in &res.points {
        let (line, got) = match res.along {
            Along::Columns => (p.u, p.v),
            Along::Rows => (p.v, p.u),
        };
        let e = got - truth[line as usize];
        s += e * e;
    }
    let n = res.points.len();
    ((s / n.max(1) as f64).sqrt(), n)
}

struct Scene {
    name: &'static str,
    down: bool,
    profile: Profile,
    centre: fn(f64) -> f64,
}

fn slanted(c: f64) -> f64 {
    40.3 + 0.23 * c
}
fn curved(c: f64) -> f64 {
    100.0 + 45.0 * (c / 70.0).sin() + 0.0004 * (c - 200.0) * (c - 200.0)
}
fn down_line(r: f64) -> f64 {
    150.7 - 0.31 * r + 12.0 * (r / 40.0).cos()
}

fn scenes(noise: f64) -> Vec<Scene> {
    let p = |sigma, amp, bg| Profile {
        sigma,
        amp,
        bg,
        noise,
    };
    vec![
        Scene {
            name: "slanted s1.0 a80 b10",
            down: false,
            profile: p(1.0, 80.0, 10.0),
            centre: slanted,
        },
        Scene {
            name: "curved  s2.0 a200 b40",
            down: false,
            profile: p(2.0, 200.0, 40.0),
            centre: curved,
        },
        Scene {
            name: "slanted s3.0 a120 b25",
            down: false,
            profile: p(3.0, 120.0, 25.0),
            centre: slanted,
        },
        Scene {
            name: "curved  s3.0 a80 b40",
            down: false,
            profile: p(3.0, 80.0, 40.0),
            centre: curved,
        },
        Scene {
            name: "curved  s1.3 a200 b10",
            down: false,
            profile: p(1.3, 200.0, 10.0),
            centre: curved,
        },
        Scene {
            name: "down    s1.5 a150 b30",
            down: true,
            profile: p(1.5, 150.0, 30.0),
            centre: down_line,
        },
    ]
}

const W: usize = 400;
const H: usize = 240;

/// Runs all methods on all scenes; returns per scene (name, [gauss, centroid, baseline]).
fn accuracy(noise: f64) -> Vec<(&'static str, [f64; 3])> {
    let mut out = Vec::new();
    for (k, s) in scenes(noise).iter().enumerate() {
        let (px, truth) = if s.down {
            render_down(H, W, &s.centre, s.profile, 7 + k as u64)
        } else {
            render_across(W, H, &s.centre, s.profile, 7 + k as u64)
        };
        let (w, h) = if s.down { (H, W) } else { (W, H) };
        let view = GreyView::new(w, h, w, &px).expect("valid view");
        let expect_along = if s.down { Along::Rows } else { Along::Columns };
        assert_eq!(orientation(&view), expect_along, "{}", s.name);
        let thr = quantise(s.profile.bg + s.profile.amp / 2.0);
        let mut errs = [0.0; 3];
        for (i, m) in [
            Method::Gaussian,
            Method::Centroid,
            Method::ThresholdMidpoint,
        ]
        .into_iter()
        .enumerate()
        {
            let res = extract(&view, None, &opts(m, thr));
            assert_eq!(res.along, expect_along);
            let (e, n) = rms(&res, &truth);
            assert!(
                n * 10 >= truth.len() * 9,
                "{} {:?}: only {} of {} lines measured: {:?}",
                s.name,
                m,
                n,
                truth.len(),
                res.rejected
            );
            assert!(res.warnings.is_empty(), "{}: {:?}", s.name, res.warnings);
            errs[i] = e;
        }
        eprintln!(
            "noise {noise}: {:24} gaussian {:.4}  centroid {:.4}  threshold-midpoint {:.4} px RMS",
            s.name, errs[0], errs[1], errs[2]
        );
        out.push((s.name, errs));
    }
    out
}

#[test]
fn accuracy_noise_free() {
    for (name, [g, c, t]) in accuracy(0.0) {
        assert!(g < 0.05, "{name}: gaussian {g}");
        assert!(c < 0.05, "{name}: centroid {c}");
        assert!(g < t && c < t, "{name}: baseline {t} not beaten ({g}, {c})");
    }
}

#[test]
fn accuracy_with_noise() {
    for (name, [g, c, t]) in accuracy(3.0) {
        assert!(g < 0.15, "{name}: gaussian {g}");
        assert!(c < 0.15, "{name}: centroid {c}");
        assert!(g < t && c < t, "{name}: baseline {t} not beaten ({g}, {c})");
    }
}

fn profile(noise: f64) -> Profile {
    Profile {
        sigma: 1.5,
        amp: 150.0,
        bg: 20.0,
        noise,
    }
}

#[test]
fn saturated_blob_is_rejected_not_measured() {
    let (mut px, truth) = render_across(W, H, &slanted, profile(2.0), 3);
    // Arc light: a saturated disc below the stripe, columns 150..230.
    let (cx, cy, r) = (190.0, 170.0, 40.0);
    for y in 0..H {
        for x in 0..W {
            let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
            if d < r {
                px[y * W + x] = 255;
            }
        }
    }
    let view = GreyView::new(W, H, W, &px).unwrap();
    for m in [Method::Gaussian, Method::Centroid] {
        let res = extract(&view, Some(Along::Columns), &opts(m, 100));
        assert!(res.rejected.saturated >= 70, "{:?}", res.rejected);
        for p in &res.points {
            assert!(
                !(p.u > cx - r + 2.0 && p.u < cx + r - 2.0),
                "column {} inside the blob was measured",
                p.u
            );
            assert!((p.v - truth[p.u as usize]).abs() < 0.5);
        }
        assert!(
            res.warnings.iter().any(|(k, _)| *k == "saturated"),
            "{:?}",
            res.warnings
        );
    }
}

#[test]
fn short_saturated_top_is_measured_by_centroid() {
    // A clipped stripe (peak well above 255) with a 3-pixel plateau.
    let p = Profile {
        sigma: 2.0,
        amp: 400.0,
        bg: 20.0,
        noise: 0.0,
    };
    let (px, truth) = render_across(W, H, &slanted, p, 5);
    let view = GreyView::new(W, H, W, &px).unwrap();
    let res = extract(&view, None, &StripeOptions::default());
    let (e, n) = rms(&res, &truth);
    assert_eq!(n, W, "{:?}", res.rejected);
    assert!(e < 0.05, "clipped stripe RMS {e}");
}

#[test]
fn two_parallel_stripes_are_two_peaks() {
    let mut rng = Rng::new(11);
    let p = profile(0.0);
    let px: Vec<u8> = (0..W * H)
        .map(|i| {
            let (x, y) = ((i % W) as f64, (i / W) as f64);
            let a = profile_value(y, slanted(x), &p);
            let b = profile_value(y, slanted(x) + 60.0, &p) - p.bg;
            quantise(a + 0.9 * b + 2.0 * gauss(&mut rng))
        })
        .collect();
    let view = GreyView::new(W, H, W, &px).unwrap();
    let res = extract(&view, None, &StripeOptions::default());
    assert_eq!(res.along, Along::Columns);
    assert!(res.rejected.two_peaks >= W * 9 / 10, "{:?}", res.rejected);
    assert!(res.warnings.iter().any(|(k, _)| *k == "two_stripes"));
}

#[test]
fn close_double_reflection_is_two_peaks() {
    // Two lines 5 px apart: merged at a quarter contrast, valley between.
    let p = profile(0.0);
    let px: Vec<u8> = (0..W * H)
        .map(|i| {
            let (x, y) = ((i % W) as f64, (i / W) as f64);
            let a = profile_value(y, slanted(x), &p);
            let b = profile_value(y, slanted(x) + 5.0, &p) - p.bg;
            quantise(a + 0.8 * b)
        })
        .collect();
    let view = GreyView::new(W, H, W, &px).unwrap();
    let res = extract(&view, Some(Along::Columns), &StripeOptions::default());
    assert!(res.rejected.two_peaks >= W * 9 / 10, "{:?}", res.rejected);
}

#[test]
fn empty_images_warn_no_stripe() {
    let mut rng = Rng::new(5);
    let noisy: Vec<u8> = (0..W * H)
        .map(|_| quantise(25.0 + 3.0 * gauss(&mut rng)))
        .collect();
    let black = vec![0u8; W * H];
    let flat = vec![200u8; W * H];
    for px in [&noisy, &black, &flat] {
        let view = GreyView::new(W, H, W, px).unwrap();
        for m in [
            Method::Gaussian,
            Method::Centroid,
            Method::ThresholdMidpoint,
        ] {
            let res = extract(&view, None, &opts(m, 153));
            assert!(res.points.len() * 20 < W, "{:?}", res.rejected);
            assert!(res.warnings.iter().any(|(k, _)| *k == "no_stripe"));
        }
    }
}

#[test]
fn broad_glow_is_too_wide() {
    let p = Profile {
        sigma: 15.0,
        amp: 150.0,
        bg: 20.0,
        noise: 1.0,
    };
    let (px, _) = render_across(W, H, &slanted, p, 9);
    let view = GreyView::new(W, H, W, &px).unwrap();
    let res = extract(&view, Some(Along::Columns), &StripeOptions::default());
    assert!(res.rejected.too_wide >= W * 9 / 10, "{:?}", res.rejected);
}

#[test]
fn single_hot_pixels_do_not_capture_the_peak() {
    let (mut px, truth) = render_across(W, H, &slanted, profile(0.0), 1);
    let mut rng = Rng::new(77);
    for x in 0..W {
        let y = (rng.next_u32() as usize) % H;
        if (y as f64 - truth[x]).abs() > 6.0 {
            px[y * W + x] = 255;
        }
    }
    let view = GreyView::new(W, H, W, &px).unwrap();
    let res = extract(&view, None, &StripeOptions::default());
    let (e, n) = rms(&res, &truth);
    assert!(n >= W * 98 / 100, "{:?}", res.rejected);
    assert!(e < 0.05, "{e}");
}

#[test]
fn stride_padding_and_transpose_agree() {
    let (px, _) = render_across(W, H, &curved, profile(3.0), 21);
    let stride = W + 13;
    let mut padded = vec![255u8; stride * (H - 1) + W];
    let mut transposed = vec![0u8; W * H];
    for y in 0..H {
        for x in 0..W {
            padded[y * stride + x] = px[y * W + x];
            transposed[x * H + y] = px[y * W + x];
        }
    }
    for m in [
        Method::Gaussian,
        Method::Centroid,
        Method::ThresholdMidpoint,
    ] {
        let o = opts(m, 100);
        let a = extract(&GreyView::new(W, H, W, &px).unwrap(), None, &o);
        let b = extract(&GreyView::new(W, H, stride, &padded).unwrap(), None, &o);
        let t = extract(&GreyView::new(H, W, H, &transposed).unwrap(), None, &o);
        assert_eq!(a, b);
        assert_eq!(t.along, Along::Rows);
        assert_eq!(a.rejected, t.rejected);
        assert_eq!(a.points.len(), t.points.len());
        for (p, q) in a.points.iter().zip(&t.points) {
            assert_eq!((p.u, p.v, p.peak), (q.v, q.u, q.peak));
            assert_eq!(p.width_px, q.width_px);
        }
    }
}

#[test]
fn invalid_views_are_refused() {
    let px = [0u8; 12];
    let refused = |r: Result<GreyView<'_>, VisionError>, why: &str| match r {
        Err(VisionError::InvalidParameter(m)) => assert!(m.contains(why), "{m}"),
        other => panic!("{other:?}"),
    };
    refused(GreyView::new(0, 3, 4, &px), "empty grey view");
    refused(GreyView::new(4, 0, 4, &px), "empty grey view");
    refused(
        GreyView::new(4, 3, 3, &px),
        "stride 3 is shorter than the width 4",
    );
    refused(
        GreyView::new(4, 4, 4, &px),
        "pixel buffer holds 12 bytes, the view needs 16",
    );
    refused(
        GreyView::new(2, 3, usize::MAX, &px),
        "view geometry overflows",
    );
    assert!(GreyView::new(4, 3, 4, &px).is_ok());
    // A short last row is fine.
    assert!(GreyView::new(3, 3, 4, &px).is_ok()); // needs 2*4+3 = 11 <= 12
    let bad = [
        GreyView {
            width: 0,
            height: 0,
            stride: 0,
            pixels: &[],
            coverage: None,
            reads: None,
            headroom: 1.0,
        },
        GreyView {
            width: 5,
            height: 3,
            stride: 4,
            pixels: &px,
            coverage: None,
            reads: None,
            headroom: 1.0,
        },
        GreyView {
            width: 4,
            height: 9,
            stride: 4,
            pixels: &px,
            coverage: None,
            reads: None,
            headroom: 1.0,
        },
        GreyView {
            width: usize::MAX,
            height: usize::MAX,
            stride: usize::MAX,
            pixels: &px,
            coverage: None,
            reads: None,
            headroom: 1.0,
        },
    ];
    for v in &bad {
        assert_eq!(orientation(v), Along::Columns);
        for along in [None, Some(Along::Columns), Some(Along::Rows)] {
            let res = extract(v, along, &StripeOptions::default());
            assert!(res.points.is_empty());
            assert_eq!(res.warnings.first().map(|w| w.0), Some("invalid_view"));
        }
    }
}

#[test]
fn tiny_and_random_inputs_never_panic() {
    let mut rng = Rng::new(99);
    for _ in 0..400 {
        let w = 1 + rng.next_u32() as usize % 40;
        let h = 1 + rng.next_u32() as usize % 40;
        let stride = w + rng.next_u32() as usize % 3;
        let len = stride * (h - 1) + w;
        let px: Vec<u8> = (0..len)
            .map(|_| match rng.next_u32() % 4 {
                0 => 255,
                1 => 0,
                _ => rng.next_u32() as u8,
            })
            .collect();
        let view = GreyView::new(w, h, stride, &px).unwrap();
        let pick = |r: &mut Rng| match r.next_u32() % 4 {
            0 => 0,
            1 => usize::MAX,
            _ => r.next_u32() as usize % 12,
        };
        for method in [
            Method::Gaussian,
            Method::Centroid,
            Method::ThresholdMidpoint,
        ] {
            let o = StripeOptions {
                method,
                min_contrast: rng.next_u32() as u8,
                half_window: pick(&mut rng),
                saturation: rng.next_u32() as u8,
                max_saturated_run: pick(&mut rng),
                max_width_px: pick(&mut rng),
                threshold: rng.next_u32() as u8,
            };
            for along in [None, Some(Along::Columns), Some(Along::Rows)] {
                let res = extract(&view, along, &o);
                let lines = match res.along {
                    Along::Columns => w,
                    Along::Rows => h,
                };
                assert_eq!(res.points.len() + res.rejected.total(), lines);
                for p in &res.points {
                    assert!(p.u.is_finite() && p.v.is_finite());
                    assert!(p.u >= -0.5 && p.u <= w as f64 - 0.5);
                    assert!(p.v >= -0.5 && p.v <= h as f64 - 0.5);
                }
            }
        }
    }
}

#[test]
fn sorting_network_sorts() {
    let pairs = batcher_pairs(SAMPLES);
    assert_eq!(pairs.len(), 191);
    let mut rng = Rng::new(3);
    let w = 37;
    for _ in 0..50 {
        let mut buf: Vec<u8> = (0..SAMPLES * w).map(|_| rng.next_u32() as u8).collect();
        let mut want: Vec<Vec<u8>> = (0..w)
            .map(|c| (0..SAMPLES).map(|k| buf[k * w + c]).collect())
            .collect();
        want.iter_mut().for_each(|v| v.sort_unstable());
        sort_rows_elementwise(&mut buf, w, SAMPLES);
        for (c, col) in want.iter().enumerate() {
            for (k, &v) in col.iter().enumerate() {
                assert_eq!(buf[k * w + c], v);
            }
        }
    }
}
