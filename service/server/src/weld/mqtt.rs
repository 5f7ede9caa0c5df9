//! Weld records to the plant over MQTT (`--mqtt-url`, API.md "Weld records"): events as they
//! open and close and the verdict (retained) at QoS 1, a decimated live feed at QoS 0. Nothing
//! here ever waits on the broker: messages go into a bounded queue (full: dropped and counted),
//! a task hands them to the MQTT client, whose event loop reconnects and re-sends unacknowledged
//! QoS 1 messages after a broker outage. Owns the topics, bodies and the connection: plain or
//! TLS, logged in or not (the flags are read in mqtt_config.rs), and what a failed connection
//! says in the log and in `/metrics`.

use std::time::{Duration, Instant};

use rumqttc::{
    AsyncClient, ConnectReturnCode, ConnectionError, Event, EventLoop, Incoming, MqttOptions,
    Outgoing, QoS, StateError, TlsConfiguration, TlsError, Transport,
};
use serde_json::json;
use tokio::sync::mpsc;
use weldvision_api::{Weld, WeldFrame};

use crate::telemetry::METRICS;
use weldvision_measure::judge::Change;

use super::mqtt_config::{install_crypto_provider, CaFrom};
pub use super::mqtt_config::{MqttConfig, MqttFlags};

/// Messages waiting for the broker at most (about 10 minutes of live feed, or a long outage's
/// events).
const QUEUE: usize = 10_000;

/// One message for the broker.
struct Message {
    topic: String,
    qos: QoS,
    retain: bool,
    body: Vec<u8>,
}

/// The service's MQTT publisher (cheap to clone).
#[derive(Clone)]
pub struct Mqtt {
    tx: mpsc::Sender<Message>,
    prefix: String,
}

impl Mqtt {
    /// Starts the connection (it keeps retrying while the broker is away or refuses it) and
    /// the forwarding task; needs a Tokio runtime.
    pub fn start(config: &MqttConfig) -> Self {
        let id = format!("weldvision-{}", crate::ids::new_id());
        let mut options = MqttOptions::new(id, config.host.clone(), config.port);
        options.set_keep_alive(Duration::from_secs(5));
        // The broker keeps the session, the client keeps unacknowledged QoS 1 messages and
        // sends them again after reconnecting.
        options.set_clean_session(false);
        options.set_inflight(100);
        if let Some(user) = &config.username {
            options.set_credentials(user.clone(), config.password().unwrap_or_default());
        }
        if let Some(tls) = &config.tls {
            install_crypto_provider();
            options.set_transport(Transport::Tls(TlsConfiguration::Simple {
                ca: tls.ca.clone(),
                alpn: None,
                client_auth: tls.client.as_ref().map(|c| (c.cert.clone(), c.key.clone())),
            }));
        }
        let (client, eventloop) = AsyncClient::new(options, 64);
        let (tx, rx) = mpsc::channel(QUEUE);
        METRICS.mqtt_connected.set(0);
        for reason in Reason::ALL {
            // Every reason shows in /metrics from the start, at 0.
            METRICS
                .mqtt_connect_errors
                .with_label_values(&[reason.label()]);
        }
        tokio::spawn(forward(client, rx));
        let link = Link {
            broker: config.to_string(),
            host: config.host.clone(),
            ca: config.tls.as_ref().map(|t| t.ca_from.clone()),
            client_cert: config.tls.as_ref().is_some_and(|t| t.client.is_some()),
        };
        tokio::spawn(drive(eventloop, link));
        Self {
            tx,
            prefix: config.prefix.clone(),
        }
    }

    fn send(&self, kind: &str, topic: String, qos: QoS, retain: bool, body: serde_json::Value) {
        let msg = Message {
            topic,
            qos,
            retain,
            body: serde_json::to_vec(&body).unwrap_or_default(),
        };
        match self.tx.try_send(msg) {
            Ok(()) => METRICS.mqtt_queued.inc(),
            Err(_) => METRICS.mqtt_dropped.with_label_values(&[kind]).inc(),
        }
    }

    fn topic(&self, weld_id: &str, leaf: &str) -> String {
        format!("{}/welds/{weld_id}/{leaf}", self.prefix)
    }

