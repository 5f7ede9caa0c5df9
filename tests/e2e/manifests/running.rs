//! The real binary started with the Deployment's command, arguments and env (a temporary SQLite,
//! data dir and loopback port in place of PostgreSQL, the volume and 8080), its endpoints, and a
//! pod's end in a rollout (the preStop sleep, then SIGTERM's drain) with a stream open.

use super::*;

// The real binary with the Deployment's arguments

/// A child process killed when dropped, also when the test fails.
pub(crate) struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) struct Server {
    pub(crate) child: Killed,
    pub(crate) url: String,
    pub(crate) port: u16,
    pub(crate) log: PathBuf,
    /// The SQLite file given as DATABASE_URL, and the data dir given as --data.
    pub(crate) store: PathBuf,
    pub(crate) data: PathBuf,
    /// A token of the admin role from the example Secret's WELDVISION_TOKENS.
    pub(crate) admin_token: String,
    pub(crate) _dir: tempfile::TempDir,
}

impl Server {
    pub(crate) fn log(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    pub(crate) fn at(&self, path: &str) -> String {
        format!("{}{path}", self.url)
    }
}

pub(crate) fn http() -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder()
        .timeout(Duration::from_secs(10))
        .build()
        .unwrap()
}

/// The container's env, resolved the way the kubelet would from the example Secret.
pub(crate) fn resolved_env(m: &Manifests) -> Vec<(String, String)> {
    seq(&m.container()["env"])
        .iter()
        .map(|e| {
            let name = e["name"].as_str().expect("env name").to_string();
            let value = if let Some(v) = e["value"].as_str() {
                v.to_string()
            } else {
                let r = &e["valueFrom"]["secretKeyRef"];
                let (s, k) = (
                    r["name"].as_str().unwrap_or_default(),
                    r["key"].as_str().unwrap_or_default(),
                );
                m.secret_value(s, k).unwrap_or_else(|| {
                    panic!("env {name}: not a value nor a key of the example Secret")
                })
            };
            (name, value)
        })
        .collect()
}

/// Starts the binary with the Deployment's command, arguments and env; only the store (a
/// temporary SQLite for the Secret's PostgreSQL), the data dir (a temporary one) and the listen
/// address (a free loopback port for 0.0.0.0:8080) are replaced. Waits until /readyz answers.
pub(crate) fn start_as_deployed(m: &Manifests) -> Server {
    let options = serve_options(&argv(m), &HELP).unwrap_or_else(|p| panic!("{}", p.join("\n")));
    let addr = option(&options, "--addr").expect("--addr");
    let (_, manifest_port) = addr.rsplit_once(':').expect("--addr HOST:PORT");
    assert_eq!(
        manifest_port.parse::<u64>().ok(),
        m.resolve_port(&Value::from(DOCKERFILE.expose)),
        "--addr's port is the declared containerPort"
    );
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    let store = dir.path().join("store.db");
    let sqlite = format!("sqlite://{}?mode=rwc", store.display());
    let port = crate::harness::free_port();
    let mut cmd = Command::new(BIN);
    cmd.arg("serve");
    for (flag, value) in options {
        let value = match flag.as_str() {
            "--addr" => Some(format!("127.0.0.1:{port}")),
            "--data" => Some(data.display().to_string()),
            "--database-url" => Some(sqlite.clone()),
            _ => value,
        };
        cmd.arg(match value {
            Some(v) => format!("{flag}={v}"),
            None => flag,
        });
    }
    // Only what the manifest sets: none of the binary's variables from the test's environment.
    for name in &HELP.envs {
        cmd.env_remove(name);
    }
    let env = resolved_env(m);
    for (name, value) in &env {
        let value = if name == "DATABASE_URL" {
            assert!(
                value.starts_with("postgres"),
                "the Secret's store is PostgreSQL: {value}"
            );
            sqlite.clone()
        } else {
            value.clone()
        };
        cmd.env(name, value);
    }
    let tokens = env
        .iter()
        .find(|(n, _)| n == "WELDVISION_TOKENS")
        .map(|(_, v)| v.clone())
        .expect("WELDVISION_TOKENS in the env");
    let admin_token = tokens
        .split([',', '\n', ' '])
        .filter_map(|e| e.trim().strip_prefix("admin:"))
        .map(|t| t.split(':').next().unwrap().to_string())
        .next()
        .expect("an admin token in the example Secret");
    let log = dir.path().join("server.log");
    let child = cmd
        .current_dir(dir.path())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .expect("start weldvision");
    let mut server = Server {
        child: Killed(child),
        url: format!("http://127.0.0.1:{port}"),
        port,
        log,
        store,
        data,
        admin_token,
        _dir: dir,
    };
    let http = http();
    let ready = crate::harness::poll(Duration::from_secs(60), Duration::from_millis(100), || {
        if let Some(status) = server.child.0.try_wait().unwrap() {
            panic!(
                "weldvision exited ({status}) with the Deployment's arguments:\n{}",
                server.log()
            );
        }
        match http.get(server.at("/readyz")).send() {
            Ok(r) if r.status().is_success() => Ok(()),
            _ => Err(()),
        }
    });
    if ready.is_err() {
        panic!("weldvision not ready in 60 s:\n{}", server.log());
    }
    server
}

