//! Weld records end to end over a real WebSocket against the real binary: a bead stream with a
//! tolerance its frames cross, judged as the frames' truth says, the same numbers in the summary,
//! over REST and in the CSV; a weld_id taken once unless appended; a service killed mid-weld
//! leaves the record interrupted with every frame it answered. Owns only these checks.

use std::time::Duration;

use futures_util::SinkExt;
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_api::{encode_envelope, FrameHeader};
use weldvision_synth::bead::BeadScene;
use weldvision_synth::torch::TorchRig;

use crate::harness::Server;
use crate::stream::{
    beads, calibrated_and_posed, connect, png, recv, refusal, seeds, send, started, until_summary,
};

/// Consecutive frames out of band that open an event.
pub(crate) const MIN_FRAMES: usize = 3;

/// The runs of at least `MIN_FRAMES` frames whose true width is above `t`: (first, last).
pub(crate) fn runs_above(truth: &[f64], t: f64) -> Vec<(usize, usize)> {
    let mut out = vec![];
    let mut start = None;
    for (i, &w) in truth.iter().chain([&f64::NEG_INFINITY]).enumerate() {
        match (w > t, start) {
            (true, None) => start = Some(i),
            (false, Some(s)) => {
                if i - s >= MIN_FRAMES {
                    out.push((s, i - 1));
                }
                start = None;
            }
            _ => {}
        }
    }
    out
}

/// An upper band edge that the frames' true widths cross, as far from every true width as the
/// range allows (so that a measurement's error cannot move a frame across it), and the runs of
/// frames above it: the events the record must report.
pub(crate) fn band_and_events(truth: &[f64]) -> (f64, Vec<(usize, usize)>) {
    let gap = |t: f64| {
        truth
            .iter()
            .map(|w| (w - t).abs())
            .fold(f64::INFINITY, f64::min)
    };
    let best = (570..=630)
        .map(|k| k as f64 / 100.0)
        .filter(|&t| !runs_above(truth, t).is_empty() && truth.iter().any(|&w| w < t))
        .max_by(|a, b| gap(*a).total_cmp(&gap(*b)))
        .expect("the widths cross some band edge");
    assert!(
        gap(best) > 0.015,
        "no band edge clear of the widths: {}",
        gap(best)
    );
    (best, runs_above(truth, best))
}

/// Frame `i` of `scene` as an envelope with its time and machine reading.
pub(crate) fn envelope(scene: &BeadScene, i: usize, seq: u64) -> Vec<u8> {
    encode_envelope(
        &FrameHeader {
            seq: Some(seq),
            t_ms: Some(seq as f64 * 33.0),
            cnc: Some([100.0 + 0.04 * seq as f64, 50.0, 30.0]),
            ..Default::default()
        },
        &png(&scene.frames[i % scene.frames.len()].image),
    )
}

fn start(id: &str, scene: &BeadScene, record: Value) -> Value {
    json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(scene)},
           "mode":"lossless","record":record})
}

async fn get(url: String) -> (u16, String) {
    let r = reqwest::get(url).await.unwrap();
    (r.status().as_u16(), r.text().await.unwrap())
}

