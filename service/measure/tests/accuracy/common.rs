//! What the accuracy tests share beyond the real-data locator: a fixed model stamp and a rig's
//! posed model.

use weldvision_api::Model;
use weldvision_measure::calibration::{calibrate_model, ModelStamp, Upload};
use weldvision_measure::tool_pose::PoseError;
use weldvision_synth::{CalibScene, RigTruth};
use weldvision_vision::decode::DecodeLimits;
use weldvision_vision::VisionError;

/// A test model's stamp: a fixed id and time (tests compare models, not clocks).
pub fn stamp(name: Option<String>) -> ModelStamp {
    ModelStamp {
        id: "test-model".into(),
        name,
        created_at: "2026-01-01T00:00:00Z".into(),
    }
}

/// A rig's true camera with its true pose, as a stored model revision holds it: the reference
/// model for measuring a synthetic scene.
pub fn posed(truth: RigTruth) -> Result<Model, PoseError> {
    weldvision_measure::tool_pose::posed(truth.model, truth.pose)
}

/// `uploads` calibrated as the route does (default decode limits), stamped [`stamp`]`(None)`.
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
        stamp(None),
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
