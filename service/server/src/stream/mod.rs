//! The measuring stream (`GET /v1/stream`, API.md "Stream"): one task per connection, start /
//! started, frames in, measurements out, stop / summary. Owns the session protocol and pacing.

mod bus;
pub mod frame;
mod pace;
mod pipeline;
pub mod watch;

pub use bus::Bus;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket};
use futures_util::{SinkExt, StreamExt};
use tokio::sync::mpsc;
use weldvision_api::{ClientMessage, MeasureRequest, ServerMessage};

use crate::debug::{Recording, Rerun};
use crate::telemetry::METRICS;
use crate::weld::recorder::{FrameSink, Recorder};
use frame::Incoming;
use weldvision_measure::measurer::Measurer;
use weldvision_store::{ModelStore, StoreError};
use weldvision_vision::decode::DecodeLimits;

/// Policy close code for a bad `start` (RFC 6455).
const POLICY: u16 = 1008;

/// What a session needs from the service.
#[derive(Clone)]
pub struct StreamContext {
    pub store: Arc<dyn ModelStore>,
    pub decode: DecodeLimits,
    pub rerun: Rerun,
    pub watchers: watch::Watchers,
    /// Frames per second one session may send (`--max-stream-fps`; 0: no limit).
    pub max_fps: f64,
    /// Where a `start` with a `record` keeps it.
    pub records: crate::weld::Records,
    /// Whether the caller's token may keep a weld record (`write` or `admin`, or auth off).
    pub may_record: bool,
}

/// Counts a session reports in its summary.
#[derive(Default)]
pub struct Counts {
    pub frames: AtomicU64,
    pub measured: AtomicU64,
    pub skipped: AtomicU64,
    pub errors: AtomicU64,
}

impl Counts {
    fn summary(&self, record: Option<weldvision_api::RecordSummary>) -> ServerMessage {
        ServerMessage::Summary {
            frames: self.frames.load(Ordering::Relaxed),
            measured: self.measured.load(Ordering::Relaxed),
            skipped: self.skipped.load(Ordering::Relaxed),
            errors: self.errors.load(Ordering::Relaxed),
            record,
        }
    }
}

/// What a session has open besides its measurer.
struct Opened {
    measurer: Measurer,
    recording: Option<Recording>,
    weld: Option<(Recorder, FrameSink)>,
}

fn text(msg: &ServerMessage) -> Message {
    Message::Text(Utf8Bytes::from(
        serde_json::to_string(msg).unwrap_or_default(),
    ))
}

async fn refuse(mut socket: WebSocket, reason: String) {
    tracing::info!(%reason, "stream start refused");
    // A close reason must fit in a control frame (123 bytes).
    let mut reason = reason;
    while reason.len() > 123 {
        reason.pop();
    }
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code: POLICY,
            reason: Utf8Bytes::from(reason),
        })))
        .await;
}

/// Reads the `start` message, pins the model revision and opens the session's recording and
/// weld record; `Err` is the close reason.
async fn start(
    socket: &mut WebSocket,
    ctx: &StreamContext,
    session_id: &str,
) -> Result<Opened, String> {
    let first = loop {
        match socket.recv().await {
            Some(Ok(Message::Text(t))) => break t,
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            Some(Ok(_)) => return Err("the first message must be a text start message".into()),
            _ => return Err("the connection closed before a start message".into()),
        }
    };
    let request: MeasureRequest = match serde_json::from_str::<ClientMessage>(&first) {
        Ok(ClientMessage::Start(r)) => r,
        Ok(ClientMessage::Stop) => return Err("stop before start".into()),
        Err(e) => return Err(format!("start is not valid: {e}")),
    };
    let id = request.model_id.clone().ok_or("start needs model_id")?;
    let model = ctx.store.get(&id, None).await.map_err(|e| e.to_string())?;
    let asked = request.rerun;
    let record = request.record.clone();
    if let Some(r) = &record {
        if !ctx.may_record {
            return Err("forbidden: keeping a weld record needs a write or admin token; start without \"record\" to measure only".into());
        }
        r.validate()?;
    }
    let measurer = Measurer::new(model, request).map_err(|e| crate::remedy::start_refusal(&e))?;
    // The record last: nothing is stored for a start that fails.
    let recording = ctx
        .rerun
        .open(session_id, asked)
        .map_err(|e| format!("{e}; start with \"rerun\": false to measure without it"))?;
    let weld = match &record {
        None => None,
        Some(r) => Some(
            Recorder::open(&ctx.records, r, &measurer.model, session_id)
                .await
                .map_err(|e| match e {
                    StoreError::WeldExists(_) => format!("weld_exists: {e}"),
                    StoreError::WeldRunning(_) => format!("weld_running: {e}"),
                    e => format!("record_failed: {e}"),
                })?,
        ),
    };
    Ok(Opened {
        measurer,
        recording,
        weld,
    })
}

