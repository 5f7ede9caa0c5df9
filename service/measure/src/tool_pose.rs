//! The camera's pose on the tool as a product operation (PAW paper III-C/D): from a grid image or
//! given numbers plus CNC readings to an API `Pose`, and pixels to millimetres. Stores nothing.

use nalgebra::{Matrix3, Point2, Vector3};
use weldvision_api::{
    ExternalPose, MachineReadings, Model, ModelSource, Pattern, PlaneSpec, Pose, PoseSource,
    ProjectRequest, ProjectResponse, ProjectedPoint, Warning,
};

use crate::convert::{
    arr, axis_map, camera_of, covariance_from_api, covariance_to_api, rows, tool_pose_of,
};
use crate::uncertainty::{self, Spread};
use weldvision_geometry::covariance::pose_covariance;
use weldvision_geometry::{euler, intersect, CameraModel, Plane, RayError, Rigid, ToolPose};
use weldvision_vision::decode::DecodeLimits;
use weldvision_vision::pose::{find_grid, solve_grid_pose_both};
use weldvision_vision::VisionError;

/// Why a pose cannot be made, or pixels not projected through it.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    /// The input or the stored pose cannot be used; the message says what to change.
    #[error("{0}")]
    Invalid(String),
    /// The model (its id) has no pose yet.
    #[error("model {0:?} has no pose yet; it comes from a grid image and CNC readings, or from R_cw and t_cw")]
    NoPose(String),
    /// A pixel's ray does not meet the plane it is projected onto.
    #[error("pixel {index} [{u}, {v}]: {source}; pick pixels that image the plane, or give the plane they lie on")]
    RayMissed {
        /// The pixel's index in the request.
        index: usize,
        /// The pixel's column, raw px.
        u: f64,
        /// The pixel's row, raw px.
        v: f64,
        /// Why the ray misses: parallel to the plane, or meeting it behind the camera.
        source: RayError,
    },
    /// A vision step (decoding, the grid search, the pose solve) failed on the image.
    #[error(transparent)]
    Vision(#[from] VisionError),
}

fn to_api(
    tool: &ToolPose,
    machine: MachineReadings,
    source: PoseSource,
    rms_px: Option<f64>,
    image_sha256: Option<String>,
    warnings: Vec<Warning>,
) -> Pose {
    let machine = MachineReadings {
        grid_to_machine: Some(machine.grid_to_machine.unwrap_or_else(|| "x,y".into())),
        ..machine
    };
    Pose {
        R_cw: rows(&tool.cw.r),
        t_cw: arr(&tool.cw.t),
        t_wn: arr(&tool.wn.t),
        R_nc: rows(&tool.nc.r),
        t_nc: arr(&tool.nc.t),
        euler_deg: euler::zyx_both(&tool.nc.r),
        rms_px,
        t_nc_u_mm: None,
        euler_u_deg: None,
        covariance: None,
        machine,
        source,
        image_sha256,
        warnings,
    }
}

/// `model` with `external` as its pose: the next revision, source `pose`, as storing the pose
/// would make it.
pub fn posed(model: Model, external: ExternalPose) -> Result<Model, PoseError> {
    Ok(Model {
        revision: model.revision + 1,
        source: ModelSource::Pose,
        pose: Some(pose_from_external(external)?),
        ..model
    })
}

