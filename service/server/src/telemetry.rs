//! Prometheus metrics of the whole service: one registry, the metric handles, and the text
//! exposition for `/metrics`. Owns metric names and buckets; callers only count and time.

use std::sync::LazyLock;

use prometheus::{
    Encoder, HistogramOpts, HistogramVec, IntCounter, IntCounterVec, IntGauge, Opts, Registry,
    TextEncoder,
};

pub struct Metrics {
    pub registry: Registry,
    pub http_requests: IntCounterVec,
    pub http_seconds: HistogramVec,
    pub rate_limited: IntCounterVec,
    pub rate_clients: IntGauge,
    pub token_requests: IntCounterVec,
    pub forwarded_ignored: IntCounter,
    pub frames: IntCounter,
    pub frame_errors: IntCounterVec,
    pub skipped_frames: IntCounter,
    pub decodes: IntCounterVec,
    pub sessions_active: IntGauge,
    pub sessions: IntCounter,
    pub stage_seconds: HistogramVec,
    pub recordings: IntCounter,
    pub rerun_dropped: IntCounter,
    pub paced_frames: IntCounter,
    pub frames_in_flight: IntGauge,
    pub stream_outbox: IntGauge,
    pub store_errors: IntCounterVec,
    pub cpu_seconds: prometheus::Gauge,
    pub resident_bytes: IntGauge,
    pub peak_resident_bytes: IntGauge,
    pub weld_frames: IntCounter,
    pub weld_write_errors: IntCounter,
    pub weld_lag_frames: IntGauge,
    pub mqtt_queued: IntGauge,
    pub mqtt_sent: IntCounterVec,
    pub mqtt_dropped: IntCounterVec,
    pub mqtt_connected: IntGauge,
    pub mqtt_connect_errors: IntCounterVec,
}

