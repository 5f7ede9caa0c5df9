//! Owns the cross-hair closed form of Saeed & Zhang (2007): camera from paper eqs. 1–5, laser from α1..α5.
//! Must not touch images, OpenCV or any I/O: it maps measured pixel points and arm lengths to geometry.

// Conventions (the paper's figures 2–4, made explicit)
// ----------------------------------------------------
// World frame: origin at the cross-hair centre on the work plane Π1 (z = 0), z up, +y horizontal
// pointing from the camera towards the cross-hair and beyond ("away from the camera"), +x to the
// right as the camera sees it. The camera sits at (0, -dc, hc) turned only in elevation, with no yaw
// about the vertical: its optical axis lies in the vertical plane x = 0, which also holds the
// top–bottom arm (a roll about the optical axis is harmless, see "Pixels").
// The laser's axis lies in the same plane and hits the plane at the origin; its fan makes one line
// along that plane (top/bottom arms) and one across it (left/right arms).
//
// Arm naming follows the paper: l1 = top arm (pointing away from the camera, towards the top of an
// upright image), l2 = bottom arm (towards the camera), l3 = left arm, l4 = right arm. In the paper's
// specular set-up the laser is on the far side of the cross-hair from the camera, so l1 (nearer the
// laser) is the short one and l2 the long one ("l2 is longer than l1").
//
// Pixels: u to the right, v down, any origin (the paper uses the upper-left corner). Only lengths and
// angles between rays are used, plus the direction "bottom point → top point" as the image's up, so
// a rolled, mirrored or 180°-rotated image (the paper's raw, inverted sensor image) gives the same
// answer. The labels must still name the physical arms (top_px = end of l1, and so on).
//
// Equations (plain text; θ here is the camera angle of eq. 4, not the laser fan angle):
//   eq. 1   q = pixel_mm · (p − principal)                      image point in mm on the sensor
//   eq. 2   x = l4 · x′ / l_right                                range from lens to cross-hair centre
//   eq. 3   z = |(q_top, x′)|                                    lens to the top image point
//   eq. 4   θ = acos((x′² + z² − l_top²) / (2 z x′))              angle at the lens, centre ray → top ray
//   eq. 5   θ1 = asin(x · sin θ / l1)                            angle at the top endpoint (law of sines)
//           θ3 = θ + θ1,  hc = x sin θ3,  dc = x cos θ3
//   laser   α = fan/2,  xl = l3 / tan α,  α1 = 90° − α,  α2 = 180° − α1,
//           α3 = asin(l3 sin α2 / l2),  α4 = 180° − (α2 + α3),  α5 = 90° − α4,
//           hl = xl sin α5,  dl = xl cos α5      (so α5 = α + asin(l3 cos α / l2))
//
// Departures from the paper (all reduce to the paper's formulas when their assumptions hold):
//   * eqs. 2 and 4 assume the cross-hair centre is imaged exactly at the principal point. In general
//     the lens-to-centre-image distance is rc = |(q_centre, x′)|, not x′: the across arms are still
//     parallel to the sensor (no yaw), at depth x·x′/rc, so x = l4·rc/l_right, and θ is the angle
//     between the rays to the centre and top image points (law of cosines with rc in place of x′,
//     computed here with atan2 for accuracy). θ3 = θ + θ1 is then the elevation of the line of sight
//     to the centre; the optical axis's tilt is θ3 + atan(v_up / x′), v_up being the centre's offset
//     from the principal point towards the top point. With the centre on the axis both are θ3.
//   * eq. 2 uses l4/l_right only; the paper notes l3/l_left works too. Here x = (l3 + l4)·rc /
//     (l_left + l_right), identical for consistent data and less sensitive to one bad arm; the two
//     single-arm values must agree within MAX_RELATIVE_MISMATCH.
//   * The paper never uses l2 for the camera; here the bottom arm's ray angle predicted from
//     (x, θ3, l2) must match the measured one (within MAX_RELATIVE_MISMATCH), which catches swapped or
//     mislabelled points. eq. 5's asin has a second branch (obtuse θ1); it is the wrong one whenever
//     the camera is not past vertical, so the principal branch is used and θ3 > 90° is refused.
//   * Laser: xl uses (l3 + l4)/2. The paper's α3 formula assumes the laser is on the far side from
//     the camera (l2 ≥ l1); when l1 > l2 the laser is on the camera's side, the same construction is
//     done with l1 and the result mirrored (α5 → 180° − α5), so tilt_deg is measured from the
//     ground direction pointing away from the camera and lies in (α, 180° − α); distance_mm =
//     xl cos α5 is then negative. α5 from asin is clamped at 90° (both arms equal: perpendicular
//     laser, the paper's figure 4(a)). The shorter arm, unused by the paper, must match the value
//     xl sin α / sin(α5 + α) predicted by the solution within MAX_RELATIVE_MISMATCH.
//     Exact relations used by the forward model: across arms = xl tan α, arm towards the laser's
//     foot = xl sin α / sin(α5 + α), arm away from it = xl sin α / sin(α5 − α).
//
// Things in the paper's text that do not add up (none changes the formulas):
//   * it uses θ both for the camera angle of eq. 4 and for the laser fan angle;
//   * "Du = Dv = 7 µm" but u0 = Du·u′o = 5.65 mm and v0 = 4.44 mm with (u′o, v′o) = (764, 600) imply
//     7.4 µm, the KAI-2001's real pitch; pass the pitch you actually have;
//   * x′ = 27.42 mm (lens to sensor) is what the pinhole model needs; f = 15 mm is never used;
//   * a 10° fan at 50 mm cannot cast a 25.4 mm line (l1 + l2 ≈ 21.5 mm at 25°); the "50 mm" is
//     taken to be the range xl along the axis, like the camera's 74.46 mm is x.
// Conditioning: eq. 5 is an asin, so a camera nearly above the top arm's end (θ1 → 90°, steep
// cameras) and short imaged arms amplify pixel noise; the tests print the size of the effect.

use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt;

/// Largest relative disagreement tolerated between two redundant estimates of the same quantity
/// (left vs right arm, measured vs predicted bottom-arm angle, l3 vs l4, measured vs predicted
/// shorter laser arm). Meant to catch blunders (swapped points, wrong fan angle, wrong units), not noise.
pub const MAX_RELATIVE_MISMATCH: f64 = 0.10;

/// Largest tolerated bend of the imaged top–centre–bottom or left–centre–right line, and the largest
/// deviation of the two imaged lines from perpendicular, in degrees.
pub const MAX_SKEW_DEG: f64 = 5.0;

/// Shortest usable imaged arm, in pixels; shorter arms count as coincident with the centre.
pub const MIN_ARM_PX: f64 = 1.0;

/// What the calibration needs: the five imaged cross-hair points, the arm lengths measured on the
/// work plane, and the camera's intrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrosshairInput {
    /// Image of the cross-hair centre, pixels (u right, v down).
    pub centre_px: [f64; 2],
    /// Image of the end of arm l1, the arm pointing away from the camera.
    pub top_px: [f64; 2],
    /// Image of the end of arm l2, the arm pointing towards the camera.
    pub bottom_px: [f64; 2],
    /// Image of the end of arm l3, the left arm as the camera sees it.
    pub left_px: [f64; 2],
    /// Image of the end of arm l4, the right arm as the camera sees it.
    pub right_px: [f64; 2],
    /// Arm lengths on the work plane in mm, centre to end: [l1 top, l2 bottom, l3 left, l4 right].
    pub l_mm: [f64; 4],
    /// x′: distance from the lens's optical centre to the sensor, mm (27.42 mm in the paper; this is
    /// not the lens's focal length, 15 mm there).
    pub image_distance_mm: f64,
    /// Pixel pitch, mm per pixel (square pixels; the paper's Du = Dv).
    pub pixel_mm: f64,
    /// Principal point (image of the optical axis), pixels.
    pub principal_px: [f64; 2],
    /// Full fan angle of the laser cross-hair optic, degrees, in (0, 180).
    pub fan_deg: f64,
}

