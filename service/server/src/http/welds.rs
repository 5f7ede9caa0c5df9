//! Weld-record routes (API.md "Weld records"): the list with its filters and cursor, one record,
//! its frames as JSON pages or streamed CSV, delete. Owns the HTTP side only; records are weld/'s.

use axum::body::{Body, Bytes};
use axum::extract::State;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::Deserialize;
use utoipa::{IntoParams, ToSchema};
use weldvision_api::{Problem, Verdict, Weld, WeldFrame, WeldFrames, WeldList};

use super::error::{ApiError, ApiPath, ApiQuery};
use super::AppState;
use crate::weld::{settle, settle_stale};
use weldvision_store::{WeldQuery, WeldStore};

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct ListParams {
    /// Only this part's records.
    pub part: Option<String>,
    /// `pass`, `fail` or `incomplete`.
    #[param(inline)]
    pub verdict: Option<Verdict>,
    /// RFC 3339 (or a date, `2026-12-17`): records started at or after it.
    pub since: Option<String>,
    /// Records per page (default 100).
    #[param(minimum = 1, maximum = 1000)]
    pub limit: Option<u32>,
    /// The `next` of the previous page.
    pub cursor: Option<String>,
}

/// Weld records, newest first, a page at a time.
#[utoipa::path(
    get, path = "/v1/welds", tag = "welds", params(ListParams),
    responses(
        (status = 200, body = WeldList),
        (status = 400, description = "`bad_cursor`, `invalid_parameter`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list(
    State(state): State<AppState>,
    ApiQuery(p): ApiQuery<ListParams>,
) -> Result<Json<WeldList>, ApiError> {
    let limit = p.limit.unwrap_or(100);
    if !(1..=1000).contains(&limit) {
        return Err(ApiError::invalid(format!(
            "limit must be 1 to 1000 (it is {limit}); page with next"
        )));
    }
    let store = state.records.store.as_ref();
    settle_stale(store).await?;
    let (rows, next) = store
        .list_welds(&WeldQuery {
            part: p.part,
            verdict: p.verdict,
            since: p.since,
            limit,
            cursor: p.cursor,
        })
        .await?;
    Ok(Json(WeldList {
        items: rows.into_iter().map(|(w, _)| w).collect(),
        next,
    }))
}

/// One weld record: its status, counts, tolerance, statistics, events and verdict.
///
/// `weld_id` is path-encoded (`P-1042%2Fseam-3` for `P-1042/seam-3`).
#[utoipa::path(
    get, path = "/v1/welds/{weld_id}", tag = "welds",
    params(("weld_id" = String, Path, description = "The record's weld_id, path-encoded")),
    responses(
        (status = 200, body = Weld),
        (status = 404, description = "`weld_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<Weld>, ApiError> {
    Ok(Json(settle(state.records.store.as_ref(), &id).await?))
}

/// Delete a weld record and its frames.
#[utoipa::path(
    delete, path = "/v1/welds/{weld_id}", tag = "welds",
    params(("weld_id" = String, Path, description = "The record's weld_id, path-encoded")),
    responses(
        (status = 204, description = "Deleted"),
        (status = 404, description = "`weld_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn delete(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<StatusCode, ApiError> {
    state.records.store.delete_weld(&id).await?;
    Ok(StatusCode::NO_CONTENT)
}

/// Formats of a record's frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FramesFormat {
    #[default]
    Json,
    Csv,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[serde(deny_unknown_fields)]
pub struct FramesParams {
    /// `json` (default: a page, `next_seq` for the next) or `csv` (every frame, streamed,
    /// unless `limit` is given).
    #[param(inline)]
    pub format: Option<FramesFormat>,
    /// Frames with `seq` at or after this one.
    #[param(minimum = 0)]
    pub from_seq: Option<i64>,
    /// Frames at most (JSON default 1000; CSV default all).
    #[param(minimum = 1, maximum = 10000)]
    pub limit: Option<u32>,
}

/// Frames read per database query while a CSV is streamed.
const CSV_PAGE: u32 = 5_000;

/// The header line of a record's CSV.
pub const CSV_HEADER: &str = "seq,t_ms,cnc_x,cnc_y,cnc_z,width_mm,width_min_mm,width_max_mm,width_filtered_mm,confidence,max_depth_mm,position_x_mm,position_y_mm,position_z_mm,robot_x_mm,robot_y_mm,robot_z_mm,seam_base_x_mm,seam_base_y_mm,seam_base_z_mm,doubtful,warnings\n";

fn csv_row(f: &WeldFrame) -> String {
    let n = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    let xyz = |v: Option<[f64; 3]>| match v {
        Some([x, y, z]) => format!("{x},{y},{z}"),
        None => ",,".into(),
    };
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
        f.seq,
        n(f.t_ms),
        xyz(f.cnc),
        n(f.width_mm),
        n(f.width_min_mm),
        n(f.width_max_mm),
        n(f.width_filtered_mm),
        n(f.confidence),
        n(f.max_depth_mm),
        xyz(f.position_mm),
        xyz(f.robot.as_ref().map(|r| r.t_mm)),
        xyz(f.seam_base_mm),
        f.doubtful,
        // Codes are snake_case words: no commas or quotes to escape.
        f.warnings.join(";"),
    )
}

/// A record's stored frames: a JSON page, or CSV streamed from the store page by page.
#[utoipa::path(
    get, path = "/v1/welds/{weld_id}/measurements", tag = "welds",
    params(("weld_id" = String, Path, description = "The record's weld_id, path-encoded"), FramesParams),
    responses(
        (status = 200, body = WeldFrames, description = "JSON: a page of frames; CSV (`text/csv`): one row per frame"),
        (status = 400, description = "`invalid_parameter`", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "`weld_not_found`", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn measurements(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiQuery(p): ApiQuery<FramesParams>,
) -> Result<Response, ApiError> {
    let store = state.records.store.clone();
    // 404 for a record that does not exist (an empty page is a record without frames).
    store.get_weld(&id).await?;
    let from_seq = u64::try_from(p.from_seq.unwrap_or(0)).map_err(|_| {
        ApiError::invalid("from_seq must be 0 or more: the first frame's seq to return")
    })?;
    if let Some(limit) = p.limit.filter(|l| !(1..=10_000).contains(l)) {
        return Err(ApiError::invalid(format!(
            "limit must be 1 to 10000 (it is {limit}); page with next_seq, or leave it out of a CSV for every frame"
        )));
    }
    match p.format.unwrap_or_default() {
        FramesFormat::Json => {
            let limit = p.limit.unwrap_or(1000);
            let items: Vec<WeldFrame> = store
                .weld_frames(&id, from_seq, None, limit)
                .await?
                .into_iter()
                .map(|(_, f)| f)
                .collect();
            let next_seq = (items.len() == limit as usize)
                .then(|| items.last().map(|f| f.seq + 1))
                .flatten();
            Ok(Json(WeldFrames { items, next_seq }).into_response())
        }
        FramesFormat::Csv => {
            let total = p.limit.map_or(u64::MAX, u64::from);
            let filename = id.replace(['/', ':'], "_");
            let body = csv_stream(store, id, from_seq, total);
            let mut r = Body::from_stream(body).into_response();
            let h = r.headers_mut();
            h.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/csv; charset=utf-8"),
            );
            if let Ok(v) =
                HeaderValue::from_str(&format!("attachment; filename=\"weld-{filename}.csv\""))
            {
                h.insert(header::CONTENT_DISPOSITION, v);
            }
            Ok(r)
        }
    }
}

/// The CSV's header, then pages of rows read as the client takes them.
fn csv_stream(
    store: std::sync::Arc<dyn WeldStore>,
    id: String,
    from_seq: u64,
    total: u64,
) -> impl futures_util::Stream<Item = Result<Bytes, std::io::Error>> {
    struct Cursor {
        store: std::sync::Arc<dyn WeldStore>,
        id: String,
        from_seq: u64,
        after: Option<u64>,
        left: u64,
        header: bool,
        done: bool,
    }
    let start = Cursor {
        store,
        id,
        from_seq,
        after: None,
        left: total,
        header: true,
        done: false,
    };
    futures_util::stream::unfold(start, |mut c| async move {
        if c.header {
            c.header = false;
            return Some((Ok(Bytes::from_static(CSV_HEADER.as_bytes())), c));
        }
        if c.done || c.left == 0 {
            return None;
        }
        let want = c.left.min(CSV_PAGE as u64) as u32;
        match c.store.weld_frames(&c.id, c.from_seq, c.after, want).await {
            Err(e) => {
                c.done = true;
                Some((Err(std::io::Error::other(e.to_string())), c))
            }
            Ok(page) if page.is_empty() => None,
            Ok(page) => {
                c.left -= page.len() as u64;
                c.done = page.len() < want as usize;
                c.after = page.last().map(|(n, _)| *n);
                let text: String = page.iter().map(|(_, f)| csv_row(f)).collect();
                Some((Ok(Bytes::from(text)), c))
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_csv_row_has_as_many_fields_as_the_header() {
        let f = WeldFrame {
            seq: 7,
            t_ms: Some(70.5),
            cnc: Some([1.0, 2.0, 3.0]),
            width_mm: Some(6.02),
            width_min_mm: None,
            width_max_mm: Some(6.1),
            width_filtered_mm: None,
            confidence: Some(0.9),
            max_depth_mm: None,
            position_mm: None,
            robot: Some(weldvision_api::Transform {
                r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                t_mm: [500.0, 20.0, 300.0],
            }),
            seam_base_mm: None,
            warnings: vec!["no_pose".into(), "edge_lost".into()],
            doubtful: false,
        };
        let row = csv_row(&f);
        assert_eq!(row.split(',').count(), CSV_HEADER.split(',').count());
        assert!(
            row.starts_with(
                "7,70.5,1,2,3,6.02,,6.1,,0.9,,,,,500,20,300,,,,false,no_pose;edge_lost\n"
            ),
            "{row}"
        );
    }
}
