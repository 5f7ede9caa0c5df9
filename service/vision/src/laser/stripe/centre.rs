//! One line of the stripe finder: its peak, the run around it, the checks that reject it
//! (contrast, saturation, width, a second peak) and its sub-pixel centre by the chosen method.

use super::background::Prepared;
use super::{Lines, Method, StripeOptions, BLOCK};

/// Half maximum (for the FWHM); a second run reaching this fraction of the
/// contrast is "of similar strength" and rejects the line.
const TWO_PEAK_RATIO: f64 = 0.5;
/// A run ends where the profile falls below this fraction of the contrast.
const RUN_END_RATIO: f64 = 0.25;
/// The Gaussian fit uses pixels above this fraction of the contrast.
const GAUSS_FIT_RATIO: f64 = 0.25;
/// Centroid half-window as a multiple of the measured FWHM.
const CENTROID_WINDOW_FWHM: f64 = 1.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Reject {
    NoPeak,
    LowContrast,
    Saturated,
    TooWide,
    TwoPeaks,
}

/// A measured line, in line coordinates.
pub(super) struct Measure {
    pub(super) centre: f64,
    pub(super) peak: u8,
    pub(super) contrast: f64,
    pub(super) width: f64,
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

pub(super) struct LineCtx<'l, 'a> {
    pub(super) lines: &'l Lines<'a>,
    pub(super) line: usize,
    pub(super) n: usize,
    pub(super) bg: f64,
    pub(super) noise: f64,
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

    pub(super) fn analyse(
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
