//! Light-plane accuracy against rendered truth at the structured-light paper's geometry: the
//! line on the flat surface at known tool raises, through the exact lens, back to a plane.

use weldvision_measure::laser_plane::{plane_from_offsets, LaserError};
use weldvision_synth::laser::{render, HeightField, LaserLook, LaserRig};

use crate::laser_rig::{calibrated_model, calibrated_model_with, images};

#[test]
fn the_light_plane_from_known_raises_is_within_five_hundredths_of_a_degree() {
    let rig = LaserRig::paper_like();
    let model = crate::common::posed(rig.truth()).unwrap();
    let offsets = [0.0, 1.5, 3.0, 4.5, 6.0];
    let plane = plane_from_offsets(
        &model,
        &images(&rig, &offsets, &LaserLook::default()),
        &offsets,
    )
    .unwrap();
    // The service orients n like the work surface's normal (into the surface); the rig's
    // truth has it the other way up.
    let mut truth = rig.light_plane_nozzle();
    let n = nalgebra::Vector3::from(plane.n.expect("posed: a nozzle-frame plane"));
    let (d, elevation) = (plane.d.unwrap(), plane.elevation_deg.unwrap());
    if n.dot(&truth.n) < 0.0 {
        truth.n = -truth.n;
        truth.d = -truth.d;
    }
    let angle = n.angle(&truth.n).to_degrees();
    eprintln!(
        "light plane: {angle:.4}° from the truth, d {:.4} mm (truth {:.4}), rms {:.4} mm over {} points, elevation {:.3}°",
        d, truth.d, plane.rms_mm, plane.points, elevation
    );
    assert!(angle < 0.05, "{angle}°");
    assert!((d - truth.d).abs() < 0.02, "{d} vs {}", truth.d);
    assert!((elevation - 25.0).abs() < 0.05);
    assert!(plane.rms_mm < 0.02);
    assert_eq!(plane.per_image.len(), offsets.len());
    assert!(plane
        .per_image
        .iter()
        .all(|r| r.used > 100 && r.residual_mm.unwrap() < 0.02));
}

#[test]
fn one_height_or_mismatched_offsets_are_refused_with_a_reason() {
    let rig = LaserRig::paper_like();
    let model = crate::common::posed(rig.truth()).unwrap();
    let look = LaserLook::default();
    let same = [2.0, 2.0, 2.0];
    match plane_from_offsets(&model, &images(&rig, &same, &look), &same) {
        Err(LaserError::Degenerate(m)) => assert!(m.contains("two different offsets"), "{m}"),
        other => panic!("{:?}", other.map(|p| p.n)),
    }
    let imgs = images(&rig, &[0.0, 2.0], &look);
    assert!(matches!(
        plane_from_offsets(&model, &imgs, &[0.0]),
        Err(LaserError::Invalid(_))
    ));
    // Dark images: no stripe, so no plane.
    let dark = LaserLook {
        amplitude: 0.0,
        ..Default::default()
    };
    let offsets = [0.0, 2.0, 4.0];
    assert!(matches!(
        plane_from_offsets(&model, &images(&rig, &offsets, &dark), &offsets),
        Err(LaserError::Degenerate(_))
    ));
}

