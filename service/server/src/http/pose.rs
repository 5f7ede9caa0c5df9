//! The pose routes of API.md: extrinsics from a grid image or given numbers, the pose, and
//! pixels → millimetres. Owns request parsing and revisions; the maths is tool_pose.rs's.

use axum::extract::{Multipart, State};
use axum::Json;
use weldvision_api::{
    ExternalPose, MachineReadings, Model, ModelSource, Pattern, Pose, Problem, ProjectRequest,
    ProjectResponse,
};

use super::error::{off_runtime, ApiError, ApiJson, ApiPath};
use super::revise::revise;
use super::AppState;
use weldvision_api::sha256_hex;
use weldvision_measure::tool_pose::{self, PoseError};

/// Stores `pose` as the next revision of `model` and returns it.
async fn store_pose(state: &AppState, model: Model, pose: Pose) -> Result<Json<Pose>, ApiError> {
    let map = weldvision_measure::uncertainty::map_with_pose(&model, &pose);
    let next = revise(state, model, ModelSource::Pose, |m| {
        // A light plane found before (or with another pose) follows the camera's new pose.
        weldvision_measure::laser_plane::set_pose(m, pose.clone());
        // A pose without a covariance (given as numbers) leaves no surface map: the one of an
        // earlier pose would be stale, the calibration's still holds.
        m.projection_u_px = map.clone().or(m
            .projection_u_px
            .take()
            .filter(|p| p.basis == weldvision_api::UncertaintyBasis::CalibrationViews));
    })
    .await?;
    tracing::info!(id = %next.id, revision = next.revision, t_nc = ?pose.t_nc, "pose set");
    Ok(Json(pose))
}

const MACHINE_EXAMPLE: &str = r#"{"cnc_origin":[180.29,257.68,247.33],"cnc_capture":[198.49,266.65,244.44],"grid_to_machine":"x,y"}"#;

/// Set the camera's pose on the tool from an image of the grid at the working position.
///
/// `machine.cnc_origin` is the machine reading with the nozzle tip at the grid origin (inner
/// corner 0, next to a black corner square), `cnc_capture` the reading when the image was
/// taken. The grid pose comes from solvePnP (IPPE: both planar solutions are tried, the better
/// one is kept, `pose_ambiguous` warns when they are close) refined by Levenberg–Marquardt.
/// Creates a new model revision.
#[utoipa::path(
    post, path = "/v1/models/{id}/extrinsics", tag = "pose",
    params(("id" = String, Path, description = "Model id")),
    request_body(content = weldvision_api::ExtrinsicsForm, content_type = "multipart/form-data"),
    responses(
        (status = 200, description = "The pose (stored as a new revision)", body = Pose),
        (status = 400, description = "`invalid_parameter`: a field missing or malformed", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`revision_conflict`: another change came first; retry", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "`payload_too_large`, `image_too_large`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "`unsupported_image`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`pattern_not_found`, `image_size_mismatch`, `corrupt_image`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn extrinsics_from_image(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    mut form: Multipart,
) -> Result<Json<Pose>, ApiError> {
    let (mut image, mut machine, mut pattern) = (None, None, None);
    while let Some(field) = form.next_field().await? {
        match field.name().unwrap_or_default() {
            "image" => {
                if image.is_some() {
                    return Err(ApiError::invalid("send exactly one image field"));
                }
                let file = field.file_name().unwrap_or("image").to_string();
                image = Some((file, field.bytes().await?.to_vec()));
            }
            "machine" => machine = Some(field.text().await?),
            "pattern" => pattern = Some(field.text().await?),
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown form field {other:?}; the fields are image, machine and pattern"
                )))
            }
        }
    }
    let (file, bytes) = image.ok_or_else(|| {
        ApiError::invalid("the image field is missing: add -F image=@grid.png, the grid seen at the working position")
    })?;
    let machine: MachineReadings = serde_json::from_str(&machine.ok_or_else(|| {
        ApiError::invalid(format!(
            "the machine field is missing; add e.g. -F 'machine={MACHINE_EXAMPLE}'"
        ))
    })?)
    .map_err(|e| {
        ApiError::invalid(format!(
            "the machine field is not valid ({e}); send JSON like {MACHINE_EXAMPLE}"
        ))
    })?;
    let pattern: Option<Pattern> = match pattern.as_deref().map(str::trim) {
        None | Some("") => None,
        Some(text) => Some(serde_json::from_str(text).map_err(|e| {
            ApiError::invalid(format!("the pattern field is not a valid pattern ({e})"))
        })?),
    };
    let model = state.store.get(&id, None).await?;
    let limits = state.limits.decode;
    let sha = sha256_hex(&bytes);
    let (pose, bytes) = {
        let model = model.clone();
        let sha = sha.clone();
        off_runtime("pose", move || {
            let pose =
                tool_pose::pose_from_image(&model, &file, &bytes, sha, machine, pattern, &limits);
            (pose, bytes)
        })
        .await?
    };
    let pose = pose?;
    state.images.put(&bytes).await?;
    store_pose(&state, model, pose).await
}

/// Set the camera's pose on the tool from a grid pose found elsewhere (R_cw, t_cw).
///
/// With the PAW paper's numbers (R_cw eq. 28, t_cw eq. 29, readings eqs. 25–26) this returns
/// t_wn = (18.20, 8.97, −2.89) mm and t_nc ≈ (−21.98, 65.50, −203.91) mm. Creates a new revision.
#[utoipa::path(
    put, path = "/v1/models/{id}/extrinsics", tag = "pose",
    params(("id" = String, Path, description = "Model id")),
    request_body = ExternalPose,
    responses(
        (status = 200, description = "The pose (stored as a new revision)", body = Pose),
        (status = 400, description = "`invalid_parameter`: not a rotation, NaN, missing readings", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`revision_conflict`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn extrinsics_external(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(body): ApiJson<ExternalPose>,
) -> Result<Json<Pose>, ApiError> {
    let pose = tool_pose::pose_from_external(body)?;
    let model = state.store.get(&id, None).await?;
    store_pose(&state, model, pose).await
}

/// The camera's pose on the tool at the latest revision.
#[utoipa::path(
    get, path = "/v1/models/{id}/pose", tag = "pose",
    params(("id" = String, Path, description = "Model id")),
    responses(
        (status = 200, body = Pose),
        (status = 404, description = "`model_not_found`, or `no_pose` when none is set", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_pose(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<Pose>, ApiError> {
    let model = state.store.get(&id, None).await?;
    model
        .pose
        .map(Json)
        .ok_or_else(|| PoseError::NoPose(id).into())
}

/// Pixels to 3-D points: each undistorted pixel's ray meets the work surface (or `plane`).
///
/// Answers the points in the nozzle frame and in the grid frame, mm. A pixel whose ray misses
/// the plane (parallel, or the plane behind the camera) is 422 `ray_misses_plane` naming it.
#[utoipa::path(
    post, path = "/v1/models/{id}/project", tag = "pose",
    params(("id" = String, Path, description = "Model id")),
    request_body = ProjectRequest,
    responses(
        (status = 200, body = ProjectResponse),
        (status = 400, description = "`invalid_parameter`", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`, `no_pose`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`ray_misses_plane`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn project(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(body): ApiJson<ProjectRequest>,
) -> Result<Json<ProjectResponse>, ApiError> {
    let model = state.store.get(&id, None).await?;
    Ok(Json(tool_pose::project(&model, &body)?))
}
