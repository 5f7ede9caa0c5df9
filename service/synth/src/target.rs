//! Calibration targets as reflectance over the board plane (mm, grid frame of API.md).
//! Owns what a board looks like; where it sits and how it is imaged is the renderer's business.

use weldvision_api::{Pattern, PatternKind};

/// Reflectance of black print and white paper.
const BLACK: f32 = 0.08;
const WHITE: f32 = 0.92;

/// A planar target: reflectance at a grid-frame point, `None` off the board.
pub trait Target: Sync {
    /// Reflectance at the grid-frame point (`x_mm`, `y_mm`), mm; `None` off the board.
    fn reflectance(&self, x_mm: f64, y_mm: f64) -> Option<f32>;
    /// The board's outline in grid-frame mm: (min x, min y, max x, max y).
    fn extent(&self) -> (f64, f64, f64, f64);
}

/// A chessboard of `cols` × `rows` inner corners whose corner square at the grid origin
/// is black, so the canonical origin of API.md is this grid's origin; one square of white
/// margin all round.
pub struct Chessboard {
    /// Inner corners along grid X.
    pub cols: u32,
    /// Inner corners along grid Y.
    pub rows: u32,
    /// Side of one square, mm.
    pub square_mm: f64,
}

impl Target for Chessboard {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let s = self.square_mm;
        let (x0, y0, x1, y1) = self.extent();
        if x < x0 || y < y0 || x > x1 || y > y1 {
            return None;
        }
        let i = (x / s).floor() as i64 + 1;
        let j = (y / s).floor() as i64 + 1;
        if i < 0 || j < 0 || i > self.cols as i64 || j > self.rows as i64 {
            return Some(WHITE);
        }
        Some(if (i + j) % 2 == 0 { BLACK } else { WHITE })
    }

    fn extent(&self) -> (f64, f64, f64, f64) {
        let s = self.square_mm;
        (
            -2.0 * s,
            -2.0 * s,
            (self.cols + 1) as f64 * s,
            (self.rows + 1) as f64 * s,
        )
    }
}

/// Black dots on white at OpenCV's circle-grid object points.
pub struct CircleGrid {
    /// Dots per row, along grid X.
    pub cols: u32,
    /// Rows of dots, along grid Y.
    pub rows: u32,
    /// Dot spacing, mm: the pitch of a symmetric grid; the row pitch and half the in-row pitch
    /// of an asymmetric one.
    pub spacing_mm: f64,
    /// OpenCV's asymmetric layout: odd rows shifted by one spacing, dots of radius 0.4
    /// spacing instead of 0.3.
    pub asymmetric: bool,
}

impl CircleGrid {
    fn radius(&self) -> f64 {
        self.spacing_mm * if self.asymmetric { 0.4 } else { 0.3 }
    }
    fn width(&self) -> f64 {
        let c = self.cols as f64 - 1.0;
        self.spacing_mm * if self.asymmetric { 2.0 * c + 1.0 } else { c }
    }
}

impl Target for CircleGrid {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let (x0, y0, x1, y1) = self.extent();
        if x < x0 || y < y0 || x > x1 || y > y1 {
            return None;
        }
        let s = self.spacing_mm;
        let r = (y / s).round();
        let shift = if self.asymmetric && (r as i64).rem_euclid(2) == 1 {
            1.0
        } else {
            0.0
        };
        let step = if self.asymmetric { 2.0 } else { 1.0 };
        let c = ((x / s - shift) / step).round();
        let (cx, cy) = ((c * step + shift) * s, r * s);
        let inside_grid = r >= 0.0 && r < self.rows as f64 && c >= 0.0 && c < self.cols as f64;
        let d2 = (x - cx).powi(2) + (y - cy).powi(2);
        Some(if inside_grid && d2 <= self.radius().powi(2) {
            BLACK
        } else {
            WHITE
        })
    }

    fn extent(&self) -> (f64, f64, f64, f64) {
        let m = self.spacing_mm * 1.5;
        let h = self.spacing_mm * (self.rows as f64 - 1.0);
        (-m, -m, self.width() + m, h + m)
    }
}

