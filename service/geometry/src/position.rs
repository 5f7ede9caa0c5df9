//! Owns target pixel → robot coordinates (laser-ranging paper eq. 19, range-corrected, ray path).
//! Pure maths: no OpenCV, no I/O, no images; pixels arrive undistorted from the caller.

// Eq. 19 as reconstructed: O′x = (Ox − x0)/F + x0′, O′y = (Oy − y0)/F + y0′, O′z preset.
// (Ox, Oy) is the target pixel, (x0, y0) the pixel of the face frame's origin mark in the
// (undistorted) teaching image, F the scale in px/mm (eq. 13), (x0′, y0′, z0′) the robot
// coordinates of that origin mark (teaching step [3]). Image x goes to robot X′ and image y
// to robot Y′, both with sign +: the robot frame X′Y′ is set parallel to the face frame XY
// (step [2]) and the image is assumed square to both (rotation 0). O′z is a safe preset
// (step [3] of section 3); the robot then advances until the contact circuit trips.
//
// Frames used here:
// - image: pixels (u, v), u right, v down, undistorted by the caller.
// - face: the marks' 2-D world frame in mm on the face plane (the `marks` of `/scale`); for the
//   ray path it is a 3-D frame with the face plane at z = 0.
// - camera: OpenCV's, x along u, y along v, z forward; `face_to_camera` maps face → camera.
// - robot: the robot's world (user) frame, X′Y′ parallel to the face frame XY up to
//   [`AxisSign`]s, as the paper's step [2] requires.
//
// Notes on the paper's text:
// - Teaching step [4] records the origin pixel as (X, Y) while eq. 19 calls it (x0, y0).
// - Eq. 2 (F = M/N = K/L) gives F as a pure ratio image size / object size; eq. 13 and eq. 19
//   use F in px/mm, i.e. F = f_px / L with the focal length in pixels.
// - L in eq. 2 is measured from the camera's optical centre; a laser ranger reports from its
//   own zero, so the two differ by a fixed offset ([`ScaleModel::laser_to_camera_mm`]).

use super::scale::{Handedness, ScaleFit};
use nalgebra::{Complex, Isometry3, Matrix3, Point3, Vector3};
use std::fmt;

/// Sign with which a face axis maps onto the parallel robot axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum AxisSign {
    /// The robot axis points the same way as the face axis (eq. 19 as printed).
    #[default]
    Plus,
    /// The robot axis points against the face axis.
    Minus,
}

impl AxisSign {
    /// The sign as the factor applied to a face offset: +1.0 or −1.0 (a diagonal entry of S).
    pub fn value(self) -> f64 {
        match self {
            Self::Plus => 1.0,
            Self::Minus => -1.0,
        }
    }
}

/// The taught scale model for eq. 19 with the range correction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleModel {
    /// F at the teaching range, px/mm (eq. 13 or the least-squares fit).
    pub f_px_per_mm: f64,
    /// L0: the laser reading at teaching, mm.
    pub range_mm: f64,
    /// Added to every laser reading to get the distance from the camera's optical centre
    /// along its axis (0 when the ranger reads from the optical centre, as the paper assumes).
    pub laser_to_camera_mm: f64,
    /// Principal point (cx, cy) of the undistorted image, px; the image centre if unknown.
    pub principal_px: [f64; 2],
    /// (x0, y0): pixel of the origin mark (mark 0) at teaching.
    pub origin_px: [f64; 2],
    /// (x0′, y0′, z0′): robot coordinates of the origin mark, mm.
    pub origin_robot_mm: [f64; 3],
    /// Rotation θ of image axes against face (and so robot) axes, from the fit; the paper
    /// assumes 0.
    pub rotation_deg: f64,
    /// Handedness of the face frame against the image, from the fit; the paper's is image-like.
    pub handedness: Handedness,
    /// Face X → robot X′ and face Y → robot Y′ signs; the paper's eq. 19 has both +.
    pub axis_signs: [AxisSign; 2],
}

