//! A camera on a robot over HTTP: the real eye-in-hand webcam set calibrated as a user would
//! (the lens from its images, then `/hand-eye` with the robot's 4 × 4 poses in metres), the
//! result stored on the model and in both exports, and every refusal saying what to change.

use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_api::{encode_envelope, FrameHeader, RobotPose};

use crate::harness::{Call, Server};
use crate::stream::{recv, started};

fn part(dir: &std::path::Path, name: &str) -> reqwest::blocking::multipart::Part {
    reqwest::blocking::multipart::Part::bytes(std::fs::read(dir.join(name)).unwrap())
        .file_name(name.to_string())
}

#[test]
fn the_real_webcam_on_a_robot_is_calibrated_over_http_and_bad_poses_are_refused() {
    let Some(dir) = crate::harness::real_data(
        "the_real_webcam_on_a_robot_is_calibrated_over_http_and_bad_poses_are_refused",
        "handeye-webcam",
    ) else {
        return;
    };
    let server = Server::start();
    let http = reqwest::blocking::Client::new();
    let set: Value =
        serde_json::from_slice(&std::fs::read(dir.join("poses.json")).unwrap()).unwrap();
    let entries = set["poses"].as_array().unwrap();
    let files: Vec<String> = entries
        .iter()
        .map(|e| e["image"].as_str().unwrap().to_string())
        .collect();
    let pattern = json!({"kind": "chessboard", "cols": 4, "rows": 7, "square_mm": 33}).to_string();
    let mut form = reqwest::blocking::multipart::Form::new().text("pattern", pattern.clone());
    for f in &files {
        form = form.part("images", part(&dir, f));
    }
    let res = http
        .post(server.at("/v1/models/calibrate"))
        .multipart(form)
        .answer();
    assert_eq!(res.status, 201, "{}", res.body);
    let id = res.body["id"].as_str().unwrap().to_string();
    let url = server.at(&format!("/v1/models/{id}/hand-eye"));
    let matrices: Vec<Value> = entries
        .iter()
        .map(|e| json!({"matrix": e["matrix"]}))
        .collect();
    let form = |poses: &Value, units: &str, setup: &str, n: usize| {
        let mut f = reqwest::blocking::multipart::Form::new()
            .text("poses", poses.to_string())
            .text("units", units.to_string())
            .text("setup", setup.to_string());
        for name in &files[..n] {
            f = f.part("images", part(&dir, name));
        }
        f
    };
    let all = Value::Array(matrices.clone());
    let mut mixed = matrices.clone();
    mixed[3] = json!({"xyz": [0.1, 0.2, 0.3], "quat_wxyz": [1, 0, 0, 0]});
    let mut skew = matrices.clone();
    skew[2]["matrix"][0][1] = json!(0.5);
    let refusals = [
        (form(&all, "m", "eye_in_hand", 15), 400, "16 poses"),
        (
            form(&Value::Array(mixed), "m", "eye_in_hand", 16),
            400,
            "one notation",
        ),
        (
            form(&all, "inch", "eye_in_hand", 16),
            400,
            "mm (default) or m",
        ),
        (form(&all, "m", "on_the_torch", 16), 400, "eye_in_hand"),
        (
            form(&Value::Array(skew), "m", "eye_in_hand", 16),
            400,
            "not a rotation",
        ),
        (
            form(&json!({"matrix": 1}), "m", "eye_in_hand", 16),
            400,
            "JSON array",
        ),
    ];
    for (f, status, says) in refusals {
        let res = http.post(&url).multipart(f).answer();
        assert_eq!(res.status, status, "{}", res.body);
        let detail = res.body["detail"].as_str().unwrap_or_default();
        assert!(detail.contains(says), "{says:?} not in {}", res.body);
    }
    let model = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(model["revision"], 1, "refusals store nothing");
    // The real calibration, recorded to Rerun.
    let res = http
        .post(&url)
        .multipart(form(&all, "m", "eye_in_hand", 16).text("rerun", "true"))
        .send()
        .unwrap();
    assert_eq!(res.status(), 200);
    let recording = res
        .headers()
        .get("rerun-recording")
        .map(|v| v.to_str().unwrap().to_string())
        .expect("a Rerun recording when asked");
    let he: Value = res.json().unwrap();
    let rrd = tempfile::tempdir().unwrap();
    let file = rrd.path().join("hand_eye.rrd");
    std::fs::write(
        &file,
        http.get(server.at(&recording))
            .send()
            .unwrap()
            .bytes()
            .unwrap(),
    )
    .unwrap();
    let printed = crate::recording::print_rrd(&file);
    for entity in [
        "/hand_eye/base",
        "/hand_eye/flanges",
        "/hand_eye/grid",
        "/hand_eye/flange",
        "/hand_eye/camera",
        "/hand_eye/log",
    ] {
        assert!(
            printed.contains(entity),
            "{entity} not in the recording:\n{printed}"
        );
    }
    assert_eq!(he["setup"], "eye_in_hand");
    assert!(he["camera_in_flange"]["R"].is_array() && he["grid_in_base"]["t_mm"].is_array());
    let out: Vec<&str> = he["per_view"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["used"] == false)
        .map(|v| v["file"].as_str().unwrap())
        .collect();
    assert_eq!(out, ["color_image007.png", "color_image008.png"], "{he}");
    assert!(
        he["consistency"]["t_rms_mm"].as_f64().unwrap() <= 3.4,
        "{he}"
    );
    assert_eq!(he["u"]["t_mm"].as_array().unwrap().len(), 3);
    let model = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(model["revision"], 2);
    assert_eq!(model["source"], "hand_eye");
    assert_eq!(
        model["hand_eye"]["camera_in_flange"],
        he["camera_in_flange"]
    );
    let yaml = http
        .get(server.at(&format!("/v1/models/{id}?format=opencv-yaml")))
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert!(
        yaml.contains("camera_in_flange_R: !!opencv-matrix"),
        "{yaml}"
    );
    let ros = http
        .get(server.at(&format!("/v1/models/{id}?format=ros-yaml")))
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert!(
        ros.contains("static_transform:\n  parent_frame: flange\n  child_frame: camera"),
        "{ros}"
    );
}

