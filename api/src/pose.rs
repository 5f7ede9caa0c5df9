//! The camera's pose on the tool and pixel projection, as the API shows them (API.md
//! "Coordinate frames", PAW paper eqs. 10–22). Owns the JSON shapes and their input checks only.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::common::{Covariance, Warning};

/// Machine (CNC or robot) readings of the nozzle tip, mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MachineReadings {
    /// The reading with the tip at the grid origin.
    pub cnc_origin: [f64; 3],
    /// The reading when the extrinsic image was taken.
    pub cnc_capture: [f64; 3],
    /// How grid X and Y lie along the machine axes: two signed axis names, `x,y` (default,
    /// the grid square to the machine as in the PAW paper) or e.g. `x,-y` (machine Z up).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_to_machine: Option<String>,
}

impl MachineReadings {
    pub fn validate(&self) -> Result<(), String> {
        /// A kilometre: no machine axis reads more; beyond it sums overflow to infinity.
        const MAX_MACHINE_MM: f64 = 1e6;
        for (name, v) in [
            ("cnc_origin", self.cnc_origin),
            ("cnc_capture", self.cnc_capture),
        ] {
            if v.iter().any(|x| !x.is_finite() || x.abs() > MAX_MACHINE_MM) {
                return Err(format!(
                    "machine.{name} must be three finite numbers in mm within ±{MAX_MACHINE_MM} (got {v:?})"
                ));
            }
        }
        Ok(())
    }
}

/// Where the pose came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PoseSource {
    /// Solved from an image of the grid at the working position.
    Image,
    /// Given as R_cw, t_cw (`PUT /v1/models/{id}/extrinsics`).
    External,
}

/// The camera's pose on the tool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[allow(non_snake_case)]
pub struct Pose {
    /// Grid → camera rotation (x_C = R_cw · x_W + t_cw), row-major.
    pub R_cw: [[f64; 3]; 3],
    /// Grid origin in the camera frame, mm.
    pub t_cw: [f64; 3],
    /// Nozzle tip in the grid frame at capture, mm: G · (cnc_capture − cnc_origin).
    pub t_wn: [f64; 3],
    /// Camera → nozzle rotation, R_nc = R_cnᵀ (eq. 14), row-major.
    pub R_nc: [[f64; 3]; 3],
    /// Camera centre in the nozzle frame, mm (eq. 15).
    pub t_nc: [f64; 3],
    /// Both Euler solutions (ψ, θ, φ) of R_nc = Rz(φ)·Ry(θ)·Rx(ψ), degrees (eq. 32).
    pub euler_deg: [[f64; 3]; 2],
    /// RMS reprojection error of the extrinsic view, px (absent for external poses).
    pub rms_px: Option<f64>,
    /// Standard uncertainty (1 σ) of each component of `t_nc`, mm, from the calibration's
    /// covariance and the extrinsic view's fit; `null` for external poses or imported models.
    #[serde(default)]
    pub t_nc_u_mm: Option<[f64; 3]>,
    /// Standard uncertainty of each angle of both `euler_deg` solutions, degrees.
    #[serde(default)]
    pub euler_u_deg: Option<[[f64; 3]; 2]>,
    /// Joint covariance of the intrinsics (as the model's) and this grid pose (`rx ry rz` Rodrigues,
    /// `tx ty tz` mm), from which every millimetre's uncertainty is propagated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Covariance>,
    pub machine: MachineReadings,
    pub source: PoseSource,
    /// The extrinsic image, by its stored SHA-256 (image poses).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image_sha256: Option<String>,
    pub warnings: Vec<Warning>,
}

/// Body of `PUT /v1/models/{id}/extrinsics`: a grid pose found elsewhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[allow(non_snake_case)]
pub struct ExternalPose {
    /// Grid → camera rotation, row-major; must be orthonormal with determinant +1.
    pub R_cw: [[f64; 3]; 3],
    /// Grid origin in the camera frame, mm.
    pub t_cw: [f64; 3],
    pub machine: MachineReadings,
}

/// A plane in the nozzle frame: n · x = d (n need not be unit; it is normalised).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PlaneSpec {
    pub n: [f64; 3],
    pub d: f64,
}

/// Body of `POST /v1/models/{id}/project`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ProjectRequest {
    /// Pixels `[u, v]` of the raw (distorted) image.
    pub pixels: Vec<[f64; 2]>,
    /// The plane to project onto, in the nozzle frame; default the work surface.
    #[serde(default)]
    pub plane: Option<PlaneSpec>,
    /// The robot's flange pose when the image was taken (a hand-eye notation, mm): with the
    /// model's hand-eye result each point is also given in the robot's base frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<crate::RobotPose>,
}

/// One projected pixel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProjectedPoint {
    pub pixel: [f64; 2],
    /// The 3-D point in the nozzle frame, mm.
    pub nozzle_mm: [f64; 3],
    /// The same point in the grid frame, mm.
    pub grid_mm: [f64; 3],
    /// The same point in the robot's base frame, mm (with a hand-eye result and `robot`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_mm: Option<[f64; 3]>,
    /// Standard uncertainty (1 σ) of the point's position, mm: the root of the sum of its
    /// three variances, from the calibration's and the pose's covariance; `null` when the model
    /// carries none (imported) or the pose was given as numbers.
    pub u_mm: Option<f64>,
}

/// Answer of `POST /v1/models/{id}/project`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProjectResponse {
    /// The plane used, normalised, in the nozzle frame.
    pub plane: PlaneSpec,
    pub points: Vec<ProjectedPoint>,
    /// The model revision whose pose was used.
    pub model_revision: u32,
}

/// The multipart form of `POST /v1/models/{id}/extrinsics` (for the OpenAPI document).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct ExtrinsicsForm {
    /// The grid seen at the working position (PNG, JPEG, BMP or TIFF).
    #[schema(value_type = String, format = Binary)]
    pub image: Vec<u8>,
    /// The machine readings, as JSON: see `MachineReadings`.
    #[schema(value_type = String)]
    pub machine: String,
    /// The grid, as JSON (`Pattern`); default: the pattern the model was calibrated with.
    #[schema(value_type = Option<String>)]
    pub pattern: Option<String>,
}
