//! The one place errors become HTTP: every layer's error mapped to a status, a stable code and
//! an RFC 9457 problem+json body. Owns that mapping; raising errors is the other layers' job.

use axum::extract::multipart::MultipartError;
use axum::extract::rejection::{JsonRejection, PathRejection, QueryRejection};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use weldvision_api::Problem;

use crate::debug::DebugError;
use crate::remedy::how_to_give;
use weldvision_measure::measurer::Lack;
use weldvision_measure::tool_pose::PoseError;
use weldvision_store::StoreError;
use weldvision_vision::VisionError;

#[derive(Debug)]
pub struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub detail: String,
}

impl ApiError {
    pub fn new(status: StatusCode, code: &'static str, detail: impl Into<String>) -> Self {
        Self {
            status,
            code,
            detail: detail.into(),
        }
    }

    pub fn invalid(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, "invalid_parameter", detail)
    }

    pub fn problem(&self) -> Problem {
        Problem {
            type_: format!("urn:weldvision:problem:{}", self.code),
            title: self
                .status
                .canonical_reason()
                .unwrap_or("Error")
                .to_string(),
            status: self.status.as_u16(),
            detail: self.detail.clone(),
            code: self.code.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        // A draining replica's refusal is the shutdown working, not a failure.
        if self.status.is_server_error() && self.code != "draining" {
            tracing::error!(code = self.code, detail = %self.detail, "request failed");
        } else {
            tracing::info!(code = self.code, status = self.status.as_u16(), detail = %self.detail, "request refused");
        }
        let body = serde_json::to_vec(&self.problem()).unwrap_or_default();
        (
            self.status,
            [(header::CONTENT_TYPE, "application/problem+json")],
            body,
        )
            .into_response()
    }
}

impl From<VisionError> for ApiError {
    fn from(e: VisionError) -> Self {
        use StatusCode as S;
        let (status, code) = match &e {
            VisionError::UnsupportedImage { .. } => {
                (S::UNSUPPORTED_MEDIA_TYPE, "unsupported_image")
            }
            VisionError::CorruptImage { .. } => (S::UNPROCESSABLE_ENTITY, "corrupt_image"),
            VisionError::ImageTooLarge { .. } => (S::PAYLOAD_TOO_LARGE, "image_too_large"),
            VisionError::ImageSizeMismatch { .. } => {
                (S::UNPROCESSABLE_ENTITY, "image_size_mismatch")
            }
            VisionError::PatternNotFound(_) => (S::UNPROCESSABLE_ENTITY, "pattern_not_found"),
            VisionError::CrosshairNotFound(_) => (S::UNPROCESSABLE_ENTITY, "crosshair_not_found"),
            VisionError::TooFewViews(_) => (S::UNPROCESSABLE_ENTITY, "too_few_views"),
            VisionError::InvalidParameter(_) => (S::BAD_REQUEST, "invalid_parameter"),
            VisionError::SolveFailed(_) => (S::UNPROCESSABLE_ENTITY, "calibration_failed"),
            VisionError::Internal(_) | VisionError::PartialFrame => {
                (S::INTERNAL_SERVER_ERROR, "internal")
            }
        };
        Self::new(status, code, e.to_string())
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        use StatusCode as S;
        let (status, code) = match &e {
            StoreError::ModelNotFound(_) => (S::NOT_FOUND, "model_not_found"),
            StoreError::RevisionNotFound { .. } => (S::NOT_FOUND, "revision_not_found"),
            StoreError::Conflict { .. } => (S::CONFLICT, "revision_conflict"),
            StoreError::ImageMissing(_) => (S::NOT_FOUND, "image_not_found"),
            StoreError::WeldNotFound(_) => (S::NOT_FOUND, "weld_not_found"),
            StoreError::WeldExists(_) => (S::CONFLICT, "weld_exists"),
            StoreError::WeldRunning(_) => (S::CONFLICT, "weld_running"),
            StoreError::BadCursor(_) => (S::BAD_REQUEST, "bad_cursor"),
            StoreError::NotRepresentable(_) => (S::UNPROCESSABLE_ENTITY, "not_finite"),
            StoreError::Database(_)
            | StoreError::Open(_)
            | StoreError::Io(_)
            | StoreError::Corrupt(_) => {
                let kind = match &e {
                    StoreError::Database(_) | StoreError::Open(_) => "database",
                    StoreError::Io(_) => "io",
                    _ => "corrupt",
                };
                crate::telemetry::METRICS
                    .store_errors
                    .with_label_values(&[kind])
                    .inc();
                (S::SERVICE_UNAVAILABLE, "store_unavailable")
            }
        };
        Self::new(status, code, e.to_string())
    }
}

impl From<DebugError> for ApiError {
    fn from(e: DebugError) -> Self {
        use StatusCode as S;
        let (status, code) = match &e {
            DebugError::Invalid(_) => (S::BAD_REQUEST, "invalid_parameter"),
            DebugError::NotFound(..) => (S::NOT_FOUND, "recording_not_found"),
            DebugError::InProgress(_) => (S::CONFLICT, "recording_in_progress"),
            DebugError::Io(_) | DebugError::Rerun(_) => {
                (S::SERVICE_UNAVAILABLE, "recording_unavailable")
            }
        };
        Self::new(status, code, e.to_string())
    }
}