/// Camera optical centre relative to the cross-hair centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraGeometry {
    /// dc: horizontal distance from the cross-hair centre to the point below the lens, mm.
    pub distance_mm: f64,
    /// hc: height of the lens's optical centre above the work plane, mm.
    pub height_mm: f64,
    /// Elevation of the optical axis above the work plane, degrees (the paper's θ3; equal to the
    /// elevation of the lens seen from the cross-hair centre when the centre is imaged on the axis).
    pub tilt_deg: f64,
}

impl CameraGeometry {
    /// x: straight-line distance from the lens to the cross-hair centre, mm.
    pub fn range_mm(&self) -> f64 {
        self.distance_mm.hypot(self.height_mm)
    }
}

/// Laser emitter relative to the cross-hair centre; its axis passes through the centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserGeometry {
    /// dl = xl cos α5: horizontal distance from the cross-hair centre, mm; positive when the laser is
    /// beyond the cross-hair as seen from the camera (the paper's set-up), negative on the camera's side.
    pub distance_mm: f64,
    /// hl = xl sin α5: height of the emitter above the work plane, mm.
    pub height_mm: f64,
    /// α5: angle between the laser axis and the work plane, degrees, measured from the ground
    /// direction pointing away from the camera; 90 = perpendicular, above 90 = camera's side.
    pub tilt_deg: f64,
    /// xl: distance from the emitter to the cross-hair centre along the axis, mm.
    pub range_mm: f64,
}

/// Why a cross-hair calibration was refused. Every message says what to change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CrosshairError {
    /// An input number is NaN or infinite.
    NotFinite {
        /// Which input, as the user knows it, e.g. `top point` or `fan angle`.
        field: &'static str,
    },
    /// A length, the pixel size or x′ is zero or negative.
    NotPositive {
        /// Which input, e.g. `arm length l1 (top)` or `pixel size`.
        field: &'static str,
        /// The value given (mm, or mm per pixel for the pixel size).
        value: f64,
    },
    /// The fan angle is not strictly between 0 and 180 degrees.
    FanAngleOutOfRange {
        /// The full fan angle given, degrees.
        fan_deg: f64,
    },
    /// An imaged arm end coincides (or nearly) with the imaged centre.
    ArmTooShortInImage {
        /// Which arm end: `top`, `bottom`, `left` or `right`.
        point: &'static str,
        /// Its image distance from the centre point, px (below [`MIN_ARM_PX`]).
        length_px: f64,
    },
    /// The imaged top–centre–bottom or left–centre–right points do not make a straight line.
    NotStraight {
        /// Which line: `top-centre-bottom` or `left-centre-right`.
        line: &'static str,
        /// Angle between the line's two halves in the image, degrees (above [`MAX_SKEW_DEG`]).
        bend_deg: f64,
    },
    /// The imaged top–bottom and left–right lines are not perpendicular.
    NotPerpendicular {
        /// Angle at which the two imaged lines meet, degrees (more than [`MAX_SKEW_DEG`] from 90).
        angle_deg: f64,
    },
    /// The two across arms give different lens-to-centre ranges.
    CameraRangeMismatch {
        /// Lens-to-centre range x from l3 and the imaged left arm (eq. 2), mm.
        from_left_mm: f64,
        /// Lens-to-centre range x from l4 and the imaged right arm (the arm eq. 2 uses), mm.
        from_right_mm: f64,
    },
    /// Eq. 5 has no solution: x·sin θ / l1 exceeds 1.
    NoCameraSolution {
        /// x·sin θ / l1, the law-of-sines value for sin θ1 in eq. 5 (above 1).
        sine: f64,
    },
    /// The solution puts the camera past the vertical over the cross-hair.
    CameraPastVertical {
        /// θ3 = θ + θ1: elevation of the line of sight from the cross-hair centre to the lens,
        /// degrees (above 90).
        elevation_deg: f64,
    },
    /// The bottom arm's imaged angle does not match the one predicted from the top arm.
    BottomArmMismatch {
        /// Angle at the lens between the rays to the centre and bottom points, from the image,
        /// degrees.
        measured_deg: f64,
        /// The same angle predicted from x, θ3 and l2, degrees.
        expected_deg: f64,
    },
    /// The left and right arm lengths differ, which a laser tilted along the top–bottom arm cannot do.
    AcrossArmsDiffer {
        /// Left arm length l3 given, mm.
        l3_mm: f64,
        /// Right arm length l4 given, mm.
        l4_mm: f64,
    },
    /// No laser tilt produces these arms with this fan angle.
    NoLaserSolution {
        /// The longer of l1 and l2 (the arm pointing away from the laser), mm.
        long_arm_mm: f64,
        /// Mean of the across arms, (l3 + l4) / 2, mm.
        across_arm_mm: f64,
        /// The full fan angle given, degrees.
        fan_deg: f64,
    },
    /// The shorter top/bottom arm does not match the one predicted from the other arms.
    LaserArmMismatch {
        /// Which arm: `top (l1)` or `bottom (l2)`, whichever is the shorter.
        arm: &'static str,
        /// Its length given, mm.
        measured_mm: f64,
        /// Its length predicted by the solution, xl·sin α / sin(α5 + α), mm.
        expected_mm: f64,
    },
    /// A result came out non-finite (should not happen after the checks above).
    Numerical {
        /// What came out non-finite, e.g. `camera height` or `image up direction`.
        quantity: &'static str,
    },
}

impl fmt::Display for CrosshairError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::NotFinite { field } => write!(
                f,
                "{field} is not a finite number; enter a real value for it"
            ),
            Self::NotPositive { field, value } => write!(
                f,
                "{field} must be greater than zero (got {value}); enter the measured value in mm"
            ),
            Self::FanAngleOutOfRange { fan_deg } => write!(
                f,
                "fan angle must be strictly between 0 and 180 degrees (got {fan_deg}); enter the \
                 full fan angle of the cross-hair optic, e.g. 10"
            ),
            Self::ArmTooShortInImage { point, length_px } => write!(
                f,
                "the {point} point is only {length_px:.3} px from the centre point (need at least \
                 {MIN_ARM_PX} px); mark the end of the {point} arm, not the centre"
            ),
            Self::NotStraight { line, bend_deg } => write!(
                f,
                "the {line} points bend by {bend_deg:.1} degrees (at most {MAX_SKEW_DEG} allowed); \
                 check that the points are marked on the right arms and in the right order"
            ),
            Self::NotPerpendicular { angle_deg } => write!(
                f,
                "the imaged top-bottom and left-right lines meet at {angle_deg:.1} degrees, not 90 \
                 (within {MAX_SKEW_DEG}); check the point labels, and turn the camera so that it looks \
                 straight along the top-bottom arm"
            ),
            Self::CameraRangeMismatch {
                from_left_mm,
                from_right_mm,
            } => write!(
                f,
                "the left arm gives a camera range of {from_left_mm:.2} mm but the right arm gives \
                 {from_right_mm:.2} mm; re-measure l3 and l4 and re-mark the left and right points"
            ),
            Self::NoCameraSolution { sine } => write!(
                f,
                "no camera position fits: the top arm l1 is too short for how far it reaches in the \
                 image (law-of-sines value {sine:.3} > 1); check l1, the top point, x' and the pixel size"
            ),
            Self::CameraPastVertical { elevation_deg } => write!(
                f,
                "the solution puts the camera at {elevation_deg:.1} degrees elevation, past vertical; \
                 the top point must be the end of the arm pointing away from the camera (swap top \
                 and bottom, and l1 and l2)"
            ),
            Self::BottomArmMismatch {
                measured_deg,
                expected_deg,
            } => write!(
                f,
                "the bottom arm spans {measured_deg:.3} degrees from the lens but the top arm \
                 predicts {expected_deg:.3}; check l2 and the bottom point, and that top and bottom \
                 are not swapped"
            ),
            Self::AcrossArmsDiffer { l3_mm, l4_mm } => write!(
                f,
                "left arm l3 = {l3_mm:.3} mm and right arm l4 = {l4_mm:.3} mm differ; the laser must be \
                 tilted only along the top-bottom arm: re-aim it or re-measure l3 and l4"
            ),
            Self::NoLaserSolution {
                long_arm_mm,
                across_arm_mm,
                fan_deg,
            } => write!(
                f,
                "no laser tilt fits: with a {fan_deg} degree fan the longer top/bottom arm \
                 ({long_arm_mm:.3} mm) cannot be that much shorter than the across arms \
                 ({across_arm_mm:.3} mm); check the fan angle and l1..l4"
            ),
            Self::LaserArmMismatch {
                arm,
                measured_mm,
                expected_mm,
            } => write!(
                f,
                "the {arm} arm measures {measured_mm:.3} mm but the other arms and the fan angle \
                 predict {expected_mm:.3} mm; check the fan angle and re-measure l1..l4"
            ),
            Self::Numerical { quantity } => write!(
                f,
                "the {quantity} came out non-finite; the input is too close to a degenerate \
                 geometry: move the camera or laser and re-measure"
            ),
        }
    }
}

