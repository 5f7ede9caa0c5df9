//! OpenCV image work: decoding, pattern detection and calibration, as pure functions over images.
//! Owns every call into OpenCV; never touches storage, HTTP or the async runtime.

pub mod calibrate;
pub mod charuco;
pub mod decode;
pub mod detect;
pub mod error;
pub mod grid_order;
pub mod laser;
pub mod marks;
pub mod pose;
pub mod width;

pub use error::VisionError;
