//! The embedded default store: SQLite under the data directory, migrations applied at open.
//! Owns the SQL for models and revisions; the model JSON itself is the API's shape.

use std::path::Path;
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions};
use sqlx::{Row, SqlitePool};
use weldvision_api::{Model, ModelSource, ModelSummary, RevisionInfo};

use super::{ModelStore, StoreError, StoreFuture};

static MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");

#[derive(Debug, Clone)]
pub struct SqliteStore {
    pool: SqlitePool,
}

fn source_str(s: ModelSource) -> &'static str {
    match s {
        ModelSource::Calibrated => "calibrated",
        ModelSource::Imported => "imported",
        ModelSource::Pose => "pose",
        ModelSource::LaserPlane => "laser_plane",
        ModelSource::Scale => "scale",
    }
}

fn parse_source(s: &str) -> Result<ModelSource, StoreError> {
    match s {
        "calibrated" => Ok(ModelSource::Calibrated),
        "imported" => Ok(ModelSource::Imported),
        "pose" => Ok(ModelSource::Pose),
        "laser_plane" => Ok(ModelSource::LaserPlane),
        "scale" => Ok(ModelSource::Scale),
        other => Err(StoreError::Corrupt(format!("unknown source {other:?}"))),
    }
}

impl SqliteStore {
    /// Opens (creating if missing) `<data_dir>/weldvision.db` and migrates it.
    pub async fn open_dir(data_dir: &Path) -> Result<Self, StoreError> {
        tokio::fs::create_dir_all(data_dir).await?;
        let opts = SqliteConnectOptions::new().filename(data_dir.join("weldvision.db"));
        Self::open(opts).await
    }

    /// Opens a `sqlite:` URL.
    pub async fn open_url(url: &str) -> Result<Self, StoreError> {
        Self::open(SqliteConnectOptions::from_str(url)?).await
    }

    async fn open(opts: SqliteConnectOptions) -> Result<Self, StoreError> {
        let opts = opts
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        let pool = SqlitePoolOptions::new()
            .max_connections(4)
            .connect_with(opts)
            .await?;
        MIGRATIONS.run(&pool).await?;
        Ok(Self { pool })
    }

    async fn insert_revision(
        tx: &mut sqlx::Transaction<'_, sqlx::Sqlite>,
        model: &Model,
    ) -> Result<(), StoreError> {
        let body = serde_json::to_string(model).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        let res = sqlx::query(
            "INSERT INTO revisions (model_id, revision, created_at, source, rms_px, body) VALUES (?, ?, ?, ?, ?, ?)",
        )
        .bind(&model.id)
        .bind(model.revision as i64)
        .bind(&model.created_at)
        .bind(source_str(model.source))
        .bind(model.rms_px)
        .bind(body)
        .execute(&mut **tx)
        .await;
        match res {
            Ok(_) => Ok(()),
            Err(sqlx::Error::Database(e)) if e.is_unique_violation() => Err(StoreError::Conflict {
                id: model.id.clone(),
                revision: model.revision,
            }),
            Err(e) => Err(e.into()),
        }
    }
}

