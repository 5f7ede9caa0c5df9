//! Weld-pool depth as a product operation (structured-light paper): the stripe centres of a frame
//! → undistorted rays → the calibrated light plane → the lit profile in the nozzle frame and its
//! heights above the work surface. Stores nothing, keeps no state between frames.

use nalgebra::{Point2, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use weldvision_api::{DepthMeasurement, Model};

use crate::convert::{camera_of, tool_pose_of};
use crate::uncertainty::Spread;
use weldvision_geometry::covariance::sigma_points;
use weldvision_geometry::{intersect, CameraModel, Plane, Rigid};
use weldvision_vision::laser::{
    stripe_pixels_in, stripe_pixels_with, Along, StripeFound, StripeOptions,
};
use weldvision_vision::region::{DecodedPart, Region};
use weldvision_vision::VisionError;

/// A model revision's camera, pose and light plane, ready for frames.
#[derive(Debug, Clone)]
pub struct DepthGauge {
    camera: CameraModel,
    /// Camera → nozzle.
    nc: Rigid,
    light: Plane,
    /// The work surface, nozzle frame, n into the surface.
    surface: Plane,
    /// Where the line can be in the image, and which way it runs (`None`: it never crosses
    /// the image, so the whole frame is searched).
    window: Option<StripeWindow>,
    /// The window as a frame's decode region (made once: it is fixed by the model).
    region: Option<Region>,
    /// The line on the undisturbed surface, when the client sent one.
    reference: Option<Reference>,
    /// The model's camera and pose moved by their covariance (`None`: the model has none).
    spread: Option<Spread>,
    /// The light plane moved by its fit's covariance: ± pairs.
    light_spread: Vec<(Plane, Plane)>,
}

/// The reference line as heights along the light plane's line on the surface.
#[derive(Debug, Clone)]
struct Reference {
    /// Unit direction of the line (light plane ∩ work surface), nozzle frame.
    along: Vector3<f64>,
    /// `(p · along, height)` of each reference point, sorted by the first.
    samples: Vec<(f64, f64)>,
}

impl Reference {
    /// The reference height at `s` along the line, linearly interpolated; `None` beyond its ends.
    fn at(&self, s: f64) -> Option<f64> {
        let i = self.samples.partition_point(|&(x, _)| x < s);
        let (x1, h1) = *self.samples.get(i)?;
        if i == 0 {
            return (x1 == s).then_some(h1);
        }
        let (x0, h0) = self.samples[i - 1];
        let t = if x1 > x0 { (s - x0) / (x1 - x0) } else { 0.0 };
        Some(h0 + t * (h1 - h0))
    }
}

/// The part of the image the light plane can light for heights within ±[`HEIGHT_RANGE_MM`] of
/// the work surface, and the line's direction there: a bead, arc glare or spatter outside it
/// cannot be taken for the line, and a line down the image is read row by row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripeWindow {
    /// The window as `[x, y, width, height]` in the image, px.
    pub rect: [i32; 4],
    /// Which way the line runs in the window: one centre per column or per row.
    pub along: Along,
}

/// Heights the gauge looks for, mm either side of the work surface.
pub const HEIGHT_RANGE_MM: f64 = 4.0;

