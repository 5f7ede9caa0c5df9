//! Light-plane accuracy against rendered truth at the structured-light paper's geometry: the
//! line on the flat surface at known tool raises, through the exact lens, back to a plane.

use weldvision::laser_plane::{plane_from_offsets, LaserError, LaserImage};
use weldvision::synth::laser::{render, HeightField, LaserLook, LaserRig};

fn images(rig: &LaserRig, offsets: &[f64], look: &LaserLook) -> Vec<LaserImage> {
    offsets
        .iter()
        .enumerate()
        .map(|(i, h)| LaserImage {
            file: format!("raise{i}.png"),
            sha256: String::new(),
            gray: render(rig, &HeightField::Level(-h), look, 40 + i as u64)
                .unwrap()
                .image,
        })
        .collect()
}

#[test]
fn the_light_plane_from_known_raises_is_within_five_hundredths_of_a_degree() {
    let rig = LaserRig::paper_like();
    let model = rig.posed_model().unwrap();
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
    let n = nalgebra::Vector3::from(plane.n);
    if n.dot(&truth.n) < 0.0 {
        truth.n = -truth.n;
        truth.d = -truth.d;
    }
    let angle = n.angle(&truth.n).to_degrees();
    eprintln!(
        "light plane: {angle:.4}° from the truth, d {:.4} mm (truth {:.4}), rms {:.4} mm over {} points, elevation {:.3}°",
        plane.d, truth.d, plane.rms_mm, plane.points, plane.elevation_deg
    );
    assert!(angle < 0.05, "{angle}°");
    assert!(
        (plane.d - truth.d).abs() < 0.02,
        "{} vs {}",
        plane.d,
        truth.d
    );
    assert!((plane.elevation_deg - 25.0).abs() < 0.05);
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
    let model = rig.posed_model().unwrap();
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
