//! Which pixels of a frame are measured: the rows and columns a measurement asks to have decoded
//! (a [`Region`], from what it read of the frames before), what a partial decode holds (a
//! [`DecodedPart`]), and the tally of a measurement's reads ([`Reads`]) that turns into the next
//! frame's region. Never decodes and never measures.

use std::cell::Cell;

/// Rows of a band of the read tally: libjpeg decodes rows in groups of 8 or 16.
const BAND: usize = 8;

/// The rows and columns to decode of the next frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Region {
    /// One flag per image row: true to decode it.
    pub rows: Vec<bool>,
    /// The columns to decode, [x0, x1).
    pub x0: u32,
    /// One past the last column to decode (exclusive).
    pub x1: u32,
}

impl Region {
    /// The share of a `width`-pixel-wide image's pixels the region asks for, 0..1.
    pub fn share(&self, width: u32) -> f64 {
        let rows = self.rows.iter().filter(|&&r| r).count() as f64;
        let cols = self.x1.saturating_sub(self.x0) as f64;
        rows / self.rows.len().max(1) as f64 * cols / width.max(1) as f64
    }

    /// The rectangle `[x, y, width, height]` of an image `height` rows high (clipped to it);
    /// `None` when nothing of it is inside.
    pub fn rect([x, y, w, h]: [i32; 4], height: usize) -> Option<Region> {
        let (y0, y1) = (
            y.max(0) as usize,
            (y.max(0) as usize + h.max(0) as usize).min(height),
        );
        let (x0, x1) = (x.max(0) as u32, (x.max(0) + w.max(0)) as u32);
        if y0 >= y1 || x0 >= x1 {
            return None;
        }
        let mut rows = vec![false; height];
        rows[y0..y1].iter_mut().for_each(|r| *r = true);
        Some(Region { rows, x0, x1 })
    }

    /// What two measurements need together: the rows of both, and the columns from the
    /// leftmost to the rightmost of either (one column range serves every row).
    pub fn union(mut self, other: &Region) -> Region {
        for (r, o) in self.rows.iter_mut().zip(&other.rows) {
            *r |= *o;
        }
        self.x0 = self.x0.min(other.x0);
        self.x1 = self.x1.max(other.x1);
        self
    }
}

/// What a partial decode holds: the rows decoded and one column range for all of them.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedPart {
    /// `prefix[y]`: rows decoded above row y (len = height + 1), for O(1) span checks.
    prefix: Vec<u32>,
    /// First decoded column, px.
    pub x0: usize,
    /// One past the last decoded column, px (exclusive).
    pub x1: usize,
}

impl DecodedPart {
    /// From one flag per row (non-zero: decoded) and the decoded columns [x0, x1).
    pub fn new(decoded: &[u8], x0: usize, x1: usize) -> Self {
        let mut prefix = Vec::with_capacity(decoded.len() + 1);
        let mut n = 0u32;
        prefix.push(0);
        for &d in decoded {
            n += (d != 0) as u32;
            prefix.push(n);
        }
        Self { prefix, x0, x1 }
    }

    /// Whether every pixel of columns x_lo..=x_hi and rows y_lo..=y_hi was decoded.
    #[inline]
    pub fn holds(&self, x_lo: usize, x_hi: usize, y_lo: usize, y_hi: usize) -> bool {
        x_lo >= self.x0
            && x_hi < self.x1
            && y_hi + 1 < self.prefix.len()
            && y_lo <= y_hi
            && (self.prefix[y_hi + 1] - self.prefix[y_lo]) as usize == y_hi + 1 - y_lo
    }

    /// Whether every pixel of the rectangle `[x, y, width, height]` was decoded.
    pub fn holds_rect(&self, [x, y, w, h]: [i32; 4]) -> bool {
        x >= 0
            && y >= 0
            && w > 0
            && h > 0
            && self.holds(
                x as usize,
                (x + w - 1) as usize,
                y as usize,
                (y + h - 1) as usize,
            )
    }

    /// Rows decoded.
    pub fn rows_decoded(&self) -> usize {
        self.prefix.last().copied().unwrap_or(0) as usize
    }

