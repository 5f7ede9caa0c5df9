//! The page at `/`: web/index.html, compiled into the binary so it works on an offline network.
//! Owns serving it; the page itself only calls the public API.

use axum::http::header;
use axum::response::IntoResponse;

const INDEX: &str = include_str!("../../../web/index.html");

/// The service's own page: stored models and their calibration diagnostics.
#[utoipa::path(get, path = "/", tag = "operations", responses((status = 200, description = "The dashboard page", content_type = "text/html")))]
pub async fn index() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX)
}
