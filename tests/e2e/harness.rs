//! Starts and stops the service binary for a test, and renders the synthetic images tests upload.
//! Owns process plumbing only; assertions belong to the test modules.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use weldvision_api::Pattern;
use weldvision_synth::{CalibScene, RenderOptions, Renderer};

/// The real image sets: the udacity photos in the repository; the others found or skipped.
pub use weldvision_testkit::{real_data, udacity};

pub struct Server {
    child: Child,
    pub url: String,
    data: PathBuf,
    /// Where stderr goes when the test reads the log (`start_logged`).
    log: Option<PathBuf>,
    _temp: Option<tempfile::TempDir>,
}

impl Server {
    pub fn start() -> Self {
        Self::start_with(&[])
    }

    /// Starts `weldvision serve` with extra arguments and waits until `/readyz` answers.
    pub fn start_with(args: &[&str]) -> Self {
        let temp = tempfile::tempdir().expect("temp dir");
        let mut server = Self::start_in(temp.path(), args);
        server._temp = Some(temp);
        server
    }

    /// Starts like `start_with`, with `env` set, its stderr (the log) kept for `log()`.
    pub fn start_logged(args: &[&str], env: &[(&str, &str)]) -> Self {
        let temp = tempfile::tempdir().expect("temp dir");
        let data = temp.path().join("data");
        let log = temp.path().join("stderr.log");
        let file = std::fs::File::create(&log).expect("log file");
        let database = database_for(&data);
        let mut server = Self::launch_with(&data, |cmd| {
            cmd.args(database.map(|url| format!("--database-url={url}")))
                .args(args)
                .envs(env.iter().copied())
                .stderr(file);
        });
        server.log = Some(log);
        server._temp = Some(temp);
        server
    }

    /// What the service has logged so far (started with `start_logged`).
    pub fn log(&self) -> String {
        let path = self.log.as_ref().expect("started with start_logged");
        std::fs::read_to_string(path).expect("the log file")
    }

    /// Starts on a data dir the caller keeps (to restart on the same store).
    pub fn start_in(data: &Path, args: &[&str]) -> Self {
        let database = database_for(data);
        Self::launch(data, database.as_deref(), args)
    }

    /// A second instance on its own data dir sharing `other`'s database (PostgreSQL when the
    /// suite runs on it, else `other`'s SQLite file): a replica behind a load balancer.
    pub fn start_sharing(other: &Server, args: &[&str]) -> Self {
        let database = database_for(&other.data)
            .unwrap_or_else(|| format!("sqlite:{}", other.data.join("weldvision.db").display()));
        let temp = tempfile::tempdir().expect("temp dir");
        let mut server = Self::launch(temp.path(), Some(&database), args);
        server._temp = Some(temp);
        server
    }

    fn launch(data: &Path, database: Option<&str>, args: &[&str]) -> Self {
        Self::launch_with(data, |cmd| {
            cmd.args(database.map(|url| format!("--database-url={url}")))
                .args(args);
        })
    }

    /// Starts `weldvision serve` on `data` without the suite's database, as `configure` sets
    /// the command up (environment, working directory, arguments), and waits for `/readyz`.
    pub fn start_configured(data: &Path, configure: impl FnOnce(&mut Command)) -> Self {
        Self::launch_with(data, configure)
    }

    fn launch_with(data: &Path, configure: impl FnOnce(&mut Command)) -> Self {
        let port = free_port();
        let url = format!("http://127.0.0.1:{port}");
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_weldvision"));
        cmd.arg("serve")
            .arg("--addr")
            .arg(format!("127.0.0.1:{port}"))
            .arg("--data")
            .arg(data)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        configure(&mut cmd);
        let child = cmd.spawn().expect("start weldvision");
        let server = Self {
            child,
            url,
            data: data.to_path_buf(),
            log: None,
            _temp: None,
        };
        let ready =
            poll(
                Duration::from_secs(30),
                Duration::from_millis(50),
                || match reqwest::blocking::get(format!("{}/readyz", server.url)) {
                    Ok(r) if r.status().is_success() => Ok(()),
                    _ => Err(()),
                },
            );
        if ready.is_err() {
            panic!("weldvision did not become ready at {}", server.url);
        }
        server
    }

    pub fn at(&self, path: &str) -> String {
        format!("{}{path}", self.url)
    }

    pub fn data_dir(&self) -> &Path {
        &self.data
    }

    /// The Prometheus text of `/metrics`.
    pub async fn metrics(&self) -> String {
        reqwest::get(self.at("/metrics"))
            .await
            .and_then(|r| r.error_for_status())
            .expect("/metrics answers")
            .text()
            .await
            .expect("/metrics has a body")
    }

