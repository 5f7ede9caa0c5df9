//! Image bytes to OpenCV Mats: format by magic bytes, size from the header before any pixel is
//! decoded (decompression bombs), then libjpeg/libpng via imdecode (stream JPEGs via [`super::jpeg`], whole or a region;
//! 16-bit PNG and TIFF kept at their depth where a measurement reads them so).
//! Owns nothing beyond decoding.

use opencv::core::{Mat, Vector, CV_16U, CV_8U};
use opencv::imgcodecs;
use opencv::prelude::*;

use super::error::VisionError;
use super::hdr;
use super::jpeg;
use super::region::{DecodedPart, Region};

/// The image formats the service reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// PNG, recognised by its 8-byte signature.
    Png,
    /// JPEG, recognised by its start-of-image marker `FF D8 FF`.
    Jpeg,
    /// BMP, recognised by its leading `BM`.
    Bmp,
    /// TIFF, little-endian (`II`, 42) or big-endian (`MM`, 42).
    Tiff,
}

impl ImageFormat {
    /// Recognises a format from the first bytes of a file.
    pub fn sniff(bytes: &[u8]) -> Option<Self> {
        match bytes {
            [0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A, ..] => Some(Self::Png),
            [0xFF, 0xD8, 0xFF, ..] => Some(Self::Jpeg),
            [b'B', b'M', ..] => Some(Self::Bmp),
            [b'I', b'I', 42, 0, ..] | [b'M', b'M', 0, 42, ..] => Some(Self::Tiff),
            _ => None,
        }
    }
}

/// The largest image the service will decode.
#[derive(Debug, Clone, Copy)]
pub struct DecodeLimits {
    /// Largest width or height accepted, px (default 16 384).
    pub max_side: u32,
    /// Largest width × height accepted, pixels (default 64 000 000).
    pub max_pixels: u64,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        Self {
            max_side: 16_384,
            max_pixels: 64_000_000,
        }
    }
}

fn be16(b: &[u8], i: usize) -> Option<u32> {
    Some(u16::from_be_bytes([*b.get(i)?, *b.get(i + 1)?]) as u32)
}
fn be32(b: &[u8], i: usize) -> Option<u32> {
    Some(u32::from_be_bytes(b.get(i..i + 4)?.try_into().ok()?))
}

/// Width and height from the file header, without decoding pixels.
pub fn header_size(format: ImageFormat, b: &[u8]) -> Option<(u32, u32)> {
    match format {
        ImageFormat::Png => {
            (b.get(12..16)? == b"IHDR").then_some(())?;
            Some((be32(b, 16)?, be32(b, 20)?))
        }
        ImageFormat::Bmp => {
            let w = i32::from_le_bytes(b.get(18..22)?.try_into().ok()?);
            let h = i32::from_le_bytes(b.get(22..26)?.try_into().ok()?);
            Some((w.unsigned_abs(), h.unsigned_abs()))
        }
        ImageFormat::Jpeg => {
            let mut i = 2;
            loop {
                while *b.get(i)? != 0xFF {
                    i += 1;
                }
                while *b.get(i)? == 0xFF {
                    i += 1;
                }
                let marker = *b.get(i)?;
                i += 1;
                match marker {
                    0xD0..=0xD9 | 0x01 => continue,
                    0xC0..=0xCF if !matches!(marker, 0xC4 | 0xC8 | 0xCC) => {
                        return Some((be16(b, i + 5)?, be16(b, i + 3)?));
                    }
                    _ => i += be16(b, i)? as usize,
                }
            }
        }
        ImageFormat::Tiff => {
            let le = b.first()? == &b'I';
            let u16_at = |i: usize| -> Option<u32> {
                let v = [*b.get(i)?, *b.get(i + 1)?];
                Some(if le {
                    u16::from_le_bytes(v)
                } else {
                    u16::from_be_bytes(v)
                } as u32)
            };
            let u32_at = |i: usize| -> Option<u32> {
                let v: [u8; 4] = b.get(i..i + 4)?.try_into().ok()?;
                Some(if le {
                    u32::from_le_bytes(v)
                } else {
                    u32::from_be_bytes(v)
                })
            };
            let ifd = u32_at(4)? as usize;
            let n = u16_at(ifd)? as usize;
            let (mut w, mut h) = (None, None);
            for e in 0..n.min(512) {
                let at = ifd + 2 + 12 * e;
                let tag = u16_at(at)?;
                let value = match u16_at(at + 2)? {
                    3 => u16_at(at + 8)?,
                    4 => u32_at(at + 8)?,
                    _ => continue,
                };
                match tag {
                    256 => w = Some(value),
                    257 => h = Some(value),
                    _ => {}
                }
            }
            Some((w?, h?))
        }
    }
}