#[test]
pub(crate) fn the_binary_serves_with_the_deployments_arguments() {
    let server = start_as_deployed(&MANIFESTS);
    let http = http();
    let c = MANIFESTS.container();
    for (probe, path) in [("readinessProbe", "/readyz"), ("livenessProbe", "/healthz")] {
        assert_eq!(c[probe]["httpGet"]["path"].as_str(), Some(path));
        let res = http.get(server.at(path)).send().unwrap();
        assert_eq!(res.status(), 200, "{probe} GET {path}:\n{}", server.log());
    }
    // The Secret's store URL reached the binary (here the SQLite file put in its place), not
    // the default SQLite in the data dir.
    assert!(server.store.exists(), "DATABASE_URL's store was not opened");
    assert!(
        !server.data.join("weldvision.db").exists(),
        "the binary used the data dir's SQLite instead of DATABASE_URL"
    );
    // The tokens from the Secret reached the binary: /v1 needs one, the example's admin works.
    let res = http.get(server.at("/v1/models")).send().unwrap();
    assert_eq!(res.status(), 401, "without a token");
    let res = http
        .get(server.at("/v1/models"))
        .bearer_auth(&server.admin_token)
        .send()
        .unwrap();
    assert_eq!(res.status(), 200, "with the example Secret's admin token");
    // The log format the manifest asks for.
    if let Some(format) = serve_options(&argv(&MANIFESTS), &HELP)
        .unwrap()
        .iter()
        .find(|(f, _)| f == "--log-format")
        .and_then(|(_, v)| v.clone())
    {
        let log = server.log();
        let first = log.lines().next().unwrap_or_default();
        if format == "json" {
            assert!(
                serde_json::from_str::<serde_json::Value>(first).is_ok(),
                "--log-format=json logs JSON lines: {first:?}"
            );
        }
    }
}

/// A rollout's end of a pod, against the binary started as deployed with a stream open: the
/// preStop hook returns after its sleep without waiting for the stream; SIGTERM then drains:
/// /readyz 503 within 1 s, a new stream refused with 503 and Retry-After, the open stream's
/// stop answered with its summary, and the process gone within 5 s of it.
#[test]
pub(crate) fn the_pod_drains_after_the_prestop_sleep() {
    let mut server = start_as_deployed(&MANIFESTS);
    let http = http();
    let model = serde_json::json!({"image_size": {"width": 640, "height": 480},
        "K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
        "dist": [0.0, 0.0, 0.0, 0.0, 0.0]});
    let res = http
        .post(server.at("/v1/models"))
        .bearer_auth(&server.admin_token)
        .json(&model)
        .send()
        .unwrap();
    assert_eq!(res.status(), 201, "{}", res.text().unwrap());
    let id = res.json::<serde_json::Value>().unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();

    let rt = tokio::runtime::Runtime::new().unwrap();
    let url = format!(
        "ws://127.0.0.1:{}/v1/stream?token={}",
        server.port, server.admin_token
    );
    let mut ws = rt.block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(url.clone())
            .await
            .expect("websocket");
        let start = serde_json::json!({"type": "start", "model_id": id, "measure": ["width"]});
        ws.send(Message::Text(start.to_string().into()))
            .await
            .unwrap();
        let started = next_json(&mut ws).await;
        assert_eq!(started["type"], "started", "{started}");
        ws
    });

    let command = strings(&MANIFESTS.container()["lifecycle"]["preStop"]["exec"]["command"]);
    let sleep = prestop_sleep(&MANIFESTS).expect("the preStop hook is a sleep");
    let began = Instant::now();
    let status = Command::new(&command[0])
        .args(&command[1..])
        .stdin(Stdio::null())
        .status()
        .expect("run the preStop hook");
    assert!(status.success(), "the preStop hook failed: {status}");
    assert!(
        began.elapsed() < Duration::from_secs(sleep + 5),
        "the preStop hook took {:?} with a stream open: it must not wait for streams",
        began.elapsed()
    );

    let pid = server.child.0.id().to_string();
    let killed = Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    assert!(killed.success());
    let deadline = Instant::now() + Duration::from_secs(1);
    loop {
        let status = http.get(server.at("/readyz")).send().map(|r| r.status());
        if status.as_ref().is_ok_and(|s| s.as_u16() == 503) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "/readyz still {status:?} 1 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    rt.block_on(async {
        match tokio_tungstenite::connect_async(url).await {
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
                assert_eq!(r.status(), 503, "a new stream while draining");
                assert!(r.headers().contains_key("retry-after"));
            }
            other => panic!("a new stream while draining: {other:?}"),
        }
        ws.send(Message::Text(r#"{"type":"stop"}"#.into()))
            .await
            .unwrap();
        let summary = next_json(&mut ws).await;
        assert_eq!(summary["type"], "summary", "{summary}");
    });
    drop(ws);
    let stopped = Instant::now();
    loop {
        if let Some(s) = server.child.0.try_wait().unwrap() {
            assert!(s.success(), "exit after draining: {s}");
            break;
        }
        assert!(
            stopped.elapsed() < Duration::from_secs(5),
            "still running 5 s after the last stream's stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub(crate) type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn next_json(ws: &mut Ws) -> serde_json::Value {
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(30), ws.next())
            .await
            .expect("an answer in 30 s")
            .expect("the socket open")
            .expect("a message");
        match msg {
            Message::Text(t) => return serde_json::from_str(&t).unwrap(),
            Message::Close(c) => panic!("closed: {c:?}"),
            _ => continue,
        }
    }
}
