//! Circle-grid detection: OpenCV's grid finder over blob detectors in a fixed order, the first
//! grid the board plane explains kept, its centres refined on the dots' edges, canonical order.
//! Owns the order of attempts, the geometric check and the detector names; the refinement is circle_centre.rs.

use nalgebra::Point2;
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Ptr, Size, Vector};
use opencv::features2d::{Feature2D, SimpleBlobDetector, SimpleBlobDetector_Params};
use opencv::prelude::*;
use weldvision_api::{Pattern, PatternKind};

use super::board_plane::{fit_plane, fit_plane_radial, BoardFit};
use super::circle_centre;
use super::detection::{grid_object_points, Detection};
use super::error::VisionError;
use super::grid_order;

/// Farthest a found centre may lie from where the board plane puts it, pixels.
pub const MAX_RESIDUAL_PX: f64 = 1.0;

/// One way of looking for the grid, tried in this order until one passes the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attempt {
    /// OpenCV's own default blob detector: what `cv2.findCirclesGrid` uses.
    Default,
    /// Small and large dots: area from 9 px to a grid cell's share of the image, thresholds
    /// from 10 (dark views), the shape filters kept.
    Relaxed,
    /// Light dots on a dark board.
    Inverted,
    /// OpenCV's clustering grid finder (steep perspective) over the default blobs.
    Clustering,
}

impl Attempt {
    /// Every attempt, in the order they are tried.
    pub const ORDER: [Attempt; 4] = [
        Attempt::Default,
        Attempt::Relaxed,
        Attempt::Inverted,
        Attempt::Clustering,
    ];

    /// The name a view reports in `detector`.
    pub fn name(self) -> &'static str {
        match self {
            Attempt::Default => "circles_default",
            Attempt::Relaxed => "circles_relaxed",
            Attempt::Inverted => "circles_inverted",
            Attempt::Clustering => "circles_clustering",
        }
    }

    fn blob_params(
        self,
        grey: &Mat,
        pattern: &Pattern,
    ) -> opencv::Result<SimpleBlobDetector_Params> {
        let mut p = SimpleBlobDetector_Params::default()?;
        match self {
            Attempt::Default | Attempt::Clustering => {}
            Attempt::Relaxed => {
                p.min_area = 9.0;
                p.max_area = (grey.cols() * grey.rows()) as f32
                    / (pattern.cols * pattern.rows).max(1) as f32;
                p.min_threshold = 10.0;
                p.max_threshold = 230.0;
            }
            Attempt::Inverted => p.blob_color = 255,
        }
        Ok(p)
    }

    /// Whether the dots are darker than the board.
    fn dark_dots(self) -> bool {
        self != Attempt::Inverted
    }

    /// OpenCV's grid search with this attempt's blobs: the centres in OpenCV's order.
    fn find(self, grey: &Mat, pattern: &Pattern) -> Result<Option<Vec<Point2<f64>>>, VisionError> {
        let mut flags = if pattern.kind == PatternKind::AsymmetricCircles {
            calib3d::CALIB_CB_ASYMMETRIC_GRID
        } else {
            calib3d::CALIB_CB_SYMMETRIC_GRID
        };
        if self == Attempt::Clustering {
            flags |= calib3d::CALIB_CB_CLUSTERING;
        }
        let blob: Ptr<Feature2D> =
            SimpleBlobDetector::create(self.blob_params(grey, pattern)?)?.into();
        let size = Size::new(pattern.cols as i32, pattern.rows as i32);
        let mut centres = Vector::<Point2f>::new();
        // A null detector would make OpenCV read the image as a list of candidate points.
        if !calib3d::find_circles_grid(grey, size, &mut centres, flags, Some(&blob))?
            || centres.len() != pattern.point_count()
        {
            return Ok(None);
        }
        Ok(Some(
            centres
                .iter()
                .map(|p| Point2::new(p.x as f64, p.y as f64))
                .collect(),
        ))
    }
}

/// Which centres a detection reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Centres {
    /// OpenCV's blob centres as found.
    Blobs,
    /// Ellipses fitted to the dots' edges, shifted to the images of the circles' centres
    /// (circle_centre.rs).
    Refined,
}

/// Finds a circle grid in `grey` with refined centres, in the canonical order of API.md.
pub fn circles(grey: &Mat, pattern: &Pattern) -> Result<Option<Detection>, VisionError> {
    circles_with(grey, pattern, Centres::Refined)
}

