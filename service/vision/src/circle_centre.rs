//! Sub-pixel dot centres of a found circle grid: edge points along rays from each centre, an
//! ellipse through them, and the shift from that ellipse's centre to the image of the circle's
//! centre (a circle's image is not centred on the image of its centre under perspective and
//! lens distortion), both taken from the board's plane model.
//! Owns the refinement of one grid's centres; finding and checking the grid is circles.rs'.

use nalgebra::{DMatrix, DVector, Matrix2, Point2, Vector2};
use opencv::core::{Mat, Size, BORDER_REFLECT, CV_32F};
use opencv::prelude::*;

use super::board_plane::{nearest, PlaneModel};
use super::error::VisionError;

/// Rays cast from each centre.
const RAYS: usize = 48;
/// Samples per pixel along a ray.
const SAMPLES_PER_PX: f64 = 4.0;
/// Half-width of the derivative along a ray, pixels.
const DERIVATIVE_HALF_PX: f64 = 0.5;
/// Fewest edge points an ellipse is fitted to.
const MIN_EDGE_POINTS: usize = 16;

/// A grey image as f32 with bilinear sampling (pixel centres at integers).
struct Image {
    data: Vec<f32>,
    w: usize,
    h: usize,
}

impl Image {
    /// `grey` lightly smoothed (JPEG blocks and sensor noise), as f32.
    fn of(grey: &Mat) -> Result<Self, VisionError> {
        let mut f = Mat::default();
        grey.convert_to(&mut f, CV_32F, 1.0, 0.0)?;
        let mut s = Mat::default();
        opencv::imgproc::gaussian_blur(&f, &mut s, Size::new(0, 0), 0.7, 0.7, BORDER_REFLECT)?;
        let s = if s.is_continuous() { s } else { s.try_clone()? };
        Ok(Self {
            data: s.data_typed::<f32>()?.to_vec(),
            w: s.cols().max(0) as usize,
            h: s.rows().max(0) as usize,
        })
    }

    fn at(&self, p: Vector2<f64>) -> Option<f64> {
        // NaN fails both comparisons and is refused with the negatives.
        if p.x.is_nan() || p.y.is_nan() || p.x < 0.0 || p.y < 0.0 {
            return None;
        }
        let (x0, y0) = (p.x as usize, p.y as usize);
        if x0 + 1 >= self.w || y0 + 1 >= self.h {
            return None;
        }
        let (fx, fy) = (p.x - x0 as f64, p.y - y0 as f64);
        let i = y0 * self.w + x0;
        let g = |k: usize| self.data[k] as f64;
        let top = g(i) + (g(i + 1) - g(i)) * fx;
        let bottom = g(i + self.w) + (g(i + self.w + 1) - g(i + self.w)) * fx;
        Some(top + (bottom - top) * fy)
    }
}

/// An ellipse as the conic (x − c)ᵀ M (x − c) = k.
#[derive(Debug, Clone, Copy)]
struct Ellipse {
    centre: Point2<f64>,
    m: Matrix2<f64>,
    k: f64,
}

impl Ellipse {
    fn area(&self) -> f64 {
        std::f64::consts::PI * self.k / self.m.determinant().sqrt()
    }

    /// Approximate distance of `p` from the curve, pixels.
    fn distance(&self, p: Point2<f64>) -> f64 {
        let d = p - self.centre;
        let f = d.dot(&(self.m * d)) - self.k;
        let g = 2.0 * (self.m * d).norm();
        if g > 0.0 {
            f.abs() / g
        } else {
            f64::INFINITY
        }
    }

