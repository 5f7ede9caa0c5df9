//! A frame's answer in the robot's base frame: with the model's hand-eye result and the frame's
//! `robot` (the flange pose when it was taken), the camera's pose, the width's landmarks and the
//! depth profile are added in base coordinates. Owns that one transform per frame; measuring
//! itself stays in the nozzle and camera frames.

use nalgebra::{Matrix3, Vector3};
use weldvision_api::{
    FrameHeader, HandEyeSetup, Measurement, Model, RobotPose, Transform, Warning,
};

use crate::convert::{rows, tool_pose_of};
use crate::hand_eye::flange_poses;
use weldvision_geometry::Rigid;

/// The model's hand-eye result, ready for frames.
#[derive(Debug, Clone)]
pub struct BaseFrame {
    setup: HandEyeSetup,
    /// The camera in the flange (eye-in-hand) or in the base (eye-to-hand).
    camera: Rigid,
    /// Nozzle frame → camera frame, when the model has a pose.
    camera_from_nozzle: Option<Rigid>,
}

fn rigid(t: &Transform) -> Rigid {
    Rigid::new(Matrix3::from_fn(|r, c| t.r[r][c]), Vector3::from(t.t_mm))
}

impl BaseFrame {
    /// The model's hand-eye result, if it has one.
    pub fn of(model: &Model) -> Option<Self> {
        let he = model.hand_eye.as_ref()?;
        let camera = match he.setup {
            HandEyeSetup::EyeInHand => he.camera_in_flange.as_ref()?,
            HandEyeSetup::EyeToHand => he.camera_in_base.as_ref()?,
        };
        let camera_from_nozzle = model
            .pose
            .as_ref()
            .and_then(|p| tool_pose_of(p).ok())
            .map(|t| t.nc.inverse());
        Some(BaseFrame {
            setup: he.setup,
            camera: rigid(camera),
            camera_from_nozzle,
        })
    }

    /// The camera in the base frame for an image taken at `robot`: `Ok(None)` when a camera on
    /// the flange comes without `robot`.
    pub fn camera_in_base(&self, robot: Option<&RobotPose>) -> Result<Option<Rigid>, String> {
        match self.setup {
            HandEyeSetup::EyeToHand => Ok(Some(self.camera)),
            HandEyeSetup::EyeInHand => {
                let Some(robot) = robot else {
                    return Ok(None);
                };
                let flange =
                    flange_poses(std::slice::from_ref(robot), "mm").map_err(|e| e.to_string())?;
                Ok(flange.first().map(|b| b.compose(&self.camera)))
            }
        }
    }

    /// Nozzle frame → base frame for an image taken at `robot` (needs the model's pose).
    pub fn nozzle_to_base(&self, robot: Option<&RobotPose>) -> Result<Option<Rigid>, String> {
        let (Some(camera), Some(to_camera)) =
            (self.camera_in_base(robot)?, self.camera_from_nozzle)
        else {
            return Ok(None);
        };
        Ok(Some(camera.compose(&to_camera)))
    }
}

