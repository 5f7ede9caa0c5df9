//! Operational routes: liveness and readiness.
//! Owns their answers only; what "ready" means is asking the store to answer.

use axum::extract::State;
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::Json;
use serde::Serialize;
use utoipa::ToSchema;

use super::error::ApiError;
use super::AppState;

#[derive(Serialize, ToSchema)]
pub struct Status {
    pub status: &'static str,
}

/// The process is up.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, body = Status)))]
pub async fn healthz() -> Json<Status> {
    Json(Status { status: "ok" })
}

/// The model store answers.
#[utoipa::path(get, path = "/readyz", tag = "operations", responses(
    (status = 200, body = Status),
    (status = 503, description = "`store_unavailable`: the store does not answer; `draining`: the service is shutting down (with `Retry-After`)", body = weldvision_api::Problem, content_type = "application/problem+json"),
))]
pub async fn readyz(
    State(state): State<AppState>,
) -> Result<Json<Status>, axum::response::Response> {
    if state.streams.draining() {
        return Err(super::limits::draining_refusal("new work"));
    }
    readyz_store(&state).await.map_err(|e| e.into_response())
}

async fn readyz_store(state: &AppState) -> Result<Json<Status>, ApiError> {
    state.store.ping().await.map_err(|e| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "store_unavailable",
            format!("the model store does not answer: {e}"),
        )
    })?;
    Ok(Json(Status { status: "ready" }))
}

/// Prometheus metrics: requests by route and status, latency histograms, stream frames,
/// errors, skipped frames, sessions, per-stage costs.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses((status = 200, description = "Prometheus text exposition", content_type = "text/plain")))]
pub async fn metrics() -> impl axum::response::IntoResponse {
    (
        [(
            axum::http::header::CONTENT_TYPE,
            "text/plain; version=0.0.4",
        )],
        crate::telemetry::render(),
    )
}

/// Counts and times every request by its route template (not its raw path).
pub async fn track(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let route = req
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map_or("unmatched", |p| p.as_str())
        .to_string();
    let method = req.method().as_str().to_string();
    let t = std::time::Instant::now();
    let res = next.run(req).await;
    let m = &crate::telemetry::METRICS;
    m.http_requests
        .with_label_values(&[method.as_str(), route.as_str(), res.status().as_str()])
        .inc();
    m.http_seconds
        .with_label_values(&[method.as_str(), route.as_str()])
        .observe(t.elapsed().as_secs_f64());
    res
}

/// The request's id: the client's `X-Request-Id` when it is a sane token (at most 64 of
/// `[A-Za-z0-9._-]`), else a new one; set on the request for the log span and echoed on the
/// response, so a client's log line and the service's can be matched.
pub async fn request_id(
    mut req: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::http::HeaderValue;
    const NAME: &str = "x-request-id";
    let sane = |v: &HeaderValue| {
        let b = v.as_bytes();
        !b.is_empty()
            && b.len() <= 64
            && b.iter()
                .all(|c| c.is_ascii_alphanumeric() || b"._-".contains(c))
    };
    let id = match req.headers().get(NAME) {
        Some(v) if sane(v) => v.clone(),
        _ => HeaderValue::from_str(&uuid::Uuid::new_v4().simple().to_string())
            .unwrap_or_else(|_| HeaderValue::from_static("unknown")),
    };
    req.headers_mut().insert(NAME, id.clone());
    let mut res = next.run(req).await;
    res.headers_mut().insert(NAME, id);
    res
}
