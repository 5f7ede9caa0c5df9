//! Pure geometry in nalgebra types: the camera model's maths, rigid transforms, the frames of
//! API.md, Euler angles, rays and planes. Owns no images, no OpenCV and no I/O.

pub mod camera;
pub mod covariance;
pub mod crosshair;
pub mod euler;
pub mod frames;
pub mod plane;
pub mod plane_fit;
pub mod position;
pub mod ranging;
pub mod rigid;
pub mod rng;
pub mod scale;

pub use camera::CameraModel;
pub use frames::{AxisMap, ToolPose};
pub use plane::{intersect, Plane, RayError};
pub use rigid::Rigid;
