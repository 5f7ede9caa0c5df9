//! Per-stage costs at the front of every frame and calibration (criterion): decoding an 800×600
//! bead frame from PNG, JPEG (imdecode; the stream's direct path whole and in the rows a tracker
//! reads) and a raw gray8 envelope, and finding a 9×6 chessboard in one view.
//! Owns only this bench; touches no service code.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use opencv::core::Vector;
use opencv::prelude::*;
use weldvision::stream::frame;
use weldvision_api::{encode_envelope, FrameHeader, ImageSize, Pattern, RawFormat};
use weldvision_synth::bead::{BeadOptions, BeadScene};
use weldvision_synth::{CalibScene, RenderOptions, Renderer};
use weldvision_vision::decode::{decode_grey, decode_grey_frame, DecodeLimits};
use weldvision_vision::detect::detect;
use weldvision_vision::width::{WidthConfig, WidthTracker};

fn encode(img: &opencv::core::Mat, ext: &str, params: &[i32]) -> Vec<u8> {
    let mut buf = Vector::<u8>::new();
    opencv::imgcodecs::imencode(ext, img, &mut buf, &Vector::from_slice(params)).expect("encode");
    buf.to_vec()
}

fn bench_decode(c: &mut Criterion) {
    // As the service runs: OpenCV's own thread pool off.
    weldvision_vision::own_the_threads().expect("OpenCV threads");
    let scene = BeadScene::generate(1, 11, 0.0, &BeadOptions::default()).expect("bead scene");
    let img = &scene.frames[0].image;
    let size = ImageSize {
        width: img.cols() as u32,
        height: img.rows() as u32,
    };
    let limits = DecodeLimits::default();
    let png = encode(img, ".png", &[]);
    // The quality `weldvision synth bead` writes, so this is the stream benchmark's frame.
    let jpeg = encode(img, ".jpg", &[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, 92]);
    let header = FrameHeader {
        seq: Some(0),
        raw: Some(RawFormat {
            width: size.width,
            height: size.height,
            format: "gray8".into(),
        }),
        ..Default::default()
    };
    let raw = encode_envelope(&header, img.data_bytes().expect("continuous"));

    let mut group = c.benchmark_group("decode_800x600");
    group.bench_function("png", |b| {
        b.iter(|| decode_grey("frame", black_box(&png), &limits).expect("png"))
    });
    group.bench_function("jpeg", |b| {
        b.iter(|| decode_grey("frame", black_box(&jpeg), &limits).expect("jpeg"))
    });
    // The stream's path: libjpeg-turbo directly into a reused buffer, whole, and only the rows
    // a tracking width tracker reads (its region after measuring this frame once).
    let mut out = opencv::core::Mat::default();
    group.bench_function("jpeg_direct_whole", |b| {
        b.iter(|| {
            decode_grey_frame("frame", black_box(&jpeg), &limits, None, &mut out).expect("jpeg")
        })
    });
    let seeds = scene.edge_midpoints_px(0).expect("edges in view");
    let mut tracker =
        WidthTracker::new(WidthConfig { seeds: Some(seeds) }, size.width, size.height)
            .expect("tracker");
    for _ in 0..2 {
        tracker.measure(img).expect("measured");
    }
    let region = tracker.region().expect("a tracking tracker's region");
    let share = region.share(size.width);
    group.bench_function(format!("jpeg_tracked_rows_{:.0}pct", 100.0 * share), |b| {
        b.iter(|| {
            decode_grey_frame("frame", black_box(&jpeg), &limits, Some(&region), &mut out)
                .expect("jpeg")
        })
    });
    group.bench_function("raw_gray8_envelope", |b| {
        b.iter(|| {
            let (h, offset) = frame::split(black_box(&raw)).expect("envelope");
            frame::decode(0, h.as_ref(), &raw[offset..], size, &limits).expect("raw")
        })
    });
    group.finish();
}

fn bench_detect(c: &mut Criterion) {
    let pattern = Pattern::chessboard(9, 6, 20.0);
    let target = weldvision_synth::target::for_pattern(&pattern).expect("a drawable pattern");
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let scene = CalibScene::generate(
        Renderer::new(camera, w, h, 2),
        pattern.clone(),
        target.as_ref(),
        1,
        45.0,
        &RenderOptions::default(),
        5,
    )
    .expect("a view");
    let view = &scene.views[0].image;
    c.bench_function(&format!("detect chessboard 9x6, {w}x{h}"), |b| {
        b.iter(|| {
            detect(black_box(view), &pattern)
                .expect("detect")
                .expect("found")
        })
    });
}

criterion_group!(benches, bench_decode, bench_detect);
criterion_main!(benches);
