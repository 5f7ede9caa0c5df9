//! A circle grid that looks like a real rig's (dark, uneven light, clutter, JPEG) calibrated
//! through the HTTP route: every view found, each naming its detector, the focal length and the
//! principal point on the rendered truth. Owns only this check.

use weldvision_api::Pattern;
use weldvision_synth::circle_look::{generate, rig_camera, CircleLook};

use crate::harness::{client, form, Call, Server};

#[test]
fn a_real_looking_asymmetric_grid_calibrates_over_http() {
    let pattern: Pattern =
        serde_json::from_str(r#"{"kind":"asymmetric_circles","cols":4,"rows":11,"square_mm":15}"#)
            .unwrap();
    let set = generate(&pattern, 16, &CircleLook::default(), 3).unwrap();
    let server = Server::start();
    let res = client()
        .post(server.at("/v1/models/calibrate"))
        .multipart(form(&set.jpeg, &serde_json::to_string(&pattern).unwrap()))
        .answer();
    assert_eq!(res.status, 201);
    let model = res.body;
    let views = model["per_view"].as_array().unwrap();
    assert_eq!(views.len(), 16);
    for v in views {
        assert_eq!(v["status"], "used", "{v}");
        let d = v["detector"].as_str().unwrap_or("none");
        assert!(d.starts_with("circles_"), "{}: {d}", v["file"]);
    }
    let (truth, _, _) = rig_camera();
    let k = &model["K"];
    let fx = k[0][0].as_f64().unwrap();
    let cx = k[0][2].as_f64().unwrap();
    let cy = k[1][2].as_f64().unwrap();
    assert!(
        (fx / truth.fx() - 1.0).abs() < 1e-3,
        "fx {fx} against {}",
        truth.fx()
    );
    assert!(
        (cx - truth.cx()).abs() < 1.0,
        "cx {cx} against {}",
        truth.cx()
    );
    assert!(
        (cy - truth.cy()).abs() < 1.0,
        "cy {cy} against {}",
        truth.cy()
    );
    assert_eq!(model["origin_ambiguous"], true);
}
