//! OpenCV image work for weldvision: decoding, pattern detection, the calibration solve, the
//! width tracker, laser stripes, marks.
//!
//! Pure functions over images (8-bit grey `Mat`s and the one grey view, [`grey::GreyView`]);
//! every call into OpenCV and libjpeg-turbo is here. Never touches storage, HTTP, the async
//! runtime, clocks or ids; answers in geometry's nalgebra types and the API's wire types.
#![warn(missing_docs)]

pub mod board_plane;
pub mod calibrate;
pub mod charuco;
mod circle_centre;
pub mod circles;
pub mod decode;
pub mod detect;
pub mod detection;
mod error;
pub mod grey;
mod grid_order;
pub mod hand_eye;
pub mod hdr;
mod jpeg;
pub mod laser;
pub mod marks;
pub mod pose;
pub mod region;
pub mod width;

pub use error::VisionError;

/// Turns OpenCV's own thread pool off for the whole process. The service runs its work in
/// parallel itself (streams and a stream's frames on blocking threads, a calibration's images
/// on rayon), and OpenCV splitting every small window filter across the cores besides costs
/// more in hand-offs and idle spinning than it gains (about 6 % of a stream's CPU per frame).
pub fn own_the_threads() -> Result<(), VisionError> {
    opencv::core::set_num_threads(0)?;
    Ok(())
}