/// Checks format and size, then decodes to 8-bit grey. `file` names the image in errors. A
/// 16-bit PNG or TIFF comes to 8 bits at its scene's gain (`hdr`): its glare clipped, not its
/// scene.
pub fn decode_grey(file: &str, bytes: &[u8], limits: &DecodeLimits) -> Result<Mat, VisionError> {
    let mat = decode_grey_any_depth(file, bytes, limits)?;
    if mat.depth() == CV_16U {
        return hdr::eight_bit(&mat, &hdr::exposure(&mat)?);
    }
    Ok(mat)
}

/// As [`decode_grey`], a 16-bit PNG or TIFF kept at its depth (CV_16UC1); any other depth comes
/// as 8-bit grey.
pub fn decode_grey_any_depth(
    file: &str,
    bytes: &[u8],
    limits: &DecodeLimits,
) -> Result<Mat, VisionError> {
    let (format, w, h) = check(file, bytes, limits)?;
    grey_any_depth(file, bytes, format, w, h)
}

/// Grey at the file's own depth when that is 8 or 16 bits; other depths (float TIFFs) as 8-bit
/// grey, as OpenCV converts them.
fn grey_any_depth(
    file: &str,
    bytes: &[u8],
    format: ImageFormat,
    w: u32,
    h: u32,
) -> Result<Mat, VisionError> {
    if !matches!(format, ImageFormat::Png | ImageFormat::Tiff) {
        return imdecode_checked(file, bytes, w, h, imgcodecs::IMREAD_GRAYSCALE);
    }
    let flags = imgcodecs::IMREAD_GRAYSCALE | imgcodecs::IMREAD_ANYDEPTH;
    let mat = imdecode_checked(file, bytes, w, h, flags)?;
    if mat.depth() == CV_8U || mat.depth() == CV_16U {
        return Ok(mat);
    }
    imdecode_checked(file, bytes, w, h, imgcodecs::IMREAD_GRAYSCALE)
}

/// As [`decode_grey`] but keeps colour (BGR) for images that have it.
pub fn decode_color(file: &str, bytes: &[u8], limits: &DecodeLimits) -> Result<Mat, VisionError> {
    decode(file, bytes, limits, imgcodecs::IMREAD_COLOR)
}

/// The format and size of an image, checked against the limits before any pixel is decoded.
fn check(
    file: &str,
    bytes: &[u8],
    limits: &DecodeLimits,
) -> Result<(ImageFormat, u32, u32), VisionError> {
    let unsupported = |reason: String| VisionError::UnsupportedImage {
        file: file.to_string(),
        reason,
    };
    let format = ImageFormat::sniff(bytes).ok_or_else(|| {
        let head: Vec<String> = bytes.iter().take(8).map(|b| format!("{b:02x}")).collect();
        unsupported(format!(
            "it is not a PNG, JPEG, BMP or TIFF image (its first bytes are {})",
            if head.is_empty() {
                "missing: the file is empty".to_string()
            } else {
                head.join(" ")
            }
        ))
    })?;
    let corrupt = |reason: &str| VisionError::CorruptImage {
        file: file.to_string(),
        reason: reason.to_string(),
    };
    let (w, h) = header_size(format, bytes)
        .ok_or_else(|| corrupt("its header is cut short or damaged, so its size cannot be read"))?;
    if w == 0 || h == 0 {
        return Err(corrupt("its header gives a size of zero"));
    }
    if w > limits.max_side || h > limits.max_side || w as u64 * h as u64 > limits.max_pixels {
        return Err(VisionError::ImageTooLarge {
            file: file.to_string(),
            width: w,
            height: h,
            max_side: limits.max_side,
            max_pixels: limits.max_pixels,
        });
    }
    if format == ImageFormat::Jpeg
        && !bytes
            .windows(2)
            .rev()
            .take(1 << 16)
            .any(|p| p == [0xFF, 0xD9])
    {
        return Err(corrupt(
            "the JPEG has no end-of-image marker: the file was cut short",
        ));
    }
    Ok((format, w, h))
}

