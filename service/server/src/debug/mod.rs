//! The Rerun sink: where recordings go (an `.rrd` per session under the data dir, a running viewer
//! given by `--rerun-url`), their worker thread, lifecycle and retention. Measures nothing.
//!
//! A [`Recording`] owns one `RecordingStream` on its own thread: callers hand it logging jobs
//! through a bounded queue, so Rerun's work overlaps measuring and memory stays bounded. `send`
//! waits while the queue is full (lossless streams, calibrations); `offer` drops and counts
//! (live streams: a slow disk or viewer never stalls them). `finish` drains the queue, closes the
//! file and renames `<id>.rrd.part` to `<id>.rrd`, which `GET /v1/sessions/{id}/recording` serves.

mod archive;
pub mod calibration;
mod draw;
pub mod hand_eye;
pub mod light_plane;
pub mod stream;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::Arc;
use std::thread::JoinHandle;

use rerun::external::re_uri::RedapUri;
use rerun::sink::{FileSink, GrpcSink, LogSink};
use rerun::{RecordingStream, RecordingStreamBuilder, RecordingStreamError};

use crate::telemetry::METRICS;
pub use archive::Archive;

/// Logging jobs waiting for the recording thread; beyond this, frames are dropped.
const QUEUED_JOBS: usize = 16;

