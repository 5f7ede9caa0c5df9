//! 16-bit frames (HDR weld cameras, 12–16 significant bits): the gain that puts a frame's scene,
//! not its arc glare, on the 0–255 scale the measurements are tuned to; the frame at its full
//! depth at that gain (a float image, more than 255 where the glare outshines the scene) for the
//! steps that locate edges, and its 8-bit image (the glare clipped, never the edges) for those
//! that filter whole windows or find patterns.

use opencv::core::{Mat, CV_16UC1, CV_32F, CV_8U};
use opencv::prelude::*;

use crate::VisionError;

/// The share of a frame's pixels allowed above the scene's white: the arc, its pool and glare.
const GLARE_SHARE: f64 = 0.02;

/// The scene's white is at most this many times its median: where the glare fills more than
/// [`GLARE_SHARE`] of the frame (a glow over the bead, a big pool), the quantile is glare, and
/// the median is then put at 80 grey, as an 8-bit camera exposed for the work would (the
/// coarse search's Canny thresholds assume so: at 4 medians, a dark bead under a glare over
/// 10 % of the frame came to 34 grey on a 50-grey plate and its edges were not found).
const WHITE_OVER_MEDIAN: f64 = 2.5;

/// Where the scene's white is put on the 0–255 scale: headroom for its highlights above it.
const SCENE_WHITE: f64 = 200.0;

/// How far the gain may stretch a frame beyond its full scale at 255: four bits.
const MAX_STRETCH: f64 = 16.0;

/// Fewest significant bits a 16-bit frame is taken to have (API.md: 12–16).
const MIN_BITS: u32 = 12;

/// How a 16-bit frame is put on the 0–255 scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// Grey per count.
    pub gain: f64,
    /// The grey of the sensor's full scale (where it clips): at least 255.
    pub clip: f64,
}

/// The exposure of a CV_16UC1 frame: its scene's white at [`SCENE_WHITE`], the white being
/// its [`GLARE_SHARE`] quantile from the top or [`WHITE_OVER_MEDIAN`] times its median,
/// whichever is lower; the gain no less than the one that puts the sensor's full scale at 255
/// (its significant bits read from its brightest pixel, at least [`MIN_BITS`]) and no more
/// than [`MAX_STRETCH`] times that.
pub fn exposure(mat: &Mat) -> Result<Exposure, VisionError> {
    let data = sixteen_bit(mat)?;
    // A histogram of the top 12 bits: the quantile to 1/4096 of full scale.
    let mut hist = vec![0u32; 4096];
    let mut top = 0u16;
    for &v in data {
        hist[(v >> 4) as usize] += 1;
        top = top.max(v);
    }
    let bits = (16 - top.leading_zeros()).max(MIN_BITS);
    let counts = ((1u32 << bits) - 1) as f64;
    let full_scale = 255.0 / counts;
    // A quantile's bin, at its upper end (a conservative white), counting `above` pixels from
    // the top.
    let quantile = |above: u64| {
        let (mut seen, mut bin) = (0u64, hist.len());
        while bin > 0 && seen + hist[bin - 1] as u64 <= above {
            bin -= 1;
            seen += hist[bin] as u64;
        }
        bin as f64 * 16.0
    };
    let n = data.len() as f64;
    let white = quantile((n * GLARE_SHARE) as u64)
        .min(WHITE_OVER_MEDIAN * quantile((n * 0.5) as u64))
        .max(1.0);
    let gain = (SCENE_WHITE / white).clamp(full_scale, MAX_STRETCH * full_scale);
    Ok(Exposure {
        gain,
        clip: counts * gain,
    })
}

/// The frame at its full depth on the 0–255 scale: CV_32FC1, grey = count × gain.
pub fn full_depth(mat: &Mat, e: &Exposure) -> Result<Mat, VisionError> {
    sixteen_bit(mat)?;
    let mut out = Mat::default();
    mat.convert_to(&mut out, CV_32F, e.gain, 0.0)?;
    Ok(out)
}

