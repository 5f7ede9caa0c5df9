//! Session routes: the running streams and a read-only watch of one, and a finished stream's or
//! calibration's Rerun recording. Owns the HTTP side only; sessions are stream/'s, recordings debug/'s.

use axum::body::Body;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::http::StatusCode;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use axum::Json;
use tokio::sync::broadcast::error::RecvError;
use tokio_util::io::ReaderStream;
use weldvision_api::{Problem, ServerMessage, SessionInfo};

use crate::debug::DebugError;
use crate::stream::watch::WatchEvent;

use super::error::{ApiError, ApiPath};
use super::AppState;

/// Download the Rerun recording of a session (open it with `rerun FILE.rrd`).
///
/// A stream started with `"rerun": true` (or any stream when the service records every
/// session) is recorded under its `session_id` from `started`; a calibration sent with
/// `rerun=true` names its recording in the `Rerun-Recording` response header. The file is
/// served once the session has ended; the oldest recordings are deleted beyond the number the
/// service keeps (`--rerun-keep`). With `--images-in-db` a finished recording is kept in the
/// database too, so any replica serves it.
#[utoipa::path(
    get, path = "/v1/sessions/{id}/recording", tag = "measure",
    params(("id" = String, Path, description = "Session id (from `started`, or the calibration's `Rerun-Recording` header)")),
    responses(
        (status = 200, description = "The recording, Rerun's `.rrd` format", content_type = "application/vnd.rerun.rrd", body = super::FileBytes),
        (status = 404, description = "`recording_not_found`: no such session recorded, or pruned", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`recording_in_progress`: the session is still running", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn recording(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Response, ApiError> {
    let (body, len) = match state.rerun.finished(&id) {
        Ok(path) => {
            let file = tokio::fs::File::open(&path)
                .await
                .map_err(|_| ApiError::from(DebugError::NotFound(id.clone(), 0)))?;
            let len = file.metadata().await.map(|m| m.len()).ok();
            (Body::from_stream(ReaderStream::new(file)), len)
        }
        // Not on this replica's disk: another replica's, from the database, or still running
        // there.
        Err(e @ DebugError::NotFound(..)) => {
            let stored = match state.rerun.archive() {
                Some(a) => a.get(&id).await?,
                None => None,
            };
            match stored {
                Some(bytes) => {
                    let len = bytes.len() as u64;
                    (Body::from(bytes), Some(len))
                }
                None if state.rerun.archive().is_some() && state.watchers.is_running(&id).await => {
                    return Err(DebugError::InProgress(id).into())
                }
                None => return Err(e.into()),
            }
        }
        Err(e) => return Err(e.into()),
    };
    let mut response = body.into_response();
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

/// The stream sessions running now (for choosing one to watch): on every replica that shares
/// this one's PostgreSQL, each with its frame count as of its last heartbeat (at most 1 s old);
/// with SQLite, this process's.
#[utoipa::path(
    get, path = "/v1/sessions", tag = "measure", operation_id = "list_sessions",
    responses((status = 200, description = "Running sessions, oldest first", body = Vec<SessionInfo>))
)]
pub async fn list(State(state): State<AppState>) -> Json<Vec<SessionInfo>> {
    Json(state.watchers.list().await)
}

/// Watch a running stream session, read-only (WebSocket), e.g. from a dashboard while another
/// client feeds the frames.
///
/// The watcher first gets `{"type":"watching","session":{…}}`, then, as the session goes: for
/// each frame that is an image file, a text `{"type":"frame","seq":N}` followed by one binary
/// message with the image as the feeding client sent it; and a copy of every message the
/// session sends its client (`measurement`, `error`, `summary`). Raw gray8 frames are not
/// forwarded. A watcher never slows the session: one that falls more than 64 messages behind
/// is told `{"type":"lagged","missed":N}` and goes on from the newest. Anything the watcher
/// sends is ignored; the socket closes (1000) when the session ends.
///
/// Any replica serves the watch of a session another replica runs (they share PostgreSQL):
/// its feed then comes over the database's LISTEN/NOTIFY, thinned to at most 10 frame images
/// and 50 measurements a second (errors and the summary always), and starts within about a
/// second; if that replica stops answering, the watcher gets an `error` `session_lost` and the
/// socket closes.
#[utoipa::path(
    get, path = "/v1/sessions/{id}/watch", tag = "measure",
    params(("id" = String, Path, description = "Session id (from `started`, or GET /v1/sessions)")),
    responses(
        (status = 101, description = "Switching to the WebSocket protocol"),
        (status = 400, description = "`bad_request`: not a WebSocket upgrade request", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`session_not_found`: no such session is running", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn watch(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ws: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let Some((info, rx)) = state.watchers.subscribe(&id).await else {
        return Err(ApiError::new(
            StatusCode::NOT_FOUND,
            "session_not_found",
            format!("no stream session {id:?} is running; GET /v1/sessions lists the running ones"),
        ));
    };
    Ok(ws.on_upgrade(move |socket| watching(socket, info, rx)))
}

async fn watching(
    mut socket: WebSocket,
    info: SessionInfo,
    mut rx: tokio::sync::broadcast::Receiver<WatchEvent>,
) {
    let hello = serde_json::json!({"type": "watching", "session": info}).to_string();
    if socket
        .send(Message::Text(Utf8Bytes::from(hello)))
        .await
        .is_err()
    {
        return;
    }
    loop {
        let event = tokio::select! {
            e = rx.recv() => e,
            incoming = socket.recv() => match incoming {
                Some(Ok(_)) => continue,
                _ => return,
            },
        };
        let sent = match event {
            Ok(WatchEvent::Frame { seq, image }) => {
                let head = serde_json::json!({"type": "frame", "seq": seq}).to_string();
                match socket.send(Message::Text(Utf8Bytes::from(head))).await {
                    Ok(()) => socket.send(Message::Binary(image)).await,
                    Err(e) => Err(e),
                }
            }
            Ok(WatchEvent::Message(msg)) => {
                let text = serde_json::to_string::<ServerMessage>(&msg).unwrap_or_default();
                socket.send(Message::Text(Utf8Bytes::from(text))).await
            }
            Err(RecvError::Lagged(missed)) => {
                let text = serde_json::json!({"type": "lagged", "missed": missed}).to_string();
                socket.send(Message::Text(Utf8Bytes::from(text))).await
            }
            Err(RecvError::Closed) => {
                let _ = socket
                    .send(Message::Close(Some(axum::extract::ws::CloseFrame {
                        code: 1000,
                        reason: Utf8Bytes::from_static("the session ended"),
                    })))
                    .await;
                return;
            }
        };
        if sent.is_err() {
            return;
        }
    }
}