/// Runs one stream session to its end.
pub async fn session(mut socket: WebSocket, ctx: StreamContext) {
    let session_id = crate::ids::new_id();
    let Opened {
        measurer,
        recording,
        weld,
    } = match start(&mut socket, &ctx, &session_id).await {
        Ok(m) => m,
        Err(reason) => return refuse(socket, reason).await,
    };
    let (recorder, frames_sink) = weld.unzip();
    let recorded = recording.as_ref().map(|r| r.saved());
    let mode = measurer.request().mode;
    let started = ServerMessage::Started {
        session_id: session_id.clone(),
        model_revision: measurer.model.revision,
    };
    // Listed (and watchable) before the client hears `started`.
    let feed = ctx.watchers.register(weldvision_api::SessionInfo {
        session_id: session_id.clone(),
        model_id: measurer.model.id.clone(),
        model_revision: measurer.model.revision,
        started_at: crate::ids::now_rfc3339(),
        frames: 0,
    });
    if socket.send(text(&started)).await.is_err() {
        if let Some(r) = recording {
            let _ = tokio::task::spawn_blocking(move || r.finish()).await;
        }
        drop(frames_sink);
        if let Some(r) = recorder {
            let _ = r.finish(false).await;
        }
        return;
    }
    METRICS.sessions.inc();
    METRICS.sessions_active.inc();
    tracing::info!(%session_id, model = %measurer.model.id, revision = measurer.model.revision, ?mode, ?recorded, "stream started");

    let counts = Arc::new(Counts::default());
    let (out_tx, mut out_rx) = mpsc::channel::<ServerMessage>(32);
    let (mut sink, mut source) = socket.split();
    let watchers = feed.messages();
    let writer = tokio::spawn(async move {
        // Answers waiting for a slow client, summed over sessions in `stream_outbox`.
        let mut queued = 0i64;
        while let Some(msg) = out_rx.recv().await {
            let now = out_rx.len() as i64;
            METRICS.stream_outbox.add(now - queued);
            queued = now;
            let sent = sink.send(text(&msg)).await;
            if watchers.receiver_count() > 0 {
                let _ = watchers.send(watch::WatchEvent::Message(Arc::new(msg)));
            }
            if sent.is_err() {
                METRICS.stream_outbox.sub(queued);
                return None;
            }
        }
        METRICS.stream_outbox.sub(queued);
        Some(sink)
    });
    let input = pipeline::start(
        measurer,
        recording,
        mode,
        ctx.decode,
        counts.clone(),
        out_tx.clone(),
        frames_sink,
    );

    let mut seq: u64 = 0;
    let mut stopped = false;
    let mut pacer = pace::Pacer::new(ctx.max_fps, Instant::now());
    while let Some(msg) = source.next().await {
        match msg {
            Ok(Message::Binary(bytes)) => {
                counts.frames.fetch_add(1, Ordering::Relaxed);
                METRICS.frames.inc();
                let arrived = Instant::now();
                if let Some(wait) = pacer.take(arrived) {
                    METRICS.paced_frames.inc();
                    tokio::time::sleep(wait).await;
                }
                let parsed = frame::split(&bytes);
                let this = match &parsed {
                    Ok((Some(h), _)) => h.seq.unwrap_or(seq),
                    _ => seq,
                };
                seq = this + 1;
                if let Ok((header, offset)) = &parsed {
                    // Watchers get image files only (raw gray8 is not something a viewer shows).
                    if header.as_ref().and_then(|h| h.raw.as_ref()).is_none() {
                        feed.frame(this, bytes.slice(*offset..));
                    }
                }
                if !input
                    .push(Incoming {
                        seq: this,
                        bytes,
                        parsed,
                        arrived,
                        in_flight: frame::InFlight::new(),
                    })
                    .await
                {
                    break;
                }
            }
            Ok(Message::Text(t)) => match serde_json::from_str::<ClientMessage>(&t) {
                Ok(ClientMessage::Stop) => {
                    stopped = true;
                    break;
                }
                Ok(ClientMessage::Start(_)) => {
                    let _ = out_tx
                        .send(error(
                            None,
                            "invalid_message",
                            "this stream has started already; send frames or stop".into(),
                        ))
                        .await;
                }
                Err(e) => {
                    let _ = out_tx
                        .send(error(
                            None,
                            "invalid_message",
                            format!("text messages must be {{\"type\":\"stop\"}}: {e}"),
                        ))
                        .await;
                }
            },
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(Message::Ping(_) | Message::Pong(_)) => {}
        }
    }
    // Let every frame already received be measured (and stored with the record), then report.
    input.close().await;
    let record = match recorder {
        None => None,
        Some(r) => {
            let id = r.weld_id().to_string();
            match r.finish(stopped).await {
                Ok(s) => Some(s),
                Err(e) => {
                    tracing::warn!(%session_id, weld_id = %id, error = %e, "weld record not judged");
                    let _ = out_tx
                        .send(error(
                            None,
                            "record_failed",
                            format!("weld record {id:?} could not be completed: {e}"),
                        ))
                        .await;
                    None
                }
            }
        }
    };
    if stopped {
        let _ = out_tx.send(counts.summary(record)).await;
    }
    drop(out_tx);
    if let Ok(Some(sink)) = writer.await {
        if let Ok(mut socket) = sink.reunite(source) {
            let _ = socket
                .send(Message::Close(Some(CloseFrame {
                    code: 1000,
                    reason: Utf8Bytes::from_static("stopped"),
                })))
                .await;
        }
    }
    drop(feed);
    METRICS.sessions_active.dec();
    tracing::info!(%session_id, frames = counts.frames.load(Ordering::Relaxed), measured = counts.measured.load(Ordering::Relaxed), stopped, "stream ended");
}

pub(crate) fn error(seq: Option<u64>, code: &str, message: String) -> ServerMessage {
    ServerMessage::Error {
        seq,
        code: code.to_string(),
        message,
    }
}
