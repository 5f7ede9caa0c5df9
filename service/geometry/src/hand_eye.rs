//! Hand-eye maths (pure): the joint refinement of the camera's transform on the robot and the
//! fixed object's pose over every view, with a prior on the robot's own pose error; the fixed
//! object's pose through each view and its scatter; the rotations' spread. The closed-form start
//! comes from the caller (OpenCV's `calibrateHandEye`).
//!
//! Both set-ups are one problem. A view's grid pose in the camera is `T_i = P⁻¹ · M_i · Q`:
//! eye-in-hand, P the camera in the flange, M_i the base in the flange (the robot pose
//! inverted), Q the grid in the base; eye-to-hand, P the camera in the base, M_i the flange in
//! the base, Q the grid in the flange.

use nalgebra::{DMatrix, DVector, Matrix3, Point2, Rotation3, Vector3};

use super::{CameraModel, Rigid};

/// One view: its robot pose (flange in base) and the grid's points, seen and known.
#[derive(Debug, Clone)]
pub struct View {
    /// The flange in the base frame (x_base = R·x_flange + t), mm.
    pub flange_in_base: Rigid,
    /// The grid's found image points, px.
    pub image: Vec<Point2<f64>>,
    /// The same points in the grid frame, mm.
    pub object: Vec<[f64; 3]>,
}

/// Which transform is the camera's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Setup {
    /// P = camera in flange, Q = grid in base.
    EyeInHand,
    /// P = camera in base, Q = grid in flange.
    EyeToHand,
}

/// The robot's pose error a view may carry (1 σ), the prior of the refinement.
#[derive(Debug, Clone, Copy)]
pub struct RobotError {
    /// Position, mm.
    pub t_mm: f64,
    /// Rotation, degrees.
    pub r_deg: f64,
}

/// The refined transforms and how well they hold.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The camera's transform (camera in flange, or in base).
    pub camera: Rigid,
    /// The fixed object's (grid in base, or in flange).
    pub object: Rigid,
    /// Per view: reprojection RMS through the solved transforms and its (corrected) robot pose, px.
    pub view_rms_px: Vec<f64>,
    /// Reprojection RMS over all views, px.
    pub rms_px: f64,
    /// Covariance of the camera transform's local (rotation about the parent's axes, rad;
    /// translation, mm) parameters.
    pub covariance: nalgebra::Matrix6<f64>,
    /// The robot's pose error the residuals bear out (1 σ), as finally weighted.
    pub robot_error: RobotError,
    /// The image points' error the residuals bear out (1 σ), px.
    pub sigma_px: f64,
}

/// M_i of the module's formula for a view.
fn m_of(setup: Setup, flange_in_base: &Rigid) -> Rigid {
    match setup {
        Setup::EyeInHand => flange_in_base.inverse(),
        Setup::EyeToHand => *flange_in_base,
    }
}

/// A local step: rotation `w` (rad, about the parent's axes) then translation `t`.
fn stepped(base: &Rigid, w: &[f64], t: &[f64]) -> Rigid {
    let r = Rotation3::new(Vector3::new(w[0], w[1], w[2]));
    Rigid::new(r.matrix() * base.r, base.t + Vector3::new(t[0], t[1], t[2]))
}

/// The grid's pose in the camera for one view: P⁻¹ · M · Q.
pub fn grid_in_camera(
    setup: Setup,
    camera: &Rigid,
    object: &Rigid,
    flange_in_base: &Rigid,
) -> Rigid {
    camera
        .inverse()
        .compose(&m_of(setup, flange_in_base))
        .compose(object)
}

/// The fixed object's pose as one view sees it, from that view's grid pose in the camera
/// (`C`): Q = M⁻¹ · P · C.
pub fn object_through(setup: Setup, camera: &Rigid, flange_in_base: &Rigid, c: &Rigid) -> Rigid {
    m_of(setup, flange_in_base)
        .inverse()
        .compose(camera)
        .compose(c)
}

