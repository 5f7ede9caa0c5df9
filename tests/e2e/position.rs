//! Robot positioning over HTTP and the WebSocket against the real binary: the end-face camera
//! imported, the scale taught from a rendered image of marks, then a stream of target frames
//! with their laser ranges mapped to robot coordinates. Owns no product code.

use serde_json::{json, Value};
use weldvision_api::{encode_envelope, FrameHeader};
use weldvision_synth::endface::{EndFace, EndFaceRig};

use crate::harness::{Call, Server};
use crate::stream::{connect, png, recv, send};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn teach_the_scale_then_stream_targets_to_robot_coordinates() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = EndFaceRig::paper_like();
    let (face, marks) = EndFace::teaching();
    let pose = rig.pose([15.0, 15.0], 200.0, 2.0, 0.0);
    let teaching = png(&rig.render(&face, &pose, 1).unwrap());
    let origin = [512.0, -140.0, 310.0];
    let k = rig.camera.k;
    let body = json!({"name": "flange camera", "image_size": {"width": 1280, "height": 1024},
                      "K": [[k[(0,0)], 0.0, k[(0,2)]], [0.0, k[(1,1)], k[(1,2)]], [0.0, 0.0, 1.0]],
                      "dist": rig.camera.dist[..5].to_vec()});
    let blank = png(&rig
        .render(&EndFace::with_target([200.0, 200.0], 1.0), &pose, 2)
        .unwrap());
    let (server, id) = tokio::task::spawn_blocking({
        let marks = marks.clone();
        let teaching = teaching.clone();
        move || {
            let http = reqwest::blocking::Client::new();
            let model = http.post(server.at("/v1/models")).json(&body).ok_json();
            let id = model["id"].as_str().unwrap().to_string();
            let url = server.at(&format!("/v1/models/{id}/scale"));
            let form = |marks: &str, range: &str, image: &[u8]| {
                reqwest::blocking::multipart::Form::new()
                    .text("marks", marks.to_string())
                    .text("range_mm", range.to_string())
                    .text("origin", "[512,-140,310]")
                    .part(
                        "image",
                        reqwest::blocking::multipart::Part::bytes(image.to_vec())
                            .file_name("marks.png"),
                    )
            };
            let marks_json = serde_json::to_string(&marks).unwrap();
            // Refusals first: nothing is stored by any of them.
            for (f, status, code) in [
                (form(&marks_json, "0", &teaching), 400, "invalid_parameter"),
                (
                    form(&marks_json, "-200", &teaching),
                    400,
                    "invalid_parameter",
                ),
                (
                    form("[[0,0],[1]]", "200", &teaching),
                    400,
                    "invalid_parameter",
                ),
                (
                    form("[[0,0],[20,0],[0,45],[33,12]]", "200", &teaching),
                    422,
                    "marks_unmatched",
                ),
                (form(&marks_json, "200", &blank), 422, "marks_not_found"),
            ] {
                let res = http.post(&url).multipart(f).answer();
                assert_eq!(res.status, status);
                let p = res.body;
                assert_eq!(p["code"], code, "{p}");
                assert!(!p["detail"].as_str().unwrap().is_empty());
            }
            let res = http
                .post(&url)
                .multipart(form(&marks_json, "200", &teaching))
                .answer();
            assert_eq!(res.status, 200);
            let scale = res.body;
            let f = scale["f_px_per_mm"].as_f64().unwrap();
            assert!((f - 6.742).abs() < 0.02, "{scale}");
            assert_eq!(scale["marks"].as_array().unwrap().len(), 5);
            assert!(
                scale["face_pose"]["tilt_deg"].as_f64().unwrap() < 0.3,
                "{scale}"
            );
            let model = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
            assert_eq!(model["revision"], 2, "import, then the scale");
            assert_eq!(model["source"], "scale");
            (server, id)
        }
    })
    .await
    .unwrap();

    // Targets at known face positions, the camera 10 % nearer than at teaching.
    let near = rig.pose([15.0, 15.0], 180.0, 2.0, 0.0);
    let targets = [[5.0, 5.0], [25.0, 10.0], [12.0, 28.0]];
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["position"],
               "position":{"target":"largest","z_mm":300.0},"rerun":true}),
    )
    .await;
    let started = recv(&mut ws).await.unwrap();
    assert_eq!(started["type"], "started", "{started}");
    let session = started["session_id"].as_str().unwrap().to_string();
    use futures_util::SinkExt;
    for (i, at) in targets.iter().enumerate() {
        let image = png(&rig
            .render(&EndFace::with_target(*at, 1.5), &near, 20 + i as u64)
            .unwrap());
        let header = FrameHeader {
            seq: Some(i as u64),
            range_mm: Some(180.0),
            contact: Some(i == 2),
            ..Default::default()
        };
        ws.send(tokio_tungstenite::tungstenite::Message::Binary(
            encode_envelope(&header, &image).into(),
        ))
        .await
        .unwrap();
    }
    // A frame whose range is negative: a warning, never a position.
    let image = png(&rig
        .render(&EndFace::with_target([5.0, 5.0], 1.5), &near, 30)
        .unwrap());
    let bad = FrameHeader {
        seq: Some(3),
        range_mm: Some(-180.0),
        ..Default::default()
    };
    ws.send(tokio_tungstenite::tungstenite::Message::Binary(
        encode_envelope(&bad, &image).into(),
    ))
    .await
    .unwrap();
    for (i, at) in targets.iter().enumerate() {
        let m = recv(&mut ws).await.unwrap();
        assert_eq!(m["type"], "measurement", "{m}");
        let p = &m["position"];
        let x = p["robot_mm"][0].as_f64().unwrap();
        let y = p["robot_mm"][1].as_f64().unwrap();
        let err = (x - origin[0] - at[0]).hypot(y - origin[1] - at[1]);
        assert!(err < 0.2, "{at:?}: {m}");
        assert_eq!(p["robot_mm"][2], 300.0);
        assert_eq!(p["path"], "ray");
        assert_eq!(p["range_mm"], 180.0);
        assert_eq!(p["z_confirmed"], i == 2);
    }
    let m = recv(&mut ws).await.unwrap();
    assert!(m["position"].is_null(), "{m}");
    assert_eq!(m["warnings"][0]["code"], "invalid_range");
    send(&mut ws, json!({"type":"stop"})).await;
    assert_eq!(recv(&mut ws).await.unwrap()["measured"], 4);
    crate::recording::assert_session_entities(
        &server,
        &session,
        &[
            "/world/camera/image/marks",
            "/world/camera/image/target",
            "/position/robot_mm",
        ],
    )
    .await;

    // /measure takes the same envelope: one frame, one position.
    let frame = encode_envelope(
        &FrameHeader {
            range_mm: Some(180.0),
            ..Default::default()
        },
        &png(&rig
            .render(&EndFace::with_target([25.0, 10.0], 1.5), &near, 31)
            .unwrap()),
    );
    let measured: Value = tokio::task::spawn_blocking({
        let url = server.at(&format!("/v1/models/{id}/measure"));
        move || {
            let form = reqwest::blocking::multipart::Form::new()
                .text(
                    "request",
                    r#"{"measure":["position"],"position":{"target":"nearest_centre","z_mm":250}}"#,
                )
                .part(
                    "image",
                    reqwest::blocking::multipart::Part::bytes(frame).file_name("frame.wvf"),
                );
            let res = reqwest::blocking::Client::new()
                .post(url)
                .multipart(form)
                .answer();
            assert_eq!(res.status, 200);
            res.body
        }
    })
    .await
    .unwrap();
    let p = &measured["position"]["robot_mm"];
    let err = (p[0].as_f64().unwrap() - origin[0] - 25.0)
        .hypot(p[1].as_f64().unwrap() - origin[1] - 10.0);
    assert!(err < 0.2 && p[2] == 250.0, "{measured}");

    // Teaching by distances (the paper's D_mn) gives the same F.
    let pairs: Vec<(usize, usize, f64)> = (0..marks.len())
        .flat_map(|a| (a + 1..marks.len()).map(move |b| (a, b)))
        .map(|(a, b)| {
            (
                a,
                b,
                (marks[a][0] - marks[b][0]).hypot(marks[a][1] - marks[b][1]),
            )
        })
        .collect();
    let by_distances: Value = tokio::task::spawn_blocking({
        let url = server.at(&format!("/v1/models/{id}/scale"));
        let teaching = teaching.clone();
        move || {
            let form = reqwest::blocking::multipart::Form::new()
                .text("distances", serde_json::to_string(&pairs).unwrap())
                .text("range_mm", "200")
                .text("origin", "[512,-140,310]")
                .part(
                    "image",
                    reqwest::blocking::multipart::Part::bytes(teaching).file_name("marks.png"),
                );
            let res = reqwest::blocking::Client::new()
                .post(url)
                .multipart(form)
                .answer();
            assert_eq!(res.status, 200);
            res.body
        }
    })
    .await
    .unwrap();
    assert!(
        (by_distances["f_px_per_mm"].as_f64().unwrap() - 6.742).abs() < 0.02,
        "{by_distances}"
    );
    assert_eq!(by_distances["warnings"][0]["code"], "distances_only");

    // A model without a scale refuses position at start, naming the route.
    let mut ws = connect(&server).await;
    let bare = tokio::task::spawn_blocking({
        let url = server.url.clone();
        move || {
            let v = reqwest::blocking::Client::new()
                .post(format!("{url}/v1/models"))
                .json(&json!({"image_size": {"width": 1280, "height": 1024},
                              "K": [[1347.0, 0.0, 640.0], [0.0, 1347.0, 512.0], [0.0, 0.0, 1.0]],
                              "dist": [0.0, 0.0, 0.0, 0.0, 0.0]}))
                .ok_json();
            v["id"].as_str().unwrap().to_string()
        }
    })
    .await
    .unwrap();
    send(
        &mut ws,
        json!({"type":"start","model_id":bare,"measure":["position"],"position":{"z_mm":300.0}}),
    )
    .await;
    let reason = crate::stream::refusal(&mut ws).await;
    assert!(reason.contains("/scale"), "{reason}");
}
