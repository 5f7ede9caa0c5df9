//! A session's frame pipeline off the async runtime: lossless (decode of the next frame overlaps
//! measuring this one, bounded queues push back on the client) or live (newest frame wins).

use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use weldvision_api::{ServerMessage, StreamMode};

use super::frame::{self, FrameError, Incoming};
use super::{error, Counts};
use crate::measure::Measurer;
use crate::telemetry::METRICS;
use crate::vision::decode::DecodeLimits;

/// Frames queued for decoding in lossless mode; beyond this the socket is not read.
const QUEUED_FRAMES: usize = 2;

struct Decoded {
    incoming: Incoming,
    frame: Result<opencv::core::Mat, FrameError>,
}

/// The newest frame waiting in live mode.
#[derive(Default)]
struct Slot {
    state: Mutex<(Option<Incoming>, bool)>,
    ready: Condvar,
}

enum Feed {
    Lossless(mpsc::Sender<Incoming>),
    Live(Arc<Slot>),
}

/// The reader's end of a pipeline.
pub struct Input {
    feed: Feed,
    counts: Arc<Counts>,
    workers: Vec<JoinHandle<()>>,
}

impl Input {
    /// Hands a frame on; in lossless mode waits while the queue is full. False when the
    /// pipeline has ended.
    pub async fn push(&self, incoming: Incoming) -> bool {
        match &self.feed {
            Feed::Lossless(tx) => tx.send(incoming).await.is_ok(),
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
            Feed::Lossless(tx) => drop(tx),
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

fn decode(incoming: Incoming, size: weldvision_api::ImageSize, limits: &DecodeLimits) -> Decoded {
    let t = Instant::now();
    let frame = match &incoming.parsed {
        Ok((header, offset)) => frame::decode(
            incoming.seq,
            header.as_ref(),
            &incoming.bytes[*offset..],
            size,
            limits,
        ),
        Err(e) => Err(e.clone()),
    };
    METRICS
        .stage_seconds
        .with_label_values(&["decode"])
        .observe(t.elapsed().as_secs_f64());
    Decoded { incoming, frame }
}

/// Measures a decoded frame and sends its answer; false when the client is gone.
fn answer(
    measurer: &mut Measurer,
    d: Decoded,
    counts: &Counts,
    out: &mpsc::Sender<ServerMessage>,
) -> bool {
    let seq = d.incoming.seq;
    let msg = match d.frame {
        Err(e) => {
            counts.errors.fetch_add(1, Ordering::Relaxed);
            METRICS.frame_errors.with_label_values(&[e.code]).inc();
            error(Some(seq), e.code, e.message)
        }
        Ok(gray) => {
            let t = Instant::now();
            let header = d
                .incoming
                .parsed
                .as_ref()
                .ok()
                .and_then(|(h, _)| h.as_ref());
            let result = measurer.measure(seq, &gray, header, d.incoming.arrived);
            METRICS
                .stage_seconds
                .with_label_values(&["measure"])
                .observe(t.elapsed().as_secs_f64());
            match result {
                Ok((m, _)) => {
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
    out.blocking_send(msg).is_ok()
}

/// Starts the workers of one session.
pub fn start(
    mut measurer: Measurer,
    mode: StreamMode,
    limits: DecodeLimits,
    counts: Arc<Counts>,
    out: mpsc::Sender<ServerMessage>,
) -> Input {
    let size = measurer.model.image_size;
    match mode {
        StreamMode::Lossless => {
            let (in_tx, mut in_rx) = mpsc::channel::<Incoming>(QUEUED_FRAMES);
            let (dec_tx, mut dec_rx) = mpsc::channel::<Decoded>(1);
            let decoder = tokio::task::spawn_blocking(move || {
                while let Some(incoming) = in_rx.blocking_recv() {
                    if dec_tx
                        .blocking_send(decode(incoming, size, &limits))
                        .is_err()
                    {
                        break;
                    }
                }
            });
            let c = counts.clone();
            let measuring = tokio::task::spawn_blocking(move || {
                while let Some(d) = dec_rx.blocking_recv() {
                    if !answer(&mut measurer, d, &c, &out) {
                        break;
                    }
                }
            });
            Input {
                feed: Feed::Lossless(in_tx),
                counts,
                workers: vec![decoder, measuring],
            }
        }
        StreamMode::Live => {
            let slot = Arc::new(Slot::default());
            let s = slot.clone();
            let c = counts.clone();
            let worker = tokio::task::spawn_blocking(move || loop {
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
                            Err(_) => return,
                        };
                    }
                };
                let Some(incoming) = next else { return };
                if !answer(&mut measurer, decode(incoming, size, &limits), &c, &out) {
                    return;
                }
            });
            Input {
                feed: Feed::Live(slot),
                counts,
                workers: vec![worker],
            }
        }
    }
}
