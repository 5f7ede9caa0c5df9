//! The SQL stores behind one implementation: SQLite under the data directory (the embedded
//! default) or PostgreSQL (`postgres://…`), migrations applied at open. Owns the SQL for models,
//! revisions and images; the model JSON itself is the API's shape.

use std::path::Path;
use std::time::Duration;

use sqlx::any::AnyPoolOptions;
use sqlx::{AnyPool, Connection, Executor, Row};
use weldvision_api::{Model, ModelSource, ModelSummary, RevisionInfo};

use super::{open, ModelStore, StoreError, StoreFuture};

static SQLITE_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/sqlite");
static POSTGRES_MIGRATIONS: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");
const SQLITE_PRAGMAS: &str =
    "PRAGMA journal_mode = WAL; PRAGMA busy_timeout = 10000; PRAGMA foreign_keys = ON;";

/// Which database a store talks to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// SQLite, from a `sqlite:` URL.
    Sqlite,
    /// PostgreSQL, from a `postgres://` or `postgresql://` URL.
    Postgres,
}

impl Backend {
    /// The backend a database URL names, or why it names none.
    pub fn of_url(url: &str) -> Result<Self, StoreError> {
        if url.starts_with("sqlite:") {
            Ok(Self::Sqlite)
        } else if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            Ok(Self::Postgres)
        } else {
            Err(StoreError::Open(format!(
                "DATABASE_URL ({:?}) is neither sqlite:PATH nor postgres://USER:PASSWORD@HOST:PORT/DB: \
                 write one of those",
                url.split('@').next_back().unwrap_or_default()
            )))
        }
    }

    /// The backend's name: `sqlite` or `postgres`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sqlite => "sqlite",
            Self::Postgres => "postgres",
        }
    }
}

/// Models, revisions and images in SQLite or PostgreSQL; the SQL is written once for both
/// (`$n` placeholders, which SQLite accepts too).
#[derive(Clone)]
pub struct SqlStore {
    pool: AnyPool,
    backend: Backend,
    /// PostgreSQL's URL, for the live feed's listener connection (it holds the password: never
    /// printed, see the Debug below).
    postgres_url: Option<std::sync::Arc<str>>,
}

impl std::fmt::Debug for SqlStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SqlStore")
            .field("backend", &self.backend)
            .finish_non_exhaustive()
    }
}

fn source_str(s: ModelSource) -> &'static str {
    match s {
        ModelSource::Calibrated => "calibrated",
        ModelSource::Imported => "imported",
        ModelSource::Pose => "pose",
        ModelSource::LaserPlane => "laser_plane",
        ModelSource::Scale => "scale",
        ModelSource::HandEye => "hand_eye",
    }
}

fn parse_source(s: &str) -> Result<ModelSource, StoreError> {
    match s {
        "calibrated" => Ok(ModelSource::Calibrated),
        "imported" => Ok(ModelSource::Imported),
        "pose" => Ok(ModelSource::Pose),
        "laser_plane" => Ok(ModelSource::LaserPlane),
        "scale" => Ok(ModelSource::Scale),
        "hand_eye" => Ok(ModelSource::HandEye),
        other => Err(StoreError::Corrupt(format!("unknown source {other:?}"))),
    }
}

/// A path as a `sqlite:` URL that creates the file when missing.
fn sqlite_url(path: &Path) -> String {
    let mut enc = String::new();
    for b in path.to_string_lossy().bytes() {
        match b {
            b'%' | b'?' | b'#' => enc.push_str(&format!("%{b:02X}")),
            _ => enc.push(b as char),
        }
    }
    format!("sqlite:{enc}?mode=rwc")
}

impl SqlStore {
    /// Opens (creating if missing) `<data_dir>/weldvision.db` and migrates it.
    pub async fn open_dir(data_dir: &Path) -> Result<Self, StoreError> {
        tokio::fs::create_dir_all(data_dir).await?;
        Self::open_url(&sqlite_url(&data_dir.join("weldvision.db"))).await
    }

