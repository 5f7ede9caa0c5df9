//! Session routes: a finished stream's or calibration's Rerun recording, as an `.rrd` download.
//! Owns the HTTP side only; where recordings live and when they are finished is debug/'s.

use axum::body::Body;
use axum::extract::State;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use tokio_util::io::ReaderStream;
use weldvision_api::Problem;

use super::error::{ApiError, ApiPath};
use super::AppState;

/// Download the Rerun recording of a session (open it with `rerun FILE.rrd`).
///
/// A stream started with `"rerun": true` (or any stream when the service records every
/// session) is recorded under its `session_id` from `started`; a calibration sent with
/// `rerun=true` names its recording in the `Rerun-Recording` response header. The file is
/// served once the session has ended; the oldest recordings are deleted beyond the number the
/// service keeps (`--rerun-keep`).
#[utoipa::path(
    get, path = "/v1/sessions/{id}/recording", tag = "measure",
    params(("id" = String, Path, description = "Session id (from `started`, or the calibration's `Rerun-Recording` header)")),
    responses(
        (status = 200, description = "The recording, Rerun's `.rrd` format", content_type = "application/vnd.rerun.rrd", body = Vec<u8>),
        (status = 404, description = "`recording_not_found`: no such session recorded, or pruned", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`recording_in_progress`: the session is still running", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn recording(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Response, ApiError> {
    let path = state.rerun.finished(&id)?;
    let file = tokio::fs::File::open(&path)
        .await
        .map_err(|_| ApiError::from(crate::debug::DebugError::NotFound(id.clone(), 0)))?;
    let len = file.metadata().await.map(|m| m.len()).ok();
    let mut response = Body::from_stream(ReaderStream::new(file)).into_response();
    let headers = response.headers_mut();
    headers.insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/vnd.rerun.rrd"),
    );
    if let Some(len) = len {
        headers.insert(header::CONTENT_LENGTH, HeaderValue::from(len));
    }
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"weldvision-{id}.rrd\"")) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}
