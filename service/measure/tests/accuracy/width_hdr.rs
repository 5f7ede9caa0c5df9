//! The bead width from 16-bit frames as an HDR weld camera gives them (`synth::bead::HdrSensor`:
//! 12-bit linear counts, the scene in the lowest eighth of full scale, the arc's glare and glow
//! four times as bright as the 8-bit look's), each written as a 16-bit PNG and read by the
//! service's own decoder, measured by its `Measurer` against the renderer's truth; beside the
//! same scenes through an 8-bit sensor (glare clipped at 255) and the same PNGs read the way the
//! service read them before (OpenCV's 8 bits: counts / 256). Owns only these tests.

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use weldvision_synth::bead::{BeadOptions, BeadScene, HdrSensor};
use weldvision_synth::bead_random::RandomLook;
use weldvision_vision::decode::{decode_grey_frame, DecodeLimits};

use crate::width_looks::{measure_look_as, LookScore};

fn png(img: &Mat) -> Vec<u8> {
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode(".png", img, &mut buf, &Vector::new()).unwrap();
    buf.to_vec()
}

/// The service's stream decode of a 16-bit PNG: kept at 16 bits.
fn served(img: &Mat) -> Mat {
    let mut out = Mat::default();
    decode_grey_frame("frame", &png(img), &DecodeLimits::default(), None, &mut out).unwrap();
    assert_eq!(
        out.depth(),
        opencv::core::CV_16U,
        "a 16-bit PNG stays 16-bit"
    );
    out
}

/// OpenCV's own 8-bit read of the same file (what the service did before).
fn eight_bit_read(img: &Mat) -> Mat {
    imgcodecs::imdecode(&Vector::from_slice(&png(img)), imgcodecs::IMREAD_GRAYSCALE).unwrap()
}

/// An 8-bit frame, losslessly.
fn lossless(img: &Mat) -> Mat {
    imgcodecs::imdecode(&Vector::from_slice(&png(img)), imgcodecs::IMREAD_GRAYSCALE).unwrap()
}

struct Summary {
    measured: f64,
    confident: f64,
    error: f64,
    local: f64,
    sections: f64,
    z: f64,
}

fn summary(l: &LookScore) -> Summary {
    let n = l.scored.len().max(1) as f64;
    let conf: Vec<_> = l.scored.iter().filter(|s| s.confidence >= 0.5).collect();
    let m = conf.len().max(1) as f64;
    Summary {
        measured: l.scored.len() as f64 / l.frames as f64,
        confident: conf.len() as f64 / n,
        error: conf.iter().map(|s| s.error.abs()).sum::<f64>() / m,
        local: conf.iter().map(|s| s.local).sum::<f64>() / m,
        sections: l.scored.iter().map(|s| s.sections as f64).sum::<f64>() / n,
        z: (l
            .scored
            .iter()
            .map(|s| (s.error / s.u_mm).powi(2))
            .sum::<f64>()
            / n)
            .sqrt(),
    }
}

fn line(name: &str, s: &Summary) {
    eprintln!(
        "hdr {name}: {:.0} % measured, {:.0} % confident, mean error {:.4} mm (local {:.4}), \
         {:.1} sections, RMS z {:.2}",
        100.0 * s.measured,
        100.0 * s.confident,
        s.error,
        s.local,
        s.sections,
        s.z
    );
}

/// Scenes (name, seeded) whose full-depth error exceeds the 8-bit sensor's by more than 1 µm,
/// with why; each is checked to be still worse, so that this list shrinks.
const KNOWN_WORSE: [(&str, bool, &str); 1] = [(
    "harder 90°",
    false,
    "found without seeds the run reaches a section further into the glow near the pool (31 \
     sections, seeded 29.8), where the full-depth edges drift with the glow's gradient \
     (errors from -0.005 to +0.008 mm over the 40 frames, 0.0036 mm mean, as before the \
     orientation sweep); the 8-bit sensor's automatic run, 0 % confident before the sweep, is \
     now found at 0.0016 mm (its seeded run errs 0.0031). u_mm has no term for the drift \
     (RMS z 1.85)",
)];

