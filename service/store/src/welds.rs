//! Weld records in the models' database (SQLite or PostgreSQL): the record row, its frames in
//! batches, pages of records and frames. Owns that SQL; judging and publishing are weld/'s.

use weldvision_api::{Verdict, Weld, WeldFrame, WeldStatus};

use super::sql::SqlStore;
use super::{StoreError, StoreFuture};

/// Filters and page of `GET /v1/welds`.
#[derive(Debug, Clone, Default)]
pub struct WeldQuery {
    /// Only records of this part.
    pub part: Option<String>,
    /// Only records with this verdict.
    pub verdict: Option<Verdict>,
    /// RFC 3339: records started at or after it.
    pub since: Option<String>,
    /// Most records on the page (clamped to 1–1000).
    pub limit: u32,
    /// Opaque: where the previous page ended.
    pub cursor: Option<String>,
}

/// A page of records with their heartbeats (ms since the epoch), and the next page's cursor.
pub type WeldPage = (Vec<(Weld, i64)>, Option<String>);

/// Where weld records live. A running record's writer holds it: it appends frames in batches,
/// each batch one transaction with the record's frame count and heartbeat.
pub trait WeldStore: Send + Sync {
    /// Stores a new running record, or with `append` reopens a finished or interrupted one;
    /// the number of frames it already holds. `WeldExists` / `WeldRunning` otherwise.
    fn open_weld<'a>(&'a self, weld: &'a Weld, append: bool, now_ms: i64) -> StoreFuture<'a, u64>;
    /// Appends `frames` as frames `first`, `first + 1`, … of the record, with its heartbeat.
    fn append_frames<'a>(
        &'a self,
        weld_id: &'a str,
        first: u64,
        frames: &'a [WeldFrame],
        now_ms: i64,
    ) -> StoreFuture<'a, ()>;
    /// The record is still being written (no frames for a while).
    fn heartbeat<'a>(&'a self, weld_id: &'a str, now_ms: i64) -> StoreFuture<'a, ()>;
    /// Replaces the record's body (a judged or interrupted record; its frame count is the
    /// store's).
    fn put_weld<'a>(&'a self, weld: &'a Weld) -> StoreFuture<'a, ()>;
    /// The record and its heartbeat, ms since the epoch.
    fn get_weld<'a>(&'a self, weld_id: &'a str) -> StoreFuture<'a, (Weld, i64)>;
    /// A page of records, newest first, and the cursor of the next page.
    fn list_welds<'a>(&'a self, q: &'a WeldQuery) -> StoreFuture<'a, WeldPage>;
    /// Up to `limit` frames with `seq ≥ from_seq` stored after frame number `after` (all when
    /// `None`), in the order they were stored, each with its number.
    fn weld_frames<'a>(
        &'a self,
        weld_id: &'a str,
        from_seq: u64,
        after: Option<u64>,
        limit: u32,
    ) -> StoreFuture<'a, Vec<(u64, WeldFrame)>>;
    /// Removes the record and all its frames.
    fn delete_weld<'a>(&'a self, weld_id: &'a str) -> StoreFuture<'a, ()>;
    /// Records still `running` whose heartbeat is older than `before_ms`.
    fn stale_welds(&self, before_ms: i64) -> StoreFuture<'_, Vec<String>>;
}

fn status_str(s: WeldStatus) -> &'static str {
    match s {
        WeldStatus::Running => "running",
        WeldStatus::Done => "done",
        WeldStatus::Interrupted => "interrupted",
    }
}

fn body_of(weld: &Weld) -> Result<String, StoreError> {
    let body = serde_json::to_string(weld).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    if serde_json::from_str::<Weld>(&body).ok().as_ref() != Some(weld) {
        return Err(StoreError::NotRepresentable(weld.weld_id.clone()));
    }
    Ok(body)
}

/// A record row: the body with the columns the writer keeps current, and its heartbeat.
fn weld_of(row: &sqlx::any::AnyRow) -> Result<(Weld, i64), StoreError> {
    use sqlx::Row;
    let body: String = row.try_get("body")?;
    let mut weld: Weld =
        serde_json::from_str(&body).map_err(|e| StoreError::Corrupt(e.to_string()))?;
    weld.frames = row.try_get::<i64, _>("frames")?.max(0) as u64;
    weld.status = match row.try_get::<String, _>("status")?.as_str() {
        "running" => WeldStatus::Running,
        "done" => WeldStatus::Done,
        "interrupted" => WeldStatus::Interrupted,
        other => return Err(StoreError::Corrupt(format!("weld status {other:?}"))),
    };
    Ok((weld, row.try_get("heartbeat_ms")?))
}

