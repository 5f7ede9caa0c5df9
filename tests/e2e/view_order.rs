//! The views of a calibration in the natural order of their file names (`2.png` before
//! `10.png`), each beside its file name: through the HTTP route (the answer, the stored model)
//! and through `weldvision calibrate` on a folder. Owns only these checks.

use std::process::Command;

use serde_json::Value;
use weldvision_api::sha256_hex;

use crate::harness::{client, form, synthetic_views, Call, Server, PATTERN_9X6};

/// Six synthetic views under names whose upload order and string order are both wrong.
fn named_views() -> Vec<(String, Vec<u8>)> {
    let names = ["10.png", "2.png", "1.png", "b.png", "20.png", "A.png"];
    synthetic_views(names.len(), 11)
        .into_iter()
        .zip(names)
        .map(|((_, bytes), name)| (name.to_string(), bytes))
        .collect()
}

const NATURAL: [&str; 6] = ["1.png", "2.png", "10.png", "20.png", "A.png", "b.png"];

/// The views' file names, and that each view's digest is the one of the image sent under it.
fn files_of(model: &Value, sent: &[(String, Vec<u8>)]) -> Vec<String> {
    let views = model["per_view"].as_array().expect("per_view");
    for v in views {
        let file = v["file"].as_str().unwrap();
        let (_, bytes) = sent.iter().find(|(n, _)| n == file).expect("a file sent");
        assert_eq!(
            v["sha256"],
            sha256_hex(bytes),
            "{file}: the view is its own image"
        );
        assert_eq!(v["status"], "used", "{file}");
    }
    views
        .iter()
        .map(|v| v["file"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn views_come_in_the_natural_order_of_their_file_names() {
    let server = Server::start();
    let http = client();
    let views = named_views();
    let res = http
        .post(server.at("/v1/models/calibrate"))
        .multipart(form(&views, PATTERN_9X6))
        .answer();
    assert_eq!(res.status, 201);
    let model = res.body;
    assert_eq!(files_of(&model, &views), NATURAL);
    // Stored in that order too.
    let id = model["id"].as_str().unwrap();
    let stored = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(files_of(&stored, &views), NATURAL);
    // The exports hold the camera only, no list of views.
    for format in ["opencv-yaml", "ros-yaml"] {
        let text = http
            .get(server.at(&format!("/v1/models/{id}?format={format}")))
            .send()
            .unwrap()
            .text()
            .unwrap();
        assert!(!text.contains(".png"), "{format} lists no views: {text}");
    }

    // The CLI on a folder: the same order, whatever the folder's listing.
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in &views {
        std::fs::write(dir.path().join(name), bytes).unwrap();
    }
    let out = Command::new(env!("CARGO_BIN_EXE_weldvision"))
        .args(["calibrate", "--pattern", "chessboard:9x6:20"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let offline: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(files_of(&offline, &views), NATURAL);
}