impl std::error::Error for CrosshairError {}

/// Closed-form camera and laser calibration from one image of the projected cross-hair.
///
/// Camera (eqs. 1–5, generalised to a centre imaged off the principal point; see the comment at the
/// top of this file): q = pixel·(p − principal); rc = |(q_c, x′)|; x = (l3 + l4)·rc/(l_left + l_right);
/// θ = ∠(ray_c, ray_top); θ1 = asin(x sin θ / l1); θ3 = θ + θ1; hc = x sin θ3; dc = x cos θ3;
/// tilt = θ3 + atan(v_up / x′).
///
/// Laser: α = fan/2; xl = (l3 + l4)/(2 tan α); α5 = α + asin(l3 cos α / l_long), mirrored to
/// 180° − α5 when l1 is the long arm; hl = xl sin α5; dl = xl cos α5.
pub fn calibrate(
    input: &CrosshairInput,
) -> Result<(CameraGeometry, LaserGeometry), CrosshairError> {
    validate(input)?;
    let camera = calibrate_camera(input)?;
    let laser = calibrate_laser(input)?;
    Ok((camera, laser))
}

fn check_finite(field: &'static str, value: f64) -> Result<(), CrosshairError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(CrosshairError::NotFinite { field })
    }
}

fn check_positive(field: &'static str, value: f64) -> Result<(), CrosshairError> {
    check_finite(field, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(CrosshairError::NotPositive { field, value })
    }
}

/// `value <= limit`, false for NaN: every check below is written so that NaN fails it.
fn at_most(value: f64, limit: f64) -> bool {
    value <= limit
}

/// `value >= limit`, false for NaN.
fn at_least(value: f64, limit: f64) -> bool {
    value >= limit
}

/// `value > limit`, false for NaN.
fn above(value: f64, limit: f64) -> bool {
    value > limit
}

/// Angle between two vectors in radians, in [0, π]; accurate for small and large angles.
fn angle_between3(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.cross(b).norm().atan2(a.dot(b))
}

fn angle_between2(a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    (a.x * b.y - a.y * b.x).abs().atan2(a.dot(b))
}

fn px(p: [f64; 2]) -> Vector2<f64> {
    Vector2::new(p[0], p[1])
}

/// |a − b| / mean(|a|, |b|), or infinity when that mean is zero.
fn relative_mismatch(a: f64, b: f64) -> f64 {
    let mean = 0.5 * (a.abs() + b.abs());
    if mean > 0.0 {
        (a - b).abs() / mean
    } else {
        f64::INFINITY
    }
}

fn validate(input: &CrosshairInput) -> Result<(), CrosshairError> {
    let points = [
        ("centre point", input.centre_px),
        ("top point", input.top_px),
        ("bottom point", input.bottom_px),
        ("left point", input.left_px),
        ("right point", input.right_px),
        ("principal point", input.principal_px),
    ];
    for (name, p) in points {
        check_finite(name, p[0])?;
        check_finite(name, p[1])?;
    }
    let arm_names = [
        "arm length l1 (top)",
        "arm length l2 (bottom)",
        "arm length l3 (left)",
        "arm length l4 (right)",
    ];
    for (name, l) in arm_names.into_iter().zip(input.l_mm) {
        check_positive(name, l)?;
    }
    check_positive(
        "image distance x' (lens to sensor)",
        input.image_distance_mm,
    )?;
    check_positive("pixel size", input.pixel_mm)?;
    check_finite("fan angle", input.fan_deg)?;
    if !(input.fan_deg > 0.0 && input.fan_deg < 180.0) {
        return Err(CrosshairError::FanAngleOutOfRange {
            fan_deg: input.fan_deg,
        });
    }

    let c = px(input.centre_px);
    let top = px(input.top_px) - c;
    let bottom = px(input.bottom_px) - c;
    let left = px(input.left_px) - c;
    let right = px(input.right_px) - c;
    for (point, d) in [
        ("top", &top),
        ("bottom", &bottom),
        ("left", &left),
        ("right", &right),
    ] {
        let length_px = d.norm();
        if !at_least(length_px, MIN_ARM_PX) {
            return Err(CrosshairError::ArmTooShortInImage { point, length_px });
        }
    }
    // top − centre and centre − bottom must point the same way (a straight line through the centre).
    for (line, a, b) in [
        ("top-centre-bottom", &top, &bottom),
        ("left-centre-right", &right, &left),
    ] {
        let bend_deg = angle_between2(a, &(-b)).to_degrees();
        if !at_most(bend_deg, MAX_SKEW_DEG) {
            return Err(CrosshairError::NotStraight { line, bend_deg });
        }
    }
    let angle_deg = angle_between2(&(top - bottom), &(right - left)).to_degrees();
    if !at_most((angle_deg - 90.0).abs(), MAX_SKEW_DEG) {
        return Err(CrosshairError::NotPerpendicular { angle_deg });
    }
    Ok(())
}

