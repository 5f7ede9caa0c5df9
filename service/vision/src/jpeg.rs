//! Stream JPEGs to 8-bit grey through libjpeg-turbo directly (csrc/jpeg_grey.c): the whole frame,
//! or only a [`Region`]'s rows and columns (libjpeg's scanline crop and skip), into a Mat the
//! caller may reuse. The pixels decoded are those of OpenCV's `imdecode` (the same library, the
//! same settings). Owns the FFI; sizes and limits are checked by `decode`.

use std::ffi::{c_char, c_int, c_uchar, c_uint, c_ulong, CStr};

use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;

use super::region::{DecodedPart, Region};
use super::VisionError;

extern "C" {
    fn wv_jpeg_grey(
        data: *const c_uchar,
        len: c_ulong,
        out: *mut c_uchar,
        stride: usize,
        width: c_uint,
        height: c_uint,
        rows: *mut c_uchar,
        x0: c_uint,
        x1: c_uint,
        cx0: *mut c_uint,
        cx1: *mut c_uint,
        msg: *mut c_char,
        msglen: usize,
    ) -> c_int;
}

/// What a direct decode gave.
#[derive(Debug)]
pub enum Decoded {
    /// Decoded; `Some` coverage when only part of the frame was.
    Done(Option<DecodedPart>),
    /// Not a JPEG this path decodes (CMYK, RGB or Adobe colour, or another size than its
    /// header's): decode it with OpenCV.
    Unsupported,
}

/// Decodes `bytes` (a JPEG of `width`×`height`, already checked) into `out`, which is made a
/// continuous CV_8UC1 Mat of that size (kept when it already is one). With a region, only its
/// rows (in whole row groups) and columns are decoded; the rest of `out` keeps what it held.
pub fn decode_grey_into(
    file: &str,
    bytes: &[u8],
    width: u32,
    height: u32,
    region: Option<&Region>,
    out: &mut Mat,
) -> Result<Decoded, VisionError> {
    if out.rows() != height as i32
        || out.cols() != width as i32
        || out.typ() != CV_8UC1
        || !out.is_continuous()
    {
        // Zeroed once: a pooled Mat is reused as it is.
        *out = Mat::new_rows_cols_with_default(height as i32, width as i32, CV_8UC1, 0.into())?;
    }
    let stride = width as usize;
    let data = out.data_bytes_mut()?;
    if data.len() < stride * height as usize {
        return Err(VisionError::Internal("frame buffer too short".into()));
    }
    let mut rows: Option<Vec<u8>> = region.map(|r| {
        let mut v: Vec<u8> = r.rows.iter().map(|&w| w as u8).collect();
        v.resize(height as usize, 0);
        v
    });
    let (x0, x1) = region.map_or((0, 0), |r| (r.x0.min(width), r.x1.min(width)));
    let (mut cx0, mut cx1) = (0 as c_uint, 0 as c_uint);
    let mut msg = [0 as c_char; 200];
    // SAFETY: `data` holds height rows of `stride` bytes; `rows` (when given) holds `height`
    // flags; `bytes` is read only; the C side writes at most `msg.len()` bytes, NUL included.
    let status = unsafe {
        wv_jpeg_grey(
            bytes.as_ptr(),
            bytes.len() as c_ulong,
            data.as_mut_ptr(),
            stride,
            width,
            height,
            rows.as_mut()
                .map_or(std::ptr::null_mut(), |r| r.as_mut_ptr()),
            x0,
            x1,
            &mut cx0,
            &mut cx1,
            msg.as_mut_ptr(),
            msg.len(),
        )
    };
    match status {
        0 => {
            let coverage = rows.map(|r| DecodedPart::new(&r, cx0 as usize, cx1 as usize));
            Ok(Decoded::Done(
                coverage.filter(|c| !c.is_whole(width as usize, height as usize)),
            ))
        }
        1 => Ok(Decoded::Unsupported),
        _ => {
            // SAFETY: the C side always NUL-terminates within the buffer.
            let text = unsafe { CStr::from_ptr(msg.as_ptr()) }.to_string_lossy();
            Err(VisionError::CorruptImage {
                file: file.to_string(),
                reason: format!("the decoder failed: {text}"),
            })
        }
    }
}
