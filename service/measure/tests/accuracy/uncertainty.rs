//! The uncertainty the service reports against the spread it should predict (issue 17): on
//! rendered views with known truth, calibrate from many random subsets of a pool of views, set
//! the pose each time from a fresh image of the grid at the working position (its own sensor
//! noise), and compare the observed spread of the focal length, of a projected surface point and
//! of a width with the σ the service reports for them. They must agree within a factor of 1.5.

use nalgebra::{Point2, Rotation3, Vector3};
use opencv::core::Vector;
use opencv::prelude::*;
use weldvision_api::{CalibrationOptions, MachineReadings, Pattern, ProjectRequest};
use weldvision_geometry::rng::Rng;
use weldvision_geometry::Rigid;
use weldvision_measure::calibration::Upload;
use weldvision_measure::tool_pose::{pose_from_image, project};
use weldvision_measure::uncertainty::Spread;
use weldvision_synth::{CalibScene, RenderOptions, Renderer};
use weldvision_vision::decode::DecodeLimits;

/// Views in the pool, subsets drawn, views per subset.
const POOL: usize = 90;
const SUBSETS: usize = 40;
const PER_SUBSET: usize = 10;

fn png(image: &opencv::core::Mat) -> Vec<u8> {
    let mut buf = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", image, &mut buf, &Vector::new()).unwrap();
    buf.to_vec()
}

fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn reported_sigma_matches_the_spread_of_repeated_calibrations() {
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let pattern = Pattern::chessboard(9, 6, 20.0);
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
    let opts = RenderOptions {
        blur_px: 0.8,
        noise: 3.0,
        ..Default::default()
    };
    let pool = CalibScene::generate(
        Renderer::new(camera, w, h, 2),
        pattern.clone(),
        target.as_ref(),
        POOL,
        45.0,
        &opts,
        23,
    )
    .unwrap();
    let views = pool.encode_png().unwrap();
    let truth = pool.renderer.camera.clone();
    let machine = MachineReadings {
        cnc_origin: [0.0, 0.0, 0.0],
        cnc_capture: [0.0, 0.0, 0.0],
        grid_to_machine: None,
    };
    // A pixel to project, and two pixels ~25 mm apart on the surface: "a width".
    let q = Point2::new(600.0, 450.0);
    let (a, b) = (Point2::new(470.0, 400.0), Point2::new(530.0, 400.0));

    let mut rng = Rng::new(7);
    // Where a pixel's true ray meets the surface (the grid plane; with both CNC readings zero the
    // nozzle frame is the grid frame).
    let on_surface = |pose: &Rigid, px: Point2<f64>| {
        let ray = truth.undistort(px).unwrap();
        let inv = pose.inverse();
        let (o, d) = (inv.t, inv.r * Vector3::new(ray.x, ray.y, 1.0));
        o - d * (o.z / d.z)
    };
    let (mut fx, mut fx_err, mut sd_fx, mut sd_fx_cv) = (vec![], vec![], vec![], vec![]);
    let (mut points, mut u_point) = (vec![], vec![]);
    let (mut widths, mut u_width) = (vec![], vec![]);
    for s in 0..SUBSETS {
        let mut chosen: Vec<usize> = (0..POOL).collect();
        for i in 0..PER_SUBSET {
            let j = i + (rng.uniform() * (POOL - i) as f64) as usize % (POOL - i);
            chosen.swap(i, j);
        }
        let mut uploads: Vec<Upload> = chosen[..PER_SUBSET]
            .iter()
            .map(|&i| Upload {
                file: views[i].0.clone(),
                bytes: views[i].1.clone(),
            })
            .collect();
        let mut model =
            crate::common::calibrate(&mut uploads, &pattern, &CalibrationOptions::default())
                .unwrap();
        let cov = model
            .covariance
            .clone()
            .expect("a calibrated model has a covariance");
        fx.push(model.k[0][0]);
        sd_fx.push(cov.matrix[0][0].sqrt());
        sd_fx_cv.push(model.std.as_ref().unwrap().fx);

        // The working position, a little different each time (so that the extrinsic view's own
        // detection errors differ too): the grid ~420 mm in front, tilted 15–25°.
        let tilt = rng.range(15.0, 25.0).to_radians();
        let turn = rng.range(-0.3, 0.3);
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), turn)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), tilt);
        let work = Rigid::new(
            *r.matrix(),
            Vector3::new(
                rng.range(-90.0, -70.0),
                rng.range(-60.0, -40.0),
                rng.range(400.0, 440.0),
            ),
        );
        let ext = RenderOptions {
            seed: 5000 + s as u64,
            ..opts.clone()
        };
        let image = png(&pool.renderer.render(target.as_ref(), &work, &ext).unwrap());
        let pose = pose_from_image(
            &model,
            "work.png",
            &image,
            "sha".into(),
            machine.clone(),
            None,
            &DecodeLimits::default(),
        )
        .unwrap();
        model.pose = Some(pose);
        let answer = project(
            &model,
            &ProjectRequest {
                pixels: vec![[q.x, q.y], [a.x, a.y], [b.x, b.y]],
                plane: None,
                robot: None,
            },
        )
        .unwrap();
        let p = &answer.points;
        fx_err.push(model.k[0][0] - truth.fx());
        points.push(Vector3::from(p[0].nozzle_mm) - on_surface(&work, q));
        u_point.push(p[0].u_mm.expect("a posed, calibrated model gives u_mm"));
        let width = (Vector3::from(p[1].nozzle_mm) - Vector3::from(p[2].nozzle_mm)).norm();
        widths.push(width - (on_surface(&work, a) - on_surface(&work, b)).norm());
        u_width.push(Spread::of(&model).unwrap().distance_u_mm(a, b).unwrap());
    }

    let point_err = rms(&points.iter().map(|e| e.norm()).collect::<Vec<_>>());
    // Errors against the truth (bias included), and the spread about their own mean.
    let rows = [
        (
            "focal length fx (px)",
            rms(&sd_fx),
            rms(&fx_err),
            std_dev(&fx),
        ),
        ("projected point (mm)", rms(&u_point), point_err, {
            let sd = |k: usize| std_dev(&points.iter().map(|p| p[k]).collect::<Vec<_>>());
            (sd(0).powi(2) + sd(1).powi(2) + sd(2).powi(2)).sqrt()
        }),
        (
            "width ~25 mm (mm)",
            rms(&u_width),
            rms(&widths),
            std_dev(&widths),
        ),
    ];
    eprintln!("{SUBSETS} calibrations of {PER_SUBSET} views drawn from {POOL}");
    eprintln!("| quantity | reported σ (RMS) | RMS error against truth | spread | error / σ |");
    for (what, reported, observed, spread) in rows {
        eprintln!(
            "| {what} | {reported:.5} | {observed:.5} | {spread:.5} | {:.2} |",
            observed / reported
        );
    }
    // The model's std is the covariance's diagonal (OpenCV 4.6's own stdDeviationsIntrinsics
    // came out √2 larger here, 0.68 of it on this set: its σ² divides the residuals' sum of
    // squares by the number of points, not of coordinates).
    assert!(
        (rms(&sd_fx) / rms(&sd_fx_cv) - 1.0).abs() < 1e-9,
        "std.fx is the covariance's"
    );
    for (what, reported, observed, _) in rows {
        let ratio = observed / reported;
        assert!(
            (1.0 / 1.5..=1.5).contains(&ratio),
            "{what}: observed spread {observed:.5} against reported σ {reported:.5} (ratio {ratio:.2})"
        );
    }
}