/// `started_at` and `weld_id` of the last item of a page, as hex (opaque to clients).
fn cursor_of(weld: &Weld) -> String {
    format!("{}\n{}", weld.started_at, weld.weld_id)
        .bytes()
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn parse_cursor(c: &str) -> Result<(String, String), StoreError> {
    let bad = || StoreError::BadCursor(c.chars().take(40).collect());
    if !c.len().is_multiple_of(2) || c.len() > 600 {
        return Err(bad());
    }
    let bytes: Vec<u8> = (0..c.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(c.get(i..i + 2).unwrap_or("zz"), 16))
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let text = String::from_utf8(bytes).map_err(|_| bad())?;
    let (a, b) = text.split_once('\n').ok_or_else(bad)?;
    Ok((a.to_string(), b.to_string()))
}

/// Rows per INSERT statement (SQLite allows 32766 bound values, PostgreSQL 65535).
const ROWS_PER_INSERT: usize = 500;

impl WeldStore for SqlStore {
    fn open_weld<'a>(&'a self, weld: &'a Weld, append: bool, now_ms: i64) -> StoreFuture<'a, u64> {
        Box::pin(async move {
            use sqlx::Row;
            let body = body_of(weld)?;
            // Every transaction here writes first: SQLite takes its write lock at once then
            // (waiting out another writer), where a read upgraded to a write would fail.
            let mut tx = self.pool().begin().await?;
            let inserted = sqlx::query(
                "INSERT INTO welds (weld_id, part, status, verdict, started_at, heartbeat_ms, frames, body) \
                 VALUES ($1, $2, 'running', NULL, $3, $4, 0, $5) ON CONFLICT (weld_id) DO NOTHING",
            )
            .bind(&weld.weld_id)
            .bind(&weld.part)
            .bind(&weld.started_at)
            .bind(now_ms)
            .bind(&body)
            .execute(&mut *tx)
            .await?;
            let held = if inserted.rows_affected() == 1 {
                0
            } else if !append {
                return Err(StoreError::WeldExists(weld.weld_id.clone()));
            } else {
                // Reopened: the body is the new session's; the frames stay.
                let updated = sqlx::query(
                    "UPDATE welds SET status = 'running', verdict = NULL, heartbeat_ms = $1, body = $2 \
                     WHERE weld_id = $3 AND status <> 'running'",
                )
                .bind(now_ms)
                .bind(&body)
                .bind(&weld.weld_id)
                .execute(&mut *tx)
                .await?;
                if updated.rows_affected() != 1 {
                    return Err(StoreError::WeldRunning(weld.weld_id.clone()));
                }
                let row = sqlx::query("SELECT frames FROM welds WHERE weld_id = $1")
                    .bind(&weld.weld_id)
                    .fetch_one(&mut *tx)
                    .await?;
                row.try_get::<i64, _>("frames")?.max(0) as u64
            };
            tx.commit().await?;
            Ok(held)
        })
    }

    fn append_frames<'a>(
        &'a self,
        weld_id: &'a str,
        first: u64,
        frames: &'a [WeldFrame],
        now_ms: i64,
    ) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let bodies: Vec<String> = frames
                .iter()
                .map(|f| serde_json::to_string(f).map_err(|e| StoreError::Corrupt(e.to_string())))
                .collect::<Result<_, _>>()?;
            let mut tx = self.pool().begin().await?;
            let updated = sqlx::query(
                "UPDATE welds SET frames = $1, heartbeat_ms = $2 WHERE weld_id = $3 AND status = 'running'",
            )
            .bind((first + frames.len() as u64) as i64)
            .bind(now_ms)
            .bind(weld_id)
            .execute(&mut *tx)
            .await?;
            if updated.rows_affected() != 1 {
                // Deleted, or judged interrupted by another instance: keep nothing of this batch.
                return Err(StoreError::WeldNotFound(weld_id.to_string()));
            }
            for (c, chunk) in frames.chunks(ROWS_PER_INSERT).enumerate() {
                let mut sql =
                    String::from("INSERT INTO weld_frames (weld_id, n, seq, body) VALUES ");
                for i in 0..chunk.len() {
                    let b = 4 * i;
                    if i > 0 {
                        sql.push(',');
                    }
                    sql.push_str(&format!("(${}, ${}, ${}, ${})", b + 1, b + 2, b + 3, b + 4));
                }
                let mut q = sqlx::query(&sql);
                for (i, f) in chunk.iter().enumerate() {
                    let k = c * ROWS_PER_INSERT + i;
                    q = q
                        .bind(weld_id)
                        .bind((first + k as u64) as i64)
                        .bind(f.seq.min(i64::MAX as u64) as i64)
                        .bind(&bodies[k]);
                }
                match q.execute(&mut *tx).await {
                    Ok(_) => {}
                    // A batch retried after its commit was lost on the way back: it landed.
                    Err(sqlx::Error::Database(e)) if e.is_unique_violation() => {
                        drop(tx);
                        let (weld, _) = self.get_weld(weld_id).await?;
                        if weld.frames >= first + frames.len() as u64 {
                            return Ok(());
                        }
                        return Err(StoreError::Database(format!(
                            "frames {first}.. of weld {weld_id:?} are stored already, but the record holds {}",
                            weld.frames
                        )));
                    }
                    Err(e) => return Err(e.into()),
                }
            }
            tx.commit().await?;
            Ok(())
        })
    }

    fn heartbeat<'a>(&'a self, weld_id: &'a str, now_ms: i64) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            sqlx::query(
                "UPDATE welds SET heartbeat_ms = $1 WHERE weld_id = $2 AND status = 'running'",
            )
            .bind(now_ms)
            .bind(weld_id)
            .execute(self.pool())
            .await?;
            Ok(())
        })
    }

    fn put_weld<'a>(&'a self, weld: &'a Weld) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let body = body_of(weld)?;
            let updated = sqlx::query(
                "UPDATE welds SET status = $1, verdict = $2, body = $3 WHERE weld_id = $4",
            )
            .bind(status_str(weld.status))
            .bind(weld.verdict.map(|v| v.as_str()))
            .bind(body)
            .bind(&weld.weld_id)
            .execute(self.pool())
            .await?;
            if updated.rows_affected() != 1 {
                return Err(StoreError::WeldNotFound(weld.weld_id.clone()));
            }
            Ok(())
        })
    }

    fn get_weld<'a>(&'a self, weld_id: &'a str) -> StoreFuture<'a, (Weld, i64)> {
        Box::pin(async move {
            let row = sqlx::query("SELECT * FROM welds WHERE weld_id = $1")
                .bind(weld_id)
                .fetch_optional(self.pool())
                .await?
                .ok_or_else(|| StoreError::WeldNotFound(weld_id.to_string()))?;
            weld_of(&row)
        })
    }

    fn list_welds<'a>(&'a self, q: &'a WeldQuery) -> StoreFuture<'a, WeldPage> {
        Box::pin(async move {
            let after = q.cursor.as_deref().map(parse_cursor).transpose()?;
            let mut sql = String::from("SELECT * FROM welds WHERE 1 = 1");
            let mut args: Vec<String> = Vec::new();
            let mut arg = |sql: &mut String, clause: &str, v: String| {
                args.push(v);
                sql.push_str(&clause.replace('?', &format!("${}", args.len())));
            };
            if let Some(p) = &q.part {
                arg(&mut sql, " AND part = ?", p.clone());
            }
            if let Some(v) = q.verdict {
                arg(&mut sql, " AND verdict = ?", v.as_str().to_string());
            }
            if let Some(s) = &q.since {
                arg(&mut sql, " AND started_at >= ?", s.clone());
            }
            if let Some((started, id)) = after {
                // Newest first: the next page is strictly older, ties by weld_id.
                arg(&mut sql, " AND (started_at < ?", started.clone());
                arg(&mut sql, " OR (started_at = ?", started);
                arg(&mut sql, " AND weld_id < ?))", id);
            }
            let limit = q.limit.clamp(1, 1000);
            sql.push_str(&format!(
                " ORDER BY started_at DESC, weld_id DESC LIMIT {}",
                limit + 1
            ));
            let mut query = sqlx::query(&sql);
            for a in &args {
                query = query.bind(a);
            }
            let rows = query.fetch_all(self.pool()).await?;
            let mut items = rows.iter().map(weld_of).collect::<Result<Vec<_>, _>>()?;
            let next = if items.len() > limit as usize {
                items.truncate(limit as usize);
                items.last().map(|(w, _)| cursor_of(w))
            } else {
                None
            };
            Ok((items, next))
        })
    }

    fn weld_frames<'a>(
        &'a self,
        weld_id: &'a str,
        from_seq: u64,
        after: Option<u64>,
        limit: u32,
    ) -> StoreFuture<'a, Vec<(u64, WeldFrame)>> {
        Box::pin(async move {
            use sqlx::Row;
            let rows = sqlx::query(
                "SELECT n, body FROM weld_frames WHERE weld_id = $1 AND seq >= $2 AND n > $3 ORDER BY n LIMIT $4",
            )
            .bind(weld_id)
            .bind(from_seq.min(i64::MAX as u64) as i64)
            .bind(after.map_or(-1, |n| n.min(i64::MAX as u64) as i64))
            .bind(limit.min(i32::MAX as u32) as i64)
            .fetch_all(self.pool())
            .await?;
            rows.iter()
                .map(|r| {
                    let n: i64 = r.try_get("n")?;
                    let body: String = r.try_get("body")?;
                    let f = serde_json::from_str(&body)
                        .map_err(|e| StoreError::Corrupt(e.to_string()))?;
                    Ok((n.max(0) as u64, f))
                })
                .collect()
        })
    }

    fn delete_weld<'a>(&'a self, weld_id: &'a str) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let mut tx = self.pool().begin().await?;
            sqlx::query("DELETE FROM weld_frames WHERE weld_id = $1")
                .bind(weld_id)
                .execute(&mut *tx)
                .await?;
            let gone = sqlx::query("DELETE FROM welds WHERE weld_id = $1")
                .bind(weld_id)
                .execute(&mut *tx)
                .await?;
            if gone.rows_affected() != 1 {
                return Err(StoreError::WeldNotFound(weld_id.to_string()));
            }
            tx.commit().await?;
            Ok(())
        })
    }

    fn stale_welds(&self, before_ms: i64) -> StoreFuture<'_, Vec<String>> {
        Box::pin(async move {
            use sqlx::Row;
            let rows = sqlx::query(
                "SELECT weld_id FROM welds WHERE status = 'running' AND heartbeat_ms < $1",
            )
            .bind(before_ms)
            .fetch_all(self.pool())
            .await?;
            rows.iter().map(|r| Ok(r.try_get("weld_id")?)).collect()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sql::tests::store;

    fn weld(id: &str, part: &str, started_at: &str) -> Weld {
        Weld {
            weld_id: id.into(),
            part: Some(part.into()),
            model_id: "m".into(),
            model_revision: 1,
            session_id: "s".into(),
            started_at: started_at.into(),
            ended_at: None,
            status: WeldStatus::Running,
            frames: 0,
            measured: 0,
            doubtful: 0,
            tolerance: Default::default(),
            min_frames: 3,
            min_confidence: 0.5,
            stats: Default::default(),
            events: vec![],
            verdict: None,
        }
    }

    fn frame(seq: u64) -> WeldFrame {
        WeldFrame {
            seq,
            t_ms: Some(seq as f64),
            cnc: None,
            width_mm: Some(6.0 + seq as f64 * 1e-3),
            width_min_mm: None,
            width_max_mm: None,
            width_filtered_mm: None,
            confidence: Some(0.9),
            max_depth_mm: None,
            position_mm: None,
            robot: None,
            seam_base_mm: None,
            warnings: vec![],
            doubtful: false,
        }
    }

    #[tokio::test]
    async fn frames_are_kept_in_order_and_a_weld_id_is_taken_once() {
        let (_d, s) = store().await;
        let w = weld("P-1/seam-3", "P-1", "2026-12-17T10:00:00.000Z");
        assert_eq!(s.open_weld(&w, false, 1).await.unwrap(), 0);
        assert!(matches!(
            s.open_weld(&w, false, 2).await,
            Err(StoreError::WeldExists(_))
        ));
        assert!(matches!(
            s.open_weld(&w, true, 2).await,
            Err(StoreError::WeldRunning(_))
        ));
        let frames: Vec<WeldFrame> = (0..1200).map(frame).collect();
        s.append_frames(&w.weld_id, 0, &frames[..700], 10)
            .await
            .unwrap();
        s.append_frames(&w.weld_id, 700, &frames[700..], 20)
            .await
            .unwrap();
        // The same frame numbers again (a retried batch that had landed) change nothing.
        s.append_frames(&w.weld_id, 700, &frames[700..710], 30)
            .await
            .unwrap();
        let (got, beat) = s.get_weld(&w.weld_id).await.unwrap();
        assert_eq!((got.frames, beat), (1200, 20));
        let all = s.weld_frames(&w.weld_id, 0, None, u32::MAX).await.unwrap();
        assert_eq!(all.len(), 1200);
        assert!(all
            .iter()
            .enumerate()
            .all(|(i, (n, f))| *n == i as u64 && f == &frames[i]));
        let page = s.weld_frames(&w.weld_id, 100, Some(500), 10).await.unwrap();
        assert_eq!(page.first().map(|p| p.0), Some(501));
        // Judged, then reopened to append: the frames stay, a second writer is refused.
        let mut done = got.clone();
        done.status = WeldStatus::Done;
        done.verdict = Some(Verdict::Pass);
        s.put_weld(&done).await.unwrap();
        assert_eq!(s.open_weld(&w, true, 40).await.unwrap(), 1200);
        assert!(matches!(
            s.open_weld(&w, true, 41).await,
            Err(StoreError::WeldRunning(_))
        ));
        assert_eq!(s.stale_welds(40).await.unwrap(), Vec::<String>::new());
        assert_eq!(s.stale_welds(41).await.unwrap(), vec![w.weld_id.clone()]);
        s.delete_weld(&w.weld_id).await.unwrap();
        assert!(matches!(
            s.get_weld(&w.weld_id).await,
            Err(StoreError::WeldNotFound(_))
        ));
        assert!(s
            .weld_frames(&w.weld_id, 0, None, 10)
            .await
            .unwrap()
            .is_empty());
        assert!(matches!(
            s.append_frames(&w.weld_id, 1200, &frames[..1], 50).await,
            Err(StoreError::WeldNotFound(_))
        ));
    }

    #[tokio::test]
    async fn lists_filter_and_page_newest_first() {
        let (_d, s) = store().await;
        for (i, part) in ["A", "B", "A", "A", "B"].iter().enumerate() {
            let mut w = weld(
                &format!("w{i}"),
                part,
                &format!("2026-12-1{i}T08:00:00.000Z"),
            );
            s.open_weld(&w, false, 0).await.unwrap();
            w.status = WeldStatus::Done;
            w.verdict = Some(if i == 2 { Verdict::Fail } else { Verdict::Pass });
            s.put_weld(&w).await.unwrap();
        }
        let ids = |rows: &[(Weld, i64)]| {
            rows.iter()
                .map(|(w, _)| w.weld_id.clone())
                .collect::<Vec<_>>()
        };
        let mut q = WeldQuery {
            part: Some("A".into()),
            limit: 2,
            ..Default::default()
        };
        let (page, next) = s.list_welds(&q).await.unwrap();
        assert_eq!(ids(&page), ["w3", "w2"]);
        q.cursor = next;
        let (page, next) = s.list_welds(&q).await.unwrap();
        assert_eq!((ids(&page), next), (vec!["w0".to_string()], None));
        let fails = WeldQuery {
            verdict: Some(Verdict::Fail),
            limit: 10,
            ..Default::default()
        };
        assert_eq!(ids(&s.list_welds(&fails).await.unwrap().0), ["w2"]);
        let since = WeldQuery {
            since: Some("2026-12-13".into()),
            limit: 10,
            ..Default::default()
        };
        assert_eq!(ids(&since.clone().list(&s).await), ["w4", "w3"]);
    }

    impl WeldQuery {
        async fn list(self, s: &SqlStore) -> Vec<(Weld, i64)> {
            s.list_welds(&self).await.unwrap().0
        }
    }

    #[test]
    fn cursors_round_trip_and_garbage_is_refused() {
        let w = weld("P-1/seam:3", "P-1", "2026-12-17T10:00:00Z");
        let c = cursor_of(&w);
        assert_eq!(
            parse_cursor(&c).unwrap(),
            (w.started_at.clone(), w.weld_id.clone())
        );
        for bad in ["zz", "abc", "00ff", &"a".repeat(700)] {
            assert!(
                matches!(parse_cursor(bad), Err(StoreError::BadCursor(_))),
                "{bad}"
            );
        }
    }
}
