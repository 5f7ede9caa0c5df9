//! The scale and the matching against layouts with known truth, noise and outliers.

use super::*;

use crate::rng::Rng;

/// n marks in a ±55 mm square, at least `spacing` mm apart.
fn layout(rng: &mut Rng, n: usize, spacing: f64) -> Vec<[f64; 2]> {
    let mut marks: Vec<[f64; 2]> = Vec::new();
    while marks.len() < n {
        let p = [rng.range(-55.0, 55.0), rng.range(-55.0, 55.0)];
        if marks.iter().all(|q| dist(*q, p) >= spacing) {
            marks.push(p);
        }
    }
    marks
}

/// The truth: world = R(θ)·H·(p − t)/F, so p = F·H·R(−θ)·w + t, plus Gaussian noise.
struct Truth {
    f: f64,
    rotation_deg: f64,
    t_px: [f64; 2],
    handedness: Handedness,
}

impl Truth {
    fn pixel(&self, w: [f64; 2], rng: &mut Rng, sigma: f64) -> [f64; 2] {
        let r = Complex::from_polar(self.f, -self.rotation_deg.to_radians());
        let p = flip(r * Complex::new(w[0], w[1]), self.handedness);
        [
            p.re + self.t_px[0] + sigma * rng.normal(),
            p.im + self.t_px[1] + sigma * rng.normal(),
        ]
    }
    fn pixels(&self, world: &[[f64; 2]], rng: &mut Rng, sigma: f64) -> Vec<[f64; 2]> {
        world.iter().map(|w| self.pixel(*w, rng, sigma)).collect()
    }
    fn random(rng: &mut Rng) -> Self {
        // F around the test camera's 1347 px / 300 mm = 4.49 px/mm, marks kept in view.
        Truth {
            f: rng.range(4.0, 5.0),
            rotation_deg: rng.range(-40.0, 40.0),
            t_px: [rng.range(450.0, 830.0), rng.range(420.0, 600.0)],
            handedness: Handedness::ImageLike,
        }
    }
}

/// Relative errors of F_lsq and F_pairs, and F_lsq's error in units of its first-order
/// standard deviation σ_px / sqrt(Σ |p − p̄|²), for one noisy random layout.
fn one_noisy_fit(rng: &mut Rng) -> (f64, f64, f64) {
    let n = 6 + (rng.uniform() * 5.0) as usize;
    let world = layout(rng, n, 15.0);
    let truth = Truth::random(rng);
    let pixels = truth.pixels(&world, rng, 0.2);
    let fit = fit_scale(&pixels, &world).unwrap();
    assert!((fit.rotation_deg - truth.rotation_deg).abs() < 0.1);
    assert!(fit.rms_mm < 0.5 / truth.f, "rms {} mm", fit.rms_mm);
    assert!(fit.f_spread.min <= fit.f_px_per_mm_pairs);
    assert!(fit.f_spread.max >= fit.f_px_per_mm_pairs);
    let lsq = fit.f_lsq / truth.f - 1.0;
    let pairs = fit.f_px_per_mm_pairs / truth.f - 1.0;
    let c = pixels
        .iter()
        .fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
    let c = [c[0] / n as f64, c[1] / n as f64];
    let sxx: f64 = pixels.iter().map(|p| dist(*p, c).powi(2)).sum();
    (lsq, pairs, lsq.abs() / (0.2 / sxx.sqrt()))
}

#[test]
fn recovers_scale_and_rotation_from_noisy_random_layouts() {
    // 200 layouts of 6–10 marks in ±55 mm at F = 4–5 px/mm (±250 px), 0.2 px noise.
    let mut rng = Rng::new(0x5EED_0001);
    let runs: Vec<(f64, f64, f64)> = (0..200).map(|_| one_noisy_fit(&mut rng)).collect();
    let rms = |f: fn(&(f64, f64, f64)) -> f64| {
        (runs.iter().map(|r| f(r).powi(2)).sum::<f64>() / runs.len() as f64).sqrt()
    };
    let max = |f: fn(&(f64, f64, f64)) -> f64| runs.iter().map(f).fold(0.0, f64::max);
    let within = runs.iter().filter(|r| r.0.abs() < 1e-3).count();
    println!(
        "200 layouts, 0.2 px noise: F_lsq rms {:.4} % max {:.4} % ({within}/200 within \
         0.1 %, worst {:.2} σ); F_pairs (eq. 13) rms {:.4} % max {:.4} %",
        100.0 * rms(|r| r.0),
        100.0 * max(|r| r.0.abs()),
        max(|r| r.2),
        100.0 * rms(|r| r.1),
        100.0 * max(|r| r.1.abs()),
    );
    assert!(max(|r| r.2) < 4.5, "an error beyond 4.5 σ");
    assert!(rms(|r| r.0) < 5e-4 && rms(|r| r.1) < 6e-4);
    assert!(within >= 190, "F_lsq within 0.1 % in only {within} of 200");
}

