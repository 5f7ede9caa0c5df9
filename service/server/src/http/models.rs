//! The camera model routes of API.md: calibrate, import, list, get/export, revisions, delete.
//! Owns request parsing and responses; the solve runs off the async threads, storage goes through the store.

use axum::extract::{Multipart, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};
use weldvision_api::{
    CalibrateForm, CalibrationOptions, ImportModel, Model, ModelSummary, Pattern, Problem,
    RevisionInfo,
};

use super::error::{off_runtime, ApiError, ApiJson, ApiPath, ApiQuery};
use super::export;
use super::AppState;
use crate::debug::calibration::calibration_job;
use crate::ids::{model_stamp, new_id};
use weldvision_measure::calibration::{calibrate_model, Upload};

const PATTERN_EXAMPLE: &str = r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":1.5}"#;

fn created(model: Model) -> Response {
    let mut headers = HeaderMap::new();
    if let Ok(v) = HeaderValue::from_str(&format!("/v1/models/{}", model.id)) {
        headers.insert(header::LOCATION, v);
    }
    (StatusCode::CREATED, headers, Json(model)).into_response()
}

async fn text_field(
    field: axum::extract::multipart::Field<'_>,
    name: &str,
) -> Result<String, ApiError> {
    field.text().await.map_err(|e| match ApiError::from(e) {
        e if e.code == "payload_too_large" => e,
        _ => ApiError::invalid(format!("the {name} field is not UTF-8 text")),
    })
}

/// Calibrate a camera from images of a pattern.
///
/// Views where the pattern is not found are reported in `per_view` as rejected, not fatal.
/// Fewer than 3 usable views is 422 `too_few_views` (`pattern_not_found` when none);
/// images of different sizes are 422 `image_size_mismatch` naming them, unless
/// `options.mixed_sizes` is `drop_minority`. The uploaded images are kept, content-addressed
/// by the `sha256` each view reports, so a calibration can be audited and re-run.
#[utoipa::path(
    post, path = "/v1/models/calibrate", tag = "models",
    request_body(content = CalibrateForm, content_type = "multipart/form-data"),
    responses(
        (status = 201, description = "The new model (revision 1)", body = Model, headers(
            ("Location" = String, description = "The model's URL"),
            ("Rerun-Recording" = String, description = "With `rerun=true` (or a service recording every session): where the calibration's `.rrd` is, `/v1/sessions/{id}/recording`"),
        )),
        (status = 400, description = "A form field is missing or malformed (`invalid_parameter`)", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Over a limit: `payload_too_large`, `too_many_images`, `image_too_large`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "A file is not a PNG, JPEG, BMP or TIFF (`unsupported_image`)", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`pattern_not_found`, `too_few_views`, `image_size_mismatch`, `corrupt_image`, `calibration_failed`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn calibrate(
    State(state): State<AppState>,
    mut form: Multipart,
) -> Result<Response, ApiError> {
    let mut uploads: Vec<Upload> = Vec::new();
    let (mut pattern, mut options, mut name, mut rerun) = (None, None, None, false);
    while let Some(field) = form.next_field().await? {
        let field_name = field.name().unwrap_or_default().to_string();
        match field_name.as_str() {
            "images" => {
                if uploads.len() >= state.limits.max_images {
                    return Err(ApiError::new(
                        StatusCode::PAYLOAD_TOO_LARGE,
                        "too_many_images",
                        format!("a calibration takes at most {} images (max_images); send fewer", state.limits.max_images),
                    ));
                }
                let file = field
                    .file_name()
                    .map(str::to_string)
                    .unwrap_or_else(|| format!("image{}", uploads.len()));
                let bytes = field.bytes().await?;
                uploads.push(Upload { file, bytes: bytes.to_vec() });
            }
            "pattern" => pattern = Some(text_field(field, "pattern").await?),
            "options" => options = Some(text_field(field, "options").await?),
            "name" => name = Some(text_field(field, "name").await?),
            "rerun" => rerun = super::form::rerun_flag(&text_field(field, "rerun").await?)?,
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown form field {other:?}; the fields are images (repeated), pattern, options, name and rerun"
                )))
            }
        }
    }
    let pattern_text = pattern.ok_or_else(|| {
        ApiError::invalid(format!(
            "the pattern field is missing; add e.g. -F 'pattern={PATTERN_EXAMPLE}'"
        ))
    })?;
    let pattern: Pattern = serde_json::from_str(&pattern_text).map_err(|e| {
        ApiError::invalid(format!(
            "the pattern field is not a valid pattern ({e}); send JSON like {PATTERN_EXAMPLE}"
        ))
    })?;
    pattern.validate().map_err(ApiError::invalid)?;
    let options: CalibrationOptions = match options.as_deref().map(str::trim) {
        None | Some("") => CalibrationOptions::default(),
        Some(text) => serde_json::from_str(text).map_err(|e| {
            ApiError::invalid(format!(
                "the options field is not valid ({e}); send JSON like {{\"fix_aspect_ratio\":true,\"reject_outliers\":true}}"
            ))
        })?,
    };
    let name = name.map(|n| n.trim().to_string()).filter(|n| !n.is_empty());
    if uploads.is_empty() {
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "too_few_views",
            "no images were sent; add at least 3 (better 10–20) views as -F images=@view1.png -F images=@view2.png …",
        ));
    }
    let limits = state.limits.decode;
    let recording = state.rerun.open(&new_id(), rerun)?;
    let (model, uploads, recording) = off_runtime("calibration", move || {
        let calibrated =
            calibrate_model(&mut uploads, &pattern, &options, &limits, model_stamp(name));
        if let (Ok(c), Some(rec)) = (&calibrated, recording.as_ref()) {
            let images = uploads
                .iter()
                .map(|u| (u.file.clone(), u.bytes.clone()))
                .collect();
            rec.send(calibration_job(&c.model, &c.solve, images));
        }
        // Closing the recording waits for its thread to write every view.
        let saved = recording.map(|r| (r.id().to_string(), r.finish()));
        (calibrated.map(|c| c.model), uploads, saved)
    })
    .await?;
    let model = model?;
    for u in &uploads {
        state.images.put(&u.bytes).await?;
    }
    state.store.create(&model).await?;
    tracing::info!(id = %model.id, rms_px = ?model.rms_px, views = model.per_view.len(), "model calibrated");
    let mut response = created(model);
    let saved = match &recording {
        Some((id, Ok(Some(_)))) => Some(id.as_str()),
        _ => None,
    };
    super::form::recording_header(&mut response, saved);
    Ok(response)
}

