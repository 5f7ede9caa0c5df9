//! A stream's weld-record writer: the measuring worker's end (frames judged live as they are
//! measured, and the stream's answers) and the writer task (frames into the store by group
//! commit: whatever is queued, up to `BATCH`, in one transaction at once; each answer sent to
//! the client only after the frames before it are committed, so an answered frame is a stored
//! one even if the process is killed; events and a decimated feed to MQTT), the judged record
//! at the end. Owns the batching and the hand-over; the rule is judge.rs'.

use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use weldvision_api::{
    FrameHeader, Measurement, Model, RecordRequest, RecordSummary, ServerMessage, Weld, WeldFrame,
    WeldStatus,
};

use super::{judge_stored, now_ms, timestamp, Records};
use crate::telemetry::METRICS;
use weldvision_measure::judge::{Change, Judge};
use weldvision_store::StoreError;

/// Frames stored in one transaction at most.
const BATCH: usize = 500;
/// How often frames the store refused are tried again (their answers have gone meanwhile: a
/// store outage does not stop the weld).
const FLUSH: Duration = Duration::from_millis(250);
/// How often a record without new frames says it is still being written.
const BEAT: Duration = Duration::from_secs(1);
/// Frames the worker may be ahead of the writer before it waits (a slow store slows a
/// lossless stream rather than losing frames).
const QUEUE: usize = 4096;
/// The MQTT live feed's most frequent message.
const LIVE_EVERY: Duration = Duration::from_millis(100);

/// What the measuring worker hands the writer.
// Nearly every item is a frame: the rare end marker's unused bytes cost nothing.
#[allow(clippy::large_enum_variant)]
enum Item {
    /// Where the stream's answers go (the first item).
    Answers(mpsc::Sender<ServerMessage>),
    /// A stored frame and the events it opened or closed.
    Frame(WeldFrame, Vec<Change>),
    /// An answer to the client, sent once every frame before it is stored.
    Answer(ServerMessage),
    /// The stream's last frame was measured: the events still open, closed.
    End(Vec<Change>),
}

/// The measuring worker's end: turns measurements into stored frames and judges them as they
/// come (the events go to the writer for MQTT, and back to the worker for Rerun).
pub struct FrameSink {
    tx: mpsc::Sender<Item>,
    judge: Judge,
    weld_id: String,
    min_confidence: f64,
}

impl FrameSink {
    pub fn weld_id(&self) -> &str {
        &self.weld_id
    }

    /// Hands a measured frame to the writer (blocking while the writer is `QUEUE` behind); the
    /// events it opened or closed, or `None` when the writer has ended.
    pub fn push_blocking(
        &mut self,
        m: &Measurement,
        header: Option<&FrameHeader>,
    ) -> Option<Vec<Change>> {
        let frame = super::frame_of(m, header, self.min_confidence);
        let changes = self.judge.push(&frame);
        METRICS.weld_lag_frames.inc();
        if self
            .tx
            .blocking_send(Item::Frame(frame, changes.clone()))
            .is_err()
        {
            METRICS.weld_lag_frames.dec();
            return None;
        }
        Some(changes)
    }

    /// From now on the stream's answers go through the writer, to `out` (call before the first
    /// frame).
    pub fn answers_to(&self, out: mpsc::Sender<ServerMessage>) {
        let _ = self.tx.try_send(Item::Answers(out));
    }

    /// Hands the writer an answer, which it sends once the frames before it are stored
    /// (blocking while the writer is `QUEUE` behind); the answer back when the writer has ended.
    pub fn answer_blocking(&mut self, msg: ServerMessage) -> Result<(), Option<ServerMessage>> {
        match self.tx.blocking_send(Item::Answer(msg)) {
            Ok(()) => Ok(()),
            Err(mpsc::error::SendError(Item::Answer(m))) => Err(Some(m)),
            Err(_) => Err(None),
        }
    }

    /// After the last frame: closes the events still open (returned, and sent to the writer).
    pub fn finish_blocking(self) -> Vec<Change> {
        let (_, closing) = self.judge.finish();
        let _ = self.tx.blocking_send(Item::End(closing.clone()));
        closing
    }
}

