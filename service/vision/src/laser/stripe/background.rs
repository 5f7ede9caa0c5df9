//! The per-frame tables of the stripe finder, made before any line is looked at: each line's
//! background and noise (sampled medians and spreads), block maxima for "the brightest outside
//! the stripe", and the baseline's longest run above the threshold.

use super::{Method, StripeOptions, BLOCK, SAMPLES};
use crate::grey::GreyView;

/// Interquartile range of a normal distribution in sigmas.
const IQR_TO_SIGMA: f64 = 1.349;

/// Per-frame tables computed before the per-line analysis.
pub(super) struct Prepared {
    /// Running maximum over blocks `0..=b` of the block maxima of the pair
    /// minimum: `pre[b * count + line]`; block `b` covers the positions
    /// `b*BLOCK .. (b+1)*BLOCK` (the pair minimum at position 0 is 0).
    pre: Vec<u8>,
    /// Running maximum over blocks `b..`.
    suf: Vec<u8>,
    pub(super) blocks: usize,
    pub(super) count: usize,
    pub(super) bg: Vec<f64>,
    pub(super) noise: Vec<f64>,
    /// Longest run at/above the threshold (start, len), baseline only.
    pub(super) runs: Vec<Option<(usize, usize)>>,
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
    pub(super) fn pre(&self, b: usize, line: usize) -> u8 {
        self.pre.get(b * self.count + line).copied().unwrap_or(0)
    }

    #[inline]
    pub(super) fn suf(&self, b: usize, line: usize) -> u8 {
        self.suf.get(b * self.count + line).copied().unwrap_or(0)
    }

    #[inline]
    pub(super) fn ln(&self, d: f64) -> f64 {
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

pub(super) fn sample_positions(n: usize) -> Vec<usize> {
    if n <= SAMPLES {
        (0..n).collect()
    } else {
        (0..SAMPLES)
            .map(|j| ((2 * j + 1) as u128 * n as u128 / (2 * SAMPLES) as u128) as usize)
            .collect()
    }
}

/// Linear-interpolated percentile of `m` sorted values.
pub(super) fn percentile(m: usize, q: f64, get: &impl Fn(usize) -> u8) -> f64 {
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
pub(super) fn line_stats(m: usize, get: impl Fn(usize) -> u8) -> (f64, f64) {
    let med = percentile(m, 0.5, &get);
    let iqr = percentile(m, 0.75, &get) - percentile(m, 0.25, &get);
    (med, iqr / IQR_TO_SIGMA)
}

/// Comparators of Batcher's odd–even merge sort for `n` (a power of two).
pub(super) fn batcher_pairs(n: usize) -> Vec<(usize, usize)> {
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
pub(super) fn sort_rows_elementwise(buf: &mut [u8], w: usize, m: usize) {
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
pub(super) fn prepare_columns(view: &GreyView<'_>, opts: &StripeOptions) -> Prepared {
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
pub(super) fn prepare_rows(view: &GreyView<'_>, opts: &StripeOptions) -> Prepared {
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
