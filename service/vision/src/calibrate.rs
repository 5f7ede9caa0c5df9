//! Intrinsic calibration from a set of images: decode and detect in parallel, solve with
//! calibrateCameraExtended, drop outlier views and solve again, judge the result. No storage, no HTTP.

use nalgebra::{Matrix3, Point2, Vector3};
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector, CV_64F};
use opencv::prelude::*;
use rayon::prelude::*;
use weldvision_api::{CalibrationOptions, ImageSize, MixedSizes, Pattern, PatternKind};

use super::decode::{decode_grey, DecodeLimits};
use super::detect::detect;
use super::detection::Detection;
use super::error::VisionError;
use weldvision_geometry::covariance::{
    calibration_covariance, CalibrationCovariance, FreeIntrinsics, ViewObservations,
};
use weldvision_geometry::{CameraModel, Rigid};

/// One uploaded image.
pub struct CalibInput<'a> {
    /// File name of the image, naming it in its view outcome and in errors.
    pub file: &'a str,
    /// The image file's encoded bytes (PNG, JPEG, BMP or TIFF).
    pub bytes: &'a [u8],
}

/// What became of one view.
#[derive(Debug, Clone)]
pub struct ViewOutcome {
    /// File name of the uploaded image this view is.
    pub file: String,
    /// Whether the view went into the final solve.
    pub used: bool,
    /// Why the view was left out (size differs, pattern not found, outlier); `None` when used.
    pub reason: Option<String>,
    /// RMS reprojection error of this view, px: from the final solve when used, from the solve that
    /// dropped it as an outlier, else `None`.
    pub error_px: Option<f64>,
    /// Number of pattern points detected in the view (0 when the pattern was not found).
    pub points: usize,
    /// Name of the detector that found the pattern (e.g. `chessboard_classic`, `circles_default`);
    /// `None` when not found.
    pub detector: Option<&'static str>,
    /// Grid-to-camera pose of a used view.
    pub pose: Option<Rigid>,
    /// Detected points (canonical order), for coverage and drawing.
    pub image_points: Vec<Point2<f64>>,
    /// The grid points (mm) they image, same order.
    pub object_points: Vec<[f64; 3]>,
}

/// A note on the result, with a stable code.
#[derive(Debug, Clone, PartialEq)]
pub struct Note {
    /// Stable machine-readable code, e.g. `few_views` or `poor_coverage`.
    pub code: &'static str,
    /// Human-readable explanation of the note.
    pub message: String,
}

/// A solved camera and everything that says how far to trust it.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Size of the images the calibration was solved at, px.
    pub image_size: ImageSize,
    /// Camera matrix: fx, fy, cx, cy in px.
    pub k: Matrix3<f64>,
    /// OpenCV distortion coefficients k1, k2, p1, p2, k3 (then k4, k5, k6 with the rational model).
    pub dist: Vec<f64>,
    /// RMS reprojection error of the final solve over all used views, px.
    pub rms_px: f64,
    /// What became of each uploaded image, in upload order.
    pub views: Vec<ViewOutcome>,
    /// Standard deviations: fx, fy, cx, cy, then one per `dist` term.
    pub std: Vec<f64>,
    /// Where the used views' detected points fell over the image.
    pub coverage: CoverageGrid,
    /// Warnings on the result (`few_views`, `views_rejected`, `poor_coverage`, `fronto_parallel`,
    /// `high_rms`, `unstable_distortion`).
    pub warnings: Vec<Note>,
    /// True when, in any view the pattern was found in, the grid's origin could not be told from
    /// its half-turned twin.
    pub origin_ambiguous: bool,
    /// The solve's covariance (intrinsics and view poses); `None` when the views do not pin it.
    pub covariance: Option<CalibrationCovariance>,
}

/// Corner counts over a grid of image cells.
#[derive(Debug, Clone)]
pub struct CoverageGrid {
    /// Number of cell columns across the image (8).
    pub cols: u32,
    /// Number of cell rows down the image, matched to the image's aspect ratio (at least 1).
    pub rows: u32,
    /// Detected points of the used views in each cell, indexed `[row][col]`.
    pub counts: Vec<Vec<u32>>,
}

