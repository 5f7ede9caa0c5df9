//! A pattern found in one view, and the grid-frame points a full grid has: what every
//! detector (chessboard, circle grids, ChArUco) answers with.

use nalgebra::Point2;
use opencv::core::{Point2f, Point3f, Vector};
use weldvision_api::{Pattern, PatternKind};

/// A pattern found in a view: image points and the grid-frame points (mm) they image.
#[derive(Debug, Clone)]
pub struct Detection {
    /// Image positions of the found points, px.
    pub image_points: Vec<Point2<f64>>,
    /// Grid-frame positions (mm, z = 0) of the same points, in the same order.
    pub object_points: Vec<[f64; 3]>,
    /// Name of the detector that found the pattern (e.g. `chessboard_sb`, `circles_relaxed`,
    /// `charuco`).
    pub detector: &'static str,
    /// True when the grid's origin could not be told from its half-turned twin.
    pub origin_ambiguous: bool,
}

impl Detection {
    /// The image points as OpenCV `Point2f`s (px), for calib3d calls.
    pub fn cv_image_points(&self) -> Vector<Point2f> {
        self.image_points
            .iter()
            .map(|p| Point2f::new(p.x as f32, p.y as f32))
            .collect()
    }
    /// The grid-frame points as OpenCV `Point3f`s (mm), for calib3d calls.
    pub fn cv_object_points(&self) -> Vector<Point3f> {
        self.object_points
            .iter()
            .map(|p| Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect()
    }
}

/// Grid-frame positions (mm) of the points of a full `cols` × `rows` grid, row-major.
pub fn grid_object_points(pattern: &Pattern) -> Vec<[f64; 3]> {
    let s = pattern.square_mm;
    let asym = pattern.kind == PatternKind::AsymmetricCircles;
    (0..pattern.rows)
        .flat_map(|r| {
            (0..pattern.cols).map(move |c| {
                let x = if asym {
                    (2 * c + r % 2) as f64
                } else {
                    c as f64
                };
                [x * s, r as f64 * s, 0.0]
            })
        })
        .collect()
}
