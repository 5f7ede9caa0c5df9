//! Opening a database URL: a SQLite file that does not exist yet is created (as `--data`'s is)
//! unless the URL asks for `mode=ro` or `mode=rw`, and a failure at open is said as what to
//! change (the directory, the server, the password, the URL). Owns those words; never the
//! password.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use sqlx::postgres::PgConnectOptions;
use sqlx::sqlite::SqliteConnectOptions;

use super::StoreError;

/// How long a PostgreSQL server may take to accept the first connection at start.
pub const POSTGRES_CONNECT_SECS: u64 = 10;

/// The SQLite URL as it is opened: `mode=rwc` added when the URL names no `mode`, so a missing
/// file is created; an explicit `mode` (`ro`, `rw`, `rwc`, `memory`) is kept as written.
pub fn sqlite_creating(url: &str) -> String {
    let (_, query) = url.split_once('?').unwrap_or((url, ""));
    let has_mode = query
        .split('&')
        .any(|pair| pair.split('=').next() == Some("mode"));
    if has_mode {
        url.to_string()
    } else if url.contains('?') {
        format!("{url}&mode=rwc")
    } else {
        format!("{url}?mode=rwc")
    }
}

/// The `mode` a SQLite URL asks for, when it names one.
fn sqlite_mode(url: &str) -> Option<String> {
    let (_, query) = url.split_once('?')?;
    query
        .split('&')
        .filter_map(|pair| pair.split_once('='))
        .find(|(k, _)| *k == "mode")
        .map(|(_, v)| v.to_string())
}

/// Why the SQLite database of `url` could not be opened, in terms of what to change.
pub fn sqlite_failure(url: &str, error: &sqlx::Error) -> StoreError {
    let options = match SqliteConnectOptions::from_str(url) {
        Ok(o) => o,
        Err(e) => return malformed_sqlite(&e),
    };
    if let sqlx::Error::Configuration(_) = error {
        return malformed_sqlite(error);
    }
    let file = options.get_filename().to_path_buf();
    let dir = match file.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    StoreError::Open(sqlite_reason(
        &file,
        &dir,
        sqlite_mode(url).as_deref(),
        error,
    ))
}

fn malformed_sqlite(e: &sqlx::Error) -> StoreError {
    StoreError::Open(format!(
        "DATABASE_URL is not a valid SQLite URL ({e}): write sqlite:PATH or sqlite:///ABSOLUTE/PATH, \
         optionally with ?mode=ro|rw|rwc"
    ))
}

fn sqlite_reason(file: &Path, dir: &Path, mode: Option<&str>, error: &sqlx::Error) -> String {
    let (f, d) = (file.display(), dir.display());
    match (std::fs::metadata(dir), std::fs::metadata(file)) {
        (Err(_), _) => format!(
            "the SQLite database {f} cannot be created: its directory {d} does not exist; \
             create it, or set DATABASE_URL to a file in an existing directory"
        ),
        (Ok(m), _) if !m.is_dir() => format!(
            "the SQLite database {f} cannot be created: {d} is not a directory; \
             set DATABASE_URL to a file in a directory"
        ),
        (Ok(_), Err(_)) if matches!(mode, Some("ro" | "rw")) => format!(
            "the SQLite database {f} does not exist, and DATABASE_URL asks for mode={} which \
             never creates it: drop mode= (or write mode=rwc) to create it, or name an existing file",
            mode.unwrap_or_default()
        ),
        (Ok(_), Err(_)) => format!(
            "the SQLite database {f} cannot be created in {d} ({error}): make {d} writable by \
             the service's user, or set DATABASE_URL to a file in a writable directory"
        ),
        (Ok(_), Ok(m)) if m.is_dir() => format!(
            "{f} is a directory, not a SQLite database file: set DATABASE_URL to a file name"
        ),
        (Ok(_), Ok(_)) => format!(
            "the SQLite database {f} cannot be opened ({error}): check that it is a SQLite \
             database and that the service's user may read and write it and {d}"
        ),
    }
}

