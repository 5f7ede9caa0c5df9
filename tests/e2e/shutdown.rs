//! Stopping the service with streams open: from SIGTERM the service drains (`/readyz` 503, new
//! streams and writes refused with 503 and `Retry-After`) while the open stream goes on and ends
//! with its summary, then the process exits 0; `--drain-seconds` bounds the wait and a second
//! signal cuts it short. Owns only these tests.

use std::time::Duration;

use serde_json::{json, Value};

use crate::harness::{client, Call, Server};
use crate::stream::{recv, send, Ws};

async fn started_server(args: &'static [&'static str]) -> Server {
    tokio::task::spawn_blocking(move || Server::start_with(args))
        .await
        .unwrap()
}

/// A server started with `args` and one stream session open on it (a pose-less camera model
/// measuring width), already told to stop with SIGTERM.
async fn streaming_then_terminated(args: &'static [&'static str]) -> (Server, Ws) {
    let server = started_server(args).await;
    let url = server.at("/v1/models");
    let model: Value = tokio::task::spawn_blocking(move || {
        client()
            .post(url)
            .json(&json!({
                "name": "shutdown test camera",
                "image_size": {"width": 640, "height": 480},
                "K": [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]],
                "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
            }))
            .ok_json()
    })
    .await
    .unwrap();
    let start = json!({"type": "start", "model_id": model["id"], "measure": ["width"]});
    let (ws, _) = crate::stream::started(&server, start).await;
    server.signal("TERM");
    (server, ws)
}

async fn exited_within(
    server: Server,
    limit: Duration,
) -> (Server, Option<std::process::ExitStatus>) {
    tokio::task::spawn_blocking(move || {
        let mut server = server;
        let status = server.exited_within(limit);
        (server, status)
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_waits_for_the_open_stream_then_exits() {
    let (server, mut ws) = streaming_then_terminated(&["--drain-seconds", "60"]).await;
    // Within a second: not ready, with Retry-After.
    let signalled = std::time::Instant::now();
    loop {
        let ready = reqwest::get(server.at("/readyz")).await.unwrap();
        if ready.status() == 503 {
            assert!(ready.headers().contains_key("retry-after"));
            let problem: Value = ready.json().await.unwrap();
            assert_eq!(problem["code"], "draining");
            break;
        }
        assert!(
            signalled.elapsed() < Duration::from_secs(1),
            "/readyz still 200 a second after SIGTERM"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A new stream is refused at the upgrade, and so is a new write.
    let url = server.url.replace("http://", "ws://") + "/v1/stream";
    match tokio_tungstenite::connect_async(url).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(res)) => {
            assert_eq!(res.status(), 503);
            assert!(res.headers().contains_key("retry-after"));
        }
        other => panic!(
            "a new stream while draining: {:?}",
            other.map(|_| "accepted")
        ),
    }
    let write = reqwest::Client::new()
        .post(server.at("/v1/models"))
        .json(&json!({"image_size": {"width": 640, "height": 480},
                      "K": [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]],
                      "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}))
        .send()
        .await
        .unwrap();
    assert_eq!(write.status(), 503);
    assert!(write.headers().contains_key("retry-after"));
    let (server, status) = exited_within(server, Duration::from_secs(2)).await;
    assert_eq!(status, None, "the service stopped with a stream open");
    // Still served: the stream's own messages and plain reads.
    let health = reqwest::get(server.at("/healthz")).await.unwrap();
    assert_eq!(health.status(), 200);
    let models = reqwest::get(server.at("/v1/models")).await.unwrap();
    assert_eq!(models.status(), 200);
    send(&mut ws, json!({"type": "stop"})).await;
    let mut summary = None;
    while let Some(m) = recv(&mut ws).await {
        if m["type"] == "summary" {
            summary = Some(m);
            break;
        }
    }
    assert!(summary.is_some(), "the stream ended with its summary");
    drop(ws);
    let (_server, status) = exited_within(server, Duration::from_secs(5)).await;
    let status = status.expect("the service exits within 5 s of its last stream's stop");
    assert!(status.success(), "{status}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_drain_is_bounded_and_a_second_signal_stops_at_once() {
    // Bounded: a stream left open does not keep the service past --drain-seconds.
    let (server, _ws) = streaming_then_terminated(&["--drain-seconds", "2"]).await;
    let (server, status) = exited_within(server, Duration::from_secs(1)).await;
    assert_eq!(status, None, "stopped before the drain time");
    let (_server, status) = exited_within(server, Duration::from_secs(10)).await;
    assert!(status.is_some_and(|s| s.success()), "{status:?}");

    // A second signal: at once.
    let (server, _ws) = streaming_then_terminated(&["--drain-seconds", "600"]).await;
    let (server, status) = exited_within(server, Duration::from_millis(500)).await;
    assert_eq!(status, None);
    server.signal("TERM");
    let (_server, status) = exited_within(server, Duration::from_secs(5)).await;
    assert!(status.is_some_and(|s| s.success()), "{status:?}");

    // With no stream open, SIGTERM stops at once.
    let server = started_server(&["--drain-seconds", "600"]).await;
    server.signal("TERM");
    let (_server, status) = exited_within(server, Duration::from_secs(5)).await;
    assert!(status.is_some_and(|s| s.success()), "{status:?}");
}
