//! A rolling update for real: three replicas of the binary on one PostgreSQL behind Debian's
//! HAProxy (round robin, health checks on `/readyz`), weld streams through it while one replica
//! drains on SIGTERM and another dies of SIGKILL, the killed weld continued on a survivor; every
//! frame counted, every record judged, every verdict retained on a private mosquitto, a weld
//! watched through a replica that does not run it. Owns this scenario (HAProxy is haproxy.rs's).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use rumqttc::{AsyncClient, Event, Incoming, MqttOptions, QoS};
use serde_json::{json, Value};
use tokio::sync::watch;
use tokio_tungstenite::tungstenite::{self, Message};
use weldvision_api::{encode_envelope, FrameHeader};
use weldvision_synth::torch::TorchRig;

use crate::haproxy::{haproxy, Haproxy};
use crate::harness::Server;
use crate::mqtt::{mosquitto, Broker};
use crate::stream::{beads, calibrated_and_posed_at, png, seeds, Ws};
use crate::welds::weld_path;

/// The camera's pace: one frame every 33 ms (30 fps).
const PACE: Duration = Duration::from_millis(33);
/// Frames each replica's stream has answered before the update starts.
const WARM: u64 = 60;
/// Frames the drained replica's streams send in all (most after SIGTERM).
const DRAINED_FRAMES: u64 = 240;
/// Frames of each stream opened while the replica drains, and of the continued weld.
const SHORT: u64 = 30;
const CONTINUED: u64 = 60;
/// How long a record's dead writer keeps it `running` (weld::STALE_MS), less a margin for the
/// heartbeat's age at the kill (a live writer beats at least every second).
const STALE_AT_LEAST: Duration = Duration::from_secs(4);

/// The bead frames every stream sends, encoded once: PNGs, and the seeds at frame 0.
struct Frames {
    pngs: Vec<Vec<u8>>,
    seeds: Value,
}

impl Frames {
    /// Frame `seq` in an envelope with its time and machine reading.
    fn envelope(&self, seq: u64) -> Vec<u8> {
        encode_envelope(
            &FrameHeader {
                seq: Some(seq),
                t_ms: Some(seq as f64 * 33.0),
                cnc: Some([100.0 + 0.04 * seq as f64, 50.0, 30.0]),
                ..Default::default()
            },
            &self.pngs[seq as usize % self.pngs.len()],
        )
    }

    fn start(&self, model: &str, weld_id: &str, append: bool) -> Value {
        json!({"type":"start","model_id":model,"measure":["width"],"width":{"seeds":self.seeds},
               "mode":"lossless","record":{"weld_id":weld_id,"part":"ROLL",
               "tolerance":{"width_mm":[5.0,7.0]},"append":append}})
    }
}

/// A refusal on the way to a stream: who refused (`X-Replica`, or `haproxy` itself) and the
/// `Retry-After` waited.
#[derive(Debug, Clone)]
struct Refusal {
    by: String,
    retry_after_s: u64,
}

/// A stream opened through HAProxy: the socket, the replica that answered, the refusals first.
struct Opened {
    ws: Ws,
    replica: String,
    session_id: String,
    refusals: Vec<Refusal>,
}

