//! The weldvision product's operations: calibration as a model, tool pose, uncertainty, light
//! plane, scale and position, width profile and filter, depth, a frame measured, weld judgement.
//!
//! Vision results and stored models in, the API's answers out, once; pure over images and
//! numbers. No I/O, no clock, no ids, no routes: what the binary gives (a [`calibration::ModelStamp`])
//! or adds (how to give a model what it lacks) stays there.
#![warn(missing_docs)]

pub mod base_frame;
pub mod calibration;
pub mod convert;
pub mod depth;
pub mod hand_eye;
pub mod judge;
pub mod laser_board;
pub mod laser_plane;
pub mod measurer;
pub mod natural_order;
pub mod positioning;
pub mod tool_pose;
pub mod uncertainty;
mod width_filter;
pub mod width_profile;
