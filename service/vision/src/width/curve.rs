//! The edge model for real beads: a robust smoothing curve t(s) through one edge's sub-pixel points, in the edge's
//! own (s along, t across) frame. A penalised cubic B-spline (P-spline) fitted by iteratively reweighted least squares
//! with Tukey's biweight: ripple is followed, spatter, glare and tint stripes are outliers. Pure maths, no images.

use super::lines::median;

/// A fitted edge curve and which points it kept.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Curve {
    /// First knot and knot spacing in s.
    s0: f64,
    h: f64,
    /// B-spline coefficients (intervals + 3).
    coef: Vec<f64>,
    /// Inlier flags, one per input point.
    pub inliers: Vec<bool>,
    /// RMS residual of the inliers, pixels.
    pub rms: f64,
    /// Robust scale of the residuals (1.4826 · MAD), pixels.
    pub sigma: f64,
}

/// Cubic uniform B-spline basis values and derivatives at fraction f of an interval.
#[inline]
fn basis(f: f64) -> ([f64; 4], [f64; 4]) {
    let g = 1.0 - f;
    let (f2, f3) = (f * f, f * f * f);
    (
        [
            g * g * g / 6.0,
            (3.0 * f3 - 6.0 * f2 + 4.0) / 6.0,
            (-3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0) / 6.0,
            f3 / 6.0,
        ],
        [
            -g * g / 2.0,
            (3.0 * f2 - 4.0 * f) / 2.0,
            (-3.0 * f2 + 2.0 * f + 1.0) / 2.0,
            f2 / 2.0,
        ],
    )
}

impl Curve {
    fn intervals(&self) -> usize {
        self.coef.len() - 3
    }

    /// The interval index and the fraction within it (clamped to the knot range: beyond it the
    /// end polynomial continues, which callers only use a little past the data).
    #[inline]
    fn locate(&self, s: f64) -> (usize, f64) {
        let m = self.intervals();
        let u = (s - self.s0) / self.h;
        let j = (u.floor().max(0.0) as usize).min(m - 1);
        (j, u - j as f64)
    }

    /// t at s.
    pub fn eval(&self, s: f64) -> f64 {
        let (j, f) = self.locate(s);
        let (b, _) = basis(f);
        (0..4).map(|k| b[k] * self.coef[j + k]).sum()
    }

    /// dt/ds at s.
    pub fn slope(&self, s: f64) -> f64 {
        let (j, f) = self.locate(s);
        let (_, db) = basis(f);
        (0..4).map(|k| db[k] * self.coef[j + k]).sum::<f64>() / self.h
    }
}

/// Solves the symmetric positive definite band system A x = b in place (A given as its lower
/// band: `a[i][k]` = A(i, i − k) for k ≤ 3). `None` when A is not positive definite.
fn solve_band(a: &mut [[f64; 4]], b: &mut [f64]) -> Option<()> {
    let n = b.len();
    // Cholesky: L stored over A's band.
    for i in 0..n {
        for k in (0..4).rev() {
            if k > i {
                continue;
            }
            let j = i - k;
            let mut sum = a[i][k];
            for l in 1..4 {
                // L(i, j − l) · L(j, j − l), both inside the band.
                if l + k < 4 && l <= j {
                    sum -= a[i][k + l] * a[j][l];
                }
            }
            if k == 0 {
                if sum.is_nan() || sum <= 1e-12 {
                    return None;
                }
                a[i][0] = sum.sqrt();
            } else {
                a[i][k] = sum / a[j][0];
            }
        }
    }
    for i in 0..n {
        let mut sum = b[i];
        for k in 1..4 {
            if k <= i {
                sum -= a[i][k] * b[i - k];
            }
        }
        b[i] = sum / a[i][0];
    }
    for i in (0..n).rev() {
        let mut sum = b[i];
        for k in 1..4 {
            if i + k < n {
                sum -= a[i + k][k] * b[i + k];
            }
        }
        b[i] = sum / a[i][0];
    }
    b.iter().all(|v| v.is_finite()).then_some(())
}

/// Each point's interval and basis values, as [`Curve::eval`] computes them: worked out once
/// per fit, used by every reweighting round.
fn point_bases(s: &[f64], s0: f64, h: f64, m: usize) -> Vec<(usize, [f64; 4])> {
    s.iter()
        .map(|&s| {
            let u = (s - s0) / h;
            let j = (u.floor().max(0.0) as usize).min(m - 1);
            (j, basis(u - j as f64).0)
        })
        .collect()
}

