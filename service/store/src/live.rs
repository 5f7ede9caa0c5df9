//! What every replica sees of the others' running stream sessions: their rows (kept fresh by
//! a heartbeat, with another replica's lease on the live feed), the feed's large messages and
//! frames as short-lived blobs, PostgreSQL's `weldvision_live` NOTIFY channel that carries the
//! feed, and finished Rerun recordings. Owns this SQL; what is sent and who watches is the
//! service's.

use sqlx::Row;
use weldvision_api::SessionInfo;

use super::{Backend, SqlStore, StoreError};

/// The NOTIFY channel of the live feed.
pub const CHANNEL: &str = "weldvision_live";

/// The largest NOTIFY payload PostgreSQL takes is 8000 bytes; a message longer than this goes
/// in a blob and the notification names it.
pub const MAX_INLINE: usize = 7_000;

/// A running session as the store knows it.
#[derive(Debug, Clone)]
pub struct LiveSession {
    /// What `GET /v1/sessions` lists (its `frames` as of the last heartbeat).
    pub info: SessionInfo,
    /// The replica that runs it.
    pub replica: String,
    /// Its last heartbeat, ms since the epoch.
    pub heartbeat_ms: i64,
}

/// A connection that receives the live feed's notifications (PostgreSQL only).
pub struct LiveListener(sqlx::postgres::PgListener);

impl LiveListener {
    /// The next notification's payload; an error when the connection is lost (sqlx reconnects
    /// on the next call, notifications meanwhile are lost).
    pub async fn recv(&mut self) -> Result<String, StoreError> {
        Ok(self.0.recv().await?.payload().to_string())
    }
}

fn session_of(r: &sqlx::any::AnyRow) -> Result<LiveSession, StoreError> {
    let mut info: SessionInfo = serde_json::from_str(&r.try_get::<String, _>("info")?)
        .map_err(|e| StoreError::Corrupt(format!("live session: {e}")))?;
    info.frames = r.try_get::<i64, _>("frames")?.max(0) as u64;
    Ok(LiveSession {
        info,
        replica: r.try_get("replica")?,
        heartbeat_ms: r.try_get("heartbeat_ms")?,
    })
}

impl SqlStore {
    /// Whether the store can carry a live feed between replicas (PostgreSQL: NOTIFY).
    pub fn carries_live_feed(&self) -> bool {
        self.backend() == Backend::Postgres
    }

    /// Lists a session that `replica` runs.
    pub async fn live_register(
        &self,
        info: &SessionInfo,
        replica: &str,
        now_ms: i64,
    ) -> Result<(), StoreError> {
        let body = serde_json::to_string(info).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        sqlx::query(
            "INSERT INTO live_sessions (session_id, replica, info, frames, heartbeat_ms, watched_until_ms) \
             VALUES ($1, $2, $3, $4, $5, 0)",
        )
        .bind(&info.session_id)
        .bind(replica)
        .bind(body)
        .bind(info.frames as i64)
        .bind(now_ms)
        .execute(self.pool())
        .await?;
        Ok(())
    }

    /// The session's heartbeat with its frame count; returns until when another replica has
    /// leased its feed (ms since the epoch), or `None` when the row is gone.
    pub async fn live_beat(
        &self,
        session_id: &str,
        frames: u64,
        now_ms: i64,
    ) -> Result<Option<i64>, StoreError> {
        let row = sqlx::query(
            "UPDATE live_sessions SET frames = $2, heartbeat_ms = $3 WHERE session_id = $1 \
             RETURNING watched_until_ms",
        )
        .bind(session_id)
        .bind(frames as i64)
        .bind(now_ms)
        .fetch_optional(self.pool())
        .await?;
        Ok(match row {
            Some(r) => Some(r.try_get("watched_until_ms")?),
            None => None,
        })
    }

    /// A watcher's lease on the session's feed until `until_ms`; the session as it is now, or
    /// `None` when it is no longer listed or its heartbeat is older than `fresh_after_ms`.
    pub async fn live_lease(
        &self,
        session_id: &str,
        until_ms: i64,
        fresh_after_ms: i64,
    ) -> Result<Option<LiveSession>, StoreError> {
        let row = sqlx::query(
            "UPDATE live_sessions SET watched_until_ms = $2 WHERE session_id = $1 AND heartbeat_ms > $3 \
             RETURNING session_id, replica, info, frames, heartbeat_ms",
        )
        .bind(session_id)
        .bind(until_ms)
        .bind(fresh_after_ms)
        .fetch_optional(self.pool())
        .await?;
        row.as_ref().map(session_of).transpose()
    }

