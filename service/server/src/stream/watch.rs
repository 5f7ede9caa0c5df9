//! Read-only watchers of running stream sessions (`GET /v1/sessions/{id}/watch`): the session's
//! frames and messages fanned out to any number of viewers, here or (through bus.rs) on another
//! replica. Owns the registry of this replica's running sessions; must never slow a session: a
//! viewer that falls behind misses messages, the session goes on.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use axum::body::Bytes;
use tokio::sync::{broadcast, oneshot};
use weldvision_api::{ServerMessage, SessionInfo};

use super::bus::Bus;

/// Messages a watcher may fall behind by before it starts missing some.
pub(super) const BACKLOG: usize = 64;

/// What a watcher receives.
#[derive(Debug, Clone)]
pub enum WatchEvent {
    /// An image file the session received (PNG, JPEG, BMP, TIFF as sent), with its seq.
    Frame { seq: u64, image: Bytes },
    /// A message the session sent its client (measurement, error, summary).
    Message(Arc<ServerMessage>),
}

struct Feed {
    info: SessionInfo,
    tx: broadcast::Sender<WatchEvent>,
}

/// The running sessions, by id: this replica's, and with a bus every replica's.
#[derive(Clone, Default)]
pub struct Watchers {
    local: Arc<Mutex<HashMap<String, Feed>>>,
    bus: Option<Bus>,
}

impl Watchers {
    /// Sessions of this replica and, with `bus`, of every replica on the shared store.
    pub fn with_bus(bus: Option<Bus>) -> Self {
        Self {
            local: Arc::default(),
            bus,
        }
    }

    /// Registers a session; it stays listed until the returned handle is dropped.
    pub fn register(&self, info: SessionInfo) -> SessionFeed {
        let (tx, _) = broadcast::channel(BACKLOG);
        let id = info.session_id.clone();
        if let Ok(mut map) = self.local.lock() {
            map.insert(
                id.clone(),
                Feed {
                    info: info.clone(),
                    tx: tx.clone(),
                },
            );
        }
        let ended = self.bus.as_ref().map(|bus| {
            let (done, ended) = oneshot::channel();
            bus.publish(self.clone(), info, ended);
            done
        });
        SessionFeed {
            watchers: self.clone(),
            id,
            tx,
            ended,
        }
    }

    /// The running sessions, oldest first: every replica's when there is a bus (this
    /// replica's own with their live frame counts).
    pub async fn list(&self) -> Vec<SessionInfo> {
        let mut all = self.list_local();
        if let Some(bus) = &self.bus {
            for s in bus.list().await {
                if !all.iter().any(|l| l.session_id == s.session_id) {
                    all.push(s);
                }
            }
            all.sort_by(|a, b| a.started_at.cmp(&b.started_at));
        }
        all
    }

    /// This replica's running sessions, oldest first.
    pub fn list_local(&self) -> Vec<SessionInfo> {
        let mut all: Vec<SessionInfo> = self
            .local
            .lock()
            .map(|m| m.values().map(|f| f.info.clone()).collect())
            .unwrap_or_default();
        all.sort_by(|a, b| a.started_at.cmp(&b.started_at));
        all
    }

    /// A receiver of a running session's events, here or on another replica; `None` when no
    /// such session runs.
    pub async fn subscribe(
        &self,
        id: &str,
    ) -> Option<(SessionInfo, broadcast::Receiver<WatchEvent>)> {
        if let Some(found) = self.subscribe_local(id) {
            return Some(found);
        }
        self.bus.as_ref()?.subscribe(id).await
    }

    /// Whether a session of that id runs here or on another replica.
    pub async fn is_running(&self, id: &str) -> bool {
        self.local.lock().is_ok_and(|m| m.contains_key(id))
            || match &self.bus {
                Some(bus) => bus.list().await.iter().any(|s| s.session_id == id),
                None => false,
            }
    }

    /// A receiver of one of this replica's sessions.
    pub fn subscribe_local(
        &self,
        id: &str,
    ) -> Option<(SessionInfo, broadcast::Receiver<WatchEvent>)> {
        let map = self.local.lock().ok()?;
        let feed = map.get(id)?;
        Some((feed.info.clone(), feed.tx.subscribe()))
    }

    /// Frames one of this replica's sessions has received so far.
    pub(super) fn frames(&self, id: &str) -> Option<u64> {
        self.local.lock().ok()?.get(id).map(|f| f.info.frames)
    }

    fn count_frame(&self, id: &str) {
        if let Ok(mut map) = self.local.lock() {
            if let Some(f) = map.get_mut(id) {
                f.info.frames += 1;
            }
        }
    }
}

/// A session's side of the feed; unregisters the session when dropped.
pub struct SessionFeed {
    watchers: Watchers,
    id: String,
    tx: broadcast::Sender<WatchEvent>,
    /// Tells the bus's publisher the session ended.
    ended: Option<oneshot::Sender<()>>,
}

impl SessionFeed {
    /// Offers a received frame's image to the watchers (free when nobody watches).
    pub fn frame(&self, seq: u64, image: Bytes) {
        self.watchers.count_frame(&self.id);
        if self.tx.receiver_count() > 0 {
            let _ = self.tx.send(WatchEvent::Frame { seq, image });
        }
    }

    /// A sender the session's writer uses to copy its messages to the watchers.
    pub fn messages(&self) -> broadcast::Sender<WatchEvent> {
        self.tx.clone()
    }
}

impl Drop for SessionFeed {
    fn drop(&mut self) {
        if let Ok(mut map) = self.watchers.local.lock() {
            map.remove(&self.id);
        }
        if let Some(done) = self.ended.take() {
            let _ = done.send(());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(id: &str, at: &str) -> SessionInfo {
        SessionInfo {
            session_id: id.into(),
            model_id: "m".into(),
            model_revision: 1,
            started_at: at.into(),
            frames: 0,
        }
    }

    #[test]
    fn sessions_are_listed_while_they_run_and_fan_out_to_every_watcher() {
        let w = Watchers::default();
        let a = w.register(info("a", "2026-01-01T00:00:02Z"));
        let b = w.register(info("b", "2026-01-01T00:00:01Z"));
        assert_eq!(
            w.list_local()
                .iter()
                .map(|s| s.session_id.as_str())
                .collect::<Vec<_>>(),
            ["b", "a"]
        );
        let (_, mut r1) = w.subscribe_local("a").unwrap();
        let (_, mut r2) = w.subscribe_local("a").unwrap();
        a.frame(7, Bytes::from_static(b"png"));
        for r in [&mut r1, &mut r2] {
            match r.try_recv().unwrap() {
                WatchEvent::Frame { seq, .. } => assert_eq!(seq, 7),
                other => panic!("{other:?}"),
            }
        }
        assert_eq!(w.list_local()[1].frames, 1);
        drop(a);
        assert!(w.subscribe_local("a").is_none());
        assert_eq!(w.list_local().len(), 1);
        drop(b);
        assert!(w.list_local().is_empty());
    }

    #[test]
    fn a_watcher_that_falls_behind_misses_messages_and_the_session_never_waits() {
        let w = Watchers::default();
        let s = w.register(info("s", "2026-01-01T00:00:00Z"));
        let (_, mut slow) = w.subscribe_local("s").unwrap();
        for i in 0..(BACKLOG as u64 + 10) {
            s.frame(i, Bytes::new());
        }
        assert!(matches!(
            slow.try_recv(),
            Err(broadcast::error::TryRecvError::Lagged(10))
        ));
    }
}
