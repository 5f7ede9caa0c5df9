//! One binary stream message to a grey frame: the WVF1 envelope or a bare image file, raw gray8
//! or gray16 or an encoded image (16-bit PNG and TIFF kept at their depth), checked against the pinned model's size. Owns frame errors' codes.

use std::time::Instant;

use opencv::core::{Mat, CV_16UC1, CV_8UC1};
use opencv::prelude::*;
use weldvision_api::{decode_envelope, FrameHeader, ImageSize};

use weldvision_vision::decode::{decode_grey_frame, DecodeLimits};
use weldvision_vision::region::{DecodedPart, Region};
use weldvision_vision::VisionError;

/// A frame as it arrived, its envelope already read.
pub struct Incoming {
    pub seq: u64,
    pub bytes: axum::body::Bytes,
    /// The envelope header and where the payload starts, or why the envelope is bad.
    pub parsed: Result<(Option<FrameHeader>, usize), FrameError>,
    pub arrived: Instant,
    /// Counts the frame in `weldvision_stream_frames_in_flight` until it is answered or dropped.
    pub in_flight: InFlight,
}

/// One frame received and not yet answered (or skipped): the gauge goes down when it drops.
pub struct InFlight(());

impl InFlight {
    pub fn new() -> Self {
        crate::telemetry::METRICS.frames_in_flight.inc();
        Self(())
    }
}

impl Default for InFlight {
    fn default() -> Self {
        Self::new()
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        crate::telemetry::METRICS.frames_in_flight.dec();
    }
}

/// A frame the stream could not use: answered with an `error` message, the stream goes on.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameError {
    pub code: &'static str,
    pub message: String,
}

impl From<VisionError> for FrameError {
    fn from(e: VisionError) -> Self {
        let code = match &e {
            VisionError::UnsupportedImage { .. } => "unsupported_image",
            VisionError::CorruptImage { .. } => "corrupt_image",
            VisionError::ImageTooLarge { .. } => "image_too_large",
            VisionError::ImageSizeMismatch { .. } => "frame_size_mismatch",
            _ => "measurement_failed",
        };
        Self {
            code,
            message: e.to_string(),
        }
    }
}

/// The header (if enveloped) of a frame message and where its payload starts.
pub fn split(bytes: &[u8]) -> Result<(Option<FrameHeader>, usize), FrameError> {
    decode_envelope(bytes)
        .map(|(h, payload)| (h, bytes.len() - payload.len()))
        .map_err(|message| FrameError {
            code: "invalid_envelope",
            message,
        })
}

/// Decodes a frame's payload to 8-bit grey of exactly `size`.
pub fn decode(
    seq: u64,
    header: Option<&FrameHeader>,
    payload: &[u8],
    size: ImageSize,
    limits: &DecodeLimits,
) -> Result<Mat, FrameError> {
    let mut mat = Mat::default();
    decode_into(seq, header, payload, size, limits, None, &mut mat)?;
    Ok(mat)
}