/// Import a calibration made elsewhere (K, dist, image_size).
#[utoipa::path(
    post, path = "/v1/models", tag = "models",
    request_body = ImportModel,
    responses(
        (status = 201, description = "The new model (revision 1)", body = Model),
        (status = 400, description = "Malformed or impossible numbers (`invalid_parameter`)", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn import(
    State(state): State<AppState>,
    ApiJson(body): ApiJson<ImportModel>,
) -> Result<Response, ApiError> {
    let stamp = model_stamp(body.name.clone());
    let model = weldvision_measure::calibration::imported_model(body, stamp)?;
    state.store.create(&model).await?;
    Ok(created(model))
}

/// List the models, each at its latest revision.
#[utoipa::path(get, path = "/v1/models", tag = "models", operation_id = "list_models", responses((status = 200, body = Vec<ModelSummary>)))]
pub async fn list(State(state): State<AppState>) -> Result<Json<Vec<ModelSummary>>, ApiError> {
    Ok(Json(state.store.list().await?))
}

/// Export formats of `GET /v1/models/{id}`.
#[derive(Debug, Clone, Copy, Default, Deserialize, ToSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ExportFormat {
    #[default]
    Json,
    /// OpenCV FileStorage YAML (`cv::FileStorage` reads it).
    OpencvYaml,
    /// ROS camera_info YAML.
    RosYaml,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct GetParams {
    /// `json` (default), `opencv-yaml` or `ros-yaml`.
    #[param(inline)]
    pub format: Option<ExportFormat>,
    /// A revision number; the latest when absent.
    pub revision: Option<u32>,
}

/// A model at its latest revision (or `?revision=N`), as JSON or exported as YAML.
#[utoipa::path(
    get, path = "/v1/models/{id}", tag = "models",
    params(("id" = String, Path, description = "Model id"), GetParams),
    responses(
        (status = 200, description = "The model; YAML for the export formats",
            content((Model = "application/json"), (String = "application/yaml"))),
        (status = 400, description = "Unknown format or bad revision (`invalid_parameter`)", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found` or `revision_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiQuery(params): ApiQuery<GetParams>,
) -> Result<Response, ApiError> {
    let model = state.store.get(&id, params.revision).await?;
    let yaml = |text: String| ([(header::CONTENT_TYPE, "application/yaml")], text).into_response();
    Ok(match params.format.unwrap_or_default() {
        ExportFormat::Json => Json(model).into_response(),
        ExportFormat::OpencvYaml => yaml(export::opencv_yaml(&model)),
        ExportFormat::RosYaml => yaml(export::ros_yaml(&model)),
    })
}

/// The revision history of a model, oldest first.
#[utoipa::path(
    get, path = "/v1/models/{id}/revisions", tag = "models",
    params(("id" = String, Path, description = "Model id")),
    responses(
        (status = 200, body = Vec<RevisionInfo>),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn revisions(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<Vec<RevisionInfo>>, ApiError> {
    Ok(Json(state.store.revisions(&id).await?))
}

/// Delete a model and all its revisions (stored input images are kept: others may share them).
#[utoipa::path(
    delete, path = "/v1/models/{id}", tag = "models",
    params(("id" = String, Path, description = "Model id")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn delete(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<StatusCode, ApiError> {
    state.store.delete(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}
