//! A session's frame pipeline off the async runtime: lossless (the next frames decode in parallel
//! while this one is measured, answered in order; a bounded queue pushes back on the client) or
//! live (newest frame wins). A JPEG is decoded only in the rows and columns its measurement read
//! of the frames before (again whole when that was not enough), into buffers reused frame to
//! frame.

use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use weldvision_api::{ServerMessage, StreamMode};

use super::frame::{self, FrameError, Incoming};
use super::{error, Counts};
use crate::debug::stream::{error_job, frame_job, model_job, weld_event_job, FrameRecord};
use crate::debug::Recording;
use crate::telemetry::METRICS;
use crate::weld::recorder::FrameSink;
use weldvision_measure::judge::Change;
use weldvision_measure::measurer::Measurer;
use weldvision_vision::decode::DecodeLimits;
use weldvision_vision::decode::ImageFormat;
use weldvision_vision::region::{DecodedPart, Region};
use weldvision_vision::VisionError;

/// Frames decoding (or decoded, waiting to be measured) at once in lossless mode, each on its
/// own blocking thread; beyond this the socket is not read. Three keep both cores busy with one
/// stream of large frames, whose decode costs several times their measuring.
const QUEUED_FRAMES: usize = 6;

struct Decoded {
    incoming: Incoming,
    frame: Result<opencv::core::Mat, FrameError>,
    /// What a partial decode holds (`None`: the whole frame).
    coverage: Option<DecodedPart>,
}

/// What a session's decoders and its measuring worker share: the region the measurement reads
/// (the decoders decode only that of a JPEG), and the frame buffers, reused frame to frame.
#[derive(Default)]
struct Shared {
    region: Mutex<Option<Arc<Region>>>,
    buffers: Mutex<Vec<opencv::core::Mat>>,
}

impl Shared {
    fn region(&self) -> Option<Arc<Region>> {
        self.region.lock().ok().and_then(|r| r.clone())
    }

    /// Publishes the measurement's region for the next frames (when it changed).
    fn set_region(&self, next: Option<Region>) {
        if let Ok(mut r) = self.region.lock() {
            if r.as_deref() != next.as_ref() {
                *r = next.map(Arc::new);
            }
        }
    }

    fn buffer(&self) -> opencv::core::Mat {
        self.buffers
            .lock()
            .ok()
            .and_then(|mut b| b.pop())
            .unwrap_or_default()
    }

    /// Takes a frame's buffer back for a later frame.
    fn give_back(&self, mat: opencv::core::Mat) {
        if let Ok(mut b) = self.buffers.lock() {
            if b.len() < QUEUED_FRAMES + 2 {
                b.push(mat);
            }
        }
    }
}

impl Decoded {
    /// The frame's envelope header, when it came in one.
    fn header(&self) -> Option<&weldvision_api::FrameHeader> {
        self.incoming
            .parsed
            .as_ref()
            .ok()
            .and_then(|(h, _)| h.as_ref())
    }
}

/// The newest frame waiting in live mode.
#[derive(Default)]
struct Slot {
    state: Mutex<(Option<Incoming>, bool)>,
    ready: Condvar,
}

/// A lossless frame on its way (its `seq` and where its decode, on a blocking thread, hands
/// the result).
type Pending = (u64, oneshot::Receiver<Decoded>);

enum Feed {
    Lossless {
        queue: mpsc::Sender<Pending>,
        size: weldvision_api::ImageSize,
        limits: DecodeLimits,
        shared: Arc<Shared>,
    },
    Live(Arc<Slot>),
}

/// The reader's end of a pipeline.
pub struct Input {
    feed: Feed,
    counts: Arc<Counts>,
    workers: Vec<JoinHandle<()>>,
}

impl Input {
    /// Hands a frame on; in lossless mode waits while the queue is full, then starts its
    /// decode (frames decode in parallel; the queue keeps their order). False when the pipeline
    /// has ended.
    pub async fn push(&self, incoming: Incoming) -> bool {
        match &self.feed {
            Feed::Lossless {
                queue,
                size,
                limits,
                shared,
            } => {
                let Ok(permit) = queue.reserve().await else {
                    return false;
                };
                let (tx, rx) = oneshot::channel();
                let (seq, size, limits, shared) = (incoming.seq, *size, *limits, shared.clone());
                tokio::task::spawn_blocking(move || {
                    // The measuring worker may have ended (client gone): nothing to hand on.
                    let _ = tx.send(decode(incoming, size, &limits, &shared));
                });
                permit.send((seq, rx));
                true
            }
            Feed::Live(slot) => {
                let Ok(mut state) = slot.state.lock() else {
                    return false;
                };
                if state.0.replace(incoming).is_some() {
                    self.counts.skipped.fetch_add(1, Ordering::Relaxed);
                    METRICS.skipped_frames.inc();
                }
                slot.ready.notify_one();
                true
            }
        }
    }