#[test]
fn noise_free_fit_is_exact_and_maps_both_ways() {
    let mut rng = Rng::new(7);
    let world = [[5.0, -3.0], [40.0, 5.0], [-30.0, 20.0], [10.0, -35.0]];
    let truth = Truth {
        f: 4.49,
        rotation_deg: 12.5,
        t_px: [640.0, 512.0],
        handedness: Handedness::ImageLike,
    };
    let pixels = truth.pixels(&world, &mut rng, 0.0);
    let fit = fit_scale(&pixels, &world).unwrap();
    assert!((fit.f_lsq - 4.49).abs() < 1e-12);
    assert!((fit.f_px_per_mm_pairs - 4.49).abs() < 1e-12);
    assert!(fit.f_spread.std < 1e-12);
    assert!((fit.rotation_deg - 12.5).abs() < 1e-9);
    assert!(fit.rms_mm < 1e-12);
    assert!(dist(fit.mark0_px, pixels[0]) < 1e-9);
    let back = fit.pixel_to_world(fit.world_to_pixel([17.0, -4.0]));
    assert!(dist(back, [17.0, -4.0]) < 1e-12);
}

#[test]
fn mirrored_frames_need_the_mirrored_fit() {
    let mut rng = Rng::new(11);
    let world = layout(&mut rng, 6, 15.0);
    let truth = Truth {
        f: 4.0,
        rotation_deg: -7.0,
        t_px: [600.0, 500.0],
        handedness: Handedness::Mirrored,
    };
    let pixels = truth.pixels(&world, &mut rng, 0.0);
    let good = fit_scale_with(&pixels, &world, Handedness::Mirrored).unwrap();
    let bad = fit_scale(&pixels, &world).unwrap();
    assert!(good.rms_mm < 1e-9 && (good.rotation_deg + 7.0).abs() < 1e-9);
    assert!(bad.rms_mm > 1.0, "wrong handedness rms {}", bad.rms_mm);
}

#[test]
fn two_marks_are_enough() {
    let fit = fit_scale(
        &[[100.0, 100.0], [140.0, 130.0]],
        &[[0.0, 0.0], [10.0, 0.0]],
    )
    .unwrap();
    assert!((fit.f_lsq - 5.0).abs() < 1e-12 && (fit.f_px_per_mm_pairs - 5.0).abs() < 1e-12);
    assert_eq!(fit.f_spread.std, 0.0);
}

#[test]
fn distances_give_the_same_scale_as_positions() {
    let mut rng = Rng::new(3);
    let world = layout(&mut rng, 5, 15.0);
    let pixels = Truth::random(&mut rng).pixels(&world, &mut rng, 0.2);
    let mut pairs = Vec::new();
    for m in 0..5 {
        for n in m + 1..5 {
            pairs.push((m, n, dist(world[m], world[n])));
        }
    }
    let by_pairs = fit_scale_from_distances(&pixels, &pairs).unwrap();
    let fit = fit_scale(&pixels, &world).unwrap();
    assert_eq!(by_pairs.pairs, 10);
    assert!((by_pairs.f_px_per_mm - fit.f_px_per_mm_pairs).abs() < 1e-12);
    assert_eq!(by_pairs.spread, fit.f_spread);
}

