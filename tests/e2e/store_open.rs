//! Opening the store at start from `DATABASE_URL`: a SQLite file that does not exist yet is
//! created and kept across a restart (absolute, `sqlite://` and relative forms), and a store
//! that cannot be opened stops the service at once with one line saying what to change. Owns
//! only these checks.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::harness::{client, form, synthetic_views, Call, Server, PATTERN_9X6};

/// `weldvision serve` with `DATABASE_URL=url` (run in `cwd`), on `data`.
fn serve_on(data: &Path, url: &str, cwd: &Path) -> Server {
    Server::start_configured(data, |cmd| {
        cmd.env("DATABASE_URL", url).current_dir(cwd);
    })
}

/// Runs `weldvision serve` with `DATABASE_URL=url`, expecting it to stop by itself within
/// `secs`; a service that keeps running is killed and the test fails.
fn serve_expecting_exit(url: &str, secs: u64) -> Output {
    let data = tempfile::tempdir().unwrap();
    let log = data.path().join("stderr.log");
    let mut child = Command::new(env!("CARGO_BIN_EXE_weldvision"))
        .args(["serve", "--addr", "127.0.0.1:0", "--data"])
        .arg(data.path().join("data"))
        .env("DATABASE_URL", url)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(secs);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("weldvision still runs {secs} s after start with DATABASE_URL={url:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Output {
        status,
        stdout: Vec::new(),
        stderr: std::fs::read(&log).unwrap(),
    }
}

/// The one error line of a failed start (and that there is only one, and no panic).
fn error_line(out: &Output) -> String {
    assert!(!out.status.success(), "the service must not start");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "one error line: {err}");
    lines[0].to_string()
}

fn calibrate(server: &Server) -> String {
    let res = client()
        .post(server.at("/v1/models/calibrate"))
        .multipart(form(&synthetic_views(6, 17), PATTERN_9X6))
        .answer();
    assert_eq!(res.status, 201);
    res.body["id"].as_str().unwrap().to_string()
}

fn has_model(server: &Server, id: &str) -> bool {
    client()
        .get(server.at(&format!("/v1/models/{id}")))
        .answer()
        .status
        == 200
}

#[test]
fn a_sqlite_url_to_a_new_file_creates_it_and_keeps_the_models() {
    let temp = tempfile::tempdir().unwrap();
    let data = temp.path().join("data");
    let db_dir = temp.path().join("db");
    std::fs::create_dir(&db_dir).unwrap();
    let new_db = db_dir.join("new.db");
    assert!(!new_db.exists());
    let url = format!("sqlite://{}", new_db.display());
    assert!(url.starts_with("sqlite:///"), "{url}");
    let server = serve_on(&data, &url, temp.path());
    assert!(new_db.is_file(), "{} is created", new_db.display());
    assert!(
        !data.join("weldvision.db").exists(),
        "the URL's database is used, not the data dir's"
    );
    let id = calibrate(&server);
    drop(server);
    let server = serve_on(&data, &url, temp.path());
    assert!(
        has_model(&server, &id),
        "the model is there after a restart"
    );
    drop(server);

    // `sqlite:NAME` relative to the working directory, and `sqlite://` with a query.
    for (url, file) in [
        (
            "sqlite:relative.db".to_string(),
            temp.path().join("relative.db"),
        ),
        (
            format!(
                "sqlite://{}?cache=shared",
                db_dir.join("other.db").display()
            ),
            db_dir.join("other.db"),
        ),
    ] {
        let server = serve_on(&data, &url, temp.path());
        assert!(file.is_file(), "{url}: {} is created", file.display());
        let id = calibrate(&server);
        drop(server);
        assert!(has_model(&serve_on(&data, &url, temp.path()), &id), "{url}");
    }
}

#[test]
fn a_store_that_cannot_open_stops_the_start_saying_what_to_change() {
    let temp = tempfile::tempdir().unwrap();
    let missing = temp.path().join("no").join("such");
    let line = error_line(&serve_expecting_exit(
        &format!("sqlite://{}/new.db", missing.display()),
        30,
    ));
    assert!(
        line.contains(&missing.display().to_string()) && line.contains("does not exist"),
        "{line}"
    );

    // An explicit read-only or read-write mode does not create the file.
    let absent = temp.path().join("absent.db");
    let line = error_line(&serve_expecting_exit(
        &format!("sqlite:{}?mode=ro", absent.display()),
        30,
    ));
    assert!(
        line.contains("mode=ro") && line.contains("absent.db"),
        "{line}"
    );
    assert!(!absent.exists());

    // Malformed URLs.
    let line = error_line(&serve_expecting_exit("sqlite:x.db?colour=blue", 30));
    assert!(line.contains("not a valid SQLite URL"), "{line}");
    let line = error_line(&serve_expecting_exit("mysql://u:hunter2@h/db", 30));
    assert!(
        line.contains("postgres://") && !line.contains("hunter2"),
        "{line}"
    );

    // PostgreSQL that does not answer: named by host and port, never with its password.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let line = error_line(&serve_expecting_exit(
        &format!("postgres://weld:hunter2@127.0.0.1:{port}/models"),
        40,
    ));
    assert!(
        line.contains(&format!("127.0.0.1:{port}"))
            && line.contains("DATABASE_URL")
            && !line.contains("hunter2"),
        "{line}"
    );
}

/// On the suite's PostgreSQL (`WELDVISION_TEST_POSTGRES`, trust auth): a user it does not know
/// and a database it does not have, each said as such.
#[test]
fn postgresql_refusals_name_the_user_or_the_database() {
    let Ok(admin) = std::env::var("WELDVISION_TEST_POSTGRES") else {
        return;
    };
    let (base, _) = admin.rsplit_once('/').expect("a URL with a path");
    let (scheme, rest) = base.split_once("://").expect("a URL");
    let host = rest.rsplit_once('@').map_or(rest, |(_, h)| h);
    let line = error_line(&serve_expecting_exit(
        &format!("{scheme}://nobody_wv:pw@{host}/postgres"),
        30,
    ));
    assert!(
        line.contains(host) && line.contains("nobody_wv") && !line.contains(":pw@"),
        "{line}"
    );
    let line = error_line(&serve_expecting_exit(&format!("{base}/wv_no_such_db"), 30));
    assert!(
        line.contains("wv_no_such_db") && line.contains("no database"),
        "{line}"
    );
}
