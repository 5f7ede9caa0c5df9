//! The laser light plane and weld-pool depth over HTTP and the WebSocket against the real
//! binary: a posed band-pass camera imported, the plane calibrated from rendered raises, then a
//! stream asking for width and depth together on a frame with a pool. Owns no product code.

use serde_json::{json, Value};
use weldvision_synth::laser::{render, HeightField, LaserLook, LaserRig};

use crate::harness::{Call, Server};
use crate::stream::{connect, png, recv, send};

fn import(server: &Server, rig: &LaserRig) -> String {
    let truth = rig.truth();
    let model = weldvision_measure::tool_pose::posed(truth.model, truth.pose).unwrap();
    let pose = model.pose.unwrap();
    let body = json!({
        "name": "laser sensor",
        "image_size": model.image_size,
        "K": model.k,
        "dist": model.dist,
        "pose": {"R_cw": pose.R_cw, "t_cw": pose.t_cw, "machine": pose.machine},
    });
    let res = reqwest::blocking::Client::new()
        .post(server.at("/v1/models"))
        .json(&body)
        .answer();
    assert_eq!(res.status, 201);
    res.body["id"].as_str().unwrap().to_string()
}

fn plane_form(rig: &LaserRig, offsets: &[f64], sent: &str) -> reqwest::blocking::multipart::Form {
    let mut form = reqwest::blocking::multipart::Form::new().text("offsets", sent.to_string());
    for (i, h) in offsets.iter().enumerate() {
        let img = render(
            rig,
            &HeightField::Level(-h),
            &LaserLook::default(),
            i as u64,
        )
        .unwrap()
        .image;
        form = form.part(
            "images",
            reqwest::blocking::multipart::Part::bytes(png(&img)).file_name(format!("raise{i}.png")),
        );
    }
    form
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_light_plane_then_width_and_depth_in_one_stream() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let (server, id) = tokio::task::spawn_blocking(move || {
        let rig = LaserRig::paper_like();
        let id = import(&server, &rig);
        let http = reqwest::blocking::Client::new();
        let url = server.at(&format!("/v1/models/{id}/laser-plane"));
        // Offsets that do not match the images, and one height only: refused, nothing stored.
        let res = http
            .post(&url)
            .multipart(plane_form(&rig, &[0.0, 2.0], "[0]"))
            .answer();
        assert_eq!(res.status, 400);
        let res = http
            .post(&url)
            .multipart(plane_form(&rig, &[1.0, 1.0, 1.0], "[1,1,1]"))
            .answer();
        assert_eq!(res.status, 422);
        assert_eq!(res.body["code"], "degenerate_geometry");
        // Four raises: the plane.
        let res = http
            .post(&url)
            .multipart(plane_form(&rig, &[0.0, 2.0, 4.0, 6.0], "[0,2,4,6]"))
            .answer();
        assert_eq!(res.status, 200);
        let plane = res.body;
        let truth = rig.light_plane_nozzle();
        let n: Vec<f64> = (0..3).map(|i| plane["n"][i].as_f64().unwrap()).collect();
        let dot = n[0] * truth.n.x + n[1] * truth.n.y + n[2] * truth.n.z;
        assert!(dot.abs().acos().to_degrees() < 0.05, "{plane}");
        assert!((plane["elevation_deg"].as_f64().unwrap() - 25.0).abs() < 0.05);
        assert_eq!(plane["per_image"].as_array().unwrap().len(), 4);
        let model = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
        assert_eq!(model["revision"], 2, "import, then the plane");
        assert_eq!(model["source"], "laser_plane");
        (server, id)
    })
    .await
    .unwrap();

    // A pool 0.38 mm deep where the line crosses it.
    let rig = LaserRig::paper_like();
    let cy = 0.38 / 25f64.to_radians().tan();
    let pool = HeightField::Pool {
        cx: 0.0,
        cy,
        radius: 3.0,
        depth: 0.38,
    };
    let frames: Vec<Vec<u8>> = (0..3)
        .map(|s| {
            png(&render(&rig, &pool, &LaserLook::default(), 100 + s)
                .unwrap()
                .image)
        })
        .collect();
    // The reference line: the flat surface before the arc is struck, sent once at start.
    let reference = {
        use base64::Engine;
        let flat = render(&rig, &HeightField::Flat, &LaserLook::default(), 99).unwrap();
        base64::engine::general_purpose::STANDARD.encode(png(&flat.image))
    };
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width","depth"],"rerun":true,
               "depth":{"reference":reference}}),
    )
    .await;
    let started = recv(&mut ws).await.unwrap();
    assert_eq!(started["type"], "started");
    let session = started["session_id"].as_str().unwrap().to_string();
    use futures_util::SinkExt;
    for f in &frames {
        ws.send(tokio_tungstenite::tungstenite::Message::Binary(
            f.clone().into(),
        ))
        .await
        .unwrap();
    }
    for _ in &frames {
        let m = recv(&mut ws).await.unwrap();
        assert_eq!(m["type"], "measurement", "{m}");
        let depth = m["depth"]["max_depth_mm"].as_f64().expect("depth measured");
        assert!((depth - 0.38).abs() < 0.02, "{depth}");
        assert!(
            m["depth"]["u_mm"].is_null(),
            "an imported camera carries no covariance to state u_mm from: {}",
            m["depth"]["u_mm"]
        );
        assert_eq!(
            m["depth"]["profile_nozzle_mm"].as_array().unwrap().len(),
            m["depth"]["heights_mm"].as_array().unwrap().len()
        );
        // No bead in a laser frame: width is null with a warning, never a made-up value.
        assert!(m["width"].is_null(), "{m}");
        assert!(m["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .any(|w| w["code"] == "bead_not_found"));
    }
    send(&mut ws, json!({"type":"stop"})).await;
    assert_eq!(recv(&mut ws).await.unwrap()["measured"], 3);
    // The recording shows the stripe, the profile, the light plane and the depth series.
    crate::recording::assert_session_entities(
        &server,
        &session,
        &[
            "/world/camera/image/stripe",
            "/world/profile",
            "/world/light_plane",
            "/depth/max_depth_mm",
        ],
    )
    .await;

    // A model without a light plane refuses depth at start, naming the route to fix it.
    let other = tokio::task::spawn_blocking({
        let server_url = server.url.clone();
        move || {
            let truth = LaserRig::paper_like().truth();
            let model = weldvision_measure::tool_pose::posed(truth.model, truth.pose).unwrap();
            let body = json!({"image_size": model.image_size, "K": model.k, "dist": model.dist});
            let v = reqwest::blocking::Client::new()
                .post(format!("{server_url}/v1/models"))
                .json(&body)
                .ok_json();
            v["id"].as_str().unwrap().to_string()
        }
    })
    .await
    .unwrap();
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":other,"measure":["depth"]}),
    )
    .await;
    let reason = crate::stream::refusal(&mut ws).await;
    assert!(
        reason.contains("pose") || reason.contains("laser"),
        "{reason}"
    );
}

