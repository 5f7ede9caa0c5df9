//! Laser light-plane wire types (structured-light paper): the calibrated plane a model carries,
//! each calibration image's report, and the depth a frame measures. Shapes and schemas only.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::Warning;

/// How the light plane was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum LaserPlaneMethod {
    /// The line on the flat work surface with the tool raised by known offsets.
    Offsets,
    /// The line across the calibration grid at several board poses.
    Board,
}

/// One calibration image of the laser line (one tool raise, or one board pose).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LaserImageReport {
    pub file: String,
    pub sha256: String,
    /// The laser-off photo of the same board pose, when one was sent (board method).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_file: Option<String>,
    /// How far the tool was raised for this image, mm (offsets method).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raise_mm: Option<f64>,
    /// This image's mean signed distance from the fitted plane, mm: a pose whose board or line
    /// is off shows here. `null` when the image was not used.
    pub offset_mm: Option<f64>,
    /// Line points found in the image (on the board, for the board method).
    pub points: usize,
    /// Of those, the points the plane fit kept (0: the image was left out; `reason` says why).
    pub used: usize,
    /// RMS distance of this image's kept points to the fitted plane, mm.
    pub residual_mm: Option<f64>,
    /// Why the image was left out, when it was.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Board method: the grid's outline grown by its margin, where the line was looked for,
    /// image pixels (raw, as in the photo).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_outline_px: Option<Vec<[f64; 2]>>,
    /// Board method: the straight line fitted to this pose's line points, as its two ends on
    /// the board, image pixels (raw).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line_px: Option<[[f64; 2]; 2]>,
    /// Board method: which image the line was taken from (`difference` of the laser and
    /// laser-off photos, or `laser` alone) and from which channel (`red`, `green`, `blue`,
    /// `grey`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line_source: Option<String>,
}

/// Standard uncertainty of a light plane.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlaneUncertainty {
    /// Of the normal's direction, degrees (1 σ of the angle it may be off by).
    pub angle_deg: f64,
    /// Of `d`, mm.
    pub d_mm: f64,
}

/// The laser's light plane: n · x = d (n unit), in the nozzle frame once the model has a pose and
/// in the camera frame always.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LaserPlane {
    /// Unit normal, nozzle frame; `null` while the model has no pose (set on `/extrinsics`).
    pub n: Option<[f64; 3]>,
    /// mm, nozzle frame; `null` while the model has no pose.
    pub d: Option<f64>,
    /// Unit normal, camera frame.
    #[serde(default)]
    pub n_c: [f64; 3],
    /// mm, camera frame.
    #[serde(default)]
    pub d_c: f64,
    /// Standard uncertainty of the normal's direction and of `d`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub u: Option<PlaneUncertainty>,
    /// RMS distance of the used points to the plane, mm.
    pub rms_mm: f64,
    /// Points used in the fit.
    pub points: usize,
    /// Points found but left out as stray (RANSAC outliers).
    pub outliers: usize,
    /// Angle between the light plane and the work surface, degrees; `null` while the model has
    /// no pose.
    pub elevation_deg: Option<f64>,
    /// Median angle between the camera's rays to the line and the light plane, degrees: the
    /// smaller, the more a pixel of line position moves a point (depth per pixel grows as 1/sin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ray_angle_deg: Option<f64>,
    pub method: LaserPlaneMethod,
    /// Covariance of (`nx`, `ny`, `nz`, `d`), nozzle frame (`null` while the model has no pose).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<crate::common::Covariance>,
    /// Covariance of (`nx`, `ny`, `nz`, `d`), camera frame: the points' scatter and, for the board
    /// method, each pose's board uncertainty.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance_c: Option<crate::common::Covariance>,
    pub per_image: Vec<LaserImageReport>,
    pub warnings: Vec<Warning>,
}

