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

use nalgebra::Complex;
use std::collections::BTreeSet;
use std::fmt;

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
pub struct Spread {
    pub std: f64,
    pub min: f64,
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
    /// Spread of the per-pair ratios behind `f_px_per_mm_pairs`.
    pub f_spread: Spread,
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
    /// Spread of the per-pair ratios.
    pub spread: Spread,
    /// Number of pairs used.
    pub pairs: usize,
}

/// Why a scale cannot be fitted.
#[derive(Debug, Clone, PartialEq)]
pub enum ScaleError {
    /// Fewer marks than the fit needs.
    TooFewMarks { got: usize, need: usize },
    /// Pixel and world lists differ in length.
    CountMismatch { pixels: usize, world: usize },
    /// A coordinate is NaN or infinite; `what` is "pixel" or "world".
    NonFinite { what: &'static str, index: usize },
    /// Two marks share one world position.
    CoincidentWorld { a: usize, b: usize },
    /// Two marks share one pixel.
    CoincidentPixels { a: usize, b: usize },
    /// No pairs were given.
    NoPairs,
    /// Pair `pair` names a mark that does not exist, or the same mark twice.
    BadPair { pair: usize, a: usize, b: usize },
    /// Pair `pair` has a distance that is not finite and positive.
    BadDistance { pair: usize, value: f64 },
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
const COINCIDENT: f64 = 1e-6;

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

fn validate_marks(pixels: &[[f64; 2]], world_mm: &[[f64; 2]]) -> Result<(), ScaleError> {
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
fn pair_ratios(pixels: &[[f64; 2]], world_mm: &[[f64; 2]]) -> Vec<f64> {
    let mut ratios = Vec::new();
    for m in 0..pixels.len() {
        for n in m + 1..pixels.len() {
            ratios.push(dist(pixels[m], pixels[n]) / dist(world_mm[m], world_mm[n]));
        }
    }
    ratios
}

// ---------------------------------------------------------------------------------------------
// Matching detected blobs to marks.

/// Largest number of detected blobs [`match_marks`] accepts (its cost grows as the cube of the
/// detections times the marks).
pub const MAX_DETECTIONS: usize = 50;
/// Largest number of marks [`match_marks`] accepts.
pub const MAX_MARKS: usize = 20;
/// How many anchor pairs of marks are tried when the first does not match every mark.
const ANCHOR_PAIRS: usize = 8;
/// Equally good placements kept for refinement; more than a few means the answer is ambiguous.
const MAX_TIES: usize = 1024;
/// A symmetric layout is resolved only when the smallest |rotation| beats the next by this.
pub const AMBIGUITY_MARGIN_DEG: f64 = 10.0;

/// What to do when the layout's symmetry lets several assignments fit equally well.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Symmetry {
    /// Take the assignment with the smallest |rotation| (the camera is mounted roughly square to
    /// the face: for a square layout this needs |rotation| < 45° − margin, for a rectangle
    /// < 90° − margin); refuse if the next one is within [`AMBIGUITY_MARGIN_DEG`].
    #[default]
    SmallestRotation,
    /// Refuse every symmetric layout.
    Refuse,
}

/// Options for [`match_marks_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchOptions {
    /// Matching radius as a fraction of the smallest distance between two marks, in (0, 0.5).
    pub tolerance: f64,
    /// How the world frame sits against the image; a mirrored match is never tried otherwise.
    pub handedness: Handedness,
    pub symmetry: Symmetry,
}

impl MatchOptions {
    /// Image-like handedness, symmetric layouts resolved by the smallest rotation.
    pub fn new(tolerance: f64) -> Self {
        Self {
            tolerance,
            handedness: Handedness::ImageLike,
            symmetry: Symmetry::SmallestRotation,
        }
    }
}

/// Why detected blobs cannot be matched to the marks.
#[derive(Debug, Clone, PartialEq)]
pub enum MatchError {
    /// Fewer than 2 world marks.
    TooFewMarks { got: usize },
    /// A coordinate is NaN or infinite; `what` is "detected" or "world".
    NonFinite { what: &'static str, index: usize },
    /// Two marks share one world position.
    CoincidentWorld { a: usize, b: usize },
    /// The tolerance is not in (0, 0.5).
    BadTolerance { value: f64 },
    /// More than [`MAX_DETECTIONS`] detections or [`MAX_MARKS`] marks; `what` says which.
    TooMany {
        what: &'static str,
        got: usize,
        max: usize,
    },
    /// The best placement of the layout found no blob for these marks.
    Unmatched { marks: Vec<usize>, matched: usize },
    /// The layout is symmetric: assignments with these rotations (degrees) fit equally well.
    Symmetric { rotations_deg: Vec<f64> },
    /// Different sets of blobs fit the layout equally well.
    AmbiguousBlobs { candidates: usize },
}

impl fmt::Display for MatchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::TooFewMarks { got } => {
                write!(f, "matching needs at least 2 world marks, got {got}")
            }
            Self::NonFinite { what, index } => write!(f, "{what} point {index} is not finite"),
            Self::CoincidentWorld { a, b } => {
                write!(f, "marks {a} and {b} have the same world position")
            }
            Self::BadTolerance { value } => write!(
                f,
                "tolerance {value} must lie in (0, 0.5) (a fraction of the mark spacing)"
            ),
            Self::TooMany { what, got, max } => {
                write!(f, "{got} {what} points, at most {max} are accepted")
            }
            Self::Unmatched { marks, matched } => write!(
                f,
                "no blob found for marks {marks:?} (best placement matched {matched} marks)"
            ),
            Self::Symmetric { rotations_deg } => write!(
                f,
                "the mark layout is symmetric: assignments at rotations {rotations_deg:.1?}° fit \
                 equally well; make the layout asymmetric or square the camera to the face"
            ),
            Self::AmbiguousBlobs { candidates } => write!(
                f,
                "{candidates} different sets of blobs fit the mark layout equally well"
            ),
        }
    }
}

