//! Camera models as the API shows them: a calibration with its diagnostics, and its revisions.
//! Owns the JSON shapes; computing them is the service's vision layer, storing them its store.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::common::{Covariance, Warning};
use crate::pattern::{CalibrationOptions, Pattern};
use crate::pose::{ExternalPose, Pose};

/// Image size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ImageSize {
    pub width: u32,
    pub height: u32,
}

impl std::fmt::Display for ImageSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}×{}", self.width, self.height)
    }
}

/// What became of one uploaded calibration image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ViewStatus {
    /// The pattern was found and the view is part of the solution.
    Used,
    /// The view was left out; `reason` says why.
    Rejected,
}

/// One calibration image and how it served.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ViewReport {
    /// The file name as uploaded.
    pub file: String,
    /// SHA-256 of the uploaded bytes: the key of the stored copy.
    pub sha256: String,
    pub status: ViewStatus,
    /// Why the view was rejected (absent for used views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// RMS reprojection error of this view in pixels (absent where no pattern was found).
    pub error_px: Option<f64>,
    /// How many pattern points were found in it.
    pub points: usize,
    /// Which detector found the pattern: `chessboard_classic`, `chessboard_sb`, `charuco`, or for
    /// circle grids the first of `circles_default` (OpenCV's default blob detector),
    /// `circles_relaxed`, `circles_inverted`, `circles_clustering` whose grid passed the
    /// board-plane check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<String>,
    /// Angle between the board normal and the optical axis, degrees (used views).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tilt_deg: Option<f64>,
    /// The detected pattern points, raw pixels (views where the pattern was found).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub corners_px: Vec<[f64; 2]>,
    /// The same points reprojected through the solved camera and the view's pose (used views):
    /// `corners_px[i] − reprojected_px[i]` is point i's residual.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub reprojected_px: Vec<[f64; 2]>,
}

/// Standard deviations of the solved intrinsics: the roots of the diagonal of `covariance`
/// (σ²·(JᵀJ)⁻¹ over the intrinsics and the views' poses, σ per coordinate from the residuals).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct IntrinsicsStd {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Standard deviation of each distortion coefficient, in the order of `dist`.
    pub dist: Vec<f64>,
}

/// Which points an uncertainty map is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum UncertaintyBasis {
    /// Points at the calibration views' median distance, held fixed relative to the boards
    /// (the model has no pose yet).
    CalibrationViews,
    /// Points on the work surface, through the pose: the working distance.
    WorkSurface,
}

/// The expected projection uncertainty over the image (API.md "Uncertainty").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProjectionUncertainty {
    pub basis: UncertaintyBasis,
    /// Distance of the points along the optical axis at the image centre, mm.
    pub distance_mm: f64,
    /// The grid: `cols` × `rows` cells over the image.
    pub cols: u32,
    pub rows: u32,
    /// Per cell (row-major): the standard uncertainty (1 σ, worst direction) of where a point
    /// imaged at the cell's centre projects, px; `null` where the surface is not in view.
    pub u_px: Vec<Vec<Option<f64>>>,
    pub median_px: f64,
    pub max_px: f64,
    /// One detected point's noise (σ per coordinate, px): cells above it are extrapolated.
    pub noise_px: f64,
}

/// Where the pattern points fell in the image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Coverage {
    /// Share of the grid cells (0–1) that at least one point of a used view fell in.
    pub fraction: f64,
    /// The grid: `cols` × `rows` cells over the image.
    pub cols: u32,
    pub rows: u32,
    /// Points per cell, row-major (`rows` arrays of `cols` counts).
    pub counts: Vec<Vec<u32>>,
}

/// How the current revision came to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ModelSource {
    /// Solved by the service from uploaded images.
    Calibrated,
    /// Imported as numbers (`POST /v1/models`).
    Imported,
    /// The camera's pose on the tool was set (`/extrinsics`); the intrinsics are unchanged.
    Pose,
    /// The laser's light plane was calibrated (`/laser-plane`); camera and pose unchanged.
    LaserPlane,
    /// The positioning scale was taught (`/scale`); camera, pose and plane unchanged.
    Scale,
    /// The camera's transform on a robot was calibrated (`/hand-eye`); the lens unchanged.
    HandEye,
}