fn build() -> Result<Metrics, prometheus::Error> {
    let registry = Registry::new();
    let fast = vec![
        0.0001, 0.00025, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5,
    ];
    let m = Metrics {
        http_requests: IntCounterVec::new(
            Opts::new(
                "weldvision_http_requests_total",
                "HTTP requests by route and status",
            ),
            &["method", "route", "status"],
        )?,
        http_seconds: HistogramVec::new(
            HistogramOpts::new(
                "weldvision_http_request_seconds",
                "HTTP request latency by route",
            )
            .buckets(vec![0.001, 0.005, 0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 30.0]),
            &["method", "route"],
        )?,
        rate_limited: IntCounterVec::new(
            Opts::new(
                "weldvision_rate_limited_total",
                "Requests refused with 429 rate_limited, by the limit they hit: per client address (behind --trusted-proxies the forwarded one) or per token",
            ),
            &["by"],
        )?,
        rate_clients: IntGauge::new(
            "weldvision_rate_limit_clients",
            "Client addresses the per-client rate limit tracks now",
        )?,
        token_requests: IntCounterVec::new(
            Opts::new(
                "weldvision_token_requests_total",
                "Authorised /v1 requests by token name (the name of the tokens file, never the token)",
            ),
            &["token"],
        )?,
        forwarded_ignored: IntCounter::new(
            "weldvision_forwarded_ignored_total",
            "Requests with Forwarded or X-Forwarded-For from a peer that is not one of --trusted-proxies (the header was ignored)",
        )?,
        frames: IntCounter::new(
            "weldvision_stream_frames_total",
            "Frames received on streams",
        )?,
        frame_errors: IntCounterVec::new(
            Opts::new(
                "weldvision_stream_frame_errors_total",
                "Frames refused, by error code",
            ),
            &["code"],
        )?,
        skipped_frames: IntCounter::new(
            "weldvision_stream_skipped_frames_total",
            "Frames dropped in live mode because a newer one arrived",
        )?,
        decodes: IntCounterVec::new(
            Opts::new(
                "weldvision_stream_decodes_total",
                "Stream frames decoded: whole, partial (only the measured rows and columns), or redone (a partial decode the measurement could not use, decoded again whole)",
            ),
            &["kind"],
        )?,
        sessions_active: IntGauge::new("weldvision_stream_sessions", "Stream sessions open now")?,
        sessions: IntCounter::new(
            "weldvision_stream_sessions_total",
            "Stream sessions started",
        )?,
        stage_seconds: HistogramVec::new(
            HistogramOpts::new(
                "weldvision_stage_seconds",
                "Per-frame cost of each measuring stage",
            )
            .buckets(fast),
            &["stage"],
        )?,
        recordings: IntCounter::new(
            "weldvision_rerun_recordings_total",
            "Rerun recordings opened (stream sessions and calibrations)",
        )?,
        rerun_dropped: IntCounter::new(
            "weldvision_rerun_dropped_total",
            "Frames not logged to Rerun because the recording thread was behind",
        )?,
        paced_frames: IntCounter::new(
            "weldvision_stream_paced_frames_total",
            "Frames after which a stream waited, being over --max-stream-fps",
        )?,
        frames_in_flight: IntGauge::new(
            "weldvision_stream_frames_in_flight",
            "Frames received on streams and not yet answered (the decode and measure queues)",
        )?,
        stream_outbox: IntGauge::new(
            "weldvision_stream_outbox_messages",
            "Answers waiting to be written to stream clients (slow readers)",
        )?,
        store_errors: IntCounterVec::new(
            Opts::new(
                "weldvision_store_errors_total",
                "Model store failures (database or storage I/O) answered with 503, by kind",
            ),
            &["kind"],
        )?,
        cpu_seconds: prometheus::Gauge::new(
            "weldvision_process_cpu_seconds",
            "CPU time the service process has used (user + system), seconds",
        )?,
        resident_bytes: IntGauge::new(
            "weldvision_process_resident_bytes",
            "Resident memory of the service process now",
        )?,
        peak_resident_bytes: IntGauge::new(
            "weldvision_process_peak_resident_bytes",
            "Largest resident memory of the service process so far",
        )?,
        weld_frames: IntCounter::new(
            "weldvision_weld_frames_total",
            "Frames stored with weld records",
        )?,
        weld_write_errors: IntCounter::new(
            "weldvision_weld_write_errors_total",
            "Weld-record batches the store refused (kept and retried)",
        )?,
        weld_lag_frames: IntGauge::new(
            "weldvision_weld_lag_frames",
            "Frames measured and not yet stored with their weld records",
        )?,
        mqtt_queued: IntGauge::new(
            "weldvision_mqtt_queued_messages",
            "MQTT messages waiting for the broker",
        )?,
        mqtt_sent: IntCounterVec::new(
            Opts::new(
                "weldvision_mqtt_sent_total",
                "MQTT messages the broker took: QoS 1 acknowledged, QoS 0 written",
            ),
            &["qos"],
        )?,
        mqtt_dropped: IntCounterVec::new(
            Opts::new(
                "weldvision_mqtt_dropped_total",
                "MQTT messages dropped because the queue was full, by kind",
            ),
            &["kind"],
        )?,
        mqtt_connected: IntGauge::new(
            "weldvision_mqtt_connected",
            "1 while the MQTT broker has accepted the connection, 0 otherwise (and without --mqtt-url)",
        )?,
        mqtt_connect_errors: IntCounterVec::new(
            Opts::new(
                "weldvision_mqtt_connect_errors_total",
                "MQTT connections that failed or were lost, by reason: auth (the broker refused the credentials), tls (the handshake or a certificate), network (unreachable, lost), protocol",
            ),
            &["reason"],
        )?,
        registry,
    };
    m.registry.register(Box::new(m.http_requests.clone()))?;
    m.registry.register(Box::new(m.http_seconds.clone()))?;
    m.registry.register(Box::new(m.rate_limited.clone()))?;
    m.registry.register(Box::new(m.rate_clients.clone()))?;
    m.registry.register(Box::new(m.token_requests.clone()))?;
    m.registry.register(Box::new(m.forwarded_ignored.clone()))?;
    m.registry.register(Box::new(m.frames.clone()))?;
    m.registry.register(Box::new(m.frame_errors.clone()))?;
    m.registry.register(Box::new(m.skipped_frames.clone()))?;
    m.registry.register(Box::new(m.decodes.clone()))?;
    m.registry.register(Box::new(m.sessions_active.clone()))?;
    m.registry.register(Box::new(m.sessions.clone()))?;
    m.registry.register(Box::new(m.stage_seconds.clone()))?;
    m.registry.register(Box::new(m.recordings.clone()))?;
    m.registry.register(Box::new(m.rerun_dropped.clone()))?;
    m.registry.register(Box::new(m.paced_frames.clone()))?;
    m.registry.register(Box::new(m.frames_in_flight.clone()))?;
    m.registry.register(Box::new(m.stream_outbox.clone()))?;
    m.registry.register(Box::new(m.store_errors.clone()))?;
    m.registry.register(Box::new(m.cpu_seconds.clone()))?;
    m.registry.register(Box::new(m.resident_bytes.clone()))?;
    m.registry
        .register(Box::new(m.peak_resident_bytes.clone()))?;
    m.registry.register(Box::new(m.weld_frames.clone()))?;
    m.registry.register(Box::new(m.weld_write_errors.clone()))?;
    m.registry.register(Box::new(m.weld_lag_frames.clone()))?;
    m.registry.register(Box::new(m.mqtt_queued.clone()))?;
    m.registry.register(Box::new(m.mqtt_sent.clone()))?;
    m.registry.register(Box::new(m.mqtt_dropped.clone()))?;
    m.registry.register(Box::new(m.mqtt_connected.clone()))?;
    m.registry
        .register(Box::new(m.mqtt_connect_errors.clone()))?;
    Ok(m)
}