impl CoverageGrid {
    /// Share of cells holding at least one point, 0..1.
    pub fn fraction(&self) -> f64 {
        let covered = self.counts.iter().flatten().filter(|&&c| c > 0).count();
        covered as f64 / (self.cols * self.rows) as f64
    }
}

/// Fewest usable views a calibration accepts; fewer than this is `too_few_views`.
pub const MIN_VIEWS: usize = 3;
/// Views below which the result is reported as weakly supported.
pub const RECOMMENDED_VIEWS: usize = 10;

/// Decodes, detects and solves. Per-view failures are reported in `views`, not returned as errors.
pub fn calibrate(
    inputs: &[CalibInput],
    pattern: &Pattern,
    options: &CalibrationOptions,
    limits: &DecodeLimits,
) -> Result<Calibration, VisionError> {
    pattern.validate().map_err(VisionError::InvalidParameter)?;
    if inputs.is_empty() {
        return Err(VisionError::TooFewViews(format!(
            "no images were sent; upload at least {MIN_VIEWS} (better 10–20) views of the pattern in the images field"
        )));
    }
    let images = inputs
        .par_iter()
        .map(|i| decode_grey(i.file, i.bytes, limits))
        .collect::<Result<Vec<Mat>, VisionError>>()?;
    let size = choose_size(inputs, &images, options.mixed_sizes)?;

    let detections: Vec<Result<Option<Detection>, String>> = images
        .par_iter()
        .map(|img| {
            if (img.cols() as u32, img.rows() as u32) != (size.width, size.height) {
                return Err(format!(
                    "image size {}×{} differs from the {size} of the other views",
                    img.cols(),
                    img.rows()
                ));
            }
            detect(img, pattern).map_err(|e| e.to_string())
        })
        .collect();

    let mut views: Vec<ViewOutcome> = Vec::with_capacity(inputs.len());
    let mut found: Vec<(usize, Detection)> = Vec::new();
    for (i, (input, det)) in inputs.iter().zip(detections).enumerate() {
        let mut v = ViewOutcome {
            file: input.file.to_string(),
            used: false,
            reason: None,
            error_px: None,
            points: 0,
            detector: None,
            pose: None,
            image_points: vec![],
            object_points: vec![],
        };
        match det {
            Ok(Some(d)) => {
                v.points = d.image_points.len();
                v.detector = Some(d.detector);
                v.image_points = d.image_points.clone();
                v.object_points = d.object_points.clone();
                found.push((i, d));
            }
            Ok(None) => v.reason = Some(not_found_reason(pattern)),
            Err(reason) => v.reason = Some(reason),
        }
        views.push(v);
    }

    if found.len() < MIN_VIEWS {
        let msg = format!(
            "the {} was found in {} of {} images, and a calibration needs at least {MIN_VIEWS}: {}",
            describe(pattern),
            found.len(),
            inputs.len(),
            if found.is_empty() {
                "check that cols and rows match the pattern and that the whole pattern is in view"
                    .to_string()
            } else {
                "send more views with the whole pattern in the frame".to_string()
            }
        );
        return Err(if found.is_empty() {
            VisionError::PatternNotFound(msg)
        } else {
            VisionError::TooFewViews(msg)
        });
    }

    let origin_ambiguous = found.iter().any(|(_, d)| d.origin_ambiguous);
    let mut active: Vec<usize> = (0..found.len()).collect();
    let mut solution = solve(&found, &active, size, options)?;
    if options.reject_outliers {
        let floor = MIN_VIEWS.max((2 * found.len()).div_ceil(3));
        while let Some(worst) = outlier(&solution.per_view, floor) {
            let (idx, err, median) = worst;
            let view = found[active[idx]].0;
            views[view].reason = Some(format!(
                "reprojection error {err:.3} px is far above the median {median:.3} px of the views (an outlier: blurred, moved or misdetected)"
            ));
            views[view].error_px = Some(err);
            active.remove(idx);
            solution = solve(&found, &active, size, options)?;
        }
    }
    for (j, &a) in active.iter().enumerate() {
        let v = &mut views[found[a].0];
        v.used = true;
        v.reason = None;
        v.error_px = Some(solution.per_view[j]);
        v.pose = Some(solution.poses[j]);
    }

    let coverage = coverage(size, views.iter().filter(|v| v.used));
    let covariance = covariance_of(&solution, &views, options);
    // σ from our covariance where there is one: OpenCV 4.6's stdDeviationsIntrinsics divides the
    // residuals' sum of squares by the number of points, not of coordinates (√2 too large;
    // tests/uncertainty_accuracy.rs shows the spread of repeated calibrations follows ours).
    let std = match &covariance {
        Some(c) => (0..c.intrinsics.nrows())
            .map(|i| c.intrinsics[(i, i)].max(0.0).sqrt())
            .collect(),
        None => solution.std.clone(),
    };
    let mut cal = Calibration {
        image_size: size,
        k: solution.k,
        dist: solution.dist,
        rms_px: solution.rms,
        views,
        std,
        coverage,
        warnings: vec![],
        origin_ambiguous,
        covariance,
    };
    cal.warnings = judge(&cal, options);
    Ok(cal)
}