    /// Least-squares conic a x² + b xy + c y² + d x + e y = 1 through `points`, in coordinates
    /// about `origin` scaled by `scale` for conditioning; `None` unless it is an ellipse.
    fn fit(points: &[Point2<f64>], origin: Point2<f64>, scale: f64) -> Option<Self> {
        if points.len() < 5 || scale <= 0.0 {
            return None;
        }
        let mut a = DMatrix::<f64>::zeros(points.len(), 5);
        for (r, p) in points.iter().enumerate() {
            let (x, y) = ((p.x - origin.x) / scale, (p.y - origin.y) / scale);
            a.row_mut(r).copy_from_slice(&[x * x, x * y, y * y, x, y]);
        }
        let ones = DVector::<f64>::from_element(points.len(), 1.0);
        let q = a.svd(true, true).solve(&ones, 1e-12).ok()?;
        let m = Matrix2::new(q[0], q[1] / 2.0, q[1] / 2.0, q[2]);
        if m.determinant() <= 0.0 {
            return None;
        }
        let c = m.try_inverse()? * Vector2::new(-q[3], -q[4]) / 2.0;
        let k = 1.0 + c.dot(&(m * c));
        if k <= 0.0 || m[(0, 0)].is_nan() || m[(0, 0)] <= 0.0 {
            return None;
        }
        // Back to pixels: x_px = origin + scale · x.
        Some(Self {
            centre: origin + c * scale,
            m: m / (scale * scale),
            k,
        })
    }
}

/// The dot's edge along the segment `from` → `to` (from inside the dot out past its edge):
/// where the grey level crosses half way between the dot's level and the board's on this ray,
/// sub-pixel; with the slope there. The steepest rise (dark dots) or fall (light ones) says
/// roughly where the edge is; the levels come from either side of it, so uneven light over
/// the dot moves no crossing.
fn edge_on_ray(
    img: &Image,
    from: Vector2<f64>,
    to: Vector2<f64>,
    dark_dots: bool,
) -> Option<(Vector2<f64>, f64)> {
    let len = (to - from).norm();
    let n = (len * SAMPLES_PER_PX).ceil() as usize;
    if n < 8 {
        return None;
    }
    let dir = (to - from) / len;
    let step = len / n as f64;
    let sign = if dark_dots { 1.0 } else { -1.0 };
    let profile: Vec<f64> = (0..=n)
        .map(|k| img.at(from + dir * (k as f64 * step)).map(|g| sign * g))
        .collect::<Option<_>>()?;
    let half = ((DERIVATIVE_HALF_PX / step).round() as usize).max(1);
    let slope = |k: usize| (profile[k + half] - profile[k - half]) / (2.0 * half as f64 * step);
    let (best, peak) = (half..=n - half)
        .map(|k| (k, slope(k)))
        .max_by(|a, b| a.1.total_cmp(&b.1))?;
    if best <= half || best >= n - half || peak <= 0.0 {
        return None;
    }
    // The levels: the dot's inside the first 60 % of the way to the edge, the board's from
    // 1.5 px beyond it to the ray's end.
    let mean = |a: usize, b: usize| {
        let s = &profile[a.min(b)..=b.min(n)];
        s.iter().sum::<f64>() / s.len() as f64
    };
    let inside = mean(0, (best as f64 * 0.6) as usize);
    let out_from = best + (1.5 / step).ceil() as usize;
    let outside = if out_from < n {
        mean(out_from, n)
    } else {
        profile[n]
    };
    if outside <= inside {
        return None;
    }
    let level = 0.5 * (inside + outside);
    // The crossing nearest the steepest point.
    let crossing = (0..n)
        .filter(|&k| profile[k] < level && profile[k + 1] >= level)
        .min_by_key(|&k| k.abs_diff(best))?;
    if crossing.abs_diff(best) as f64 * step > 1.5 {
        return None;
    }
    let f = (level - profile[crossing]) / (profile[crossing + 1] - profile[crossing]);
    Some((from + dir * ((crossing as f64 + f) * step), peak))
}

/// Image area per board area at board point (x, y) under `plane`, px² per mm².
fn area_scale(plane: &PlaneModel, x: f64, y: f64) -> Option<f64> {
    let d = 0.01;
    let dx = plane.project(x + d, y)? - plane.project(x - d, y)?;
    let dy = plane.project(x, y + d)? - plane.project(x, y - d)?;
    let s = Matrix2::from_columns(&[dx, dy]).determinant().abs() / (4.0 * d * d);
    (s > 0.0 && s.is_finite()).then_some(s)
}

/// How far the centre of the ellipse fitted to the image of the circle (x, y, radius `r` mm)
/// lies from the image of its centre under `plane`: the model's circle drawn as edge points
/// and fitted as the dots' edges are, so both carry the same shift.
fn rim_shift(plane: &PlaneModel, x: f64, y: f64, r: f64) -> Option<Vector2<f64>> {
    let centre = plane.project(x, y)?;
    let rim: Vec<Point2<f64>> = (0..64)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / 64.0;
            plane.project(x + r * a.cos(), y + r * a.sin())
        })
        .collect::<Option<_>>()?;
    let scale = rim.iter().map(|p| (p - centre).norm()).sum::<f64>() / rim.len() as f64;
    let e = Ellipse::fit(&rim, centre, scale)?;
    Some(centre - e.centre)
}

