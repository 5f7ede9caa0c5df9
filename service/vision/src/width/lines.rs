//! Plane helpers of the width tracker: its 2-D vector, a line clipped to the image, a median.
//! Pixels are read through the grey view (`vision/grey.rs`).

use nalgebra::Vector2;

pub(crate) type V2 = Vector2<f64>;

/// The range of s for which `origin + d·s` stays `margin` pixels inside the image.
pub(crate) fn clip_line(origin: V2, d: V2, w: usize, h: usize, margin: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for (o, dd, max) in [
        (origin.x, d.x, w as f64 - 1.0),
        (origin.y, d.y, h as f64 - 1.0),
    ] {
        let (a, b) = (margin, max - margin);
        if a > b {
            return None;
        }
        if dd.abs() < 1e-12 {
            if o < a || o > b {
                return None;
            }
        } else {
            let (s1, s2) = ((a - o) / dd, (b - o) / dd);
            lo = lo.max(s1.min(s2));
            hi = hi.min(s1.max(s2));
        }
    }
    (lo.is_finite() && hi.is_finite() && lo < hi).then_some((lo, hi))
}

pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
    Some(v[m])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_clip_to_the_image() {
        let (a, b) = clip_line(V2::new(10.0, 10.0), V2::new(1.0, 0.0), 100, 50, 2.0).unwrap();
        assert!((a + 8.0).abs() < 1e-9 && (b - 87.0).abs() < 1e-9);
        assert!(clip_line(V2::new(10.0, 60.0), V2::new(1.0, 0.0), 100, 50, 2.0).is_none());
    }
}