/// A record being written by one stream.
pub struct Recorder {
    weld: Weld,
    records: Records,
    task: JoinHandle<Result<(), StoreError>>,
}

impl Recorder {
    /// Opens the record of `request` for a stream on `model` (refused when it exists, unless
    /// `append`), and starts its writer.
    pub async fn open(
        records: &Records,
        request: &RecordRequest,
        model: &Model,
        session_id: &str,
    ) -> Result<(Self, FrameSink), StoreError> {
        let weld = Weld {
            weld_id: request.weld_id.clone(),
            part: request.part.clone(),
            model_id: model.id.clone(),
            model_revision: model.revision,
            session_id: session_id.to_string(),
            started_at: timestamp(),
            ended_at: None,
            status: WeldStatus::Running,
            frames: 0,
            measured: 0,
            doubtful: 0,
            tolerance: request.tolerance.clone(),
            min_frames: request.min_frames,
            min_confidence: request.min_confidence,
            stats: Default::default(),
            events: vec![],
            verdict: None,
        };
        let held = records
            .store
            .open_weld(&weld, request.append, now_ms())
            .await?;
        let (tx, rx) = mpsc::channel(QUEUE);
        let writer = Writer {
            records: records.clone(),
            weld_id: weld.weld_id.clone(),
            next: held,
            batch: Vec::with_capacity(BATCH),
            last_live: None,
            gone: false,
            out: None,
            pending: Vec::new(),
            failing: false,
        };
        let task = tokio::spawn(writer.run(rx));
        Ok((
            Self {
                weld,
                records: records.clone(),
                task,
            },
            FrameSink {
                tx,
                judge: Judge::new(request),
                weld_id: request.weld_id.clone(),
                min_confidence: request.min_confidence,
            },
        ))
    }

    pub fn weld_id(&self) -> &str {
        &self.weld.weld_id
    }

    /// After the last frame (every `FrameSink` dropped): waits for the writer to store
    /// everything, judges the record from the store (`done` after a stop, `interrupted` when the
    /// stream just ended), publishes the verdict; what the summary says of it.
    pub async fn finish(self, stopped: bool) -> Result<RecordSummary, StoreError> {
        let written = match self.task.await {
            Ok(r) => r,
            Err(e) => Err(StoreError::Database(format!(
                "the record's writer failed: {e}"
            ))),
        };
        let status = if stopped && written.is_ok() {
            WeldStatus::Done
        } else {
            WeldStatus::Interrupted
        };
        let mut weld = self.weld;
        weld.ended_at = Some(timestamp());
        let weld = judge_stored(self.records.store.as_ref(), weld, status).await?;
        written?;
        if let Some(m) = &self.records.mqtt {
            m.verdict(&weld);
        }
        tracing::info!(weld_id = %weld.weld_id, frames = weld.frames, events = weld.events.len(), verdict = ?weld.verdict, ?status, "weld record judged");
        Ok(RecordSummary {
            weld_id: weld.weld_id.clone(),
            verdict: weld.verdict.unwrap_or(weldvision_api::Verdict::Incomplete),
            events: weld.events.len(),
        })
    }
}

/// The writer task's state.
struct Writer {
    records: Records,
    weld_id: String,
    /// The stored number of the next frame.
    next: u64,
    batch: Vec<WeldFrame>,
    last_live: Option<Instant>,
    /// The record was deleted while it was written: frames are no longer kept.
    gone: bool,
    /// Where the stream's answers go.
    out: Option<mpsc::Sender<ServerMessage>>,
    /// Answers waiting for the frames before them to be stored.
    pending: Vec<ServerMessage>,
    /// The last write failed: frames wait for the next tick, answers go at once.
    failing: bool,
}

/// Frames held while the store refuses them before the writer stops taking more (and the
/// worker, then the client, waits).
const HOLD: usize = 20 * BATCH;

