//! The measuring stream over a real WebSocket client against the real binary: a calibrated and
//! posed camera, bead frames with known width, bare and enveloped, lossless and live, and a
//! stream that survives bad frames and clients. Owns no product code.

use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_api::{encode_envelope, FrameHeader};
use weldvision_synth::bead::{BeadOptions, BeadScene};
use weldvision_synth::torch::TorchRig;
use weldvision_synth::{CalibScene, RenderOptions, Renderer};

use crate::harness::Server;

pub(crate) type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

pub(crate) fn png(img: &opencv::core::Mat) -> Vec<u8> {
    use opencv::prelude::*;
    let mut buf = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", img, &mut buf, &opencv::core::Vector::new()).unwrap();
    buf.to_vec()
}

/// Calibrates the rig's camera from synthetic views and sets its pose from a grid image, over
/// HTTP as a client would; returns the model id.
pub(crate) async fn calibrated_and_posed(server: &Server, rig: &TorchRig) -> String {
    calibrated_and_posed_at(&server.url, rig).await
}

/// [`calibrated_and_posed`] through any base URL (a load balancer in front of replicas).
pub(crate) async fn calibrated_and_posed_at(base: &str, rig: &TorchRig) -> String {
    let http = reqwest::Client::new();
    let target = weldvision_synth::target::for_pattern(&rig.grid).unwrap();
    let renderer = Renderer::new(rig.camera.clone(), rig.width, rig.height, 2);
    let scene = CalibScene::generate(
        renderer,
        rig.grid.clone(),
        target.as_ref(),
        12,
        45.0,
        &RenderOptions::default(),
        3,
    )
    .unwrap();
    let mut form = reqwest::multipart::Form::new()
        .text("pattern", serde_json::to_string(&rig.grid).unwrap())
        .text("options", r#"{"fix_aspect_ratio":true,"fix_principal_point":true,"zero_tangential":true,"fix_k3":true}"#);
    for (name, bytes) in scene.encode_png().unwrap() {
        form = form.part(
            "images",
            reqwest::multipart::Part::bytes(bytes).file_name(name),
        );
    }
    let model: Value = http
        .post(format!("{base}/v1/models/calibrate"))
        .multipart(form)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = model["id"].as_str().expect("calibrated").to_string();
    let view = scene
        .renderer
        .render(target.as_ref(), &rig.cw(), &RenderOptions::default())
        .unwrap();
    let form = reqwest::multipart::Form::new()
        .part(
            "image",
            reqwest::multipart::Part::bytes(png(&view)).file_name("working.png"),
        )
        .text("machine", serde_json::to_string(&rig.machine()).unwrap());
    let res = http
        .post(format!("{base}/v1/models/{id}/extrinsics"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 200, "{}", res.text().await.unwrap());
    id
}

pub(crate) async fn connect(server: &Server) -> Ws {
    let url = server.url.replace("http://", "ws://") + "/v1/stream";
    tokio_tungstenite::connect_async(url)
        .await
        .expect("websocket")
        .0
}

/// Connects, sends `start` and waits for `started`: the socket and that message.
pub(crate) async fn started(server: &Server, start: Value) -> (Ws, Value) {
    let mut ws = connect(server).await;
    send(&mut ws, start).await;
    let m = recv(&mut ws).await.expect("an answer to start");
    assert_eq!(m["type"], "started", "{m}");
    (ws, m)
}

pub(crate) async fn send(ws: &mut Ws, v: Value) {
    ws.send(Message::Text(v.to_string().into())).await.unwrap();
}

/// The next text message as JSON (None when the socket closes).
pub(crate) async fn recv(ws: &mut Ws) -> Option<Value> {
    loop {
        match tokio::time::timeout(Duration::from_secs(120), ws.next())
            .await
            .expect("an answer in time")?
        {
            Ok(Message::Text(t)) => return Some(serde_json::from_str(&t).unwrap()),
            Ok(Message::Close(_)) | Err(_) => return None,
            Ok(_) => continue,
        }
    }
}

/// Every message after `stop` was sent up to the summary: the measurements (each asserted to be
/// one) and the summary.
pub(crate) async fn until_summary(ws: &mut Ws) -> (Vec<Value>, Value) {
    let mut measurements = vec![];
    loop {
        let m = recv(ws).await.expect("a summary before the socket closes");
        if m["type"] == "summary" {
            return (measurements, m);
        }
        assert_eq!(m["type"], "measurement", "{m}");
        measurements.push(m);
    }
}

/// The reason of a refused start: the socket closes with 1008 (policy), nothing else first.
pub(crate) async fn refusal(ws: &mut Ws) -> String {
    match ws.next().await.unwrap().unwrap() {
        Message::Close(Some(f)) => {
            assert_eq!(u16::from(f.code), 1008, "{}", f.reason);
            f.reason.to_string()
        }
        other => panic!("expected the start refused with 1008, got {other:?}"),
    }
}

/// Seeds: the true edges' midpoints at frame 0, in pixels (where a user would click).
pub(crate) fn seeds(scene: &BeadScene) -> Value {
    json!(scene.edge_midpoints_px(0).expect("the edges are in view"))
}

pub(crate) fn beads(n: usize, seed: u64) -> BeadScene {
    BeadScene::generate(n, seed, 0.0, &BeadOptions::default()).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibrated_posed_camera_measures_bead_width_over_the_stream() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(24, 11);
    let mut ws = connect(&server).await;
    send(&mut ws, json!({"type":"start","model_id":id,"measure":["width","pose"],"width":{"seeds":seeds(&scene)},"mode":"lossless"})).await;
    let started = recv(&mut ws).await.unwrap();
    assert_eq!(started["type"], "started");
    assert_eq!(started["model_revision"], 2, "calibration, then the pose");
    for (i, frame) in scene.frames.iter().enumerate() {
        let image = png(&frame.image);
        let msg = if i % 2 == 0 {
            image
        } else {
            encode_envelope(
                &FrameHeader {
                    seq: Some(i as u64),
                    cnc: Some([200.0, 100.0, 30.0]),
                    ..Default::default()
                },
                &image,
            )
        };
        ws.send(Message::Binary(msg.into())).await.unwrap();
    }
    let mut errors = vec![];
    for (i, frame) in scene.frames.iter().enumerate() {
        let m = recv(&mut ws).await.unwrap();
        assert_eq!(m["type"], "measurement", "{m}");
        assert_eq!(m["seq"], i as u64);
        let mm = m["width"]["mm"]
            .as_f64()
            .unwrap_or_else(|| panic!("frame {i} measured: {m}"));
        errors.push((mm - frame.width_mm).abs());
        assert!(m["width"]["confidence"].as_f64().unwrap() > 0.5);
        if i % 2 == 1 {
            let cam = &m["pose"]["camera_in_machine_mm"];
            let t = rig.nc.t;
            assert!(
                (cam[2].as_f64().unwrap() - (30.0 + t.z)).abs() < 1.0,
                "{cam}"
            );
        }
    }
    let mae = errors.iter().sum::<f64>() / errors.len() as f64;
    let worst = errors.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "stream width: MAE {mae:.4} mm, worst {worst:.4} mm over {} frames",
        errors.len()
    );
    assert!(mae < 0.03 && worst < 0.1, "MAE {mae} worst {worst}");
    send(&mut ws, json!({"type":"stop"})).await;
    let summary = recv(&mut ws).await.unwrap();
    assert_eq!(
        summary,
        json!({"type":"summary","frames":24,"measured":24,"skipped":0,"errors":0})
    );
    assert!(
        recv(&mut ws).await.is_none(),
        "the service closes after the summary"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_mode_keeps_the_newest_frame_and_counts_the_skipped() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(4, 12);
    let frames: Vec<Vec<u8>> = scene.frames.iter().map(|f| png(&f.image)).collect();
    let mut ws = connect(&server).await;
    send(&mut ws, json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)},"mode":"live"})).await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    let n = 60;
    for i in 0..n {
        ws.send(Message::Binary(frames[i % frames.len()].clone().into()))
            .await
            .unwrap();
    }
    send(&mut ws, json!({"type":"stop"})).await;
    let (measurements, summary) = until_summary(&mut ws).await;
    let mut last = -1i64;
    for m in &measurements {
        let seq = m["seq"].as_i64().unwrap();
        assert!(seq > last, "newer frames only");
        last = seq;
    }
    let (measured, skipped) = (
        summary["measured"].as_u64().unwrap(),
        summary["skipped"].as_u64().unwrap(),
    );
    assert_eq!(summary["frames"], n as u64);
    assert_eq!(measured + skipped, n as u64, "{summary}");
    assert!(
        skipped > 0,
        "a client faster than the service makes it skip: {summary}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_survives_bad_frames_bad_messages_and_vanishing_clients() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(2, 13);
    let good = png(&scene.frames[0].image);

    // Unknown model: closed with 1008 and a reason.
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":"nope","measure":["width"]}),
    )
    .await;
    match ws.next().await.unwrap().unwrap() {
        Message::Close(Some(frame)) => {
            assert_eq!(u16::from(frame.code), 1008);
            assert!(frame.reason.contains("nope"), "{}", frame.reason);
        }
        other => panic!("expected a close, got {other:?}"),
    }
    // A start that is not JSON, likewise.
    let mut ws = connect(&server).await;
    ws.send(Message::Text("hello".into())).await.unwrap();
    assert!(
        matches!(ws.next().await.unwrap().unwrap(), Message::Close(Some(f)) if u16::from(f.code) == 1008)
    );

    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)}}),
    )
    .await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    let jpg = std::fs::read(crate::harness::udacity().join("calibration2.jpg")).unwrap();
    let bad: Vec<(Vec<u8>, &str)> = vec![
        (b"garbage bytes".to_vec(), "unsupported_image"),
        (jpg[..jpg.len() / 3].to_vec(), "corrupt_image"),
        (jpg.clone(), "frame_size_mismatch"),
        (b"WVF1\x05\x00\x00\x00{oops".to_vec(), "invalid_envelope"),
    ];
    for (bytes, _) in &bad {
        ws.send(Message::Binary(bytes.clone().into()))
            .await
            .unwrap();
    }
    ws.send(Message::Text("not json".into())).await.unwrap();
    ws.send(Message::Binary(good.clone().into())).await.unwrap();
    // Frame answers come in frame order; the answer to the text message may overtake them.
    let mut answers = Vec::new();
    for _ in 0..bad.len() + 2 {
        answers.push(recv(&mut ws).await.unwrap());
    }
    let (text, frames): (Vec<Value>, Vec<Value>) =
        answers.into_iter().partition(|m| m["seq"].is_null());
    assert_eq!(text.len(), 1, "{text:?}");
    assert_eq!(text[0]["code"], "invalid_message");
    for (seq, (_, code)) in bad.iter().enumerate() {
        let e = &frames[seq];
        assert_eq!(e["type"], "error", "{e}");
        assert_eq!(e["code"], *code, "{e}");
        assert_eq!(e["seq"], seq as u64);
        assert!(e["message"].as_str().unwrap().len() > 10);
    }
    assert_eq!(
        frames[4]["type"], "measurement",
        "the stream goes on: {}",
        frames[4]
    );
    assert_eq!(frames[4]["seq"], 4);
    send(&mut ws, json!({"type":"stop"})).await;
    let summary = recv(&mut ws).await.unwrap();
    assert_eq!(
        summary,
        json!({"type":"summary","frames":5,"measured":1,"skipped":0,"errors":4})
    );

    // A client that vanishes mid-frame: the service goes on serving.
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)}}),
    )
    .await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    ws.send(Message::Binary(good.clone().into())).await.unwrap();
    drop(ws);
    let mut raw = tokio::net::TcpStream::connect(server.url.trim_start_matches("http://"))
        .await
        .unwrap();
    use tokio::io::AsyncWriteExt;
    raw.write_all(b"GET /v1/stream HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n\x82\x7e\xff").await.unwrap();
    drop(raw);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let health = reqwest::get(server.at("/healthz")).await.unwrap();
    assert_eq!(health.status(), 200);
    let metrics = server.metrics().await;
    assert!(
        metrics.contains("weldvision_stream_frame_errors_total{code=\"corrupt_image\"} 1"),
        "{metrics}"
    );
    assert!(metrics.contains("weldvision_stage_seconds_bucket{stage=\"decode\""));
}