impl ScaleModel {
    /// A model from the teaching fit: F_lsq, its rotation and handedness, and mark 0's fitted
    /// pixel; no laser offset and the paper's + signs (change the fields to differ).
    pub fn from_fit(
        fit: &ScaleFit,
        range_mm: f64,
        principal_px: [f64; 2],
        origin_robot_mm: [f64; 3],
    ) -> Self {
        Self {
            f_px_per_mm: fit.f_lsq,
            range_mm,
            laser_to_camera_mm: 0.0,
            principal_px,
            origin_px: fit.mark0_px,
            origin_robot_mm,
            rotation_deg: fit.rotation_deg,
            handedness: fit.handedness,
            axis_signs: [AxisSign::Plus; 2],
        }
    }
}

/// The teaching origin for the ray path: where mark 0 is on the face and for the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceOrigin {
    /// Mark 0 in face coordinates, mm.
    pub mark0_face_mm: [f64; 2],
    /// Mark 0 in robot coordinates, mm.
    pub origin_robot_mm: [f64; 3],
    /// Face X → robot X′ and face Y → robot Y′ signs.
    pub axis_signs: [AxisSign; 2],
}

/// Why a pixel cannot be mapped to the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PositionError {
    /// An input is NaN or infinite.
    NonFinite {
        /// Which input, by its field or argument name (e.g. `target_px`, `K`).
        name: &'static str,
    },
    /// An input that must be strictly positive is not (after the laser offset, for ranges).
    NotPositive {
        /// Which input, e.g. `f_px_per_mm` or `range_mm + laser_to_camera_mm`.
        name: &'static str,
        /// The offending value (mm for ranges, px/mm for the scale).
        value: f64,
    },
    /// K has no inverse.
    SingularIntrinsics,
    /// The camera's centre lies on the face plane.
    CameraOnPlane,
    /// The pixel's ray runs parallel to the face plane.
    ParallelRay,
    /// The face plane is behind the camera along the pixel's ray.
    BehindCamera,
}

impl fmt::Display for PositionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite { name } => write!(f, "{name} must be finite"),
            Self::NotPositive { name, value } => {
                write!(f, "{name} must be greater than zero, got {value}")
            }
            Self::SingularIntrinsics => write!(f, "the camera matrix K is singular"),
            Self::CameraOnPlane => write!(f, "the camera centre lies on the face plane"),
            Self::ParallelRay => write!(f, "the pixel's ray runs parallel to the face plane"),
            Self::BehindCamera => write!(f, "the face plane is behind the camera on this ray"),
        }
    }
}

impl std::error::Error for PositionError {}

/// Eq. 19 with the range correction: target pixel → robot [x, y, z_mm].
///
/// With c the principal point, o the origin pixel, F0 and L0 the teaching scale and camera
/// distance, and L the camera distance now (laser reading + `laser_to_camera_mm`; L = L0 when
/// `range_mm` is `None`), a pinhole camera square to the face images a face point X at
/// p − c = F0·(L0/L)·M·(X − Xc), with Xc the foot of the optical axis and M = (R(θ)·H)⁻¹ the
/// face → image rotation (θ, H from the fit). F scales as 1/L about the principal point, and
/// the origin mark was seen at o − c = F0·M·(X0 − Xc), so the face offset from the origin mark is
///
///   ΔX = X − X0 = R(θ)·H·[(p − c)·L/L0 − (o − c)] / F0,      robot = origin_robot + S·ΔX,
///
/// which is eq. 19 when L = L0, θ = 0, H = S = identity. Exact only if the camera looks square
/// at the face and Xc has not moved since teaching (same robot x, y when capturing; the range
/// may differ). An error δ in the principal point costs |δ|·|1 − L/L0| / F0 mm.
pub fn to_robot(
    model: &ScaleModel,
    target_px: [f64; 2],
    range_mm: Option<f64>,
    z_mm: f64,
) -> Result<[f64; 3], PositionError> {
    let l0 = check_model(model)?;
    finite2("target_px", target_px)?;
    finite("z_mm", z_mm)?;
    let ratio = match range_mm {
        None => 1.0,
        Some(r) => {
            positive("range_mm", r)?;
            positive(
                "range_mm + laser_to_camera_mm",
                r + model.laser_to_camera_mm,
            )? / l0
        }
    };
    let c = model.principal_px;
    let d_img = [
        (target_px[0] - c[0]) * ratio - (model.origin_px[0] - c[0]),
        (target_px[1] - c[1]) * ratio - (model.origin_px[1] - c[1]),
    ];
    let h = match model.handedness {
        Handedness::ImageLike => Complex::new(d_img[0], d_img[1]),
        Handedness::Mirrored => Complex::new(d_img[0], -d_img[1]),
    };
    let face = Complex::from_polar(1.0 / model.f_px_per_mm, model.rotation_deg.to_radians()) * h;
    let origin = FaceOrigin {
        mark0_face_mm: [0.0, 0.0],
        origin_robot_mm: model.origin_robot_mm,
        axis_signs: model.axis_signs,
    };
    face_to_robot([face.re, face.im], &origin, z_mm)
}

