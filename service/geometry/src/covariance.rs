//! How far to trust a solved camera: the covariance of a calibration's parameters from the
//! Jacobian of its reprojection at the solution (σ²·(JᵀJ)⁻¹ with σ² from the residuals), the
//! intrinsics' marginal, the expected projection uncertainty of a point (mrcal's propagation:
//! the point is held fixed relative to the calibration boards, not to the camera), and the joint
//! covariance of a grid pose solved with uncertain intrinsics. Pure maths, no OpenCV.

use std::ops::AddAssign;

use nalgebra::{DMatrix, DVector, Matrix2, Point2, SymmetricEigen, Vector3};

use super::{CameraModel, Rigid};

/// Names of the intrinsic parameters, in the order of every parameter vector here.
pub const INTRINSIC_NAMES: [&str; 12] = [
    "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
];
/// Names of a pose's parameters: the grid → camera Rodrigues vector and translation (mm).
pub const POSE_NAMES: [&str; 6] = ["rx", "ry", "rz", "tx", "ty", "tz"];

/// Which intrinsics a solve moved (the rest were held: fixed aspect ratio, principal point, …).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreeIntrinsics {
    /// Distortion terms in the model: 5 (k1 k2 p1 p2 k3) or 8 (rational).
    pub n_dist: usize,
    /// fx / fy held at its start value: fx and fy move together.
    pub fix_aspect: bool,
    /// cx, cy held at their start values (no variance).
    pub fix_principal_point: bool,
    /// p1, p2 held at zero (OpenCV's `CALIB_ZERO_TANGENT_DIST`).
    pub zero_tangential: bool,
    /// k3 held at its start value (OpenCV's `CALIB_FIX_K3`).
    pub fix_k3: bool,
}

impl FreeIntrinsics {
    /// Every intrinsic free, `n_dist` distortion terms.
    pub fn all(n_dist: usize) -> Self {
        Self {
            n_dist,
            fix_aspect: false,
            fix_principal_point: false,
            zero_tangential: false,
            fix_k3: false,
        }
    }

    /// Length of the full intrinsic vector (fx fy cx cy + distortion).
    pub fn n_full(&self) -> usize {
        4 + self.n_dist
    }

    /// E (full × free): a step of the free parameters moves the full vector by E · step.
    fn expand(&self, camera: &CameraModel) -> DMatrix<f64> {
        let mut cols: Vec<DVector<f64>> = Vec::new();
        let n = self.n_full();
        let unit = |i: usize| {
            let mut v = DVector::zeros(n);
            v[i] = 1.0;
            v
        };
        if self.fix_aspect {
            // fx = a · fy: one focal parameter, fy.
            let mut v = DVector::zeros(n);
            v[0] = camera.fx() / camera.fy();
            v[1] = 1.0;
            cols.push(v);
        } else {
            cols.push(unit(0));
            cols.push(unit(1));
        }
        if !self.fix_principal_point {
            cols.push(unit(2));
            cols.push(unit(3));
        }
        for d in 0..self.n_dist {
            let fixed = ((d == 2 || d == 3) && self.zero_tangential) || (d == 4 && self.fix_k3);
            if !fixed {
                cols.push(unit(4 + d));
            }
        }
        DMatrix::from_columns(&cols)
    }
}

/// The intrinsic vector of `camera` with `n_dist` distortion terms.
pub fn intrinsics_vector(camera: &CameraModel, n_dist: usize) -> DVector<f64> {
    let mut v = DVector::zeros(4 + n_dist);
    v[0] = camera.fx();
    v[1] = camera.fy();
    v[2] = camera.cx();
    v[3] = camera.cy();
    for d in 0..n_dist.min(8) {
        v[4 + d] = camera.dist[d];
    }
    v
}

/// The camera of an intrinsic vector (skew zero).
pub fn camera_from(v: &[f64]) -> CameraModel {
    let k = nalgebra::Matrix3::new(v[0], 0.0, v[2], 0.0, v[1], v[3], 0.0, 0.0, 1.0);
    CameraModel::new(k, &v[4.min(v.len())..])
}

/// A pose's parameter vector: Rodrigues vector, then translation.
pub fn pose_vector(pose: &Rigid) -> [f64; 6] {
    let r = pose.rodrigues();
    [r.x, r.y, r.z, pose.t.x, pose.t.y, pose.t.z]
}