/// The covariance of the final solve, over the used views with the options' fixed parameters.
fn covariance_of(
    solution: &Solution,
    views: &[ViewOutcome],
    options: &CalibrationOptions,
) -> Option<CalibrationCovariance> {
    let camera = CameraModel::new(solution.k, &solution.dist);
    let free = FreeIntrinsics {
        n_dist: solution.dist.len(),
        fix_aspect: options.fix_aspect_ratio,
        fix_principal_point: options.fix_principal_point,
        zero_tangential: options.zero_tangential,
        fix_k3: options.fix_k3,
    };
    let obs: Vec<ViewObservations> = views
        .iter()
        .filter(|v| v.used)
        .filter_map(|v| {
            Some(ViewObservations {
                pose: v.pose?,
                image: &v.image_points,
                object: &v.object_points,
            })
        })
        .collect();
    calibration_covariance(&camera, free, &obs)
}

fn describe(p: &Pattern) -> String {
    match p.kind {
        PatternKind::Chessboard => format!("{}×{} chessboard (inner corners)", p.cols, p.rows),
        PatternKind::Circles => format!("{}×{} circle grid", p.cols, p.rows),
        PatternKind::AsymmetricCircles => format!("{}×{} asymmetric circle grid", p.cols, p.rows),
        PatternKind::Charuco => format!("{}×{} ChArUco board (squares)", p.cols, p.rows),
    }
}

fn not_found_reason(p: &Pattern) -> String {
    format!(
        "pattern not found: no complete {} in the image",
        describe(p)
    )
}

/// The size the calibration runs at; refuses mixed sizes unless asked to drop the odd ones.
fn choose_size(
    inputs: &[CalibInput],
    images: &[Mat],
    mode: MixedSizes,
) -> Result<ImageSize, VisionError> {
    let sizes: Vec<ImageSize> = images
        .iter()
        .map(|m| ImageSize {
            width: m.cols() as u32,
            height: m.rows() as u32,
        })
        .collect();
    let mut counts: Vec<(ImageSize, usize)> = Vec::new();
    for s in &sizes {
        match counts.iter_mut().find(|(c, _)| c == s) {
            Some((_, n)) => *n += 1,
            None => counts.push((*s, 1)),
        }
    }
    let expected = counts
        .iter()
        .max_by_key(|(_, n)| *n)
        .map(|(s, _)| *s)
        .unwrap_or(sizes[0]);
    if counts.len() > 1 && mode == MixedSizes::Reject {
        let odd = inputs
            .iter()
            .zip(&sizes)
            .filter(|(_, s)| **s != expected)
            .map(|(i, s)| (i.file.to_string(), *s))
            .collect();
        return Err(VisionError::ImageSizeMismatch { expected, odd });
    }
    Ok(expected)
}

struct Solution {
    k: Matrix3<f64>,
    dist: Vec<f64>,
    rms: f64,
    per_view: Vec<f64>,
    std: Vec<f64>,
    poses: Vec<Rigid>,
}

