//! Storage for weldvision: camera models and their revisions, content-addressed images and weld
//! records in SQLite or PostgreSQL.
//!
//! Behind the [`ModelStore`] and [`WeldStore`] traits; knows nothing of HTTP or of how a model
//! was computed.

pub mod images;
pub mod open;
pub mod sql;
pub mod welds;

use std::future::Future;
use std::pin::Pin;

use weldvision_api::{Model, ModelSummary, RevisionInfo};

pub use images::ImageStore;
pub use sql::{Backend, SqlStore};
pub use welds::{WeldQuery, WeldStore};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("model {0:?} does not exist")]
    ModelNotFound(String),
    #[error("model {id:?} has no revision {revision}")]
    RevisionNotFound { id: String, revision: u32 },
    #[error("revision {revision} of model {id:?} was written by another request first; read the model again and retry")]
    Conflict { id: String, revision: u32 },
    #[error("the new revision of model {0:?} holds a number that is not finite (an input so large that the result overflowed, or a degenerate computation); nothing was stored: send inputs of a sane size")]
    NotRepresentable(String),
    #[error("weld record {0:?} does not exist")]
    WeldNotFound(String),
    #[error("weld record {0:?} exists already: choose another weld_id, or set \"append\": true in the record to add to it")]
    WeldExists(String),
    #[error("weld record {0:?} is being written by another stream; wait for it to stop")]
    WeldRunning(String),
    #[error("cursor {0:?} is not one this service gave out: pass the `next` of the previous page, or leave it out for the first")]
    BadCursor(String),
    #[error("stored image {0} is missing")]
    ImageMissing(String),
    #[error("database error: {0}")]
    Database(String),
    /// The database could not be opened at start; the message says what to change.
    #[error("{0}")]
    Open(String),
    #[error("storage I/O error: {0}")]
    Io(#[from] std::io::Error),
    #[error("stored model is unreadable: {0}")]
    Corrupt(String),
}

impl From<sqlx::Error> for StoreError {
    fn from(e: sqlx::Error) -> Self {
        StoreError::Database(e.to_string())
    }
}

impl From<sqlx::migrate::MigrateError> for StoreError {
    fn from(e: sqlx::migrate::MigrateError) -> Self {
        StoreError::Database(e.to_string())
    }
}

pub type StoreFuture<'a, T> = Pin<Box<dyn Future<Output = Result<T, StoreError>> + Send + 'a>>;

/// Where camera models live. Revisions are immutable: a change is a new revision.
pub trait ModelStore: Send + Sync {
    /// Whether the store answers (for `/readyz`).
    fn ping(&self) -> StoreFuture<'_, ()>;
    /// Stores a new model as its revision 1 (`model.revision` must be 1).
    fn create<'a>(&'a self, model: &'a Model) -> StoreFuture<'a, ()>;
    /// Stores `model` as the next revision of its model; fails with `Conflict` when
    /// another writer took that revision number first.
    fn add_revision<'a>(&'a self, model: &'a Model) -> StoreFuture<'a, ()>;
    /// The latest revision, or the one asked for.
    fn get<'a>(&'a self, id: &'a str, revision: Option<u32>) -> StoreFuture<'a, Model>;
    fn list(&self) -> StoreFuture<'_, Vec<ModelSummary>>;
    fn revisions<'a>(&'a self, id: &'a str) -> StoreFuture<'a, Vec<RevisionInfo>>;
    /// Removes a model and all its revisions.
    fn delete<'a>(&'a self, id: &'a str) -> StoreFuture<'a, ()>;
    /// Keeps an image's bytes under their SHA-256 (a no-op when already kept), for
    /// `--images-in-db`.
    fn put_image<'a>(&'a self, sha: &'a str, bytes: &'a [u8]) -> StoreFuture<'a, ()>;
    fn get_image<'a>(&'a self, sha: &'a str) -> StoreFuture<'a, Option<Vec<u8>>>;
}