/// Validates the model; returns the teaching camera distance L0 (mm).
fn check_model(m: &ScaleModel) -> Result<f64, PositionError> {
    positive("f_px_per_mm", m.f_px_per_mm)?;
    positive("range_mm (teaching)", m.range_mm)?;
    finite("laser_to_camera_mm", m.laser_to_camera_mm)?;
    finite2("principal_px", m.principal_px)?;
    finite2("origin_px", m.origin_px)?;
    finite3("origin_robot_mm", m.origin_robot_mm)?;
    finite("rotation_deg", m.rotation_deg)?;
    positive(
        "range_mm + laser_to_camera_mm (teaching)",
        m.range_mm + m.laser_to_camera_mm,
    )
}

/// The full-camera path: intersects the ray of an undistorted pixel with the face plane z = 0
/// and returns the face-frame point [x, y] in mm.
///
/// `k` is the 3×3 intrinsic matrix; `face_to_camera` maps face coordinates to camera
/// coordinates (p_cam = T·p_face), as `solvePnP` on the marks returns it. The ray is
/// C + λ·d with C the camera centre and d = R⁻¹·K⁻¹·(u, v, 1) in the face frame, λ = −C_z/d_z > 0.
pub fn ray_to_face(
    k: &Matrix3<f64>,
    face_to_camera: &Isometry3<f64>,
    pixel: [f64; 2],
) -> Result<[f64; 2], PositionError> {
    finite2("pixel", pixel)?;
    if k.iter().any(|x| !x.is_finite()) {
        return Err(PositionError::NonFinite { name: "K" });
    }
    let pose_ok = face_to_camera
        .translation
        .vector
        .iter()
        .all(|x| x.is_finite())
        && face_to_camera.rotation.coords.iter().all(|x| x.is_finite());
    if !pose_ok {
        return Err(PositionError::NonFinite {
            name: "face_to_camera",
        });
    }
    let k_inv = k.try_inverse().ok_or(PositionError::SingularIntrinsics)?;
    let ray_cam = k_inv * Vector3::new(pixel[0], pixel[1], 1.0);
    let centre = face_to_camera.inverse_transform_point(&Point3::origin());
    let dir = face_to_camera.inverse_transform_vector(&ray_cam);
    intersect_face(centre, dir)
}

/// λ = −C_z / d_z on the ray C + λ·d; only λ > 0 counts.
fn intersect_face(centre: Point3<f64>, dir: Vector3<f64>) -> Result<[f64; 2], PositionError> {
    if centre.z.abs() < 1e-12 {
        return Err(PositionError::CameraOnPlane);
    }
    if dir.z.abs() < 1e-12 * dir.norm() {
        return Err(PositionError::ParallelRay);
    }
    let lambda = -centre.z / dir.z;
    if lambda <= 0.0 {
        return Err(PositionError::BehindCamera);
    }
    let hit = centre + dir * lambda;
    Ok([hit.x, hit.y])
}