fn calibrate_camera(input: &CrosshairInput) -> Result<CameraGeometry, CrosshairError> {
    let [l1, l2, l3, l4] = input.l_mm;
    let xp = input.image_distance_mm;
    let principal = px(input.principal_px);
    // eq. 1: image point in mm on the sensor, relative to the principal point. The paper's sign flips
    // only mirror the image and do not change any length or angle used below.
    let sensor = |p: [f64; 2]| (px(p) - principal) * input.pixel_mm;
    let (qc, qt, qb, ql, qr) = (
        sensor(input.centre_px),
        sensor(input.top_px),
        sensor(input.bottom_px),
        sensor(input.left_px),
        sensor(input.right_px),
    );
    let ray = |q: &Vector2<f64>| Vector3::new(q.x, q.y, xp);
    let (rc, rt, rb) = (ray(&qc), ray(&qt), ray(&qb));
    let rc_len = rc.norm();
    let l_left = (ql - qc).norm();
    let l_right = (qr - qc).norm();

    // eq. 2 (generalised: rc instead of x′, both across arms).
    let from_left_mm = l3 * rc_len / l_left;
    let from_right_mm = l4 * rc_len / l_right;
    if !at_most(
        relative_mismatch(from_left_mm, from_right_mm),
        MAX_RELATIVE_MISMATCH,
    ) {
        return Err(CrosshairError::CameraRangeMismatch {
            from_left_mm,
            from_right_mm,
        });
    }
    let x = (l3 + l4) * rc_len / (l_left + l_right);

    // eqs. 3–4: angle at the lens between the rays to the centre and to the top end.
    let theta = angle_between3(&rc, &rt);
    // eq. 5: law of sines in the triangle lens–centre–top end; θ1 is the angle at the top end.
    let sine = x * theta.sin() / l1;
    if !at_most(sine, 1.0 + 1e-12) {
        return Err(CrosshairError::NoCameraSolution { sine });
    }
    let theta1 = sine.min(1.0).asin();
    let elevation = theta + theta1; // θ3
    if !at_most(elevation, FRAC_PI_2 + 1e-9) {
        return Err(CrosshairError::CameraPastVertical {
            elevation_deg: elevation.to_degrees(),
        });
    }

    // Not in the paper: the bottom arm must agree. In the triangle lens–centre–bottom end the angle
    // at the centre is θ3, so the angle at the lens is atan2(l2 sin θ3, x − l2 cos θ3).
    let measured = angle_between3(&rc, &rb);
    let expected = (l2 * elevation.sin()).atan2(x - l2 * elevation.cos());
    if !at_most(relative_mismatch(measured, expected), MAX_RELATIVE_MISMATCH) {
        return Err(CrosshairError::BottomArmMismatch {
            measured_deg: measured.to_degrees(),
            expected_deg: expected.to_degrees(),
        });
    }

    // Optical-axis tilt: the centre's ray lies in the vertical plane of the axis, offset by
    // atan(v_up / x′) towards the far side (v_up measured along bottom → top in the image).
    let up = qt - qb;
    let up_len = up.norm();
    if !above(up_len, 0.0) {
        return Err(CrosshairError::Numerical {
            quantity: "image up direction",
        });
    }
    let v_up = qc.dot(&up) / up_len;
    let tilt = elevation + v_up.atan2(xp);

    let camera = CameraGeometry {
        distance_mm: x * elevation.cos(),
        height_mm: x * elevation.sin(),
        tilt_deg: tilt.to_degrees(),
    };
    for (quantity, v) in [
        ("camera distance", camera.distance_mm),
        ("camera height", camera.height_mm),
        ("camera tilt", camera.tilt_deg),
    ] {
        if !v.is_finite() {
            return Err(CrosshairError::Numerical { quantity });
        }
    }
    Ok(camera)
}

fn calibrate_laser(input: &CrosshairInput) -> Result<LaserGeometry, CrosshairError> {
    let [l1, l2, l3, l4] = input.l_mm;
    let alpha = (0.5 * input.fan_deg).to_radians();
    if !at_most(relative_mismatch(l3, l4), MAX_RELATIVE_MISMATCH) {
        return Err(CrosshairError::AcrossArmsDiffer {
            l3_mm: l3,
            l4_mm: l4,
        });
    }
    let across = 0.5 * (l3 + l4);
    // The across arms are not distorted by the tilt: across = xl tan α.
    let xl = across / alpha.tan();

    // The longer of l1/l2 is the arm pointing away from the laser. The paper's set-up (laser beyond
    // the cross-hair from the camera) has l2 ≥ l1; otherwise solve the mirror image.
    let laser_far_side = l2 >= l1;
    let (long, short, short_name) = if laser_far_side {
        (l2, l1, "top (l1)")
    } else {
        (l1, l2, "bottom (l2)")
    };
    let no_solution = CrosshairError::NoLaserSolution {
        long_arm_mm: long,
        across_arm_mm: across,
        fan_deg: input.fan_deg,
    };
    // α1 = 90° − α, α2 = 180° − α1 = 90° + α, sin α2 = cos α; α3 = asin(across sin α2 / long).
    let sine = across * alpha.cos() / long;
    if !at_most(sine, 1.0) {
        return Err(no_solution);
    }
    let alpha3 = sine.asin();
    // α4 = 180° − (α2 + α3), α5 = 90° − α4 = α + α3; at most 90° in the mirrored frame.
    let alpha5 = (alpha + alpha3).min(FRAC_PI_2);

    // Not in the paper: the shorter arm must match xl sin α / sin(α5 + α).
    let denom = (alpha5 + alpha).sin();
    if !above(denom, 1e-12) {
        return Err(no_solution);
    }
    let expected = xl * alpha.sin() / denom;
    if !at_most(relative_mismatch(short, expected), MAX_RELATIVE_MISMATCH) {
        return Err(CrosshairError::LaserArmMismatch {
            arm: short_name,
            measured_mm: short,
            expected_mm: expected,
        });
    }

    let tilt = if laser_far_side { alpha5 } else { PI - alpha5 };
    let laser = LaserGeometry {
        distance_mm: xl * tilt.cos(),
        height_mm: xl * tilt.sin(),
        tilt_deg: tilt.to_degrees(),
        range_mm: xl,
    };
    for (quantity, v) in [
        ("laser distance", laser.distance_mm),
        ("laser height", laser.height_mm),
        ("laser range", laser.range_mm),
    ] {
        if !v.is_finite() {
            return Err(CrosshairError::Numerical { quantity });
        }
    }
    Ok(laser)
}

/// Forward model (for tests and synthetic data): the five image points [centre, top, bottom, left,
/// right] in pixels and the true arm lengths [l1, l2, l3, l4] in mm.
///
/// The laser is placed from its `range_mm` and `tilt_deg` (its `distance_mm`/`height_mm` are not
/// read; they are derived from those two), its axis through the origin, the fan of full angle
/// `fan_deg` along and across the tilt plane, and each of the four edge rays is intersected with
/// z = 0. The arm ends are then projected through an ideal pinhole camera at (0, −distance, height)
/// whose optical axis is depressed by `tilt_deg` (no yaw, no roll), onto a sensor `image_distance_mm`
/// behind the lens, upright (far side at the top), u right and v down.
///
/// No checks: an impossible geometry (a fan ray that misses the plane, a point behind the camera,
/// non-positive sizes) gives non-finite or meaningless numbers, never a panic.
pub fn render_points(
    camera: &CameraGeometry,
    laser: &LaserGeometry,
    fan_deg: f64,
    image_distance_mm: f64,
    pixel_mm: f64,
    principal_px: [f64; 2],
) -> ([[f64; 2]; 5], [f64; 4]) {
    let l_mm = laser_arms(laser, fan_deg);
    let points = project_crosshair(camera, l_mm, image_distance_mm, pixel_mm, principal_px);
    (points, l_mm)
}

/// Arm lengths [l1, l2, l3, l4] cast by the laser on z = 0.
fn laser_arms(laser: &LaserGeometry, fan_deg: f64) -> [f64; 4] {
    let alpha = (0.5 * fan_deg).to_radians();
    let tilt = laser.tilt_deg.to_radians();
    let emitter = Vector3::new(0.0, tilt.cos(), tilt.sin()) * laser.range_mm;
    let axis = -emitter / laser.range_mm;
    let hit = |dir: Vector3<f64>| -> Vector3<f64> {
        let t = -emitter.z / dir.z;
        emitter + dir * t
    };
    // Along the tilt plane: rotate the axis about x; across: about the normal of (axis, x).
    let along_a = hit(Rotation3::from_axis_angle(&Vector3::x_axis(), alpha) * axis);
    let along_b = hit(Rotation3::from_axis_angle(&Vector3::x_axis(), -alpha) * axis);
    let across_axis = Unit::new_normalize(axis.cross(&Vector3::x()));
    let across_a = hit(Rotation3::from_axis_angle(&across_axis, alpha) * axis);
    let across_b = hit(Rotation3::from_axis_angle(&across_axis, -alpha) * axis);
    let (top, bottom) = if along_a.y >= along_b.y {
        (along_a, along_b)
    } else {
        (along_b, along_a)
    };
    let (left, right) = if across_a.x <= across_b.x {
        (across_a, across_b)
    } else {
        (across_b, across_a)
    };
    [top.norm(), bottom.norm(), left.norm(), right.norm()]
}

