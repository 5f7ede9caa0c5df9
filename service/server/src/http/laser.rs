//! The laser routes: the light plane (from tool raises or board poses) and the cross-hair
//! geometry. Owns request parsing and the new revision; the maths is laser_plane.rs's and geometry's.

use axum::extract::{Multipart, State};
use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::Json;
use opencv::prelude::*;
use weldvision_api::{
    CrosshairPoints, CrosshairRequest, CrosshairResult, DeviceGeometry, LaserPlane, Model,
    ModelSource, Problem,
};

use super::error::{off_runtime, ApiError, ApiJson, ApiPath};
use super::revise::revise;
use super::AppState;
use weldvision_api::sha256_hex;
use weldvision_geometry::crosshair::{self, CrosshairInput};
use weldvision_measure::laser_board::BoardPhotos;
use weldvision_measure::laser_plane::{plane_from_offsets, LaserError, LaserImage};
use weldvision_vision::decode::decode_grey;
use weldvision_vision::VisionError;

impl From<LaserError> for ApiError {
    fn from(e: LaserError) -> Self {
        match e {
            LaserError::Invalid(m) => ApiError::invalid(m),
            LaserError::Degenerate(m) => {
                ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, "degenerate_geometry", m)
            }
            LaserError::Pose(p) => p.into(),
            LaserError::Vision(v) => v.into(),
        }
    }
}

