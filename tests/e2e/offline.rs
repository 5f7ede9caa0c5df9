//! `weldvision measure` as a script runs it: a model exported from the service, bead frames as
//! a video file (MJPG through OpenCV videoio) and as a folder, CSV checked against truth.

use std::process::Command;

use opencv::prelude::*;
use weldvision_synth::bead::{BeadOptions, BeadScene};

use crate::harness::{client, Call, Server};

#[test]
fn measure_prints_csv_widths_for_a_video_and_a_folder() {
    let scene = BeadScene::generate(12, 21, 10.0, &BeadOptions::default()).unwrap();
    let rig = &scene.rig;
    let (cw, k) = (rig.cw(), rig.camera.k);
    let rows = |m: &nalgebra::Matrix3<f64>| [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    let body = serde_json::json!({
        "image_size": {"width": rig.width, "height": rig.height},
        "K": rows(&k),
        "dist": &rig.camera.dist[..5],
        "pose": {"R_cw": rows(&cw.r), "t_cw": [cw.t.x, cw.t.y, cw.t.z], "machine": rig.machine()},
    });
    let server = Server::start();
    let http = client();
    let model = http.post(server.at("/v1/models")).json(&body).ok_json();
    let dir = tempfile::tempdir().unwrap();
    let model_file = dir.path().join("model.json");
    std::fs::write(&model_file, model.to_string()).unwrap();

    let video = dir.path().join("bead.avi");
    let fourcc = opencv::videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let size = opencv::core::Size::new(rig.width as i32, rig.height as i32);
    let mut writer =
        opencv::videoio::VideoWriter::new(video.to_str().unwrap(), fourcc, 25.0, size, false)
            .unwrap();
    assert!(writer.is_opened().unwrap(), "OpenCV writes MJPG AVI");
    let frames_dir = dir.path().join("frames");
    std::fs::create_dir(&frames_dir).unwrap();
    for (i, f) in scene.frames.iter().enumerate() {
        writer.write(&f.image).unwrap();
        opencv::imgcodecs::imwrite(
            frames_dir.join(format!("f{i:03}.png")).to_str().unwrap(),
            &f.image,
            &opencv::core::Vector::new(),
        )
        .unwrap();
    }
    writer.release().unwrap();

    let s = scene.edge_midpoints_px(0).unwrap();
    let seeds = format!("{},{},{},{}", s[0][0], s[0][1], s[1][0], s[1][1]);
    let measure = |model: &std::path::Path, input: &std::path::Path| {
        Command::new(env!("CARGO_BIN_EXE_weldvision"))
            .args(["measure", "--model"])
            .arg(model)
            .args(["--seeds", &seeds])
            .arg(input)
            .output()
            .unwrap()
    };
    let mut outputs = Vec::new();
    for (input, tol) in [(&video, 0.05), (&frames_dir, 0.01)] {
        let out = measure(&model_file, input);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let csv = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(
            lines[0],
            "frame,width_mm,u_mm,min_mm,max_mm,ripple_mm,filtered_mm,width_px,min_px,max_px,ripple_px,filtered_px,sections,confidence,note"
        );
        assert_eq!(lines.len(), 1 + scene.frames.len(), "{csv}");
        for (line, f) in lines[1..].iter().zip(&scene.frames) {
            let cols: Vec<&str> = line.split(',').collect();
            assert_eq!(cols.len(), 15, "{line}");
            let num = |i: usize| -> f64 {
                cols[i]
                    .parse()
                    .unwrap_or_else(|_| panic!("column {i} in {line}"))
            };
            let mm = num(1);
            // min ≤ mean ≤ max, in mm and px, and sections were measured.
            assert!(num(3) <= mm && mm <= num(4), "{line}");
            assert!(num(8) <= num(7) && num(7) <= num(9), "{line}");
            assert!(num(12) >= 10.0, "{line}");
            assert!(
                (mm - f.width_mm).abs() < tol,
                "{} : {mm} vs {}",
                input.display(),
                f.width_mm
            );
        }
        outputs.push(csv);
    }

    // A newcomer's file: the camera as POST /v1/models takes it, never sent to a service. It
    // measures what the stored model measures, to the digit.
    let camera_file = dir.path().join("camera.json");
    std::fs::write(&camera_file, body.to_string()).unwrap();
    let out = measure(&camera_file, &frames_dir);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(String::from_utf8(out.stdout).unwrap(), outputs[1]);
    // A file that is neither says what it should hold.
    let broken = dir.path().join("broken.json");
    std::fs::write(&broken, r#"{"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}"#).unwrap();
    let out = measure(&broken, &frames_dir);
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(
        said.contains("POST /v1/models") && said.contains("image_size"),
        "{said}"
    );
    let bad_k = dir.path().join("bad_k.json");
    let mut wrong = body.clone();
    wrong["K"][0][0] = serde_json::json!(-5.0);
    std::fs::write(&bad_k, wrong.to_string()).unwrap();
    let out = measure(&bad_k, &frames_dir);
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("fx"), "{said}");
}

/// `weldvision synth bead --look random`: the look drawn from the seed is described in
/// look.json, its frames come at the look's JPEG quality and angle, and the folder measures
/// offline with the camera.json written beside it (the import body, never sent to a service).
#[test]
fn a_random_look_is_written_with_what_it_drew_and_measures_offline() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rnd");
    let run = |args: &[&std::ffi::OsStr]| {
        let o = Command::new(env!("CARGO_BIN_EXE_weldvision"))
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o
    };
    run(&[
        "synth".as_ref(),
        "bead".as_ref(),
        out.as_os_str(),
        "--look".as_ref(),
        "random".as_ref(),
        "--seed".as_ref(),
        "108".as_ref(),
        "--frames".as_ref(),
        "3".as_ref(),
    ]);
    let look: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("look.json")).unwrap()).unwrap();
    let drawn = weldvision_synth::bead_random::RandomLook::draw(108);
    assert_eq!(look["family"], drawn.family);
    assert_eq!(look["jpeg_quality"], drawn.jpeg_quality);
    assert_eq!(look["angle_deg"], drawn.angle_deg);
    let truth: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    assert_eq!(truth.len(), 3);
    let frames = dir.path().join("frames");
    std::fs::create_dir(&frames).unwrap();
    for t in &truth {
        let name = t["file"].as_str().unwrap();
        std::fs::rename(out.join(name), frames.join(name)).unwrap();
    }
    let seeds = std::fs::read_to_string(out.join("seeds.txt")).unwrap();
    let o = run(&[
        "measure".as_ref(),
        "--model".as_ref(),
        out.join("camera.json").as_os_str(),
        "--seeds".as_ref(),
        seeds.trim().as_ref(),
        frames.as_os_str(),
    ]);
    let csv = String::from_utf8(o.stdout).unwrap();
    assert_eq!(csv.lines().count(), 1 + truth.len(), "{csv}");
    // This look (bright, 0.03 mm/px, JPEG 71) is one the tracker holds: the mean width of every
    // frame within 0.02 mm of its truth (benches/random_looks.sh: 0.0013 mm mean error).
    for (line, t) in csv.lines().skip(1).zip(&truth) {
        let mm: f64 = line.split(',').nth(1).unwrap().parse().expect(line);
        let want = t["mean_mm"].as_f64().unwrap();
        assert!((mm - want).abs() < 0.02, "{line}: truth {want} mm");
    }
}
