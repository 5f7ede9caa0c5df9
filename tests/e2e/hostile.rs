//! Hostile input through the real router, in process (no sockets): proptest-generated JSON bodies
//! and multipart forms on every route that takes them. Whatever arrives, the answer is never a
//! 5xx, never a panic or a hang, errors are problem+json, and what was stored before is intact.
//! Cases per property: PROPTEST_CASES (default 256). The WVF1 envelope has its own proptest
//! next to its parser (service/server/src/stream/frame.rs).

use std::sync::LazyLock;
use std::time::Duration;

use axum::body::Body;
use axum::http::{Request, StatusCode};
use axum::Router;
use proptest::prelude::*;
use serde_json::{json, Value};
use tower::ServiceExt;
use weldvision::debug::{Rerun, RerunConfig};
use weldvision::http::limits::{RateLimit, StreamSlots};
use weldvision::http::{router, AppState, Limits};
use weldvision_store::{ImageStore, ModelStore, SqlStore};

struct App {
    router: Router,
    /// A model with a pose, stored before any hostile input: it must read back the same after.
    model_id: String,
    model: Value,
    rt: tokio::runtime::Runtime,
    _dir: tempfile::TempDir,
}

static APP: LazyLock<App> = LazyLock::new(|| {
    let dir = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let sql = std::sync::Arc::new(rt.block_on(SqlStore::open_dir(dir.path())).unwrap());
    let store: std::sync::Arc<dyn ModelStore> = sql.clone();
    let state = AppState {
        store,
        images: ImageStore::new(dir.path()),
        limits: Limits {
            max_body_bytes: 4 * 1024 * 1024,
            ..Limits::default()
        },
        rerun: Rerun::new(RerunConfig {
            dir: dir.path().join("recordings"),
            url: None,
            record_all: false,
            keep: 5,
        })
        .unwrap(),
        watchers: Default::default(),
        tokens: Default::default(),
        rate: RateLimit::new(0.0, 1.0),
        streams: StreamSlots::new(4),
        records: weldvision::weld::Records {
            store: sql,
            mqtt: None,
        },
    };
    let router = router(state);
    let mut app = App {
        router,
        model_id: String::new(),
        model: Value::Null,
        rt,
        _dir: dir,
    };
    let (status, body) = app.send(json_request("POST", "/v1/models", &camera()));
    assert_eq!(status, StatusCode::CREATED, "{body}");
    let id = body["id"].as_str().unwrap().to_string();
    let (status, body) = app.send(json_request(
        "PUT",
        &format!("/v1/models/{id}/extrinsics"),
        &json!({"R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t_cw": [-80, -50, 300],
                "machine": {"cnc_origin": [0, 0, 0], "cnc_capture": [10, 20, 30]}}),
    ));
    assert_eq!(status, StatusCode::OK, "{body}");
    let (_, model) = app.send(get(&format!("/v1/models/{id}")));
    app.model_id = id;
    app.model = model;
    app
});

fn camera() -> Value {
    json!({"name": "hostile-input camera", "image_size": {"width": 64, "height": 48},
           "K": [[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]], "dist": [0, 0, 0, 0, 0]})
}

impl App {
    /// Sends a request; the answer within 60 s (else the property fails as a hang).
    fn send(&self, req: Request<Body>) -> (StatusCode, Value) {
        let (method, uri) = (req.method().clone(), req.uri().clone());
        self.rt.block_on(async {
            let res =
                tokio::time::timeout(Duration::from_secs(60), self.router.clone().oneshot(req))
                    .await
                    .unwrap_or_else(|_| panic!("{method} {uri} hung"))
                    .unwrap();
            let status = res.status();
            let problem = res
                .headers()
                .get("content-type")
                .is_some_and(|v| v == "application/problem+json");
            let bytes = axum::body::to_bytes(res.into_body(), usize::MAX)
                .await
                .unwrap();
            assert!(
                !status.is_server_error(),
                "{method} {uri}: {status} {}",
                String::from_utf8_lossy(&bytes)
            );
            if status.is_client_error() {
                assert!(
                    problem,
                    "{method} {uri}: a {status} that is not problem+json"
                );
            }
            (
                status,
                serde_json::from_slice(&bytes).unwrap_or(Value::Null),
            )
        })
    }