/// The multipart form of `POST /v1/models/{id}/laser-plane` (for the OpenAPI document).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct LaserPlaneForm {
    /// Images of the laser line on the flat work surface (PNG, JPEG, BMP or TIFF), one per raise.
    #[schema(value_type = Vec<String>, format = Binary)]
    pub images: Vec<Vec<u8>>,
    /// How far the tool was raised (away from the surface, along its normal) for each image,
    /// mm, as a JSON array in the images' order, e.g. `[0, 2, 4, 6]`.
    #[schema(value_type = String, example = json!("[0, 2, 4, 6]"))]
    pub offsets: Option<String>,
    /// `offsets` (default) or `board`: the line across the grid at unknown board poses.
    pub method: Option<String>,
    /// For `board`: the same board poses with the laser off, in the images' order (optional;
    /// with them the line is the difference of the two photos).
    #[schema(value_type = Option<Vec<String>>, format = Binary)]
    pub boards: Option<Vec<Vec<u8>>>,
    /// For `board`: `true` records the fit to Rerun (header `Rerun-Recording`).
    pub rerun: Option<bool>,
    /// For `board`: the grid, as JSON (`Pattern`); default: the model's.
    #[schema(value_type = Option<String>)]
    pub pattern: Option<String>,
}

/// Weld-pool surface of one frame from the laser line: the lit profile and its extremes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DepthMeasurement {
    /// Deepest point of the profile below the work surface, mm (0 when none is below).
    pub max_depth_mm: f64,
    /// Standard uncertainty of `max_depth_mm` (calibration, pose, light plane and stripe), mm;
    /// `null` when the model carries no covariance.
    pub u_mm: Option<f64>,
    /// Highest point of the profile above the work surface, mm (0 when none is above).
    pub max_height_mm: f64,
    /// The lit profile: stripe centres' rays met with the light plane, nozzle frame, mm.
    pub profile_nozzle_mm: Vec<[f64; 3]>,
    /// The same profile in the robot's base frame, mm (with a hand-eye result and `robot`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub profile_base_mm: Option<Vec<[f64; 3]>>,
    /// Height of each profile point above the work surface, mm (negative: below), same order.
    pub heights_mm: Vec<f64>,
}

/// The five imaged points of the laser cross-hair, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CrosshairPoints {
    pub centre: [f64; 2],
    /// End of arm l1, the arm pointing away from the camera.
    pub top: [f64; 2],
    /// End of arm l2, the arm pointing towards the camera.
    pub bottom: [f64; 2],
    /// End of arm l3, left as the camera sees it.
    pub left: [f64; 2],
    /// End of arm l4, right as the camera sees it.
    pub right: [f64; 2],
}

/// Body of `POST /v1/models/{id}/crosshair` (structured-light paper, eqs. 1–5 and the laser angles).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CrosshairRequest {
    /// The five imaged points, ideal (undistorted) pixels. Give these or `image`.
    #[serde(default)]
    pub points: Option<CrosshairPoints>,
    /// Base64 of an image file of the cross-hair on the dark plate, upright (the arm pointing
    /// away from the camera towards the top of the image): the centre and the arm ends are found
    /// sub-pixel and undistorted through the model's lens. Give this or `points`.
    #[serde(default)]
    pub image: Option<String>,
    /// Arm lengths on the work surface, centre to end, mm: [l1 top, l2 bottom, l3 left, l4 right].
    pub l_mm: [f64; 4],
    /// x′: lens centre to sensor, mm (27.42 in the paper; not the focal length).
    pub image_distance_mm: f64,
    /// Pixel pitch, mm (0.007 in the paper).
    pub pixel_mm: f64,
    /// Principal point, pixels; default: the model's (K).
    #[serde(default)]
    pub principal_px: Option<[f64; 2]>,
    /// Full fan angle of the cross-hair optic, degrees (10 in the paper).
    pub fan_deg: f64,
}

/// Where one device sits relative to the cross-hair centre.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DeviceGeometry {
    /// Horizontal distance from the cross-hair centre, mm.
    pub distance_mm: f64,
    /// Height above the work surface, mm.
    pub height_mm: f64,
    /// Elevation above the work surface, degrees.
    pub tilt_deg: f64,
    /// Straight-line distance to the cross-hair centre, mm.
    pub range_mm: f64,
}

/// The camera's and the laser's geometry from the cross-hair.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CrosshairResult {
    pub camera: DeviceGeometry,
    pub laser: DeviceGeometry,
    /// The points the geometry was computed from (found in the image, undistorted, or as sent).
    pub points: CrosshairPoints,
    /// With `image`: how far the lit pixels lie from the two fitted lines, px
    /// [top–bottom, left–right]; large values mean a bent or cluttered line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub line_rms_px: Option<[f64; 2]>,
}
