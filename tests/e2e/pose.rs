//! The pose routes over HTTP: the PAW paper's worked numbers through PUT, round trips through
//! /project against OpenCV's own projectPoints, and refusals that leave the store unchanged.

use opencv::core::{Mat, Point3d, Vector};
use opencv::prelude::*;
use serde_json::{json, Value};

use crate::harness::{client, Answer, Call, Server};

fn paw_camera() -> Value {
    json!({
        "name": "PAW paper camera",
        "image_size": {"width": 800, "height": 600},
        "K": [[8077.7, 0, 399.5], [0, 8077.7, 299.5], [0, 0, 1]],
        "dist": [2.95, 1755.86, 0, 0, 5.31]
    })
}

fn paw_pose() -> Value {
    json!({
        "R_cw": [[0.9989, 0.0135, -0.0446], [0.0018, 0.9450, 0.3270], [0.0466, -0.3268, 0.9440]],
        "t_cw": [-6.46, -2.73, 219.71],
        "machine": {"cnc_origin": [180.29, 257.68, 247.33], "cnc_capture": [198.49, 266.65, 244.44]}
    })
}

fn close(v: &Value, want: [f64; 3], tol: f64) -> bool {
    (0..3).all(|i| (v[i].as_f64().unwrap() - want[i]).abs() < tol)
}

#[test]
fn the_paw_papers_worked_numbers_through_put() {
    let server = Server::start();
    let http = client();
    let model = http
        .post(server.at("/v1/models"))
        .json(&paw_camera())
        .ok_json();
    let id = model["id"].as_str().unwrap();
    let res = http
        .put(server.at(&format!("/v1/models/{id}/extrinsics")))
        .json(&paw_pose())
        .answer();
    assert_eq!(res.status, 200);
    let pose = res.body;
    assert!(
        close(&pose["t_wn"], [18.20, 8.97, -2.89], 1e-9),
        "{}",
        pose["t_wn"]
    );
    assert!(
        close(&pose["t_nc"], [-21.98, 65.50, -203.91], 0.01),
        "{}",
        pose["t_nc"]
    );
    assert!(
        close(&pose["euler_deg"][0], [19.11, 2.56, 0.77], 0.005),
        "{}",
        pose["euler_deg"]
    );
    assert!(
        close(&pose["euler_deg"][1], [-160.89, 177.44, -179.23], 0.005),
        "{}",
        pose["euler_deg"]
    );
    assert_eq!(pose["source"], "external");
    assert_eq!(pose["machine"]["grid_to_machine"], "x,y");
    // R_nc is R_cwᵀ (eq. 30 as printed is not).
    assert_eq!(pose["R_nc"][0][1], 0.0018);
    assert_eq!(pose["R_nc"][1][0], 0.0135);

    let stored = http
        .get(server.at(&format!("/v1/models/{id}/pose")))
        .ok_json();
    assert_eq!(stored, pose);
    let revs = http
        .get(server.at(&format!("/v1/models/{id}/revisions")))
        .ok_json();
    assert_eq!(revs.as_array().unwrap().len(), 2);
    assert_eq!(revs[1]["source"], "pose");
    let first: Value = http
        .get(server.at(&format!("/v1/models/{id}?revision=1")))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(first["pose"], Value::Null, "revision 1 is unchanged");
    let yaml = http
        .get(server.at(&format!("/v1/models/{id}?format=opencv-yaml")))
        .send()
        .unwrap()
        .text()
        .unwrap();
    assert!(
        yaml.contains("t_nc: !!opencv-matrix") && yaml.contains("R_cw: !!opencv-matrix"),
        "{yaml}"
    );
}