    /// Sends the process a signal by name (`TERM`, `INT`), as an operator or a kubelet would.
    pub fn signal(&self, name: &str) {
        let ok = Command::new("kill")
            .args([format!("-{name}"), self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success());
        assert!(ok, "kill -{name} {}", self.child.id());
    }

    /// The process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Kills the process with SIGKILL, as a node that fails would (no drain, nothing flushed),
    /// and reaps it.
    pub fn kill9(&mut self) {
        // std's Child::kill is SIGKILL on Unix.
        self.child.kill().expect("kill -9");
        let _ = self.child.wait();
    }

    /// The exit status once the process has ended, waiting at most `limit`; `None` while it
    /// still runs.
    pub fn exited_within(&mut self, limit: Duration) -> Option<std::process::ExitStatus> {
        let deadline = Instant::now() + limit;
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// When the suite runs on PostgreSQL (`WELDVISION_TEST_POSTGRES`, an admin URL; scripts/test sets
/// it for its second pass), the database of the data dir `data`: created on first use and named
/// in the data dir, so a restart on the same data dir finds the same store.
pub fn database_for(data: &Path) -> Option<String> {
    let admin = std::env::var("WELDVISION_TEST_POSTGRES").ok()?;
    let marker = data.join(".test-database-url");
    if let Ok(url) = std::fs::read_to_string(&marker) {
        return Some(url);
    }
    let name = format!("wv_e2e_{}", uuid::Uuid::new_v4().simple());
    let out = Command::new("psql")
        .arg(&admin)
        .args([
            "-v",
            "ON_ERROR_STOP=1",
            "-qc",
            &format!("CREATE DATABASE {name}"),
        ])
        .output()
        .expect("psql (PostgreSQL's client) runs");
    assert!(
        out.status.success(),
        "creating a test database on {admin}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let url = format!(
        "{}/{name}",
        admin.rsplit_once('/').expect("a URL with a path").0
    );
    std::fs::create_dir_all(data).expect("data dir");
    std::fs::write(&marker, &url).expect("write the database marker");
    Some(url)
}

pub fn client() -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder()
        .timeout(Duration::from_secs(300))
        .build()
        .unwrap()
}

/// `n` PNG views of a 9×6 chessboard (20 mm squares) by the wide-angle synthetic camera.
pub fn synthetic_views(n: usize, seed: u64) -> Vec<(String, Vec<u8>)> {
    let pattern = Pattern::chessboard(9, 6, 20.0);
    let target = weldvision_synth::target::for_pattern(&pattern).unwrap();
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    CalibScene::generate(
        Renderer::new(camera, w, h, 2),
        pattern,
        target.as_ref(),
        n,
        45.0,
        &RenderOptions::default(),
        seed,
    )
    .unwrap()
    .encode_png()
    .unwrap()
}

/// A calibration form with the given files and pattern JSON.
pub fn form(files: &[(String, Vec<u8>)], pattern: &str) -> reqwest::blocking::multipart::Form {
    let mut f = reqwest::blocking::multipart::Form::new().text("pattern", pattern.to_string());
    for (name, bytes) in files {
        f = f.part(
            "images",
            reqwest::blocking::multipart::Part::bytes(bytes.clone()).file_name(name.clone()),
        );
    }
    f
}

pub const PATTERN_9X6: &str = r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":20}"#;

/// A call's answer as a client sees it: the status and the JSON body (`Null` when the body is
/// empty or not JSON, e.g. a YAML export: read those with `.send()` and `.text()`).
pub struct Answer {
    pub status: reqwest::StatusCode,
    pub body: serde_json::Value,
}

/// The two ways the tests send a request: for its answer whatever the status (`answer`), or for
/// the JSON of a call that must succeed (`ok_json`, which names the status and body when not).
/// A loopback port free at the moment of asking.
pub(crate) fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Calls `check` every `every` until it gives `Ok`, for at most `within`; then the last `Err`
/// (what was still missing), for the caller to say with its own context.
pub fn poll<T, E>(
    within: Duration,
    every: Duration,
    mut check: impl FnMut() -> Result<T, E>,
) -> Result<T, E> {
    let deadline = Instant::now() + within;
    loop {
        match check() {
            Ok(v) => return Ok(v),
            Err(e) if Instant::now() >= deadline => return Err(e),
            Err(_) => std::thread::sleep(every),
        }
    }
}

pub trait Call {
    /// Sends the request and reads the answer; panics only when the service cannot be reached.
    fn answer(self) -> Answer;
    /// Sends the request, asserts a 2xx status and returns the JSON body.
    fn ok_json(self) -> serde_json::Value;
}

impl Call for reqwest::blocking::RequestBuilder {
    fn answer(self) -> Answer {
        let res = self.send().expect("the service answers");
        let status = res.status();
        let text = res.text().expect("the answer has a body");
        let body = serde_json::from_str(&text).unwrap_or(serde_json::Value::Null);
        Answer { status, body }
    }

    fn ok_json(self) -> serde_json::Value {
        let Answer { status, body } = self.answer();
        assert!(status.is_success(), "{status}: {body}");
        body
    }
}
