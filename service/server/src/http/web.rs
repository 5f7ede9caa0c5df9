//! The dashboard: web/ (index.html, app.js, welds.js, plane.js, robot.js, app.css) and its npm packages (uPlot), compiled into
//! the binary so it works on an offline plant network. Owns serving them; the page calls only the public API.

use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;
use axum::Router;

const INDEX: &str = include_str!("../../../../web/index.html");
const APP_JS: &str = include_str!("../../../../web/app.js");
const WELDS_JS: &str = include_str!("../../../../web/welds.js");
const PLANE_JS: &str = include_str!("../../../../web/plane.js");
const ROBOT_JS: &str = include_str!("../../../../web/robot.js");
const APP_CSS: &str = include_str!("../../../../web/app.css");
const UPLOT_JS: &str = include_str!("../../../../web/node_modules/uplot/dist/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("../../../../web/node_modules/uplot/dist/uPlot.min.css");

/// The dashboard: models, calibration, pose and the live view.
#[utoipa::path(get, path = "/", tag = "operations", responses((status = 200, description = "The dashboard page", content_type = "text/html")))]
pub async fn index() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8")], INDEX)
}

fn asset(kind: &'static str, body: &'static str) -> impl IntoResponse {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
}

/// The page's scripts and styles (not API routes, so not in the OpenAPI document).
pub fn assets<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route(
            "/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/welds.js",
            get(|| async { asset("text/javascript; charset=utf-8", WELDS_JS) }),
        )
        .route(
            "/plane.js",
            get(|| async { asset("text/javascript; charset=utf-8", PLANE_JS) }),
        )
        .route(
            "/robot.js",
            get(|| async { asset("text/javascript; charset=utf-8", ROBOT_JS) }),
        )
        .route(
            "/app.css",
            get(|| async { asset("text/css; charset=utf-8", APP_CSS) }),
        )
        .route(
            "/vendor/uplot.js",
            get(|| async { asset("text/javascript; charset=utf-8", UPLOT_JS) }),
        )
        .route(
            "/vendor/uplot.css",
            get(|| async { asset("text/css; charset=utf-8", UPLOT_CSS) }),
        )
}
