//! Camera-model maths in nalgebra: lens, frames, Euler angles, rays, planes, fits, covariance,
//! seeded randomness; no OpenCV, no I/O.
//!
//! The bottom layer with the wire types: the OpenCV camera model forward and inverse, the
//! frames of API.md (T_CW · T_WN → T_NC), both Euler solutions, ray ∩ plane, robust plane and
//! scale fits, covariances and sigma points, and the papers' closed forms (laser ranging,
//! cross-hair, positioning). Its tests build with nothing but nalgebra.

#![warn(missing_docs)]

pub mod camera;
pub mod covariance;
pub mod crosshair;
pub mod euler;
pub mod frames;
pub mod hand_eye;
pub mod line_fit;
pub mod plane;
pub mod plane_fit;
pub mod position;
pub mod ranging;
pub mod rigid;
pub mod rng;
pub mod robot_pose;
pub mod scale;

pub use camera::CameraModel;
pub use frames::{AxisMap, ToolPose};
pub use plane::{intersect, Plane, RayError};
pub use rigid::Rigid;