/// Opens a stream through `url` and starts it; a 503 is retried after its `Retry-After` (as a
/// client is told to), a start refused by the service fails the test.
async fn open(url: &str, start: &Value) -> Opened {
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut refusals = vec![];
    loop {
        assert!(
            Instant::now() < deadline,
            "no stream opened through {url} within 60 s: {refusals:?}"
        );
        match tokio_tungstenite::connect_async(url).await {
            Ok((mut ws, res)) => {
                let replica = res
                    .headers()
                    .get("x-replica")
                    .and_then(|v| v.to_str().ok())
                    .expect("HAProxy names the replica of the handshake in X-Replica")
                    .to_string();
                ws.send(Message::Text(start.to_string().into()))
                    .await
                    .unwrap();
                let first = loop {
                    match tokio::time::timeout(Duration::from_secs(60), ws.next())
                        .await
                        .expect("an answer to start within 60 s")
                    {
                        Some(Ok(Message::Text(t))) => {
                            break serde_json::from_str::<Value>(&t).unwrap()
                        }
                        Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
                        other => panic!("start on {replica}: {other:?}"),
                    }
                };
                assert_eq!(first["type"], "started", "on {replica}: {first}");
                return Opened {
                    ws,
                    replica,
                    session_id: first["session_id"].as_str().unwrap().to_string(),
                    refusals,
                };
            }
            Err(tungstenite::Error::Http(res)) if res.status() == 503 => {
                let header = |name: &str| {
                    res.headers()
                        .get(name)
                        .and_then(|v| v.to_str().ok())
                        .map(str::to_string)
                };
                let retry_after_s = header("retry-after")
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(1);
                refusals.push(Refusal {
                    by: header("x-replica").unwrap_or_else(|| "haproxy".into()),
                    retry_after_s,
                });
                // What the client is told to do; no synchronisation hangs on it.
                tokio::time::sleep(Duration::from_secs(retry_after_s)).await;
            }
            Err(e) => panic!("opening a stream through {url}: {e}"),
        }
    }
}

/// What one stream did, as its client saw it.
#[derive(Debug)]
struct Outcome {
    sent: u64,
    answered: u64,
    /// Messages that were neither a measurement nor the summary.
    others: Vec<Value>,
    summary: Option<Value>,
    /// The socket broke before a summary.
    broken: bool,
    /// When the stream ended (summary or break).
    ended: Instant,
}

/// A stream sending frames at the camera's pace until told to stop or its socket breaks.
struct Running {
    weld_id: String,
    replica: String,
    session_id: String,
    refusals: Vec<Refusal>,
    sent: Arc<AtomicU64>,
    answered: Arc<AtomicU64>,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<Outcome>,
}

impl Running {
    fn sent(&self) -> u64 {
        self.sent.load(Ordering::SeqCst)
    }

    fn answered(&self) -> u64 {
        self.answered.load(Ordering::SeqCst)
    }

    /// Waits for the stream to end: after `stop` was asked for, or when its socket broke.
    async fn end(self) -> (String, String, Vec<Refusal>, Outcome) {
        let outcome = tokio::time::timeout(Duration::from_secs(120), self.task)
            .await
            .unwrap_or_else(|_| panic!("stream {} did not end within 120 s", self.weld_id))
            .unwrap();
        (self.weld_id, self.replica, self.refusals, outcome)
    }
}

/// Stops every stream at once (each sends `stop` after the frame in hand), then waits for each.
async fn stop_all(streams: Vec<Running>) -> Vec<(String, String, Vec<Refusal>, Outcome)> {
    for s in &streams {
        let _ = s.stop.send(true);
    }
    let mut ended = vec![];
    for s in streams {
        ended.push(s.end().await);
    }
    ended
}

