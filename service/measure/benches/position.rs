//! Robot positioning per frame on the laser-ranging paper's 1280×1024 camera: Otsu + connected
//! blobs + centroids, then a whole position frame (target, undistort, ray ∩ face), with the
//! frame's JPEG decode beside it; and the teaching step once.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use opencv::core::Vector;
use weldvision_api::{FrameHeader, PositionRequest, TargetChoice};
use weldvision_measure::positioning::{teach, PositionGauge};
use weldvision_synth::endface::{EndFace, EndFaceRig};

fn bench(c: &mut Criterion) {
    // As the service runs: OpenCV's own thread pool off.
    weldvision_vision::own_the_threads().expect("OpenCV threads");
    let rig = EndFaceRig::paper_like();
    let mut model = weldvision_synth::rig_truth(
        "bench",
        "bench",
        &rig.camera,
        (rig.width, rig.height),
        &weldvision_geometry::Rigid::new(
            nalgebra::Matrix3::identity(),
            nalgebra::Vector3::new(0.0, 0.0, 200.0),
        ),
        weldvision_api::MachineReadings {
            cnc_origin: [0.0; 3],
            cnc_capture: [0.0; 3],
            grid_to_machine: None,
        },
    )
    .model;
    let (face, marks) = EndFace::teaching();
    let pose = rig.pose([15.0, 15.0], 200.0, 2.0, 0.0);
    let teaching = rig.render(&face, &pose, 1).expect("rendered");
    c.bench_function("teach (blobs, match, fit, PnP)", |b| {
        b.iter(|| teach(&model, black_box(&teaching), &marks, 200.0, [0.0; 3]))
    });
    model.scale = Some(teach(&model, &teaching, &marks, 200.0, [0.0; 3]).expect("taught"));
    let frame = rig
        .render(&EndFace::with_target([25.0, 10.0], 1.5), &pose, 2)
        .expect("rendered");
    c.bench_function("find_blobs 1280x1024", |b| {
        b.iter(|| weldvision_vision::marks::find_blobs(black_box(&frame)))
    });
    let gauge = PositionGauge::new(
        &model,
        PositionRequest {
            target: TargetChoice::Largest,
            z_mm: 300.0,
            template: None,
        },
        None,
    )
    .expect("a gauge");
    let header = FrameHeader {
        range_mm: Some(190.0),
        ..Default::default()
    };
    c.bench_function("position frame (blobs, target, ray ∩ face)", |b| {
        b.iter(|| {
            let mut w = Vec::new();
            gauge.measure(black_box(&frame), Some(&header), &mut w)
        })
    });
    let mut jpeg = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".jpg", &frame, &mut jpeg, &Vector::new()).expect("encoded");
    let bytes = jpeg.as_slice().to_vec();
    c.bench_function("JPEG decode 1280x1024 (the floor)", |b| {
        b.iter(|| {
            weldvision_vision::decode::decode_grey("f.jpg", black_box(&bytes), &Default::default())
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
