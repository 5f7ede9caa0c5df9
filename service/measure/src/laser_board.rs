//! The light plane from board photos, with no tool pose (the classic board method): each pose's
//! grid → its board plane; the line the laser adds to the board, only inside the board's outline,
//! straight in the undistorted image; its rays met with that board plane; one plane over all
//! poses in the camera frame, with stray points and poses left out (each with a reason), its
//! covariance from the points' scatter and each pose's board uncertainty, and a warning when the
//! camera sees the plane at a shallow angle. Stores nothing.

use nalgebra::{DMatrix, Matrix4, Point2, Vector3};
use opencv::core::{Mat, Vector, CV_8UC1};
use opencv::prelude::*;
use weldvision_api::{LaserImageReport, LaserPlane, LaserPlaneMethod, Model, Pattern, PatternKind};

use crate::convert::{camera_of, covariance_from_api};
use crate::laser_plane::{away_from_camera, camera_frame_plane, LaserError};
use weldvision_geometry::covariance::{pose_covariance, pose_from, pose_vector, sigma_points};
use weldvision_geometry::line_fit::{fit_robust as fit_line, LineFit};
use weldvision_geometry::plane_fit::{fit_least_squares, fit_robust, PlaneFitError};
use weldvision_geometry::{intersect, CameraModel, Plane, Rigid};
use weldvision_vision::laser::board_line::board_line_candidates;
use weldvision_vision::VisionError;

/// Fewest line points on the board a pose must give to count.
const MIN_POINTS: usize = 20;
/// A line point farther than this from its pose's straight line (undistorted) is not the line, px.
const LINE_PX: f64 = 1.5;
/// A 3-D point farther than this many pixels' footprint on the board from the plane is stray.
const PLANE_PX: f64 = 3.0;
/// Poses whose boards all face within this of one another cannot tilt the plane apart from its
/// offset, degrees.
const PARALLEL_DEG: f64 = 3.0;
/// Below this angle between the rays and the light plane, depth from it is weak, degrees.
const WEAK_DEG: f64 = 10.0;
/// A pose's line lying farther off the others' plane than this many times their typical offset
/// (and more than one pixel's footprint) is left out.
const POSE_OUTLIER: f64 = 5.0;

/// One board pose: the photo with the line and, optionally, the same pose with the laser off.
pub struct BoardPhotos {
    /// The laser photo's file name.
    pub file: String,
    /// The SHA-256 of the laser photo's bytes, lower-case hex.
    pub sha256: String,
    /// The laser photo, 8-bit BGR (or grey).
    pub laser: Mat,
    /// The laser-off photo: file name and image (same size and kind).
    pub board: Option<(String, Mat)>,
}

/// What the board method saw, for the caller's recording (camera frame, mm).
pub struct BoardSolve {
    /// Per pose (in the photos' order): its board pose (grid → camera) when the grid was found.
    pub boards: Vec<Option<Rigid>>,
    /// Per pose: the 3-D line points the fit kept.
    pub points: Vec<Vec<Vector3<f64>>>,
    /// The grid's outline grown by its margin, grid frame (mm, z = 0): four corners.
    pub outline_mm: [[f64; 2]; 4],
    /// The fitted light plane, camera frame.
    pub plane: Plane,
}

/// One pose's line on its board.
struct PoseLine {
    board: Rigid,
    board_plane: Plane,
    /// Undistorted normalised rays of the line points kept by the straight-line fit.
    rays: Vec<Vector3<f64>>,
    /// The pose's board covariance (Rodrigues, t), from its grid's residuals.
    cov: Option<DMatrix<f64>>,
}

