//! Weld records over MQTT against a real broker (Debian's mosquitto, started here on a free
//! loopback port with its own config and persistence): every event's open and close and the
//! retained verdict reach a subscriber although the broker is stopped for 10 s mid-weld, and the
//! stream measures every frame meanwhile. Owns the broker's process and these checks.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use rumqttc::{AsyncClient, Event, Incoming, MqttOptions, QoS};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;

use weldvision_synth::torch::TorchRig;

use crate::harness::Server;
use crate::stream::{beads, calibrated_and_posed, seeds, started};
use crate::welds::{band_and_events, envelope, weld_path, MIN_FRAMES};

/// A mosquitto of our own: config, persistence and port in a temporary folder.
pub(crate) struct Broker {
    child: Option<Child>,
    conf: PathBuf,
    pub(crate) port: u16,
    dir: tempfile::TempDir,
}

/// Debian's mosquitto, or why the test cannot run (a failure under CI, which installs it).
pub(crate) fn mosquitto() -> Option<PathBuf> {
    let found = ["/usr/sbin/mosquitto", "/usr/bin/mosquitto"]
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists());
    if found.is_none() {
        assert!(
            std::env::var_os("CI").is_none(),
            "mosquitto is not installed and CI is set: scripts/test installs it"
        );
        eprintln!("SKIPPED mqtt e2e: mosquitto is not installed (apt-get install mosquitto)");
    }
    found
}

impl Broker {
    pub(crate) fn start(bin: &Path) -> Self {
        Self::start_with(bin, |dir, port| {
            format!(
                "listener {port} 127.0.0.1\nallow_anonymous true\npersistence true\npersistence_location {}/\nautosave_interval 1\n",
                dir.display()
            )
        })
    }

