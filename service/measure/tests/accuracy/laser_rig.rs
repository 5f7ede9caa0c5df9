//! Rendered laser-plane calibrations for the tests: a rig's posed model with its light plane
//! fitted from the line rendered on the flat surface at known tool raises, as a user would.

use weldvision_measure::laser_plane::{plane_from_offsets, LaserImage};
use weldvision_synth::laser::{render, HeightField, LaserLook, LaserRig};

/// The line rendered at each raise in `offsets` (mm), as the images a user would send.
pub fn images(rig: &LaserRig, offsets: &[f64], look: &LaserLook) -> Vec<LaserImage> {
    offsets
        .iter()
        .enumerate()
        .map(|(i, h)| LaserImage {
            file: format!("raise{i}.png"),
            sha256: String::new(),
            grey: render(rig, &HeightField::Level(-h), look, 40 + i as u64)
                .unwrap()
                .image,
        })
        .collect()
}

/// The rig's model with its light plane calibrated from raises of 0–6 mm.
pub fn calibrated_model(rig: &LaserRig) -> weldvision_api::Model {
    calibrated_model_with(rig, &[0.0, 1.5, 3.0, 4.5, 6.0])
}

/// The rig's model with its light plane calibrated from raises at `offsets` (mm).
pub fn calibrated_model_with(rig: &LaserRig, offsets: &[f64]) -> weldvision_api::Model {
    let mut model = crate::common::posed(rig.truth()).unwrap();
    model.laser_plane = Some(
        plane_from_offsets(
            &model,
            &images(rig, offsets, &LaserLook::default()),
            offsets,
        )
        .unwrap(),
    );
    model
}