/// Face point → robot [x, y, z_mm]: robot = origin_robot + S·(face − mark0_face).
pub fn face_to_robot(
    face_mm: [f64; 2],
    origin: &FaceOrigin,
    z_mm: f64,
) -> Result<[f64; 3], PositionError> {
    finite2("face_mm", face_mm)?;
    finite2("mark0_face_mm", origin.mark0_face_mm)?;
    finite3("origin_robot_mm", origin.origin_robot_mm)?;
    finite("z_mm", z_mm)?;
    let [sx, sy] = origin.axis_signs.map(AxisSign::value);
    let o = origin.origin_robot_mm;
    Ok([
        o[0] + sx * (face_mm[0] - origin.mark0_face_mm[0]),
        o[1] + sy * (face_mm[1] - origin.mark0_face_mm[1]),
        z_mm,
    ])
}

/// [`ray_to_face`] then [`face_to_robot`].
pub fn ray_to_robot(
    k: &Matrix3<f64>,
    face_to_camera: &Isometry3<f64>,
    origin: &FaceOrigin,
    pixel: [f64; 2],
    z_mm: f64,
) -> Result<[f64; 3], PositionError> {
    face_to_robot(ray_to_face(k, face_to_camera, pixel)?, origin, z_mm)
}

fn finite(name: &'static str, v: f64) -> Result<f64, PositionError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(PositionError::NonFinite { name })
    }
}

fn positive(name: &'static str, v: f64) -> Result<f64, PositionError> {
    if finite(name, v)? > 0.0 {
        Ok(v)
    } else {
        Err(PositionError::NotPositive { name, value: v })
    }
}

fn finite2(name: &'static str, p: [f64; 2]) -> Result<(), PositionError> {
    p.iter().try_for_each(|v| finite(name, *v).map(|_| ()))
}

fn finite3(name: &'static str, p: [f64; 3]) -> Result<(), PositionError> {
    p.iter().try_for_each(|v| finite(name, *v).map(|_| ()))
}

#[cfg(test)]
mod tests {
    use super::super::scale::{fit_scale, fit_scale_with};
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    const ORIGIN_ROBOT: [f64; 3] = [812.0, -143.0, 55.0];
    /// Mark 0 is deliberately not at the face frame's origin.
    const MARKS: [[f64; 2]; 6] = [
        [5.0, -3.0],
        [40.0, 5.0],
        [-30.0, 20.0],
        [10.0, -35.0],
        [-25.0, -30.0],
        [35.0, 30.0],
    ];

    /// The synthetic camera: 1280×1024, f = 1347 px, square pixels, principal point (640, 512).
    fn k() -> Matrix3<f64> {
        Matrix3::new(1347.0, 0.0, 640.0, 0.0, 1347.0, 512.0, 0.0, 0.0, 1.0)
    }