fn flags(options: &CalibrationOptions) -> i32 {
    use opencv::calib3d::*;
    let mut f = 0;
    if options.fix_aspect_ratio {
        f |= CALIB_FIX_ASPECT_RATIO;
    }
    if options.fix_principal_point {
        f |= CALIB_FIX_PRINCIPAL_POINT;
    }
    if options.zero_tangential {
        f |= CALIB_ZERO_TANGENT_DIST;
    }
    if options.fix_k3 {
        f |= CALIB_FIX_K3;
    }
    if options.rational_model {
        f |= CALIB_RATIONAL_MODEL;
    }
    f
}

fn solve(
    found: &[(usize, Detection)],
    active: &[usize],
    size: ImageSize,
    options: &CalibrationOptions,
) -> Result<Solution, VisionError> {
    let object: Vector<Vector<Point3f>> = active
        .iter()
        .map(|&a| found[a].1.cv_object_points())
        .collect();
    let image: Vector<Vector<Point2f>> = active
        .iter()
        .map(|&a| found[a].1.cv_image_points())
        .collect();
    // Identity: with CALIB_FIX_ASPECT_RATIO OpenCV keeps fx/fy = 1 from it.
    let mut k = Mat::eye(3, 3, CV_64F)?.to_mat()?;
    let mut dist = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let mut std_in = Mat::default();
    let mut std_ex = Mat::default();
    let mut per_view = Mat::default();
    // eps 1e-9 instead of OpenCV's DBL_EPSILON: the same solution to the fourth decimal of
    // the RMS in half the iterations (135 → 64 ms for 15 views on Debian's OpenCV 4.6).
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-9,
    )?;
    let rms = opencv::calib3d::calibrate_camera_extended(
        &object,
        &image,
        Size::new(size.width as i32, size.height as i32),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        &mut std_in,
        &mut std_ex,
        &mut per_view,
        flags(options),
        criteria,
    )
    .map_err(|e| VisionError::SolveFailed(e.message))?;
    let mut km = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            km[(r, c)] = *k.at_2d::<f64>(r as i32, c as i32)?;
        }
    }
    let dist_v: Vec<f64> = mat_values(&dist)?;
    let n_dist = if options.rational_model { 8 } else { 5 };
    let dist_v: Vec<f64> = dist_v.into_iter().take(n_dist).collect();
    let std_all = mat_values(&std_in)?;
    let mut std = std_all.iter().take(4).copied().collect::<Vec<_>>();
    std.extend(std_all.iter().skip(4).take(n_dist));
    let poses = rvecs
        .iter()
        .zip(tvecs.iter())
        .map(|(r, t)| {
            let r = mat_values(&r)?;
            let t = mat_values(&t)?;
            Ok(Rigid::from_rodrigues(
                Vector3::new(r[0], r[1], r[2]),
                Vector3::new(t[0], t[1], t[2]),
            ))
        })
        .collect::<Result<Vec<_>, VisionError>>()?;
    if !rms.is_finite() || km.iter().any(|v| !v.is_finite()) {
        return Err(VisionError::SolveFailed("the solver diverged".into()));
    }
    Ok(Solution {
        k: km,
        dist: dist_v,
        rms,
        per_view: mat_values(&per_view)?,
        std,
        poses,
    })
}

/// All values of a continuous f64 Mat, row-major.
fn mat_values(m: &Mat) -> Result<Vec<f64>, VisionError> {
    if m.empty() {
        return Ok(vec![]);
    }
    let mut m64 = Mat::default();
    m.convert_to(&mut m64, CV_64F, 1.0, 0.0)?;
    let m64 = if m64.is_continuous() {
        m64
    } else {
        m64.try_clone()?
    };
    Ok(m64.data_typed::<f64>()?.to_vec())
}

/// The view to drop next: error over 3× the median of the others and 0.5 px above it,
/// never going below `floor` views (the caller keeps at least 2/3 of the views found).
fn outlier(errors: &[f64], floor: usize) -> Option<(usize, f64, f64)> {
    if errors.len() <= floor.max(2) {
        return None;
    }
    let (idx, &worst) = errors
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let mut others: Vec<f64> = errors
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != idx)
        .map(|(_, e)| *e)
        .collect();
    others.sort_by(f64::total_cmp);
    let median = others[others.len() / 2];
    (worst > 3.0 * median && worst > median + 0.5).then_some((idx, worst, median))
}

