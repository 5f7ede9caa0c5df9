//! Storage for weldvision: camera models and their revisions, content-addressed images, weld
//! records, running sessions' live feed and finished recordings in SQLite or PostgreSQL.
//!
//! Behind the [`ModelStore`] and [`WeldStore`] traits; knows nothing of HTTP or of how a model
//! was computed.
#![warn(missing_docs)]

mod images;
mod live;
mod open;
mod sql;
mod welds;

use std::future::Future;
use std::pin::Pin;

use weldvision_api::{Model, ModelSummary, RevisionInfo};

pub use images::ImageStore;
pub use live::{LiveListener, LiveSession, CHANNEL as LIVE_CHANNEL, MAX_INLINE as LIVE_MAX_INLINE};
pub use sql::{Backend, SqlStore};
pub use welds::{WeldQuery, WeldStore};

/// Why a storage operation failed.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The model asked for does not exist.
    #[error("model {0:?} does not exist")]
    ModelNotFound(String),
    /// The model exists but has no revision of that number.
    #[error("model {id:?} has no revision {revision}")]
    RevisionNotFound {
        /// The model's id.
        id: String,
        /// The revision asked for.
        revision: u32,
    },
    /// Another writer stored that revision of the model first.
    #[error("revision {revision} of model {id:?} was written by another request first; read the model again and retry")]
    Conflict {
        /// The model's id.
        id: String,
        /// The revision both writers meant to store.
        revision: u32,
    },
    /// A new model revision or weld record (its id) would not read back as written (a number in
    /// it is not finite); nothing was stored.
    #[error("the new revision of model {0:?} holds a number that is not finite (an input so large that the result overflowed, or a degenerate computation); nothing was stored: send inputs of a sane size")]
    NotRepresentable(String),
    /// The weld record does not exist (for appended frames: or is no longer running).
    #[error("weld record {0:?} does not exist")]
    WeldNotFound(String),
    /// A weld record of that id exists already and `append` was not asked for.
    #[error("weld record {0:?} exists already: choose another weld_id, or set \"append\": true in the record to add to it")]
    WeldExists(String),
    /// The weld record is running: another stream is writing it.
    #[error("weld record {0:?} is being written by another stream; wait for it to stop")]
    WeldRunning(String),
    /// The page cursor (its first 40 characters) is not one the store gave out.
    #[error("cursor {0:?} is not one this service gave out: pass the `next` of the previous page, or leave it out for the first")]
    BadCursor(String),
    /// No image is kept under that key, or the key is not a SHA-256 in hex.
    #[error("stored image {0} is missing")]
    ImageMissing(String),
    /// The database or a migration failed; the text is its error.
    #[error("database error: {0}")]
    Database(String),
    /// The database could not be opened at start; the message says what to change.
    #[error("{0}")]
    Open(String),
    /// Reading or writing a file or directory of the store failed.
    #[error("storage I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// A model, weld record or frame cannot be turned to or from its stored JSON, or a stored
    /// column holds an unknown value.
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

/// The boxed future a store method returns.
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
    /// A summary of every model at its latest revision, oldest model first.
    fn list(&self) -> StoreFuture<'_, Vec<ModelSummary>>;
    /// Every revision of a model, in order; `ModelNotFound` when it has none.
    fn revisions<'a>(&'a self, id: &'a str) -> StoreFuture<'a, Vec<RevisionInfo>>;
    /// Removes a model and all its revisions.
    fn delete<'a>(&'a self, id: &'a str) -> StoreFuture<'a, ()>;
    /// Keeps an image's bytes under their SHA-256 (a no-op when already kept), for
    /// `--images-in-db`.
    fn put_image<'a>(&'a self, sha: &'a str, bytes: &'a [u8]) -> StoreFuture<'a, ()>;
    /// The image bytes kept under `sha`, or `None`.
    fn get_image<'a>(&'a self, sha: &'a str) -> StoreFuture<'a, Option<Vec<u8>>>;
}
