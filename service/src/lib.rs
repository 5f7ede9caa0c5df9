//! The weldvision service as a library: geometry, vision, storage, HTTP and the synthetic renderer.
//! Arrows go one way: http → vision + geometry + store; vision → geometry; nothing imports http.

pub mod calibration;
pub mod geometry;
pub mod http;
pub mod store;
pub mod synth;
pub mod tool_pose;
pub mod vision;
