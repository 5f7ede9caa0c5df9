//! The laser line in a frame (structured-light paper): stripe centres per column or row, sub-pixel,
//! from an OpenCV grey Mat. Owns the Mat → stripe step; no camera model, no 3-D, no state.

pub mod crosshair;
pub mod stripe;

use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

pub use stripe::{Along, GreyView, Method, StripeOptions, StripePoint, StripeResult};

use crate::vision::VisionError;

/// The stripe centres of a frame and the frame's warnings (`no_stripe`, `two_stripes`,
/// `saturated`).
#[derive(Debug, Clone)]
pub struct StripeFound {
    /// Raw pixels (OpenCV's convention), in line order.
    pub points: Vec<[f64; 2]>,
    pub result: StripeResult,
    pub warnings: Vec<(&'static str, String)>,
}

/// Runs `f` over a checked view of an 8-bit grey frame (`what` names the frame in errors); a
/// non-continuous Mat (a ROI) is copied once, a continuous one is borrowed.
fn with_view<T>(
    gray: &Mat,
    what: &str,
    f: impl FnOnce(&GreyView<'_>) -> T,
) -> Result<T, VisionError> {
    if gray.typ() != CV_8UC1 || gray.empty() {
        return Err(VisionError::InvalidParameter(format!(
            "the {what} must be 8-bit grey (OpenCV type {} given)",
            gray.typ()
        )));
    }
    let owned;
    let m = if gray.is_continuous() {
        gray
    } else {
        owned = gray.try_clone()?;
        &owned
    };
    let (w, h) = (m.cols() as usize, m.rows() as usize);
    let view = GreyView::new(w, h, w, m.data_bytes()?)
        .map_err(|e| VisionError::InvalidParameter(e.to_string()))?;
    Ok(f(&view))
}

/// The laser cross-hair's centre and arm ends in an 8-bit grey frame (raw pixels).
pub fn crosshair_pixels(gray: &Mat) -> Result<crosshair::CrosshairPixels, VisionError> {
    with_view(gray, "cross-hair image", |view| {
        crosshair::find_crosshair(view, &crosshair::FindOptions::default())
    })?
    .map_err(|e| {
        VisionError::CrosshairNotFound(format!(
            "the laser cross-hair was not found: {e}; send an image of the cross-hair alone on the dark plate, upright, or its five points"
        ))
    })
}

/// Stripe centres with the default options (Gaussian fit), orientation decided from the frame.
pub fn stripe_pixels(gray: &Mat) -> Result<StripeFound, VisionError> {
    stripe_pixels_with(gray, None, &StripeOptions::default())
}

/// Stripe centres of an 8-bit grey frame.
pub fn stripe_pixels_with(
    gray: &Mat,
    along: Option<Along>,
    options: &StripeOptions,
) -> Result<StripeFound, VisionError> {
    let result = with_view(gray, "laser frame", |view| {
        stripe::extract(view, along, options)
    })?;
    Ok(StripeFound {
        points: result.points.iter().map(|p| [p.u, p.v]).collect(),
        warnings: result.warnings.clone(),
        result,
    })
}