    /// The model stored before the hostile input still reads back the same.
    fn intact(&self) {
        let (status, now) = self.send(get(&format!("/v1/models/{}", self.model_id)));
        assert_eq!(status, StatusCode::OK);
        assert_eq!(now["K"], self.model["K"]);
        assert_eq!(now["id"], self.model["id"]);
    }
}

fn get(path: &str) -> Request<Body> {
    Request::get(path).body(Body::empty()).unwrap()
}

fn json_request(method: &str, path: &str, body: &Value) -> Request<Body> {
    Request::builder()
        .method(method)
        .uri(path)
        .header("content-type", "application/json")
        .body(Body::from(body.to_string()))
        .unwrap()
}

/// Field names the API uses, so generated objects often look almost right.
const KEYS: &[&str] = &[
    "name",
    "image_size",
    "width",
    "height",
    "K",
    "dist",
    "pose",
    "R_cw",
    "t_cw",
    "machine",
    "cnc_origin",
    "cnc_capture",
    "grid_to_machine",
    "pixels",
    "plane",
    "n",
    "d",
    "kind",
    "cols",
    "rows",
    "square_mm",
    "marker_mm",
    "dictionary",
    "points",
    "image",
    "model_id",
    "measure",
    "seeds",
    "mode",
    "rerun",
    "z_mm",
    "target",
    "offsets",
    "range_mm",
    "origin",
    "marks",
];

fn number() -> impl Strategy<Value = Value> {
    prop_oneof![
        any::<i64>().prop_map(Value::from),
        (-1e6..1e6f64).prop_map(Value::from),
        prop::sample::select(vec![
            0.0,
            -0.0,
            1e-300,
            1e308,
            -1e308,
            1.7976931348623157e308,
            4e9,
            -1.0,
            0.5,
            1e6,
            -1e6
        ])
        .prop_map(Value::from),
    ]
}

fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        number(),
        ".{0,12}".prop_map(Value::String),
        prop::sample::select(vec![
            "x,y",
            "-y,x",
            "chessboard",
            "charuco",
            "lossless",
            "largest"
        ])
        .prop_map(|s| Value::String(s.into())),
    ];
    leaf.prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..5).prop_map(Value::Array),
            prop::collection::vec(
                (
                    prop_oneof![
                        prop::sample::select(KEYS).prop_map(String::from),
                        "[a-z_]{1,8}"
                    ],
                    inner
                ),
                0..6
            )
            .prop_map(|kv| Value::Object(kv.into_iter().collect())),
        ]
    })
}

/// A valid body with one field replaced by anything: most hostile input is almost right.
fn mutated(valid: Value) -> impl Strategy<Value = Value> {
    let keys: Vec<String> = valid.as_object().unwrap().keys().cloned().collect();
    (prop::sample::select(keys), json_value()).prop_map(move |(k, v)| {
        let mut body = valid.clone();
        body[k.as_str()] = v;
        body
    })
}

/// JSON pointers of every number in `v`.
fn number_paths(v: &Value, at: String, out: &mut Vec<String>) {
    match v {
        Value::Number(_) => out.push(at),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, x)| number_paths(x, format!("{at}/{i}"), out)),
        Value::Object(o) => o
            .iter()
            .for_each(|(k, x)| number_paths(x, format!("{at}/{k}"), out)),
        _ => {}
    }
}

