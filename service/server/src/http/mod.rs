//! The HTTP face of the service: axum router, shared state, and the OpenAPI document it serves.
//! Owns routing and request plumbing; calibration, storage and maths are called, never done here.

pub mod auth;
pub mod error;
pub mod export;
pub mod form;
pub mod hand_eye;
pub mod images;
pub mod laser;
pub mod limits;
pub mod measure;
pub mod models;
pub mod ops;
pub mod pose;
pub mod proxies;
pub mod revise;
pub mod scale;
pub mod sessions;
pub mod web;
pub mod welds;

use std::sync::Arc;

use axum::extract::DefaultBodyLimit;
use axum::Router;
use tower_http::trace::TraceLayer;
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;
use utoipa_swagger_ui::SwaggerUi;

use crate::debug::Rerun;
use weldvision_store::{ImageStore, ModelStore};
use weldvision_vision::decode::DecodeLimits;

/// The limits a request must stay within.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Largest request body, bytes (413 `payload_too_large` above it).
    pub max_body_bytes: usize,
    /// Most images in one calibration request (413 `too_many_images` above it).
    pub max_images: usize,
    /// Largest image decoded (413 `image_too_large`), checked from the header before decoding.
    pub decode: DecodeLimits,
    /// Largest stream message (one frame), bytes.
    pub max_frame_bytes: usize,
    /// Frames per second one stream may send; faster senders are slowed (0: no limit).
    pub max_stream_fps: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_body_bytes: 256 * 1024 * 1024,
            max_images: 200,
            decode: DecodeLimits::default(),
            max_frame_bytes: 64 * 1024 * 1024,
            max_stream_fps: 1000.0,
        }
    }
}

#[derive(Clone)]
pub struct AppState {
    pub store: Arc<dyn ModelStore>,
    pub images: ImageStore,
    pub limits: Limits,
    pub rerun: Rerun,
    /// The running stream sessions, for watchers.
    pub watchers: crate::stream::watch::Watchers,
    /// API tokens; empty: auth is off (the service then binds to loopback only).
    pub tokens: auth::Tokens,
    /// Requests per client address (behind trusted proxies, the forwarded one) and per token.
    pub rate: limits::RateLimit,
    /// Concurrent stream sessions.
    pub streams: limits::StreamSlots,
    /// Weld records: their store and the MQTT publisher.
    pub records: crate::weld::Records,
}

const DESCRIPTION: &str = "Weld vision service: calibrates welding cameras and stores their models.\n\n\
Units: millimetres for lengths, pixels for image coordinates (OpenCV's: origin at the centre of the \
top-left pixel, u right, v down). Matrices are row-major arrays of rows. Ids are opaque strings; \
timestamps RFC 3339 UTC.\n\n\
Auth: when the service is started with API tokens (`WELDVISION_TOKENS` or `--tokens-file`, each \
`read`, `write` or `admin`), every `/v1` route needs `Authorization: Bearer <token>` (WebSockets may \
send `?token=<token>` instead). `read` may GET, stream without a weld record and POST the routes that \
store nothing (`/measure`, `/project`, `/crosshair`); `write` may also calibrate, import, set poses, \
light planes, hand-eye and scales, and stream with a `record` (what an MES or a cell's PC needs); \
`admin` may also delete. Missing or unknown token: 401 `unauthorized`; a token whose role is too low: \
403 `forbidden` (a `start` with a `record` on a read token: close 1008 `forbidden: …`). `/healthz`, \
`/readyz`, `/metrics`, `/openapi.json`, `/docs` and the dashboard stay open. Without tokens the \
service listens on loopback only unless started with `--insecure-no-auth`.\n\n\
Errors are `application/problem+json` (RFC 9457) with a stable `code`. Every model change makes a new \
immutable revision; `GET` returns the latest unless `?revision=N`.\n\n\
Limits (configurable at start, see `weldvision serve --help`): request body 256 MiB, 200 images per \
calibration, images at most 16384 pixels a side and 64 megapixels (checked from the header before \
decoding). Over a limit: 413 with the limit named.";

