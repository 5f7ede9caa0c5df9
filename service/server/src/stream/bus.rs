//! The live feed across replicas, over the PostgreSQL every replica shares (LISTEN/NOTIFY):
//! each local session's row and heartbeat, its frames and messages published while a watcher on
//! another replica holds a lease on it, and the other replicas' sessions fed to local watchers.
//! Owns the notification format and the rates; the SQL is store/live.rs, the local fan-out
//! watch.rs. Never slows a session: it reads the session's feed as one more watcher would.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::body::Bytes;
use tokio::sync::broadcast::error::{RecvError, TryRecvError};
use tokio::sync::{broadcast, oneshot};
use weldvision_api::{ServerMessage, SessionInfo};
use weldvision_store::{LiveListener, SqlStore, LIVE_MAX_INLINE};

use super::watch::{WatchEvent, Watchers, BACKLOG};
use crate::weld::now_ms;

/// How often a session's replica writes its heartbeat (and reads whether it is watched).
const BEAT: Duration = Duration::from_secs(1);
/// A session whose heartbeat is older than this is not listed: its replica died.
const STALE_MS: i64 = 5_000;
/// A watcher's lease on a session's feed lasts this long and is renewed twice as often.
const LEASE_MS: i64 = 5_000;
const LEASE_EVERY: Duration = Duration::from_secs(2);
/// At most one frame image per this interval goes over the bus (a watcher's view, not the
/// measurement: every measurement is in the stream's own answers and its weld record).
const FRAME_EVERY: Duration = Duration::from_millis(100);
/// At most one measurement message per this interval goes over the bus; errors and the
/// summary always do.
const MEASUREMENT_EVERY: Duration = Duration::from_millis(20);

struct Inner {
    store: Arc<SqlStore>,
    /// This process's name on the bus.
    replica: String,
    /// Feeds of other replicas' sessions that local watchers follow.
    remote: Mutex<HashMap<String, broadcast::Sender<WatchEvent>>>,
}

/// This replica's side of the shared live feed (cheap to clone).
#[derive(Clone)]
pub struct Bus(Arc<Inner>);

impl Bus {
    /// Listens on the store's live channel; `None` when the store cannot carry a feed between
    /// replicas (SQLite: one process is the only replica) or the listener cannot connect (the
    /// service then runs with its own sessions only, and says so).
    pub async fn start(store: Arc<SqlStore>) -> Option<Self> {
        if !store.carries_live_feed() {
            return None;
        }
        let listener = match store.live_listener().await {
            Ok(Some(l)) => l,
            Ok(None) => return None,
            Err(e) => {
                tracing::warn!(error = %e, "no live feed across replicas: LISTEN failed (a connection pooler in transaction mode does not carry it); sessions on other replicas are neither listed nor watchable here");
                return None;
            }
        };
        let bus = Self(Arc::new(Inner {
            store,
            replica: crate::ids::new_id(),
            remote: Mutex::default(),
        }));
        tokio::spawn(dispatch(bus.0.clone(), listener));
        tokio::spawn(prune(bus.0.store.clone()));
        tracing::info!(replica = %bus.0.replica, "live feed across replicas on PostgreSQL LISTEN/NOTIFY");
        Some(bus)
    }

    /// Lists a local session for every replica and publishes its feed while it is watched
    /// from elsewhere, until `ended` fires.
    pub(super) fn publish(
        &self,
        watchers: Watchers,
        info: SessionInfo,
        ended: oneshot::Receiver<()>,
    ) {
        tokio::spawn(publisher(self.0.clone(), watchers, info, ended));
    }

    /// The other replicas' running sessions, oldest first (this replica's own are in its
    /// registry, which knows at once when one ends; empty when the store does not answer).
    pub(super) async fn list(&self) -> Vec<SessionInfo> {
        match self.0.store.live_list(now_ms() - STALE_MS).await {
            Ok(all) => all
                .into_iter()
                .filter(|s| s.replica != self.0.replica)
                .map(|s| s.info)
                .collect(),
            Err(e) => {
                tracing::warn!(error = %e, "the live sessions of other replicas could not be read");
                vec![]
            }
        }
    }