fn drive(opened: Opened, weld_id: &str, frames: Arc<Frames>) -> Running {
    let (stop, mut stopped) = watch::channel(false);
    let sent = Arc::new(AtomicU64::new(0));
    let answered = Arc::new(AtomicU64::new(0));
    let (sent_c, answered_c) = (sent.clone(), answered.clone());
    let task = tokio::spawn(async move {
        let (mut tx, mut rx) = opened.ws.split();
        let counted = answered_c.clone();
        let reader = tokio::spawn(async move {
            let mut others = vec![];
            loop {
                match rx.next().await {
                    Some(Ok(Message::Text(t))) => {
                        let v: Value = serde_json::from_str(&t).unwrap();
                        match v["type"].as_str() {
                            Some("measurement") => {
                                counted.fetch_add(1, Ordering::SeqCst);
                            }
                            Some("summary") => return (others, Some(v)),
                            _ => others.push(v),
                        }
                    }
                    Some(Ok(Message::Close(_)) | Err(_)) | None => return (others, None),
                    Some(Ok(_)) => {}
                }
            }
        });
        let mut tick = tokio::time::interval(PACE);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut broken = false;
        loop {
            tokio::select! {
                biased;
                _ = stopped.changed() => break,
                _ = tick.tick() => {}
            }
            if reader.is_finished() {
                broken = true;
                break;
            }
            let seq = sent_c.load(Ordering::SeqCst);
            if tx
                .send(Message::Binary(frames.envelope(seq).into()))
                .await
                .is_err()
            {
                broken = true;
                break;
            }
            sent_c.fetch_add(1, Ordering::SeqCst);
        }
        if !broken {
            let stop = Message::Text(json!({"type":"stop"}).to_string().into());
            broken = tx.send(stop).await.is_err();
        }
        let (others, summary) = reader.await.unwrap();
        Outcome {
            sent: sent_c.load(Ordering::SeqCst),
            answered: answered_c.load(Ordering::SeqCst),
            others,
            broken: broken || summary.is_none(),
            summary,
            ended: Instant::now(),
        }
    });
    Running {
        weld_id: weld_id.to_string(),
        replica: opened.replica,
        session_id: opened.session_id,
        refusals: opened.refusals,
        sent,
        answered,
        stop,
        task,
    }
}