/// A file's bytes in a response (an image, a recording): a binary string in the document.
#[derive(utoipa::ToSchema)]
#[schema(value_type = String, format = Binary)]
pub struct FileBytes(#[allow(dead_code)] Vec<u8>);

/// The bearer scheme of the auth paragraph above (applied per route by the service, so not
/// declared as a global requirement: the operations routes are open).
struct BearerScheme;

impl utoipa::Modify for BearerScheme {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// What the layers add to every route, written once rather than on each handler: the bearer
/// requirement and 401/403 on /v1 (403 on the routes a `read` token may not call: `write` for those
/// that store, `admin` for deletes), and
/// 415 for the routes that take a JSON body.
fn document_what_every_route_shares(api: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::security::SecurityRequirement;
    use utoipa::openapi::{ContentBuilder, Ref, RefOr, ResponseBuilder};
    let problem = |description: &str| {
        RefOr::T(
            ResponseBuilder::new()
                .description(description)
                .content(
                    "application/problem+json",
                    ContentBuilder::new()
                        .schema(Some(Ref::from_schema_name("Problem")))
                        .build(),
                )
                .build(),
        )
    };
    for (path, item) in api.paths.paths.iter_mut() {
        let v1 = path.starts_with("/v1/");
        let ops = [
            (axum::http::Method::GET, &mut item.get, false),
            (axum::http::Method::POST, &mut item.post, true),
            (axum::http::Method::PUT, &mut item.put, true),
            (axum::http::Method::DELETE, &mut item.delete, true),
        ];
        for (method, op, writes) in ops {
            let Some(op) = op.as_mut() else { continue };
            let responses = &mut op.responses.responses;
            if v1 {
                op.security = Some(vec![SecurityRequirement::new(
                    "bearer",
                    Vec::<String>::new(),
                )]);
                responses.entry("401".into()).or_insert_with(|| {
                    problem("`unauthorized`: the service requires a token (`Authorization: Bearer …`, or `?token=` on a WebSocket) and none or an unknown one came")
                });
                match auth::needed(&method, path) {
                    Some(auth::Role::Admin) => {
                        responses.entry("403".into()).or_insert_with(|| {
                            problem("`forbidden`: the route deletes; it needs an `admin` token")
                        });
                    }
                    Some(auth::Role::Write) => {
                        responses.entry("403".into()).or_insert_with(|| {
                            problem("`forbidden`: the route stores; it needs a `write` or `admin` token, not a `read` one")
                        });
                    }
                    _ => {}
                }
            }
            let stores = writes
                && (path == "/v1/models"
                    || path == "/v1/models/calibrate"
                    || ["/extrinsics", "/laser-plane", "/scale", "/hand-eye"]
                        .iter()
                        .any(|tail| path.ends_with(tail)));
            if stores {
                responses.entry("422".into()).or_insert_with(|| {
                    problem("`not_finite`: the result holds a number that is not finite (inputs too large); nothing was stored")
                });
            }
            let json_body = op
                .request_body
                .as_ref()
                .is_some_and(|b| b.content.contains_key("application/json"));
            if json_body {
                responses.entry("415".into()).or_insert_with(|| {
                    problem("`invalid_parameter`: the body is not sent as `Content-Type: application/json`")
                });
            }
        }
    }
}

#[derive(OpenApi)]
#[openapi(
    modifiers(&BearerScheme),
    // The stream's `start` (and `/measure`'s `request`) is a WebSocket message, not a route
    // body: listed so that the document describes it (width seeds and sections among it).
    // `/hand-eye`'s `poses` is a JSON array in a form field, and a frame's envelope header
    // (`robot`, `raw`) rides in a binary WebSocket message: listed too.
    components(schemas(
        weldvision_api::MeasureRequest,
        weldvision_api::RobotPose,
        weldvision_api::FrameHeader
    )),
    info(title = "weldvision", version = "1", description = DESCRIPTION, license(name = "MIT")),
    tags(
        (name = "models", description = "Camera models: calibration, import, export, revisions"),
        (name = "measure", description = "Measuring frames: the WebSocket stream and one-frame /measure"),
        (name = "laser", description = "The laser light plane (structured-light paper) for weld-pool depth"),
        (name = "robot", description = "A camera on a robot: hand-eye calibration from grid images at flange poses"),
        (name = "positioning", description = "The teaching scale (laser-ranging paper) for robot positioning"),
        (name = "pose", description = "The camera's pose on the tool (PAW paper III-C) and pixels to millimetres (III-D)"),
        (name = "welds", description = "Weld records: every frame of a stream started with a `record`, judged against its tolerances"),
        (name = "operations", description = "Health, readiness and the API document"),
    )
)]
struct ApiDoc;

