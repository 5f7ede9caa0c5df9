//! What the accuracy tests share beyond the real-data locator: a rig's posed model, a
//! calibration of a rendered scene and its uploads.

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