impl std::error::Error for MatchError {}

/// Finds which detected centroid is which world mark: `result[m]` is the index in
/// `detected_px` of mark m. Invariant to translation, rotation and scale (not to a mirror:
/// see [`Handedness`]); extra blobs are ignored. `tolerance` is a fraction of the smallest mark
/// spacing, e.g. 0.25. Symmetric layouts resolve to the smallest rotation ([`Symmetry`]).
pub fn match_marks(
    detected_px: &[[f64; 2]],
    world_mm: &[[f64; 2]],
    tolerance: f64,
) -> Result<Vec<usize>, MatchError> {
    match_marks_with(detected_px, world_mm, &MatchOptions::new(tolerance))
}

/// [`match_marks`] with explicit options.
///
/// Method: for a few anchor pairs of marks (the furthest apart first), every ordered pair of
/// detections is taken as their image; the similarity through that pair maps all detections to
/// the world, and each mark takes the nearest within tolerance. The placements matching the
/// most marks are refined by least squares; ties are resolved as documented on [`Symmetry`].
pub fn match_marks_with(
    detected_px: &[[f64; 2]],
    world_mm: &[[f64; 2]],
    options: &MatchOptions,
) -> Result<Vec<usize>, MatchError> {
    let min_spacing = validate_match(detected_px, world_mm, options)?;
    let problem = Problem {
        detected: detected_px
            .iter()
            .map(|p| complex(*p, options.handedness))
            .collect(),
        world: world_mm.iter().map(|w| Complex::new(w[0], w[1])).collect(),
        tol_mm: options.tolerance * min_spacing,
    };
    let candidates = problem.best_candidates(&anchor_pairs(world_mm));
    choose(
        &candidates,
        world_mm.len(),
        problem.tol_mm,
        options.symmetry,
    )
}

fn validate_match(
    detected_px: &[[f64; 2]],
    world_mm: &[[f64; 2]],
    options: &MatchOptions,
) -> Result<f64, MatchError> {
    if world_mm.len() < 2 {
        return Err(MatchError::TooFewMarks {
            got: world_mm.len(),
        });
    }
    let lists = [
        ("detected", detected_px, MAX_DETECTIONS),
        ("world", world_mm, MAX_MARKS),
    ];
    for (what, list, max) in lists {
        if list.len() > max {
            return Err(MatchError::TooMany {
                what,
                got: list.len(),
                max,
            });
        }
        if let Some(index) = list.iter().position(|p| !finite2(*p)) {
            return Err(MatchError::NonFinite { what, index });
        }
    }
    let t = options.tolerance;
    if !(t.is_finite() && t > 0.0 && t < 0.5) {
        return Err(MatchError::BadTolerance { value: t });
    }
    if let Some((a, b)) = coincident(world_mm) {
        return Err(MatchError::CoincidentWorld { a, b });
    }
    Ok(min_distance(world_mm))
}

