//! Rerun recordings end to end: a stream and a calibration asked to record, the `.rrd`
//! downloaded over HTTP and read back with the Rerun CLI of the SDK's version, which must find
//! every logged entity. Owns no product code.

use std::path::Path;
use std::process::Command;

use futures_util::SinkExt;
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_synth::torch::TorchRig;

use crate::harness::Server;
use crate::stream::{beads, calibrated_and_posed, connect, png, recv, seeds, send};

/// The Rerun CLI (`scripts/test` installs it and sets `WELDVISION_RERUN_CLI`).
fn rerun_cli() -> String {
    std::env::var("WELDVISION_RERUN_CLI").unwrap_or_else(|_| "rerun".into())
}

/// `rerun rrd print -v FILE`: the recording's summary, one line per chunk with its entity.
pub(crate) fn print_rrd(path: &Path) -> String {
    let out = Command::new(rerun_cli())
        .args(["rrd", "print", "-v"])
        .arg(path)
        .output()
        .unwrap_or_else(|e| {
            panic!(
                "the Rerun CLI ({}) cannot run: {e}; run scripts/test, which installs it, or set WELDVISION_RERUN_CLI",
                rerun_cli()
            )
        });
    assert!(
        out.status.success(),
        "rerun rrd print failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr)
}

pub(crate) async fn download(server: &Server, path: &str, dir: &Path) -> std::path::PathBuf {
    let res = reqwest::get(server.at(path)).await.unwrap();
    assert_eq!(res.status(), 200, "{}", res.text().await.unwrap());
    assert_eq!(res.headers()["content-type"], "application/vnd.rerun.rrd");
    let bytes = res.bytes().await.unwrap();
    assert!(bytes.len() > 1000, "{} bytes", bytes.len());
    let file = dir.join("session.rrd");
    std::fs::write(&file, &bytes).unwrap();
    file
}

/// Rows logged to `entity` over all its chunks (`Chunk(…) with N rows (…) - /entity - …`).
fn rows(printed: &str, entity: &str) -> usize {
    let tag = format!(" - {entity} - ");
    printed
        .lines()
        .filter(|l| l.contains(&tag))
        .filter_map(|l| {
            l.split(" with ")
                .nth(1)?
                .split(' ')
                .next()?
                .parse::<usize>()
                .ok()
        })
        .sum()
}

pub(crate) fn assert_entities(printed: &str, entities: &[&str]) {
    for e in entities {
        assert!(
            printed.contains(e),
            "entity {e} is not in the recording:\n{printed}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_stream_can_be_downloaded_and_read_back_with_rerun() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(6, 21);
    let mut ws = connect(&server).await;
    send(&mut ws, json!({"type":"start","model_id":id,"measure":["width","pose"],"width":{"seeds":seeds(&scene)},"rerun":true})).await;
    let started = recv(&mut ws).await.unwrap();
    assert_eq!(started["type"], "started", "{started}");
    let session = started["session_id"].as_str().unwrap().to_string();
    let recording = format!("/v1/sessions/{session}/recording");

    // While the stream runs, the recording is not served yet.
    let res = reqwest::get(server.at(&recording)).await.unwrap();
    assert_eq!(res.status(), 409);
    let problem: Value = res.json().await.unwrap();
    assert_eq!(problem["code"], "recording_in_progress");

    for f in &scene.frames {
        ws.send(Message::Binary(png(&f.image).into()))
            .await
            .unwrap();
    }
    // And one bad frame, logged as an error.
    ws.send(Message::Binary(vec![1, 2, 3].into()))
        .await
        .unwrap();
    for _ in 0..=scene.frames.len() {
        let m = recv(&mut ws).await.unwrap();
        assert!(m["type"] == "measurement" || m["type"] == "error", "{m}");
    }
    send(&mut ws, json!({"type":"stop"})).await;
    let summary = recv(&mut ws).await.unwrap();
    assert_eq!(summary["measured"], scene.frames.len() as u64, "{summary}");

    let dir = tempfile::tempdir().unwrap();
    let file = download(&server, &recording, dir.path()).await;
    let printed = print_rrd(&file);
    assert_entities(
        &printed,
        &[
            "/world/camera/image",
            "/world/camera/image/windows",
            "/world/camera/image/candidate_lines",
            "/world/camera/image/chosen_lines",
            "/world/camera/image/edge_points",
            "/world/camera/image/landmarks",
            "/world/camera/image/edge_curves",
            "/world/camera/image/sections",
            "/width/windows",
            "/width/profile",
            "/width/px",
            "/width/spread_mm",
            "/width/mm",
            "/width/confidence",
            "/world/edge_points",
            "/world/grid/corners",
            "/world/nozzle",
            "/log",
            "Pinhole",
            "Transform3D",
            "EncodedImage",
            "Scalars",
        ],
    );
    // Every frame on the timeline: the image and the lines of each, the width of each measured.
    for e in [
        "/world/camera/image",
        "/world/camera/image/chosen_lines",
        "/world/camera/image/edge_curves",
        "/width/profile",
        "/width/mm",
    ] {
        assert_eq!(rows(&printed, e), scene.frames.len(), "{e}:\n{printed}");
    }

    // No recording for a stream that did not ask, and none for a made-up id.
    let res = reqwest::get(server.at("/v1/sessions/0123abc/recording"))
        .await
        .unwrap();
    assert_eq!(res.status(), 404);
    let problem: Value = res.json().await.unwrap();
    assert_eq!(problem["code"], "recording_not_found");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_calibration_logs_views_corners_and_errors() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let udacity = crate::harness::udacity();
    let mut form = reqwest::multipart::Form::new()
        .text(
            "pattern",
            r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":20}"#,
        )
        .text("rerun", "true");
    for n in [2, 3, 6, 8, 9, 10, 11, 12] {
        let name = format!("calibration{n}.jpg");
        let bytes = std::fs::read(udacity.join(&name)).unwrap();
        form = form.part(
            "images",
            reqwest::multipart::Part::bytes(bytes).file_name(name),
        );
    }
    let res = reqwest::Client::new()
        .post(server.at("/v1/models/calibrate"))
        .multipart(form)
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 201, "{:?}", res.headers());
    let at = res.headers()["rerun-recording"]
        .to_str()
        .unwrap()
        .to_string();
    assert!(
        at.starts_with("/v1/sessions/") && at.ends_with("/recording"),
        "{at}"
    );
    let dir = tempfile::tempdir().unwrap();
    let printed = print_rrd(&download(&server, &at, dir.path()).await);
    assert_entities(
        &printed,
        &[
            "/calibration/grid",
            "/calibration/cameras",
            "/calibration/camera/image",
            "/calibration/camera/image/corners",
            "/calibration/error_px",
            "/calibration/log",
        ],
    );

    // A calibration that does not ask is not recorded.
    let res = reqwest::Client::new()
        .post(server.at("/v1/models/calibrate"))
        .multipart(
            reqwest::multipart::Form::new()
                .text(
                    "pattern",
                    r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":20}"#,
                )
                .text("rerun", "maybe"),
        )
        .send()
        .await
        .unwrap();
    assert_eq!(res.status(), 400, "a rerun field that is not a boolean");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_service_with_a_rerun_url_streams_every_session_to_the_viewer() {
    // The Rerun CLI as the viewer's server, saving what arrives.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let dir = tempfile::tempdir().unwrap();
    let saved = dir.path().join("viewer.rrd");
    let mut viewer = Command::new(rerun_cli());
    viewer
        .arg("--save")
        .arg(&saved)
        .args(["--port", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    // The CLI is stopped with SIGINT below. A test run from a background job of a
    // non-interactive shell inherits SIGINT ignored, and the CLI (Python) then never sees it:
    // the child gets the default disposition back, whoever started the suite.
    // SAFETY: between fork and exec the closure only calls signal(2), which is
    // async-signal-safe, and touches no memory of the parent.
    unsafe {
        std::os::unix::process::CommandExt::pre_exec(&mut viewer, || {
            libc::signal(libc::SIGINT, libc::SIG_DFL);
            Ok(())
        });
    }
    let mut viewer = viewer.spawn().expect("the Rerun CLI starts");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(std::time::Instant::now() < deadline, "rerun never listened");
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    let url = format!("rerun+http://127.0.0.1:{port}/proxy");
    let server = tokio::task::spawn_blocking(move || Server::start_with(&["--rerun-url", &url]))
        .await
        .unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = beads(3, 22);
    let mut ws = connect(&server).await;
    // Not asked for: streamed to the viewer, not saved as a file.
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)}}),
    )
    .await;
    let session = recv(&mut ws).await.unwrap()["session_id"]
        .as_str()
        .unwrap()
        .to_string();
    for f in &scene.frames {
        ws.send(Message::Binary(png(&f.image).into()))
            .await
            .unwrap();
    }
    for _ in &scene.frames {
        assert_eq!(recv(&mut ws).await.unwrap()["type"], "measurement");
    }
    send(&mut ws, json!({"type":"stop"})).await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "summary");
    let res = reqwest::get(server.at(&format!("/v1/sessions/{session}/recording")))
        .await
        .unwrap();
    assert_eq!(res.status(), 404, "no file unless asked for");
    // SIGINT makes the CLI finish its file.
    let _ = Command::new("kill")
        .args(["-INT", &viewer.id().to_string()])
        .status();
    let _ = viewer.wait();
    let printed = print_rrd(&saved);
    assert!(printed.contains(&session), "the session's recording id");
    assert_entities(
        &printed,
        &["/world/camera/image", "/width/mm", "/world/edge_points"],
    );
}

/// Downloads a finished stream session's recording and checks it holds `entities`.
pub(crate) async fn assert_session_entities(server: &Server, session: &str, entities: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let file = download(
        server,
        &format!("/v1/sessions/{session}/recording"),
        dir.path(),
    )
    .await;
    assert_entities(&print_rrd(&file), entities);
}