/// The frame's 8-bit image at its exposure: rounded, and clipped at 255 where the glare
/// outshines the scene.
pub fn eight_bit(mat: &Mat, e: &Exposure) -> Result<Mat, VisionError> {
    sixteen_bit(mat)?;
    let mut out = Mat::default();
    mat.convert_to(&mut out, CV_8U, e.gain, 0.0)?;
    Ok(out)
}

/// The pixels of a continuous CV_16UC1 Mat.
fn sixteen_bit(mat: &Mat) -> Result<&[u16], VisionError> {
    if mat.typ() != CV_16UC1 || !mat.is_continuous() || mat.empty() {
        return Err(VisionError::Internal(
            "a 16-bit frame must be a continuous single-channel 16-bit image".into(),
        ));
    }
    Ok(mat.data_typed::<u16>()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(px: &[u16], w: i32) -> Mat {
        Mat::from_slice(px)
            .unwrap()
            .reshape(1, px.len() as i32 / w)
            .unwrap()
            .try_clone()
            .unwrap()
    }

    #[test]
    fn the_scene_not_the_glare_sets_the_gain_and_the_glare_alone_is_clipped() {
        // A 12-bit frame exposed for the arc: the scene at 100..=500 counts, 1 % saturated glare
        // (the median, 300, allows a white up to 750).
        let (w, h) = (100, 100);
        let px: Vec<u16> = (0..w * h)
            .map(|i| {
                if i < 100 {
                    4095
                } else {
                    100 + (i % 401) as u16
                }
            })
            .collect();
        let m = frame(&px, w);
        let e = exposure(&m).unwrap();
        let gain = e.gain;
        // The 2 % quantile from the top is near 500 counts: put at 200 grey.
        assert!((gain * 500.0 - 200.0).abs() < 10.0, "gain {gain}");
        assert!((e.clip - 4095.0 * gain).abs() < 1e-9, "12 bits: {e:?}");
        let full = full_depth(&m, &e).unwrap();
        let eight = eight_bit(&m, &e).unwrap();
        let f = full.data_typed::<f32>().unwrap();
        let e = eight.data_typed::<u8>().unwrap();
        assert!(
            f[0] > 1500.0,
            "the glare stays brighter than the scene: {}",
            f[0]
        );
        assert_eq!(e[0], 255, "and is clipped in 8 bits");
        // The scene keeps its fractions at full depth: 101 and 102 counts differ there.
        let (a, b) = (f[101] as f64, f[102] as f64);
        assert!((b - a - gain).abs() < 1e-4, "{a} {b}");
        assert_eq!(e[300] as f64, (f[300] as f64).round());
        // Glare over a fifth of the frame: the white is 2.5 medians, not the glare.
        let px: Vec<u16> = (0..w * h)
            .map(|i| {
                if i < 2000 {
                    4095
                } else {
                    100 + (i % 201) as u16
                }
            })
            .collect();
        let e = exposure(&frame(&px, w)).unwrap();
        // The median: 3000 of the 8000 scene pixels from the top, 300 − 0.375 · 200 = 225
        // (read to the histogram's 16 counts).
        let median = 225.0;
        assert!(
            (e.gain * WHITE_OVER_MEDIAN * median - 200.0).abs() < 200.0 * 16.0 / median,
            "gain {} for a median near {median}",
            e.gain
        );
    }

    #[test]
    fn the_gain_stays_between_full_scale_and_four_bits_more() {
        let black = frame(&[0u16; 64], 8);
        let g = exposure(&black).unwrap().gain;
        assert!((g - 16.0 * 255.0 / 4095.0).abs() < 1e-12, "{g}");
        // A 16-bit frame whose quantile is at full scale: full scale at 255.
        let bright = frame(&[65535u16; 64], 8);
        let e = exposure(&bright).unwrap();
        assert!((e.gain - 255.0 / 65535.0).abs() < 1e-12, "{e:?}");
        assert!((e.clip - 255.0).abs() < 1e-9, "{e:?}");
        assert!(exposure(&Mat::default()).is_err());
    }
}