    /// Opens a `sqlite:PATH` or `postgres://…` URL and brings its schema up to date (several
    /// instances may start at once on one PostgreSQL: the migrator takes a lock). A SQLite file
    /// that does not exist is created unless the URL says `mode=ro` or `mode=rw`; a failure to
    /// open says what to change ([`open`](super::open)).
    pub async fn open_url(url: &str) -> Result<Self, StoreError> {
        sqlx::any::install_default_drivers();
        let backend = Backend::of_url(url)?;
        let pool = match backend {
            Backend::Sqlite => {
                let url = open::sqlite_creating(url);
                // One connection first, so that a failure is reported at once and as it is (the
                // pool retries a failing set-up until its timeout and then says only that).
                let probe = async {
                    let mut conn = sqlx::AnyConnection::connect(&url).await?;
                    conn.execute(SQLITE_PRAGMAS).await?;
                    conn.close().await
                };
                probe.await.map_err(|e| open::sqlite_failure(&url, &e))?;
                AnyPoolOptions::new()
                    .max_connections(4)
                    .after_connect(|conn, _| {
                        Box::pin(async move {
                            conn.execute(SQLITE_PRAGMAS).await?;
                            Ok(())
                        })
                    })
                    .connect(&url)
                    .await
                    .map_err(|e| open::sqlite_failure(&url, &e))?
            }
            Backend::Postgres => AnyPoolOptions::new()
                .max_connections(8)
                .acquire_timeout(Duration::from_secs(open::POSTGRES_CONNECT_SECS))
                .connect(url)
                .await
                .map_err(|e| open::postgres_failure(url, &e))?,
        };
        match backend {
            Backend::Sqlite => SQLITE_MIGRATIONS.run(&pool).await?,
            Backend::Postgres => POSTGRES_MIGRATIONS.run(&pool).await?,
        }
        let postgres_url = (backend == Backend::Postgres).then(|| url.into());
        Ok(Self {
            pool,
            backend,
            postgres_url,
        })
    }

    /// The PostgreSQL URL the store was opened with (`None` on SQLite).
    pub(super) fn postgres_url(&self) -> Option<&str> {
        self.postgres_url.as_deref()
    }

    /// The database this store talks to.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// The connection pool, for the other tables' SQL (welds.rs).
    pub(super) fn pool(&self) -> &AnyPool {
        &self.pool
    }

