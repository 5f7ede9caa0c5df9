//! The measuring stream's messages (API.md "Stream") and the measurement they carry, shared by
//! `GET /v1/stream` and `POST /v1/models/{id}/measure`. Owns JSON shapes and their checks only.

use serde::{Deserialize, Deserializer, Serialize};
use utoipa::ToSchema;

use crate::common::Warning;

/// What a stream measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Quantity {
    /// Bead width (PAW paper IV-C).
    Width,
    /// Weld-pool depth from a laser line.
    Depth,
    /// The camera's pose on the tool, and in machine coordinates when a frame carries `cnc`.
    Pose,
    /// Target position for robot positioning.
    Position,
}

/// How frames are paced.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum StreamMode {
    /// Every frame is measured; a fast client is slowed by backpressure.
    #[default]
    Lossless,
    /// The newest frame wins; frames that arrive while one is measured are skipped and counted.
    Live,
}

/// Width options of a `start`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WidthRequest {
    /// Two pixels, one on each bead edge (the PAW paper's two clicks); absent: found automatically.
    #[serde(default)]
    pub seeds: Option<[[f64; 2]; 2]>,
    /// Measuring length along the bead from the section nearest the pool, mm (needs a pose);
    /// absent: the whole visible bead behind the pool.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_mm: Option<f64>,
    /// Spacing of the measuring sections along the bead, mm (needs a pose; default 0.5 mm).
    /// Without a pose the sections are 10 px apart along the bead in the image.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_mm: Option<f64>,
}

/// One measuring section across the bead: where it is along the bead and the local width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WidthSection {
    /// Distance along the bead on the work surface from the section nearest the pool, mm
    /// (null without a pose).
    pub along_mm: Option<f64>,
    /// Distance along the bead in the raw image from the section nearest the pool, pixels.
    pub along_px: f64,
    /// Local width on the work surface, mm (null without a pose).
    pub mm: Option<f64>,
    /// Local width in the raw image, pixels.
    pub px: f64,
    /// The section's two edge points, raw pixels (edge 1, edge 2): the edge curves through
    /// consecutive sections, for drawing.
    pub edges_px: [[f64; 2]; 2],
}

/// Bead width of one frame: the mean over the measuring length, its spread and its profile.
/// Every `_mm` field is null without a pose (warning `no_pose`); the `_px` ones are always given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WidthMeasurement {
    /// Mean local width over the measuring length on the work surface, mm.
    pub mm: Option<f64>,
    /// Standard uncertainty of `mm` from the edge fits (the scatter of the edge points about
    /// their curves, over the sections measured), mm.
    pub u_mm: Option<f64>,
    /// Smallest and largest local width, mm.
    pub min_mm: Option<f64>,
    pub max_mm: Option<f64>,
    /// Standard deviation of the local widths, mm.
    pub ripple_mm: Option<f64>,
    /// The per-stream filtered width (a constant-velocity Kalman filter over the frames,
    /// reset after lost frames), mm.
    pub filtered_mm: Option<f64>,
    /// Mean local width in the raw image, pixels.
    pub px: f64,
    pub min_px: f64,
    pub max_px: f64,
    pub ripple_px: f64,
    /// The filtered width in pixels (null on the first frames after a reset).
    pub filtered_px: Option<f64>,
    /// The local widths at the measuring sections, from the section nearest the pool.
    pub profile: Vec<WidthSection>,
    /// The two landmarks (each edge at the middle section), raw pixels.
    pub edges_px: [[f64; 2]; 2],
    /// The two landmarks on the work surface, nozzle frame, mm (null without a pose).
    pub edges_nozzle_mm: Option<[[f64; 3]; 2]>,
    /// The same landmarks in the robot's base frame, mm (with a hand-eye result and `robot`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub edges_base_mm: Option<[[f64; 3]; 2]>,
    /// 0–1: how sure the width is (edge fits' residuals, contrast, agreement with the filter).
    pub confidence: f64,
}

/// A running stream session, as `GET /v1/sessions` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SessionInfo {
    pub session_id: String,
    pub model_id: String,
    pub model_revision: u32,
    /// RFC 3339 UTC.
    pub started_at: String,
    /// Frames received so far.
    pub frames: u64,
}

/// Options of the `depth` quantity.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DepthRequest {
    /// The structured-light paper's reference line: base64 of one image file (PNG, JPEG, BMP,
    /// TIFF) of the laser line on the undisturbed surface before the arc is struck, sent once.
    /// Heights are then measured from that line (at the same place along it) instead of from
    /// the work surface of the pose, which removes plate thickness and warp; profile points
    /// beyond the reference line's ends are left out with the warning `outside_reference`.
    #[serde(default)]
    pub reference: Option<String>,
}

