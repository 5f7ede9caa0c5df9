//! The hand-eye route of API.md: `POST /v1/models/{id}/hand-eye`, a camera on a robot. Owns form
//! parsing, the images' size check and the new revision; the maths is measure's `hand_eye.rs`.

use axum::extract::{Multipart, State};
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::Json;
use serde::Deserialize;
use weldvision_api::{HandEye, HandEyeSetup, ModelSource, Problem, RobotPose};

use super::error::{off_runtime, ApiError, ApiPath};
use super::revise::revise;
use super::AppState;
use weldvision_geometry::hand_eye::RobotError;
use weldvision_measure::hand_eye::{hand_eye as solve, HandEyeError, HandEyeImage, HandEyeOptions};

impl From<HandEyeError> for ApiError {
    fn from(e: HandEyeError) -> Self {
        match e {
            HandEyeError::Invalid(m) => ApiError::invalid(m),
            HandEyeError::Degenerate(m) => {
                ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "degenerate_geometry", m)
            }
            HandEyeError::Vision(v) => v.into(),
        }
    }
}

/// The `options` field: the closed-form start and the robot's pose error per reading.
#[derive(Debug, Default, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct HandEyeFormOptions {
    /// `park` (default), `tsai`, `horaud`, `andreff` or `daniilidis` (OpenCV's closed forms).
    #[serde(default)]
    pub method: Option<String>,
    /// The robot's position error per reading, 1 σ, mm (default 0.1); the views may bear out more.
    #[serde(default)]
    pub robot_error_mm: Option<f64>,
    /// The robot's rotation error per reading, 1 σ, degrees (default 0.02).
    #[serde(default)]
    pub robot_error_deg: Option<f64>,
}

/// The multipart form of `POST /v1/models/{id}/hand-eye` (for the OpenAPI document).
#[derive(Debug, utoipa::ToSchema)]
#[allow(dead_code)]
pub struct HandEyeForm {
    /// Images of the grid (PNG, JPEG, BMP or TIFF), one per robot pose.
    #[schema(value_type = Vec<String>, format = Binary)]
    pub images: Vec<Vec<u8>>,
    /// JSON array of the flange poses in the base frame, one per image in the same order, all in
    /// one notation (`RobotPose`).
    #[schema(value_type = String, example = json!(r#"[{"xyz":[500,0,400],"abc_deg":[0,90,0]}, …]"#))]
    pub poses: String,
    /// `mm` (default) or `m`: the unit of every pose's translation.
    pub units: Option<String>,
    /// `eye_in_hand` (default) or `eye_to_hand`.
    pub setup: Option<HandEyeSetup>,
    /// The grid, as JSON (`Pattern`); default: the model's.
    pub pattern: Option<String>,
    /// JSON: `HandEyeFormOptions`.
    pub options: Option<String>,
    /// `true` records the solve to Rerun in the base frame (header `Rerun-Recording`).
    pub rerun: Option<bool>,
}

