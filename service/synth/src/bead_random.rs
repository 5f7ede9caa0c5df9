//! Randomized bead looks: one seed draws a whole look (polarity, scale, orientation, glare and
//! its halo, tint, spatter, noise, blur, vignetting, JPEG quality, how fast the width changes), so
//! that a width measurement is tried on looks it was not tuned on. The truth is the scene's own.

use super::bead::BeadOptions;
use super::render::RenderOptions;
use weldvision_geometry::rng::Rng;

/// Mixed into the seed of the look's draws (never those of the scene the look renders).
const RANDOM_LOOK_SEED: u64 = 0x5241_4E44_4F4D;

/// Image scale at the centre of the default torch camera, mm/px (200 mm over f = 8000 px).
const DEFAULT_MM_PER_PX: f64 = 200.0 / 8000.0;

/// One drawn look: the scene's options and what goes with them outside the renderer.
#[derive(Debug, Clone)]
pub struct RandomLook {
    /// The family the look is reported in: polarity and whether glare covers the edges, e.g.
    /// `bright-glare` or `dark-plain`.
    pub family: &'static str,
    /// The scene's options (a [`super::bead::BeadScene::generate`] input).
    pub options: BeadOptions,
    /// The bead's direction in the image, degrees from +u towards +v.
    pub angle_deg: f64,
    /// JPEG quality the frames are to be encoded at (60–95).
    pub jpeg_quality: i32,
    /// The image scale at the image centre, mm/px (about; the camera is tilted 18°).
    pub mm_per_px: f64,
    /// Largest change of the nominal width from one frame to the next, mm.
    pub max_width_step_mm: f64,
}

/// The families a random look falls in, in report order.
pub const FAMILIES: [&str; 4] = ["bright-plain", "bright-glare", "dark-plain", "dark-glare"];