#[test]
fn fit_refusals() {
    let p = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]];
    let w = [[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]];
    use ScaleError as E;
    let cases: Vec<(Result<ScaleFit, ScaleError>, ScaleError)> = vec![
        (
            fit_scale(&p[..2], &w),
            E::CountMismatch {
                pixels: 2,
                world: 3,
            },
        ),
        (
            fit_scale(&p[..1], &w[..1]),
            E::TooFewMarks { got: 1, need: 2 },
        ),
        (
            fit_scale(&[[0.0, f64::NAN], p[1]], &w[..2]),
            E::NonFinite {
                what: "pixel",
                index: 0,
            },
        ),
        (
            fit_scale(&p, &[w[0], w[1], [f64::INFINITY, 0.0]]),
            E::NonFinite {
                what: "world",
                index: 2,
            },
        ),
        (
            fit_scale(&p, &[w[0], w[1], w[1]]),
            E::CoincidentWorld { a: 1, b: 2 },
        ),
        (
            fit_scale(&[p[0], p[0], p[2]], &w),
            E::CoincidentPixels { a: 0, b: 1 },
        ),
    ];
    for (got, want) in cases {
        assert_eq!(got.unwrap_err(), want);
        assert!(!want.to_string().is_empty());
    }
    let d = |pairs: &[(usize, usize, f64)]| fit_scale_from_distances(&p, pairs).unwrap_err();
    assert_eq!(d(&[]), E::NoPairs);
    assert_eq!(
        d(&[(0, 3, 1.0)]),
        E::BadPair {
            pair: 0,
            a: 0,
            b: 3
        }
    );
    assert_eq!(
        d(&[(0, 1, 1.0), (2, 2, 1.0)]),
        E::BadPair {
            pair: 1,
            a: 2,
            b: 2
        }
    );
    assert_eq!(
        d(&[(0, 1, 0.0)]),
        E::BadDistance {
            pair: 0,
            value: 0.0
        }
    );
    assert!(matches!(d(&[(0, 1, f64::NAN)]), E::BadDistance { .. }));
    let same = fit_scale_from_distances(&[[1.0, 1.0], [1.0, 1.0]], &[(0, 1, 2.0)]);
    assert_eq!(same.unwrap_err(), E::CoincidentPixels { a: 0, b: 1 });
}

/// Shuffles `pixels`, returning the shuffled list and where each original went.
fn shuffle(rng: &mut Rng, pixels: &[[f64; 2]]) -> (Vec<[f64; 2]>, Vec<usize>) {
    let mut order: Vec<usize> = (0..pixels.len()).collect();
    for i in (1..order.len()).rev() {
        let j = (rng.uniform() * (i + 1) as f64) as usize;
        order.swap(i, j.min(i));
    }
    let shuffled = order.iter().map(|&k| pixels[k]).collect();
    let mut place = vec![0; pixels.len()];
    for (slot, &k) in order.iter().enumerate() {
        place[k] = slot;
    }
    (shuffled, place)
}

#[test]
fn matches_shuffled_noisy_marks_among_extra_blobs() {
    let mut rng = Rng::new(0xB10B);
    let sigma_px = 0.2;
    let (mut worst, mut worst_z) = (0.0f64, 0.0f64);
    for _ in 0..25 {
        let n = 6 + (rng.uniform() * 5.0) as usize;
        let world = layout(&mut rng, n, 15.0);
        let truth = Truth::random(&mut rng);
        let mut pixels = truth.pixels(&world, &mut rng, sigma_px);
        for _ in 0..3 {
            pixels.push([rng.range(0.0, 1280.0), rng.range(0.0, 1024.0)]);
        }
        let (detected, place) = shuffle(&mut rng, &pixels);
        let found = match_marks(&detected, &world, 0.25).unwrap();
        assert_eq!(found, place[..n].to_vec());
        let ordered: Vec<[f64; 2]> = found.iter().map(|&k| detected[k]).collect();
        let fit = fit_scale(&ordered, &world).unwrap();
        // A similarity's scale from n points with noise σ per coordinate has a relative
        // standard error of σ / sqrt(Σ |p − p̄|²): the error is judged in those units.
        let centre = ordered
            .iter()
            .fold([0.0, 0.0], |c, p| [c[0] + p[0], c[1] + p[1]]);
        let centre = [centre[0] / n as f64, centre[1] / n as f64];
        let spread: f64 = ordered
            .iter()
            .map(|p| (p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2))
            .sum();
        let error = (fit.f_lsq / truth.f - 1.0).abs();
        worst = worst.max(error);
        worst_z = worst_z.max(error / (sigma_px / spread.sqrt()));
    }
    println!(
        "matched 25 layouts with 3 extra blobs; worst F_lsq {:.4} %, {worst_z:.2} standard errors",
        100.0 * worst
    );
    assert!(worst_z < 4.0 && worst < 2e-3, "{worst} {worst_z}");
}

#[test]
fn a_missing_mark_is_named() {
    let mut rng = Rng::new(21);
    let world = layout(&mut rng, 6, 15.0);
    let truth = Truth::random(&mut rng);
    let pixels = truth.pixels(&world, &mut rng, 0.2);
    for missing in 0..6 {
        let mut detected = pixels.clone();
        detected.remove(missing);
        detected.push([10.0, 10.0]);
        let err = match_marks(&detected, &world, 0.25).unwrap_err();
        assert_eq!(
            err,
            MatchError::Unmatched {
                marks: vec![missing],
                matched: 5
            },
            "{err}"
        );
    }
}

