//! The width profile over a real WebSocket against the real binary: rippled, low-contrast beads on a calibrated and
//! posed camera (mean, local, min and max widths against the renderer's truth, the filter, the section options), and
//! a camera without a pose (pixels only, section lengths refused). Owns no product code.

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
