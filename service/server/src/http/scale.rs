//! The positioning route of API.md: `POST /v1/models/{id}/scale`, the teaching calibration of the
//! laser-ranging paper. Owns form parsing and the new revision; the maths is positioning.rs's.

use axum::extract::{Multipart, State};
use axum::http::StatusCode;
use axum::Json;
use weldvision_api::{Model, ModelSource, Problem, Scale};

use super::error::{off_runtime, ApiError, ApiPath};
use super::revise::revise;
use super::AppState;
use weldvision_measure::positioning::{teach, teach_from_distances, PositioningError};

/// How the marks were given.
enum Layout {
    Marks(Vec<[f64; 2]>),
    Distances(Vec<(usize, usize, f64)>),
}
use weldvision_vision::decode::decode_grey;

impl From<PositioningError> for ApiError {
    fn from(e: PositioningError) -> Self {
        match e {
            PositioningError::Invalid(m) => ApiError::invalid(m),
            PositioningError::MarksNotFound(m) => {
                ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "marks_not_found", m)
            }
            PositioningError::Unmatched(m) => {
                ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "marks_unmatched", m)
            }
            PositioningError::Vision(v) => v.into(),
        }
    }
}

/// Teach the positioning scale (laser-ranging paper, section 3) from one image of marks on the
/// face at the working distance.
///
/// `marks` gives each mark's world `[x, y]` on the face in mm (mark 0 is the origin; y along the
/// image's downward direction when the camera is square), or `distances` the measured distance
/// of mark pairs `[[m, n, mm], …]` (the paper's D_mn; the image must then show the marks only,
/// at most 8), `range_mm` the laser's reading, and
/// `origin` the robot coordinates of mark 0. The image is binarised with Otsu's threshold, each
/// dark blob's centroid found, the blobs matched to the layout whatever its position, rotation
/// and scale in the image (extra blobs ignored), and F computed as the mean over mark pairs
/// (eq. 13) and by a least-squares similarity fit, with each mark's residual. With four or more
/// marks not on one line the face's pose is solved as well, so positions of a tilted face take
/// the ray ∩ face-plane path. Creates a new model revision.
#[utoipa::path(
    post, path = "/v1/models/{id}/scale", tag = "positioning",
    params(("id" = String, Path, description = "Model id")),
    request_body(content = weldvision_api::ScaleForm, content_type = "multipart/form-data"),
    responses(
        (status = 200, description = "The scale (stored as a new revision)", body = Scale),
        (status = 400, description = "`invalid_parameter`: a field missing or malformed, a zero or negative range", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`revision_conflict`", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "`payload_too_large`, `image_too_large`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "`unsupported_image`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`marks_not_found`, `marks_unmatched`, `image_size_mismatch`, `corrupt_image`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn scale(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    mut form: Multipart,
) -> Result<Json<Scale>, ApiError> {
    let (mut image, mut marks, mut range, mut origin) = (None, None, None, None);
    let mut distances = None;
    while let Some(field) = form.next_field().await? {
        match field.name().unwrap_or_default() {
            "image" => {
                let file = field.file_name().unwrap_or("image").to_string();
                image = Some((file, field.bytes().await?.to_vec()));
            }
            "marks" => marks = Some(field.text().await?),
            "distances" => distances = Some(field.text().await?),
            "range_mm" => range = Some(field.text().await?),
            "origin" => origin = Some(field.text().await?),
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown form field {other:?}; the fields are image, marks (or distances), range_mm and origin"
                )))
            }
        }
    }
    let (file, bytes) = image.ok_or_else(|| {
        ApiError::invalid("the image field is missing; add -F image=@marks.png (the marks on the face at the working distance)")
    })?;
    let layout = match (marks.as_deref(), distances.as_deref()) {
        (Some(text), None) => Layout::Marks(serde_json::from_str(text).map_err(|e| {
            ApiError::invalid(format!(
                "marks is not a JSON array of [x, y] pairs in mm ({e}); send e.g. [[0,0],[30,0],[0,30]]"
            ))
        })?),
        (None, Some(text)) => {
            let rows: Vec<(usize, usize, f64)> = serde_json::from_str(text).map_err(|e| {
                ApiError::invalid(format!(
                    "distances is not a JSON array of [m, n, mm] ({e}); send e.g. [[0,1,30],[0,2,20],[1,2,36.06]]"
                ))
            })?;
            Layout::Distances(rows)
        }
        (None, None) => {
            return Err(ApiError::invalid(
                "the marks field is missing; add -F 'marks=[[0,0],[30,0],[0,30],[30,30]]' (world x, y of each mark, mm) or -F 'distances=[[0,1,30],…]'",
            ))
        }
        (Some(_), Some(_)) => {
            return Err(ApiError::invalid(
                "give marks or distances, not both",
            ))
        }
    };
    let range_mm: f64 = range
        .as_deref()
        .ok_or_else(|| {
            ApiError::invalid(
                "the range_mm field is missing; add -F range_mm=200 (the laser's reading, mm)",
            )
        })?
        .trim()
        .parse()
        .map_err(|e| {
            ApiError::invalid(format!(
                "range_mm is not a number ({e}); send the laser's reading in mm"
            ))
        })?;
    let origin: [f64; 3] = serde_json::from_str(origin.as_deref().ok_or_else(|| {
        ApiError::invalid("the origin field is missing; add -F 'origin=[512,-140,310]' (robot x, y, z of mark 0, mm)")
    })?)
    .map_err(|e| {
        ApiError::invalid(format!(
            "origin is not a JSON array [x, y, z] in mm ({e}); send the robot coordinates of mark 0"
        ))
    })?;
    let model = state.store.get(&id, None).await?;
    let limits = state.limits.decode;
    let (result, bytes) = {
        let model = model.clone();
        off_runtime("scale", move || {
            let result = decode_grey(&file, &bytes, &limits)
                .map_err(ApiError::from)
                .and_then(|grey| {
                    check_size(&model, &file, &grey)?;
                    match &layout {
                        Layout::Marks(marks) => teach(&model, &grey, marks, range_mm, origin),
                        Layout::Distances(pairs) => {
                            teach_from_distances(&model, &grey, pairs, range_mm, origin)
                        }
                    }
                    .map_err(ApiError::from)
                });
            (result, bytes)
        })
        .await?
    };
    let scale = result?;
    state.images.put(&bytes).await?;
    let next = revise(&state, model, ModelSource::Scale, |m| {
        m.scale = Some(scale.clone())
    })
    .await?;
    tracing::info!(id = %next.id, revision = next.revision, f = scale.f_px_per_mm, rms_mm = scale.rms_mm, "scale taught");
    Ok(Json(scale))
}

fn check_size(model: &Model, file: &str, grey: &opencv::core::Mat) -> Result<(), ApiError> {
    use opencv::prelude::*;
    let size = model.image_size;
    if grey.cols() as u32 != size.width || grey.rows() as u32 != size.height {
        return Err(weldvision_vision::VisionError::ImageSizeMismatch {
            expected: size,
            odd: vec![(
                file.to_string(),
                weldvision_api::ImageSize {
                    width: grey.cols() as u32,
                    height: grey.rows() as u32,
                },
            )],
        }
        .into());
    }
    Ok(())
}