#[test]
fn block_heights_of_the_papers_table_within_one_percent() {
    use weldvision_measure::depth::DepthGauge;
    let rig = LaserRig::paper_like();
    let gauge = DepthGauge::new(&calibrated_model(&rig)).unwrap();
    // The paper's table 1 heights, side by side along the line (it measured 1.8–5.3 % off).
    let blocks = [
        (-11.0, -6.5, 0.51),
        (-5.0, -0.5, 1.23),
        (1.0, 5.5, 2.00),
        (7.0, 11.5, 2.23),
    ];
    let field = HeightField::Blocks(blocks.to_vec());
    let frame = render(&rig, &field, &LaserLook::default(), 7).unwrap();
    let depth = gauge
        .measure(&frame.image)
        .unwrap()
        .depth
        .expect("a profile");
    assert!(depth.max_depth_mm < 0.01, "{}", depth.max_depth_mm);
    for (x0, x1, h) in blocks {
        // The block's top, away from its edges; the nozzle frame's x is the rig's.
        let mut on: Vec<f64> = depth
            .profile_nozzle_mm
            .iter()
            .zip(&depth.heights_mm)
            .filter(|(p, _)| p[0] > x0 + 0.5 && p[0] < x1 - 0.5)
            .map(|(_, z)| *z)
            .collect();
        assert!(on.len() > 50, "{} points on the block at {x0}", on.len());
        on.sort_by(f64::total_cmp);
        let measured = on[on.len() / 2];
        let err = (measured - h).abs() / h * 100.0;
        eprintln!(
            "block {h:.2} mm: measured {measured:.4} mm ({err:.2} %) over {} points",
            on.len()
        );
        assert!(err < 1.0, "{measured} vs {h}");
    }
    assert!((depth.max_height_mm - 2.23).abs() < 0.0223);
}

#[test]
fn a_pool_dip_of_0_38_mm_within_two_hundredths() {
    use weldvision_measure::depth::DepthGauge;
    let rig = LaserRig::paper_like();
    let gauge = DepthGauge::new(&calibrated_model(&rig)).unwrap();
    // Centred where the line lights the pool's bottom (the lit point moves by h / tan 25°).
    let cy = 0.38 / 25f64.to_radians().tan();
    for (depth_mm, seed) in [(0.38, 3), (-0.25, 4)] {
        let field = HeightField::Pool {
            cx: 0.0,
            cy: if depth_mm > 0.0 {
                cy
            } else {
                -0.25 / 25f64.to_radians().tan()
            },
            radius: 3.0,
            depth: depth_mm,
        };
        let truth = rig
            .lit_curve(&field, 0.01)
            .iter()
            .map(|p| p.z)
            .fold(
                0.0,
                |a: f64, z| if depth_mm > 0.0 { a.min(z) } else { a.max(z) },
            );
        let frame = render(&rig, &field, &LaserLook::default(), seed).unwrap();
        let d = gauge
            .measure(&frame.image)
            .unwrap()
            .depth
            .expect("a profile");
        let measured = if depth_mm > 0.0 {
            -d.max_depth_mm
        } else {
            d.max_height_mm
        };
        eprintln!("pool {depth_mm} mm: extreme {measured:.4} mm, truth {truth:.4} mm");
        assert!((measured - truth).abs() < 0.02, "{measured} vs {truth}");
        assert!(
            (truth.abs() - depth_mm.abs()).abs() < 1e-3,
            "the line crosses the pool's extreme"
        );
    }
}

#[test]
fn a_dark_frame_gives_no_depth_and_says_why() {
    use weldvision_measure::depth::DepthGauge;
    let rig = LaserRig::paper_like();
    let gauge = DepthGauge::new(&calibrated_model(&rig)).unwrap();
    let dark = LaserLook {
        amplitude: 0.0,
        ..Default::default()
    };
    let frame = render(&rig, &HeightField::Flat, &dark, 9).unwrap();
    let out = gauge.measure(&frame.image).unwrap();
    assert!(out.depth.is_none());
    assert!(
        out.warnings.iter().any(|w| w.0 == "no_stripe"),
        "{:?}",
        out.warnings
    );
    // Without a light plane a depth gauge is refused, saying what the model lacks.
    let err = DepthGauge::new(&crate::common::posed(rig.truth()).unwrap()).unwrap_err();
    assert!(err.contains("light plane, and model"), "{err}");
}

