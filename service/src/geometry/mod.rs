//! Pure geometry in nalgebra types: the camera model's maths and rigid transforms.
//! Owns no images, no OpenCV and no I/O; everything here is a function of numbers.

pub mod camera;
pub mod rigid;

pub use camera::CameraModel;
pub use rigid::Rigid;
