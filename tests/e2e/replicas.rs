//! Several instances on one database, as replicas behind a load balancer: what one stores the
//! other serves at once, and concurrent revision writes through both leave a gapless history.

use serde_json::{json, Value};

use crate::harness::{client, form, synthetic_views, Call, Server, PATTERN_9X6};

fn pose_with_z(z: f64) -> Value {
    json!({
        "R_cw": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "t_cw": [-6.46, -2.73, z],
        "machine": {"cnc_origin": [180.29, 257.68, 247.33], "cnc_capture": [198.49, 266.65, 244.44]}
    })
}

#[test]
fn a_model_calibrated_through_one_instance_is_served_by_the_other() {
    let a = Server::start_with(&["--images-in-db"]);
    let b = Server::start_sharing(&a, &["--images-in-db"]);
    let http = client();
    let res = http
        .post(a.at("/v1/models/calibrate"))
        .multipart(form(&synthetic_views(8, 41), PATTERN_9X6))
        .answer();
    assert_eq!(res.status, 201);
    let model = res.body;
    let id = model["id"].as_str().unwrap();

    let seen = http.get(b.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(seen, model, "the replica serves the model as stored");
    let list = http.get(b.at("/v1/models")).ok_json();
    assert!(list.as_array().unwrap().iter().any(|m| m["id"] == id));
    // The calibration images live in the database, so the replica has them too.
    let sha = model["per_view"][0]["sha256"].as_str().unwrap();
    let res = http.get(b.at(&format!("/v1/images/{sha}"))).send().unwrap();
    assert_eq!(res.status(), 200);
    assert!(res.bytes().unwrap().starts_with(b"\x89PNG"));
    assert!(
        !b.data_dir().join("images").exists() && !a.data_dir().join("images").exists(),
        "with --images-in-db no image is written to a data dir"
    );

    // Deleted through B, gone through A.
    assert_eq!(
        http.delete(b.at(&format!("/v1/models/{id}")))
            .answer()
            .status,
        204
    );
    assert_eq!(
        http.get(a.at(&format!("/v1/models/{id}"))).answer().status,
        404
    );
}

#[test]
fn fifty_concurrent_revision_writes_through_two_instances_leave_a_gapless_history() {
    let a = Server::start();
    let b = Server::start_sharing(&a, &[]);
    let http = client();
    let model = http
        .post(a.at("/v1/models"))
        .json(&json!({
            "name": "shared camera",
            "image_size": {"width": 800, "height": 600},
            "K": [[8077.7, 0, 399.5], [0, 8077.7, 299.5], [0, 0, 1]],
            "dist": [0, 0, 0, 0, 0]
        }))
        .ok_json();
    let id = model["id"].as_str().unwrap().to_string();

    let zs: Vec<f64> = (0..50).map(|i| 200.0 + i as f64).collect();
    let statuses: Vec<u16> = std::thread::scope(|s| {
        let handles: Vec<_> = zs
            .iter()
            .enumerate()
            .map(|(i, &z)| {
                let (server, id, http) = (if i % 2 == 0 { &a } else { &b }, &id, &http);
                s.spawn(move || {
                    http.put(server.at(&format!("/v1/models/{id}/extrinsics")))
                        .json(&pose_with_z(z))
                        .answer()
                        .status
                        .as_u16()
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(
        statuses.iter().all(|&s| s == 200),
        "every writer stored its revision (retried on conflict): {statuses:?}"
    );

    let revisions = http
        .get(b.at(&format!("/v1/models/{id}/revisions")))
        .ok_json();
    let numbers: Vec<u64> = revisions
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["revision"].as_u64().unwrap())
        .collect();
    assert_eq!(numbers, (1..=51).collect::<Vec<_>>(), "gapless");

    // Each write is in exactly one revision, each revision whole: the imported intrinsics kept,
    // the pose one of those sent.
    let mut stored: Vec<f64> = (2..=51)
        .map(|r| {
            let m = http
                .get(a.at(&format!("/v1/models/{id}?revision={r}")))
                .ok_json();
            assert_eq!(m["revision"], r);
            assert_eq!(m["K"], model["K"]);
            assert_eq!(m["source"], "pose");
            m["pose"]["t_cw"][2].as_f64().unwrap()
        })
        .collect();
    stored.sort_by(f64::total_cmp);
    assert_eq!(stored, zs);
    let latest = http.get(a.at(&format!("/v1/models/{id}"))).ok_json();
    assert_eq!(latest["revision"], 51);
}