/// Image points [centre, top, bottom, left, right] of a cross-hair with arms `l_mm` centred at the
/// origin, top along +y, right along +x.
fn project_crosshair(
    camera: &CameraGeometry,
    l_mm: [f64; 4],
    image_distance_mm: f64,
    pixel_mm: f64,
    principal_px: [f64; 2],
) -> [[f64; 2]; 5] {
    project_crosshair_yawed(camera, 0.0, l_mm, image_distance_mm, pixel_mm, principal_px)
}

/// As `project_crosshair`, with the camera also turned by `yaw_deg` about the vertical through the
/// lens (outside the paper's model; used to measure what a misaligned camera costs).
fn project_crosshair_yawed(
    camera: &CameraGeometry,
    yaw_deg: f64,
    l_mm: [f64; 4],
    image_distance_mm: f64,
    pixel_mm: f64,
    principal_px: [f64; 2],
) -> [[f64; 2]; 5] {
    let [l1, l2, l3, l4] = l_mm;
    let tau = camera.tilt_deg.to_radians();
    let lens = Vector3::new(0.0, -camera.distance_mm, camera.height_mm);
    let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians());
    let right = yaw * Vector3::new(1.0, 0.0, 0.0);
    let up = yaw * Vector3::new(0.0, tau.sin(), tau.cos());
    let forward = yaw * Vector3::new(0.0, tau.cos(), -tau.sin());
    let world_to_camera =
        Matrix3::from_rows(&[right.transpose(), up.transpose(), forward.transpose()]);
    let project = |p: Vector3<f64>| -> [f64; 2] {
        let c = world_to_camera * (p - lens);
        let scale = image_distance_mm / (c.z * pixel_mm);
        [principal_px[0] + c.x * scale, principal_px[1] - c.y * scale]
    };
    [
        project(Vector3::zeros()),
        project(Vector3::new(0.0, l1, 0.0)),
        project(Vector3::new(0.0, -l2, 0.0)),
        project(Vector3::new(-l3, 0.0, 0.0)),
        project(Vector3::new(l4, 0.0, 0.0)),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER_XP: f64 = 27.42;
    const PAPER_PIXEL: f64 = 0.007;
    const PAPER_PRINCIPAL: [f64; 2] = [764.0, 600.0];
    const PAPER_FAN: f64 = 10.0;

    fn camera_at(range: f64, elevation_deg: f64, tilt_deg: f64) -> CameraGeometry {
        let e = elevation_deg.to_radians();
        CameraGeometry {
            distance_mm: range * e.cos(),
            height_mm: range * e.sin(),
            tilt_deg,
        }
    }

    fn laser_at(range: f64, tilt_deg: f64) -> LaserGeometry {
        let t = tilt_deg.to_radians();
        LaserGeometry {
            distance_mm: range * t.cos(),
            height_mm: range * t.sin(),
            tilt_deg,
            range_mm: range,
        }
    }

    fn input_from(
        points: [[f64; 2]; 5],
        l_mm: [f64; 4],
        fan_deg: f64,
        xp: f64,
        pixel: f64,
        principal: [f64; 2],
    ) -> CrosshairInput {
        CrosshairInput {
            centre_px: points[0],
            top_px: points[1],
            bottom_px: points[2],
            left_px: points[3],
            right_px: points[4],
            l_mm,
            image_distance_mm: xp,
            pixel_mm: pixel,
            principal_px: principal,
            fan_deg,
        }
    }

    struct Setup {
        camera: CameraGeometry,
        laser: LaserGeometry,
        fan: f64,
        xp: f64,
        pixel: f64,
        principal: [f64; 2],
    }

    impl Setup {
        fn paper() -> Self {
            Setup {
                camera: camera_at(74.46, 26.7, 26.7),
                laser: laser_at(50.0, 25.0),
                fan: PAPER_FAN,
                xp: PAPER_XP,
                pixel: PAPER_PIXEL,
                principal: PAPER_PRINCIPAL,
            }
        }

        fn input(&self) -> CrosshairInput {
            let (points, l) = render_points(
                &self.camera,
                &self.laser,
                self.fan,
                self.xp,
                self.pixel,
                self.principal,
            );
            input_from(points, l, self.fan, self.xp, self.pixel, self.principal)
        }
    }

    fn assert_camera_close(got: &CameraGeometry, want: &CameraGeometry) {
        assert!(
            (got.distance_mm - want.distance_mm).abs() < 0.01,
            "distance {got:?} vs {want:?}"
        );
        assert!(
            (got.height_mm - want.height_mm).abs() < 0.01,
            "height {got:?} vs {want:?}"
        );
        assert!(
            (got.tilt_deg - want.tilt_deg).abs() < 0.01,
            "tilt {got:?} vs {want:?}"
        );
    }

    fn assert_laser_close(got: &LaserGeometry, want: &LaserGeometry) {
        assert!(
            (got.distance_mm - want.distance_mm).abs() < 0.01,
            "distance {got:?} vs {want:?}"
        );
        assert!(
            (got.height_mm - want.height_mm).abs() < 0.01,
            "height {got:?} vs {want:?}"
        );
        assert!(
            (got.tilt_deg - want.tilt_deg).abs() < 0.01,
            "tilt {got:?} vs {want:?}"
        );
        assert!(
            (got.range_mm - want.range_mm).abs() < 0.01,
            "range {got:?} vs {want:?}"
        );
    }

    fn round_trip(setup: &Setup) -> (CameraGeometry, LaserGeometry) {
        let input = setup.input();
        let (camera, laser) = calibrate(&input).unwrap_or_else(|e| panic!("{e}; input {input:?}"));
        println!(
            "camera true {:?}\n       got  {:?}\nlaser  true {:?}\n       got  {:?}\narms {:?}\n",
            setup.camera, camera, setup.laser, laser, input.l_mm
        );
        assert_camera_close(&camera, &setup.camera);
        assert_laser_close(&laser, &setup.laser);
        (camera, laser)
    }

    #[test]
    fn paper_geometry_round_trip() {
        let setup = Setup::paper();
        let input = setup.input();
        // The axis passes through the centre, so the centre is imaged at the principal point, the
        // far (top) arm above it, and the laser (on the far side) makes l1 < l2, l3 = l4 = xl tan 5°.
        assert!((input.centre_px[0] - 764.0).abs() < 1e-9);
        assert!((input.centre_px[1] - 600.0).abs() < 1e-9);
        assert!(input.top_px[1] < input.centre_px[1]);
        assert!(input.bottom_px[1] > input.centre_px[1]);
        let [l1, l2, l3, l4] = input.l_mm;
        assert!(l1 < l2);
        let across = 50.0 * 5f64.to_radians().tan();
        assert!((l3 - across).abs() < 1e-9 && (l4 - across).abs() < 1e-9);
        println!("paper image points {input:?}");
        let (camera, _) = round_trip(&setup);
        assert!((camera.range_mm() - 74.46).abs() < 0.01);
    }

    #[test]
    fn paper_geometry_with_kai2001_pixel_pitch() {
        // u0 = 5.65 mm and v0 = 4.44 mm in the paper imply 7.4 µm pixels (764 × 7.4 µm, 600 × 7.4 µm).
        let setup = Setup {
            pixel: 0.0074,
            ..Setup::paper()
        };
        round_trip(&setup);
    }

    #[test]
    fn paper_formulas_agree_when_centre_is_on_axis() {
        // With the centre at the principal point the generalised formulas are the paper's eqs. 2–5.
        let input = Setup::paper().input();
        let q = |p: [f64; 2]| {
            Vector2::new(p[0] - PAPER_PRINCIPAL[0], p[1] - PAPER_PRINCIPAL[1]) * PAPER_PIXEL
        };
        let l_right = (q(input.right_px) - q(input.centre_px)).norm();
        let l_top = (q(input.top_px) - q(input.centre_px)).norm();
        let x = input.l_mm[3] * PAPER_XP / l_right; // eq. 2
        let z = (q(input.top_px).norm_squared() + PAPER_XP * PAPER_XP).sqrt(); // eq. 3
        let theta = ((PAPER_XP.powi(2) + z * z - l_top * l_top) / (2.0 * z * PAPER_XP)).acos(); // eq. 4
        let theta1 = (x / input.l_mm[0] * theta.sin()).asin(); // eq. 5
        let theta3 = theta + theta1;
        let (camera, laser) = calibrate(&input).unwrap();
        assert!((x * theta3.sin() - camera.height_mm).abs() < 1e-6);
        assert!((x * theta3.cos() - camera.distance_mm).abs() < 1e-6);
        assert!((theta3.to_degrees() - camera.tilt_deg).abs() < 1e-6);
        // Laser, the paper's α1..α5 chain verbatim.
        let [_, l2, l3, _] = input.l_mm;
        let alpha = 5f64.to_radians();
        let xl = l3 / alpha.tan();
        let a1 = FRAC_PI_2 - alpha;
        let a2 = PI - a1;
        let a3 = (l3 / l2 * a2.sin()).asin();
        let a4 = PI - (a2 + a3);
        let a5 = FRAC_PI_2 - a4;
        assert!((a5.to_degrees() - laser.tilt_deg).abs() < 1e-9);
        assert!((xl - laser.range_mm).abs() < 1e-9);
        assert!((xl * a5.sin() - laser.height_mm).abs() < 1e-9);
        assert!((xl * a5.cos() - laser.distance_mm).abs() < 1e-9);
    }

    #[test]
    fn other_tilts_round_trip() {
        for (range, elevation, laser_range, laser_tilt) in [
            (60.0, 15.0, 40.0, 20.0),
            (90.0, 30.0, 55.0, 35.0),
            (120.0, 45.0, 70.0, 50.0),
            (80.0, 38.0, 45.0, 65.0),
        ] {
            let setup = Setup {
                camera: camera_at(range, elevation, elevation),
                laser: laser_at(laser_range, laser_tilt),
                ..Setup::paper()
            };
            round_trip(&setup);
        }
    }

    #[test]
    fn centre_off_the_principal_point() {
        // Optical axis tilted more / less than the line of sight to the centre.
        for tilt in [22.0, 26.7 + 3.5, 31.0] {
            let setup = Setup {
                camera: camera_at(74.46, 26.7, tilt),
                ..Setup::paper()
            };
            let input = setup.input();
            assert!((input.centre_px[1] - 600.0).abs() > 1.0 || tilt == 26.7);
            round_trip(&setup);
        }
    }

    #[test]
    fn perpendicular_laser_has_equal_arms() {
        let setup = Setup {
            laser: laser_at(50.0, 90.0),
            ..Setup::paper()
        };
        let input = setup.input();
        let want = 50.0 * 5f64.to_radians().tan();
        for l in input.l_mm {
            assert!((l - want).abs() < 1e-9, "{:?}", input.l_mm);
        }
        let (_, laser) = round_trip(&setup);
        assert!(laser.distance_mm.abs() < 0.01);
        // Paper, figure 4(a): xl = l1 / tan(θ/2).
        assert!((laser.range_mm - input.l_mm[0] / 5f64.to_radians().tan()).abs() < 1e-9);
    }

    #[test]
    fn laser_on_the_camera_side_and_wide_fan() {
        let setup = Setup {
            laser: laser_at(50.0, 120.0),
            ..Setup::paper()
        };
        let input = setup.input();
        assert!(input.l_mm[0] > input.l_mm[1]);
        let (_, laser) = round_trip(&setup);
        assert!(laser.distance_mm < 0.0);

        let wide = Setup {
            fan: 60.0,
            laser: laser_at(30.0, 55.0),
            camera: camera_at(150.0, 35.0, 35.0),
            ..Setup::paper()
        };
        round_trip(&wide);
    }

    #[test]
    fn rolled_and_rotated_images_give_the_same_answer() {
        let setup = Setup::paper();
        let input = setup.input();
        for roll_deg in [7.0_f64, 180.0] {
            let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), roll_deg.to_radians());
            let spin = |p: [f64; 2]| {
                let v = rot * Vector3::new(p[0] - 764.0, p[1] - 600.0, 0.0);
                [v.x + 764.0, v.y + 600.0]
            };
            let rolled = CrosshairInput {
                centre_px: spin(input.centre_px),
                top_px: spin(input.top_px),
                bottom_px: spin(input.bottom_px),
                left_px: spin(input.left_px),
                right_px: spin(input.right_px),
                ..input
            };
            let (camera, laser) = calibrate(&rolled).unwrap();
            assert_camera_close(&camera, &setup.camera);
            assert_laser_close(&laser, &setup.laser);
        }
    }

    #[test]
    fn sensitivity_to_point_rounding() {
        // Not a pass/fail accuracy claim: shows what whole-pixel and 0.1 px rounding does.
        let setup = Setup::paper();
        let input = setup.input();
        for step in [1.0, 0.1] {
            let r = |p: [f64; 2]| [(p[0] / step).round() * step, (p[1] / step).round() * step];
            let rounded = CrosshairInput {
                centre_px: r(input.centre_px),
                top_px: r(input.top_px),
                bottom_px: r(input.bottom_px),
                left_px: r(input.left_px),
                right_px: r(input.right_px),
                ..input
            };
            let (camera, laser) = calibrate(&rounded).unwrap();
            println!(
                "rounded to {step} px: camera {camera:?} (range {:.4}), laser {laser:?}",
                camera.range_mm()
            );
            assert!((camera.range_mm() - 74.46).abs() < 0.5);
            assert!((camera.tilt_deg - 26.7).abs() < 0.5);
        }
    }

    #[test]
    fn refuses_non_positive_and_non_finite_numbers() {
        let good = Setup::paper().input();
        let cases: Vec<(CrosshairInput, &str)> = vec![
            (
                CrosshairInput {
                    l_mm: [0.0, good.l_mm[1], good.l_mm[2], good.l_mm[3]],
                    ..good
                },
                "l1",
            ),
            (
                CrosshairInput {
                    l_mm: [good.l_mm[0], good.l_mm[1], -4.0, good.l_mm[3]],
                    ..good
                },
                "l3",
            ),
            (
                CrosshairInput {
                    pixel_mm: 0.0,
                    ..good
                },
                "pixel size",
            ),
            (
                CrosshairInput {
                    pixel_mm: -0.007,
                    ..good
                },
                "pixel size",
            ),
            (
                CrosshairInput {
                    image_distance_mm: 0.0,
                    ..good
                },
                "image distance",
            ),
            (
                CrosshairInput {
                    image_distance_mm: -27.42,
                    ..good
                },
                "image distance",
            ),
        ];
        for (input, needle) in cases {
            let err = calibrate(&input).unwrap_err();
            assert!(matches!(err, CrosshairError::NotPositive { .. }), "{err:?}");
            assert!(err.to_string().contains(needle), "{err}");
            assert!(err.to_string().contains("greater than zero"), "{err}");
        }
        let nan = CrosshairInput {
            top_px: [f64::NAN, 1.0],
            ..good
        };
        assert_eq!(
            calibrate(&nan).unwrap_err(),
            CrosshairError::NotFinite { field: "top point" }
        );
        let inf = CrosshairInput {
            image_distance_mm: f64::INFINITY,
            ..good
        };
        assert!(matches!(
            calibrate(&inf).unwrap_err(),
            CrosshairError::NotFinite { .. }
        ));
    }

    #[test]
    fn refuses_fan_angle_outside_open_interval() {
        let good = Setup::paper().input();
        for fan in [0.0, -10.0, 180.0, 200.0] {
            let err = calibrate(&CrosshairInput {
                fan_deg: fan,
                ..good
            })
            .unwrap_err();
            assert_eq!(err, CrosshairError::FanAngleOutOfRange { fan_deg: fan });
            assert!(err.to_string().contains("between 0 and 180"), "{err}");
        }
        let err = calibrate(&CrosshairInput {
            fan_deg: f64::NAN,
            ..good
        })
        .unwrap_err();
        assert!(matches!(err, CrosshairError::NotFinite { .. }), "{err:?}");
    }

    #[test]
    fn refuses_coincident_and_mislabelled_points() {
        let good = Setup::paper().input();
        let err = calibrate(&CrosshairInput {
            top_px: good.centre_px,
            ..good
        })
        .unwrap_err();
        assert!(
            matches!(err, CrosshairError::ArmTooShortInImage { point: "top", .. }),
            "{err:?}"
        );
        println!("{err}");
        // All five points on one pixel.
        let err = calibrate(&CrosshairInput {
            top_px: good.centre_px,
            bottom_px: good.centre_px,
            left_px: good.centre_px,
            right_px: good.centre_px,
            ..good
        })
        .unwrap_err();
        assert!(matches!(err, CrosshairError::ArmTooShortInImage { .. }));
        // Top and left swapped: the lines are no longer straight.
        let err = calibrate(&CrosshairInput {
            top_px: good.left_px,
            left_px: good.top_px,
            ..good
        })
        .unwrap_err();
        assert!(matches!(err, CrosshairError::NotStraight { .. }), "{err:?}");
        println!("{err}");
        // Top and bottom swapped (pixels and lengths): straight, but the geometry does not fit.
        let err = calibrate(&CrosshairInput {
            top_px: good.bottom_px,
            bottom_px: good.top_px,
            ..good
        })
        .unwrap_err();
        println!("{err}");
        // Left and right pixel points swapped while l3, l4 stay: still consistent (l3 = l4 here).
        assert!(calibrate(&CrosshairInput {
            left_px: good.right_px,
            right_px: good.left_px,
            ..good
        })
        .is_ok());
        // A skewed cross (right point moved up by 20 % of the arm).
        let arm = good.right_px[0] - good.centre_px[0];
        let err = calibrate(&CrosshairInput {
            right_px: [good.right_px[0], good.right_px[1] - 0.2 * arm],
            left_px: [good.left_px[0], good.left_px[1] + 0.2 * arm],
            ..good
        })
        .unwrap_err();
        assert!(
            matches!(err, CrosshairError::NotPerpendicular { .. }),
            "{err:?}"
        );
    }

    #[test]
    fn refuses_geometry_without_solution() {
        let good = Setup::paper().input();
        // Top arm too short for any camera tilt (law-of-sines value > 1).
        let err = calibrate(&CrosshairInput {
            l_mm: [0.3 * good.l_mm[0], good.l_mm[1], good.l_mm[2], good.l_mm[3]],
            ..good
        })
        .unwrap_err();
        assert!(
            matches!(err, CrosshairError::NoCameraSolution { .. }),
            "{err:?}"
        );
        println!("{err}");

        // Bottom arm inconsistent with the top arm.
        let err = calibrate(&CrosshairInput {
            l_mm: [good.l_mm[0], 2.0 * good.l_mm[1], good.l_mm[2], good.l_mm[3]],
            ..good
        })
        .unwrap_err();
        assert!(
            matches!(err, CrosshairError::BottomArmMismatch { .. }),
            "{err:?}"
        );
        println!("{err}");

        // Left arm length inconsistent with the image.
        let err = calibrate(&CrosshairInput {
            l_mm: [good.l_mm[0], good.l_mm[1], 1.5 * good.l_mm[2], good.l_mm[3]],
            ..good
        })
        .unwrap_err();
        assert!(
            matches!(err, CrosshairError::CameraRangeMismatch { .. }),
            "{err:?}"
        );
        println!("{err}");

        // A cross-hair the camera sees consistently but no tilted laser can cast: both along arms
        // much shorter than the across arms.
        let camera = camera_at(74.46, 26.7, 26.7);
        let arms = [2.0, 2.0, 4.0, 4.0];
        let points = project_crosshair(&camera, arms, PAPER_XP, PAPER_PIXEL, PAPER_PRINCIPAL);
        let input = input_from(
            points,
            arms,
            PAPER_FAN,
            PAPER_XP,
            PAPER_PIXEL,
            PAPER_PRINCIPAL,
        );
        let err = calibrate(&input).unwrap_err();
        assert!(
            matches!(err, CrosshairError::NoLaserSolution { .. }),
            "{err:?}"
        );
        println!("{err}");

        // Laser tilted sideways: left and right arms differ.
        let arms = [8.0, 12.0, 4.0, 5.0];
        let points = project_crosshair(&camera, arms, PAPER_XP, PAPER_PIXEL, PAPER_PRINCIPAL);
        let input = input_from(
            points,
            arms,
            PAPER_FAN,
            PAPER_XP,
            PAPER_PIXEL,
            PAPER_PRINCIPAL,
        );
        let err = calibrate(&input).unwrap_err();
        assert!(
            matches!(err, CrosshairError::AcrossArmsDiffer { .. }),
            "{err:?}"
        );
        println!("{err}");

        // Wrong fan angle entered (20° instead of 10°): the arms no longer fit together.
        let err = calibrate(&CrosshairInput {
            fan_deg: 20.0,
            ..good
        })
        .unwrap_err();
        assert!(
            matches!(err, CrosshairError::LaserArmMismatch { .. }),
            "{err:?}"
        );
        println!("{err}");
    }

    /// Uniform draws in [0, 1) from the one seeded generator.
    fn lcg(seed: u64) -> impl FnMut() -> f64 {
        let mut rng = crate::rng::Rng::new(seed);
        move || rng.uniform()
    }

    fn assert_finite(input: &CrosshairInput, camera: &CameraGeometry, laser: &LaserGeometry) {
        for v in [
            camera.distance_mm,
            camera.height_mm,
            camera.tilt_deg,
            laser.distance_mm,
            laser.height_mm,
            laser.tilt_deg,
            laser.range_mm,
        ] {
            assert!(v.is_finite(), "{input:?} -> {camera:?} {laser:?}");
        }
        assert!(camera.height_mm > 0.0 && laser.height_mm > 0.0);
    }

    #[test]
    fn random_inputs_never_panic_or_return_non_finite() {
        let mut next = lcg(0x9E37_79B9_7F4A_7C15);
        let good = Setup::paper().input();
        let mut ok = 0;
        for i in 0..5000 {
            let mut jitter =
                |p: [f64; 2], s: f64| [p[0] + (next() - 0.5) * s, p[1] + (next() - 0.5) * s];
            let scale = [0.0, 2.0, 20.0, 400.0][i % 4];
            let input = CrosshairInput {
                centre_px: jitter(good.centre_px, scale),
                top_px: jitter(good.top_px, scale),
                bottom_px: jitter(good.bottom_px, scale),
                left_px: jitter(good.left_px, scale),
                right_px: jitter(good.right_px, scale),
                l_mm: [
                    good.l_mm[0] * (0.2 + 2.0 * next()),
                    good.l_mm[1] * (0.2 + 2.0 * next()),
                    good.l_mm[2] * (0.8 + 0.4 * next()),
                    good.l_mm[3] * (0.8 + 0.4 * next()),
                ],
                fan_deg: 179.9 * next() + 0.05,
                image_distance_mm: 1.0 + 60.0 * next(),
                ..good
            };
            if let Ok((camera, laser)) = calibrate(&input) {
                ok += 1;
                assert_finite(&input, &camera, &laser);
            }
        }
        println!("{ok} of 5000 wildly perturbed inputs accepted");

        // Extreme magnitudes: still a clean Ok or Err, never a panic or a non-finite result.
        for big in [1e-300, 1e-12, 1e12, 1e300, f64::MAX, f64::MIN_POSITIVE] {
            let scaled = |p: [f64; 2]| [p[0] * big, p[1] * big];
            let cases = [
                CrosshairInput {
                    pixel_mm: big,
                    ..good
                },
                CrosshairInput {
                    image_distance_mm: big,
                    ..good
                },
                CrosshairInput {
                    l_mm: good.l_mm.map(|l| l * big),
                    ..good
                },
                CrosshairInput {
                    fan_deg: big.min(179.0),
                    ..good
                },
                CrosshairInput {
                    centre_px: scaled(good.centre_px),
                    top_px: scaled(good.top_px),
                    bottom_px: scaled(good.bottom_px),
                    left_px: scaled(good.left_px),
                    right_px: scaled(good.right_px),
                    principal_px: scaled(good.principal_px),
                    ..good
                },
            ];
            for input in cases {
                if let Ok((camera, laser)) = calibrate(&input) {
                    assert_finite(&input, &camera, &laser);
                }
            }
        }
    }

    #[test]
    fn random_valid_geometries_round_trip() {
        // Random set-ups inside the model: every one must be recovered; then the same with up to
        // ±0.25 px of noise on each point must give Ok-and-finite or a clean error.
        let mut next = lcg(42);
        let (mut noisy_ok, mut worst_range, mut worst_tilt) = (0, 0.0_f64, 0.0_f64);
        let mut skipped = 0;
        for _ in 0..2000 {
            let fan = 2.0 + 58.0 * next();
            let alpha = 0.5 * fan;
            let elevation = 10.0 + 75.0 * next();
            let setup = Setup {
                camera: camera_at(
                    30.0 + 170.0 * next(),
                    elevation,
                    elevation + 6.0 * (next() - 0.5),
                ),
                laser: laser_at(
                    20.0 + 80.0 * next(),
                    alpha + 3.0 + (174.0 - 2.0 * alpha) * next(),
                ),
                fan,
                ..Setup::paper()
            };
            // Keep set-ups a real camera could image: every arm end within 60° of the optical axis.
            let tau = setup.camera.tilt_deg.to_radians();
            let forward = Vector3::new(0.0, tau.cos(), -tau.sin());
            let lens = Vector3::new(0.0, -setup.camera.distance_mm, setup.camera.height_mm);
            let l = laser_arms(&setup.laser, fan);
            let ends = [
                Vector3::new(0.0, l[0], 0.0),
                Vector3::new(0.0, -l[1], 0.0),
                Vector3::new(-l[2], 0.0, 0.0),
                Vector3::new(l[3], 0.0, 0.0),
            ];
            if ends
                .iter()
                .any(|p| (p - lens).normalize().dot(&forward) < 0.5)
            {
                skipped += 1;
                continue;
            }
            let input = setup.input();
            let (camera, laser) = calibrate(&input).unwrap_or_else(|e| panic!("{e}; {input:?}"));
            assert_camera_close(&camera, &setup.camera);
            assert_laser_close(&laser, &setup.laser);

            let mut jitter =
                |p: [f64; 2]| [p[0] + (next() - 0.5) * 0.5, p[1] + (next() - 0.5) * 0.5];
            let noisy = CrosshairInput {
                centre_px: jitter(input.centre_px),
                top_px: jitter(input.top_px),
                bottom_px: jitter(input.bottom_px),
                left_px: jitter(input.left_px),
                right_px: jitter(input.right_px),
                ..input
            };
            if let Ok((camera, laser)) = calibrate(&noisy) {
                noisy_ok += 1;
                assert_finite(&noisy, &camera, &laser);
                worst_range = worst_range.max((camera.range_mm() - setup.camera.range_mm()).abs());
                worst_tilt = worst_tilt.max((camera.tilt_deg - setup.camera.tilt_deg).abs());
            }
        }
        println!(
            "{skipped} of 2000 skipped (out of view); noisy (±0.25 px): {noisy_ok} accepted; worst camera range error {worst_range:.4} mm, \
             worst tilt error {worst_tilt:.4} deg"
        );
    }

    #[test]
    fn camera_past_vertical_is_refused() {
        // Camera hanging over the top arm's side (elevation 100°): "top" is then nearer the camera.
        let setup = Setup {
            camera: camera_at(74.46, 100.0, 100.0),
            ..Setup::paper()
        };
        let err = calibrate(&setup.input()).unwrap_err();
        println!("{err}");
        assert!(
            matches!(
                err,
                CrosshairError::CameraPastVertical { .. }
                    | CrosshairError::BottomArmMismatch { .. }
            ),
            "{err:?}"
        );
    }

    #[test]
    fn cost_of_camera_yaw() {
        // Outside the model: the camera turned about the vertical. Reported, and either refused or
        // kept to a small error.
        let camera = camera_at(74.46, 26.7, 26.7);
        let l = laser_arms(&laser_at(50.0, 25.0), PAPER_FAN);
        for yaw in [0.5, 1.0, 2.0, 5.0] {
            let points =
                project_crosshair_yawed(&camera, yaw, l, PAPER_XP, PAPER_PIXEL, PAPER_PRINCIPAL);
            let input = input_from(points, l, PAPER_FAN, PAPER_XP, PAPER_PIXEL, PAPER_PRINCIPAL);
            match calibrate(&input) {
                Ok((got, _)) => println!(
                    "yaw {yaw} deg: range {:.4} (true 74.46), tilt {:.4} (true 26.7), centre at {:?}",
                    got.range_mm(),
                    got.tilt_deg,
                    input.centre_px
                ),
                Err(e) => println!("yaw {yaw} deg: refused: {e}"),
            }
        }
    }

    #[test]
    fn error_messages_are_actionable() {
        let errors = [
            CrosshairError::NotFinite {
                field: "pixel size",
            },
            CrosshairError::NotPositive {
                field: "pixel size",
                value: 0.0,
            },
            CrosshairError::FanAngleOutOfRange { fan_deg: 0.0 },
            CrosshairError::ArmTooShortInImage {
                point: "top",
                length_px: 0.0,
            },
            CrosshairError::NotStraight {
                line: "top-centre-bottom",
                bend_deg: 30.0,
            },
            CrosshairError::NotPerpendicular { angle_deg: 60.0 },
            CrosshairError::CameraRangeMismatch {
                from_left_mm: 70.0,
                from_right_mm: 80.0,
            },
            CrosshairError::NoCameraSolution { sine: 1.3 },
            CrosshairError::CameraPastVertical {
                elevation_deg: 95.0,
            },
            CrosshairError::BottomArmMismatch {
                measured_deg: 3.0,
                expected_deg: 4.0,
            },
            CrosshairError::AcrossArmsDiffer {
                l3_mm: 4.0,
                l4_mm: 5.0,
            },
            CrosshairError::NoLaserSolution {
                long_arm_mm: 2.0,
                across_arm_mm: 4.0,
                fan_deg: 10.0,
            },
            CrosshairError::LaserArmMismatch {
                arm: "top (l1)",
                measured_mm: 8.7,
                expected_mm: 6.7,
            },
            CrosshairError::Numerical {
                quantity: "camera tilt",
            },
        ];
        for e in errors {
            let msg = e.to_string();
            println!("{msg}");
            assert!(msg.contains(';'), "no advice in: {msg}");
            let as_error: &dyn std::error::Error = &e;
            assert!(!as_error.to_string().is_empty());
        }
    }
}