/// Anchor pairs of marks: the furthest pair first, then pairs spreading the use of each mark
/// so that one missing mark cannot spoil every anchor.
fn anchor_pairs(world: &[[f64; 2]]) -> Vec<(usize, usize)> {
    let mut all: Vec<(usize, usize, f64)> = Vec::new();
    for a in 0..world.len() {
        for b in a + 1..world.len() {
            all.push((a, b, dist(world[a], world[b])));
        }
    }
    let mut uses = vec![0usize; world.len()];
    let mut chosen = Vec::new();
    while chosen.len() < ANCHOR_PAIRS && !all.is_empty() {
        let pick = (0..all.len()).min_by(|&i, &j| {
            let (a, b, d) = all[i];
            let (c, e, g) = all[j];
            (uses[a] + uses[b])
                .cmp(&(uses[c] + uses[e]))
                .then(g.total_cmp(&d))
        });
        let Some(i) = pick else { break };
        let (a, b, _) = all.swap_remove(i);
        uses[a] += 1;
        uses[b] += 1;
        chosen.push((a, b));
    }
    chosen
}

/// Detection index per mark, `None` where no blob matched.
type Assignment = Vec<Option<usize>>;

/// One placement of the layout on the detections.
#[derive(Debug, Clone, PartialEq)]
struct Candidate {
    assign: Assignment,
    count: usize,
    rms_mm: f64,
    rotation_deg: f64,
}

struct Problem {
    /// Detections as complex numbers, handedness applied.
    detected: Vec<Complex<f64>>,
    world: Vec<Complex<f64>>,
    tol_mm: f64,
}

impl Problem {
    /// The refined placements that match the most marks, one per distinct assignment.
    fn best_candidates(&self, anchors: &[(usize, usize)]) -> Vec<Candidate> {
        let mut raw = BTreeSet::new();
        let mut best = 0;
        for &(a, b) in anchors {
            self.hypotheses(a, b, &mut raw, &mut best);
            if best == self.world.len() {
                break;
            }
        }
        let mut seen = BTreeSet::new();
        let refined: Vec<Candidate> = raw
            .iter()
            .filter_map(|assign| self.refine(assign))
            .filter(|c| seen.insert(c.assign.clone()))
            .collect();
        let top = refined.iter().map(|c| c.count).max().unwrap_or(0);
        refined.into_iter().filter(|c| c.count == top).collect()
    }

    /// Every ordered pair of detections as the image of marks (a, b); keeps in `raw` the
    /// distinct assignments with the highest count so far (at most [`MAX_TIES`]).
    fn hypotheses(&self, a: usize, b: usize, raw: &mut BTreeSet<Assignment>, best: &mut usize) {
        for i in 0..self.detected.len() {
            for j in 0..self.detected.len() {
                let Some(sim) = self.anchored(i, j, a, b) else {
                    continue;
                };
                let assign = self.assign(&sim);
                let count = matched(&assign);
                if count > *best {
                    *best = count;
                    raw.clear();
                }
                if count == *best && raw.len() < MAX_TIES {
                    raw.insert(assign);
                }
            }
        }
    }

    /// The similarity sending detections i, j onto marks a, b.
    fn anchored(&self, i: usize, j: usize, a: usize, b: usize) -> Option<Similarity> {
        let dp = self.detected[j] - self.detected[i];
        if i == j || dp.norm() < COINCIDENT {
            return None;
        }
        let ratio = (self.world[b] - self.world[a]) / dp;
        Some(Similarity {
            a: ratio,
            b: self.world[a] - ratio * self.detected[i],
        })
    }

    /// Each mark takes the nearest mapped detection within tolerance, each detection once.
    fn assign(&self, sim: &Similarity) -> Assignment {
        let mapped: Vec<Complex<f64>> = self.detected.iter().map(|d| sim.apply(*d)).collect();
        let tol2 = self.tol_mm * self.tol_mm;
        let mut used = vec![false; mapped.len()];
        let mut out = Vec::with_capacity(self.world.len());
        for w in &self.world {
            let mut nearest: Option<(usize, f64)> = None;
            for (k, m) in mapped.iter().enumerate() {
                let d2 = (m - w).norm_sqr();
                if d2 <= tol2 && !used[k] && nearest.is_none_or(|(_, best)| d2 < best) {
                    nearest = Some((k, d2));
                }
            }
            if let Some((k, _)) = nearest {
                used[k] = true;
            }
            out.push(nearest.map(|(k, _)| k));
        }
        out
    }

