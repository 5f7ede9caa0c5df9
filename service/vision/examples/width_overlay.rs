//! A developer's look at the width tracker: runs it over a folder of frames (seeded or not) and writes
//! each frame with its edge points and matched sections drawn, plus one line per frame on stdout.
//! Usage: cargo run --release -p weldvision-vision --example width_overlay -- DIR OUT [u1,v1,u2,v2]

use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use weldvision_vision::width::{WidthConfig, WidthTracker};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let (dir, out) = match (args.get(1), args.get(2)) {
        (Some(d), Some(o)) => (d.clone(), o.clone()),
        _ => return Err("usage: width_overlay DIR OUT [u1,v1,u2,v2]".into()),
    };
    let seeds = match args.get(3) {
        Some(s) => {
            let v: Vec<f64> = s.split(',').map(str::parse).collect::<Result<_, _>>()?;
            if v.len() != 4 {
                return Err("seeds are u1,v1,u2,v2".into());
            }
            Some([[v[0], v[1]], [v[2], v[3]]])
        }
        None => None,
    };
    std::fs::create_dir_all(&out)?;
    let mut files: Vec<_> = std::fs::read_dir(&dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|x| x == "jpg" || x == "png" || x == "jpeg")
        })
        .collect();
    files.sort();
    let mut tracker: Option<WidthTracker> = None;
    for f in files {
        let read = imgcodecs::imread(&f, imgcodecs::IMREAD_GRAYSCALE | imgcodecs::IMREAD_ANYDEPTH)?;
        // A 16-bit frame: measured at its full depth, drawn at its scene's gain.
        let deep = if read.depth() == opencv::core::CV_16U {
            let e = weldvision_vision::hdr::exposure(&read)?;
            Some((weldvision_vision::hdr::full_depth(&read, &e)?, e.clip))
        } else {
            None
        };
        let grey = match &deep {
            Some(_) => {
                weldvision_vision::hdr::eight_bit(&read, &weldvision_vision::hdr::exposure(&read)?)?
            }
            None => read,
        };
        let t = match tracker.as_mut() {
            Some(t) => t,
            None => tracker.insert(WidthTracker::new(
                WidthConfig { seeds },
                grey.cols() as u32,
                grey.rows() as u32,
            )?),
        };
        let r = match &deep {
            Some((full, clip)) => t.measure_full_depth(&grey, full, *clip)?,
            None => t.measure(&grey)?,
        };
        let mut img = Mat::default();
        imgproc::cvt_color(&grey, &mut img, imgproc::COLOR_GRAY2BGR, 0)?;
        let colours = [Scalar::new(0., 0., 255., 0.), Scalar::new(0., 255., 0., 0.)];
        if let Some(edges) = &r.edges {
            for (pts, c) in edges.iter().zip(colours) {
                for p in pts {
                    let q = Point::new(p[0].round() as i32, p[1].round() as i32);
                    imgproc::circle(&mut img, q, 1, c, -1, imgproc::LINE_8, 0)?;
                }
            }
        }
        let mut width = f64::NAN;
        if let Some([a, b]) = &r.curves {
            let mut sum = 0.0;
            for (i, (p, q)) in a.iter().zip(b).enumerate() {
                sum += ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
                if i % 5 == 0 {
                    let line: Vector<Point> = Vector::from_iter([
                        Point::new(p[0] as i32, p[1] as i32),
                        Point::new(q[0] as i32, q[1] as i32),
                    ]);
                    imgproc::polylines(
                        &mut img,
                        &Vector::<Vector<Point>>::from_iter([line]),
                        false,
                        Scalar::new(255., 200., 0., 0.),
                        1,
                        imgproc::LINE_8,
                        0,
                    )?;
                }
            }
            width = sum / a.len().max(1) as f64;
        }
        let name = f
            .file_stem()
            .map_or("frame".into(), |s| s.to_string_lossy().into_owned());
        imgcodecs::imwrite(format!("{out}/{name}.png"), &img, &Vector::new())?;
        let warnings: Vec<String> = r
            .warnings
            .iter()
            .map(|(c, m)| format!("{c}: {m}"))
            .collect();
        println!(
            "{name} width {width:.2} px u {:.3} coverage {:.2} conf {:.3} {}",
            r.u_px,
            r.coverage,
            r.confidence,
            warnings.join(" | ")
        );
    }
    Ok(())
}
