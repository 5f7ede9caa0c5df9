//! Robot wire types (API.md "Hand-eye: a camera on a robot"): a flange pose in the notations
//! robot controllers give, a rigid transform, and the hand-eye result. Shapes and checks only.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::Warning;

/// A flange (or tool) pose in the robot's base frame, x_base = R·x_flange + t, written one way:
/// `matrix` (4 × 4) alone, or `xyz` with one of `quat_wxyz` (ABB), `abc_deg` (KUKA:
/// R = Rz(A)·Ry(B)·Rx(C)), `wpr_deg` (Fanuc: R = Rz(R)·Ry(P)·Rx(W)), `rotvec` (Universal
/// Robots, radians). Translations in the request's `units`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotPose {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matrix: Option<[[f64; 4]; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub xyz: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quat_wxyz: Option<[f64; 4]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub abc_deg: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wpr_deg: Option<[f64; 3]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotvec: Option<[f64; 3]>,
}

/// The notations of [`RobotPose`], by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Notation {
    Matrix,
    QuatWxyz,
    AbcDeg,
    WprDeg,
    RotVec,
}

impl Notation {
    pub fn name(self) -> &'static str {
        match self {
            Notation::Matrix => "matrix",
            Notation::QuatWxyz => "xyz + quat_wxyz",
            Notation::AbcDeg => "xyz + abc_deg",
            Notation::WprDeg => "xyz + wpr_deg",
            Notation::RotVec => "xyz + rotvec",
        }
    }
}

impl RobotPose {
    /// Which notation the pose is written in, or what is wrong with it.
    pub fn notation(&self) -> Result<Notation, String> {
        let rotations = [
            (self.quat_wxyz.is_some(), Notation::QuatWxyz),
            (self.abc_deg.is_some(), Notation::AbcDeg),
            (self.wpr_deg.is_some(), Notation::WprDeg),
            (self.rotvec.is_some(), Notation::RotVec),
        ];
        let given: Vec<Notation> = rotations
            .iter()
            .filter(|(set, _)| *set)
            .map(|(_, n)| *n)
            .collect();
        match (self.matrix.is_some(), self.xyz.is_some(), given.as_slice()) {
            (true, false, []) => Ok(Notation::Matrix),
            (true, _, _) => Err(
                "a pose with `matrix` takes nothing else (the 4 × 4 holds the position)".into(),
            ),
            (false, true, [one]) => Ok(*one),
            (false, false, _) => Err(
                "a pose needs `matrix` (4 × 4), or `xyz` with one of quat_wxyz, abc_deg, wpr_deg, rotvec"
                    .into(),
            ),
            (false, true, []) => Err(
                "the pose has `xyz` but no rotation; add one of quat_wxyz, abc_deg, wpr_deg, rotvec"
                    .into(),
            ),
            (false, _, many) => Err(format!(
                "the pose gives its rotation {} ways ({}); give one",
                many.len(),
                many.iter().map(|n| n.name()).collect::<Vec<_>>().join(", ")
            )),
        }
    }
}

/// A rigid transform: x_parent = R·x_child + t.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Transform {
    #[serde(rename = "R")]
    #[schema(rename = "R")]
    pub r: [[f64; 3]; 3],
    pub t_mm: [f64; 3],
}

/// Where the camera rides.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum HandEyeSetup {
    /// The camera rides on the flange; the grid is fixed in the cell.
    #[default]
    EyeInHand,
    /// The camera is fixed in the cell; the grid rides on the flange.
    EyeToHand,
}

/// How far the fixed object's pose, computed through each view, scatters about its mean.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HandEyeConsistency {
    pub t_rms_mm: f64,
    pub r_rms_deg: f64,
}

/// Standard uncertainties of the camera transform: translation per axis (mm) and rotation about
/// each axis of the parent frame (degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HandEyeUncertainty {
    pub t_mm: [f64; 3],
    pub r_deg: [f64; 3],
}

/// One view of the hand-eye calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HandEyeView {
    pub file: String,
    pub used: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Reprojection RMS of the grid through the solved transforms and this view's robot pose, px.
    pub rms_px: Option<f64>,
    /// How far the fixed object's pose through this view lies from the mean, mm.
    pub t_mm: Option<f64>,
    /// The same, rotation, degrees.
    pub r_deg: Option<f64>,
}

/// A hand-eye calibration: the camera's transform on the robot and the fixed object's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HandEye {
    pub setup: HandEyeSetup,
    /// Eye-in-hand: the camera in the flange frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_in_flange: Option<Transform>,
    /// Eye-in-hand: the grid in the base frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_in_base: Option<Transform>,
    /// Eye-to-hand: the camera in the base frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_in_base: Option<Transform>,
    /// Eye-to-hand: the grid in the flange frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid_in_flange: Option<Transform>,
    /// Reprojection RMS over the used views, px.
    pub rms_px: f64,
    pub consistency: HandEyeConsistency,
    pub u: HandEyeUncertainty,
    pub per_view: Vec<HandEyeView>,
    /// How it was solved, e.g. `park+joint`.
    pub method: String,
    pub warnings: Vec<Warning>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_is_written_one_way_or_refused_saying_how() {
        let p: RobotPose = serde_json::from_str(r#"{"xyz":[1,2,3],"abc_deg":[0,0,0]}"#).unwrap();
        assert_eq!(p.notation(), Ok(Notation::AbcDeg));
        let m: RobotPose =
            serde_json::from_str(r#"{"matrix":[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#)
                .unwrap();
        assert_eq!(m.notation(), Ok(Notation::Matrix));
        let two: RobotPose =
            serde_json::from_str(r#"{"xyz":[1,2,3],"abc_deg":[0,0,0],"rotvec":[0,0,0]}"#).unwrap();
        assert!(two.notation().unwrap_err().contains("2 ways"));
        let none: RobotPose = serde_json::from_str(r#"{"xyz":[1,2,3]}"#).unwrap();
        assert!(none.notation().unwrap_err().contains("no rotation"));
        assert!(serde_json::from_str::<RobotPose>(r#"{"xyz":[1,2,3],"euler":[0,0,0]}"#).is_err());
    }
}