/// Counts where the used views' points fell, over 8 columns of cells and rows to match.
fn coverage<'a>(size: ImageSize, views: impl Iterator<Item = &'a ViewOutcome>) -> CoverageGrid {
    let cols = 8u32;
    let rows = ((cols as f64 * size.height as f64 / size.width as f64).round() as u32).max(1);
    let mut counts = vec![vec![0u32; cols as usize]; rows as usize];
    for v in views {
        for p in &v.image_points {
            let c = ((p.x + 0.5) / size.width as f64 * cols as f64).floor();
            let r = ((p.y + 0.5) / size.height as f64 * rows as f64).floor();
            if c >= 0.0 && r >= 0.0 && c < cols as f64 && r < rows as f64 {
                counts[r as usize][c as usize] += 1;
            }
        }
    }
    CoverageGrid { cols, rows, counts }
}

const DIST_NAMES: [&str; 8] = ["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"];

/// The warnings a careful engineer would want before trusting the numbers.
fn judge(cal: &Calibration, options: &CalibrationOptions) -> Vec<Note> {
    let mut w = Vec::new();
    let used: Vec<&ViewOutcome> = cal.views.iter().filter(|v| v.used).collect();
    let rejected: Vec<&ViewOutcome> = cal.views.iter().filter(|v| !v.used).collect();
    if used.len() < RECOMMENDED_VIEWS {
        w.push(Note {
            code: "few_views",
            message: format!(
                "only {} views were usable; 10–20 views from different angles give stable intrinsics",
                used.len()
            ),
        });
    }
    if !rejected.is_empty() {
        w.push(Note {
            code: "views_rejected",
            message: format!(
                "{} of {} views were left out: {}",
                rejected.len(),
                cal.views.len(),
                rejected
                    .iter()
                    .map(|v| v.file.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        });
    }
    let frac = cal.coverage.fraction();
    if frac < 0.5 {
        w.push(Note {
            code: "poor_coverage",
            message: format!(
                "the pattern covered only {:.0} % of the image; add views with the pattern near the edges and corners, where distortion is strongest",
                frac * 100.0
            ),
        });
    }
    let max_tilt = used
        .iter()
        .filter_map(|v| v.pose.map(|p| p.tilt_deg()))
        .fold(0.0f64, f64::max);
    if max_tilt < 15.0 {
        w.push(Note {
            code: "fronto_parallel",
            message: format!(
                "every view faces the camera within {max_tilt:.0}°; tilt the pattern 20–45° in some views so the focal length is pinned down"
            ),
        });
    }
    if cal.rms_px > 1.0 {
        w.push(Note {
            code: "high_rms",
            message: format!(
                "the RMS reprojection error is {:.2} px; under 0.5 px is usual for a sharp pattern: check focus, motion blur and the square size",
                cal.rms_px
            ),
        });
    }
    for (i, (&value, &sd)) in cal.dist.iter().zip(cal.std.iter().skip(4)).enumerate() {
        let fixed = (i == 4 && options.fix_k3) || ((i == 2 || i == 3) && options.zero_tangential);
        if !fixed && sd > 0.02 && sd > 0.5 * value.abs() {
            w.push(Note {
                code: "unstable_distortion",
                message: format!(
                    "{} = {value:.4} ± {sd:.4} is not pinned down by these views; add views that put the pattern in the image corners{}",
                    DIST_NAMES[i],
                    if i >= 4 { ", or set fix_k3" } else { "" }
                ),
            });
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_outlier_rule_drops_only_far_views() {
        let drop = |e: &[f64], floor| outlier(e, floor).map(|o| o.0);
        assert_eq!(drop(&[0.2, 0.21, 0.19, 0.2, 2.0], 3), Some(4));
        assert_eq!(drop(&[0.2, 0.21, 0.19, 0.2, 0.5], 3), None);
        assert_eq!(drop(&[0.2, 0.2, 5.0], 3), None, "never below the floor");
        assert_eq!(drop(&[0.2, 0.2, 0.2, 5.0], 4), None);
    }
}
