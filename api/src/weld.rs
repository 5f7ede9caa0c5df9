//! Weld records (API.md "Weld records"): the `record` of a stream start, the stored record with
//! its statistics, events and verdict, its frames, and the list page. Owns these JSON shapes and
//! their checks only.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The quantities a record can judge, as they are named in `tolerance`, `stats` and events.
pub const JUDGED: [&str; 2] = ["width_mm", "max_depth_mm"];

/// Tolerance bands, `[low, high]` in mm, per quantity; a quantity without a band is recorded and
/// summarised but not judged.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Tolerance {
    /// Band of the mean bead width of a frame (`width.mm`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width_mm: Option<[f64; 2]>,
    /// Band of the deepest point below the surface (`depth.max_depth_mm`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_depth_mm: Option<[f64; 2]>,
}

impl Tolerance {
    /// The bands by quantity name, in [`JUDGED`] order.
    pub fn bands(&self) -> Vec<(&'static str, [f64; 2])> {
        let mut out = Vec::new();
        if let Some(b) = self.width_mm {
            out.push(("width_mm", b));
        }
        if let Some(b) = self.max_depth_mm {
            out.push(("max_depth_mm", b));
        }
        out
    }
}

fn default_min_frames() -> u32 {
    3
}

fn default_min_confidence() -> f64 {
    0.5
}

/// The `record` of a stream `start`: store every measured frame under `weld_id` and judge it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordRequest {
    /// 1–128 characters of `A-Za-z0-9._:/-`.
    pub weld_id: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<String>,
    #[serde(default)]
    pub tolerance: Tolerance,
    /// Consecutive frames out of band that open an event (default 3).
    #[serde(default = "default_min_frames")]
    pub min_frames: u32,
    /// Frames whose width confidence is below this are `doubtful` (default 0.5).
    #[serde(default = "default_min_confidence")]
    pub min_confidence: f64,
    /// Add to an existing record of this `weld_id` instead of refusing it.
    #[serde(default)]
    pub append: bool,
}

impl RecordRequest {
    /// Why this record cannot be kept, said as what to change.
    pub fn validate(&self) -> Result<(), String> {
        let id = &self.weld_id;
        if id.is_empty() || id.len() > 128 {
            return Err(format!(
                "record.weld_id must be 1 to 128 characters (it is {})",
                id.len()
            ));
        }
        if let Some(c) = id
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || "._:/-".contains(*c)))
        {
            return Err(format!(
                "record.weld_id may hold only A-Z a-z 0-9 . _ : / - (it holds {c:?})"
            ));
        }
        if self.part.as_ref().is_some_and(|p| p.len() > 256) {
            return Err("record.part must be at most 256 characters".into());
        }
        for (name, [lo, hi]) in self.tolerance.bands() {
            if !lo.is_finite() || !hi.is_finite() || lo > hi {
                return Err(format!(
                    "record.tolerance.{name} must be [low, high] with finite low ≤ high (it is [{lo}, {hi}])"
                ));
            }
        }
        if self.min_frames == 0 || self.min_frames > 10_000 {
            return Err("record.min_frames must be 1 to 10000".into());
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return Err("record.min_confidence must lie in 0–1".into());
        }
        Ok(())
    }
}

/// Where a record stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum WeldStatus {
    /// A stream is writing it.
    Running,
    /// Its stream stopped and the record was judged.
    Done,
    /// Its stream ended without `stop` (the client went away, the service died): every frame
    /// written before the last batch boundary is kept.
    Interrupted,
}

/// The judgement of a record.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every judged quantity stayed in band (no event).
    Pass,
    /// At least one out-of-tolerance event.
    Fail,
    /// Fewer than `min_frames` frames were measured with enough confidence.
    Incomplete,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::Incomplete => "incomplete",
        }
    }
}

/// Statistics of one quantity over a record's confident frames, mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct QuantityStats {
    /// Frames the quantity was measured in (doubtful ones left out).
    pub n: u64,
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// Sample standard deviation (0 for one frame).
    pub std: f64,
    /// 5th and 95th percentiles (linear between order statistics).
    pub p05: f64,
    pub p95: f64,
}

