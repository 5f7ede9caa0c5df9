//! Hostile and mistaken requests: each must be a 4xx problem+json whose code and message say
//! what to change, the service must keep serving, and stored models must not change.

use reqwest::blocking::multipart::{Form, Part};
use reqwest::blocking::Response;
use serde_json::Value;

use crate::harness::{
    client, form, real_data, synthetic_views, udacity, Call, Server, PATTERN_9X6,
};

/// Asserts a problem+json answer with this status and code; returns its detail.
fn problem(res: Response, status: u16, code: &str) -> String {
    assert_eq!(res.status().as_u16(), status, "expected {status} {code}");
    assert_eq!(res.headers()["content-type"], "application/problem+json");
    let p: Value = res.json().unwrap();
    assert_eq!(p["code"], code, "{p}");
    assert_eq!(p["status"], status);
    assert_eq!(p["type"], format!("urn:weldvision:problem:{code}"));
    let detail = p["detail"].as_str().unwrap().to_string();
    assert!(
        detail.len() > 20,
        "a detail that says what to change: {detail}"
    );
    detail
}

fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let mut png = synthetic_views(1, 9).remove(0).1;
    png[16..20].copy_from_slice(&width.to_be_bytes());
    png[20..24].copy_from_slice(&height.to_be_bytes());
    png
}

