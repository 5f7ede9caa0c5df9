//! The canonical order of a detected grid (API.md "Coordinate frames"): handedness, then colouring.
//! Owns the re-indexing of corner lists only; detecting corners and reading pixels are the callers'.

use nalgebra::Point2;

/// Corners of a `cols` × `rows` grid, row-major (index = r · cols + c), in pixels.
pub type Grid = Vec<Point2<f64>>;

/// Mirrors the grid along its rows if needed so that grid X × Y points away from the camera,
/// i.e. X and Y appear in the image turned like u (right) and v (down).
pub fn make_right_handed(corners: &mut Grid, cols: usize, rows: usize) {
    if cols < 2 || rows < 2 || corners.len() != cols * rows {
        return;
    }
    let at = |c: usize, r: usize| corners[r * cols + c];
    let dx = at(cols - 1, 0) - at(0, 0) + (at(cols - 1, rows - 1) - at(0, rows - 1));
    let dy = at(0, rows - 1) - at(0, 0) + (at(cols - 1, rows - 1) - at(cols - 1, 0));
    if dx.x * dy.y - dx.y * dy.x < 0.0 {
        for r in 0..rows {
            corners[r * cols..(r + 1) * cols].reverse();
        }
    }
}

/// Turns the grid half a turn: corner (c, r) becomes (cols−1−c, rows−1−r).
pub fn half_turn(corners: &mut Grid) {
    corners.reverse();
}

/// Centre of the square enclosed by corners (c, r), (c+1, r), (c, r+1), (c+1, r+1).
pub fn square_centre(corners: &Grid, cols: usize, c: usize, r: usize) -> Point2<f64> {
    let p = |c: usize, r: usize| corners[r * cols + c].coords;
    Point2::from((p(c, r) + p(c + 1, r) + p(c, r + 1) + p(c + 1, r + 1)) / 4.0)
}

/// Whether the colouring of a chessboard with `cols` × `rows` inner corners fixes the origin:
/// its two ends look different only when cols + rows is odd.
pub fn colouring_decides(cols: usize, rows: usize) -> bool {
    (cols + rows) % 2 == 1
}

/// Puts a right-handed chessboard grid in canonical order: corner 0 next to a black corner
/// square. `brightness` reads the mean grey level around a pixel. Returns whether the order
/// was fixed by the colouring (`false`: ambiguous, the detector's order is kept).
pub fn canonical_chessboard(
    corners: &mut Grid,
    cols: usize,
    rows: usize,
    brightness: impl Fn(Point2<f64>) -> Option<f64>,
) -> bool {
    make_right_handed(corners, cols, rows);
    if !colouring_decides(cols, rows) {
        return false;
    }
    // The square inside corners 0 … (1,1) has the colour of the corner square beyond corner 0;
    // the one inside the far end has the colour of the opposite corner square.
    let near = brightness(square_centre(corners, cols, 0, 0));
    let far = brightness(square_centre(corners, cols, cols - 2, rows - 2));
    match (near, far) {
        (Some(n), Some(f)) => {
            if n > f {
                half_turn(corners);
            }
            true
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3×2 grid as a camera sees it upright: X right, Y down.
    fn upright(cols: usize, rows: usize) -> Grid {
        (0..rows)
            .flat_map(|r| {
                (0..cols).map(move |c| Point2::new(100.0 + 10.0 * c as f64, 50.0 + 10.0 * r as f64))
            })
            .collect()
    }

    #[test]
    fn a_mirrored_order_is_turned_right_handed() {
        let mut g = upright(3, 2);
        for r in 0..2 {
            g[r * 3..(r + 1) * 3].reverse();
        }
        make_right_handed(&mut g, 3, 2);
        assert_eq!(g, upright(3, 2));
    }

    #[test]
    fn the_origin_moves_to_the_black_end() {
        // 3×2 inner corners: cols + rows odd, so the ends differ. Black near (100, 50).
        let bright = |p: Point2<f64>| Some(if p.x < 110.0 { 10.0 } else { 200.0 });
        let mut g = upright(3, 2);
        half_turn(&mut g);
        assert!(canonical_chessboard(&mut g, 3, 2, bright));
        assert_eq!(g, upright(3, 2));
        let mut g = upright(3, 2);
        assert!(canonical_chessboard(&mut g, 3, 2, bright));
        assert_eq!(g, upright(3, 2));
    }

    #[test]
    fn even_boards_are_ambiguous_and_keep_the_detector_order() {
        let mut g = upright(4, 2);
        half_turn(&mut g);
        let before = g.clone();
        assert!(!canonical_chessboard(&mut g, 4, 2, |_| Some(0.0)));
        assert_eq!(g, before);
    }
}
