//! Writing a model's next revision when other requests (or other instances on one database) may
//! write at the same time. Owns the retry on a revision conflict; the changes are the routes'.

use std::time::Duration;

use weldvision_api::{Model, ModelSource};

use super::error::ApiError;
use super::AppState;
use crate::ids::now_rfc3339;
use weldvision_store::StoreError;

/// Attempts before a request gives up with 409 `revision_conflict`.
const ATTEMPTS: u32 = 32;

/// Stores `change` applied to `base` as the model's next revision. When another writer took that
/// revision first, applies the change again to the new latest revision and retries: a route's
/// change sets one part (pose, light plane, scale) computed with the intrinsics, and revisions
/// never change the intrinsics, so the re-applied change is still right; if they did differ, the
/// conflict is reported instead. Returns the stored revision.
pub async fn revise(
    state: &AppState,
    base: Model,
    source: ModelSource,
    change: impl Fn(&mut Model),
) -> Result<Model, ApiError> {
    let mut latest = base.clone();
    for attempt in 0..ATTEMPTS {
        let mut next = latest.clone();
        change(&mut next);
        next.revision = latest.revision + 1;
        next.created_at = now_rfc3339();
        next.source = source;
        match state.store.add_revision(&next).await {
            Ok(()) => return Ok(next),
            Err(StoreError::Conflict { .. }) => {
                // Back off a little, more each time, with jitter, so writers spread out.
                let jitter = (uuid::Uuid::new_v4().as_u128() % 5) as u64;
                let ms = 1 + u64::from(attempt.min(8)) * 2 + jitter;
                tokio::time::sleep(Duration::from_millis(ms)).await;
                latest = state.store.get(&base.id, None).await?;
                if latest.k != base.k
                    || latest.dist != base.dist
                    || latest.image_size != base.image_size
                {
                    break;
                }
            }
            Err(e) => return Err(e.into()),
        }
    }
    Err(StoreError::Conflict {
        id: base.id.clone(),
        revision: latest.revision + 1,
    }
    .into())
}