/// The torch camera sees the bead and, 4 mm behind the image centre, the laser line across
/// it dipping into a 0.30 mm pool: width and depth measured together on the same frames. (The
/// torch's view is 20 mm wide; a raise of h moves the line 2.1·h along the bead, so the plane is
/// calibrated from raises up to 3 mm.)
#[test]
fn width_and_depth_on_one_camera_that_sees_bead_and_line() {
    use std::time::Instant;
    use weldvision_api::{MeasureRequest, Quantity, WidthRequest};
    use weldvision_measure::measurer::Measurer;
    use weldvision_synth::bead::{BeadOptions, BeadScene};
    use weldvision_synth::laser::overlay;

    let scene = BeadScene::generate(6, 17, 0.0, &BeadOptions::default()).unwrap();
    let rig = LaserRig::on_torch(&scene, -4.0);
    let model = calibrated_model_with(&rig, &[0.0, 1.0, 2.0, 3.0]);
    let plane = model.laser_plane.clone().unwrap();
    let truth = rig.light_plane_nozzle();
    let n = plane.n.expect("posed");
    // The same plane either way round (the service orients n; the rig does not).
    let angle = (n[0] * truth.n.x + n[1] * truth.n.y + n[2] * truth.n.z)
        .abs()
        .min(1.0)
        .acos()
        .to_degrees();
    eprintln!(
        "torch light plane: {angle:.4}° from truth, rms {:.4} mm",
        plane.rms_mm
    );
    assert!(angle < 0.05, "{angle}");

    let depth_mm = 0.30;
    let pool = HeightField::Pool {
        cx: 0.0,
        cy: depth_mm / 25f64.to_radians().tan(),
        radius: 2.0,
        depth: depth_mm,
    };
    let look = LaserLook {
        amplitude: 80.0,
        noise: 0.0,
        ..Default::default()
    };
    let request = MeasureRequest {
        depth: None,
        position: None,
        model_id: None,
        measure: vec![Quantity::Width, Quantity::Depth],
        width: Some(WidthRequest {
            seeds: Some(scene.edge_midpoints_px(0).unwrap()),
            ..Default::default()
        }),
        mode: Default::default(),
        rerun: false,
        record: None,
    };
    // The line runs down the torch's image (across a bead running along u), well away from the
    // arc glare ahead of the torch, so the gauge reads it row by row inside its window.
    let gauge = weldvision_measure::depth::DepthGauge::new(&model).unwrap();
    let window = gauge.window().expect("the light plane crosses the image");
    assert_eq!(window.along, weldvision_vision::laser::Along::Rows);
    assert!(window.rect[0] + window.rect[2] < 620, "{window:?}");
    let mut measurer = Measurer::new(model, request).unwrap();
    let (mut worst_w, mut worst_d) = (0f64, 0f64);
    for (k, f) in scene.frames.iter().enumerate() {
        let frame = overlay(&rig, &pool, &look, &f.image, 70 + k as u64).unwrap();
        let (m, _) = measurer
            .measure(k as u64, &frame.image, None, Instant::now())
            .unwrap();
        let w = m.width.flatten().expect("width measured beside the line");
        let d = m
            .depth
            .flatten()
            .unwrap_or_else(|| panic!("depth measured on the bead: {:?}", m.warnings));
        worst_w = worst_w.max((w.mm.unwrap() - f.width_mm).abs());
        worst_d = worst_d.max((d.max_depth_mm - depth_mm).abs());
    }
    eprintln!("bead + line: worst width error {worst_w:.4} mm, worst depth error {worst_d:.4} mm");
    assert!(worst_w < 0.02, "{worst_w}");
    assert!(worst_d < 0.02, "{worst_d}");
}

