//! Calibration targets and calibration options as a client describes them.
//! Owns their JSON form and the checks a value must pass before any image is looked at.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// What kind of calibration target the images show.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PatternKind {
    Chessboard,
    Circles,
    AsymmetricCircles,
    Charuco,
}

/// A calibration target.
///
/// For `chessboard`, `cols` × `rows` count the inner corners and `square_mm` is the
/// side of one square. For `circles` and `asymmetric_circles`, `cols` × `rows` count
/// the circles as OpenCV's `findCirclesGrid` does and `square_mm` is the centre
/// spacing. For `charuco`, `cols` × `rows` count the squares (as printed ChArUco
/// boards are described), `marker_mm` is the marker side and `dictionary` an OpenCV
/// predefined dictionary such as `DICT_5X5_100`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Pattern {
    pub kind: PatternKind,
    pub cols: u32,
    pub rows: u32,
    pub square_mm: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dictionary: Option<String>,
}

/// The ChArUco dictionaries the service accepts, by their OpenCV names.
pub const CHARUCO_DICTIONARIES: &[&str] = &[
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
];

impl Pattern {
    /// A chessboard of `cols` × `rows` inner corners with squares of `square_mm`.
    pub fn chessboard(cols: u32, rows: u32, square_mm: f64) -> Self {
        Self {
            kind: PatternKind::Chessboard,
            cols,
            rows,
            square_mm,
            marker_mm: None,
            dictionary: None,
        }
    }

    /// Checks the numbers make a target that can exist; the message says what to change.
    pub fn validate(&self) -> Result<(), String> {
        let min = if self.kind == PatternKind::Charuco {
            3
        } else {
            2
        };
        if self.cols < min || self.rows < min {
            return Err(format!(
                "pattern cols and rows must both be at least {min} (got {}×{})",
                self.cols, self.rows
            ));
        }
        if self.cols > 200 || self.rows > 200 {
            return Err(format!(
                "pattern cols and rows must be at most 200 (got {}×{})",
                self.cols, self.rows
            ));
        }
        if !(self.square_mm.is_finite() && self.square_mm > 0.0) {
            return Err(format!(
                "pattern square_mm must be a positive number of millimetres (got {})",
                self.square_mm
            ));
        }
        match self.kind {
            PatternKind::Charuco => {
                let marker = self.marker_mm.ok_or(
                    "a charuco pattern needs marker_mm, the side of one ArUco marker in mm",
                )?;
                if !(marker.is_finite() && marker > 0.0 && marker < self.square_mm) {
                    return Err(format!(
                        "pattern marker_mm must be positive and smaller than square_mm {} (got {marker})",
                        self.square_mm
                    ));
                }
                let dict = self
                    .dictionary
                    .as_deref()
                    .ok_or("a charuco pattern needs dictionary, e.g. \"DICT_5X5_100\"")?;
                if !CHARUCO_DICTIONARIES.contains(&dict) {
                    return Err(format!(
                        "unknown charuco dictionary {dict:?}; use one of {}",
                        CHARUCO_DICTIONARIES.join(", ")
                    ));
                }
            }
            _ => {
                if self.marker_mm.is_some() || self.dictionary.is_some() {
                    return Err(
                        "marker_mm and dictionary belong to charuco patterns only".to_string()
                    );
                }
            }
        }
        Ok(())
    }

    /// How many points one complete view of the pattern yields.
    pub fn point_count(&self) -> usize {
        match self.kind {
            PatternKind::Charuco => ((self.cols - 1) * (self.rows - 1)) as usize,
            _ => (self.cols * self.rows) as usize,
        }
    }
}

/// What to do when the images of one calibration request differ in size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum MixedSizes {
    /// Refuse the request with 422 `image_size_mismatch`, naming the odd images.
    #[default]
    Reject,
    /// Calibrate on the size most images share; report the others as rejected views.
    DropMinority,
}

/// Calibration options. All default to `false` except `reject_outliers`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationOptions {
    /// Square pixels: solve with f_x = f_y (the PAW paper's assumption).
    pub fix_aspect_ratio: bool,
    /// Keep the principal point at the image centre ((w−1)/2, (h−1)/2).
    pub fix_principal_point: bool,
    /// Solve without tangential distortion (p1 = p2 = 0).
    pub zero_tangential: bool,
    /// Solve without k3 (k3 = 0).
    pub fix_k3: bool,
    /// Use OpenCV's rational model (k4, k5, k6 as well).
    pub rational_model: bool,
    /// Drop views whose error is far above the rest and solve again, reporting which.
    pub reject_outliers: bool,
    /// What to do when the images differ in size.
    pub mixed_sizes: MixedSizes,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            fix_aspect_ratio: false,
            fix_principal_point: false,
            zero_tangential: false,
            fix_k3: false,
            rational_model: false,
            reject_outliers: true,
            mixed_sizes: MixedSizes::Reject,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn board() -> Pattern {
        Pattern {
            kind: PatternKind::Chessboard,
            cols: 9,
            rows: 6,
            square_mm: 1.5,
            marker_mm: None,
            dictionary: None,
        }
    }

    #[test]
    fn a_plain_chessboard_is_valid() {
        assert_eq!(board().validate(), Ok(()));
        assert_eq!(board().point_count(), 54);
    }

    #[test]
    fn negative_and_zero_sizes_are_refused_with_the_field_named() {
        let mut p = board();
        p.square_mm = -1.0;
        assert!(p.validate().unwrap_err().contains("square_mm"));
        p.square_mm = f64::NAN;
        assert!(p.validate().is_err());
        let mut p = board();
        p.cols = 1;
        assert!(p.validate().unwrap_err().contains("cols"));
    }

    #[test]
    fn charuco_needs_marker_and_known_dictionary() {
        let mut p = board();
        p.kind = PatternKind::Charuco;
        assert!(p.validate().unwrap_err().contains("marker_mm"));
        p.marker_mm = Some(1.0);
        assert!(p.validate().unwrap_err().contains("dictionary"));
        p.dictionary = Some("DICT_9X9_1".into());
        assert!(p.validate().unwrap_err().contains("unknown"));
        p.dictionary = Some("DICT_5X5_100".into());
        assert_eq!(p.validate(), Ok(()));
        assert_eq!(p.point_count(), 8 * 5);
    }

    #[test]
    fn unknown_fields_and_kinds_do_not_parse() {
        assert!(serde_json::from_str::<Pattern>(
            r#"{"kind":"chessboard","cols":9,"rows":6,"square_mm":1,"sqare":2}"#
        )
        .is_err());
        assert!(serde_json::from_str::<Pattern>(
            r#"{"kind":"hexagons","cols":9,"rows":6,"square_mm":1}"#
        )
        .is_err());
        let o: CalibrationOptions = serde_json::from_str(r#"{"fix_k3":true}"#).unwrap();
        assert!(o.fix_k3 && o.reject_outliers);
    }
}