    /// Least-squares similarity on the matched marks, one re-assignment, and its statistics.
    fn refine(&self, assign: &[Option<usize>]) -> Option<Candidate> {
        let first = self.fit(assign)?;
        let assign = self.assign(&first);
        let sim = self.fit(&assign)?;
        let residuals: Vec<f64> = self
            .world
            .iter()
            .zip(&assign)
            .filter_map(|(w, k)| k.map(|k| (sim.apply(self.detected[k]) - w).norm()))
            .collect();
        Some(Candidate {
            count: matched(&assign),
            rms_mm: rms(&residuals),
            rotation_deg: sim.a.arg().to_degrees(),
            assign,
        })
    }

    fn fit(&self, assign: &[Option<usize>]) -> Option<Similarity> {
        let (src, dst): (Vec<_>, Vec<_>) = self
            .world
            .iter()
            .zip(assign)
            .filter_map(|(w, k)| k.map(|k| (self.detected[k], *w)))
            .unzip();
        fit_similarity(&src, &dst)
    }
}

/// Picks the answer among the top candidates, or says why there is none.
fn choose(
    candidates: &[Candidate],
    marks: usize,
    tol_mm: f64,
    symmetry: Symmetry,
) -> Result<Vec<usize>, MatchError> {
    let best_rms = candidates
        .iter()
        .map(|c| c.rms_mm)
        .fold(f64::INFINITY, f64::min);
    // Fits within a quarter of the tolerance of the best are taken as equally good.
    let mut equal: Vec<&Candidate> = candidates
        .iter()
        .filter(|c| c.rms_mm <= best_rms + 0.25 * tol_mm)
        .collect();
    equal.sort_by(|x, y| x.rotation_deg.abs().total_cmp(&y.rotation_deg.abs()));
    let Some(chosen) = equal.first() else {
        return Err(MatchError::Unmatched {
            marks: (0..marks).collect(),
            matched: 0,
        });
    };
    let full: Option<Vec<usize>> = chosen.assign.iter().copied().collect();
    let Some(full) = full else {
        return Err(MatchError::Unmatched {
            marks: (chosen.assign.iter().enumerate())
                .filter_map(|(m, k)| k.is_none().then_some(m))
                .collect(),
            matched: chosen.count,
        });
    };
    if equal.len() > 1 {
        resolve_ties(&equal, symmetry)?;
    }
    Ok(full)
}