#[derive(Debug, thiserror::Error)]
pub enum DebugError {
    #[error("{0}")]
    Invalid(String),
    #[error("no recording of session {0:?}: start a stream with \"rerun\": true (or a calibration with -F rerun=true); old recordings are pruned beyond the newest {1}")]
    NotFound(String, usize),
    #[error("session {0:?} is still recording; stop the stream first, then fetch its recording")]
    InProgress(String),
    #[error("the recording could not be written: {0}")]
    Io(#[from] std::io::Error),
    #[error("Rerun refused the recording: {0}")]
    Rerun(#[from] RecordingStreamError),
}

/// Where recordings go: set once at start from the command line.
#[derive(Debug, Clone)]
pub struct RerunConfig {
    /// Folder of the `.rrd` files.
    pub dir: PathBuf,
    /// A running viewer every session and calibration is streamed to, e.g.
    /// `rerun+http://127.0.0.1:9876/proxy`.
    pub url: Option<String>,
    /// Record every session to a file, asked for or not.
    pub record_all: bool,
    /// Finished recordings kept; the oldest beyond this are deleted.
    pub keep: usize,
}

/// The service's Rerun sink, shared by every request.
#[derive(Debug, Clone)]
pub struct Rerun {
    cfg: Arc<RerunConfig>,
    /// Where finished recordings are copied for the other replicas.
    archive: Option<Archive>,
}

/// A recording id is a session id: letters, digits, `-` and `_` only (it names a file).
fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id.len() <= 64
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

impl Rerun {
    /// Checks the viewer URL and creates the folder.
    pub fn new(cfg: RerunConfig) -> Result<Self, DebugError> {
        if let Some(url) = &cfg.url {
            match url.parse::<RedapUri>() {
                Ok(RedapUri::Proxy(_)) => {}
                _ => {
                    return Err(DebugError::Invalid(format!(
                        "--rerun-url {url:?} is not a viewer's proxy address; give one like rerun+http://127.0.0.1:9876/proxy"
                    )))
                }
            }
        }
        std::fs::create_dir_all(&cfg.dir)?;
        Ok(Self {
            cfg: Arc::new(cfg),
            archive: None,
        })
    }

    /// Copies every finished recording to `archive` too, for the other replicas.
    pub fn with_archive(mut self, archive: Archive) -> Self {
        self.archive = Some(archive);
        self
    }

    /// The copies of finished recordings in the shared database, when there are any.
    pub fn archive(&self) -> Option<&Archive> {
        self.archive.as_ref()
    }

    /// A recording for session `id` when one is wanted: to a file when `asked` (or every session
    /// is recorded), to the viewer when the service has one. `None` when neither.
    pub fn open(&self, id: &str, asked: bool) -> Result<Option<Recording>, DebugError> {
        if !valid_id(id) {
            return Err(DebugError::Invalid(format!(
                "{id:?} cannot name a recording"
            )));
        }
        let to_file = asked || self.cfg.record_all;
        let mut sinks: Vec<Box<dyn LogSink>> = Vec::new();
        let part = to_file.then(|| self.cfg.dir.join(format!("{id}.rrd.part")));
        if let Some(p) = &part {
            sinks.push(Box::new(
                FileSink::new(p).map_err(|e| DebugError::Io(std::io::Error::other(e)))?,
            ));
        }
        if let Some(url) = &self.cfg.url {
            if let Ok(RedapUri::Proxy(uri)) = url.parse::<RedapUri>() {
                sinks.push(Box::new(GrpcSink::new(uri)));
            }
        }
        if sinks.is_empty() {
            return Ok(None);
        }
        let rec = RecordingStreamBuilder::new("weldvision")
            .recording_id(id)
            .set_sinks(sinks)?;
        Ok(Some(Recording::spawn(
            rec,
            id.to_string(),
            part,
            self.cfg.clone(),
            self.archive.clone(),
        )?))
    }

    /// The finished `.rrd` of session `id`.
    pub fn finished(&self, id: &str) -> Result<PathBuf, DebugError> {
        if !valid_id(id) {
            return Err(DebugError::NotFound(id.to_string(), self.cfg.keep));
        }
        let done = self.cfg.dir.join(format!("{id}.rrd"));
        if done.is_file() {
            return Ok(done);
        }
        if self.cfg.dir.join(format!("{id}.rrd.part")).is_file() {
            return Err(DebugError::InProgress(id.to_string()));
        }
        Err(DebugError::NotFound(id.to_string(), self.cfg.keep))
    }
}

/// One logging job, run on the recording's thread.
pub type Job = Box<dyn FnOnce(&RecordingStream) -> Result<(), RecordingStreamError> + Send>;

/// One session's recording and the thread that writes it.
pub struct Recording {
    id: String,
    tx: Option<SyncSender<Job>>,
    worker: Option<JoinHandle<()>>,
    part: Option<PathBuf>,
    cfg: Arc<RerunConfig>,
    archive: Option<Archive>,
    dropped: Arc<AtomicU64>,
}

impl Recording {
    fn spawn(
        rec: RecordingStream,
        id: String,
        part: Option<PathBuf>,
        cfg: Arc<RerunConfig>,
        archive: Option<Archive>,
    ) -> Result<Self, DebugError> {
        let (tx, rx) = sync_channel::<Job>(QUEUED_JOBS);
        let name = format!("rerun-{}", &id[..id.len().min(8)]);
        let worker = std::thread::Builder::new().name(name).spawn(move || {
            let mut failed = false;
            while let Ok(job) = rx.recv() {
                let t = std::time::Instant::now();
                if let Err(e) = job(&rec) {
                    if !failed {
                        tracing::warn!(error = %e, "rerun logging failed; later failures of this recording are not reported");
                    }
                    failed = true;
                }
                METRICS
                    .stage_seconds
                    .with_label_values(&["rerun"])
                    .observe(t.elapsed().as_secs_f64());
            }
            if let Err(e) = rec.flush_blocking() {
                tracing::warn!(error = %e, "rerun flush failed");
            }
            // Dropping the last handle writes the file's footer and joins Rerun's threads.
            drop(rec);
        })?;
        METRICS.recordings.inc();
        Ok(Self {
            id,
            tx: Some(tx),
            worker: Some(worker),
            part,
            cfg,
            archive,
            dropped: Arc::new(AtomicU64::new(0)),
        })
    }

    pub fn id(&self) -> &str {
        &self.id
    }

    /// True when this recording goes to a file (downloadable once finished).
    pub fn saved(&self) -> bool {
        self.part.is_some()
    }

    /// Frames dropped because the recording thread was behind.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Queues a job that must be logged (waits while the queue is full).
    pub fn send(&self, job: Job) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(job);
        }
    }

