//! Traffic limits of the service: requests per client IP (a token bucket, 429 with
//! `Retry-After`) and concurrent stream sessions. Owns the counters; never looks into bodies.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::ApiError;

/// Requests per second and burst allowed per client IP; `per_second == 0` turns it off.
#[derive(Clone)]
pub struct RateLimit {
    pub per_second: f64,
    pub burst: f64,
    buckets: Arc<Mutex<HashMap<IpAddr, (f64, Instant)>>>,
}

/// Buckets kept before idle ones are swept (a scan for an address flood).
const MAX_BUCKETS: usize = 10_000;

impl RateLimit {
    pub fn new(per_second: f64, burst: f64) -> Self {
        Self {
            per_second,
            burst: burst.max(1.0),
            buckets: Arc::default(),
        }
    }

    /// Takes one request from `ip`'s bucket; `Err(seconds)` until the next one is allowed.
    fn take(&self, ip: IpAddr, now: Instant) -> Result<(), f64> {
        let Ok(mut map) = self.buckets.lock() else {
            return Ok(());
        };
        if map.len() >= MAX_BUCKETS {
            let (rate, burst) = (self.per_second, self.burst);
            map.retain(|_, (tokens, at)| {
                *tokens + now.duration_since(*at).as_secs_f64() * rate < burst
            });
        }
        let (tokens, at) = map.entry(ip).or_insert((self.burst, now));
        *tokens =
            (*tokens + now.duration_since(*at).as_secs_f64() * self.per_second).min(self.burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err((1.0 - *tokens) / self.per_second)
        }
    }
}

/// The per-IP limit on every route but the operations ones (monitoring is never throttled).
pub async fn rate(State(limit): State<RateLimit>, req: Request, next: Next) -> Response {
    let path = req.uri().path();
    let open = matches!(path, "/healthz" | "/readyz" | "/metrics");
    let ip = req
        .extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map(|c| c.0.ip());
    if limit.per_second <= 0.0 || open {
        return next.run(req).await;
    }
    let Some(ip) = ip else {
        return next.run(req).await;
    };
    match limit.take(ip, Instant::now()) {
        Ok(()) => next.run(req).await,
        Err(wait) => {
            let mut res = ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "rate_limited",
                format!(
                    "more than {} requests/s (burst {}) from {ip} (the service's --rate-limit); retry after {:.1} s",
                    limit.per_second, limit.burst, wait
                ),
            )
            .into_response();
            if let Ok(v) = HeaderValue::from_str(&format!("{}", wait.ceil().max(1.0) as u64)) {
                res.headers_mut().insert(header::RETRY_AFTER, v);
            }
            res
        }
    }
}

/// How long a client refused while this replica drains should wait before it tries again (a
/// load balancer sends the retry to a live replica), seconds.
pub const DRAIN_RETRY_AFTER_S: u64 = 2;

/// The 503 a draining service answers, with `Retry-After`.
pub fn draining_refusal(what: &str) -> Response {
    let mut res = ApiError::new(
        StatusCode::SERVICE_UNAVAILABLE,
        "draining",
        format!("this replica is shutting down and takes no {what}; retry in {DRAIN_RETRY_AFTER_S} s (a load balancer sends it to a live replica)"),
    )
    .into_response();
    res.headers_mut()
        .insert(header::RETRY_AFTER, HeaderValue::from(DRAIN_RETRY_AFTER_S));
    res
}

/// While draining: new stream upgrades and requests that change stored data are refused with
/// 503 and `Retry-After`; reads, open streams and one-frame measurements go on.
pub async fn draining(State(slots): State<StreamSlots>, req: Request, next: Next) -> Response {
    if slots.draining() {
        let path = req.uri().path();
        if path == "/v1/stream" {
            return draining_refusal("new streams");
        }
        if super::auth::changes_store(req.method(), path) {
            return draining_refusal("new writes");
        }
    }
    next.run(req).await
}

/// Concurrent stream sessions: a slot is held from the upgrade to the session's end.
#[derive(Clone)]
pub struct StreamSlots {
    pub max: usize,
    used: Arc<AtomicUsize>,
    /// Set from the first stop signal on: no new stream, no new write.
    draining: Arc<std::sync::atomic::AtomicBool>,
}

/// One held slot; frees it when dropped.
pub struct Slot(Arc<AtomicUsize>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

impl StreamSlots {
    pub fn new(max: usize) -> Self {
        Self {
            max,
            used: Arc::default(),
            draining: Arc::default(),
        }
    }

    /// From now on the service is draining: `/readyz` answers 503, new streams and writes are
    /// refused with 503 and `Retry-After`, open streams go on.
    pub fn drain(&self) {
        self.draining.store(true, Ordering::Release);
    }

    /// Whether the service is draining.
    pub fn draining(&self) -> bool {
        self.draining.load(Ordering::Acquire)
    }

    /// Stream sessions open now (upgraded and not yet ended).
    pub fn open(&self) -> usize {
        self.used.load(Ordering::Acquire)
    }

    /// A slot, or the 429 that says why there is none.
    pub fn acquire(&self) -> Result<Slot, ApiError> {
        let taken = self
            .used
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < self.max).then_some(n + 1)
            });
        match taken {
            Ok(_) => Ok(Slot(self.used.clone())),
            Err(n) => Err(ApiError::new(
                StatusCode::TOO_MANY_REQUESTS,
                "too_many_streams",
                format!(
                    "{n} stream sessions are running, the most this service takes (--max-streams {}); retry when one ends",
                    self.max
                ),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_bucket_allows_its_burst_then_the_rate() {
        let l = RateLimit::new(2.0, 3.0);
        let ip: IpAddr = "10.0.0.7".parse().unwrap();
        let t0 = Instant::now();
        for _ in 0..3 {
            assert!(l.take(ip, t0).is_ok());
        }
        let wait = l.take(ip, t0).unwrap_err();
        assert!((wait - 0.5).abs() < 1e-9, "{wait}");
        assert!(l.take(ip, t0 + Duration::from_millis(600)).is_ok());
        // Another client has its own bucket.
        assert!(l.take("10.0.0.8".parse().unwrap(), t0).is_ok());
    }

    #[test]
    fn stream_slots_are_given_back_when_a_session_ends() {
        let s = StreamSlots::new(2);
        let a = s.acquire().unwrap();
        let _b = s.acquire().unwrap();
        let err = s.acquire().err().unwrap();
        assert_eq!(err.code, "too_many_streams");
        drop(a);
        assert!(s.acquire().is_ok());
    }
}
