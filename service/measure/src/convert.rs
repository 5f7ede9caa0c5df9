//! The API ↔ geometry conversions, in one place: a model's lens, a stored pose's transforms,
//! matrices and vectors as the API's rows, covariances as the API's named matrices.

use nalgebra::{DMatrix, Matrix3, Vector3};
use weldvision_api::{Covariance, MachineReadings, Model, Pose};

use weldvision_geometry::{AxisMap, CameraModel, Rigid, ToolPose};

/// The lens of a model revision.
pub fn camera_of(model: &Model) -> CameraModel {
    let k = Matrix3::from_fn(|r, c| model.k[r][c]);
    CameraModel::new(k, &model.dist)
}

/// A 3×3 matrix as the API's rows.
pub fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]])
}

/// A vector as the API's array.
pub fn arr(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// The grid → machine axis map of CNC readings, checked.
pub fn axis_map(machine: &MachineReadings) -> Result<AxisMap, String> {
    machine.validate()?;
    match machine.grid_to_machine.as_deref() {
        None => Ok(AxisMap::identity()),
        Some(text) => AxisMap::parse(text),
    }
}

/// The composed transforms of a stored pose.
pub fn tool_pose_of(pose: &Pose) -> Result<ToolPose, String> {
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

/// A covariance as the API shows it.
pub fn covariance_to_api(names: &[String], m: &DMatrix<f64>) -> Covariance {
    Covariance {
        params: names.to_vec(),
        matrix: (0..m.nrows())
            .map(|r| (0..m.ncols()).map(|c| m[(r, c)]).collect())
            .collect(),
    }
}

/// The matrix of an API covariance; `None` when it is not square in its names.
pub fn covariance_from_api(c: &Covariance) -> Option<DMatrix<f64>> {
    let n = c.params.len();
    if c.matrix.len() != n || c.matrix.iter().any(|r| r.len() != n) {
        return None;
    }
    let m = DMatrix::from_fn(n, n, |r, col| c.matrix[r][col]);
    m.iter().all(|v| v.is_finite()).then_some(m)
}