/// Why PostgreSQL at `url` could not be opened, naming the server (never the password).
pub fn postgres_failure(url: &str, error: &sqlx::Error) -> StoreError {
    let options = match PgConnectOptions::from_str(url) {
        Ok(o) => o,
        Err(e) => return malformed_postgres(&e),
    };
    let server = match options.get_socket() {
        Some(socket) => format!("the socket {}", socket.display()),
        None => format!("{}:{}", options.get_host(), options.get_port()),
    };
    let user = options.get_username();
    let database = options.get_database().unwrap_or(user);
    let code = match error {
        sqlx::Error::Database(e) => e.code().map(|c| c.into_owned()),
        _ => None,
    };
    StoreError::Open(match (error, code.as_deref()) {
        (sqlx::Error::Configuration(_), _) => return malformed_postgres(error),
        (sqlx::Error::PoolTimedOut, _) => format!(
            "PostgreSQL at {server} did not accept a connection within {POSTGRES_CONNECT_SECS} s: \
             check the host and port in DATABASE_URL and that the server runs and is reachable"
        ),
        (sqlx::Error::Io(e), _) => format!(
            "PostgreSQL at {server} cannot be reached ({e}): check the host and port in \
             DATABASE_URL and that the server runs and is reachable"
        ),
        (sqlx::Error::Tls(e), _) => {
            format!("PostgreSQL at {server}: TLS failed ({e}); check the sslmode in DATABASE_URL")
        }
        (_, Some("28P01" | "28000")) => format!(
            "PostgreSQL at {server} refused user {user:?}: authentication failed; check the user \
             and password in DATABASE_URL"
        ),
        (_, Some("3D000")) => format!(
            "PostgreSQL at {server} has no database {database:?}: create it (CREATE DATABASE) or \
             name an existing one in DATABASE_URL"
        ),
        (_, Some("42501")) => format!(
            "PostgreSQL at {server}: user {user:?} may not create the tables in {database:?} \
             ({error}); grant it CREATE on the database's schema or use another user"
        ),
        _ => format!("PostgreSQL at {server} cannot be opened: {error}"),
    })
}

fn malformed_postgres(e: &sqlx::Error) -> StoreError {
    StoreError::Open(format!(
        "DATABASE_URL is not a valid PostgreSQL URL ({e}): write \
         postgres://USER:PASSWORD@HOST:PORT/DB"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sqlite_url_creates_its_file_unless_it_names_a_mode() {
        assert_eq!(sqlite_creating("sqlite:new.db"), "sqlite:new.db?mode=rwc");
        assert_eq!(
            sqlite_creating("sqlite:///tmp/a/new.db"),
            "sqlite:///tmp/a/new.db?mode=rwc"
        );
        assert_eq!(
            sqlite_creating("sqlite://x.db?cache=shared"),
            "sqlite://x.db?cache=shared&mode=rwc"
        );
        for kept in ["sqlite:x.db?mode=ro", "sqlite:x.db?cache=private&mode=rw"] {
            assert_eq!(sqlite_creating(kept), kept);
        }
        assert_eq!(sqlite_mode("sqlite:x.db?mode=ro").as_deref(), Some("ro"));
        assert_eq!(sqlite_mode("sqlite:x.db"), None);
    }

    #[test]
    fn sqlite_failures_say_what_to_change() {
        let dir = tempfile::tempdir().unwrap();
        let cant = sqlx::Error::Protocol("unable to open database file".into());
        let missing = dir.path().join("no/such/dir/new.db");
        let url = format!("sqlite://{}", missing.display());
        let msg = sqlite_failure(&url, &cant).to_string();
        assert!(
            msg.contains(&dir.path().join("no/such/dir").display().to_string())
                && msg.contains("does not exist"),
            "{msg}"
        );
        let file = dir.path().join("absent.db");
        let msg = sqlite_failure(&format!("sqlite:{}?mode=ro", file.display()), &cant).to_string();
        assert!(
            msg.contains("mode=ro") && msg.contains("drop mode="),
            "{msg}"
        );
        let msg = sqlite_failure(&format!("sqlite:{}", dir.path().display()), &cant).to_string();
        assert!(msg.contains("is a directory"), "{msg}");
        let msg = sqlite_failure("sqlite:x.db?colour=blue", &cant).to_string();
        assert!(msg.contains("not a valid SQLite URL"), "{msg}");
    }

    #[test]
    fn postgres_failures_name_the_server_never_the_password() {
        let url = "postgres://weld:hunter2secret@db.cell7:5433/models";
        let msg = postgres_failure(url, &sqlx::Error::PoolTimedOut).to_string();
        assert!(
            msg.contains("db.cell7:5433") && msg.contains("DATABASE_URL") && msg.contains("runs"),
            "{msg}"
        );
        let refused = sqlx::Error::Io(std::io::Error::from(std::io::ErrorKind::ConnectionRefused));
        let msg = postgres_failure(url, &refused).to_string();
        assert!(msg.contains("db.cell7:5433"), "{msg}");
        let msg = postgres_failure("postgres://u:pw@h:notaport/db", &sqlx::Error::PoolTimedOut)
            .to_string();
        assert!(msg.contains("not a valid PostgreSQL URL"), "{msg}");
        for msg in [
            postgres_failure(url, &sqlx::Error::PoolTimedOut).to_string(),
            postgres_failure(url, &refused).to_string(),
        ] {
            assert!(!msg.contains("hunter2"), "{msg}");
        }
    }
}