/// `/v1/welds/{id}` with the id path-encoded.
pub(crate) fn weld_path(id: &str) -> String {
    format!("/v1/welds/{}", id.replace('/', "%2F").replace(':', "%3A"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_weld_is_recorded_judged_and_served_as_its_frames_truth_says() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(40, 11);
    let truth: Vec<f64> = scene.frames.iter().map(|f| f.width_mm).collect();
    let (high, expected) = band_and_events(&truth);
    eprintln!("band [5.0, {high}] mm: events expected over frames {expected:?}");
    let weld_id = "P-1042/seam-3";
    let record = json!({"weld_id":weld_id,"part":"P-1042","tolerance":{"width_mm":[5.0,high]},
                        "min_frames":MIN_FRAMES,"min_confidence":0.5});

    let mut ws = connect(&server).await;
    // Recorded to Rerun too: the events go on the frame timeline.
    let mut first = start(&id, &scene, record.clone());
    first["rerun"] = json!(true);
    send(&mut ws, first).await;
    let first_answer = recv(&mut ws).await.unwrap();
    assert_eq!(first_answer["type"], "started");
    let session = first_answer["session_id"].as_str().unwrap().to_string();
    for i in 0..scene.frames.len() {
        ws.send(Message::Binary(envelope(&scene, i, i as u64).into()))
            .await
            .unwrap();
    }
    send(&mut ws, json!({"type":"stop"})).await;
    let (measured, summary) = until_summary(&mut ws).await;
    assert_eq!(measured.len(), 40);
    assert_eq!(
        summary["record"],
        json!({"weld_id":weld_id,"verdict":"fail","events":expected.len()}),
        "{summary}"
    );

    crate::recording::assert_session_entities(&server, &session, &["/weld/events"]).await;

    // The record over REST: the events where the truth puts them.
    let (status, body) = get(server.at(&weld_path(weld_id))).await;
    assert_eq!(status, 200, "{body}");
    let weld: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(weld["status"], "done");
    assert_eq!(weld["verdict"], "fail");
    assert_eq!(
        (weld["frames"].as_u64(), weld["measured"].as_u64()),
        (Some(40), Some(40))
    );
    assert_eq!(weld["model_id"], id.as_str());
    let events = weld["events"].as_array().unwrap();
    let got: Vec<(usize, usize)> = events
        .iter()
        .map(|e| {
            (
                e["from_seq"].as_u64().unwrap() as usize,
                e["to_seq"].as_u64().unwrap() as usize,
            )
        })
        .collect();
    assert_eq!(got, expected, "{events:?}");
    for (e, &(from, to)) in events.iter().zip(&expected) {
        assert_eq!(e["quantity"], "width_mm");
        assert_eq!(e["from_t_ms"].as_f64(), Some(from as f64 * 33.0));
        assert_eq!(e["cnc_to"][0].as_f64(), Some(100.0 + 0.04 * to as f64));
        let worst = truth[from..=to].iter().cloned().fold(0.0, f64::max);
        assert!(
            (e["worst"].as_f64().unwrap() - worst).abs() < 0.05,
            "{e} vs {worst}"
        );
    }
    // The statistics are the frames' own.
    let widths: Vec<f64> = measured
        .iter()
        .map(|m| m["width"]["mm"].as_f64().unwrap())
        .collect();
    let mean = widths.iter().sum::<f64>() / widths.len() as f64;
    let stats = &weld["stats"]["width_mm"];
    assert!(
        (stats["mean"].as_f64().unwrap() - mean).abs() < 1e-9,
        "{stats}"
    );
    let max = widths.iter().cloned().fold(0.0, f64::max);
    assert_eq!(stats["max"].as_f64(), Some(max));
    assert_eq!(stats["n"], 40);

    // The frames as CSV and as a JSON page: the numbers of the stream, in order.
    let (status, csv) =
        get(server.at(&format!("{}/measurements?format=csv", weld_path(weld_id)))).await;
    assert_eq!(status, 200);
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 41, "a header and one row per frame");
    assert!(lines[0].starts_with("seq,t_ms,cnc_x"));
    for (row, m) in lines[1..].iter().zip(&measured) {
        let fields: Vec<&str> = row.split(',').collect();
        assert_eq!(fields[0], m["seq"].to_string());
        assert_eq!(
            fields[5].parse::<f64>().ok(),
            m["width"]["mm"].as_f64(),
            "{row}"
        );
    }
    let (_, page) = get(server.at(&format!(
        "{}/measurements?from_seq=30&limit=5",
        weld_path(weld_id)
    )))
    .await;
    let page: Value = serde_json::from_str(&page).unwrap();
    let seqs: Vec<u64> = page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["seq"].as_u64().unwrap())
        .collect();
    assert_eq!(
        (seqs, page["next_seq"].as_u64()),
        (vec![30, 31, 32, 33, 34], Some(35))
    );

    // Listed under its part and verdict, not under others.
    let (_, list) = get(server.at("/v1/welds?part=P-1042&verdict=fail")).await;
    let list: Value = serde_json::from_str(&list).unwrap();
    assert_eq!(list["items"][0]["weld_id"], weld_id);
    let (_, none) = get(server.at("/v1/welds?verdict=pass")).await;
    assert_eq!(
        serde_json::from_str::<Value>(&none).unwrap()["items"],
        json!([])
    );
    let (status, bad) = get(server.at("/v1/welds?verdict=maybe")).await;
    assert_eq!(status, 400, "{bad}");

    // The same weld_id again: refused, unless appended.
    let mut ws = connect(&server).await;
    send(&mut ws, start(&id, &scene, record.clone())).await;
    let reason = refusal(&mut ws).await;
    assert!(reason.starts_with("weld_exists"), "{reason}");
    let mut appended = record.clone();
    appended["append"] = json!(true);
    let (mut ws, _) = started(&server, start(&id, &scene, appended)).await;
    for i in 0..5 {
        ws.send(Message::Binary(envelope(&scene, i, 100 + i as u64).into()))
            .await
            .unwrap();
    }
    send(&mut ws, json!({"type":"stop"})).await;
    let (_, summary) = until_summary(&mut ws).await;
    // Judged over all 45 frames: the first five again after the last 40.
    let both: Vec<f64> = truth.iter().chain(&truth[..5]).copied().collect();
    assert_eq!(
        summary["record"]["events"],
        runs_above(&both, high).len(),
        "{summary}"
    );
    let (_, body) = get(server.at(&weld_path(weld_id))).await;
    let weld: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(weld["frames"], 45, "appended after the first 40");
    // A bad record is refused at start with what to change.
    let mut ws = connect(&server).await;
    send(&mut ws, start(&id, &scene, json!({"weld_id":"has space"}))).await;
    assert!(refusal(&mut ws).await.contains("weld_id"));

    // Deleting needs no more than the id; afterwards it is gone.
    let http = reqwest::Client::new();
    let del = http
        .delete(server.at(&weld_path(weld_id)))
        .send()
        .await
        .unwrap();
    assert_eq!(del.status(), 204);
    assert_eq!(get(server.at(&weld_path(weld_id))).await.0, 404);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_service_killed_mid_weld_leaves_the_record_interrupted_with_every_answered_frame() {
    let data = tempfile::tempdir().unwrap();
    let dir = data.path().to_path_buf();
    let server = tokio::task::spawn_blocking(move || Server::start_in(&dir, &[]))
        .await
        .unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(12, 5);
    let weld_id = "P-7/seam-1";
    let record = json!({"weld_id":weld_id,"tolerance":{"width_mm":[5.0,7.0]}});
    let (mut ws, _) = started(&server, start(&id, &scene, record.clone())).await;
    for i in 0..30u64 {
        ws.send(Message::Binary(envelope(&scene, i as usize, i).into()))
            .await
            .unwrap();
        assert_eq!(recv(&mut ws).await.unwrap()["seq"], i);
    }
    // A pause, then more frames in flight (sent, not yet answered), then kill -9.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    for i in 30..36u64 {
        ws.send(Message::Binary(envelope(&scene, i as usize, i).into()))
            .await
            .unwrap();
    }
    drop(server);
    drop(ws);

    let dir = data.path().to_path_buf();
    let server = tokio::task::spawn_blocking(move || Server::start_in(&dir, &[]))
        .await
        .unwrap();
    // The dead writer's heartbeat goes stale within seconds: then the record reads interrupted.
    let mut weld = Value::Null;
    for _ in 0..100 {
        let (status, body) = get(server.at(&weld_path(weld_id))).await;
        assert_eq!(status, 200, "{body}");
        weld = serde_json::from_str(&body).unwrap();
        if weld["status"] != "running" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert_eq!(weld["status"], "interrupted", "{weld}");
    let frames = weld["frames"].as_u64().unwrap();
    // The 30 answered frames are stored; of the 6 in flight, those measured before the kill may be.
    assert!((30..=36).contains(&frames), "{frames} frames kept");
    // The scene's 12 frames over and over: where it starts again the tracker may doubt a frame.
    let (measured, doubtful) = (
        weld["measured"].as_u64().unwrap(),
        weld["doubtful"].as_u64().unwrap(),
    );
    assert_eq!(measured + doubtful, frames);
    assert_eq!(weld["stats"]["width_mm"]["n"], measured);
    assert!(
        weld["verdict"].is_string(),
        "judged from its frames: {weld}"
    );
    let (_, csv) = get(server.at(&format!("{}/measurements?format=csv", weld_path(weld_id)))).await;
    let seqs: Vec<u64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(
        seqs,
        (0..frames).collect::<Vec<_>>(),
        "every frame once, in order"
    );
    // Appending after the restart continues the record.
    let mut appended = record.clone();
    appended["append"] = json!(true);
    let (mut ws, _) = started(&server, start(&id, &scene, appended)).await;
    ws.send(Message::Binary(envelope(&scene, 0, 1000).into()))
        .await
        .unwrap();
    send(&mut ws, json!({"type":"stop"})).await;
    let (_, summary) = until_summary(&mut ws).await;
    assert_eq!(summary["record"]["verdict"], "pass", "{summary}");
    let (_, body) = get(server.at(&weld_path(weld_id))).await;
    let weld: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (weld["status"].as_str(), weld["frames"].as_u64()),
        (Some("done"), Some(frames + 1))
    );
}