/// Ties that use other blobs are ambiguous; ties that permute the same blobs come from the
/// layout's symmetry and are resolved by the smallest rotation (sorted first).
fn resolve_ties(equal: &[&Candidate], symmetry: Symmetry) -> Result<(), MatchError> {
    let blobs = |c: &Candidate| {
        let mut s: Vec<usize> = c.assign.iter().flatten().copied().collect();
        s.sort_unstable();
        s
    };
    let first = blobs(equal[0]);
    if equal.iter().any(|c| blobs(c) != first) {
        return Err(MatchError::AmbiguousBlobs {
            candidates: equal.len(),
        });
    }
    let symmetric = MatchError::Symmetric {
        rotations_deg: equal.iter().map(|c| c.rotation_deg).collect(),
    };
    match symmetry {
        Symmetry::Refuse => Err(symmetric),
        Symmetry::SmallestRotation => {
            let gap = equal[1].rotation_deg.abs() - equal[0].rotation_deg.abs();
            if gap < AMBIGUITY_MARGIN_DEG {
                Err(symmetric)
            } else {
                Ok(())
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Small helpers: 2-D points as complex numbers, a similarity w = a·z + b.

#[derive(Debug, Clone, Copy)]
struct Similarity {
    a: Complex<f64>,
    b: Complex<f64>,
}

impl Similarity {
    fn apply(&self, z: Complex<f64>) -> Complex<f64> {
        self.a * z + self.b
    }
}

/// Least squares min Σ |a·s + b − d|²: a = Σ (d − d̄)·conj(s − s̄) / Σ |s − s̄|².
fn fit_similarity(src: &[Complex<f64>], dst: &[Complex<f64>]) -> Option<Similarity> {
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

fn complex(p: [f64; 2], handedness: Handedness) -> Complex<f64> {
    flip(Complex::new(p[0], p[1]), handedness)
}

/// Applies H (its own inverse): identity or v → −v.
fn flip(z: Complex<f64>, handedness: Handedness) -> Complex<f64> {
    match handedness {
        Handedness::ImageLike => z,
        Handedness::Mirrored => z.conj(),
    }
}

fn to_array(z: Complex<f64>) -> [f64; 2] {
    [z.re, z.im]
}

fn matched(assign: &[Option<usize>]) -> usize {
    assign.iter().flatten().count()
}

fn finite2(p: [f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    (p[0] - q[0]).hypot(p[1] - q[1])
}

fn coincident(points: &[[f64; 2]]) -> Option<(usize, usize)> {
    (0..points.len())
        .flat_map(|a| (a + 1..points.len()).map(move |b| (a, b)))
        .find(|&(a, b)| dist(points[a], points[b]) < COINCIDENT)
}

fn min_distance(points: &[[f64; 2]]) -> f64 {
    let mut best = f64::INFINITY;
    for a in 0..points.len() {
        for b in a + 1..points.len() {
            best = best.min(dist(points[a], points[b]));
        }
    }
    best
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn spread(v: &[f64]) -> Spread {
    let m = mean(v);
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len().max(2) - 1) as f64;
    Spread {
        std: var.sqrt(),
        min: v.iter().copied().fold(f64::INFINITY, f64::min),
        max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    }
}

// ---------------------------------------------------------------------------------------------
// Matching blobs to marks known only by their distances (the paper's own teaching data).

/// Largest number of marks [`match_by_distances`] accepts (it tries every order of the blobs).
pub const MAX_DISTANCE_MARKS: usize = 8;
/// Largest relative spread of L_mn / D_mn over the pairs for an assignment to count as a match.
pub const MAX_DISTANCE_SPREAD: f64 = 0.02;

/// Which blob is which mark when the marks are known only by pair distances `(m, n, D_mn)`:
/// every order of the blobs is tried and the one whose pixel/mm ratios agree best (smallest
/// relative spread) wins; `result[m]` is the blob of mark m. There must be exactly as many blobs
/// as marks. Refused when no order fits within [`MAX_DISTANCE_SPREAD`], or when orders that fit
/// about as well put mark 0 (the origin) on different blobs.
pub fn match_by_distances(
    detected_px: &[[f64; 2]],
    pairs: &[(usize, usize, f64)],
) -> Result<Vec<usize>, MatchError> {
    let n = pairs.iter().map(|p| p.0.max(p.1) + 1).max().unwrap_or(0);
    if n < 2 {
        return Err(MatchError::TooFewMarks { got: n });
    }
    if n > MAX_DISTANCE_MARKS {
        return Err(MatchError::TooMany {
            what: "distance-layout",
            got: n,
            max: MAX_DISTANCE_MARKS,
        });
    }
    if let Some(index) = detected_px.iter().position(|p| !finite2(*p)) {
        return Err(MatchError::NonFinite {
            what: "detected",
            index,
        });
    }
    if detected_px.len() != n {
        return Err(MatchError::Unmatched {
            marks: (detected_px.len().min(n)..n).collect(),
            matched: detected_px.len().min(n),
        });
    }
    // (relative spread, order) of every order of the blobs.
    let mut scored: Vec<(f64, Vec<usize>)> = Vec::new();
    let mut order: Vec<usize> = (0..n).collect();
    permute(&mut order, 0, &mut |o| {
        let ratios: Vec<f64> = pairs
            .iter()
            .map(|&(a, b, mm)| dist(detected_px[o[a]], detected_px[o[b]]) / mm)
            .collect();
        let m = mean(&ratios);
        let cv = if m > 0.0 && ratios.len() > 1 {
            spread(&ratios).std / m
        } else {
            f64::INFINITY
        };
        if cv.is_finite() && cv <= MAX_DISTANCE_SPREAD {
            scored.push((cv, o.to_vec()));
        }
    });
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    let Some((best, order)) = scored.first().cloned() else {
        return Err(MatchError::Unmatched {
            marks: (0..n).collect(),
            matched: 0,
        });
    };
    let rivals = scored
        .iter()
        .filter(|(cv, o)| *cv <= (3.0 * best).max(0.002) && o[0] != order[0])
        .count();
    if rivals > 0 {
        return Err(MatchError::AmbiguousBlobs {
            candidates: rivals + 1,
        });
    }
    Ok(order)
}

/// Calls `f` with every permutation of `v[k..]` (v[..k] fixed).
fn permute(v: &mut [usize], k: usize, f: &mut impl FnMut(&[usize])) {
    if k + 1 >= v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permute(v, k + 1, f);
        v.swap(k, i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// xorshift64* with Box–Muller: deterministic test randomness without a dependency.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
            (x >> 11) as f64 / (1u64 << 53) as f64
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.next()
        }
        fn gauss(&mut self, sigma: f64) -> f64 {
            let u = self.next().max(1e-300);
            let v = self.next();
            sigma * (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
    }

    /// n marks in a ±55 mm square, at least `spacing` mm apart.
    fn layout(rng: &mut Rng, n: usize, spacing: f64) -> Vec<[f64; 2]> {
        let mut marks: Vec<[f64; 2]> = Vec::new();
        while marks.len() < n {
            let p = [rng.uniform(-55.0, 55.0), rng.uniform(-55.0, 55.0)];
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
                p.re + self.t_px[0] + rng.gauss(sigma),
                p.im + self.t_px[1] + rng.gauss(sigma),
            ]
        }
        fn pixels(&self, world: &[[f64; 2]], rng: &mut Rng, sigma: f64) -> Vec<[f64; 2]> {
            world.iter().map(|w| self.pixel(*w, rng, sigma)).collect()
        }
        fn random(rng: &mut Rng) -> Self {
            // F around the test camera's 1347 px / 300 mm = 4.49 px/mm, marks kept in view.
            Truth {
                f: rng.uniform(4.0, 5.0),
                rotation_deg: rng.uniform(-40.0, 40.0),
                t_px: [rng.uniform(450.0, 830.0), rng.uniform(420.0, 600.0)],
                handedness: Handedness::ImageLike,
            }
        }
    }

    /// Relative errors of F_lsq and F_pairs, and F_lsq's error in units of its first-order
    /// standard deviation σ_px / sqrt(Σ |p − p̄|²), for one noisy random layout.
    fn one_noisy_fit(rng: &mut Rng) -> (f64, f64, f64) {
        let n = 6 + (rng.next() * 5.0) as usize;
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
        let mut rng = Rng(0x5EED_0001);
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
        let mut rng = Rng(7);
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
        let mut rng = Rng(11);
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
        let mut rng = Rng(3);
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
            let j = (rng.next() * (i + 1) as f64) as usize;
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
        let mut rng = Rng(0xB10B);
        let mut worst = 0.0f64;
        for _ in 0..25 {
            let n = 6 + (rng.next() * 5.0) as usize;
            let world = layout(&mut rng, n, 15.0);
            let truth = Truth::random(&mut rng);
            let mut pixels = truth.pixels(&world, &mut rng, 0.2);
            for _ in 0..3 {
                pixels.push([rng.uniform(0.0, 1280.0), rng.uniform(0.0, 1024.0)]);
            }
            let (detected, place) = shuffle(&mut rng, &pixels);
            let found = match_marks(&detected, &world, 0.25).unwrap();
            assert_eq!(found, place[..n].to_vec());
            let ordered: Vec<[f64; 2]> = found.iter().map(|&k| detected[k]).collect();
            let fit = fit_scale(&ordered, &world).unwrap();
            worst = worst.max((fit.f_lsq / truth.f - 1.0).abs());
        }
        println!(
            "matched 25 layouts with 3 extra blobs; worst F_lsq {:.4} %",
            100.0 * worst
        );
        assert!(worst < 1e-3);
    }

    #[test]
    fn a_missing_mark_is_named() {
        let mut rng = Rng(21);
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
        let mut rng = Rng(99);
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
        let detected = truth.pixels(&world, &mut Rng(5), 0.2);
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
        let detected = truth.pixels(&world, &mut Rng(8), 0.2);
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
        let mut rng = Rng(77);
        let world = layout(&mut rng, MAX_MARKS, 10.0);
        let blobs: Vec<[f64; 2]> = (0..MAX_DETECTIONS)
            .map(|_| [rng.uniform(0.0, 1280.0), rng.uniform(0.0, 1024.0)])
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
        let mut rng = Rng(4242);
        let pick = |rng: &mut Rng| odd[(rng.next() * odd.len() as f64) as usize % odd.len()];
        for _ in 0..300 {
            let n = (rng.next() * 5.0) as usize;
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
}
