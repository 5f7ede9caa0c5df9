//! Traffic limits against the real binary: requests per client IP and concurrent streams, each
//! answered 429 problem+json naming the limit. Owns no product code.

use std::time::Duration;

use serde_json::Value;

use crate::harness::{client, Call, Server};

#[test]
fn a_client_over_the_request_rate_gets_429_and_monitoring_never_does() {
    let server = Server::start_with(&["--rate-limit", "2", "--rate-burst", "3"]);
    let http = client();
    // The harness's own readiness polls used some of the burst: wait for a full bucket.
    std::thread::sleep(Duration::from_millis(1600));
    let statuses: Vec<u16> = (0..6)
        .map(|_| http.get(server.at("/v1/models")).answer().status.as_u16())
        .collect();
    assert_eq!(&statuses[..3], &[200, 200, 200], "{statuses:?}");
    assert!(statuses[3..].iter().all(|&s| s == 429), "{statuses:?}");
    let res = http.get(server.at("/v1/models")).send().unwrap();
    assert_eq!(res.status(), 429);
    let retry: u64 = res.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=2).contains(&retry), "{retry}");
    let p: Value = res.json().unwrap();
    assert_eq!(p["code"], "rate_limited");
    assert!(p["detail"].as_str().unwrap().contains("--rate-limit"));
    for _ in 0..20 {
        assert_eq!(http.get(server.at("/healthz")).answer().status, 200);
        assert_eq!(http.get(server.at("/metrics")).answer().status, 200);
    }
    // The bucket refills at the rate.
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(http.get(server.at("/v1/models")).answer().status, 200);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_beyond_the_limit_are_refused_until_one_ends() {
    let server = tokio::task::spawn_blocking(|| Server::start_with(&["--max-streams", "1"]))
        .await
        .unwrap();
    let url = server.url.replace("http://", "ws://") + "/v1/stream";
    let (first, _) = tokio_tungstenite::connect_async(url.clone()).await.unwrap();
    match tokio_tungstenite::connect_async(url.clone()).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
            assert_eq!(r.status(), 429);
            let body = String::from_utf8(r.body().clone().unwrap_or_default()).unwrap();
            assert!(
                body.contains("too_many_streams") && body.contains("--max-streams"),
                "{body}"
            );
        }
        other => panic!("expected 429, got {other:?}"),
    }
    drop(first);
    let mut ok = false;
    for _ in 0..50 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        if tokio_tungstenite::connect_async(url.clone()).await.is_ok() {
            ok = true;
            break;
        }
    }
    assert!(ok, "the slot came back when the first session ended");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_over_its_frame_rate_is_slowed_and_loses_nothing() {
    use crate::stream::{beads, connect, png, recv, seeds, send, until_summary};
    use futures_util::SinkExt;
    use tokio_tungstenite::tungstenite::Message;

    let server = tokio::task::spawn_blocking(|| Server::start_with(&["--max-stream-fps", "20"]))
        .await
        .unwrap();
    let scene = beads(2, 5);
    let (w, h) = (scene.rig.width, scene.rig.height);
    let http = reqwest::Client::new();
    let model: Value = http
        .post(server.at("/v1/models"))
        .json(&serde_json::json!({
            "name": "bead camera, no pose",
            "image_size": {"width": w, "height": h},
            "K": [[1000.0, 0, w as f64 / 2.0], [0, 1000.0, h as f64 / 2.0], [0, 0, 1]],
            "dist": [0, 0, 0, 0, 0]
        }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let frames: Vec<Vec<u8>> = scene.frames.iter().map(|f| png(&f.image)).collect();
    let mut ws = connect(&server).await;
    send(&mut ws, serde_json::json!({"type":"start","model_id":model["id"],"measure":["width"],"width":{"seeds":seeds(&scene)},"mode":"lossless"})).await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    let t0 = std::time::Instant::now();
    let n = 40;
    for i in 0..n {
        ws.send(Message::Binary(frames[i % frames.len()].clone().into()))
            .await
            .unwrap();
    }
    send(&mut ws, serde_json::json!({"type":"stop"})).await;
    let (measurements, summary) = until_summary(&mut ws).await;
    let answered = measurements.len();
    // 20 frames/s with a burst of one second's worth: the 40th frame is read after about 1 s.
    let took = t0.elapsed();
    assert!(took >= Duration::from_millis(900), "paced: {took:?}");
    assert_eq!(answered, n, "every frame measured: {summary}");
    assert_eq!(summary["measured"], n as u64);
    assert_eq!(summary["errors"], 0);
    let metrics = server.metrics().await;
    let paced: u64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("weldvision_stream_paced_frames_total "))
        .and_then(|v| v.trim().parse().ok())
        .expect("the paced-frames counter is exposed");
    // Frames beyond the burst wait for their turn; how many depends on how fast this machine
    // measures meanwhile (on 2 cores shared with the other tests, 12 of the 20 have been seen).
    assert!(paced >= 1, "no frame was paced: {paced}");
    for name in [
        "weldvision_stream_frames_in_flight 0",
        "weldvision_stream_outbox_messages 0",
    ] {
        assert!(metrics.contains(name), "{name} once the stream ended");
    }
}
