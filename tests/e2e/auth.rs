//! Bearer-token auth against the real binary, route class by route class: open operations,
//! reads, changes, the WebSocket's `?token=`, and the refusal to serve open beyond loopback.

use std::process::Command;

use serde_json::{json, Value};

use crate::harness::{client, Call, Server};

const READ: &str = "read-0123456789abcdef";
const ADMIN: &str = "admin-fedcba9876543210";

fn tokens() -> String {
    format!("--tokens=read:{READ}:mes,admin:{ADMIN}:ops")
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