    /// No more frames: waits until every frame handed on has been answered.
    pub async fn close(self) {
        match self.feed {
            Feed::Lossless { queue, .. } => drop(queue),
            Feed::Live(slot) => {
                if let Ok(mut state) = slot.state.lock() {
                    state.1 = true;
                }
                slot.ready.notify_all();
            }
        }
        for w in self.workers {
            let _ = w.await;
        }
    }
}

/// Decodes a frame into a reused buffer: of a JPEG only the region the measurement reads, when
/// it has published one.
fn decode(
    incoming: Incoming,
    size: weldvision_api::ImageSize,
    limits: &DecodeLimits,
    shared: &Shared,
) -> Decoded {
    let t = Instant::now();
    let region = shared.region();
    let mut mat = shared.buffer();
    let (frame, coverage) =
        match decode_payload(&incoming, size, limits, region.as_deref(), &mut mat) {
            Ok(coverage) => (Ok(mat), coverage),
            Err(e) => (Err(e), None),
        };
    METRICS
        .stage_seconds
        .with_label_values(&["decode"])
        .observe(t.elapsed().as_secs_f64());
    if frame.is_ok() {
        let kind = if coverage.is_some() {
            "partial"
        } else {
            "whole"
        };
        METRICS.decodes.with_label_values(&[kind]).inc();
    }
    Decoded {
        incoming,
        frame,
        coverage,
    }
}

/// The frame's payload into `mat` (a JPEG only in `region`), or why its envelope is bad.
fn decode_payload(
    incoming: &Incoming,
    size: weldvision_api::ImageSize,
    limits: &DecodeLimits,
    region: Option<&Region>,
    mat: &mut opencv::core::Mat,
) -> Result<Option<DecodedPart>, FrameError> {
    let (header, offset) = incoming.parsed.as_ref().map_err(Clone::clone)?;
    frame::decode_into(
        incoming.seq,
        header.as_ref(),
        &incoming.bytes[*offset..],
        size,
        limits,
        region,
        mat,
    )
}

/// Decodes a partly decoded frame again, whole (its measurement needed more of it).
fn decode_whole(d: &mut Decoded, size: weldvision_api::ImageSize, limits: &DecodeLimits) {
    let t = Instant::now();
    if let Ok(mat) = d.frame.as_mut() {
        if let Err(e) = decode_payload(&d.incoming, size, limits, None, mat) {
            d.frame = Err(e);
        }
    }
    d.coverage = None;
    METRICS
        .stage_seconds
        .with_label_values(&["decode"])
        .observe(t.elapsed().as_secs_f64());
    METRICS.decodes.with_label_values(&["redone"]).inc();
}

/// What a session's measuring worker owns.
struct Worker {
    measurer: Measurer,
    recording: Option<Recording>,
    /// Lossless sessions record every frame (the recording's queue pushes back like the
    /// frame queue); live ones drop frames the recording thread is too busy for.
    lossless: bool,
    counts: Arc<Counts>,
    out: mpsc::Sender<ServerMessage>,
    /// The weld record's writer, when the session keeps one.
    weld: Option<FrameSink>,
    /// The latest frame answered.
    last_seq: u64,
    /// The region and buffers shared with the decoders.
    shared: Arc<Shared>,
    size: weldvision_api::ImageSize,
    limits: DecodeLimits,
}

