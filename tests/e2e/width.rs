//! The width profile over a real WebSocket against the real binary: rippled, low-contrast beads on a calibrated and
//! posed camera (mean, local, min and max widths against the renderer's truth, the filter, the section options), and
//! a camera without a pose (pixels only, section lengths refused), and 16-bit frames (raw gray16, PNG, TIFF) at full
//! depth. Owns no product code.

use futures_util::SinkExt;
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_synth::bead::{pixel_on_plane, BeadOptions, BeadScene};
use weldvision_synth::torch::TorchRig;

use crate::harness::Server;
use crate::stream::{
    calibrated_and_posed, connect, png, recv, refusal, seeds, send, until_summary,
};

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("a number: {v}"))
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Starts a width stream with `width` options, sends every frame, stops: the measurements.
async fn stream_frames(server: &Server, id: &str, width: Value, scene: &BeadScene) -> Vec<Value> {
    let mut ws = connect(server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":width}),
    )
    .await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    for frame in &scene.frames {
        ws.send(Message::Binary(png(&frame.image).into()))
            .await
            .unwrap();
    }
    send(&mut ws, json!({"type":"stop"})).await;
    let (ms, summary) = until_summary(&mut ws).await;
    assert_eq!(summary["measured"], scene.frames.len(), "{summary}");
    ms
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rippled_beads_give_a_width_profile_against_truth() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let scene = BeadScene::generate(24, 31, 0.0, &BeadOptions::harder()).unwrap();
    let cw = rig.cw();
    let width = json!({"seeds":seeds(&scene),"step_mm":0.25,"length_mm":8.0});
    let ms = stream_frames(&server, &id, width, &scene).await;
    let (mut mean_err, mut local_err, mut filtered_err) = (vec![], vec![], vec![]);
    for (k, (m, frame)) in ms.iter().zip(&scene.frames).enumerate() {
        let w = &m["width"];
        assert!(w.is_object(), "frame {k}: {m}");
        let profile = w["profile"].as_array().unwrap();
        // Sections every 0.25 mm from the pool end, over at most 8 mm.
        eprintln!("frame {k}: {} sections", profile.len());
        assert!(profile.len() >= 8, "frame {k}: {} sections", profile.len());
        for (i, s) in profile.iter().enumerate() {
            assert!((f(&s["along_mm"]) - 0.25 * i as f64).abs() < 1e-6, "{s}");
        }
        assert!(f(&profile[profile.len() - 1]["along_mm"]) <= 8.0);
        // Each local width against the truth where its section crosses the bead.
        let mut truths = vec![];
        for s in profile {
            let e = &s["edges_px"];
            let mid = [
                (f(&e[0][0]) + f(&e[1][0])) / 2.0,
                (f(&e[0][1]) + f(&e[1][1])) / 2.0,
            ];
            let g = pixel_on_plane(&rig, &cw, mid[0], mid[1]).unwrap();
            let truth = frame.truth.local_width_mm(frame.truth.along_of([g.x, g.y]));
            local_err.push((f(&s["mm"]) - truth).abs());
            truths.push(truth);
        }
        let truth_mean = mean(&truths);
        mean_err.push((f(&w["mm"]) - truth_mean).abs());
        let (mm, min, max) = (f(&w["mm"]), f(&w["min_mm"]), f(&w["max_mm"]));
        assert!(min <= mm && mm <= max && f(&w["ripple_mm"]) > 0.0, "{w}");
        assert!(f(&w["min_px"]) <= f(&w["px"]) && f(&w["px"]) <= f(&w["max_px"]));
        let u = f(&w["u_mm"]);
        assert!(u > 0.0 && u < 0.02, "u_mm {u}");
        if k > 0 {
            filtered_err.push((f(&w["filtered_mm"]) - truth_mean).abs());
            assert!(w["filtered_px"].is_number());
        }
    }
    let (me, le, fe) = (mean(&mean_err), mean(&local_err), mean(&filtered_err));
    eprintln!(
        "stream, harder beads: mean width MAE {me:.4} mm, local {le:.4} mm, filtered {fe:.4} mm"
    );
    assert!(me < 0.02 && le < 0.05 && fe < 0.05, "{me} {le} {fe}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_camera_without_a_pose_measures_in_pixels_and_refuses_lengths_in_mm() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let rows = |m: &nalgebra::Matrix3<f64>| [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    let body = json!({"name":"no pose","image_size":{"width":rig.width,"height":rig.height},
        "K":rows(&rig.camera.k),"dist":&rig.camera.dist[..5]});
    let model: Value = reqwest::Client::new()
        .post(server.at("/v1/models"))
        .json(&body)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = model["id"].as_str().expect("imported").to_string();
    let scene = BeadScene::generate(6, 5, 20.0, &BeadOptions::default()).unwrap();

    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"step_mm":0.5}}),
    )
    .await;
    let why = refusal(&mut ws).await;
    assert!(why.contains("pose"), "{why}");

    let ms = stream_frames(&server, &id, json!({"seeds":seeds(&scene)}), &scene).await;
    assert_eq!(ms.len(), 6);
    for m in &ms {
        let w = &m["width"];
        for k in ["mm", "u_mm", "min_mm", "max_mm", "ripple_mm", "filtered_mm"] {
            assert!(w[k].is_null(), "{k} without a pose: {w}");
        }
        assert!(
            f(&w["px"]) > 150.0 && f(&w["min_px"]) <= f(&w["max_px"]),
            "{w}"
        );
        let profile = w["profile"].as_array().unwrap();
        assert!(profile.len() > 20);
        assert!(profile
            .iter()
            .all(|s| s["mm"].is_null() && s["along_mm"].is_null()));
        assert!(
            (f(&profile[1]["along_px"]) - 10.0).abs() < 1.0,
            "sections 10 px apart"
        );
        let codes: Vec<&str> = m["warnings"]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|w| w["code"].as_str())
            .collect();
        assert!(codes.contains(&"no_pose"), "{codes:?}");
    }
}

