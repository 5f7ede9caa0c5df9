//! What the accuracy tests share beyond the real-data locator: a fixed model stamp and a rig's
//! posed model.

use weldvision_api::Model;
use weldvision_measure::calibration::ModelStamp;
use weldvision_measure::tool_pose::PoseError;
use weldvision_synth::RigTruth;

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