/// Fits the light plane in the camera frame from photos of the line across the grid at several
/// board poses. `n`, `d` and `elevation_deg` are left `null`: the nozzle frame needs the
/// model's pose ([`crate::laser_plane::in_nozzle`]).
pub fn plane_from_boards(
    model: &Model,
    pattern: &Pattern,
    photos: &[BoardPhotos],
) -> Result<(LaserPlane, BoardSolve), LaserError> {
    let camera = camera_of(model);
    let outline_mm = outline(pattern);
    let intrinsics = model
        .covariance
        .as_ref()
        .and_then(covariance_from_api)
        .filter(|c| c.nrows() == 4 + model.dist.len())
        .unwrap_or_else(|| DMatrix::zeros(4 + model.dist.len(), 4 + model.dist.len()));
    let mut reports = Vec::with_capacity(photos.len());
    let mut lines: Vec<Option<PoseLine>> = Vec::with_capacity(photos.len());
    for photo in photos {
        let mut report = LaserImageReport {
            file: photo.file.clone(),
            sha256: photo.sha256.clone(),
            board_file: photo.board.as_ref().map(|b| b.0.clone()),
            raise_mm: None,
            offset_mm: None,
            points: 0,
            used: 0,
            residual_mm: None,
            reason: None,
            board_outline_px: None,
            line_px: None,
            line_source: None,
        };
        let line = pose_line(
            &camera,
            pattern,
            &outline_mm,
            photo,
            &intrinsics,
            model.dist.len(),
            &mut report,
        )?;
        lines.push(line);
        reports.push(report);
    }
    let usable: Vec<usize> = (0..lines.len()).filter(|&i| lines[i].is_some()).collect();
    if usable.len() < 2 {
        return Err(LaserError::Degenerate(format!(
            "{} of {} pose(s) show the line on the board ({}); the board method needs at least two (better five or more), each with the whole grid in view and the line across it",
            usable.len(),
            photos.len(),
            reasons(&reports)
        )));
    }
    let normals: Vec<Vector3<f64>> = usable
        .iter()
        .filter_map(|&i| lines[i].as_ref().map(|l| l.board_plane.n))
        .collect();
    let spread = normals
        .iter()
        .flat_map(|a| normals.iter().map(move |b| a.angle(b).to_degrees()))
        .fold(0.0, f64::max);
    if spread < PARALLEL_DEG {
        return Err(LaserError::Degenerate(format!(
            "the {} boards face the same way (their planes within {spread:.1}° of one another), so the line's points cannot tilt the plane apart from moving it; tilt the board between photos (by 10° or more, about different axes)",
            usable.len()
        )));
    }
    let mut used: Vec<bool> = lines.iter().map(Option::is_some).collect();
    let footprint = median(
        &lines
            .iter()
            .flatten()
            .map(|l| l.board.t.z.abs() / camera.fx())
            .collect::<Vec<_>>(),
    );
    let threshold = PLANE_PX * footprint;
    let (mut plane, mut fit_cov, mut rms, mut inliers) = fit_all(&lines, &used, threshold)?;
    // Poses whose line lies off the plane the others agree on (a board found wrongly, a board
    // that moved between the two photos): the worst one out while it stands out, at least three
    // kept.
    loop {
        let kept: Vec<usize> = (0..lines.len()).filter(|&i| used[i]).collect();
        if kept.len() <= 3 {
            break;
        }
        let mut offsets = Vec::new();
        for &i in &kept {
            let mut others = used.clone();
            others[i] = false;
            let Ok((p, ..)) = fit_all(&lines, &others, threshold) else {
                continue;
            };
            let pts = pose_points(&lines[i]);
            let mean = pts.iter().map(|x| p.distance(x)).sum::<f64>() / pts.len().max(1) as f64;
            offsets.push((i, mean.abs()));
        }
        let scale = 1.4826 * median(&offsets.iter().map(|o| o.1).collect::<Vec<_>>());
        let Some(&(worst, off)) = offsets.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
            break;
        };
        if off <= (POSE_OUTLIER * scale).max(footprint) {
            break;
        }
        used[worst] = false;
        reports[worst].reason = Some(format!(
            "its line lies {off:.2} mm off the plane the other {} poses agree on (typical {scale:.2} mm): the grid was found wrongly, or the board or laser moved between photos",
            kept.len() - 1
        ));
        (plane, fit_cov, rms, inliers) = fit_all(&lines, &used, threshold)?;
    }
    let plane = away_from_camera(plane);
    let mut points_kept = Vec::with_capacity(lines.len());
    let mut all_kept = Vec::new();
    let mut k = 0;
    for (i, line) in lines.iter().enumerate() {
        let pts = pose_points(line);
        let mut mine = Vec::new();
        for p in pts {
            let keep = used[i] && inliers.get(k).copied().unwrap_or(false);
            if used[i] {
                k += 1;
            }
            if keep {
                mine.push(p);
            }
        }
        let r = &mut reports[i];
        if used[i] {
            r.used = mine.len();
            let d: Vec<f64> = mine.iter().map(|p| plane.distance(p)).collect();
            if !d.is_empty() {
                r.offset_mm = Some(d.iter().sum::<f64>() / d.len() as f64);
                r.residual_mm =
                    Some((d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt());
            }
        }
        all_kept.extend(mine.iter().copied());
        points_kept.push(mine);
    }
    // Each pose's share: with four poses or more, measured, as how far the plane moves without
    // that pose (the delete-one jackknife holds the board's pose error and the line's own error
    // along it, which the points' scatter cannot: a line's points are not independent); with
    // fewer, the boards' pose covariance from their grids' residuals stands in (on rendered
    // boards it states about 1.8 times the pose error there is, so it is the cautious side).
    let covariance = match pose_spread(&lines, &used, &plane) {
        Some(jack) => fit_cov + positive_part(jack - fit_cov),
        None => fit_cov + board_covariance(&lines, &used, &inliers, &plane),
    };
    let found: usize = lines.iter().flatten().map(|l| l.rays.len()).sum();
    let mut result = camera_frame_plane(
        plane,
        &covariance,
        rms,
        &all_kept,
        found - all_kept.len(),
        LaserPlaneMethod::Board,
        reports,
    );
    let sensitivity = depth_per_pixel(&camera, &plane, &all_kept);
    if let Some(angle) = result.ray_angle_deg {
        if angle < WEAK_DEG {
            result.warnings.push(weldvision_api::Warning::new(
                "weak_triangulation",
                format!(
                    "the camera sees the light plane at {angle:.1}° (between its rays and the plane): one pixel of line position moves a point up to {sensitivity:.2} mm at the board's distance, so depths from this plane are {sensitivity:.2} mm per pixel; mount the camera so it sees the plane at 20° or more"
                ),
            ));
        }
    }
    let kept_poses = used.iter().filter(|&&u| u).count();
    if kept_poses < 4 {
        result.warnings.push(weldvision_api::Warning::new(
            "few_poses",
            format!("only {kept_poses} board poses were used; five or more, tilted about different axes, make the plane and its uncertainty trustworthy"),
        ));
    }
    let solve = BoardSolve {
        boards: lines.iter().map(|l| l.as_ref().map(|l| l.board)).collect(),
        points: points_kept,
        outline_mm,
        plane,
    };
    Ok((result, solve))
}

