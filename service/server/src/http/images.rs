//! `GET /v1/images/{sha256}`: a stored input image (calibration views, pose and plane images),
//! by the key the model's reports give. Owns serving the bytes; never changes the store.

use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};
use weldvision_api::Problem;

use super::error::{ApiError, ApiPath};
use super::AppState;
use weldvision_vision::decode::ImageFormat;

/// One stored input image, as uploaded (e.g. `per_view[i].sha256` of a calibration), so a
/// client can draw the detected corners and residuals over it.
#[utoipa::path(
    get, path = "/v1/images/{sha256}", tag = "models",
    params(("sha256" = String, Path, description = "The image's SHA-256, as the model's reports give it")),
    responses(
        (status = 200, description = "The image file as uploaded, in its own format", content(
            (super::FileBytes = "image/png"), (super::FileBytes = "image/jpeg"),
            (super::FileBytes = "image/bmp"), (super::FileBytes = "image/tiff"),
        )),
        (status = 404, description = "`image_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn image(
    State(state): State<AppState>,
    ApiPath(sha): ApiPath<String>,
) -> Result<Response, ApiError> {
    let bytes = state.images.get(&sha).await?;
    let kind = match ImageFormat::sniff(&bytes) {
        Some(ImageFormat::Png) => "image/png",
        Some(ImageFormat::Jpeg) => "image/jpeg",
        Some(ImageFormat::Bmp) => "image/bmp",
        Some(ImageFormat::Tiff) => "image/tiff",
        None => "application/octet-stream",
    };
    Ok((
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "public, max-age=31536000, immutable"),
        ],
        bytes,
    )
        .into_response())
}
