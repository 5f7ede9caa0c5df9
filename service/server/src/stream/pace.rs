//! The per-stream frame-rate limit: frames beyond `--max-stream-fps` (after a burst of one
//! second's worth) wait before the next is read, so the sender is slowed by TCP backpressure and
//! no frame is lost. Owns the clock arithmetic only; the session loop decides when to ask.

use std::time::{Duration, Instant};

pub struct Pacer {
    interval: Option<Duration>,
    burst: Duration,
    /// When the next frame would be due at exactly the limit (GCRA's theoretical arrival time).
    due: Instant,
}

impl Pacer {
    /// `fps <= 0` (or not finite) means no limit.
    pub fn new(fps: f64, now: Instant) -> Self {
        let interval = (fps.is_finite() && fps > 0.0).then(|| Duration::from_secs_f64(1.0 / fps));
        Self {
            interval,
            burst: Duration::from_secs(1),
            due: now,
        }
    }

    /// Counts a frame that arrived at `now`; returns how long to wait before reading the next.
    pub fn take(&mut self, now: Instant) -> Option<Duration> {
        let interval = self.interval?;
        self.due = self.due.max(now) + interval;
        let ahead = self.due.saturating_duration_since(now);
        ahead.checked_sub(self.burst).filter(|d| !d.is_zero())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_passes_then_frames_are_spaced_at_the_limit() {
        let t0 = Instant::now();
        let mut p = Pacer::new(100.0, t0);
        // One second's worth arrives at once without waiting...
        for _ in 0..100 {
            assert_eq!(p.take(t0), None);
        }
        // ...the next waits one interval, the one after two.
        let w = p.take(t0).unwrap();
        assert!((w.as_secs_f64() - 0.01).abs() < 1e-9, "{w:?}");
        let w = p.take(t0).unwrap();
        assert!((w.as_secs_f64() - 0.02).abs() < 1e-9, "{w:?}");
        // A sender at the limit never waits.
        let mut p = Pacer::new(100.0, t0);
        for i in 0..1000 {
            assert_eq!(p.take(t0 + Duration::from_millis(10 * i)), None);
        }
    }

    #[test]
    fn zero_means_no_limit() {
        let t0 = Instant::now();
        let mut p = Pacer::new(0.0, t0);
        assert!((0..10_000).all(|_| p.take(t0).is_none()));
    }
}