/// One stream with a record through `server`: the summary's record.
async fn weld_through(server: &Server, id: &str, scene: &BeadScene, weld_id: &str) -> Value {
    let mut ws = connect(server).await;
    let record = json!({"weld_id":weld_id,"tolerance":{"width_mm":[5.0,7.0]}});
    send(&mut ws, start(id, scene, record)).await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    for i in 0..scene.frames.len() {
        ws.send(Message::Binary(envelope(scene, i, i as u64).into()))
            .await
            .unwrap();
    }
    send(&mut ws, json!({"type":"stop"})).await;
    until_summary(&mut ws).await.1["record"].clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_replicas_on_one_database_write_their_own_welds() {
    let a = tokio::task::spawn_blocking(Server::start).await.unwrap();
    // The replica shares the first's database (PostgreSQL when the suite runs on it).
    let b = tokio::task::block_in_place(|| Server::start_sharing(&a, &[]));
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&a, &rig).await;
    let scene = beads(20, 9);
    let (ra, rb) = tokio::join!(
        weld_through(&a, &id, &scene, "R-1/seam-1"),
        weld_through(&b, &id, &scene, "R-2/seam-1")
    );
    assert_eq!(
        (ra["verdict"].as_str(), rb["verdict"].as_str()),
        (Some("pass"), Some("pass"))
    );
    for (server, other) in [(&a, "R-2/seam-1"), (&b, "R-1/seam-1")] {
        let (status, body) = get(server.at(&weld_path(other))).await;
        assert_eq!(status, 200, "{body}");
        let w: Value = serde_json::from_str(&body).unwrap();
        assert_eq!(
            (w["status"].as_str(), w["frames"].as_u64()),
            (Some("done"), Some(20))
        );
    }
    // One weld_id across replicas: the second is refused.
    let mut ws = connect(&b).await;
    send(&mut ws, start(&id, &scene, json!({"weld_id":"R-1/seam-1"}))).await;
    assert!(refusal(&mut ws).await.starts_with("weld_exists"));
}