impl Worker {
    /// Measures a decoded frame, sends its answer, then hands the frame to the recording (after
    /// the answer, so Rerun never delays it); false when the client is gone.
    fn answer(&mut self, mut d: Decoded) -> bool {
        let seq = d.incoming.seq;
        let (msg, trace) = self.measure(&mut d);
        self.last_seq = seq;
        let changes = self.keep_weld_frame(&d, &msg);
        if let (Some(rec), Some(sink)) = (&self.recording, &self.weld) {
            for c in &changes {
                self.record(rec, weld_event_job(seq, sink.weld_id().to_string(), c));
            }
        }
        let record = self.recording.is_some().then(|| match &msg {
            ServerMessage::Measurement(m) => Some((**m).clone()),
            _ => None,
        });
        let failure = match &msg {
            ServerMessage::Error { code, message, .. } => Some((code.clone(), message.clone())),
            _ => None,
        };
        let sent = self.send(msg);
        if let (Some(rec), Some(record)) = (&self.recording, record) {
            match (record, failure) {
                (Some(measurement), _) => {
                    let image = match &d.incoming.parsed {
                        Ok((_, offset)) => d.incoming.bytes.slice(*offset..),
                        Err(_) => d.incoming.bytes.clone(),
                    };
                    let encoded = matches!(
                        ImageFormat::sniff(&image),
                        Some(ImageFormat::Png | ImageFormat::Jpeg)
                    );
                    let job = frame_job(FrameRecord {
                        seq,
                        // A copy: the frame's buffer goes back to the decoders.
                        grey: if encoded {
                            None
                        } else {
                            d.frame
                                .as_ref()
                                .ok()
                                .and_then(|m| opencv::prelude::MatTraitConst::try_clone(m).ok())
                        },
                        image,
                        trace: trace.unwrap_or_default(),
                        measurement,
                    });
                    self.record(rec, job);
                }
                (None, Some((code, message))) => self.record(rec, error_job(seq, code, message)),
                (None, None) => {}
            }
        }
        if let Ok(mat) = d.frame {
            self.shared.give_back(mat);
        }
        sent
    }

    /// Measures a decoded frame (a partly decoded one again whole when its measurement needs
    /// more of it), then publishes the region the next frames need.
    fn measure(
        &mut self,
        d: &mut Decoded,
    ) -> (
        ServerMessage,
        Option<weldvision_measure::measurer::FrameTrace>,
    ) {
        let answered = match answer(&mut self.measurer, d, &self.counts) {
            Some(a) => a,
            None => {
                decode_whole(d, self.size, &self.limits);
                // A whole frame is never refused for being partial.
                answer(&mut self.measurer, d, &self.counts).unwrap_or_else(|| {
                    (
                        error(
                            Some(d.incoming.seq),
                            "internal",
                            "the frame could not be measured whole; the stream goes on".into(),
                        ),
                        None,
                    )
                })
            }
        };
        self.shared.set_region(self.measurer.region());
        answered
    }

    /// Hands a measured frame to the weld record (when the session keeps one): the events it
    /// opened or closed.
    fn keep_weld_frame(&mut self, d: &Decoded, msg: &ServerMessage) -> Vec<Change> {
        let (Some(sink), ServerMessage::Measurement(m)) = (self.weld.as_mut(), msg) else {
            return Vec::new();
        };
        sink.push_blocking(m, d.header()).unwrap_or_else(|| {
            // The writer ended (its task failed): the stream goes on without the record.
            self.weld = None;
            Vec::new()
        })
    }

    /// Sends an answer: with a weld record through its writer, which lets it go once the
    /// frames before it are stored (an answered frame is a stored frame, also when the process
    /// is killed next); otherwise at once. False when the client is gone.
    fn send(&mut self, msg: ServerMessage) -> bool {
        let Some(sink) = self.weld.as_mut() else {
            return self.out.blocking_send(msg).is_ok();
        };
        match sink.answer_blocking(msg) {
            Ok(()) => true,
            // The writer ended (its task failed): the stream goes on without the record.
            Err(msg) => {
                self.weld = None;
                msg.is_none_or(|m| self.out.blocking_send(m).is_ok())
            }
        }
    }

    /// Answers a frame whose decode ended without a result; false when the client is gone.
    fn decode_lost(&mut self, seq: u64) -> bool {
        self.counts.errors.fetch_add(1, Ordering::Relaxed);
        METRICS.frame_errors.with_label_values(&["internal"]).inc();
        let msg = error(
            Some(seq),
            "internal",
            "the frame's decode failed inside the service; the stream goes on".into(),
        );
        self.send(msg)
    }

    fn record(&self, rec: &Recording, job: crate::debug::Job) {
        if self.lossless {
            rec.send(job);
        } else {
            rec.offer(job);
        }
    }

    /// Closes the weld record's open events (at the last frame, on the timeline too) and the
    /// recording (waits for it to be written), and says what it lost.
    fn finish(self) {
        if let Some(sink) = self.weld {
            let id = sink.weld_id().to_string();
            for c in &sink.finish_blocking() {
                if let Some(rec) = &self.recording {
                    rec.send(weld_event_job(self.last_seq, id.clone(), c));
                }
            }
        }
        if let Some(rec) = self.recording {
            let (id, dropped) = (rec.id().to_string(), rec.dropped());
            match rec.finish() {
                Ok(path) => {
                    tracing::info!(session_id = %id, dropped, saved = ?path, "recording finished")
                }
                Err(e) => tracing::warn!(session_id = %id, error = %e, "recording not finished"),
            }
        }
    }
}

