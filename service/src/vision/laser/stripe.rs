//! Owns: laser-stripe centres in one 8-bit grey frame — one sub-pixel centre per column (or row), with per-line rejections and frame warnings.
//! Must not touch: no camera model, no 3-D, no OpenCV, no I/O — pixels in, OpenCV-convention pixel coordinates out.

use std::fmt;

/// Rows (or columns) per block of the block-maximum table.
const BLOCK: usize = 16;
/// Background samples per line.
const SAMPLES: usize = 32;
/// Half maximum (for the FWHM); a second run reaching this fraction of the
/// contrast is "of similar strength" and rejects the line.
const TWO_PEAK_RATIO: f64 = 0.5;
/// A run ends where the profile falls below this fraction of the contrast.
const RUN_END_RATIO: f64 = 0.25;
/// The Gaussian fit uses pixels above this fraction of the contrast.
const GAUSS_FIT_RATIO: f64 = 0.25;
/// Centroid half-window as a multiple of the measured FWHM.
const CENTROID_WINDOW_FWHM: f64 = 1.0;
/// Interquartile range of a normal distribution in sigmas.
const IQR_TO_SIGMA: f64 = 1.349;

/// A borrowed 8-bit grey image, row-major: pixel `(x, y)` is
/// `pixels[y * stride + x]`.
#[derive(Debug, Clone, Copy)]
pub struct GreyView<'a> {
    /// Pixels per row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Bytes from the start of one row to the next (`>= width`).
    pub stride: usize,
    /// The pixel buffer; at least `(height - 1) * stride + width` bytes.
    pub pixels: &'a [u8],
}

/// Why a [`GreyView`] is refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewError {
    /// Width or height is zero.
    Empty { width: usize, height: usize },
    /// The stride is shorter than a row.
    StrideTooSmall { stride: usize, width: usize },
    /// The buffer is shorter than the geometry needs.
    BufferTooSmall { needed: usize, len: usize },
    /// The geometry overflows `usize`.
    TooLarge,
}

impl fmt::Display for ViewError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ViewError::Empty { width, height } => {
                write!(f, "empty grey view ({width}x{height})")
            }
            ViewError::StrideTooSmall { stride, width } => {
                write!(f, "stride {stride} is shorter than the width {width}")
            }
            ViewError::BufferTooSmall { needed, len } => {
                write!(f, "pixel buffer holds {len} bytes, the view needs {needed}")
            }
            ViewError::TooLarge => write!(f, "view geometry overflows"),
        }
    }
}

impl std::error::Error for ViewError {}

impl<'a> GreyView<'a> {
    /// A checked view: refuses zero sizes, a stride shorter than the width
    /// and a buffer too short for the geometry.
    pub fn new(
        width: usize,
        height: usize,
        stride: usize,
        pixels: &'a [u8],
    ) -> Result<Self, ViewError> {
        let view = GreyView {
            width,
            height,
            stride,
            pixels,
        };
        view.check()?;
        Ok(view)
    }

    /// Checks the geometry (the fields are public, so a view may have been
    /// built without [`GreyView::new`]).
    pub fn check(&self) -> Result<(), ViewError> {
        if self.width == 0 || self.height == 0 {
            return Err(ViewError::Empty {
                width: self.width,
                height: self.height,
            });
        }
        if self.stride < self.width {
            return Err(ViewError::StrideTooSmall {
                stride: self.stride,
                width: self.width,
            });
        }
        let needed = (self.height - 1)
            .checked_mul(self.stride)
            .and_then(|n| n.checked_add(self.width))
            .ok_or(ViewError::TooLarge)?;
        if needed > self.pixels.len() {
            return Err(ViewError::BufferTooSmall {
                needed,
                len: self.pixels.len(),
            });
        }
        Ok(())
    }

    /// Row `y` (empty when out of range).
    fn row(&self, y: usize) -> &'a [u8] {
        let start = y.wrapping_mul(self.stride);
        self.pixels
            .get(start..start.wrapping_add(self.width))
            .unwrap_or(&[])
    }
}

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
struct Lines<'a> {
    px: &'a [u8],
    /// Number of lines.
    count: usize,
    /// Positions per line.
    len: usize,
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
    fn at(&self, line: usize, pos: usize) -> u8 {
        let i = line
            .wrapping_mul(self.line_step)
            .wrapping_add(pos.wrapping_mul(self.pos_step));
        self.px.get(i).copied().unwrap_or(0)
    }
}

/// Per-frame tables computed before the per-line analysis.
struct Prepared {
    /// Running maximum over blocks `0..=b` of the block maxima of the pair
    /// minimum: `pre[b * count + line]`; block `b` covers the positions
    /// `b*BLOCK .. (b+1)*BLOCK` (the pair minimum at position 0 is 0).
    pre: Vec<u8>,
    /// Running maximum over blocks `b..`.
    suf: Vec<u8>,
    blocks: usize,
    count: usize,
    bg: Vec<f64>,
    noise: Vec<f64>,
    /// Longest run at/above the threshold (start, len), baseline only.
    runs: Vec<Option<(usize, usize)>>,
    /// `ln(k / 2)` for `k` in `0..=512` (Gaussian only): the background is a
    /// median of integers, so `pixel - background` is a multiple of 0.5.
    ln_half: Vec<f64>,
}

