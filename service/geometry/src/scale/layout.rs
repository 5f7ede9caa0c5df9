//! Matching detected blobs to a known mark layout: anchor pairs of marks, the similarity each
//! pair implies, every blob assigned within a tolerance, the best assignment chosen and ties
//! between mirror or turned solutions refused as ambiguous.

use std::collections::BTreeSet;
use std::fmt;

use nalgebra::Complex;

use super::plane::{
    coincident, complex, dist, finite2, fit_similarity, matched, min_distance, rms, Similarity,
};
use super::{Handedness, COINCIDENT};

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
    /// Whether a symmetric layout resolves to the smallest rotation or is refused.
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
    TooFewMarks {
        /// Marks given (for [`match_by_distances`](super::match_by_distances): marks the pairs
        /// name).
        got: usize,
    },
    /// A coordinate is NaN or infinite; `what` is "detected" or "world".
    NonFinite {
        /// Which list: `detected` (px) or `world` (mm).
        what: &'static str,
        /// Index of the offending point in that list.
        index: usize,
    },
    /// Two marks share one world position.
    CoincidentWorld {
        /// Index of the first of the two marks (closer than 1e-6 mm).
        a: usize,
        /// Index of the second mark.
        b: usize,
    },
    /// The tolerance is not in (0, 0.5).
    BadTolerance {
        /// The tolerance given, as a fraction of the smallest mark spacing.
        value: f64,
    },
    /// More than [`MAX_DETECTIONS`] detections or [`MAX_MARKS`] marks; `what` says which.
    TooMany {
        /// Which list: `detected`, `world` or `distance-layout`.
        what: &'static str,
        /// How many points it holds.
        got: usize,
        /// The limit for that list.
        max: usize,
    },
    /// The best placement of the layout found no blob for these marks.
    Unmatched {
        /// Indices of the marks left without a blob.
        marks: Vec<usize>,
        /// How many marks the best placement did match.
        matched: usize,
    },
    /// The layout is symmetric: assignments with these rotations (degrees) fit equally well.
    Symmetric {
        /// Rotation of each equally good assignment, degrees, smallest |rotation| first.
        rotations_deg: Vec<f64>,
    },
    /// Different sets of blobs fit the layout equally well.
    AmbiguousBlobs {
        /// Number of equally good assignments.
        candidates: usize,
    },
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
    let problem = Matching {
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
pub(super) struct Candidate {
    assign: Assignment,
    count: usize,
    rms_mm: f64,
    rotation_deg: f64,
}

pub(super) struct Matching {
    /// Detections as complex numbers, handedness applied.
    detected: Vec<Complex<f64>>,
    world: Vec<Complex<f64>>,
    tol_mm: f64,
}

impl Matching {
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
pub(super) fn choose(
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
