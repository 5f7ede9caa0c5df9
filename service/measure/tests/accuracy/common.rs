//! What the accuracy tests share beyond the real-data locator: a rig's posed model, a
//! calibration of a rendered scene and its uploads, and the true width where a measured
//! section crosses a rendered bead.

use weldvision_api::Model;
use weldvision_measure::calibration::{calibrate_model, ModelStamp, Upload};
use weldvision_measure::tool_pose::PoseError;
use weldvision_synth::{CalibScene, RigTruth};
use weldvision_vision::decode::DecodeLimits;
use weldvision_vision::VisionError;

/// A rig's true camera with its true pose, as a stored model revision holds it: the reference
/// model for measuring a synthetic scene.
pub fn posed(truth: RigTruth) -> Result<Model, PoseError> {
    weldvision_measure::tool_pose::posed(truth.model, truth.pose)
}

/// `uploads` calibrated as the route does (default decode limits), with a fixed id and time.
pub fn calibrate(
    uploads: &mut [Upload],
    pattern: &weldvision_api::Pattern,
    options: &weldvision_api::CalibrationOptions,
) -> Result<Model, VisionError> {
    calibrate_model(
        uploads,
        pattern,
        options,
        &DecodeLimits::default(),
        ModelStamp::fixed("test-model"),
    )
    .map(|c| c.model)
}

/// A rendered calibration set as the uploads a client sends: one PNG a view, named as rendered.
pub fn uploads(scene: &CalibScene) -> Vec<Upload> {
    scene
        .encode_png()
        .unwrap()
        .into_iter()
        .map(|(file, bytes)| Upload { file, bytes })
        .collect()
}

/// The middle of a measuring section, between its two edge points, pixels.
pub fn section_mid(edges: &[[f64; 2]; 2]) -> [f64; 2] {
    [
        (edges[0][0] + edges[1][0]) / 2.0,
        (edges[0][1] + edges[1][1]) / 2.0,
    ]
}

/// The true local width (mm) of a rendered bead frame where a section with these edge points
/// crosses it: the section's middle on the work surface, along the bead. `None` when the
/// middle's ray misses the surface.
pub fn truth_at_section(
    scene: &weldvision_synth::bead::BeadScene,
    frame: &weldvision_synth::bead::BeadFrame,
    edges: &[[f64; 2]; 2],
) -> Option<f64> {
    let [u, v] = section_mid(edges);
    let g = weldvision_synth::bead::pixel_on_plane(&scene.rig, &scene.rig.cw(), u, v)?;
    Some(frame.truth.local_width_mm(frame.truth.along_of([g.x, g.y])))
}