/// The calibration a model revision holds (absent fields: not known for this revision).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Model {
    pub id: String,
    pub name: String,
    pub revision: u32,
    /// When this revision was made (RFC 3339, UTC).
    pub created_at: String,
    pub source: ModelSource,
    pub image_size: ImageSize,
    /// Camera matrix, row-major: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]].
    #[serde(rename = "K")]
    #[schema(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// Distortion coefficients in OpenCV order: [k1, k2, p1, p2, k3, (k4, k5, k6)].
    pub dist: Vec<f64>,
    /// RMS reprojection error over all used views, pixels.
    pub rms_px: Option<f64>,
    /// Every uploaded view, used or rejected, in upload order.
    pub per_view: Vec<ViewReport>,
    pub std: Option<IntrinsicsStd>,
    /// The intrinsics' covariance (marginal over the calibration views' poses), in the order
    /// fx, fy, cx, cy, then `dist`; absent for imported models.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Covariance>,
    /// The expected projection uncertainty over the image: at the calibration views' distance,
    /// then, once a pose is set, on the work surface.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub projection_u_px: Option<ProjectionUncertainty>,
    pub coverage: Option<Coverage>,
    pub warnings: Vec<Warning>,
    /// True when the pattern looks the same turned half a turn, so the grid origin
    /// follows the detector's order instead of the board's colouring.
    pub origin_ambiguous: bool,
    /// The pattern the model was calibrated with (the default for later grid images).
    pub pattern: Option<Pattern>,
    /// The options the calibration ran with.
    pub options: Option<CalibrationOptions>,
    /// The camera's pose on the tool, once set (`/extrinsics`).
    #[serde(default)]
    pub pose: Option<Pose>,
    /// The laser's light plane, once calibrated (`/laser-plane`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub laser_plane: Option<crate::LaserPlane>,
    /// The positioning scale, once taught (`/scale`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<crate::Scale>,
    /// The camera's transform on a robot, once calibrated (`/hand-eye`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand_eye: Option<crate::HandEye>,
}

impl Model {
    /// Revision 1 of a model that is a lens alone: `k` and `dist` for `image_size`, with no
    /// diagnostics, pose, light plane or scale yet. Other fields are set on the result.
    pub fn new(
        id: String,
        name: String,
        created_at: String,
        source: ModelSource,
        image_size: ImageSize,
        k: [[f64; 3]; 3],
        dist: Vec<f64>,
    ) -> Self {
        Self {
            id,
            name,
            revision: 1,
            created_at,
            source,
            image_size,
            k,
            dist,
            rms_px: None,
            per_view: vec![],
            std: None,
            covariance: None,
            projection_u_px: None,
            coverage: None,
            warnings: vec![],
            origin_ambiguous: false,
            pattern: None,
            options: None,
            pose: None,
            laser_plane: None,
            scale: None,
            hand_eye: None,
        }
    }
}

/// A line of `GET /v1/models`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ModelSummary {
    pub id: String,
    pub name: String,
    /// The latest revision.
    pub revision: u32,
    pub created_at: String,
    pub rms_px: Option<f64>,
}

/// A line of `GET /v1/models/{id}/revisions`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RevisionInfo {
    pub revision: u32,
    pub created_at: String,
    pub source: ModelSource,
    pub rms_px: Option<f64>,
}

/// Body of `POST /v1/models`: a calibration made elsewhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ImportModel {
    #[serde(default)]
    pub name: Option<String>,
    pub image_size: ImageSize,
    #[serde(rename = "K")]
    #[schema(rename = "K")]
    pub k: [[f64; 3]; 3],
    /// 4, 5 or 8 coefficients in OpenCV order (k1, k2, p1, p2[, k3[, k4, k5, k6]]).
    pub dist: Vec<f64>,
    #[serde(default)]
    pub rms_px: Option<f64>,
    /// The camera's pose on the tool, if known (as for `PUT /v1/models/{id}/extrinsics`).
    #[serde(default)]
    pub pose: Option<ExternalPose>,
}