/// The torch camera sees the bead and the line across it: one stream measures width and depth
/// on every frame, each against the renderer's truth.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn width_and_depth_both_measured_on_frames_that_show_bead_and_line() {
    use weldvision_synth::bead::{BeadOptions, BeadScene};
    use weldvision_synth::laser::overlay;
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let scene = BeadScene::generate(4, 23, 0.0, &BeadOptions::default()).unwrap();
    let rig = LaserRig::on_torch(&scene, -4.0);
    let (server, id) = tokio::task::spawn_blocking({
        let rig = rig.clone();
        move || {
            let id = import(&server, &rig);
            let res = reqwest::blocking::Client::new()
                .post(server.at(&format!("/v1/models/{id}/laser-plane")))
                .multipart(plane_form(&rig, &[0.0, 1.0, 2.0, 3.0], "[0,1,2,3]"))
                .send()
                .unwrap();
            assert_eq!(res.status(), 200, "{}", res.text().unwrap());
            (server, id)
        }
    })
    .await
    .unwrap();
    let depth_mm = 0.30;
    let pool = HeightField::Pool {
        cx: 0.0,
        cy: depth_mm / 25f64.to_radians().tan(),
        radius: 2.0,
        depth: depth_mm,
    };
    let look = LaserLook {
        amplitude: 80.0,
        noise: 0.0,
        ..Default::default()
    };
    let frames: Vec<Vec<u8>> = scene
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| {
            png(&overlay(&rig, &pool, &look, &f.image, k as u64)
                .unwrap()
                .image)
        })
        .collect();
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width","depth"],
               "width":{"seeds":scene.edge_midpoints_px(0).unwrap()}}),
    )
    .await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    use futures_util::SinkExt;
    for f in &frames {
        ws.send(tokio_tungstenite::tungstenite::Message::Binary(
            f.clone().into(),
        ))
        .await
        .unwrap();
    }
    for truth in &scene.frames {
        let m = recv(&mut ws).await.unwrap();
        assert_eq!(m["type"], "measurement", "{m}");
        let width = m["width"]["mm"]
            .as_f64()
            .unwrap_or_else(|| panic!("width: {m}"));
        let depth = m["depth"]["max_depth_mm"]
            .as_f64()
            .unwrap_or_else(|| panic!("depth: {m}"));
        assert!(
            (width - truth.width_mm).abs() < 0.02,
            "{width} vs {}",
            truth.width_mm
        );
        assert!((depth - depth_mm).abs() < 0.02, "{depth}");
    }
    send(&mut ws, json!({"type":"stop"})).await;
    assert_eq!(recv(&mut ws).await.unwrap()["measured"], 4);
}