    /// The share of a `width`×`height` image's pixels decoded, 0..1.
    pub fn share(&self, width: usize, height: usize) -> f64 {
        let cols = self.x1.saturating_sub(self.x0) as f64 / width.max(1) as f64;
        self.rows_decoded() as f64 / height.max(1) as f64 * cols
    }

    /// Whether the whole `width`×`height` image was decoded.
    pub fn is_whole(&self, width: usize, height: usize) -> bool {
        self.x0 == 0 && self.x1 >= width && self.rows_decoded() >= height
    }
}

/// The rows one measurement read, in bands of [`BAND`] rows, the span of columns it read, and
/// whether it wanted a pixel a partial decode did not hold. Kept by a tracker and cleared per
/// frame (no allocation per frame); written through `&self` as the image views that read are
/// shared.
#[derive(Debug, Default)]
pub struct Reads {
    bands: Vec<Cell<bool>>,
    /// First and last column read (`usize::MAX`, 0 when none).
    cols: Cell<(usize, usize)>,
    missed: Cell<bool>,
}

impl Clone for Reads {
    fn clone(&self) -> Self {
        Self {
            bands: self.bands.iter().map(|b| Cell::new(b.get())).collect(),
            cols: Cell::new(self.cols.get()),
            missed: Cell::new(self.missed.get()),
        }
    }
}

impl Reads {
    /// An empty tally for an image `height` rows high.
    pub fn new(height: usize) -> Self {
        let r = Self {
            bands: (0..height.div_ceil(BAND))
                .map(|_| Cell::new(false))
                .collect(),
            ..Default::default()
        };
        r.clear();
        r
    }

    /// Forgets every read.
    pub fn clear(&self) {
        for b in &self.bands {
            b.set(false);
        }
        self.cols.set((usize::MAX, 0));
        self.missed.set(false);
    }

    /// Notes a read of columns x_lo..=x_hi, rows y_lo..=y_hi (inside the image).
    #[inline]
    pub fn note(&self, x_lo: usize, x_hi: usize, y_lo: usize, y_hi: usize) {
        for band in (y_lo / BAND)..=(y_hi / BAND).min(self.bands.len().saturating_sub(1)) {
            self.bands[band].set(true);
        }
        let (lo, hi) = self.cols.get();
        self.cols.set((lo.min(x_lo), hi.max(x_hi)));
    }

    /// Notes that a read fell outside what the frame's partial decode holds.
    pub fn miss(&self) {
        self.missed.set(true);
    }

    /// Whether a read fell outside the frame's partial decode (its measurement is not a full
    /// decode's and must be redone on the whole frame).
    pub fn missed(&self) -> bool {
        self.missed.get()
    }

