//! Bearer-token auth against the real binary, route class by route class: open operations,
//! reads, changes, the WebSocket's `?token=`, the role matrix (read / write / admin × every
//! route of the served document, and a stream that keeps a record), and the refusal to serve
//! open beyond loopback.

use std::process::Command;

use serde_json::{json, Value};

use crate::harness::{client, Call, Server};

const READ: &str = "read-0123456789abcdef";
const ADMIN: &str = "admin-fedcba9876543210";
const WRITE: &str = "write-00112233445566778899";

fn tokens() -> String {
    format!("--tokens=read:{READ}:mes,admin:{ADMIN}:ops,write:{WRITE}:cell")
}

/// The least role each route of the API needs (API.md "Conventions"): the test fails when the
/// served document has a route this table does not name, or names one it lacks.
const ROLE_MATRIX: &[(&str, &str, &str)] = &[
    ("get", "/v1/images/{sha256}", "read"),
    ("get", "/v1/models", "read"),
    ("post", "/v1/models", "write"),
    ("post", "/v1/models/calibrate", "write"),
    ("get", "/v1/models/{id}", "read"),
    ("delete", "/v1/models/{id}", "admin"),
    ("post", "/v1/models/{id}/crosshair", "read"),
    ("post", "/v1/models/{id}/extrinsics", "write"),
    ("put", "/v1/models/{id}/extrinsics", "write"),
    ("post", "/v1/models/{id}/hand-eye", "write"),
    ("post", "/v1/models/{id}/laser-plane", "write"),
    ("post", "/v1/models/{id}/measure", "read"),
    ("get", "/v1/models/{id}/pose", "read"),
    ("post", "/v1/models/{id}/project", "read"),
    ("get", "/v1/models/{id}/revisions", "read"),
    ("post", "/v1/models/{id}/scale", "write"),
    ("get", "/v1/sessions", "read"),
    ("get", "/v1/sessions/{id}/recording", "read"),
    ("get", "/v1/sessions/{id}/watch", "read"),
    ("get", "/v1/stream", "read"),
    ("get", "/v1/welds", "read"),
    ("get", "/v1/welds/{weld_id}", "read"),
    ("delete", "/v1/welds/{weld_id}", "admin"),
    ("get", "/v1/welds/{weld_id}/measurements", "read"),
];

