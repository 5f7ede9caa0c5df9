//! The vision layer's one error type: what can go wrong between image bytes and a solved camera.
//! Owns the wording a user sees; the HTTP status and problem code are chosen in http/error.rs.

use weldvision_api::ImageSize;

#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    #[error("image {file:?} cannot be used: {reason}; send PNG, JPEG, BMP or TIFF files")]
    UnsupportedImage { file: String, reason: String },

    #[error("image {file:?} is damaged: {reason}; upload the original file again")]
    CorruptImage { file: String, reason: String },

    #[error(
        "image {file:?} is {width}×{height} pixels, over the limit of {max_side} pixels a side \
         and {max_pixels} pixels in all; send smaller images"
    )]
    ImageTooLarge {
        file: String,
        width: u32,
        height: u32,
        max_side: u32,
        max_pixels: u64,
    },

    #[error("the images differ in size: most are {expected}, but {}; send one camera's images at one resolution, or set options.mixed_sizes to \"drop_minority\"", list_sizes(.odd))]
    ImageSizeMismatch {
        expected: ImageSize,
        odd: Vec<(String, ImageSize)>,
    },

    #[error("{0}")]
    PatternNotFound(String),

    #[error("{0}")]
    CrosshairNotFound(String),

    #[error("{0}")]
    TooFewViews(String),

    #[error("{0}")]
    InvalidParameter(String),

    #[error("the calibration could not be solved: {0}; check the pattern dimensions and send views from varied angles")]
    SolveFailed(String),

    #[error("image processing failed: {0}")]
    Internal(String),

    /// A measurement needs pixels a partial decode of its frame does not hold (or the whole
    /// frame): the frame is decoded whole and measured again. Never reaches a client.
    #[error("image processing failed: the frame was decoded in part and its measurement needs the whole of it")]
    PartialFrame,
}

fn list_sizes(odd: &[(String, ImageSize)]) -> String {
    odd.iter()
        .map(|(f, s)| format!("{f:?} is {s}"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl From<opencv::Error> for VisionError {
    fn from(e: opencv::Error) -> Self {
        VisionError::Internal(e.message)
    }
}
