//! Weld-pool depth as a product operation (structured-light paper): the stripe centres of a frame
//! → undistorted rays → the calibrated light plane → the lit profile in the nozzle frame and its
//! heights above the work surface. Stores nothing, keeps no state between frames.

use nalgebra::{Point2, Vector3};
use opencv::core::Mat;
use weldvision_api::{DepthMeasurement, Model};

use crate::geometry::{intersect, CameraModel, Plane, Rigid};
use crate::tool_pose::{camera_of, tool_pose_of, PoseError};
use crate::vision::laser::{stripe_pixels, StripeFound};
use crate::vision::VisionError;

/// A model revision's camera, pose and light plane, ready for frames.
#[derive(Debug, Clone)]
pub struct DepthGauge {
    camera: CameraModel,
    /// Camera → nozzle.
    nc: Rigid,
    light: Plane,
    /// The work surface, nozzle frame, n into the surface.
    surface: Plane,
}

/// One frame's depth and the stripe it came from.
pub struct DepthFrame {
    /// `None` when the frame shows no usable line (see `warnings`).
    pub depth: Option<DepthMeasurement>,
    pub stripe: StripeFound,
    pub warnings: Vec<(&'static str, String)>,
}

/// Fewest profile points a frame must give.
const MIN_POINTS: usize = 10;

impl DepthGauge {
    /// Needs the model's pose (the work surface) and light plane.
    pub fn new(model: &Model) -> Result<Self, String> {
        let pose = model.pose.as_ref().ok_or_else(|| {
            format!(
                "depth needs the camera's pose, and model {} has none; set it with POST /v1/models/{}/extrinsics",
                model.id, model.id
            )
        })?;
        let plane = model.laser_plane.as_ref().ok_or_else(|| {
            format!(
                "depth needs the laser's light plane, and model {} has none; calibrate it with POST /v1/models/{}/laser-plane",
                model.id, model.id
            )
        })?;
        let tool = tool_pose_of(pose).map_err(|e: PoseError| e.to_string())?;
        let (n, d) = tool.work_plane_in_nozzle();
        let surface = Plane::new(n, d).ok_or("the pose's work surface is degenerate")?;
        let light = Plane::new(Vector3::from(plane.n), plane.d)
            .ok_or("the stored light plane has a zero normal; calibrate it again")?;
        Ok(Self {
            camera: camera_of(model),
            nc: tool.nc,
            light,
            surface,
        })
    }

    /// Height above the work surface of a nozzle-frame point, mm (negative below).
    pub fn height(&self, p: &Vector3<f64>) -> f64 {
        -self.surface.distance(p)
    }

    /// The profile of one raw grey frame.
    pub fn measure(&self, gray: &Mat) -> Result<DepthFrame, VisionError> {
        let stripe = stripe_pixels(gray)?;
        let mut warnings = stripe.warnings.clone();
        let mut profile = Vec::with_capacity(stripe.points.len());
        for px in &stripe.points {
            let Some(ray) = self.camera.undistort(Point2::new(px[0], px[1])) else {
                continue;
            };
            let dir = self.nc.r * Vector3::new(ray.x, ray.y, 1.0);
            if let Ok(p) = intersect(&self.nc.t, &dir, &self.light) {
                profile.push(p);
            }
        }
        if profile.len() < MIN_POINTS {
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
        let heights: Vec<f64> = profile.iter().map(|p| self.height(p)).collect();
        // The extremes of a 5-point running median: one stray centre cannot make a pool.
        let smooth = running_median5(&heights);
        let lowest = smooth.iter().cloned().fold(f64::INFINITY, f64::min);
        let highest = smooth.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        Ok(DepthFrame {
            depth: Some(DepthMeasurement {
                max_depth_mm: (-lowest).max(0.0),
                max_height_mm: highest.max(0.0),
                profile_nozzle_mm: profile.iter().map(|p| [p.x, p.y, p.z]).collect(),
                heights_mm: heights,
            }),
            stripe,
            warnings,
        })
    }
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