    /// The region the next frames should decode: the bands read with `margin` rows more above
    /// and below each (for what moves between frames), and every column, unless the reads
    /// spanned more than half the rows (a bead nearer vertical than horizontal, whose rows the
    /// row crop cannot save): then the columns read and `margin` more either side. Across a
    /// bead the reads move little from frame to frame; along it they do (how far an edge is
    /// traced changes), so on the real Xiris footage (a horizontal bead) cropping its columns
    /// as well had 22–41 of 150 frames decoded again whole against 9–14 without. `None` when
    /// nothing was read.
    pub fn region(&self, width: usize, height: usize, margin: usize) -> Option<Region> {
        let read = self.bands.iter().filter(|b| b.get()).count();
        if read == 0 {
            return None;
        }
        let (lo, hi) = self.cols.get();
        let (x0, x1) = if read * BAND * 2 > height && lo <= hi {
            (lo.saturating_sub(margin), (hi + 1 + margin).min(width))
        } else {
            (0, width)
        };
        let mut rows = vec![false; height];
        for (i, b) in self.bands.iter().enumerate() {
            if b.get() {
                let lo = (i * BAND).saturating_sub(margin);
                let hi = ((i + 1) * BAND + margin).min(height);
                rows[lo..hi].iter_mut().for_each(|r| *r = true);
            }
        }
        Some(Region {
            rows,
            x0: x0 as u32,
            x1: x1 as u32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_holds_only_decoded_spans() {
        let mut rows = vec![0u8; 40];
        rows[8..24].iter_mut().for_each(|r| *r = 1);
        let c = DecodedPart::new(&rows, 16, 64);
        assert!(c.holds(16, 63, 8, 23));
        assert!(!c.holds(15, 20, 8, 9), "a column left of the decoded ones");
        assert!(!c.holds(20, 64, 8, 9), "a column right of them");
        assert!(!c.holds(20, 30, 7, 9), "a row above");
        assert!(!c.holds(20, 30, 22, 24), "a row below");
        assert!(!c.holds(20, 30, 39, 40), "past the image");
        assert_eq!(c.rows_decoded(), 16);
        assert!((c.share(64, 40) - 0.75 * 0.4).abs() < 1e-12);
        assert!(!c.is_whole(64, 40));
        assert!(DecodedPart::new(&[1; 40], 0, 64).is_whole(64, 40));
    }

    #[test]
    fn a_rectangle_and_a_union_of_regions() {
        let r = Region::rect([10, 5, 20, 10], 40).unwrap();
        let wanted: Vec<usize> = (0..40).filter(|&y| r.rows[y]).collect();
        assert_eq!(wanted, (5..15).collect::<Vec<_>>());
        assert_eq!((r.x0, r.x1), (10, 30));
        assert_eq!(Region::rect([10, 45, 20, 10], 40), None, "below the image");
        assert_eq!(Region::rect([10, 5, 0, 10], 40), None, "empty");
        let mut rows = vec![false; 40];
        rows[30..34].iter_mut().for_each(|r| *r = true);
        let band = Region {
            rows,
            x0: 0,
            x1: 64,
        };
        let u = r.union(&band);
        let wanted: Vec<usize> = (0..40).filter(|&y| u.rows[y]).collect();
        assert_eq!(wanted, (5..15).chain(30..34).collect::<Vec<_>>());
        assert_eq!((u.x0, u.x1), (0, 64));
        assert!((u.share(64) - 14.0 / 40.0).abs() < 1e-12);
        let flags: Vec<u8> = u.rows.iter().map(|&r| r as u8).collect();
        let c = DecodedPart::new(&flags, 0, 64);
        assert!(c.holds_rect([10, 5, 20, 10]));
        assert!(!c.holds_rect([10, 5, 20, 11]), "row 15 was not decoded");
        assert!(!c.holds_rect([60, 5, 5, 2]), "column 64 was not decoded");
        assert!(!c.holds_rect([-1, 5, 5, 2]));
    }

    #[test]
    fn reads_become_a_region_with_a_margin() {
        let r = Reads::new(100);
        assert_eq!(r.region(200, 100, 8), None, "nothing read");
        r.note(50, 60, 20, 21);
        r.note(40, 45, 70, 75);
        let g = r.region(200, 100, 8).unwrap();
        assert_eq!((g.x0, g.x1), (0, 200), "every column of a few rows");
        let wanted: Vec<usize> = (0..100).filter(|&y| g.rows[y]).collect();
        // Bands 2 (16..24) and 8, 9 (64..80), each 8 rows wider on both sides.
        assert_eq!(wanted, (8..32).chain(56..88).collect::<Vec<_>>());
        assert!(!r.missed());
        r.miss();
        assert!(r.missed());
        r.clear();
        assert!(!r.missed());
        assert_eq!(r.region(200, 100, 8), None);
        // Reads down most of the rows (a steep bead): its columns and the margin.
        r.note(90, 120, 0, 60);
        r.note(100, 130, 60, 99);
        let g = r.region(200, 100, 8).unwrap();
        assert_eq!(
            (g.x0, g.x1),
            (82, 139),
            "columns 90..=130 and 8 either side"
        );
        assert!(g.rows.iter().all(|&w| w));
        r.clear();
        r.note(195, 199, 0, 99);
        let g = r.region(200, 100, 8).unwrap();
        assert_eq!((g.x0, g.x1), (187, 200), "clipped at the image");
    }
}