/// The joint refinement: P, Q, each view's robot correction (6 each, with the prior `robot`)
/// and, given `lens_cov` (the calibration's intrinsic covariance, fx fy cx cy and the
/// distortion terms), the lens with that prior; reprojection error in px weighted by
/// `sigma_px`, by Levenberg–Marquardt from `start`. The covariance of P comes from the final
/// weighted Jacobian (so it holds the lens's share), scaled up by the residuals when they
/// exceed the weights.
pub fn refine(
    lens: &CameraModel,
    setup: Setup,
    views: &[View],
    start: (Rigid, Rigid),
    robot: RobotError,
    sigma_px: f64,
    lens_cov: Option<&DMatrix<f64>>,
) -> Option<Refined> {
    // Variance components: the weights start from what the caller says (the detection's noise,
    // the robot's specification) and are re-estimated from the residuals of each group (pixels,
    // robot rotations, robot positions) until they agree with them, so that a robot less
    // accurate than its specification (or a lens less exact than its calibration) shows in `u`
    // instead of being hidden by the prior.
    let (mut robot, mut sigma_px, mut from) = (robot, sigma_px, start);
    let mut fit;
    let mut rounds = 0;
    loop {
        fit = solve(lens, setup, views, from, robot, sigma_px, lens_cov)?;
        rounds += 1;
        if rounds > 8 {
            break;
        }
        let (px, rot, pos) = (fit.groups[0], fit.groups[1], fit.groups[2]);
        let scale = |g: (f64, f64)| (g.0 / g.1.max(1e-9)).sqrt();
        let (kp, kr, kt) = (scale(px), scale(rot), scale(pos));
        if (kp - 1.0).abs() < 0.05 && (kr - 1.0).abs() < 0.05 && (kt - 1.0).abs() < 0.05 {
            break;
        }
        sigma_px *= kp.clamp(0.2, 5.0);
        // Never to nothing: a prior of zero would pin the robot's readings.
        robot = RobotError {
            t_mm: (robot.t_mm * kt.clamp(0.2, 5.0)).max(1e-4),
            r_deg: (robot.r_deg * kr.clamp(0.2, 5.0)).max(1e-5),
        };
        from = (fit.refined.camera, fit.refined.object);
    }
    Some(fit.refined)
}

/// One weighted solve and its residuals by group (pixels, robot rotations, robot positions).
struct Solved {
    refined: Refined,
    /// Per group: sum of squared weighted residuals, redundancy.
    groups: [(f64, f64); 3],
}

/// The unknowns of one solve: the two transforms, the lens (when it has a prior) and each view's
/// robot correction (in the flange frame).
#[derive(Clone)]
struct State {
    cam: Rigid,
    obj: Rigid,
    lens: DVector<f64>,
    corr: Vec<Rigid>,
}

/// What is weighted how.
struct Weights<'a> {
    setup: Setup,
    views: &'a [View],
    sigma_px: f64,
    robot: RobotError,
    /// The lens's intrinsic vector at calibration and the whitening of its covariance (L⁻¹ with
    /// Σ = L·Lᵀ); `None`: the lens is held fixed.
    lens_prior: Option<(DVector<f64>, DMatrix<f64>)>,
}

impl Weights<'_> {
    fn lens_params(&self) -> usize {
        self.lens_prior.as_ref().map_or(0, |(v, _)| v.len())
    }

    fn params(&self) -> usize {
        12 + self.lens_params() + 6 * self.views.len()
    }

    /// The state moved by a local step.
    fn stepped(&self, s: &State, x: &[f64]) -> State {
        let nl = self.lens_params();
        let lens = if nl > 0 {
            &s.lens + DVector::from_column_slice(&x[12..12 + nl])
        } else {
            s.lens.clone()
        };
        State {
            cam: stepped(&s.cam, &x[0..3], &x[3..6]),
            obj: stepped(&s.obj, &x[6..9], &x[9..12]),
            lens,
            corr: s
                .corr
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    let k = 12 + nl + 6 * i;
                    stepped(c, &x[k..k + 3], &x[k + 3..k + 6])
                })
                .collect(),
        }
    }

    /// Weighted residuals: per view its pixels (x, y) and its correction's three rotation and
    /// three position terms; then the lens's prior terms.
    fn residuals(&self, s: &State, fixed_lens: &CameraModel) -> Option<DVector<f64>> {
        let lens = if self.lens_params() > 0 {
            super::covariance::camera_from(s.lens.as_slice())
        } else {
            fixed_lens.clone()
        };
        let sr = self.robot.r_deg.to_radians().max(1e-9);
        let st = self.robot.t_mm.max(1e-9);
        let mut out = Vec::new();
        for (v, c) in self.views.iter().zip(&s.corr) {
            let flange = v.flange_in_base.compose(c);
            let t = grid_in_camera(self.setup, &s.cam, &s.obj, &flange);
            for (q_obs, o) in v.image.iter().zip(&v.object) {
                let pr = lens.project(&t.apply(&Vector3::from(*o)))?;
                out.push((pr.x - q_obs.x) / self.sigma_px);
                out.push((pr.y - q_obs.y) / self.sigma_px);
            }
            let w = Rotation3::from_matrix(&c.r).scaled_axis();
            out.extend([w.x / sr, w.y / sr, w.z / sr]);
            out.extend([c.t.x / st, c.t.y / st, c.t.z / st]);
        }
        if let Some((v0, white)) = &self.lens_prior {
            out.extend((white * (&s.lens - v0)).iter().copied());
        }
        Some(DVector::from_vec(out))
    }
}

