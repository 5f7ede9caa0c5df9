//! Bead-width speed benchmark (criterion): one tracked 800×600 frame, the automatic find, the search of a frame with
//! no bead, the smoothing choices and the mm conversion, against decoding the same frame from JPEG. Owns only this
//! bench; touches no service code.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use opencv::core::{Mat, Rect, Size, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use weldvision_measure::width_profile::{profile, ProfileOptions};
use weldvision_synth::bead::{BeadOptions, BeadScene};
use weldvision_vision::width::coarse::{smooth, Smoothing};
use weldvision_vision::width::{WidthConfig, WidthTracker};

const FRAMES: usize = 24;

fn scene() -> BeadScene {
    BeadScene::generate(FRAMES, 11, 0.0, &BeadOptions::default()).expect("bead scene")
}

fn seeds(scene: &BeadScene) -> [[f64; 2]; 2] {
    scene.edge_midpoints_px(0).expect("edges in view")
}

/// The frames in ping-pong order, so the tracker always sees a smooth sequence.
fn order(k: usize) -> usize {
    let m = k % (2 * FRAMES - 2);
    if m < FRAMES {
        m
    } else {
        2 * FRAMES - 2 - m
    }
}

fn bench_width(c: &mut Criterion) {
    // As the service runs: OpenCV's own thread pool off.
    weldvision_vision::own_the_threads().expect("OpenCV threads");
    let scene = scene();
    let jpegs: Vec<Vector<u8>> = scene
        .frames
        .iter()
        .map(|f| {
            let mut buf = Vector::<u8>::new();
            opencv::imgcodecs::imencode(".jpg", &f.image, &mut buf, &Vector::new()).expect("jpeg");
            buf
        })
        .collect();
    let mut group = c.benchmark_group("width");
    group
        .sample_size(50)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));

    group.bench_function("decode_jpeg_800x600_gray", |b| {
        let mut k = 0;
        b.iter(|| {
            k += 1;
            black_box(
                opencv::imgcodecs::imdecode(
                    &jpegs[k % FRAMES],
                    opencv::imgcodecs::IMREAD_GRAYSCALE,
                )
                .expect("decode"),
            )
        })
    });

    group.bench_function("track_frame_800x600", |b| {
        let mut t = WidthTracker::new(
            WidthConfig {
                seeds: Some(seeds(&scene)),
            },
            800,
            600,
        )
        .expect("tracker");
        let mut k = 0;
        b.iter(|| {
            k += 1;
            let f = t.measure(&scene.frames[order(k)].image).expect("measure");
            assert!(f.edges.is_some(), "{:?}", f.warnings);
            black_box(f)
        })
    });

    group.bench_function("find_and_measure_first_frame_800x600", |b| {
        b.iter(|| {
            let mut t = WidthTracker::new(WidthConfig::default(), 800, 600).expect("tracker");
            black_box(t.measure(&scene.frames[0].image).expect("measure"))
        })
    });

    // A frame with no bead (a plate's noise): every orientation of the sweep is tried and
    // every candidate probed, as on each frame of a stream before the arc starts.
    let mut plate =
        Mat::new_rows_cols_with_default(600, 800, opencv::core::CV_8UC1, 0.into()).expect("plate");
    opencv::core::randn(
        &mut plate,
        &Vector::from_slice(&[100.0]),
        &Vector::from_slice(&[8.0]),
    )
    .expect("noise");
    group.bench_function("search_frame_without_bead_800x600", |b| {
        b.iter(|| {
            let mut t = WidthTracker::new(WidthConfig::default(), 800, 600).expect("tracker");
            let f = t.measure(&plate).expect("measure");
            assert!(f.curves.is_none() || f.confidence < 0.5);
            black_box(f)
        })
    });

    let truth = scene.rig.truth();
    let model = weldvision_measure::tool_pose::posed(truth.model, truth.pose)
        .expect("the rig's pose is a rotation");
    let mut t = WidthTracker::new(
        WidthConfig {
            seeds: Some(seeds(&scene)),
        },
        800,
        600,
    )
    .expect("tracker");
    let curves = t
        .measure(&scene.frames[0].image)
        .expect("measure")
        .curves
        .expect("edge curves");
    let opts = ProfileOptions::default();
    group.bench_function("width_profile", |b| {
        b.iter(|| black_box(profile(&model, &curves, &opts).expect("profile")))
    });

    // The calibration's and the pose's part of a width's u_mm, per frame: the middle section's
    // edge pixels through every sigma point of a full joint covariance (9 intrinsics + 6 pose,
    // all free: the most sigma points a model can have).
    let p = profile(&model, &curves, &opts).expect("profile");
    let [a, b] = p.sections[p.sections.len() / 2].edges_px;
    let camera = weldvision_measure::convert::camera_of(&model);
    let pose = model.pose.as_ref().expect("posed");
    let tool = weldvision_measure::convert::tool_pose_of(pose).expect("tool pose");
    let sd = [
        0.5, 0.5, 0.8, 0.8, 1e-3, 2e-3, 1e-4, 1e-4, 3e-3, 1e-4, 1e-4, 1e-4, 0.05, 0.05, 0.1,
    ];
    let cov = nalgebra::DMatrix::from_fn(15, 15, |r, c| if r == c { sd[r] * sd[r] } else { 0.0 });
    let spread = weldvision_measure::uncertainty::Spread::build(
        &camera,
        9,
        Some(tool),
        Some(pose),
        &cov,
        0.05,
    );
    group.bench_function("width_calibration_uncertainty", |bch| {
        bch.iter(|| {
            black_box(spread.distance_u_mm(
                nalgebra::Point2::new(a[0], a[1]),
                nalgebra::Point2::new(b[0], b[1]),
            ))
        })
    });

    // Step 3 on one coarse window (128 px at full resolution, 64 px as the tracker runs it).
    let [s0, _] = seeds(&scene);
    let roi = Mat::roi(
        &scene.frames[0].image,
        Rect::new(s0[0] as i32 - 64, s0[1] as i32 - 64, 128, 128),
    )
    .expect("roi")
    .try_clone()
    .expect("clone");
    let mut half = Mat::default();
    imgproc::resize(
        &roi,
        &mut half,
        Size::new(64, 64),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )
    .expect("resize");
    for (name, img) in [("128", &roi), ("64", &half)] {
        for (how, label) in [
            (Smoothing::Bilateral, "median_bilateral"),
            (Smoothing::MeanShift, "mean_shift"),
        ] {
            group.bench_function(format!("smooth_{label}_{name}px"), |b| {
                b.iter(|| black_box(smooth(img, how).expect("smooth")))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_width);
criterion_main!(benches);