/// The plate is 0.8 mm thinner than the pose says: heights from the work surface are off by
/// 0.8 mm, heights from the reference line (sent once at start) are right.
#[test]
fn a_reference_line_removes_a_plate_that_is_not_where_the_pose_says() {
    use base64::Engine;
    use std::time::Instant;
    use weldvision_api::{DepthRequest, MeasureRequest, Quantity};
    use weldvision_measure::measurer::Measurer;

    let rig = LaserRig::paper_like();
    let model = calibrated_model(&rig);
    let low = -0.8;
    let plate = HeightField::Level(low);
    let pool = HeightField::Raised(
        low,
        Box::new(HeightField::Pool {
            cx: 0.0,
            cy: (0.38 - low) / 25f64.to_radians().tan(),
            radius: 3.0,
            depth: 0.38,
        }),
    );
    let reference = render(&rig, &plate, &LaserLook::default(), 5)
        .unwrap()
        .image;
    let mut png = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &reference, &mut png, &opencv::core::Vector::new())
        .unwrap();
    let frame = render(&rig, &pool, &LaserLook::default(), 6).unwrap().image;
    let request = |reference: Option<String>| MeasureRequest {
        model_id: None,
        measure: vec![Quantity::Depth],
        width: None,
        depth: Some(DepthRequest { reference }),
        position: None,
        mode: Default::default(),
        rerun: false,
        record: None,
    };
    let depth_with = |reference: Option<String>| {
        let mut m = Measurer::new(model.clone(), request(reference)).unwrap();
        let (out, _) = m.measure(0, &frame, None, Instant::now()).unwrap();
        out.depth.flatten().unwrap()
    };
    let plain = depth_with(None);
    let text = base64::engine::general_purpose::STANDARD.encode(png.as_slice());
    let referenced = depth_with(Some(text));
    eprintln!(
        "plate 0.8 mm low: pool depth {:.4} mm from the work surface, {:.4} mm from the reference line (truth 0.38)",
        plain.max_depth_mm, referenced.max_depth_mm
    );
    assert!(
        (plain.max_depth_mm - 1.18).abs() < 0.02,
        "{}",
        plain.max_depth_mm
    );
    assert!(
        (referenced.max_depth_mm - 0.38).abs() < 0.02,
        "{}",
        referenced.max_depth_mm
    );
    // Away from the pool the referenced heights are zero.
    let flat = referenced
        .heights_mm
        .iter()
        .filter(|h| h.abs() < 0.02)
        .count();
    assert!(flat > referenced.heights_mm.len() / 2, "{flat}");

    // A reference without a line, not base64, or of the wrong size is refused at start.
    let dark = render(
        &rig,
        &HeightField::Flat,
        &LaserLook {
            amplitude: 0.0,
            ..Default::default()
        },
        7,
    )
    .unwrap()
    .image;
    let mut dark_png = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &dark, &mut dark_png, &opencv::core::Vector::new())
        .unwrap();
    for (text, says) in [
        (
            base64::engine::general_purpose::STANDARD.encode(dark_png.as_slice()),
            "no usable laser line",
        ),
        ("not base64!".to_string(), "not base64"),
    ] {
        let err = Measurer::new(model.clone(), request(Some(text)))
            .err()
            .unwrap();
        assert!(err.to_string().contains(says), "{err}");
    }
}