/// The curve with coefficients `coef` at a point of [`point_bases`].
#[inline]
fn eval_at(coef: &[f64], (j, b): &(usize, [f64; 4])) -> f64 {
    (0..4).map(|k| b[k] * coef[j + k]).sum()
}

/// Weighted P-spline: minimises Σ wᵢ (tᵢ − c(sᵢ))² + λ Σ (Δ²c)² with knots every `h` over
/// [s0, s0 + m·h], the points given by their [`point_bases`].
fn fit_weighted(
    bases: &[(usize, [f64; 4])],
    t: &[f64],
    w: &[f64],
    m: usize,
    lambda: f64,
) -> Option<Vec<f64>> {
    let n = m + 3;
    let mut a = vec![[0.0f64; 4]; n];
    let mut b = vec![0.0f64; n];
    for ((&(j, bf), &t), &w) in bases.iter().zip(t).zip(w) {
        if w <= 0.0 {
            continue;
        }
        for p in 0..4 {
            b[j + p] += w * bf[p] * t;
            for q in 0..=p {
                a[j + p][p - q] += w * bf[p] * bf[q];
            }
        }
    }
    // Second differences of the coefficients: rows (1, −2, 1) at i, i+1, i+2.
    for i in 0..n.saturating_sub(2) {
        let d = [1.0, -2.0, 1.0];
        for p in 0..3 {
            for q in 0..=p {
                a[i + p][p - q] += lambda * d[p] * d[q];
            }
        }
    }
    // A whisper of ridge keeps knots with no data (gaps) determined by the penalty alone.
    for row in a.iter_mut() {
        row[0] += 1e-9;
    }
    solve_band(&mut a, &mut b)?;
    Some(b)
}

/// The least residual scale taken, pixels (sub-pixel peaks are not better than this).
const MIN_SIGMA: f64 = 0.08;
/// The inlier cut, in robust standard deviations, and its floor in pixels.
const CUT_SIGMAS: f64 = 3.0;
const MIN_CUT_PX: f64 = 0.6;

