//! The plane maths the scale and the matching share: 2-D points as complex numbers, a
//! similarity w = a·z + b fitted to point pairs, distances, and small statistics.

use nalgebra::Complex;

use super::{Handedness, Scatter, COINCIDENT};

#[derive(Debug, Clone, Copy)]
pub(super) struct Similarity {
    pub(super) a: Complex<f64>,
    pub(super) b: Complex<f64>,
}

impl Similarity {
    pub(super) fn apply(&self, z: Complex<f64>) -> Complex<f64> {
        self.a * z + self.b
    }
}

/// Least squares min Σ |a·s + b − d|²: a = Σ (d − d̄)·conj(s − s̄) / Σ |s − s̄|².
pub(super) fn fit_similarity(src: &[Complex<f64>], dst: &[Complex<f64>]) -> Option<Similarity> {
    if src.len() < 2 || src.len() != dst.len() {
        return None;
    }
    let n = src.len() as f64;
    let ms = src.iter().sum::<Complex<f64>>() / n;
    let md = dst.iter().sum::<Complex<f64>>() / n;
    let (mut num, mut den) = (Complex::new(0.0, 0.0), 0.0);
    for (s, d) in src.iter().zip(dst) {
        num += (d - md) * (s - ms).conj();
        den += (s - ms).norm_sqr();
    }
    let a = num / den;
    let ok =
        den > COINCIDENT * COINCIDENT && a.norm() > 0.0 && a.re.is_finite() && a.im.is_finite();
    ok.then(|| Similarity { a, b: md - a * ms })
}

pub(super) fn complex(p: [f64; 2], handedness: Handedness) -> Complex<f64> {
    flip(Complex::new(p[0], p[1]), handedness)
}

/// Applies H (its own inverse): identity or v → −v.
pub(super) fn flip(z: Complex<f64>, handedness: Handedness) -> Complex<f64> {
    match handedness {
        Handedness::ImageLike => z,
        Handedness::Mirrored => z.conj(),
    }
}

pub(super) fn to_array(z: Complex<f64>) -> [f64; 2] {
    [z.re, z.im]
}

pub(super) fn matched(assign: &[Option<usize>]) -> usize {
    assign.iter().flatten().count()
}

pub(super) fn finite2(p: [f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

pub(super) fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    (p[0] - q[0]).hypot(p[1] - q[1])
}

pub(super) fn coincident(points: &[[f64; 2]]) -> Option<(usize, usize)> {
    (0..points.len())
        .flat_map(|a| (a + 1..points.len()).map(move |b| (a, b)))
        .find(|&(a, b)| dist(points[a], points[b]) < COINCIDENT)
}

pub(super) fn min_distance(points: &[[f64; 2]]) -> f64 {
    let mut best = f64::INFINITY;
    for a in 0..points.len() {
        for b in a + 1..points.len() {
            best = best.min(dist(points[a], points[b]));
        }
    }
    best
}

pub(super) fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

pub(super) fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

pub(super) fn spread(v: &[f64]) -> Scatter {
    let m = mean(v);
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64;
    Scatter {
        std: var.sqrt(),
        min: v.iter().copied().fold(f64::INFINITY, f64::min),
        max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}