    /// An event opened or closed (QoS 1).
    pub fn event(&self, weld_id: &str, change: &Change) {
        let (state, e) = match change {
            Change::Opened(e) => ("open", e),
            Change::Closed(e) => ("closed", e),
        };
        let mut body = serde_json::to_value(e).unwrap_or_default();
        if let Some(o) = body.as_object_mut() {
            o.insert("weld_id".into(), json!(weld_id));
            o.insert("state".into(), json!(state));
        }
        self.send(
            "event",
            self.topic(weld_id, "event"),
            QoS::AtLeastOnce,
            false,
            body,
        );
    }

    /// The judged record (QoS 1, retained): `GET /v1/welds/{id}` with the number of events in
    /// place of their details.
    pub fn verdict(&self, weld: &Weld) {
        let mut body = serde_json::to_value(weld).unwrap_or_default();
        if let Some(o) = body.as_object_mut() {
            o.remove("events");
            o.insert("event_count".into(), json!(weld.events.len()));
        }
        self.send(
            "verdict",
            self.topic(&weld.weld_id, "verdict"),
            QoS::AtLeastOnce,
            true,
            body,
        );
    }

    /// A measured frame for the live feed (QoS 0; the recorder sends at most 10 a second).
    pub fn live(&self, weld_id: &str, frame: &WeldFrame) {
        let mut body = serde_json::to_value(frame).unwrap_or_default();
        if let Some(o) = body.as_object_mut() {
            o.insert("weld_id".into(), json!(weld_id));
        }
        self.send(
            "live",
            self.topic(weld_id, "live"),
            QoS::AtMostOnce,
            false,
            body,
        );
    }
}

/// Hands queued messages to the client (waits while its own small queue is full: the broker
/// is away).
async fn forward(client: AsyncClient, mut rx: mpsc::Receiver<Message>) {
    while let Some(m) = rx.recv().await {
        METRICS.mqtt_queued.dec();
        if let Err(e) = client.publish(m.topic, m.qos, m.retain, m.body).await {
            tracing::warn!(error = %e, "MQTT client stopped; messages are no longer sent");
            return;
        }
    }
}

/// What the connection's failures are explained with.
struct Link {
    /// `mqtts://host:port`, as every log line names the broker.
    broker: String,
    host: String,
    /// With TLS: what the broker's certificate must be signed by.
    ca: Option<CaFrom>,
    client_cert: bool,
}

/// Why a connection failed, the label of `weldvision_mqtt_connect_errors_total`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Reason {
    /// The broker refused the user name, the password or the client.
    Auth,
    /// The TLS handshake failed: the broker's certificate, or the client's.
    Tls,
    /// The broker could not be reached, or the connection was lost.
    Network,
    /// The broker answered something other than MQTT 3.1.1 expects.
    Protocol,
}

impl Reason {
    const ALL: [Reason; 4] = [Reason::Auth, Reason::Tls, Reason::Network, Reason::Protocol];

    fn label(self) -> &'static str {
        match self {
            Reason::Auth => "auth",
            Reason::Tls => "tls",
            Reason::Network => "network",
            Reason::Protocol => "protocol",
        }
    }

    /// Waiting before the next attempt: an outage ends by itself and is retried every second;
    /// a refusal needs someone to change something, so the retries back off to 30 s.
    fn wait(self, attempt: u32) -> Duration {
        match self {
            Reason::Network => Duration::from_secs(1),
            _ => Duration::from_secs(1u64 << attempt.min(5)).min(Duration::from_secs(30)),
        }
    }
}

/// The same failure is logged again at most this often while it lasts.
const REMIND: Duration = Duration::from_secs(60);