/// A valid body with one or two of its numbers replaced by extreme ones (±1e308, 4e9, -0, …):
/// the input that overflows a computation into infinity.
fn perturbed(valid: Value) -> impl Strategy<Value = Value> {
    let mut paths = vec![];
    number_paths(&valid, String::new(), &mut paths);
    prop::collection::vec((prop::sample::select(paths), number()), 1..3).prop_map(move |edits| {
        let mut body = valid.clone();
        for (path, n) in edits {
            if let Some(slot) = body.pointer_mut(&path) {
                *slot = n;
            }
        }
        body
    })
}

/// A valid body with every number under one of its objects or arrays (the machine readings,
/// say) replaced by extreme ones, so sums and differences of them overflow.
fn extremes(valid: Value) -> impl Strategy<Value = Value> {
    let mut paths = vec![];
    number_paths(&valid, String::new(), &mut paths);
    let mut containers: Vec<String> = paths
        .iter()
        .flat_map(|p| {
            let parts: Vec<&str> = p.split('/').collect();
            (1..parts.len()).map(move |n| parts[..n].join("/"))
        })
        .collect();
    containers.sort();
    containers.dedup();
    let n = paths.len();
    (
        prop::sample::select(containers),
        prop::collection::vec(
            prop::sample::select(vec![
                1e308,
                -1e308,
                1.7976931348623157e308,
                -1.7976931348623157e308,
                4e9,
                -4e9,
            ]),
            n,
        ),
    )
        .prop_map(move |(prefix, values)| {
            let mut body = valid.clone();
            for (path, v) in paths.iter().zip(values) {
                if path.starts_with(&format!("{prefix}/")) {
                    if let Some(slot) = body.pointer_mut(path) {
                        *slot = Value::from(v);
                    }
                }
            }
            body
        })
}

fn json_body() -> impl Strategy<Value = Value> {
    let pose = json!({"R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t_cw": [-80, -50, 300],
                      "machine": {"cnc_origin": [0, 0, 0], "cnc_capture": [10, 20, 30]}});
    let mut posed_camera = camera();
    posed_camera["pose"] = pose.clone();
    let project = json!({"pixels": [[1, 2], [30, 20]], "plane": {"n": [0, 0, 1], "d": 0}});
    prop_oneof![
        json_value(),
        mutated(camera()),
        mutated(pose.clone()),
        mutated(project.clone()),
        perturbed(posed_camera.clone()),
        perturbed(pose.clone()),
        perturbed(project.clone()),
        extremes(posed_camera),
        extremes(pose),
        extremes(project),
    ]
}

/// A tiny real image, PNG or JPEG, to build almost-right files from.
fn image(ext: &str) -> Vec<u8> {
    use opencv::core::{Mat, Scalar, Vector, CV_8UC1};
    use opencv::prelude::*;
    let img = Mat::new_rows_cols_with_default(48, 64, CV_8UC1, Scalar::all(128.0)).unwrap();
    let mut buf = Vector::<u8>::new();
    opencv::imgcodecs::imencode(ext, &img, &mut buf, &Vector::new()).unwrap();
    buf.to_vec()
}

fn file_bytes() -> impl Strategy<Value = Vec<u8>> {
    let png = image(".png");
    let jpg = image(".jpg");
    prop_oneof![
        prop::collection::vec(any::<u8>(), 0..256),
        Just(png.clone()),
        (0..png.len()).prop_map(move |n| png[..n].to_vec()),
        (0..jpg.len(), any::<u8>()).prop_map(move |(i, b)| {
            let mut j = jpg.clone();
            j[i] ^= b;
            j
        }),
        // Magic bytes of each accepted format, then garbage.
        (
            prop::sample::select(vec![
                b"\x89PNG\r\n\x1a\n".to_vec(),
                b"\xFF\xD8\xFF".to_vec(),
                b"BM".to_vec(),
                b"II*\x00".to_vec(),
                b"MM\x00*".to_vec()
            ]),
            prop::collection::vec(any::<u8>(), 0..128)
        )
            .prop_map(|(mut m, rest)| {
                m.extend(rest);
                m
            }),
    ]
}