#[test]
fn pixels_round_trip_through_project_to_a_millionth_of_a_millimetre() {
    let server = Server::start();
    let http = client();
    // The paper's R_cw is rounded to four places, not quite a rotation; OpenCV's Rodrigues
    // would make it one, so round-trip with the exact rotation it makes.
    let r: Vec<Vec<f64>> = paw_pose()["R_cw"]
        .as_array()
        .unwrap()
        .iter()
        .map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect()
        })
        .collect();
    let mut rvec = Mat::default();
    opencv::calib3d::rodrigues(
        &Mat::from_slice_2d(&r).unwrap(),
        &mut rvec,
        &mut opencv::core::no_array(),
    )
    .unwrap();
    let mut exact = Mat::default();
    opencv::calib3d::rodrigues(&rvec, &mut exact, &mut opencv::core::no_array()).unwrap();
    let exact: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| *exact.at_2d::<f64>(i, j).unwrap()).collect())
        .collect();
    let mut pose = paw_pose();
    pose["R_cw"] = json!(exact);
    let mut camera = paw_camera();
    camera["pose"] = pose;
    let model = http.post(server.at("/v1/models")).json(&camera).ok_json();
    let id = model["id"].as_str().unwrap();
    assert_eq!(
        model["pose"]["source"], "external",
        "an import may carry its pose"
    );

    // Grid-plane points → pixels with OpenCV's projectPoints, an independent forward model.
    let grid: Vec<[f64; 3]> = (0..5)
        .flat_map(|i| (0..4).map(move |j| [3.0 * i as f64, 2.5 * j as f64, 0.0]))
        .collect();
    let obj: Vector<Point3d> = grid
        .iter()
        .map(|p| Point3d::new(p[0], p[1], p[2]))
        .collect();
    let tvec = Mat::from_slice(&[-6.46, -2.73, 219.71])
        .unwrap()
        .try_clone()
        .unwrap();
    let k =
        Mat::from_slice_2d(&[[8077.7, 0.0, 399.5], [0.0, 8077.7, 299.5], [0.0, 0.0, 1.0]]).unwrap();
    let d = Mat::from_slice(&[2.95, 1755.86, 0.0, 0.0, 5.31])
        .unwrap()
        .try_clone()
        .unwrap();
    let mut px = Vector::<opencv::core::Point2d>::new();
    opencv::calib3d::project_points(
        &obj,
        &rvec,
        &tvec,
        &k,
        &d,
        &mut px,
        &mut opencv::core::no_array(),
        0.0,
    )
    .unwrap();
    let pixels: Vec<[f64; 2]> = px.iter().map(|p| [p.x, p.y]).collect();

    let res = http
        .post(server.at(&format!("/v1/models/{id}/project")))
        .json(&json!({"pixels": pixels}))
        .ok_json();
    let mut worst: f64 = 0.0;
    for (p, truth) in res["points"].as_array().unwrap().iter().zip(&grid) {
        for i in 0..3 {
            worst = worst.max((p["grid_mm"][i].as_f64().unwrap() - truth[i]).abs());
        }
    }
    assert!(worst < 1e-6, "round trip error {worst} mm");
    // The nozzle-frame points lie on the work plane the response names.
    let n = &res["plane"]["n"];
    let dd = res["plane"]["d"].as_f64().unwrap();
    for p in res["points"].as_array().unwrap() {
        let dot: f64 = (0..3)
            .map(|i| n[i].as_f64().unwrap() * p["nozzle_mm"][i].as_f64().unwrap())
            .sum();
        assert!((dot - dd).abs() < 1e-9);
    }
    // A plane 2 mm nearer the camera (nozzle frame, n along the surface normal).
    let raised = http
        .post(server.at(&format!("/v1/models/{id}/project")))
        .json(&json!({"pixels": [pixels[0]], "plane": {"n": res["plane"]["n"], "d": dd - 2.0}}))
        .ok_json();
    let a = &res["points"][0]["grid_mm"];
    let b = &raised["points"][0]["grid_mm"];
    assert!(
        (b[2].as_f64().unwrap() - (a[2].as_f64().unwrap() - 2.0)).abs() < 1e-9,
        "{a} {b}"
    );
}

