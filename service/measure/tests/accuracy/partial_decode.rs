//! Decoding only what is measured gives a full decode's answers: JPEG pixels through the direct
//! libjpeg path against OpenCV's imdecode (whole, and inside a region), and the width tracker fed
//! frames decoded as the stream pipeline decodes them (the region the last frame read, whole
//! again when that was not enough) against the same tracker fed whole frames, on rendered beads
//! and real weld footage. Owns only these tests.

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use std::time::Instant;
use weldvision_synth::bead::{BeadOptions, BeadScene};
use weldvision_vision::decode::{decode_grey, decode_grey_frame, DecodeLimits};

use weldvision_api::Measurement;
use weldvision_measure::measurer::Measurer;
use weldvision_vision::region::{DecodedPart, Region};
use weldvision_vision::width::{WidthConfig, WidthFrame, WidthTracker};
use weldvision_vision::VisionError;

fn encode(img: &Mat, params: &[i32]) -> Vec<u8> {
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode(".jpg", img, &mut buf, &Vector::from_slice(params)).unwrap();
    buf.to_vec()
}

/// The pixels of `a` and `b` in rows `rows` (all when `None`) and columns x0..x1 differ nowhere.
fn same_pixels(a: &Mat, b: &Mat, rows: Option<&[bool]>, x0: usize, x1: usize) -> bool {
    let (w, h) = (a.cols() as usize, a.rows() as usize);
    let (pa, pb) = (a.data_bytes().unwrap(), b.data_bytes().unwrap());
    (0..h)
        .filter(|&y| rows.is_none_or(|r| r[y]))
        .all(|y| pa[y * w + x0..y * w + x1] == pb[y * w + x0..y * w + x1])
}