/// One multipart part: a field name the routes read (or not), maybe a file name, and content
/// that is a file, JSON, or text.
fn part() -> impl Strategy<Value = (String, Option<String>, Vec<u8>)> {
    let names = prop_oneof![
        prop::sample::select(vec![
            "images",
            "image",
            "pattern",
            "options",
            "name",
            "machine",
            "offsets",
            "marks",
            "range_mm",
            "origin",
            "request",
            "distances",
        ])
        .prop_map(String::from),
        "[a-z]{1,6}",
    ];
    let content = prop_oneof![
        file_bytes(),
        json_value().prop_map(|v| v.to_string().into_bytes()),
        Just(br#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":20}"#.to_vec()),
        Just(br#"{"cnc_origin":[0,-1e308,0],"cnc_capture":[0,1e308,0]}"#.to_vec()),
    ];
    (
        names,
        prop::option::of("[a-z]{1,5}\\.(png|jpg|bin)"),
        content,
    )
}

fn multipart(parts: &[(String, Option<String>, Vec<u8>)]) -> (String, Vec<u8>) {
    let boundary = "hostileBoundary7MA4YWxkTrZu0gW";
    let mut body = Vec::new();
    for (name, file, content) in parts {
        body.extend(format!("--{boundary}\r\n").as_bytes());
        match file {
            Some(f) => body.extend(
                format!("Content-Disposition: form-data; name=\"{name}\"; filename=\"{f}\"\r\nContent-Type: application/octet-stream\r\n\r\n")
                    .as_bytes(),
            ),
            None => body.extend(format!("Content-Disposition: form-data; name=\"{name}\"\r\n\r\n").as_bytes()),
        }
        body.extend(content);
        body.extend(b"\r\n");
    }
    body.extend(format!("--{boundary}--\r\n").as_bytes());
    (format!("multipart/form-data; boundary={boundary}"), body)
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(256),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn json_bodies_never_break_the_service(body in json_body(), route in 0usize..4) {
        let app = &*APP;
        let id = &app.model_id;
        let (method, path) = [
            ("POST", "/v1/models".to_string()),
            ("PUT", format!("/v1/models/{id}/extrinsics")),
            ("POST", format!("/v1/models/{id}/project")),
            ("POST", format!("/v1/models/{id}/crosshair")),
        ][route].clone();
        let (status, answer) = app.send(json_request(method, &path, &body));
        if status.is_success() && route == 0 {
            // What was accepted reads back, whole.
            let (s, stored) = app.send(get(&format!("/v1/models/{}", answer["id"].as_str().unwrap())));
            prop_assert_eq!(s, StatusCode::OK);
            prop_assert_eq!(stored, answer);
        }
        if status.is_success() && route == 1 {
            // A pose put on the shared model leaves it readable.
            let (s, _) = app.send(get(&format!("/v1/models/{id}/pose")));
            prop_assert_eq!(s, StatusCode::OK);
        }
        app.intact();
    }

    #[test]
    fn multipart_forms_never_break_the_service(
        parts in prop::collection::vec(part(), 0..5),
        route in 0usize..5,
        garbage in prop::option::weighted(0.1, prop::collection::vec(any::<u8>(), 0..200)),
    ) {
        let app = &*APP;
        let id = &app.model_id;
        let path = [
            "/v1/models/calibrate".to_string(),
            format!("/v1/models/{id}/extrinsics"),
            format!("/v1/models/{id}/laser-plane"),
            format!("/v1/models/{id}/scale"),
            format!("/v1/models/{id}/measure"),
        ][route].clone();
        let (content_type, body) = match garbage {
            // Not a multipart body at all, under a multipart content type.
            Some(bytes) => ("multipart/form-data; boundary=x".to_string(), bytes),
            None => multipart(&parts),
        };
        let req = Request::post(path).header("content-type", content_type).body(Body::from(body)).unwrap();
        app.send(req);
        app.intact();
    }
}
