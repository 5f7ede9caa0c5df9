//! Owns the teaching scale F (laser-ranging paper eqs. 3, 12, 13) and blob ↔ mark matching.
//! Pure maths on centroids: no OpenCV, no I/O, no images (the vision layer finds the blobs).

// Eq. 13 as reconstructed: over the n(n−1)/2 pairs m < n of marks,
// F = (2 / (n(n−1))) · Σ L_mn / D_mn, with L_mn the pixel distance between the centroids of
// marks m and n (eq. 12) and D_mn their real distance on the face in mm (eq. 3). F is in px/mm.
//
// Notes on the paper's text:
// - Eqs. 3 and 12 are printed identically, `d_mn = distance(P_m, P_n)`; eq. 3 is the real
//   distance on the face (called D_MN in eq. 13) and eq. 12 the pixel distance (L_MN in
//   eq. 13, which also reuses L, the laser range of step [1]).
// - Eq. 13's summation limits come out as `N=1, M=1` and N is both the number of marks and an
//   index; the factor N(N−1)/2 is the number of pairs, so eq. 13 is the mean over pairs.
// - The mean over pairs weights short, noisy pairs like long ones. [`ScaleFit::f_lsq`], a
//   least-squares similarity, is the better estimate; both are reported.
//
// Image convention: pixels (u, v) with u to the right and v down. [`Handedness::ImageLike`]
// means world x runs along u and world y along v when the rotation is zero, which is what
// eq. 19 assumes (both signs +).

use std::fmt;

mod distances;
mod layout;
mod plane;
#[cfg(test)]
mod tests;

pub use distances::{match_by_distances, MAX_DISTANCE_MARKS, MAX_DISTANCE_SPREAD};
pub use layout::{
    match_marks, match_marks_with, MatchError, MatchOptions, Symmetry, AMBIGUITY_MARGIN_DEG,
    MAX_DETECTIONS, MAX_MARKS,
};

use nalgebra::Complex;
use plane::{
    coincident, complex, dist, finite2, fit_similarity, flip, mean, rms, spread, to_array,
    Similarity,
};

/// How the world (face) frame of the marks sits against the image axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Handedness {
    /// World y runs along image v (down) at zero rotation: eq. 19's convention.
    #[default]
    ImageLike,
    /// World y runs against image v (a y-up face frame seen from the front).
    Mirrored,
}

/// Standard deviation (over n − 1), minimum and maximum of a set of values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scatter {
    /// Sample standard deviation (divisor n − 1; 0 for a single value), in the values' unit
    /// (px/mm for the pair ratios of eq. 13).
    pub std: f64,
    /// Smallest value (+∞ for an empty set).
    pub min: f64,
    /// Largest value (−∞ for an empty set).
    pub max: f64,
}

/// The teaching fit: eq. 13 and a least-squares similarity pixel → world mm.
///
/// The similarity is world = R(θ)·H·p / F_lsq + t, with p = (u, v), H the identity or
/// diag(1, −1) by [`Handedness`], R(θ) the rotation by `rotation_deg` and t `translation_mm`.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaleFit {
    /// Eq. 13: mean over all pairs of pixel distance / mm distance, px/mm.
    pub f_px_per_mm_pairs: f64,
    /// Scatter of the per-pair ratios behind `f_px_per_mm_pairs`.
    pub f_spread: Scatter,
    /// Scale of the least-squares similarity, px/mm.
    pub f_lsq: f64,
    /// Rotation θ of the similarity, degrees in (−180, 180].
    pub rotation_deg: f64,
    /// Translation t of the similarity, mm.
    pub translation_mm: [f64; 2],
    /// The handedness the similarity was fitted with.
    pub handedness: Handedness,
    /// Per mark, distance between its world position and its mapped pixel, mm.
    pub residuals_mm: Vec<f64>,
    /// Root mean square of `residuals_mm`.
    pub rms_mm: f64,
    /// Pixel of mark 0 as predicted by the similarity (noise averaged over all marks).
    pub mark0_px: [f64; 2],
}

impl ScaleFit {
    /// Maps a pixel to world mm with the fitted similarity.
    pub fn pixel_to_world(&self, p: [f64; 2]) -> [f64; 2] {
        to_array(self.similarity().apply(complex(p, self.handedness)))
    }