/// The OpenAPI document of every route the router serves.
pub fn openapi() -> utoipa::openapi::OpenApi {
    let mut api = api_router().split_for_parts().1;
    document_what_every_route_shares(&mut api);
    api
}

fn api_router() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(models::calibrate))
        .routes(routes!(models::list, models::import))
        .routes(routes!(models::get, models::delete))
        .routes(routes!(models::revisions))
        .routes(routes!(
            pose::extrinsics_from_image,
            pose::extrinsics_external
        ))
        .routes(routes!(pose::get_pose))
        .routes(routes!(pose::project))
        .routes(routes!(laser::laser_plane))
        .routes(routes!(laser::crosshair))
        .routes(routes!(hand_eye::hand_eye))
        .routes(routes!(scale::scale))
        .routes(routes!(ops::healthz))
        .routes(routes!(ops::readyz))
        .routes(routes!(ops::metrics))
        .routes(routes!(measure::stream_route))
        .routes(routes!(measure::measure_one))
        .routes(routes!(sessions::recording))
        .routes(routes!(sessions::list))
        .routes(routes!(sessions::watch))
        .routes(routes!(images::image))
        .routes(routes!(welds::list))
        .routes(routes!(welds::get, welds::delete))
        .routes(routes!(welds::measurements))
        .routes(routes!(web::index))
}

/// The whole service: API routes, `/openapi.json`, `/docs`, problem+json fallbacks.
pub fn router(state: AppState) -> Router {
    let _ = error::BODY_LIMIT.set(state.limits.max_body_bytes);
    let (router, mut api) = api_router().split_for_parts();
    document_what_every_route_shares(&mut api);
    router
        .route_layer(axum::middleware::from_fn(ops::track))
        .merge(web::assets())
        .merge(SwaggerUi::new("/docs").url("/openapi.json", api))
        .fallback(error::not_found)
        .method_not_allowed_fallback(error::method_not_allowed)
        .layer(DefaultBodyLimit::max(state.limits.max_body_bytes))
        .layer(axum::middleware::from_fn(error::problem_for_rejections))
        .layer(axum::middleware::from_fn_with_state(
            state.streams.clone(),
            limits::draining,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.rate.clone(),
            limits::rate_per_token,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.tokens.clone(),
            auth::require,
        ))
        // Outside auth, so guessing tokens is throttled too.
        .layer(axum::middleware::from_fn_with_state(
            state.rate.clone(),
            limits::rate,
        ))
        // The path only: a WebSocket's `?token=` must never reach the logs.
        .layer(
            TraceLayer::new_for_http().make_span_with(|req: &axum::http::Request<_>| {
                let id = req
                    .headers()
                    .get("x-request-id")
                    .and_then(|v| v.to_str().ok())
                    .unwrap_or("");
                tracing::info_span!("request", method = %req.method(), path = %req.uri().path(), request_id = %id)
            })
            // A 5xx is logged where it is made (ApiError, at ERROR, but a draining replica's
            // 503s at INFO: a load balancer polls /readyz several times a second while one
            // drains); the layer's own ERROR line per failure would repeat it.
            .on_failure(()),
        )
        .layer(axum::middleware::from_fn(ops::request_id))
        .with_state(state)
}
