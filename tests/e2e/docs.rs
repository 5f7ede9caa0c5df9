//! The API description a client reads: /openapi.json (OpenAPI 3.1, every route of the contract
//! this build serves) and /docs, which must work with no internet access (nothing from a CDN).

use crate::harness::{client, Call, Server};

#[test]
fn openapi_describes_the_served_routes_and_docs_work_offline() {
    let server = Server::start();
    let http = client();
    let doc = http.get(server.at("/openapi.json")).ok_json();
    assert!(doc["openapi"].as_str().unwrap().starts_with("3.1"));
    let paths = doc["paths"].as_object().unwrap();
    for (path, methods) in [
        ("/v1/models/calibrate", &["post"][..]),
        ("/v1/models", &["get", "post"]),
        ("/v1/models/{id}", &["get", "delete"]),
        ("/v1/models/{id}/revisions", &["get"]),
        ("/v1/models/{id}/measure", &["post"]),
        ("/v1/stream", &["get"]),
        ("/v1/sessions/{id}/recording", &["get"]),
        ("/v1/models/{id}/laser-plane", &["post"]),
        ("/v1/models/{id}/crosshair", &["post"]),
        ("/v1/models/{id}/scale", &["post"]),
        ("/v1/models/{id}/hand-eye", &["post"]),
        ("/v1/images/{sha256}", &["get"]),
        ("/v1/welds", &["get"]),
        ("/v1/welds/{weld_id}", &["get", "delete"]),
        ("/v1/welds/{weld_id}/measurements", &["get"]),
        ("/healthz", &["get"]),
        ("/readyz", &["get"]),
    ] {
        for m in methods {
            assert!(paths[path].get(*m).is_some(), "{m} {path} is documented");
        }
    }
    let recording = &paths["/v1/sessions/{id}/recording"]["get"]["responses"];
    assert!(recording["200"]["content"]["application/vnd.rerun.rrd"].is_object());
    assert!(recording["409"].is_object() && recording["404"].is_object());
    let calibrate = &paths["/v1/models/calibrate"]["post"];
    assert!(calibrate["requestBody"]["content"]["multipart/form-data"].is_object());
    for status in ["201", "400", "413", "415", "422"] {
        assert!(
            calibrate["responses"][status].is_object(),
            "calibrate documents {status}"
        );
    }
    let schemas = doc["components"]["schemas"].as_object().unwrap();
    for s in [
        "Model",
        "Pattern",
        "CalibrationOptions",
        "Problem",
        "ViewReport",
        "ImportModel",
    ] {
        assert!(schemas.contains_key(s), "schema {s}");
    }
    assert!(
        schemas["Model"]["properties"]["K"].is_object(),
        "K keeps its capital on the wire"
    );
    // The width is a profile (API.md, stream step 4).
    let width = &schemas["WidthMeasurement"]["properties"];
    for f in [
        "mm",
        "u_mm",
        "min_mm",
        "max_mm",
        "ripple_mm",
        "filtered_mm",
        "px",
        "min_px",
        "max_px",
        "ripple_px",
        "filtered_px",
        "profile",
        "edges_px",
        "edges_nozzle_mm",
        "confidence",
    ] {
        assert!(width[f].is_object(), "WidthMeasurement.{f}");
    }
    // A laser plane holds (API.md "A laser plane holds").
    for (schema, fields) in [
        (
            "LaserPlane",
            &[
                "n",
                "d",
                "n_c",
                "d_c",
                "rms_mm",
                "points",
                "u",
                "per_image",
                "warnings",
            ][..],
        ),
        (
            "LaserImageReport",
            &["file", "used", "reason", "points", "offset_mm"][..],
        ),
        ("PlaneUncertainty", &["angle_deg", "d_mm"][..]),
        // API.md "Hand-eye: a camera on a robot".
        (
            "HandEye",
            &[
                "setup",
                "camera_in_flange",
                "grid_in_base",
                "camera_in_base",
                "grid_in_flange",
                "rms_px",
                "consistency",
                "u",
                "per_view",
                "method",
                "warnings",
            ][..],
        ),
        ("HandEyeConsistency", &["t_rms_mm", "r_rms_deg"][..]),
        ("HandEyeUncertainty", &["t_mm", "r_deg"][..]),
        (
            "HandEyeView",
            &["file", "used", "reason", "rms_px", "t_mm", "r_deg"][..],
        ),
        (
            "RobotPose",
            &["matrix", "xyz", "quat_wxyz", "abc_deg", "wpr_deg", "rotvec"][..],
        ),
        ("Transform", &["R", "t_mm"][..]),
        // Frames from a robot: the base frame beside the nozzle frame.
        ("FrameHeader", &["robot"][..]),
        ("PoseMeasurement", &["camera_in_base"][..]),
        ("WidthMeasurement", &["edges_base_mm"][..]),
        ("DepthMeasurement", &["profile_base_mm"][..]),
        ("ProjectRequest", &["robot"][..]),
        ("ProjectedPoint", &["base_mm"][..]),
        ("PositionMeasurement", &["base_mm"][..]),
        ("WeldFrame", &["robot", "seam_base_mm"][..]),
        (
            "HandEyeForm",
            &["images", "poses", "units", "setup", "pattern", "options"][..],
        ),
        (
            "LaserPlaneForm",
            &["images", "offsets", "method", "boards", "pattern"][..],
        ),
    ] {
        for f in fields {
            assert!(schemas[schema]["properties"][f].is_object(), "{schema}.{f}");
        }
    }
    // Uncertainty (API.md "Uncertainty").
    for (schema, field) in [
        ("Model", "covariance"),
        ("Model", "projection_u_px"),
        ("Pose", "t_nc_u_mm"),
        ("Pose", "euler_u_deg"),
        ("ProjectedPoint", "u_mm"),
        ("DepthMeasurement", "u_mm"),
        ("ProjectionUncertainty", "u_px"),
        ("Covariance", "matrix"),
    ] {
        assert!(
            schemas[schema]["properties"][field].is_object(),
            "{schema}.{field}"
        );
    }
    // Weld records (API.md "Weld records").
    for (schema, fields) in [
        ("MeasureRequest", &["record"][..]),
        (
            "RecordRequest",
            &[
                "weld_id",
                "part",
                "tolerance",
                "min_frames",
                "min_confidence",
                "append",
            ],
        ),
        (
            "Weld",
            &[
                "weld_id",
                "part",
                "model_id",
                "model_revision",
                "session_id",
                "started_at",
                "ended_at",
                "status",
                "frames",
                "measured",
                "doubtful",
                "tolerance",
                "stats",
                "events",
                "verdict",
            ],
        ),
        (
            "WeldEvent",
            &[
                "quantity",
                "from_seq",
                "to_seq",
                "from_t_ms",
                "to_t_ms",
                "cnc_from",
                "cnc_to",
                "worst",
            ],
        ),
        (
            "QuantityStats",
            &["mean", "min", "max", "std", "p05", "p95"],
        ),
        ("WeldList", &["items", "next"]),
    ] {
        for f in fields {
            assert!(
                schemas[schema]["properties"][*f].is_object(),
                "{schema}.{f}"
            );
        }
    }
    let section = &schemas["WidthSection"]["properties"];
    for f in ["along_mm", "along_px", "mm", "px", "edges_px"] {
        assert!(section[f].is_object(), "WidthSection.{f}");
    }
    for f in ["seeds", "length_mm", "step_mm"] {
        assert!(
            schemas["WidthRequest"]["properties"][f].is_object(),
            "WidthRequest.{f}"
        );
    }

    let page = http.get(server.at("/docs/")).send().unwrap();
    assert_eq!(page.status(), 200);
    let html = page.text().unwrap();
    assert!(html.contains("swagger"), "the docs page is Swagger UI");
    for line in html
        .lines()
        .filter(|l| l.contains("src=") || l.contains("href="))
    {
        assert!(
            !line.contains("http://") && !line.contains("https://"),
            "no external assets: {line}"
        );
    }
    let js = http.get(server.at("/docs/swagger-ui-bundle.js")).answer();
    assert_eq!(
        js.status, 200,
        "the UI's script is served by the service itself"
    );
}