    /// Queues a job that may be dropped when the recording thread is behind; false if dropped.
    pub fn offer(&self, job: Job) -> bool {
        let Some(tx) = &self.tx else { return false };
        match tx.try_send(job) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                METRICS.rerun_dropped.inc();
                false
            }
        }
    }

    /// Logs everything queued, closes the file and makes it downloadable (blocking: call it
    /// off the async runtime). Also prunes the oldest recordings beyond the configured count.
    pub fn finish(mut self) -> Result<Option<PathBuf>, DebugError> {
        self.close()
    }

    fn close(&mut self) -> Result<Option<PathBuf>, DebugError> {
        drop(self.tx.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
        let Some(part) = self.part.take() else {
            return Ok(None);
        };
        let done = part.with_extension("");
        std::fs::rename(&part, &done)?;
        prune(&self.cfg.dir, self.cfg.keep);
        if let Some(a) = &self.archive {
            a.offer(&self.id, done.clone());
        }
        Ok(Some(done))
    }
}

impl Drop for Recording {
    fn drop(&mut self) {
        if self.tx.is_some() {
            if let Err(e) = self.close() {
                tracing::warn!(id = %self.id, error = %e, "recording not finished");
            }
        }
    }
}

/// Deletes the oldest finished recordings beyond `keep`.
fn prune(dir: &Path, keep: usize) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut done: Vec<(std::time::SystemTime, PathBuf)> = entries
        .filter_map(Result::ok)
        .filter(|e| e.path().extension().is_some_and(|x| x == "rrd"))
        .filter_map(|e| Some((e.metadata().ok()?.modified().ok()?, e.path())))
        .collect();
    if done.len() <= keep {
        return;
    }
    done.sort();
    let excess = done.len() - keep;
    for (_, path) in done.into_iter().take(excess) {
        if let Err(e) = std::fs::remove_file(&path) {
            tracing::warn!(path = %path.display(), error = %e, "old recording not deleted");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(dir: &Path, keep: usize) -> RerunConfig {
        RerunConfig {
            dir: dir.to_path_buf(),
            url: None,
            record_all: false,
            keep,
        }
    }

    #[test]
    fn a_recording_is_a_part_file_until_finished_then_served() {
        let dir = tempfile::tempdir().unwrap();
        let rerun = Rerun::new(config(dir.path(), 10)).unwrap();
        assert!(rerun.open("abc", false).unwrap().is_none());
        let rec = rerun.open("abc", true).unwrap().unwrap();
        rec.send(Box::new(|r| r.log("x", &rerun::Scalars::new([1.0]))));
        assert!(matches!(
            rerun.finished("abc"),
            Err(DebugError::InProgress(_))
        ));
        let path = rec.finish().unwrap().unwrap();
        assert_eq!(rerun.finished("abc").unwrap(), path);
        assert!(std::fs::metadata(&path).unwrap().len() > 0);
        assert!(matches!(
            rerun.finished("zzz"),
            Err(DebugError::NotFound(..))
        ));
        assert!(matches!(
            rerun.finished("../x"),
            Err(DebugError::NotFound(..))
        ));
        assert!(rerun.open("../x", true).is_err());
    }

    #[test]
    fn the_oldest_recordings_beyond_the_limit_are_deleted() {
        let dir = tempfile::tempdir().unwrap();
        let rerun = Rerun::new(config(dir.path(), 2)).unwrap();
        for id in ["a", "b", "c"] {
            rerun.open(id, true).unwrap().unwrap().finish().unwrap();
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        assert!(rerun.finished("a").is_err());
        assert!(rerun.finished("b").is_ok() && rerun.finished("c").is_ok());
    }

    #[test]
    fn a_viewer_url_must_be_a_proxy_address() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = config(dir.path(), 2);
        cfg.url = Some("http://example".into());
        assert!(Rerun::new(cfg.clone()).is_err());
        cfg.url = Some("rerun+http://127.0.0.1:9876/proxy".into());
        assert!(Rerun::new(cfg).is_ok());
    }
}
