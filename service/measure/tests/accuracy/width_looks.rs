//! The bead width on randomized looks it was not tuned on (`synth::bead_random`): 20 looks × 60
//! frames, seeded and automatic, each frame JPEG-encoded at its look's quality and measured by
//! the service's own `Measurer` with the true posed camera. Scored per look family against the
//! renderer's truth: frames with a width, the mean width's error (against the mean over the
//! bead in view) and the local widths' (against the truth at each section) on confident frames,
//! how many large errors said they were doubtful, and z = error / u_mm. Owns only these tests.
//!
//! The looks are seeds 201–220; `benches/random_looks.sh` (seeds 101–120 by default) is where
//! the tracker is tried while it changes, so these stay looks it was not tuned on.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use weldvision_api::{MeasureRequest, Quantity, StreamMode, WidthRequest};
use weldvision_measure::measurer::Measurer;
use weldvision_synth::bead::BeadScene;
use weldvision_synth::bead_random::RandomLook;

/// The suite's looks.
const SEEDS: std::ops::RangeInclusive<u64> = 201..=220;

/// Looks measured on fewer than 95 % of their frames today (seeded, or found automatically),
/// with why; each is checked to be still short, so that this list shrinks when the tracker gets
/// better. Their frames still count in every other figure. Empty since look 218 (a faint dark
/// bead under a glow over half the view) is searched near its seeds in the frame its seeds fail
/// in, and followed over runs a quarter of its width long.
const SHORT_LOOKS: [(u64, bool, &str); 0] = [];

/// Families whose u_mm is smaller than their errors, with the largest RMS z allowed and why
/// (none since the clipping at black beside a dark bead is undone, `vision/width/clip.rs`).
const Z_LIMITS: [(&str, f64, &str); 0] = [];
const FRAMES: usize = 60;

/// One measured frame against truth.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Scored {
    /// Measured minus true mean width over the bead in view, mm.
    pub error: f64,
    /// Mean |error| of the local widths, mm.
    pub local: f64,
    pub u_mm: f64,
    pub confidence: f64,
    /// Measuring sections in the profile.
    pub sections: usize,
}

/// One look's frames, seeded or automatic.
#[derive(Debug, Default)]
pub(crate) struct LookScore {
    pub frames: usize,
    pub scored: Vec<Scored>,
}

fn jpeg(img: &Mat, quality: i32) -> Mat {
    let mut buf = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    imgcodecs::imencode(".jpg", img, &mut buf, &params).unwrap();
    imgcodecs::imdecode(&buf, imgcodecs::IMREAD_GRAYSCALE).unwrap()
}

fn measure_look(scene: &BeadScene, quality: i32, seeded: bool) -> LookScore {
    measure_look_as(scene, seeded, |img| jpeg(img, quality))
}

/// Each frame of `scene` as `camera` gives it to the service (encoded and decoded), measured
/// by the service's `Measurer` with the true posed camera and scored against truth.
pub(crate) fn measure_look_as(
    scene: &BeadScene,
    seeded: bool,
    camera: impl Fn(&Mat) -> Mat,
) -> LookScore {
    let model = crate::common::posed(scene.rig.truth()).expect("the rig's pose is a rotation");
    let request = MeasureRequest {
        model_id: None,
        measure: vec![Quantity::Width],
        width: Some(WidthRequest {
            seeds: if seeded {
                Some(scene.edge_midpoints_px(0).expect("the edges are in view"))
            } else {
                None
            },
            ..Default::default()
        }),
        depth: None,
        position: None,
        mode: StreamMode::Lossless,
        rerun: false,
        record: None,
    };
    let mut measurer = Measurer::new(model, request).expect("a width stream");
    let mut out = LookScore {
        frames: scene.frames.len(),
        ..Default::default()
    };
    for (k, frame) in scene.frames.iter().enumerate() {
        let grey = camera(&frame.image);
        let (m, _) = measurer
            .measure(k as u64, &grey, None, Instant::now())
            .unwrap();
        let Some(Some(w)) = m.width else {
            assert!(!m.warnings.is_empty(), "frame {k}: no width and no warning");
            continue;
        };
        let (Some(mm), Some(u_mm)) = (w.mm, w.u_mm) else {
            continue;
        };
        let Some((from, to)) = scene.visible_along_mm(k, 10.0) else {
            continue;
        };
        let (truth_mean, _, _) = frame.truth.stats(from, to, 0.05);
        let local: Vec<f64> = w
            .profile
            .iter()
            .filter_map(|s| {
                let truth = crate::common::truth_at_section(scene, frame, &s.edges_px)?;
                Some((s.mm? - truth).abs())
            })
            .collect();
        out.scored.push(Scored {
            error: mm - truth_mean,
            local: local.iter().sum::<f64>() / local.len().max(1) as f64,
            u_mm,
            confidence: w.confidence,
            sections: w.profile.len(),
        });
    }
    out
}