/// One pose: its grid, board plane, outline and line; `None` (with the report's reason) when the
/// grid or the line is not found.
fn pose_line(
    camera: &CameraModel,
    pattern: &Pattern,
    outline_mm: &[[f64; 2]; 4],
    photo: &BoardPhotos,
    intrinsics: &DMatrix<f64>,
    n_dist: usize,
    report: &mut LaserImageReport,
) -> Result<Option<PoseLine>, LaserError> {
    let grid_image = photo.board.as_ref().map_or(&photo.laser, |b| &b.1);
    let Some(det) = find_grid(grid_image, pattern)? else {
        report.reason = Some(format!(
            "the grid was not found in {}; the whole grid must be in view and sharp",
            photo.board.as_ref().map_or(&photo.file, |b| &b.0)
        ));
        return Ok(None);
    };
    let board = weldvision_vision::pose::solve_grid_pose_both(&det, camera)?.pose;
    let n = board.r * Vector3::z();
    let Some(board_plane) = Plane::new(n, n.dot(&board.t)) else {
        report.reason = Some("the grid's pose is degenerate".into());
        return Ok(None);
    };
    let outline_px = outline_image(camera, &board, outline_mm);
    if outline_px.len() < 8 {
        report.reason = Some("the board's outline does not project into the image".into());
        return Ok(None);
    }
    report.board_outline_px = Some(corners(&outline_px));
    let candidates = board_line_candidates(
        &photo.laser,
        photo.board.as_ref().map(|b| &b.1),
        &outline_px,
    )?;
    // Each way of seeing the line gives a straight line through its points (undistorted). The
    // line is the way that sees it along most of the board (over print and paper alike: at
    // least 4/5 of the longest), and of those the most precise one (least RMS / √points: a
    // clipped core or a noisy channel scatters more).
    let fits: Vec<SeenLine> = candidates
        .iter()
        .filter_map(|c| straight(camera, c))
        .collect();
    let longest = fits.iter().map(|f| f.count).max().unwrap_or(0);
    let best = fits
        .into_iter()
        .filter(|f| 5 * f.count >= 4 * longest)
        .min_by(|a, b| a.precision().total_cmp(&b.precision()));
    let Some(SeenLine {
        count,
        fit,
        raw,
        ideal,
        source,
    }) = best
    else {
        report.reason = Some("no line was found on the board".into());
        return Ok(None);
    };
    report.points = count;
    report.line_source = Some(source);
    if count < MIN_POINTS {
        report.reason = Some(format!(
            "only {count} line points on the board (at least {MIN_POINTS}); the line must cross the board clearly"
        ));
        return Ok(None);
    }
    let kept: Vec<usize> = (0..ideal.len()).filter(|&i| fit.inliers[i]).collect();
    let ends = [
        kept.iter()
            .min_by(|&&a, &&b| fit.along(&ideal[a]).total_cmp(&fit.along(&ideal[b]))),
        kept.iter()
            .max_by(|&&a, &&b| fit.along(&ideal[a]).total_cmp(&fit.along(&ideal[b]))),
    ];
    if let [Some(&a), Some(&b)] = ends {
        report.line_px = Some([raw[a], raw[b]]);
    }
    // Only rays that meet the board in front of the camera (all of them, for a board in view).
    let rays = kept
        .iter()
        .map(|&i| Vector3::new(ideal[i].x / camera.fx(), ideal[i].y / camera.fx(), 1.0))
        .filter(|r| intersect(&Vector3::zeros(), r, &board_plane).is_ok())
        .collect();
    let cov = pose_covariance(
        camera,
        n_dist,
        &board,
        &det.image_points,
        &det.object_points,
        intrinsics,
    )
    .map(|j| j.view((4 + n_dist, 4 + n_dist), (6, 6)).into_owned());
    Ok(Some(PoseLine {
        board,
        board_plane,
        rays,
        cov,
    }))
}