/// What to measure: the body of a stream `start` and of `/measure`'s `request` field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct MeasureRequest {
    /// The model to measure with; for `/measure` it comes from the path and may be left out.
    #[serde(default)]
    pub model_id: Option<String>,
    pub measure: Vec<Quantity>,
    #[serde(default)]
    pub width: Option<WidthRequest>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthRequest>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<crate::PositionRequest>,
    #[serde(default)]
    pub mode: StreamMode,
    /// Log every step of every frame to Rerun.
    #[serde(default)]
    pub rerun: bool,
    /// Keep every measured frame as a weld record and judge it (streams only; API.md "Weld
    /// records").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<crate::RecordRequest>,
}

/// Messages a client sends as text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
// Parsed once per message a client sends as text (a start, then a stop): its size is no cost.
#[allow(clippy::large_enum_variant)]
pub enum ClientMessage {
    Start(MeasureRequest),
    Stop,
}

/// The camera's pose as a stream reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[allow(non_snake_case)]
pub struct PoseMeasurement {
    pub t_nc: [f64; 3],
    pub R_nc: [[f64; 3]; 3],
    /// The camera centre in machine coordinates, when the frame carries `cnc`.
    pub camera_in_machine_mm: Option<[f64; 3]>,
    /// The camera in the robot's base frame, when the model has a hand-eye result (and, for a
    /// camera on the flange, the frame carries `robot`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_in_base: Option<crate::Transform>,
}

/// One frame's result. A quantity not asked for is absent; one asked for but not found in
/// this frame is null, with a warning saying why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Measurement {
    pub seq: u64,
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    #[schema(nullable)]
    pub width: Option<Option<WidthMeasurement>>,
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    #[schema(nullable)]
    pub pose: Option<Option<PoseMeasurement>>,
    /// Weld-pool depth from the laser line; null when no line was found (with a warning).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    #[schema(nullable)]
    pub depth: Option<Option<crate::DepthMeasurement>>,
    /// Where to send the robot; null when no target was found (with a warning).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "present"
    )]
    #[schema(nullable)]
    pub position: Option<Option<crate::PositionMeasurement>>,
    /// Time from the frame's arrival to its result, ms.
    pub latency_ms: f64,
    pub warnings: Vec<Warning>,
}

/// `Some(None)` for a present null, so that absent and null stay apart.
fn present<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
    d: D,
) -> Result<Option<Option<T>>, D::Error> {
    Option::<T>::deserialize(d).map(Some)
}

/// Messages the service sends as text.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMessage {
    Started {
        session_id: String,
        model_revision: u32,
    },
    Measurement(Box<Measurement>),
    Error {
        seq: Option<u64>,
        code: String,
        message: String,
    },
    Summary {
        frames: u64,
        measured: u64,
        skipped: u64,
        errors: u64,
        /// The stream's weld record, judged (when `start` carried one).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        record: Option<crate::RecordSummary>,
    },
}

/// The optional header of an enveloped frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct FrameHeader {
    #[serde(default)]
    pub seq: Option<u64>,
    #[serde(default)]
    pub t_ms: Option<f64>,
    /// The machine's nozzle-tip reading for this frame, mm.
    #[serde(default)]
    pub cnc: Option<[f64; 3]>,
    /// The robot's flange pose in its base frame at this frame (a hand-eye notation, mm): with
    /// the model's hand-eye result the answer adds the base frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<crate::RobotPose>,
    /// The laser range sensor's reading for this frame, mm.
    #[serde(default)]
    pub range_mm: Option<f64>,
    /// The tool touches the work (the laser-ranging paper's resistance circuit).
    #[serde(default)]
    pub contact: Option<bool>,
    /// Raw pixels instead of an image file.
    #[serde(default)]
    pub raw: Option<RawFormat>,
}

/// Raw pixel layout of an enveloped frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RawFormat {
    pub width: u32,
    pub height: u32,
    /// `gray8` (one byte a pixel, row-major) or `gray16` (two bytes a pixel, little-endian,
    /// 12–16 significant bits, row-major; measured at its full depth).
    pub format: String,
}

/// The envelope's magic bytes.
pub const ENVELOPE_MAGIC: &[u8; 4] = b"WVF1";