/// Distance between the nearest two board points, mm.
fn nearest_distance(object: &[[f64; 3]]) -> f64 {
    nearest(object, 0, 1)
        .first()
        .map(|&j| {
            ((object[j][0] - object[0][0]).powi(2) + (object[j][1] - object[0][1]).powi(2)).sqrt()
        })
        .unwrap_or(0.0)
}

/// The ellipse of the dot at board point `o` found at `centre`: edge points on rays that reach
/// `reach` mm over the board (their images under `plane`), fitted.
fn dot_ellipse(
    img: &Image,
    plane: &PlaneModel,
    o: &[f64; 3],
    centre: Point2<f64>,
    reach: f64,
    dark_dots: bool,
) -> Option<Ellipse> {
    let edges: Vec<(Vector2<f64>, f64)> = (0..RAYS)
        .filter_map(|k| {
            let a = std::f64::consts::TAU * k as f64 / RAYS as f64;
            let to = plane.project(o[0] + reach * a.cos(), o[1] + reach * a.sin())?;
            edge_on_ray(img, centre.coords, to.coords, dark_dots)
        })
        .collect();
    fit_edges(&edges, centre)
}

/// Refines the centres of a grid found in `grey` (`object` the board points, mm, same order;
/// `plane` the board's model the grid was checked against): one per input centre, same order.
/// A dot whose edge gives no ellipse keeps its blob centre, shifted as the others are; when no
/// dot gives one, the centres come back unchanged.
pub fn refine(
    grey: &Mat,
    object: &[[f64; 3]],
    centres: &[Point2<f64>],
    dark_dots: bool,
    plane: &PlaneModel,
) -> Result<Vec<Point2<f64>>, VisionError> {
    let unchanged = centres.to_vec();
    let spacing = nearest_distance(object);
    if object.len() != centres.len() || spacing.is_nan() || spacing <= 0.0 {
        return Ok(unchanged);
    }
    let img = Image::of(grey)?;
    // Rays reach half way to the nearest dot on the board: past this dot's edge, short of the next.
    let ellipses: Vec<Option<Ellipse>> = object
        .iter()
        .zip(centres)
        .map(|(o, c)| dot_ellipse(&img, plane, o, *c, 0.5 * spacing, dark_dots))
        .collect();
    // One radius for the board: the median over the dots' ellipses.
    let mut radii: Vec<f64> = ellipses
        .iter()
        .zip(object)
        .filter_map(|(e, o)| {
            let s = area_scale(plane, o[0], o[1])?;
            Some((e.as_ref()?.area() / (std::f64::consts::PI * s)).sqrt())
        })
        .collect();
    if radii.is_empty() {
        return Ok(unchanged);
    }
    radii.sort_by(f64::total_cmp);
    let radius = radii[radii.len() / 2];
    Ok(object
        .iter()
        .zip(centres.iter().zip(&ellipses))
        .map(|(o, (c, e))| {
            let shift = rim_shift(plane, o[0], o[1], radius).unwrap_or_else(Vector2::zeros);
            match e {
                Some(e) => e.centre + shift,
                None => c + shift,
            }
        })
        .collect())
}