/// The process's metrics (the names are fixed, so building them cannot fail at run time).
pub static METRICS: LazyLock<Metrics> =
    LazyLock::new(|| build().expect("metric names and labels are valid"));

/// CPU time of this process so far, seconds (Linux /proc; 0 elsewhere).
pub fn process_cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    let fields: Vec<&str> = stat
        .rsplit(')')
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect();
    // utime and stime, in clock ticks (100 per second on Linux).
    let ticks: f64 = fields.get(11..13).map_or(0.0, |f| {
        f.iter().filter_map(|v| v.parse::<f64>().ok()).sum()
    });
    ticks / 100.0
}

/// Resident memory now and at its peak, bytes (Linux /proc; 0 elsewhere).
pub fn process_resident_bytes() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kib = |key: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
            .unwrap_or(0)
            * 1024
    };
    (kib("VmRSS:"), kib("VmHWM:"))
}

/// The Prometheus text exposition of every metric.
pub fn render() -> String {
    METRICS.cpu_seconds.set(process_cpu_seconds());
    let (rss, peak) = process_resident_bytes();
    METRICS.resident_bytes.set(rss as i64);
    METRICS.peak_resident_bytes.set(peak as i64);
    let mut buf = Vec::new();
    let _ = TextEncoder::new().encode(&METRICS.registry.gather(), &mut buf);
    String::from_utf8(buf).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_exposition_names_the_stream_metrics() {
        super::METRICS.frames.inc();
        super::METRICS
            .stage_seconds
            .with_label_values(&["decode"])
            .observe(0.001);
        let text = super::render();
        assert!(text.contains("weldvision_stream_frames_total"));
        assert!(super::process_resident_bytes().0 > 0);
        assert!(!text.contains("weldvision_process_resident_bytes 0\n"));
        assert!(text.contains("weldvision_stage_seconds_bucket{stage=\"decode\""));
    }
}