    /// Maps world mm to a pixel with the inverse of the fitted similarity.
    pub fn world_to_pixel(&self, w: [f64; 2]) -> [f64; 2] {
        let sim = self.similarity();
        let h = (Complex::new(w[0], w[1]) - sim.b) / sim.a;
        to_array(flip(h, self.handedness))
    }

    fn similarity(&self) -> Similarity {
        Similarity {
            a: Complex::from_polar(1.0 / self.f_lsq, self.rotation_deg.to_radians()),
            b: Complex::new(self.translation_mm[0], self.translation_mm[1]),
        }
    }
}

/// F from pixel positions and given real pair distances: eq. 13 over the listed pairs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairScale {
    /// Mean over the pairs of pixel distance / mm distance, px/mm.
    pub f_px_per_mm: f64,
    /// Scatter of the per-pair ratios.
    pub spread: Scatter,
    /// Number of pairs used.
    pub pairs: usize,
}

/// Why a scale cannot be fitted.
#[derive(Debug, Clone, PartialEq)]
pub enum ScaleError {
    /// Fewer marks than the fit needs.
    TooFewMarks {
        /// Marks given.
        got: usize,
        /// Least number of marks the fit accepts (2).
        need: usize,
    },
    /// Pixel and world lists differ in length.
    CountMismatch {
        /// Length of the pixel list.
        pixels: usize,
        /// Length of the world (mm) list.
        world: usize,
    },
    /// A coordinate is NaN or infinite; `what` is "pixel" or "world".
    NonFinite {
        /// Which list: `pixel` or `world`.
        what: &'static str,
        /// Index of the offending mark in that list.
        index: usize,
    },
    /// Two marks share one world position.
    CoincidentWorld {
        /// Index of the first of the two marks (closer than 1e-6 mm).
        a: usize,
        /// Index of the second mark.
        b: usize,
    },
    /// Two marks share one pixel.
    CoincidentPixels {
        /// Index of one of the two marks (closer than 1e-6 px) in the pixel list.
        a: usize,
        /// Index of the other mark in the pixel list.
        b: usize,
    },
    /// No pairs were given.
    NoPairs,
    /// Pair `pair` names a mark that does not exist, or the same mark twice.
    BadPair {
        /// Position of the pair in the list given.
        pair: usize,
        /// First mark index the pair names (an index into the pixel list).
        a: usize,
        /// Second mark index the pair names.
        b: usize,
    },
    /// Pair `pair` has a distance that is not finite and positive.
    BadDistance {
        /// Position of the pair in the list given.
        pair: usize,
        /// The real distance D_mn given for it, mm.
        value: f64,
    },
    /// The similarity fit broke down numerically (coordinates far too large).
    Degenerate,
}

impl fmt::Display for ScaleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewMarks { got, need } => {
                write!(f, "the scale needs at least {need} marks, got {got}")
            }
            Self::CountMismatch { pixels, world } => write!(
                f,
                "{pixels} pixel positions but {world} world positions: one per mark is needed"
            ),
            Self::NonFinite { what, index } => {
                write!(f, "{what} position of mark {index} is not finite")
            }
            Self::CoincidentWorld { a, b } => {
                write!(f, "marks {a} and {b} have the same world position")
            }
            Self::CoincidentPixels { a, b } => {
                write!(f, "marks {a} and {b} were detected at the same pixel")
            }
            Self::NoPairs => write!(f, "no mark pairs were given"),
            Self::BadPair { pair, a, b } => write!(
                f,
                "pair {pair} ({a}, {b}) must name two different marks that were detected"
            ),
            Self::BadDistance { pair, value } => write!(
                f,
                "pair {pair} has distance {value} mm; it must be finite and positive"
            ),
            Self::Degenerate => write!(f, "the similarity fit is numerically degenerate"),
        }
    }
}

impl std::error::Error for ScaleError {}

/// Two points closer than this (px or mm) count as one.
pub(super) const COINCIDENT: f64 = 1e-6;

/// Eq. 13 and the similarity fit, world y along image v ([`Handedness::ImageLike`]).
pub fn fit_scale(pixels: &[[f64; 2]], world_mm: &[[f64; 2]]) -> Result<ScaleFit, ScaleError> {
    fit_scale_with(pixels, world_mm, Handedness::ImageLike)
}