#[test]
fn the_dashboard_and_its_scripts_are_served_from_the_binary() {
    let server = Server::start();
    let http = client();
    let page = http.get(server.at("/")).send().unwrap();
    assert!(page.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/html"));
    let html = page.text().unwrap();
    // Nothing is loaded from another host: every script and style is the service's own.
    for asset in [
        "/app.js",
        "/app.css",
        "/vendor/uplot.js",
        "/vendor/uplot.css",
    ] {
        assert!(html.contains(asset), "{asset} is linked");
        let res = http.get(server.at(asset)).send().unwrap();
        assert_eq!(res.status(), 200, "{asset}");
        assert!(res.text().unwrap().len() > 1000, "{asset} has content");
    }
    assert!(
        !html.contains("https://") && !html.contains("http://"),
        "no CDN"
    );
    assert!(http
        .get(server.at("/vendor/uplot.js"))
        .send()
        .unwrap()
        .text()
        .unwrap()
        .contains("uPlot"));
}

#[test]
fn every_answer_carries_a_request_id_the_client_may_choose() {
    let server = Server::start();
    let http = client();
    let res = http
        .get(server.at("/v1/models"))
        .header("x-request-id", "mes-4711.a_b")
        .send()
        .unwrap();
    assert_eq!(res.headers()["x-request-id"], "mes-4711.a_b");
    // None, or one that is not a sane token: a fresh id (also on errors).
    for sent in [
        None,
        Some("has spaces and \u{7f}"),
        Some(&"x".repeat(65)[..]),
    ] {
        let mut r = http.get(server.at("/v1/models/nope"));
        if let Some(v) = sent {
            if let Ok(h) = reqwest::header::HeaderValue::from_str(v) {
                r = r.header("x-request-id", h);
            }
        }
        let res = r.send().unwrap();
        assert_eq!(res.status(), 404);
        let id = res.headers()["x-request-id"].to_str().unwrap().to_string();
        assert_eq!(id.len(), 32, "{id}");
        assert!(id.bytes().all(|c| c.is_ascii_hexdigit()));
    }
}