/// Arc light over part of the line, a frame burnt out white, and two lines at once: the part
/// that can be read is, the rest is a warning, and nothing is made up.
#[test]
fn arc_light_saturation_and_two_lines_are_warnings_not_depths() {
    use weldvision_measure::depth::DepthGauge;
    let rig = LaserRig::paper_like();
    let gauge = DepthGauge::new(&calibrated_model(&rig)).unwrap();
    let codes = |w: &[(&'static str, String)]| w.iter().map(|w| w.0).collect::<Vec<_>>();

    // An arc blob sitting on the middle of the line: the columns it covers are rejected, the
    // others still give the flat surface.
    let centre = rig.pixel(&nalgebra::Vector3::zeros()).unwrap();
    let arc = LaserLook {
        arc: Some(([centre.x, centre.y], 100.0)),
        ..Default::default()
    };
    let frame = render(&rig, &HeightField::Flat, &arc, 31).unwrap();
    let out = gauge.measure(&frame.image).unwrap();
    assert!(
        codes(&out.warnings).contains(&"saturated"),
        "{:?}",
        out.warnings
    );
    let d = out.depth.expect("the line either side of the arc");
    eprintln!(
        "arc blob: {} profile points, max depth {:.4} mm, max height {:.4} mm",
        d.heights_mm.len(),
        d.max_depth_mm,
        d.max_height_mm
    );
    assert!(d.max_depth_mm < 0.02 && d.max_height_mm < 0.02, "{d:?}");

    // Burnt out: no depth, a warning.
    let mut white = frame.image.clone();
    opencv::prelude::MatTrait::set_to_def(&mut white, &opencv::core::Scalar::all(255.0)).unwrap();
    let out = gauge.measure(&white).unwrap();
    assert!(out.depth.is_none());
    assert!(!out.warnings.is_empty());

    // Two lines (a reflection 2 mm down): refused as two stripes, not averaged into a depth.
    let a = render(&rig, &HeightField::Flat, &LaserLook::default(), 32)
        .unwrap()
        .image;
    let b = render(&rig, &HeightField::Level(-2.0), &LaserLook::default(), 33)
        .unwrap()
        .image;
    let mut both = opencv::core::Mat::default();
    opencv::core::max(&a, &b, &mut both).unwrap();
    let out = gauge.measure(&both).unwrap();
    assert!(
        out.depth.is_none(),
        "{:?}",
        out.depth.map(|d| d.max_depth_mm)
    );
    assert!(
        codes(&out.warnings).contains(&"two_stripes"),
        "{:?}",
        out.warnings
    );
}

#[test]
fn the_depths_stripe_uncertainty_matches_the_spread_over_sensor_noise() {
    use weldvision_measure::depth::DepthGauge;
    let rig = LaserRig::paper_like();
    let mut model = calibrated_model(&rig);
    // An imported camera carries no covariance: no u_mm claimed.
    let field = HeightField::Pool {
        cx: 0.0,
        cy: 0.38 / 25f64.to_radians().tan(),
        radius: 3.0,
        depth: 0.38,
    };
    let frame = render(&rig, &field, &LaserLook::default(), 3).unwrap();
    let d = DepthGauge::new(&model)
        .unwrap()
        .measure(&frame.image)
        .unwrap();
    assert!(d.depth.unwrap().u_mm.is_none());
    // A covariance of zero for the camera and none for the plane leaves the stripe's own part:
    // it must predict how the depth scatters over frames that differ only in sensor noise.
    let n = 4 + model.dist.len();
    model.covariance = Some(weldvision_api::Covariance {
        params: weldvision_measure::uncertainty::intrinsic_names(model.dist.len()),
        matrix: vec![vec![0.0; n]; n],
    });
    if let Some(p) = model.laser_plane.as_mut() {
        p.covariance = None;
    }
    let gauge = DepthGauge::new(&model).unwrap();
    let (mut depths, mut us) = (vec![], vec![]);
    for seed in 10..30 {
        let frame = render(&rig, &field, &LaserLook::default(), seed).unwrap();
        let d = gauge
            .measure(&frame.image)
            .unwrap()
            .depth
            .expect("a profile");
        depths.push(d.max_depth_mm);
        us.push(d.u_mm.expect("u_mm with a covariance"));
    }
    let m = depths.iter().sum::<f64>() / depths.len() as f64;
    let spread =
        (depths.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (depths.len() - 1) as f64).sqrt();
    let u = (us.iter().map(|x| x * x).sum::<f64>() / us.len() as f64).sqrt();
    eprintln!("depth over 20 noise seeds: spread {spread:.5} mm, stated stripe u {u:.5} mm");
    assert!(
        (1.0 / 1.5..=1.5).contains(&(spread / u)),
        "spread {spread:.5} mm against u {u:.5} mm"
    );
}

/// The laser rig's truth, posed as a stored model: the camera centre in the nozzle frame is
/// its surface-frame position less the tip height.
#[test]
fn the_posed_model_puts_the_tip_above_the_cross_hair() {
    let rig = LaserRig::paper_like();
    let model = crate::common::posed(rig.truth()).unwrap();
    let pose = model.pose.unwrap();
    // The camera centre in the nozzle frame: S coordinates minus the tip height.
    let centre_s = rig.cs.inverse().t;
    for (a, b) in pose
        .t_nc
        .iter()
        .zip([centre_s.x, centre_s.y, centre_s.z - LaserRig::TIP_MM])
    {
        assert!((a - b).abs() < 1e-9, "{:?} vs {centre_s:?}", pose.t_nc);
    }
}
