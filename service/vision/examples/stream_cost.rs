//! The stream's per-frame work on one thread, for counting it (e.g. under `valgrind
//! --tool=callgrind`, whose instruction counts do not move with a busy host): each JPEG of a
//! folder decoded as the stream decodes it (in the tracker's region while it tracks, whole
//! again when that is not enough) and measured, N frames round-robin. Prints the frames decoded
//! in part, redone and whole, and the share of pixels decoded.
//!
//! `cargo run --release -p weldvision-vision --example stream_cost -- DIR N u1,v1,u2,v2`

use opencv::core::Mat;
use opencv::prelude::*;
use weldvision_vision::decode::{decode_grey_frame, DecodeLimits};
use weldvision_vision::width::{WidthConfig, WidthTracker};
use weldvision_vision::VisionError;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (Some(dir), Some(n), Some(seeds)) = (args.get(1), args.get(2), args.get(3)) else {
        return Err("usage: stream_cost DIR N u1,v1,u2,v2".into());
    };
    let n: usize = n.parse()?;
    let v: Vec<f64> = seeds
        .split(',')
        .map(|x| x.parse())
        .collect::<Result<_, _>>()?;
    if v.len() != 4 {
        return Err("seeds are u1,v1,u2,v2".into());
    }
    let mut files: Vec<_> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    files.sort();
    let frames: Vec<Vec<u8>> = files.iter().map(std::fs::read).collect::<Result<_, _>>()?;
    if frames.is_empty() {
        return Err("no JPEGs".into());
    }
    let limits = DecodeLimits::default();
    let mut grey = Mat::default();
    let mut tracker: Option<WidthTracker> = None;
    let (mut partial, mut redone, mut whole, mut share) = (0, 0, 0, 0.0);
    for k in 0..n {
        let bytes = &frames[k % frames.len()];
        let region = tracker.as_ref().and_then(|t| t.region());
        let coverage = decode_grey_frame("frame", bytes, &limits, region.as_ref(), &mut grey)?;
        let (w, h) = (grey.cols() as u32, grey.rows() as u32);
        let t = match tracker.as_mut() {
            Some(t) => t,
            None => tracker.insert(WidthTracker::new(
                WidthConfig {
                    seeds: Some([[v[0], v[1]], [v[2], v[3]]]),
                },
                w,
                h,
            )?),
        };
        share += coverage
            .as_ref()
            .map_or(1.0, |c| c.share(w as usize, h as usize));
        match t.measure_covered(&grey, coverage.as_ref()) {
            Err(VisionError::PartialFrame) => {
                redone += 1;
                decode_grey_frame("frame", bytes, &limits, None, &mut grey)?;
                t.measure(&grey)?;
            }
            r => {
                r?;
                if coverage.is_some() {
                    partial += 1;
                } else {
                    whole += 1;
                }
            }
        }
    }
    println!(
        "{n} frames: {partial} in part, {redone} redone whole, {whole} whole; {:.0} % of the pixels decoded",
        100.0 * share / n as f64
    );
    Ok(())
}