#[test]
fn the_role_matrix_holds_for_every_route() {
    let arg = tokens();
    let server = Server::start_with(&[&arg, "--rate-limit=0"]);
    let http = client();
    let doc = http.get(server.at("/openapi.json")).ok_json();
    let mut served: Vec<(String, String)> = vec![];
    for (path, item) in doc["paths"].as_object().unwrap() {
        for method in ["get", "post", "put", "delete"] {
            if path.starts_with("/v1/") && item.get(method).is_some() {
                served.push((method.to_string(), path.clone()));
            }
        }
    }
    served.sort();
    let mut table: Vec<(String, String)> = ROLE_MATRIX
        .iter()
        .map(|(m, p, _)| (m.to_string(), p.to_string()))
        .collect();
    table.sort();
    assert_eq!(
        served, table,
        "the served /v1 routes and ROLE_MATRIX differ"
    );

    let rank = |r: &str| {
        ["read", "write", "admin"]
            .iter()
            .position(|x| *x == r)
            .unwrap()
    };
    let mut rows = vec![];
    for (method, path, least) in ROLE_MATRIX {
        // Ids that do not exist: an allowed call reaches its handler (4xx of its own), a
        // refused one stops at auth; nothing is stored or deleted either way.
        let url = server.at(&path
            .replace("{id}", "no-such-model")
            .replace("{sha256}", &"0".repeat(64))
            .replace("{weld_id}", "no-such-weld"));
        let mut row = format!("{method:6} {path:36} needs {least:5}:");
        for (role, token) in [("read", READ), ("write", WRITE), ("admin", ADMIN)] {
            let req = match *method {
                "get" => http.get(&url),
                "post" => http.post(&url),
                "put" => http.put(&url),
                _ => http.delete(&url),
            };
            let res = req.bearer_auth(token).answer();
            let status = res.status.as_u16();
            if rank(role) >= rank(least) {
                assert!(
                    ![401, 403].contains(&status),
                    "{method} {path} with a {role} token: {status} {}",
                    res.body
                );
            } else {
                assert_eq!(status, 403, "{method} {path} with a {role} token");
                assert_eq!(res.body["code"], "forbidden");
                let detail = res.body["detail"].as_str().unwrap();
                assert!(detail.contains(least), "{detail}");
            }
            // The document says so too.
            let documented = doc["paths"][path][method]["responses"].get("403").is_some();
            assert_eq!(
                documented,
                *least != "read",
                "{method} {path}: 403 documented"
            );
            row.push_str(&format!(" {role} {status}"));
        }
        // Without a token: 401 everywhere.
        let req = match *method {
            "get" => http.get(&url),
            "post" => http.post(&url),
            "put" => http.put(&url),
            _ => http.delete(&url),
        };
        assert_eq!(req.answer().status, 401, "{method} {path} without a token");
        rows.push(row);
    }
    println!("role matrix (status per token role):\n{}", rows.join("\n"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_that_keeps_a_record_needs_a_write_token() {
    use futures_util::SinkExt;
    let arg = tokens();
    let server = tokio::task::spawn_blocking(move || Server::start_with(&[&arg]))
        .await
        .unwrap();
    let model = {
        let url = server.at("/v1/models");
        tokio::task::spawn_blocking(move || {
            let body = json!({"image_size": {"width": 640, "height": 480},
                "K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
                "dist": [0.0, 0.0, 0.0, 0.0, 0.0]});
            client().post(url).bearer_auth(WRITE).json(&body).answer()
        })
        .await
        .unwrap()
    };
    assert_eq!(model.status, 201, "a write token imports a model");
    let id = model.body["id"].as_str().unwrap().to_string();
    let ws = server.url.replace("http://", "ws://") + "/v1/stream";
    let start = |weld: &str| {
        json!({"type": "start", "model_id": id, "measure": ["width"],
               "record": {"weld_id": weld}})
        .to_string()
    };
    // A read token: the upgrade is allowed (it may measure), the start with a record is not.
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("{ws}?token={READ}"))
        .await
        .unwrap();
    socket
        .send(tokio_tungstenite::tungstenite::Message::Text(
            start("W-read").into(),
        ))
        .await
        .unwrap();
    let reason = crate::stream::refusal(&mut socket).await;
    assert!(
        reason.starts_with("forbidden") && reason.contains("write"),
        "{reason}"
    );
    // A read token without a record measures.
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("{ws}?token={READ}"))
        .await
        .unwrap();
    let plain = json!({"type": "start", "model_id": id, "measure": ["width"]}).to_string();
    socket
        .send(tokio_tungstenite::tungstenite::Message::Text(plain.into()))
        .await
        .unwrap();
    assert_eq!(
        crate::stream::recv(&mut socket).await.unwrap()["type"],
        "started"
    );
    // Write and admin tokens keep records.
    for (token, weld) in [(WRITE, "W-write"), (ADMIN, "W-admin")] {
        let (mut socket, _) = tokio_tungstenite::connect_async(format!("{ws}?token={token}"))
            .await
            .unwrap();
        socket
            .send(tokio_tungstenite::tungstenite::Message::Text(
                start(weld).into(),
            ))
            .await
            .unwrap();
        let started = crate::stream::recv(&mut socket).await.unwrap();
        assert_eq!(started["type"], "started", "{started}");
        socket
            .send(tokio_tungstenite::tungstenite::Message::Text(
                r#"{"type":"stop"}"#.into(),
            ))
            .await
            .unwrap();
        let summary = crate::stream::recv(&mut socket).await.unwrap();
        assert_eq!(summary["record"]["weld_id"], weld, "{summary}");
    }
    // The refused start stored nothing; the two others are records.
    let url = server.at("/v1/welds");
    let list = tokio::task::spawn_blocking(move || client().get(url).bearer_auth(READ).ok_json())
        .await
        .unwrap();
    let ids: Vec<&str> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["weld_id"].as_str().unwrap())
        .collect();
    assert!(
        ids.contains(&"W-write") && ids.contains(&"W-admin"),
        "{ids:?}"
    );
    assert!(!ids.contains(&"W-read"), "{ids:?}");
}