impl ModelStore for SqliteStore {
    fn ping(&self) -> StoreFuture<'_, ()> {
        Box::pin(async move {
            sqlx::query("SELECT 1").execute(&self.pool).await?;
            Ok(())
        })
    }

    fn create<'a>(&'a self, model: &'a Model) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            sqlx::query("INSERT INTO models (id, name, created_at, latest) VALUES (?, ?, ?, ?)")
                .bind(&model.id)
                .bind(&model.name)
                .bind(&model.created_at)
                .bind(model.revision as i64)
                .execute(&mut *tx)
                .await?;
            Self::insert_revision(&mut tx, model).await?;
            tx.commit().await?;
            Ok(())
        })
    }

    fn add_revision<'a>(&'a self, model: &'a Model) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            let updated =
                sqlx::query("UPDATE models SET latest = ?, name = ? WHERE id = ? AND latest = ?")
                    .bind(model.revision as i64)
                    .bind(&model.name)
                    .bind(&model.id)
                    .bind(model.revision as i64 - 1)
                    .execute(&mut *tx)
                    .await?;
            if updated.rows_affected() != 1 {
                let exists = sqlx::query("SELECT 1 FROM models WHERE id = ?")
                    .bind(&model.id)
                    .fetch_optional(&mut *tx)
                    .await?;
                return Err(match exists {
                    None => StoreError::ModelNotFound(model.id.clone()),
                    Some(_) => StoreError::Conflict {
                        id: model.id.clone(),
                        revision: model.revision,
                    },
                });
            }
            Self::insert_revision(&mut tx, model).await?;
            tx.commit().await?;
            Ok(())
        })
    }

    fn get<'a>(&'a self, id: &'a str, revision: Option<u32>) -> StoreFuture<'a, Model> {
        Box::pin(async move {
            let row = match revision {
                Some(r) => {
                    sqlx::query("SELECT body FROM revisions WHERE model_id = ? AND revision = ?")
                        .bind(id)
                        .bind(r as i64)
                        .fetch_optional(&self.pool)
                        .await?
                }
                None => {
                    sqlx::query(
                        "SELECT r.body FROM models m JOIN revisions r ON r.model_id = m.id AND r.revision = m.latest WHERE m.id = ?",
                    )
                    .bind(id)
                    .fetch_optional(&self.pool)
                    .await?
                }
            };
            let Some(row) = row else {
                if let Some(r) = revision {
                    let exists = sqlx::query("SELECT 1 FROM models WHERE id = ?")
                        .bind(id)
                        .fetch_optional(&self.pool)
                        .await?;
                    if exists.is_some() {
                        return Err(StoreError::RevisionNotFound {
                            id: id.to_string(),
                            revision: r,
                        });
                    }
                }
                return Err(StoreError::ModelNotFound(id.to_string()));
            };
            let body: String = row.try_get("body")?;
            serde_json::from_str(&body).map_err(|e| StoreError::Corrupt(e.to_string()))
        })
    }

    fn list(&self) -> StoreFuture<'_, Vec<ModelSummary>> {
        Box::pin(async move {
            let rows = sqlx::query(
                "SELECT m.id, m.name, m.latest, r.created_at, r.rms_px FROM models m \
                 JOIN revisions r ON r.model_id = m.id AND r.revision = m.latest ORDER BY m.created_at, m.id",
            )
            .fetch_all(&self.pool)
            .await?;
            rows.iter()
                .map(|r| {
                    Ok(ModelSummary {
                        id: r.try_get("id")?,
                        name: r.try_get("name")?,
                        revision: r.try_get::<i64, _>("latest")? as u32,
                        created_at: r.try_get("created_at")?,
                        rms_px: r.try_get("rms_px")?,
                    })
                })
                .collect()
        })
    }

    fn revisions<'a>(&'a self, id: &'a str) -> StoreFuture<'a, Vec<RevisionInfo>> {
        Box::pin(async move {
            let rows = sqlx::query(
                "SELECT revision, created_at, source, rms_px FROM revisions WHERE model_id = ? ORDER BY revision",
            )
            .bind(id)
            .fetch_all(&self.pool)
            .await?;
            if rows.is_empty() {
                return Err(StoreError::ModelNotFound(id.to_string()));
            }
            rows.iter()
                .map(|r| {
                    Ok(RevisionInfo {
                        revision: r.try_get::<i64, _>("revision")? as u32,
                        created_at: r.try_get("created_at")?,
                        source: parse_source(&r.try_get::<String, _>("source")?)?,
                        rms_px: r.try_get("rms_px")?,
                    })
                })
                .collect()
        })
    }

    fn delete<'a>(&'a self, id: &'a str) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            sqlx::query("DELETE FROM revisions WHERE model_id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            let gone = sqlx::query("DELETE FROM models WHERE id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            if gone.rows_affected() == 0 {
                return Err(StoreError::ModelNotFound(id.to_string()));
            }
            tx.commit().await?;
            Ok(())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use weldvision_api::ImageSize;

    fn model(id: &str, revision: u32) -> Model {
        Model {
            id: id.into(),
            name: "cam".into(),
            revision,
            created_at: format!("2026-01-01T00:00:0{revision}Z"),
            source: ModelSource::Imported,
            image_size: ImageSize {
                width: 800,
                height: 600,
            },
            k: [[1000.0, 0.0, 399.5], [0.0, 1000.0, 299.5], [0.0, 0.0, 1.0]],
            dist: vec![0.0; 5],
            rms_px: Some(0.1 * revision as f64),
            per_view: vec![],
            std: None,
            coverage: None,
            warnings: vec![],
            origin_ambiguous: false,
            pattern: None,
            options: None,
            pose: None,
            laser_plane: None,
            scale: None,
        }
    }

    async fn store() -> (tempfile::TempDir, SqliteStore) {
        let dir = tempfile::tempdir().unwrap();
        let s = SqliteStore::open_dir(dir.path()).await.unwrap();
        (dir, s)
    }

    #[tokio::test]
    async fn revisions_are_kept_and_the_latest_wins() {
        let (_d, s) = store().await;
        s.create(&model("a", 1)).await.unwrap();
        s.add_revision(&model("a", 2)).await.unwrap();
        assert_eq!(s.get("a", None).await.unwrap().revision, 2);
        assert_eq!(s.get("a", Some(1)).await.unwrap(), model("a", 1));
        let revs = s.revisions("a").await.unwrap();
        assert_eq!(
            revs.iter().map(|r| r.revision).collect::<Vec<_>>(),
            vec![1, 2]
        );
        let list = s.list().await.unwrap();
        assert_eq!(list.len(), 1);
        assert_eq!(list[0].revision, 2);
        assert!(matches!(
            s.get("a", Some(7)).await,
            Err(StoreError::RevisionNotFound { .. })
        ));
    }

    #[tokio::test]
    async fn a_revision_number_is_taken_once() {
        let (_d, s) = store().await;
        s.create(&model("a", 1)).await.unwrap();
        let (m1, m2) = (model("a", 2), model("a", 2));
        let (x, y) = tokio::join!(s.add_revision(&m1), s.add_revision(&m2));
        assert!(
            x.is_ok() != y.is_ok(),
            "exactly one writer wins: {x:?} {y:?}"
        );
        assert!(matches!(
            s.add_revision(&model("a", 5)).await,
            Err(StoreError::Conflict { .. })
        ));
        assert_eq!(s.get("a", None).await.unwrap(), model("a", 2));
    }

    #[tokio::test]
    async fn delete_removes_everything_and_unknown_ids_are_not_found() {
        let (_d, s) = store().await;
        s.create(&model("a", 1)).await.unwrap();
        s.create(&model("b", 1)).await.unwrap();
        s.delete("a").await.unwrap();
        assert!(matches!(
            s.get("a", None).await,
            Err(StoreError::ModelNotFound(_))
        ));
        assert!(matches!(
            s.delete("a").await,
            Err(StoreError::ModelNotFound(_))
        ));
        assert!(matches!(
            s.revisions("a").await,
            Err(StoreError::ModelNotFound(_))
        ));
        assert_eq!(s.get("b", None).await.unwrap(), model("b", 1));
        assert!(matches!(
            s.add_revision(&model("zz", 2)).await,
            Err(StoreError::ModelNotFound(_))
        ));
    }

    #[tokio::test]
    async fn models_survive_reopening() {
        let dir = tempfile::tempdir().unwrap();
        SqliteStore::open_dir(dir.path())
            .await
            .unwrap()
            .create(&model("a", 1))
            .await
            .unwrap();
        let s = SqliteStore::open_dir(dir.path()).await.unwrap();
        assert_eq!(s.get("a", None).await.unwrap(), model("a", 1));
    }
}