#[test]
fn every_bad_request_is_a_clear_4xx_and_nothing_stored_changes() {
    let server = Server::start_with(&["--max-body-mb", "8", "--max-images", "20"]);
    let http = client();
    let calibrate = |f: Form| {
        http.post(server.at("/v1/models/calibrate"))
            .multipart(f)
            .send()
            .unwrap()
    };

    let views = synthetic_views(6, 11);
    let res = calibrate(form(&views, PATTERN_9X6));
    assert_eq!(res.status(), 201);
    let stored: Value = res.json().unwrap();
    let id = stored["id"].as_str().unwrap().to_string();

    // Junk bytes named .png.
    let junk = vec![("junk.png".to_string(), b"this is not a picture".to_vec())];
    let d = problem(
        calibrate(form(&junk, PATTERN_9X6)),
        415,
        "unsupported_image",
    );
    assert!(d.contains("junk.png"), "{d}");

    // A truncated JPEG.
    let jpg = std::fs::read(udacity().join("calibration2.jpg")).unwrap();
    let cut = vec![("cut.jpg".to_string(), jpg[..jpg.len() / 2].to_vec())];
    let d = problem(calibrate(form(&cut, PATTERN_9X6)), 422, "corrupt_image");
    assert!(d.contains("cut.jpg") && d.contains("cut short"), "{d}");

    // Images with no pattern at all: real weld light.
    if let Some(dir) = real_data(
        "every_bad_request_is_a_clear_4xx_and_nothing_stored_changes (its weld-light part)",
        "weld-pool-highspeed",
    ) {
        let weld: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .take(3)
            .map(|e| {
                let p = e.unwrap().path();
                (
                    p.file_name().unwrap().to_string_lossy().into_owned(),
                    std::fs::read(&p).unwrap(),
                )
            })
            .collect();
        let d = problem(
            calibrate(form(&weld, PATTERN_9X6)),
            422,
            "pattern_not_found",
        );
        assert!(d.contains("0 of 3"), "{d}");
    }

    // The wrong pattern size for the board in the views.
    let wrong = r#"{"kind":"chessboard","cols":7,"rows":4,"square_mm":20}"#;
    let d = problem(
        calibrate(form(&views[..3], wrong)),
        422,
        "pattern_not_found",
    );
    assert!(d.contains("cols and rows"), "{d}");

    // Only two views with the pattern.
    problem(
        calibrate(form(&views[..2], PATTERN_9X6)),
        422,
        "too_few_views",
    );

    // Invalid JSON, a negative square, an unknown kind, a missing pattern, bad options, stray fields.
    let d = problem(
        calibrate(form(&views[..3], "{kind: chessboard")),
        400,
        "invalid_parameter",
    );
    assert!(d.contains("pattern"), "{d}");
    let d = problem(
        calibrate(form(
            &views[..3],
            r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":-2}"#,
        )),
        400,
        "invalid_parameter",
    );
    assert!(d.contains("square_mm"), "{d}");
    problem(
        calibrate(form(
            &views[..3],
            r#"{"kind":"hexagons","cols":9,"rows":6,"square_mm":2}"#,
        )),
        400,
        "invalid_parameter",
    );
    let no_pattern = Form::new().part("images", Part::bytes(views[0].1.clone()).file_name("a.png"));
    let d = problem(calibrate(no_pattern), 400, "invalid_parameter");
    assert!(d.contains("pattern field is missing"), "{d}");
    problem(
        calibrate(form(&views[..3], PATTERN_9X6).text("options", r#"{"fix_k9":true}"#)),
        400,
        "invalid_parameter",
    );
    problem(
        calibrate(form(&views[..3], PATTERN_9X6).text("imgs", "x")),
        400,
        "invalid_parameter",
    );

    // No images.
    let d = problem(
        calibrate(Form::new().text("pattern", PATTERN_9X6)),
        422,
        "too_few_views",
    );
    assert!(d.contains("images=@"), "{d}");

    // Images of two sizes.
    let mut mixed = views[..3].to_vec();
    mixed.push(("odd.jpg".into(), jpg.clone()));
    let d = problem(
        calibrate(form(&mixed, PATTERN_9X6)),
        422,
        "image_size_mismatch",
    );
    assert!(
        d.contains("odd.jpg") && d.contains("1280×720") && d.contains("drop_minority"),
        "{d}"
    );

    // A decompression bomb: the header claims 100 000 × 100 000 pixels.
    let bomb = vec![("bomb.png".to_string(), png_claiming(100_000, 100_000))];
    let d = problem(calibrate(form(&bomb, PATTERN_9X6)), 413, "image_too_large");
    assert!(d.contains("100000×100000"), "{d}");

    // Over the body limit (8 MiB here). curl, because it reads the answer the service sends
    // before the upload has finished, as a client of a refusing server should.
    let big = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(big.path(), vec![0x89u8; 9 * 1024 * 1024]).unwrap();
    let out = std::process::Command::new("curl")
        .args(["-sS", "-w", "\n%{http_code}", "-F"])
        .arg(format!("images=@{}", big.path().display()))
        .args([
            "-F",
            &format!("pattern={PATTERN_9X6}"),
            &server.at("/v1/models/calibrate"),
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let (body, status) = text.rsplit_once('\n').unwrap();
    assert_eq!(status, "413", "{text}");
    let p: Value = serde_json::from_str(body).unwrap();
    assert_eq!(p["code"], "payload_too_large");
    assert!(p["detail"].as_str().unwrap().contains("8 MiB"), "{p}");

    // Too many images (20 here).
    let tiny: Vec<(String, Vec<u8>)> = (0..21)
        .map(|i| (format!("{i}.png"), vec![0u8; 8]))
        .collect();
    problem(calibrate(form(&tiny, PATTERN_9X6)), 413, "too_many_images");

    // Unknown model, unknown revision, unknown export format, bad revision number.
    problem(
        http.get(server.at("/v1/models/does-not-exist"))
            .send()
            .unwrap(),
        404,
        "model_not_found",
    );
    problem(
        http.delete(server.at("/v1/models/does-not-exist"))
            .send()
            .unwrap(),
        404,
        "model_not_found",
    );
    problem(
        http.get(server.at("/v1/models/does-not-exist/revisions"))
            .send()
            .unwrap(),
        404,
        "model_not_found",
    );
    problem(
        http.get(server.at(&format!("/v1/models/{id}?revision=9")))
            .send()
            .unwrap(),
        404,
        "revision_not_found",
    );
    problem(
        http.get(server.at(&format!("/v1/models/{id}?format=xml")))
            .send()
            .unwrap(),
        400,
        "invalid_parameter",
    );
    problem(
        http.get(server.at(&format!("/v1/models/{id}?revision=-1")))
            .send()
            .unwrap(),
        400,
        "invalid_parameter",
    );

    // Imports that do not describe a camera.
    let import = |body: &str| {
        http.post(server.at("/v1/models"))
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .unwrap()
    };
    problem(import("{not json"), 400, "invalid_parameter");
    let d = problem(
        import(
            r#"{"image_size":{"width":800,"height":600},"K":[[-5,0,1],[0,5,1],[0,0,1]],"dist":[0,0,0,0,0]}"#,
        ),
        400,
        "invalid_parameter",
    );
    assert!(d.contains("fx"), "{d}");
    problem(
        import(
            r#"{"image_size":{"width":800,"height":600},"K":[[5,0,1],[0,5,1],[0,0,1]],"dist":[0]}"#,
        ),
        400,
        "invalid_parameter",
    );
    problem(
        http.post(server.at("/v1/models")).body("x").send().unwrap(),
        415,
        "invalid_parameter",
    );

    // Still serving, and the stored model is exactly as it was.
    assert_eq!(http.get(server.at("/healthz")).answer().status, 200);
    let after = http.get(server.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(after, stored);
    let list = http.get(server.at("/v1/models")).ok_json();
    assert_eq!(
        list.as_array().unwrap().len(),
        1,
        "no failed request stored anything"
    );
}

#[test]
fn rejections_before_a_handler_are_problem_json_too() {
    let server = Server::start();
    let http = client();
    // A multipart route given no multipart body: axum's extractor refuses it before the handler.
    let res = http
        .post(server.at("/v1/models/calibrate"))
        .header("content-type", "application/json")
        .body("{}")
        .send()
        .unwrap();
    let detail = problem(res, 400, "bad_request");
    assert!(detail.contains("multipart/form-data"), "{detail}");
    // A WebSocket route called as plain HTTP.
    let detail = problem(
        http.get(server.at("/v1/stream")).send().unwrap(),
        400,
        "bad_request",
    );
    assert!(detail.contains("WebSocket"), "{detail}");
}
