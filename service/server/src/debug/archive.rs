//! Finished recordings copied into the database every replica shares (with `--images-in-db`),
//! so that any replica serves `GET /v1/sessions/{id}/recording`; the newest `--rerun-keep` are
//! kept there as on disk. Owns the copying; the files and their retention are mod.rs's.

use std::path::PathBuf;
use std::sync::Arc;

use tokio::sync::mpsc;
use weldvision_store::{SqlStore, StoreError};

/// The copier of finished recordings into the shared store (cheap to clone).
#[derive(Debug, Clone)]
pub struct Archive {
    tx: mpsc::UnboundedSender<(String, PathBuf)>,
    store: Arc<SqlStore>,
}

impl Archive {
    /// Starts the task that copies each finished recording and prunes beyond `keep`; needs a
    /// Tokio runtime.
    pub fn start(store: Arc<SqlStore>, keep: usize) -> Self {
        let (tx, mut rx) = mpsc::unbounded_channel::<(String, PathBuf)>();
        let copier = store.clone();
        tokio::spawn(async move {
            while let Some((id, path)) = rx.recv().await {
                let copied = match tokio::fs::read(&path).await {
                    Ok(bytes) => copier
                        .put_recording(&id, &bytes, crate::weld::now_ms())
                        .await
                        .map_err(|e| e.to_string()),
                    Err(e) => Err(e.to_string()),
                };
                match copied {
                    Ok(()) => {
                        if let Err(e) = copier.prune_recordings(keep).await {
                            tracing::warn!(error = %e, "old recordings not pruned from the database");
                        }
                    }
                    Err(e) => {
                        tracing::warn!(session_id = %id, error = %e, "recording not copied to the database: only this replica serves it")
                    }
                }
            }
        });
        Self { tx, store }
    }

    /// Queues a finished recording for copying (never blocks).
    pub(super) fn offer(&self, id: &str, path: PathBuf) {
        let _ = self.tx.send((id.to_string(), path));
    }

    /// A recording another replica (or this one) finished, from the database.
    pub async fn get(&self, id: &str) -> Result<Option<Vec<u8>>, StoreError> {
        self.store.get_recording(id).await
    }
}
