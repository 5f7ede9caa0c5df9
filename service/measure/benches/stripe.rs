//! Stripe extraction on a 1528x1200 frame, stripe across, noise sigma 3; then a whole depth frame
//! (stripe, undistortion, rays ∩ light plane, heights) and the frame's PNG/JPEG decode beside it.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use weldvision_vision::grey::GreyView;
use weldvision_vision::laser::stripe::{extract, orientation, Along, Method, StripeOptions};

const W: usize = 1528;
const H: usize = 1200;

fn frame() -> Vec<u8> {
    let mut rng = weldvision_geometry::rng::Rng::new(0x9e37_79b9_7f4a_7c15);
    let mut uniform = move || rng.uniform();
    let mut px = vec![0u8; W * H];
    for y in 0..H {
        for x in 0..W {
            let xf = x as f64;
            let mu = 600.0 + 0.05 * xf + 40.0 * (xf / 300.0).sin();
            let d = (y as f64 - mu) / 1.8;
            let noise: f64 = (0..4).map(|_| uniform()).sum::<f64>() - 2.0;
            let v = 25.0 + 150.0 * (-0.5 * d * d).exp() + 3.0 * 3.0f64.sqrt() * noise;
            px[y * W + x] = v.round().clamp(0.0, 255.0) as u8;
        }
    }
    px
}

fn bench(c: &mut Criterion) {
    // As the service runs: OpenCV's own thread pool off.
    weldvision_vision::own_the_threads().expect("OpenCV threads");
    let px = frame();
    let view = GreyView::new(W, H, W, &px).expect("valid frame");
    let gauss = StripeOptions::default();
    let centroid = StripeOptions {
        method: Method::Centroid,
        ..StripeOptions::default()
    };
    let res = extract(&view, None, &gauss);
    assert_eq!(res.along, Along::Columns);
    assert!(res.points.len() > W * 9 / 10, "{:?}", res.rejected);
    c.bench_function("extract gaussian, columns given", |b| {
        b.iter(|| extract(black_box(&view), Some(Along::Columns), &gauss))
    });
    c.bench_function("extract gaussian, orientation auto", |b| {
        b.iter(|| extract(black_box(&view), None, &gauss))
    });
    c.bench_function("extract centroid, columns given", |b| {
        b.iter(|| extract(black_box(&view), Some(Along::Columns), &centroid))
    });
    c.bench_function("orientation", |b| b.iter(|| orientation(black_box(&view))));
    // The same frame transposed: the stripe runs down, one centre per row.
    let mut t = vec![0u8; W * H];
    for y in 0..H {
        for x in 0..W {
            t[x * H + y] = px[y * W + x];
        }
    }
    let tview = GreyView::new(H, W, H, &t).expect("valid frame");
    assert_eq!(orientation(&tview), Along::Rows);
    c.bench_function("extract gaussian, rows given (transposed frame)", |b| {
        b.iter(|| extract(black_box(&tview), Some(Along::Rows), &gauss))
    });
}

fn depth(c: &mut Criterion) {
    // As the service runs: OpenCV's own thread pool off.
    weldvision_vision::own_the_threads().expect("OpenCV threads");
    use weldvision_measure::depth::DepthGauge;
    use weldvision_measure::laser_plane::{plane_from_offsets, LaserImage};
    use weldvision_synth::laser::{render, HeightField, LaserLook, LaserRig};
    let rig = LaserRig::paper_like();
    let truth = rig.truth();
    let mut model =
        weldvision_measure::tool_pose::posed(truth.model, truth.pose).expect("posed rig");
    let offsets = [0.0, 2.0, 4.0, 6.0];
    let images: Vec<LaserImage> = offsets
        .iter()
        .map(|h| LaserImage {
            file: String::new(),
            sha256: String::new(),
            grey: render(&rig, &HeightField::Level(-h), &LaserLook::default(), 1)
                .expect("render")
                .image,
        })
        .collect();
    model.laser_plane = Some(plane_from_offsets(&model, &images, &offsets).expect("plane"));
    let gauge = DepthGauge::new(&model).expect("gauge");
    let pool = HeightField::Pool {
        cx: 0.0,
        cy: 0.8,
        radius: 3.0,
        depth: 0.38,
    };
    let frame = render(&rig, &pool, &LaserLook::default(), 2)
        .expect("render")
        .image;
    c.bench_function("depth frame (stripe + triangulation), 1528x1200", |b| {
        b.iter(|| gauge.measure(black_box(&frame)).expect("depth"))
    });
    let mut jpg = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".jpg", &frame, &mut jpg, &opencv::core::Vector::new())
        .expect("encode");
    c.bench_function("JPEG decode of the same frame (imdecode, grey)", |b| {
        b.iter(|| {
            opencv::imgcodecs::imdecode(black_box(&jpg), opencv::imgcodecs::IMREAD_GRAYSCALE)
                .expect("decode")
        })
    });
}

criterion_group!(benches, bench, depth);
criterion_main!(benches);