#[test]
fn every_route_class_needs_the_right_token() {
    let arg = tokens();
    let server = Server::start_with(&[&arg]);
    let http = client();
    // Operations stay open.
    for path in ["/healthz", "/readyz", "/metrics", "/openapi.json", "/"] {
        assert_eq!(http.get(server.at(path)).answer().status, 200, "{path}");
    }
    let get = |token: Option<&str>| {
        let mut r = http.get(server.at("/v1/models"));
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        r.send().unwrap()
    };
    // No token, a wrong one: 401 with a challenge and a message that says what to send.
    for t in [None, Some("not-a-token-of-this-service")] {
        let res = get(t);
        assert_eq!(res.status(), 401);
        assert!(res.headers()["www-authenticate"]
            .to_str()
            .unwrap()
            .starts_with("Bearer"));
        let p: Value = res.json().unwrap();
        assert_eq!(p["code"], "unauthorized");
        assert!(!p["detail"].as_str().unwrap().contains(READ));
    }
    assert_eq!(get(Some(READ)).status(), 200);
    assert_eq!(get(Some(ADMIN)).status(), 200);
    // A read token on an admin route: 403; the admin token creates and deletes.
    let body = json!({"image_size": {"width": 640, "height": 480},
                      "K": [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]],
                      "dist": [0.0, 0.0, 0.0, 0.0, 0.0]});
    let res = http
        .post(server.at("/v1/models"))
        .bearer_auth(READ)
        .json(&body)
        .answer();
    assert_eq!(res.status, 403);
    let p = res.body;
    assert_eq!(p["code"], "forbidden");
    assert!(p["detail"].as_str().unwrap().contains("admin"));
    let res = http
        .post(server.at("/v1/models"))
        .bearer_auth(ADMIN)
        .json(&body)
        .answer();
    assert_eq!(res.status, 201);
    let id = res.body["id"].as_str().unwrap().to_string();
    // Measuring one frame stores nothing: a read token may.
    let form = reqwest::blocking::multipart::Form::new()
        .part(
            "image",
            reqwest::blocking::multipart::Part::bytes(b"not an image".to_vec()).file_name("x.png"),
        )
        .text("request", r#"{"measure":["width"]}"#);
    let res = http
        .post(server.at(&format!("/v1/models/{id}/measure")))
        .bearer_auth(READ)
        .multipart(form)
        .answer();
    assert!(![401, 403].contains(&res.status.as_u16()), "{}", res.status);
    let res = http
        .delete(server.at(&format!("/v1/models/{id}")))
        .bearer_auth(READ)
        .answer();
    assert_eq!(res.status, 403);
    let res = http
        .delete(server.at(&format!("/v1/models/{id}")))
        .bearer_auth(ADMIN)
        .answer();
    assert!(res.status.is_success(), "{}", res.status);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_websocket_takes_the_token_in_its_query() {
    let arg = tokens();
    let server = tokio::task::spawn_blocking(move || Server::start_with(&[&arg]))
        .await
        .unwrap();
    let ws = server.url.replace("http://", "ws://") + "/v1/stream";
    // Without a token the upgrade is refused with 401.
    match tokio_tungstenite::connect_async(ws.clone()).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 401),
        other => panic!("expected 401, got {other:?}"),
    }
    match tokio_tungstenite::connect_async(format!("{ws}?token=wrong-token-0000000000")).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 401),
        other => panic!("expected 401, got {other:?}"),
    }
    // With the read token the stream runs (here: a start for a model that does not exist).
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("{ws}?token={READ}"))
        .await
        .unwrap();
    use futures_util::SinkExt;
    socket
        .send(tokio_tungstenite::tungstenite::Message::Text(
            json!({"type":"start","model_id":"nope","measure":["width"]})
                .to_string()
                .into(),
        ))
        .await
        .unwrap();
    crate::stream::refusal(&mut socket).await;
}

#[test]
fn tokens_never_reach_the_logs_and_open_service_stays_on_loopback() {
    let data = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_weldvision");
    // Beyond loopback without tokens: refused at start, saying how to go on.
    let out = Command::new(bin)
        .args(["serve", "--addr", "0.0.0.0:0", "--data"])
        .arg(data.path())
        .env_remove("WELDVISION_TOKENS")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("WELDVISION_TOKENS") && err.contains("--insecure-no-auth"),
        "{err}"
    );
    // A short token is refused too.
    let out = Command::new(bin)
        .args(["serve", "--tokens", "admin:short", "--data"])
        .arg(data.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("16 characters"));

    // Debug logs of requests with tokens in the header and the query hold neither.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let log = data.path().join("log.txt");
    let mut child = Command::new(bin)
        .args([
            "serve",
            "--addr",
            &format!("127.0.0.1:{port}"),
            &tokens(),
            "--data",
        ])
        .arg(data.path().join("d"))
        .env("RUST_LOG", "debug")
        .stderr(std::fs::File::create(&log).unwrap())
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let url = format!("http://127.0.0.1:{port}");
    let http = client();
    for _ in 0..200 {
        if http.get(format!("{url}/readyz")).send().is_ok() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = http
        .get(format!("{url}/v1/models"))
        .bearer_auth(READ)
        .send()
        .unwrap();
    let _ = http
        .get(format!("{url}/v1/stream?token={ADMIN}"))
        .send()
        .unwrap();
    let _ = http
        .post(format!("{url}/v1/models"))
        .bearer_auth(READ)
        .body("{}")
        .send()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(200));
    let _ = child.kill();
    let _ = child.wait();
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("/v1/models"), "requests are logged");
    assert!(text.contains("request_id"), "with their request id");
    assert!(
        !text.contains(READ) && !text.contains(ADMIN),
        "a token was logged:\n{text}"
    );
}