/// Measures a decoded frame: its answer and, when measured, what a debug view draws of it;
/// `None`, nothing counted, when a partly decoded frame is not enough (decode it whole).
fn answer(
    measurer: &mut Measurer,
    d: &Decoded,
    counts: &Counts,
) -> Option<(
    ServerMessage,
    Option<weldvision_measure::measurer::FrameTrace>,
)> {
    let seq = d.incoming.seq;
    let mut trace = None;
    let msg = match &d.frame {
        Err(e) => {
            counts.errors.fetch_add(1, Ordering::Relaxed);
            METRICS.frame_errors.with_label_values(&[e.code]).inc();
            error(Some(seq), e.code, e.message.clone())
        }
        Ok(grey) => {
            let t = Instant::now();
            let result = measurer.measure_covered(
                seq,
                grey,
                d.coverage.as_ref(),
                d.header(),
                d.incoming.arrived,
            );
            METRICS
                .stage_seconds
                .with_label_values(&["measure"])
                .observe(t.elapsed().as_secs_f64());
            match result {
                Err(VisionError::PartialFrame) if d.coverage.is_some() => return None,
                Ok((m, t)) => {
                    trace = Some(t);
                    counts.measured.fetch_add(1, Ordering::Relaxed);
                    METRICS
                        .stage_seconds
                        .with_label_values(&["total"])
                        .observe(m.latency_ms / 1e3);
                    ServerMessage::Measurement(Box::new(m))
                }
                Err(e) => {
                    counts.errors.fetch_add(1, Ordering::Relaxed);
                    METRICS
                        .frame_errors
                        .with_label_values(&["measurement_failed"])
                        .inc();
                    error(Some(seq), "measurement_failed", e.to_string())
                }
            }
        }
    };
    Some((msg, trace))
}

/// Starts the workers of one session; with a recording, every step of every frame is logged.
pub fn start(
    mut measurer: Measurer,
    recording: Option<Recording>,
    mode: StreamMode,
    limits: DecodeLimits,
    counts: Arc<Counts>,
    out: mpsc::Sender<ServerMessage>,
    weld: Option<FrameSink>,
) -> Input {
    let size = measurer.model.image_size;
    if let Some(sink) = &weld {
        sink.answers_to(out.clone());
    }
    if let Some(rec) = &recording {
        measurer.trace_images(true);
        rec.send(model_job(measurer.model.clone()));
    }
    let mut worker = Worker {
        measurer,
        recording,
        lossless: mode == StreamMode::Lossless,
        counts: counts.clone(),
        out,
        weld,
        last_seq: 0,
        shared: Arc::new(Shared::default()),
        size,
        limits,
    };
    match mode {
        StreamMode::Lossless => {
            let (queue, mut pending) = mpsc::channel::<Pending>(QUEUED_FRAMES);
            let shared = worker.shared.clone();
            let measuring = tokio::task::spawn_blocking(move || {
                while let Some((seq, rx)) = pending.blocking_recv() {
                    let sent = match rx.blocking_recv() {
                        Ok(d) => worker.answer(d),
                        // Only if the decode's thread panicked: the frame is answered with an
                        // error and the stream goes on.
                        Err(_) => worker.decode_lost(seq),
                    };
                    if !sent {
                        break;
                    }
                }
                worker.finish();
            });
            Input {
                feed: Feed::Lossless {
                    queue,
                    size,
                    limits,
                    shared,
                },
                counts,
                workers: vec![measuring],
            }
        }
        StreamMode::Live => {
            let slot = Arc::new(Slot::default());
            let s = slot.clone();
            let measuring = tokio::task::spawn_blocking(move || loop {
                let next = {
                    let Ok(mut state) = s.state.lock() else {
                        return;
                    };
                    loop {
                        if let Some(f) = state.0.take() {
                            break Some(f);
                        }
                        if state.1 {
                            break None;
                        }
                        state = match s.ready.wait(state) {
                            Ok(g) => g,
                            Err(_) => break None,
                        };
                    }
                };
                let Some(incoming) = next else {
                    return worker.finish();
                };
                let decoded = decode(incoming, size, &limits, &worker.shared);
                if !worker.answer(decoded) {
                    return worker.finish();
                }
            });
            Input {
                feed: Feed::Live(slot),
                counts,
                workers: vec![measuring],
            }
        }
    }
}
