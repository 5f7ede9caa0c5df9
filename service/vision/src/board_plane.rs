//! The image of a planar board's points: the homography of the board plane, optionally through
//! a lens with one radial term (the division model about the image centre), fitted to found
//! points, with how far each found point lies from it.
//! Owns that model and its fit (pure maths but for OpenCV's findHomography); what the points are is the callers'.

use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use opencv::calib3d;
use opencv::core::{no_array, Point2d, Vector};
use opencv::prelude::*;

use super::error::VisionError;

/// The least-squares homography (all points, no RANSAC: `findHomography` method 0) taking
/// board points `object` (mm, z = 0) to `image` points; `None` when OpenCV finds none.
pub fn fit_homography(
    object: &[[f64; 3]],
    image: &[Point2<f64>],
) -> Result<Option<Matrix3<f64>>, VisionError> {
    if object.len() < 4 || object.len() != image.len() {
        return Ok(None);
    }
    let src: Vector<Point2d> = object.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let dst: Vector<Point2d> = image.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let h = calib3d::find_homography(&src, &dst, &mut no_array(), 0, 3.0)?;
    if h.rows() != 3 || h.cols() != 3 {
        return Ok(None);
    }
    let mut m = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            m[(r, c)] = *h.at_2d::<f64>(r as i32, c as i32)?;
        }
    }
    Ok(m.iter().all(|v| v.is_finite()).then_some(m))
}

/// The image of board point (x, y) under `h`; `None` on the horizon.
pub fn apply(h: &Matrix3<f64>, x: f64, y: f64) -> Option<Point2<f64>> {
    let q = h * Vector3::new(x, y, 1.0);
    (q.z.abs() > 1e-12).then(|| Point2::new(q.x / q.z, q.y / q.z))
}

/// Indices of the `k` board points nearest to point `i` (not `i` itself), nearest first.
pub fn nearest(object: &[[f64; 3]], i: usize, k: usize) -> Vec<usize> {
    let d2 =
        |j: usize| (object[j][0] - object[i][0]).powi(2) + (object[j][1] - object[i][1]).powi(2);
    let mut others: Vec<usize> = (0..object.len()).filter(|&j| j != i).collect();
    others.sort_by(|&a, &b| d2(a).total_cmp(&d2(b)).then(a.cmp(&b)));
    others.truncate(k);
    others
}

/// Board points → image: x = c + u · (1 + λ r²/s²) where u is the homography's image offset
/// from the image centre c and r the distorted radius (the division model's inverse).
#[derive(Debug, Clone, Copy)]
pub struct PlaneModel {
    /// Homography from board points (mm, z = 0) to undistorted image points (px).
    pub h: Matrix3<f64>,
    /// The radial term λ of the division model, r² in units of the half diagonal squared (0: no
    /// distortion).
    pub lambda: f64,
    centre: Vector2<f64>,
    s2: f64,
}

/// A model with how far the found points lie from it, pixels.
#[derive(Debug, Clone, Copy)]
pub struct BoardFit {
    /// The fitted model.
    pub model: PlaneModel,
    /// RMS distance of the found points from the model's images of their board points, px.
    pub rms_px: f64,
    /// Largest distance of a found point from the model's image of its board point, px.
    pub max_px: f64,
}

impl PlaneModel {
    /// The image of board point (x, y); `None` on the horizon or beyond the lens model.
    pub fn project(&self, x: f64, y: f64) -> Option<Point2<f64>> {
        let p = apply(&self.h, x, y)?;
        if self.lambda == 0.0 {
            return Some(p);
        }
        let u = p.coords - self.centre;
        let ru2 = u.norm_squared();
        // r_u = r / (1 + λ r²/s²), solved for r in its stable form.
        let disc = 1.0 - 4.0 * self.lambda * ru2 / self.s2;
        if disc < 0.0 {
            return None;
        }
        let r = 2.0 * ru2.sqrt() / (1.0 + disc.sqrt());
        Some(Point2::from(
            self.centre + u * (1.0 + self.lambda * r * r / self.s2),
        ))
    }

    /// The undistorted position of image point `p` and the model's local scale there.
    fn undistort(&self, p: &Point2<f64>) -> Option<(Point2<f64>, f64)> {
        let d = p.coords - self.centre;
        let g = 1.0 + self.lambda * d.norm_squared() / self.s2;
        (g > 0.1).then(|| (Point2::from(self.centre + d / g), g))
    }