/// The structured-light paper's set-up: camera 74.46 mm from the cross-hair at 26.7°, laser
/// 50 mm at 25°.
fn paper_crosshair_setup() -> (
    weldvision_geometry::crosshair::CameraGeometry,
    weldvision_geometry::crosshair::LaserGeometry,
) {
    use weldvision_geometry::crosshair::{CameraGeometry, LaserGeometry};
    let (e, range) = (26.7f64.to_radians(), 74.46);
    let a = 25f64.to_radians();
    (
        CameraGeometry {
            distance_mm: range * e.cos(),
            height_mm: range * e.sin(),
            tilt_deg: 26.7,
        },
        LaserGeometry {
            distance_mm: 50.0 * a.cos(),
            height_mm: 50.0 * a.sin(),
            tilt_deg: 25.0,
            range_mm: 50.0,
        },
    )
}

#[test]
fn the_cross_hair_gives_camera_and_laser_geometry_or_says_what_is_wrong() {
    use weldvision_geometry::crosshair::render_points;
    let server = Server::start();
    let id = import(&server, &LaserRig::paper_like());
    // The paper's set-up: camera 74.46 mm at 26.7°, x′ 27.42 mm, 7 µm pixels; laser 50 mm at 25°, fan 10°.
    let (camera, laser) = paper_crosshair_setup();
    let principal = [763.5, 599.5];
    let (pts, l) = render_points(&camera, &laser, 10.0, 27.42, 0.007, principal);
    let body = json!({
        "points": {"centre": pts[0], "top": pts[1], "bottom": pts[2], "left": pts[3], "right": pts[4]},
        "l_mm": l, "image_distance_mm": 27.42, "pixel_mm": 0.007, "fan_deg": 10.0,
    });
    let url = server.at(&format!("/v1/models/{id}/crosshair"));
    let res = reqwest::blocking::Client::new()
        .post(&url)
        .json(&body)
        .answer();
    assert_eq!(res.status, 200);
    let got = res.body;
    let near = |v: &Value, x: f64, tol: f64| (v.as_f64().unwrap() - x).abs() < tol;
    assert!(near(&got["camera"]["range_mm"], 74.46, 0.01), "{got}");
    assert!(near(&got["camera"]["tilt_deg"], 26.7, 0.01), "{got}");
    assert!(near(&got["laser"]["tilt_deg"], 25.0, 0.01), "{got}");
    assert!(near(&got["laser"]["range_mm"], 50.0, 0.01), "{got}");
    // Arms that no tilt can produce: 422 with the reason.
    let mut bad = body.clone();
    bad["l_mm"] = json!([l[0], l[1] * 3.0, l[2], l[3]]);
    let res = reqwest::blocking::Client::new()
        .post(&url)
        .json(&bad)
        .answer();
    assert_eq!(res.status, 422);
    let problem = res.body;
    assert_eq!(problem["code"], "crosshair_inconsistent");
    assert!(!problem["detail"].as_str().unwrap().is_empty());
}