    /// The session ended: its row and blobs go.
    pub async fn live_end(&self, session_id: &str) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM live_sessions WHERE session_id = $1")
            .bind(session_id)
            .execute(self.pool())
            .await?;
        sqlx::query("DELETE FROM live_blobs WHERE session_id = $1")
            .bind(session_id)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// The sessions whose heartbeat is newer than `fresh_after_ms`, oldest first.
    pub async fn live_list(&self, fresh_after_ms: i64) -> Result<Vec<LiveSession>, StoreError> {
        let rows = sqlx::query(
            "SELECT session_id, replica, info, frames, heartbeat_ms FROM live_sessions \
             WHERE heartbeat_ms > $1",
        )
        .bind(fresh_after_ms)
        .fetch_all(self.pool())
        .await?;
        let mut all = rows.iter().map(session_of).collect::<Result<Vec<_>, _>>()?;
        all.sort_by(|a, b| a.info.started_at.cmp(&b.info.started_at));
        Ok(all)
    }

    /// Drops what sessions that died left: rows whose heartbeat is older than `stale_ms`, blobs
    /// older than `blobs_before_ms`.
    pub async fn live_prune(&self, stale_ms: i64, blobs_before_ms: i64) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM live_sessions WHERE heartbeat_ms < $1")
            .bind(stale_ms)
            .execute(self.pool())
            .await?;
        sqlx::query("DELETE FROM live_blobs WHERE at_ms < $1")
            .bind(blobs_before_ms)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// Keeps bytes of the feed (a frame, a long message) for the watchers to fetch; its id.
    pub async fn live_put_blob(
        &self,
        session_id: &str,
        bytes: &[u8],
        now_ms: i64,
    ) -> Result<i64, StoreError> {
        let row = sqlx::query(
            "INSERT INTO live_blobs (session_id, at_ms, bytes) VALUES ($1, $2, $3) RETURNING id",
        )
        .bind(session_id)
        .bind(now_ms)
        .bind(bytes)
        .fetch_one(self.pool())
        .await?;
        Ok(row.try_get("id")?)
    }

    /// A blob's bytes, or `None` once pruned.
    pub async fn live_blob(&self, id: i64) -> Result<Option<Vec<u8>>, StoreError> {
        let row = sqlx::query("SELECT bytes FROM live_blobs WHERE id = $1")
            .bind(id)
            .fetch_optional(self.pool())
            .await?;
        Ok(match row {
            Some(r) => Some(r.try_get("bytes")?),
            None => None,
        })
    }

    /// Sends a notification on the live channel (PostgreSQL; a no-op on SQLite, where one
    /// process is the only replica).
    pub async fn live_notify(&self, payload: &str) -> Result<(), StoreError> {
        if !self.carries_live_feed() {
            return Ok(());
        }
        sqlx::query("SELECT pg_notify($1, $2)")
            .bind(CHANNEL)
            .bind(payload)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// A listener on the live channel, on its own connection (PostgreSQL only).
    pub async fn live_listener(&self) -> Result<Option<LiveListener>, StoreError> {
        let Some(url) = self.postgres_url() else {
            return Ok(None);
        };
        let mut l = sqlx::postgres::PgListener::connect(url).await?;
        l.listen(CHANNEL).await?;
        Ok(Some(LiveListener(l)))
    }

    /// Keeps a finished recording for every replica to serve, replacing one of the same id.
    pub async fn put_recording(
        &self,
        session_id: &str,
        bytes: &[u8],
        now_ms: i64,
    ) -> Result<(), StoreError> {
        let mut tx = self.pool().begin().await?;
        sqlx::query("DELETE FROM recordings WHERE session_id = $1")
            .bind(session_id)
            .execute(&mut *tx)
            .await?;
        sqlx::query("INSERT INTO recordings (session_id, finished_ms, bytes) VALUES ($1, $2, $3)")
            .bind(session_id)
            .bind(now_ms)
            .bind(bytes)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok(())
    }

    /// A kept recording's bytes, or `None`.
    pub async fn get_recording(&self, session_id: &str) -> Result<Option<Vec<u8>>, StoreError> {
        let row = sqlx::query("SELECT bytes FROM recordings WHERE session_id = $1")
            .bind(session_id)
            .fetch_optional(self.pool())
            .await?;
        Ok(match row {
            Some(r) => Some(r.try_get("bytes")?),
            None => None,
        })
    }

    /// Deletes the oldest kept recordings beyond `keep`; how many went.
    pub async fn prune_recordings(&self, keep: usize) -> Result<u64, StoreError> {
        // Everything after the newest `keep`: SQLite needs a LIMIT before OFFSET (-1: none),
        // PostgreSQL has no LIMIT -1 and takes OFFSET alone.
        let sql = if self.carries_live_feed() {
            "DELETE FROM recordings WHERE session_id IN (SELECT session_id FROM recordings \
             ORDER BY finished_ms DESC, session_id DESC OFFSET $1)"
        } else {
            "DELETE FROM recordings WHERE session_id IN (SELECT session_id FROM recordings \
             ORDER BY finished_ms DESC, session_id DESC LIMIT -1 OFFSET $1)"
        };
        let done = sqlx::query(sql);
        let r = done.bind(keep as i64).execute(self.pool()).await?;
        Ok(r.rows_affected())
    }
}
