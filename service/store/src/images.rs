//! Calibration input images kept by content, named by SHA-256: as files `<data>/images/ab/ab….bin`
//! (written once: temp file + rename) or, with `--images-in-db`, in the model store's database.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::{ModelStore, StoreError};

/// Where images are kept, each under the SHA-256 of its bytes: files or database rows.
#[derive(Clone)]
pub enum ImageStore {
    /// Files under the data directory (one machine's disk).
    Files {
        /// The folder the image files are under.
        root: PathBuf,
    },
    /// Rows of the database every replica shares.
    Database(Arc<dyn ModelStore>),
}

impl ImageStore {
    /// Files under `<data_dir>/images`.
    pub fn new(data_dir: &Path) -> Self {
        Self::Files {
            root: data_dir.join("images"),
        }
    }

    /// Images kept in the database of `store`.
    pub fn in_database(store: Arc<dyn ModelStore>) -> Self {
        Self::Database(store)
    }

    /// Stores the bytes (a no-op when already stored) and returns their key.
    pub async fn put(&self, bytes: &[u8]) -> Result<String, StoreError> {
        let sha = weldvision_api::sha256_hex(bytes);
        match self {
            Self::Files { root } => put_file(root, &sha, bytes).await?,
            Self::Database(store) => store.put_image(&sha, bytes).await?,
        }
        Ok(sha)
    }

    /// The bytes kept under `sha`; `ImageMissing` when there are none or `sha` is not 64 hex
    /// digits.
    pub async fn get(&self, sha: &str) -> Result<Vec<u8>, StoreError> {
        if sha.len() != 64 || !sha.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(StoreError::ImageMissing(sha.to_string()));
        }
        let found = match self {
            Self::Files { root } => get_file(root, sha).await?,
            Self::Database(store) => store.get_image(sha).await?,
        };
        found.ok_or_else(|| StoreError::ImageMissing(sha.to_string()))
    }
}

fn file_path(root: &Path, sha: &str) -> PathBuf {
    root.join(&sha[..2]).join(format!("{sha}.bin"))
}

async fn put_file(root: &Path, sha: &str, bytes: &[u8]) -> Result<(), StoreError> {
    let dir = root.join(&sha[..2]);
    let path = file_path(root, sha);
    if tokio::fs::try_exists(&path).await? {
        return Ok(());
    }
    tokio::fs::create_dir_all(&dir).await?;
    let tmp = dir.join(format!(".{sha}.{}.tmp", uuid::Uuid::new_v4().simple()));
    tokio::fs::write(&tmp, bytes).await?;
    tokio::fs::rename(&tmp, &path).await?;
    Ok(())
}

async fn get_file(root: &Path, sha: &str) -> Result<Option<Vec<u8>>, StoreError> {
    match tokio::fs::read(file_path(root, sha)).await {
        Ok(b) => Ok(Some(b)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_same_bytes_are_stored_once_under_their_digest() {
        let dir = tempfile::tempdir().unwrap();
        let store = ImageStore::new(dir.path());
        let a = store.put(b"hello").await.unwrap();
        let b = store.put(b"hello").await.unwrap();
        assert_eq!(a, b);
        assert_eq!(
            a,
            "2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824"
        );
        assert_eq!(store.get(&a).await.unwrap(), b"hello");
        assert!(matches!(
            store.get(&"0".repeat(64)).await,
            Err(StoreError::ImageMissing(_))
        ));
        assert!(store.get("../../etc/passwd").await.is_err());
    }
}