/// Per family: (looks' frames, frames with a width, scored frames); reported and checked.
#[derive(Debug, Default)]
struct Family {
    frames: usize,
    scored: Vec<Scored>,
    worst_share: f64,
}

fn report(mode: &str, families: &BTreeMap<&'static str, Family>) {
    for (name, f) in families {
        let confident: Vec<&Scored> = f.scored.iter().filter(|s| s.confidence >= 0.5).collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let err = mean(&confident.iter().map(|s| s.error.abs()).collect::<Vec<_>>());
        let local = mean(&confident.iter().map(|s| s.local).collect::<Vec<_>>());
        let big: Vec<&Scored> = f.scored.iter().filter(|s| s.error.abs() > 0.1).collect();
        let big_low = big.iter().filter(|s| s.confidence < 0.5).count();
        // u_mm is what a measurement claims when it is of the bead: over the confident frames
        // (doubtful ones are flagged; their z is reported beside).
        let rms_z = |v: &[&Scored]| {
            (v.iter().map(|s| (s.error / s.u_mm).powi(2)).sum::<f64>() / v.len().max(1) as f64)
                .sqrt()
        };
        let z = rms_z(&confident);
        let z_all = rms_z(&f.scored.iter().collect::<Vec<_>>());
        eprintln!(
            "{mode} {name:13}: width on {}/{} frames (worst look {:.0} %), {} confident: mean error {err:.4} mm, \
             local {local:.4} mm; errors > 0.1 mm: {}, {big_low} of them below 0.5; RMS z {z:.2} (all frames {z_all:.2})",
            f.scored.len(),
            f.frames,
            100.0 * f.worst_share,
            confident.len(),
            big.len()
        );
        // Error against confidence, in bands.
        for (lo, hi) in [(0.0, 0.5), (0.5, 0.8), (0.8, 1.01)] {
            let e: Vec<f64> = f
                .scored
                .iter()
                .filter(|s| s.confidence >= lo && s.confidence < hi)
                .map(|s| s.error.abs())
                .collect();
            if !e.is_empty() {
                eprintln!(
                    "    confidence {lo:.1}–{hi:.1}: {} frames, mean |error| {:.4} mm",
                    e.len(),
                    mean(&e)
                );
            }
        }
        assert!(
            f.worst_share >= 0.95,
            "{mode} {name}: a look measured on {:.0} % of its frames",
            100.0 * f.worst_share
        );
        let z_max = Z_LIMITS.iter().find(|l| l.0 == *name).map_or(2.0, |l| l.1);
        assert!(err <= 0.02, "{mode} {name}: mean error {err:.4} mm");
        assert!(local <= 0.05, "{mode} {name}: local widths {local:.4} mm");
        assert!(
            big.is_empty() || big_low as f64 >= 0.9 * big.len() as f64,
            "{mode} {name}: {big_low} of {} frames erring by > 0.1 mm said confidence < 0.5",
            big.len()
        );
        assert!(
            (0.5..=z_max).contains(&z),
            "{mode} {name}: RMS z {z:.2}, u_mm is not the error's size"
        );
    }
}

