//! Measuring routes: the stream's WebSocket upgrade and one-frame `/measure` for curl and MES
//! batch use. Owns request parsing; sessions are stream/'s, per-frame work measure.rs's.

use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{Multipart, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::Json;
use std::time::Instant;
use weldvision_api::{MeasureRequest, Measurement, Problem};

use super::error::{off_runtime, ApiError, ApiPath};
use super::AppState;
use crate::debug::stream::{frame_job, model_job, FrameRecord};
use crate::stream::{self, frame, StreamContext};
use weldvision_measure::measurer::Measurer;

/// The measuring stream (WebSocket; see API.md "Stream" for the protocol).
///
/// Send a text `start` (`{"type":"start","model_id":…,"measure":["width"],"width":{"seeds":[[u1,v1],[u2,v2]]},"mode":"lossless"}`),
/// then one binary message per frame (a bare PNG/JPEG/BMP/TIFF, or the `WVF1` envelope:
/// 4 magic bytes, a little-endian u32 header length, a JSON `FrameHeader`, the image or raw
/// gray8 pixels); every frame is answered by a `measurement` or an `error` text message.
/// `{"type":"stop"}` ends it with a `summary`. A bad `start` closes with 1008 and a reason.
/// A `start` with a `record` needs a `write` or `admin` token (a `read` token's is closed with
/// 1008 `forbidden: …`). The model revision is pinned at `start`. `lossless` slows a fast client by backpressure
/// (two frames are queued at most); `live` measures the newest frame and counts the skipped.
#[utoipa::path(get, path = "/v1/stream", tag = "measure", responses(
    (status = 101, description = "Switching to the WebSocket protocol"),
    (status = 400, description = "Not a WebSocket upgrade request", body = Problem, content_type = "application/problem+json"),
    (status = 429, description = "`too_many_streams`: the service runs as many sessions as it takes (`--max-streams`)", body = Problem, content_type = "application/problem+json"),
    (status = 503, description = "`draining`: the service is shutting down and takes no new streams (with `Retry-After`)", body = Problem, content_type = "application/problem+json"),
))]
pub async fn stream_route(
    State(state): State<AppState>,
    caller: Option<axum::Extension<super::auth::Caller>>,
    ws: WebSocketUpgrade,
) -> Response {
    let slot = match state.streams.acquire() {
        Ok(s) => s,
        Err(e) => return e.into_response(),
    };
    let ctx = StreamContext {
        store: state.store.clone(),
        decode: state.limits.decode,
        rerun: state.rerun.clone(),
        watchers: state.watchers.clone(),
        max_fps: state.limits.max_stream_fps,
        records: state.records.clone(),
        // Auth off: no caller is put in, and everyone may keep records.
        may_record: caller.is_none_or(|c| c.role >= super::auth::Role::Write),
    };
    ws.max_message_size(state.limits.max_frame_bytes)
        .max_frame_size(state.limits.max_frame_bytes)
        .on_upgrade(move |socket| async move {
            stream::session(socket, ctx).await;
            drop(slot);
        })
}

/// Measure one frame: the same result as a stream `measurement` (seq 0).
///
/// With `"rerun": true` in the request the frame's steps are recorded like a stream's and the
/// `Rerun-Recording` response header names the `.rrd`.
#[utoipa::path(
    post, path = "/v1/models/{id}/measure", tag = "measure",
    params(("id" = String, Path, description = "Model id")),
    request_body(content = weldvision_api::MeasureForm, content_type = "multipart/form-data"),
    responses(
        (status = 200, body = Measurement, headers(
            ("Rerun-Recording" = String, description = "With `\"rerun\": true`: where the frame's `.rrd` is, `/v1/sessions/{id}/recording`"),
        )),
        (status = 400, description = "`invalid_parameter`", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "`payload_too_large`, `image_too_large`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "`unsupported_image`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`corrupt_image`, `frame_size_mismatch`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn measure_one(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    mut form: Multipart,
) -> Result<Response, ApiError> {
    let arrived = Instant::now();
    let (mut image, mut request) = (None, None);
    while let Some(field) = form.next_field().await? {
        match field.name().unwrap_or_default() {
            "image" => image = Some(field.bytes().await?),
            "request" => request = Some(field.text().await?),
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown form field {other:?}; the fields are image and request"
                )))
            }
        }
    }
    let image = image
        .ok_or_else(|| ApiError::invalid("the image field is missing: add -F image=@frame.png"))?;
    let request: MeasureRequest = serde_json::from_str(request.as_deref().unwrap_or(r#"{"measure":["width"]}"#))
        .map_err(|e| ApiError::invalid(format!("the request field is not valid ({e}); send JSON like {{\"measure\":[\"width\"],\"width\":{{\"seeds\":[[u1,v1],[u2,v2]]}}}}")))?;
    if request.record.is_some() {
        return Err(ApiError::invalid(
            "record is for streams: a weld record keeps a stream's frames; leave it out of /measure, or measure over GET /v1/stream",
        ));
    }
    let model = state.store.get(&id, None).await?;
    let asked = request.rerun;
    let mut measurer = Measurer::new(model, request)
        .map_err(|e| ApiError::invalid(crate::remedy::start_refusal(&e)))?;
    let recording = state.rerun.open(&crate::ids::new_id(), asked)?;
    let recorded = recording
        .as_ref()
        .filter(|r| r.saved())
        .map(|r| r.id().to_string());
    let limits = state.limits.decode;
    let result = off_runtime("measuring", move || {
        let (header, offset) = frame::split(&image).map_err(frame_error)?;
        let grey = frame::decode(
            0,
            header.as_ref(),
            &image[offset..],
            measurer.model.image_size,
            &limits,
        )
        .map_err(frame_error)?;
        if recording.is_some() {
            measurer.trace_images(true);
        }
        let (m, trace) = measurer
            .measure(0, &grey, header.as_ref(), arrived)
            .map_err(ApiError::from)?;
        if let Some(rec) = recording {
            rec.send(model_job(measurer.model.clone()));
            rec.send(frame_job(FrameRecord {
                seq: 0,
                image: image.slice(offset..),
                grey: Some(grey),
                trace,
                measurement: m.clone(),
            }));
            rec.finish()?;
        }
        Ok::<_, ApiError>(m)
    })
    .await?;
    let mut response = Json(result?).into_response();
    super::form::recording_header(&mut response, recorded.as_deref());
    Ok(response)
}

fn frame_error(e: frame::FrameError) -> ApiError {
    let status = match e.code {
        "unsupported_image" => StatusCode::UNSUPPORTED_MEDIA_TYPE,
        "image_too_large" => StatusCode::PAYLOAD_TOO_LARGE,
        "invalid_envelope" => StatusCode::BAD_REQUEST,
        _ => StatusCode::UNPROCESSABLE_ENTITY,
    };
    ApiError::new(status, e.code, e.message)
}
