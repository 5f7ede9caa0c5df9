//! Traffic limits of the service: requests per client address and per token (token buckets,
//! 429 with `Retry-After`), concurrent stream sessions, and the refusals while draining. Owns the
//! counters; never looks into bodies.

use std::collections::HashMap;
use std::hash::Hash;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use axum::extract::{ConnectInfo, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::auth::Caller;
use super::error::ApiError;
use super::proxies::TrustedProxies;
use crate::telemetry::METRICS;

/// Token buckets by key (a client address, a token's name); `per_second == 0` turns it off.
#[derive(Clone)]
pub struct Buckets<K> {
    pub per_second: f64,
    pub burst: f64,
    buckets: Arc<Mutex<HashMap<K, (f64, Instant)>>>,
}

/// Buckets kept before idle ones are swept (a scan for an address flood).
const MAX_BUCKETS: usize = 10_000;

impl<K: Hash + Eq> Buckets<K> {
    pub fn new(per_second: f64, burst: f64) -> Self {
        Self {
            per_second,
            burst: burst.max(1.0),
            buckets: Arc::default(),
        }
    }

    fn on(&self) -> bool {
        self.per_second > 0.0
    }

    /// Takes one request from `key`'s bucket; `Err(seconds)` until the next one is allowed.
    /// Returns the buckets held too.
    fn take(&self, key: K, now: Instant) -> (Result<(), f64>, usize) {
        let Ok(mut map) = self.buckets.lock() else {
            return (Ok(()), 0);
        };
        if map.len() >= MAX_BUCKETS {
            let (rate, burst) = (self.per_second, self.burst);
            map.retain(|_, (tokens, at)| {
                *tokens + now.duration_since(*at).as_secs_f64() * rate < burst
            });
        }
        let (tokens, at) = map.entry(key).or_insert((self.burst, now));
        *tokens =
            (*tokens + now.duration_since(*at).as_secs_f64() * self.per_second).min(self.burst);
        *at = now;
        let taken = if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err((1.0 - *tokens) / self.per_second)
        };
        (taken, map.len())
    }
}

/// The rate limits: per client address (behind `--trusted-proxies` the forwarded one) and per
/// token.
#[derive(Clone)]
pub struct RateLimit {
    pub per_client: Buckets<IpAddr>,
    pub per_token: Buckets<Arc<str>>,
    pub proxies: TrustedProxies,
}

impl RateLimit {
    /// Per-client limit only, no trusted proxies (the in-process tests' and tools' limit).
    pub fn new(per_second: f64, burst: f64) -> Self {
        Self {
            per_client: Buckets::new(per_second, burst),
            per_token: Buckets::new(0.0, 1.0),
            proxies: TrustedProxies::default(),
        }
    }
}

/// The client's address, as [`rate`] found it (the TCP peer, or the one trusted proxies
/// forwarded), in each request's extensions.
#[derive(Debug, Clone, Copy)]
pub struct ClientAddr(pub IpAddr);

/// The 429 of a limit, saying which and when to retry.
fn limited(what: String, wait: f64) -> Response {
    let mut res = ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "rate_limited",
        format!("{what}; retry after {wait:.1} s"),
    )
    .into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("{}", wait.ceil().max(1.0) as u64)) {
        res.headers_mut().insert(header::RETRY_AFTER, v);
    }
    res
}

/// Finds the client's address, then applies the per-client limit on every route but the
/// operations ones (monitoring is never throttled).
pub async fn rate(State(limit): State<RateLimit>, mut req: Request, next: Next) -> Response {
    let peer = req
        .extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map(|c| c.0.ip());
    let Some(peer) = peer else {
        return next.run(req).await;
    };
    let client = limit.proxies.client(peer, req.headers());
    req.extensions_mut().insert(ClientAddr(client));
    let path = req.uri().path();
    let open = matches!(path, "/healthz" | "/readyz" | "/metrics");
    if !limit.per_client.on() || open {
        return next.run(req).await;
    }
    let (taken, held) = limit.per_client.take(client, Instant::now());
    METRICS.rate_clients.set(held as i64);
    match taken {
        Ok(()) => next.run(req).await,
        Err(wait) => {
            METRICS.rate_limited.with_label_values(&["client"]).inc();
            let l = &limit.per_client;
            limited(
                format!(
                    "more than {} requests/s (burst {}) from {client} (the service's --rate-limit per client address)",
                    l.per_second, l.burst
                ),
                wait,
            )
        }
    }
}

/// Inside auth: counts each token's requests and applies the per-token limit, whichever
/// address they come from (many cells behind one token share it).
pub async fn rate_per_token(State(limit): State<RateLimit>, req: Request, next: Next) -> Response {
    let Some(name) = req
        .extensions()
        .get::<Caller>()
        .and_then(|c| c.token.clone())
    else {
        return next.run(req).await;
    };
    METRICS.token_requests.with_label_values(&[&name]).inc();
    if !limit.per_token.on() {
        return next.run(req).await;
    }
    let (taken, _) = limit.per_token.take(name.clone(), Instant::now());
    match taken {
        Ok(()) => next.run(req).await,
        Err(wait) => {
            METRICS.rate_limited.with_label_values(&["token"]).inc();
            let l = &limit.per_token;
            limited(
                format!(
                    "more than {} requests/s (burst {}) with the token {name:?} (the service's --token-rate-limit)",
                    l.per_second, l.burst
                ),
                wait,
            )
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
        let l = Buckets::<IpAddr>::new(2.0, 3.0);
        let ip: IpAddr = "10.0.0.7".parse().unwrap();
        let t0 = Instant::now();
        for _ in 0..3 {
            assert!(l.take(ip, t0).0.is_ok());
        }
        let wait = l.take(ip, t0).0.unwrap_err();
        assert!((wait - 0.5).abs() < 1e-9, "{wait}");
        assert!(l.take(ip, t0 + Duration::from_millis(600)).0.is_ok());
        // Another client has its own bucket.
        let (other, held) = l.take("10.0.0.8".parse().unwrap(), t0);
        assert!(other.is_ok());
        assert_eq!(held, 2);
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