/// One way of seeing a pose's line, as a straight line in the undistorted image.
struct SeenLine {
    /// Points on the straight line.
    count: usize,
    fit: LineFit,
    /// The points as found (raw pixels) and undistorted (ideal pixels at fx), same order.
    raw: Vec<[f64; 2]>,
    ideal: Vec<Point2<f64>>,
    /// `source channel`, as the report says it.
    source: String,
}

impl SeenLine {
    /// The line's position error: RMS / √points.
    fn precision(&self) -> f64 {
        self.fit.rms.max(1e-3) / (self.count.max(1) as f64).sqrt()
    }
}

/// A candidate's points undistorted and fitted with a straight line: first within `LINE_PX`,
/// then within three robust σ of that line (points pulled by the print under the line, a
/// square's edge across it, or by a glint stand off it by more than its noise).
fn straight(
    camera: &CameraModel,
    c: &weldvision_vision::laser::board_line::LineCandidate,
) -> Option<SeenLine> {
    let (raw, ideal): (Vec<[f64; 2]>, Vec<Point2<f64>>) = c
        .points
        .iter()
        .filter_map(|p| {
            camera
                .undistort(Point2::new(p[0], p[1]))
                .map(|r| (*p, Point2::new(r.x * camera.fx(), r.y * camera.fx())))
        })
        .unzip();
    let fit = fit_line(&ideal, LINE_PX)?;
    let residuals: Vec<f64> = ideal
        .iter()
        .zip(&fit.inliers)
        .filter(|(_, &k)| k)
        .map(|(p, _)| fit.distance(p).abs())
        .collect();
    let sigma = 1.4826 * median(&residuals);
    let fit = match fit_line(&ideal, (3.0 * sigma).clamp(0.05, LINE_PX)) {
        Some(tight) if tight.inliers.iter().filter(|&&k| k).count() >= MIN_POINTS => tight,
        _ => fit,
    };
    Some(SeenLine {
        count: fit.inliers.iter().filter(|&&k| k).count(),
        fit,
        raw,
        ideal,
        source: format!("{} {}", c.source, c.channel),
    })
}

/// The grid in an 8-bit photo: in grey first, then in each colour channel (a coloured line can
/// break the grid up in grey and vanish in another channel).
fn find_grid(
    image: &Mat,
    pattern: &Pattern,
) -> Result<Option<weldvision_vision::detection::Detection>, LaserError> {
    let mut tries = Vec::new();
    if image.typ() == CV_8UC1 {
        tries.push(image.try_clone().map_err(VisionError::from)?);
    } else {
        let mut grey = Mat::default();
        opencv::imgproc::cvt_color(image, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0)
            .map_err(VisionError::from)?;
        tries.push(grey);
        let mut ch = Vector::<Mat>::new();
        opencv::core::split(image, &mut ch).map_err(VisionError::from)?;
        tries.extend(ch.to_vec().into_iter().rev());
    }
    for t in &tries {
        if let Some(det) = weldvision_vision::detect::detect(t, pattern)? {
            return Ok(Some(det));
        }
    }
    Ok(None)
}