/// Calibrate the laser's light plane from images of the line on the flat work surface (or, with
/// `method=board`, across the calibration grid at several board poses).
///
/// With `method=board` (the classic method; `pattern` defaults to the model's) no pose is needed:
/// send one photo of the line across the grid per board pose (`images`) and, optionally, the same
/// poses with the laser off (`boards`, same order and size). The line may be any colour, or grey:
/// it is what the laser adds to the board (the difference of the two photos, or without them
/// the photo's own colour or brightness excess of a thin line), looked for only inside the
/// grid's outline grown by its margin, sub-pixel across it and straight in the undistorted
/// image. Each pose's grid gives its board plane; the line's rays meet it; one plane is fitted
/// over all poses in the camera frame (`n_c`, `d_c`), with stray points and poses that do not
/// fit left out (`per_image[].reason`). `u` is its standard uncertainty (from the points'
/// scatter and the poses' disagreement), `per_image[].offset_mm` each pose's mean distance from
/// it, and `weak_triangulation` warns, with the depth per pixel, when the camera sees the plane
/// at a shallow angle. `n`, `d` (nozzle frame) come with a pose, now or when one is set later.
/// With `rerun=true` the fit is recorded (header `Rerun-Recording`).
///
/// Without `method` (offsets): one image per tool height and `offsets`, how far the tool was
/// raised (away from the surface, along its normal) for each, mm, in the same order. Each
/// image's stripe centres (sub-pixel, per column or row) become undistorted rays from the
/// camera's pose, which meet the work surface shifted by that image's raise; a plane is fitted
/// through all those points in the nozzle frame (least squares inside RANSAC against stray
/// light). `n` is oriented like the work surface's normal (into the surface). This method needs
/// a pose (`/extrinsics`).
///
/// Refused with 422 `degenerate_geometry` when the images cannot fix a plane (fewer than two
/// usable raises or poses, too few line points, all points on one line, all boards facing one
/// way). Creates a new model revision.
#[utoipa::path(
    post, path = "/v1/models/{id}/laser-plane", tag = "laser",
    params(("id" = String, Path, description = "Model id")),
    request_body(content = weldvision_api::LaserPlaneForm, content_type = "multipart/form-data"),
    responses(
        (status = 200, description = "The light plane (stored as a new revision)", body = LaserPlane,
            headers(("Rerun-Recording" = String, description = "With `rerun=true` (board method): where the fit's `.rrd` is, `/v1/sessions/{id}/recording`"))),
        (status = 400, description = "`invalid_parameter`: a field missing or malformed, offsets not matching the images, boards not matching the images", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`; `no_pose` (offsets method only)", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "`revision_conflict`: another change came first; retry", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "`payload_too_large`, `too_many_images`, `image_too_large`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "`unsupported_image`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`degenerate_geometry`, `image_size_mismatch`, `corrupt_image`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn laser_plane(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    mut form: Multipart,
) -> Result<axum::response::Response, ApiError> {
    let (mut uploads, mut offsets) = (Vec::<(String, Vec<u8>)>::new(), None);
    let mut boards = Vec::<(String, Vec<u8>)>::new();
    let (mut method, mut pattern, mut rerun) = (None, None, false);
    while let Some(field) = form.next_field().await? {
        match field.name().unwrap_or_default() {
            name @ ("images" | "boards") => {
                let n = uploads.len() + boards.len();
                let name = name.to_string();
                let upload = super::form::image(field, n, state.limits.max_images, &name).await?;
                if name == "boards" {
                    boards.push(upload);
                } else {
                    uploads.push(upload);
                }
            }
            "offsets" => offsets = Some(field.text().await?),
            "method" => method = Some(field.text().await?),
            "pattern" => pattern = Some(field.text().await?),
            "rerun" => rerun = super::form::rerun_flag(&field.text().await?)?,
            other => {
                return Err(ApiError::invalid(format!(
                    "unknown form field {other:?}; the fields are images (repeated), offsets, method, boards (repeated, method=board), pattern and rerun"
                )))
            }
        }
    }
    if uploads.is_empty() {
        return Err(ApiError::invalid(
            "no images were sent; add one -F images=@line.png per tool height (or board pose)",
        ));
    }
    match method.as_deref().map(str::trim) {
        None | Some("") | Some("offsets") => {
            if !boards.is_empty() {
                return Err(ApiError::invalid(
                    "boards (laser-off photos) go with method=board only; add -F method=board, or leave the boards out",
                ));
            }
        }
        Some("board") => return board(state, id, uploads, boards, pattern, rerun).await,
        Some(other) => {
            return Err(ApiError::invalid(format!(
                "method {other:?} is not known; use offsets (default) or board"
            )))
        }
    }
    let offsets: Vec<f64> = serde_json::from_str(offsets.as_deref().ok_or_else(|| {
        ApiError::invalid("the offsets field is missing; add -F 'offsets=[0,2,4,6]' (mm the tool was raised for each image)")
    })?)
    .map_err(|e| {
        ApiError::invalid(format!(
            "the offsets field is not a JSON array of numbers ({e}); send e.g. [0,2,4,6]"
        ))
    })?;
    let model = state.store.get(&id, None).await?;
    let limits = state.limits.decode;
    let (plane, uploads) = {
        let model = model.clone();
        off_runtime("laser plane", move || {
            let plane = decode_all(&model, &uploads, &limits).and_then(|images| {
                plane_from_offsets(&model, &images, &offsets).map_err(ApiError::from)
            });
            (plane, uploads)
        })
        .await?
    };
    Ok(store_plane(&state, model, plane?, &uploads)
        .await?
        .into_response())
}

/// The board method: the line across the grid at several board poses, each optionally with its
/// laser-off photo. Needs no pose: the plane is found in the camera frame and, when the model has
/// a pose, also given in the nozzle frame.
async fn board(
    state: AppState,
    id: String,
    uploads: Vec<(String, Vec<u8>)>,
    boards: Vec<(String, Vec<u8>)>,
    pattern: Option<String>,
    rerun: bool,
) -> Result<axum::response::Response, ApiError> {
    if !boards.is_empty() && boards.len() != uploads.len() {
        return Err(ApiError::invalid(format!(
            "{} images but {} boards; send one laser-off photo (boards) per laser photo (images), in the same order, or no boards at all",
            uploads.len(),
            boards.len()
        )));
    }
    let model = state.store.get(&id, None).await?;
    let pattern: weldvision_api::Pattern = match pattern.as_deref().map(str::trim) {
        None | Some("") => model.pattern.clone().ok_or_else(|| {
            ApiError::invalid("the model has no pattern; add -F 'pattern={\"kind\":\"chessboard\",\"cols\":8,\"rows\":6,\"square_mm\":40}'")
        })?,
        Some(text) => serde_json::from_str(text).map_err(|e| {
            ApiError::invalid(format!("the pattern field is not a valid pattern ({e})"))
        })?,
    };
    pattern.validate().map_err(ApiError::invalid)?;
    let limits = state.limits.decode;
    let recording = state.rerun.open(&crate::ids::new_id(), rerun)?;
    let (plane, uploads, boards, recording) = {
        let model = model.clone();
        off_runtime("laser plane (board)", move || {
            let plane = decode_boards(&model, &uploads, &boards, &limits).and_then(|photos| {
                let (plane, solve) =
                    weldvision_measure::laser_board::plane_from_boards(&model, &pattern, &photos)?;
                if let Some(rec) = recording.as_ref() {
                    rec.send(crate::debug::light_plane::light_plane_job(
                        &plane, &solve, &photos,
                    ));
                }
                Ok(weldvision_measure::laser_plane::in_nozzle(&model, plane)?)
            });
            let saved = recording.map(|r| (r.id().to_string(), r.finish()));
            (plane, uploads, boards, saved)
        })
        .await?
    };
    let uploads: Vec<(String, Vec<u8>)> = uploads.into_iter().chain(boards).collect();
    let stored = store_plane(&state, model, plane?, &uploads).await?;
    let mut response = stored.into_response();
    let saved = match &recording {
        Some((id, Ok(Some(_)))) => Some(id.as_str()),
        _ => None,
    };
    super::form::recording_header(&mut response, saved);
    Ok(response)
}

/// Decodes the laser photos and their laser-off twins, all of the model's image size.
fn decode_boards(
    model: &Model,
    uploads: &[(String, Vec<u8>)],
    boards: &[(String, Vec<u8>)],
    limits: &weldvision_vision::decode::DecodeLimits,
) -> Result<Vec<BoardPhotos>, ApiError> {
    let size = model.image_size;
    let mut odd = Vec::new();
    let mut decode = |(file, bytes): &(String, Vec<u8>)| -> Result<Mat, ApiError> {
        let m = weldvision_vision::decode::decode_color(file, bytes, limits)?;
        let got = weldvision_api::ImageSize {
            width: m.cols() as u32,
            height: m.rows() as u32,
        };
        if got != size {
            odd.push((file.clone(), got));
        }
        Ok(m)
    };
    let mut photos = Vec::with_capacity(uploads.len());
    for (i, up) in uploads.iter().enumerate() {
        let laser = decode(up)?;
        let board = boards
            .get(i)
            .map(|b| decode(b).map(|m| (b.0.clone(), m)))
            .transpose()?;
        photos.push(BoardPhotos {
            file: up.0.clone(),
            sha256: sha256_hex(&up.1),
            laser,
            board,
        });
    }
    super::form::same_size(size, odd)?;
    Ok(photos)
}

/// Keeps the images and stores the plane as the model's next revision.
async fn store_plane(
    state: &AppState,
    model: Model,
    plane: LaserPlane,
    uploads: &[(String, Vec<u8>)],
) -> Result<Json<LaserPlane>, ApiError> {
    for (_, bytes) in uploads {
        state.images.put(bytes).await?;
    }
    let next = revise(state, model, ModelSource::LaserPlane, |m| {
        m.laser_plane = Some(plane.clone())
    })
    .await?;
    tracing::info!(id = %next.id, revision = next.revision, n_c = ?plane.n_c, d_c = plane.d_c, rms_mm = plane.rms_mm, "light plane set");
    Ok(Json(plane))
}

fn decode_all(
    model: &Model,
    uploads: &[(String, Vec<u8>)],
    limits: &weldvision_vision::decode::DecodeLimits,
) -> Result<Vec<LaserImage>, ApiError> {
    let greys = super::form::grey_images(model.image_size, uploads, limits)?;
    Ok(uploads
        .iter()
        .zip(greys)
        .map(|((file, bytes), grey)| LaserImage {
            file: file.clone(),
            sha256: sha256_hex(bytes),
            grey,
        })
        .collect())
}

/// Camera and laser geometry from the laser cross-hair (structured-light paper, eqs. 1–5 and the
/// laser angles α1..α5): for band-pass cameras that cannot see a calibration grid.
///
/// Give the cross-hair image (base64, upright; the centre and arm ends are found sub-pixel and
/// undistorted) or its five imaged points (centre and the ends of the four arms), the
/// arm lengths measured on the work surface, the lens-to-sensor distance x′, the pixel pitch and
/// the optic's fan angle; the principal point defaults to the model's. Returns where the camera
/// and the laser sit relative to the cross-hair centre. Points that no geometry of the model can
/// produce (arms not straight or not square, lengths inconsistent with any tilt) are refused
/// with 422 `crosshair_inconsistent`, saying which. Stores nothing.
#[utoipa::path(
    post, path = "/v1/models/{id}/crosshair", tag = "laser",
    params(("id" = String, Path, description = "Model id")),
    request_body = CrosshairRequest,
    responses(
        (status = 200, body = CrosshairResult),
        (status = 400, description = "`invalid_parameter`: malformed JSON", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`model_not_found`", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "`unsupported_image`", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "`crosshair_inconsistent`: the numbers fit no camera and laser; `crosshair_not_found`: no cross-hair in the image; `image_size_mismatch`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn crosshair(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(mut body): ApiJson<CrosshairRequest>,
) -> Result<Json<CrosshairResult>, ApiError> {
    let model = state.store.get(&id, None).await?;
    let (p, line_rms_px) = match (body.points, body.image.take()) {
        (Some(points), None) => (points, None),
        (None, Some(text)) => {
            let limits = state.limits.decode;
            let model = model.clone();
            off_runtime("cross-hair", move || crosshair_in_image(&model, &text, &limits))
                .await??
        }
        _ => {
            return Err(ApiError::invalid(
                "give either points (the five imaged points) or image (base64 of the cross-hair image), not both and not neither",
            ))
        }
    };
    let input = CrosshairInput {
        centre_px: p.centre,
        top_px: p.top,
        bottom_px: p.bottom,
        left_px: p.left,
        right_px: p.right,
        l_mm: body.l_mm,
        image_distance_mm: body.image_distance_mm,
        pixel_mm: body.pixel_mm,
        principal_px: body.principal_px.unwrap_or([model.k[0][2], model.k[1][2]]),
        fan_deg: body.fan_deg,
    };
    let (camera, laser) = crosshair::calibrate(&input).map_err(|e| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "crosshair_inconsistent",
            e.to_string(),
        )
    })?;
    Ok(Json(CrosshairResult {
        camera: DeviceGeometry {
            distance_mm: camera.distance_mm,
            height_mm: camera.height_mm,
            tilt_deg: camera.tilt_deg,
            range_mm: camera.range_mm(),
        },
        laser: DeviceGeometry {
            distance_mm: laser.distance_mm,
            height_mm: laser.height_mm,
            tilt_deg: laser.tilt_deg,
            range_mm: laser.range_mm,
        },
        points: p,
        line_rms_px,
    }))
}

/// The cross-hair found in a base64 image of the model's size, its points undistorted through
/// the model's lens into ideal pixels (the closed form assumes a pinhole).
fn crosshair_in_image(
    model: &Model,
    text: &str,
    limits: &weldvision_vision::decode::DecodeLimits,
) -> Result<(CrosshairPoints, Option<[f64; 2]>), ApiError> {
    use base64::Engine;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(text.trim())
        .map_err(|e| {
            ApiError::invalid(format!(
                "image is not base64 ({e}); send the image file's bytes base64-encoded"
            ))
        })?;
    let grey = decode_grey("image", &bytes, limits)?;
    let size = model.image_size;
    if grey.cols() as u32 != size.width || grey.rows() as u32 != size.height {
        return Err(VisionError::ImageSizeMismatch {
            expected: size,
            odd: vec![(
                "image".into(),
                weldvision_api::ImageSize {
                    width: grey.cols() as u32,
                    height: grey.rows() as u32,
                },
            )],
        }
        .into());
    }
    let found = weldvision_vision::laser::crosshair_pixels(&grey)?;
    let camera = weldvision_measure::convert::camera_of(model);
    let ideal = |px: [f64; 2]| -> [f64; 2] {
        match camera.undistort(nalgebra::Point2::new(px[0], px[1])) {
            Some(n) => [
                camera.fx() * n.x + camera.cx(),
                camera.fy() * n.y + camera.cy(),
            ],
            None => px,
        }
    };
    Ok((
        CrosshairPoints {
            centre: ideal(found.centre),
            top: ideal(found.top),
            bottom: ideal(found.bottom),
            left: ideal(found.left),
            right: ideal(found.right),
        },
        Some(found.line_rms_px),
    ))
}
