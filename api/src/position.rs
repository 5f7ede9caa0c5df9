//! Wire types of robot positioning (laser-ranging paper): the taught scale, the `/scale` form,
//! the `position` request and measurement. Owns these JSON shapes only; the maths is the service's.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Spread of the scale over mark pairs, px/mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ScaleSpread {
    pub std: f64,
    pub min: f64,
    pub max: f64,
}

/// One mark of the teaching image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarkReport {
    /// Index in the `marks` (or `distances`) sent.
    pub index: usize,
    /// As sent in `marks`; absent when the marks were given by their distances.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world_mm: Option<[f64; 2]>,
    /// Centroid of its blob (eqs. 11–12), raw pixels.
    pub pixel: [f64; 2],
    /// Distance between the mark and its pixel mapped back through the similarity fit, mm (with
    /// `distances`: the mean misfit of its pairs' lengths at F).
    pub residual_mm: f64,
}

/// Where the face sat in front of the camera at teaching (from the marks and the lens).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[allow(non_snake_case)]
pub struct FacePose {
    /// Face → camera: x_C = R_fc · x_F + t_fc (face frame: the marks' x, y; z out of the face).
    pub R_fc: [[f64; 3]; 3],
    pub t_fc: [f64; 3],
    /// Angle between the camera's axis and the face's normal, degrees (0: square).
    pub tilt_deg: f64,
    /// Reprojection error of the marks, px.
    pub rms_px: f64,
}

/// The teaching calibration of `POST /v1/models/{id}/scale`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Scale {
    /// F, px per mm at `range_mm`: the paper's mean over mark pairs (eq. 13).
    pub f_px_per_mm: f64,
    pub f_spread: ScaleSpread,
    /// F by a least-squares similarity fit over all marks (used for positions).
    pub f_lsq_px_per_mm: f64,
    /// Rotation of the image axes against the marks' axes, degrees (the paper assumes 0).
    pub rotation_deg: f64,
    /// L, the laser range at teaching, mm.
    pub range_mm: f64,
    /// Mark 0's pixel (undistorted) and robot coordinates.
    pub origin_px: [f64; 2],
    pub origin_robot_mm: [f64; 3],
    /// Principal point the range correction scales about, px.
    pub principal_px: [f64; 2],
    pub marks: Vec<MarkReport>,
    /// RMS of the marks' residuals, mm.
    pub rms_mm: f64,
    /// With four or more marks not on one line: the face's pose, so positions take the ray ∩
    /// face-plane path (a tilted face is handled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub face_pose: Option<FacePose>,
    pub warnings: Vec<crate::Warning>,
}

/// Multipart form of `POST /v1/models/{id}/scale` (for the OpenAPI document).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct ScaleForm {
    /// The marks on the face at the working distance (PNG, JPEG, BMP or TIFF).
    #[schema(value_type = String, format = Binary)]
    pub image: Vec<u8>,
    /// JSON: world `[x, y]` of each mark, mm; mark 0 is the origin. Or give `distances`.
    pub marks: Option<String>,
    /// JSON instead of `marks`: `[[m, n, mm], …]`, the measured distance between marks m and n
    /// (the paper's D_mn). The image must then show the marks only; the rotation is taken as 0
    /// and no face pose is solved, so positions use eq. 19 as printed.
    pub distances: Option<String>,
    /// The laser range at teaching, mm.
    pub range_mm: f64,
    /// JSON: robot `[x, y, z]` of mark 0, mm.
    pub origin: String,
}

/// Which blob of a frame is the target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TargetChoice {
    #[default]
    Largest,
    NearestCentre,
    /// The best match of `template` (normalised cross-correlation).
    Template,
}

/// Options of the `position` quantity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PositionRequest {
    #[serde(default)]
    pub target: TargetChoice,
    /// The preset robot z to move to (the paper's O′z), mm.
    pub z_mm: f64,
    /// With `target: "template"`: base64 of an image file of the target mark.
    #[serde(default)]
    pub template: Option<String>,
}

/// Which mapping gave a position.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PositionPath {
    /// Eq. 19 with F (corrected for the frame's `range_mm`): a face square to the camera.
    Scale,
    /// The pixel's ray met with the taught face plane (shifted by the frame's range).
    Ray,
}

/// Where to send the robot for one frame's target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PositionMeasurement {
    pub robot_mm: [f64; 3],
    /// The target's centroid, raw pixels.
    pub pixel: [f64; 2],
    pub path: PositionPath,
    /// F used for this frame, px/mm (taught F × taught range / this frame's range).
    pub f_px_per_mm: f64,
    /// The frame's `range_mm`, when it had one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_mm: Option<f64>,
    /// The frame's `contact` flag (the paper's resistance circuit), echoed: z is confirmed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub z_confirmed: Option<bool>,
    /// The target on the face in the camera frame, mm (the ray ∩ face-plane path only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_mm: Option<[f64; 3]>,
    /// The target in the robot's base frame, mm (with a hand-eye result, `robot` on a camera on
    /// the flange, and the ray ∩ face-plane path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_mm: Option<[f64; 3]>,
}