/// The grid's outline grown by its margin, grid frame (mm): a chessboard's (or ChArUco's) outer
/// squares, a circle grid's dots and three quarters of a spacing round them.
fn outline(pattern: &Pattern) -> [[f64; 2]; 4] {
    let s = pattern.square_mm;
    let (c, r) = (pattern.cols as f64 - 1.0, pattern.rows as f64 - 1.0);
    let (w, h, m) = match pattern.kind {
        PatternKind::Chessboard => (c * s, r * s, s),
        PatternKind::Charuco => ((c - 1.0) * s, (r - 1.0) * s, s),
        PatternKind::Circles => (c * s, r * s, 0.75 * s),
        PatternKind::AsymmetricCircles => ((2.0 * c + 1.0) * s, r * s, 0.75 * s),
    };
    [[-m, -m], [w + m, -m], [w + m, h + m], [-m, h + m]]
}

/// The outline's image: each side sampled (the lens bends it), raw pixels.
fn outline_image(camera: &CameraModel, board: &Rigid, outline: &[[f64; 2]; 4]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for k in 0..4 {
        let (a, b) = (outline[k], outline[(k + 1) % 4]);
        for j in 0..16 {
            let t = j as f64 / 16.0;
            let p = Vector3::new(a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), 0.0);
            if let Some(q) = camera.project(&board.apply(&p)) {
                out.push([q.x, q.y]);
            }
        }
    }
    out
}

/// The four corners of a sampled outline (every 16th point).
fn corners(outline: &[[f64; 2]]) -> Vec<[f64; 2]> {
    outline.iter().step_by(16).copied().collect()
}

/// A pose's line points on its board plane, camera frame (none for a pose without a line).
fn pose_points(line: &Option<PoseLine>) -> Vec<Vector3<f64>> {
    let Some(l) = line else {
        return Vec::new();
    };
    points_on(&l.rays, &l.board_plane)
}

fn points_on(rays: &[Vector3<f64>], plane: &Plane) -> Vec<Vector3<f64>> {
    rays.iter()
        .filter_map(|r| intersect(&Vector3::zeros(), r, plane).ok())
        .collect()
}

/// The robust plane through the used poses' points: (plane, covariance, rms, inliers over the
/// used poses' points in order).
fn fit_all(
    lines: &[Option<PoseLine>],
    used: &[bool],
    threshold: f64,
) -> Result<(Plane, Matrix4<f64>, f64, Vec<bool>), LaserError> {
    let pts: Vec<Vector3<f64>> = lines
        .iter()
        .zip(used)
        .filter(|(_, &u)| u)
        .flat_map(|(l, _)| pose_points(l))
        .collect();
    let fit = fit_robust(&pts, threshold, 0.05 * threshold).map_err(|e| match e {
        PlaneFitError::Collinear { .. } => LaserError::Degenerate(format!(
            "{e}: the lines of all poses fall on one line in space; move or tilt the board between photos"
        )),
        e => LaserError::Degenerate(format!(
            "{e}: the poses' lines do not agree on one plane; check that the laser did not move between photos"
        )),
    })?;
    Ok((fit.plane, fit.covariance, fit.rms, fit.inliers))
}

