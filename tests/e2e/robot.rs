//! A camera on a robot over HTTP: the real eye-in-hand webcam set calibrated as a user would
//! (the lens from its images, then `/hand-eye` with the robot's 4 × 4 poses in metres), the
//! result stored on the model and in both exports, and every refusal saying what to change.

use serde_json::{json, Value};

use crate::harness::{Call, Server};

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
    // The real calibration.
    let res = http
        .post(&url)
        .multipart(form(&all, "m", "eye_in_hand", 16))
        .answer();
    assert_eq!(res.status, 200, "{}", res.body);
    let he = res.body;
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
