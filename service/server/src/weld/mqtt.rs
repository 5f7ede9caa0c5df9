//! Weld records to the plant over MQTT (`--mqtt-url`, API.md "Weld records"): events as they
//! open and close and the verdict (retained) at QoS 1, a decimated live feed at QoS 0. Nothing
//! here ever waits on the broker: messages go into a bounded queue (full: dropped and counted),
//! a task hands them to the MQTT client, whose event loop reconnects and re-sends unacknowledged
//! QoS 1 messages after a broker outage. Owns the topics, bodies and the connection.

use std::time::Duration;

use rumqttc::{AsyncClient, Event, EventLoop, Incoming, MqttOptions, Outgoing, QoS};
use serde_json::json;
use tokio::sync::mpsc;
use weldvision_api::{Weld, WeldFrame};

use crate::telemetry::METRICS;
use weldvision_measure::judge::Change;

/// Messages waiting for the broker at most (about 10 minutes of live feed, or a long outage's
/// events).
const QUEUE: usize = 10_000;

/// Where and under which prefix to publish.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MqttConfig {
    pub host: String,
    pub port: u16,
    pub prefix: String,
}

impl MqttConfig {
    /// `mqtt://host[:port]` (port 1883 by default) and a topic prefix; what to change otherwise.
    pub fn parse(url: &str, prefix: &str) -> Result<Self, String> {
        let rest = url.strip_prefix("mqtt://").ok_or_else(|| {
            format!("--mqtt-url {url:?} must be mqtt://HOST[:PORT] (TLS brokers are not supported)")
        })?;
        let rest = rest.trim_end_matches('/');
        if rest.contains('/') || rest.contains('@') || rest.is_empty() {
            return Err(format!(
                "--mqtt-url {url:?} must be mqtt://HOST[:PORT], with no path or credentials"
            ));
        }
        let (host, port) = match rest.rsplit_once(':') {
            Some((h, p)) => (
                h.trim_matches(['[', ']']).to_string(),
                p.parse::<u16>().map_err(|_| {
                    format!("--mqtt-url {url:?}: the port {p:?} is not a number 1-65535")
                })?,
            ),
            None => (rest.to_string(), 1883),
        };
        let prefix = prefix.trim_matches('/');
        if prefix.is_empty() || prefix.contains(['+', '#']) {
            return Err(format!(
                "--mqtt-prefix {prefix:?} must be a non-empty topic without + or #"
            ));
        }
        Ok(Self {
            host,
            port,
            prefix: prefix.to_string(),
        })
    }
}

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
    /// Starts the connection (it keeps retrying while the broker is away) and the forwarding
    /// task; needs a Tokio runtime.
    pub fn start(config: &MqttConfig) -> Self {
        let id = format!("weldvision-{}", crate::ids::new_id());
        let mut options = MqttOptions::new(id, config.host.clone(), config.port);
        options.set_keep_alive(Duration::from_secs(5));
        // The broker keeps the session, the client keeps unacknowledged QoS 1 messages and
        // sends them again after reconnecting.
        options.set_clean_session(false);
        options.set_inflight(100);
        let (client, eventloop) = AsyncClient::new(options, 64);
        let (tx, rx) = mpsc::channel(QUEUE);
        tokio::spawn(forward(client, rx));
        tokio::spawn(drive(eventloop, format!("{}:{}", config.host, config.port)));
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

/// Polls the connection for ever: reconnects after a failure (every second, said once per
/// outage), counts what the broker took.
async fn drive(mut eventloop: EventLoop, broker: String) {
    let mut down = false;
    loop {
        match eventloop.poll().await {
            Ok(Event::Incoming(Incoming::ConnAck(_))) => {
                if down {
                    tracing::info!(%broker, "MQTT broker reachable again");
                }
                down = false;
            }
            Ok(Event::Incoming(Incoming::PubAck(_))) => {
                METRICS.mqtt_sent.with_label_values(&["qos1"]).inc();
            }
            Ok(Event::Outgoing(Outgoing::Publish(0))) => {
                METRICS.mqtt_sent.with_label_values(&["qos0"]).inc();
            }
            Ok(_) => {}
            Err(e) => {
                if !down {
                    tracing::warn!(%broker, error = %e, "MQTT broker unreachable; messages wait and are sent after reconnecting");
                }
                down = true;
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broker_urls_and_prefixes_are_read_or_refused_saying_what_to_write() {
        let c = MqttConfig::parse("mqtt://127.0.0.1:18830", "weldvision").unwrap();
        assert_eq!((c.host.as_str(), c.port), ("127.0.0.1", 18830));
        assert_eq!(MqttConfig::parse("mqtt://broker", "p/").unwrap().port, 1883);
        assert_eq!(
            MqttConfig::parse("mqtt://broker", "/plant/cell-3/")
                .unwrap()
                .prefix,
            "plant/cell-3"
        );
        for (url, says) in [
            ("tcp://x:1883", "mqtt://"),
            ("mqtts://x", "mqtt://"),
            ("mqtt://x:port", "port"),
            ("mqtt://u:p@x", "credentials"),
            ("mqtt://x/topic", "no path"),
        ] {
            let e = MqttConfig::parse(url, "w").unwrap_err();
            assert!(e.contains(says), "{url}: {e}");
        }
        assert!(MqttConfig::parse("mqtt://x", "a/#")
            .unwrap_err()
            .contains("+ or #"));
    }
}
