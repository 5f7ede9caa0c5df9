//! Several instances on one database, as replicas behind a load balancer: what one stores the
//! other serves at once, concurrent revision writes through both leave a gapless history, and
//! (on PostgreSQL) a stream running on one is listed, watched and its recording served by the
//! other.

use serde_json::{json, Value};

use crate::harness::{client, form, synthetic_views, Call, Server, PATTERN_9X6};

fn pose_with_z(z: f64) -> Value {
    json!({
        "R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "t_cw": [-6.46, -2.73, z],
        "machine": {"cnc_origin": [180.29, 257.68, 247.33], "cnc_capture": [198.49, 266.65, 244.44]}
    })
}

#[test]
fn a_model_calibrated_through_one_instance_is_served_by_the_other() {
    let a = Server::start_with(&["--images-in-db"]);
    let b = Server::start_sharing(&a, &["--images-in-db"]);
    let http = client();
    let res = http
        .post(a.at("/v1/models/calibrate"))
        .multipart(form(&synthetic_views(8, 41), PATTERN_9X6))
        .answer();
    assert_eq!(res.status, 201);
    let model = res.body;
    let id = model["id"].as_str().unwrap();

    let seen = http.get(b.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(seen, model, "the replica serves the model as stored");
    let list = http.get(b.at("/v1/models")).ok_json();
    assert!(list.as_array().unwrap().iter().any(|m| m["id"] == id));
    // The calibration images live in the database, so the replica has them too.
    let sha = model["per_view"][0]["sha256"].as_str().unwrap();
    let res = http.get(b.at(&format!("/v1/images/{sha}"))).send().unwrap();
    assert_eq!(res.status(), 200);
    assert!(res.bytes().unwrap().starts_with(b"\x89PNG"));
    assert!(
        !b.data_dir().join("images").exists() && !a.data_dir().join("images").exists(),
        "with --images-in-db no image is written to a data dir"
    );

    // Deleted through B, gone through A.
    assert_eq!(
        http.delete(b.at(&format!("/v1/models/{id}")))
            .answer()
            .status,
        204
    );
    assert_eq!(
        http.get(a.at(&format!("/v1/models/{id}"))).answer().status,
        404
    );
}

#[test]
fn fifty_concurrent_revision_writes_through_two_instances_leave_a_gapless_history() {
    let a = Server::start();
    let b = Server::start_sharing(&a, &[]);
    let http = client();
    let model = http
        .post(a.at("/v1/models"))
        .json(&json!({
            "name": "shared camera",
            "image_size": {"width": 800, "height": 600},
            "K": [[8077.7, 0, 399.5], [0, 8077.7, 299.5], [0, 0, 1]],
            "dist": [0, 0, 0, 0, 0]
        }))
        .ok_json();
    let id = model["id"].as_str().unwrap().to_string();

    let zs: Vec<f64> = (0..50).map(|i| 200.0 + i as f64).collect();
    let statuses: Vec<u16> = std::thread::scope(|s| {
        let handles: Vec<_> = zs
            .iter()
            .enumerate()
            .map(|(i, &z)| {
                let (server, id, http) = (if i % 2 == 0 { &a } else { &b }, &id, &http);
                s.spawn(move || {
                    http.put(server.at(&format!("/v1/models/{id}/extrinsics")))
                        .json(&pose_with_z(z))
                        .answer()
                        .status
                        .as_u16()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(
        statuses.iter().all(|&s| s == 200),
        "every writer stored its revision (retried on conflict): {statuses:?}"
    );

    let revisions = http
        .get(b.at(&format!("/v1/models/{id}/revisions")))
        .ok_json();
    let numbers: Vec<u64> = revisions
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["revision"].as_u64().unwrap())
        .collect();
    assert_eq!(numbers, (1..=51).collect::<Vec<_>>(), "gapless");

    // Each write is in exactly one revision, each revision whole: the imported intrinsics kept,
    // the pose one of those sent.
    let mut stored: Vec<f64> = (2..=51)
        .map(|r| {
            let m = http
                .get(a.at(&format!("/v1/models/{id}?revision={r}")))
                .ok_json();
            assert_eq!(m["revision"], r);
            assert_eq!(m["K"], model["K"]);
            assert_eq!(m["source"], "pose");
            m["pose"]["t_cw"][2].as_f64().unwrap()
        })
        .collect();
    stored.sort_by(f64::total_cmp);
    assert_eq!(stored, zs);
    let latest = http.get(a.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(latest["revision"], 51);
}

/// The cross-replica feed needs PostgreSQL's LISTEN/NOTIFY: this runs in the suite's PostgreSQL
/// pass (scripts/test), and says so in the SQLite one.
fn on_postgres(test: &str) -> bool {
    let on = std::env::var_os("WELDVISION_TEST_POSTGRES").is_some();
    if !on {
        eprintln!("{test}: runs in the PostgreSQL pass of scripts/test (WELDVISION_TEST_POSTGRES)");
    }
    on
}

/// `GET /v1/sessions` of `server`.
async fn sessions(server: &Server) -> Value {
    reqwest::get(server.at("/v1/sessions"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_on_one_replica_is_listed_watched_and_its_recording_served_by_another() {
    use crate::stream::{beads, calibrated_and_posed, connect, png, recv, seeds, send};
    use futures_util::SinkExt;
    use std::time::{Duration, Instant};
    use tokio_tungstenite::tungstenite::Message;

    if !on_postgres("cross-replica watch") {
        return;
    }
    let a = tokio::task::spawn_blocking(|| Server::start_with(&["--images-in-db"]))
        .await
        .unwrap();
    let a = std::sync::Arc::new(a);
    let b = {
        let a = a.clone();
        tokio::task::spawn_blocking(move || Server::start_sharing(&a, &["--images-in-db"]))
            .await
            .unwrap()
    };
    let rig = weldvision_synth::torch::TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&a, &rig).await;
    let scene = beads(24, 11);
    let frames: Vec<Vec<u8>> = scene.frames.iter().map(|f| png(&f.image)).collect();
    let mut feeder = connect(&a).await;
    send(
        &mut feeder,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)},"rerun":true}),
    )
    .await;
    let started = recv(&mut feeder).await.unwrap();
    assert_eq!(started["type"], "started", "{started}");
    let session = started["session_id"].as_str().unwrap().to_string();

    // Listed by the other replica (its row is written as the session starts).
    let http = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    let listed = loop {
        let running = sessions(&b).await;
        if let Some(s) = running
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["session_id"] == session.as_str())
        {
            break s.clone();
        }
        assert!(
            Instant::now() < deadline,
            "B never listed A's session: {running}"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(listed["model_id"], id.as_str());

    // Watched through B while A measures, a frame every 150 ms (the bus carries up to 10 a
    // second): the watcher's lease reaches A within its next heartbeat.
    let url = b.url.replace("http://", "ws://") + &format!("/v1/sessions/{session}/watch");
    let (mut watcher, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let hello = recv(&mut watcher).await.unwrap();
    assert_eq!(hello["type"], "watching", "{hello}");
    assert_eq!(hello["session"]["session_id"], session.as_str());
    let watching = tokio::spawn(crate::watch::watch_to_end(watcher));
    for f in &frames {
        feeder
            .send(Message::Binary(f.clone().into()))
            .await
            .unwrap();
        assert_eq!(recv(&mut feeder).await.unwrap()["type"], "measurement");
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    send(&mut feeder, json!({"type":"stop"})).await;
    let summary = recv(&mut feeder).await.unwrap();
    assert_eq!(summary["type"], "summary");
    let (images, measurements, seen_summary, closed) = watching.await.unwrap();
    println!(
        "watched through the other replica: {} of {} frames, {} measurements, summary {}",
        images.len(),
        frames.len(),
        measurements.len(),
        seen_summary.is_some()
    );
    // The first second may pass before A sees the lease; after it every frame is carried.
    assert!(images.len() >= frames.len() / 2, "{} images", images.len());
    for (seq, bytes) in &images {
        assert_eq!(
            bytes, &frames[*seq as usize],
            "frame {seq} as the feeder sent it"
        );
    }
    assert!(measurements.len() >= frames.len() / 2);
    assert!(measurements
        .iter()
        .all(|m| m["width"]["mm"].as_f64().is_some()));
    assert_eq!(seen_summary.expect("the summary")["measured"], frames.len());
    assert_eq!(closed, Some(1000), "closed when the session ended");

    // Ended: listed nowhere; its recording is served by B from the database.
    let running = sessions(&b).await;
    assert!(
        running
            .as_array()
            .unwrap()
            .iter()
            .all(|s| s["session_id"] != session.as_str()),
        "{running}"
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    let recording = loop {
        let res = http
            .get(b.at(&format!("/v1/sessions/{session}/recording")))
            .send()
            .await
            .unwrap();
        if res.status() == 200 {
            break res.bytes().await.unwrap();
        }
        assert!(
            Instant::now() < deadline,
            "B does not serve A's recording: {}",
            res.status()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let on_a = http
        .get(a.at(&format!("/v1/sessions/{session}/recording")))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    assert!(!recording.is_empty());
    assert_eq!(recording, on_a, "the same .rrd from either replica");
}