/// Robust smoothing curve through (s, t) with knots about `knot` apart. `None` with fewer than
/// 8 points, or when the points do not determine a curve.
pub(crate) fn fit(s: &[f64], t: &[f64], knot: f64) -> Option<Curve> {
    let n = s.len();
    if n < 8 || t.len() != n {
        return None;
    }
    let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |m, &v| {
        (m.0.min(v), m.1.max(v))
    });
    let span = hi - lo;
    if span.is_nan() || span <= 0.0 || !span.is_finite() {
        return None;
    }
    let m = ((span / knot.max(1.0)).ceil() as usize).clamp(1, 4096);
    let h = span / m as f64 * (1.0 + 1e-9);
    // λ in units of the data weight per knot interval, small: the knot spacing smooths the
    // noise, the penalty only decides gaps (where it bridges linearly) and sparse knots.
    let per_knot = n as f64 / m as f64;
    let lambda = 1e-3 * per_knot;
    let bases = point_bases(s, lo, h, m);
    let mut w = vec![1.0; n];
    let mut coef = fit_weighted(&bases, t, &w, m, lambda)?;
    let mut curve = Curve {
        s0: lo,
        h,
        coef: coef.clone(),
        inliers: vec![true; n],
        rms: 0.0,
        sigma: 0.0,
    };
    let mut sigma = 0.0;
    let (mut r, mut abs) = (vec![0.0; n], vec![0.0; n]);
    for round in 0..6 {
        for (i, (pb, &t)) in bases.iter().zip(t).enumerate() {
            r[i] = t - eval_at(&curve.coef, pb);
            abs[i] = r[i].abs();
        }
        sigma = (1.4826 * median(&mut abs)?).max(MIN_SIGMA);
        // Tukey's biweight: a wide start (the first fit is pulled by outliers), tighter after.
        let c = if round == 0 { 6.0 } else { 4.685 } * sigma;
        for (wi, ri) in w.iter_mut().zip(&r) {
            let z = ri / c;
            *wi = if z.abs() < 1.0 {
                (1.0 - z * z).powi(2)
            } else {
                0.0
            };
        }
        if w.iter().filter(|&&x| x > 0.0).count() < 8 {
            return None;
        }
        coef = fit_weighted(&bases, t, &w, m, lambda)?;
        curve.coef.clone_from(&coef);
    }
    let cut = (CUT_SIGMAS * sigma).max(MIN_CUT_PX);
    let mut sum2 = 0.0;
    let mut k = 0usize;
    for (i, (pb, &t)) in bases.iter().zip(t).enumerate() {
        let r = t - eval_at(&curve.coef, pb);
        let keep = r.abs() < cut;
        curve.inliers[i] = keep;
        if keep {
            sum2 += r * r;
            k += 1;
        }
    }
    if k < 8 {
        return None;
    }
    curve.rms = (sum2 / k as f64).sqrt();
    curve.sigma = sigma;
    Some(curve)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ripple(s: f64) -> f64 {
        // ±5 px over a few hundred pixels, two periods, as a rippled bead toe.
        3.0 * (s / 90.0 * std::f64::consts::TAU).sin() + 2.0 * (s / 37.0 + 1.0).cos() + 0.004 * s
    }

    #[test]
    fn a_rippled_edge_is_followed_and_outliers_are_rejected() {
        let s: Vec<f64> = (0..250).map(|i| i as f64 * 3.0 - 300.0).collect();
        let mut t: Vec<f64> = s.iter().map(|&s| ripple(s)).collect();
        // Spatter and a tint stripe: 1 point in 9 off by 4–12 px.
        for i in (0..250).step_by(9) {
            t[i] += 4.0 + (i % 5) as f64 * 2.0;
        }
        let c = fit(&s, &t, 16.0).expect("a curve");
        let off: Vec<f64> = s.iter().map(|&s| (c.eval(s) - ripple(s)).abs()).collect();
        let worst = off.iter().cloned().fold(0.0, f64::max);
        let mean = off.iter().sum::<f64>() / off.len() as f64;
        // Sub-pixel everywhere, a few hundredths on average (the ends have the least support).
        assert!(
            worst < 0.3 && mean < 0.04,
            "worst {worst}, mean {mean} px off the ripple"
        );
        let rejected = c.inliers.iter().filter(|&&k| !k).count();
        assert_eq!(rejected, 28, "{rejected} rejected");
        assert!(c.rms < 0.1, "rms {}", c.rms);
        // The slope agrees with the ripple's derivative.
        let ds = (ripple(10.5) - ripple(9.5)) / 1.0;
        assert!(
            (c.slope(10.0) - ds).abs() < 0.02,
            "{} vs {ds}",
            c.slope(10.0)
        );
    }

    #[test]
    fn noise_is_smoothed_and_gaps_are_bridged() {
        let mut rng = weldvision_geometry::rng::Rng::new(12345);
        let mut noise = || (rng.uniform() - 0.5) * 0.6;
        // A gap from s = 100 to 160 (glare over the edge).
        let s: Vec<f64> = (0..200)
            .map(|i| i as f64 * 2.0)
            .filter(|s| !(100.0..160.0).contains(s))
            .collect();
        let line = |s: f64| 5.0 + 0.02 * s;
        let t: Vec<f64> = s.iter().map(|&s| line(s) + noise()).collect();
        let c = fit(&s, &t, 16.0).unwrap();
        // Within a knot of the data the curve is the line to the noise's tenth; across the gap
        // it is only a bridge (the measuring run never takes sections there).
        for q in [20.0, 90.0, 170.0, 300.0] {
            assert!((c.eval(q) - line(q)).abs() < 0.3, "at {q}: {}", c.eval(q));
        }
        assert!(
            (c.eval(130.0) - line(130.0)).abs() < 2.0,
            "{}",
            c.eval(130.0)
        );
        assert!(fit(&s[..5], &t[..5], 16.0).is_none());
    }

    #[test]
    fn the_band_solver_matches_a_dense_solve() {
        // A 6×6 SPD band matrix of bandwidth 3.
        let n = 6;
        let mut dense = nalgebra::DMatrix::<f64>::zeros(n, n);
        let mut band = vec![[0.0; 4]; n];
        for i in 0..n {
            for k in 0..4 {
                if k <= i {
                    let v = if k == 0 {
                        10.0 + i as f64
                    } else {
                        1.0 / (k as f64 + i as f64)
                    };
                    dense[(i, i - k)] = v;
                    dense[(i - k, i)] = v;
                    band[i][k] = v;
                }
            }
        }
        let rhs: Vec<f64> = (0..n).map(|i| i as f64 - 2.0).collect();
        let want = dense
            .lu()
            .solve(&nalgebra::DVector::from_vec(rhs.clone()))
            .unwrap();
        let mut got = rhs;
        solve_band(&mut band, &mut got).unwrap();
        for i in 0..n {
            assert!((got[i] - want[i]).abs() < 1e-12, "{got:?} vs {want}");
        }
    }
}
