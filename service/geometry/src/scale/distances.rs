//! Matching blobs to marks known only by their pairwise distances (the paper's own teaching
//! data): every assignment of few marks tried, the one whose distances agree best kept.

use super::plane::{dist, finite2, mean, spread};
use super::MatchError;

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
pub(super) fn permute(v: &mut [usize], k: usize, f: &mut impl FnMut(&[usize])) {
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