/// A failure as the log says it: why, and what to change. TLS and I/O errors come wrapped
/// in several of rumqttc's (a read's is a deserialization error's I/O error), so its chain of
/// sources is searched for them.
fn explain(e: &ConnectionError, link: &Link) -> (Reason, String) {
    if let ConnectionError::ConnectionRefused(code) = e {
        return refused(*code);
    }
    if let Some(t) = find_rustls(e) {
        return (Reason::Tls, tls(t, link));
    }
    match e {
        ConnectionError::Tls(TlsError::DNSName(_) | TlsError::Addr(_)) => {
            return (
                Reason::Tls,
                format!(
                    "TLS: {:?} is not a host name or IP address a certificate can name",
                    link.host
                ),
            )
        }
        ConnectionError::Tls(TlsError::Io(io)) => {
            return (Reason::Tls, format!("TLS handshake: {}", network(io, link)))
        }
        ConnectionError::Tls(other) => return (Reason::Tls, format!("TLS: {other}")),
        _ => {}
    }
    if let Some(io) = find::<std::io::Error>(e) {
        return (Reason::Network, network(io, link));
    }
    match e {
        ConnectionError::NetworkTimeout => (
            Reason::Network,
            "no answer from the broker in time (is the host and port right, a firewall?)".into(),
        ),
        ConnectionError::FlushTimeout => (
            Reason::Network,
            "the broker did not take what was sent in time".into(),
        ),
        ConnectionError::MqttState(StateError::ConnectionAborted) => {
            (Reason::Network, "the broker closed the connection".into())
        }
        ConnectionError::MqttState(StateError::AwaitPingResp) => (
            Reason::Network,
            "the broker stopped answering (no ping response)".into(),
        ),
        ConnectionError::NotConnAck(p) => (
            Reason::Protocol,
            format!("the broker answered CONNECT with {p:?}, not CONNACK"),
        ),
        other => (Reason::Protocol, other.to_string()),
    }
}

/// The first error of type `T` in `e`'s chain of sources.
fn find<'a, T: std::error::Error + 'static>(
    e: &'a (dyn std::error::Error + 'static),
) -> Option<&'a T> {
    std::iter::successors(Some(e), |e| e.source()).find_map(|e| e.downcast_ref::<T>())
}