/// Eq. 13 and the similarity fit with an explicit handedness. Needs ≥ 2 marks, in the same
/// order in both lists; with exactly 2 the similarity is exact and the residuals are zero.
pub fn fit_scale_with(
    pixels: &[[f64; 2]],
    world_mm: &[[f64; 2]],
    handedness: Handedness,
) -> Result<ScaleFit, ScaleError> {
    validate_marks(pixels, world_mm)?;
    let ratios = pair_ratios(pixels, world_mm);
    let src: Vec<_> = pixels.iter().map(|p| complex(*p, handedness)).collect();
    let dst: Vec<_> = world_mm.iter().map(|w| Complex::new(w[0], w[1])).collect();
    let sim = fit_similarity(&src, &dst).ok_or(ScaleError::Degenerate)?;
    let residuals_mm: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(s, d)| (sim.apply(*s) - d).norm())
        .collect();
    let mark0 = flip((dst[0] - sim.b) / sim.a, handedness);
    Ok(ScaleFit {
        f_px_per_mm_pairs: mean(&ratios),
        f_spread: spread(&ratios),
        f_lsq: 1.0 / sim.a.norm(),
        rotation_deg: sim.a.arg().to_degrees(),
        translation_mm: to_array(sim.b),
        handedness,
        rms_mm: rms(&residuals_mm),
        residuals_mm,
        mark0_px: to_array(mark0),
    })
}

/// Eq. 13 over given pairs `(m, n, D_mn in mm)` of detected marks, for layouts known only by
/// their spacings. Each listed pair counts once, as given.
pub fn fit_scale_from_distances(
    pixels: &[[f64; 2]],
    pairs: &[(usize, usize, f64)],
) -> Result<PairScale, ScaleError> {
    if let Some(index) = pixels.iter().position(|p| !finite2(*p)) {
        return Err(ScaleError::NonFinite {
            what: "pixel",
            index,
        });
    }
    if pairs.is_empty() {
        return Err(ScaleError::NoPairs);
    }
    let mut ratios = Vec::with_capacity(pairs.len());
    for (pair, &(a, b, mm)) in pairs.iter().enumerate() {
        if a == b || a >= pixels.len() || b >= pixels.len() {
            return Err(ScaleError::BadPair { pair, a, b });
        }
        if !(mm.is_finite() && mm > 0.0) {
            return Err(ScaleError::BadDistance { pair, value: mm });
        }
        let px = dist(pixels[a], pixels[b]);
        if px < COINCIDENT {
            return Err(ScaleError::CoincidentPixels { a, b });
        }
        ratios.push(px / mm);
    }
    Ok(PairScale {
        f_px_per_mm: mean(&ratios),
        spread: spread(&ratios),
        pairs: ratios.len(),
    })
}

pub(super) fn validate_marks(pixels: &[[f64; 2]], world_mm: &[[f64; 2]]) -> Result<(), ScaleError> {
    if pixels.len() != world_mm.len() {
        return Err(ScaleError::CountMismatch {
            pixels: pixels.len(),
            world: world_mm.len(),
        });
    }
    if pixels.len() < 2 {
        return Err(ScaleError::TooFewMarks {
            got: pixels.len(),
            need: 2,
        });
    }
    for (what, list) in [("pixel", pixels), ("world", world_mm)] {
        if let Some(index) = list.iter().position(|p| !finite2(*p)) {
            return Err(ScaleError::NonFinite { what, index });
        }
    }
    if let Some((a, b)) = coincident(world_mm) {
        return Err(ScaleError::CoincidentWorld { a, b });
    }
    if let Some((a, b)) = coincident(pixels) {
        return Err(ScaleError::CoincidentPixels { a, b });
    }
    Ok(())
}

/// L_mn / D_mn for all pairs m < n (eqs. 3, 12); inputs already validated.
pub(super) fn pair_ratios(pixels: &[[f64; 2]], world_mm: &[[f64; 2]]) -> Vec<f64> {
    let mut ratios = Vec::new();
    for m in 0..pixels.len() {
        for n in m + 1..pixels.len() {
            ratios.push(dist(pixels[m], pixels[n]) / dist(world_mm[m], world_mm[n]));
        }
    }
    ratios
}
