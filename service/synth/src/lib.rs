//! Scenes with known truth for weldvision: calibration boards, weld beads, laser lines, end faces,
//! rendered through an exact camera model.
//!
//! Owns rendering and the truth that goes with it (a rig's lens and true pose as a
//! [`RigTruth`]); used by tests, the demo and benchmarks, never by measuring.
#![warn(missing_docs)]

pub mod bead;
mod bead_look;
pub mod bead_random;
pub mod calib;
pub mod circle_look;
pub mod crosshair;
pub mod endface;
pub mod laser;
pub mod laser_board;
mod render;
pub mod target;
pub mod torch;

pub use calib::{CalibScene, SynthView};
pub use render::{RenderOptions, Renderer};
pub use target::Target;

/// A synthetic camera as revision 1 of an imported model holds it, and its true pose on the
/// tool: a rig's truth. The measuring crate's `tool_pose::posed` joins the two into the posed
/// model (revision 2) that a synthetic scene is measured through.
#[derive(Debug, Clone)]
pub struct RigTruth {
    /// The camera as revision 1 of an imported model: image size, K and five distortion terms.
    pub model: weldvision_api::Model,
    /// The camera's true grid → camera pose at capture, with the rig's machine readings.
    pub pose: weldvision_api::ExternalPose,
}

/// The truth of a synthetic camera `camera` (`size` in px) whose grid → camera transform is `cw`.
pub fn rig_truth(
    id: &str,
    name: &str,
    camera: &weldvision_geometry::CameraModel,
    size: (usize, usize),
    cw: &weldvision_geometry::Rigid,
    machine: weldvision_api::MachineReadings,
) -> RigTruth {
    let rows = |m: &nalgebra::Matrix3<f64>| [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    let size = weldvision_api::ImageSize {
        width: size.0 as u32,
        height: size.1 as u32,
    };
    RigTruth {
        model: weldvision_api::Model::new(
            id.into(),
            name.into(),
            "2026-01-01T00:00:00Z".into(),
            weldvision_api::ModelSource::Imported,
            size,
            rows(&camera.k),
            camera.dist[..5].to_vec(),
        ),
        pose: weldvision_api::ExternalPose {
            R_cw: rows(&cw.r),
            t_cw: cw.t.into(),
            machine,
        },
    }
}