/// The plane's (n, d) covariance from the boards' pose uncertainty: each pose's board moved ±1 σ
/// along each principal direction of its covariance, the plane refitted through the same points
/// (least squares over the kept ones), the half-differences squared summed.
fn board_covariance(
    lines: &[Option<PoseLine>],
    used: &[bool],
    inliers: &[bool],
    plane: &Plane,
) -> Matrix4<f64> {
    // Each used pose's kept rays.
    let mut kept: Vec<Vec<Vector3<f64>>> = Vec::new();
    let mut k = 0;
    for (line, &u) in lines.iter().zip(used) {
        let mut mine = Vec::new();
        if let (Some(l), true) = (line, u) {
            for r in &l.rays {
                if inliers.get(k).copied().unwrap_or(false) {
                    mine.push(*r);
                }
                k += 1;
            }
        }
        kept.push(mine);
    }
    let fit_with = |moved: usize, board: &Rigid| -> Option<Plane> {
        let mut pts = Vec::new();
        for (i, line) in lines.iter().enumerate() {
            let Some(l) = line else { continue };
            if !used[i] {
                continue;
            }
            let bp = if i == moved {
                let n = board.r * Vector3::z();
                Plane::new(n, n.dot(&board.t))?
            } else {
                l.board_plane
            };
            pts.extend(points_on(&kept[i], &bp));
        }
        let (p, _) = fit_least_squares(&pts)?;
        Some(if p.n.dot(&plane.n) < 0.0 {
            Plane { n: -p.n, d: -p.d }
        } else {
            p
        })
    };
    let mut cov = Matrix4::zeros();
    for (i, line) in lines.iter().enumerate() {
        let Some(l) = line else { continue };
        let Some(c) = l.cov.as_ref().filter(|_| used[i]) else {
            continue;
        };
        let v = pose_vector(&l.board);
        for s in sigma_points(c) {
            let at = |sign: f64| {
                let w: Vec<f64> = (0..6).map(|j| v[j] + sign * s[j]).collect();
                fit_with(i, &pose_from(&w))
            };
            if let (Some(a), Some(b)) = (at(1.0), at(-1.0)) {
                let h = nalgebra::Vector4::new(
                    (a.n.x - b.n.x) / 2.0,
                    (a.n.y - b.n.y) / 2.0,
                    (a.n.z - b.n.z) / 2.0,
                    (a.d - b.d) / 2.0,
                );
                cov += h * h.transpose();
            }
        }
    }
    cov
}

/// The delete-one-pose jackknife covariance of the plane's (n, d): `None` with fewer than four
/// used poses (too unsteady).
fn pose_spread(lines: &[Option<PoseLine>], used: &[bool], plane: &Plane) -> Option<Matrix4<f64>> {
    let kept: Vec<usize> = (0..lines.len()).filter(|&i| used[i]).collect();
    if kept.len() < 4 {
        return None;
    }
    let p = kept.len() as f64;
    let mut fits = Vec::new();
    for &i in &kept {
        let pts: Vec<Vector3<f64>> = kept
            .iter()
            .filter(|&&j| j != i)
            .flat_map(|&j| pose_points(&lines[j]))
            .collect();
        let (f, _) = fit_least_squares(&pts)?;
        let f = if f.n.dot(&plane.n) < 0.0 {
            Plane { n: -f.n, d: -f.d }
        } else {
            f
        };
        fits.push(nalgebra::Vector4::new(f.n.x, f.n.y, f.n.z, f.d));
    }
    let mean = fits.iter().fold(nalgebra::Vector4::zeros(), |a, f| a + f) / p;
    Some(
        fits.iter().fold(Matrix4::zeros(), |a, f| {
            a + (f - mean) * (f - mean).transpose()
        }) * ((p - 1.0) / p),
    )
}

/// The positive semi-definite part of a symmetric matrix (its negative eigenvalues set to 0).
fn positive_part(m: Matrix4<f64>) -> Matrix4<f64> {
    let e = ((m + m.transpose()) * 0.5).symmetric_eigen();
    let kept = Matrix4::from_diagonal(&e.eigenvalues.map(|v| v.max(0.0)));
    e.eigenvectors * kept * e.eigenvectors.transpose()
}

/// How far one pixel of line position moves a point on the light plane, mm: at each of up to 64
/// of the kept points, the worse of a step along x and along y; the median over them.
fn depth_per_pixel(camera: &CameraModel, plane: &Plane, points: &[Vector3<f64>]) -> f64 {
    let step = (points.len() / 64).max(1);
    let moved: Vec<f64> = points
        .iter()
        .step_by(step)
        .filter_map(|p| {
            let q = camera.project(p)?;
            Some(
                [(1.0, 0.0), (0.0, 1.0)]
                    .iter()
                    .filter_map(|(dx, dy)| {
                        let r = camera.undistort(Point2::new(q.x + dx, q.y + dy))?;
                        let x = intersect(&Vector3::zeros(), &Vector3::new(r.x, r.y, 1.0), plane)
                            .ok()?;
                        Some((x - p).norm())
                    })
                    .fold(0.0, f64::max),
            )
        })
        .collect();
    median(&moved)
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// The poses' reasons, for a refusal.
fn reasons(reports: &[LaserImageReport]) -> String {
    reports
        .iter()
        .filter_map(|r| r.reason.as_ref().map(|why| format!("{}: {why}", r.file)))
        .collect::<Vec<_>>()
        .join("; ")
}