impl Writer {
    async fn run(mut self, mut rx: mpsc::Receiver<Item>) -> Result<(), StoreError> {
        let mut tick = tokio::time::interval(FLUSH);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut beat = Instant::now();
        loop {
            tokio::select! {
                item = rx.recv() => {
                    let Some(item) = item else { break };
                    self.take_item(item);
                    // Group commit: what else is queued joins this batch.
                    while self.batch.len() < BATCH {
                        match rx.try_recv() {
                            Ok(item) => self.take_item(item),
                            Err(_) => break,
                        }
                    }
                    if !self.batch.is_empty() && !self.failing {
                        self.failing = !self.flush().await;
                        beat = Instant::now();
                    }
                    if self.batch.is_empty() || self.failing {
                        self.release().await;
                    }
                    if self.failing && self.batch.len() >= HOLD {
                        tokio::time::sleep(FLUSH).await;
                    }
                }
                _ = tick.tick() => {
                    if !self.batch.is_empty() {
                        self.failing = !self.flush().await;
                        beat = Instant::now();
                        self.release().await;
                    } else if beat.elapsed() >= BEAT {
                        if let Err(e) = self.records.store.heartbeat(&self.weld_id, now_ms()).await {
                            tracing::warn!(weld_id = %self.weld_id, error = %e, "weld heartbeat not stored");
                        }
                        beat = Instant::now();
                    }
                }
            }
        }
        // The last frames: retried as long as the store refuses them (bounded, then reported).
        for attempt in 0..20 {
            if self.batch.is_empty() {
                break;
            }
            if !self.flush().await {
                tokio::time::sleep(Duration::from_millis(100 * (attempt + 1))).await;
            }
        }
        self.release().await;
        if self.batch.is_empty() {
            Ok(())
        } else {
            Err(StoreError::Database(format!(
                "{} frames of weld {:?} could not be stored",
                self.batch.len(),
                self.weld_id
            )))
        }
    }

    /// One item from the worker: a frame into the batch, an answer in line behind it.
    fn take_item(&mut self, item: Item) {
        match item {
            Item::Answers(out) => self.out = Some(out),
            Item::Frame(f, changes) => {
                METRICS.weld_lag_frames.dec();
                self.publish(&changes);
                self.take(f);
            }
            Item::Answer(msg) => self.pending.push(msg),
            Item::End(closing) => self.publish(&closing),
        }
    }

    /// Sends the answers waiting (their frames are stored, or the store is failing).
    async fn release(&mut self) {
        for msg in self.pending.drain(..) {
            if let Some(out) = &self.out {
                if out.send(msg).await.is_err() {
                    self.out = None;
                }
            }
        }
    }

    /// Events to MQTT at once.
    fn publish(&self, changes: &[Change]) {
        if let Some(m) = &self.records.mqtt {
            for c in changes {
                m.event(&self.weld_id, c);
            }
        }
    }

    /// A frame to the live feed (at most every `LIVE_EVERY`) and into the next batch.
    fn take(&mut self, f: WeldFrame) {
        if let Some(m) = &self.records.mqtt {
            if self.last_live.is_none_or(|t| t.elapsed() >= LIVE_EVERY) {
                self.last_live = Some(Instant::now());
                m.live(&self.weld_id, &f);
            }
        }
        self.batch.push(f);
    }

    /// Writes the batch; on failure it stays for the next attempt (false).
    async fn flush(&mut self) -> bool {
        if self.gone {
            self.batch.clear();
            return true;
        }
        let n = self.batch.len();
        match self
            .records
            .store
            .append_frames(&self.weld_id, self.next, &self.batch, now_ms())
            .await
        {
            Ok(()) => {
                self.next += n as u64;
                self.batch.clear();
                METRICS.weld_frames.inc_by(n as u64);
                true
            }
            Err(StoreError::WeldNotFound(_)) => {
                tracing::warn!(weld_id = %self.weld_id, "weld record deleted while it was written: its frames are no longer kept");
                self.gone = true;
                self.batch.clear();
                true
            }
            Err(e) => {
                METRICS.weld_write_errors.inc();
                tracing::warn!(weld_id = %self.weld_id, frames = n, error = %e, "weld frames not stored yet; retrying");
                false
            }
        }
    }
}
