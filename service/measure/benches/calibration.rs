//! Calibration speed benchmark (criterion): decode + detect + solve on 15 synthetic 800×600 views and the 20 udacity photos.
//! Owns only this bench; must not touch the library crates, the HTTP layer or tests. Compared with OpenCV-Python by benches/compare_calibration.sh.

use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, SamplingMode};
use nalgebra::Matrix3;
use weldvision_api::{CalibrationOptions, MixedSizes, Model, Pattern, ViewStatus};
use weldvision_geometry::CameraModel;
use weldvision_measure::calibration::{calibrate_model, ModelStamp, Upload};
use weldvision_synth::{CalibScene, RenderOptions, Renderer};
use weldvision_vision::decode::DecodeLimits;

const SYNTH_VIEWS: usize = 15;
const SYNTH_SEED: u64 = 7;

/// An 800×600 camera with f ≈ 800 px and noticeable barrel distortion.
fn bench_camera() -> CameraModel {
    let k = Matrix3::new(800.0, 0.0, 401.7, 0.0, 799.0, 298.4, 0.0, 0.0, 1.0);
    CameraModel::new(k, &[-0.25, 0.08, 0.0003, -0.0002, -0.01])
}

/// Renders the synthetic views once, as PNG uploads; writes them to `WV_BENCH_DUMP` if set.
fn synthetic_uploads(pattern: &Pattern) -> Vec<Upload> {
    let target = weldvision_synth::target::for_pattern(pattern).expect("a chessboard target");
    let scene = CalibScene::generate(
        Renderer::new(bench_camera(), 800, 600, 3),
        pattern.clone(),
        target.as_ref(),
        SYNTH_VIEWS,
        40.0,
        &RenderOptions::default(),
        SYNTH_SEED,
    )
    .expect("synthetic scene");
    let pngs = scene.encode_png().expect("PNG encoding");
    if let Some(dir) = std::env::var_os("WV_BENCH_DUMP") {
        let dir = PathBuf::from(dir);
        std::fs::create_dir_all(&dir).expect("create WV_BENCH_DUMP");
        for (name, bytes) in &pngs {
            std::fs::write(dir.join(name), bytes).expect("write synthetic PNG");
        }
        eprintln!("wrote {} synthetic views to {}", pngs.len(), dir.display());
    }
    pngs.into_iter()
        .map(|(file, bytes)| Upload { file, bytes })
        .collect()
}

fn jpg_uploads(dir: &Path) -> Vec<Upload> {
    let mut uploads: Vec<Upload> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("read {}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .map(|p| Upload {
            file: p.file_name().unwrap().to_string_lossy().into(),
            bytes: std::fs::read(&p).expect("read image"),
        })
        .collect();
    uploads.sort_by(|a, b| a.file.cmp(&b.file));
    uploads
}

/// One machine-readable line per case, for the comparison script; `truth` is (fx, fy) when known.
fn report(case: &str, model: &Model, truth: Option<(f64, f64)>) {
    let used = model
        .per_view
        .iter()
        .filter(|v| v.status == ViewStatus::Used)
        .count();
    let truth = truth.map_or(String::new(), |(fx, fy)| {
        format!(",\"true_fx\":{fx:.4},\"true_fy\":{fy:.4}")
    });
    println!(
        "WV_RESULT {{\"case\":\"{case}\",\"views\":{},\"views_used\":{used},\"rms\":{:.6},\"fx\":{:.4},\"fy\":{:.4}{truth}}}",
        model.per_view.len(),
        model.rms_px.unwrap_or(f64::NAN),
        model.k[0][0],
        model.k[1][1],
    );
}

fn bench_calibration(c: &mut Criterion) {
    // As the service runs: OpenCV's own thread pool off.
    weldvision_vision::own_the_threads().expect("OpenCV threads");
    let limits = DecodeLimits::default();

    let synth_pattern = Pattern::chessboard(9, 6, 20.0);
    let mut synth = synthetic_uploads(&synth_pattern);
    let synth_options = CalibrationOptions::default();

    let mut udacity = jpg_uploads(&weldvision_testkit::udacity());
    let udacity_pattern = Pattern::chessboard(9, 6, 1.0);
    let udacity_options = CalibrationOptions {
        mixed_sizes: MixedSizes::DropMinority,
        ..Default::default()
    };

    // Every iteration takes seconds: criterion's floor of 10 samples at one iteration each,
    // plus one warm-up iteration, is the whole cost (it notes that 10 samples overrun the
    // measurement time; that is expected). The last result is kept to print once.
    let mut group = c.benchmark_group("calibrate");
    group
        .sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(1))
        .measurement_time(Duration::from_secs(5));
    let mut last: Option<Model> = None;
    group.bench_function("synthetic_15_views_800x600", |b| {
        b.iter(|| {
            last = Some(
                calibrate_model(
                    &mut synth,
                    &synth_pattern,
                    &synth_options,
                    &limits,
                    ModelStamp::fixed("bench"),
                )
                .map(|c| c.model)
                .expect("synthetic calibration"),
            )
        })
    });
    if let Some(model) = last.take() {
        let cam = bench_camera();
        report("synthetic", &model, Some((cam.fx(), cam.fy())));
    }
    group.bench_function("udacity_20_views_1280x720", |b| {
        b.iter(|| {
            last = Some(
                calibrate_model(
                    &mut udacity,
                    &udacity_pattern,
                    &udacity_options,
                    &limits,
                    ModelStamp::fixed("bench"),
                )
                .map(|c| c.model)
                .expect("udacity calibration"),
            )
        })
    });
    if let Some(model) = last.take() {
        report("udacity", &model, None);
    }
    group.finish();
}

criterion_group!(benches, bench_calibration);
criterion_main!(benches);