    /// A receiver of another replica's session, with its lease taken; `None` when no replica
    /// runs it.
    pub(super) async fn subscribe(
        &self,
        id: &str,
    ) -> Option<(SessionInfo, broadcast::Receiver<WatchEvent>)> {
        let now = now_ms();
        let session = self
            .0
            .store
            .live_lease(id, now + LEASE_MS, now - STALE_MS)
            .await
            .ok()??;
        // One of this replica's own that has just ended (its row goes a moment later).
        if session.replica == self.0.replica {
            return None;
        }
        let (rx, first) = {
            let mut map = self.0.remote.lock().ok()?;
            let first = !map.contains_key(id);
            let tx = map
                .entry(id.to_string())
                .or_insert_with(|| broadcast::channel(BACKLOG).0);
            (tx.subscribe(), first)
        };
        if first {
            tokio::spawn(lease(self.0.clone(), id.to_string()));
        }
        Some((session.info, rx))
    }
}

/// The next event of a subscription, or never when there is none.
async fn next(rx: &mut Option<broadcast::Receiver<WatchEvent>>) -> Result<WatchEvent, RecvError> {
    match rx {
        Some(r) => r.recv().await,
        None => std::future::pending().await,
    }
}

/// One local session on the bus: its row and heartbeat; its feed while leased.
async fn publisher(
    inner: Arc<Inner>,
    watchers: Watchers,
    info: SessionInfo,
    mut ended: oneshot::Receiver<()>,
) {
    let id = info.session_id.clone();
    if let Err(e) = inner
        .store
        .live_register(&info, &inner.replica, now_ms())
        .await
    {
        tracing::warn!(session_id = %id, error = %e, "session not listed for other replicas");
        return;
    }
    let mut out = Outbox::new(inner.store.clone(), id.clone());
    let mut rx: Option<broadcast::Receiver<WatchEvent>> = None;
    let mut beat = tokio::time::interval(BEAT);
    beat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = &mut ended => break,
            _ = beat.tick() => {
                let now = now_ms();
                let frames = watchers.frames(&id).unwrap_or(info.frames);
                match inner.store.live_beat(&id, frames, now).await {
                    Ok(Some(until)) if until > now => {
                        if rx.is_none() {
                            rx = watchers.subscribe_local(&id).map(|(_, r)| r);
                        }
                    }
                    Ok(Some(_)) => rx = None,
                    // Pruned during a store outage longer than the staleness: listed again.
                    Ok(None) => {
                        let mut again = info.clone();
                        again.frames = frames;
                        let _ = inner.store.live_register(&again, &inner.replica, now).await;
                    }
                    Err(e) => tracing::debug!(session_id = %id, error = %e, "live heartbeat not stored"),
                }
            }
            event = next(&mut rx) => match event {
                Ok(e) => out.offer(e, false).await,
                Err(RecvError::Lagged(_)) => {}
                Err(RecvError::Closed) => break,
            },
        }
    }
    // What the session sent before it ended (its summary) goes out whole.
    if let Some(r) = rx.as_mut() {
        loop {
            match r.try_recv() {
                Ok(e) => out.offer(e, true).await,
                Err(TryRecvError::Lagged(_)) => continue,
                Err(_) => break,
            }
        }
    }
    out.notify("e\t").await;
    if let Err(e) = inner.store.live_end(&id).await {
        tracing::debug!(session_id = %id, error = %e, "live session row not removed (pruned later)");
    }
}

/// A session's feed going out, at the bus's rates.
struct Outbox {
    store: Arc<SqlStore>,
    id: String,
    last_frame: Option<Instant>,
    last_measurement: Option<Instant>,
}

impl Outbox {
    fn new(store: Arc<SqlStore>, id: String) -> Self {
        Self {
            store,
            id,
            last_frame: None,
            last_measurement: None,
        }
    }

    fn due(last: &mut Option<Instant>, every: Duration) -> bool {
        let now = Instant::now();
        if last.is_some_and(|t| now.duration_since(t) < every) {
            return false;
        }
        *last = Some(now);
        true
    }

    async fn notify(&self, rest: &str) {
        let payload = format!("{}\t{rest}", self.id);
        if let Err(e) = self.store.live_notify(&payload).await {
            tracing::debug!(session_id = %self.id, error = %e, "live notification not sent");
        }
    }

    async fn blob(&self, bytes: &[u8]) -> Option<i64> {
        match self.store.live_put_blob(&self.id, bytes, now_ms()).await {
            Ok(b) => Some(b),
            Err(e) => {
                tracing::debug!(session_id = %self.id, error = %e, "live blob not stored");
                None
            }
        }
    }