/// [`circles`] with the choice of centres (blob centres for comparisons).
pub fn circles_with(
    grey: &Mat,
    pattern: &Pattern,
    centres: Centres,
) -> Result<Option<Detection>, VisionError> {
    let object = grid_object_points(pattern);
    for attempt in Attempt::ORDER {
        let Some(found) = attempt.find(grey, pattern)? else {
            continue;
        };
        let size = (grey.cols() as f64, grey.rows() as f64);
        let Some(plane) = grid_fits_plane(&object, &found, size)? else {
            continue;
        };
        let mut points = match centres {
            Centres::Blobs => found,
            Centres::Refined => {
                circle_centre::refine(grey, &object, &found, attempt.dark_dots(), &plane.model)?
            }
        };
        if pattern.kind != PatternKind::AsymmetricCircles {
            grid_order::make_right_handed(
                &mut points,
                pattern.cols as usize,
                pattern.rows as usize,
            );
        }
        return Ok(Some(Detection {
            image_points: points,
            object_points: object,
            detector: attempt.name(),
            origin_ambiguous: true,
        }));
    }
    Ok(None)
}

/// The model of the board plane a found grid fits within [`MAX_RESIDUAL_PX`] at every centre,
/// in an image of `size` (w, h): the one homography of all points, or, where the lens bends
/// the board, that homography through one radial term. `None`: the grid is not a board plane.
pub fn grid_fits_plane(
    object: &[[f64; 3]],
    image: &[Point2<f64>],
    size: (f64, f64),
) -> Result<Option<BoardFit>, VisionError> {
    if object.len() != image.len() || image.iter().any(|p| !p.x.is_finite() || !p.y.is_finite()) {
        return Ok(None);
    }
    let fits = |f: &BoardFit| f.max_px <= MAX_RESIDUAL_PX;
    if let Some(f) = fit_plane(object, image, size)?.filter(fits) {
        return Ok(Some(f));
    }
    Ok(fit_plane_radial(object, image, size)?.filter(fits))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn pattern(kind: PatternKind, cols: u32, rows: u32) -> Pattern {
        Pattern {
            kind,
            cols,
            rows,
            square_mm: 15.0,
            marker_mm: None,
            dictionary: None,
        }
    }

    const SIZE: (f64, f64) = (1024.0, 768.0);

    /// The grid seen tilted by 35° through the wide-angle test camera (k1 = −0.3), or the same
    /// camera without distortion, filling most of the image.
    fn projected(object: &[[f64; 3]], distorted: bool) -> Vec<Point2<f64>> {
        let (mut camera, _, _) = weldvision_synth::calib::wide_angle_camera();
        if !distorted {
            camera.dist = [0.0; 8];
        }
        let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.6)
            * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), 0.3);
        let pose = weldvision_geometry::Rigid::new(
            *r.matrix(),
            nalgebra::Vector3::new(-60.0, -70.0, 260.0),
        );
        let image: Vec<Point2<f64>> = object
            .iter()
            .map(|o| {
                camera
                    .project(&pose.apply(&nalgebra::Vector3::new(o[0], o[1], 0.0)))
                    .unwrap()
            })
            .collect();
        let inside = |p: &Point2<f64>| p.x > 0.0 && p.y > 0.0 && p.x < SIZE.0 && p.y < SIZE.1;
        assert!(image.iter().all(inside), "the board leaves the image");
        image
    }

    #[test]
    fn a_plane_grid_passes_and_one_centre_moved_3_px_fails() {
        for p in [
            pattern(PatternKind::AsymmetricCircles, 4, 11),
            pattern(PatternKind::Circles, 7, 6),
        ] {
            let object = grid_object_points(&p);
            for bent in [false, true] {
                let mut image = projected(&object, bent);
                let fit = grid_fits_plane(&object, &image, SIZE).unwrap();
                assert!(
                    fit.is_some_and(|f| f.max_px < 0.1),
                    "{:?} bent {bent}: {fit:?}",
                    p.kind
                );
                // Anywhere on the board: a corner, an edge, the middle.
                for i in [0, p.cols as usize + 1, object.len() / 2, object.len() - 1] {
                    let keep = image[i];
                    image[i] += Vector2::new(3.0 * 0.6, -3.0 * 0.8);
                    let fit = grid_fits_plane(&object, &image, SIZE).unwrap();
                    assert!(fit.is_none(), "{:?} bent {bent} point {i}: {fit:?}", p.kind);
                    image[i] = keep;
                }
            }
        }
    }

    #[test]
    fn the_plain_homography_alone_would_refuse_a_bent_board() {
        let object = grid_object_points(&pattern(PatternKind::AsymmetricCircles, 4, 11));
        let image = projected(&object, true);
        let plain = fit_plane(&object, &image, SIZE).unwrap().unwrap();
        assert!(plain.max_px > 2.0 * MAX_RESIDUAL_PX, "{plain:?}");
        let fit = grid_fits_plane(&object, &image, SIZE).unwrap().unwrap();
        assert!(fit.model.lambda < -0.05 && fit.max_px < 0.1, "{fit:?}");
    }

    #[test]
    fn two_centres_swapped_fail() {
        let object = grid_object_points(&pattern(PatternKind::AsymmetricCircles, 4, 11));
        let mut image = projected(&object, false);
        image.swap(5, 6);
        assert!(grid_fits_plane(&object, &image, SIZE).unwrap().is_none());
    }
}