impl ImportModel {
    /// Checks the numbers describe a camera; the message says what to change.
    pub fn validate(&self) -> Result<(), String> {
        let s = self.image_size;
        if s.width == 0 || s.height == 0 || s.width > 65_535 || s.height > 65_535 {
            return Err(format!(
                "image_size must be 1–65535 pixels each way (got {s})"
            ));
        }
        let k = &self.k;
        if k.iter().flatten().any(|v| !v.is_finite()) {
            return Err("K must hold finite numbers".into());
        }
        if !(k[0][0] > 0.0 && k[1][1] > 0.0) {
            return Err(format!(
                "K[0][0] (fx) and K[1][1] (fy) must be positive pixels (got {} and {})",
                k[0][0], k[1][1]
            ));
        }
        if k[1][0] != 0.0 || k[2][0] != 0.0 || k[2][1] != 0.0 || k[2][2] != 1.0 {
            return Err("K must be upper triangular with K[2] = [0, 0, 1]".into());
        }
        if ![4, 5, 8].contains(&self.dist.len()) {
            return Err(format!(
                "dist must hold 4, 5 or 8 coefficients in OpenCV order: k1, k2, p1, p2[, k3[, k4, k5, k6]] (got {}; the thin-prism and tilted models are not supported)",
                self.dist.len()
            ));
        }
        if self.dist.iter().any(|v| !v.is_finite()) {
            return Err("dist must hold finite numbers".into());
        }
        if let Some(r) = self.rms_px {
            if !(r.is_finite() && r >= 0.0) {
                return Err(format!("rms_px must be a non-negative number (got {r})"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn import() -> ImportModel {
        serde_json::from_str(
            r#"{"name":"cam","image_size":{"width":800,"height":600},
                "K":[[8077.7,0,399.5],[0,8077.7,299.5],[0,0,1]],"dist":[2.95,1755.86,0,0,5.31]}"#,
        )
        .unwrap()
    }

    #[test]
    fn the_paw_papers_camera_imports() {
        assert_eq!(import().validate(), Ok(()));
    }

    #[test]
    fn broken_cameras_are_refused_with_a_reason() {
        let mut m = import();
        m.k[0][0] = -1.0;
        assert!(m.validate().unwrap_err().contains("fx"));
        let mut m = import();
        m.dist = vec![0.0; 3];
        assert!(m.validate().unwrap_err().contains("dist"));
        let mut m = import();
        m.k[2][2] = 2.0;
        assert!(m.validate().is_err());
        let mut m = import();
        m.image_size.width = 0;
        assert!(m.validate().unwrap_err().contains("image_size"));
    }

    #[test]
    fn k_is_spelled_capital_on_the_wire() {
        let v = serde_json::to_value(import()).unwrap();
        assert!(v.get("K").is_some());
    }
}

/// The multipart form of `POST /v1/models/calibrate` (for the OpenAPI document).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct CalibrateForm {
    /// The calibration images, one file per `images` field (PNG, JPEG, BMP or TIFF).
    #[schema(value_type = Vec<String>, format = Binary)]
    pub images: Vec<Vec<u8>>,
    /// The pattern, as JSON: see `Pattern`.
    #[schema(value_type = String, example = json!(r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":1.5}"#))]
    pub pattern: String,
    /// Calibration options, as JSON: see `CalibrationOptions`.
    #[schema(value_type = Option<String>, example = json!(r#"{"fix_aspect_ratio":true}"#))]
    pub options: Option<String>,
    /// A name for the model.
    pub name: Option<String>,
    /// `true` records the views, detected corners, camera poses and per-view errors to Rerun;
    /// the response's `Rerun-Recording` header says where to download the `.rrd`.
    pub rerun: Option<bool>,
}