impl Prepared {
    fn new(
        bm: Vec<u8>,
        blocks: usize,
        count: usize,
        stats: (Vec<f64>, Vec<f64>),
        runs: Vec<Option<(usize, usize)>>,
        opts: &StripeOptions,
    ) -> Self {
        // Prefix and suffix maxima over the blocks: contiguous row-of-lines
        // operations, so "brightest outside the stripe" is O(1) per line.
        let mut pre = bm;
        let mut suf = pre.clone();
        for b in 1..blocks {
            let Some((done, rest)) = pre.split_at_mut_checked(b * count) else {
                continue;
            };
            let (Some(prev), Some(cur)) = (done.get((b - 1) * count..), rest.get_mut(..count))
            else {
                continue;
            };
            for (c, &p) in cur.iter_mut().zip(prev) {
                *c = (*c).max(p);
            }
        }
        for b in (0..blocks.saturating_sub(1)).rev() {
            let Some((head, tail)) = suf.split_at_mut_checked((b + 1) * count) else {
                continue;
            };
            let (Some(cur), Some(next)) = (head.get_mut(b * count..), tail.get(..count)) else {
                continue;
            };
            for (c, &p) in cur.iter_mut().zip(next) {
                *c = (*c).max(p);
            }
        }
        let ln_half = if opts.method == Method::Gaussian {
            (0..=512).map(|k| (k as f64 / 2.0).ln()).collect()
        } else {
            Vec::new()
        };
        Prepared {
            pre,
            suf,
            blocks,
            count,
            bg: stats.0,
            noise: stats.1,
            runs,
            ln_half,
        }
    }

    #[inline]
    fn pre(&self, b: usize, line: usize) -> u8 {
        self.pre.get(b * self.count + line).copied().unwrap_or(0)
    }

    #[inline]
    fn suf(&self, b: usize, line: usize) -> u8 {
        self.suf.get(b * self.count + line).copied().unwrap_or(0)
    }

    #[inline]
    fn ln(&self, d: f64) -> f64 {
        let k2 = d * 2.0;
        if k2 >= 0.5 {
            // k2 >= 0: the cast rounds half up without a libm call.
            let k = (k2 + 0.5) as usize;
            if (k2 - k as f64).abs() < 1e-9 {
                if let Some(&l) = self.ln_half.get(k) {
                    return l;
                }
            }
        }
        d.ln()
    }
}

fn sample_positions(n: usize) -> Vec<usize> {
    if n <= SAMPLES {
        (0..n).collect()
    } else {
        (0..SAMPLES)
            .map(|j| ((2 * j + 1) as u128 * n as u128 / (2 * SAMPLES) as u128) as usize)
            .collect()
    }
}

/// Linear-interpolated percentile of `m` sorted values.
fn percentile(m: usize, q: f64, get: &impl Fn(usize) -> u8) -> f64 {
    if m == 0 {
        return 0.0;
    }
    let pos = q * (m - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(m - 1);
    let t = pos - lo as f64;
    get(lo) as f64 * (1.0 - t) + get(hi) as f64 * t
}

/// (background, noise sigma) from `m` sorted samples.
fn line_stats(m: usize, get: impl Fn(usize) -> u8) -> (f64, f64) {
    let med = percentile(m, 0.5, &get);
    let iqr = percentile(m, 0.75, &get) - percentile(m, 0.25, &get);
    (med, iqr / IQR_TO_SIGMA)
}

/// Comparators of Batcher's odd–even merge sort for `n` (a power of two).
fn batcher_pairs(n: usize) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    let mut p = 1;
    while p < n {
        let mut k = p;
        while k >= 1 {
            let mut j = k % p;
            while j + k < n {
                for i in 0..k.min(n - j - k) {
                    if (i + j) / (2 * p) == (i + j + k) / (2 * p) {
                        pairs.push((i + j, i + j + k));
                    }
                }
                j += 2 * k;
            }
            k /= 2;
        }
        p *= 2;
    }
    pairs
}

/// Sorts, element-wise, `m` rows of `w` bytes laid out one after the other:
/// afterwards `buf[k * w + c]` is the k-th smallest of column `c`.
fn sort_rows_elementwise(buf: &mut [u8], w: usize, m: usize) {
    if m == SAMPLES {
        for (i, j) in batcher_pairs(SAMPLES) {
            let Some((a, b)) = buf.split_at_mut_checked(j * w) else {
                continue;
            };
            let (Some(ra), Some(rb)) = (a.get_mut(i * w..i * w + w), b.get_mut(..w)) else {
                continue;
            };
            for (x, y) in ra.iter_mut().zip(rb.iter_mut()) {
                let lo = (*x).min(*y);
                let hi = (*x).max(*y);
                *x = lo;
                *y = hi;
            }
        }
    } else {
        let mut col = Vec::with_capacity(m);
        for c in 0..w {
            col.clear();
            col.extend((0..m).map(|k| buf.get(k * w + c).copied().unwrap_or(0)));
            col.sort_unstable();
            for (k, &v) in col.iter().enumerate() {
                if let Some(d) = buf.get_mut(k * w + c) {
                    *d = v;
                }
            }
        }
    }
}

/// One streaming pass over the rows for a stripe across the image.
fn prepare_columns(view: &GreyView<'_>, opts: &StripeOptions) -> Prepared {
    let (w, h) = (view.width, view.height);
    let blocks = h.div_ceil(BLOCK);
    let mut bm = vec![0u8; blocks * w];
    let pos = sample_positions(h);
    let m = pos.len();
    let mut samples = vec![0u8; m * w];
    let mut next = 0usize;
    let mut prev: &[u8] = view.row(0);
    for y in 0..h {
        let row = view.row(y);
        if y > 0 {
            let b = y / BLOCK;
            if let Some(acc) = bm.get_mut(b * w..b * w + w) {
                for ((a, &x), &p) in acc.iter_mut().zip(row).zip(prev) {
                    *a = (*a).max(x.min(p));
                }
            }
        }
        if pos.get(next) == Some(&y) {
            if let Some(dst) = samples.get_mut(next * w..next * w + w) {
                for (d, &s) in dst.iter_mut().zip(row) {
                    *d = s;
                }
            }
            next += 1;
        }
        prev = row;
    }
    sort_rows_elementwise(&mut samples, w, m);
    let mut bg = Vec::with_capacity(w);
    let mut noise = Vec::with_capacity(w);
    for c in 0..w {
        let (b, s) = line_stats(m, |k| samples.get(k * w + c).copied().unwrap_or(0));
        bg.push(b);
        noise.push(s);
    }
    let runs = if opts.method == Method::ThresholdMidpoint {
        let mut cur_start = vec![0usize; w];
        let mut cur_len = vec![0usize; w];
        let mut best: Vec<Option<(usize, usize)>> = vec![None; w];
        for y in 0..h {
            let row = view.row(y);
            for (((&p, cs), cl), b) in row
                .iter()
                .zip(cur_start.iter_mut())
                .zip(cur_len.iter_mut())
                .zip(best.iter_mut())
            {
                if p >= opts.threshold {
                    if *cl == 0 {
                        *cs = y;
                    }
                    *cl += 1;
                    if b.is_none_or(|(_, l)| *cl > l) {
                        *b = Some((*cs, *cl));
                    }
                } else {
                    *cl = 0;
                }
            }
        }
        best
    } else {
        Vec::new()
    };
    Prepared::new(bm, blocks, w, (bg, noise), runs, opts)
}

