//! Fitting a plane to 3-D points: total least squares (SVD of the centred cloud) inside a
//! deterministic RANSAC, with a degeneracy check. Owns the maths only; no camera, no images.

use nalgebra::{Matrix3, Matrix4, Vector3};

use super::Plane;

/// Why no plane could be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlaneFitError {
    /// Fewer points than the robust fit needs.
    #[error("{found} points cannot fix a plane; at least {needed} are needed")]
    TooFewPoints {
        /// Points given.
        found: usize,
        /// Least number of points the fit accepts (6).
        needed: usize,
    },
    /// The points, or the inliers of the consensus plane, lie too close to a line: their spread
    /// across its main direction is below `min_spread`.
    #[error("the points lie on a line (spread across it {spread_mm:.4} mm), so the plane through them is not fixed; add points off that line (for a light plane: images at another tool height)")]
    Collinear {
        /// RMS spread across the main direction (second principal spread), mm; 0 when no
        /// candidate plane could be formed at all.
        spread_mm: f64,
    },
    /// Fewer than 6 points, or fewer than half of them, lie within the threshold of the best
    /// plane found.
    #[error("only {inliers} of {total} points agree on one plane within {threshold_mm} mm")]
    NoConsensus {
        /// Points within the threshold of the consensus plane.
        inliers: usize,
        /// Points given.
        total: usize,
        /// The inlier distance used (`threshold` of [`fit_robust`]), mm.
        threshold_mm: f64,
    },
}

/// A fitted plane and how well the points agree with it.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneFit {
    /// The least-squares plane of the inliers, in the points' frame (the normal's sign is
    /// whichever the eigen-decomposition gave).
    pub plane: Plane,
    /// RMS distance of the inliers to the plane.
    pub rms: f64,
    /// Which points were used (within the threshold of the consensus plane).
    pub inliers: Vec<bool>,
    /// The cloud's spread across its main direction in the plane (second singular value, RMS):
    /// small means a nearly collinear, poorly conditioned fit.
    pub spread: f64,
    /// Covariance of (n_x, n_y, n_z, d) from the residuals and the inliers' spread (rank 3:
    /// the normal tilts towards its two in-plane axes, the plane shifts along it).
    pub covariance: Matrix4<f64>,
}

/// The covariance of a total-least-squares plane through `points` with residual RMS `rms`:
/// the offset at the centroid has variance σ²/N, the tilt towards in-plane axis k σ²/(N·s_k²).
pub fn plane_covariance(points: &[Vector3<f64>], plane: &Plane, rms: f64) -> Matrix4<f64> {
    let n = points.len().max(1) as f64;
    let c = points.iter().sum::<Vector3<f64>>() / n;
    // Two in-plane axes, and the points' mean square spread along each.
    let helper = if plane.n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = plane.n.cross(&helper).normalize();
    let e2 = plane.n.cross(&e1);
    let mut m = nalgebra::Matrix2::zeros();
    for p in points {
        let d = nalgebra::Vector2::new((p - c).dot(&e1), (p - c).dot(&e2));
        m += d * d.transpose();
    }
    let Some(m_inv) = m.try_inverse() else {
        return Matrix4::zeros();
    };
    let s2 = rms * rms;
    // δn = a1·e1 + a2·e2, δd = δn·c + δd_c, with Cov(a) = σ²·M⁻¹ and Var(δd_c) = σ²/N.
    let mut j = nalgebra::Matrix4x3::zeros();
    for r in 0..3 {
        j[(r, 0)] = e1[r];
        j[(r, 1)] = e2[r];
    }
    j[(3, 0)] = e1.dot(&c);
    j[(3, 1)] = e2.dot(&c);
    j[(3, 2)] = 1.0;
    let mut inner = Matrix3::zeros();
    inner.fixed_view_mut::<2, 2>(0, 0).copy_from(&(m_inv * s2));
    inner[(2, 2)] = s2 / n;
    j * inner * j.transpose()
}

/// Total least squares: the plane through the centroid normal to the direction of least spread.
/// Returns the plane and the RMS spreads along the three principal directions (largest first).
pub fn fit_least_squares(points: &[Vector3<f64>]) -> Option<(Plane, [f64; 3])> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let normal: Vector3<f64> = eig.eigenvectors.column(order[2]).into_owned();
    let spreads = order.map(|i| (eig.eigenvalues[i].max(0.0) / n).sqrt());
    let plane = Plane::new(normal, normal.dot(&c))?;
    Some((plane, spreads))
}

