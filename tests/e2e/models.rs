//! The model routes over HTTP: calibrate, read, export, revisions, import, delete, and the curl
//! walk-through script run as documentation. Owns the happy paths; refusals are in bad_input.rs.

use std::process::Command;

use serde_json::Value;

use crate::harness::{client, form, synthetic_views, Call, Server, PATTERN_9X6};

#[test]
fn calibrate_read_export_and_delete_a_model() {
    let server = Server::start();
    let http = client();
    let views = synthetic_views(12, 3);
    let res = http
        .post(server.at("/v1/models/calibrate"))
        .multipart(
            form(&views, PATTERN_9X6)
                .text("name", "cell 4 camera")
                .text("options", r#"{"fix_k3":true}"#),
        )
        .send()
        .unwrap();
    assert_eq!(res.status(), 201);
    let location = res.headers()["location"].to_str().unwrap().to_string();
    let model: Value = res.json().unwrap();
    let id = model["id"].as_str().unwrap();
    assert_eq!(location, format!("/v1/models/{id}"));
    assert_eq!(model["name"], "cell 4 camera");
    assert_eq!(model["revision"], 1);
    assert_eq!(model["options"]["fix_k3"], true);
    assert_eq!(model["dist"][4], 0.0, "fix_k3 keeps k3 at zero");
    let fx = model["K"][0][0].as_f64().unwrap();
    assert!((fx - 1000.0).abs() < 2.0, "fx {fx}");
    assert_eq!(model["per_view"].as_array().unwrap().len(), 12);
    assert!(model["per_view"]
        .as_array()
        .unwrap()
        .iter()
        .all(|v| v["status"] == "used" && v["sha256"].as_str().unwrap().len() == 64));
    assert!(model["coverage"]["fraction"].as_f64().unwrap() > 0.3);
    assert!(model["std"]["fx"].as_f64().unwrap() > 0.0);

    // Every input image is kept under its digest.
    for v in model["per_view"].as_array().unwrap() {
        let sha = v["sha256"].as_str().unwrap();
        assert!(server
            .data_dir()
            .join("images")
            .join(&sha[..2])
            .join(format!("{sha}.bin"))
            .exists());
    }
    // ... and served back by it, with the corners and their reprojections in the report, so a
    // client can draw the residuals over the image.
    let v0 = &model["per_view"][0];
    let res = http
        .get(server.at(&format!("/v1/images/{}", v0["sha256"].as_str().unwrap())))
        .send()
        .unwrap();
    assert_eq!(res.status(), 200);
    assert_eq!(res.headers()["content-type"], "image/png");
    assert!(res.bytes().unwrap().starts_with(b"\x89PNG"));
    let corners = v0["corners_px"].as_array().unwrap();
    let reprojected = v0["reprojected_px"].as_array().unwrap();
    assert_eq!(corners.len(), 54);
    assert_eq!(reprojected.len(), 54);
    let worst = corners
        .iter()
        .zip(reprojected)
        .map(|(c, r)| {
            (c[0].as_f64().unwrap() - r[0].as_f64().unwrap())
                .hypot(c[1].as_f64().unwrap() - r[1].as_f64().unwrap())
        })
        .fold(0.0, f64::max);
    assert!(worst < 1.0, "residuals are sub-pixel: {worst}");
    let res = http
        .get(server.at(&format!("/v1/images/{}", "0".repeat(64))))
        .answer();
    assert_eq!(res.status, 404);
    assert_eq!(res.body["code"], "image_not_found");

    let got = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(got, model);
    let got1 = http
        .get(server.at(&format!("/v1/models/{id}?revision=1")))
        .ok_json();
    assert_eq!(got1, model);
    let missing = http
        .get(server.at(&format!("/v1/models/{id}?revision=2")))
        .answer();
    assert_eq!(missing.status, 404);
    assert_eq!(missing.body["code"], "revision_not_found");

    let yaml = http
        .get(server.at(&format!("/v1/models/{id}?format=opencv-yaml")))
        .send()
        .unwrap();
    assert_eq!(yaml.headers()["content-type"], "application/yaml");
    let yaml = yaml.text().unwrap();
    assert!(yaml.starts_with("%YAML:1.0") && yaml.contains("camera_matrix: !!opencv-matrix"));
    let ros = http
        .get(server.at(&format!("/v1/models/{id}?format=ros-yaml")))
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert!(ros.contains("camera_name: \"cell 4 camera\"") && ros.contains("projection_matrix:"));

    let revs = http
        .get(server.at(&format!("/v1/models/{id}/revisions")))
        .ok_json();
    assert_eq!(revs.as_array().unwrap().len(), 1);
    assert_eq!(revs[0]["source"], "calibrated");

    let list = http.get(server.at("/v1/models")).ok_json();
    assert_eq!(list.as_array().unwrap().len(), 1);
    assert_eq!(list[0]["id"], id);
    assert_eq!(list[0]["rms_px"], model["rms_px"]);

    assert_eq!(
        http.delete(server.at(&format!("/v1/models/{id}")))
            .answer()
            .status,
        204
    );
    assert_eq!(
        http.get(server.at(&format!("/v1/models/{id}")))
            .answer()
            .status,
        404
    );
    assert_eq!(
        http.delete(server.at(&format!("/v1/models/{id}")))
            .answer()
            .status,
        404
    );
    let list = http.get(server.at("/v1/models")).ok_json();
    assert!(list.as_array().unwrap().is_empty());
}

#[test]
fn import_a_model_made_elsewhere_and_find_it_after_a_restart() {
    let server = Server::start();
    let http = client();
    let body = serde_json::json!({
        "name": "PAW paper camera",
        "image_size": {"width": 800, "height": 600},
        "K": [[8077.7, 0, 399.5], [0, 8077.7, 299.5], [0, 0, 1]],
        "dist": [2.95, 1755.86, 0, 0, 5.31]
    });
    let res = http.post(server.at("/v1/models")).json(&body).answer();
    assert_eq!(res.status, 201);
    let model = res.body;
    assert_eq!(model["source"], "imported");
    assert_eq!(model["K"][0][0], 8077.7);
    assert_eq!(model["K"][1][2], 299.5);
    assert_eq!(model["rms_px"], Value::Null);
    let id = model["id"].as_str().unwrap();
    let got = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(got, model);

    // Same data dir, new process: the model is still there.
    let data = tempfile::tempdir().unwrap();
    let model = {
        let first = Server::start_in(data.path(), &[]);
        http.post(first.at("/v1/models")).json(&body).ok_json()
    };
    let second = Server::start_in(data.path(), &[]);
    let got = http
        .get(second.at(&format!("/v1/models/{}", model["id"].as_str().unwrap())))
        .ok_json();
    assert_eq!(got, model);
}
#[test]
fn the_curl_walkthrough_runs_as_written() {
    let server = Server::start();
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in synthetic_views(10, 5) {
        std::fs::write(dir.path().join(name), bytes).unwrap();
    }
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/curl/walkthrough.sh"
    );
    let out = Command::new("bash")
        .arg(script)
        .arg(dir.path())
        .env("WV_URL", &server.url)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "walkthrough failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("walkthrough passed"));
}