/// The same tables for a stripe down the image (rows are contiguous).
fn prepare_rows(view: &GreyView<'_>, opts: &StripeOptions) -> Prepared {
    let (w, h) = (view.width, view.height);
    let blocks = w.div_ceil(BLOCK);
    let mut bm = vec![0u8; blocks * h];
    let pos = sample_positions(w);
    let m = pos.len();
    let mut bg = Vec::with_capacity(h);
    let mut noise = Vec::with_capacity(h);
    let mut runs = Vec::new();
    // Sample-major, like the column case: samples[k * h + row].
    let mut samples = vec![0u8; m * h];
    let mut pm = vec![0u8; w];
    for y in 0..h {
        let row = view.row(y);
        // Pair minimum along the row (position 0 holds 0), then its block maxima.
        if let (Some(dst), Some(next)) = (pm.get_mut(1..), row.get(1..)) {
            for ((d, &a), &b) in dst.iter_mut().zip(row).zip(next) {
                *d = a.min(b);
            }
        }
        let mut chunks = pm.chunks_exact(BLOCK);
        for (b, chunk) in chunks.by_ref().enumerate() {
            let mx = <&[u8; BLOCK]>::try_from(chunk)
                .map(|a| a.iter().copied().fold(0u8, u8::max))
                .unwrap_or(0);
            if let Some(d) = bm.get_mut(b * h + y) {
                *d = mx;
            }
        }
        let rest = chunks.remainder();
        if !rest.is_empty() {
            let mx = rest.iter().copied().fold(0u8, u8::max);
            if let Some(d) = bm.get_mut((blocks - 1) * h + y) {
                *d = mx;
            }
        }
        for (k, &p) in pos.iter().enumerate() {
            if let Some(d) = samples.get_mut(k * h + y) {
                *d = row.get(p).copied().unwrap_or(0);
            }
        }
        if opts.method == Method::ThresholdMidpoint {
            let mut best: Option<(usize, usize)> = None;
            let mut start = 0;
            let mut len = 0;
            for (x, &p) in row.iter().enumerate() {
                if p >= opts.threshold {
                    if len == 0 {
                        start = x;
                    }
                    len += 1;
                    if best.is_none_or(|(_, l)| len > l) {
                        best = Some((start, len));
                    }
                } else {
                    len = 0;
                }
            }
            runs.push(best);
        }
    }
    sort_rows_elementwise(&mut samples, h, m);
    for y in 0..h {
        let (b, s) = line_stats(m, |k| samples.get(k * h + y).copied().unwrap_or(0));
        bg.push(b);
        noise.push(s);
    }
    Prepared::new(bm, blocks, h, (bg, noise), runs, opts)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reject {
    NoPeak,
    LowContrast,
    Saturated,
    TooWide,
    TwoPeaks,
}

/// A measured line, in line coordinates.
struct Measure {
    centre: f64,
    peak: u8,
    contrast: f64,
    width: f64,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum Dir {
    Back,
    Fwd,
}

/// The outcome of walking down one flank of the peak.
struct Walk {
    /// Sub-pixel position where the profile crosses half contrast.
    half_edge: Option<f64>,
    /// Last position still at or above the run-end level.
    last_in: usize,
    /// Stopped at the end of the line.
    border: bool,
    /// Rose again by a clear prominence to half contrast: a second peak.
    double: bool,
}

struct LineCtx<'l, 'a> {
    lines: &'l Lines<'a>,
    line: usize,
    n: usize,
    bg: f64,
    noise: f64,
}

impl LineCtx<'_, '_> {
    #[inline]
    fn at(&self, pos: usize) -> u8 {
        self.lines.at(self.line, pos)
    }

    /// Pair minimum ending at `pos` (0 at position 0).
    #[inline]
    fn pm(&self, pos: usize) -> u8 {
        if pos == 0 || pos >= self.n {
            0
        } else {
            self.at(pos - 1).min(self.at(pos))
        }
    }

    fn step(&self, i: usize, dir: Dir) -> Option<usize> {
        match dir {
            Dir::Back => i.checked_sub(1),
            Dir::Fwd => {
                let j = i.checked_add(1)?;
                (j < self.n).then_some(j)
            }
        }
    }

    fn walk(&self, start: usize, dir: Dir, half: f64, low: f64, prom: f64, limit: usize) -> Walk {
        let mut w = Walk {
            half_edge: None,
            last_in: start,
            border: false,
            double: false,
        };
        let mut prev_i = start;
        let mut prev_v = self.at(start) as f64;
        let mut valley = prev_v;
        for _ in 0..limit {
            let Some(i) = self.step(prev_i, dir) else {
                w.border = true;
                break;
            };
            let v = self.at(i) as f64;
            if w.half_edge.is_none() && v < half {
                let t = if prev_v > v {
                    ((prev_v - half) / (prev_v - v)).clamp(0.0, 1.0)
                } else {
                    0.5
                };
                w.half_edge = Some(match dir {
                    Dir::Back => prev_i as f64 - t,
                    Dir::Fwd => prev_i as f64 + t,
                });
            }
            if v < low {
                break;
            }
            valley = valley.min(v);
            if v >= half && v - valley >= prom {
                w.double = true;
                break;
            }
            prev_i = i;
            prev_v = v;
            w.last_in = i;
        }
        w
    }

    /// Brightest pair minimum outside the positions `[lo, hi]` (whose pixels
    /// belong to the stripe): prefix/suffix block maxima for the blocks wholly
    /// outside, pixel by pixel in the one or two blocks that hold the run.
    fn max_outside(&self, prep: &Prepared, lo: usize, hi: usize) -> u8 {
        if prep.blocks == 0 {
            return 0;
        }
        // pm(p) touches pixels p-1 and p: it overlaps [lo, hi] for p in [lo, hi+1].
        let (ex_lo, ex_hi) = (lo, hi.saturating_add(1));
        let bl = (ex_lo / BLOCK).min(prep.blocks - 1);
        let bh = (ex_hi / BLOCK).min(prep.blocks - 1);
        let mut best = 0u8;
        if bl > 0 {
            best = best.max(prep.pre(bl - 1, self.line));
        }
        if bh + 1 < prep.blocks {
            best = best.max(prep.suf(bh + 1, self.line));
        }
        for p in bl * BLOCK..ex_lo.min(self.n) {
            best = best.max(self.pm(p));
        }
        let end = ((bh + 1) * BLOCK).min(self.n);
        for p in ex_hi.saturating_add(1)..end {
            best = best.max(self.pm(p));
        }
        best
    }

    fn analyse(
        &self,
        prep: &Prepared,
        run: Option<(usize, usize)>,
        opts: &StripeOptions,
    ) -> Result<Measure, Reject> {
        let n = self.n;
        if n < 3 {
            return Err(Reject::NoPeak);
        }
        // Peak: first maximum of the pair minimum; its block is the first
        // where the (monotone) prefix maximum reaches the total.
        let best = prep.pre(prep.blocks.saturating_sub(1), self.line);
        let (mut lo, mut hi) = (0usize, prep.blocks.saturating_sub(1));
        while lo < hi {
            let mid = lo + (hi - lo) / 2;
            if prep.pre(mid, self.line) >= best {
                hi = mid;
            } else {
                lo = mid + 1;
            }
        }
        let best_b = lo;
        if best == 0 {
            return Err(Reject::NoPeak);
        }
        let start = (best_b * BLOCK).max(1);
        let end = ((best_b + 1) * BLOCK).min(n);
        let r = (start..end).find(|&p| self.pm(p) == best).unwrap_or(start);
        let (a, b) = (self.at(r - 1), self.at(r));
        let (p, vp) = if b > a { (r, b) } else { (r - 1, a) };
        let bg = self.bg;
        let contrast = vp as f64 - bg;
        if contrast <= 0.0 {
            return Err(Reject::NoPeak);
        }
        if contrast < opts.min_contrast as f64 {
            return Err(Reject::LowContrast);
        }
        // Plateau: the saturated run, or the run of pixels equal to the peak.
        let saturated = vp >= opts.saturation;
        let limit = if saturated {
            opts.max_saturated_run
        } else {
            opts.max_width_px
        }
        .saturating_add(1);
        let on_plateau = |v: u8| {
            if saturated {
                v >= opts.saturation
            } else {
                v == vp
            }
        };
        let mut pl = p;
        let mut pr = p;
        while pr - pl < limit {
            match pl.checked_sub(1) {
                Some(i) if on_plateau(self.at(i)) => pl = i,
                _ => break,
            }
        }
        while pr - pl < limit {
            match self.step(pr, Dir::Fwd) {
                Some(i) if on_plateau(self.at(i)) => pr = i,
                _ => break,
            }
        }
        let plateau = pr - pl + 1;
        if saturated && plateau > opts.max_saturated_run {
            return Err(Reject::Saturated);
        }
        if !saturated && plateau > opts.max_width_px {
            return Err(Reject::TooWide);
        }
        // Flanks.
        let half = bg + contrast * TWO_PEAK_RATIO;
        let low = bg + contrast * RUN_END_RATIO;
        let prom = (contrast * RUN_END_RATIO).max(4.0 * self.noise + 2.0);
        let wl = opts.max_width_px.saturating_add(2);
        let left = self.walk(pl, Dir::Back, half, low, prom, wl);
        let right = self.walk(pr, Dir::Fwd, half, low, prom, wl);
        if left.double || right.double {
            return Err(Reject::TwoPeaks);
        }
        let (le, re) = match (left.half_edge, right.half_edge) {
            (Some(l), Some(r)) => (l, r),
            _ => {
                let cut = (left.half_edge.is_none() && left.border)
                    || (right.half_edge.is_none() && right.border);
                return Err(if cut { Reject::NoPeak } else { Reject::TooWide });
            }
        };
        let fwhm = re - le;
        if fwhm > opts.max_width_px as f64 {
            return Err(Reject::TooWide);
        }
        // Another bright run anywhere else in the line.
        let ex_lo = left.last_in.saturating_sub(1);
        let ex_hi = right.last_in.saturating_add(1);
        if self.max_outside(prep, ex_lo, ex_hi) as f64 >= half {
            return Err(Reject::TwoPeaks);
        }
        let c0 = (pl + pr) as f64 / 2.0;
        let hw = opts.half_window as f64;
        let h = (fwhm * CENTROID_WINDOW_FWHM).min(hw).max(0.5);
        let centre = match opts.method {
            Method::Centroid => self.centroid(c0, h),
            Method::Gaussian => self
                .gaussian(prep, pl, pr, contrast, opts)
                .unwrap_or_else(|| self.centroid(c0, h)),
            Method::ThresholdMidpoint => match run {
                Some((s, l)) if l > 0 => (s as f64) + (l - 1) as f64 / 2.0,
                _ => return Err(Reject::NoPeak),
            },
        };
        Ok(Measure {
            centre,
            peak: vp,
            contrast,
            width: fwhm,
        })
    }

    /// Background-subtracted centroid over `[c - h, c + h]` (fractional edge
    /// pixels) at its fixed point `c = F(c)`, so the window is symmetric
    /// about the result; found by secant steps on `F(c) - c`, which converge
    /// in a few evaluations where plain re-centring contracts slowly.
    /// Falls back to `c0`.
    fn centroid(&self, c0: f64, h: f64) -> f64 {
        if self.n == 0 || h.is_nan() || h <= 0.0 || !c0.is_finite() {
            return c0;
        }
        let last = self.n - 1;
        let n = self.n as f64;
        let reach = h + 1.0;
        // Centroid of the window centred at c.
        let window = |c: f64| -> Option<f64> {
            let hh = h.min(c + 0.5).min(n - 0.5 - c);
            if hh.is_nan() || hh <= 0.0 {
                return None;
            }
            let (a, b) = (c - hh, c + hh);
            // Pixel i covers [i - 0.5, i + 0.5]; a >= -0.5, so the casts floor.
            let ia = ((a + 0.5) as usize).min(last);
            let ib = ((b + 0.5) as usize).min(last);
            let mut s = 0.0;
            let mut sx = 0.0;
            for i in ia..=ib {
                let x = i as f64;
                let wgt = ((x + 0.5).min(b) - (x - 0.5).max(a)).max(0.0);
                let v = wgt * (self.at(i) as f64 - self.bg);
                s += v;
                sx += v * x;
            }
            let next = sx / s;
            (s > 0.0 && next.is_finite() && (next - c0).abs() <= reach).then_some(next)
        };
        const TOL: f64 = 1e-4;
        let Some(f0) = window(c0) else {
            return c0;
        };
        let (mut x0, mut g0) = (c0, f0 - c0);
        let mut x1 = f0;
        for _ in 0..12 {
            let Some(f1) = window(x1) else {
                return c0;
            };
            let g1 = f1 - x1;
            if g1.abs() < TOL {
                return f1;
            }
            let d = g1 - g0;
            let mut x2 = if d.abs() > 1e-12 {
                x1 - g1 * (x1 - x0) / d
            } else {
                f1
            };
            if !x2.is_finite() || (x2 - c0).abs() > reach {
                x2 = f1;
            }
            (x0, g0, x1) = (x1, g1, x2);
        }
        x1
    }

    /// Weighted least-squares log-parabola over the contiguous unsaturated
    /// pixels above `GAUSS_FIT_RATIO` of the contrast (at least the two
    /// neighbours of the plateau); `None` when a neighbour is at/below the
    /// background or saturated, or the fit is degenerate.
    fn gaussian(
        &self,
        prep: &Prepared,
        pl: usize,
        pr: usize,
        contrast: f64,
        opts: &StripeOptions,
    ) -> Option<f64> {
        let sat = opts.saturation;
        let first = pl.checked_sub(1)?;
        let last = self.step(pr, Dir::Fwd)?;
        let (vl, vp, vr) = (self.at(first), self.at(pl), self.at(last));
        if vp >= sat || vl >= sat || vr >= sat {
            return None;
        }
        let bg = self.bg;
        if vl as f64 - bg <= 0.0 || vr as f64 - bg <= 0.0 {
            return None;
        }
        let floor = (contrast * GAUSS_FIT_RATIO).max(1.0);
        let keep = |i: usize| {
            let v = self.at(i);
            v < sat && v as f64 - bg >= floor
        };
        let hw = opts.half_window.max(1);
        let mut lo = first;
        while pl - lo < hw {
            match lo.checked_sub(1) {
                Some(i) if keep(i) => lo = i,
                _ => break,
            }
        }
        let mut hi = last;
        while hi - pr < hw {
            match self.step(hi, Dir::Fwd) {
                Some(i) if keep(i) => hi = i,
                _ => break,
            }
        }
        let origin = (pl + pr) as f64 / 2.0;
        let mut s = [0.0f64; 5];
        let mut t = [0.0f64; 3];
        for i in lo..=hi {
            let d = self.at(i) as f64 - bg;
            if d <= 0.0 {
                continue;
            }
            let x = i as f64 - origin;
            let wgt = d * d;
            let l = prep.ln(d);
            let mut xp = wgt;
            for (k, sk) in s.iter_mut().enumerate() {
                *sk += xp;
                if let Some(tk) = t.get_mut(k) {
                    *tk += xp * l;
                }
                xp *= x;
            }
        }
        let m = [[s[0], s[1], s[2]], [s[1], s[2], s[3]], [s[2], s[3], s[4]]];
        let det = det3(&m);
        if !det.is_finite() || det.abs() <= 1e-12 * (s[0] * s[2] * s[4]).abs() {
            return None;
        }
        let mut mb = m;
        let mut mc = m;
        for k in 0..3 {
            mb[k][1] = t[k];
            mc[k][2] = t[k];
        }
        let b = det3(&mb) / det;
        let c = det3(&mc) / det;
        if c.is_nan() || c >= 0.0 {
            return None;
        }
        let vx = -b / (2.0 * c);
        let (xmin, xmax) = (lo as f64 - origin, hi as f64 - origin);
        if !vx.is_finite() || vx < xmin || vx > xmax {
            return None;
        }
        Some(origin + vx)
    }
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiny deterministic generator (no rand crate).
    struct Lcg(u64);

    impl Lcg {
        fn next_u32(&mut self) -> u32 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 33) as u32
        }
        fn uniform(&mut self) -> f64 {
            self.next_u32() as f64 / 2_147_483_648.0
        }
        /// Approximately N(0, 1): Irwin–Hall with 12 terms.
        fn gauss(&mut self) -> f64 {
            (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
        }
    }

    #[derive(Clone, Copy)]
    struct Profile {
        sigma: f64,
        amp: f64,
        bg: f64,
        noise: f64,
    }

    /// Pixel-integrated Gaussian profile (4 sub-samples per pixel).
    fn profile_value(x: f64, mu: f64, p: &Profile) -> f64 {
        let mut s = 0.0;
        for k in 0..4 {
            let xs = x - 0.375 + 0.25 * k as f64;
            let d = (xs - mu) / p.sigma;
            s += (-0.5 * d * d).exp();
        }
        p.bg + p.amp * s / 4.0
    }

    fn quantise(v: f64) -> u8 {
        v.round().clamp(0.0, 255.0) as u8
    }

    /// A stripe across the image: the centre of column `c` is `centre(c)`.
    fn render_across(
        w: usize,
        h: usize,
        centre: &dyn Fn(f64) -> f64,
        p: Profile,
        seed: u64,
    ) -> (Vec<u8>, Vec<f64>) {
        let mut rng = Lcg(seed);
        let truth: Vec<f64> = (0..w).map(|c| centre(c as f64)).collect();
        let mut px = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let v = profile_value(y as f64, truth[x], &p) + p.noise * rng.gauss();
                px[y * w + x] = quantise(v);
            }
        }
        (px, truth)
    }

    /// A stripe down the image: the centre of row `r` is `centre(r)`.
    fn render_down(
        w: usize,
        h: usize,
        centre: &dyn Fn(f64) -> f64,
        p: Profile,
        seed: u64,
    ) -> (Vec<u8>, Vec<f64>) {
        let mut rng = Lcg(seed);
        let truth: Vec<f64> = (0..h).map(|r| centre(r as f64)).collect();
        let mut px = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let v = profile_value(x as f64, truth[y], &p) + p.noise * rng.gauss();
                px[y * w + x] = quantise(v);
            }
        }
        (px, truth)
    }

    fn opts(method: Method, threshold: u8) -> StripeOptions {
        StripeOptions {
            method,
            threshold,
            ..StripeOptions::default()
        }
    }

    /// (RMS error, points) against the truth, in the line direction.
    fn rms(res: &StripeResult, truth: &[f64]) -> (f64, usize) {
        let mut s = 0.0;
        for p in &res.points {
            let (line, got) = match res.along {
                Along::Columns => (p.u, p.v),
                Along::Rows => (p.v, p.u),
            };
            let e = got - truth[line as usize];
            s += e * e;
        }
        let n = res.points.len();
        ((s / n.max(1) as f64).sqrt(), n)
    }

    struct Scene {
        name: &'static str,
        down: bool,
        profile: Profile,
        centre: fn(f64) -> f64,
    }

    fn slanted(c: f64) -> f64 {
        40.3 + 0.23 * c
    }
    fn curved(c: f64) -> f64 {
        100.0 + 45.0 * (c / 70.0).sin() + 0.0004 * (c - 200.0) * (c - 200.0)
    }
    fn down_line(r: f64) -> f64 {
        150.7 - 0.31 * r + 12.0 * (r / 40.0).cos()
    }

    fn scenes(noise: f64) -> Vec<Scene> {
        let p = |sigma, amp, bg| Profile {
            sigma,
            amp,
            bg,
            noise,
        };
        vec![
            Scene {
                name: "slanted s1.0 a80 b10",
                down: false,
                profile: p(1.0, 80.0, 10.0),
                centre: slanted,
            },
            Scene {
                name: "curved  s2.0 a200 b40",
                down: false,
                profile: p(2.0, 200.0, 40.0),
                centre: curved,
            },
            Scene {
                name: "slanted s3.0 a120 b25",
                down: false,
                profile: p(3.0, 120.0, 25.0),
                centre: slanted,
            },
            Scene {
                name: "curved  s3.0 a80 b40",
                down: false,
                profile: p(3.0, 80.0, 40.0),
                centre: curved,
            },
            Scene {
                name: "curved  s1.3 a200 b10",
                down: false,
                profile: p(1.3, 200.0, 10.0),
                centre: curved,
            },
            Scene {
                name: "down    s1.5 a150 b30",
                down: true,
                profile: p(1.5, 150.0, 30.0),
                centre: down_line,
            },
        ]
    }

    const W: usize = 400;
    const H: usize = 240;

    /// Runs all methods on all scenes; returns per scene (name, [gauss, centroid, baseline]).
    fn accuracy(noise: f64) -> Vec<(&'static str, [f64; 3])> {
        let mut out = Vec::new();
        for (k, s) in scenes(noise).iter().enumerate() {
            let (px, truth) = if s.down {
                render_down(H, W, &s.centre, s.profile, 7 + k as u64)
            } else {
                render_across(W, H, &s.centre, s.profile, 7 + k as u64)
            };
            let (w, h) = if s.down { (H, W) } else { (W, H) };
            let view = GreyView::new(w, h, w, &px).expect("valid view");
            let expect_along = if s.down { Along::Rows } else { Along::Columns };
            assert_eq!(orientation(&view), expect_along, "{}", s.name);
            let thr = quantise(s.profile.bg + s.profile.amp / 2.0);
            let mut errs = [0.0; 3];
            for (i, m) in [
                Method::Gaussian,
                Method::Centroid,
                Method::ThresholdMidpoint,
            ]
            .into_iter()
            .enumerate()
            {
                let res = extract(&view, None, &opts(m, thr));
                assert_eq!(res.along, expect_along);
                let (e, n) = rms(&res, &truth);
                assert!(
                    n * 10 >= truth.len() * 9,
                    "{} {:?}: only {} of {} lines measured: {:?}",
                    s.name,
                    m,
                    n,
                    truth.len(),
                    res.rejected
                );
                assert!(res.warnings.is_empty(), "{}: {:?}", s.name, res.warnings);
                errs[i] = e;
            }
            eprintln!(
                "noise {noise}: {:24} gaussian {:.4}  centroid {:.4}  threshold-midpoint {:.4} px RMS",
                s.name, errs[0], errs[1], errs[2]
            );
            out.push((s.name, errs));
        }
        out
    }

    #[test]
    fn accuracy_noise_free() {
        for (name, [g, c, t]) in accuracy(0.0) {
            assert!(g < 0.05, "{name}: gaussian {g}");
            assert!(c < 0.05, "{name}: centroid {c}");
            assert!(g < t && c < t, "{name}: baseline {t} not beaten ({g}, {c})");
        }
    }

    #[test]
    fn accuracy_with_noise() {
        for (name, [g, c, t]) in accuracy(3.0) {
            assert!(g < 0.15, "{name}: gaussian {g}");
            assert!(c < 0.15, "{name}: centroid {c}");
            assert!(g < t && c < t, "{name}: baseline {t} not beaten ({g}, {c})");
        }
    }

    fn profile(noise: f64) -> Profile {
        Profile {
            sigma: 1.5,
            amp: 150.0,
            bg: 20.0,
            noise,
        }
    }

    #[test]
    fn saturated_blob_is_rejected_not_measured() {
        let (mut px, truth) = render_across(W, H, &slanted, profile(2.0), 3);
        // Arc light: a saturated disc below the stripe, columns 150..230.
        let (cx, cy, r) = (190.0, 170.0, 40.0);
        for y in 0..H {
            for x in 0..W {
                let d = ((x as f64 - cx).powi(2) + (y as f64 - cy).powi(2)).sqrt();
                if d < r {
                    px[y * W + x] = 255;
                }
            }
        }
        let view = GreyView::new(W, H, W, &px).unwrap();
        for m in [Method::Gaussian, Method::Centroid] {
            let res = extract(&view, Some(Along::Columns), &opts(m, 100));
            assert!(res.rejected.saturated >= 70, "{:?}", res.rejected);
            for p in &res.points {
                assert!(
                    !(p.u > cx - r + 2.0 && p.u < cx + r - 2.0),
                    "column {} inside the blob was measured",
                    p.u
                );
                assert!((p.v - truth[p.u as usize]).abs() < 0.5);
            }
            assert!(
                res.warnings.iter().any(|(k, _)| *k == "saturated"),
                "{:?}",
                res.warnings
            );
        }
    }

    #[test]
    fn short_saturated_top_is_measured_by_centroid() {
        // A clipped stripe (peak well above 255) with a 3-pixel plateau.
        let p = Profile {
            sigma: 2.0,
            amp: 400.0,
            bg: 20.0,
            noise: 0.0,
        };
        let (px, truth) = render_across(W, H, &slanted, p, 5);
        let view = GreyView::new(W, H, W, &px).unwrap();
        let res = extract(&view, None, &StripeOptions::default());
        let (e, n) = rms(&res, &truth);
        assert_eq!(n, W, "{:?}", res.rejected);
        assert!(e < 0.05, "clipped stripe RMS {e}");
    }

    #[test]
    fn two_parallel_stripes_are_two_peaks() {
        let mut rng = Lcg(11);
        let p = profile(0.0);
        let px: Vec<u8> = (0..W * H)
            .map(|i| {
                let (x, y) = ((i % W) as f64, (i / W) as f64);
                let a = profile_value(y, slanted(x), &p);
                let b = profile_value(y, slanted(x) + 60.0, &p) - p.bg;
                quantise(a + 0.9 * b + 2.0 * rng.gauss())
            })
            .collect();
        let view = GreyView::new(W, H, W, &px).unwrap();
        let res = extract(&view, None, &StripeOptions::default());
        assert_eq!(res.along, Along::Columns);
        assert!(res.rejected.two_peaks >= W * 9 / 10, "{:?}", res.rejected);
        assert!(res.warnings.iter().any(|(k, _)| *k == "two_stripes"));
    }

    #[test]
    fn close_double_reflection_is_two_peaks() {
        // Two lines 5 px apart: merged at a quarter contrast, valley between.
        let p = profile(0.0);
        let px: Vec<u8> = (0..W * H)
            .map(|i| {
                let (x, y) = ((i % W) as f64, (i / W) as f64);
                let a = profile_value(y, slanted(x), &p);
                let b = profile_value(y, slanted(x) + 5.0, &p) - p.bg;
                quantise(a + 0.8 * b)
            })
            .collect();
        let view = GreyView::new(W, H, W, &px).unwrap();
        let res = extract(&view, Some(Along::Columns), &StripeOptions::default());
        assert!(res.rejected.two_peaks >= W * 9 / 10, "{:?}", res.rejected);
    }

    #[test]
    fn empty_images_warn_no_stripe() {
        let mut rng = Lcg(5);
        let noisy: Vec<u8> = (0..W * H)
            .map(|_| quantise(25.0 + 3.0 * rng.gauss()))
            .collect();
        let black = vec![0u8; W * H];
        let flat = vec![200u8; W * H];
        for px in [&noisy, &black, &flat] {
            let view = GreyView::new(W, H, W, px).unwrap();
            for m in [
                Method::Gaussian,
                Method::Centroid,
                Method::ThresholdMidpoint,
            ] {
                let res = extract(&view, None, &opts(m, 153));
                assert!(res.points.len() * 20 < W, "{:?}", res.rejected);
                assert!(res.warnings.iter().any(|(k, _)| *k == "no_stripe"));
            }
        }
    }

    #[test]
    fn broad_glow_is_too_wide() {
        let p = Profile {
            sigma: 15.0,
            amp: 150.0,
            bg: 20.0,
            noise: 1.0,
        };
        let (px, _) = render_across(W, H, &slanted, p, 9);
        let view = GreyView::new(W, H, W, &px).unwrap();
        let res = extract(&view, Some(Along::Columns), &StripeOptions::default());
        assert!(res.rejected.too_wide >= W * 9 / 10, "{:?}", res.rejected);
    }

    #[test]
    fn single_hot_pixels_do_not_capture_the_peak() {
        let (mut px, truth) = render_across(W, H, &slanted, profile(0.0), 1);
        let mut rng = Lcg(77);
        for x in 0..W {
            let y = (rng.next_u32() as usize) % H;
            if (y as f64 - truth[x]).abs() > 6.0 {
                px[y * W + x] = 255;
            }
        }
        let view = GreyView::new(W, H, W, &px).unwrap();
        let res = extract(&view, None, &StripeOptions::default());
        let (e, n) = rms(&res, &truth);
        assert!(n >= W * 98 / 100, "{:?}", res.rejected);
        assert!(e < 0.05, "{e}");
    }

    #[test]
    fn stride_padding_and_transpose_agree() {
        let (px, _) = render_across(W, H, &curved, profile(3.0), 21);
        let stride = W + 13;
        let mut padded = vec![255u8; stride * (H - 1) + W];
        let mut transposed = vec![0u8; W * H];
        for y in 0..H {
            for x in 0..W {
                padded[y * stride + x] = px[y * W + x];
                transposed[x * H + y] = px[y * W + x];
            }
        }
        for m in [
            Method::Gaussian,
            Method::Centroid,
            Method::ThresholdMidpoint,
        ] {
            let o = opts(m, 100);
            let a = extract(&GreyView::new(W, H, W, &px).unwrap(), None, &o);
            let b = extract(&GreyView::new(W, H, stride, &padded).unwrap(), None, &o);
            let t = extract(&GreyView::new(H, W, H, &transposed).unwrap(), None, &o);
            assert_eq!(a, b);
            assert_eq!(t.along, Along::Rows);
            assert_eq!(a.rejected, t.rejected);
            assert_eq!(a.points.len(), t.points.len());
            for (p, q) in a.points.iter().zip(&t.points) {
                assert_eq!((p.u, p.v, p.peak), (q.v, q.u, q.peak));
                assert_eq!(p.width_px, q.width_px);
            }
        }
    }

    #[test]
    fn invalid_views_are_refused() {
        let px = [0u8; 12];
        assert!(matches!(
            GreyView::new(0, 3, 4, &px),
            Err(ViewError::Empty { .. })
        ));
        assert!(matches!(
            GreyView::new(4, 0, 4, &px),
            Err(ViewError::Empty { .. })
        ));
        assert!(matches!(
            GreyView::new(4, 3, 3, &px),
            Err(ViewError::StrideTooSmall { .. })
        ));
        assert!(matches!(
            GreyView::new(4, 4, 4, &px),
            Err(ViewError::BufferTooSmall {
                needed: 16,
                len: 12
            })
        ));
        assert_eq!(
            GreyView::new(2, 3, usize::MAX, &px).unwrap_err(),
            ViewError::TooLarge
        );
        assert!(GreyView::new(4, 3, 4, &px).is_ok());
        // A short last row is fine.
        assert!(GreyView::new(3, 3, 4, &px).is_ok()); // needs 2*4+3 = 11 <= 12
        let bad = [
            GreyView {
                width: 0,
                height: 0,
                stride: 0,
                pixels: &[],
            },
            GreyView {
                width: 5,
                height: 3,
                stride: 4,
                pixels: &px,
            },
            GreyView {
                width: 4,
                height: 9,
                stride: 4,
                pixels: &px,
            },
            GreyView {
                width: usize::MAX,
                height: usize::MAX,
                stride: usize::MAX,
                pixels: &px,
            },
        ];
        for v in &bad {
            assert_eq!(orientation(v), Along::Columns);
            for along in [None, Some(Along::Columns), Some(Along::Rows)] {
                let res = extract(v, along, &StripeOptions::default());
                assert!(res.points.is_empty());
                assert_eq!(res.warnings.first().map(|w| w.0), Some("invalid_view"));
            }
        }
    }

    #[test]
    fn tiny_and_random_inputs_never_panic() {
        let mut rng = Lcg(99);
        for _ in 0..400 {
            let w = 1 + rng.next_u32() as usize % 40;
            let h = 1 + rng.next_u32() as usize % 40;
            let stride = w + rng.next_u32() as usize % 3;
            let len = stride * (h - 1) + w;
            let px: Vec<u8> = (0..len)
                .map(|_| match rng.next_u32() % 4 {
                    0 => 255,
                    1 => 0,
                    _ => rng.next_u32() as u8,
                })
                .collect();
            let view = GreyView::new(w, h, stride, &px).unwrap();
            let pick = |r: &mut Lcg| match r.next_u32() % 4 {
                0 => 0,
                1 => usize::MAX,
                _ => r.next_u32() as usize % 12,
            };
            for method in [
                Method::Gaussian,
                Method::Centroid,
                Method::ThresholdMidpoint,
            ] {
                let o = StripeOptions {
                    method,
                    min_contrast: rng.next_u32() as u8,
                    half_window: pick(&mut rng),
                    saturation: rng.next_u32() as u8,
                    max_saturated_run: pick(&mut rng),
                    max_width_px: pick(&mut rng),
                    threshold: rng.next_u32() as u8,
                };
                for along in [None, Some(Along::Columns), Some(Along::Rows)] {
                    let res = extract(&view, along, &o);
                    let lines = match res.along {
                        Along::Columns => w,
                        Along::Rows => h,
                    };
                    assert_eq!(res.points.len() + res.rejected.total(), lines);
                    for p in &res.points {
                        assert!(p.u.is_finite() && p.v.is_finite());
                        assert!(p.u >= -0.5 && p.u <= w as f64 - 0.5);
                        assert!(p.v >= -0.5 && p.v <= h as f64 - 0.5);
                    }
                }
            }
        }
    }

    #[test]
    fn sorting_network_sorts() {
        let pairs = batcher_pairs(SAMPLES);
        assert_eq!(pairs.len(), 191);
        let mut rng = Lcg(3);
        let w = 37;
        for _ in 0..50 {
            let mut buf: Vec<u8> = (0..SAMPLES * w).map(|_| rng.next_u32() as u8).collect();
            let mut want: Vec<Vec<u8>> = (0..w)
                .map(|c| (0..SAMPLES).map(|k| buf[k * w + c]).collect())
                .collect();
            want.iter_mut().for_each(|v| v.sort_unstable());
            sort_rows_elementwise(&mut buf, w, SAMPLES);
            for (c, col) in want.iter().enumerate() {
                for (k, &v) in col.iter().enumerate() {
                    assert_eq!(buf[k * w + c], v);
                }
            }
        }
    }
}