/// Asserts a problem+json answer with this status and code.
fn refused(res: Answer, status: u16, code: &str) -> String {
    assert_eq!(res.status.as_u16(), status, "expected {code}");
    let p = res.body;
    assert_eq!(p["code"], code, "{p}");
    p["detail"].as_str().unwrap().to_string()
}

#[test]
fn bad_poses_and_pixels_are_refused_and_nothing_stored_changes() {
    let server = Server::start();
    let http = client();
    let model = http
        .post(server.at("/v1/models"))
        .json(&paw_camera())
        .ok_json();
    let id = model["id"].as_str().unwrap();
    let put = |body: &Value| {
        http.put(server.at(&format!("/v1/models/{id}/extrinsics")))
            .json(body)
            .answer()
    };
    let project = |body: &Value| {
        http.post(server.at(&format!("/v1/models/{id}/project")))
            .json(body)
            .answer()
    };

    refused(project(&json!({"pixels": [[10, 10]]})), 404, "no_pose");
    refused(
        http.get(server.at(&format!("/v1/models/{id}/pose")))
            .answer(),
        404,
        "no_pose",
    );

    let mut skew = paw_pose();
    skew["R_cw"][0][0] = json!(1.5);
    let d = refused(put(&skew), 400, "invalid_parameter");
    assert!(d.contains("not a rotation"), "{d}");
    let mut mirror = paw_pose();
    mirror["R_cw"] = json!([[1, 0, 0], [0, 1, 0], [0, 0, -1]]);
    refused(put(&mirror), 400, "invalid_parameter");
    let mut no_reading = paw_pose();
    no_reading["machine"]
        .as_object_mut()
        .unwrap()
        .remove("cnc_capture");
    let d = refused(put(&no_reading), 400, "invalid_parameter");
    assert!(d.contains("cnc_capture"), "{d}");
    let nan = r#"{"R_cw":[[1,0,0],[0,1,0],[0,0,1]],"t_cw":[0,0,100],"machine":{"cnc_origin":[NaN,0,0],"cnc_capture":[0,0,0]}}"#;
    refused(
        http.put(server.at(&format!("/v1/models/{id}/extrinsics")))
            .header("content-type", "application/json")
            .body(nan)
            .answer(),
        400,
        "invalid_parameter",
    );
    let mut axes = paw_pose();
    axes["machine"]["grid_to_machine"] = json!("x,x");
    refused(put(&axes), 400, "invalid_parameter");
    let mut behind = paw_pose();
    behind["t_cw"] = json!([0, 0, -10]);
    refused(put(&behind), 400, "invalid_parameter");
    refused(
        http.put(server.at("/v1/models/nope/extrinsics"))
            .json(&paw_pose())
            .answer(),
        404,
        "model_not_found",
    );

    // An image without the grid, at the model's size, and one of another size.
    let weld = crate::harness::real_data(
        "bad_poses_and_pixels_are_refused_and_nothing_stored_changes (its weld-frame part)",
        "weld-pool-highspeed",
    )
    .map(|dir| std::fs::read(dir.join("RX-6_BW-YOU-NO-0053-01_00000000.jpg")).unwrap());
    let form = |bytes: Vec<u8>| {
        reqwest::blocking::multipart::Form::new()
            .part(
                "image",
                reqwest::blocking::multipart::Part::bytes(bytes).file_name("grid.jpg"),
            )
            .text("machine", paw_pose()["machine"].to_string())
            .text(
                "pattern",
                r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":1.5}"#,
            )
    };
    let post = |f| {
        http.post(server.at(&format!("/v1/models/{id}/extrinsics")))
            .multipart(f)
            .answer()
    };
    if let Some(weld) = weld {
        refused(post(form(weld)), 422, "image_size_mismatch");
    }
    let mut blank =
        Mat::new_rows_cols_with_default(600, 800, opencv::core::CV_8UC1, 128.into()).unwrap();
    opencv::imgproc::circle(
        &mut blank,
        opencv::core::Point::new(400, 300),
        50,
        0.into(),
        -1,
        8,
        0,
    )
    .unwrap();
    let mut png = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &blank, &mut png, &Vector::new()).unwrap();
    refused(post(form(png.to_vec())), 422, "pattern_not_found");
    let d = refused(
        post(reqwest::blocking::multipart::Form::new().part(
            "image",
            reqwest::blocking::multipart::Part::bytes(png.to_vec()),
        )),
        400,
        "invalid_parameter",
    );
    assert!(d.contains("machine"), "{d}");

    // Now a good pose, then pixels whose rays miss.
    assert_eq!(put(&paw_pose()).status, 200);
    let before: Value = http
        .get(server.at(&format!("/v1/models/{id}")))
        .send()
        .unwrap()
        .json()
        .unwrap();
    let d = refused(
        project(&json!({"pixels": [[100, 100]], "plane": {"n": [0, 0, 1], "d": -500}})),
        422,
        "ray_misses_plane",
    );
    assert!(d.contains("pixel 0") && d.contains("behind"), "{d}");
    refused(
        project(&json!({"pixels": [[100, 100]], "plane": {"n": [0, 0, 0], "d": 1}})),
        400,
        "invalid_parameter",
    );
    refused(
        project(&json!({"pixel": [[100, 100]]})),
        400,
        "invalid_parameter",
    );
    let after: Value = http
        .get(server.at(&format!("/v1/models/{id}")))
        .send()
        .unwrap()
        .json()
        .unwrap();
    assert_eq!(before, after);
    let revs = http
        .get(server.at(&format!("/v1/models/{id}/revisions")))
        .ok_json();
    assert_eq!(
        revs.as_array().unwrap().len(),
        2,
        "only the good PUT made a revision"
    );
}

