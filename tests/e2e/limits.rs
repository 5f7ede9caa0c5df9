//! Traffic limits against the real binary: requests per client address (behind a trusted proxy,
//! the test's own and a real HAProxy, the forwarded one; a forged header from anyone else
//! ignored), per token, and concurrent
//! streams, each answered 429 problem+json naming the limit. Owns no product code.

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

/// A client bound to one loopback source address (Linux routes all of 127/8 to lo).
fn client_from(source: &str) -> reqwest::blocking::Client {
    reqwest::blocking::Client::builder()
        .local_address(Some(source.parse().unwrap()))
        .timeout(Duration::from_secs(30))
        .build()
        .unwrap()
}

fn metrics(server: &Server) -> String {
    client()
        .get(server.at("/metrics"))
        .send()
        .unwrap()
        .text()
        .unwrap()
}

/// The statuses of a GET of `url` from `client`, one per X-Forwarded-For value in `forwarded`.
fn forwarded_statuses(
    client: &reqwest::blocking::Client,
    url: &str,
    forwarded: impl IntoIterator<Item = String>,
) -> Vec<u16> {
    forwarded
        .into_iter()
        .map(|f| {
            client
                .get(url)
                .header("x-forwarded-for", f)
                .answer()
                .status
                .as_u16()
        })
        .collect()
}

/// A burst of three answered (`--rate-burst=3`), then every further request refused with 429.
fn assert_burst_then_refused(statuses: &[u16]) {
    assert_eq!(&statuses[..3], &[200, 200, 200], "{statuses:?}");
    assert!(statuses[3..].iter().all(|&s| s == 429), "{statuses:?}");
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.trim().parse().ok())
        .unwrap_or(0.0)
}

#[test]
fn behind_a_trusted_proxy_each_client_has_its_own_limit_and_forgeries_are_ignored() {
    let server = Server::start_with(&[
        "--rate-limit=2",
        "--rate-burst=3",
        "--trusted-proxies=127.0.0.1/32",
        "--token-rate-limit=0",
    ]);
    std::thread::sleep(Duration::from_millis(1600));
    // The proxy (127.0.0.1, trusted) forwards two clients: the busy one is throttled, the
    // other is not.
    let proxy = client_from("127.0.0.1");
    let url = server.at("/v1/models");
    let busy = forwarded_statuses(&proxy, &url, (0..6).map(|_| "192.0.2.10".to_string()));
    assert_burst_then_refused(&busy);
    let quiet = forwarded_statuses(&proxy, &url, (0..3).map(|_| "192.0.2.20".to_string()));
    assert_eq!(quiet, [200, 200, 200], "the other client behind the proxy");
    // A client that forges the header through the proxy: the proxy appends the address it
    // saw, and that is the one counted.
    let res = proxy
        .get(server.at("/v1/models"))
        .header("x-forwarded-for", "192.0.2.99, 192.0.2.10")
        .answer();
    assert_eq!(
        res.status, 429,
        "the forged left-hand address is not believed"
    );
    assert!(res.body["detail"].as_str().unwrap().contains("192.0.2.10"));

    // A peer that is not a trusted proxy: its X-Forwarded-For is ignored, a new forged address
    // each time does not give it a new bucket.
    let direct = client_from("127.0.0.2");
    let forged = forwarded_statuses(&direct, &url, (0..6).map(|i| format!("198.51.100.{i}")));
    assert_burst_then_refused(&forged);
    let res = direct.get(server.at("/v1/models")).answer();
    assert!(res.body["detail"].as_str().unwrap().contains("127.0.0.2"));

    let text = metrics(&server);
    assert!(
        metric(&text, "weldvision_forwarded_ignored_total") >= 6.0,
        "{text}"
    );
    assert!(
        metric(&text, "weldvision_rate_limited_total{by=\"client\"}") >= 7.0,
        "{text}"
    );
    assert!(metric(&text, "weldvision_rate_limit_clients") >= 3.0);
}