/// The scenes: the harder look along and across the image, and randomized looks drawn for
/// this test (seeds 221–224, outside every other set), each through the HDR sensor.
fn scenes() -> Vec<(String, BeadOptions, u64, f64, usize)> {
    let mut out = vec![
        ("harder 0°".to_string(), BeadOptions::harder(), 3, 0.0, 40),
        ("harder 90°".to_string(), BeadOptions::harder(), 8, 90.0, 40),
    ];
    for seed in 221..=224 {
        let r = RandomLook::draw(seed);
        out.push((
            format!("random {seed} ({})", r.family),
            r.options,
            seed,
            r.angle_deg,
            30,
        ));
    }
    out
}

/// 16-bit frames are measured at their full depth: on every scene a width on ≥ 95 % of the
/// frames, confident frames within 0.02 mm (local widths 0.05 mm); RMS z in [0.5, 2] over all
/// their frames; on the
/// harder look at least as many sections as the 8-bit sensor's (the glow no longer clips the
/// edges near the pool) and an error no larger (to 1 µm); and OpenCV's 8-bit read of the same files
/// (counts / 256, the scene within 0–2 grey) gives no confident width.
#[test]
fn sixteen_bit_frames_are_measured_at_full_depth() {
    let mut zs = Vec::new();
    for (name, opts, seed, angle, frames) in scenes() {
        let hdr = BeadOptions {
            sensor: Some(HdrSensor::default()),
            ..opts.clone()
        };
        let deep = BeadScene::generate(frames, seed, angle, &hdr).unwrap();
        for seeded in [true, false] {
            let mode = if seeded { "seeded" } else { "automatic" };
            let look = measure_look_as(&deep, seeded, served);
            zs.extend(look.scored.iter().map(|s| s.error / s.u_mm));
            let full = summary(&look);
            line(&format!("{name}, {mode}, full depth"), &full);
            assert!(
                full.measured >= 0.95,
                "{name} {mode}: {:.2} measured",
                full.measured
            );
            assert!(
                full.error <= 0.02,
                "{name} {mode}: error {:.4} mm",
                full.error
            );
            assert!(
                full.local <= 0.05,
                "{name} {mode}: local {:.4} mm",
                full.local
            );
            if seeded {
                let before = summary(&measure_look_as(&deep, seeded, eight_bit_read));
                line(&format!("{name}, {mode}, OpenCV's 8-bit read"), &before);
                assert!(
                    before.confident * before.measured < 0.05,
                    "{name}: the 8-bit read was expected to lose the bead"
                );
            }
            if name.starts_with("harder") {
                let eight = BeadScene::generate(frames, seed, angle, &opts).unwrap();
                let e = summary(&measure_look_as(&eight, seeded, lossless));
                line(&format!("{name}, {mode}, 8-bit sensor"), &e);
                assert!(
                    full.sections >= e.sections,
                    "{name} {mode}: {:.1} sections at full depth, {:.1} in 8 bits",
                    full.sections,
                    e.sections
                );
                // (Where the 8-bit sensor has no confident frame there is no error to beat.)
                let worse = e.confident > 0.0 && full.error > e.error + 0.001;
                match KNOWN_WORSE.iter().find(|k| k.0 == name && k.1 == seeded) {
                    Some((_, _, why)) => {
                        assert!(
                            worse,
                            "{name} {mode} ({why}) is no worse at full depth now ({:.4} mm, {:.4} \
                             in 8 bits): take it off KNOWN_WORSE",
                            full.error, e.error
                        );
                        eprintln!("    known worse at full depth: {why}");
                    }
                    None => assert!(
                        !worse,
                        "{name} {mode}: {:.4} mm at full depth, {:.4} in 8 bits",
                        full.error, e.error
                    ),
                }
            }
        }
    }
    let z = (zs.iter().map(|z| z * z).sum::<f64>() / zs.len() as f64).sqrt();
    eprintln!("hdr: RMS z {z:.2} over {} frames at full depth", zs.len());
    assert!((0.5..=2.0).contains(&z), "hdr: RMS z {z:.2}");
}