fn solve(
    lens: &CameraModel,
    setup: Setup,
    views: &[View],
    start: (Rigid, Rigid),
    robot: RobotError,
    sigma_px: f64,
    lens_cov: Option<&DMatrix<f64>>,
) -> Option<Solved> {
    let n = views.len();
    if n < 2 || sigma_px <= 0.0 {
        return None;
    }
    let n_dist = lens_cov.map_or(0, |c| c.nrows().saturating_sub(4));
    let lens_prior = lens_cov.and_then(|c| {
        let v0 = super::covariance::intrinsics_vector(lens, n_dist);
        let l = c.clone().cholesky()?.l();
        let white = l.try_inverse()?;
        Some((v0, white))
    });
    let w = Weights {
        setup,
        views,
        sigma_px,
        robot,
        lens_prior,
    };
    let params = w.params();
    let nl = w.lens_params();
    let mut state = State {
        cam: start.0,
        obj: start.1,
        lens: w
            .lens_prior
            .as_ref()
            .map_or_else(|| DVector::zeros(0), |(v, _)| v.clone()),
        corr: vec![Rigid::new(Matrix3::identity(), Vector3::zeros()); n],
    };
    // Step sizes of the numeric Jacobian: rotations in rad, translations in mm, the lens relative.
    let h_of = |k: usize, s: &State| -> f64 {
        if (12..12 + nl).contains(&k) {
            1e-6 * s.lens[k - 12].abs().max(1e-3)
        } else {
            let j = if k < 12 { k } else { k - 12 - nl };
            if j % 6 < 3 {
                1e-6
            } else {
                1e-4
            }
        }
    };
    let jacobian = |s: &State| -> Option<(DVector<f64>, DMatrix<f64>)> {
        let r0 = w.residuals(s, lens)?;
        let mut j = DMatrix::zeros(r0.len(), params);
        let mut x = vec![0.0; params];
        for k in 0..params {
            let h = h_of(k, s);
            x[k] = h;
            let plus = w.residuals(&w.stepped(s, &x), lens)?;
            x[k] = -h;
            let minus = w.residuals(&w.stepped(s, &x), lens)?;
            x[k] = 0.0;
            j.set_column(k, &((plus - minus) / (2.0 * h)));
        }
        Some((r0, j))
    };
    let mut lambda = 1e-3;
    let (mut r, mut j) = jacobian(&state)?;
    let mut cost = r.norm_squared();
    for _ in 0..50 {
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut improved = false;
        let mut converged = false;
        for _ in 0..10 {
            let mut a = jtj.clone();
            for d in 0..params {
                a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = a.cholesky().map(|c| c.solve(&(-&g))) else {
                lambda *= 10.0;
                continue;
            };
            let next = w.stepped(&state, step.as_slice());
            let Some(rn) = w.residuals(&next, lens) else {
                lambda *= 10.0;
                continue;
            };
            let c = rn.norm_squared();
            if c < cost {
                converged = (cost - c) < 1e-10 * cost.max(1e-30);
                state = next;
                cost = c;
                lambda = (lambda / 10.0).max(1e-12);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
        (r, j) = jacobian(&state)?;
        if converged {
            break;
        }
    }
    let solved_lens = if nl > 0 {
        super::covariance::camera_from(state.lens.as_slice())
    } else {
        lens.clone()
    };
    // Reprojection per view through the refined transforms and corrected robot poses.
    let mut view_rms_px = Vec::with_capacity(n);
    let (mut sum, mut count) = (0.0, 0usize);
    for (v, c) in views.iter().zip(&state.corr) {
        let t = grid_in_camera(setup, &state.cam, &state.obj, &v.flange_in_base.compose(c));
        let mut s = 0.0;
        for (q_obs, o) in v.image.iter().zip(&v.object) {
            let pr = solved_lens.project(&t.apply(&Vector3::from(*o)))?;
            s += (pr - q_obs).norm_squared();
        }
        sum += s;
        count += v.image.len();
        view_rms_px.push((s / v.image.len().max(1) as f64).sqrt());
    }
    let rms_px = (sum / count.max(1) as f64).sqrt();
    // Covariance: (JᵀJ)⁻¹ of the weighted problem, scaled by the residuals' variance factor when
    // the fit is worse than the weights say.
    let dof = (r.len() as f64 - params as f64).max(1.0);
    let factor = (r.norm_squared() / dof).max(1.0);
    let inv0 = (j.transpose() * &j).cholesky()?.inverse();
    let covariance = (inv0.fixed_view::<6, 6>(0, 0) * factor).into_owned();
    // Each group's residuals and redundancy (its observations less the hat matrix's diagonal
    // over them): pixels, robot rotations, robot positions; the lens's prior terms are not
    // re-weighted.
    let mut groups = [(0.0, 0.0); 3];
    let mut k = 0;
    let mut add = |g: usize, k: usize| {
        let row = j.row(k);
        let h = (row * &inv0 * row.transpose())[(0, 0)];
        groups[g].0 += r[k] * r[k];
        groups[g].1 += 1.0 - h;
    };
    for v in views {
        for _ in 0..2 * v.image.len() {
            add(0, k);
            k += 1;
        }
        for g in [1, 1, 1, 2, 2, 2] {
            add(g, k);
            k += 1;
        }
    }
    Some(Solved {
        refined: Refined {
            camera: state.cam,
            object: state.obj,
            view_rms_px,
            rms_px,
            covariance,
            robot_error: robot,
            sigma_px,
        },
        groups,
    })
}

/// The fixed object's poses through each view, their mean (rotation by the chordal mean) and each
/// one's distance from it (mm, degrees).
pub fn scatter(poses: &[Rigid]) -> Option<(Rigid, Vec<(f64, f64)>)> {
    if poses.is_empty() {
        return None;
    }
    let n = poses.len() as f64;
    let t = poses.iter().fold(Vector3::zeros(), |a, p| a + p.t) / n;
    let sum = poses.iter().fold(Matrix3::zeros(), |a, p| a + p.r);
    let svd = sum.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut r = u * v_t;
    if r.determinant() < 0.0 {
        let mut d = Matrix3::identity();
        d[(2, 2)] = -1.0;
        r = u * d * v_t;
    }
    let mean = Rigid::new(r, t);
    let each = poses
        .iter()
        .map(|p| ((p.t - t).norm(), mean.angle_to_deg(p)))
        .collect();
    Some((mean, each))
}

/// How well the robot's rotations between views fix the transform: the largest rotation
/// between any two views (degrees) and the spread of the rotation axes (the second singular
/// value of the stacked unit axes of the relative rotations, 0 when all turn about one axis).
pub fn rotation_spread(flange_in_base: &[Rigid]) -> (f64, f64) {
    let mut largest = 0.0f64;
    let mut axes = Vec::new();
    for (i, a) in flange_in_base.iter().enumerate() {
        for b in &flange_in_base[i + 1..] {
            let rel = Rotation3::from_matrix(&(a.r.transpose() * b.r));
            let w = rel.scaled_axis();
            largest = largest.max(w.norm().to_degrees());
            if w.norm() > 1f64.to_radians() {
                axes.push(w.normalize());
            }
        }
    }
    if axes.len() < 2 {
        return (largest, 0.0);
    }
    let m = DMatrix::from_fn(axes.len(), 3, |r, c| axes[r][c]);
    let s = m.svd(false, false).singular_values;
    let mut s: Vec<f64> = s.iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    (largest, s[1] / s[0].max(1e-12))
}
