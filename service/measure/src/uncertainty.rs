//! Uncertainty as the API states it (GUM: value ± standard uncertainty): the calibration's and
//! the pose's covariance, carried by the model, turned into the σ of what the service answers —
//! the pose's t_nc and angles, `/project` points, widths, depths — and the projection
//! uncertainty map over the image. The propagation uses sigma points (the covariance's
//! principal directions, ±1 σ each), so it follows the full undistortion and ray–plane chain;
//! a `Spread` holds the moved cameras and poses once per model revision.

use nalgebra::{DMatrix, Matrix2, Point2, Vector2, Vector3};
use weldvision_api::{ImageSize, Model, Pose, ProjectionUncertainty, UncertaintyBasis};

use crate::convert::{camera_of, covariance_from_api, tool_pose_of};
use weldvision_geometry::covariance::{
    camera_from, intrinsics_vector, pose_from, pose_vector, sigma_points, worst_direction,
    CalibrationCovariance, INTRINSIC_NAMES, POSE_NAMES,
};
use weldvision_geometry::{euler, intersect, CameraModel, Plane, ToolPose};

/// Cells across the image of a projection uncertainty map (rows follow the aspect ratio).
pub const MAP_COLS: u32 = 16;

/// Names of a model's intrinsic parameters (fx, fy, cx, cy, then its distortion terms).
pub fn intrinsic_names(n_dist: usize) -> Vec<String> {
    INTRINSIC_NAMES[..4 + n_dist.min(8)]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// Names of a pose's joint covariance: the intrinsics, then the grid pose.
pub fn joint_names(n_dist: usize) -> Vec<String> {
    let mut n = intrinsic_names(n_dist);
    n.extend(POSE_NAMES.iter().map(|s| s.to_string()));
    n
}

fn grid_rows(size: ImageSize) -> u32 {
    ((MAP_COLS as f64 * size.height as f64 / size.width as f64).round() as u32).max(1)
}

fn cell_centre(size: ImageSize, rows: u32, c: u32, r: u32) -> Point2<f64> {
    Point2::new(
        (c as f64 + 0.5) * size.width as f64 / MAP_COLS as f64 - 0.5,
        (r as f64 + 0.5) * size.height as f64 / rows as f64 - 0.5,
    )
}

/// Builds a map from one value per cell centre.
fn map_of(
    size: ImageSize,
    basis: UncertaintyBasis,
    distance_mm: f64,
    noise_px: f64,
    cell: impl Fn(Point2<f64>) -> Option<f64>,
) -> ProjectionUncertainty {
    let rows = grid_rows(size);
    let u_px: Vec<Vec<Option<f64>>> = (0..rows)
        .map(|r| {
            (0..MAP_COLS)
                .map(|c| cell(cell_centre(size, rows, c, r)).filter(|u| u.is_finite()))
                .collect()
        })
        .collect();
    let mut all: Vec<f64> = u_px.iter().flatten().flatten().copied().collect();
    all.sort_by(f64::total_cmp);
    ProjectionUncertainty {
        basis,
        distance_mm,
        cols: MAP_COLS,
        rows,
        median_px: all.get(all.len() / 2).copied().unwrap_or(0.0),
        max_px: all.last().copied().unwrap_or(0.0),
        u_px,
        noise_px,
    }
}

/// The calibration's map: points at the views' median distance `z_mm`, fixed to the boards.
pub fn calibration_map(
    cov: &CalibrationCovariance,
    size: ImageSize,
    z_mm: f64,
) -> ProjectionUncertainty {
    map_of(
        size,
        UncertaintyBasis::CalibrationViews,
        z_mm,
        cov.sigma_px,
        |q| cov.projection_u_px(q, z_mm),
    )
}

/// The cells of `map` whose uncertainty exceeds one detected point's noise, as a warning.
pub fn poorly_constrained(map: &ProjectionUncertainty) -> Option<weldvision_api::Warning> {
    let threshold = map.noise_px.max(0.05);
    let cells: Vec<(u32, u32)> = map
        .u_px
        .iter()
        .enumerate()
        .flat_map(|(r, row)| {
            row.iter()
                .enumerate()
                .filter(move |(_, u)| u.is_some_and(|u| u > threshold))
                .map(move |(c, _)| (c as u32, r as u32))
        })
        .collect();
    let total = map.u_px.iter().flatten().filter(|u| u.is_some()).count();
    if cells.is_empty() || total == 0 {
        return None;
    }
    let inner = |c: u32, r: u32| {
        (MAP_COLS / 4..MAP_COLS - MAP_COLS / 4).contains(&c)
            && (map.rows / 4..map.rows - map.rows / 4).contains(&r)
    };
    let central = cells.iter().filter(|&&(c, r)| inner(c, r)).count();
    let where_ = if central > 0 {
        format!(
            "{central} of them in the middle half of the image, where welds are usually measured"
        )
    } else {
        "all towards the image's edges and corners".to_string()
    };
    let what = match map.basis {
        UncertaintyBasis::CalibrationViews => "at the calibration views' distance",
        UncertaintyBasis::WorkSurface => "on the work surface",
    };
    Some(weldvision_api::Warning::new(
        "poorly_constrained",
        format!(
            "{} of {total} cells of the projection uncertainty map {what} are above one detected point's noise ({threshold:.3} px; worst {:.3} px), {where_}: the lens model is extrapolated there; add calibration views with the pattern in those parts of the image",
            cells.len(),
            map.max_px
        ),
    ))
}

/// The work-surface map of `model` once `pose` is set (poses with a covariance only), and the
/// pose's warning when the surface's part of the image is poorly constrained.
pub fn map_with_pose(model: &Model, pose: &Pose) -> Option<ProjectionUncertainty> {
    pose.covariance.as_ref()?;
    let mut posed = model.clone();
    posed.pose = Some(pose.clone());
    Spread::of(&posed)?.surface_map(model.image_size)
}

/// A camera and pose of the model, nominal or moved along one sigma point.
#[derive(Debug, Clone)]
struct Variant {
    camera: CameraModel,
    tool: Option<ToolPose>,
}

/// A model revision's camera and pose, nominal and moved by ±1 σ along each principal direction
/// of their joint covariance: what every uncertainty is computed from.
#[derive(Debug, Clone)]
pub struct Spread {
    nominal: Variant,
    pairs: Vec<(Variant, Variant)>,
    /// One detected point's noise in the calibration, px.
    noise_px: f64,
    /// Whether the pose's own uncertainty is in (`false`: no pose, or a pose given as numbers).
    pub pose_known: bool,
}

impl Spread {
    /// From the model's covariance and, when it has one, its pose's joint covariance (a pose
    /// without one is held exact). `None` for models without a covariance (imported).
    pub fn of(model: &Model) -> Option<Self> {
        let intrinsics = covariance_from_api(model.covariance.as_ref()?)?;
        let n = 4 + model.dist.len();
        if intrinsics.nrows() != n {
            return None;
        }
        let camera = camera_of(model);
        let tool = model.pose.as_ref().and_then(|p| tool_pose_of(p).ok());
        let joint = model
            .pose
            .as_ref()
            .and_then(|p| p.covariance.as_ref())
            .and_then(covariance_from_api)
            .filter(|j| j.nrows() == n + 6);
        let noise_px = model
            .projection_u_px
            .as_ref()
            .map(|m| m.noise_px)
            .or(model.rms_px)
            .unwrap_or(0.0);
        let pose = model.pose.as_ref();
        Some(Self::build(
            &camera,
            n,
            tool,
            pose,
            joint.as_ref().unwrap_or(&intrinsics),
            noise_px,
        ))
    }

    /// From a camera and `cov` over its intrinsics (n × n) or intrinsics and grid pose
    /// ((n + 6)²), with `pose` the stored pose `tool` was made from.
    pub fn build(
        camera: &CameraModel,
        n: usize,
        tool: Option<ToolPose>,
        pose: Option<&Pose>,
        cov: &DMatrix<f64>,
        noise_px: f64,
    ) -> Self {
        let theta = intrinsics_vector(camera, n - 4);
        let with_pose = cov.nrows() == n + 6 && tool.is_some();
        let base: Vec<f64> = theta
            .iter()
            .copied()
            .chain(tool.iter().flat_map(|t| pose_vector(&t.cw)))
            .collect();
        let machine = pose.map(|p| &p.machine);
        let variant = |v: &[f64]| Variant {
            camera: camera_from(&v[..n]),
            tool: match (with_pose, tool, machine) {
                (true, Some(_), Some(m)) => {
                    let map = m
                        .grid_to_machine
                        .as_deref()
                        .and_then(|t| weldvision_geometry::AxisMap::parse(t).ok())
                        .unwrap_or_else(weldvision_geometry::AxisMap::identity);
                    Some(ToolPose::new(
                        pose_from(&v[n..n + 6]),
                        Vector3::from(m.cnc_origin),
                        Vector3::from(m.cnc_capture),
                        &map,
                    ))
                }
                _ => tool,
            },
        };
        let pairs = sigma_points(cov)
            .into_iter()
            .map(|s| {
                let plus: Vec<f64> = base.iter().zip(s.iter()).map(|(b, d)| b + d).collect();
                let minus: Vec<f64> = base.iter().zip(s.iter()).map(|(b, d)| b - d).collect();
                (variant(&plus), variant(&minus))
            })
            .collect();
        Self {
            nominal: Variant {
                camera: camera.clone(),
                tool,
            },
            pairs,
            noise_px,
            pose_known: with_pose,
        }
    }

    /// Variances of the components of `f`, or `None` when `f` fails for any variant.
    fn variances<const N: usize>(
        &self,
        f: impl Fn(&Variant) -> Option<[f64; N]>,
    ) -> Option<[f64; N]> {
        let mut var = [0.0; N];
        for (p, m) in &self.pairs {
            let (a, b) = (f(p)?, f(m)?);
            for k in 0..N {
                var[k] += ((a[k] - b[k]) / 2.0).powi(2);
            }
        }
        Some(var)
    }

    /// The 2 × 2 covariance of a pixel-valued `f`.
    fn pixel_cov(&self, f: impl Fn(&Variant) -> Option<Point2<f64>>) -> Option<Matrix2<f64>> {
        let mut cov = Matrix2::zeros();
        for (p, m) in &self.pairs {
            let d: Vector2<f64> = (f(p)? - f(m)?) / 2.0;
            cov += d * d.transpose();
        }
        Some(cov)
    }

    /// Where `pixel`'s ray meets `plane` (nozzle frame; default the work surface).
    fn on_plane(v: &Variant, pixel: Point2<f64>, plane: Option<&Plane>) -> Option<Vector3<f64>> {
        let tool = v.tool.as_ref()?;
        let surface;
        let plane = match plane {
            Some(p) => p,
            None => {
                let (n, d) = tool.work_plane_in_nozzle();
                surface = Plane::new(n, d)?;
                &surface
            }
        };
        let ray = v.camera.undistort(pixel)?;
        let dir = tool.nc.r * Vector3::new(ray.x, ray.y, 1.0);
        intersect(&tool.nc.t, &dir, plane).ok()
    }

    /// Standard uncertainty (mm, root of the three variances) of the point `pixel` images on
    /// `plane` (default the work surface).
    pub fn point_u_mm(&self, pixel: Point2<f64>, plane: Option<&Plane>) -> Option<f64> {
        let v = self.variances(|v| Self::on_plane(v, pixel, plane).map(|p| [p.x, p.y, p.z]))?;
        Some(v.iter().sum::<f64>().sqrt())
    }

    /// Standard uncertainty (mm) of the distance on the work surface between two pixels' points.
    pub fn distance_u_mm(&self, a: Point2<f64>, b: Point2<f64>) -> Option<f64> {
        let v = self.variances(|v| {
            Some([(Self::on_plane(v, a, None)? - Self::on_plane(v, b, None)?).norm()])
        })?;
        Some(v[0].sqrt())
    }

    /// Standard uncertainty (mm) of the height above the work surface of the point `pixel`
    /// images on the light plane `light` (nozzle frame).
    pub fn height_u_mm(&self, pixel: Point2<f64>, light: &Plane) -> Option<f64> {
        let v = self.variances(|v| {
            let p = Self::on_plane(v, pixel, Some(light))?;
            let (n, d) = v.tool.as_ref()?.work_plane_in_nozzle();
            Some([d - n.dot(&p)])
        })?;
        Some(v[0].sqrt())
    }

    /// σ of t_nc (mm) and of both Euler solutions (degrees); `None` without a pose's covariance.
    pub fn pose_u(&self) -> Option<([f64; 3], [[f64; 3]; 2])> {
        if !self.pose_known {
            return None;
        }
        let t = self.variances(|v| {
            let nc = v.tool.as_ref()?.nc;
            Some([nc.t.x, nc.t.y, nc.t.z])
        })?;
        let wrap = |d: f64| (d + 180.0).rem_euclid(360.0) - 180.0;
        let nominal = euler::zyx_both(&self.nominal.tool.as_ref()?.nc.r);
        let mut e = [[0.0; 3]; 2];
        for (p, m) in &self.pairs {
            let (a, b) = (
                euler::zyx_both(&p.tool.as_ref()?.nc.r),
                euler::zyx_both(&m.tool.as_ref()?.nc.r),
            );
            for s in 0..2 {
                for k in 0..3 {
                    // Against the nominal, so a wrap at ±180° is not taken for a swing.
                    let d = (wrap(a[s][k] - nominal[s][k]) - wrap(b[s][k] - nominal[s][k])) / 2.0;
                    e[s][k] += d * d;
                }
            }
        }
        Some((t.map(f64::sqrt), e.map(|s| s.map(f64::sqrt))))
    }

    /// The map on the work surface: how uncertain the projection of each cell's surface point is
    /// through the calibrated camera and the solved pose, px.
    pub fn surface_map(&self, size: ImageSize) -> Option<ProjectionUncertainty> {
        let tool = self.nominal.tool.as_ref()?;
        let centre = Point2::new(size.width as f64 / 2.0, size.height as f64 / 2.0);
        // The surface's distance at the image centre; the grid origin's if the centre misses it
        // (JSON has no NaN: the stored model must read back as it was written).
        let distance = Self::on_plane(&self.nominal, centre, None)
            .map(|p| tool.cn.apply(&p).z)
            .filter(|z| z.is_finite())
            .unwrap_or(tool.cw.t.z);
        Some(map_of(
            size,
            UncertaintyBasis::WorkSurface,
            distance,
            self.noise_px,
            |q| {
                let p_n = Self::on_plane(&self.nominal, q, None)?;
                let x_w = tool.wn.apply(&p_n);
                let cov = self.pixel_cov(|v| {
                    let t = v.tool.as_ref()?;
                    v.camera.project(&t.cw.apply(&x_w))
                })?;
                Some(worst_direction(&cov))
            },
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn cells_above_the_detection_noise_are_named_poorly_constrained() {
        let size = ImageSize {
            width: 640,
            height: 480,
        };
        let quiet = map_of(size, UncertaintyBasis::WorkSurface, 300.0, 0.1, |_| {
            Some(0.02)
        });
        assert_eq!(quiet.rows, 12);
        assert!(poorly_constrained(&quiet).is_none());
        // The corners extrapolated: above the noise there, and only there.
        let corners = map_of(size, UncertaintyBasis::WorkSurface, 300.0, 0.1, |q| {
            Some(if q.x < 60.0 && q.y < 60.0 { 0.4 } else { 0.02 })
        });
        let w = poorly_constrained(&corners).expect("a warning");
        assert_eq!(w.code, "poorly_constrained");
        assert!(w.message.starts_with("4 of 192 cells"), "{}", w.message);
        assert!(w.message.contains("edges and corners"), "{}", w.message);
        assert_eq!(corners.max_px, 0.4);
    }

    #[test]
    fn a_pure_focal_length_doubt_scales_distances_on_the_surface() {
        // Only f uncertain (σ 1 %), camera square above the surface at 300 mm: a 10 mm distance
        // imaged at the centre is known to about 1 % of itself.
        let f = 1000.0;
        let camera = CameraModel::new(
            Matrix3::new(f, 0.0, 320.0, 0.0, f, 240.0, 0.0, 0.0, 1.0),
            &[0.0; 5],
        );
        let mut cov = DMatrix::zeros(9, 9);
        // fx and fy move together (fully correlated), σ = 10 px.
        for (r, c) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            cov[(r, c)] = 100.0;
        }
        let cw =
            weldvision_geometry::Rigid::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 300.0));
        let tool = ToolPose::new(
            cw,
            Vector3::zeros(),
            Vector3::zeros(),
            &weldvision_geometry::AxisMap::identity(),
        );
        let spread = Spread::build(&camera, 9, Some(tool), None, &cov, 0.1);
        let a = Point2::new(320.0 - 16.67, 240.0);
        let b = Point2::new(320.0 + 16.67, 240.0);
        let u = spread.distance_u_mm(a, b).unwrap();
        assert!((u / 10.0 - 0.01).abs() < 2e-4, "u = {u} mm for 10 mm");
        assert!(
            spread.pose_u().is_none(),
            "a pose without covariance has no σ"
        );
    }
}