/// The easy looks of earlier rounds (`BeadOptions::default()`: straight edges, high contrast),
/// measured as the service measures them: every frame, mean error ≤ 0.005 mm, |bias| ≤ 0.002
/// mm, ≥ 95 % of frames confident, and u_mm the size of the error.
#[test]
fn easy_looks_are_measured_to_five_microns_and_confidently() {
    use weldvision_synth::bead::BeadOptions;
    let mut all = Vec::new();
    for (name, frames, seed, angle, seeded) in [
        ("seeded, 0°", 120, 11, 0.0, true),
        ("seeded, 60°", 60, 23, 60.0, true),
        ("automatic, −25°", 60, 5, -25.0, false),
    ] {
        let scene = BeadScene::generate(frames, seed, angle, &BeadOptions::default()).unwrap();
        let l = measure_look(&scene, 92, seeded);
        let n = l.scored.len() as f64;
        let bias = l.scored.iter().map(|s| s.error).sum::<f64>() / n;
        let err = l.scored.iter().map(|s| s.error.abs()).sum::<f64>() / n;
        let confident = l.scored.iter().filter(|s| s.confidence >= 0.5).count() as f64 / n;
        eprintln!(
            "easy {name}: {}/{} frames, mean error {err:.4} mm, bias {bias:+.4} mm, {:.0} % confident",
            l.scored.len(),
            l.frames,
            100.0 * confident
        );
        assert_eq!(l.scored.len(), l.frames, "easy {name}: frames lost");
        assert!(err <= 0.005, "easy {name}: mean error {err:.4} mm");
        assert!(bias.abs() <= 0.002, "easy {name}: bias {bias:+.4} mm");
        assert!(
            confident >= 0.95,
            "easy {name}: {:.0} % confident",
            100.0 * confident
        );
        all.extend(l.scored);
    }
    let z = (all.iter().map(|s| (s.error / s.u_mm).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
    eprintln!("easy: RMS z {z:.2} over {} frames", all.len());
    assert!((0.5..=2.0).contains(&z), "easy: RMS z {z:.2}");
}

/// Look 702, held out until it failed: a bright bead 240 px wide under a large glare (too little
/// of it in view to be confident, seeded or not) on a plate of diagonal stripes. Found
/// automatically, one stripe 57 px wide was measured at confidence 0.5-0.6 on 34-41 of its 60
/// frames, 12 mm off. A stripe with like stripes on both sides is not trusted: whatever band is
/// followed, no frame erring by more than 0.1 mm says it is confident.
#[test]
fn a_stripe_of_a_striped_plate_is_not_confidently_taken_for_the_bead() {
    let look = RandomLook::draw(702);
    let scene = BeadScene::generate(20, 702, look.angle_deg, &look.options).unwrap();
    let l = measure_look(&scene, look.jpeg_quality, false);
    let wrong: Vec<&Scored> = l.scored.iter().filter(|s| s.error.abs() > 0.1).collect();
    let confident = wrong.iter().filter(|s| s.confidence >= 0.5).count();
    eprintln!(
        "look 702, automatic: {} of {} frames measured, {} off by > 0.1 mm, {confident} of them confident",
        l.scored.len(),
        l.frames,
        wrong.len()
    );
    assert_eq!(confident, 0, "confident frames off by > 0.1 mm");
}

/// Lowers the family's worst share of frames with a width to `share`.
fn lower_worst_share(
    families: &mut BTreeMap<&'static str, Family>,
    family: &'static str,
    share: f64,
) {
    let f = families.entry(family).or_insert(Family {
        worst_share: 1.0,
        ..Default::default()
    });
    f.worst_share = f.worst_share.min(share);
}

#[test]
fn randomized_looks_are_measured_and_say_how_sure_they_are() {
    let t = Instant::now();
    let seeds: Vec<u64> = SEEDS.collect();
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<(u64, &'static str, LookScore, LookScore)>> = Mutex::new(Vec::new());
    let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                let Some(&seed) = seeds.get(i) else {
                    break;
                };
                let look = RandomLook::draw(seed);
                let scene =
                    BeadScene::generate(FRAMES, seed, look.angle_deg, &look.options).unwrap();
                let seeded = measure_look(&scene, look.jpeg_quality, true);
                let auto = measure_look(&scene, look.jpeg_quality, false);
                results
                    .lock()
                    .unwrap()
                    .push((seed, look.family, seeded, auto));
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    results.sort_by_key(|r| r.0);
    eprintln!(
        "{} looks × {FRAMES} frames rendered and measured twice in {:.0} s",
        results.len(),
        t.elapsed().as_secs_f64()
    );
    for (mode, pick) in [("seeded", 0usize), ("automatic", 1)] {
        let mut families: BTreeMap<&'static str, Family> = BTreeMap::new();
        for (seed, family, seeded, auto) in &results {
            let l = if pick == 0 { seeded } else { auto };
            let share = l.scored.len() as f64 / l.frames as f64;
            eprintln!(
                "  {mode} look {seed} ({family}): {:.0} % measured",
                100.0 * share
            );
            if let Some((_, _, why)) = SHORT_LOOKS
                .iter()
                .find(|s| s.0 == *seed && s.1 == (pick == 0))
            {
                assert!(
                    share < 0.95,
                    "look {seed} ({why}) is measured on {:.0} % now: take it off SHORT_LOOKS",
                    100.0 * share
                );
                eprintln!("    known short: {why}");
            } else {
                lower_worst_share(&mut families, family, share);
            }
            let f = families.entry(family).or_insert(Family {
                worst_share: 1.0,
                ..Default::default()
            });
            f.frames += l.frames;
            f.scored.extend_from_slice(&l.scored);
        }
        assert_eq!(
            families.len(),
            4,
            "every family drawn: {:?}",
            families.keys()
        );
        report(mode, &families);
    }
}