#[test]
fn extrinsics_from_a_grid_image_over_http_find_the_camera_on_the_torch() {
    use weldvision_synth::{torch::TorchRig, RenderOptions, Renderer};
    let server = Server::start();
    let http = client();
    let rig = TorchRig::paw_like(18.0);
    let k = rig.camera.k;
    let camera = json!({
        "name": "torch camera",
        "image_size": {"width": rig.width, "height": rig.height},
        "K": [[k[(0, 0)], 0, k[(0, 2)]], [0, k[(1, 1)], k[(1, 2)]], [0, 0, 1]],
        "dist": &rig.camera.dist[..5],
    });
    let model = http.post(server.at("/v1/models")).json(&camera).ok_json();
    let id = model["id"].as_str().unwrap();
    let target = weldvision_synth::target::for_pattern(&rig.grid).unwrap();
    let view = Renderer::new(rig.camera.clone(), rig.width, rig.height, 2)
        .render(target.as_ref(), &rig.cw(), &RenderOptions::default())
        .unwrap();
    let mut png = Vector::<u8>::new();
    opencv::imgcodecs::imencode(".png", &view, &mut png, &Vector::new()).unwrap();
    let form = reqwest::blocking::multipart::Form::new()
        .part(
            "image",
            reqwest::blocking::multipart::Part::bytes(png.to_vec()).file_name("working.png"),
        )
        .text("machine", serde_json::to_string(&rig.machine()).unwrap())
        .text("pattern", serde_json::to_string(&rig.grid).unwrap());
    let res = http
        .post(server.at(&format!("/v1/models/{id}/extrinsics")))
        .multipart(form)
        .answer();
    assert_eq!(res.status, 200);
    let pose = res.body;
    let t = rig.nc.t;
    assert!(
        close(&pose["t_nc"], [t.x, t.y, t.z], 0.3),
        "{} vs {t}",
        pose["t_nc"]
    );
    assert_eq!(pose["source"], "image");
    assert_eq!(pose["machine"]["grid_to_machine"], "x,-y");
    assert!(pose["rms_px"].as_f64().unwrap() < 0.3);
    let sha = pose["image_sha256"].as_str().unwrap();
    assert!(
        server
            .data_dir()
            .join("images")
            .join(&sha[..2])
            .join(format!("{sha}.bin"))
            .exists(),
        "the extrinsic image is kept"
    );
}
