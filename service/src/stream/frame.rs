//! One binary stream message to a grey frame: the WVF1 envelope or a bare image file, raw gray8
//! or an encoded image, checked against the pinned model's size. Owns frame errors' codes.

use std::time::Instant;

use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;
use weldvision_api::{decode_envelope, FrameHeader, ImageSize};

use crate::vision::decode::{decode_gray, DecodeLimits};
use crate::vision::VisionError;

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
        let want = raw.width as usize * raw.height as usize;
        if payload.len() != want {
            return Err(FrameError {
                code: "invalid_envelope",
                message: format!(
                    "a gray8 frame of {}×{} needs {want} bytes, got {}",
                    raw.width,
                    raw.height,
                    payload.len()
                ),
            });
        }
        let flat = Mat::from_slice(payload).map_err(|e| FrameError {
            code: "measurement_failed",
            message: e.message,
        })?;
        let mat = flat
            .reshape(1, raw.height as i32)
            .and_then(|m| m.try_clone())
            .map_err(|e| FrameError {
                code: "measurement_failed",
                message: e.message,
            })?;
        debug_assert_eq!(mat.typ(), CV_8UC1);
        return Ok(mat);
    }
    let mat = decode_gray(&format!("frame {seq}"), payload, limits)?;
    if (mat.cols() as u32, mat.rows() as u32) != (size.width, size.height) {
        return Err(mismatch(mat.cols() as u32, mat.rows() as u32));
    }
    Ok(mat)
}