#[test]
fn a_different_layout_is_refused() {
    let mut rng = Rng::new(99);
    let world = layout(&mut rng, 6, 15.0);
    let other = layout(&mut rng, 6, 15.0);
    let detected = Truth::random(&mut rng).pixels(&other, &mut rng, 0.2);
    let err = match_marks(&detected, &world, 0.2).unwrap_err();
    println!("different layout: {err}");
    assert!(matches!(err, MatchError::Unmatched { .. }));
}

fn square_case(rotation_deg: f64, symmetry: Symmetry) -> Result<Vec<usize>, MatchError> {
    let world = [[0.0, 0.0], [30.0, 0.0], [30.0, 30.0], [0.0, 30.0]];
    let truth = Truth {
        f: 4.5,
        rotation_deg,
        t_px: [640.0, 512.0],
        handedness: Handedness::ImageLike,
    };
    let detected = truth.pixels(&world, &mut Rng::new(5), 0.2);
    let options = MatchOptions {
        symmetry,
        ..MatchOptions::new(0.25)
    };
    match_marks_with(&detected, &world, &options)
}

#[test]
fn a_square_resolves_to_the_smallest_rotation_or_refuses() {
    for r in [0.0, 10.0, -25.0, 34.0] {
        assert_eq!(
            square_case(r, Symmetry::SmallestRotation).unwrap(),
            vec![0, 1, 2, 3]
        );
    }
    for r in [44.0, -46.0, 136.0] {
        let err = square_case(r, Symmetry::SmallestRotation).unwrap_err();
        assert!(matches!(err, MatchError::Symmetric { .. }), "{r}: {err}");
    }
    // The documented limit: a square camera roll of 60° is read as −30°, one mark round.
    assert_eq!(
        square_case(60.0, Symmetry::SmallestRotation).unwrap(),
        vec![1, 2, 3, 0]
    );
    let strict = square_case(10.0, Symmetry::Refuse).unwrap_err();
    println!("strict square: {strict}");
    let MatchError::Symmetric { rotations_deg } = strict else {
        panic!("not refused as symmetric: {strict}");
    };
    assert_eq!(rotations_deg.len(), 4);
}

#[test]
fn a_rectangle_has_two_solutions_and_keeps_the_smaller_rotation() {
    let world = [[0.0, 0.0], [50.0, 0.0], [50.0, 20.0], [0.0, 20.0]];
    let truth = Truth {
        f: 4.5,
        rotation_deg: 75.0,
        t_px: [640.0, 512.0],
        handedness: Handedness::ImageLike,
    };
    let detected = truth.pixels(&world, &mut Rng::new(8), 0.2);
    assert_eq!(
        match_marks(&detected, &world, 0.25).unwrap(),
        vec![0, 1, 2, 3]
    );
}

#[test]
fn two_marks_among_extra_blobs_are_ambiguous() {
    let world = [[0.0, 0.0], [20.0, 0.0]];
    let detected = [[600.0, 500.0], [690.0, 500.0], [300.0, 200.0]];
    let err = match_marks(&detected, &world, 0.25).unwrap_err();
    assert!(matches!(err, MatchError::AmbiguousBlobs { .. }), "{err}");
    // Alone, the two marks resolve by the smallest rotation.
    assert_eq!(
        match_marks(&detected[..2], &world, 0.25).unwrap(),
        vec![0, 1]
    );
}

#[test]
fn the_largest_inputs_finish_with_an_answer() {
    // The most marks against the most unrelated blobs: the worst case for the search.
    let mut rng = Rng::new(77);
    let world = layout(&mut rng, MAX_MARKS, 10.0);
    let blobs: Vec<[f64; 2]> = (0..MAX_DETECTIONS)
        .map(|_| [rng.range(0.0, 1280.0), rng.range(0.0, 1024.0)])
        .collect();
    let err = match_marks(&blobs, &world, 0.2).unwrap_err();
    assert!(matches!(err, MatchError::Unmatched { .. }));
    // And the same marks, all found, among no extra blobs.
    let pixels = Truth::random(&mut rng).pixels(&world, &mut rng, 0.1);
    assert_eq!(
        match_marks(&pixels, &world, 0.2).unwrap(),
        (0..MAX_MARKS).collect::<Vec<_>>()
    );
}