/// The pose of a parameter vector.
pub fn pose_from(v: &[f64]) -> Rigid {
    Rigid::from_rodrigues(
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

/// One grid point's projection and its derivatives: 2 × intrinsics (full) and 2 × 6 (pose).
struct Projection {
    q: Point2<f64>,
    d_intrinsics: DMatrix<f64>,
    d_pose: DMatrix<f64>,
}

/// Central-difference derivatives of the projection of grid point `x` seen with `pose`.
fn project_with_jacobian(
    camera: &CameraModel,
    n_dist: usize,
    pose: &Rigid,
    x: &Vector3<f64>,
) -> Option<Projection> {
    let q = camera.project(&pose.apply(x))?;
    let theta = intrinsics_vector(camera, n_dist);
    let mut d_intrinsics = DMatrix::zeros(2, theta.len());
    for j in 0..theta.len() {
        // Pixels for fx…cy (linear in them), normalised units for distortion terms.
        let h = if j < 4 { 1e-3 } else { 1e-6 };
        let mut plus = theta.clone();
        plus[j] += h;
        let mut minus = theta.clone();
        minus[j] -= h;
        let p = camera_from(plus.as_slice()).project(&pose.apply(x))?;
        let m = camera_from(minus.as_slice()).project(&pose.apply(x))?;
        d_intrinsics[(0, j)] = (p.x - m.x) / (2.0 * h);
        d_intrinsics[(1, j)] = (p.y - m.y) / (2.0 * h);
    }
    let pv = pose_vector(pose);
    let mut d_pose = DMatrix::zeros(2, 6);
    for j in 0..6 {
        let h = if j < 3 {
            1e-7
        } else {
            1e-5 * pose.t.norm().max(1.0)
        };
        let mut plus = pv;
        plus[j] += h;
        let mut minus = pv;
        minus[j] -= h;
        let p = camera.project(&pose_from(&plus).apply(x))?;
        let m = camera.project(&pose_from(&minus).apply(x))?;
        d_pose[(0, j)] = (p.x - m.x) / (2.0 * h);
        d_pose[(1, j)] = (p.y - m.y) / (2.0 * h);
    }
    Some(Projection {
        q,
        d_intrinsics,
        d_pose,
    })
}

/// One used calibration view: its solved pose and its points.
pub struct ViewObservations<'a> {
    /// The view's solved grid → camera transform T_CW (x_C = R · x_W + t, mm).
    pub pose: Rigid,
    /// The detected pattern points as imaged (distorted), px, one per `object` point.
    pub image: &'a [Point2<f64>],
    /// The pattern's points in the grid frame W, mm, in the order of `image`.
    pub object: &'a [[f64; 3]],
}

/// A calibration's covariance, with what is needed to propagate it.
#[derive(Debug, Clone)]
pub struct CalibrationCovariance {
    /// Standard deviation of one point's reprojection (per coordinate), px, from the residuals.
    pub sigma_px: f64,
    /// Covariance of the full intrinsic vector (fx fy cx cy dist…), marginal over the view poses.
    pub intrinsics: DMatrix<f64>,
    /// Covariance of the free parameters and every view's pose (free intrinsics first).
    full: DMatrix<f64>,
    expand: DMatrix<f64>,
    poses: Vec<Rigid>,
    camera: CameraModel,
    n_dist: usize,
}

/// σ²·(JᵀJ)⁻¹ of a calibration at its solution; `None` when the views do not determine it.
pub fn calibration_covariance(
    camera: &CameraModel,
    free: FreeIntrinsics,
    views: &[ViewObservations],
) -> Option<CalibrationCovariance> {
    let expand = free.expand(camera);
    let nf = expand.ncols();
    let p = nf + 6 * views.len();
    let mut normal = DMatrix::<f64>::zeros(p, p);
    let mut rss = 0.0;
    let mut residuals = 0usize;
    for (i, view) in views.iter().enumerate() {
        let o = nf + 6 * i;
        for (q_obs, x) in view.image.iter().zip(view.object) {
            let proj = project_with_jacobian(camera, free.n_dist, &view.pose, &Vector3::from(*x))?;
            let ji = &proj.d_intrinsics * &expand;
            let jp = &proj.d_pose;
            rss += (proj.q - q_obs).norm_squared();
            residuals += 2;
            normal
                .view_mut((0, 0), (nf, nf))
                .add_assign(&(ji.transpose() * &ji));
            let cross = ji.transpose() * jp;
            normal.view_mut((0, o), (nf, 6)).add_assign(&cross);
            normal
                .view_mut((o, 0), (6, nf))
                .add_assign(&cross.transpose());
            normal
                .view_mut((o, o), (6, 6))
                .add_assign(&(jp.transpose() * jp));
        }
    }
    if residuals <= p {
        return None;
    }
    let sigma2 = rss / (residuals - p) as f64;
    let full = normal.cholesky()?.inverse() * sigma2;
    let marginal_free = full.view((0, 0), (nf, nf)).into_owned();
    let intrinsics = &expand * marginal_free * expand.transpose();
    if intrinsics.iter().any(|v| !v.is_finite()) {
        return None;
    }
    Some(CalibrationCovariance {
        sigma_px: sigma2.sqrt(),
        intrinsics,
        full,
        expand,
        poses: views.iter().map(|v| v.pose).collect(),
        camera: camera.clone(),
        n_dist: free.n_dist,
    })
}

/// Standard deviation in the worst direction of a 2 × 2 pixel covariance.
pub fn worst_direction(cov: &Matrix2<f64>) -> f64 {
    let e = SymmetricEigen::new(*cov);
    e.eigenvalues.max().max(0.0).sqrt()
}

impl CalibrationCovariance {
    /// Expected uncertainty (px, worst direction) of where the calibrated camera projects the
    /// point it sees at pixel `q` and depth `z_mm`, the point held fixed relative to the
    /// calibration boards (their mean frame), as mrcal does: what moving the intrinsics does is
    /// partly undone by the view poses moving with them.
    pub fn projection_u_px(&self, q: Point2<f64>, z_mm: f64) -> Option<f64> {
        let ray = self.camera.undistort(q)?;
        let p_cam = Vector3::new(ray.x, ray.y, 1.0) * z_mm;
        let nf = self.expand.ncols();
        let v = self.poses.len() as f64;
        let mut j = DMatrix::<f64>::zeros(2, self.full.nrows());
        for (i, pose) in self.poses.iter().enumerate() {
            let x = pose.inverse().apply(&p_cam);
            let proj = project_with_jacobian(&self.camera, self.n_dist, pose, &x)?;
            if i == 0 {
                j.view_mut((0, 0), (2, nf))
                    .copy_from(&(&proj.d_intrinsics * &self.expand));
            }
            j.view_mut((0, nf + 6 * i), (2, 6))
                .copy_from(&(proj.d_pose / v));
        }
        let cov = &j * &self.full * j.transpose();
        Some(worst_direction(&Matrix2::new(
            cov[(0, 0)],
            cov[(0, 1)],
            cov[(1, 0)],
            cov[(1, 1)],
        )))
    }
}

/// The joint covariance of (intrinsics, grid pose) when the pose is solved from one view's
/// points with intrinsics of covariance `intrinsics_cov`: the pose's own noise from the view's
/// residuals, plus the intrinsics' error carried through the solve (dpose/dθ = −H⁻¹·Jpᵀ·Jθ).
/// Order: the full intrinsic vector, then `POSE_NAMES`.
pub fn pose_covariance(
    camera: &CameraModel,
    n_dist: usize,
    pose: &Rigid,
    image: &[Point2<f64>],
    object: &[[f64; 3]],
    intrinsics_cov: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let n = 4 + n_dist;
    if intrinsics_cov.nrows() != n || image.len() != object.len() || image.len() < 4 {
        return None;
    }
    let mut h = DMatrix::<f64>::zeros(6, 6);
    let mut jp_t_jt = DMatrix::<f64>::zeros(6, n);
    let mut rss = 0.0;
    // E|Jθ·δθ|² over the points: what the intrinsics' error alone adds to the residuals.
    let mut misfit = 0.0;
    for (q_obs, x) in image.iter().zip(object) {
        let proj = project_with_jacobian(camera, n_dist, pose, &Vector3::from(*x))?;
        rss += (proj.q - q_obs).norm_squared();
        h += proj.d_pose.transpose() * &proj.d_pose;
        jp_t_jt += proj.d_pose.transpose() * &proj.d_intrinsics;
        misfit += (&proj.d_intrinsics * intrinsics_cov * proj.d_intrinsics.transpose()).trace();
    }
    let dof = 2 * image.len() - 6;
    let h_inv = h.cholesky()?.inverse();
    let a = -(&h_inv * &jp_t_jt);
    // The view's residuals hold its detection noise and the part of the intrinsics' error the
    // pose cannot absorb; that part is carried by `a` already, so it comes off the noise
    // (E[RSS] = dof·σ² + tr((I − P)·Jθ·Σθ·Jθᵀ), P the projection onto the pose's columns).
    let absorbed = (&h_inv * &jp_t_jt * intrinsics_cov * jp_t_jt.transpose()).trace();
    let own = rss / dof as f64;
    let sigma2 = ((rss - (misfit - absorbed)) / dof as f64).max(own * 0.1);
    let noise = h_inv * sigma2;
    let cross = &a * intrinsics_cov;
    let pp = &cross * a.transpose() + noise;
    let mut joint = DMatrix::<f64>::zeros(n + 6, n + 6);
    joint.view_mut((0, 0), (n, n)).copy_from(intrinsics_cov);
    joint.view_mut((n, 0), (6, n)).copy_from(&cross);
    joint.view_mut((0, n), (n, 6)).copy_from(&cross.transpose());
    joint.view_mut((n, n), (6, 6)).copy_from(&pp);
    joint.iter().all(|v| v.is_finite()).then_some(joint)
}

/// Sigma points of a covariance: the columns √λₖ·vₖ of its eigen-decomposition (λₖ > 0), so
/// that Σ = Σₖ sₖ·sₖᵀ. A quantity f's variance is then Σₖ ((f(x + sₖ) − f(x − sₖ)) / 2)².
pub fn sigma_points(cov: &DMatrix<f64>) -> Vec<DVector<f64>> {
    let sym = (cov + cov.transpose()) * 0.5;
    let e = SymmetricEigen::new(sym);
    let top = e.eigenvalues.max().max(0.0);
    (0..e.eigenvalues.len())
        .filter(|&k| e.eigenvalues[k] > top * 1e-14 && e.eigenvalues[k] > 0.0)
        .map(|k| e.eigenvectors.column(k) * e.eigenvalues[k].sqrt())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    fn camera() -> CameraModel {
        CameraModel::new(
            Matrix3::new(800.0, 0.0, 322.0, 0.0, 801.0, 238.0, 0.0, 0.0, 1.0),
            &[-0.2, 0.1, 0.001, -0.0005, 0.0],
        )
    }

    fn grid() -> Vec<[f64; 3]> {
        (0..6)
            .flat_map(|r| (0..8).map(move |c| [c as f64 * 20.0, r as f64 * 20.0, 0.0]))
            .collect()
    }

    /// Views of the grid from several tilts, their exact projections plus Gaussian noise.
    fn views(sigma: f64, seed: u64) -> Vec<(Rigid, Vec<Point2<f64>>)> {
        let cam = camera();
        let mut rng = crate::rng::Rng::new(seed);
        (0..12)
            .map(|i| {
                let a = i as f64 * 0.52;
                let tilt = 0.35 + 0.1 * (i % 3) as f64;
                let axis = Vector3::new(a.cos(), a.sin(), 0.0);
                let r = nalgebra::Rotation3::from_axis_angle(
                    &nalgebra::Unit::new_normalize(axis),
                    tilt,
                );
                let centre = Vector3::new(70.0, 50.0, 0.0);
                let pose = Rigid::new(
                    *r.matrix(),
                    Vector3::new(20.0 * a.sin(), 15.0 * a.cos(), 420.0) - r * centre,
                );
                let pts = grid()
                    .iter()
                    .map(|x| {
                        let q = cam.project(&pose.apply(&Vector3::from(*x))).unwrap();
                        Point2::new(q.x + sigma * rng.normal(), q.y + sigma * rng.normal())
                    })
                    .collect();
                (pose, pts)
            })
            .collect()
    }

    /// The views as the covariance takes them.
    fn observations<'a>(
        vs: &'a [(Rigid, Vec<Point2<f64>>)],
        grid: &'a [[f64; 3]],
    ) -> Vec<ViewObservations<'a>> {
        vs.iter()
            .map(|(pose, pts)| ViewObservations {
                pose: *pose,
                image: pts,
                object: grid,
            })
            .collect()
    }

    #[test]
    fn the_residual_sigma_and_the_intrinsics_marginal_are_sane() {
        let grid = grid();
        let vs = views(0.1, 3);
        let obs = observations(&vs, &grid);
        let cov = calibration_covariance(&camera(), FreeIntrinsics::all(5), &obs).unwrap();
        // The noise added was 0.1 px per coordinate (at the true parameters: a little more).
        assert!((cov.sigma_px - 0.1).abs() < 0.02, "σ = {}", cov.sigma_px);
        let sd_fx = cov.intrinsics[(0, 0)].sqrt();
        assert!(sd_fx > 0.05 && sd_fx < 5.0, "σ(fx) = {sd_fx}");
        let u = cov
            .projection_u_px(Point2::new(322.0, 238.0), 420.0)
            .unwrap();
        let corner = cov.projection_u_px(Point2::new(5.0, 5.0), 420.0).unwrap();
        assert!(
            u < corner,
            "the centre ({u}) is better known than a corner ({corner})"
        );
        assert!(
            u < 0.1,
            "a point in the middle of the views is known to {u} px"
        );
    }

    #[test]
    fn fixed_parameters_have_no_variance() {
        let grid = grid();
        let vs = views(0.1, 4);
        let obs = observations(&vs, &grid);
        let free = FreeIntrinsics {
            fix_principal_point: true,
            fix_k3: true,
            ..FreeIntrinsics::all(5)
        };
        let cov = calibration_covariance(&camera(), free, &obs).unwrap();
        assert_eq!(cov.intrinsics[(2, 2)], 0.0);
        assert_eq!(cov.intrinsics[(8, 8)], 0.0);
        assert!(cov.intrinsics[(0, 0)] > 0.0);
    }

    #[test]
    fn sigma_points_rebuild_the_covariance() {
        let c = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0]);
        let s = sigma_points(&c);
        assert_eq!(s.len(), 2, "the zero direction has no sigma point");
        let rebuilt = s
            .iter()
            .fold(DMatrix::zeros(3, 3), |acc, v| acc + v * v.transpose());
        assert!((rebuilt - c).norm() < 1e-9);
    }

    #[test]
    fn a_poses_sigma_scales_with_the_noise_of_its_points() {
        let cam = camera();
        let grid = grid();
        let truth = views(0.0, 5)[2].0;
        let zero = DMatrix::zeros(9, 9);
        let mut rng = crate::rng::Rng::new(9);
        let exact: Vec<Point2<f64>> = grid
            .iter()
            .map(|x| cam.project(&truth.apply(&Vector3::from(*x))).unwrap())
            .collect();
        let noisy: Vec<Point2<f64>> = exact
            .iter()
            .map(|q| Point2::new(q.x + 0.2 * rng.normal(), q.y + 0.2 * rng.normal()))
            .collect();
        let joint = pose_covariance(&cam, 5, &truth, &noisy, &grid, &zero).unwrap();
        let sd_tz = joint[(9 + 5, 9 + 5)].sqrt();
        // σ(tz) sits in a plausible range for 48 points at 420 mm and scales with the noise
        // (the spread of repeated solves is checked end to end in tests/uncertainty_accuracy.rs).
        assert!(sd_tz > 0.01 && sd_tz < 1.0, "σ(tz) = {sd_tz}");
        let half = pose_covariance(
            &cam,
            5,
            &truth,
            &exact
                .iter()
                .zip(&noisy)
                .map(|(e, n)| Point2::new(e.x + (n.x - e.x) / 2.0, e.y + (n.y - e.y) / 2.0))
                .collect::<Vec<_>>(),
            &grid,
            &zero,
        )
        .unwrap();
        let ratio = sd_tz / half[(14, 14)].sqrt();
        assert!(
            (ratio - 2.0).abs() < 0.05,
            "σ scales with the noise: {ratio}"
        );
    }
}