    /// Face → camera: the face tilted about camera x, rolled about the axis, origin at `t`.
    fn pose(tilt_deg: f64, roll_deg: f64, t: [f64; 3]) -> Isometry3<f64> {
        let r = UnitQuaternion::from_euler_angles(tilt_deg.to_radians(), 0.0, 0.0)
            * UnitQuaternion::from_euler_angles(0.0, 0.0, roll_deg.to_radians());
        Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), r)
    }

    fn project(pose: &Isometry3<f64>, face: [f64; 2]) -> [f64; 2] {
        let q = k() * (pose * Point3::new(face[0], face[1], 0.0)).coords;
        [q.x / q.z, q.y / q.z]
    }

    fn truth(face: [f64; 2]) -> [f64; 3] {
        let o = FaceOrigin {
            mark0_face_mm: MARKS[0],
            origin_robot_mm: ORIGIN_ROBOT,
            axis_signs: [AxisSign::Plus; 2],
        };
        face_to_robot(face, &o, 0.0).unwrap()
    }

    fn targets() -> Vec<[f64; 2]> {
        let steps = [-45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0];
        steps
            .iter()
            .flat_map(|&x| steps.iter().map(move |&y| [x, y]))
            .collect()
    }

    /// Teaches on the marks seen from `teach` at laser range `range`.
    fn teach(teach: &Isometry3<f64>, range: f64) -> ScaleModel {
        let pixels: Vec<[f64; 2]> = MARKS.iter().map(|m| project(teach, *m)).collect();
        let fit = fit_scale(&pixels, &MARKS).unwrap();
        ScaleModel::from_fit(&fit, range, [640.0, 512.0], ORIGIN_ROBOT)
    }

    fn err(a: [f64; 3], b: [f64; 3]) -> f64 {
        (a[0] - b[0]).hypot(a[1] - b[1])
    }

    /// Largest x-y error over the targets of a mapping pixel → robot.
    fn worst(now: &Isometry3<f64>, map: impl Fn([f64; 2]) -> [f64; 3]) -> f64 {
        targets()
            .iter()
            .map(|t| err(map(project(now, *t)), truth(*t)))
            .fold(0.0, f64::max)
    }

    fn origin() -> FaceOrigin {
        FaceOrigin {
            mark0_face_mm: MARKS[0],
            origin_robot_mm: ORIGIN_ROBOT,
            axis_signs: [AxisSign::Plus; 2],
        }
    }

    #[test]
    fn eq19_by_hand() {
        let model = ScaleModel {
            f_px_per_mm: 4.0,
            range_mm: 300.0,
            laser_to_camera_mm: 0.0,
            principal_px: [640.0, 512.0],
            origin_px: [600.0, 500.0],
            origin_robot_mm: [100.0, 200.0, 7.0],
            rotation_deg: 0.0,
            handedness: Handedness::ImageLike,
            axis_signs: [AxisSign::Plus; 2],
        };
        // (640 − 600)/4 + 100 = 110, (460 − 500)/4 + 200 = 190, z preset.
        assert_eq!(
            to_robot(&model, [640.0, 460.0], None, 50.0),
            Ok([110.0, 190.0, 50.0])
        );
        // At the teaching range the correction changes nothing.
        let same = to_robot(&model, [640.0, 460.0], Some(300.0), 50.0).unwrap();
        assert!(err(same, [110.0, 190.0, 0.0]) < 1e-12);
        let flipped = ScaleModel {
            axis_signs: [AxisSign::Plus, AxisSign::Minus],
            ..model
        };
        assert_eq!(
            to_robot(&flipped, [640.0, 460.0], None, 50.0),
            Ok([110.0, 210.0, 50.0])
        );
    }

    #[test]
    fn square_view_scale_and_ray_paths_agree() {
        let view = pose(0.0, 3.0, [-12.0, 8.0, 300.0]);
        let model = teach(&view, 300.0);
        let scale = worst(&view, |p| to_robot(&model, p, None, 0.0).unwrap());
        let ray = worst(&view, |p| {
            ray_to_robot(&k(), &view, &origin(), p, 0.0).unwrap()
        });
        let between = targets()
            .iter()
            .map(|t| {
                let p = project(&view, *t);
                let a = to_robot(&model, p, Some(300.0), 0.0).unwrap();
                err(a, ray_to_robot(&k(), &view, &origin(), p, 0.0).unwrap())
            })
            .fold(0.0, f64::max);
        println!(
            "square view, L = 300 mm, roll 3°: F = {:.5} px/mm, rotation {:.4}°; \
             worst error scale {scale:.2e} mm, ray {ray:.2e} mm, between {between:.2e} mm",
            model.f_px_per_mm, model.rotation_deg
        );
        assert!((model.f_px_per_mm - 1347.0 / 300.0).abs() < 1e-9);
        assert!(scale < 0.01 && ray < 0.01 && between < 0.01);
    }

    #[test]
    fn range_correction_keeps_the_scale_path_on_target() {
        let teach_view = pose(0.0, 3.0, [-12.0, 8.0, 300.0]);
        let model = teach(&teach_view, 300.0);
        for range in [270.0, 330.0] {
            let now = pose(0.0, 3.0, [-12.0, 8.0, range]);
            let fixed = worst(&now, |p| to_robot(&model, p, Some(range), 0.0).unwrap());
            let plain = worst(&now, |p| to_robot(&model, p, None, 0.0).unwrap());
            let ray = worst(&now, |p| {
                ray_to_robot(&k(), &now, &origin(), p, 0.0).unwrap()
            });
            println!(
                "L = {range} mm (taught at 300): worst error corrected {fixed:.2e} mm, \
                 uncorrected {plain:.3} mm, ray {ray:.2e} mm"
            );
            assert!(fixed < 0.05 && ray < 0.01);
            assert!(plain > 2.0 && plain > 100.0 * fixed);
        }
    }

    #[test]
    fn a_wrong_principal_point_costs_delta_times_range_change() {
        // The model assumes the image centre; the camera's true centre is the paper's Table 2
        // (631.37, 543.02). The error is |δ|·|1 − L/L0| / F0 ≈ 32.2 px · 0.1 / 4.49 ≈ 0.72 mm.
        let teach_view = pose(0.0, 3.0, [-12.0, 8.0, 300.0]);
        let true_c = [631.3726, 543.0250];
        let model = ScaleModel {
            principal_px: [640.0, 512.0],
            ..teach(&teach_view, 300.0)
        };
        let shift = |p: [f64; 2]| [p[0] + true_c[0] - 640.0, p[1] + true_c[1] - 512.0];
        let now = pose(0.0, 3.0, [-12.0, 8.0, 330.0]);
        // Pixels of a camera whose principal point is true_c; teaching pixels shift alike.
        let taught = ScaleModel {
            origin_px: shift(model.origin_px),
            ..model
        };
        let e = worst(&now, |p| {
            to_robot(&taught, shift(p), Some(330.0), 0.0).unwrap()
        });
        let delta = (true_c[0] - 640.0).hypot(true_c[1] - 512.0);
        let predicted = delta * 0.1 / model.f_px_per_mm;
        println!(
            "principal point off by {delta:.1} px, L 300 → 330 mm: error {e:.3} mm \
             (predicted {predicted:.3})"
        );
        assert!((e - predicted).abs() < 1e-6);
    }

    #[test]
    fn a_laser_offset_enters_both_ranges() {
        // The ranger reads 20 mm short of the optical centre: readings 280 (teach) and 250.
        let teach_view = pose(0.0, 0.0, [-12.0, 8.0, 300.0]);
        let model = ScaleModel {
            laser_to_camera_mm: 20.0,
            ..teach(&teach_view, 280.0)
        };
        let now = pose(0.0, 0.0, [-12.0, 8.0, 270.0]);
        let fixed = worst(&now, |p| to_robot(&model, p, Some(250.0), 0.0).unwrap());
        assert!(fixed < 0.05, "{fixed}");
    }

    #[test]
    fn a_tilted_face_needs_the_ray_path() {
        let view = pose(5.0, 3.0, [-12.0, 8.0, 300.0]);
        let model = teach(&view, 300.0);
        let scale = worst(&view, |p| to_robot(&model, p, None, 0.0).unwrap());
        let ray = worst(&view, |p| {
            ray_to_robot(&k(), &view, &origin(), p, 0.0).unwrap()
        });
        println!("face tilted 5°: worst error scale path {scale:.3} mm, ray path {ray:.2e} mm");
        assert!(ray < 0.01);
        assert!(scale > 0.1 && scale > 100.0 * ray);
    }

    #[test]
    fn a_y_up_face_frame_is_handled_by_the_mirrored_fit() {
        // Face y up (its normal towards the camera): rotate 180° about camera x.
        let view = pose(180.0, 0.0, [-12.0, 8.0, 300.0]);
        let pixels: Vec<[f64; 2]> = MARKS.iter().map(|m| project(&view, *m)).collect();
        let fit = fit_scale_with(&pixels, &MARKS, Handedness::Mirrored).unwrap();
        let model = ScaleModel::from_fit(&fit, 300.0, [640.0, 512.0], ORIGIN_ROBOT);
        let scale = worst(&view, |p| to_robot(&model, p, None, 0.0).unwrap());
        let ray = worst(&view, |p| {
            ray_to_robot(&k(), &view, &origin(), p, 0.0).unwrap()
        });
        assert!(
            fit.rms_mm < 1e-9 && scale < 1e-6 && ray < 1e-6,
            "{scale} {ray}"
        );
    }

    #[test]
    fn odd_inputs_give_errors_not_panics() {
        let odd = [
            0.0,
            -1.0,
            1e-300,
            1e300,
            f64::MAX,
            f64::NAN,
            f64::INFINITY,
            300.0,
        ];
        let base = teach(&pose(0.0, 0.0, [0.0, 0.0, 300.0]), 300.0);
        for (i, &a) in odd.iter().enumerate() {
            for &b in &odd {
                let model = ScaleModel {
                    f_px_per_mm: a,
                    laser_to_camera_mm: b,
                    rotation_deg: odd[(i + 3) % odd.len()],
                    ..base
                };
                let _ = to_robot(&model, [a, b], Some(b), a);
                let _ = to_robot(&base, [a, b], Some(a), b);
                let mut k = k();
                k[(0, 0)] = a;
                k[(1, 1)] = b;
                let _ = ray_to_robot(&k, &pose(a, b, [a, b, 300.0]), &origin(), [a, b], 0.0);
            }
        }
    }

    #[test]
    fn refusals() {
        let view = pose(0.0, 0.0, [0.0, 0.0, 300.0]);
        let model = teach(&view, 300.0);
        let p = [700.0, 500.0];
        for r in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = to_robot(&model, p, Some(r), 0.0).unwrap_err();
            assert!(!e.to_string().is_empty());
        }
        let shortened = ScaleModel {
            laser_to_camera_mm: -350.0,
            ..model
        };
        assert!(to_robot(&shortened, p, None, 0.0).is_err());
        let with_offset = ScaleModel {
            laser_to_camera_mm: -100.0,
            ..model
        };
        assert!(to_robot(&with_offset, p, Some(50.0), 0.0).is_err());
        assert!(to_robot(&model, [f64::NAN, 1.0], None, 0.0).is_err());
        assert!(to_robot(&model, p, None, f64::NAN).is_err());
        let zero_f = ScaleModel {
            f_px_per_mm: 0.0,
            ..model
        };
        assert!(matches!(
            to_robot(&zero_f, p, None, 0.0),
            Err(PositionError::NotPositive { .. })
        ));
        // Edge-on view: the face plane is y_cam = 50, parallel to the principal point's ray.
        let edge_on = pose(90.0, 0.0, [0.0, 50.0, 300.0]);
        assert_eq!(
            ray_to_face(&k(), &edge_on, [640.0, 512.0]),
            Err(PositionError::ParallelRay)
        );
        let behind = pose(0.0, 0.0, [0.0, 0.0, -300.0]);
        assert_eq!(
            ray_to_face(&k(), &behind, p),
            Err(PositionError::BehindCamera)
        );
        let on_plane = pose(0.0, 0.0, [0.0, 0.0, 0.0]);
        assert_eq!(
            ray_to_face(&k(), &on_plane, p),
            Err(PositionError::CameraOnPlane)
        );
        assert_eq!(
            ray_to_face(&Matrix3::zeros(), &view, p),
            Err(PositionError::SingularIntrinsics)
        );
        let mut bad_k = k();
        bad_k[(0, 0)] = f64::NAN;
        assert!(ray_to_face(&bad_k, &view, p).is_err());
        assert!(ray_to_face(&k(), &view, [f64::INFINITY, 0.0]).is_err());
    }
}