/// One frame's depth and the stripe it came from.
pub struct DepthFrame {
    /// `None` when the frame shows no usable line (see `warnings`).
    pub depth: Option<DepthMeasurement>,
    /// The stripe centres found in the frame (raw px) and the stripe search's warnings.
    pub stripe: StripeFound,
    /// The frame's warnings as `(code, message)`: the stripe search's and the depth's own.
    pub warnings: Vec<(&'static str, String)>,
}

/// Fewest profile points a frame must give.
const MIN_POINTS: usize = 10;

impl DepthGauge {
    /// Needs the model's pose (the work surface) and light plane.
    pub fn new(model: &Model) -> Result<Self, String> {
        let pose = model.pose.as_ref().ok_or_else(|| {
            format!(
                "depth needs the camera's pose, and model {} has none",
                model.id
            )
        })?;
        let plane = model.laser_plane.as_ref().ok_or_else(|| {
            format!(
                "depth needs the laser's light plane, and model {} has none",
                model.id
            )
        })?;
        let tool = tool_pose_of(pose)?;
        let (n, d) = tool.work_plane_in_nozzle();
        let surface = Plane::new(n, d).ok_or("the pose's work surface is degenerate")?;
        let (Some(n_light), Some(d_light)) = (plane.n, plane.d) else {
            return Err(format!(
                "depth needs the light plane in the nozzle frame, and model {}'s plane has none yet; set the pose again (POST or PUT /extrinsics) to carry it over",
                model.id
            ));
        };
        let light = Plane::new(Vector3::from(n_light), d_light)
            .ok_or("the stored light plane has a zero normal; calibrate it again")?;
        let camera = camera_of(model);
        let size = (
            model.image_size.width as i32,
            model.image_size.height as i32,
        );
        let window = stripe_window(&camera, size, &tool.nc, &light, &surface);
        let light_spread = plane
            .covariance
            .as_ref()
            .and_then(crate::convert::covariance_from_api)
            .filter(|c| c.nrows() == 4)
            .map(|c| {
                sigma_points(&c)
                    .iter()
                    .filter_map(|s| {
                        let moved = |k: f64| {
                            Plane::new(
                                Vector3::new(
                                    n_light[0] + k * s[0],
                                    n_light[1] + k * s[1],
                                    n_light[2] + k * s[2],
                                ),
                                d_light + k * s[3],
                            )
                        };
                        Some((moved(1.0)?, moved(-1.0)?))
                    })
                    .collect()
            })
            .unwrap_or_default();
        Ok(Self {
            camera,
            nc: tool.nc,
            light,
            surface,
            window,
            region: window.and_then(|w| Region::rect(w.rect, size.1 as usize)),
            reference: None,
            spread: Spread::of(model),
            light_spread,
        })
    }

    /// Measures heights from now on from the line in `grey` (the surface before the arc is
    /// struck) instead of from the work surface. Returns the reference's point count.
    pub fn set_reference(&mut self, grey: &Mat) -> Result<usize, String> {
        self.reference = None;
        let frame = self.measure(grey).map_err(|e| e.to_string())?;
        let Some(depth) = frame.depth else {
            let why: Vec<String> = frame.warnings.iter().map(|w| w.1.clone()).collect();
            return Err(format!(
                "the reference image shows no usable laser line ({}); send the line on the flat surface before the arc is struck",
                why.join("; ")
            ));
        };
        let along = self.light.n.cross(&self.surface.n).normalize();
        let mut samples: Vec<(f64, f64)> = depth
            .profile_nozzle_mm
            .iter()
            .zip(&depth.heights_mm)
            .map(|(p, h)| (Vector3::from(*p).dot(&along), *h))
            .filter(|(s, h)| s.is_finite() && h.is_finite())
            .collect();
        samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        samples.dedup_by(|a, b| a.0 == b.0);
        let n = samples.len();
        self.reference = Some(Reference { along, samples });
        Ok(n)
    }

    /// The stripe window; `None` when the line never crosses the image and the whole frame is
    /// searched.
    pub fn window(&self) -> Option<StripeWindow> {
        self.window
    }

    /// The pixels [`Self::measure`] reads of a frame: the stripe window (`None`: the whole
    /// frame, when there is no window).
    pub fn region(&self) -> Option<&Region> {
        self.region.as_ref()
    }

    /// Whether a partial decode holds every pixel [`Self::measure`] reads.
    pub fn covered_by(&self, coverage: &DecodedPart) -> bool {
        self.window.is_some_and(|w| coverage.holds_rect(w.rect))
    }

    /// Height above the work surface of a nozzle-frame point, mm (negative below).
    pub fn height(&self, p: &Vector3<f64>) -> f64 {
        -self.surface.distance(p)
    }