/// The rustls error in `e`'s chain: itself a source, or inside an I/O error (tokio-rustls wraps
/// handshake failures so, and an I/O error's `source` skips the error it carries).
fn find_rustls<'a>(e: &'a (dyn std::error::Error + 'static)) -> Option<&'a rustls::Error> {
    std::iter::successors(Some(e), |e| e.source()).find_map(|e| {
        e.downcast_ref::<rustls::Error>().or_else(|| {
            e.downcast_ref::<std::io::Error>()?
                .get_ref()?
                .downcast_ref::<rustls::Error>()
        })
    })
}

/// A CONNACK's refusal.
fn refused(code: ConnectReturnCode) -> (Reason, String) {
    match code {
        ConnectReturnCode::BadUserNamePassword => (
            Reason::Auth,
            "the broker refused the credentials (bad user name or password: check --mqtt-username and WELDVISION_MQTT_PASSWORD or --mqtt-password-file)".into(),
        ),
        ConnectReturnCode::NotAuthorized => (
            Reason::Auth,
            "the broker refused the credentials (not authorized: a wrong or missing user name or password, or a user the broker does not let connect; check --mqtt-username and WELDVISION_MQTT_PASSWORD or --mqtt-password-file)".into(),
        ),
        ConnectReturnCode::RefusedProtocolVersion => (
            Reason::Protocol,
            "the broker refused MQTT 3.1.1 (protocol version)".into(),
        ),
        ConnectReturnCode::BadClientId => (
            Reason::Protocol,
            "the broker refused the client id".into(),
        ),
        ConnectReturnCode::ServiceUnavailable => (
            Reason::Network,
            "the broker is unavailable (it said so)".into(),
        ),
        ConnectReturnCode::Success => (Reason::Protocol, "CONNACK success taken as a refusal".into()),
    }
}

fn tls(e: &rustls::Error, link: &Link) -> String {
    use rustls::{AlertDescription as A, CertificateError as C, Error as E};
    let ca = link
        .ca
        .as_ref()
        .map_or_else(|| "the CA".to_string(), |c| c.to_string());
    match e {
        E::InvalidCertificate(C::UnknownIssuer | C::BadSignature) => {
            format!("TLS: the broker's certificate is not signed by {ca}")
        }
        E::InvalidCertificate(C::NotValidForName | C::NotValidForNameContext { .. }) => format!(
            "TLS: the broker's certificate is not for {:?} (its subjectAltName must name the host of --mqtt-url): {e}",
            link.host
        ),
        E::InvalidCertificate(C::Expired | C::ExpiredContext { .. }) => {
            format!("TLS: the broker's certificate has expired ({e})")
        }
        E::InvalidCertificate(C::NotValidYet | C::NotValidYetContext { .. }) => {
            format!("TLS: the broker's certificate is not valid yet (is the clock right?) ({e})")
        }
        E::InvalidCertificate(_) => format!("TLS: the broker's certificate is refused: {e}"),
        E::AlertReceived(
            a @ (A::CertificateRequired
            | A::HandshakeFailure
            | A::BadCertificate
            | A::UnknownCA
            | A::CertificateUnknown
            | A::AccessDenied),
        ) => {
            if link.client_cert {
                format!("TLS: the broker refused the client certificate in --mqtt-client-cert (alert {a:?})")
            } else {
                format!("TLS: the broker refused the handshake (alert {a:?}); it may require a client certificate: give --mqtt-client-cert and --mqtt-client-key")
            }
        }
        E::InvalidMessage(_) => format!(
            "TLS: the broker did not answer TLS ({e}); if its port is plain MQTT, use mqtt://"
        ),
        other => format!("TLS: {other}"),
    }
}

fn network(io: &std::io::Error, link: &Link) -> String {
    use std::io::ErrorKind as K;
    match io.kind() {
        K::ConnectionRefused => "connection refused (nothing listens on that host and port)".into(),
        K::UnexpectedEof | K::ConnectionReset | K::ConnectionAborted if link.ca.is_none() => {
            format!(
                "the broker closed the connection ({io}); if its port expects TLS, use mqtts://"
            )
        }
        _ => format!("{io}"),
    }
}

/// The connection's state as the log and `/metrics` show it.
#[derive(Default)]
struct Health {
    connected: bool,
    /// Since the last connection: failed attempts, the failure last logged and when.
    failures: u32,
    logged: Option<(String, Instant)>,
    unlogged: u32,
}

impl Health {
    fn up(&mut self, broker: &str) {
        METRICS.mqtt_connected.set(1);
        if self.failures > 0 {
            tracing::info!(%broker, failed_attempts = self.failures, "MQTT connected to the broker again");
        } else {
            tracing::info!(%broker, "MQTT connected to the broker");
        }
        *self = Self {
            connected: true,
            ..Self::default()
        };
    }

    /// Counts a failure and logs it when it is new (or has lasted another minute); the wait
    /// before the next attempt.
    fn down(&mut self, reason: Reason, why: String, broker: &str) -> Duration {
        METRICS.mqtt_connected.set(0);
        METRICS
            .mqtt_connect_errors
            .with_label_values(&[reason.label()])
            .inc();
        let lost = std::mem::take(&mut self.connected);
        self.failures += 1;
        let repeat = self
            .logged
            .as_ref()
            .is_some_and(|(said, at)| *said == why && at.elapsed() < REMIND);
        if repeat {
            self.unlogged += 1;
        } else {
            let again = std::mem::take(&mut self.unlogged);
            let label = reason.label();
            let what = if lost {
                "MQTT connection to the broker lost"
            } else if reason == Reason::Network {
                "MQTT broker unreachable"
            } else {
                "MQTT connection refused"
            };
            // Records are stored whatever the broker does; its messages wait in the queue.
            if reason == Reason::Network {
                tracing::warn!(%broker, reason = label, attempts = self.failures, failed_since_last_said = again, "{what}: {why}; records are stored, messages wait and are sent after reconnecting");
            } else {
                tracing::error!(%broker, reason = label, attempts = self.failures, failed_since_last_said = again, "{what}: {why}; records are stored and messages wait; retrying, less often up to every 30 s");
            }
            self.logged = Some((why, Instant::now()));
        }
        reason.wait(self.failures - 1)
    }
}

/// Polls the connection for ever: reconnects after a failure (at once after an outage, backing
/// off while the broker refuses), says each failure once a minute at most, counts what the
/// broker took.
async fn drive(mut eventloop: EventLoop, link: Link) {
    let mut health = Health::default();
    loop {
        match eventloop.poll().await {
            Ok(Event::Incoming(Incoming::ConnAck(_))) => health.up(&link.broker),
            Ok(Event::Incoming(Incoming::PubAck(_))) => {
                METRICS.mqtt_sent.with_label_values(&["qos1"]).inc();
            }
            Ok(Event::Outgoing(Outgoing::Publish(0))) => {
                METRICS.mqtt_sent.with_label_values(&["qos0"]).inc();
            }
            Ok(_) => {}
            Err(e) => {
                let (reason, why) = explain(&e, &link);
                let wait = health.down(reason, why, &link.broker);
                tokio::time::sleep(wait).await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io;

    fn link(ca: Option<CaFrom>) -> Link {
        Link {
            broker: "mqtts://127.0.0.1:8883".into(),
            host: "127.0.0.1".into(),
            ca,
            client_cert: false,
        }
    }

    fn wrapped(e: rustls::Error) -> io::Error {
        io::Error::new(io::ErrorKind::InvalidData, e)
    }

    #[test]
    fn refusals_say_why_and_what_to_check() {
        let l = link(None);
        let (r, why) = explain(
            &ConnectionError::ConnectionRefused(ConnectReturnCode::BadUserNamePassword),
            &l,
        );
        assert_eq!(r, Reason::Auth);
        assert!(
            why.contains("refused the credentials (bad user name or password"),
            "{why}"
        );
        let (r, why) = explain(
            &ConnectionError::ConnectionRefused(ConnectReturnCode::NotAuthorized),
            &l,
        );
        assert_eq!(r, Reason::Auth);
        assert!(why.contains("--mqtt-username"), "{why}");
        let (r, _) = explain(
            &ConnectionError::ConnectionRefused(ConnectReturnCode::RefusedProtocolVersion),
            &l,
        );
        assert_eq!(r, Reason::Protocol);
        let (r, why) = explain(
            &ConnectionError::Io(io::Error::from(io::ErrorKind::ConnectionRefused)),
            &l,
        );
        assert_eq!(r, Reason::Network);
        assert!(why.contains("nothing listens"), "{why}");
        let (r, why) = explain(
            &ConnectionError::MqttState(StateError::Deserialization(rumqttc::Error::Io(
                io::Error::from(io::ErrorKind::ConnectionReset),
            ))),
            &l,
        );
        assert_eq!(r, Reason::Network, "a lost connection: {why}");
    }

    #[test]
    fn tls_failures_name_the_ca_the_host_or_the_client_certificate() {
        let l = link(Some(CaFrom::Flag("/etc/weldvision/ca.pem".into())));
        let unknown = rustls::Error::InvalidCertificate(rustls::CertificateError::UnknownIssuer);
        for e in [
            ConnectionError::Tls(TlsError::Io(wrapped(unknown.clone()))),
            ConnectionError::Tls(TlsError::TLS(unknown.clone())),
            ConnectionError::MqttState(StateError::Io(wrapped(unknown))),
        ] {
            let (r, why) = explain(&e, &l);
            assert_eq!(r, Reason::Tls);
            assert_eq!(
                why,
                "TLS: the broker's certificate is not signed by the CA in --mqtt-ca /etc/weldvision/ca.pem"
            );
        }
        let (_, why) = explain(
            &ConnectionError::Tls(TlsError::Io(wrapped(rustls::Error::InvalidCertificate(
                rustls::CertificateError::UnknownIssuer,
            )))),
            &link(Some(CaFrom::System(
                "/etc/ssl/certs/ca-certificates.crt".into(),
            ))),
        );
        assert!(
            why.contains("system's roots") && why.contains("--mqtt-ca"),
            "{why}"
        );
        let (_, why) = explain(
            &ConnectionError::Tls(TlsError::Io(wrapped(rustls::Error::InvalidCertificate(
                rustls::CertificateError::NotValidForName,
            )))),
            &l,
        );
        assert!(why.contains("not for \"127.0.0.1\""), "{why}");
        // As a read after the handshake sees it (TLS 1.3 refuses a client certificate there).
        let (r, why) = explain(
            &ConnectionError::MqttState(StateError::Deserialization(rumqttc::Error::Io(wrapped(
                rustls::Error::AlertReceived(rustls::AlertDescription::CertificateRequired),
            )))),
            &l,
        );
        assert_eq!(r, Reason::Tls);
        assert!(why.contains("--mqtt-client-cert"), "{why}");
    }

    #[test]
    fn a_failure_is_logged_once_a_minute_and_refusals_back_off() {
        assert_eq!(Reason::Network.wait(7), Duration::from_secs(1));
        let waits: Vec<u64> = (0..8).map(|a| Reason::Auth.wait(a).as_secs()).collect();
        assert_eq!(waits, [1, 2, 4, 8, 16, 30, 30, 30]);
        let mut h = Health::default();
        for _ in 0..5 {
            h.down(Reason::Auth, "refused".into(), "mqtt://x:1883");
        }
        assert_eq!((h.failures, h.unlogged), (5, 4), "said once");
        h.down(Reason::Network, "gone".into(), "mqtt://x:1883");
        assert_eq!(h.unlogged, 0, "a new reason is said at once");
        assert_eq!(METRICS.mqtt_connected.get(), 0);
    }
}
