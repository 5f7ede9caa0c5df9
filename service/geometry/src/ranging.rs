//! Owns the laser triangulation range (laser-ranging paper, section 2.1, eq. 1): reading → mm.
//! Pure arithmetic: no OpenCV, no I/O, no images, no sensor protocol.

// Geometry (paper Fig. 1, the classic triangulation sensor): a laser sits at baseline distance
// `s` from the focal point (centre of projection) of a small imager with focal length `f`; the
// beam leaves at angle β to the baseline. The spot on an object at distance `d` along the beam
// images at offset `X` from the reference point, the place where a ray through the focal point
// parallel to the beam (an object at infinity) would image. Similar triangles give the
// object's perpendicular distance from the baseline, `q = f·s / X`, and along the beam
// `d = q / sin β = s·f / (X·sin β)` (eq. 1).
//
// Notes on the paper's text:
// - The extraction shows eq. 1 as `s / d= f (1) / X sin β`: read as d = s·f / (X·sin β).
// - "is X from there" never says from where; the offset must be measured from the image of a
//   ray parallel to the beam (the infinity point), otherwise eq. 1 does not hold.
// - `q` (the perpendicular distance) is defined in the text but eq. 1 only gives `d`.

use std::fmt;

/// Why a triangulation range cannot be computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RangeError {
    /// An input is NaN or infinite.
    NonFinite {
        /// Which argument, with its symbol in eq. 1, e.g. `baseline_mm (s)`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// An input that must be strictly positive is zero or negative.
    NotPositive {
        /// Which argument, with its symbol in eq. 1, e.g. `image_offset (X)`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// β is outside (0, π) or so close to 0 or π that sin β vanishes: the beam runs along the
    /// baseline and never crosses the imager's view.
    DegenerateAngle {
        /// The beam angle β given, radians.
        beta_rad: f64,
    },
    /// The inputs are valid but the range overflows (an offset X far too small).
    Overflow,
}

impl fmt::Display for RangeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite { name, value } => write!(f, "{name} must be finite, got {value}"),
            Self::NotPositive { name, value } => {
                write!(f, "{name} must be greater than zero, got {value}")
            }
            Self::DegenerateAngle { beta_rad } => write!(
                f,
                "beam angle β = {beta_rad} rad must lie strictly between 0 and π (sin β = 0 \
                 means the beam runs along the baseline)"
            ),
            Self::Overflow => write!(f, "the range overflows: the image offset is too small"),
        }
    }
}

impl std::error::Error for RangeError {}

/// Smallest sin β accepted; below it the range is meaningless.
const MIN_SIN_BETA: f64 = 1e-9;

/// Eq. 1: distance along the laser beam, d = s·f / (X·sin β).
///
/// - `baseline_mm` (s): laser emitter to the imager's focal point, mm. The result is in the
///   same unit.
/// - `focal_length` (f) and `image_offset` (X): in one common unit, both mm on the sensor or
///   both pixels; only their ratio matters. X is measured from the infinity reference point.
/// - `beam_angle_rad` (β): angle between the beam and the baseline, radians, in (0, π).
pub fn triangulation_range(
    baseline_mm: f64,
    focal_length: f64,
    image_offset: f64,
    beam_angle_rad: f64,
) -> Result<f64, RangeError> {
    positive("baseline_mm (s)", baseline_mm)?;
    positive("focal_length (f)", focal_length)?;
    positive("image_offset (X)", image_offset)?;
    finite("beam_angle_rad (β)", beam_angle_rad)?;
    let sin_beta = beam_angle_rad.sin();
    let inside = beam_angle_rad > 0.0 && beam_angle_rad < std::f64::consts::PI;
    if !inside || sin_beta < MIN_SIN_BETA {
        return Err(RangeError::DegenerateAngle {
            beta_rad: beam_angle_rad,
        });
    }
    let d = baseline_mm * focal_length / (image_offset * sin_beta);
    if d.is_finite() {
        Ok(d)
    } else {
        Err(RangeError::Overflow)
    }
}

fn finite(name: &'static str, value: f64) -> Result<(), RangeError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(RangeError::NonFinite { name, value })
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), RangeError> {
    finite(name, value)?;
    if value > 0.0 {
        Ok(())
    } else {
        Err(RangeError::NotPositive { name, value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// Builds the sensor of Fig. 1 explicitly and returns the imager reading X for an object at
    /// distance `d` along the beam. Focal point at the origin, optical axis +y, imager plane at
    /// y = −f (a real pinhole, image inverted), laser at (s, 0) firing towards the axis at angle
    /// β to the baseline (the x axis).
    fn simulated_reading(s: f64, f: f64, beta: f64, d: f64) -> f64 {
        let object = (s - d * beta.cos(), d * beta.sin());
        // Central projection through the origin onto y = −f.
        let image_x = -f * object.0 / object.1;
        // A ray through the origin parallel to the beam, (−cos β, sin β), meets y = −f here.
        let reference_x = f * beta.cos() / beta.sin();
        (image_x - reference_x).abs()
    }

    #[test]
    fn inverts_a_simulated_sensor() {
        // A sensor of the size in the paper's class: 50 mm baseline, 16 mm lens, 80° beam.
        let (s, f, beta) = (50.0, 16.0, 80f64.to_radians());
        for d in [100.0, 300.0, 1000.0, 4321.0] {
            let x = simulated_reading(s, f, beta, d);
            let back = triangulation_range(s, f, x, beta).unwrap();
            assert!((back - d).abs() < 1e-9 * d, "d {d} came back as {back}");
        }
    }

    #[test]
    fn worked_example_by_hand() {
        // s = 40 mm, f = 800 px, X = 64 px, β = 90°: q = 800·40/64 = 500 mm, d = q.
        let d = triangulation_range(40.0, 800.0, 64.0, PI / 2.0).unwrap();
        assert!((d - 500.0).abs() < 1e-12);
        // β = 30°: d = q / sin 30° = 1000 mm.
        let d = triangulation_range(40.0, 800.0, 64.0, PI / 6.0).unwrap();
        assert!((d - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn refuses_bad_inputs() {
        let ok = (50.0, 16.0, 0.5, 1.2);
        let cases = [
            (f64::NAN, ok.1, ok.2, ok.3),
            (ok.0, f64::INFINITY, ok.2, ok.3),
            (ok.0, ok.1, f64::NEG_INFINITY, ok.3),
            (ok.0, ok.1, ok.2, f64::NAN),
            (0.0, ok.1, ok.2, ok.3),
            (-1.0, ok.1, ok.2, ok.3),
            (ok.0, 0.0, ok.2, ok.3),
            (ok.0, ok.1, 0.0, ok.3),
            (ok.0, ok.1, -0.5, ok.3),
            (ok.0, ok.1, ok.2, 0.0),
            (ok.0, ok.1, ok.2, PI),
            (ok.0, ok.1, ok.2, -0.3),
            (ok.0, ok.1, ok.2, 4.0),
        ];
        for (s, f, x, b) in cases {
            let err = triangulation_range(s, f, x, b).unwrap_err();
            assert!(!err.to_string().is_empty());
        }
        assert!(matches!(
            triangulation_range(50.0, 16.0, 0.5, 0.0),
            Err(RangeError::DegenerateAngle { .. })
        ));
        assert!(matches!(
            triangulation_range(0.0, 16.0, 0.5, 1.0),
            Err(RangeError::NotPositive { name, .. }) if name.starts_with("baseline")
        ));
        assert_eq!(
            triangulation_range(1e300, 1e300, 1e-300, 1.0),
            Err(RangeError::Overflow)
        );
    }
}