/// RANSAC over point triples (deterministic: the same points give the same plane), then a
/// least-squares refit on the inliers; `threshold` is the inlier distance, `min_spread` the
/// smallest spread across the main direction accepted as a plane rather than a line.
pub fn fit_robust(
    points: &[Vector3<f64>],
    threshold: f64,
    min_spread: f64,
) -> Result<PlaneFit, PlaneFitError> {
    const NEEDED: usize = 6;
    if points.len() < NEEDED {
        return Err(PlaneFitError::TooFewPoints {
            found: points.len(),
            needed: NEEDED,
        });
    }
    let (_, spreads) = fit_least_squares(points).ok_or(PlaneFitError::TooFewPoints {
        found: points.len(),
        needed: NEEDED,
    })?;
    if spreads[1] < min_spread {
        return Err(PlaneFitError::Collinear {
            spread_mm: spreads[1],
        });
    }
    let mut rng = crate::rng::Rng::new(points.len() as u64);
    let mut next = |n: usize| rng.below(n);
    let count = |plane: &Plane| {
        points
            .iter()
            .filter(|p| plane.distance(p).abs() <= threshold)
            .count()
    };
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..200 {
        let (a, b, c) = (
            points[next(points.len())],
            points[next(points.len())],
            points[next(points.len())],
        );
        let normal = (b - a).cross(&(c - a));
        if normal.norm() < 1e-12 {
            continue;
        }
        let Some(plane) = Plane::new(normal, normal.normalize().dot(&a) * normal.norm()) else {
            continue;
        };
        let k = count(&plane);
        if best.as_ref().is_none_or(|(bk, _)| k > *bk) {
            best = Some((k, plane));
        }
    }
    // The least-squares plane of all points competes too (it wins on clean data).
    if let Some((plane, _)) = fit_least_squares(points) {
        let k = count(&plane);
        if best.as_ref().is_none_or(|(bk, _)| k >= *bk) {
            best = Some((k, plane));
        }
    }
    let Some((_, mut plane)) = best else {
        return Err(PlaneFitError::Collinear { spread_mm: 0.0 });
    };
    let mut inliers = vec![false; points.len()];
    let mut spread = 0.0;
    // Refit on the inliers twice: the set settles once the plane is the inliers' own.
    for _ in 0..2 {
        for (flag, p) in inliers.iter_mut().zip(points) {
            *flag = plane.distance(p).abs() <= threshold;
        }
        let used: Vec<Vector3<f64>> = points
            .iter()
            .zip(&inliers)
            .filter(|(_, &f)| f)
            .map(|(p, _)| *p)
            .collect();
        if used.len() < NEEDED || used.len() * 2 < points.len() {
            return Err(PlaneFitError::NoConsensus {
                inliers: used.len(),
                total: points.len(),
                threshold_mm: threshold,
            });
        }
        let Some((p, s)) = fit_least_squares(&used) else {
            break;
        };
        if s[1] < min_spread {
            return Err(PlaneFitError::Collinear { spread_mm: s[1] });
        }
        plane = p;
        spread = s[1];
    }
    let used: Vec<f64> = points
        .iter()
        .zip(&inliers)
        .filter(|(_, &f)| f)
        .map(|(p, _)| plane.distance(p).powi(2))
        .collect();
    let rms = (used.iter().sum::<f64>() / used.len().max(1) as f64).sqrt();
    let kept: Vec<Vector3<f64>> = points
        .iter()
        .zip(&inliers)
        .filter(|(_, &f)| f)
        .map(|(p, _)| *p)
        .collect();
    let covariance = plane_covariance(&kept, &plane, rms);
    Ok(PlaneFit {
        plane,
        rms,
        inliers,
        spread,
        covariance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on n·x = d on a grid of two lines (as a light plane seen at two tool heights),
    /// with a deterministic wobble of ±`noise`.
    fn cloud(n: Vector3<f64>, d: f64, noise: f64) -> Vec<Vector3<f64>> {
        let n = n.normalize();
        let u = n
            .cross(&Vector3::z())
            .try_normalize(1e-9)
            .unwrap_or(Vector3::x());
        let v = n.cross(&u);
        let mut out = vec![];
        for line in 0..3 {
            for i in 0..40 {
                let s = i as f64 * 0.5 - 10.0;
                let t = line as f64 * 2.0;
                let wobble = noise * (((i * 7 + line * 3) % 11) as f64 / 5.0 - 1.0);
                out.push(n * (d + wobble) + u * s + v * t);
            }
        }
        out
    }

    #[test]
    fn a_clean_cloud_gives_its_plane() {
        let n = Vector3::new(0.0, -0.42, 0.9);
        let pts = cloud(n, 12.5, 0.0);
        let fit = fit_robust(&pts, 0.05, 0.1).unwrap();
        let angle = fit
            .plane
            .n
            .angle(&n.normalize())
            .min(fit.plane.n.angle(&-n.normalize()));
        assert!(angle.to_degrees() < 1e-6, "{}", angle.to_degrees());
        assert!((fit.plane.d.abs() - 12.5).abs() < 1e-9);
        assert!(fit.rms < 1e-9 && fit.inliers.iter().all(|&f| f));
    }

    #[test]
    fn stray_points_are_left_out() {
        let n = Vector3::new(0.1, -0.5, 0.8);
        let mut pts = cloud(n, -3.0, 0.01);
        for i in 0..20 {
            pts.push(Vector3::new(i as f64, 5.0 - i as f64, 40.0 + i as f64));
        }
        let fit = fit_robust(&pts, 0.05, 0.1).unwrap();
        let angle = fit
            .plane
            .n
            .angle(&n.normalize())
            .min(fit.plane.n.angle(&-n.normalize()));
        assert!(angle.to_degrees() < 0.05, "{}", angle.to_degrees());
        assert_eq!(fit.inliers.iter().filter(|&&f| !f).count(), 20);
        assert!(fit.rms < 0.02);
    }

    #[test]
    fn a_line_or_a_handful_is_refused() {
        let line: Vec<_> = (0..50)
            .map(|i| Vector3::new(i as f64, 2.0 * i as f64, 1.0))
            .collect();
        assert!(matches!(
            fit_robust(&line, 0.05, 0.1),
            Err(PlaneFitError::Collinear { .. })
        ));
        assert!(matches!(
            fit_robust(&line[..4], 0.05, 0.1),
            Err(PlaneFitError::TooFewPoints { .. })
        ));
    }
}