impl From<PoseError> for ApiError {
    fn from(e: PoseError) -> Self {
        match e {
            PoseError::Vision(v) => v.into(),
            PoseError::Invalid(_) => Self::invalid(e.to_string()),
            PoseError::NoPose(ref id) => Self::new(
                StatusCode::NOT_FOUND,
                "no_pose",
                format!("{e}; {}", how_to_give(Lack::Pose, id)),
            ),
            PoseError::RayMissed { .. } => Self::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "ray_misses_plane",
                e.to_string(),
            ),
        }
    }
}

impl From<MultipartError> for ApiError {
    fn from(e: MultipartError) -> Self {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            return payload_too_large();
        }
        Self::invalid(format!(
            "the multipart/form-data body could not be read ({}); send the files as form fields, e.g. curl -F images=@a.png",
            e.body_text()
        ))
    }
}

/// The request body limit, set once at start (the routes refer to it in messages).
pub static BODY_LIMIT: std::sync::OnceLock<usize> = std::sync::OnceLock::new();

pub fn payload_too_large() -> ApiError {
    let limit = BODY_LIMIT.get().copied().unwrap_or(0);
    ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "payload_too_large",
        format!(
            "the request body is over the limit of {} MiB (max_body_mb); send fewer or smaller images per request",
            limit / (1024 * 1024)
        ),
    )
}

impl From<JsonRejection> for ApiError {
    fn from(e: JsonRejection) -> Self {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            return payload_too_large();
        }
        let status = if e.status() == StatusCode::UNSUPPORTED_MEDIA_TYPE {
            StatusCode::UNSUPPORTED_MEDIA_TYPE
        } else {
            StatusCode::BAD_REQUEST
        };
        Self::new(
            status,
            "invalid_parameter",
            format!("the JSON body is not accepted: {}", e.body_text()),
        )
    }
}

impl From<QueryRejection> for ApiError {
    fn from(e: QueryRejection) -> Self {
        Self::invalid(format!(
            "the query string is not accepted: {}",
            e.body_text()
        ))
    }
}

impl From<PathRejection> for ApiError {
    fn from(e: PathRejection) -> Self {
        Self::invalid(format!("the path is not accepted: {}", e.body_text()))
    }
}

/// Extractors that reject with problem+json instead of axum's plain text.
#[derive(axum::extract::FromRequest)]
#[from_request(via(axum::Json), rejection(ApiError))]
pub struct ApiJson<T>(pub T);

#[derive(axum::extract::FromRequestParts)]
#[from_request(via(axum::extract::Query), rejection(ApiError))]
pub struct ApiQuery<T>(pub T);

#[derive(axum::extract::FromRequestParts)]
#[from_request(via(axum::extract::Path), rejection(ApiError))]
pub struct ApiPath<T>(pub T);

/// Unknown routes.
pub async fn not_found() -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "not_found",
        "no such route; see GET /openapi.json or /docs for the API",
    )
}

/// Known routes called with the wrong method.
pub async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "this route does not take that method; see GET /openapi.json for what it takes",
    )
}

/// Runs CPU work off the async runtime's threads; a panicking worker becomes a 500 problem.
pub async fn off_runtime<T: Send + 'static>(
    what: &str,
    work: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(work).await.map_err(|e| {
        ApiError::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            format!("the {what} task failed: {e}"),
        )
    })
}

/// Rejections axum's extractors answer in plain text (a multipart request without a boundary, a
/// WebSocket route called without the upgrade) become problem+json like every other error.
pub async fn problem_for_rejections(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let res = next.run(req).await;
    let status = res.status();
    let plain = res
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_none_or(|t| t.starts_with("text/plain"));
    if !(status.is_client_error() || status.is_server_error()) || !plain {
        return res;
    }
    let (parts, body) = res.into_parts();
    let text = axum::body::to_bytes(body, 16 * 1024)
        .await
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_default();
    let code = match status {
        StatusCode::BAD_REQUEST => "bad_request",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => "unsupported_media_type",
        StatusCode::PAYLOAD_TOO_LARGE => "payload_too_large",
        StatusCode::UPGRADE_REQUIRED => "upgrade_required",
        StatusCode::METHOD_NOT_ALLOWED => "method_not_allowed",
        StatusCode::NOT_FOUND => "not_found",
        _ if status.is_server_error() => "internal",
        _ => "invalid_request",
    };
    let hint = if text.contains("boundary") {
        "; send the form as multipart/form-data (curl -F name=@file)"
    } else if text.to_ascii_lowercase().contains("upgrade") {
        "; this route is a WebSocket: connect with a WebSocket client (weldvision stream)"
    } else {
        ""
    };
    let mut out = ApiError::new(status, code, format!("{}{hint}", text.trim())).into_response();
    // Keep what the rejection set besides its body (Allow, Sec-WebSocket-Version, …).
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            out.headers_mut().insert(name.clone(), value.clone());
        }
    }
    out
}