    /// A broker on a free port with the config `conf(dir, port)` writes (`dir` is its own
    /// temporary folder, where other files it names may go first).
    pub(crate) fn start_with(bin: &Path, conf: impl FnOnce(&Path, u16) -> String) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let port = TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let path = dir.path().join("mosquitto.conf");
        std::fs::write(&path, conf(dir.path(), port)).unwrap();
        let mut b = Self {
            child: None,
            conf: path,
            port,
            dir,
        };
        b.up(bin);
        b
    }

    /// What mosquitto has written to its stderr (its log).
    pub(crate) fn log(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("mosquitto.log")).unwrap_or_default()
    }

    fn up(&mut self, bin: &Path) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.dir.path().join("mosquitto.log"))
            .expect("mosquitto's log file");
        let child = Command::new(bin)
            .arg("-c")
            .arg(&self.conf)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start mosquitto");
        self.child = Some(child);
        let deadline = Instant::now() + Duration::from_secs(10);
        while std::net::TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            let exited = self
                .child
                .as_mut()
                .and_then(|c| c.try_wait().ok().flatten());
            assert!(
                exited.is_none() && Instant::now() < deadline,
                "mosquitto did not listen on {} ({exited:?}); its log:\n{}",
                self.port,
                self.log()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Stops it as an operator would (SIGTERM: it saves its sessions) and waits for the exit.
    fn down(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = Command::new("kill")
                .arg("-TERM")
                .arg(c.id().to_string())
                .status();
            let _ = c.wait();
        }
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// What a subscriber to `weldvision/#` received: (topic, body, retained).
pub(crate) type Inbox = Arc<Mutex<Vec<(String, Value, bool)>>>;

/// A subscriber with a persistent session (the broker keeps its QoS 1 messages while it is
/// away, and over the broker's own restart).
fn subscribe(port: u16) -> Inbox {
    let mut options = MqttOptions::new("weldvision-e2e-subscriber", "127.0.0.1", port);
    options.set_clean_session(false);
    subscribe_with(options)
}

/// A subscriber to `weldvision/#` connecting with `options` (TLS, credentials as the caller
/// set them); it keeps retrying while the broker is away.
pub(crate) fn subscribe_with(mut options: MqttOptions) -> Inbox {
    options.set_keep_alive(Duration::from_secs(5));
    let (client, mut eventloop) = AsyncClient::new(options, 64);
    let inbox: Inbox = Arc::default();
    let out = inbox.clone();
    tokio::spawn(async move {
        loop {
            match eventloop.poll().await {
                Ok(Event::Incoming(Incoming::ConnAck(_))) => {
                    let _ = client.subscribe("weldvision/#", QoS::AtLeastOnce).await;
                }
                Ok(Event::Incoming(Incoming::Publish(p))) => {
                    let body = serde_json::from_slice(&p.payload).unwrap_or(Value::Null);
                    out.lock().unwrap().push((p.topic.clone(), body, p.retain));
                }
                Ok(_) => {}
                Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
            }
        }
    });
    inbox
}

/// What a subscriber that comes after the weld gets at once on `topic`: (retained, body).
pub(crate) async fn retained(mut options: MqttOptions, topic: &str) -> (bool, Value) {
    options.set_clean_session(true);
    let (client, mut eventloop) = AsyncClient::new(options, 16);
    client.subscribe(topic, QoS::AtLeastOnce).await.unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        assert!(Instant::now() < deadline, "no retained message on {topic}");
        if let Ok(Ok(Event::Incoming(Incoming::Publish(p)))) =
            tokio::time::timeout(Duration::from_secs(1), eventloop.poll()).await
        {
            return (
                p.retain,
                serde_json::from_slice::<Value>(&p.payload).unwrap(),
            );
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn events_and_the_verdict_reach_mqtt_through_a_broker_outage() {
    let Some(bin) = mosquitto() else { return };
    let mut broker = Broker::start(&bin);
    let inbox = subscribe(broker.port);
    let url = format!("--mqtt-url=mqtt://127.0.0.1:{}", broker.port);
    let server = tokio::task::spawn_blocking(move || Server::start_with(&[&url]))
        .await
        .unwrap();
    let rig = TorchRig::paw_like(18.0);
    let id = calibrated_and_posed(&server, &rig).await;
    // Three parts of one weld: before, during and after the outage.
    let scene = beads(120, 11);
    let truth: Vec<f64> = scene.frames.iter().map(|f| f.width_mm).collect();
    let (high, expected) = band_and_events(&truth);
    let weld_id = "P-9/seam-2";
    let (ws, _) = started(&server, json!({"type":"start","model_id":id,"measure":["width"],"width":{"seeds":seeds(&scene)},
        "mode":"lossless","record":{"weld_id":weld_id,"part":"P-9","tolerance":{"width_mm":[5.0,high]},"min_frames":MIN_FRAMES}})).await;
    let (mut tx, mut rx) = ws.split();
    let reader = tokio::spawn(async move {
        let mut measured = 0;
        while let Some(Ok(m)) = rx.next().await {
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                match v["type"].as_str() {
                    Some("measurement") => measured += 1,
                    Some("summary") => return (measured, v),
                    _ => panic!("{v}"),
                }
            }
        }
        panic!("no summary")
    });
    let frames: Vec<Vec<u8>> = (0..truth.len())
        .map(|i| envelope(&scene, i, i as u64))
        .collect();
    let mut sent = 0;
    for (cycle, pace) in [(0, 50u64), (1, 250), (2, 50)] {
        if cycle == 1 {
            broker.down();
        }
        // The middle pass takes 10 s with the broker away.
        for f in &frames[cycle * 40..(cycle + 1) * 40] {
            tx.send(Message::Binary(f.clone().into())).await.unwrap();
            sent += 1;
            tokio::time::sleep(Duration::from_millis(pace)).await;
        }
        if cycle == 1 {
            broker.up(&bin);
        }
    }
    tx.send(Message::Text(json!({"type":"stop"}).to_string().into()))
        .await
        .unwrap();
    let (measured, summary) = reader.await.unwrap();
    assert_eq!(
        measured, sent,
        "every frame measured while the broker was away"
    );
    assert_eq!(summary["record"]["events"], expected.len(), "{summary}");

    // Every event's open and close, and the retained verdict, arrive after the reconnection.
    let weld: Value = reqwest::get(server.at(&weld_path(weld_id)))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let events = weld["events"].as_array().unwrap().clone();
    let got: Vec<(u64, u64)> = events
        .iter()
        .map(|e| {
            (
                e["from_seq"].as_u64().unwrap(),
                e["to_seq"].as_u64().unwrap(),
            )
        })
        .collect();
    let want: Vec<(u64, u64)> = expected
        .iter()
        .map(|&(a, b)| (a as u64, b as u64))
        .collect();
    assert_eq!(got, want);
    let topic = |leaf: &str| format!("weldvision/welds/{weld_id}/{leaf}");
    let deadline = Instant::now() + Duration::from_secs(30);
    let missing = loop {
        let seen = inbox.lock().unwrap().clone();
        let has = |state: &str, from: u64| {
            seen.iter().any(|(t, b, _)| {
                *t == topic("event") && b["state"] == state && b["from_seq"] == from
            })
        };
        let mut missing: Vec<String> = vec![];
        for &(from, _) in &got {
            for state in ["open", "closed"] {
                if !has(state, from) {
                    missing.push(format!("{state} {from}"));
                }
            }
        }
        if !seen
            .iter()
            .any(|(t, b, _)| *t == topic("verdict") && b["verdict"] == "fail")
        {
            missing.push("verdict".into());
        }
        if missing.is_empty() || Instant::now() > deadline {
            break missing;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(missing.is_empty(), "not received: {missing:?}");
    let seen = inbox.lock().unwrap().clone();
    let closed = seen
        .iter()
        .find(|(t, b, _)| *t == topic("event") && b["state"] == "closed")
        .unwrap();
    assert_eq!(closed.1["weld_id"], weld_id);
    assert_eq!(closed.1["quantity"], "width_mm");
    let live = seen.iter().filter(|(t, _, _)| *t == topic("live")).count();
    assert!(live > 0, "a live feed");
    let verdict = seen
        .iter()
        .find(|(t, _, _)| *t == topic("verdict"))
        .unwrap();
    assert_eq!(verdict.1["event_count"], expected.len());
    assert!(
        verdict.1.get("events").is_none(),
        "no event details in the verdict"
    );

    // A subscriber that comes later gets the verdict at once: it is retained.
    let late = retained(
        MqttOptions::new("weldvision-e2e-late", "127.0.0.1", broker.port),
        &topic("verdict"),
    )
    .await;
    assert!(late.0, "retained");
    assert_eq!(late.1["weld_id"], weld_id);
    let metrics = server.metrics().await;
    assert!(
        metrics.contains("weldvision_mqtt_sent_total{qos=\"qos1\"}"),
        "{metrics}"
    );
}
