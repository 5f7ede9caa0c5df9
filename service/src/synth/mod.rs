//! Synthetic scenes with known truth: targets rendered through an exact OpenCV camera model.
//! Owns rendering and the truth that goes with it; used by tests, the demo and benchmarks, never by measuring.

pub mod bead;
pub mod bead_look;
pub mod calib;
pub mod circle_look;
pub mod crosshair;
pub mod endface;
pub mod laser;
pub mod render;
pub mod rng;
pub mod target;
pub mod torch;

pub use calib::{CalibScene, SynthView};
pub use render::{RenderOptions, Renderer};
pub use target::Target;

/// A synthetic camera with its true pose as a stored model revision would hold it (revision 2,
/// source `pose`): the reference model for measuring a synthetic scene.
pub fn posed_model(
    id: &str,
    name: &str,
    camera: &crate::geometry::CameraModel,
    size: (usize, usize),
    cw: &crate::geometry::Rigid,
    machine: weldvision_api::MachineReadings,
) -> Result<weldvision_api::Model, crate::tool_pose::PoseError> {
    let rows = |m: &nalgebra::Matrix3<f64>| [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    let pose = crate::tool_pose::pose_from_external(weldvision_api::ExternalPose {
        R_cw: rows(&cw.r),
        t_cw: cw.t.into(),
        machine,
    })?;
    Ok(weldvision_api::Model {
        id: id.into(),
        name: name.into(),
        revision: 2,
        created_at: "2026-01-01T00:00:00Z".into(),
        source: weldvision_api::ModelSource::Pose,
        image_size: weldvision_api::ImageSize {
            width: size.0 as u32,
            height: size.1 as u32,
        },
        k: rows(&camera.k),
        dist: camera.dist[..5].to_vec(),
        rms_px: None,
        per_view: vec![],
        std: None,
        covariance: None,
        projection_u_px: None,
        coverage: None,
        warnings: vec![],
        origin_ambiguous: false,
        pattern: None,
        options: None,
        pose: Some(pose),
        laser_plane: None,
        scale: None,
    })
}