    /// The best homography with this model's λ for the found points, and their residuals
    /// (the undistorted residual times the local scale: distorted pixels, nearly).
    fn refit(
        mut self,
        object: &[[f64; 3]],
        image: &[Point2<f64>],
    ) -> Result<Option<BoardFit>, VisionError> {
        let mut undistorted = Vec::with_capacity(image.len());
        let mut gains = Vec::with_capacity(image.len());
        for p in image {
            let Some((u, g)) = self.undistort(p) else {
                return Ok(None);
            };
            undistorted.push(u);
            gains.push(g);
        }
        let Some(h) = fit_homography(object, &undistorted)? else {
            return Ok(None);
        };
        self.h = h;
        let (mut sum, mut worst) = (0.0, 0.0f64);
        for ((o, u), g) in object.iter().zip(&undistorted).zip(&gains) {
            let Some(q) = apply(&h, o[0], o[1]) else {
                return Ok(None);
            };
            let e = (q - u).norm() * g;
            sum += e * e;
            worst = worst.max(e);
        }
        Ok(Some(BoardFit {
            model: self,
            rms_px: (sum / image.len().max(1) as f64).sqrt(),
            max_px: worst,
        }))
    }
}

/// The plain homography of all points (a lens without distortion) in an image of `size`.
pub fn fit_plane(
    object: &[[f64; 3]],
    image: &[Point2<f64>],
    size: (f64, f64),
) -> Result<Option<BoardFit>, VisionError> {
    with_lambda(object, image, size, 0.0)
}

fn with_lambda(
    object: &[[f64; 3]],
    image: &[Point2<f64>],
    size: (f64, f64),
    lambda: f64,
) -> Result<Option<BoardFit>, VisionError> {
    let s2 = (size.0 * size.0 + size.1 * size.1) / 4.0;
    if s2.is_nan() || s2 <= 0.0 {
        return Ok(None);
    }
    PlaneModel {
        h: Matrix3::identity(),
        lambda,
        centre: Vector2::new((size.0 - 1.0) / 2.0, (size.1 - 1.0) / 2.0),
        s2,
    }
    .refit(object, image)
}

/// The homography through one radial term, λ chosen for the smallest RMS (a scan over
/// λ ∈ [−0.5, 0.5], r² in units of the half diagonal squared, then golden sections).
pub fn fit_plane_radial(
    object: &[[f64; 3]],
    image: &[Point2<f64>],
    size: (f64, f64),
) -> Result<Option<BoardFit>, VisionError> {
    let rms = |f: &Option<BoardFit>| f.as_ref().map_or(f64::INFINITY, |f| f.rms_px);
    let mut best = (0.0, with_lambda(object, image, size, 0.0)?);
    for k in -10..=10 {
        let lambda = 0.05 * k as f64;
        let f = with_lambda(object, image, size, lambda)?;
        if rms(&f) < rms(&best.1) {
            best = (lambda, f);
        }
    }
    if best.1.is_none() {
        return Ok(None);
    }
    let (mut a, mut b) = (best.0 - 0.05, best.0 + 0.05);
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..30 {
        let (x1, x2) = (b - phi * (b - a), a + phi * (b - a));
        if rms(&with_lambda(object, image, size, x1)?) < rms(&with_lambda(object, image, size, x2)?)
        {
            b = x2;
        } else {
            a = x1;
        }
    }
    let f = with_lambda(object, image, size, 0.5 * (a + b))?;
    Ok(if rms(&f) < rms(&best.1) { f } else { best.1 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_radial_model_projects_what_it_undistorts() {
        let h = Matrix3::new(2.1, 0.35, 120.0, -0.2, 1.9, 80.0, 4e-4, -3e-4, 1.0);
        let m = PlaneModel {
            h,
            lambda: -0.12,
            centre: Vector2::new(319.5, 255.5),
            s2: (640.0f64.powi(2) + 512.0f64.powi(2)) / 4.0,
        };
        for (x, y) in [(0.0, 0.0), (40.0, 90.0), (120.0, 10.0)] {
            let p = m.project(x, y).unwrap();
            let (u, _) = m.undistort(&p).unwrap();
            assert!((u - apply(&h, x, y).unwrap()).norm() < 1e-9);
        }
    }
}
