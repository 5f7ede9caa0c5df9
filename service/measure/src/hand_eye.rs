//! Hand-eye calibration as a product operation (a camera on a robot; the laser-ranging paper's
//! "traditional" method): robot poses in any vendor notation → flange poses in mm; each image's
//! grid → its pose in the camera; views without a grid, or whose grid pose does not fit the
//! robot's motion, left out with a reason; OpenCV's closed form as the start; one joint
//! refinement of the camera's and the fixed object's transforms with a prior on the robot's pose
//! error; residuals, the fixed object's scatter, `u` and warnings. Stores nothing.

use opencv::core::Mat;
use weldvision_api::{
    HandEye, HandEyeConsistency, HandEyeSetup, HandEyeUncertainty, HandEyeView, Model, Notation,
    Pattern, RobotPose, Transform, Warning,
};

use crate::convert::{camera_of, rows};
use weldvision_geometry::hand_eye::{
    object_through, refine, rotation_spread, scatter, RobotError, Setup, View,
};
use weldvision_geometry::robot_pose::{flange_in_base, Rotation};
use weldvision_geometry::Rigid;
use weldvision_vision::VisionError;

/// A view whose fixed-object pose lies farther than this many robust σ from the others' (and
/// farther than the floors below) does not fit the robot's motion.
const VIEW_OUTLIER: f64 = 5.0;
/// Below these a view's disagreement is never called an outlier, degrees and mm.
const FLOOR_DEG: f64 = 1.0;
const FLOOR_MM: f64 = 5.0;
/// Fewer used views than this draw `few_views`.
const FEW_VIEWS: usize = 8;