    async fn insert_revision(
        tx: &mut sqlx::Transaction<'_, sqlx::Any>,
        model: &Model,
    ) -> Result<(), StoreError> {
        let body = serde_json::to_string(model).map_err(|e| StoreError::Corrupt(e.to_string()))?;
        // JSON has no infinity or NaN (serde writes null): what is stored must read back as
        // the same model, or it would make the model unreadable from then on.
        if serde_json::from_str::<Model>(&body).ok().as_ref() != Some(model) {
            return Err(StoreError::NotRepresentable(model.id.clone()));
        }
        let res = sqlx::query(
            "INSERT INTO revisions (model_id, revision, created_at, source, rms_px, body) VALUES ($1, $2, $3, $4, $5, $6)",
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

impl ModelStore for SqlStore {
    fn ping(&self) -> StoreFuture<'_, ()> {
        Box::pin(async move {
            sqlx::query("SELECT 1").execute(&self.pool).await?;
            Ok(())
        })
    }

    fn create<'a>(&'a self, model: &'a Model) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            sqlx::query(
                "INSERT INTO models (id, name, created_at, latest) VALUES ($1, $2, $3, $4)",
            )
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
            let updated = sqlx::query(
                "UPDATE models SET latest = $1, name = $2 WHERE id = $3 AND latest = $4",
            )
            .bind(model.revision as i64)
            .bind(&model.name)
            .bind(&model.id)
            .bind(model.revision as i64 - 1)
            .execute(&mut *tx)
            .await?;
            if updated.rows_affected() != 1 {
                let exists = sqlx::query("SELECT 1 FROM models WHERE id = $1")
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
                    sqlx::query("SELECT body FROM revisions WHERE model_id = $1 AND revision = $2")
                        .bind(id)
                        .bind(r as i64)
                        .fetch_optional(&self.pool)
                        .await?
                }
                None => {
                    sqlx::query(
                        "SELECT r.body FROM models m JOIN revisions r ON r.model_id = m.id AND r.revision = m.latest WHERE m.id = $1",
                    )
                    .bind(id)
                    .fetch_optional(&self.pool)
                    .await?
                }
            };
            let Some(row) = row else {
                if let Some(r) = revision {
                    let exists = sqlx::query("SELECT 1 FROM models WHERE id = $1")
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
                "SELECT revision, created_at, source, rms_px FROM revisions WHERE model_id = $1 ORDER BY revision",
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

    fn put_image<'a>(&'a self, sha: &'a str, bytes: &'a [u8]) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            sqlx::query(
                "INSERT INTO images (sha256, bytes) VALUES ($1, $2) ON CONFLICT (sha256) DO NOTHING",
            )
            .bind(sha)
            .bind(bytes)
            .execute(&self.pool)
            .await?;
            Ok(())
        })
    }

    fn get_image<'a>(&'a self, sha: &'a str) -> StoreFuture<'a, Option<Vec<u8>>> {
        Box::pin(async move {
            let row = sqlx::query("SELECT bytes FROM images WHERE sha256 = $1")
                .bind(sha)
                .fetch_optional(&self.pool)
                .await?;
            Ok(match row {
                Some(r) => Some(r.try_get::<Vec<u8>, _>("bytes")?),
                None => None,
            })
        })
    }

    fn delete<'a>(&'a self, id: &'a str) -> StoreFuture<'a, ()> {
        Box::pin(async move {
            let mut tx = self.pool.begin().await?;
            sqlx::query("DELETE FROM revisions WHERE model_id = $1")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            let gone = sqlx::query("DELETE FROM models WHERE id = $1")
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
pub(crate) mod tests {
    use super::*;
    use weldvision_api::ImageSize;

    fn model(id: &str, revision: u32) -> Model {
        Model {
            revision,
            rms_px: Some(0.1 * revision as f64),
            ..Model::new(
                id.into(),
                "cam".into(),
                format!("2026-01-01T00:00:0{revision}Z"),
                ModelSource::Imported,
                ImageSize {
                    width: 800,
                    height: 600,
                },
                [[1000.0, 0.0, 399.5], [0.0, 1000.0, 299.5], [0.0, 0.0, 1.0]],
                vec![0.0; 5],
            )
        }
    }

    /// A fresh database on the PostgreSQL that `WELDVISION_TEST_POSTGRES` (an admin URL) names,
    /// or None to test SQLite. scripts/test runs these tests once each way.
    async fn fresh_postgres() -> Option<String> {
        let admin = std::env::var("WELDVISION_TEST_POSTGRES").ok()?;
        sqlx::any::install_default_drivers();
        let pool = AnyPoolOptions::new()
            .max_connections(1)
            .connect(&admin)
            .await
            .unwrap();
        let name = format!("wv_unit_{}", uuid::Uuid::new_v4().simple());
        pool.execute(format!("CREATE DATABASE {name}").as_str())
            .await
            .unwrap();
        let base = admin.rsplit_once('/').unwrap().0;
        Some(format!("{base}/{name}"))
    }

    async fn store_url() -> (tempfile::TempDir, String) {
        let dir = tempfile::tempdir().unwrap();
        let url = match fresh_postgres().await {
            Some(url) => url,
            None => sqlite_url(&dir.path().join("weldvision.db")),
        };
        (dir, url)
    }

    /// A fresh store: SQLite in a temporary folder, or PostgreSQL (see [`fresh_postgres`]).
    pub(crate) async fn store() -> (tempfile::TempDir, SqlStore) {
        let (dir, url) = store_url().await;
        let s = SqlStore::open_url(&url).await.unwrap();
        if std::env::var_os("WELDVISION_TEST_POSTGRES").is_some() {
            assert_eq!(s.backend(), Backend::Postgres);
        }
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
        let (_d, url) = store_url().await;
        let first = SqlStore::open_url(&url).await.unwrap();
        first.create(&model("a", 1)).await.unwrap();
        first.put_image("ab", b"bytes").await.unwrap();
        drop(first);
        let s = SqlStore::open_url(&url).await.unwrap();
        assert_eq!(s.get("a", None).await.unwrap(), model("a", 1));
        assert_eq!(
            s.get_image("ab").await.unwrap().as_deref(),
            Some(&b"bytes"[..])
        );
    }

    #[tokio::test]
    async fn images_are_kept_once_by_digest() {
        let (_d, s) = store().await;
        s.put_image("k", b"one").await.unwrap();
        s.put_image("k", b"one").await.unwrap();
        assert_eq!(
            s.get_image("k").await.unwrap().as_deref(),
            Some(&b"one"[..])
        );
        assert_eq!(s.get_image("other").await.unwrap(), None);
    }

    #[tokio::test]
    async fn concurrent_writers_leave_a_gapless_history() {
        let (_d, s) = store().await;
        s.create(&model("a", 1)).await.unwrap();
        // 50 writers, each reading the latest and writing the next until it succeeds.
        let writers = (0..50).map(|_| {
            let s = s.clone();
            tokio::spawn(async move {
                loop {
                    let latest = s.get("a", None).await.unwrap().revision;
                    match s.add_revision(&model("a", latest + 1)).await {
                        Ok(()) => return latest + 1,
                        Err(StoreError::Conflict { .. }) => tokio::task::yield_now().await,
                        Err(e) => panic!("{e}"),
                    }
                }
            })
        });
        let mut won: Vec<u32> = futures_util::future::join_all(writers)
            .await
            .into_iter()
            .map(|r| r.unwrap())
            .collect();
        won.sort_unstable();
        assert_eq!(
            won,
            (2..=51).collect::<Vec<_>>(),
            "each writer got its own revision"
        );
        let revs: Vec<u32> = s
            .revisions("a")
            .await
            .unwrap()
            .iter()
            .map(|r| r.revision)
            .collect();
        assert_eq!(revs, (1..=51).collect::<Vec<_>>());
        assert_eq!(s.get("a", None).await.unwrap().revision, 51);
    }

    #[tokio::test]
    async fn a_model_that_would_not_read_back_is_refused_and_nothing_is_stored() {
        let (_d, s) = store().await;
        s.create(&model("a", 1)).await.unwrap();
        let mut bad = model("a", 2);
        bad.k[0][0] = f64::INFINITY;
        assert!(matches!(
            s.add_revision(&bad).await,
            Err(StoreError::NotRepresentable(_))
        ));
        let mut nan = model("b", 1);
        nan.rms_px = Some(f64::NAN);
        assert!(matches!(
            s.create(&nan).await,
            Err(StoreError::NotRepresentable(_))
        ));
        assert_eq!(s.get("a", None).await.unwrap(), model("a", 1));
        assert!(matches!(
            s.get("b", None).await,
            Err(StoreError::ModelNotFound(_))
        ));
    }

    #[test]
    fn database_urls_name_their_backend() {
        assert_eq!(Backend::of_url("sqlite:x.db").unwrap(), Backend::Sqlite);
        assert_eq!(
            Backend::of_url("postgres://u:secret@h/db").unwrap(),
            Backend::Postgres
        );
        let e = Backend::of_url("mysql://u:secret@h/db")
            .unwrap_err()
            .to_string();
        assert!(!e.contains("secret"), "{e}");
        assert_eq!(
            sqlite_url(Path::new("/a b/w?x.db")),
            "sqlite:/a b/w%3Fx.db?mode=rwc"
        );
    }
}
