//! Weld records (API.md "Weld records"): what a stream with a `record` keeps, how it is judged,
//! what reaches the MES over MQTT. Owns the record's life (open, frames, judged or interrupted);
//! the SQL is store/welds.rs, the rule judge.rs, the writer recorder.rs, the broker mqtt.rs (its
//! flags, TLS files and credentials mqtt_config.rs).

pub mod mqtt;
pub mod mqtt_config;
pub mod recorder;

use std::sync::Arc;
use std::time::{SystemTime, UNIX_EPOCH};
use weldvision_measure::judge;

use weldvision_api::{FrameHeader, Measurement, Weld, WeldFrame, WeldStatus};

use weldvision_store::{StoreError, WeldStore};

/// A running record whose heartbeat is older than this belongs to a writer that died.
pub const STALE_MS: i64 = 5_000;
/// Frames read back per page when a record is judged from the store.
const JUDGE_PAGE: u32 = 5_000;

/// What the stream and the routes need for records.
#[derive(Clone)]
pub struct Records {
    pub store: Arc<dyn WeldStore>,
    pub mqtt: Option<mqtt::Mqtt>,
}

/// Milliseconds since the Unix epoch, now.
pub fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// Now as RFC 3339 UTC with milliseconds always written, so that records sort by their text.
pub fn timestamp() -> String {
    let now = time::OffsetDateTime::now_utc();
    format!(
        "{:04}-{:02}-{:02}T{:02}:{:02}:{:02}.{:03}Z",
        now.year(),
        now.month() as u8,
        now.day(),
        now.hour(),
        now.minute(),
        now.second(),
        now.millisecond()
    )
}

/// The stored row of one measured frame.
pub fn frame_of(m: &Measurement, header: Option<&FrameHeader>, min_confidence: f64) -> WeldFrame {
    let width = m.width.as_ref().and_then(|w| w.as_ref());
    let mut f = WeldFrame {
        seq: m.seq,
        t_ms: header.and_then(|h| h.t_ms).filter(|t| t.is_finite()),
        cnc: header
            .and_then(|h| h.cnc)
            .filter(|c| c.iter().all(|v| v.is_finite())),
        width_mm: width.and_then(|w| w.mm),
        width_min_mm: width.and_then(|w| w.min_mm),
        width_max_mm: width.and_then(|w| w.max_mm),
        width_filtered_mm: width.and_then(|w| w.filtered_mm),
        confidence: width.map(|w| w.confidence),
        max_depth_mm: m
            .depth
            .as_ref()
            .and_then(|d| d.as_ref())
            .map(|d| d.max_depth_mm),
        position_mm: m
            .position
            .as_ref()
            .and_then(|p| p.as_ref())
            .map(|p| p.robot_mm),
        robot: header
            .and_then(|h| h.robot.as_ref())
            .and_then(|r| {
                weldvision_measure::hand_eye::flange_poses(std::slice::from_ref(r), "mm").ok()
            })
            .and_then(|b| b.first().copied())
            .map(|b| weldvision_api::Transform {
                r: weldvision_measure::convert::rows(&b.r),
                t_mm: [b.t.x, b.t.y, b.t.z],
            }),
        seam_base_mm: width.and_then(|w| w.edges_base_mm).map(|[a, b]| {
            [
                (a[0] + b[0]) / 2.0,
                (a[1] + b[1]) / 2.0,
                (a[2] + b[2]) / 2.0,
            ]
        }),
        warnings: m.warnings.iter().map(|w| w.code.clone()).collect(),
        doubtful: false,
    };
    f.doubtful = judge::doubtful(&f, min_confidence);
    f
}

/// Judges a record from its stored frames and stores the result with `status`; the record as
/// stored and the judgement's event count.
pub async fn judge_stored(
    store: &dyn WeldStore,
    mut weld: Weld,
    status: WeldStatus,
) -> Result<Weld, StoreError> {
    let request = weldvision_api::RecordRequest {
        weld_id: weld.weld_id.clone(),
        part: weld.part.clone(),
        tolerance: weld.tolerance.clone(),
        min_frames: weld.min_frames,
        min_confidence: weld.min_confidence,
        append: false,
    };
    let mut judge = judge::Judge::new(&request);
    // In stored order (an appended session's seq may start again from 0).
    let mut after = None;
    loop {
        let page = store
            .weld_frames(&weld.weld_id, 0, after, JUDGE_PAGE)
            .await?;
        for (_, f) in &page {
            judge.push(f);
        }
        match page.last() {
            Some(&(n, _)) if page.len() == JUDGE_PAGE as usize => after = Some(n),
            _ => break,
        }
    }
    let (j, _) = judge.finish();
    weld.frames = j.frames;
    weld.measured = j.measured;
    weld.doubtful = j.doubtful;
    weld.stats = j.stats;
    weld.events = j.events;
    weld.verdict = Some(j.verdict);
    weld.status = status;
    if weld.ended_at.is_none() {
        weld.ended_at = Some(timestamp());
    }
    store.put_weld(&weld).await?;
    Ok(weld)
}

/// A record as it stands: one still `running` whose writer stopped beating is judged and
/// stored `interrupted` first.
pub async fn settle(store: &dyn WeldStore, weld_id: &str) -> Result<Weld, StoreError> {
    let (weld, heartbeat) = store.get_weld(weld_id).await?;
    if weld.status == WeldStatus::Running && heartbeat < now_ms() - STALE_MS {
        tracing::warn!(%weld_id, "weld record's writer is gone: judged as interrupted");
        return judge_stored(store, weld, WeldStatus::Interrupted).await;
    }
    Ok(weld)
}

/// Settles every record whose writer died (at start, and before lists are read).
pub async fn settle_stale(store: &dyn WeldStore) -> Result<usize, StoreError> {
    let ids = store.stale_welds(now_ms() - STALE_MS).await?;
    for id in &ids {
        settle(store, id).await?;
    }
    Ok(ids.len())
}