#[test]
fn the_direct_decode_gives_imdecodes_pixels_whole_and_in_a_region() {
    let lim = DecodeLimits::default();
    let scene = BeadScene::generate(1, 3, 0.0, &BeadOptions::default()).unwrap();
    let grey = &scene.frames[0].image;
    let mut colour = Mat::default();
    opencv::imgproc::cvt_color(grey, &mut colour, opencv::imgproc::COLOR_GRAY2BGR, 0).unwrap();
    let mut files: Vec<(String, Vec<u8>)> = vec![
        (
            "grey q92".into(),
            encode(grey, &[imgcodecs::IMWRITE_JPEG_QUALITY, 92]),
        ),
        (
            "grey progressive".into(),
            encode(grey, &[imgcodecs::IMWRITE_JPEG_PROGRESSIVE, 1]),
        ),
        // OpenCV 4.6 writes colour as YCbCr 4:2:0 (row groups of 16).
        ("colour 4:2:0".into(), encode(&colour, &[])),
        (
            "colour with restart markers".into(),
            encode(&colour, &[imgcodecs::IMWRITE_JPEG_RST_INTERVAL, 4]),
        ),
    ];
    // Real photos: the udacity chessboards (colour, 1280×720) kept in the repository.
    for p in weldvision_testkit::jpgs(&weldvision_testkit::udacity())
        .into_iter()
        .take(4)
    {
        files.push((p.display().to_string(), std::fs::read(&p).unwrap()));
    }
    // The other real sets: weld-camera footage, high-speed pool frames, the laser-plane photos.
    for (set, step) in [
        ("weld-bead-xiris", 30),
        ("weld-pool-highspeed", 1),
        ("laser-plane-board", 1),
    ] {
        if let Some(dir) =
            weldvision_testkit::real_data(&format!("direct JPEG decode ({set})"), set)
        {
            for p in weldvision_testkit::jpgs(&dir).into_iter().step_by(step) {
                files.push((p.display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    for (name, bytes) in &files {
        let reference = decode_grey(name, bytes, &lim).unwrap();
        let (w, h) = (reference.cols() as usize, reference.rows() as usize);
        let mut whole = Mat::default();
        let coverage = decode_grey_frame(name, bytes, &lim, None, &mut whole).unwrap();
        assert!(coverage.is_none(), "{name}: a whole decode");
        assert!(same_pixels(&whole, &reference, None, 0, w), "{name}: whole");
        // Two bands of rows and a middle run of columns; into a buffer holding another image.
        let mut rows = vec![false; h];
        rows[h / 5..h / 5 + 20].iter_mut().for_each(|r| *r = true);
        rows[3 * h / 5..3 * h / 5 + 9]
            .iter_mut()
            .for_each(|r| *r = true);
        let region = Region {
            rows: rows.clone(),
            x0: (w / 4) as u32,
            x1: (3 * w / 4) as u32,
        };
        let mut part =
            Mat::new_rows_cols_with_default(h as i32, w as i32, opencv::core::CV_8UC1, 255.into())
                .unwrap();
        let c = decode_grey_frame(name, bytes, &lim, Some(&region), &mut part)
            .unwrap()
            .unwrap_or_else(|| panic!("{name}: a partial decode"));
        assert!(
            c.x0 <= w / 4 && c.x1 >= 3 * w / 4 && c.x1 <= w,
            "{name}: columns"
        );
        assert!(
            c.rows_decoded() >= 29 && c.rows_decoded() < h / 2,
            "{name}: {} rows decoded",
            c.rows_decoded()
        );
        let decoded: Vec<bool> = (0..h).map(|y| c.holds(c.x0, c.x1 - 1, y, y)).collect();
        assert!(
            (0..h).all(|y| !rows[y] || decoded[y]),
            "{name}: a wanted row left out"
        );
        assert!(
            same_pixels(&part, &reference, Some(&decoded), c.x0, c.x1),
            "{name}: the region's pixels"
        );
        assert!(
            !same_pixels(&part, &reference, None, 0, w),
            "{name}: the rest was not decoded"
        );
    }
}

/// How a run of frames was decoded.
#[derive(Debug, Default)]
struct Decodes {
    partial: usize,
    redone: usize,
    whole: usize,
    /// Pixels decoded over pixels in the frames.
    share: f64,
}

/// What is measured of a frame, as the stream pipeline drives it: the region its reads ask
/// for, a whole frame measured, a partly decoded one measured (or refused).
trait Measures {
    type Out;
    fn region(&self) -> Option<Region>;
    fn whole(&mut self, frame: &Mat) -> Self::Out;
    fn covered(&mut self, frame: &Mat, c: Option<&DecodedPart>) -> Result<Self::Out, VisionError>;
}

impl Measures for WidthTracker {
    type Out = WidthFrame;
    fn region(&self) -> Option<Region> {
        WidthTracker::region(self)
    }
    fn whole(&mut self, frame: &Mat) -> WidthFrame {
        self.measure(frame).unwrap()
    }
    fn covered(&mut self, frame: &Mat, c: Option<&DecodedPart>) -> Result<WidthFrame, VisionError> {
        self.measure_covered(frame, c)
    }
}

impl Measures for Measurer {
    type Out = Measurement;
    fn region(&self) -> Option<Region> {
        Measurer::region(self)
    }
    fn whole(&mut self, frame: &Mat) -> Measurement {
        self.measure(0, frame, None, Instant::now()).unwrap().0
    }
    fn covered(
        &mut self,
        frame: &Mat,
        c: Option<&DecodedPart>,
    ) -> Result<Measurement, VisionError> {
        self.measure_covered(0, frame, c, None, Instant::now())
            .map(|m| m.0)
    }
}

/// Measures `frames` twice: from whole decodes (`whole_m`), and as the pipeline decodes
/// (`part_m`: the region the last frame read; whole again on [`VisionError::PartialFrame`]).
/// `agree` asserts frame k's two answers agree.
fn compare<M: Measures>(
    name: &str,
    frames: &[Vec<u8>],
    (mut whole_m, mut part_m): (M, M),
    (w, h): (u32, u32),
    agree: impl Fn(usize, &M::Out, &M::Out),
) -> Decodes {
    let lim = DecodeLimits::default();
    let (mut a, mut b) = (Mat::default(), Mat::default());
    let mut d = Decodes::default();
    let mut pixels = 0.0;
    for (k, bytes) in frames.iter().enumerate() {
        decode_grey_frame("f", bytes, &lim, None, &mut a).unwrap();
        let fa = whole_m.whole(&a);
        let region = part_m.region();
        let coverage = decode_grey_frame("f", bytes, &lim, region.as_ref(), &mut b).unwrap();
        let fb = match part_m.covered(&b, coverage.as_ref()) {
            Err(VisionError::PartialFrame) => {
                assert!(
                    coverage.is_some(),
                    "{name} {k}: PartialFrame of a whole frame"
                );
                d.redone += 1;
                pixels += 1.0
                    + coverage
                        .as_ref()
                        .map_or(1.0, |c| c.share(w as usize, h as usize));
                decode_grey_frame("f", bytes, &lim, None, &mut b).unwrap();
                part_m.whole(&b)
            }
            Ok(f) => {
                match &coverage {
                    Some(c) => {
                        d.partial += 1;
                        pixels += c.share(w as usize, h as usize);
                    }
                    None => {
                        d.whole += 1;
                        pixels += 1.0;
                    }
                }
                f
            }
            Err(e) => panic!("{name} {k}: {e}"),
        };
        agree(k, &fa, &fb);
    }
    d.share = pixels / frames.len() as f64;
    eprintln!(
        "{name}: {} frames: {} decoded in part, {} in part then whole, {} whole; \
         {:.0} % of the pixels decoded",
        frames.len(),
        d.partial,
        d.redone,
        d.whole,
        100.0 * d.share
    );
    d
}

/// Tracks `frames` with the width tracker alone, decoded whole and as the pipeline decodes.
fn compare_width(name: &str, frames: &[Vec<u8>], config: WidthConfig, w: u32, h: u32) -> Decodes {
    let tracker = || WidthTracker::new(config, w, h).unwrap();
    compare(name, frames, (tracker(), tracker()), (w, h), |k, a, b| {
        agree(name, k, a, b)
    })
}

/// Two trackers' answers for frame `k` are the same to 0.001 px (curves and edge points) and in
/// everything else.
fn agree(name: &str, k: usize, a: &WidthFrame, b: &WidthFrame) {
    let close = |p: &[[f64; 2]], q: &[[f64; 2]]| {
        p.len() == q.len()
            && p.iter()
                .zip(q)
                .all(|(x, y)| (x[0] - y[0]).abs() <= 1e-3 && (x[1] - y[1]).abs() <= 1e-3)
    };
    match (&a.curves, &b.curves) {
        (None, None) => {}
        (Some(ca), Some(cb)) => {
            assert!(
                close(&ca[0], &cb[0]) && close(&ca[1], &cb[1]),
                "{name} frame {k}: curves differ"
            )
        }
        _ => panic!("{name} frame {k}: one decode gave a width, the other none"),
    }
    if let (Some(ea), Some(eb)) = (&a.edges, &b.edges) {
        assert!(
            close(&ea[0], &eb[0]) && close(&ea[1], &eb[1]),
            "{name} frame {k}: edge points differ"
        );
    }
    assert!(
        (a.confidence - b.confidence).abs() <= 1e-9 && (a.u_px - b.u_px).abs() <= 1e-9,
        "{name} frame {k}: confidence or u differ"
    );
    let codes = |f: &WidthFrame| f.warnings.iter().map(|w| w.0).collect::<Vec<_>>();
    assert_eq!(codes(a), codes(b), "{name} frame {k}: warnings differ");
}

fn scene_jpegs(scene: &BeadScene) -> Vec<Vec<u8>> {
    scene
        .frames
        .iter()
        .map(|f| encode(&f.image, &[imgcodecs::IMWRITE_JPEG_QUALITY, 92]))
        .collect()
}

#[test]
fn rendered_beads_decoded_in_part_are_measured_as_decoded_whole() {
    // The least share of the frames decoded in part: a bead across the frame at a slant is read
    // on every row (all of it decoded, nothing gained, nothing lost); a vertical one on every
    // row too, but its columns are cropped.
    for (name, seed, angle, opts, seeded, least) in [
        (
            "easy, seeded, 90°",
            17u64,
            90.0,
            BeadOptions::default(),
            true,
            50,
        ),
        (
            "easy, seeded, 0°",
            11,
            0.0,
            BeadOptions::default(),
            true,
            50,
        ),
        (
            "easy, seeded, 10°",
            13,
            10.0,
            BeadOptions::default(),
            true,
            50,
        ),
        (
            "easy, seeded, 60°",
            23,
            60.0,
            BeadOptions::default(),
            true,
            0,
        ),
        (
            "easy, automatic, −25°",
            5,
            -25.0,
            BeadOptions::default(),
            false,
            0,
        ),
        (
            "harder, seeded, 0°",
            31,
            0.0,
            BeadOptions::harder(),
            true,
            50,
        ),
        (
            "harder, automatic, −20°",
            53,
            -20.0,
            BeadOptions::harder(),
            false,
            0,
        ),
    ] {
        let scene = BeadScene::generate(60, seed, angle, &opts).unwrap();
        let config = WidthConfig {
            seeds: seeded.then(|| scene.edge_midpoints_px(0).expect("edges in view")),
        };
        let (w, h) = (scene.rig.width as u32, scene.rig.height as u32);
        let d = compare_width(name, &scene_jpegs(&scene), config, w, h);
        // Tracking, nearly every frame is decoded in part and used as it is.
        assert!(
            d.partial >= least,
            "{name}: only {} of 60 frames used a partial decode",
            d.partial
        );
        assert!(d.redone <= 3, "{name}: {} partial decodes redone", d.redone);
        if angle == 90.0 {
            assert!(
                d.share <= 0.6,
                "{name}: {:.0} % of the pixels decoded",
                100.0 * d.share
            );
        }
    }
}

#[test]
fn real_weld_footage_decoded_in_part_is_measured_as_decoded_whole() {
    let Some(dir) =
        weldvision_testkit::real_data("real_weld_footage decoded in part", "weld-bead-xiris")
    else {
        return;
    };
    let frames: Vec<Vec<u8>> = weldvision_testkit::jpgs(&dir)
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .collect();
    let seeds = Some([[500.0, 120.0], [500.0, 150.7]]);
    for (name, config) in [
        ("Xiris, seeded", WidthConfig { seeds }),
        ("Xiris, automatic", WidthConfig { seeds: None }),
    ] {
        let d = compare_width(name, &frames, config, 640, 480);
        assert!(d.partial > 0, "{name}: no partial decode was used");
    }
}

/// The depth gauge reads only its stripe window, so it is decoded with the width tracker's rows
/// (the two together) or alone; its answers and the width's are a whole decode's. On the torch
/// camera the line runs down the image, its window is a band of columns over every row; on the
/// structured-light paper's rig it runs across, a band of rows.
#[test]
fn depth_decoded_in_its_stripe_window_is_measured_as_decoded_whole() {
    use weldvision_api::{MeasureRequest, Quantity, WidthRequest};
    use weldvision_synth::laser::{overlay, render, HeightField, LaserLook, LaserRig};

    let jpeg = |img: &Mat| encode(img, &[imgcodecs::IMWRITE_JPEG_QUALITY, 92]);
    let request = |measure: Vec<Quantity>, seeds| MeasureRequest {
        depth: None,
        position: None,
        model_id: None,
        measure,
        width: Some(WidthRequest {
            seeds,
            ..Default::default()
        }),
        mode: Default::default(),
        rerun: false,
        record: None,
    };
    let pool = |cy: f64, radius: f64, depth: f64| HeightField::Pool {
        cx: 0.0,
        cy,
        radius,
        depth,
    };
    // Frames with a depth (a test of nothing if there were none).
    let depths = std::cell::Cell::new(0usize);
    let same = |name: &str| {
        let name = name.to_string();
        depths.set(0);
        let depths = &depths;
        move |k: usize, a: &Measurement, b: &Measurement| {
            let json = |m: &Measurement| {
                let mut v = serde_json::to_value(m).unwrap();
                v["latency_ms"] = 0.into();
                v
            };
            if a.depth.as_ref().is_some_and(|d| d.is_some()) {
                depths.set(depths.get() + 1);
            }
            assert_eq!(json(a), json(b), "{name} frame {k}");
        }
    };
    // The torch camera: bead and line, the line 4 mm behind the image centre over a 0.3 mm pool.
    let scene = BeadScene::generate(40, 17, 0.0, &BeadOptions::default()).unwrap();
    let torch = LaserRig::on_torch(&scene, -4.0);
    let model = crate::laser_rig::calibrated_model_with(&torch, &[0.0, 1.0, 2.0, 3.0]);
    let look = LaserLook {
        amplitude: 80.0,
        ..Default::default()
    };
    let field = pool(0.3 / 25f64.to_radians().tan(), 2.0, 0.3);
    let frames: Vec<Vec<u8>> = scene
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            jpeg(
                &overlay(&torch, &field, &look, &f.image, 70 + k as u64)
                    .unwrap()
                    .image,
            )
        })
        .collect();
    let size = (scene.rig.width as u32, scene.rig.height as u32);
    let seeds = Some(scene.edge_midpoints_px(0).unwrap());
    // With width, the window's columns over every row and the bead's rows over every column
    // are the whole frame: decoded whole, the same answers.
    let m = |measure: &[Quantity]| {
        Measurer::new(model.clone(), request(measure.to_vec(), seeds)).unwrap()
    };
    let both = [Quantity::Width, Quantity::Depth];
    let name = "torch, width + depth";
    let d = compare(name, &frames, (m(&both), m(&both)), size, same(name));
    assert_eq!(d.whole, frames.len(), "{name}: {d:?}");
    assert!(depths.get() >= 36, "{name}: {} depths", depths.get());
    let name = "torch, depth";
    let d = compare(
        name,
        &frames,
        (m(&both[1..]), m(&both[1..])),
        size,
        same(name),
    );
    assert!(d.partial >= 39 && d.redone == 0, "{name}: {d:?}");
    assert!(depths.get() >= 36, "{name}: {} depths", depths.get());
    assert!(d.share <= 0.5, "{name}: {d:?}");
    // The paper's rig: the line across a 1528×1200 image, over pools of different depths.
    let paper = LaserRig::paper_like();
    let model = crate::laser_rig::calibrated_model(&paper);
    let frames: Vec<Vec<u8>> = (0..12)
        .map(|k| {
            let depth = 0.05 * k as f64;
            let field = pool(depth / 25f64.to_radians().tan(), 3.0, depth);
            jpeg(
                &render(&paper, &field, &LaserLook::default(), 80 + k)
                    .unwrap()
                    .image,
            )
        })
        .collect();
    let m = || Measurer::new(model.clone(), request(vec![Quantity::Depth], None)).unwrap();
    let name = "paper rig, depth";
    let d = compare(name, &frames, (m(), m()), (1528, 1200), same(name));
    assert!(d.partial >= 11 && d.redone == 0, "{name}: {d:?}");
    assert_eq!(depths.get(), frames.len(), "{name}");
    assert!(d.share <= 0.5, "{name}: {d:?}");
}