/// A pose found elsewhere: R_cw must be a rotation (orthonormal to 1e-3, determinant +1).
pub fn pose_from_external(body: ExternalPose) -> Result<Pose, PoseError> {
    let map = axis_map(&body.machine).map_err(PoseError::Invalid)?;
    let r = Matrix3::from_fn(|i, j| body.R_cw[i][j]);
    let t = Vector3::from(body.t_cw);
    if r.iter().chain(t.iter()).any(|v| !v.is_finite()) || t.amax() > 1e6 {
        return Err(PoseError::Invalid(
            "R_cw and t_cw must hold finite numbers, t_cw in mm within ±1e6".into(),
        ));
    }
    let off = (r.transpose() * r - Matrix3::identity()).norm();
    if off > 1e-3 || r.determinant() < 0.0 {
        return Err(PoseError::Invalid(format!(
            "R_cw is not a rotation (‖RᵀR − I‖ = {off:.2e}, det = {:.4}); send an orthonormal matrix with determinant +1, rows as arrays",
            r.determinant()
        )));
    }
    if t.z <= 0.0 {
        return Err(PoseError::Invalid(format!(
            "t_cw puts the grid origin behind the camera (z = {} mm); the grid must be in front of it",
            t.z
        )));
    }
    let tool = ToolPose::new(
        Rigid::new(r, t),
        Vector3::from(body.machine.cnc_origin),
        Vector3::from(body.machine.cnc_capture),
        &map,
    );
    Ok(to_api(
        &tool,
        body.machine,
        PoseSource::External,
        None,
        None,
        vec![],
    ))
}

/// The pose from one image of the grid at the working position and the two CNC readings.
pub fn pose_from_image(
    model: &Model,
    file: &str,
    bytes: &[u8],
    sha256: String,
    machine: MachineReadings,
    pattern: Option<Pattern>,
    limits: &DecodeLimits,
) -> Result<Pose, PoseError> {
    let map = axis_map(&machine).map_err(PoseError::Invalid)?;
    let pattern = pattern.or_else(|| model.pattern.clone()).ok_or_else(|| {
        PoseError::Invalid(
            "this model was imported without a pattern; send the grid as the pattern field, e.g. {\"kind\":\"chessboard\",\"cols\":9,\"rows\":6,\"square_mm\":1.5}".into(),
        )
    })?;
    pattern.validate().map_err(PoseError::Invalid)?;
    let det = find_grid(file, bytes, &pattern, model.image_size, limits)?;
    let mut warnings = vec![];
    if det.origin_ambiguous {
        warnings.push(Warning::new(
            "origin_ambiguous",
            "this grid looks the same turned half a turn, so its origin follows the detector's order; use a board with cols + rows odd (e.g. 9×6) so the origin, and the camera position, are certain",
        ));
    }
    let camera = camera_of(model);
    let solved = solve_grid_pose_both(&det, &camera)?;
    if let Some(alt) = solved.alternative_rms_px {
        if alt < 1.5 * solved.rms_px + 0.05 {
            warnings.push(Warning::new(
                "pose_ambiguous",
                format!(
                    "the grid's two planar poses fit almost equally ({:.3} px against {alt:.3} px); view the grid at a steeper angle or from closer for a certain pose",
                    solved.rms_px
                ),
            ));
        }
    }
    if solved.rms_px > 1.0 {
        warnings.push(Warning::new(
            "high_rms",
            format!("the extrinsic view reprojects with {:.2} px RMS; check focus and that the intrinsics belong to this lens", solved.rms_px),
        ));
    }
    let tool = ToolPose::new(
        solved.pose,
        Vector3::from(machine.cnc_origin),
        Vector3::from(machine.cnc_capture),
        &map,
    );
    let mut pose = to_api(
        &tool,
        machine,
        PoseSource::Image,
        Some(solved.rms_px),
        Some(sha256),
        warnings,
    );
    add_uncertainty(model, &mut pose, &camera, &solved.pose, &det);
    Ok(pose)
}

/// The pose's joint covariance with the intrinsics (from the model's covariance and the
/// extrinsic view's fit) and the σ of t_nc and of the angles; nothing for imported models.
fn add_uncertainty(
    model: &Model,
    pose: &mut Pose,
    camera: &CameraModel,
    cw: &Rigid,
    det: &weldvision_vision::detection::Detection,
) {
    let Some(intrinsics) = model.covariance.as_ref().and_then(covariance_from_api) else {
        return;
    };
    let n_dist = model.dist.len();
    let Some(joint) = pose_covariance(
        camera,
        n_dist,
        cw,
        &det.image_points,
        &det.object_points,
        &intrinsics,
    ) else {
        return;
    };
    pose.covariance = Some(covariance_to_api(&uncertainty::joint_names(n_dist), &joint));
    let Ok(tool) = tool_pose_of(pose) else {
        return;
    };
    let noise = model
        .projection_u_px
        .as_ref()
        .map(|m| m.noise_px)
        .or(model.rms_px)
        .unwrap_or(0.0);
    let spread = Spread::build(camera, 4 + n_dist, Some(tool), Some(pose), &joint, noise);
    if let Some((t, e)) = spread.pose_u() {
        pose.t_nc_u_mm = Some(t);
        pose.euler_u_deg = Some(e);
    }
    if let Some(map) = spread.surface_map(model.image_size) {
        pose.warnings.extend(uncertainty::poorly_constrained(&map));
    }
}

