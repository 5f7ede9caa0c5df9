//! Traffic limits against the real binary: requests per client IP and concurrent streams, each
//! answered 429 problem+json naming the limit. Owns no product code.

use std::time::Duration;

use serde_json::Value;

use crate::harness::{client, Server};

#[test]
fn a_client_over_the_request_rate_gets_429_and_monitoring_never_does() {
    let server = Server::start_with(&["--rate-limit", "2", "--rate-burst", "3"]);
    let http = client();
    // The harness's own readiness polls used some of the burst: wait for a full bucket.
    std::thread::sleep(Duration::from_millis(1600));
    let statuses: Vec<u16> = (0..6)
        .map(|_| {
            http.get(server.at("/v1/models"))
                .send()
                .unwrap()
                .status()
                .as_u16()
        })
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
        assert_eq!(
            http.get(server.at("/healthz")).send().unwrap().status(),
            200
        );
        assert_eq!(
            http.get(server.at("/metrics")).send().unwrap().status(),
            200
        );
    }
    // The bucket refills at the rate.
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(
        http.get(server.at("/v1/models")).send().unwrap().status(),
        200
    );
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
