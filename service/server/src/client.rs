//! A stream client for scripts and the load generator: opens `GET /v1/stream`, sends frames as
//! WVF1 envelopes, collects every answer with its round-trip time, and reads the server's
//! `/metrics` around a run. Owns the client side only.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;
use weldvision_api::{
    encode_envelope, ClientMessage, FrameHeader, MeasureRequest, RawFormat, ServerMessage,
};

/// What one stream run gave back.
pub struct StreamRun {
    pub started: ServerMessage,
    /// Every measurement and error, in arrival order.
    pub answers: Vec<ServerMessage>,
    pub summary: Option<ServerMessage>,
    /// Client-side round trip per answered seq, ms.
    pub round_trip_ms: Vec<f64>,
    pub elapsed: Duration,
}

/// Streams `frames` (encoded image files) to `url` (`ws://host:port/v1/stream`) and stops.
/// `rate`: frames per second to pace the sending at (None: as fast as the service takes them).
pub async fn run(
    url: &str,
    start: MeasureRequest,
    frames: &[Vec<u8>],
    rate: Option<f64>,
    raw: Option<RawFormat>,
) -> anyhow::Result<StreamRun> {
    let (ws, _) = tokio_tungstenite::connect_async(url).await?;
    let (mut tx, mut rx) = ws.split();
    tx.send(Message::Text(
        serde_json::to_string(&ClientMessage::Start(start))?.into(),
    ))
    .await?;
    let started = match rx.next().await {
        Some(Ok(Message::Text(t))) => serde_json::from_str::<ServerMessage>(&t)?,
        Some(Ok(Message::Close(Some(f)))) => {
            anyhow::bail!("the service refused the start: {}", f.reason)
        }
        other => anyhow::bail!("no started message: {other:?}"),
    };
    let sent_at = std::sync::Arc::new(std::sync::Mutex::new(HashMap::<u64, Instant>::new()));
    let t0 = Instant::now();
    let sender = {
        let sent_at = sent_at.clone();
        let frames: Vec<Vec<u8>> = frames.to_vec();
        tokio::spawn(async move {
            let t0 = Instant::now();
            for (i, f) in frames.iter().enumerate() {
                if let Some(r) = rate.filter(|r| *r > 0.0) {
                    tokio::time::sleep_until((t0 + Duration::from_secs_f64(i as f64 / r)).into())
                        .await;
                }
                let msg = encode_envelope(
                    &FrameHeader {
                        seq: Some(i as u64),
                        raw: raw.clone(),
                        ..Default::default()
                    },
                    f,
                );
                if let Ok(mut m) = sent_at.lock() {
                    m.insert(i as u64, Instant::now());
                }
                tx.send(Message::Binary(msg.into())).await?;
            }
            tx.send(Message::Text(
                serde_json::to_string(&ClientMessage::Stop)?.into(),
            ))
            .await?;
            anyhow::Ok(tx)
        })
    };
    let (mut answers, mut round_trip_ms, mut summary) = (Vec::new(), Vec::new(), None);
    while let Some(msg) = rx.next().await {
        let Message::Text(t) = msg? else { continue };
        let m: ServerMessage = serde_json::from_str(&t)?;
        let seq = match &m {
            ServerMessage::Measurement(x) => Some(x.seq),
            ServerMessage::Error { seq, .. } => *seq,
            ServerMessage::Summary { .. } => {
                summary = Some(m);
                break;
            }
            ServerMessage::Started { .. } => None,
        };
        if let Some(s) = seq.and_then(|s| sent_at.lock().ok().and_then(|mut t| t.remove(&s))) {
            round_trip_ms.push(s.elapsed().as_secs_f64() * 1e3);
        }
        answers.push(m);
    }
    let elapsed = t0.elapsed();
    let _ = sender.await;
    Ok(StreamRun {
        started,
        answers,
        summary,
        round_trip_ms,
        elapsed,
    })
}

/// The p-th percentile (0–100) of some values.
/// A scrape of the server's `/metrics`: sample name (without labels) → the sum of its values.
pub struct Scrape(HashMap<String, f64>);

impl Scrape {
    pub fn get(&self, name: &str) -> f64 {
        self.0.get(name).copied().unwrap_or(0.0)
    }
}

/// The `/metrics` of the service whose stream URL is `ws_url` (plain HTTP/1.0 over TCP, so the
/// client needs no HTTP library); None when it does not answer.
pub async fn server_metrics(ws_url: &str, token: Option<&str>) -> Option<Scrape> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let rest = ws_url.strip_prefix("ws://")?;
    let host = rest.split(['/', '?']).next()?;
    let mut conn =
        tokio::time::timeout(Duration::from_secs(2), tokio::net::TcpStream::connect(host))
            .await
            .ok()?
            .ok()?;
    let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    let req = format!("GET /metrics HTTP/1.0\r\nHost: {host}\r\n{auth}\r\n");
    conn.write_all(req.as_bytes()).await.ok()?;
    let mut body = String::new();
    tokio::time::timeout(Duration::from_secs(5), conn.read_to_string(&mut body))
        .await
        .ok()?
        .ok()?;
    let (_, text) = body.split_once("\r\n\r\n")?;
    let mut out = HashMap::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let Some((name, value)) = line.rsplit_once(' ') else {
            continue;
        };
        let name = name.split('{').next().unwrap_or(name);
        if let Ok(v) = value.parse::<f64>() {
            *out.entry(name.to_string()).or_insert(0.0) += v;
        }
    }
    Some(Scrape(out))
}

pub fn percentile(values: &[f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let i = ((p / 100.0) * (v.len() - 1) as f64).round() as usize;
    v[i.min(v.len() - 1)]
}

#[cfg(test)]
mod tests {
    #[test]
    fn percentiles_pick_from_the_sorted_values() {
        let v = [5.0, 1.0, 3.0, 2.0, 4.0];
        assert_eq!(super::percentile(&v, 0.0), 1.0);
        assert_eq!(super::percentile(&v, 50.0), 3.0);
        assert_eq!(super::percentile(&v, 100.0), 5.0);
        assert!(super::percentile(&[], 50.0).is_nan());
    }
}