/// An ellipse through one dot's edge points: the weak edges (under a third of the median
/// slope: a ray into clutter or glare) and the points far off the first fit left out.
fn fit_edges(edges: &[(Vector2<f64>, f64)], start: Point2<f64>) -> Option<Ellipse> {
    if edges.len() < MIN_EDGE_POINTS {
        return None;
    }
    let mut slopes: Vec<f64> = edges.iter().map(|e| e.1).collect();
    slopes.sort_by(f64::total_cmp);
    let floor = slopes[slopes.len() / 2] / 3.0;
    let mut pts: Vec<Point2<f64>> = edges
        .iter()
        .filter(|e| e.1 >= floor)
        .map(|e| Point2::from(e.0))
        .collect();
    let scale = pts.iter().map(|p| (p - start).norm()).sum::<f64>() / pts.len().max(1) as f64;
    let mut ellipse = Ellipse::fit(&pts, start, scale)?;
    for _ in 0..2 {
        let mut d: Vec<f64> = pts.iter().map(|p| ellipse.distance(*p)).collect();
        d.sort_by(f64::total_cmp);
        let limit = (3.0 * 1.4826 * d[d.len() / 2]).max(0.15);
        pts.retain(|p| ellipse.distance(*p) <= limit);
        if pts.len() < MIN_EDGE_POINTS {
            return None;
        }
        ellipse = Ellipse::fit(&pts, start, scale)?;
    }
    // A centre far from where the blob was is a fit to something else.
    let minor = (ellipse.k / ellipse.m.symmetric_eigenvalues().max()).sqrt();
    ((ellipse.centre - start).norm() <= 0.5 * minor).then_some(ellipse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    use crate::board_plane::{apply, fit_homography};

    /// The centre shift of a circle under a homography in closed form: `h`(centre) − the
    /// centre of the conic H⁻ᵀ C H⁻¹ of the circle's image.
    fn conic_shift(h: &Matrix3<f64>, x: f64, y: f64, r: f64) -> Vector2<f64> {
        let c = Matrix3::new(1.0, 0.0, -x, 0.0, 1.0, -y, -x, -y, x * x + y * y - r * r);
        let hi = h.try_inverse().unwrap();
        let q = hi.transpose() * c * hi;
        let m = Matrix2::new(q[(0, 0)], q[(0, 1)], q[(1, 0)], q[(1, 1)]);
        let centre = m.try_inverse().unwrap() * -Vector2::new(q[(0, 2)], q[(1, 2)]);
        apply(h, x, y).unwrap().coords - centre
    }

    /// A plane model without distortion for homography `h` (fitted to its own points).
    fn model(h: &Matrix3<f64>) -> PlaneModel {
        let object: Vec<[f64; 3]> = (0..16)
            .map(|k| [(k % 4) as f64 * 20.0, (k / 4) as f64 * 20.0, 0.0])
            .collect();
        let image: Vec<Point2<f64>> = object
            .iter()
            .map(|o| apply(h, o[0], o[1]).unwrap())
            .collect();
        assert!(fit_homography(&object, &image).unwrap().is_some());
        crate::board_plane::fit_plane(&object, &image, (640.0, 512.0))
            .unwrap()
            .unwrap()
            .model
    }

    #[test]
    fn the_rim_shift_is_the_conics_and_vanishes_face_on() {
        let tilted = Matrix3::new(2.0, 0.3, 100.0, -0.1, 1.8, 50.0, 2e-3, 1e-3, 1.0);
        let exact = conic_shift(&tilted, 30.0, 40.0, 6.0);
        let rim = rim_shift(&model(&tilted), 30.0, 40.0, 6.0).unwrap();
        assert!(exact.norm() > 0.05, "{exact}");
        assert!(
            (rim - exact).norm() < 1e-3 * exact.norm(),
            "{rim} vs {exact}"
        );
        // Face on (affine): the ellipse's centre is the centre's image.
        let affine = Matrix3::new(2.0, 0.3, 100.0, -0.1, 1.8, 50.0, 0.0, 0.0, 1.0);
        assert!(rim_shift(&model(&affine), 30.0, 40.0, 6.0).unwrap().norm() < 1e-6);
    }

    #[test]
    fn an_ellipse_through_exact_points_has_their_centre() {
        let c = Point2::new(103.3, 47.8);
        let pts: Vec<Point2<f64>> = (0..40)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / 40.0;
                let (x, y) = (7.0 * t.cos(), 4.0 * t.sin());
                let (ct, st) = (0.4f64.cos(), 0.4f64.sin());
                c + Vector2::new(x * ct - y * st, x * st + y * ct)
            })
            .collect();
        let e = Ellipse::fit(&pts, Point2::new(104.0, 47.0), 5.0).unwrap();
        assert!((e.centre - c).norm() < 1e-9);
        assert!((e.area() - std::f64::consts::PI * 28.0).abs() < 1e-6);
        assert!(pts.iter().all(|p| e.distance(*p) < 1e-9));
    }
}
