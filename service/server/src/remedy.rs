//! How a client gives a model what it lacks: the routes to call. Library errors say what is
//! lacking; the service, which owns the routes, says how (REST answers and stream refusals).

use weldvision_measure::measurer::{Lack, StartError};

/// The route that gives model `model_id` what it lacks.
pub fn how_to_give(lack: Lack, model_id: &str) -> String {
    match lack {
        Lack::Pose => format!(
            "set it with POST /v1/models/{model_id}/extrinsics (a grid image and CNC readings) or PUT with R_cw and t_cw"
        ),
        Lack::LightPlane => format!("calibrate it with POST /v1/models/{model_id}/laser-plane"),
        Lack::Scale => format!("POST /v1/models/{model_id}/scale first"),
    }
}

/// Why a measuring session cannot start, in words that include how to fix a lacking model.
pub fn start_refusal(e: &StartError) -> String {
    match e {
        StartError::Invalid(m) => m.clone(),
        StartError::Lacks {
            lack,
            model_id,
            message,
        } => format!("{message}; {}", how_to_give(*lack, model_id)),
    }
}