/// (R, t) of a `{"R":…,"t_mm":…}` or a 4 × 4 in metres.
fn transform(v: &Value) -> (Matrix3<f64>, Vector3<f64>) {
    let r = Matrix3::from_fn(|i, j| v["R"][i][j].as_f64().unwrap());
    let t = Vector3::from_fn(|i, _| v["t_mm"][i].as_f64().unwrap());
    (r, t)
}

fn flange_mm(m: &Value) -> (Matrix3<f64>, Vector3<f64>) {
    let r = Matrix3::from_fn(|i, j| m[i][j].as_f64().unwrap());
    let t = Vector3::from_fn(|i, _| m[i][3].as_f64().unwrap() * 1000.0);
    (r, t)
}

/// With a hand-eye result and a pose, a frame (or a `/project`) that carries the robot's flange
/// pose is answered in the base frame too: the camera at flange · camera-in-flange, points
/// through it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_from_the_robot_are_answered_in_its_base_frame() {
    let Some(dir) = crate::harness::real_data(
        "frames_from_the_robot_are_answered_in_its_base_frame",
        "handeye-webcam",
    ) else {
        return;
    };
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let url = server.url.clone();
    let d = dir.clone();
    let (id, flange, x, pose) = tokio::task::spawn_blocking(move || {
        let http = reqwest::blocking::Client::new();
        let set: Value =
            serde_json::from_slice(&std::fs::read(d.join("poses.json")).unwrap()).unwrap();
        let entries = set["poses"].as_array().unwrap().clone();
        let pattern =
            json!({"kind": "chessboard", "cols": 4, "rows": 7, "square_mm": 33}).to_string();
        let mut form = reqwest::blocking::multipart::Form::new().text("pattern", pattern);
        for e in &entries {
            form = form.part("images", part(&d, e["image"].as_str().unwrap()));
        }
        let m = http
            .post(format!("{url}/v1/models/calibrate"))
            .multipart(form)
            .ok_json();
        let id = m["id"].as_str().unwrap().to_string();
        let poses: Vec<Value> = entries
            .iter()
            .map(|e| json!({"matrix": e["matrix"]}))
            .collect();
        let mut form = reqwest::blocking::multipart::Form::new()
            .text("poses", Value::Array(poses).to_string())
            .text("units", "m");
        for e in &entries {
            form = form.part("images", part(&d, e["image"].as_str().unwrap()));
        }
        let he = http
            .post(format!("{url}/v1/models/{id}/hand-eye"))
            .multipart(form)
            .ok_json();
        let body = json!({"R_cw": [[1,0,0],[0,1,0],[0,0,1]], "t_cw": [0,0,300],
                          "machine": {"cnc_origin": [0,0,0], "cnc_capture": [0,0,0]}});
        let pose = http
            .put(format!("{url}/v1/models/{id}/extrinsics"))
            .json(&body)
            .ok_json();
        (
            id,
            entries[0]["matrix"].clone(),
            he["camera_in_flange"].clone(),
            pose,
        )
    })
    .await
    .unwrap();
    let (rb, tb) = flange_mm(&flange);
    let (rx, tx) = transform(&x);
    let (rc, tc) = (rb * rx, rb * tx + tb);
    let robot = RobotPose {
        matrix: Some(std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                let v = flange[i][j].as_f64().unwrap();
                if j == 3 && i < 3 {
                    v * 1000.0
                } else {
                    v
                }
            })
        })),
        ..Default::default()
    };
    // One frame with the robot's pose: the camera in the base frame.
    let (mut ws, _) = started(
        &server,
        json!({"type": "start", "model_id": id, "measure": ["pose"]}),
    )
    .await;
    let image = std::fs::read(dir.join("color_image001.png")).unwrap();
    let header = FrameHeader {
        seq: Some(0),
        robot: Some(robot.clone()),
        ..Default::default()
    };
    futures_util::SinkExt::send(
        &mut ws,
        Message::Binary(encode_envelope(&header, &image).into()),
    )
    .await
    .unwrap();
    let m = recv(&mut ws).await.unwrap();
    assert_eq!(m["type"], "measurement", "{m}");
    let (r, t) = transform(&m["pose"]["camera_in_base"]);
    assert!((t - tc).norm() < 1e-6 && (r - rc).norm() < 1e-9, "{m}");
    // A frame without it: no base frame, no error.
    let bare = FrameHeader {
        seq: Some(1),
        ..Default::default()
    };
    futures_util::SinkExt::send(
        &mut ws,
        Message::Binary(encode_envelope(&bare, &image).into()),
    )
    .await
    .unwrap();
    let m = recv(&mut ws).await.unwrap();
    assert!(m["pose"]["camera_in_base"].is_null(), "{m}");
    // /project with the robot's pose: each point also in the base frame.
    let res: Value = reqwest::Client::new()
        .post(server.at(&format!("/v1/models/{id}/project")))
        .json(&json!({"pixels": [[320.0, 240.0], [100.0, 50.0]], "robot": robot}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let (r_nc, t_nc) = (
        Matrix3::from_fn(|i, j| pose["R_nc"][i][j].as_f64().unwrap()),
        Vector3::from_fn(|i, _| pose["t_nc"][i].as_f64().unwrap()),
    );
    for p in res["points"].as_array().unwrap() {
        let n = Vector3::from_fn(|i, _| p["nozzle_mm"][i].as_f64().unwrap());
        let b = Vector3::from_fn(|i, _| p["base_mm"][i].as_f64().unwrap());
        let expected = rc * (r_nc.transpose() * (n - t_nc)) + tc;
        assert!((b - expected).norm() < 1e-6, "{p}: expected {expected:?}");
    }
}
