//! Uncertainty on the wire (issue 17, API.md "Uncertainty"): a camera calibrated and posed over
//! HTTP carries its covariance and projection map, its pose σ of t_nc and the angles, `/project`
//! points and stream widths carry `u_mm`; an imported camera carries none of them.

use futures_util::SinkExt;
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;
use weldvision_synth::torch::TorchRig;

use crate::harness::{Call, Server};
use crate::stream::{beads, calibrated_and_posed, connect, png, recv, seeds, send, until_summary};

fn positive(v: &Value, what: &str) -> f64 {
    let x = v
        .as_f64()
        .unwrap_or_else(|| panic!("{what} is a number: {v}"));
    assert!(x.is_finite() && x > 0.0, "{what} = {x}");
    x
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_calibrated_posed_camera_states_the_uncertainty_of_every_millimetre() {
    let server = tokio::task::spawn_blocking(Server::start).await.unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    let http = reqwest::Client::new();
    let model: Value = http
        .get(server.at(&format!("/v1/models/{id}")))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();

    // The intrinsics' covariance: named, square, the fixed terms (principal point, p1 p2, k3)
    // without variance, and the std its diagonal's roots.
    let cov = &model["covariance"];
    let names: Vec<&str> = cov["params"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"]
    );
    let m = cov["matrix"].as_array().unwrap();
    assert_eq!(m.len(), 9);
    assert_eq!(m[2][2], 0.0, "cx was fixed");
    let sd_fx = positive(&m[0][0], "var(fx)").sqrt();
    assert!((sd_fx - model["std"]["fx"].as_f64().unwrap()).abs() < 1e-9);

    // The map is on the work surface once the pose is set.
    let map = &model["projection_u_px"];
    assert_eq!(map["basis"], "work_surface", "{map}");
    assert_eq!(map["cols"], 16);
    let cells: Vec<f64> = map["u_px"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|r| r.as_array().unwrap().iter().filter_map(|u| u.as_f64()))
        .collect();
    assert!(cells.len() > 100, "{} cells", cells.len());
    let median = positive(&map["median_px"], "median_px");
    assert!(median < 0.5, "a sharp synthetic calibration: {median} px");
    assert!(positive(&map["distance_mm"], "distance_mm") > 50.0);

    // The pose's σ, of the camera position and of both Euler solutions.
    let pose = &model["pose"];
    for k in 0..3 {
        let u = positive(&pose["t_nc_u_mm"][k], "t_nc_u_mm");
        assert!(u < 2.0, "t_nc[{k}] ± {u} mm");
        for s in 0..2 {
            let e = positive(&pose["euler_u_deg"][s][k], "euler_u_deg");
            assert!(e < 1.0, "euler[{s}][{k}] ± {e}°");
        }
    }
    assert_eq!(pose["covariance"]["params"].as_array().unwrap().len(), 15);

    // /project: every point with its σ, small near the middle of the image.
    let answer: Value = http
        .post(server.at(&format!("/v1/models/{id}/project")))
        .json(&json!({"pixels": [[rig.width as f64 / 2.0, rig.height as f64 / 2.0], [20.0, 20.0]]}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let centre = positive(&answer["points"][0]["u_mm"], "u_mm at the centre");
    let corner = positive(&answer["points"][1]["u_mm"], "u_mm at a corner");
    assert!(centre < 0.05, "{centre} mm");
    eprintln!("/project u_mm: centre {centre:.4} mm, corner {corner:.4} mm");

    // A stream's widths carry u_mm: the edge fit's and the calibration's together.
    let scene = beads(4, 5);
    let mut ws = connect(&server).await;
    send(
        &mut ws,
        json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)}}),
    )
    .await;
    assert_eq!(recv(&mut ws).await.unwrap()["type"], "started");
    for frame in &scene.frames {
        ws.send(Message::Binary(png(&frame.image).into()))
            .await
            .unwrap();
    }
    send(&mut ws, json!({"type":"stop"})).await;
    let (ms, _) = until_summary(&mut ws).await;
    for m in &ms {
        let u = positive(&m["width"]["u_mm"], "width.u_mm");
        assert!(u < 0.1, "{u} mm");
    }
}

#[test]
fn an_imported_camera_claims_no_uncertainty() {
    let server = Server::start();
    let http = crate::harness::client();
    let model = http
        .post(server.at("/v1/models"))
        .json(&json!({
            "image_size": {"width": 640, "height": 480},
            "K": [[800, 0, 320], [0, 800, 240], [0, 0, 1]],
            "dist": [0, 0, 0, 0, 0],
            "pose": {"R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t_cw": [0, 0, 300],
                     "machine": {"cnc_origin": [0, 0, 0], "cnc_capture": [0, 0, 0]}}
        }))
        .ok_json();
    assert!(model.get("covariance").is_none() && model.get("projection_u_px").is_none());
    assert!(model["pose"]["t_nc_u_mm"].is_null());
    let id = model["id"].as_str().unwrap();
    let answer: Value = http
        .post(server.at(&format!("/v1/models/{id}/project")))
        .json(&json!({"pixels": [[320, 240]]}))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert!(answer["points"][0]["u_mm"].is_null(), "{answer}");
}