/// Calibrate the camera's transform on a robot (hand-eye) from images of a grid at several robot
/// poses.
///
/// Send one image of the grid per robot pose and `poses`, the flange (or tool) pose in the base
/// frame for each, in one notation: `{"matrix":[[4×4]]}`, or `xyz` with `quat_wxyz` (ABB),
/// `abc_deg` (KUKA), `wpr_deg` (Fanuc) or `rotvec` (Universal Robots, radians); `units` for the
/// translations. `setup`: `eye_in_hand` (the camera on the flange, the grid fixed) or
/// `eye_to_hand` (the camera fixed, the grid on the flange).
///
/// Each image's grid gives its pose in the camera; views without a grid, or whose grid pose does
/// not fit the robot's motion (a board numbered from its other end, a pose of another image),
/// are left out with a reason. OpenCV's closed form (Park by default) starts one joint
/// refinement of the camera's and the fixed object's transforms over every used view, with
/// each robot reading allowed its error (re-estimated from the views) and the lens its
/// calibration's uncertainty. The answer holds both transforms, the reprojection, the fixed
/// object's scatter through each view (`consistency`), `u` of the camera transform, per-view
/// residuals and warnings (`few_views`, `weak_rotations`, `weak_axis`, `robot_error`,
/// `view_inconsistent`). Stored on the model as `hand_eye` (a new revision); nothing is stored
/// on a refusal.
#[utoipa::path(
    post, path = "/v1/models/{id}/hand-eye", tag = "robot",
    params(("id" = String, Path, description = "Model id")),
    request_body(content = HandEyeForm, content_type = "multipart/form-data"),
    responses(
        (status = 200, description = "The hand-eye result (stored as a new revision)", body = HandEye,
            headers(("Rerun-Recording" = String, description = "With `rerun=true`: where the solve's `.rrd` is, `/v1/sessions/{id}/recording`"))),
        (status = 400, description = "`invalid_parameter`: a field missing or malformed, poses not matching the images, mixed notations, unknown units, a rotation that is not one", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`revision_conflict`: another change came first; retry", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "`payload_too_large`, `too_many_images`, `image_too_large`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "`unsupported_image`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`degenerate_geometry` (fewer than 3 usable views, no rotation between them), `image_size_mismatch`, `corrupt_image`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn hand_eye(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    mut form: Multipart,
) -> Result<axum::response::Response, ApiError> {
    let mut uploads = Vec::<(String, Vec<u8>)>::new();
    let (mut poses, mut units, mut setup, mut pattern, mut options) =
        (None, None, None, None, None);
    let mut rerun = false;
    while let Some(field) = form.next_field().await? {
        match field.name().unwrap_or_default() {
            "images" => {
                let n = uploads.len();
                uploads.push(super::form::image(field, n, state.limits.max_images, "image").await?);
            }
            "poses" => poses = Some(field.text().await?),
            "units" => units = Some(field.text().await?),
            "setup" => setup = Some(field.text().await?),
            "pattern" => pattern = Some(field.text().await?),
            "options" => options = Some(field.text().await?),
            "rerun" => rerun = super::form::rerun_flag(&field.text().await?)?,
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown form field {other:?}; the fields are images (repeated), poses, units, setup, pattern, options and rerun"
                )))
            }
        }
    }
    if uploads.is_empty() {
        return Err(ApiError::invalid(
            "no images were sent; add one -F images=@view.png per robot pose",
        ));
    }
    let poses: Vec<RobotPose> = serde_json::from_str(poses.as_deref().ok_or_else(|| {
        ApiError::invalid("the poses field is missing; add -F 'poses=[{\"xyz\":[…],\"quat_wxyz\":[…]}, …]' (one flange pose per image)")
    })?)
    .map_err(|e| {
        ApiError::invalid(format!(
            "the poses field is not a JSON array of robot poses ({e}); each is {{\"matrix\":[[4×4]]}} or xyz with quat_wxyz, abc_deg, wpr_deg or rotvec"
        ))
    })?;
    let setup = match setup.as_deref().map(str::trim) {
        None | Some("") | Some("eye_in_hand") => HandEyeSetup::EyeInHand,
        Some("eye_to_hand") => HandEyeSetup::EyeToHand,
        Some(other) => {
            return Err(ApiError::invalid(format!(
                "setup {other:?} is not known; use eye_in_hand (the camera on the flange) or eye_to_hand (the camera fixed)"
            )))
        }
    };
    let form_options: HandEyeFormOptions = match options.as_deref().map(str::trim) {
        None | Some("") => HandEyeFormOptions::default(),
        Some(text) => serde_json::from_str(text).map_err(|e| {
            ApiError::invalid(format!(
                "the options field is not valid ({e}); send JSON like {{\"method\":\"park\",\"robot_error_mm\":0.1,\"robot_error_deg\":0.02}}"
            ))
        })?,
    };
    let defaults = HandEyeOptions::default();
    let positive = |v: Option<f64>, d: f64, what: &str| -> Result<f64, ApiError> {
        match v {
            None => Ok(d),
            Some(x) if x.is_finite() && x > 0.0 && x < 1000.0 => Ok(x),
            Some(x) => Err(ApiError::invalid(format!(
                "{what} {x} is not a robot error (a positive number, 1 σ per reading)"
            ))),
        }
    };
    let opts = HandEyeOptions {
        setup,
        units: units.unwrap_or_default(),
        method: form_options
            .method
            .unwrap_or_else(|| defaults.method.clone()),
        robot_error: RobotError {
            t_mm: positive(
                form_options.robot_error_mm,
                defaults.robot_error.t_mm,
                "robot_error_mm",
            )?,
            r_deg: positive(
                form_options.robot_error_deg,
                defaults.robot_error.r_deg,
                "robot_error_deg",
            )?,
        },
    };
    if !weldvision_vision::hand_eye::METHODS.contains(&opts.method.as_str()) {
        return Err(ApiError::invalid(format!(
            "method {:?} is not known; use one of {}",
            opts.method,
            weldvision_vision::hand_eye::METHODS.join(", ")
        )));
    }
    let model = state.store.get(&id, None).await?;
    let pattern: weldvision_api::Pattern = match pattern.as_deref().map(str::trim) {
        None | Some("") => model.pattern.clone().ok_or_else(|| {
            ApiError::invalid("the model has no pattern; add -F 'pattern={\"kind\":\"chessboard\",\"cols\":9,\"rows\":6,\"square_mm\":25}'")
        })?,
        Some(text) => serde_json::from_str(text).map_err(|e| {
            ApiError::invalid(format!("the pattern field is not a valid pattern ({e})"))
        })?,
    };
    pattern.validate().map_err(ApiError::invalid)?;
    let limits = state.limits.decode;
    let recording = state.rerun.open(&crate::ids::new_id(), rerun)?;
    let (result, uploads, recording) = {
        let model = model.clone();
        off_runtime("hand-eye", move || {
            let result = decode(&model, &uploads, &limits).and_then(|images| {
                let (he, seen) =
                    solve(&model, &pattern, &images, &poses, &opts).map_err(ApiError::from)?;
                if let Some(rec) = recording.as_ref() {
                    rec.send(crate::debug::hand_eye::hand_eye_job(
                        &model, &pattern, &he, &seen,
                    ));
                }
                Ok(he)
            });
            let saved = recording.map(|r| (r.id().to_string(), r.finish()));
            (result, uploads, saved)
        })
        .await?
    };
    let result = result?;
    for (_, bytes) in &uploads {
        state.images.put(bytes).await?;
    }
    let next = revise(&state, model, ModelSource::HandEye, |m| {
        m.hand_eye = Some(result.clone())
    })
    .await?;
    tracing::info!(id = %next.id, revision = next.revision, rms_px = result.rms_px, "hand-eye set");
    let mut response = Json(result).into_response();
    let saved = match &recording {
        Some((id, Ok(Some(_)))) => Some(id.as_str()),
        _ => None,
    };
    super::form::recording_header(&mut response, saved);
    Ok(response)
}

/// The images in grey, all of the model's size.
fn decode(
    model: &weldvision_api::Model,
    uploads: &[(String, Vec<u8>)],
    limits: &weldvision_vision::decode::DecodeLimits,
) -> Result<Vec<HandEyeImage>, ApiError> {
    let greys = super::form::grey_images(model.image_size, uploads, limits)?;
    Ok(uploads
        .iter()
        .zip(greys)
        .map(|((file, _), grey)| HandEyeImage {
            file: file.clone(),
            grey,
        })
        .collect())
}
