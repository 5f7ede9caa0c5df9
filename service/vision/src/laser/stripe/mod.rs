//! Owns: laser-stripe centres in one 8-bit grey frame — one sub-pixel centre per column (or row), with per-line rejections and frame warnings.
//! Must not touch: no camera model, no 3-D, no OpenCV, no I/O — pixels in, OpenCV-convention pixel coordinates out.

mod background;
mod centre;
#[cfg(test)]
mod tests;

use background::{prepare_columns, prepare_rows};
use centre::{LineCtx, Reject};

use crate::grey::GreyView;

/// Rows (or columns) per block of the block-maximum table.
pub(super) const BLOCK: usize = 16;
/// Background samples per line.
pub(super) const SAMPLES: usize = 32;

/// How the sub-pixel centre of a line is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Background-subtracted grey-level centroid, symmetric window.
    Centroid,
    /// Log-parabola (Gaussian) fit at the peak.
    #[default]
    Gaussian,
    /// The paper's baseline: midpoint of the longest run `>= threshold`.
    ThresholdMidpoint,
}

/// Options of [`extract`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripeOptions {
    /// Centre estimator.
    pub method: Method,
    /// Minimum peak minus line background, in grey levels.
    pub min_contrast: u8,
    /// Largest half-window (pixels either side of the peak) for the centroid
    /// and the Gaussian fit; the window used adapts to the measured width
    /// (±FWHM for the centroid) and is never larger than this.
    pub half_window: usize,
    /// Grey level from which a pixel counts as saturated.
    pub saturation: u8,
    /// A saturated run longer than this is arc light or a blob: rejected.
    pub max_saturated_run: usize,
    /// A bright run (FWHM) wider than this is not a laser line: rejected.
    pub max_width_px: usize,
    /// Fixed threshold of [`Method::ThresholdMidpoint`].
    pub threshold: u8,
}

impl Default for StripeOptions {
    fn default() -> Self {
        StripeOptions {
            method: Method::Gaussian,
            min_contrast: 25,
            half_window: 10,
            saturation: 250,
            max_saturated_run: 8,
            max_width_px: 20,
            // The paper thresholds at 0.6 of full scale.
            threshold: 153,
        }
    }
}

/// Which way lines are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Along {
    /// The stripe runs across the image: one centre per column.
    Columns,
    /// The stripe runs down the image: one centre per row.
    Rows,
}

/// One stripe centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StripePoint {
    /// Column, pixels (OpenCV: origin at the centre of the top-left pixel).
    pub u: f64,
    /// Row, pixels.
    pub v: f64,
    /// Raw peak grey level.
    pub peak: u8,
    /// Peak minus line background, grey levels.
    pub contrast: f64,
    /// Full width at half maximum across the stripe, pixels.
    pub width_px: f64,
}

/// Lines that gave no point, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rejections {
    /// Nothing above background, a line shorter than 3 pixels, a profile cut
    /// by the image border, or (baseline) no pixel at the threshold.
    pub no_peak: usize,
    /// Peak minus background below `min_contrast`.
    pub low_contrast: usize,
    /// Saturated run longer than `max_saturated_run`.
    pub saturated: usize,
    /// FWHM above `max_width_px`.
    pub too_wide: usize,
    /// A second bright run of similar strength.
    pub two_peaks: usize,
}

impl Rejections {
    /// All rejected lines.
    pub fn total(&self) -> usize {
        self.no_peak + self.low_contrast + self.saturated + self.too_wide + self.two_peaks
    }
}