/// Polls `ready` every 20 ms until it holds; fails saying `what` after `limit`.
async fn until(limit: Duration, what: &str, mut ready: impl FnMut() -> bool) {
    let deadline = Instant::now() + limit;
    while !ready() {
        assert!(Instant::now() < deadline, "{what}: not within {limit:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn weld(front: &str, weld_id: &str) -> Value {
    let res = reqwest::get(format!("{front}{}", weld_path(weld_id)))
        .await
        .unwrap();
    let status = res.status();
    let body = res.text().await.unwrap();
    assert_eq!(status, 200, "{weld_id}: {body}");
    serde_json::from_str(&body).unwrap()
}

/// A row of the printed table.
struct Row {
    weld_id: String,
    role: &'static str,
    replica: String,
    sent: u64,
    answered: u64,
    stored: u64,
    status: String,
    verdict: String,
}

impl Row {
    /// A stream's row: what its client saw beside its record `w` as stored.
    fn of(weld_id: &str, role: &'static str, replica: &str, o: &Outcome, w: &Value) -> Self {
        Self {
            weld_id: weld_id.to_string(),
            role,
            replica: replica.to_string(),
            sent: o.sent,
            answered: o.answered,
            stored: w["frames"].as_u64().unwrap(),
            status: w["status"].as_str().unwrap().into(),
            verdict: w["verdict"].as_str().unwrap().into(),
        }
    }
}

/// Asserts a stopped stream lost nothing and its record is `done` with a verdict, the summary's
/// the same; the table's row.
async fn finished_cleanly(
    front: &str,
    role: &'static str,
    (weld_id, replica, _, o): &(String, String, Vec<Refusal>, Outcome),
) -> Row {
    assert!(!o.broken, "{weld_id} on {replica}: the socket broke: {o:?}");
    assert!(
        o.others.is_empty(),
        "{weld_id} on {replica}: {:?}",
        o.others
    );
    assert_eq!(
        o.answered, o.sent,
        "{weld_id} on {replica}: every frame answered"
    );
    let summary = o.summary.as_ref().unwrap();
    assert_eq!(
        (summary["frames"].as_u64(), summary["measured"].as_u64()),
        (Some(o.sent), Some(o.sent)),
        "{weld_id}: {summary}"
    );
    let w = weld(front, weld_id).await;
    assert_eq!(w["status"], "done", "{w}");
    assert_eq!(
        w["frames"].as_u64(),
        Some(o.sent),
        "{weld_id}: every frame stored"
    );
    assert!(w["verdict"].is_string(), "{w}");
    assert_eq!(
        summary["record"]["verdict"], w["verdict"],
        "{summary} vs {w}"
    );
    Row::of(weld_id, role, replica, o, &w)
}

/// Every retained verdict under `weldvision/welds/` as a new subscriber gets it: weld_id → body.
async fn retained_verdicts(port: u16, want: &[String]) -> BTreeMap<String, Value> {
    let mut options = MqttOptions::new("weldvision-e2e-deployment", "127.0.0.1", port);
    options.set_clean_session(true);
    let (client, mut eventloop) = AsyncClient::new(options, 64);
    client
        .subscribe("weldvision/welds/#", QoS::AtLeastOnce)
        .await
        .unwrap();
    let mut got = BTreeMap::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline && !want.iter().all(|w| got.contains_key(w)) {
        if let Ok(Ok(Event::Incoming(Incoming::Publish(p)))) =
            tokio::time::timeout(Duration::from_millis(500), eventloop.poll()).await
        {
            if let Some(id) = p
                .topic
                .strip_prefix("weldvision/welds/")
                .and_then(|t| t.strip_suffix("/verdict"))
            {
                assert!(p.retain, "the verdict of {id} arrives retained");
                got.insert(id.to_string(), serde_json::from_slice(&p.payload).unwrap());
            }
        }
    }
    got
}

/// Watches `stream` through `server` for 3 s (after its `watching`): the frame images seen (each
/// checked against the one sent with its seq) and the measurements.
async fn watch_through(server: &Server, stream: &Running, frames: &Frames) -> (usize, usize) {
    let listed: Value = reqwest::get(server.at("/v1/sessions"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        listed
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["session_id"] == stream.session_id.as_str()),
        "{} is not listed by a replica that does not run it: {listed}",
        stream.weld_id
    );
    let url = server.url.replace("http://", "ws://")
        + &format!("/v1/sessions/{}/watch", stream.session_id);
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let (mut images, mut measurements, mut announced) = (0, 0, None);
    let mut until: Option<Instant> = None;
    while until.is_none_or(|t| Instant::now() < t) {
        let wait = until.map_or(Duration::from_secs(10), |t| {
            t.saturating_duration_since(Instant::now())
        });
        let Ok(Some(Ok(msg))) = tokio::time::timeout(wait, ws.next()).await else {
            break;
        };
        match msg {
            Message::Text(t) => {
                let v: Value = serde_json::from_str(&t).unwrap();
                match v["type"].as_str() {
                    Some("watching") => until = Some(Instant::now() + Duration::from_secs(3)),
                    Some("frame") => announced = v["seq"].as_u64(),
                    Some("measurement") => measurements += 1,
                    other => panic!("the watch said {other:?}: {v}"),
                }
            }
            Message::Binary(b) => {
                let seq = announced
                    .take()
                    .expect("a frame is announced before its image");
                assert_eq!(
                    b.as_ref(),
                    frames.pngs[seq as usize % frames.pngs.len()].as_slice(),
                    "frame {seq} as the camera sent it"
                );
                images += 1;
            }
            _ => {}
        }
    }
    (images, measurements)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rolling_update_behind_haproxy_keeps_every_weld() {
    if std::env::var_os("WELDVISION_TEST_POSTGRES").is_none() {
        // scripts/test runs the end-to-end tests a second time on PostgreSQL: there it runs.
        eprintln!(
            "SKIPPED deployment e2e: three replicas need one PostgreSQL \
             (WELDVISION_TEST_POSTGRES=\"$(scripts/postgres start)\")"
        );
        return;
    }
    let Some(haproxy_bin) = haproxy() else { return };
    let Some(mosquitto_bin) = mosquitto() else {
        return;
    };
    let began = Instant::now();
    let broker = Broker::start(&mosquitto_bin);
    let mqtt = format!("--mqtt-url=mqtt://127.0.0.1:{}", broker.port);
    let args = ["--images-in-db", mqtt.as_str(), "--drain-seconds", "60"];
    let mut replicas: BTreeMap<String, Server> = tokio::task::block_in_place(|| {
        let first = Server::start_with(&args);
        let second = Server::start_sharing(&first, &args);
        let third = Server::start_sharing(&first, &args);
        [("r1", first), ("r2", second), ("r3", third)]
            .into_iter()
            .map(|(n, s)| (n.to_string(), s))
            .collect()
    });
    let backends: Vec<(&str, &str)> = replicas
        .iter()
        .map(|(n, s)| (n.as_str(), s.url.as_str()))
        .collect();
    let proxy = tokio::task::block_in_place(|| Haproxy::start(&haproxy_bin, &backends));
    let (front, ws_front) = (proxy.url(), proxy.ws_url());
    for (name, s) in &replicas {
        eprintln!("replica {name}: {} (pid {})", s.url, s.pid());
    }
    eprintln!("haproxy: {front}; mosquitto on port {}", broker.port);

    // 1. A calibrated and posed model through HAProxy (the two calls may reach two replicas).
    let rig = TorchRig::paw_like(18.0);
    let model = calibrated_and_posed_at(&front, &rig).await;
    let scene = beads(60, 11);
    let frames = Arc::new(Frames {
        pngs: scene.frames.iter().map(|f| png(&f.image)).collect(),
        seeds: seeds(&scene),
    });
    let ready_at = began.elapsed();

    // 2. Four welds through HAProxy; the drained replica (A) is one holding the most, the
    // killed one (B) another holding one, C the third.
    let mut streams: Vec<Running> = vec![];
    while streams.len() < 4
        || streams
            .iter()
            .map(|s| &s.replica)
            .collect::<std::collections::BTreeSet<_>>()
            .len()
            < 2
    {
        assert!(
            streams.len() < 8,
            "HAProxy sent eight streams to one replica"
        );
        let id = format!("ROLL-1/seam-{}", streams.len() + 1);
        let opened = open(&ws_front, &frames.start(&model, &id, false)).await;
        streams.push(drive(opened, &id, frames.clone()));
    }
    let mut held: BTreeMap<&str, usize> = BTreeMap::new();
    for s in &streams {
        *held.entry(s.replica.as_str()).or_default() += 1;
    }
    let a = held
        .iter()
        .max_by_key(|&(n, c)| (*c, std::cmp::Reverse(*n)))
        .map(|(n, _)| n.to_string())
        .unwrap();
    let b = held
        .iter()
        .filter(|(n, _)| **n != a)
        .min_by_key(|&(n, c)| (*c, *n))
        .map(|(n, _)| n.to_string())
        .unwrap();
    let c = replicas
        .keys()
        .find(|n| **n != a && **n != b)
        .unwrap()
        .clone();
    eprintln!(
        "streams: {:?}; A (drained) = {a}, B (killed) = {b}, C = {c}",
        streams
            .iter()
            .map(|s| (&s.weld_id, &s.replica))
            .collect::<Vec<_>>()
    );
    until(Duration::from_secs(60), "every stream warm", || {
        streams.iter().all(|s| s.answered() >= WARM)
    })
    .await;

    // The dashboard's watch of a weld through a replica that does not run it: listed there,
    // its frames (as the camera sent them) and measurements arrive over the shared database.
    let watched = &streams[0];
    let through = replicas
        .keys()
        .find(|n| **n != watched.replica)
        .unwrap()
        .clone();
    let seen = watch_through(&replicas[&through], watched, &frames).await;
    eprintln!(
        "watch of {} (on {}) through {through}: {} frames, {} measurements in 3 s",
        watched.weld_id, watched.replica, seen.0, seen.1
    );
    assert!(
        seen.0 >= 5 && seen.1 >= 5,
        "the watch through {through} saw {} frames and {} measurements",
        seen.0,
        seen.1
    );

    // 3. SIGTERM A mid-weld: not ready within a second, asked directly.
    let a_url = replicas[&a].at("/readyz");
    replicas[&a].signal("TERM");
    let termed = Instant::now();
    let (retry_after, draining_after) = loop {
        let r = reqwest::get(&a_url).await.unwrap();
        if r.status() == 503 {
            let retry: u64 = r.headers()["retry-after"]
                .to_str()
                .unwrap()
                .parse()
                .unwrap();
            let problem: Value = r.json().await.unwrap();
            assert_eq!(problem["code"], "draining", "{problem}");
            break (retry, termed.elapsed());
        }
        assert!(
            termed.elapsed() < Duration::from_secs(1),
            "{a}'s /readyz still {} a second after SIGTERM",
            r.status()
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    };
    // When HAProxy's checks take A out (watched beside the new streams, not waited for).
    let proxy = Arc::new(proxy);
    let marked_down = {
        let (proxy, a) = (proxy.clone(), a.clone());
        tokio::spawn(async move {
            let deadline = Instant::now() + Duration::from_secs(10);
            loop {
                let state = proxy.states().await.get(&a).cloned().unwrap_or_default();
                if state.starts_with("DOWN") || Instant::now() > deadline {
                    return (termed.elapsed(), state);
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
    };
    // New welds while A drains, opened at once as cameras coming on would (so that HAProxy
    // may still send one to A before its check takes A out): each ends on a live replica, a
    // 503 from A retried after its Retry-After.
    let ids: Vec<String> = (1..=4).map(|i| format!("ROLL-2/seam-{i}")).collect();
    let starts: Vec<Value> = ids
        .iter()
        .map(|id| frames.start(&model, id, false))
        .collect();
    let opened =
        futures_util::future::join_all(starts.iter().map(|start| open(&ws_front, start))).await;
    let mut new_streams = vec![];
    for (id, opened) in ids.iter().zip(opened) {
        assert_ne!(
            opened.replica, a,
            "{id} was started on the draining replica"
        );
        new_streams.push(drive(opened, id, frames.clone()));
    }
    until(Duration::from_secs(60), "the new streams' frames", || {
        new_streams.iter().all(|s| s.sent() >= SHORT)
    })
    .await;
    let new_done = stop_all(new_streams).await;
    let (down_after, down_state) = marked_down.await.unwrap();
    assert!(
        down_state.starts_with("DOWN"),
        "HAProxy still has {a} as {down_state:?} 10 s after SIGTERM"
    );
    // A started no stream while draining: its session count is still the streams it held.
    let metrics = replicas[&a].metrics().await;
    let a_sessions = metrics
        .lines()
        .find_map(|l| l.strip_prefix("weldvision_stream_sessions_total "))
        .and_then(|v| v.trim().parse::<usize>().ok())
        .expect("weldvision_stream_sessions_total");
    assert_eq!(a_sessions, held[a.as_str()], "sessions started on {a}");

    // 4. A's welds go on to their stop: every frame answered, stored, judged; then A exits.
    until(Duration::from_secs(120), "A's streams' frames", || {
        streams
            .iter()
            .filter(|s| s.replica == a)
            .all(|s| s.sent() >= DRAINED_FRAMES)
    })
    .await;
    let (on_a, rest): (Vec<_>, Vec<_>) = streams.into_iter().partition(|s| s.replica == a);
    let a_done = stop_all(on_a).await;
    let last_stop = a_done.iter().map(|d| d.3.ended).max().unwrap();
    let mut a_server = replicas.remove(&a).unwrap();
    let exit = tokio::task::block_in_place(|| a_server.exited_within(Duration::from_secs(5)));
    let a_exit_after = last_stop.elapsed();
    let exit = exit.expect("A exits within 5 s of its last stream's stop");
    assert!(exit.success(), "A exited {exit}");
    let mut rows = vec![];
    for d in &a_done {
        rows.push(finished_cleanly(&front, "A drained", d).await);
    }

    // 5. Later, kill -9 B mid-weld.
    let (on_b, on_c): (Vec<_>, Vec<_>) = rest.into_iter().partition(|s| s.replica == b);
    let b_base: Vec<u64> = on_b.iter().map(|s| s.sent()).collect();
    until(Duration::from_secs(60), "B's streams past A's exit", || {
        on_b.iter()
            .zip(&b_base)
            .all(|(s, &base)| s.sent() >= base + WARM)
    })
    .await;
    replicas.get_mut(&b).unwrap().kill9();
    let killed = Instant::now();
    let mut b_ended = vec![];
    for s in on_b {
        let ended = s.end().await;
        assert!(ended.3.broken, "{}'s socket breaks: {:?}", ended.0, ended.3);
        b_ended.push(ended);
    }
    let broke_after = b_ended
        .iter()
        .map(|d| d.3.ended.duration_since(killed))
        .max()
        .unwrap();
    // Read at once, the record is still running (its writer beat well under 5 s ago).
    let mut early = vec![];
    for (id, _, _, _) in &b_ended {
        let asked = Instant::now();
        let w = weld(&front, id).await;
        if asked.duration_since(killed) < Duration::from_secs(4) {
            assert_eq!(
                w["status"],
                "running",
                "{id} read {:?} after the kill: {w}",
                asked.duration_since(killed)
            );
        }
        early.push((
            id.clone(),
            w["status"].as_str().unwrap().to_string(),
            asked.duration_since(killed),
        ));
    }
    // The survivors' streams never noticed: stopped now, nothing lost.
    let c_done = stop_all(on_c).await;
    for d in &c_done {
        rows.push(finished_cleanly(&front, "C survived", d).await);
    }
    // After the staleness the killed welds read interrupted, judged from what was stored.
    let mut unstored = vec![];
    let mut interrupted = vec![];
    for (id, replica, _, o) in &b_ended {
        let deadline = Instant::now() + Duration::from_secs(30);
        let w = loop {
            let w = weld(&front, id).await;
            if w["status"] != "running" {
                break w;
            }
            assert!(
                Instant::now() < deadline,
                "{id} still running 30 s after the kill: {w}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        };
        let judged_after = killed.elapsed();
        assert_eq!(w["status"], "interrupted", "{w}");
        assert!(
            judged_after >= STALE_AT_LEAST,
            "{id} judged interrupted {judged_after:?} after the kill, before its heartbeat was stale"
        );
        assert!(w["verdict"].is_string(), "{w}");
        assert!(o.others.is_empty(), "{id}: {:?}", o.others);
        let stored = w["frames"].as_u64().unwrap();
        assert!(stored <= o.sent, "{id}: {stored} stored of {} sent", o.sent);
        if stored < o.answered {
            unstored.push(format!(
                "{id} on {replica}: {} frames answered before the kill, {stored} stored (sent {})",
                o.answered, o.sent
            ));
        }
        rows.push(Row {
            weld_id: id.clone(),
            role: "B killed",
            replica: replica.clone(),
            sent: o.sent,
            answered: o.answered,
            stored,
            status: w["status"].as_str().unwrap().into(),
            verdict: w["verdict"].as_str().unwrap().into(),
        });
        interrupted.push((id.clone(), stored, judged_after));
    }

    // 6. Each killed weld continued (append) through HAProxy, on a survivor.
    let mut continued = vec![];
    for (id, stored, _) in &interrupted {
        let opened = open(&ws_front, &frames.start(&model, id, true)).await;
        assert!(
            opened.replica != a && opened.replica != b,
            "{id} continued on {}",
            opened.replica
        );
        let s = drive(opened, id, frames.clone());
        until(
            Duration::from_secs(60),
            "the continued weld's frames",
            || s.sent() >= CONTINUED,
        )
        .await;
        let (id, replica, refusals, o) = stop_all(vec![s]).await.pop().unwrap();
        assert!(!o.broken && o.others.is_empty(), "{id}: {o:?}");
        assert_eq!(o.answered, o.sent, "{id} continued: every frame answered");
        let w = weld(&front, &id).await;
        assert_eq!(w["status"], "done", "{w}");
        assert_eq!(
            w["frames"].as_u64(),
            Some(stored + o.sent),
            "{id}: the stored frames before the kill and the continuation's"
        );
        assert!(w["verdict"].is_string(), "{w}");
        assert_eq!(
            o.summary.as_ref().unwrap()["record"]["verdict"],
            w["verdict"]
        );
        rows.push(Row::of(&id, "B continued", &replica, &o, &w));
        continued.push((id, replica, refusals, o));
    }
    for d in &new_done {
        rows.push(finished_cleanly(&front, "new, A draining", d).await);
    }

    // 7. Every record judged: listed through HAProxy, none left running.
    let list: Value = reqwest::get(format!("{front}/v1/welds?part=ROLL&limit=100"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let listed: BTreeMap<String, &Value> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| (w["weld_id"].as_str().unwrap().to_string(), w))
        .collect();
    let mut ids: Vec<String> = rows.iter().map(|r| r.weld_id.clone()).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(listed.keys().cloned().collect::<Vec<_>>(), ids, "{list}");
    for (id, w) in &listed {
        assert!(
            ["done", "interrupted"].contains(&w["status"].as_str().unwrap_or(""))
                && ["pass", "fail", "incomplete"].contains(&w["verdict"].as_str().unwrap_or("")),
            "{id}: {w}"
        );
    }

    // 8. The verdict of every finished record retained on the broker, as stored.
    let verdicts = retained_verdicts(broker.port, &ids).await;
    let mut mqtt_rows = vec![];
    for id in &ids {
        let w = weld(&front, id).await;
        let m = verdicts.get(id);
        mqtt_rows.push(format!(
            "{id}: {}",
            m.map_or("none".into(), |m| format!(
                "{} {} frames",
                m["verdict"], m["frames"]
            ))
        ));
        let m = m.unwrap_or_else(|| panic!("no retained verdict for {id}: {verdicts:?}"));
        assert_eq!(
            (&m["status"], &m["verdict"], &m["frames"]),
            (&w["status"], &w["verdict"], &w["frames"]),
            "{id}: the retained verdict is the stored record"
        );
    }

    // The table.
    eprintln!(
        "\n{:<16} {:<16} {:<7} {:>5} {:>8} {:>6}  {:<11} verdict",
        "record", "role", "replica", "sent", "answered", "stored", "status"
    );
    for r in &rows {
        eprintln!(
            "{:<16} {:<16} {:<7} {:>5} {:>8} {:>6}  {:<11} {}",
            r.weld_id, r.role, r.replica, r.sent, r.answered, r.stored, r.status, r.verdict
        );
    }
    eprintln!("\nnew streams while {a} drained:");
    for (id, replica, refusals, _) in &new_done {
        let said: Vec<String> = refusals
            .iter()
            .map(|r| format!("503 from {} (Retry-After {} s)", r.by, r.retry_after_s))
            .collect();
        eprintln!("  {id} -> {replica}, retries {}: {said:?}", refusals.len());
    }
    for (id, replica, refusals, _) in &continued {
        eprintln!("  continued {id} -> {replica}, retries {}", refusals.len());
    }
    eprintln!("\ntimings (since SIGTERM to {a}): /readyz 503 after {draining_after:?} (Retry-After {retry_after} s), HAProxy marked {a} {down_state} after {down_after:?}");
    eprintln!("{a} exited {exit} {a_exit_after:?} after its last stream's summary");
    eprintln!("kill -9 {b}: its sockets broke within {broke_after:?}; read early: {early:?}; interrupted: {interrupted:?}");
    eprintln!(
        "model ready {ready_at:?} after start; whole scenario {:?}",
        began.elapsed()
    );
    eprintln!("retained verdicts: {mqtt_rows:?}");
    let said = proxy.said();
    eprintln!("haproxy said:\n{}", said.trim_end());

    assert!(
        unstored.is_empty(),
        "answered frames not stored when the replica was killed: {unstored:?}"
    );
}