    /// Sends one event of the session's feed, or skips it when over the rate (`whole`: never).
    async fn offer(&mut self, event: WatchEvent, whole: bool) {
        match event {
            WatchEvent::Frame { seq, image } => {
                if !whole && !Self::due(&mut self.last_frame, FRAME_EVERY) {
                    return;
                }
                if let Some(b) = self.blob(&image).await {
                    self.notify(&format!("f\t{seq}\t{b}")).await;
                }
            }
            WatchEvent::Message(msg) => {
                let measurement = matches!(*msg, ServerMessage::Measurement(_));
                if measurement
                    && !whole
                    && !Self::due(&mut self.last_measurement, MEASUREMENT_EVERY)
                {
                    return;
                }
                let Ok(text) = serde_json::to_string(&*msg) else {
                    return;
                };
                if text.len() <= LIVE_MAX_INLINE {
                    self.notify(&format!("m\t{text}")).await;
                } else if let Some(b) = self.blob(text.as_bytes()).await {
                    self.notify(&format!("b\t{b}")).await;
                }
            }
        }
    }
}

/// Hands each notification of a session someone here watches to its local feed.
async fn dispatch(inner: Arc<Inner>, mut listener: LiveListener) {
    let mut warned = false;
    loop {
        match listener.recv().await {
            Ok(payload) => {
                warned = false;
                deliver(&inner, &payload).await;
            }
            Err(e) => {
                if !warned {
                    tracing::warn!(error = %e, "the live feed's connection to PostgreSQL failed; reconnecting (events meanwhile are lost)");
                    warned = true;
                }
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

async fn deliver(inner: &Inner, payload: &str) {
    let mut parts = payload.splitn(3, '\t');
    let (Some(id), Some(kind), rest) = (parts.next(), parts.next(), parts.next()) else {
        return;
    };
    let rest = rest.unwrap_or_default();
    let Some(tx) = inner.remote.lock().ok().and_then(|m| m.get(id).cloned()) else {
        return;
    };
    let blob = |b: &str| {
        let store = inner.store.clone();
        let b = b.parse::<i64>().ok();
        async move {
            match b {
                Some(b) => store.live_blob(b).await.ok().flatten(),
                None => None,
            }
        }
    };
    let event = match kind {
        "m" => serde_json::from_str::<ServerMessage>(rest)
            .ok()
            .map(|m| WatchEvent::Message(Arc::new(m))),
        "b" => blob(rest)
            .await
            .and_then(|bytes| serde_json::from_slice::<ServerMessage>(&bytes).ok())
            .map(|m| WatchEvent::Message(Arc::new(m))),
        "f" => {
            let (seq, b) = rest.split_once('\t').unwrap_or_default();
            match (seq.parse::<u64>(), blob(b).await) {
                (Ok(seq), Some(bytes)) => Some(WatchEvent::Frame {
                    seq,
                    image: Bytes::from(bytes),
                }),
                _ => None,
            }
        }
        "e" => {
            // The feed's last sender goes: its watchers see the session end.
            if let Ok(mut m) = inner.remote.lock() {
                m.remove(id);
            }
            None
        }
        _ => None,
    };
    if let Some(e) = event {
        let _ = tx.send(e);
    }
}

/// Keeps a lease on a remote session while someone here watches it; ends the feed when the
/// session is gone or its replica stopped beating.
async fn lease(inner: Arc<Inner>, id: String) {
    loop {
        tokio::time::sleep(LEASE_EVERY).await;
        let watched = inner
            .remote
            .lock()
            .ok()
            .and_then(|m| m.get(&id).map(|tx| tx.receiver_count() > 0));
        match watched {
            None => return,
            Some(false) => {
                if let Ok(mut m) = inner.remote.lock() {
                    m.remove(&id);
                }
                return;
            }
            Some(true) => {}
        }
        let now = now_ms();
        match inner
            .store
            .live_lease(&id, now + LEASE_MS, now - STALE_MS)
            .await
        {
            Ok(Some(_)) | Err(_) => {}
            Ok(None) => {
                let tx = inner.remote.lock().ok().and_then(|mut m| m.remove(&id));
                if let Some(tx) = tx {
                    let _ = tx.send(WatchEvent::Message(Arc::new(super::error(
                        None,
                        "session_lost",
                        "the replica running this session stopped answering (its weld record, if any, reads interrupted)".into(),
                    ))));
                }
                return;
            }
        }
    }
}

/// Drops what dead sessions left, now and then.
async fn prune(store: Arc<SqlStore>) {
    loop {
        tokio::time::sleep(Duration::from_secs(10)).await;
        let now = now_ms();
        if let Err(e) = store.live_prune(now - 60_000, now - 30_000).await {
            tracing::debug!(error = %e, "live rows not pruned");
        }
    }
}
