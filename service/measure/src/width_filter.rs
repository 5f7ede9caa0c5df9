//! The per-stream width filter: a constant-velocity Kalman filter over the frames' mean widths (one in pixels, one in
//! mm), gated against outliers, reset after a run of lost frames; reported beside the raw value, never instead of it.
//! Pure state, no images.

use nalgebra::{Matrix2, Vector2};

/// Frames in a row without a width after which the filter starts afresh.
pub const RESET_AFTER: u32 = 5;
/// Innovations beyond this many standard deviations are not taken (counted; three in a row reset).
const GATE_SIGMAS: f64 = 5.0;

/// One filtered quantity.
#[derive(Debug, Clone)]
pub struct WidthFilter {
    /// Standard deviation of the width's acceleration, units per frame².
    accel: f64,
    /// Floor of the measurement's standard deviation, units.
    noise_floor: f64,
    x: Vector2<f64>,
    p: Matrix2<f64>,
    /// Measurements taken since the last reset.
    taken: u32,
    lost: u32,
    rejected: u32,
}

/// What one frame did to the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    /// The filtered width after this frame; `None` until two frames were taken since a reset.
    pub value: Option<f64>,
    /// The raw value's distance from the prediction, in standard deviations of the innovation
    /// (0 on the first frame after a reset).
    pub z: f64,
}

impl WidthFilter {
    /// A filter for widths whose frame-to-frame acceleration is about `accel` and whose
    /// measurement noise is at least `noise_floor` (both in the width's units).
    pub fn new(accel: f64, noise_floor: f64) -> Self {
        Self {
            accel,
            noise_floor,
            x: Vector2::zeros(),
            p: Matrix2::identity(),
            taken: 0,
            lost: 0,
            rejected: 0,
        }
    }

    fn reset(&mut self, w: f64, sigma: f64) {
        self.x = Vector2::new(w, 0.0);
        self.p = Matrix2::new(sigma * sigma, 0.0, 0.0, (10.0 * self.accel).powi(2));
        self.taken = 1;
        self.rejected = 0;
    }

    /// A frame without a width.
    pub fn lost(&mut self) {
        self.lost += 1;
        if self.lost >= RESET_AFTER {
            self.taken = 0;
        }
    }

    /// A frame's raw width `w` with standard uncertainty `u`.
    pub fn update(&mut self, w: f64, u: f64) -> Filtered {
        let sigma = u.max(self.noise_floor);
        if self.taken == 0 || !w.is_finite() {
            self.lost = 0;
            if w.is_finite() {
                self.reset(w, sigma);
            }
            return Filtered {
                value: None,
                z: 0.0,
            };
        }
        // Predict over the frames since the last one taken (lost frames in between).
        let dt = 1.0 + self.lost as f64;
        self.lost = 0;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = self.accel * self.accel;
        let qm = Matrix2::new(
            dt.powi(4) / 4.0 * q,
            dt.powi(3) / 2.0 * q,
            dt.powi(3) / 2.0 * q,
            dt * dt * q,
        );
        let x = f * self.x;
        let p = f * self.p * f.transpose() + qm;
        let s = p[(0, 0)] + sigma * sigma;
        let innov = w - x[0];
        let z = innov / s.sqrt();
        if z.abs() > GATE_SIGMAS {
            self.rejected += 1;
            if self.rejected >= 3 {
                self.reset(w, sigma);
                return Filtered { value: None, z };
            }
            self.x = x;
            self.p = p;
            return Filtered {
                value: Some(x[0]),
                z,
            };
        }
        self.rejected = 0;
        let k = Vector2::new(p[(0, 0)] / s, p[(1, 0)] / s);
        self.x = x + k * innov;
        let ikh = Matrix2::identity() - Matrix2::new(k[0], 0.0, k[1], 0.0);
        self.p = ikh * p;
        self.taken += 1;
        Filtered {
            value: Some(self.x[0]),
            z,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_follows_a_ramp_quietens_noise_and_gates_outliers() {
        let mut f = WidthFilter::new(0.002, 0.05);
        let mut rng = weldvision_geometry::rng::Rng::new(7);
        let mut noise = || (rng.uniform() - 0.5) * 0.4;
        let truth = |k: usize| 6.0 + 0.002 * k as f64;
        let (mut raw_err, mut filt_err) = (0.0, 0.0);
        let mut first = None;
        for k in 0..200 {
            let w = truth(k) + noise();
            let out = f.update(w, 0.12);
            if k == 0 {
                first = Some(out.value);
            }
            if k >= 50 {
                raw_err += (w - truth(k)).abs();
                filt_err += (out.value.unwrap() - truth(k)).abs();
            }
        }
        assert_eq!(first, Some(None), "no filtered value on the first frame");
        assert!(
            filt_err < 0.5 * raw_err,
            "filtered {filt_err} vs raw {raw_err}"
        );
        // One wild frame is not taken, and says so.
        let out = f.update(9.0, 0.12);
        assert!(out.z > GATE_SIGMAS);
        assert!((out.value.unwrap() - truth(200)).abs() < 0.05);
        // A run of lost frames resets it.
        for _ in 0..RESET_AFTER {
            f.lost();
        }
        assert_eq!(f.update(4.0, 0.1).value, None);
        assert!((f.update(4.0, 0.1).value.unwrap() - 4.0).abs() < 1e-9);
    }
}