fn file_part(dir: &std::path::Path, name: &str) -> reqwest::blocking::multipart::Part {
    reqwest::blocking::multipart::Part::bytes(std::fs::read(dir.join(name)).unwrap())
        .file_name(name.to_string())
}

/// The board method needs no pose: the plane comes back in the camera frame, and setting the
/// pose afterwards carries it into the nozzle frame. Every refusal says what to change and
/// stores nothing.
#[test]
fn the_board_method_over_http_needs_no_pose_and_the_pose_carries_it() {
    use weldvision_testkit::laser_plane_board as set;
    let Some(dir) = crate::harness::real_data(
        "the_board_method_over_http_needs_no_pose_and_the_pose_carries_it",
        set::NAME,
    ) else {
        return;
    };
    let server = Server::start();
    let http = reqwest::blocking::Client::new();
    let (width, height) = set::SIZE;
    let body = json!({"image_size": {"width": width, "height": height}, "K": set::K,
                      "dist": set::DIST});
    let (cols, rows, square) = set::BOARD;
    let pattern =
        json!({"kind": "chessboard", "cols": cols, "rows": rows, "square_mm": square}).to_string();
    let bare = http.post(server.at("/v1/models")).json(&body).ok_json();
    let id = bare["id"].as_str().unwrap().to_string();
    let url = server.at(&format!("/v1/models/{id}/laser-plane"));
    let form = || {
        let mut f = reqwest::blocking::multipart::Form::new()
            .text("method", "board")
            .text("pattern", pattern.clone());
        for name in set::FILES {
            f = f.part("images", file_part(&dir, name));
        }
        f
    };
    // Refusals, each saying what to change; nothing is stored by any of them.
    let other = crate::harness::udacity().join("calibration2.jpg");
    let wrong_size = reqwest::blocking::multipart::Part::bytes(std::fs::read(&other).unwrap())
        .file_name("calibration2.jpg");
    let refusals = [
        (
            reqwest::blocking::multipart::Form::new()
                .text("method", "sheet")
                .part("images", file_part(&dir, set::FILES[0])),
            400,
            "offsets (default) or board",
        ),
        (
            reqwest::blocking::multipart::Form::new()
                .text("method", "board")
                .text("pattern", "{\"kind\":\"chessboard\"")
                .part("images", file_part(&dir, set::FILES[0])),
            400,
            "pattern",
        ),
        (
            reqwest::blocking::multipart::Form::new()
                .text("method", "board")
                .part("images", file_part(&dir, set::FILES[0])),
            400,
            "pattern",
        ),
        (
            reqwest::blocking::multipart::Form::new()
                .text("method", "board")
                .text("pattern", pattern.clone())
                .part("images", file_part(&dir, set::FILES[0])),
            422,
            "at least two",
        ),
        (
            form().part("boards", file_part(&dir, set::FILES[0])),
            400,
            "6 images but 1 boards",
        ),
        (
            reqwest::blocking::multipart::Form::new()
                .text("offsets", "[0, 1]")
                .part("images", file_part(&dir, set::FILES[0]))
                .part("boards", file_part(&dir, set::FILES[1])),
            400,
            "method=board",
        ),
        (
            reqwest::blocking::multipart::Form::new()
                .text("method", "board")
                .text("pattern", pattern.clone())
                .part("images", file_part(&dir, set::FILES[0]))
                .part("images", wrong_size),
            422,
            "calibration2.jpg",
        ),
        (
            // The same pose twice: both boards face the same way.
            reqwest::blocking::multipart::Form::new()
                .text("method", "board")
                .text("pattern", pattern.clone())
                .part("images", file_part(&dir, set::FILES[0]))
                .part("images", file_part(&dir, set::FILES[0])),
            422,
            "tilt the board",
        ),
    ];
    for (form, status, says) in refusals {
        let res = http.post(&url).multipart(form).send().unwrap();
        assert_eq!(res.status(), status);
        let problem: Value = res.json().unwrap();
        let detail = problem["detail"].as_str().unwrap_or_default();
        assert!(detail.contains(says), "{says:?} not in {problem}");
    }
    let model = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(model["revision"], 1, "refusals store nothing");
    // No pose: the plane in the camera frame only.
    let res = http.post(&url).multipart(form()).answer();
    assert_eq!(res.status, 200, "{}", res.body);
    let plane = res.body;
    assert_eq!(plane["method"], "board");
    assert!(plane["n"].is_null() && plane["d"].is_null(), "{plane}");
    let n_c: Vec<f64> = (0..3).map(|i| plane["n_c"][i].as_f64().unwrap()).collect();
    assert!(n_c[0].abs() > 0.999, "the README's plane, x ≈ ±1: {plane}");
    assert!((plane["d_c"].as_f64().unwrap() - set::REFERENCE_D_MM).abs() < 0.5);
    assert!(plane["u"]["angle_deg"].as_f64().unwrap() > 0.0);
    assert!(plane["u"]["d_mm"].as_f64().unwrap() > 0.0);
    let per_image = plane["per_image"].as_array().unwrap();
    assert_eq!(per_image.len(), set::FILES.len());
    for r in per_image {
        assert!(r["used"].as_u64().unwrap() > 100, "{r}");
        assert!(r["offset_mm"].as_f64().unwrap().abs() < 0.5, "{r}");
        assert_eq!(r["board_outline_px"].as_array().unwrap().len(), 4);
        assert!(r["line_px"].is_array());
    }
    // The pose, set afterwards: the stored plane gains the nozzle frame (R_cw = I, so the
    // nozzle axes are the camera's and n = ±n_c), and depth can use it.
    let pose = json!({"R_cw": [[1,0,0],[0,1,0],[0,0,1]], "t_cw": [0,0,300],
                      "machine": {"cnc_origin": [0,0,0], "cnc_capture": [0,0,0]}});
    let res = http
        .put(server.at(&format!("/v1/models/{id}/extrinsics")))
        .json(&pose)
        .answer();
    assert_eq!(res.status, 200, "{}", res.body);
    let model = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(model["revision"], 3, "import, plane, pose");
    let lp = &model["laser_plane"];
    let n: Vec<f64> = (0..3).map(|i| lp["n"][i].as_f64().unwrap()).collect();
    let dot: f64 = n.iter().zip(&n_c).map(|(a, b)| a * b).sum();
    assert!(dot.abs() > 0.999_999, "{lp}");
    assert!(
        lp["d"].is_number() && lp["elevation_deg"].is_number(),
        "{lp}"
    );
    assert_eq!(lp["n_c"], plane["n_c"], "the camera frame stays");
    // Fitted again on the posed model: both frames at once.
    let res = http.post(&url).multipart(form()).answer();
    assert_eq!(res.status, 200, "{}", res.body);
    assert!(
        res.body["n"].is_array() && res.body["d"].is_number(),
        "{}",
        res.body
    );
    assert!(res.body["covariance"].is_object(), "{}", res.body);
    // Depth measures with the plane: a board photo measured for depth is answered
    // (the line lies on the board, not on the work surface, but the gauge has a plane to use).
    let form = reqwest::blocking::multipart::Form::new()
        .part("image", file_part(&dir, set::FILES[2]))
        .text("request", r#"{"measure":["depth"]}"#);
    let res = http
        .post(server.at(&format!("/v1/models/{id}/measure")))
        .multipart(form)
        .answer();
    assert_eq!(res.status, 200, "{}", res.body);
    assert!(
        !res.body.to_string().contains("light plane"),
        "the gauge has its plane: {}",
        res.body
    );
}

/// The real line-laser rig over HTTP as a user runs it: calibrate on the six laser-off photos,
/// then the board method with the laser photos and their laser-off twins; every pose used, the
/// shallow geometry said, and a Rerun recording of the fit.
#[test]
fn the_real_dot_board_rig_over_http_with_its_laser_off_photos() {
    use weldvision_testkit::lightplane_dots as set;
    let Some(dir) = crate::harness::real_data(
        "the_real_dot_board_rig_over_http_with_its_laser_off_photos",
        set::NAME,
    ) else {
        return;
    };
    let server = Server::start();
    let http = reqwest::blocking::Client::new();
    let (cols, rows, spacing) = set::GRID;
    let pattern =
        json!({"kind": "circles", "cols": cols, "rows": rows, "square_mm": spacing}).to_string();
    let mut form = reqwest::blocking::multipart::Form::new().text("pattern", pattern.clone());
    for name in set::BOARDS {
        form = form.part("images", file_part(&dir, name));
    }
    let res = http
        .post(server.at("/v1/models/calibrate"))
        .multipart(form)
        .answer();
    assert_eq!(res.status, 201, "{}", res.body);
    let id = res.body["id"].as_str().unwrap().to_string();
    let mut form = reqwest::blocking::multipart::Form::new()
        .text("method", "board")
        .text("rerun", "true");
    for (laser, board) in set::LASERS.iter().zip(set::BOARDS) {
        form = form
            .part("images", file_part(&dir, laser))
            .part("boards", file_part(&dir, board));
    }
    let res = http
        .post(server.at(&format!("/v1/models/{id}/laser-plane")))
        .multipart(form)
        .send()
        .unwrap();
    assert_eq!(res.status(), 200);
    let recording = res
        .headers()
        .get("rerun-recording")
        .map(|v| v.to_str().unwrap().to_string());
    let plane: Value = res.json().unwrap();
    let weak = plane["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .find(|w| w["code"] == "weak_triangulation")
        .unwrap_or_else(|| panic!("no weak_triangulation warning: {plane}"));
    assert!(
        weak["message"].as_str().unwrap().contains("mm per pixel"),
        "{weak}"
    );
    for r in plane["per_image"].as_array().unwrap() {
        assert!(r["reason"].is_null(), "{r}");
        assert!(r["used"].as_u64().unwrap() > 300, "{r}");
        assert!(
            r["board_file"].as_str().unwrap().starts_with("board"),
            "{r}"
        );
    }
    let at = recording.expect("a Rerun recording when asked");
    let dir = tempfile::tempdir().unwrap();
    let res = http.get(server.at(&at)).send().unwrap();
    assert_eq!(res.status(), 200);
    let file = dir.path().join("plane.rrd");
    std::fs::write(&file, res.bytes().unwrap()).unwrap();
    let printed = crate::recording::print_rrd(&file);
    for entity in [
        "/light_plane/plane",
        "/light_plane/points/pose0",
        "/light_plane/boards/pose5",
        "/light_plane/log",
    ] {
        assert!(
            printed.contains(entity),
            "{entity} not in the recording:\n{printed}"
        );
    }
}

/// The cross-hair as an image: rendered from a known camera and laser (the paper's set-up), found
/// by the service, and the geometry returned within hundredths of the truth.
#[test]
fn the_cross_hair_image_gives_the_geometry_it_was_rendered_from() {
    use base64::Engine;
    use weldvision_geometry::crosshair::render_points;
    use weldvision_synth::crosshair::{render_image, CrosshairLook};
    let server = Server::start();
    let http = reqwest::blocking::Client::new();
    // A band-pass camera with the paper's pinhole: f = x′ / pitch = 27.42 / 0.007 px, no distortion.
    let f = 27.42 / 0.007;
    let principal = [763.5, 599.5];
    let body = json!({"name": "band-pass camera", "image_size": {"width": 1528, "height": 1200},
                      "K": [[f, 0.0, principal[0]], [0.0, f, principal[1]], [0.0, 0.0, 1.0]],
                      "dist": [0.0, 0.0, 0.0, 0.0, 0.0]});
    let model = http.post(server.at("/v1/models")).json(&body).ok_json();
    let url = server.at(&format!(
        "/v1/models/{}/crosshair",
        model["id"].as_str().unwrap()
    ));
    let (camera, laser) = paper_crosshair_setup();
    let range = 74.46;
    let (pts, l) = render_points(&camera, &laser, 10.0, 27.42, 0.007, principal);
    let image = render_image(1528, 1200, pts, 200.0, &CrosshairLook::default(), 3).unwrap();
    let b64 = |m: &opencv::core::Mat| base64::engine::general_purpose::STANDARD.encode(png(m));
    let request = json!({"image": b64(&image), "l_mm": l, "image_distance_mm": 27.42,
                         "pixel_mm": 0.007, "fan_deg": 10.0});
    let res = http.post(&url).json(&request).answer();
    assert_eq!(res.status, 200);
    let got = res.body;
    let err = |v: &Value, x: f64| (v.as_f64().unwrap() - x).abs();
    let worst_px = (0..5)
        .map(|k| {
            let name = ["centre", "top", "bottom", "left", "right"][k];
            err(&got["points"][name][0], pts[k][0]).hypot(err(&got["points"][name][1], pts[k][1]))
        })
        .fold(0.0, f64::max);
    let (cr, ct) = (
        err(&got["camera"]["range_mm"], range),
        err(&got["camera"]["tilt_deg"], 26.7),
    );
    let (lr, lt) = (
        err(&got["laser"]["range_mm"], 50.0),
        err(&got["laser"]["tilt_deg"], 25.0),
    );
    eprintln!(
        "cross-hair image: worst point {worst_px:.3} px; camera range {cr:.4} mm tilt {ct:.4}°; laser range {lr:.4} mm tilt {lt:.4}°"
    );
    assert!(worst_px < 0.3, "{got}");
    assert!(cr < 0.1 && ct < 0.05, "{got}");
    assert!(lr < 0.2 && lt < 0.05, "{got}");
    assert!(got["line_rms_px"][0].as_f64().unwrap() < 0.2, "{got}");

    // Both points and image, a dark plate, and an image of the wrong size: refused, saying why.
    let mut both = request.clone();
    both["points"] =
        json!({"centre": pts[0], "top": pts[1], "bottom": pts[2], "left": pts[3], "right": pts[4]});
    let dark = render_image(1528, 1200, pts, 0.0, &CrosshairLook::default(), 4).unwrap();
    let small = render_image(640, 480, pts, 200.0, &CrosshairLook::default(), 5).unwrap();
    for (body, status, code) in [
        (both, 400, "invalid_parameter"),
        (
            json!({"image": b64(&dark), "l_mm": l, "image_distance_mm": 27.42, "pixel_mm": 0.007, "fan_deg": 10.0}),
            422,
            "crosshair_not_found",
        ),
        (
            json!({"image": b64(&small), "l_mm": l, "image_distance_mm": 27.42, "pixel_mm": 0.007, "fan_deg": 10.0}),
            422,
            "image_size_mismatch",
        ),
        (
            json!({"image": "%%%", "l_mm": l, "image_distance_mm": 27.42, "pixel_mm": 0.007, "fan_deg": 10.0}),
            400,
            "invalid_parameter",
        ),
    ] {
        let res = http.post(&url).json(&body).answer();
        assert_eq!(res.status, status);
        let problem = res.body;
        assert_eq!(problem["code"], code, "{problem}");
        assert!(!problem["detail"].as_str().unwrap().is_empty());
    }
}
