//! The vision layer's one error type: what can go wrong between image bytes and a solved camera.
//! Owns the wording a user sees; the HTTP status and problem code are chosen in http/error.rs.

use weldvision_api::ImageSize;

/// Everything that can go wrong in the vision layer, each with the message a user sees.
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// The bytes are not an image format the service reads (PNG, JPEG, BMP or TIFF).
    #[error("image {file:?} cannot be used: {reason}; send PNG, JPEG, BMP or TIFF files")]
    UnsupportedImage {
        /// The uploaded file's name.
        file: String,
        /// What the decoder said.
        reason: String,
    },

    /// The image's header or pixels are damaged or cut short.
    #[error("image {file:?} is damaged: {reason}; upload the original file again")]
    CorruptImage {
        /// The uploaded file's name.
        file: String,
        /// What the decoder said.
        reason: String,
    },

    /// The size in the image's header is over the decode limits (checked before any pixel is
    /// decoded).
    #[error(
        "image {file:?} is {width}×{height} pixels, over the limit of {max_side} pixels a side \
         and {max_pixels} pixels in all; send smaller images"
    )]
    ImageTooLarge {
        /// File name of the image.
        file: String,
        /// Width from the header, px.
        width: u32,
        /// Height from the header, px.
        height: u32,
        /// The limit on either side, px.
        max_side: u32,
        /// The limit on width × height, pixels.
        max_pixels: u64,
    },

    /// Images differ in size from the size expected (the most common one, or the one the
    /// measurement needs).
    #[error("the images differ in size: most are {expected}, but {}; send one camera's images at one resolution, or set options.mixed_sizes to \"drop_minority\"", list_sizes(.odd))]
    ImageSizeMismatch {
        /// The size the images should have, px.
        expected: ImageSize,
        /// File name and size of each image that differs.
        odd: Vec<(String, ImageSize)>,
    },

    /// The calibration pattern or grid was not found; holds the message.
    #[error("{0}")]
    PatternNotFound(String),

    /// The laser cross-hair was not found in its image; holds the message.
    #[error("{0}")]
    CrosshairNotFound(String),

    /// Too few views to calibrate (none sent, or the pattern found in fewer than the minimum);
    /// holds the message.
    #[error("{0}")]
    TooFewViews(String),

    /// A parameter, pattern, option or frame is invalid; holds the message.
    #[error("{0}")]
    InvalidParameter(String),

    /// The calibration or grid-pose solve failed or found no solution; holds the reason.
    #[error("the calibration could not be solved: {0}; check the pattern dimensions and send views from varied angles")]
    SolveFailed(String),

    /// An unexpected failure inside OpenCV or the vision code; holds its message.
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
