//! The laser line in a frame (structured-light paper): stripe centres per column or row, sub-pixel,
//! from an OpenCV grey Mat. Owns the Mat → stripe step; no camera model, no 3-D, no state.

pub mod board_line;
pub mod crosshair;
pub mod stripe;

use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

pub use stripe::{Along, Method, StripeOptions, StripePoint, StripeResult};

use crate::grey::GreyView;

use crate::VisionError;

/// The stripe centres of a frame and the frame's warnings (`no_stripe`, `two_stripes`,
/// `saturated`).
#[derive(Debug, Clone)]
pub struct StripeFound {
    /// Raw pixels (OpenCV's convention), in line order.
    pub points: Vec<[f64; 2]>,
    /// The stripe finder's full result, its points in the frame's pixels.
    pub result: StripeResult,
    /// Frame warnings as (code, message), the same as `result.warnings`.
    pub warnings: Vec<(&'static str, String)>,
}

/// Runs `f` over a checked view of an 8-bit grey frame (`what` names the frame in errors), or of
/// its sub-rectangle `[x, y, width, height]` (borrowed in place, never copied); a
/// non-continuous Mat (a ROI) is copied once, a continuous one is borrowed.
fn with_view<T>(
    grey: &Mat,
    what: &str,
    rect: Option<[i32; 4]>,
    f: impl FnOnce(&GreyView<'_>) -> T,
) -> Result<T, VisionError> {
    if grey.typ() != CV_8UC1 || grey.empty() {
        return Err(VisionError::InvalidParameter(format!(
            "the {what} must be 8-bit grey (OpenCV type {} given)",
            grey.typ()
        )));
    }
    let owned;
    let m = if grey.is_continuous() {
        grey
    } else {
        owned = grey.try_clone()?;
        &owned
    };
    let (w, h) = (m.cols() as usize, m.rows() as usize);
    let data = m.data_bytes()?;
    let view = match rect {
        None => GreyView::new(w, h, w, data),
        Some([x, y, rw, rh]) => {
            let inside = x >= 0 && y >= 0 && rw > 0 && rh > 0;
            let (x, y, rw, rh) = (x as usize, y as usize, rw as usize, rh as usize);
            if !inside || x + rw > w || y + rh > h {
                return Err(VisionError::InvalidParameter(format!(
                    "the window [{x}, {y}, {rw}, {rh}] does not fit the {w}×{h} {what}"
                )));
            }
            GreyView::new(rw, rh, w, &data[y * w + x..])
        }
    }?;
    Ok(f(&view))
}

/// The laser cross-hair's centre and arm ends in an 8-bit grey frame (raw pixels).
pub fn crosshair_pixels(grey: &Mat) -> Result<crosshair::CrosshairPixels, VisionError> {
    with_view(grey, "cross-hair image", None, |view| {
        crosshair::find_crosshair(view, &crosshair::FindOptions::default())
    })?
    .map_err(|e| {
        VisionError::CrosshairNotFound(format!(
            "the laser cross-hair was not found: {e}; send an image of the cross-hair alone on the dark plate, upright, or its five points"
        ))
    })
}

/// Stripe centres with the default options (Gaussian fit), orientation decided from the frame.
pub fn stripe_pixels(grey: &Mat) -> Result<StripeFound, VisionError> {
    stripe_pixels_with(grey, None, &StripeOptions::default())
}

/// Stripe centres of an 8-bit grey frame.
pub fn stripe_pixels_with(
    grey: &Mat,
    along: Option<Along>,
    options: &StripeOptions,
) -> Result<StripeFound, VisionError> {
    stripe_pixels_in(grey, None, along, options)
}

/// Stripe centres of an 8-bit grey frame, searched only inside `rect` (`[x, y, width, height]`,
/// `None`: all of it) and given in the frame's pixels; no pixel outside `rect` is read.
pub fn stripe_pixels_in(
    grey: &Mat,
    rect: Option<[i32; 4]>,
    along: Option<Along>,
    options: &StripeOptions,
) -> Result<StripeFound, VisionError> {
    let mut result = with_view(grey, "laser frame", rect, |view| {
        stripe::extract(view, along, options)
    })?;
    if let Some([x, y, ..]) = rect {
        for p in &mut result.points {
            p.u += x as f64;
            p.v += y as f64;
        }
    }
    Ok(StripeFound {
        points: result.points.iter().map(|p| [p.u, p.v]).collect(),
        warnings: result.warnings.clone(),
        result,
    })
}