/// Builds the target a pattern describes (ChArUco comes from the vision layer's drawing).
pub fn for_pattern(p: &Pattern) -> Option<Box<dyn Target>> {
    match p.kind {
        PatternKind::Chessboard => Some(Box::new(Chessboard {
            cols: p.cols,
            rows: p.rows,
            square_mm: p.square_mm,
        })),
        PatternKind::Circles | PatternKind::AsymmetricCircles => Some(Box::new(CircleGrid {
            cols: p.cols,
            rows: p.rows,
            spacing_mm: p.square_mm,
            asymmetric: p.kind == PatternKind::AsymmetricCircles,
        })),
        PatternKind::Charuco => None,
    }
}

/// A texture (grey, row-major) laid over a rectangle of the board plane.
pub struct Texture {
    /// Grey levels, row-major `width × height`: 0 prints black, 255 white.
    pub pixels: Vec<u8>,
    /// Texture width, pixels.
    pub width: usize,
    /// Texture height, pixels.
    pub height: usize,
    /// Grid-frame position of the texture's top-left corner (least X and Y), mm.
    pub origin_mm: (f64, f64),
    /// Size of the texture on the board along grid X and Y, mm.
    pub size_mm: (f64, f64),
    /// White margin around the texture, mm.
    pub margin_mm: f64,
}

impl Target for Texture {
    fn reflectance(&self, x: f64, y: f64) -> Option<f32> {
        let (x0, y0, x1, y1) = self.extent();
        if x < x0 || y < y0 || x > x1 || y > y1 {
            return None;
        }
        let u = (x - self.origin_mm.0) / self.size_mm.0 * self.width as f64;
        let v = (y - self.origin_mm.1) / self.size_mm.1 * self.height as f64;
        if u < 0.0 || v < 0.0 || u >= self.width as f64 || v >= self.height as f64 {
            return Some(WHITE);
        }
        let g = self.pixels[v as usize * self.width + u as usize] as f32 / 255.0;
        Some(BLACK + (WHITE - BLACK) * g)
    }

    fn extent(&self) -> (f64, f64, f64, f64) {
        let m = self.margin_mm;
        (
            self.origin_mm.0 - m,
            self.origin_mm.1 - m,
            self.origin_mm.0 + self.size_mm.0 + m,
            self.origin_mm.1 + self.size_mm.1 + m,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_corner_square_at_the_origin_is_black() {
        let b = Chessboard {
            cols: 9,
            rows: 6,
            square_mm: 10.0,
        };
        assert_eq!(b.reflectance(-5.0, -5.0), Some(BLACK));
        assert_eq!(b.reflectance(5.0, -5.0), Some(WHITE));
        assert_eq!(b.reflectance(5.0, 5.0), Some(BLACK));
        // The far corner square of a 9×6 board is white: the colouring decides the origin.
        assert_eq!(b.reflectance(85.0, 55.0), Some(WHITE));
        assert_eq!(b.reflectance(-15.0, -15.0), Some(WHITE));
        assert_eq!(b.reflectance(-25.0, 0.0), None);
    }

    #[test]
    fn dots_sit_on_opencvs_asymmetric_layout() {
        let g = CircleGrid {
            cols: 4,
            rows: 11,
            spacing_mm: 10.0,
            asymmetric: true,
        };
        assert_eq!(g.reflectance(0.0, 0.0), Some(BLACK));
        assert_eq!(g.reflectance(10.0, 10.0), Some(BLACK));
        assert_eq!(g.reflectance(10.0, 0.0), Some(WHITE));
        assert_eq!(g.reflectance(60.0, 0.0), Some(BLACK));
        assert_eq!(g.reflectance(80.0, 0.0), Some(WHITE));
    }
}