/// Splits a binary frame message into its header (absent for a bare image file) and payload.
pub fn decode_envelope(msg: &[u8]) -> Result<(Option<FrameHeader>, &[u8]), String> {
    if !msg.starts_with(ENVELOPE_MAGIC) {
        return Ok((None, msg));
    }
    let len = msg
        .get(4..8)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
        .ok_or("the WVF1 envelope is cut short before its header length")?;
    let header = msg.get(8..8 + len).ok_or_else(|| {
        format!(
            "the WVF1 header says {len} bytes but the message is {} bytes",
            msg.len()
        )
    })?;
    let header: FrameHeader = serde_json::from_slice(header)
        .map_err(|e| format!("the WVF1 header is not valid JSON for a frame header: {e}"))?;
    if let Some(raw) = &header.raw {
        if raw.format != "gray8" && raw.format != "gray16" {
            return Err(format!(
                "raw format {:?} is not supported; send \"gray8\" or \"gray16\" (little-endian)",
                raw.format
            ));
        }
    }
    Ok((Some(header), &msg[8 + len..]))
}

/// Builds a WVF1 message from a header and payload.
pub fn encode_envelope(header: &FrameHeader, payload: &[u8]) -> Vec<u8> {
    let json = serde_json::to_vec(header).unwrap_or_default();
    let mut out = Vec::with_capacity(8 + json.len() + payload.len());
    out.extend_from_slice(ENVELOPE_MAGIC);
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(payload);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelopes_round_trip_and_bare_images_pass_through() {
        let h = FrameHeader {
            seq: Some(12),
            cnc: Some([1.0, 2.0, 3.0]),
            ..Default::default()
        };
        let msg = encode_envelope(&h, b"\x89PNG....");
        let (got, payload) = decode_envelope(&msg).unwrap();
        assert_eq!(got, Some(h));
        assert_eq!(payload, b"\x89PNG....");
        assert_eq!(
            decode_envelope(b"\xFF\xD8\xFFjpeg").unwrap(),
            (None, &b"\xFF\xD8\xFFjpeg"[..])
        );
    }

    #[test]
    fn broken_envelopes_say_what_is_wrong() {
        assert!(decode_envelope(b"WVF1\x01")
            .unwrap_err()
            .contains("cut short"));
        assert!(decode_envelope(b"WVF1\x10\x00\x00\x00{}")
            .unwrap_err()
            .contains("says 16 bytes"));
        assert!(decode_envelope(b"WVF1\x02\x00\x00\x00{x")
            .unwrap_err()
            .contains("JSON"));
        let h = FrameHeader {
            raw: Some(RawFormat {
                width: 2,
                height: 2,
                format: "rgb24".into(),
            }),
            ..Default::default()
        };
        assert!(decode_envelope(&encode_envelope(&h, &[0; 12]))
            .unwrap_err()
            .contains("gray8"));
    }

    #[test]
    fn absent_and_null_quantities_stay_apart() {
        let m = Measurement {
            seq: 1,
            width: Some(None),
            pose: None,
            depth: None,
            position: None,
            latency_ms: 1.0,
            warnings: vec![],
        };
        let v = serde_json::to_value(ServerMessage::Measurement(Box::new(m.clone()))).unwrap();
        assert_eq!(v["type"], "measurement");
        assert!(v["width"].is_null() && v.get("width").is_some());
        assert!(v.get("pose").is_none());
        let back: ServerMessage = serde_json::from_value(v).unwrap();
        assert_eq!(back, ServerMessage::Measurement(Box::new(m)));
        let start: ClientMessage = serde_json::from_str(
            r#"{"type":"start","model_id":"m","measure":["width"],"width":{"seeds":[[1,2],[3,4]]},"mode":"live"}"#,
        )
        .unwrap();
        assert!(matches!(
            start,
            ClientMessage::Start(MeasureRequest {
                depth: None,
                position: None,
                mode: StreamMode::Live,
                ..
            })
        ));
    }
}

/// The multipart form of `POST /v1/models/{id}/measure` (for the OpenAPI document).
#[derive(Debug, ToSchema)]
#[allow(dead_code)]
pub struct MeasureForm {
    /// One frame: an image file, or a `WVF1` envelope.
    #[schema(value_type = String, format = Binary)]
    pub image: Vec<u8>,
    /// What to measure, as JSON (`MeasureRequest` without `model_id`); default `{"measure":["width"]}`.
    #[schema(value_type = Option<String>)]
    pub request: Option<String>,
}