    /// The profile of one raw grey frame.
    pub fn measure(&self, grey: &Mat) -> Result<DepthFrame, VisionError> {
        let stripe = self.stripe(grey)?;
        let mut warnings = stripe.warnings.clone();
        let mut profile = Vec::with_capacity(stripe.points.len());
        let mut pixels = Vec::with_capacity(stripe.points.len());
        for px in &stripe.points {
            let q = Point2::new(px[0], px[1]);
            if let Some(p) = self.on_light_plane(q, &self.light) {
                profile.push(p);
                pixels.push(q);
            }
        }
        // Two lines over a tenth of the frame (a reflection, a second laser): which one is the
        // surface is unknown, so no depth rather than one read off whichever line is alone.
        let two_lines = warnings.iter().any(|w| w.0 == "two_stripes");
        if profile.len() < MIN_POINTS || two_lines {
            if warnings.is_empty() {
                warnings.push((
                    "no_stripe",
                    format!(
                        "only {} points of the laser line were found; depth needs the line across the pool",
                        profile.len()
                    ),
                ));
            }
            return Ok(DepthFrame {
                depth: None,
                stripe,
                warnings,
            });
        }
        let mut heights: Vec<f64> = profile.iter().map(|p| self.height(p)).collect();
        if let Some(r) = &self.reference {
            let before = profile.len();
            let (kept, relative): (Vec<_>, Vec<_>) = profile
                .iter()
                .zip(&pixels)
                .zip(&heights)
                .filter_map(|((p, q), h)| r.at(p.dot(&r.along)).map(|base| ((*p, *q), h - base)))
                .unzip();
            let (kept, kept_pixels): (Vec<_>, Vec<_>) = kept.into_iter().unzip();
            if kept.len() < before {
                warnings.push((
                    "outside_reference",
                    format!(
                        "{} of {before} profile points lie beyond the ends of the reference line and were left out",
                        before - kept.len()
                    ),
                ));
            }
            if kept.len() < MIN_POINTS {
                warnings.push((
                    "no_stripe",
                    format!(
                        "only {} points of the line lie along the reference line; send a reference that spans the line",
                        kept.len()
                    ),
                ));
                return Ok(DepthFrame {
                    depth: None,
                    stripe,
                    warnings,
                });
            }
            profile = kept;
            pixels = kept_pixels;
            heights = relative;
        }
        // The extremes of a 5-point running median: one stray centre cannot make a pool.
        let smooth = running_median5(&heights);
        let (deepest, lowest) = smooth
            .iter()
            .copied()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        let highest = smooth.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let u_mm = self.depth_u_mm(pixels[deepest], &heights, &smooth);
        Ok(DepthFrame {
            depth: Some(DepthMeasurement {
                profile_base_mm: None,
                max_depth_mm: (-lowest).max(0.0),
                u_mm,
                max_height_mm: highest.max(0.0),
                profile_nozzle_mm: profile.iter().map(|p| [p.x, p.y, p.z]).collect(),
                heights_mm: heights,
            }),
            stripe,
            warnings,
        })
    }
}

impl DepthGauge {
    /// Where `q`'s ray meets `plane` (nozzle frame).
    fn on_light_plane(&self, q: Point2<f64>, plane: &Plane) -> Option<Vector3<f64>> {
        let ray = self.camera.undistort(q)?;
        let dir = self.nc.r * Vector3::new(ray.x, ray.y, 1.0);
        intersect(&self.nc.t, &dir, plane).ok()
    }

    /// Standard uncertainty of the depth read at pixel `q`: the calibration and pose (through
    /// the model's covariance), the light plane's fit, and the stripe centres' scatter about
    /// their running median. `None` without the model's covariance.
    fn depth_u_mm(&self, q: Point2<f64>, heights: &[f64], smooth: &[f64]) -> Option<f64> {
        let camera_pose = self.spread.as_ref()?.height_u_mm(q, &self.light)?;
        let mut plane = 0.0;
        for (a, b) in &self.light_spread {
            let (pa, pb) = (self.on_light_plane(q, a)?, self.on_light_plane(q, b)?);
            plane += ((self.height(&pa) - self.height(&pb)) / 2.0).powi(2);
        }
        let mut dev: Vec<f64> = heights
            .iter()
            .zip(smooth)
            .map(|(h, s)| (h - s).abs())
            .collect();
        dev.sort_by(f64::total_cmp);
        let sigma = 1.4826 * dev.get(dev.len() / 2).copied().unwrap_or(0.0);
        // The depth is the extreme of the smoothed profile, the least of several overlapping
        // medians: over frames it scatters about as much as one centre does (a median of five
        // alone would be σ·√(π/10); the extreme's selection undoes that: tests/laser_accuracy.rs).
        let stripe = sigma;
        Some((camera_pose.powi(2) + plane + stripe.powi(2)).sqrt())
    }