/// Pixels → 3-D points on the work surface (default) or a given nozzle-frame plane.
pub fn project(model: &Model, request: &ProjectRequest) -> Result<ProjectResponse, PoseError> {
    let to_base = match crate::base_frame::BaseFrame::of(model) {
        Some(b) => b
            .nozzle_to_base(request.robot.as_ref())
            .map_err(|e| PoseError::Invalid(format!("robot: {e}")))?,
        None if request.robot.is_some() => {
            return Err(PoseError::Invalid(
                "robot was given but the model has no hand-eye result; calibrate one, or leave robot out".into(),
            ))
        }
        None => None,
    };
    project_through(model, request, to_base.as_ref())
}

/// As [`project`], the points also moved into the base frame by `to_base` (nozzle → base) when
/// given; the width's own projections (every frame) pass `None` and skip the hand-eye.
pub fn project_through(
    model: &Model,
    request: &ProjectRequest,
    to_base: Option<&weldvision_geometry::Rigid>,
) -> Result<ProjectResponse, PoseError> {
    let pose = model
        .pose
        .as_ref()
        .ok_or_else(|| PoseError::NoPose(model.id.clone()))?;
    let tool = tool_pose_of(pose).map_err(PoseError::Invalid)?;
    let plane = match request.plane {
        None => {
            let (n, d) = tool.work_plane_in_nozzle();
            Plane { n, d }
        }
        Some(p) => Plane::new(Vector3::from(p.n), p.d).ok_or_else(|| {
            PoseError::Invalid(
                "plane.n must be a non-zero vector of finite numbers and plane.d finite".into(),
            )
        })?,
    };
    if request.pixels.len() > 100_000 {
        return Err(PoseError::Invalid(
            "at most 100000 pixels per request".into(),
        ));
    }
    let camera = camera_of(model);
    let spread = Spread::of(model);
    let points = request
        .pixels
        .iter()
        .enumerate()
        .map(|(index, &[u, v])| {
            let missed = |source| PoseError::RayMissed { index, u, v, source };
            if !(u.is_finite() && v.is_finite()) {
                return Err(PoseError::Invalid(format!("pixel {index} must be two finite numbers")));
            }
            let ray = camera.undistort(Point2::new(u, v)).ok_or_else(|| {
                PoseError::Invalid(format!(
                    "pixel {index} [{u}, {v}] lies where the lens model does not invert (far outside the calibrated image)"
                ))
            })?;
            let dir = tool.nc.r * Vector3::new(ray.x, ray.y, 1.0);
            let p = intersect(&tool.nc.t, &dir, &plane).map_err(missed)?;
            Ok(ProjectedPoint {
                pixel: [u, v],
                nozzle_mm: arr(&p),
                grid_mm: arr(&tool.wn.apply(&p)),
                base_mm: to_base.map(|b| arr(&b.apply(&p))),
                u_mm: spread
                    .as_ref()
                    .filter(|s| s.pose_known)
                    .and_then(|s| s.point_u_mm(Point2::new(u, v), Some(&plane))),
            })
        })
        .collect::<Result<Vec<_>, PoseError>>()?;
    Ok(ProjectResponse {
        plane: PlaneSpec {
            n: arr(&plane.n),
            d: plane.d,
        },
        points,
        model_revision: model.revision,
    })
}
