//! The weldvision service as a library: geometry, vision, storage, HTTP and the synthetic renderer.
//! Arrows go one way: http → vision + geometry + store; vision → geometry; nothing imports http.

pub mod calibration;
pub mod client;
pub mod convert;
pub mod debug;
pub mod depth;
pub mod geometry;
pub mod http;
pub mod ids;
pub mod laser_plane;
pub mod measure;
pub mod natural_order;
pub mod offline;
pub mod positioning;
pub mod remedy;
pub mod store;
pub mod stream;
pub mod synth;
pub mod telemetry;
pub mod tool_pose;
pub mod uncertainty;
pub mod vision;
pub mod weld;
pub mod width_filter;
pub mod width_profile;