impl RandomLook {
    /// Draws the look of seed `seed`, deterministic. Scales 0.01–0.1 mm/px (log-uniform), the
    /// bead 15–45 % of the frame's short side wide, any orientation, brighter or darker than the
    /// plate by 0.08–0.35 of full scale, sensor noise σ 2–20 grey, and glare (the arc and a glow
    /// over both edges of 0.4–0.9 of the bead's width) at a random place along the view, the
    /// seeds' rows included, on half of the looks.
    pub fn draw(seed: u64) -> Self {
        let mut r = Rng::new(seed ^ RANDOM_LOOK_SEED);
        let default = BeadOptions::default();
        let (w, h) = default.size;
        let mm_per_px = (r.range(0.01f64.ln(), 0.1f64.ln())).exp();
        let short_mm = w.min(h) as f64 * mm_per_px;
        let long_mm = w.max(h) as f64 * mm_per_px;
        let width_mid = short_mm * r.range(0.15, 0.45);
        let width_amp = (width_mid * r.range(0.02, 0.12)).min(0.6);
        let bright = r.range(0.0, 1.0) < 0.5;
        let base = r.range(0.15, 0.6) as f32;
        let step = r.range(0.08, 0.35) as f32;
        let bead = if bright {
            (base + step).min(0.97)
        } else {
            (base - step).max(0.03)
        };
        let glare = r.range(0.0, 1.0) < 0.5;
        // The width moves by at most wamp·2π·(0.7/p1 + 0.3/p2) a frame, p1 ≥ 70·tempo and
        // p2 ≥ 20·tempo: the tempo keeps that at or under 0.4 mm.
        let fastest = width_amp * std::f64::consts::TAU * (0.7 / 70.0 + 0.3 / 20.0);
        let tempo = r.range(0.15, 1.0).max(fastest / 0.4);
        let options = BeadOptions {
            width_mm: (width_mid - width_amp, width_mid + width_amp),
            drift_mm: short_mm * r.range(0.0, 0.08),
            travel_mm_per_frame: long_mm * r.range(0.0005, 0.004),
            base,
            bead,
            toe_mm: (mm_per_px * r.range(0.5, 5.0)).max(0.01),
            edge_wave_mm: mm_per_px * r.range(0.0, 0.3),
            glare,
            spatter: (r.range(0.0, 21.0)) as usize,
            render: RenderOptions {
                blur_px: r.range(0.4, 1.6),
                noise: r.range(2.0, 20.0),
                background: 90.0,
                exposure: r.range(0.7, 1.3) as f32,
                seed: 1,
            },
            supersample: 2,
            size: (w, h),
            ripple_mm: (width_mid * r.range(0.0, 0.03)).min(0.15),
            ripple_period_mm: (width_mid * 0.3, width_mid * 0.7),
            heat_tint: r.range(0.0, 0.3),
            edge_glare: glare,
            contrast: 1.0,
            travel_blur_px: if r.range(0.0, 1.0) < 0.5 {
                r.range(1.0, 6.0)
            } else {
                0.0
            },
            vignetting: r.range(0.0, 0.4),
            focal_scale: DEFAULT_MM_PER_PX / mm_per_px,
            width_tempo: tempo,
            pool_mm: long_mm * r.range(-0.3, 0.3),
            glow_radius: r.range(0.4, 0.9),
            sensor: None,
        };
        let family = match (bright, glare) {
            (true, false) => FAMILIES[0],
            (true, true) => FAMILIES[1],
            (false, false) => FAMILIES[2],
            (false, true) => FAMILIES[3],
        };
        Self {
            family,
            options,
            angle_deg: r.range(-180.0, 180.0),
            jpeg_quality: r.range(60.0, 96.0).floor() as i32,
            mm_per_px,
            max_width_step_mm: fastest / tempo,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bead::BeadScene;
    use opencv::prelude::*;

    #[test]
    fn a_seed_draws_one_look_and_the_draws_stay_in_their_ranges() {
        let mut families = std::collections::BTreeSet::new();
        for seed in 0..200 {
            let a = RandomLook::draw(seed);
            let b = RandomLook::draw(seed);
            assert_eq!(format!("{:?}", a.options), format!("{:?}", b.options));
            assert!((0.01..=0.1).contains(&a.mm_per_px), "{}", a.mm_per_px);
            assert!((60..=95).contains(&a.jpeg_quality), "{}", a.jpeg_quality);
            assert!((2.0..=20.0).contains(&a.options.render.noise));
            assert!(a.max_width_step_mm <= 0.4 + 1e-9, "{}", a.max_width_step_mm);
            let (lo, hi) = a.options.width_mm;
            assert!(0.0 < lo && lo < hi, "{lo} {hi}");
            families.insert(a.family);
        }
        assert_eq!(families.len(), FAMILIES.len(), "every family is drawn");
    }

    /// Rendered, a look keeps the bead in view at the seeds, with the polarity it was drawn with.
    #[test]
    fn a_rendered_look_shows_its_bead_with_its_polarity() {
        let mut checked = 0;
        for seed in 0..6 {
            let look = RandomLook::draw(seed);
            // The polarity alone: the same draw without what moves grey levels locally (tint
            // bands, glare, spatter, noise), which the suites that measure keep.
            let plain = BeadOptions {
                heat_tint: 0.0,
                glare: false,
                edge_glare: false,
                spatter: 0,
                render: RenderOptions {
                    noise: 0.0,
                    ..look.options.render.clone()
                },
                ..look.options.clone()
            };
            let scene = BeadScene::generate(2, seed, look.angle_deg, &plain).unwrap();
            let [a, b] = scene.edge_midpoints_px(0).expect("both edges in view");
            let (w, h) = (scene.rig.width as f64, scene.rig.height as f64);
            for p in [a, b] {
                assert!(
                    (0.0..w).contains(&p[0]) && (0.0..h).contains(&p[1]),
                    "{p:?}"
                );
            }
            // Mean grey on the bead's centre line against just outside an edge, a few samples
            // along the bead; glare and tint move both, the sign stays.
            let image = &scene.frames[0].image;
            let grey = |p: [f64; 2]| -> f64 {
                let (u, v) = (p[0].round() as i32, p[1].round() as i32);
                if u < 0 || v < 0 || u >= image.cols() || v >= image.rows() {
                    return f64::NAN;
                }
                *image.at_2d::<u8>(v, u).unwrap() as f64
            };
            let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let out = [a[0] + (a[0] - mid[0]) * 0.6, a[1] + (a[1] - mid[1]) * 0.6];
            let (inside, outside) = (grey(mid), grey(out));
            if outside.is_nan() {
                continue;
            }
            checked += 1;
            let bright = look.family.starts_with("bright");
            assert_eq!(
                inside > outside,
                bright,
                "seed {seed} ({}): bead {inside}, plate {outside}",
                look.family
            );
        }
        assert!(
            checked >= 4,
            "only {checked} of 6 looks had the plate in view beside the bead"
        );
    }
}