/// Why a hand-eye calibration cannot be done.
#[derive(Debug, thiserror::Error)]
pub enum HandEyeError {
    /// The input cannot be used as given; the message says what to send.
    #[error("{0}")]
    Invalid(String),
    /// The views cannot fix the transform (too few, no rotation); the message says what to shoot.
    #[error("{0}")]
    Degenerate(String),
    /// A vision step (OpenCV, the grid search, the closed form) failed.
    #[error(transparent)]
    Vision(#[from] VisionError),
}

/// One decoded image of the grid.
pub struct HandEyeImage {
    /// The image's file name.
    pub file: String,
    /// The decoded image, 8-bit grey.
    pub grey: Mat,
}

/// How the request asks for it.
#[derive(Debug, Clone)]
pub struct HandEyeOptions {
    /// Where the camera rides.
    pub setup: HandEyeSetup,
    /// `mm` or `m`: the unit of every pose's translation.
    pub units: String,
    /// The closed-form start: one of `weldvision_vision::hand_eye::METHODS`.
    pub method: String,
    /// The robot's pose error (1 σ) the refinement may take from each reading.
    pub robot_error: RobotError,
}

impl Default for HandEyeOptions {
    fn default() -> Self {
        HandEyeOptions {
            setup: HandEyeSetup::EyeInHand,
            units: "mm".into(),
            method: "park".into(),
            robot_error: RobotError {
                t_mm: 0.1,
                r_deg: 0.02,
            },
        }
    }
}

/// What the solve saw, for the caller's recording.
pub struct HandEyeSolve {
    /// Each view's flange in the base (mm), as read.
    pub flanges: Vec<Rigid>,
    /// Each view's grid in the camera, when found.
    pub grids: Vec<Option<Rigid>>,
    /// The camera's transform and the fixed object's.
    pub camera: Rigid,
    /// The fixed object's transform.
    pub object: Rigid,
}

/// The robot poses of a request as flange poses in mm, all in one notation.
pub fn flange_poses(poses: &[RobotPose], units: &str) -> Result<Vec<Rigid>, HandEyeError> {
    let scale = match units.trim() {
        "" | "mm" => 1.0,
        "m" => 1000.0,
        other => {
            return Err(HandEyeError::Invalid(format!(
                "units {other:?} is not known; use mm (default) or m"
            )))
        }
    };
    let mut first: Option<Notation> = None;
    let mut out = Vec::with_capacity(poses.len());
    for (i, p) in poses.iter().enumerate() {
        let n = p
            .notation()
            .map_err(|e| HandEyeError::Invalid(format!("pose {i}: {e}")))?;
        match first {
            None => first = Some(n),
            Some(f) if f != n => {
                return Err(HandEyeError::Invalid(format!(
                    "pose 0 is written as {} but pose {i} as {}; give every pose of a request in one notation",
                    f.name(),
                    n.name()
                )))
            }
            _ => {}
        }
        let (rotation, t) = match n {
            Notation::Matrix => {
                let m = p.matrix.unwrap_or_default();
                if m[3] != [0.0, 0.0, 0.0, 1.0] {
                    return Err(HandEyeError::Invalid(format!(
                        "pose {i}: the matrix's last row must be [0, 0, 0, 1] (a 4 × 4 rigid transform)"
                    )));
                }
                let r = nalgebra::Matrix3::from_fn(|r, c| m[r][c]);
                (Rotation::Matrix(r), [m[0][3], m[1][3], m[2][3]])
            }
            Notation::QuatWxyz => (
                Rotation::QuatWxyz(p.quat_wxyz.unwrap_or_default()),
                p.xyz.unwrap_or_default(),
            ),
            Notation::AbcDeg => (
                Rotation::AbcDeg(p.abc_deg.unwrap_or_default()),
                p.xyz.unwrap_or_default(),
            ),
            Notation::WprDeg => (
                Rotation::WprDeg(p.wpr_deg.unwrap_or_default()),
                p.xyz.unwrap_or_default(),
            ),
            Notation::RotVec => (
                Rotation::RotVec(p.rotvec.unwrap_or_default()),
                p.xyz.unwrap_or_default(),
            ),
        };
        let t_mm = t.map(|v| v * scale);
        out.push(
            flange_in_base(&rotation, t_mm)
                .map_err(|e| HandEyeError::Invalid(format!("pose {i}: {e}")))?,
        );
    }
    Ok(out)
}

/// Calibrates the camera's transform on the robot from images of the grid at robot poses.
pub fn hand_eye(
    model: &Model,
    pattern: &Pattern,
    images: &[HandEyeImage],
    poses: &[RobotPose],
    options: &HandEyeOptions,
) -> Result<(HandEye, HandEyeSolve), HandEyeError> {
    if images.len() != poses.len() {
        return Err(HandEyeError::Invalid(format!(
            "{} images but {} poses; give one robot pose per image, in the same order",
            images.len(),
            poses.len()
        )));
    }
    let flanges = flange_poses(poses, &options.units)?;
    let camera = camera_of(model);
    let setup = match options.setup {
        HandEyeSetup::EyeInHand => Setup::EyeInHand,
        HandEyeSetup::EyeToHand => Setup::EyeToHand,
    };
    let mut per_view: Vec<HandEyeView> = images
        .iter()
        .map(|img| HandEyeView {
            file: img.file.clone(),
            used: false,
            reason: None,
            rms_px: None,
            t_mm: None,
            r_deg: None,
        })
        .collect();
    let mut grids: Vec<Option<Rigid>> = Vec::with_capacity(images.len());
    let mut views: Vec<Option<View>> = Vec::with_capacity(images.len());
    let mut pnp_rms = Vec::new();
    for (i, img) in images.iter().enumerate() {
        let Some(det) = weldvision_vision::detect::detect(&img.grey, pattern)? else {
            per_view[i].reason =
                Some("the grid was not found; the whole grid must be in view and sharp".into());
            grids.push(None);
            views.push(None);
            continue;
        };
        let gp = weldvision_vision::pose::solve_grid_pose_both(&det, &camera)?;
        pnp_rms.push(gp.rms_px);
        grids.push(Some(gp.pose));
        views.push(Some(View {
            flange_in_base: flanges[i],
            image: det.image_points.clone(),
            object: det.object_points.clone(),
        }));
    }
    let mut used: Vec<bool> = views.iter().map(Option::is_some).collect();
    let count = |used: &[bool]| used.iter().filter(|&&u| u).count();
    if count(&used) < 3 {
        return Err(HandEyeError::Degenerate(format!(
            "{} of {} views show the grid; a hand-eye calibration needs at least 3 (better 10–20), each with the whole grid in view",
            count(&used),
            images.len()
        )));
    }
    let used_flanges: Vec<Rigid> = (0..flanges.len())
        .filter(|&i| used[i])
        .map(|i| flanges[i])
        .collect();
    let (largest, _) = rotation_spread(&used_flanges);
    if largest < 2.0 {
        return Err(HandEyeError::Degenerate(format!(
            "the flange turned at most {largest:.2}° between the views; turn it between views (by 15° or more, about at least two different axes)"
        )));
    }
    // The closed form over the views kept, then views that do not fit the robot's motion out,
    // the worst first, while one stands out.
    let start = |used: &[bool]| -> Result<Start, HandEyeError> {
        let idx: Vec<usize> = (0..used.len()).filter(|&i| used[i]).collect();
        let gripper: Vec<Rigid> = idx
            .iter()
            .map(|&i| match setup {
                Setup::EyeInHand => flanges[i],
                Setup::EyeToHand => flanges[i].inverse(),
            })
            .collect();
        let target: Vec<Rigid> = idx.iter().filter_map(|&i| grids[i]).collect();
        let p = weldvision_vision::hand_eye::closed_form(&gripper, &target, &options.method)?;
        let objects: Vec<Rigid> = idx
            .iter()
            .filter_map(|&i| grids[i].map(|c| object_through(setup, &p, &flanges[i], &c)))
            .collect();
        let (mean, each) = scatter(&objects).ok_or_else(|| {
            HandEyeError::Degenerate("no view gave the fixed object's pose".into())
        })?;
        Ok(Start {
            camera: p,
            object: mean,
            off: idx.iter().zip(each).map(|(&i, (t, r))| (i, t, r)).collect(),
        })
    };
    let Start {
        camera: mut p0,
        object: mut q0,
        off: mut devs,
    } = start(&used)?;
    loop {
        if count(&used) <= 3 {
            break;
        }
        let rs: Vec<f64> = devs.iter().map(|d| d.2).collect();
        let ts: Vec<f64> = devs.iter().map(|d| d.1).collect();
        let (sr, st) = (1.4826 * median(&rs), 1.4826 * median(&ts));
        let worst = devs
            .iter()
            .copied()
            .max_by(|a, b| (a.2 / sr.max(1e-9)).total_cmp(&(b.2 / sr.max(1e-9))));
        let Some((i, t, r)) = worst else { break };
        let out_r = r > (VIEW_OUTLIER * sr).max(FLOOR_DEG);
        let out_t = t > (VIEW_OUTLIER * st).max(FLOOR_MM);
        if !(out_r || out_t) {
            break;
        }
        used[i] = false;
        per_view[i].reason = Some(format!(
            "its grid pose does not fit the robot's motion: the fixed object through this view lies {r:.1}° and {t:.1} mm from the others (typical {sr:.2}° and {st:.1} mm); the grid may be numbered from its other end, or the pose belongs to another image"
        ));
        Start {
            camera: p0,
            object: q0,
            off: devs,
        } = start(&used)?;
    }
    let idx: Vec<usize> = (0..used.len()).filter(|&i| used[i]).collect();
    let kept: Vec<View> = idx.iter().filter_map(|&i| views[i].clone()).collect();
    let sigma_px = median(&pnp_rms).max(0.05);
    let lens_cov = model
        .covariance
        .as_ref()
        .and_then(crate::convert::covariance_from_api)
        .filter(|c| c.nrows() == 4 + model.dist.len());
    let refined = refine(
        &camera,
        setup,
        &kept,
        (p0, q0),
        options.robot_error,
        sigma_px,
        lens_cov.as_ref(),
    )
        .ok_or_else(|| {
            HandEyeError::Degenerate(
                "the joint refinement did not converge; check that the poses belong to the images in order"
                    .into(),
            )
        })?;
    // The fixed object's scatter through the refined camera transform and the robot's readings.
    let objects: Vec<Rigid> = idx
        .iter()
        .filter_map(|&i| grids[i].map(|c| object_through(setup, &refined.camera, &flanges[i], &c)))
        .collect();
    let (_, each) = scatter(&objects).unwrap_or((refined.object, vec![]));
    let n = each.len().max(1) as f64;
    let consistency = HandEyeConsistency {
        t_rms_mm: (each.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt(),
        r_rms_deg: (each.iter().map(|e| e.1 * e.1).sum::<f64>() / n).sqrt(),
    };
    for (k, &i) in idx.iter().enumerate() {
        let v = &mut per_view[i];
        v.used = true;
        v.rms_px = refined.view_rms_px.get(k).copied();
        v.t_mm = each.get(k).map(|e| e.0);
        v.r_deg = each.get(k).map(|e| e.1);
    }
    let c = &refined.covariance;
    let u = HandEyeUncertainty {
        t_mm: [c[(3, 3)].sqrt(), c[(4, 4)].sqrt(), c[(5, 5)].sqrt()],
        r_deg: [
            c[(0, 0)].sqrt().to_degrees(),
            c[(1, 1)].sqrt().to_degrees(),
            c[(2, 2)].sqrt().to_degrees(),
        ],
    };
    let mut warnings = Vec::new();
    let spec = options.robot_error;
    let seen = refined.robot_error;
    if seen.t_mm > 3.0 * spec.t_mm || seen.r_deg > 3.0 * spec.r_deg {
        warnings.push(Warning::new(
            "robot_error",
            format!(
                "the views bear out a robot pose error of {:.2} mm and {:.3}° per reading, above the {:.2} mm and {:.3}° given; the transform's u is stated for what the views show",
                seen.t_mm, seen.r_deg, spec.t_mm, spec.r_deg
            ),
        ));
    }
    if idx.len() < FEW_VIEWS {
        warnings.push(Warning::new(
            "few_views",
            format!("only {} views were used; 10–20, with the flange turned about different axes, make the transform and its uncertainty trustworthy", idx.len()),
        ));
    }
    let kept_flanges: Vec<Rigid> = idx.iter().map(|&i| flanges[i]).collect();
    let (largest, axes) = rotation_spread(&kept_flanges);
    if largest < 30.0 || axes < 0.3 {
        warnings.push(Warning::new(
            "weak_rotations",
            format!("the flange turned at most {largest:.0}° between views, about axes that spread {axes:.2} (1 is well spread); turn it more, about different axes"),
        ));
    }
    let best = u.t_mm.iter().copied().fold(f64::INFINITY, f64::min);
    let axis_names = ["x", "y", "z"];
    // An axis held half as well as the best one, by more than half a millimetre.
    let weak: Vec<String> = (0..3)
        .filter(|&k| u.t_mm[k] >= 1.5 * best && u.t_mm[k] > 0.5)
        .map(|k| format!("{} (± {:.1} mm)", axis_names[k], u.t_mm[k]))
        .collect();
    if !weak.is_empty() {
        warnings.push(Warning::new(
            "weak_axis",
            format!("the camera's position along {} is weakly held (the best axis ± {best:.1} mm): the views turn little about that axis; add views turned about it", weak.join(", ")),
        ));
    }
    if per_view.iter().any(|v| {
        v.reason
            .as_deref()
            .is_some_and(|r| r.starts_with("its grid pose"))
    }) {
        warnings.push(Warning::new(
            "view_inconsistent",
            "some views did not fit the robot's motion and were left out (see per_view)",
        ));
    }
    let transform = |t: &Rigid| Transform {
        r: rows(&t.r),
        t_mm: [t.t.x, t.t.y, t.t.z],
    };
    let (cam_t, obj_t) = (transform(&refined.camera), transform(&refined.object));
    let eye_in_hand = setup == Setup::EyeInHand;
    let result = HandEye {
        setup: options.setup,
        camera_in_flange: eye_in_hand.then(|| cam_t.clone()),
        grid_in_base: eye_in_hand.then(|| obj_t.clone()),
        camera_in_base: (!eye_in_hand).then_some(cam_t),
        grid_in_flange: (!eye_in_hand).then_some(obj_t),
        rms_px: refined.rms_px,
        consistency,
        u,
        per_view,
        method: format!("{}+joint", options.method),
        warnings,
    };
    Ok((
        result,
        HandEyeSolve {
            flanges,
            grids,
            camera: refined.camera,
            object: refined.object,
        },
    ))
}

/// A closed-form start: the camera's transform, the fixed object's mean pose through the views,
/// and each view's (index, mm, degrees) off that mean.
struct Start {
    camera: Rigid,
    object: Rigid,
    off: Vec<(usize, f64, f64)>,
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}