#[test]
fn odd_inputs_give_errors_not_panics() {
    let odd = [
        0.0,
        -0.0,
        1e-300,
        -1e300,
        1e300,
        f64::MAX,
        f64::MIN_POSITIVE,
        3.0,
    ];
    let mut rng = Rng::new(4242);
    let pick = |rng: &mut Rng| odd[(rng.uniform() * odd.len() as f64) as usize % odd.len()];
    for _ in 0..300 {
        let n = (rng.uniform() * 5.0) as usize;
        let p: Vec<[f64; 2]> = (0..n).map(|_| [pick(&mut rng), pick(&mut rng)]).collect();
        let w: Vec<[f64; 2]> = (0..n).map(|_| [pick(&mut rng), pick(&mut rng)]).collect();
        let _ = fit_scale(&p, &w);
        let _ = fit_scale_with(&p, &w, Handedness::Mirrored);
        let _ = match_marks(&p, &w, 0.25);
        let _ = fit_scale_from_distances(&p, &[(0, 1, pick(&mut rng))]);
    }
}

#[test]
fn match_refusals() {
    let w = [[0.0, 0.0], [10.0, 0.0], [0.0, 20.0]];
    let d = [[0.0, 0.0], [50.0, 0.0], [0.0, 100.0]];
    use MatchError as E;
    assert_eq!(
        match_marks(&d, &w[..1], 0.2),
        Err(E::TooFewMarks { got: 1 })
    );
    for t in [0.0, -0.1, 0.5, 0.7, f64::NAN] {
        assert!(matches!(
            match_marks(&d, &w, t),
            Err(E::BadTolerance { .. })
        ));
    }
    assert_eq!(
        match_marks(&[d[0], [f64::NAN, 1.0]], &w, 0.2),
        Err(E::NonFinite {
            what: "detected",
            index: 1
        })
    );
    assert_eq!(
        match_marks(&d, &[w[0], w[1], w[0]], 0.2),
        Err(E::CoincidentWorld { a: 0, b: 2 })
    );
    let many = vec![[1.0, 2.0]; MAX_DETECTIONS + 1];
    assert!(matches!(
        match_marks(&many, &w, 0.2),
        Err(E::TooMany { .. })
    ));
    assert_eq!(
        match_marks(&d[..1], &w, 0.2),
        Err(E::Unmatched {
            marks: vec![0, 1, 2],
            matched: 0
        })
    );
    assert_eq!(match_marks(&d, &w, 0.2), Ok(vec![0, 1, 2]));
}

#[test]
fn distances_alone_identify_the_origin_mark_of_an_asymmetric_layout() {
    let world = [[0.0, 0.0], [30.0, 0.0], [0.0, 20.0], [12.0, 27.0]];
    let pairs: Vec<(usize, usize, f64)> = (0..4)
        .flat_map(|a| (a + 1..4).map(move |b| (a, b)))
        .map(|(a, b)| (a, b, dist(world[a], world[b])))
        .collect();
    // Seen at 4.5 px/mm, rotated 20°, shifted, shuffled, with 0.1 px of noise.
    let (c, s) = (20f64.to_radians().cos(), 20f64.to_radians().sin());
    let shuffle = [2, 0, 3, 1];
    let noise = [[0.05, -0.1], [-0.08, 0.02], [0.1, 0.07], [-0.03, -0.06]];
    let mut px = [[0.0; 2]; 4];
    for (m, &slot) in shuffle.iter().enumerate() {
        let w = world[m];
        px[slot] = [
            300.0 + 4.5 * (c * w[0] - s * w[1]) + noise[m][0],
            200.0 + 4.5 * (s * w[0] + c * w[1]) + noise[m][1],
        ];
    }
    let order = match_by_distances(&px, &pairs).unwrap();
    assert_eq!(order, shuffle.to_vec());
    let matched: Vec<[f64; 2]> = order.iter().map(|&i| px[i]).collect();
    let f = fit_scale_from_distances(&matched, &pairs).unwrap();
    assert!((f.f_px_per_mm / 4.5 - 1.0).abs() < 0.002, "{f:?}");
    // A square cannot tell its corners apart; a blob too many is refused.
    let sq = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]];
    let sq_pairs: Vec<(usize, usize, f64)> = (0..4)
        .flat_map(|a| (a + 1..4).map(move |b| (a, b)))
        .map(|(a, b)| (a, b, dist(sq[a], sq[b])))
        .collect();
    let sq_px: Vec<[f64; 2]> = sq.iter().map(|w| [w[0] * 3.0, w[1] * 3.0]).collect();
    assert!(matches!(
        match_by_distances(&sq_px, &sq_pairs),
        Err(MatchError::AmbiguousBlobs { .. })
    ));
    let mut extra = px.to_vec();
    extra.push([10.0, 10.0]);
    assert!(match_by_distances(&extra, &pairs).is_err());
}