/// A stream frame to grey in `out` (reused when it is already a Mat of the frame's size):
/// JPEGs through libjpeg-turbo directly, and with a region only its rows and columns (the
/// coverage says what was decoded; `None`: all of it); other formats through OpenCV, a 16-bit
/// PNG or TIFF at its depth (CV_16UC1), everything else as 8-bit grey.
pub fn decode_grey_frame(
    file: &str,
    bytes: &[u8],
    limits: &DecodeLimits,
    region: Option<&Region>,
    out: &mut Mat,
) -> Result<Option<DecodedPart>, VisionError> {
    let (format, w, h) = check(file, bytes, limits)?;
    if format == ImageFormat::Jpeg {
        if let jpeg::Decoded::Done(coverage) =
            jpeg::decode_grey_into(file, bytes, w, h, region, out)?
        {
            return Ok(coverage);
        }
    }
    *out = grey_any_depth(file, bytes, format, w, h)?;
    Ok(None)
}

fn decode(file: &str, bytes: &[u8], limits: &DecodeLimits, flags: i32) -> Result<Mat, VisionError> {
    let (_, w, h) = check(file, bytes, limits)?;
    imdecode_checked(file, bytes, w, h, flags)
}

fn imdecode_checked(
    file: &str,
    bytes: &[u8],
    w: u32,
    h: u32,
    flags: i32,
) -> Result<Mat, VisionError> {
    let corrupt = |reason: &str| VisionError::CorruptImage {
        file: file.to_string(),
        reason: reason.to_string(),
    };
    let buf = Vector::<u8>::from_slice(bytes);
    let mat = imgcodecs::imdecode(&buf, flags)
        .map_err(|e| corrupt(&format!("the decoder failed: {}", e.message)))?;
    if mat.empty() {
        return Err(corrupt(
            "the decoder could not read its pixels: the file is damaged or truncated",
        ));
    }
    if mat.cols() as u32 != w || mat.rows() as u32 != h {
        return Err(corrupt("its pixels do not match the size its header gives"));
    }
    Ok(mat)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: i32, h: i32) -> Vec<u8> {
        let m = Mat::new_rows_cols_with_default(h, w, opencv::core::CV_8UC1, 128.into()).unwrap();
        let mut buf = Vector::<u8>::new();
        imgcodecs::imencode(".png", &m, &mut buf, &Vector::new()).unwrap();
        buf.to_vec()
    }

    fn encode(ext: &str, w: i32, h: i32) -> Vec<u8> {
        let m = Mat::new_rows_cols_with_default(h, w, opencv::core::CV_8UC1, 77.into()).unwrap();
        let mut buf = Vector::<u8>::new();
        imgcodecs::imencode(ext, &m, &mut buf, &Vector::new()).unwrap();
        buf.to_vec()
    }

    #[test]
    fn headers_give_the_size_for_every_format() {
        for (ext, f) in [
            (".png", ImageFormat::Png),
            (".jpg", ImageFormat::Jpeg),
            (".bmp", ImageFormat::Bmp),
            (".tiff", ImageFormat::Tiff),
        ] {
            let b = encode(ext, 37, 21);
            assert_eq!(ImageFormat::sniff(&b), Some(f), "{ext}");
            assert_eq!(header_size(f, &b), Some((37, 21)), "{ext}");
            let m = decode_grey("x", &b, &DecodeLimits::default()).unwrap();
            assert_eq!((m.cols(), m.rows()), (37, 21));
        }
    }

    #[test]
    fn junk_truncation_and_bombs_are_refused_before_decoding() {
        let lim = DecodeLimits::default();
        assert!(matches!(
            decode_grey("a.png", b"not an image at all", &lim),
            Err(VisionError::UnsupportedImage { .. })
        ));
        let jpg = encode(".jpg", 64, 64);
        assert!(matches!(
            decode_grey("a.jpg", &jpg[..jpg.len() / 2], &lim),
            Err(VisionError::CorruptImage { .. })
        ));
        let mut bomb = png(8, 8);
        bomb[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        bomb[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        assert!(matches!(
            decode_grey("bomb.png", &bomb, &lim),
            Err(VisionError::ImageTooLarge { .. })
        ));
        let p = png(8, 8);
        assert!(decode_grey("cut.png", &p[..p.len() - 20], &lim).is_err());
    }
}
