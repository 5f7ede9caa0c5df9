//! What the multipart routes share: a repeated image field under the image-count limit, the
//! uploads decoded to grey at the model's image size, the `rerun` flag, and the
//! `Rerun-Recording` header of an answer that was recorded. Owns these small parsers and their
//! messages.

use axum::extract::multipart::Field;
use axum::http::{HeaderValue, StatusCode};
use axum::response::Response;

use opencv::core::Mat;
use opencv::prelude::*;
use weldvision_api::ImageSize;
use weldvision_vision::decode::{decode_grey, DecodeLimits};
use weldvision_vision::VisionError;

use super::error::ApiError;

/// Every upload decoded to 8-bit grey, in order; refused with 422 `image_size_mismatch` naming
/// each file not of the model's `size`.
pub fn grey_images(
    size: ImageSize,
    uploads: &[(String, Vec<u8>)],
    limits: &DecodeLimits,
) -> Result<Vec<Mat>, ApiError> {
    let mut out = Vec::with_capacity(uploads.len());
    let mut odd = Vec::new();
    for (file, bytes) in uploads {
        let grey = decode_grey(file, bytes, limits)?;
        let got = ImageSize {
            width: grey.cols() as u32,
            height: grey.rows() as u32,
        };
        if got != size {
            odd.push((file.clone(), got));
        }
        out.push(grey);
    }
    same_size(size, odd)?;
    Ok(out)
}

/// Refuses the request when any image (`odd`: file and size) is not of the model's size.
pub fn same_size(expected: ImageSize, odd: Vec<(String, ImageSize)>) -> Result<(), ApiError> {
    if odd.is_empty() {
        return Ok(());
    }
    Err(VisionError::ImageSizeMismatch { expected, odd }.into())
}

/// One file of a repeated image field: its name (or `{default}{count}`) and bytes, refused with
/// 413 `too_many_images` when `count` files already came and `max` is the limit.
pub async fn image(
    field: Field<'_>,
    count: usize,
    max: usize,
    default: &str,
) -> Result<(String, Vec<u8>), ApiError> {
    if count >= max {
        return Err(ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_many_images",
            format!("at most {max} images (max_images); send fewer"),
        ));
    }
    let file = field
        .file_name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("{default}{count}"));
    Ok((file, field.bytes().await?.to_vec()))
}

/// The `rerun` form field: `true`/`1` or `false`/`0`/empty.
pub fn rerun_flag(text: &str) -> Result<bool, ApiError> {
    match text.trim() {
        "true" | "1" => Ok(true),
        "false" | "0" | "" => Ok(false),
        other => Err(ApiError::invalid(format!(
            "the rerun field is {other:?}; send rerun=true or rerun=false"
        ))),
    }
}

/// Adds `Rerun-Recording: /v1/sessions/{id}/recording` to `response` when the recording `id`
/// was saved.
pub fn recording_header(response: &mut Response, recorded: Option<&str>) {
    if let Some(id) = recorded {
        if let Ok(v) = HeaderValue::from_str(&format!("/v1/sessions/{id}/recording")) {
            response.headers_mut().insert("rerun-recording", v);
        }
    }
}