    /// The stripe centres inside the window, in full-frame pixels.
    fn stripe(&self, grey: &Mat) -> Result<StripeFound, VisionError> {
        let opts = StripeOptions::default();
        let Some(w) = self.window else {
            return stripe_pixels_with(grey, None, &opts);
        };
        let [x, y, width, height] = w.rect;
        if grey.cols() < x + width || grey.rows() < y + height {
            return stripe_pixels_with(grey, Some(w.along), &opts);
        }
        stripe_pixels_in(grey, Some(w.rect), Some(w.along), &opts)
    }
}

/// Projects the light plane's lines on the surface shifted by −range, 0 and +range into the
/// image; their bounding box (plus a margin) is the window, the middle line's direction the
/// stripe's.
fn stripe_window(
    camera: &CameraModel,
    size: (i32, i32),
    nc: &Rigid,
    light: &Plane,
    surface: &Plane,
) -> Option<StripeWindow> {
    const MARGIN_PX: f64 = 8.0;
    let cn = nc.inverse();
    let dir = light.n.cross(&surface.n);
    let len = dir.norm();
    if len < 1e-6 {
        return None;
    }
    let dir = dir / len;
    let c = light.n.dot(&surface.n);
    let (w, h) = (size.0 as f64, size.1 as f64);
    let inside = |p: &Point2<f64>| p.x >= 0.0 && p.y >= 0.0 && p.x <= w - 1.0 && p.y <= h - 1.0;
    let reach = 4.0 * nc.t.norm().max(1.0);
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut middle: Vec<Point2<f64>> = Vec::new();
    for (k, height) in [-HEIGHT_RANGE_MM, 0.0, HEIGHT_RANGE_MM]
        .into_iter()
        .enumerate()
    {
        // The surface at `height`: n·x = d − height (n points into the surface).
        let (d1, d2) = (light.d, surface.d - height);
        let p0 =
            light.n * ((d1 - d2 * c) / (1.0 - c * c)) + surface.n * ((d2 - d1 * c) / (1.0 - c * c));
        for i in 0..=2000 {
            let t = reach * (i as f64 / 1000.0 - 1.0);
            let Some(px) = camera.project(&cn.apply(&(p0 + dir * t))) else {
                continue;
            };
            if !inside(&px) {
                continue;
            }
            lo = [lo[0].min(px.x), lo[1].min(px.y)];
            hi = [hi[0].max(px.x), hi[1].max(px.y)];
            if k == 1 {
                middle.push(px);
            }
        }
    }
    let (first, last) = (middle.first()?, middle.last()?);
    let along = if (last.x - first.x).abs() >= (last.y - first.y).abs() {
        Along::Columns
    } else {
        Along::Rows
    };
    let x0 = (lo[0] - MARGIN_PX).floor().max(0.0);
    let y0 = (lo[1] - MARGIN_PX).floor().max(0.0);
    let x1 = (hi[0] + MARGIN_PX).ceil().min(w);
    let y1 = (hi[1] + MARGIN_PX).ceil().min(h);
    (x1 - x0 >= 8.0 && y1 - y0 >= 8.0).then_some(StripeWindow {
        rect: [x0 as i32, y0 as i32, (x1 - x0) as i32, (y1 - y0) as i32],
        along,
    })
}

fn running_median5(v: &[f64]) -> Vec<f64> {
    (0..v.len())
        .map(|i| {
            let lo = i.saturating_sub(2);
            let hi = (i + 3).min(v.len());
            let mut w: Vec<f64> = v[lo..hi].to_vec();
            w.sort_by(f64::total_cmp);
            w[w.len() / 2]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_lone_spike_does_not_survive_the_running_median() {
        let v = [0.0, 0.0, 0.0, -3.0, 0.0, 0.0, -0.4, -0.4, -0.4, 0.0];
        let m = super::running_median5(&v);
        assert_eq!(m[3], 0.0);
        assert!((m[7] + 0.4).abs() < 1e-12);
    }
}