/// A 12-bit HDR camera's frames (the glare four times the 8-bit look's, the scene in the lowest
/// eighth) over the socket as a client sends them: raw `gray16` (little-endian) in the WVF1
/// envelope, 16-bit PNG and 16-bit TIFF, each measured at its full depth against the renderer's
/// truth; a gray16 frame with a byte missing is answered with an error saying how many bytes it
/// needs, and the stream goes on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sixteen_bit_frames_are_measured_at_full_depth_over_the_stream() {
    use opencv::prelude::*;
    use weldvision_api::{encode_envelope, FrameHeader, RawFormat};
    use weldvision_synth::bead::HdrSensor;
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let opts = BeadOptions {
        sensor: Some(HdrSensor::default()),
        ..BeadOptions::harder()
    };
    let scene = BeadScene::generate(9, 31, 0.0, &opts).unwrap();
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)}}),
    )
    .await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    let (w, h) = (rig.width as u32, rig.height as u32);
    let gray16 = |img: &opencv::core::Mat, cut: usize| {
        assert_eq!(img.typ(), opencv::core::CV_16UC1);
        let mut bytes: Vec<u8> = img
            .data_typed::<u16>()
            .unwrap()
            .iter()
            .flat_map(|c| c.to_le_bytes())
            .collect();
        bytes.truncate(bytes.len() - cut);
        let header = FrameHeader {
            raw: Some(RawFormat {
                width: w,
                height: h,
                format: "gray16".into(),
            }),
            ..Default::default()
        };
        encode_envelope(&header, &bytes)
    };
    let tiff = |img: &opencv::core::Mat| {
        let mut buf = opencv::core::Vector::<u8>::new();
        opencv::imgcodecs::imencode(".tiff", img, &mut buf, &opencv::core::Vector::new()).unwrap();
        buf.to_vec()
    };
    for (k, frame) in scene.frames.iter().enumerate() {
        let msg = match k % 3 {
            0 => gray16(&frame.image, 0),
            1 => png(&frame.image),
            _ => tiff(&frame.image),
        };
        ws.send(Message::Binary(msg.into())).await.unwrap();
    }
    ws.send(Message::Binary(gray16(&scene.frames[0].image, 1).into()))
        .await
        .unwrap();
    send(&mut ws, json!({"type":"stop"})).await;
    let mut measured = vec![];
    let mut errors = vec![];
    loop {
        let m = recv(&mut ws).await.expect("a summary");
        match m["type"].as_str() {
            Some("measurement") => measured.push(m),
            Some("error") => errors.push(m),
            Some("summary") => break,
            _ => panic!("{m}"),
        }
    }
    assert_eq!(measured.len(), scene.frames.len());
    assert_eq!(errors.len(), 1, "{errors:?}");
    let e = &errors[0];
    assert_eq!(e["code"], "invalid_envelope", "{e}");
    let needs = format!("gray16 frame of {w}×{h} needs {} bytes", 2 * w * h);
    assert!(e["message"].as_str().unwrap().contains(&needs), "{e}");
    let cw = rig.cw();
    let mut errs = vec![];
    for (k, (m, frame)) in measured.iter().zip(&scene.frames).enumerate() {
        let width = &m["width"];
        assert!(
            width.is_object(),
            "frame {k} ({}): {m}",
            ["gray16", "PNG", "TIFF"][k % 3]
        );
        let truths: Vec<f64> = width["profile"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                let e = &s["edges_px"];
                let mid = [
                    (f(&e[0][0]) + f(&e[1][0])) / 2.0,
                    (f(&e[0][1]) + f(&e[1][1])) / 2.0,
                ];
                let g = pixel_on_plane(&rig, &cw, mid[0], mid[1]).unwrap();
                frame.truth.local_width_mm(frame.truth.along_of([g.x, g.y]))
            })
            .collect();
        let err = (f(&width["mm"]) - mean(&truths)).abs();
        eprintln!(
            "16-bit frame {k} ({}): error {err:.4} mm, confidence {:.2}",
            ["gray16", "PNG", "TIFF"][k % 3],
            f(&width["confidence"])
        );
        assert!(f(&width["confidence"]) >= 0.5, "frame {k}: {width}");
        errs.push(err);
    }
    // As the 8-bit harder stream above: the calibrated camera's share included.
    let me = mean(&errs);
    eprintln!("stream, 16-bit harder beads: mean width MAE {me:.4} mm");
    assert!(me < 0.02, "{me:.4} mm");
}