/// A stretch of frames where a quantity stayed out of its band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WeldEvent {
    /// `width_mm` or `max_depth_mm`.
    pub quantity: String,
    /// The first and last frame out of band (`to_*` null while the event is open).
    pub from_seq: u64,
    pub to_seq: Option<u64>,
    pub from_t_ms: Option<f64>,
    pub to_t_ms: Option<f64>,
    /// The machine readings of those frames, when they carried `cnc`.
    pub cnc_from: Option<[f64; 3]>,
    pub cnc_to: Option<[f64; 3]>,
    /// The value farthest outside the band, mm.
    pub worst: f64,
    /// The band it left, mm.
    pub band: [f64; 2],
}

/// One weld's record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Weld {
    pub weld_id: String,
    pub part: Option<String>,
    pub model_id: String,
    pub model_revision: u32,
    /// The stream session that last wrote it.
    pub session_id: String,
    /// RFC 3339 UTC.
    pub started_at: String,
    pub ended_at: Option<String>,
    pub status: WeldStatus,
    /// Frames stored with the record.
    pub frames: u64,
    /// Stored frames with at least one judged quantity measured with enough confidence.
    pub measured: u64,
    /// Stored frames below `min_confidence` or without the quantities (they move no event).
    pub doubtful: u64,
    pub tolerance: Tolerance,
    pub min_frames: u32,
    pub min_confidence: f64,
    /// Per quantity (`width_mm`, `max_depth_mm`) over the confident frames; set when judged.
    pub stats: BTreeMap<String, QuantityStats>,
    pub events: Vec<WeldEvent>,
    /// Null while running, and for a record that was interrupted before it was judged.
    pub verdict: Option<Verdict>,
}

/// One stored frame of a record (a row of `/measurements`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WeldFrame {
    pub seq: u64,
    pub t_ms: Option<f64>,
    pub cnc: Option<[f64; 3]>,
    pub width_mm: Option<f64>,
    pub width_min_mm: Option<f64>,
    pub width_max_mm: Option<f64>,
    pub width_filtered_mm: Option<f64>,
    pub confidence: Option<f64>,
    pub max_depth_mm: Option<f64>,
    /// `position.robot_mm`, when positioning was measured.
    pub position_mm: Option<[f64; 3]>,
    /// The robot's flange pose at this frame (base frame, mm), when the frame carried `robot`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<crate::Transform>,
    /// The seam at this frame in the robot's base frame: the width's two landmarks' midpoint, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seam_base_mm: Option<[f64; 3]>,
    /// The frame's warning codes.
    pub warnings: Vec<String>,
    /// Below `min_confidence` or without the judged quantities: moves no event.
    pub doubtful: bool,
}

/// A page of records, newest first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WeldList {
    pub items: Vec<Weld>,
    /// Pass as `cursor` for the next page; null on the last.
    pub next: Option<String>,
}

/// A page of a record's frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WeldFrames {
    pub items: Vec<WeldFrame>,
    /// Pass as `from_seq` for the next page; null on the last.
    pub next_seq: Option<u64>,
}

/// What the stream's `summary` says of its record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RecordSummary {
    pub weld_id: String,
    pub verdict: Verdict,
    pub events: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(json: &str) -> RecordRequest {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn the_contracts_example_reads_and_bad_records_say_what_to_change() {
        let r = record(
            r#"{"weld_id":"P-1042/seam-3","part":"P-1042","tolerance":{"width_mm":[5.5,6.5],"max_depth_mm":[0.0,0.6]},"min_frames":3,"min_confidence":0.5,"append":false}"#,
        );
        assert!(r.validate().is_ok());
        assert_eq!(
            r.tolerance.bands(),
            vec![("width_mm", [5.5, 6.5]), ("max_depth_mm", [0.0, 0.6])]
        );
        let d = record(r#"{"weld_id":"w1"}"#);
        assert_eq!((d.min_frames, d.min_confidence, d.append), (3, 0.5, false));
        let bad = |json: &str, says: &str| {
            let e = record(json).validate().unwrap_err();
            assert!(e.contains(says), "{json}: {e}");
        };
        bad(r#"{"weld_id":""}"#, "1 to 128");
        bad(r#"{"weld_id":"a b"}"#, "' '");
        bad(
            r#"{"weld_id":"w","tolerance":{"width_mm":[6.5,5.5]}}"#,
            "low ≤ high",
        );
        bad(r#"{"weld_id":"w","min_frames":0}"#, "min_frames");
        bad(r#"{"weld_id":"w","min_confidence":2}"#, "min_confidence");
        assert!(serde_json::from_str::<RecordRequest>(
            r#"{"weld_id":"w","tolerance":{"height_mm":[0,1]}}"#
        )
        .is_err());
    }
}