/// As [`decode`] into `out` (reused when it already is a Mat of the frame's size), a JPEG only
/// in `region` when one is given: the coverage says what was decoded (`None`: all of it).
pub fn decode_into(
    seq: u64,
    header: Option<&FrameHeader>,
    payload: &[u8],
    size: ImageSize,
    limits: &DecodeLimits,
    region: Option<&Region>,
    out: &mut Mat,
) -> Result<Option<DecodedPart>, FrameError> {
    let mismatch = |w: u32, h: u32| {
        FrameError {
        code: "frame_size_mismatch",
        message: format!("frame {seq} is {w}×{h} but the model was calibrated at {size}; send frames of the calibrated camera at its resolution"),
    }
    };
    if let Some(raw) = header.and_then(|h| h.raw.as_ref()) {
        if (raw.width, raw.height) != (size.width, size.height) {
            return Err(mismatch(raw.width, raw.height));
        }
        let deep = raw.format == "gray16";
        let want = raw.width as usize * raw.height as usize * if deep { 2 } else { 1 };
        if payload.len() != want {
            return Err(FrameError {
                code: "invalid_envelope",
                message: format!(
                    "a {} frame of {}×{} needs {want} bytes, got {}",
                    raw.format,
                    raw.width,
                    raw.height,
                    payload.len()
                ),
            });
        }
        let failed = |e: opencv::Error| FrameError {
            code: "measurement_failed",
            message: e.message,
        };
        if deep {
            // Into `out`'s own buffer when it already has the size (no allocation per frame),
            // little-endian on the wire, whatever this machine's order.
            let (w, h) = (raw.width as i32, raw.height as i32);
            if out.rows() != h || out.cols() != w || out.typ() != CV_16UC1 || !out.is_continuous() {
                *out = Mat::new_rows_cols_with_default(h, w, CV_16UC1, 0.into()).map_err(failed)?;
            }
            let px = out.data_typed_mut::<u16>().map_err(failed)?;
            for (p, b) in px.iter_mut().zip(payload.chunks_exact(2)) {
                *p = u16::from_le_bytes([b[0], b[1]]);
            }
            return Ok(None);
        }
        let flat = Mat::from_slice(payload).map_err(failed)?;
        // Into `out`'s own buffer when it already has the size: no allocation per frame.
        flat.reshape(1, raw.height as i32)
            .and_then(|m| m.copy_to(out))
            .map_err(failed)?;
        debug_assert_eq!(out.typ(), CV_8UC1);
        return Ok(None);
    }
    let coverage = decode_grey_frame(&format!("frame {seq}"), payload, limits, region, out)?;
    if (out.cols() as u32, out.rows() as u32) != (size.width, size.height) {
        return Err(mismatch(out.cols() as u32, out.rows() as u32));
    }
    Ok(coverage)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use weldvision_api::{encode_envelope, RawFormat};

    const SIZE: ImageSize = ImageSize {
        width: 8,
        height: 6,
    };

    /// Envelope-shaped bytes: the magic, a length that may lie, a header that may not be JSON
    /// or may be a frame header with odd values, then a payload.
    fn envelope() -> impl Strategy<Value = Vec<u8>> {
        let header = prop_oneof![
            prop::collection::vec(any::<u8>(), 0..64),
            (
                prop::option::of(any::<u64>()),
                prop::option::of(any::<[f64; 3]>()),
                prop::option::of((0u32..20, 0u32..20, "gray8|gray16|rgb8|.{0,4}")),
            )
                .prop_map(|(seq, cnc, raw)| {
                    serde_json::to_vec(&serde_json::json!({
                        "seq": seq,
                        "cnc": cnc.map(|c| c.map(|x| if x.is_finite() { x } else { 0.0 })),
                        "raw": raw.map(|(w, h, f)| serde_json::json!({"width": w, "height": h, "format": f})),
                    }))
                    .unwrap_or_default()
                }),
        ];
        (
            header,
            prop::option::of(any::<u32>()),
            prop::collection::vec(any::<u8>(), 0..80),
        )
            .prop_map(|(header, lie, payload)| {
                let mut m = b"WVF1".to_vec();
                m.extend(lie.unwrap_or(header.len() as u32).to_le_bytes());
                m.extend(header);
                m.extend(payload);
                m
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(2000),
            failure_persistence: None,
            ..ProptestConfig::default()
        })]

        /// Any message: split and decode answer Ok or a FrameError with a known code, never panic.
        #[test]
        fn any_message_is_answered_not_panicked_on(
            msg in prop_oneof![prop::collection::vec(any::<u8>(), 0..200), envelope()]
        ) {
            let limits = DecodeLimits::default();
            match split(&msg) {
                Ok((header, offset)) => {
                    prop_assert!(offset <= msg.len());
                    if let Err(e) = decode(0, header.as_ref(), &msg[offset..], SIZE, &limits) {
                        prop_assert!(
                            ["invalid_envelope", "frame_size_mismatch", "unsupported_image", "corrupt_image", "image_too_large"].contains(&e.code),
                            "{} {}", e.code, e.message
                        );
                    }
                }
                Err(e) => prop_assert_eq!(e.code, "invalid_envelope"),
            }
        }

        /// A well-formed envelope gives back its header and payload exactly; a raw gray8 frame of
        /// the model's size decodes to those pixels.
        #[test]
        fn well_formed_envelopes_round_trip(seq in any::<u64>(), pixels in prop::collection::vec(any::<u8>(), 48)) {
            let header = FrameHeader {
                seq: Some(seq),
                raw: Some(RawFormat { width: 8, height: 6, format: "gray8".into() }),
                ..Default::default()
            };
            let msg = encode_envelope(&header, &pixels);
            let (got, offset) = split(&msg).unwrap();
            prop_assert_eq!(got.as_ref(), Some(&header));
            prop_assert_eq!(&msg[offset..], &pixels[..]);
            let mat = decode(seq, got.as_ref(), &msg[offset..], SIZE, &DecodeLimits::default()).unwrap();
            prop_assert_eq!(mat.data_bytes().unwrap(), &pixels[..]);
        }

        /// A raw gray16 frame decodes to its little-endian counts, all 16 bits of them.
        #[test]
        fn gray16_frames_keep_their_counts(counts in prop::collection::vec(any::<u16>(), 48)) {
            let header = FrameHeader {
                raw: Some(RawFormat { width: 8, height: 6, format: "gray16".into() }),
                ..Default::default()
            };
            let payload: Vec<u8> = counts.iter().flat_map(|c| c.to_le_bytes()).collect();
            let msg = encode_envelope(&header, &payload);
            let (got, offset) = split(&msg).unwrap();
            let mat = decode(0, got.as_ref(), &msg[offset..], SIZE, &DecodeLimits::default()).unwrap();
            prop_assert_eq!(mat.typ(), CV_16UC1);
            prop_assert_eq!(mat.data_typed::<u16>().unwrap(), &counts[..]);
            // One byte short says what it needs.
            let e = decode(0, got.as_ref(), &msg[offset + 1..], SIZE, &DecodeLimits::default()).unwrap_err();
            prop_assert_eq!(e.code, "invalid_envelope");
            prop_assert!(e.message.contains("gray16 frame of 8×6 needs 96 bytes"), "{}", e.message);
        }
    }
}