/// The same through a real HAProxy (`option forwardfor`): two clients on their own addresses
/// behind it, one throttled and the other not; a forged header through it and from a peer
/// beside it not believed.
#[test]
fn behind_haproxy_two_clients_have_their_own_limits() {
    let Some(bin) = crate::haproxy::haproxy() else {
        return;
    };
    let server = Server::start_with(&[
        "--rate-limit=2",
        "--rate-burst=3",
        "--trusted-proxies=127.0.0.1/32",
        "--token-rate-limit=0",
    ]);
    let proxy = crate::haproxy::Haproxy::start(&bin, &[("r1", server.url.as_str())]);
    std::thread::sleep(Duration::from_millis(1600));
    let (busy, quiet) = (client_from("127.0.0.2"), client_from("127.0.0.3"));
    let get = |c: &reqwest::blocking::Client, forged: Option<&str>| {
        let mut r = c.get(format!("{}/v1/models", proxy.url()));
        if let Some(f) = forged {
            r = r.header("x-forwarded-for", f);
        }
        let res = r.answer();
        (res.status.as_u16(), res.body)
    };
    let statuses: Vec<u16> = (0..6).map(|_| get(&busy, None).0).collect();
    assert_burst_then_refused(&statuses);
    let other: Vec<u16> = (0..3).map(|_| get(&quiet, None).0).collect();
    assert_eq!(other, [200, 200, 200], "the other client behind HAProxy");
    // The busy client claims another address: HAProxy appends the one it saw.
    let (status, body) = get(&busy, Some("192.0.2.99"));
    assert_eq!(status, 429, "{body}");
    assert!(
        body["detail"].as_str().unwrap().contains("127.0.0.2"),
        "{body}"
    );
    // A peer beside the proxy, forging the header: its own address is counted.
    let beside = client_from("127.0.0.4");
    let url = server.at("/v1/models");
    let forged = forwarded_statuses(&beside, &url, (0..5).map(|i| format!("127.0.0.{}", 10 + i)));
    assert_burst_then_refused(&forged);
}

#[test]
fn one_token_shares_its_limit_across_addresses_and_others_keep_theirs() {
    let server = Server::start_with(&[
        "--tokens=write:cell-token-0123456789:cell,write:other-token-0123456789:other",
        "--rate-limit=0",
        "--token-rate-limit=2",
        "--token-rate-burst=3",
    ]);
    std::thread::sleep(Duration::from_millis(1600));
    let (a, b) = (client_from("127.0.0.1"), client_from("127.0.0.3"));
    let get = |c: &reqwest::blocking::Client, token: &str| {
        c.get(server.at("/v1/models"))
            .bearer_auth(token)
            .answer()
            .status
            .as_u16()
    };
    let statuses: Vec<u16> = (0..6)
        .map(|i| get(if i % 2 == 0 { &a } else { &b }, "cell-token-0123456789"))
        .collect();
    assert_eq!(&statuses[..3], &[200, 200, 200], "{statuses:?}");
    assert!(statuses[3..].iter().all(|&s| s == 429), "{statuses:?}");
    let res = b
        .get(server.at("/v1/models"))
        .bearer_auth("cell-token-0123456789")
        .answer();
    let detail = res.body["detail"].as_str().unwrap();
    assert!(
        detail.contains("--token-rate-limit") && detail.contains("cell"),
        "{detail}"
    );
    assert!(
        !detail.contains("cell-token-0123456789"),
        "the token itself is never shown"
    );
    assert_eq!(
        get(&a, "other-token-0123456789"),
        200,
        "another token keeps its own"
    );
    let text = metrics(&server);
    assert!(
        metric(&text, "weldvision_token_requests_total{token=\"cell\"}") >= 7.0,
        "{text}"
    );
    assert!(metric(&text, "weldvision_rate_limited_total{by=\"token\"}") >= 4.0);
    assert!(!text.contains("cell-token-0123456789"));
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