/// Result of [`extract`].
#[derive(Debug, Clone, PartialEq)]
pub struct StripeResult {
    /// How lines were taken.
    pub along: Along,
    /// Centres, in line order.
    pub points: Vec<StripePoint>,
    /// Rejected lines by reason.
    pub rejected: Rejections,
    /// Frame-level warnings: `("invalid_view" | "no_stripe" | "two_stripes"
    /// | "saturated", detail)`.
    pub warnings: Vec<(&'static str, String)>,
}

/// Decides whether the stripe runs across the image (one centre per column)
/// or down it (one per row): counts the columns and the rows whose maximum
/// reaches halfway between the dimmest and the brightest line maximum; a
/// stripe across lights every column it crosses but only a few rows. Ties,
/// empty and invalid views give [`Along::Columns`].
pub fn orientation(view: &GreyView<'_>) -> Along {
    if view.check().is_err() {
        return Along::Columns;
    }
    let mut col_max = vec![0u8; view.width];
    let mut row_max = vec![0u8; view.height];
    for (y, rm) in row_max.iter_mut().enumerate() {
        let row = view.row(y);
        let mut m = 0u8;
        for (c, &p) in col_max.iter_mut().zip(row) {
            *c = (*c).max(p);
            m = m.max(p);
        }
        *rm = m;
    }
    let all = || col_max.iter().chain(row_max.iter()).copied();
    let lo = all().min().unwrap_or(0) as u16;
    let hi = all().max().unwrap_or(0) as u16;
    if hi <= lo {
        return Along::Columns;
    }
    let mid = (lo + hi).div_ceil(2) as u8;
    let cols = col_max.iter().filter(|&&m| m >= mid).count();
    let rows = row_max.iter().filter(|&&m| m >= mid).count();
    if rows > cols {
        Along::Rows
    } else {
        Along::Columns
    }
}

/// Extracts the stripe centres of one frame. `along: None` decides with
/// [`orientation`]. Never panics; an invalid view gives no points and an
/// `invalid_view` warning.
///
/// # Method
///
/// The sensor looks through a band-pass filter, so the frame holds a dark
/// background, the laser line and, while welding, arc light and spatter.
/// Each *line* (a column when the stripe runs across the image, a row when
/// it runs down it) is reduced to at most one centre:
///
/// 1. **Background** `b`: the median of 32 evenly spaced samples of the line;
///    their inter-quartile range gives a noise estimate.
/// 2. **Peak**: the maximum of the *pair minimum* `min(I[i-1], I[i])`, so a
///    single hot pixel (spark, defect) cannot capture the peak; the brighter
///    pixel of that pair is the peak pixel, widened to its plateau.
/// 3. **Rejections**: contrast `peak - b` below `min_contrast`; a saturated
///    plateau longer than `max_saturated_run` (arc light, blob); a full width
///    at half maximum above `max_width_px`, or a half-maximum edge that never
///    comes (glow); a profile cut by the image border; a second bright run at
///    least half as strong as the first, either inside the run (a valley with
///    prominence) or anywhere else in the line — a double reflection is
///    rejected rather than averaged.
/// 4. **Centre**:
///    * [`Method::Centroid`]: background-subtracted grey-level centroid over a
///      window of ±FWHM (capped by `half_window`), solved for the fixed point
///      where the window is symmetric about its own centroid (fractional edge
///      pixels, secant steps) — this removes the truncation bias of a window
///      centred on the integer peak.
///    * [`Method::Gaussian`]: the log-parabola (Gaussian) fit at the peak,
///      weighted least squares over the contiguous pixels above 25 % of the
///      contrast (within `half_window`). With three samples it *is* the
///      classic three-point formula; wider stripes get more samples, which the
///      three-point formula needs to survive noise. Falls back to the centroid
///      when a neighbour is at/below background or saturated.
///    * [`Method::ThresholdMidpoint`]: the paper's baseline — midpoint of the
///      longest run at or above a fixed threshold (same rejections applied).
///
/// # Speed
///
/// Columns of a row-major image are processed in one streaming pass in row
/// order (per-column maxima of the pair minimum over blocks of 16 rows, and
/// copies of the 32 background sample rows, all plain `u8` vector work); the
/// samples are sorted column-wise by a 32-input Batcher network applied to
/// whole rows, the block maxima turned into prefix/suffix maxima. Each column
/// then needs only a short local look around its peak (the brightest pixel
/// outside the stripe is O(1) from the prefix/suffix tables). No allocation
/// per line; no `unsafe`.
///
/// Coordinates follow OpenCV: the origin is the centre of the top-left
/// pixel, `u` grows to the right, `v` downwards.
pub fn extract(view: &GreyView<'_>, along: Option<Along>, opts: &StripeOptions) -> StripeResult {
    let along = along.unwrap_or_else(|| orientation(view));
    let mut result = StripeResult {
        along,
        points: Vec::new(),
        rejected: Rejections::default(),
        warnings: Vec::new(),
    };
    if let Err(e) = view.check() {
        result.warnings.push(("invalid_view", e.to_string()));
        return result;
    }
    let lines = Lines::new(view, along);
    let prep = match along {
        Along::Columns => prepare_columns(view, opts),
        Along::Rows => prepare_rows(view, opts),
    };
    result.points.reserve(lines.count);
    for line in 0..lines.count {
        let ctx = LineCtx {
            lines: &lines,
            line,
            n: lines.len,
            bg: prep.bg.get(line).copied().unwrap_or(0.0),
            noise: prep.noise.get(line).copied().unwrap_or(0.0),
        };
        let run = prep.runs.get(line).copied().flatten();
        match ctx.analyse(&prep, run, opts) {
            Ok(m) => {
                let (u, v) = match along {
                    Along::Columns => (line as f64, m.centre),
                    Along::Rows => (m.centre, line as f64),
                };
                result.points.push(StripePoint {
                    u,
                    v,
                    peak: m.peak,
                    contrast: m.contrast,
                    width_px: m.width,
                });
            }
            Err(r) => {
                let slot = match r {
                    Reject::NoPeak => &mut result.rejected.no_peak,
                    Reject::LowContrast => &mut result.rejected.low_contrast,
                    Reject::Saturated => &mut result.rejected.saturated,
                    Reject::TooWide => &mut result.rejected.too_wide,
                    Reject::TwoPeaks => &mut result.rejected.two_peaks,
                };
                *slot += 1;
            }
        }
    }
    frame_warnings(&mut result, lines.count);
    result
}

fn frame_warnings(result: &mut StripeResult, count: usize) {
    let what = match result.along {
        Along::Columns => "columns",
        Along::Rows => "rows",
    };
    let n = result.points.len();
    // Fewer than 5 % of the lines gave a point.
    if n.saturating_mul(20) < count {
        result.warnings.push((
            "no_stripe",
            format!("only {n} of {count} {what} gave a stripe centre"),
        ));
    }
    let two = result.rejected.two_peaks;
    if two > 0 && two.saturating_mul(10) >= count {
        result.warnings.push((
            "two_stripes",
            format!(
                "{two} of {count} {what} hold two bright runs (double reflection or two lines)"
            ),
        ));
    }
    let sat = result.rejected.saturated;
    if sat > 0 && sat.saturating_mul(10) >= count {
        result.warnings.push((
            "saturated",
            format!("{sat} of {count} {what} rejected for saturation (arc light?)"),
        ));
    }
}

/// The frame seen as lines of positions.
pub(super) struct Lines<'a> {
    px: &'a [u8],
    /// Number of lines.
    pub(super) count: usize,
    /// Positions per line.
    pub(super) len: usize,
    pos_step: usize,
    line_step: usize,
}

impl<'a> Lines<'a> {
    fn new(view: &GreyView<'a>, along: Along) -> Self {
        match along {
            Along::Columns => Lines {
                px: view.pixels,
                count: view.width,
                len: view.height,
                pos_step: view.stride,
                line_step: 1,
            },
            Along::Rows => Lines {
                px: view.pixels,
                count: view.height,
                len: view.width,
                pos_step: 1,
                line_step: view.stride,
            },
        }
    }

    #[inline]
    pub(super) fn at(&self, line: usize, pos: usize) -> u8 {
        let i = line
            .wrapping_mul(self.line_step)
            .wrapping_add(pos.wrapping_mul(self.pos_step));
        self.px.get(i).copied().unwrap_or(0)
    }
}
