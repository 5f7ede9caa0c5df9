//! Watching a running stream read-only (`/v1/sessions` and `/v1/sessions/{id}/watch`) against the
//! real binary, the way a dashboard beside another feeding client does. Owns no product code.

use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_synth::torch::TorchRig;

use crate::harness::Server;
use crate::stream::{beads, calibrated_and_posed, connect, png, recv, seeds, send};

/// What a watcher got until the socket closed (or 30 s of silence): each frame's seq and image
/// as sent, the measurements, the summary, and the close code.
pub(crate) type Watched = (Vec<(u64, Vec<u8>)>, Vec<Value>, Option<Value>, Option<u16>);

/// Reads a watch socket after its `watching` to its end; any other message fails the test.
pub(crate) async fn watch_to_end<S>(mut watcher: S) -> Watched
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let (mut images, mut measurements, mut summary) = (Vec::new(), Vec::new(), None);
    let (mut announced, mut closed) = (None, None);
    while let Ok(Some(msg)) = tokio::time::timeout(Duration::from_secs(30), watcher.next()).await {
        match msg.unwrap() {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                match v["type"].as_str().unwrap() {
                    "frame" => announced = v["seq"].as_u64(),
                    "measurement" => measurements.push(v),
                    "summary" => summary = Some(v),
                    other => panic!("unexpected {other}: {v}"),
                }
            }
            Message::Binary(b) => images.push((announced.take().expect("announced"), b.to_vec())),
            Message::Close(c) => {
                closed = c.map(|c| u16::from(c.code));
                break;
            }
            _ => {}
        }
    }
    (images, measurements, summary, closed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_watcher_sees_the_frames_and_measurements_of_a_session_it_does_not_feed() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(3, 5);
    let mut feeder = connect(&server).await;
    send(
        &mut feeder,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)}}),
    )
    .await;
    let started = recv(&mut feeder).await.unwrap();
    let session = started["session_id"].as_str().unwrap().to_string();
    let http = reqwest::Client::new();
    let running: Value = http
        .get(server.at("/v1/sessions"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(running.as_array().unwrap().len(), 1, "{running}");
    assert_eq!(running[0]["session_id"], session.as_str());
    assert_eq!(running[0]["model_id"], id.as_str());

    let url = server.url.replace("http://", "ws://") + &format!("/v1/sessions/{session}/watch");
    let (mut watcher, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let hello = recv(&mut watcher).await.unwrap();
    assert_eq!(hello["type"], "watching");
    assert_eq!(hello["session"]["session_id"], session.as_str());

    let frames: Vec<Vec<u8>> = scene.frames.iter().map(|f| png(&f.image)).collect();
    for f in &frames {
        feeder
            .send(Message::Binary(f.clone().into()))
            .await
            .unwrap();
    }
    for _ in &frames {
        assert_eq!(recv(&mut feeder).await.unwrap()["type"], "measurement");
    }
    send(&mut feeder, json!({"type":"stop"})).await;
    assert_eq!(recv(&mut feeder).await.unwrap()["type"], "summary");

    // The watcher got each frame (announced, then the image as sent) and each measurement.
    let (images, measurements, summary, _) = watch_to_end(watcher).await;
    assert_eq!(images.len(), 3);
    for (i, (seq, bytes)) in images.iter().enumerate() {
        assert_eq!(*seq, i as u64);
        assert_eq!(bytes, &frames[i], "the image as the feeder sent it");
    }
    assert_eq!(measurements.len(), 3);
    assert!(measurements
        .iter()
        .all(|m| m["width"]["mm"].as_f64().is_some()));
    assert_eq!(summary.unwrap()["measured"], 3);

    // Ended: not listed, and watching it is a 404 that says where to look.
    let running: Value = http
        .get(server.at("/v1/sessions"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(running.as_array().unwrap().is_empty());
    let res = http
        .get(server.at(&format!("/v1/sessions/{session}/watch")))
        .header("connection", "upgrade")
        .header("upgrade", "websocket")
        .header("sec-websocket-version", "13")
        .header("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ==")
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 404);
    let p: Value = res.json().await.unwrap();
    assert_eq!(p["code"], "session_not_found");
    assert!(p["detail"].as_str().unwrap().contains("/v1/sessions"));
}