/// Adds the base frame to `m` (`pose.camera_in_base`, `position.base_mm`, `width.edges_base_mm`,
/// `depth.profile_base_mm`) when the model has a hand-eye result and the frame gives what it
/// needs; a frame whose `robot` cannot be read gets the warning `robot_invalid`, and a frame
/// with `robot` for a model without a hand-eye result `no_hand_eye`.
pub fn add_base_frame(m: &mut Measurement, header: Option<&FrameHeader>, base: Option<&BaseFrame>) {
    let Some(base) = base else {
        if header.is_some_and(|h| h.robot.is_some()) {
            m.warnings.push(Warning::new(
                "no_hand_eye",
                "the frame carries robot, but the model has no hand-eye result, so nothing is given in the robot's base frame",
            ));
        }
        return;
    };
    let camera = match base.camera_in_base(header.and_then(|h| h.robot.as_ref())) {
        Ok(Some(c)) => c,
        Ok(None) => return,
        Err(e) => {
            m.warnings.push(Warning::new(
                "robot_invalid",
                format!("the frame's robot pose cannot be used: {e}"),
            ));
            return;
        }
    };
    if let Some(Some(p)) = m.position.as_mut() {
        p.base_mm = p.camera_mm.map(|c| {
            let q = camera.apply(&Vector3::from(c));
            [q.x, q.y, q.z]
        });
    }
    if let Some(Some(p)) = m.pose.as_mut() {
        p.camera_in_base = Some(Transform {
            r: rows(&camera.r),
            t_mm: [camera.t.x, camera.t.y, camera.t.z],
        });
    }
    let Some(to_camera) = base.camera_from_nozzle else {
        return;
    };
    let to_base = camera.compose(&to_camera);
    let moved = |p: &[f64; 3]| {
        let q = to_base.apply(&Vector3::from(*p));
        [q.x, q.y, q.z]
    };
    if let Some(Some(w)) = m.width.as_mut() {
        w.edges_base_mm = w.edges_nozzle_mm.map(|e| [moved(&e[0]), moved(&e[1])]);
    }
    if let Some(Some(d)) = m.depth.as_mut() {
        d.profile_base_mm = Some(d.profile_nozzle_mm.iter().map(moved).collect());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use weldvision_api::{
        HandEye, HandEyeConsistency, HandEyeUncertainty, ImageSize, ModelSource,
        PositionMeasurement, PositionPath,
    };

    fn model(hand_eye: Option<HandEye>) -> Model {
        Model {
            hand_eye,
            ..Model::new(
                "m".into(),
                "m".into(),
                "2026-12-24T00:00:00Z".into(),
                ModelSource::Imported,
                ImageSize {
                    width: 640,
                    height: 480,
                },
                [[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]],
                vec![0.0; 5],
            )
        }
    }

    fn eye_in_hand() -> HandEye {
        HandEye {
            setup: HandEyeSetup::EyeInHand,
            // The camera 100 mm along the flange's z, turned half a turn about it.
            camera_in_flange: Some(Transform {
                r: [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]],
                t_mm: [0.0, 0.0, 100.0],
            }),
            grid_in_base: None,
            camera_in_base: None,
            grid_in_flange: None,
            rms_px: 0.1,
            consistency: HandEyeConsistency {
                t_rms_mm: 0.0,
                r_rms_deg: 0.0,
            },
            u: HandEyeUncertainty {
                t_mm: [0.0; 3],
                r_deg: [0.0; 3],
            },
            per_view: vec![],
            method: "park+joint".into(),
            warnings: vec![],
        }
    }

    fn measured() -> Measurement {
        Measurement {
            seq: 0,
            width: None,
            pose: None,
            depth: None,
            position: Some(Some(PositionMeasurement {
                robot_mm: [0.0; 3],
                pixel: [320.0, 240.0],
                path: PositionPath::Ray,
                f_px_per_mm: 1.0,
                range_mm: None,
                z_confirmed: None,
                camera_mm: Some([10.0, 0.0, 200.0]),
                base_mm: None,
            })),
            latency_ms: 0.0,
            warnings: vec![],
        }
    }

    #[test]
    fn a_point_seen_from_the_flange_lands_where_flange_and_camera_put_it() {
        let base = BaseFrame::of(&model(Some(eye_in_hand())));
        // The flange 500 mm along the base's x, square to it.
        let header = FrameHeader {
            robot: Some(weldvision_api::RobotPose {
                xyz: Some([500.0, 0.0, 0.0]),
                abc_deg: Some([0.0, 0.0, 0.0]),
                ..Default::default()
            }),
            ..Default::default()
        };
        let mut m = measured();
        add_base_frame(&mut m, Some(&header), base.as_ref());
        let p = m.position.unwrap().unwrap();
        // camera (10, 0, 200) → flange (−10, 0, 300) → base (490, 0, 300).
        let b = p.base_mm.unwrap();
        assert!(
            (b[0] - 490.0).abs() < 1e-9 && b[1].abs() < 1e-9 && (b[2] - 300.0).abs() < 1e-9,
            "{b:?}"
        );
        assert!(m.warnings.is_empty());
    }

    #[test]
    fn a_robot_pose_without_a_hand_eye_result_or_that_is_no_rotation_is_a_warning() {
        let header = FrameHeader {
            robot: Some(weldvision_api::RobotPose {
                xyz: Some([0.0; 3]),
                quat_wxyz: Some([2.0, 0.0, 0.0, 0.0]),
                ..Default::default()
            }),
            ..Default::default()
        };
        let mut m = measured();
        add_base_frame(&mut m, Some(&header), BaseFrame::of(&model(None)).as_ref());
        assert_eq!(m.warnings[0].code, "no_hand_eye");
        let mut m = measured();
        let base = BaseFrame::of(&model(Some(eye_in_hand())));
        add_base_frame(&mut m, Some(&header), base.as_ref());
        assert_eq!(m.warnings[0].code, "robot_invalid", "{:?}", m.warnings);
        assert!(m.position.unwrap().unwrap().base_mm.is_none());
    }
}
