//! Fitting a straight line to 2-D points: total least squares inside a deterministic RANSAC.
//! Owns the maths only (a laser line on a flat board is straight in the undistorted image).

use nalgebra::{Matrix2, Point2, Vector2};

use super::rng::Rng;

/// A fitted line and how well the points agree with it.
#[derive(Debug, Clone, PartialEq)]
pub struct LineFit {
    /// A point on the line: the inliers' centroid.
    pub centre: Point2<f64>,
    /// Unit direction.
    pub dir: Vector2<f64>,
    /// RMS distance of the inliers to the line.
    pub rms: f64,
    /// Which points were used.
    pub inliers: Vec<bool>,
}

impl LineFit {
    /// Signed distance of `p` from the line (positive to the left of `dir`).
    pub fn distance(&self, p: &Point2<f64>) -> f64 {
        self.dir.perp(&(p - self.centre))
    }

    /// How far along the line `p` lies from the centre.
    pub fn along(&self, p: &Point2<f64>) -> f64 {
        self.dir.dot(&(p - self.centre))
    }
}

/// The total-least-squares line through `points` (at least two distinct ones).
pub fn fit_tls(points: &[Point2<f64>]) -> Option<(Point2<f64>, Vector2<f64>)> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vector2::zeros(), |a, p| a + p.coords) / n;
    let mut s = Matrix2::zeros();
    for p in points {
        let d = p.coords - c;
        s += d * d.transpose();
    }
    let e = s.symmetric_eigen();
    let k = if e.eigenvalues[0] >= e.eigenvalues[1] {
        0
    } else {
        1
    };
    let dir = e.eigenvectors.column(k).into_owned();
    (dir.norm() > 0.5 && e.eigenvalues[k] > 0.0).then(|| (Point2::from(c), dir.normalize()))
}

/// The line most points agree with within `threshold`, refined by total least squares over
/// them (twice: the refined line's inliers are taken again). RANSAC over point pairs with a
/// fixed seed, so the same points give the same line. `None` when fewer than 2 points agree.
pub fn fit_robust(points: &[Point2<f64>], threshold: f64) -> Option<LineFit> {
    if points.len() < 2 {
        return None;
    }
    let mut rng = Rng::new(0x11e_f17);
    let count = |c: &Point2<f64>, d: &Vector2<f64>| {
        points
            .iter()
            .filter(|p| d.perp(&(*p - c)).abs() <= threshold)
            .count()
    };
    let mut best: Option<(usize, Point2<f64>, Vector2<f64>)> = None;
    let trials = 200.min(points.len() * points.len());
    for _ in 0..trials {
        let (a, b) = (
            points[rng.below(points.len())],
            points[rng.below(points.len())],
        );
        let d = b - a;
        if d.norm() < threshold * 4.0 {
            continue;
        }
        let d = d.normalize();
        let n = count(&a, &d);
        if best.is_none_or(|(m, _, _)| n > m) {
            best = Some((n, a, d));
        }
    }
    let (_, mut c, mut d) = best?;
    let mut inliers = Vec::new();
    for _ in 0..2 {
        inliers = points
            .iter()
            .map(|p| d.perp(&(p - c)).abs() <= threshold)
            .collect();
        let kept: Vec<Point2<f64>> = points
            .iter()
            .zip(&inliers)
            .filter(|(_, &k)| k)
            .map(|(p, _)| *p)
            .collect();
        (c, d) = fit_tls(&kept)?;
    }
    let kept: Vec<f64> = points
        .iter()
        .zip(&inliers)
        .filter(|(_, &k)| k)
        .map(|(p, _)| d.perp(&(p - c)).powi(2))
        .collect();
    if kept.len() < 2 {
        return None;
    }
    Some(LineFit {
        centre: c,
        dir: d,
        rms: (kept.iter().sum::<f64>() / kept.len() as f64).sqrt(),
        inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_with_stray_points_is_found_and_the_strays_left_out() {
        let mut rng = Rng::new(3);
        let mut pts: Vec<Point2<f64>> = (0..200)
            .map(|i| {
                let t = i as f64;
                Point2::new(t, 0.25 * t + 10.0 + 0.2 * rng.normal())
            })
            .collect();
        for i in 0..40 {
            pts.push(Point2::new(i as f64 * 5.0, 80.0 + rng.range(0.0, 50.0)));
        }
        let fit = fit_robust(&pts, 1.0).unwrap();
        let slope = fit.dir.y / fit.dir.x;
        assert!((slope - 0.25).abs() < 0.002, "slope {slope}");
        assert!(fit.distance(&Point2::new(100.0, 35.0)).abs() < 0.1);
        assert_eq!(fit.inliers[..200].iter().filter(|&&k| k).count(), 200);
        assert!(fit.inliers[200..].iter().all(|&k| !k));
        assert!((fit.rms - 0.2).abs() < 0.04, "rms {}", fit.rms);
    }

    #[test]
    fn too_few_or_coincident_points_give_no_line() {
        assert!(fit_robust(&[Point2::new(1.0, 1.0)], 1.0).is_none());
        assert!(fit_robust(&[Point2::new(1.0, 1.0); 10], 1.0).is_none());
    }
}
