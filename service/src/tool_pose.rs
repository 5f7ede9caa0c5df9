//! The camera's pose on the tool as a product operation (PAW paper III-C/D): from a grid image or
//! given numbers plus CNC readings to an API `Pose`, and pixels to millimetres. Stores nothing.

use nalgebra::{Matrix3, Point2, Vector3};
use weldvision_api::{
    ExternalPose, MachineReadings, Model, Pattern, PlaneSpec, Pose, PoseSource, ProjectRequest,
    ProjectResponse, ProjectedPoint, Warning,
};

use crate::geometry::{euler, intersect, AxisMap, CameraModel, Plane, RayError, Rigid, ToolPose};
use crate::vision::decode::DecodeLimits;
use crate::vision::pose::{find_grid, solve_grid_pose_both};
use crate::vision::VisionError;

#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("{0}")]
    Invalid(String),
    #[error("model {0:?} has no pose yet; set it with POST /v1/models/{0}/extrinsics (a grid image and CNC readings) or PUT with R_cw and t_cw")]
    NoPose(String),
    #[error("pixel {index} [{u}, {v}]: {source}; pick pixels that image the plane, or give the plane they lie on")]
    RayMissed {
        index: usize,
        u: f64,
        v: f64,
        source: RayError,
    },
    #[error(transparent)]
    Vision(#[from] VisionError),
}

/// The lens of a model revision.
pub fn camera_of(model: &Model) -> CameraModel {
    let k = Matrix3::from_fn(|r, c| model.k[r][c]);
    CameraModel::new(k, &model.dist)
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]])
}

fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn axis_map(machine: &MachineReadings) -> Result<AxisMap, PoseError> {
    machine.validate().map_err(PoseError::Invalid)?;
    match machine.grid_to_machine.as_deref() {
        None => Ok(AxisMap::identity()),
        Some(text) => AxisMap::parse(text).map_err(PoseError::Invalid),
    }
}

/// The composed transforms of a stored pose.
pub fn tool_pose_of(pose: &Pose) -> Result<ToolPose, PoseError> {
    let map = axis_map(&pose.machine)?;
    let cw = Rigid::new(
        Matrix3::from_fn(|r, c| pose.R_cw[r][c]),
        Vector3::from(pose.t_cw),
    );
    Ok(ToolPose::new(
        cw,
        Vector3::from(pose.machine.cnc_origin),
        Vector3::from(pose.machine.cnc_capture),
        &map,
    ))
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
        machine,
        source,
        image_sha256,
        warnings,
    }
}

/// A pose found elsewhere: R_cw must be a rotation (orthonormal to 1e-3, determinant +1).
pub fn pose_from_external(body: ExternalPose) -> Result<Pose, PoseError> {
    let map = axis_map(&body.machine)?;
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
    let map = axis_map(&machine)?;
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
    Ok(to_api(
        &tool,
        machine,
        PoseSource::Image,
        Some(solved.rms_px),
        Some(sha256),
        warnings,
    ))
}

/// Pixels → 3-D points on the work surface (default) or a given nozzle-frame plane.
pub fn project(model: &Model, request: &ProjectRequest) -> Result<ProjectResponse, PoseError> {
    let pose = model
        .pose
        .as_ref()
        .ok_or_else(|| PoseError::NoPose(model.id.clone()))?;
    let tool = tool_pose_of(pose)?;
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

/// The bead's width on the work surface from the sub-pixel points of its two edges (raw pixels).
#[derive(Debug, Clone, PartialEq)]
pub struct WidthOnPlane {
    /// Distance between the two edge lines across the bead, mm.
    pub mm: f64,
    /// Where the measuring section crosses each edge: nozzle frame, mm.
    pub edges_nozzle_mm: [[f64; 3]; 2],
    /// The same two points in the raw image, pixels.
    pub edges_px: [[f64; 2]; 2],
    /// Every edge point on the work surface, nozzle frame, mm (for a 3-D debug view).
    pub points_nozzle_mm: [Vec<[f64; 3]>; 2],
}

/// Each edge's points meet the work surface; a line is fitted to each on the plane (grid X–Y),
/// and the width is their distance along the normal of the mean direction, measured on the
/// section through the midpoint of the two edges' centroids (the PAW paper's landmarks, but
/// between lines rather than two points).
pub fn width_on_plane(
    model: &Model,
    edge_a: &[[f64; 2]],
    edge_b: &[[f64; 2]],
) -> Result<WidthOnPlane, PoseError> {
    let pose = model
        .pose
        .as_ref()
        .ok_or_else(|| PoseError::NoPose(model.id.clone()))?;
    let tool = tool_pose_of(pose)?;
    if edge_a.len() < 2 || edge_b.len() < 2 {
        return Err(PoseError::Invalid(
            "each bead edge needs at least two points".into(),
        ));
    }
    let on_plane = |edge: &[[f64; 2]]| -> Result<Vec<nalgebra::Vector2<f64>>, PoseError> {
        let res = project(
            model,
            &ProjectRequest {
                pixels: edge.to_vec(),
                plane: None,
            },
        )?;
        Ok(res
            .points
            .iter()
            .map(|p| nalgebra::Vector2::new(p.grid_mm[0], p.grid_mm[1]))
            .collect())
    };
    let (a, b) = (on_plane(edge_a)?, on_plane(edge_b)?);
    let (ca, da) = fit_line(&a);
    let (cb, mut db) = fit_line(&b);
    if da.dot(&db) < 0.0 {
        db = -db;
    }
    let dir = (da + db).normalize();
    let normal = nalgebra::Vector2::new(-dir.y, dir.x);
    let mid = (ca + cb) / 2.0;
    // The section through `mid` along `normal` crosses each edge line.
    let cross = |c: nalgebra::Vector2<f64>, d: nalgebra::Vector2<f64>| {
        let m = nalgebra::Matrix2::from_columns(&[normal, -d]);
        m.try_inverse().map(|inv| {
            let st = inv * (c - mid);
            mid + normal * st.x
        })
    };
    let (Some(pa), Some(pb)) = (cross(ca, da), cross(cb, db)) else {
        return Err(PoseError::Invalid(
            "the two bead edges cross the measuring section at no point".into(),
        ));
    };
    let camera = camera_of(model);
    let nozzle = |p: nalgebra::Vector2<f64>| tool.wn.inverse().apply(&Vector3::new(p.x, p.y, 0.0));
    let pixel = |p: nalgebra::Vector2<f64>| -> [f64; 2] {
        camera
            .project(&tool.cw.apply(&Vector3::new(p.x, p.y, 0.0)))
            .map_or([f64::NAN, f64::NAN], |q| [q.x, q.y])
    };
    Ok(WidthOnPlane {
        mm: (pb - pa).dot(&normal).abs(),
        edges_nozzle_mm: [arr(&nozzle(pa)), arr(&nozzle(pb))],
        edges_px: [pixel(pa), pixel(pb)],
        points_nozzle_mm: [&a, &b].map(|e| e.iter().map(|p| arr(&nozzle(*p))).collect()),
    })
}

/// Centroid and unit direction of the least-squares line through 2-D points.
fn fit_line(points: &[nalgebra::Vector2<f64>]) -> (nalgebra::Vector2<f64>, nalgebra::Vector2<f64>) {
    let n = points.len() as f64;
    let c = points.iter().sum::<nalgebra::Vector2<f64>>() / n;
    let mut cov = nalgebra::Matrix2::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let i = if eig.eigenvalues[0] > eig.eigenvalues[1] {
        0
    } else {
        1
    };
    (c, eig.eigenvectors.column(i).into_owned())
}
